//! A streaming decoder: bytes in, in chunks of any size, frames out.
//!
//! It holds at most one frame's worth of bytes. Anything that cannot start
//! a frame is skipped and reported as a [`Skip`] with its stream offset and
//! reason, so that the driver can log it. After a bad length or a bad
//! checksum it drops the false frame only up to the next `AA` that could
//! start a real one and scans the rest again, so a real frame hidden behind
//! a false `AA AA` is still found.
//!
//! A garbage run is reported once per chunk it spans, at the latest when
//! the chunk ends, so that a driver can log it without waiting for more
//! bytes that may never come.
use core::fmt;

use crate::frame::{self, checksum, Frame, FrameBytes, OwnedFrame, HEADER, MAX_LEN, MIN_LEN};

/// What the decoder found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Event {
    /// A frame with a valid header, length and checksum, starting at stream
    /// offset `offset`. Its ID, ctrl and params are not checked yet: that is
    /// [`crate::Request::parse`] or [`crate::Reply::parse`].
    Frame { offset: u64, frame: OwnedFrame },
    /// Bytes that were dropped.
    Skipped(Skip),
}

/// A run of `len` dropped bytes starting at stream offset `offset`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Skip {
    pub offset: u64,
    pub len: usize,
    pub reason: SkipReason,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SkipReason {
    /// Bytes that are not the start of a frame (`AA AA`).
    Garbage,
    /// A header with a len byte outside 2..=0xA9.
    BadLength { len: u8 },
    /// A whole frame whose checksum is wrong; dropped up to the next `AA`.
    BadChecksum { expected: u8, found: u8 },
    /// The start of a frame that the input ended in, reported by
    /// [`Decoder::finish`]. `frame_len` is known once the len byte came.
    Truncated { frame_len: Option<usize> },
}

impl fmt::Display for Skip {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (offset, len) = (self.offset, self.len);
        match self.reason {
            SkipReason::Garbage => write!(f, "{len} garbage byte(s) at offset {offset}"),
            SkipReason::BadLength { len: l } => write!(
                f,
                "bad length byte 0x{l:02X} at offset {} (valid: 0x02..=0xA9); skipped {len} bytes at offset {offset}",
                offset + 2
            ),
            SkipReason::BadChecksum { expected, found } => write!(
                f,
                "bad checksum in the frame at offset {offset}: expected 0x{expected:02X}, found 0x{found:02X}; skipped {len} bytes"
            ),
            SkipReason::Truncated { frame_len: Some(n) } => write!(
                f,
                "truncated frame at offset {offset}: {len} of {n} bytes"
            ),
            SkipReason::Truncated { frame_len: None } => write!(
                f,
                "truncated frame at offset {offset}: only {len} header bytes"
            ),
        }
    }
}

/// The decoder's state: the bytes of a frame that may be starting.
#[derive(Clone, Debug, Default)]
pub struct Decoder {
    buf: FrameBytes,
    /// Stream offset of `buf[0]`.
    offset: u64,
}

impl Decoder {
    pub fn new() -> Decoder {
        Decoder::default()
    }

    /// Decodes `input`, continuing from earlier chunks. The returned
    /// iterator must be drained: input it has not reached is lost.
    pub fn feed<'d, 'i>(&'d mut self, input: &'i [u8]) -> Feed<'d, 'i> {
        Feed {
            decoder: self,
            input,
        }
    }

    /// The bytes held as the possible start of a frame.
    pub fn pending(&self) -> &[u8] {
        &self.buf
    }

    /// Stream offset of the next byte not yet dealt with.
    pub fn offset(&self) -> u64 {
        self.offset + self.buf.len() as u64
    }

    /// Ends the stream: reports held bytes as a truncated frame and forgets
    /// them. Stream offsets continue.
    pub fn finish(&mut self) -> Option<Skip> {
        if self.buf.is_empty() {
            return None;
        }
        let frame_len = self.buf.get(2).map(|&len| frame::frame_len(len));
        let skip = Skip {
            offset: self.offset,
            len: self.buf.len(),
            reason: SkipReason::Truncated { frame_len },
        };
        self.drop_front(self.buf.len());
        Some(skip)
    }

    fn drop_front(&mut self, n: usize) {
        let n = n.min(self.buf.len());
        self.buf.copy_within(n.., 0);
        self.buf.truncate(self.buf.len() - n);
        self.offset += n as u64;
    }
}

/// What the bytes held so far amount to.
enum Step {
    NeedMore,
    Frame(usize),
    Skip(usize, SkipReason),
}

/// Number of leading bytes that are not `AA`.
fn non_header_run(bytes: &[u8]) -> usize {
    bytes
        .iter()
        .position(|&b| b == HEADER)
        .unwrap_or(bytes.len())
}

/// Looks at the front of `buf`. `NeedMore` is only returned while `buf` is
/// shorter than the frame it may hold, so `buf` never overflows.
fn examine(buf: &[u8]) -> Step {
    match buf {
        [] => Step::NeedMore,
        [first, ..] if *first != HEADER => Step::Skip(non_header_run(buf), SkipReason::Garbage),
        [_] => Step::NeedMore,
        [_, second, ..] if *second != HEADER => {
            Step::Skip(1 + non_header_run(&buf[1..]), SkipReason::Garbage)
        }
        [_, _] => Step::NeedMore,
        [_, _, len, ..] if !(MIN_LEN..=MAX_LEN).contains(len) => {
            // Only a len byte of AA can be the first byte of a real header.
            let skipped = if *len == HEADER { 1 } else { 3 };
            Step::Skip(skipped, SkipReason::BadLength { len: *len })
        }
        [_, _, len, ..] => {
            let total = frame::frame_len(*len);
            if buf.len() < total {
                return Step::NeedMore;
            }
            let payload = &buf[frame::HEADER_LEN..total - 1];
            let (expected, found) = (checksum(payload), buf[total - 1]);
            if expected == found {
                Step::Frame(total)
            } else {
                // The second AA is followed by a len byte (< AA), so the
                // next possible frame starts at the next AA after both.
                let skipped = 2 + non_header_run(&buf[2..total]);
                Step::Skip(skipped, SkipReason::BadChecksum { expected, found })
            }
        }
    }
}

/// The events of one chunk; see [`Decoder::feed`].
#[must_use = "input the iterator has not reached is lost"]
pub struct Feed<'d, 'i> {
    decoder: &'d mut Decoder,
    input: &'i [u8],
}

impl Iterator for Feed<'_, '_> {
    type Item = Event;

    fn next(&mut self) -> Option<Event> {
        let d = &mut *self.decoder;
        loop {
            match examine(&d.buf) {
                Step::NeedMore => {
                    let (&byte, rest) = self.input.split_first()?;
                    self.input = rest;
                    // Cannot fail: examine() asks for more only below the
                    // frame's length, which is at most the capacity.
                    let _ = d.buf.push(byte);
                }
                Step::Frame(n) => {
                    let offset = d.offset;
                    let bytes = FrameBytes::from_slice(&d.buf[..n]).unwrap_or_default();
                    d.drop_front(n);
                    return Some(Event::Frame {
                        offset,
                        frame: Frame::new_unchecked(bytes),
                    });
                }
                Step::Skip(n, reason) => {
                    let offset = d.offset;
                    d.drop_front(n);
                    let mut len = n;
                    if reason == SkipReason::Garbage && d.buf.is_empty() {
                        // Take the rest of the garbage run straight from the
                        // input, so that it is reported once.
                        let more = non_header_run(self.input);
                        self.input = &self.input[more..];
                        d.offset += more as u64;
                        len += more;
                    }
                    return Some(Event::Skipped(Skip {
                        offset,
                        len,
                        reason,
                    }));
                }
            }
        }
    }
}
