//! The technicians' maintenance console on a serial TTY: a line-oriented
//! command language (`parser`), the PIN check (`auth`), a sans-I/O
//! session (`session`) that turns lines into replies and cell actions, the
//! line editing of a raw TTY (`line`) and the thread that serves it all on
//! the TTY for `pickcell run` (`tty`).

pub mod auth;
pub mod line;
pub mod parser;
pub mod session;
pub mod tty;
