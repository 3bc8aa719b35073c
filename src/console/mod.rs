//! The technicians' maintenance console on a serial TTY.

pub mod auth;
