//! Matching a pair at half resolution and writing the disparity back at
//! full size.
//!
//! Why: at the default rig (1280 x 1024, a 113 px band) full-resolution SGM
//! costs about 190 ms of CPU per frame, far over the cycle budget, while a
//! 2 x 2 box-filtered pair matches in about 30 ms with a depth error of the
//! same order (docs/stereo.md, round 3). A top face of a 5 mm cube is still
//! about 30 x 30 px at half size, and fusion takes a mode over it.
//!
//! The pair is averaged 2 x 2 (rounded), the band and the ROI are halved
//! (rounded outwards), and each full-size pixel takes the disparity of the
//! half-size pixel it lies in, doubled: 1/8 px steps in full-size pixels,
//! still in the 1/16 px unit of the output.

use super::{Band, Roi, INVALID_DISPARITY};

/// The half-size images and disparity, allocated once.
pub(crate) struct HalfScale {
    /// Full size.
    width: usize,
    height: usize,
    left: Vec<u8>,
    right: Vec<u8>,
    pub(crate) disparity: Vec<u16>,
}

impl HalfScale {
    pub(crate) fn new(width: usize, height: usize) -> HalfScale {
        let n = (width / 2) * (height / 2);
        HalfScale {
            width,
            height,
            left: vec![0; n],
            right: vec![0; n],
            disparity: vec![INVALID_DISPARITY; n],
        }
    }

    pub(crate) fn full_size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The matched size.
    pub(crate) fn size(&self) -> (usize, usize) {
        (self.width / 2, self.height / 2)
    }

    pub(crate) fn band(band: Band) -> Band {
        Band {
            dmin: band.dmin / 2,
            dmax: band.dmax.div_ceil(2),
        }
    }

    pub(crate) fn roi(roi: Roi) -> Roi {
        Roi {
            x0: roi.x0 / 2,
            y0: roi.y0 / 2,
            x1: roi.x1.div_ceil(2),
            y1: roi.y1.div_ceil(2),
        }
    }

    /// Average each image 2 x 2 into the half-size buffers; returns them.
    pub(crate) fn shrink(&mut self, left: &[u8], right: &[u8]) -> (&[u8], &[u8], &mut [u16]) {
        let (w, hw) = (self.width, self.width / 2);
        for (full, half) in [(left, &mut self.left), (right, &mut self.right)] {
            for (y, row) in half.chunks_exact_mut(hw).enumerate() {
                let (a, b) = (&full[2 * y * w..][..w], &full[(2 * y + 1) * w..][..w]);
                for (x, out) in row.iter_mut().enumerate() {
                    let sum = u16::from(a[2 * x])
                        + u16::from(a[2 * x + 1])
                        + u16::from(b[2 * x])
                        + u16::from(b[2 * x + 1]);
                    *out = ((sum + 2) / 4) as u8;
                }
            }
        }
        (&self.left, &self.right, &mut self.disparity)
    }

    /// Write the half-size disparity into `out` at full size.
    pub(crate) fn expand(&self, out: &mut [u16]) {
        let (w, (hw, hh)) = (self.width, self.size());
        for (y, row) in out.chunks_exact_mut(w).enumerate() {
            let src = (y / 2 < hh).then(|| &self.disparity[(y / 2) * hw..][..hw]);
            for (x, d) in row.iter_mut().enumerate() {
                *d = match src.and_then(|s| s.get(x / 2)) {
                    None | Some(&INVALID_DISPARITY) => INVALID_DISPARITY,
                    Some(&v) => v.saturating_mul(2).min(INVALID_DISPARITY - 1),
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shrink_averages_and_expand_doubles() {
        let (w, h) = (5, 3);
        let left: Vec<u8> = (0..15).map(|i| i * 10).collect();
        let mut half = HalfScale::new(w, h);
        assert_eq!(half.size(), (2, 1));
        let (l, _, disp) = half.shrink(&left, &left);
        // (0 + 10 + 50 + 60 + 2) / 4, (20 + 30 + 70 + 80 + 2) / 4
        assert_eq!(l, &[30, 50]);
        disp.copy_from_slice(&[100, INVALID_DISPARITY]);
        let mut out = vec![0; w * h];
        half.expand(&mut out);
        let i = INVALID_DISPARITY;
        assert_eq!(out, [200, 200, i, i, i, 200, 200, i, i, i, i, i, i, i, i]);
    }

    #[test]
    fn band_and_roi_round_outwards() {
        let b = HalfScale::band(Band { dmin: 9, dmax: 121 });
        assert_eq!((b.dmin, b.dmax), (4, 61));
        let r = HalfScale::roi(Roi {
            x0: 121,
            y0: 55,
            x1: 1185,
            y1: 967,
        });
        assert_eq!((r.x0, r.y0, r.x1, r.y1), (60, 27, 593, 484));
    }
}
