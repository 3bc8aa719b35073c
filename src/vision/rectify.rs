//! Stereo rectification with OpenCV's `stereoRectify` conventions, and a
//! fixed-point remap table built once per calibration.
//!
//! [`Rectification::new`] follows OpenCV's algorithm (flags = 0, i.e. without
//! `CALIB_ZERO_DISPARITY`): each camera is rotated half-way towards the
//! other, then both so that the baseline is the new x axis; the common focal
//! length is the mean vertical focal length (scaled by `alpha`); each
//! principal point is put where the image centre lands.
//! We keep each camera's own horizontal principal point because the rig's
//! cameras are converged on the bin: with a shared one (zero disparity at
//! infinity) the bin would be pushed out of both rectified views.
//! `alpha` is OpenCV's free scaling: 0 keeps only valid pixels, 1 keeps
//! every source pixel, a negative value keeps the mean focal length
//! (OpenCV's default, -1). We use -1 ([`DEFAULT_ALPHA`]): on a converged rig
//! the left principal point falls outside the image, where OpenCV's scaling
//! rule (which assumes it inside) zooms the view off the bin.
//!
//! `R1`, `R2` rotate left/right camera coordinates into the rectified
//! frames, `P1`, `P2` project rectified coordinates (`P2` carries
//! `Tx * f` in its last column, Tx in mm), and `Q` maps `(u, v, d, 1)` to
//! homogeneous left rectified coordinates in mm.

use calib::{Camera, StereoRig};
use nalgebra::{Matrix3, Matrix3x4, Matrix4, Point2, Point3, Rotation3, Vector3};

use super::stereo::{Band, Roi};

/// The free scaling the controller uses (see the module docs).
pub const DEFAULT_ALPHA: f64 = -1.0;

#[derive(Debug, thiserror::Error)]
pub enum RectifyError {
    #[error("the two cameras differ in size ({0}x{1} and {2}x{3}); rectification needs one size")]
    SizeMismatch(u32, u32, u32, u32),
    #[error("the baseline is zero: the calibration's stereo translation must not vanish")]
    NoBaseline,
    #[error("the baseline is mostly vertical; this rig must be side by side (|Tx| > |Ty|)")]
    Vertical,
    #[error("the working volume is not in front of both rectified cameras")]
    BehindCamera,
    #[error("the working volume needs disparities {min:.1}..{max:.1} px; the matcher needs them within 0..65000")]
    BandOutOfRange { min: f64, max: f64 },
}

/// The space the matcher must see: the bin, from its floor to its rim.
#[derive(Clone, Debug, PartialEq)]
pub struct WorkingVolume {
    /// Floor corners, cell-frame (x, y) in mm.
    pub corners_xy: Vec<[f64; 2]>,
    /// Floor and rim heights above the stage, mm.
    pub floor_z: f64,
    pub rim_z: f64,
}

impl WorkingVolume {
    /// An axis-aligned rectangular bin.
    pub fn rectangle(centre: [f64; 2], size: [f64; 2], floor_z: f64, rim_z: f64) -> WorkingVolume {
        let (hx, hy) = (size[0] / 2.0, size[1] / 2.0);
        let corners_xy = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
            .iter()
            .map(|&(dx, dy)| [centre[0] + dx, centre[1] + dy])
            .collect();
        WorkingVolume {
            corners_xy,
            floor_z,
            rim_z,
        }
    }

    /// The volume's corners in left camera coordinates.
    fn corners<'a>(&'a self, rig: &'a StereoRig) -> impl Iterator<Item = Point3<f64>> + 'a {
        self.corners_xy.iter().flat_map(move |c| {
            [self.floor_z, self.rim_z].map(|z| {
                rig.cell_from_left.inverse_transform_point(&Point3::new(
                    c[0],
                    c[1],
                    rig.stage_z_mm + z,
                ))
            })
        })
    }
}

/// The rectifying transforms of a rig, OpenCV style.
#[derive(Clone, Debug, PartialEq)]
pub struct Rectification {
    pub width: u32,
    pub height: u32,
    pub r1: Matrix3<f64>,
    pub r2: Matrix3<f64>,
    pub p1: Matrix3x4<f64>,
    pub p2: Matrix3x4<f64>,
    pub q: Matrix4<f64>,
}

/// Rectified image rectangles of a camera: the largest rectangle of valid
/// pixels and the bounding box of all pixels (OpenCV's getRectangles).
struct Rectangles {
    inner: [f64; 4],
    outer: [f64; 4],
}

fn rectangles(cam: &Camera, r: &Matrix3<f64>, f: f64, c: Point2<f64>) -> Rectangles {
    const N: usize = 9;
    let (w, h) = (f64::from(cam.width), f64::from(cam.height));
    let (mut ix0, mut ix1, mut iy0, mut iy1) = (f64::MIN, f64::MAX, f64::MIN, f64::MAX);
    let (mut ox0, mut ox1, mut oy0, mut oy1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for yi in 0..N {
        for xi in 0..N {
            let px = Point2::new(
                xi as f64 * (w - 1.0) / (N - 1) as f64,
                yi as f64 * (h - 1.0) / (N - 1) as f64,
            );
            let ray = r * cam.ray(px);
            let p = Point2::new(f * ray.x / ray.z + c.x, f * ray.y / ray.z + c.y);
            ox0 = ox0.min(p.x);
            ox1 = ox1.max(p.x);
            oy0 = oy0.min(p.y);
            oy1 = oy1.max(p.y);
            if xi == 0 {
                ix0 = ix0.max(p.x);
            }
            if xi == N - 1 {
                ix1 = ix1.min(p.x);
            }
            if yi == 0 {
                iy0 = iy0.max(p.y);
            }
            if yi == N - 1 {
                iy1 = iy1.min(p.y);
            }
        }
    }
    Rectangles {
        inner: [ix0, iy0, ix1 - ix0, iy1 - iy0],
        outer: [ox0, oy0, ox1 - ox0, oy1 - oy0],
    }
}

impl Rectification {
    /// Rectify `rig` (see the module docs for `alpha`).
    pub fn new(rig: &StereoRig, alpha: f64) -> Result<Rectification, RectifyError> {
        let (l, r) = (&rig.left, &rig.right);
        if (l.width, l.height) != (r.width, r.height) {
            return Err(RectifyError::SizeMismatch(
                l.width, l.height, r.width, r.height,
            ));
        }
        let rot = rig.right_from_left.rotation.to_rotation_matrix();
        let t = rig.right_from_left.translation.vector;
        if t.norm() < 1e-9 {
            return Err(RectifyError::NoBaseline);
        }
        // Half of the relative rotation for each camera.
        let half = Rotation3::from_scaled_axis(rot.scaled_axis() * -0.5);
        let th = half * t;
        if th.x.abs() <= th.y.abs() {
            return Err(RectifyError::Vertical);
        }
        // Then rotate the (half-rotated) baseline onto the x axis.
        let axis = Vector3::new(th.x.signum(), 0.0, 0.0);
        let w = th.cross(&axis);
        let w = if w.norm() > 0.0 {
            w * ((th.x.abs() / th.norm()).acos() / w.norm())
        } else {
            w
        };
        let align = Rotation3::from_scaled_axis(w);
        let r1 = (align * half.inverse()).into_inner();
        let r2 = (align * half).into_inner();
        let t_new = r2 * t;

        let (nx, ny) = (f64::from(l.width), f64::from(l.height));
        // Current OpenCV takes the mean of the two vertical focal lengths.
        let mut f = (l.intrinsics.fy + r.intrinsics.fy) / 2.0;
        // Principal points: where the image corners' centroid lands.
        let mut cc = [Point2::origin(); 2];
        for (k, (cam, rk)) in [(l, &r1), (r, &r2)].into_iter().enumerate() {
            let mut sum = Vector3::zeros();
            for i in 0..4 {
                let px = Point2::new(f64::from(i % 2) * (nx - 1.0), f64::from(i / 2) * (ny - 1.0));
                let ray = rk * cam.ray(px);
                sum += Vector3::new(f * ray.x / ray.z, f * ray.y / ray.z, 0.0);
            }
            cc[k] = Point2::new(
                (nx - 1.0) / 2.0 - sum.x / 4.0,
                (ny - 1.0) / 2.0 - sum.y / 4.0,
            );
        }
        let cy = (cc[0].y + cc[1].y) / 2.0;
        cc[0].y = cy;
        cc[1].y = cy;

        if alpha >= 0.0 {
            let alpha = alpha.min(1.0);
            let rect = [rectangles(l, &r1, f, cc[0]), rectangles(r, &r2, f, cc[1])];
            let (mut s0, mut s1) = (f64::MIN, f64::MAX);
            for (k, re) in rect.iter().enumerate() {
                let (cx, cy) = (cc[k].x, cc[k].y);
                let grow = |rc: &[f64; 4]| {
                    [
                        cx / (cx - rc[0]),
                        cy / (cy - rc[1]),
                        (nx - cx) / (rc[0] + rc[2] - cx),
                        (ny - cy) / (rc[1] + rc[3] - cy),
                    ]
                };
                s0 = grow(&re.inner).into_iter().fold(s0, f64::max);
                s1 = grow(&re.outer).into_iter().fold(s1, f64::min);
            }
            let s = s0 * (1.0 - alpha) + s1 * alpha;
            f *= s;
        }

        let projection = |c: Point2<f64>, tx: f64| {
            Matrix3x4::new(f, 0.0, c.x, tx, 0.0, f, c.y, 0.0, 0.0, 0.0, 1.0, 0.0)
        };
        let p1 = projection(cc[0], 0.0);
        let p2 = projection(cc[1], t_new.x * f);
        let q = Matrix4::new(
            1.0,
            0.0,
            0.0,
            -cc[0].x,
            0.0,
            1.0,
            0.0,
            -cc[0].y,
            0.0,
            0.0,
            0.0,
            f,
            0.0,
            0.0,
            -1.0 / t_new.x,
            (cc[0].x - cc[1].x) / t_new.x,
        );
        Ok(Rectification {
            width: l.width,
            height: l.height,
            r1,
            r2,
            p1,
            p2,
            q,
        })
    }

    /// Lower the right principal point by `px` whole pixels, so that every
    /// disparity grows by `px`. The matcher's output is unsigned, and a
    /// converged rig sees its convergence point at disparity 0, with the
    /// bin floor around it; this moves the whole working volume to positive
    /// disparities at the price of `px` columns at the right image's edge.
    pub fn shift_disparity(&mut self, px: u16) {
        let px = f64::from(px);
        self.p2[(0, 2)] -= px;
        let tx = self.p2[(0, 3)] / self.focal();
        self.q[(3, 3)] = (self.p1[(0, 2)] - self.p2[(0, 2)]) / tx;
    }

    /// Rectified focal length, px.
    pub fn focal(&self) -> f64 {
        self.p1[(0, 0)]
    }

    /// Rectified left pixel and disparity of a point in left camera
    /// coordinates (mm).
    pub fn project_left(
        &self,
        rig: &StereoRig,
        p_left: &Point3<f64>,
    ) -> Option<(Point2<f64>, f64)> {
        let a = self.r1 * p_left.coords;
        let b = self.r2 * rig.right_from_left.transform_point(p_left).coords;
        if a.z <= 1e-9 || b.z <= 1e-9 {
            return None;
        }
        let f = self.focal();
        let u1 = f * a.x / a.z + self.p1[(0, 2)];
        let u2 = f * b.x / b.z + self.p2[(0, 2)];
        Some((Point2::new(u1, f * a.y / a.z + self.p1[(1, 2)]), u1 - u2))
    }

    /// Shift the disparities (see [`Rectification::shift_disparity`]) so
    /// that the band, widened by `margin`, starts at `margin` px (at least),
    /// and return the band and ROI (see [`Rectification::working_volume`]).
    pub fn fit_working_volume(
        &mut self,
        rig: &StereoRig,
        volume: &WorkingVolume,
        margin: f64,
    ) -> Result<(Band, Roi), RectifyError> {
        let (lo, _) = self.disparity_range(rig, volume)?;
        let shift = (2.0 * margin - lo).ceil().max(0.0);
        if shift > 4000.0 {
            return Err(RectifyError::BandOutOfRange { min: lo, max: lo });
        }
        self.shift_disparity(shift as u16);
        self.working_volume(rig, volume, margin)
    }

    fn disparity_range(
        &self,
        rig: &StereoRig,
        volume: &WorkingVolume,
    ) -> Result<(f64, f64), RectifyError> {
        let mut range = (f64::MAX, f64::MIN);
        for p in volume.corners(rig) {
            let (_, d) = self
                .project_left(rig, &p)
                .ok_or(RectifyError::BehindCamera)?;
            range = (range.0.min(d), range.1.max(d));
        }
        Ok(range)
    }

    /// The disparity band and left ROI that cover the working volume,
    /// widened by `margin` px on every side.
    pub fn working_volume(
        &self,
        rig: &StereoRig,
        volume: &WorkingVolume,
        margin: f64,
    ) -> Result<(Band, Roi), RectifyError> {
        let (mut dlo, mut dhi) = (f64::MAX, f64::MIN);
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        // A projected box lies inside the hull of its projected corners, and
        // disparity (an affine function of 1 / depth) peaks at a corner.
        for p_left in volume.corners(rig) {
            let (px, d) = self
                .project_left(rig, &p_left)
                .ok_or(RectifyError::BehindCamera)?;
            dlo = dlo.min(d);
            dhi = dhi.max(d);
            x0 = x0.min(px.x);
            x1 = x1.max(px.x);
            y0 = y0.min(px.y);
            y1 = y1.max(px.y);
        }
        let (dmin, dmax) = ((dlo - margin).floor(), (dhi + margin).ceil() + 1.0);
        if dmin < 0.0 || dmax > 65000.0 / 16.0 {
            return Err(RectifyError::BandOutOfRange { min: dlo, max: dhi });
        }
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        let clamp = |v: f64, hi: f64| v.clamp(0.0, hi) as usize;
        let roi = Roi {
            x0: clamp((x0 - margin).floor(), w),
            y0: clamp((y0 - margin).floor(), h),
            x1: clamp((x1 + margin).ceil() + 1.0, w),
            y1: clamp((y1 + margin).ceil() + 1.0, h),
        };
        Ok((
            Band {
                dmin: dmin as u16,
                dmax: dmax as u16,
            },
            roi,
        ))
    }

    /// The remap tables of both cameras.
    pub fn maps(&self, rig: &StereoRig) -> (RemapTable, RemapTable) {
        (
            RemapTable::new(&rig.left, &self.r1, &self.p1),
            RemapTable::new(&rig.right, &self.r2, &self.p2),
        )
    }
}

/// Bits of the subpixel position in the remap table (1/32 px, as OpenCV).
const FRAC_BITS: u32 = 5;
const ONE: u32 = 1 << FRAC_BITS;

/// A precomputed rectification of one camera: per frame, a table walk in
/// integers.
///
/// Per rectified pixel: the top-left source pixel of its 2 x 2
/// neighbourhood and the separable bilinear weights `[x0, x1, y0, y1]`,
/// each pair summing to 32 (all 0, at source 0, where the source lies
/// outside the image, so that the walk needs no branch). Sources and
/// weights are separate arrays so that the SIMD walk loads eight of each
/// with one instruction. Every source is at most `(h - 2) * w + w - 2`:
/// its 2 x 2 neighbourhood lies inside the image.
#[derive(Clone, Debug)]
pub struct RemapTable {
    width: usize,
    height: usize,
    sources: Vec<u32>,
    weights: Vec<[u8; 4]>,
}

impl RemapTable {
    /// `r` rotates camera coordinates into the rectified frame, `p` is the
    /// rectified projection (only its left 3 x 3 part is used).
    pub fn new(cam: &Camera, r: &Matrix3<f64>, p: &Matrix3x4<f64>) -> RemapTable {
        let (w, h) = (cam.width as usize, cam.height as usize);
        let kinv = p
            .fixed_view::<3, 3>(0, 0)
            .into_owned()
            .try_inverse()
            .expect("rectified camera matrix is invertible");
        let back = r.transpose() * kinv;
        let mut sources = Vec::with_capacity(w * h);
        let mut weights = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                let ray = back * Vector3::new(u as f64, v as f64, 1.0);
                let src = if ray.z > 0.0 {
                    cam.project(&Point3::from(ray))
                } else {
                    None
                };
                let (source, weight) = match src {
                    Some(s)
                        if s.x >= 0.0
                            && s.y >= 0.0
                            && s.x <= (w - 1) as f64
                            && s.y <= (h - 1) as f64
                            && w > 1
                            && h > 1 =>
                    {
                        let fx = (s.x * f64::from(ONE)).round() as u32;
                        let fy = (s.y * f64::from(ONE)).round() as u32;
                        // Keep the 2 x 2 neighbourhood inside: on the last
                        // column or row step back one pixel, full weight.
                        let x0 = (fx >> FRAC_BITS).min(w as u32 - 2);
                        let y0 = (fy >> FRAC_BITS).min(h as u32 - 2);
                        let (ax, ay) = (fx - (x0 << FRAC_BITS), fy - (y0 << FRAC_BITS));
                        (
                            y0 * w as u32 + x0,
                            [ONE - ax, ax, ONE - ay, ay].map(|v| v as u8),
                        )
                    }
                    _ => (0, [0; 4]),
                };
                sources.push(source);
                weights.push(weight);
            }
        }
        RemapTable {
            width: w,
            height: h,
            sources,
            weights,
        }
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// The source pixel nearest to rectified pixel `i` (row-major index),
    /// `None` where the source lies outside the image: for label images,
    /// which cannot be interpolated.
    pub fn nearest_source(&self, i: usize) -> Option<usize> {
        let [x0, x1, y0, y1] = *self.weights.get(i)?;
        if x0 == 0 && x1 == 0 {
            return None;
        }
        let dx = usize::from(x1 > x0);
        let dy = usize::from(y1 > y0);
        Some(self.sources[i] as usize + dx + dy * self.width)
    }

    /// Rectify one grey image into `dst` (0 where the source is outside).
    pub fn apply(&self, src: &[u8], dst: &mut [u8]) {
        let n = self.width * self.height;
        assert!(
            src.len() == n && dst.len() == n,
            "image size does not match the remap table"
        );
        if self.width < 2 || self.height < 2 {
            // No 2 x 2 neighbourhood: every source is outside.
            dst.fill(0);
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") && i32::try_from(n).is_ok() {
            // SAFETY: AVX2 is present; the sizes were checked above and the
            // sources are in range (the table's invariant).
            let done = unsafe { self.apply_avx2(src, dst) };
            self.apply_scalar(src, dst, done);
            return;
        }
        self.apply_scalar(src, dst, 0);
    }

    /// The table walk from pixel `from` on, one pixel at a time.
    fn apply_scalar(&self, src: &[u8], dst: &mut [u8], from: usize) {
        let w = self.width;
        let taps = self.sources[from..].iter().zip(&self.weights[from..]);
        for (out, (&source, weights)) in dst[from..].iter_mut().zip(taps) {
            // One bounds check for the whole neighbourhood.
            let q = &src[source as usize..][..w + 2];
            let [x0, x1, y0, y1] = weights.map(u32::from);
            // The same sum of four products as with the weights multiplied
            // out (exact in integers).
            let v = y0 * x0 * u32::from(q[0])
                + y0 * x1 * u32::from(q[1])
                + y1 * x0 * u32::from(q[w])
                + y1 * x1 * u32::from(q[w + 1]);
            *out = ((v + (ONE * ONE) / 2) >> (2 * FRAC_BITS)) as u8;
        }
    }

    /// The table walk, 32 pixels a step; returns how many pixels it did
    /// (the rest, fewer than 32, are left to the scalar walk). Per pixel,
    /// two gathers fetch the 2 x 2 neighbourhood as bytes `[q0, q1, q2,
    /// q3]` (top pair, bottom pair) of one 32-bit lane; `maddubs` forms
    /// `x0 q0 + x1 q1` and `x0 q2 + x1 q3` (at most 32 * 255, no
    /// saturation), `madd` weighs them by `y0` and `y1`: the scalar walk's
    /// sum, factored, exact in integers, so the output is bit-identical.
    ///
    /// # Safety
    /// The CPU supports AVX2, `src` and `dst` hold `width * height` pixels,
    /// that number fits an `i32`, and `width` and `height` are at least 2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn apply_avx2(&self, src: &[u8], dst: &mut [u8]) -> usize {
        use std::arch::x86_64::*;
        let (w, n) = (self.width, dst.len());
        // The top pair is the low half of the 4 bytes read at the source,
        // the bottom pair the high half of the 4 bytes read 2 before the
        // pixel below it: both reads stay inside the image for every
        // source the table holds (at most (h - 2) w + w - 2, see above).
        let top = src.as_ptr().cast::<i32>();
        // SAFETY: w - 2 < n.
        let bottom = unsafe { src.as_ptr().add(w - 2) }.cast::<i32>();
        // Per lane, weights [x0, x1, y0, y1] to bytes [x0, x1, x0, x1] and
        // to 16-bit [y0, y1].
        let xs = _mm256_setr_epi8(
            0, 1, 0, 1, 4, 5, 4, 5, 8, 9, 8, 9, 12, 13, 12, 13, 0, 1, 0, 1, 4, 5, 4, 5, 8, 9, 8, 9,
            12, 13, 12, 13,
        );
        let ys = _mm256_setr_epi8(
            2, -1, 3, -1, 6, -1, 7, -1, 10, -1, 11, -1, 14, -1, 15, -1, 2, -1, 3, -1, 6, -1, 7, -1,
            10, -1, 11, -1, 14, -1, 15, -1,
        );
        let round = _mm256_set1_epi32((ONE * ONE / 2) as i32);
        // The packs interleave the four vectors' 128-bit halves.
        let order = _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7);
        let mut i = 0;
        while i + 32 <= n {
            let mut sums = [_mm256_setzero_si256(); 4];
            for (k, sum) in sums.iter_mut().enumerate() {
                // SAFETY: i + 8 k + 8 <= n, the tables' and images' length;
                // the gathered addresses are inside `src` (see above).
                unsafe {
                    let at = i + 8 * k;
                    let s = _mm256_loadu_si256(self.sources.as_ptr().add(at).cast());
                    let wt = _mm256_loadu_si256(self.weights.as_ptr().add(at).cast());
                    let q = _mm256_blend_epi16::<0b1010_1010>(
                        _mm256_i32gather_epi32::<1>(top, s),
                        _mm256_i32gather_epi32::<1>(bottom, s),
                    );
                    let rows = _mm256_maddubs_epi16(q, _mm256_shuffle_epi8(wt, xs));
                    let v = _mm256_madd_epi16(rows, _mm256_shuffle_epi8(wt, ys));
                    *sum =
                        _mm256_srli_epi32::<{ 2 * FRAC_BITS as i32 }>(_mm256_add_epi32(v, round));
                }
            }
            let words = _mm256_packus_epi16(
                _mm256_packus_epi32(sums[0], sums[1]),
                _mm256_packus_epi32(sums[2], sums[3]),
            );
            let bytes = _mm256_permutevar8x32_epi32(words, order);
            // SAFETY: i + 32 <= n.
            unsafe { _mm256_storeu_si256(dst.as_mut_ptr().add(i).cast(), bytes) };
            i += 32;
        }
        i
    }
}

#[cfg(test)]
mod tests;
