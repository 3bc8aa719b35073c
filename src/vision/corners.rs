//! Harris corners (method.md A.6), computed exactly as OpenCV's
//! `cornerHarris(src, blockSize, ksize, k)` does for an 8-bit image with the
//! default border (`BORDER_REFLECT_101`), so that the reference's thresholds
//! carry over. OpenCV's recipe (imgproc/src/corner.cpp, checked against
//! OpenCV itself by `harris_matches_opencv_*` below):
//!
//! 1. Sobel derivatives `Dx`, `Dy` of aperture `ksize`, scaled by
//!    `1 / (2^(ksize - 1) * blockSize * 255)`;
//! 2. per pixel `(Dx^2, Dx Dy, Dy^2)`, each summed (not averaged) over a
//!    `blockSize x blockSize` box whose anchor is `blockSize / 2`: for block
//!    size 4 the box covers offsets -2..=+1 in x and in y;
//! 3. `R = det(M) - k trace(M)^2`.
//!
//! Both filters extrapolate the border by reflection without repeating the
//! edge pixel (`gfedcb|abcdefgh|gfedcba`).

use super::instance::Instance;

/// Harris parameters; the defaults are the reference's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HarrisParams {
    pub block_size: usize,
    /// Sobel aperture: 1, 3, 5 or 7.
    pub ksize: usize,
    pub k: f32,
    /// Candidates are the pixels whose response exceeds this fraction of the
    /// image's maximum response (the usual `dst > 0.01 * dst.max()`).
    pub rel_threshold: f32,
}

impl Default for HarrisParams {
    fn default() -> Self {
        Self {
            block_size: 4,
            ksize: 3,
            k: 0.04,
            rel_threshold: 0.01,
        }
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CornerError {
    #[error("Harris ksize {0} is not supported (use 1, 3, 5 or 7)")]
    Ksize(usize),
    #[error("Harris block_size must be at least 1")]
    BlockSize,
    #[error("grey image is {len} bytes, expected {width} x {height}")]
    ImageSize {
        width: usize,
        height: usize,
        len: usize,
    },
}

/// A borrowed 8-bit grey image, row-major, no padding.
#[derive(Debug, Clone, Copy)]
pub struct GrayView<'a> {
    width: usize,
    height: usize,
    data: &'a [u8],
}

impl<'a> GrayView<'a> {
    pub fn new(width: usize, height: usize, data: &'a [u8]) -> Result<Self, CornerError> {
        if data.len() != width * height || width == 0 || height == 0 {
            return Err(CornerError::ImageSize {
                width,
                height,
                len: data.len(),
            });
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    pub fn data(&self) -> &'a [u8] {
        self.data
    }
}

/// A corner candidate pixel.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Corner {
    pub x: u32,
    pub y: u32,
    pub response: f32,
}

/// BORDER_REFLECT_101 index into `0..n`.
fn reflect101(i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    let period = 2 * (n - 1);
    let i = i.rem_euclid(period);
    (if i < n { i } else { period - i }) as usize
}

/// OpenCV's Sobel kernels for first derivatives: `(smooth, derivative)`.
/// ksize 1 means no smoothing and a central difference.
fn sobel_kernels(ksize: usize) -> Result<(Vec<i32>, Vec<i32>), CornerError> {
    let binomial = |order: usize| {
        let mut row = vec![1i32];
        for _ in 0..order {
            let mut next = vec![1i32; row.len() + 1];
            for i in 1..row.len() {
                next[i] = row[i - 1] + row[i];
            }
            row = next;
        }
        row
    };
    match ksize {
        1 => Ok((vec![1], vec![-1, 0, 1])),
        3 | 5 | 7 => {
            let base = binomial(ksize - 3);
            let mut deriv = vec![0i32; ksize];
            for (i, b) in base.iter().enumerate() {
                deriv[i] -= b;
                deriv[i + 2] += b;
            }
            Ok((binomial(ksize - 1), deriv))
        }
        other => Err(CornerError::Ksize(other)),
    }
}

/// The Harris detector with its working buffers, reused from frame to frame.
/// Each filter runs tap by tap over whole rows (slices), which the compiler
/// vectorises; rows are padded by reflection so that no pixel loop reflects.
#[derive(Debug)]
pub struct Harris {
    params: HarrisParams,
    smooth: Vec<i32>,
    deriv: Vec<i32>,
    scale: f32,
    /// Border margin of the padded rows: the widest filter reach.
    pad: usize,
    /// Reflect-101 source row of row `y - pad`.
    rows: Vec<usize>,
    /// One padded row of column-filtered values (smoothed for Dx,
    /// differentiated for Dy), and the derivatives of the row.
    col_smooth: Vec<i32>,
    col_deriv: Vec<i32>,
    dx: Vec<i32>,
    dy: Vec<i32>,
    /// `Dx^2`, `Dx Dy`, `Dy^2` planes, box-summed in place.
    planes: [Vec<f32>; 3],
    /// One padded row, and the horizontal box sums.
    padded: Vec<f32>,
    row_sum: [Vec<f32>; 3],
    response: Vec<f32>,
    width: usize,
}

/// Fill `row[..pad]` and `row[pad + n..]` by reflect-101 of `row[pad..pad + n]`.
fn reflect_ends<T: Copy>(row: &mut [T], pad: usize, n: usize) {
    for k in 0..pad {
        row[pad - 1 - k] = row[pad + reflect101(-1 - k as isize, n)];
        row[pad + n + k] = row[pad + reflect101((n + k) as isize, n)];
    }
}

impl Harris {
    pub fn new(params: HarrisParams) -> Result<Self, CornerError> {
        if params.block_size == 0 {
            return Err(CornerError::BlockSize);
        }
        let (smooth, deriv) = sobel_kernels(params.ksize)?;
        let scale =
            1.0 / (f64::from(1u32 << (params.ksize - 1)) * params.block_size as f64 * 255.0);
        Ok(Self {
            pad: params.block_size.max(params.ksize),
            params,
            smooth,
            deriv,
            scale: scale as f32,
            rows: Vec::new(),
            col_smooth: Vec::new(),
            col_deriv: Vec::new(),
            dx: Vec::new(),
            dy: Vec::new(),
            planes: Default::default(),
            padded: Vec::new(),
            row_sum: Default::default(),
            response: Vec::new(),
            width: 0,
        })
    }

    pub fn params(&self) -> &HarrisParams {
        &self.params
    }

    /// Compute the response image (row-major, same size as `img`).
    pub fn response(&mut self, img: GrayView<'_>) -> &[f32] {
        let (w, h, pad) = (img.width, img.height, self.pad);
        self.width = w;
        self.rows.clear();
        self.rows
            .extend((0..h + 2 * pad).map(|j| reflect101(j as isize - pad as isize, h)));
        for buf in [&mut self.col_smooth, &mut self.col_deriv] {
            buf.resize(w + 2 * pad, 0);
        }
        for buf in [&mut self.dx, &mut self.dy] {
            buf.resize(w, 0);
        }
        for plane in &mut self.planes {
            plane.resize(w * h, 0.0);
        }
        let (ks, kd) = (&self.smooth, &self.deriv);
        let (rs, rd) = (ks.len() / 2, kd.len() / 2);
        for y in 0..h {
            // Column pass over whole rows: vertical smoothing (for Dx) and
            // vertical derivative (for Dy).
            for (out, kernel, reach) in [
                (&mut self.col_smooth, ks, rs),
                (&mut self.col_deriv, kd, rd),
            ] {
                let out = &mut out[pad..pad + w];
                out.fill(0);
                for (&c, &r) in kernel.iter().zip(&self.rows[y + pad - reach..]) {
                    for (o, &p) in out.iter_mut().zip(&img.data[r * w..(r + 1) * w]) {
                        *o += c * i32::from(p);
                    }
                }
            }
            reflect_ends(&mut self.col_smooth, pad, w);
            reflect_ends(&mut self.col_deriv, pad, w);
            // Row pass: horizontal derivative for Dx, smoothing for Dy.
            for (out, src, kernel, reach) in [
                (&mut self.dx, &self.col_smooth, kd, rd),
                (&mut self.dy, &self.col_deriv, ks, rs),
            ] {
                out.fill(0);
                for (j, &c) in kernel.iter().enumerate() {
                    let start = pad - reach + j;
                    for (o, &p) in out.iter_mut().zip(&src[start..start + w]) {
                        *o += c * p;
                    }
                }
            }
            let [a, b, c] = &mut self.planes;
            let row = y * w..(y + 1) * w;
            let it = a[row.clone()]
                .iter_mut()
                .zip(&mut b[row.clone()])
                .zip(&mut c[row]);
            for (((a, b), c), (&dx, &dy)) in it.zip(self.dx.iter().zip(&self.dy)) {
                let (dx, dy) = (dx as f32 * self.scale, dy as f32 * self.scale);
                (*a, *b, *c) = (dx * dx, dx * dy, dy * dy);
            }
        }
        self.box_sum(w, h);
        let k = self.params.k;
        let [a, b, c] = &self.planes;
        self.response.clear();
        self.response
            .extend(a.iter().zip(b).zip(c).map(|((&a, &b), &c)| {
                let trace = a + c;
                a * c - b * b - k * trace * trace
            }));
        &self.response
    }

    /// Unnormalised box sum of each plane over the block, anchor
    /// `block / 2`, reflect-101 border; in place.
    fn box_sum(&mut self, w: usize, h: usize) {
        let (block, pad) = (self.params.block_size, self.pad);
        let start = pad - block / 2;
        self.padded.resize(w + 2 * pad, 0.0);
        for (plane, sums) in self.planes.iter_mut().zip(&mut self.row_sum) {
            sums.resize(w * h, 0.0);
            for y in 0..h {
                self.padded[pad..pad + w].copy_from_slice(&plane[y * w..(y + 1) * w]);
                reflect_ends(&mut self.padded, pad, w);
                let out = &mut sums[y * w..(y + 1) * w];
                out.fill(0.0);
                for j in 0..block {
                    for (o, &p) in out.iter_mut().zip(&self.padded[start + j..start + j + w]) {
                        *o += p;
                    }
                }
            }
            for y in 0..h {
                let out = &mut plane[y * w..(y + 1) * w];
                out.fill(0.0);
                for &r in &self.rows[y + start..y + start + block] {
                    for (o, &p) in out.iter_mut().zip(&sums[r * w..(r + 1) * w]) {
                        *o += p;
                    }
                }
            }
        }
    }

    /// The pixels of the last response above `rel_threshold` times its
    /// maximum, row by row, into `out` (cleared first). None when the
    /// maximum is not positive (a flat image).
    pub fn candidates(&self, out: &mut Vec<Corner>) {
        out.clear();
        let max = self.response.iter().copied().fold(f32::MIN, f32::max);
        if max <= 0.0 {
            return;
        }
        let threshold = self.params.rel_threshold * max;
        for (i, &r) in self.response.iter().enumerate() {
            if r > threshold {
                let (x, y) = ((i % self.width) as u32, (i / self.width) as u32);
                out.push(Corner { x, y, response: r });
            }
        }
    }
}

/// Sort corner candidates to the instances whose mask contains them:
/// `out[i]` gets the corners of `instances[i]`. A candidate outside every
/// mask is dropped; one inside overlapping masks goes to the first. The
/// inner vectors are reused.
pub fn assign_to_instances(corners: &[Corner], instances: &[Instance], out: &mut Vec<Vec<Corner>>) {
    out.resize_with(instances.len(), Vec::new);
    out.iter_mut().for_each(Vec::clear);
    for c in corners {
        let owner = instances
            .iter()
            .position(|inst| inst.bbox.contains(c.x, c.y) && inst.mask.contains(c.x, c.y));
        if let Some(i) = owner {
            out[i].push(*c);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::instance::{BBox, CubeClass, Mask};

    const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/harris");

    fn fixture_image() -> (usize, usize, Vec<u8>) {
        let img = image::open(format!("{FIXTURE}/square_48x40.png"))
            .expect("fixture image (run tools/harris_fixture.py)")
            .to_luma8();
        (img.width() as usize, img.height() as usize, img.into_raw())
    }

    fn fixture_response(name: &str) -> Vec<f32> {
        let bytes = std::fs::read(format!("{FIXTURE}/{name}")).expect("fixture response");
        bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    }

    /// Largest |ours - OpenCV| over the largest |OpenCV|.
    fn parity(params: HarrisParams, name: &str) -> f32 {
        let (w, h, data) = fixture_image();
        let want = fixture_response(name);
        assert_eq!(want.len(), w * h);
        let mut harris = Harris::new(params).unwrap();
        let got = harris.response(GrayView::new(w, h, &data).unwrap());
        let max = want.iter().fold(0f32, |m, v| m.max(v.abs()));
        let err = got
            .iter()
            .zip(&want)
            .fold(0f32, |m, (g, w)| m.max((g - w).abs()));
        err / max
    }

    #[test]
    fn harris_matches_opencv_block4_ksize3() {
        let rel = parity(HarrisParams::default(), "harris_b4_k3.f32");
        println!("max |ours - OpenCV| / max |OpenCV| = {rel:e}");
        assert!(rel < 1e-5, "max relative error {rel:e}");
    }

    #[test]
    fn harris_matches_opencv_block3_ksize5() {
        let params = HarrisParams {
            block_size: 3,
            ksize: 5,
            k: 0.06,
            ..HarrisParams::default()
        };
        let rel = parity(params, "harris_b3_k5.f32");
        println!("max |ours - OpenCV| / max |OpenCV| = {rel:e}");
        assert!(rel < 1e-5, "max relative error {rel:e}");
    }

    #[test]
    fn reflect_101_border() {
        let idx: Vec<usize> = (-3..8).map(|i| reflect101(i, 5)).collect();
        assert_eq!(idx, [3, 2, 1, 0, 1, 2, 3, 4, 3, 2, 1]);
        assert_eq!(reflect101(-2, 1), 0);
    }

    #[test]
    fn sobel_kernels_are_opencvs() {
        assert_eq!(sobel_kernels(3).unwrap(), (vec![1, 2, 1], vec![-1, 0, 1]));
        assert_eq!(
            sobel_kernels(5).unwrap(),
            (vec![1, 4, 6, 4, 1], vec![-1, -2, 0, 2, 1])
        );
        assert_eq!(sobel_kernels(7).unwrap().1, vec![-1, -4, -5, 0, 5, 4, 1]);
        assert_eq!(sobel_kernels(4), Err(CornerError::Ksize(4)));
    }

    #[test]
    fn candidates_outside_instances_are_dropped() {
        let (w, h, data) = fixture_image();
        let mut harris = Harris::new(HarrisParams::default()).unwrap();
        harris.response(GrayView::new(w, h, &data).unwrap());
        let mut cands = Vec::new();
        harris.candidates(&mut cands);
        assert!(!cands.is_empty());
        // The big square's mask: everything bright.
        let bbox = BBox {
            x0: 0,
            y0: 8,
            x1: 40,
            y1: 40,
        };
        let inst = Instance {
            id: 0,
            class: CubeClass::Edge10,
            score: 1.0,
            bbox,
            mask: Mask::from_fn(bbox, |x, y| data[y as usize * w + x as usize] > 125),
        };
        let mut out = Vec::new();
        assign_to_instances(&cands, std::slice::from_ref(&inst), &mut out);
        assert_eq!(out.len(), 1);
        assert!(!out[0].is_empty() && out[0].len() < cands.len());
        assert!(out[0].iter().all(|c| inst.mask.contains(c.x, c.y)));
    }
}
