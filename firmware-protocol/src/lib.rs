//! The DOBOT Magician serial protocol, defined once for the driver, the twin
//! and the tests. `no_std`, and it allocates nothing: where a buffer is
//! needed it is a fixed-capacity `heapless` one.
//!
//! The layers, from the wire up:
//! - [`frame`]: the byte layout `AA AA | len | ID | ctrl | params… | checksum`,
//!   as a [`Frame`] view over any byte buffer (after smoltcp's `wire` module).
//! - [`decoder`]: a streaming [`Decoder`] that cuts frames out of arbitrary
//!   byte chunks, skips garbage and says what it skipped and why.
//! - [`request`] and [`reply`]: typed messages for every command the cell
//!   uses, each with `parse`, `emit` and `buffer_len`.
//! - [`alarm`]: the 128-bit alarm state and the named alarm codes.
//! - [`reference`]: the fact sheet's reference frames, for tests and demos.
#![no_std]

pub mod alarm;
pub mod command;
pub mod decoder;
mod error;
pub mod frame;
pub mod params;
pub mod reference;
pub mod reply;
pub mod request;
mod wire;

pub use alarm::{AlarmCode, Alarms};
pub use command::CommandId;
pub use decoder::{Decoder, Event, Skip, SkipReason};
pub use error::{Error, ExpectedLen};
pub use frame::{Ctrl, Frame, FrameBytes, OwnedFrame};
pub use reply::Reply;
pub use request::{Command, Request};
