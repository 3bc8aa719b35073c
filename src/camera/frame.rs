//! The stereo pair as it travels over iceoryx2 ("pickcell/stereo"): one
//! fixed-size, self-contained sample, published by the camera service and by
//! the twin alike, so the controller cannot tell them apart.

use iceoryx2::prelude::ZeroCopySend;

/// The largest image a frame holds: the cameras' full 1280 x 1024.
pub const MAX_WIDTH: usize = 1280;
pub const MAX_HEIGHT: usize = 1024;
pub const MAX_IMAGE_BYTES: usize = MAX_WIDTH * MAX_HEIGHT;

/// How the image bytes are to be read (the header stores it as a u32).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum PixelFormat {
    /// 8-bit intensity, one byte per pixel (the cameras' Y800; the twin's).
    Mono8 = 1,
    /// 8-bit raw Bayer mosaic, RGGB, one byte per pixel.
    BayerRggb8 = 2,
}

impl PixelFormat {
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            1 => Some(PixelFormat::Mono8),
            2 => Some(PixelFormat::BayerRggb8),
            _ => None,
        }
    }
}

/// What the controller needs to know about a pair besides its pixels.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct FrameHeader {
    /// Counts pairs from 1 per publisher; a gap means pairs were dropped.
    pub sequence: u64,
    /// Capture times of the two images, ns since the UNIX epoch.
    pub left_timestamp_ns: u64,
    pub right_timestamp_ns: u64,
    /// Size of both images, pixels; at most [`MAX_WIDTH`] x [`MAX_HEIGHT`].
    pub width: u32,
    pub height: u32,
    /// A [`PixelFormat`] as u32.
    pub pixel_format: u32,
    /// Exposure time, microseconds.
    pub exposure_us: u32,
}

/// One stereo pair: the header, then both images, row-major, each
/// `width * height` bytes at the start of its array.
#[derive(ZeroCopySend)]
#[repr(C)]
pub struct StereoFrame {
    pub header: FrameHeader,
    pub left: [u8; MAX_IMAGE_BYTES],
    pub right: [u8; MAX_IMAGE_BYTES],
}

impl StereoFrame {
    fn image_len(&self) -> usize {
        (self.header.width as usize * self.header.height as usize).min(MAX_IMAGE_BYTES)
    }

    pub fn left_image(&self) -> &[u8] {
        &self.left[..self.image_len()]
    }

    pub fn right_image(&self) -> &[u8] {
        &self.right[..self.image_len()]
    }

    /// Both images of the size in the header, for writing in place.
    pub fn images_mut(&mut self) -> (&mut [u8], &mut [u8]) {
        let n = self.image_len();
        (&mut self.left[..n], &mut self.right[..n])
    }
}

// The pixels are no use in a debug print.
impl std::fmt::Debug for StereoFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StereoFrame")
            .field("header", &self.header)
            .finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_images_follow_the_header_size() {
        let mut frame: Box<StereoFrame> = unsafe { Box::new_zeroed().assume_init() };
        frame.header.width = 4;
        frame.header.height = 2;
        let (l, r) = frame.images_mut();
        l.fill(7);
        r[0] = 9;
        assert_eq!(frame.left_image(), &[7; 8]);
        assert_eq!(frame.right_image()[0], 9);
        assert!(format!("{frame:?}").contains("width: 4"));
        assert_eq!(PixelFormat::from_u32(frame.header.pixel_format), None);
        assert_eq!(PixelFormat::from_u32(1), Some(PixelFormat::Mono8));
    }
}
