//! Running as a systemd service: readiness and watchdog notification, stop
//! signals, the state directory and the production log kept in it.

pub mod notify;
pub mod production_log;
pub mod signals;
pub mod state_dir;
pub mod watchdog;
