//! `pickcell stereo`: match one stereo pair into a PFM disparity map, and
//! `pickcell bench stereo`: time the matcher on a pair.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context};
use serde::Serialize;

use crate::vision::depth::Reprojector;
use crate::vision::pfm::Pfm;
use crate::vision::rectify::{Rectification, WorkingVolume, DEFAULT_ALPHA};
use crate::vision::stereo::simd::Backend;
use crate::vision::stereo::{
    Band, FlatPenalties, Paths, Resolution, Roi, StereoMatcher, StereoParams, INVALID_DISPARITY,
};

/// Match a stereo pair: census + semi-global matching in fixed point.
///
/// Writes the left disparity as PFM (Middlebury: rows bottom to top, +inf
/// where unknown). Inputs are rectified grey or colour PNGs, or raw camera
/// images together with --calib (then they are rectified first).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Left image (PNG).
    #[arg(long)]
    pub left: PathBuf,
    /// Right image (PNG).
    #[arg(long)]
    pub right: PathBuf,
    /// Calibration (TOML): the images are raw and get rectified first
    /// (OpenCV stereoRectify conventions, alpha = -1).
    #[arg(long)]
    pub calib: Option<PathBuf>,
    #[command(flatten)]
    pub matcher: MatcherArgs,
    /// Output disparity (PFM, pixels).
    #[arg(long)]
    pub out: PathBuf,
    /// Optional false-colour preview (PNG; black where unknown).
    #[arg(long)]
    pub preview: Option<PathBuf>,
}

/// The matcher settings shared by `stereo` and `bench stereo`.
#[derive(Debug, clap::Args)]
pub struct MatcherArgs {
    /// Smallest searched disparity, px (the band is [dmin, dmax)); with
    /// --calib and --bin it is derived from the bin.
    #[arg(long, required_unless_present = "bin")]
    pub dmin: Option<u16>,
    /// One past the largest searched disparity, px.
    #[arg(long, required_unless_present = "bin")]
    pub dmax: Option<u16>,
    /// Working volume "cx,cy,width,depth,floor_z,rim_z" (cell-frame bin
    /// centre and size, floor and rim heights above the stage, mm): derive
    /// band and ROI from it through the calibration (needs --calib).
    #[arg(long, value_parser = parse_bin)]
    pub bin: Option<WorkingVolume>,
    /// Margin around the derived band and ROI, px.
    #[arg(long, default_value_t = 8.0)]
    pub margin: f64,
    /// Region of interest "x0,y0,x1,y1" in the left rectified image
    /// (default: whole image; always clipped to x >= dmin, and to
    /// x >= dmax - 1 with `--paths four-down`).
    #[arg(long, value_parser = parse_roi)]
    pub roi: Option<Roi>,
    /// Worker threads (row bands).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Aggregation paths.
    #[arg(long, value_enum, default_value = "four")]
    pub paths: Paths,
    /// Match at full or half resolution (2 x 2 average; band and ROI
    /// halved; the disparity comes back at full size, doubled).
    #[arg(long, value_enum, default_value = "full")]
    pub resolution: Resolution,
    /// Small disparity step penalty (census bits).
    #[arg(long, default_value_t = StereoParams::default().p1)]
    pub p1: u16,
    /// Large disparity step penalty (census bits, at most 193).
    #[arg(long, default_value_t = StereoParams::default().p2)]
    pub p2: u16,
    /// Where the intensity step between a pixel and its predecessor on a
    /// path is below this many grey levels, the path uses --flat-p1 and
    /// --flat-p2 instead (0: the same penalties everywhere).
    #[arg(long, default_value_t = StereoParams::default().flat.map_or(0, |f| f.step))]
    pub flat_step: u8,
    /// P1 on flat steps (census bits).
    #[arg(long, default_value_t = StereoParams::default().flat.map_or(80, |f| f.p1))]
    pub flat_p1: u16,
    /// P2 on flat steps (census bits, at most 193).
    #[arg(long, default_value_t = StereoParams::default().flat.map_or(193, |f| f.p2))]
    pub flat_p2: u16,
    /// Uniqueness margin, percent (0 disables).
    #[arg(long, default_value_t = StereoParams::default().uniqueness_percent)]
    pub uniqueness: u8,
    /// Left-right check tolerance, px (negative disables).
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub lr_max_diff: i32,
    /// Remove regions of similar disparity smaller than this (0 disables).
    #[arg(long, default_value_t = StereoParams::default().speckle_size)]
    pub speckle_size: usize,
    /// Disparity tolerance inside one speckle region, px.
    #[arg(long, default_value_t = 2.0)]
    pub speckle_range: f32,
}

impl MatcherArgs {
    fn params(&self, threads: usize) -> anyhow::Result<StereoParams> {
        if !(0.0..4000.0).contains(&self.speckle_range) {
            bail!(
                "--speckle-range {} must be within 0..4000 px",
                self.speckle_range
            );
        }
        Ok(StereoParams {
            p1: self.p1,
            p2: self.p2,
            flat: (self.flat_step > 0).then_some(FlatPenalties {
                step: self.flat_step,
                p1: self.flat_p1,
                p2: self.flat_p2,
            }),
            paths: self.paths,
            uniqueness_percent: self.uniqueness,
            lr_max_diff: u16::try_from(self.lr_max_diff).ok(),
            speckle_size: self.speckle_size,
            speckle_range: (self.speckle_range * 16.0).round() as u16,
            threads,
            resolution: self.resolution,
            ..StereoParams::default()
        })
    }

    fn matcher(
        &self,
        setup: &Setup,
        threads: usize,
        backend: Backend,
    ) -> anyhow::Result<StereoMatcher> {
        let (width, height) = (setup.left.width, setup.left.height);
        let roi = setup.roi.unwrap_or(Roi::full(width, height));
        StereoMatcher::with_backend(
            width,
            height,
            setup.band,
            roi,
            self.params(threads)?,
            backend,
        )
        .context("setting up the stereo matcher")
    }
}

/// Comma-separated values; `what` names one in the error.
fn parse_list<T: std::str::FromStr>(text: &str, what: &str) -> Result<Vec<T>, String> {
    text.split(',')
        .map(|p| {
            p.trim()
                .parse::<T>()
                .map_err(|_| format!("{p:?} is not {what}"))
        })
        .collect()
}

fn parse_bin(text: &str) -> Result<WorkingVolume, String> {
    let v: Vec<f64> = parse_list(text, "a number")?;
    match v[..] {
        [cx, cy, w, d, floor, rim] if w > 0.0 && d > 0.0 && rim > floor => {
            Ok(WorkingVolume::rectangle([cx, cy], [w, d], floor, rim))
        }
        [_, _, _, _, _, _] => Err(format!(
            "{text:?}: need width, depth > 0 and rim_z > floor_z"
        )),
        _ => Err(format!(
            "{text:?}: expected cx,cy,width,depth,floor_z,rim_z"
        )),
    }
}

fn parse_roi(text: &str) -> Result<Roi, String> {
    let v: Vec<usize> = parse_list(text, "a pixel coordinate")?;
    match v[..] {
        [x0, y0, x1, y1] if x0 < x1 && y0 < y1 => Ok(Roi { x0, y0, x1, y1 }),
        [_, _, _, _] => Err(format!("{text:?}: need x0 < x1 and y0 < y1")),
        _ => Err(format!("{text:?}: expected x0,y0,x1,y1")),
    }
}

/// A grey image in memory.
pub struct Grey {
    pub width: usize,
    pub height: usize,
    pub pixels: Vec<u8>,
}

pub fn load_grey(path: &Path) -> anyhow::Result<Grey> {
    let img = image::open(path)
        .with_context(|| format!("reading image {}", path.display()))?
        .to_luma8();
    Ok(Grey {
        width: img.width() as usize,
        height: img.height() as usize,
        pixels: img.into_raw(),
    })
}

fn load_pair(left: &Path, right: &Path) -> anyhow::Result<(Grey, Grey)> {
    let (l, r) = (load_grey(left)?, load_grey(right)?);
    if (l.width, l.height) != (r.width, r.height) {
        bail!(
            "{} is {}x{} but {} is {}x{}: a stereo pair needs one size",
            left.display(),
            l.width,
            l.height,
            right.display(),
            r.width,
            r.height
        );
    }
    Ok((l, r))
}

/// A rectified pair with its band and ROI, and the rectification if the
/// pair was raw.
struct Setup {
    left: Grey,
    right: Grey,
    band: Band,
    roi: Option<Roi>,
    calibrated: Option<(calib::StereoRig, Rectification)>,
}

fn setup(
    left: &Path,
    right: &Path,
    calib: Option<&Path>,
    m: &MatcherArgs,
) -> anyhow::Result<Setup> {
    let (mut left_img, mut right_img) = load_pair(left, right)?;
    let mut band = None;
    let mut roi = m.roi;
    let mut calibrated = None;
    if let Some(calib) = calib {
        let rig = calib::StereoRig::load(calib)?;
        if (rig.left.width as usize, rig.left.height as usize) != (left_img.width, left_img.height)
        {
            bail!(
                "{} is for {}x{} images, {} is {}x{}",
                calib.display(),
                rig.left.width,
                rig.left.height,
                left.display(),
                left_img.width,
                left_img.height
            );
        }
        let mut rect = Rectification::new(&rig, DEFAULT_ALPHA)
            .with_context(|| format!("rectifying {}", calib.display()))?;
        if let Some(volume) = &m.bin {
            let (b, r) = rect
                .fit_working_volume(&rig, volume, m.margin)
                .with_context(|| format!("fitting the bin into the view of {}", calib.display()))?;
            band = Some(b);
            roi = roi.or(Some(r));
        }
        let (lmap, rmap) = rect.maps(&rig);
        let mut out = vec![0; left_img.pixels.len()];
        lmap.apply(&left_img.pixels, &mut out);
        std::mem::swap(&mut left_img.pixels, &mut out);
        rmap.apply(&right_img.pixels, &mut out);
        std::mem::swap(&mut right_img.pixels, &mut out);
        calibrated = Some((rig, rect));
    }
    let band = match (m.dmin, m.dmax) {
        (Some(dmin), Some(dmax)) => Band { dmin, dmax },
        _ => band.context("give --dmin and --dmax, or --calib with --bin")?,
    };
    Ok(Setup {
        left: left_img,
        right: right_img,
        band,
        roi,
        calibrated,
    })
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let setup = setup(
        &args.left,
        &args.right,
        args.calib.as_deref(),
        &args.matcher,
    )?;
    let mut matcher = args
        .matcher
        .matcher(&setup, args.matcher.threads, Backend::detect())?;
    let (left, right) = (&setup.left, &setup.right);
    let mut disp = vec![0; left.width * left.height];
    let start = Instant::now();
    matcher.compute(&left.pixels, &right.pixels, &mut disp)?;
    let elapsed = start.elapsed();
    Pfm::from_disparity16(left.width, left.height, &disp).save(&args.out)?;
    if let Some(path) = &args.preview {
        save_preview(path, left.width, left.height, &disp, matcher.band())?;
    }
    let valid = disp.iter().filter(|&&d| d != INVALID_DISPARITY).count();
    let roi = matcher.roi();
    println!(
        "{}: {}x{}, band [{}, {}), roi {},{},{},{}, {:.1} ms, {:.1} % of the roi valid",
        args.out.display(),
        left.width,
        left.height,
        matcher.band().dmin,
        matcher.band().dmax,
        roi.x0,
        roi.y0,
        roi.x1,
        roi.y1,
        elapsed.as_secs_f64() * 1e3,
        100.0 * valid as f64 / ((roi.x1 - roi.x0) * (roi.y1 - roi.y0)) as f64
    );
    Ok(ExitCode::SUCCESS)
}

/// Near is bright: disparity mapped over the band to a blue-red ramp.
fn save_preview(
    path: &Path,
    width: usize,
    height: usize,
    disp: &[u16],
    band: Band,
) -> anyhow::Result<()> {
    let (lo, hi) = (f32::from(band.dmin) * 16.0, f32::from(band.dmax) * 16.0);
    let mut img = image::RgbImage::new(width as u32, height as u32);
    for (p, &d) in img.pixels_mut().zip(disp) {
        if d != INVALID_DISPARITY {
            let t = ((f32::from(d) - lo) / (hi - lo)).clamp(0.0, 1.0);
            *p = image::Rgb([
                (255.0 * t) as u8,
                (255.0 * (1.0 - (2.0 * t - 1.0).abs())) as u8,
                (255.0 * (1.0 - t)) as u8,
            ]);
        }
    }
    img.save(path)
        .with_context(|| format!("writing preview {}", path.display()))
}

/// Time the stereo matcher on one rectified pair (best and median of N runs
/// per thread count, printed as JSON).
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Left image (PNG; rectified, or raw with --calib).
    #[arg(long)]
    pub left: PathBuf,
    /// Right image (PNG).
    #[arg(long)]
    pub right: PathBuf,
    /// Calibration (TOML): rectify the raw pair first (not timed).
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// Ground-truth depth of the raw left image (PFM, mm along the left
    /// optical axis, as `pickcell twin render` writes): report the depth
    /// error of the matched pixels (needs --calib).
    #[arg(long, requires = "calib")]
    pub truth_depth: Option<PathBuf>,
    #[command(flatten)]
    pub matcher: MatcherArgs,
    /// Thread counts to time, comma separated (overrides --threads).
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub thread_counts: Vec<usize>,
    /// Timed runs per setting (after one warm-up run).
    #[arg(long, default_value_t = 10)]
    pub runs: usize,
    /// Instruction set: auto, scalar, avx2 or avx512.
    #[arg(long, default_value = "auto")]
    pub backend: String,
    /// Also write the disparity of the first thread count (PFM).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write the rectified pair the matcher saw into this folder
    /// (`left.png`, `right.png`, `rectification.json` with Q, band and
    /// ROI), and with --truth-depth the true disparity of each rectified
    /// left pixel (`truth-disparity.pfm`, +inf where unknown), so that
    /// other matchers can be run and scored on the very same input
    /// (bench/compare_stereo.py --twin).
    #[arg(long)]
    pub save_rectified: Option<PathBuf>,
}

#[derive(Serialize)]
struct Timing {
    threads: usize,
    best_ms: f64,
    median_ms: f64,
    /// CPU time of the whole process (all threads) per frame, median: on
    /// a loaded machine steadier than the wall-clock time.
    cpu_median_ms: f64,
}

/// CPU time used by this process so far, ms.
fn process_cpu_ms() -> f64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::ProcessCPUTime);
    t.tv_sec as f64 * 1e3 + t.tv_nsec as f64 * 1e-6
}

#[derive(Serialize)]
struct Report {
    width: usize,
    height: usize,
    band: [u16; 2],
    roi: [usize; 4],
    backend: String,
    paths: String,
    runs: usize,
    timings: Vec<Timing>,
    valid_fraction_of_roi: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    depth_error_mm: Option<DepthError>,
}

#[derive(Serialize)]
struct DepthError {
    compared_pixels: usize,
    median_abs_mm: f64,
    p90_abs_mm: f64,
    within_1mm: f64,
}

/// Compare matched depths with the truth of the raw left image: each
/// matched rectified pixel goes back to the left camera, is projected into
/// the raw image and compared with the truth's depth there.
fn depth_error(setup: &Setup, disp: &[u16], truth: &Pfm) -> Option<DepthError> {
    let (rig, rect) = setup.calibrated.as_ref()?;
    let re = Reprojector::new(rig, rect);
    let w = setup.left.width;
    let mut errors: Vec<f64> = Vec::new();
    for (i, &d) in disp.iter().enumerate() {
        let (u, v) = ((i % w) as f64, (i / w) as f64);
        let Some(p_rect) = re.rectified(u, v, d) else {
            continue;
        };
        let p_left = nalgebra::Point3::from(rect.r1.transpose() * p_rect.coords);
        let Some(px) = rig.left.project(&p_left) else {
            continue;
        };
        let (x, y) = (px.x.round(), px.y.round());
        if x < 0.0 || y < 0.0 || x >= truth.width as f64 || y >= truth.height as f64 {
            continue;
        }
        let t = f64::from(truth.data[y as usize * truth.width + x as usize]);
        if t.is_finite() && t > 0.0 {
            errors.push((p_left.z - t).abs());
        }
    }
    if errors.is_empty() {
        return None;
    }
    errors.sort_by(f64::total_cmp);
    let n = errors.len();
    Some(DepthError {
        compared_pixels: n,
        median_abs_mm: errors[n / 2],
        p90_abs_mm: errors[n * 9 / 10],
        within_1mm: errors.iter().filter(|&&e| e <= 1.0).count() as f64 / n as f64,
    })
}

/// The true disparity (px) of every rectified left pixel: its ray goes
/// back into the raw left image, meets the truth's depth there (nearest
/// pixel), and the point is projected into both rectified views.
fn truth_disparity(setup: &Setup, truth: &Pfm) -> Option<Pfm> {
    let (rig, rect) = setup.calibrated.as_ref()?;
    let (w, h) = (setup.left.width, setup.left.height);
    let (f, cx, cy) = (rect.focal(), rect.p1[(0, 2)], rect.p1[(1, 2)]);
    let r1t = rect.r1.transpose();
    let mut data = vec![f32::INFINITY; w * h];
    for (i, out) in data.iter_mut().enumerate() {
        let (u, v) = ((i % w) as f64, (i / w) as f64);
        let ray = r1t * nalgebra::Vector3::new((u - cx) / f, (v - cy) / f, 1.0);
        if ray.z <= 1e-9 {
            continue;
        }
        let Some(px) = rig.left.project(&nalgebra::Point3::from(ray)) else {
            continue;
        };
        let (x, y) = (px.x.round(), px.y.round());
        if x < 0.0 || y < 0.0 || x >= truth.width as f64 || y >= truth.height as f64 {
            continue;
        }
        let t = f64::from(truth.data[y as usize * truth.width + x as usize]);
        if !(t.is_finite() && t > 0.0) {
            continue;
        }
        let p_left = nalgebra::Point3::from(ray * (t / ray.z));
        if let Some((_, d)) = rect.project_left(rig, &p_left) {
            *out = d as f32;
        }
    }
    Some(Pfm {
        width: w,
        height: h,
        data,
    })
}

#[derive(Serialize)]
struct SavedRectification {
    width: usize,
    height: usize,
    /// Rectified left pixel and disparity (u, v, d, 1) to the rectified
    /// left camera frame, homogeneous (mm); `None` for a pair given rectified.
    q: Option<[[f64; 4]; 4]>,
    band: [u16; 2],
    roi: [usize; 4],
}

/// See [`BenchArgs::save_rectified`].
fn save_rectified(dir: &Path, setup: &Setup, roi: Roi, truth: Option<&Pfm>) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    for (name, img) in [("left.png", &setup.left), ("right.png", &setup.right)] {
        let path = dir.join(name);
        image::GrayImage::from_raw(img.width as u32, img.height as u32, img.pixels.clone())
            .context("image buffer size")?
            .save(&path)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let q = setup
        .calibrated
        .as_ref()
        .map(|(_, rect)| std::array::from_fn(|r| std::array::from_fn(|c| rect.q[(r, c)])));
    let saved = SavedRectification {
        width: setup.left.width,
        height: setup.left.height,
        q,
        band: [setup.band.dmin, setup.band.dmax],
        roi: [roi.x0, roi.y0, roi.x1, roi.y1],
    };
    let path = dir.join("rectification.json");
    std::fs::write(&path, serde_json::to_string_pretty(&saved)?)
        .with_context(|| format!("writing {}", path.display()))?;
    if let Some(t) = truth.and_then(|t| truth_disparity(setup, t)) {
        t.save(&dir.join("truth-disparity.pfm"))?;
    }
    Ok(())
}

fn backend(name: &str) -> anyhow::Result<Backend> {
    Ok(match name {
        "auto" => Backend::detect(),
        "scalar" => Backend::Scalar,
        #[cfg(target_arch = "x86_64")]
        "avx2" => Backend::Avx2,
        #[cfg(target_arch = "x86_64")]
        "avx512" => Backend::Avx512,
        other => bail!("--backend {other:?}: expected auto, scalar, avx2 or avx512"),
    })
}

pub fn bench(args: BenchArgs) -> anyhow::Result<ExitCode> {
    let setup = setup(
        &args.left,
        &args.right,
        args.calib.as_deref(),
        &args.matcher,
    )?;
    let (left, right) = (&setup.left, &setup.right);
    let truth = args.truth_depth.as_deref().map(Pfm::load).transpose()?;
    if args.runs == 0 || args.thread_counts.is_empty() {
        bail!("need at least one run and one thread count");
    }
    let backend = backend(&args.backend)?;
    let mut disp = vec![0; left.width * left.height];
    let mut timings = Vec::new();
    let mut first = None;
    for &threads in &args.thread_counts {
        let mut matcher = args.matcher.matcher(&setup, threads, backend)?;
        matcher.compute(&left.pixels, &right.pixels, &mut disp)?;
        let mut cpu = Vec::with_capacity(args.runs);
        let mut ms: Vec<f64> = (0..args.runs)
            .map(|_| {
                let (start, cpu_start) = (Instant::now(), process_cpu_ms());
                matcher
                    .compute(&left.pixels, &right.pixels, &mut disp)
                    .map(|()| {
                        cpu.push(process_cpu_ms() - cpu_start);
                        start.elapsed().as_secs_f64() * 1e3
                    })
            })
            .collect::<Result<_, _>>()?;
        ms.sort_by(f64::total_cmp);
        cpu.sort_by(f64::total_cmp);
        timings.push(Timing {
            threads,
            best_ms: ms[0],
            median_ms: ms[ms.len() / 2],
            cpu_median_ms: cpu[cpu.len() / 2],
        });
        if first.is_none() {
            let roi = matcher.roi();
            let valid = disp.iter().filter(|&&d| d != INVALID_DISPARITY).count();
            let error = truth.as_ref().and_then(|t| depth_error(&setup, &disp, t));
            first = Some((
                roi,
                valid as f64 / ((roi.x1 - roi.x0) * (roi.y1 - roi.y0)) as f64,
                error,
            ));
            if let Some(out) = &args.out {
                Pfm::from_disparity16(setup.left.width, setup.left.height, &disp).save(out)?;
            }
            if let Some(dir) = &args.save_rectified {
                save_rectified(dir, &setup, roi, truth.as_ref())?;
            }
        }
    }
    let (roi, valid_fraction_of_roi, depth_error_mm) =
        first.expect("at least one thread count ran");
    let report = Report {
        width: left.width,
        height: left.height,
        band: [setup.band.dmin, setup.band.dmax],
        roi: [roi.x0, roi.y0, roi.x1, roi.y1],
        backend: format!("{backend:?}"),
        paths: format!("{:?}", args.matcher.paths),
        runs: args.runs,
        timings,
        valid_fraction_of_roi,
        depth_error_mm,
    };
    println!("{}", serde_json::to_string(&report)?);
    Ok(ExitCode::SUCCESS)
}
