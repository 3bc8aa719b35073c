//! The DOBOT Magician driver.
//!
//! [`core`] is the protocol core, sans I/O like quinn-proto's `Connection`:
//! it is fed received bytes, link changes and the time, and hands out frames
//! to transmit, the next timeout and events. It matches replies to requests,
//! retries reads, sends queued writes at most once (reconciling a lost reply
//! through the queue index and the pose), tracks motion deadlines, polls the
//! alarms and performs the safe stop. [`serial`] is the thin blocking I/O
//! around it: one thread that owns the serial port.
pub mod core;
pub mod serial;
mod timeouts;

pub use self::core::{ArmEvent, Core, Fault, Op, OpId, Rejection};
pub use self::serial::{Arm, ArmError};
pub use self::timeouts::ArmTimeouts;
