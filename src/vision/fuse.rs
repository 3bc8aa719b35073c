//! Fusion (method.md A.4): one depth for each workpiece's top face from the
//! stereo pixels inside its mask.
//!
//! Stereo gives many missing pixels and neighbouring pixels of one flat face
//! that disagree; the mask tells which pixels belong to one face, so the face
//! gets a single robust depth. The reference takes the MODE of the valid
//! depths; [`DepthMethod::Mean`] and [`DepthMethod::Plane`] exist for the
//! ablation study.
//!
//! Every method also fits a robust plane (RANSAC, then least squares on the
//! inliers) to report the face's tilt and to locate the face centre.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use super::instance::{Instance, Mask, Span};

/// Disparity value of a pixel that stereo could not match.
pub const INVALID_DISPARITY: u16 = u16::MAX;

/// The steepest a cube's top face can be, degrees: the face whose normal is
/// nearest the vertical is tilted at most arccos(1 / sqrt 3), when the cube
/// stands on a corner. Depths on a steeper plane are a side face's.
pub const MAX_TOP_FACE_TILT_DEG: f32 = 54.7;

/// A borrowed disparity image of the rectified left view: row-major, one
/// `u16` per pixel in 1/16 px, [`INVALID_DISPARITY`] where unknown.
#[derive(Debug, Clone, Copy)]
pub struct DisparityView<'a> {
    width: usize,
    height: usize,
    data: &'a [u16],
}

impl<'a> DisparityView<'a> {
    pub fn new(width: usize, height: usize, data: &'a [u16]) -> Result<Self, FuseError> {
        if data.len() != width * height {
            return Err(FuseError::DisparitySize {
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

    /// Disparity at pixel `(u, v)`; `None` outside the image.
    pub fn get(&self, u: u32, v: u32) -> Option<u16> {
        let (u, v) = (u as usize, v as usize);
        (u < self.width && v < self.height).then(|| self.data[v * self.width + u])
    }
}

/// Maps a rectified left-image pixel and its disparity to a point in the cell
/// frame: `[x, y, z]` in mm, z measured upwards from the stage. Pixel
/// `(u, v)` has its centre at integer coordinates (the OpenCV convention).
/// `None` where the disparity maps to no point (zero, invalid).
pub trait PointMap {
    fn point(&self, u: f32, v: f32, disp16: u16) -> Option<[f32; 3]>;
}

/// How a face's single depth is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum DepthMethod {
    /// Mode of a z histogram, refined (the reference).
    Mode,
    /// Mean of all valid depths (ablation baseline).
    Mean,
    /// Robust plane, evaluated at the face centre.
    Plane,
}

/// Fusion parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct FuseParams {
    pub method: DepthMethod,
    /// Histogram bin width for [`DepthMethod::Mode`]; also the width of the
    /// window that defines the confidence. Default 0.5 mm.
    pub bin_width_mm: f32,
    /// Fewer valid depths than this and the face is flagged, not guessed.
    pub min_valid_pixels: usize,
    /// A confidence below this and the face is flagged (mode and plane):
    /// its depths are spread over several heights (a mask over a side face
    /// or two surfaces), so the mode is one guess among several.
    pub min_confidence: f32,
    /// The matcher's reach across a mask's border, px, along the rows and
    /// along the columns: its census window compares pixels this far apart,
    /// so a depth this close to the mask's border can be a neighbour's,
    /// smeared over it. A face needs `min_valid_pixels` depths at its height
    /// further inside than this (mode and plane); 0 counts every depth.
    pub border_margin_px: [u32; 2],
    /// Depths outside `[lo, hi]` mm above the stage are not physical for the
    /// bin and are treated as invalid (stereo blunders).
    pub z_range_mm: [f32; 2],
    /// A sample is a plane inlier within this distance of the plane.
    pub plane_inlier_mm: f32,
    /// RANSAC trials (deterministic sampling).
    pub plane_trials: u32,
}

impl Default for FuseParams {
    fn default() -> Self {
        Self {
            method: DepthMethod::Mode,
            bin_width_mm: 0.5,
            min_valid_pixels: 30,
            min_confidence: 0.3,
            border_margin_px: [0, 0],
            z_range_mm: [-5.0, 150.0],
            plane_inlier_mm: 0.5,
            plane_trials: 64,
        }
    }
}

/// Bad parameters or inputs.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FuseError {
    #[error("disparity image is {len} values, expected {width} x {height}")]
    DisparitySize {
        width: usize,
        height: usize,
        len: usize,
    },
    #[error("fusion parameter {name} = {value} is out of range ({why})")]
    Param {
        name: &'static str,
        value: f64,
        why: &'static str,
    },
    #[error("mask of instance {id} reaches outside the {width} x {height} disparity image")]
    MaskOutsideImage {
        id: u32,
        width: usize,
        height: usize,
    },
}

/// One face's fused depth.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FusedFace {
    /// Height of the top face above the stage, mm.
    pub z_mm: f32,
    /// Face centre in the cell frame, mm: the mask centroid mapped at the
    /// face's disparity.
    pub centre_mm: [f32; 2],
    /// Mask centroid in the image, px.
    pub centre_px: [f32; 2],
    /// Disparity of the fitted face at the centroid, 1/16 px.
    pub centre_disp16: u16,
    /// Angle between the face normal and the vertical, degrees.
    pub tilt_deg: f32,
    /// Mask pixels with a valid depth.
    pub valid_pixels: usize,
    pub mask_pixels: usize,
    /// Share of the valid depths within half a bin width of `z_mm` (for the
    /// plane method: the share of plane inliers).
    pub confidence: f32,
}

/// Why a face got no depth. Such a face is reported, never guessed.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum DepthFlag {
    /// Too few valid depths inside the mask.
    TooFewDepths {
        valid_pixels: usize,
        mask_pixels: usize,
        required: usize,
    },
    /// The valid depths do not span a plane (for instance all on one line).
    NoPlane { valid_pixels: usize },
    /// Too few of the valid depths agree with the face's depth
    /// ([`FusedFace::confidence`]).
    Spread { confidence: f32, required: f32 },
    /// The depths lie on a surface steeper than any top face
    /// ([`MAX_TOP_FACE_TILT_DEG`]): the mask shows mostly a side face.
    Steep { tilt_deg: f32, limit_deg: f32 },
    /// Too few of the depths at the face's height lie further inside the
    /// mask than [`FuseParams::border_margin_px`]: the rest can be a taller
    /// neighbour's, which the matcher smears over the border of a face that
    /// shows only a sliver.
    OnlyNearBorder {
        inside: usize,
        required: usize,
        margin_px: [u32; 2],
    },
    /// The point map refused the face centre.
    CentreUnmapped,
    /// The fused height is under half the workpiece's edge, where no top
    /// face can be: the depths inside the mask are not the face's (set by
    /// the plan, which knows the edge; see [`crate::vision::layers::layer_of`]).
    BelowTopFaces { z_mm: f32, min_mm: f32 },
    /// Most of the depths at the face's height lie within the square of
    /// workpiece `no`, which the face does not lie a layer above, where the
    /// mask spills over it: they are that workpiece's (set by the plan,
    /// which knows the faces' squares; see [`crate::plan::spill`]).
    OnNeighboursFace { no: u32 },
    /// The depths lie on a plane tilted past the tool's limit, at a height
    /// between two layers, and the face shows less than its edge along an
    /// axis that no higher surface cuts short: a surface the matcher drew
    /// over a sliver of low texture, not the face (set by the plan; see
    /// [`crate::plan::centre::FaceExtent::cut_by_nothing`]).
    TiltedUncut {
        z_mm: f32,
        tilt_deg: f32,
        limit_deg: f32,
    },
    /// Besides the face's height, the mask holds a surface at least half an
    /// edge higher over `higher` of its depths inside its border, at least
    /// [`HIGHER_INSIDE_SHARE`] of the `at_height` there: the mask covers a
    /// face of the next layer too (two faces merged by the segmenter), so
    /// `z_mm` is one of two heights (set by the plan, which knows the edge).
    HigherInside {
        z_mm: f32,
        higher: usize,
        at_height: usize,
    },
}

/// Share of a mask's depths inside its border, relative to those at the
/// face's height, that a higher surface must hold to make the mask's height
/// ambiguous ([`DepthFlag::HigherInside`]). Where a mask spills onto a
/// higher neighbour, its border takes most of the spill.
pub const HIGHER_INSIDE_SHARE: f32 = 0.25;

/// Outcome of fusing one instance.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum FaceDepth {
    Fused(FusedFace),
    Flagged(DepthFlag),
}

#[derive(Debug, Clone, Copy)]
struct Sample {
    u: f32,
    v: f32,
    disp: f32,
    p: [f32; 3],
    /// Further than [`FuseParams::border_margin_px`] inside the mask.
    inside: bool,
}

/// A plane `n . p = d` with unit normal `n` pointing up.
#[derive(Debug, Clone, Copy)]
struct Plane {
    n: Vector3<f64>,
    d: f64,
}

impl Plane {
    fn distance(&self, p: [f32; 3]) -> f64 {
        (self.n.dot(&to_v(p)) - self.d).abs()
    }

    fn z_at(&self, x: f64, y: f64) -> f64 {
        (self.d - self.n.x * x - self.n.y * y) / self.n.z
    }
}

/// The points of `coords` (x, y and z arrays) within `tol` of `plane`, as
/// [`Plane::distance`] measures it. With `to_beat`, counting stops, with
/// `None`, as soon as the count can no longer exceed it: a RANSAC trial only
/// matters if it beats the best so far.
fn count_within(
    coords: &[Vec<f64>; 3],
    plane: &Plane,
    tol: f64,
    to_beat: Option<usize>,
) -> Option<usize> {
    // Chunks long enough for the inner loop to vectorise.
    const CHUNK: usize = 256;
    let [xs, ys, zs] = coords;
    let ([nx, ny, nz], d) = ([plane.n.x, plane.n.y, plane.n.z], plane.d);
    let (mut count, mut left) = (0, xs.len());
    let chunks = xs.chunks(CHUNK).zip(ys.chunks(CHUNK)).zip(zs.chunks(CHUNK));
    for ((x, y), z) in chunks {
        count += x
            .iter()
            .zip(y)
            .zip(z)
            // The same operations, in the same order, as `Plane::distance`.
            .filter(|&((&x, &y), &z)| (nx * x + ny * y + nz * z - d).abs() <= tol)
            .count();
        left -= x.len();
        if to_beat.is_some_and(|b| count + left <= b) {
            return None;
        }
    }
    Some(count)
}

/// Whether pixel `x` of `span` (a run of `mask`) lies further inside the
/// mask than `[mx, my]`: along its row from both ends of the run, and along
/// its column (the mask holds the pixels `my` above and below).
pub(crate) fn inside_border(mask: &Mask, span: &Span, x: u32, [mx, my]: [u32; 2]) -> bool {
    let v = span.y;
    (x - span.x0).min(span.x1 - 1 - x) >= mx
        && (my == 0 || v >= my && mask.contains(x, v - my) && mask.contains(x, v + my))
}

fn to_v(p: [f32; 3]) -> Vector3<f64> {
    Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
}

/// Fuses instances one by one, reusing its buffers: after the largest mask
/// has been seen once, fusion allocates nothing.
#[derive(Debug)]
pub struct Fuser {
    params: FuseParams,
    samples: Vec<Sample>,
    /// The samples' points, one array per axis, for the RANSAC trials'
    /// inner loop (the same values as `samples`, widened once).
    coords: [Vec<f64>; 3],
    inliers: Vec<bool>,
    bins: Vec<u32>,
}

impl Fuser {
    pub fn new(params: FuseParams) -> Result<Self, FuseError> {
        let bad = |name, value: f64, why| Err(FuseError::Param { name, value, why });
        let [lo, hi] = params.z_range_mm;
        if params.bin_width_mm.is_nan() || params.bin_width_mm <= 0.0 {
            return bad("bin_width_mm", params.bin_width_mm.into(), "must be > 0");
        }
        if lo.is_nan() || hi.is_nan() || lo >= hi {
            return bad("z_range_mm", hi.into(), "upper end must exceed the lower");
        }
        let bins = ((hi - lo) / params.bin_width_mm).ceil() as usize + 2;
        if bins > 1 << 20 {
            return bad(
                "bin_width_mm",
                params.bin_width_mm.into(),
                "too many bins for z_range_mm",
            );
        }
        if params.min_valid_pixels < 3 {
            let n = params.min_valid_pixels as f64;
            return bad("min_valid_pixels", n, "a plane needs at least 3");
        }
        if params.plane_inlier_mm.is_nan() || params.plane_inlier_mm <= 0.0 {
            return bad(
                "plane_inlier_mm",
                params.plane_inlier_mm.into(),
                "must be > 0",
            );
        }
        if params.plane_trials == 0 {
            return bad("plane_trials", 0.0, "must be >= 1");
        }
        Ok(Self {
            params,
            samples: Vec::new(),
            coords: Default::default(),
            inliers: Vec::new(),
            bins: vec![0; bins],
        })
    }

    pub fn params(&self) -> &FuseParams {
        &self.params
    }

    /// Fuse the depths inside `instance`'s mask.
    pub fn fuse(
        &mut self,
        instance: &Instance,
        disparity: &DisparityView<'_>,
        map: &impl PointMap,
    ) -> Result<FaceDepth, FuseError> {
        let [lo, hi] = self.params.z_range_mm;
        self.samples.clear();
        let mut mask_pixels = 0;
        let mask = &instance.mask;
        let margin = self.params.border_margin_px;
        for (span, u) in mask
            .spans()
            .iter()
            .flat_map(|s| (s.x0..s.x1).map(move |x| (s, x)))
        {
            let v = span.y;
            let d = disparity.get(u, v).ok_or(FuseError::MaskOutsideImage {
                id: instance.id,
                width: disparity.width(),
                height: disparity.height(),
            })?;
            mask_pixels += 1;
            if d == INVALID_DISPARITY {
                continue;
            }
            let (uf, vf) = (u as f32, v as f32);
            if let Some(p) = map.point(uf, vf, d).filter(|p| p[2] >= lo && p[2] <= hi) {
                self.samples.push(Sample {
                    u: uf,
                    v: vf,
                    disp: f32::from(d),
                    p,
                    inside: inside_border(mask, span, u, margin),
                });
            }
        }
        let valid_pixels = self.samples.len();
        if valid_pixels < self.params.min_valid_pixels {
            return Ok(FaceDepth::Flagged(DepthFlag::TooFewDepths {
                valid_pixels,
                mask_pixels,
                required: self.params.min_valid_pixels,
            }));
        }
        let Some((plane, inlier_count)) = self.fit_plane() else {
            return Ok(FaceDepth::Flagged(DepthFlag::NoPlane { valid_pixels }));
        };
        let centre_px = instance
            .mask
            .centroid()
            .expect("a mask with valid samples is not empty");
        let centre_disp = self.inlier_disparity_at(centre_px);
        let centre_disp16 = centre_disp
            .round()
            .clamp(0.0, f64::from(INVALID_DISPARITY - 1)) as u16;
        let Some(centre) = map.point(centre_px[0], centre_px[1], centre_disp16) else {
            return Ok(FaceDepth::Flagged(DepthFlag::CentreUnmapped));
        };
        let half = f64::from(self.params.bin_width_mm) / 2.0;
        let (z, confidence) = match self.params.method {
            DepthMethod::Mode => {
                let z = self.mode_z();
                (z, self.share_within(z, half))
            }
            DepthMethod::Mean => {
                let z = self.mean_z(|_| true);
                (z, self.share_within(z, half))
            }
            DepthMethod::Plane => {
                let z = plane.z_at(f64::from(centre[0]), f64::from(centre[1]));
                (z, inlier_count as f32 / valid_pixels as f32)
            }
        };
        let tilt_deg = plane.n.z.abs().min(1.0).acos().to_degrees() as f32;
        // The mean is the ablation's baseline (bench plan): it is reported
        // as it is, to show what it does with spread depths.
        if self.params.method != DepthMethod::Mean {
            if confidence < self.params.min_confidence {
                return Ok(FaceDepth::Flagged(DepthFlag::Spread {
                    confidence,
                    required: self.params.min_confidence,
                }));
            }
            let inside = self
                .samples
                .iter()
                .filter(|s| s.inside && (f64::from(s.p[2]) - z).abs() <= half)
                .count();
            if inside < self.params.min_valid_pixels {
                return Ok(FaceDepth::Flagged(DepthFlag::OnlyNearBorder {
                    inside,
                    required: self.params.min_valid_pixels,
                    margin_px: self.params.border_margin_px,
                }));
            }
            if tilt_deg > MAX_TOP_FACE_TILT_DEG {
                return Ok(FaceDepth::Flagged(DepthFlag::Steep {
                    tilt_deg,
                    limit_deg: MAX_TOP_FACE_TILT_DEG,
                }));
            }
        }
        Ok(FaceDepth::Fused(FusedFace {
            z_mm: z as f32,
            centre_mm: [centre[0], centre[1]],
            centre_px,
            centre_disp16,
            tilt_deg,
            valid_pixels,
            mask_pixels,
            confidence,
        }))
    }

    /// For the last fused instance: its depths further inside its mask than
    /// the border margin that lie within half a bin of `z_mm`, and those at
    /// least `rise_mm` higher.
    pub fn inside_at_and_above(&self, z_mm: f32, rise_mm: f32) -> (usize, usize) {
        let half = self.params.bin_width_mm / 2.0;
        self.samples
            .iter()
            .filter(|s| s.inside)
            .fold((0, 0), |(at, above), s| {
                (
                    at + usize::from((s.p[2] - z_mm).abs() <= half),
                    above + usize::from(s.p[2] >= z_mm + rise_mm),
                )
            })
    }

    /// The mode: the fullest bin of a histogram anchored at z = 0 (so bins
    /// are fixed in the cell frame), ties going to the higher bin because the
    /// top face is the highest surface in its mask. Its value is refined in
    /// two steps: the mean of the samples in that bin, then the mean of the
    /// samples within half a bin of that mean. The second step removes the
    /// pull towards the bin centre when the true depth lies near a bin edge
    /// and the face's samples straddle two bins.
    fn mode_z(&mut self) -> f64 {
        let w = self.params.bin_width_mm;
        let origin = (self.params.z_range_mm[0] / w).floor();
        let bin_of = |z: f32| ((z / w).floor() - origin) as usize;
        self.bins.fill(0);
        for s in &self.samples {
            self.bins[bin_of(s.p[2])] += 1;
        }
        let (best, _) =
            self.bins
                .iter()
                .enumerate()
                .fold((0, 0), |acc, (i, &n)| if n >= acc.1 { (i, n) } else { acc });
        let z0 = self.mean_z(|z| bin_of(z) == best);
        let half = f64::from(w) / 2.0;
        self.mean_z(|z| (f64::from(z) - z0).abs() <= half)
    }

    /// Mean z of the samples whose z passes `keep` (at least one does).
    fn mean_z(&self, keep: impl Fn(f32) -> bool) -> f64 {
        let (n, sum) = self
            .samples
            .iter()
            .filter(|s| keep(s.p[2]))
            .fold((0usize, 0f64), |(n, sum), s| {
                (n + 1, sum + f64::from(s.p[2]))
            });
        sum / n.max(1) as f64
    }

    fn share_within(&self, z: f64, half: f64) -> f32 {
        let near = self
            .samples
            .iter()
            .filter(|s| (f64::from(s.p[2]) - z).abs() <= half)
            .count();
        near as f32 / self.samples.len() as f32
    }

    /// RANSAC over sample triples (a fixed-seed xorshift, so the result is
    /// the same on every run), then a total-least-squares refit on the best
    /// triple's inliers. Marks `self.inliers`; returns the plane and the
    /// inlier count, or `None` when every triple is degenerate.
    fn fit_plane(&mut self) -> Option<(Plane, usize)> {
        let n = self.samples.len();
        let tol = f64::from(self.params.plane_inlier_mm);
        let mut rng = 0x9E37_79B9_7F4A_7C15u64 ^ n as u64;
        let mut next = |m: usize| {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng % m as u64) as usize
        };
        for (axis, coords) in self.coords.iter_mut().enumerate() {
            coords.clear();
            coords.extend(self.samples.iter().map(|s| f64::from(s.p[axis])));
        }
        let mut best: Option<(Plane, usize)> = None;
        for _ in 0..self.params.plane_trials {
            let [a, b, c] = [next(n), next(n), next(n)].map(|i| to_v(self.samples[i].p));
            let normal = (b - a).cross(&(c - a));
            let len = normal.norm();
            if len < 1e-9 {
                continue;
            }
            let nz = if normal.z < 0.0 {
                -normal / len
            } else {
                normal / len
            };
            let plane = Plane {
                n: nz,
                d: nz.dot(&a),
            };
            let Some(count) = count_within(&self.coords, &plane, tol, best.map(|(_, c)| c)) else {
                continue;
            };
            if best.is_none_or(|(_, c)| count > c) {
                best = Some((plane, count));
            }
        }
        let (plane, _) = best?;
        self.inliers.clear();
        self.inliers
            .extend(self.samples.iter().map(|s| plane.distance(s.p) <= tol));
        let refit = self.refit_inliers().unwrap_or(plane);
        // Re-mark the inliers against the refined plane.
        self.inliers.clear();
        self.inliers
            .extend(self.samples.iter().map(|s| refit.distance(s.p) <= tol));
        let count = self.inliers.iter().filter(|&&i| i).count();
        Some((refit, count))
    }

    /// Total least squares plane of the inliers: through their centroid,
    /// normal along the covariance's smallest eigenvector.
    fn refit_inliers(&self) -> Option<Plane> {
        let pts = || {
            self.samples
                .iter()
                .zip(&self.inliers)
                .filter(|(_, &i)| i)
                .map(|(s, _)| to_v(s.p))
        };
        let count = pts().count();
        if count < 3 {
            return None;
        }
        let mean = pts().sum::<Vector3<f64>>() / count as f64;
        let cov = pts().fold(Matrix3::zeros(), |acc, p| {
            let q = p - mean;
            acc + q * q.transpose()
        });
        let eig = SymmetricEigen::new(cov);
        let i = eig.eigenvalues.imin();
        let mut n: Vector3<f64> = eig.eigenvectors.column(i).into_owned();
        if n.z < 0.0 {
            n = -n;
        }
        (n.norm() > 0.5).then(|| Plane { n, d: n.dot(&mean) })
    }

    /// Disparity of the face at image point `at`: a least-squares affine fit
    /// `disp = a u + b v + c` over the plane inliers (a plane in space is an
    /// affine function of disparity over a rectified image, so this is exact
    /// for a flat face), falling back to their mean when the inliers lie on
    /// a line.
    fn inlier_disparity_at(&self, at: [f32; 2]) -> f64 {
        let inl = || {
            self.samples
                .iter()
                .zip(&self.inliers)
                .filter(|(_, &i)| i)
                .map(|(s, _)| s)
        };
        let count = inl().count().max(1) as f64;
        let (mu, mv, md) = inl().fold((0.0, 0.0, 0.0), |(a, b, c), s| {
            (
                a + f64::from(s.u),
                b + f64::from(s.v),
                c + f64::from(s.disp),
            )
        });
        let (mu, mv, md) = (mu / count, mv / count, md / count);
        let (mut m, mut r) = (
            nalgebra::Matrix2::<f64>::zeros(),
            nalgebra::Vector2::<f64>::zeros(),
        );
        for s in inl() {
            let q = nalgebra::Vector2::new(f64::from(s.u) - mu, f64::from(s.v) - mv);
            m += q * q.transpose();
            r += q * (f64::from(s.disp) - md);
        }
        let offset = nalgebra::Vector2::new(f64::from(at[0]) - mu, f64::from(at[1]) - mv);
        // A near-singular system means the inliers lie on a line: no slope.
        match m.determinant() > 1e-6 * (m.trace() * m.trace()).max(1e-12) {
            true => m.lu().solve(&r).map_or(md, |g| md + g.dot(&offset)),
            false => md,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::vision::instance::{BBox, CubeClass, Mask};

    /// A rectified pair looking straight down from `height` mm above the
    /// stage: focal length `f` px, baseline mm, principal point `c`; x, y in
    /// mm from the point under the principal point, along the image axes.
    pub(crate) struct DownCamera {
        pub f: f32,
        pub baseline: f32,
        pub height: f32,
        pub c: [f32; 2],
    }

    impl DownCamera {
        pub(crate) fn standard() -> Self {
            Self {
                f: 1600.0,
                baseline: 160.0,
                height: 400.0,
                c: [640.0, 512.0],
            }
        }

        /// Disparity in 1/16 px of a point at height `z` above the stage.
        pub(crate) fn disp16(&self, z: f32) -> f32 {
            16.0 * self.f * self.baseline / (self.height - z)
        }
    }

    impl PointMap for DownCamera {
        fn point(&self, u: f32, v: f32, disp16: u16) -> Option<[f32; 3]> {
            (disp16 > 0 && disp16 != INVALID_DISPARITY).then(|| {
                let depth = 16.0 * self.f * self.baseline / f32::from(disp16);
                let x = (u - self.c[0]) * depth / self.f;
                let y = (v - self.c[1]) * depth / self.f;
                [x, y, self.height - depth]
            })
        }
    }

    fn square_instance(x0: u32, y0: u32, side: u32) -> Instance {
        rect_instance(x0, y0, side, side)
    }

    fn rect_instance(x0: u32, y0: u32, width: u32, height: u32) -> Instance {
        let bbox = BBox {
            x0,
            y0,
            x1: x0 + width,
            y1: y0 + height,
        };
        Instance {
            id: 1,
            class: CubeClass::Edge10,
            score: 1.0,
            bbox,
            mask: Mask::from_fn(bbox, |_, _| true),
        }
    }

    /// Disparity image of a flat face at `z(u, v)`, with `noise(u, v)` added
    /// in 1/16 px and pixels where `hole(u, v)` invalid.
    fn disparity(
        cam: &DownCamera,
        z: impl Fn(u32, u32) -> f32,
        noise: impl Fn(u32, u32) -> f32,
        hole: impl Fn(u32, u32) -> bool,
    ) -> Vec<u16> {
        let (w, h) = (1280u32, 1024u32);
        let mut out = vec![0u16; (w * h) as usize];
        for v in 400..600 {
            for u in 500..700 {
                out[(v * w + u) as usize] = match hole(u, v) {
                    true => INVALID_DISPARITY,
                    false => (cam.disp16(z(u, v)) + noise(u, v)).round() as u16,
                };
            }
        }
        out
    }

    fn hash(u: u32, v: u32) -> f32 {
        let h = (u.wrapping_mul(73_856_093) ^ v.wrapping_mul(19_349_663)) % 1000;
        h as f32 / 1000.0
    }

    fn fuse(method: DepthMethod, disp: &[u16], inst: &Instance) -> FaceDepth {
        let params = FuseParams {
            method,
            ..FuseParams::default()
        };
        fuse_with(params, disp, inst)
    }

    fn fuse_with(params: FuseParams, disp: &[u16], inst: &Instance) -> FaceDepth {
        let cam = DownCamera::standard();
        let view = DisparityView::new(1280, 1024, disp).unwrap();
        Fuser::new(params).unwrap().fuse(inst, &view, &cam).unwrap()
    }

    fn fused(f: FaceDepth) -> FusedFace {
        match f {
            FaceDepth::Fused(face) => face,
            FaceDepth::Flagged(flag) => panic!("flagged: {flag:?}"),
        }
    }

    #[test]
    fn mode_ignores_holes_and_outliers_where_the_mean_does_not() {
        let cam = DownCamera::standard();
        let inst = square_instance(560, 460, 40);
        // A face at 20 mm, small noise, a quarter of the pixels missing and
        // a tenth of them blunders 8 mm too high (a neighbour's edge).
        let disp = disparity(
            &cam,
            |u, v| if hash(u, v) < 0.1 { 28.0 } else { 20.0 },
            |u, v| 0.6 * (hash(v, u) - 0.5),
            |u, v| hash(u + 7, v) < 0.25,
        );
        let mode = fused(fuse(DepthMethod::Mode, &disp, &inst));
        assert!((mode.z_mm - 20.0).abs() < 0.05, "mode z {}", mode.z_mm);
        assert!(
            mode.confidence > 0.85 && mode.confidence < 0.95,
            "{}",
            mode.confidence
        );
        assert!(mode.valid_pixels < mode.mask_pixels && mode.mask_pixels == 1600);
        let mean = fused(fuse(DepthMethod::Mean, &disp, &inst));
        assert!(mean.z_mm > 20.5, "the mean is pulled up: {}", mean.z_mm);
        let plane = fused(fuse(DepthMethod::Plane, &disp, &inst));
        assert!((plane.z_mm - 20.0).abs() < 0.05 && plane.tilt_deg < 0.5);
        // Centre: pixel (579.5, 479.5) at 20 mm: depth 380 mm.
        let want = [
            (579.5 - 640.0) * 380.0 / 1600.0,
            (479.5 - 512.0) * 380.0 / 1600.0,
        ];
        for (got, want) in mode.centre_mm.iter().zip(want) {
            assert!((got - want).abs() < 0.02, "{got} vs {want}");
        }
    }

    #[test]
    fn depth_near_a_bin_edge_is_not_pulled_to_the_bin_centre() {
        let cam = DownCamera::standard();
        let inst = square_instance(560, 460, 40);
        let disp = disparity(
            &cam,
            |_, _| 10.02,
            |u, v| 2.0 * (hash(u, v) - 0.5),
            |_, _| false,
        );
        let mode = fused(fuse(DepthMethod::Mode, &disp, &inst));
        assert!((mode.z_mm - 10.02).abs() < 0.03, "mode z {}", mode.z_mm);
    }

    #[test]
    fn tilted_face_reports_its_tilt() {
        let cam = DownCamera::standard();
        let inst = square_instance(560, 460, 40);
        // 0.1 mm per px at this height is about 0.24 mm; slope 0.25 mm/px in u.
        let slope = 0.25f32;
        let disp = disparity(
            &cam,
            |u, _| 20.0 + slope * (u as f32 - 580.0),
            |_, _| 0.0,
            |_, _| false,
        );
        let plane = fused(fuse(DepthMethod::Plane, &disp, &inst));
        let mm_per_px = (400.0 - 20.0) / 1600.0;
        let want = (slope / mm_per_px).atan().to_degrees();
        assert!(
            (plane.tilt_deg - want).abs() < 1.5,
            "tilt {} want {want}",
            plane.tilt_deg
        );
        assert!((plane.z_mm - 20.0).abs() < 0.3, "z {}", plane.z_mm);
    }

    /// The trials' counting: exact when it answers, and it gives up only on
    /// a plane that cannot beat the count to beat.
    #[test]
    fn counting_stops_only_for_planes_that_cannot_win() {
        // 1000 points, a share of them on the plane z = 10 + 0.1 x.
        let points: Vec<[f32; 3]> = (0..1000)
            .map(|i| {
                let (x, y) = ((i % 40) as f32, (i / 40) as f32);
                let z = 10.0 + 0.1 * x + if i % 3 == 0 { 2.0 * hash(i, 7) } else { 0.0 };
                [x, y, z]
            })
            .collect();
        let coords: [Vec<f64>; 3] =
            std::array::from_fn(|a| points.iter().map(|p| f64::from(p[a])).collect());
        let n = Vector3::new(-0.1, 0.0, 1.0).normalize();
        for plane in [
            Plane { n, d: n.z * 10.0 },
            Plane {
                n: Vector3::z(),
                d: 11.0,
            },
        ] {
            let exact = points.iter().filter(|&&p| plane.distance(p) <= 0.5).count();
            assert_eq!(count_within(&coords, &plane, 0.5, None), Some(exact));
            for to_beat in [0, exact / 2, exact - 1, exact, exact + 1, 999, 1000] {
                match count_within(&coords, &plane, 0.5, Some(to_beat)) {
                    Some(c) => assert_eq!(c, exact, "to beat {to_beat}"),
                    None => assert!(exact <= to_beat, "gave up on {exact} > {to_beat}"),
                }
            }
            // It gives up early on a plane far behind.
            assert_eq!(count_within(&coords, &plane, 0.5, Some(1000)), None);
        }
    }

    #[test]
    fn too_few_depths_are_flagged_not_guessed() {
        let cam = DownCamera::standard();
        let inst = square_instance(560, 460, 10);
        let disp = disparity(&cam, |_, _| 20.0, |_, _| 0.0, |u, v| (u + v) % 5 != 0);
        match fuse(DepthMethod::Mode, &disp, &inst) {
            FaceDepth::Flagged(DepthFlag::TooFewDepths {
                valid_pixels: 20,
                mask_pixels: 100,
                required: 30,
            }) => {}
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn depths_spread_over_several_heights_are_flagged_not_guessed() {
        let cam = DownCamera::standard();
        let inst = square_instance(560, 460, 40);
        // A mask over a steep side face: heights from 10 to 20 mm across it,
        // no height holding more than a few per cent of the depths.
        let disp = disparity(
            &cam,
            |u, _| 10.0 + (u as f32 - 560.0) / 4.0,
            |_, _| 0.0,
            |_, _| false,
        );
        match fuse(DepthMethod::Mode, &disp, &inst) {
            FaceDepth::Flagged(DepthFlag::Spread {
                confidence,
                required,
            }) => assert!(confidence < 0.1 && required == 0.3, "{confidence}"),
            other => panic!("{other:?}"),
        }
        // Two heights, half the mask each (a face and its neighbour under
        // one mask): half the depths agree, above the limit, so the face
        // keeps a depth and the plan's shape checks decide.
        let disp = disparity(
            &cam,
            |u, _| if u < 580 { 10.0 } else { 20.0 },
            |_, _| 0.0,
            |_, _| false,
        );
        assert!(matches!(
            fuse(DepthMethod::Mode, &disp, &inst),
            FaceDepth::Fused(_)
        ));
    }

    /// A mask over a side face and a strip of the top face beside it: the
    /// side's depths, on a plane tilted about 70 degrees, are most of the
    /// mask; the strip's 40 % make the mode (not spread), but no top face
    /// is that steep, so the depth is flagged.
    #[test]
    fn a_sliver_with_only_smeared_depths_is_flagged_not_guessed() {
        // A lower face shows a 12 px sliver beside a taller neighbour. Its
        // own depths are lost; the matcher smeared the neighbour's height
        // (20 mm) 6 px over the border into it.
        let params = FuseParams {
            border_margin_px: [8, 6],
            ..FuseParams::default()
        };
        let sliver = rect_instance(560, 460, 12, 60);
        let cam = DownCamera::standard();
        let disp = disparity(&cam, |_, _| 20.0, |_, _| 0.0, |u, _| u < 566);
        assert_eq!(
            fuse_with(params.clone(), &disp, &sliver),
            FaceDepth::Flagged(DepthFlag::OnlyNearBorder {
                inside: 0,
                required: 30,
                margin_px: [8, 6]
            })
        );
        // A whole face keeps its depth under the same margin.
        let face = square_instance(560, 460, 40);
        let z = fused(fuse_with(params, &disp, &face)).z_mm;
        assert!((z - 20.0).abs() < 0.1, "{z}");
    }

    #[test]
    fn depths_on_a_side_face_are_flagged_not_guessed() {
        let cam = DownCamera::standard();
        let inst = square_instance(560, 460, 40);
        let side = |u: u32, _| match u < 576 {
            true => 10.0,
            false => 10.0 + (u - 576) as f32 * 0.7,
        };
        let disp = disparity(&cam, side, |_, _| 0.0, |_, _| false);
        match fuse(DepthMethod::Mode, &disp, &inst) {
            FaceDepth::Flagged(DepthFlag::Steep {
                tilt_deg,
                limit_deg,
            }) => assert!(
                tilt_deg > 60.0 && limit_deg == MAX_TOP_FACE_TILT_DEG,
                "{tilt_deg}"
            ),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(matches!(
            DisparityView::new(4, 4, &[0; 15]),
            Err(FuseError::DisparitySize { len: 15, .. })
        ));
        let params = FuseParams {
            bin_width_mm: 0.0,
            ..FuseParams::default()
        };
        assert!(matches!(
            Fuser::new(params),
            Err(FuseError::Param {
                name: "bin_width_mm",
                ..
            })
        ));
        let disp = [0u16; 16];
        let view = DisparityView::new(4, 4, &disp).unwrap();
        let err = Fuser::new(FuseParams::default()).unwrap().fuse(
            &square_instance(2, 2, 4),
            &view,
            &DownCamera::standard(),
        );
        assert_eq!(
            err,
            Err(FuseError::MaskOutsideImage {
                id: 1,
                width: 4,
                height: 4
            })
        );
    }
}
