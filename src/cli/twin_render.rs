//! `pickcell twin render` and `pickcell twin dataset`: the twin's cameras
//! from the command line.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use calib::StereoRig;
use nalgebra::{Isometry3, Point3, Vector3};
use twin::render::output::{render_pair, write_pair};
use twin::render::{ArmOccluder, RenderConfig, Renderer};
use twin::world::World;

/// Render a scene as the stereo rig sees it, with its ground truth.
#[derive(clap::Args, Debug)]
pub struct RenderArgs {
    /// Scene file (TOML), e.g. config/scenes/ref-10mm.toml.
    #[arg(long)]
    pub scene: PathBuf,
    /// Directory for left.png, right.png, calib.toml, truth.json, masks.png
    /// and depth.pfm (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Calibration to render with (calib.toml); default: the reference rig
    /// 300 mm above the bin centre.
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// Lights, surfaces and sensor (TOML with the keys of RenderConfig).
    #[arg(long)]
    pub render_config: Option<PathBuf>,
    /// Put the arm's tool tip at X,Y,Z (cell x, y; z above the stage, mm),
    /// so that the arm blocks part of the view.
    #[arg(long, value_parser = parse_point, value_name = "X,Y,Z")]
    pub arm: Option<Point3<f64>>,
    /// Render the pair this many times and report the fastest and the
    /// median time (a benchmark on a busy machine).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub repeat: u32,
}

fn parse_point(text: &str) -> Result<Point3<f64>, String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>().map_err(|e| format!("{s:?}: {e}")))
        .collect::<Result<_, _>>()?;
    match v[..] {
        [x, y, z] => Ok(Point3::new(x, y, z)),
        _ => Err(format!("expected X,Y,Z, got {} numbers", v.len())),
    }
}

/// The reference rig looking at the bin of `world`, or the given calibration.
pub fn rig_for(world: &World, calib: Option<&Path>) -> anyhow::Result<StereoRig> {
    match calib {
        Some(path) => Ok(StereoRig::load(path)?),
        None => {
            let [x, y] = world.bin.centre_mm;
            Ok(StereoRig::default_rig(Point3::new(x, y, world.stage_z_mm)))
        }
    }
}

pub fn load_render_config(path: Option<&Path>) -> anyhow::Result<RenderConfig> {
    let Some(path) = path else {
        return Ok(RenderConfig::default());
    };
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("{}", path.display()))
}

pub fn run_render(args: RenderArgs) -> anyhow::Result<ExitCode> {
    let world = twin::scene::load(&args.scene)?;
    let rig = rig_for(&world, args.calib.as_deref())?;
    let config = load_render_config(args.render_config.as_deref())?;
    let started = Instant::now();
    let renderer = Renderer::new(rig, config);
    let rays = started.elapsed();
    let arm = args.arm.map(|p| ArmOccluder {
        tool: Isometry3::new(p.coords, Vector3::zeros()),
    });
    let mut times = Vec::new();
    let mut pair = None;
    for _ in 0..args.repeat {
        let started = Instant::now();
        pair = Some(render_pair(&renderer, &world, arm.as_ref(), args.seed));
        times.push(started.elapsed().as_secs_f64() * 1e3);
    }
    let pair = pair.expect("repeat is at least 1");
    write_pair(&args.out, &renderer, &world, &pair)?;
    times.sort_by(f64::total_cmp);
    println!(
        "rendered {} cubes into {} (pixel rays {:.0} ms, pair with truth {:.0} ms fastest, {:.0} ms median of {})",
        world.cubes.len(),
        args.out.display(),
        rays.as_secs_f64() * 1e3,
        times[0],
        times[times.len() / 2],
        times.len()
    );
    Ok(ExitCode::SUCCESS)
}

/// Make training data for the top-face segmentation: random heaps under
/// randomised lighting, colours, textures, defects, camera pose, noise and
/// blur; left images with COCO instance masks of the visible top faces.
#[derive(clap::Args, Debug)]
pub struct DatasetArgs {
    /// Number of images.
    #[arg(long)]
    pub count: usize,
    /// Image i depends only on (seed, i).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Directory for images/, top_faces/, instances/ and annotations.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Calibration to start from (its pose is jittered per image); default:
    /// the reference rig.
    #[arg(long)]
    pub calib: Option<PathBuf>,
}

pub fn run_dataset(args: DatasetArgs) -> anyhow::Result<ExitCode> {
    let rig = rig_for(&twin_default_world(), args.calib.as_deref())?;
    let started = Instant::now();
    let summary = twin::dataset::write_dataset(&args.out, args.count, args.seed, &rig)?;
    let secs = started.elapsed().as_secs_f64();
    println!(
        "wrote {} images with {} top-face annotations into {} in {:.1} s ({:.2} images/s)",
        summary.images,
        summary.annotations,
        args.out.display(),
        secs,
        summary.images as f64 / secs
    );
    Ok(ExitCode::SUCCESS)
}

/// The empty default cell: the default bin on the default stage.
fn twin_default_world() -> World {
    World {
        stage_z_mm: twin::scene::DEFAULT_STAGE_Z_MM,
        bin: twin::world::Bin::default(),
        tray: twin::world::Tray::default(),
        cubes: Vec::new(),
    }
}
