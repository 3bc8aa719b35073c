//! The frame layer: `AA AA | len | ID | ctrl | params… | checksum`.
//!
//! [`Frame`] is a view over a byte buffer with getters and setters for each
//! field, like smoltcp's `wire::UdpPacket`; the typed messages in
//! [`crate::request`] and [`crate::reply`] parse from it and emit into it.
use core::fmt;

use crate::Error;

/// Both header bytes.
pub const HEADER: u8 = 0xAA;
/// Largest valid len byte: the DLL parser rejects len >= 0xAA.
pub const MAX_LEN: u8 = 0xA9;
/// Smallest valid len byte: the payload always holds ID and ctrl.
pub const MIN_LEN: u8 = 2;
/// Largest params field (len minus ID and ctrl).
pub const MAX_PARAMS_LEN: usize = MAX_LEN as usize - 2;
/// Bytes before the payload: `AA AA len`.
pub const HEADER_LEN: usize = 3;
/// Largest whole frame: header, the largest payload, checksum.
pub const MAX_FRAME_LEN: usize = frame_len(MAX_LEN);

/// A buffer that holds any valid frame.
pub type FrameBytes = heapless::Vec<u8, MAX_FRAME_LEN>;
/// A frame that owns its bytes (what the [`crate::Decoder`] hands out).
pub type OwnedFrame = Frame<FrameBytes>;

/// Byte positions of the fields. The params and the checksum move with len.
mod field {
    use core::ops::Range;

    pub const HEADER: Range<usize> = 0..2;
    pub const LEN: usize = 2;
    pub const ID: usize = 3;
    pub const CTRL: usize = 4;
    pub const PAYLOAD_START: usize = ID;
    pub const PARAMS_START: usize = CTRL + 1;

    /// The payload (ID, ctrl, params), which the checksum covers.
    pub const fn payload(len: u8) -> Range<usize> {
        PAYLOAD_START..PAYLOAD_START + len as usize
    }

    pub const fn params(len: u8) -> Range<usize> {
        PARAMS_START..PAYLOAD_START + len as usize
    }

    pub const fn checksum(len: u8) -> usize {
        PAYLOAD_START + len as usize
    }
}

/// Length of a whole frame whose len byte is `len`.
pub const fn frame_len(len: u8) -> usize {
    HEADER_LEN + len as usize + 1
}

/// The checksum byte for a payload: the two's complement of its byte sum,
/// so that payload plus checksum sums to 0 mod 256.
pub fn checksum(payload: &[u8]) -> u8 {
    payload
        .iter()
        .fold(0u8, |sum, &b| sum.wrapping_add(b))
        .wrapping_neg()
}

/// The ctrl byte: bit 0 is rw (1 = set), bit 1 is isQueued. Bits 4..7
/// (target type, slave index) are 0 for a Magician.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct Ctrl(u8);

impl Ctrl {
    const RW: u8 = 0x01;
    const QUEUED: u8 = 0x02;

    /// A getter (0x00).
    pub const GET: Ctrl = Ctrl(0);
    /// An immediate setter (0x01).
    pub const SET: Ctrl = Ctrl(Self::RW);
    /// A queued setter (0x03).
    pub const SET_QUEUED: Ctrl = Ctrl(Self::RW | Self::QUEUED);

    pub const fn from_bits(bits: u8) -> Ctrl {
        Ctrl(bits)
    }

    pub const fn new(write: bool, queued: bool) -> Ctrl {
        Ctrl(((write as u8) * Self::RW) | ((queued as u8) * Self::QUEUED))
    }

    pub const fn bits(self) -> u8 {
        self.0
    }

    /// rw = 1: a set (write) command.
    pub const fn is_write(self) -> bool {
        self.0 & Self::RW != 0
    }

    pub const fn is_queued(self) -> bool {
        self.0 & Self::QUEUED != 0
    }

    /// Only rw and isQueued set: what a Magician sends and accepts.
    pub const fn is_magician(self) -> bool {
        self.0 & !(Self::RW | Self::QUEUED) == 0
    }
}

impl fmt::Display for Ctrl {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let rw = if self.is_write() { "set" } else { "get" };
        let queued = if self.is_queued() { " queued" } else { "" };
        write!(f, "0x{:02X} ({rw}{queued})", self.0)
    }
}

/// A view of a frame in a byte buffer.
///
/// The buffer may be longer than the frame; [`Frame::frame_len`] says how
/// much of it the frame uses.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frame<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Frame<T> {
    /// Wraps a buffer without looking at it. Getters then panic on a buffer
    /// that is too short; use [`Frame::new_checked`] for untrusted bytes.
    pub const fn new_unchecked(buffer: T) -> Frame<T> {
        Frame { buffer }
    }

    /// Wraps a buffer after [`Frame::check`]: header, len and the buffer's
    /// length. The checksum is left to the typed `parse`, or
    /// [`Frame::check_checksum`].
    pub fn new_checked(buffer: T) -> Result<Frame<T>, Error> {
        let frame = Self::new_unchecked(buffer);
        frame.check()?;
        Ok(frame)
    }

    /// Checks that the header is `AA AA`, the len byte is in range and the
    /// buffer holds the whole frame. After this no getter panics.
    pub fn check(&self) -> Result<(), Error> {
        let data = self.buffer.as_ref();
        if data.len() < HEADER_LEN {
            return Err(Error::Truncated {
                needed: HEADER_LEN,
                available: data.len(),
            });
        }
        if data[field::HEADER] != [HEADER, HEADER] {
            return Err(Error::BadHeader {
                found: [data[0], data[1]],
            });
        }
        let len = data[field::LEN];
        if !(MIN_LEN..=MAX_LEN).contains(&len) {
            return Err(Error::BadLength { len });
        }
        if data.len() < frame_len(len) {
            return Err(Error::Truncated {
                needed: frame_len(len),
                available: data.len(),
            });
        }
        Ok(())
    }

    /// Checks the checksum byte against the payload.
    pub fn check_checksum(&self) -> Result<(), Error> {
        let (expected, found) = (self.expected_checksum(), self.checksum());
        if expected == found {
            Ok(())
        } else {
            Err(Error::BadChecksum { expected, found })
        }
    }

    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// The len byte: ID + ctrl + params.
    pub fn length(&self) -> u8 {
        self.buffer.as_ref()[field::LEN]
    }

    /// The whole frame's length in bytes, header to checksum.
    pub fn frame_len(&self) -> usize {
        frame_len(self.length())
    }

    pub fn id(&self) -> u8 {
        self.buffer.as_ref()[field::ID]
    }

    pub fn ctrl(&self) -> Ctrl {
        Ctrl(self.buffer.as_ref()[field::CTRL])
    }

    pub fn params(&self) -> &[u8] {
        &self.buffer.as_ref()[field::params(self.length())]
    }

    pub fn checksum(&self) -> u8 {
        self.buffer.as_ref()[field::checksum(self.length())]
    }

    /// The checksum the payload calls for.
    pub fn expected_checksum(&self) -> u8 {
        checksum(&self.buffer.as_ref()[field::payload(self.length())])
    }

    /// The frame's bytes, without anything after the checksum.
    pub fn as_bytes(&self) -> &[u8] {
        &self.buffer.as_ref()[..self.frame_len()]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Frame<T> {
    pub fn set_header(&mut self) {
        self.buffer.as_mut()[field::HEADER].copy_from_slice(&[HEADER, HEADER]);
    }

    pub fn set_length(&mut self, len: u8) {
        self.buffer.as_mut()[field::LEN] = len;
    }

    pub fn set_id(&mut self, id: u8) {
        self.buffer.as_mut()[field::ID] = id;
    }

    pub fn set_ctrl(&mut self, ctrl: Ctrl) {
        self.buffer.as_mut()[field::CTRL] = ctrl.0;
    }

    pub fn params_mut(&mut self) -> &mut [u8] {
        let range = field::params(self.length());
        &mut self.buffer.as_mut()[range]
    }

    pub fn set_checksum(&mut self, value: u8) {
        let at = field::checksum(self.length());
        self.buffer.as_mut()[at] = value;
    }

    /// Computes the checksum over the payload and writes it.
    pub fn fill_checksum(&mut self) {
        let value = self.expected_checksum();
        self.set_checksum(value);
    }
}

/// Writes a whole frame: header, len, ID, ctrl, the params that `write`
/// puts into the `params_len`-byte field, and the checksum. Shared by the
/// typed requests and replies.
pub(crate) fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(
    frame: &mut Frame<T>,
    id: u8,
    ctrl: Ctrl,
    params_len: usize,
    write: impl FnOnce(&mut [u8]),
) -> Result<(), Error> {
    let needed = HEADER_LEN + 2 + params_len + 1;
    let available = frame.buffer.as_ref().len();
    if params_len > MAX_PARAMS_LEN || available < needed {
        return Err(Error::BufferTooSmall { needed, available });
    }
    frame.set_header();
    // params_len <= MAX_PARAMS_LEN, so len <= MAX_LEN fits a u8.
    frame.set_length((params_len + 2) as u8);
    frame.set_id(id);
    frame.set_ctrl(ctrl);
    write(frame.params_mut());
    frame.fill_checksum();
    Ok(())
}

/// Emits into a fresh [`FrameBytes`] of exactly the frame's length.
pub(crate) fn encode(
    emit: impl FnOnce(&mut Frame<&mut [u8]>) -> Result<(), Error>,
    frame_len: usize,
) -> Result<FrameBytes, Error> {
    let mut bytes = FrameBytes::new();
    bytes
        .resize_default(frame_len)
        .map_err(|_| Error::BufferTooSmall {
            needed: frame_len,
            available: MAX_FRAME_LEN,
        })?;
    emit(&mut Frame::new_unchecked(&mut bytes[..]))?;
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    // SetPTPCmd MOVJ_XYZ x=200 y=0 z=50 r=0, from pydobot 1.3.2 (§7).
    static FRAME_BYTES: [u8; 23] = [
        0xAA, 0xAA, 0x13, 0x54, 0x03, 0x01, 0x00, 0x00, 0x48, 0x43, 0x00, 0x00, 0x00, 0x00, 0x00,
        0x00, 0x48, 0x42, 0x00, 0x00, 0x00, 0x00, 0x93,
    ];

    static PARAMS_BYTES: [u8; 17] = [
        0x01, 0x00, 0x00, 0x48, 0x43, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x48, 0x42, 0x00, 0x00,
        0x00, 0x00,
    ];

    #[test]
    fn test_deconstruct() {
        let frame = Frame::new_checked(&FRAME_BYTES[..]).unwrap();
        assert_eq!(frame.length(), 0x13);
        assert_eq!(frame.frame_len(), 23);
        assert_eq!(frame.id(), 84);
        assert_eq!(frame.ctrl(), Ctrl::SET_QUEUED);
        assert!(frame.ctrl().is_write() && frame.ctrl().is_queued());
        assert_eq!(frame.params(), &PARAMS_BYTES[..]);
        assert_eq!(frame.checksum(), 0x93);
        assert_eq!(frame.check_checksum(), Ok(()));
    }

    #[test]
    fn test_construct() {
        let mut bytes = [0xA5u8; 23];
        let mut frame = Frame::new_unchecked(&mut bytes[..]);
        frame.set_header();
        frame.set_length(0x13);
        frame.set_id(84);
        frame.set_ctrl(Ctrl::new(true, true));
        frame.params_mut().copy_from_slice(&PARAMS_BYTES);
        frame.fill_checksum();
        assert_eq!(frame.into_inner(), &FRAME_BYTES[..]);
    }

    #[test]
    fn test_checksum_is_twos_complement() {
        assert_eq!(checksum(&[0x0A, 0x00]), 0xF6);
        assert_eq!(checksum(&[]), 0x00);
        // pydobot's `% 255` bug gives 1 here; the right answer is 0.
        assert_eq!(checksum(&[0x00, 0x00]), 0x00);
        assert_eq!(checksum(&[0x01]), 0xFF);
    }

    #[test]
    fn test_check_errors() {
        assert_eq!(
            Frame::new_checked(&FRAME_BYTES[..2]),
            Err(Error::Truncated {
                needed: 3,
                available: 2
            })
        );
        assert_eq!(
            Frame::new_checked(&FRAME_BYTES[..22]),
            Err(Error::Truncated {
                needed: 23,
                available: 22
            })
        );
        assert_eq!(
            Frame::new_checked(&[0xAA, 0x55, 0x02][..]),
            Err(Error::BadHeader {
                found: [0xAA, 0x55]
            })
        );
        assert_eq!(
            Frame::new_checked(&[0xAA, 0xAA, 0xAA][..]),
            Err(Error::BadLength { len: 0xAA })
        );
        assert_eq!(
            Frame::new_checked(&[0xAA, 0xAA, 0x01][..]),
            Err(Error::BadLength { len: 0x01 })
        );
        let mut bad = FRAME_BYTES;
        bad[22] = 0x94;
        assert_eq!(
            Frame::new_checked(&bad[..]).unwrap().check_checksum(),
            Err(Error::BadChecksum {
                expected: 0x93,
                found: 0x94
            })
        );
    }

    #[test]
    fn test_ctrl_bits() {
        assert_eq!(Ctrl::new(false, false), Ctrl::GET);
        assert_eq!(Ctrl::new(true, false), Ctrl::SET);
        assert_eq!(Ctrl::new(true, true).bits(), 0x03);
        assert!(!Ctrl::from_bits(0x10).is_magician());
    }
}
