//! Fixed-point stereo matching: census (9 x 7) Hamming costs, semi-global
//! aggregation over 4 paths (in two passes, or in one: [`Paths`]) or 8 in u16, winner-take-all, parabola subpixel
//! to 1/16 px, uniqueness, left-right check and speckle removal.
//!
//! Input: a rectified grey pair. Output: disparity in 1/16 px (`u16`), with
//! [`INVALID_DISPARITY`] where unknown. Only the band `[dmin, dmax)` and the
//! region of interest are searched; every buffer is allocated by
//! [`StereoMatcher::new`] and reused by [`StereoMatcher::compute`].
//!
//! Threads split the ROI rows into one band each; a band also aggregates
//! `overlap_rows` rows beyond its edges so that the vertical paths are warm
//! where its output starts. The result is deterministic for a given thread
//! count (and identical on every backend), but not across thread counts at
//! the band seams. The worker threads are started once, with the matcher
//! (see `pool`), and a steady-state frame allocates nothing.

pub mod census;
mod half;
mod pool;
mod sgm;
pub mod simd;
mod speckle;

pub use crate::vision::fuse::INVALID_DISPARITY;
pub use sgm::MAX_P2;
use simd::Backend;

/// Why a matcher could not be set up or run.
#[derive(Debug, thiserror::Error)]
pub enum StereoError {
    #[error("disparity band [{dmin}, {dmax}) is empty or reaches past {MAX_DISPARITY_PX} px")]
    BadBand { dmin: u16, dmax: u16 },
    #[error("region of interest x {x0}..{x1}, y {y0}..{y1} is empty inside a {width}x{height} image with band [{dmin}, {dmax})")]
    EmptyRoi {
        x0: usize,
        x1: usize,
        y0: usize,
        y1: usize,
        width: usize,
        height: usize,
        dmin: u16,
        dmax: u16,
    },
    #[error("{what}: expected {expected} pixels ({width}x{height}), got {got}")]
    WrongSize {
        what: &'static str,
        expected: usize,
        got: usize,
        width: usize,
        height: usize,
    },
    #[error("bad parameter {name}: {message}")]
    BadParam { name: &'static str, message: String },
    #[error("backend {0:?} is not supported by this CPU")]
    Unsupported(Backend),
}

/// The largest `dmax`: the output in 1/16 px must fit in `u16` below
/// [`INVALID_DISPARITY`] (4000 x 16 = 64 000). A bound on the band's width
/// alone would let a narrow band far out wrap its disparities around.
const MAX_DISPARITY_PX: u16 = 4000;

/// The searched disparity range `[dmin, dmax)` in whole pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Band {
    pub dmin: u16,
    pub dmax: u16,
}

/// Region of interest in the left rectified image: columns `[x0, x1)`, rows
/// `[y0, y1)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Roi {
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
}

impl Roi {
    pub fn full(width: usize, height: usize) -> Roi {
        Roi {
            x0: 0,
            y0: 0,
            x1: width,
            y1: height,
        }
    }

    /// Shrink to the pixels the kernel can match. The two-pass kernels
    /// (four and eight paths) match every pixel with a searched `d` inside
    /// the right image (`x >= dmin`): a disparity past the image's edge
    /// costs as a padding lane and never wins. The one-pass kernel
    /// ([`Paths::FourDown`]) needs the whole band inside: `x - d >= 0` for
    /// every searched `d`.
    ///
    /// Why the two-pass kernels do not: with a band as wide as the cell's
    /// working volume makes it (about 280 px at the default rig), the
    /// strip left of `dmax` is the bin's near side, where the true
    /// disparities are small; clipped, it had no depth at all.
    pub fn clip(self, width: usize, height: usize, band: Band, paths: Paths) -> Roi {
        let first = match paths {
            Paths::FourDown => band.dmax.saturating_sub(1),
            Paths::Four | Paths::Eight => band.dmin,
        };
        Roi {
            x0: self.x0.max(usize::from(first)),
            y0: self.y0,
            x1: self.x1.min(width),
            y1: self.y1.min(height),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.x0 >= self.x1 || self.y0 >= self.y1
    }
}

/// The resolution the pair is matched at; the output is always full size.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Resolution {
    #[default]
    Full,
    /// 2 x 2 averaged, band and ROI halved, disparity doubled back (see `half`).
    Half,
}

/// Aggregation paths.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Paths {
    /// Left to right, right to left, from above and from below: a pass down
    /// and a pass up.
    Four,
    /// Left to right, right to left, from above and from above-left: all
    /// four arrive from the rows above, so one pass down the image does it,
    /// with nothing stored between the rows (about 1.5-2x faster than
    /// `Four`). Information only flows downwards: on the twin one partly
    /// hidden face in 1182 got a 1.4 mm depth error that `Four` does not
    /// make (docs/stereo.md), so the cell keeps `Four`.
    FourDown,
    /// All eight neighbours: a pass down and a pass up.
    Eight,
}

/// Penalties of a path step between two pixels whose intensities differ by
/// less than `step` grey levels (Hirschmueller's intensity-adaptive
/// penalties, in two levels): on low-texture surfaces census costs are
/// mostly noise, and only strong smoothing keeps the disparity from
/// wandering by a pixel or two, while at an intensity edge, where depth
/// edges are, the weak `p1`/`p2` keep the discontinuity sharp.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlatPenalties {
    pub step: u8,
    pub p1: u16,
    pub p2: u16,
}

/// Matching parameters. Costs are in census bits (0..=62 per pixel).
#[derive(Clone, Debug, PartialEq)]
pub struct StereoParams {
    /// Penalty for a one-pixel disparity step along a path.
    pub p1: u16,
    /// Penalty for a larger step (at most [`MAX_P2`], so that path costs fit a byte).
    pub p2: u16,
    /// Stronger penalties where the image is flat, or `None`.
    pub flat: Option<FlatPenalties>,
    pub paths: Paths,
    /// The best cost must beat every non-adjacent disparity by this margin,
    /// percent (0 disables).
    pub uniqueness_percent: u8,
    /// Left-right check tolerance in whole pixels (`None` disables).
    pub lr_max_diff: Option<u16>,
    /// Regions smaller than this many pixels are removed (0 disables).
    pub speckle_size: usize,
    /// Neighbours within this many 1/16 px belong to one region.
    pub speckle_range: u16,
    /// Worker threads (row bands).
    pub threads: usize,
    /// Extra rows each band aggregates beyond its edges.
    pub overlap_rows: usize,
    pub resolution: Resolution,
}

impl Default for StereoParams {
    fn default() -> Self {
        StereoParams {
            // Tuned on Middlebury Motorcycle (bench/compare_stereo.py); the
            // flat penalties also on the twin's renders (docs/stereo.md,
            // round 6).
            p1: 14,
            p2: 96,
            flat: Some(FlatPenalties {
                step: 4,
                p1: 120,
                p2: 193,
            }),
            paths: Paths::Four,
            uniqueness_percent: 5,
            lr_max_diff: Some(1),
            speckle_size: 100,
            speckle_range: 32,
            threads: 1,
            overlap_rows: 24,
            resolution: Resolution::Full,
        }
    }
}

/// A matcher for one image size, band and ROI, owning all its buffers and
/// its worker threads.
pub struct StereoMatcher {
    /// What is matched: the full pair, or its half-size copy in `half`.
    geometry: sgm::Geometry,
    half: Option<half::HalfScale>,
    backend: Backend,
    speckle_size: usize,
    speckle_range: u16,
    /// The last band, matched on the calling thread.
    own: BandWorker,
    /// One thread per other band.
    pool: pool::Pool,
    speckle: speckle::SpeckleFilter,
}

/// Everything one band needs: its rows and its buffers.
pub(crate) struct BandWorker {
    geometry: sgm::Geometry,
    params: StereoParams,
    backend: Backend,
    /// Output rows `[start, end)`.
    rows: (usize, usize),
    workspace: sgm::Workspace,
}

impl BandWorker {
    /// Match this band (with its overlap) into `mine`, its rows of the output.
    fn run(&mut self, left: &[u8], right: &[u8], mine: &mut [u16]) {
        let (g, overlap) = (&self.geometry, self.params.overlap_rows);
        let (a, b) = self.rows;
        // One-pass paths all come from above; the others also from below.
        let below = match self.params.paths {
            Paths::FourDown => 0,
            Paths::Four | Paths::Eight => overlap,
        };
        let (ys, ye) = (
            a.saturating_sub(overlap).max(g.roi.y0),
            (b + below).min(g.roi.y1),
        );
        dispatch(
            self.backend,
            g,
            &self.params,
            &mut self.workspace,
            left,
            right,
            ys,
            ye,
            a,
            mine,
        );
    }

    /// This band's rows of the output image `out` of `pixels` elements.
    ///
    /// # Safety
    /// `out` is valid for `pixels` elements for `'a`, and nothing else
    /// accesses this band's rows meanwhile.
    unsafe fn rows_of<'a>(&self, out: *mut u16, pixels: usize) -> &'a mut [u16] {
        let w = self.geometry.width;
        let (a, b) = self.rows;
        assert!(b * w <= pixels, "band rows outside the output image");
        // SAFETY: in bounds (checked above); exclusive by the caller's contract.
        unsafe { std::slice::from_raw_parts_mut(out.add(a * w), (b - a) * w) }
    }
}

impl StereoMatcher {
    /// Set up for `width` x `height` rectified images; `roi` is clipped so
    /// that every searched match lies inside the right image.
    pub fn new(
        width: usize,
        height: usize,
        band: Band,
        roi: Roi,
        params: StereoParams,
    ) -> Result<Self, StereoError> {
        Self::with_backend(width, height, band, roi, params, Backend::detect())
    }

    /// As [`StereoMatcher::new`] with a chosen instruction set.
    pub fn with_backend(
        width: usize,
        height: usize,
        band: Band,
        roi: Roi,
        params: StereoParams,
        backend: Backend,
    ) -> Result<Self, StereoError> {
        if band.dmin >= band.dmax || band.dmax > MAX_DISPARITY_PX {
            return Err(StereoError::BadBand {
                dmin: band.dmin,
                dmax: band.dmax,
            });
        }
        let penalties = |name, p1: u16, p2: u16| {
            if p2 > MAX_P2 || p1 > p2 {
                return Err(StereoError::BadParam {
                    name,
                    message: format!("need p1 <= p2 <= {MAX_P2}, got p1 = {p1}, p2 = {p2}"),
                });
            }
            Ok(())
        };
        penalties("p1/p2", params.p1, params.p2)?;
        if let Some(f) = params.flat {
            penalties("flat p1/p2", f.p1, f.p2)?;
        }
        if params.uniqueness_percent >= 100 {
            return Err(StereoError::BadParam {
                name: "uniqueness",
                message: "must be below 100 %".into(),
            });
        }
        if params.threads == 0 {
            return Err(StereoError::BadParam {
                name: "threads",
                message: "must be at least 1".into(),
            });
        }
        if !backend.is_supported() {
            return Err(StereoError::Unsupported(backend));
        }
        let half =
            (params.resolution == Resolution::Half).then(|| half::HalfScale::new(width, height));
        let (width, height, band, roi) = match &half {
            Some(h) => {
                let (w, h2) = h.size();
                (
                    w,
                    h2,
                    half::HalfScale::band(band),
                    half::HalfScale::roi(roi),
                )
            }
            None => (width, height, band, roi),
        };
        let clipped = roi.clip(width, height, band, params.paths);
        if clipped.is_empty() {
            return Err(StereoError::EmptyRoi {
                x0: clipped.x0,
                x1: clipped.x1,
                y0: clipped.y0,
                y1: clipped.y1,
                width,
                height,
                dmin: band.dmin,
                dmax: band.dmax,
            });
        }
        let geometry = sgm::Geometry {
            width,
            height,
            roi: clipped,
            band,
        };
        let rows = clipped.y1 - clipped.y0;
        let threads = params.threads.min(rows);
        let mut workers: Vec<BandWorker> = (0..threads)
            .map(|t| {
                let (a, b) = (
                    clipped.y0 + rows * t / threads,
                    clipped.y0 + rows * (t + 1) / threads,
                );
                BandWorker {
                    geometry,
                    params: params.clone(),
                    backend,
                    rows: (a, b),
                    workspace: sgm::Workspace::new(
                        &geometry,
                        b - a + 2 * params.overlap_rows,
                        &params,
                    ),
                }
            })
            .collect();
        let own = workers.pop().expect("at least one thread");
        Ok(StereoMatcher {
            geometry,
            half,
            backend,
            speckle_size: params.speckle_size,
            speckle_range: params.speckle_range,
            own,
            pool: pool::Pool::new(workers),
            speckle: speckle::SpeckleFilter::new(width, height),
        })
    }

    /// The region actually matched (after clipping), in full-size pixels.
    pub fn roi(&self) -> Roi {
        let r = self.geometry.roi;
        match self.half {
            Some(_) => Roi {
                x0: 2 * r.x0,
                y0: 2 * r.y0,
                x1: 2 * r.x1,
                y1: 2 * r.y1,
            },
            None => r,
        }
    }

    /// The searched band, in full-size pixels.
    pub fn band(&self) -> Band {
        let b = self.geometry.band;
        match self.half {
            Some(_) => Band {
                dmin: 2 * b.dmin,
                dmax: 2 * b.dmax,
            },
            None => b,
        }
    }

    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// Match a rectified grey pair (row-major, `width` bytes per row) into
    /// `out` (1/16 px; [`INVALID_DISPARITY`] outside the ROI and where no
    /// reliable match was found).
    pub fn compute(
        &mut self,
        left: &[u8],
        right: &[u8],
        out: &mut [u16],
    ) -> Result<(), StereoError> {
        let g = self.geometry;
        let (width, height) = match &self.half {
            Some(h) => h.full_size(),
            None => (g.width, g.height),
        };
        for (what, got) in [
            ("left image", left.len()),
            ("right image", right.len()),
            ("disparity output", out.len()),
        ] {
            if got != width * height {
                return Err(StereoError::WrongSize {
                    what,
                    expected: width * height,
                    got,
                    width,
                    height,
                });
            }
        }
        let StereoMatcher {
            half,
            own,
            pool,
            speckle,
            speckle_size,
            speckle_range,
            ..
        } = self;
        let mut match_pair = |left: &[u8], right: &[u8], out: &mut [u16]| {
            out[..g.roi.y0 * g.width].fill(INVALID_DISPARITY);
            out[g.roi.y1 * g.width..].fill(INVALID_DISPARITY);
            pool.run(left, right, out, own);
            speckle.apply(out, *speckle_size, *speckle_range);
        };
        match half {
            Some(h) => {
                let (l, r, d) = h.shrink(left, right);
                match_pair(l, r, d);
                h.expand(out);
            }
            None => match_pair(left, right, out),
        }
        Ok(())
    }
}

/// Run one band on the chosen backend.
#[allow(clippy::too_many_arguments)]
fn dispatch(
    backend: Backend,
    g: &sgm::Geometry,
    params: &StereoParams,
    ws: &mut sgm::Workspace,
    left: &[u8],
    right: &[u8],
    y_start: usize,
    y_end: usize,
    out_start: usize,
    out: &mut [u16],
) {
    match backend {
        // SAFETY: the scalar backend needs no special instructions.
        Backend::Scalar => unsafe {
            sgm::match_band::<simd::Scalar>(
                g, params, ws, left, right, y_start, y_end, out_start, out,
            )
        },
        // SAFETY: `with_backend` checked that the CPU supports the backend.
        #[cfg(target_arch = "x86_64")]
        Backend::Avx2 => unsafe {
            band_avx2(g, params, ws, left, right, y_start, y_end, out_start, out)
        },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Backend::Avx512 => unsafe {
            band_avx512(g, params, ws, left, right, y_start, y_end, out_start, out)
        },
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt,bmi1")]
#[allow(clippy::too_many_arguments)]
unsafe fn band_avx2(
    g: &sgm::Geometry,
    params: &StereoParams,
    ws: &mut sgm::Workspace,
    left: &[u8],
    right: &[u8],
    y_start: usize,
    y_end: usize,
    out_start: usize,
    out: &mut [u16],
) {
    // SAFETY: this function only runs where AVX2, POPCNT and BMI1 were detected.
    unsafe {
        sgm::match_band::<simd::Avx2>(g, params, ws, left, right, y_start, y_end, out_start, out)
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512bitalg,avx512vbmi2,avx2,popcnt,bmi1")]
#[allow(clippy::too_many_arguments)]
unsafe fn band_avx512(
    g: &sgm::Geometry,
    params: &StereoParams,
    ws: &mut sgm::Workspace,
    left: &[u8],
    right: &[u8],
    y_start: usize,
    y_end: usize,
    out_start: usize,
    out: &mut [u16],
) {
    // SAFETY: this function only runs where AVX-512 F, BW, BITALG and VBMI2,
    // POPCNT and BMI1 were detected.
    unsafe {
        sgm::match_band::<simd::Avx512>(g, params, ws, left, right, y_start, y_end, out_start, out)
    }
}

#[cfg(test)]
mod tests;
