//! The technicians' maintenance console on a serial TTY: a line-oriented
//! command language (`parser`), the PIN check (`auth`) and a sans-I/O
//! session (`session`) that turns lines into replies and cell actions.

pub mod auth;
pub mod parser;
pub mod session;
