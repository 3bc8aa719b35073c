//! Turning what the cameras deliver into the 8-bit intensity image that the
//! perception works on. Pure functions, so they are tested here even though
//! this machine has no V4L2 device.

use crate::config::PixelFormat as Fourcc;

/// Bytes a frame of `width` x `height` occupies in `format`.
pub fn frame_bytes(format: Fourcc, width: usize, height: usize) -> usize {
    match format {
        Fourcc::Rggb | Fourcc::Grey => width * height,
        Fourcc::Yuyv => 2 * width * height,
    }
}

/// Convert one frame into `out` (`width * height` bytes of intensity).
/// `stride` is the driver's bytes per line.
///
/// Bayer RGGB becomes luminance by averaging each pixel's 2 x 2 cell
/// (R + 2G + B) / 4: it keeps full resolution for the matcher's window
/// and needs no colour, which the method never uses.
pub fn to_mono(
    format: Fourcc,
    src: &[u8],
    stride: usize,
    width: usize,
    height: usize,
    out: &mut [u8],
) {
    for y in 0..height {
        let row = &src[y * stride..];
        let dst = &mut out[y * width..(y + 1) * width];
        match format {
            Fourcc::Grey => dst.copy_from_slice(&row[..width]),
            Fourcc::Yuyv => {
                for (x, d) in dst.iter_mut().enumerate() {
                    *d = row[2 * x];
                }
            }
            Fourcc::Rggb => {
                // The 2 x 2 cell whose top-left is even; the last odd row
                // or column reuses its neighbour.
                let y0 = y & !1;
                let y1 = (y0 + 1).min(height - 1);
                let (r0, r1) = (&src[y0 * stride..], &src[y1 * stride..]);
                for (x, d) in dst.iter_mut().enumerate() {
                    let x0 = x & !1;
                    let x1 = (x0 + 1).min(width - 1);
                    let sum = u16::from(r0[x0])
                        + u16::from(r0[x1])
                        + u16::from(r1[x0])
                        + u16::from(r1[x1]);
                    *d = (sum / 4) as u8;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grey_copies_rows_and_drops_the_stride_padding() {
        let src = [1, 2, 9, 3, 4, 9];
        let mut out = [0; 4];
        to_mono(Fourcc::Grey, &src, 3, 2, 2, &mut out);
        assert_eq!(out, [1, 2, 3, 4]);
    }

    #[test]
    fn yuyv_keeps_the_luma() {
        let src = [10, 128, 20, 130, 30, 128, 40, 130];
        let mut out = [0; 4];
        to_mono(Fourcc::Yuyv, &src, 8, 4, 1, &mut out);
        assert_eq!(out, [10, 20, 30, 40]);
    }

    #[test]
    fn bayer_averages_each_cell() {
        // R G / G B with R=200, G=100, B=0: luminance (200+100+100+0)/4.
        let src = [200, 100, 100, 0];
        let mut out = [0; 4];
        to_mono(Fourcc::Rggb, &src, 2, 2, 2, &mut out);
        assert_eq!(out, [100; 4]);
        assert_eq!(frame_bytes(Fourcc::Yuyv, 4, 2), 16);
    }
}
