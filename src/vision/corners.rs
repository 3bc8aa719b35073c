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

use super::instance::{BBox, Instance};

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

/// A half-open rectangle of image pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Rect {
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
}

/// The Harris detector with its working buffers, sized for the frame on its
/// first frame and reused. The response is computed over rectangles of the
/// frame: each filter stage works on the part of the previous stage's
/// output that the rectangle needs, indexed in image coordinates with
/// reflect-101 at the image border, so that a pixel's response is the same
/// bits whichever rectangle it is computed in. Each filter runs tap by tap
/// over whole rows (slices), which the compiler vectorises; rows are padded
/// by reflection so that no pixel loop reflects.
#[derive(Debug)]
pub struct Harris {
    params: HarrisParams,
    smooth: Vec<i32>,
    deriv: Vec<i32>,
    scale: f32,
    /// Reach of the widest Sobel kernel.
    reach: usize,
    /// One row of column-filtered values (smoothed for Dx, differentiated
    /// for Dy), the same padded by reflection, and the derivatives.
    col_smooth: Vec<i32>,
    col_deriv: Vec<i32>,
    pad_smooth: Vec<i32>,
    pad_deriv: Vec<i32>,
    dx: Vec<i32>,
    dy: Vec<i32>,
    /// `Dx^2`, `Dx Dy`, `Dy^2` over the rectangle's support, then their
    /// horizontal box sums.
    planes: [Vec<f32>; 3],
    padded: Vec<f32>,
    row_sum: [Vec<f32>; 3],
    /// One row of the vertical box sums.
    col_sum: [Vec<f32>; 3],
    /// Full-frame response; valid inside `rects`.
    response: Vec<f32>,
    /// The rectangles of the last response, sorted by `x0`.
    rects: Vec<Rect>,
    width: usize,
    height: usize,
}

/// `min..max + 1` of `reflect101(i, n)` over `lo..hi` (non-empty).
fn reflected_hull(lo: isize, hi: isize, n: usize) -> (usize, usize) {
    if lo >= 0 && hi <= n as isize {
        return (lo as usize, hi as usize);
    }
    (lo..hi).fold((usize::MAX, 0), |(a, b), i| {
        let r = reflect101(i, n);
        (a.min(r), b.max(r + 1))
    })
}

/// `dst[i] = src[reflect101(lo + i, n) - base]`: the in-range middle as one
/// copy, the reflected ends element by element.
fn gather_reflect<T: Copy>(dst: &mut [T], src: &[T], lo: isize, base: usize, n: usize) {
    let hi = lo + dst.len() as isize;
    let (m0, m1) = (lo.clamp(0, n as isize), hi.clamp(0, n as isize));
    let (d0, d1) = ((m0 - lo) as usize, (m1 - lo) as usize);
    if d1 > d0 {
        dst[d0..d1].copy_from_slice(&src[m0 as usize - base..m1 as usize - base]);
    }
    for (i, d) in dst.iter_mut().enumerate() {
        if i < d0 || i >= d1.max(d0) {
            *d = src[reflect101(lo + i as isize, n) - base];
        }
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
            reach: smooth.len().max(deriv.len()) / 2,
            params,
            smooth,
            deriv,
            scale: scale as f32,
            col_smooth: Vec::new(),
            col_deriv: Vec::new(),
            pad_smooth: Vec::new(),
            pad_deriv: Vec::new(),
            dx: Vec::new(),
            dy: Vec::new(),
            planes: Default::default(),
            padded: Vec::new(),
            row_sum: Default::default(),
            col_sum: Default::default(),
            response: Vec::new(),
            rects: Vec::with_capacity(256),
            width: 0,
            height: 0,
        })
    }

    pub fn params(&self) -> &HarrisParams {
        &self.params
    }

    /// Size every buffer for a `w x h` frame (allocates only when the frame
    /// size changes). The response functions call it; calling it ahead, at
    /// start-up, keeps the first frame from paying for several full-frame
    /// buffers.
    pub fn size_for(&mut self, w: usize, h: usize) {
        if (self.width, self.height) == (w, h) {
            return;
        }
        (self.width, self.height) = (w, h);
        let (reach, block) = (self.reach, self.params.block_size);
        for buf in [&mut self.col_smooth, &mut self.col_deriv] {
            buf.resize(w, 0);
        }
        for buf in [&mut self.pad_smooth, &mut self.pad_deriv] {
            buf.resize(w + 2 * reach, 0);
        }
        for buf in [&mut self.dx, &mut self.dy] {
            buf.resize(w, 0);
        }
        for buf in self.planes.iter_mut().chain(&mut self.row_sum) {
            buf.resize(w * h, 0.0);
        }
        for buf in &mut self.col_sum {
            buf.resize(w, 0.0);
        }
        self.padded.resize(w + block, 0.0);
        self.response.resize(w * h, 0.0);
    }

    /// Compute the response image (row-major, same size as `img`).
    pub fn response(&mut self, img: GrayView<'_>) -> &[f32] {
        self.size_for(img.width, img.height);
        self.rects.clear();
        let whole = Rect {
            x0: 0,
            y0: 0,
            x1: img.width,
            y1: img.height,
        };
        self.rects.push(whole);
        self.response_rect(img, whole);
        &self.response
    }

    /// Compute the response inside `boxes` only (clipped to the image), as
    /// [`Harris::response`] computes it there, bit for bit; the image
    /// border is handled as there. [`Harris::candidates`] then looks
    /// inside the boxes only.
    pub fn response_in(&mut self, img: GrayView<'_>, boxes: impl IntoIterator<Item = BBox>) {
        self.size_for(img.width, img.height);
        self.rects.clear();
        for b in boxes {
            let rect = Rect {
                x0: (b.x0 as usize).min(img.width),
                y0: (b.y0 as usize).min(img.height),
                x1: (b.x1 as usize).min(img.width),
                y1: (b.y1 as usize).min(img.height),
            };
            if rect.x0 < rect.x1 && rect.y0 < rect.y1 {
                self.rects.push(rect);
                self.response_rect(img, rect);
            }
        }
        self.rects.sort_unstable_by_key(|r| r.x0);
    }

    /// The response inside `out` (into `self.response`).
    fn response_rect(&mut self, img: GrayView<'_>, out: Rect) {
        let (w, h) = (img.width, img.height);
        let block = self.params.block_size;
        // The box covers offsets -before..=after around its pixel.
        let before = block / 2;
        let after = block - 1 - before;
        let reach = self.reach;
        let (ox0, oy0) = (out.x0 as isize, out.y0 as isize);
        let (ox1, oy1) = (out.x1 as isize, out.y1 as isize);
        let (b, a) = (before as isize, after as isize);
        // The planes' pixels that the box sums read, and the columns the
        // row filters read.
        let (px0, px1) = reflected_hull(ox0 - b, ox1 + a, w);
        let (py0, py1) = reflected_hull(oy0 - b, oy1 + a, h);
        let r = reach as isize;
        let (cx0, cx1) = reflected_hull(px0 as isize - r, px1 as isize + r, w);
        let (pw, cw) = (px1 - px0, cx1 - cx0);
        let (ks, kd) = (&self.smooth, &self.deriv);
        let (rs, rd) = (ks.len() / 2, kd.len() / 2);
        for y in py0..py1 {
            // Column pass: vertical smoothing (for Dx) and vertical
            // derivative (for Dy).
            for (col, kernel, kr) in [
                (&mut self.col_smooth, ks, rs),
                (&mut self.col_deriv, kd, rd),
            ] {
                let col = &mut col[..cw];
                col.fill(0);
                for (j, &c) in kernel.iter().enumerate() {
                    let row = reflect101((y + j) as isize - kr as isize, h) * w;
                    for (o, &p) in col.iter_mut().zip(&img.data[row + cx0..row + cx1]) {
                        *o += c * i32::from(p);
                    }
                }
            }
            let n = pw + 2 * reach;
            let lo = px0 as isize - r;
            gather_reflect(&mut self.pad_smooth[..n], &self.col_smooth, lo, cx0, w);
            gather_reflect(&mut self.pad_deriv[..n], &self.col_deriv, lo, cx0, w);
            // Row pass: horizontal derivative for Dx, smoothing for Dy.
            for (d, src, kernel, kr) in [
                (&mut self.dx, &self.pad_smooth, kd, rd),
                (&mut self.dy, &self.pad_deriv, ks, rs),
            ] {
                let d = &mut d[..pw];
                d.fill(0);
                for (j, &c) in kernel.iter().enumerate() {
                    let start = reach - kr + j;
                    for (o, &p) in d.iter_mut().zip(&src[start..start + pw]) {
                        *o += c * p;
                    }
                }
            }
            let [pa, pb, pc] = &mut self.planes;
            let row = (y - py0) * pw..(y - py0 + 1) * pw;
            let it = pa[row.clone()]
                .iter_mut()
                .zip(&mut pb[row.clone()])
                .zip(&mut pc[row]);
            for (((pa, pb), pc), (&dx, &dy)) in it.zip(self.dx.iter().zip(&self.dy)) {
                let (dx, dy) = (dx as f32 * self.scale, dy as f32 * self.scale);
                (*pa, *pb, *pc) = (dx * dx, dx * dy, dy * dy);
            }
        }
        // Unnormalised box sums, anchor `block / 2`, reflect-101 border:
        // horizontal over the planes' rows, then vertical.
        let ow = out.x1 - out.x0;
        for (plane, sums) in self.planes.iter().zip(&mut self.row_sum) {
            for y in 0..py1 - py0 {
                let padded = &mut self.padded[..ow + block - 1];
                gather_reflect(padded, &plane[y * pw..(y + 1) * pw], ox0 - b, px0, w);
                let o = &mut sums[y * ow..(y + 1) * ow];
                o.fill(0.0);
                for j in 0..block {
                    for (o, &p) in o.iter_mut().zip(&padded[j..j + ow]) {
                        *o += p;
                    }
                }
            }
        }
        let k = self.params.k;
        for y in out.y0..out.y1 {
            for (sum, rows) in self.col_sum.iter_mut().zip(&self.row_sum) {
                let sum = &mut sum[..ow];
                sum.fill(0.0);
                for j in 0..block {
                    let r = reflect101((y + j) as isize - b, h) - py0;
                    for (o, &p) in sum.iter_mut().zip(&rows[r * ow..(r + 1) * ow]) {
                        *o += p;
                    }
                }
            }
            let [sa, sb, sc] = &self.col_sum;
            let dst = &mut self.response[y * w + out.x0..y * w + out.x1];
            for (d, ((&a, &b), &c)) in dst.iter_mut().zip(sa.iter().zip(sb).zip(sc)) {
                let trace = a + c;
                *d = a * c - b * b - k * trace * trace;
            }
        }
    }

    /// The pixels of the last response's rectangles above `rel_threshold`
    /// times their maximum, row by row (each pixel once), into `out`
    /// (cleared first). None when the maximum is not positive (a flat
    /// image).
    pub fn candidates(&self, out: &mut Vec<Corner>) {
        out.clear();
        let w = self.width;
        let max = self.rects.iter().fold(f32::MIN, |m, r| {
            (r.y0..r.y1).fold(m, |m, y| {
                self.response[y * w + r.x0..y * w + r.x1]
                    .iter()
                    .copied()
                    .fold(m, f32::max)
            })
        });
        if max <= 0.0 {
            return;
        }
        let threshold = self.params.rel_threshold * max;
        for y in 0..self.height {
            // Rectangles sorted by x0: scan each pixel of the row once.
            let mut next = 0;
            for rect in self.rects.iter().filter(|r| r.y0 <= y && y < r.y1) {
                for x in rect.x0.max(next)..rect.x1 {
                    let r = self.response[y * w + x];
                    if r > threshold {
                        out.push(Corner {
                            x: x as u32,
                            y: y as u32,
                            response: r,
                        });
                    }
                }
                next = next.max(rect.x1);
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

    /// The response inside boxes is the whole-frame response, bit for bit,
    /// also at the image border and for overlapping boxes; candidates come
    /// from inside the boxes only, each once, in row-major order.
    /// After `size_for`, a frame of that size finds every buffer in place.
    #[test]
    fn sizing_ahead_leaves_the_first_frame_nothing_to_allocate() {
        let (w, h) = (61usize, 47usize);
        let data = vec![7u8; w * h];
        let img = GrayView::new(w, h, &data).unwrap();
        let mut harris = Harris::new(HarrisParams::default()).unwrap();
        harris.size_for(w, h);
        let buffers = |hr: &Harris| -> Vec<(*const f32, usize)> {
            hr.planes
                .iter()
                .chain(&hr.row_sum)
                .chain([&hr.response])
                .map(|b| (b.as_ptr(), b.len()))
                .collect()
        };
        let before = buffers(&harris);
        assert!(before.iter().all(|&(_, len)| len == w * h));
        harris.response_in(
            img,
            [BBox {
                x0: 3,
                y0: 4,
                x1: 20,
                y1: 30,
            }],
        );
        assert_eq!(buffers(&harris), before);
    }

    #[test]
    fn response_in_boxes_is_the_whole_frame_response() {
        let (w, h) = (61usize, 47usize);
        let data: Vec<u8> = (0..w * h)
            .map(|i| ((i * 7919 + (i / w) * 31) % 251) as u8)
            .collect();
        let img = GrayView::new(w, h, &data).unwrap();
        let boxes = [
            BBox {
                x0: 0,
                y0: 0,
                x1: 5,
                y1: 3,
            },
            BBox {
                x0: 20,
                y0: 10,
                x1: 35,
                y1: 30,
            },
            BBox {
                x0: 30,
                y0: 25,
                x1: 45,
                y1: 40,
            },
            BBox {
                x0: 58,
                y0: 44,
                x1: 70,
                y1: 60,
            },
            BBox {
                x0: 1,
                y0: 40,
                x1: 2,
                y1: 41,
            },
            BBox {
                x0: 10,
                y0: 10,
                x1: 10,
                y1: 20,
            },
        ];
        for params in [
            HarrisParams::default(),
            HarrisParams {
                block_size: 3,
                ksize: 5,
                k: 0.06,
                rel_threshold: 0.001,
            },
            HarrisParams {
                block_size: 2,
                ksize: 1,
                ..HarrisParams::default()
            },
        ] {
            let mut whole = Harris::new(params).unwrap();
            let want = whole.response(img).to_vec();
            let mut boxed = Harris::new(params).unwrap();
            boxed.response(img);
            boxed.response_in(img, boxes);
            let inside = |x: u32, y: u32| boxes.iter().any(|b| b.contains(x, y));
            for y in 0..h {
                for x in 0..w {
                    if inside(x as u32, y as u32) {
                        let (got, want) = (boxed.response[y * w + x], want[y * w + x]);
                        assert_eq!(got.to_bits(), want.to_bits(), "{params:?} at ({x}, {y})");
                    }
                }
            }
            let mut cands = Vec::new();
            boxed.candidates(&mut cands);
            assert!(!cands.is_empty());
            assert!(cands.iter().all(|c| inside(c.x, c.y)));
            assert!(cands
                .windows(2)
                .all(|p| (p[0].y, p[0].x) < (p[1].y, p[1].x)));
        }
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
