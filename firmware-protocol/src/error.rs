//! The one error type of the crate.
//!
//! Display and `core::error::Error` are written by hand rather than derived
//! with thiserror, whose default `std` feature would tie this `no_std` crate
//! to std.
use core::fmt;

use crate::frame::Ctrl;

/// Why a byte buffer is not a valid frame or message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Error {
    /// The buffer ends before the frame does.
    Truncated { needed: usize, available: usize },
    /// The frame does not start with `AA AA`.
    BadHeader { found: [u8; 2] },
    /// The len byte is outside 2..=0xA9 (the DLL rejects len >= 0xAA).
    BadLength { len: u8 },
    /// The checksum byte does not make the payload sum zero.
    BadChecksum { expected: u8, found: u8 },
    /// No command of this crate has this ID.
    UnknownId { id: u8 },
    /// The ctrl byte is not valid for this ID (a get of a set-only command,
    /// a queued get, or target/slave bits, which are 0 for a Magician).
    UnsupportedCtrl { id: u8, ctrl: Ctrl },
    /// The params have a length this command does not have.
    BadParamsLength {
        id: u8,
        expected: ExpectedLen,
        found: usize,
    },
    /// A string parameter is not UTF-8.
    BadString { id: u8 },
    /// A SetPTPCmd mode outside 0..=9.
    BadPtpMode { mode: u8 },
    /// The buffer given to `emit` is shorter than `buffer_len()`.
    BufferTooSmall { needed: usize, available: usize },
}

/// The params lengths a command accepts, for error messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExpectedLen {
    Exactly(usize),
    OneOf(usize, usize),
    AtLeast(usize),
}

impl fmt::Display for ExpectedLen {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ExpectedLen::Exactly(n) => write!(f, "{n}"),
            ExpectedLen::OneOf(a, b) => write!(f, "{a} or {b}"),
            ExpectedLen::AtLeast(n) => write!(f, "at least {n}"),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Truncated { needed, available } => write!(
                f,
                "truncated frame: {available} bytes, the frame needs {needed}"
            ),
            Error::BadHeader { found } => write!(
                f,
                "bad header {:02X} {:02X} (a frame starts with AA AA)",
                found[0], found[1]
            ),
            Error::BadLength { len } => write!(
                f,
                "bad length byte 0x{len:02X} (valid: 0x02..=0xA9, ID + ctrl + params)"
            ),
            Error::BadChecksum { expected, found } => write!(
                f,
                "bad checksum: expected 0x{expected:02X}, found 0x{found:02X}"
            ),
            Error::UnknownId { id } => write!(f, "unknown command ID {id}"),
            Error::UnsupportedCtrl { id, ctrl } => {
                write!(f, "ctrl 0x{:02X} is not valid for ID {id}", ctrl.bits())
            }
            Error::BadParamsLength {
                id,
                expected,
                found,
            } => write!(
                f,
                "ID {id}: {found} param bytes, the command has {expected}"
            ),
            Error::BadString { id } => write!(f, "ID {id}: string parameter is not UTF-8"),
            Error::BadPtpMode { mode } => write!(f, "bad PTP mode {mode} (valid: 0..=9)"),
            Error::BufferTooSmall { needed, available } => write!(
                f,
                "buffer of {available} bytes is too small for a {needed}-byte frame"
            ),
        }
    }
}

impl core::error::Error for Error {}
