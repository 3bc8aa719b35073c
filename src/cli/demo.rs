//! `pickcell demo`: the twin and the controller together, emptying a bin.
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::Duration;

use anyhow::{bail, Context};
use serde::Serialize;

use super::twin::Tool;
use crate::config::Config;
use crate::controller::{self, Face, RunOptions, Summary};
use crate::perception::StageTimes;
use crate::service::signals::StopRequest;

/// The scene a newcomer sees: 10 cubes of 10 mm in 3 layers.
const DEFAULT_SCENE: &str = include_str!("../../config/scenes/ref-10mm.toml");
/// The shipped segmentation model, so the demo runs from any directory.
const MODEL: &[u8] = include_bytes!("../../models/segment.onnx");

/// Start the digital twin (simulated arm on a pty, simulated cameras on
/// iceoryx2) and the controller, and empty the bin. Prints each stage's
/// plan table and a progress line; writes DIR/summary.json.
#[derive(clap::Args)]
pub struct Args {
    /// Scene file (TOML); default: the embedded config/scenes/ref-10mm.toml.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Simulated seconds per real second (the arm only; perception runs at
    /// its real speed).
    #[arg(long, default_value_t = 4.0)]
    speed: f64,
    /// Where the summary, the logs and the twin's event log go.
    #[arg(long, default_value = "demo-out")]
    out: PathBuf,
    /// The end effector the arm carries, in the twin and in the plan.
    #[arg(long, value_enum, default_value_t = Tool::SuctionCup)]
    tool: Tool,
}

#[derive(Serialize)]
struct StageStats {
    median_ms: f64,
    max_ms: f64,
}

#[derive(Serialize)]
struct DemoSummary {
    scene: String,
    tool: String,
    workpieces: usize,
    picks: u32,
    tray_count: u64,
    failed_grasps: u32,
    skipped: usize,
    collisions: usize,
    faults: u32,
    final_state: String,
    /// Set when the demo stopped the cell instead of waiting for a
    /// technician: "stuck" (nothing it could pick safely) or "fault".
    needed_technician: Option<&'static str>,
    /// Why it was stuck (docs/cell.md): "Blocked", "Unmeasured",
    /// "Skipped" or "Unreachable".
    stuck_reason: Option<crate::cell::NoPickReason>,
    /// Over every plan of the run.
    perception: Accuracy,
    cycle_ms: std::collections::BTreeMap<&'static str, StageStats>,
}

/// Kills the twin when the demo ends, however it ends.
struct Twin(Child);

impl Drop for Twin {
    fn drop(&mut self) {
        // SIGTERM lets the twin write its final world state.
        let _ = Command::new("kill").arg(self.0.id().to_string()).status();
        let _ = self.0.wait();
    }
}

fn stats(samples: &mut [f64]) -> StageStats {
    samples.sort_by(f64::total_cmp);
    StageStats {
        median_ms: samples.get(samples.len() / 2).copied().unwrap_or(0.0),
        max_ms: samples.last().copied().unwrap_or(0.0),
    }
}

fn cycle_stats(times: &[StageTimes]) -> std::collections::BTreeMap<&'static str, StageStats> {
    let pick = |f: fn(&StageTimes) -> Duration| {
        times
            .iter()
            .map(|t| f(t).as_secs_f64() * 1e3)
            .collect::<Vec<_>>()
    };
    [
        ("rectify", pick(|t| t.rectify)),
        ("stereo", pick(|t| t.stereo)),
        ("segment", pick(|t| t.segment)),
        ("plan", pick(|t| t.plan)),
        ("total", pick(|t| t.total())),
    ]
    .into_iter()
    .map(|(name, mut v)| (name, stats(&mut v)))
    .collect()
}

/// How the located faces of every plan compare with the scene.
#[derive(Serialize, Default)]
struct Accuracy {
    /// Faces matched to a cube of the scene.
    faces: usize,
    /// Located faces with no cube within half an edge: false detections.
    unmatched: usize,
    /// Matched faces whose estimated layer is the true layer, percent.
    layer_accuracy_percent: f64,
    max_z_error_mm: f64,
    max_xy_error_mm: f64,
}

/// Each located face against the nearest top face of the initial scene
/// (in 3-D: a cube uncovered later sits below the one that was taken).
fn accuracy(world: &twin::world::World, plans: &[Vec<Face>]) -> Accuracy {
    let tops: Vec<([f64; 3], u32, f64)> = world
        .cubes
        .iter()
        .map(|c| {
            let p = c.centre();
            (
                [p.x, p.y, p.z + c.edge_mm() / 2.0],
                twin::scene::layer(c),
                c.edge_mm(),
            )
        })
        .collect();
    let mut acc = Accuracy::default();
    let mut right = 0;
    for face in plans.iter().flatten() {
        let f = [
            f64::from(face.x_mm),
            f64::from(face.y_mm),
            f64::from(face.z_mm),
        ];
        let dist = |t: &[f64; 3]| (0..3).map(|i| (t[i] - f[i]).powi(2)).sum::<f64>().sqrt();
        let nearest = tops.iter().min_by(|a, b| dist(&a.0).total_cmp(&dist(&b.0)));
        match nearest {
            Some((top, layer, edge)) if dist(top) <= edge / 2.0 => {
                acc.faces += 1;
                right += usize::from(*layer == face.layer);
                acc.max_z_error_mm = acc.max_z_error_mm.max((top[2] - f[2]).abs());
                acc.max_xy_error_mm = acc
                    .max_xy_error_mm
                    .max((top[0] - f[0]).hypot(top[1] - f[1]));
            }
            _ => acc.unmatched += 1,
        }
    }
    if acc.faces > 0 {
        acc.layer_accuracy_percent = 100.0 * right as f64 / acc.faces as f64;
    }
    acc
}

/// Collisions and the final tray count from the twin's event log.
fn twin_outcome(events: &Path) -> anyhow::Result<(usize, u64)> {
    let text =
        std::fs::read_to_string(events).with_context(|| format!("reading {}", events.display()))?;
    let (mut collisions, mut tray) = (0, 0);
    for line in text.lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        match v["event"].as_str() {
            Some("collision") => collisions += 1,
            Some("world") => tray = v["tray_count"].as_u64().unwrap_or(0),
            _ => {}
        }
    }
    Ok((collisions, tray))
}

/// Starts the twin with the arm on `config.arm.serial`, the cameras on
/// `config.ipc.service` and the tool sizes of `cell_config`, the file
/// `config` was written to.
fn start_twin(
    out: &Path,
    scene: &Path,
    speed: f64,
    tool: Tool,
    config: &Config,
    cell_config: &Path,
) -> anyhow::Result<Twin> {
    let mut child = Command::new(std::env::current_exe()?)
        .arg("twin")
        .arg("--serial-link")
        .arg(&config.arm.serial)
        .arg("--scene")
        .arg(scene)
        .args([
            "--speed",
            &speed.to_string(),
            "--frames",
            &config.ipc.service,
        ])
        .arg("--tool")
        .arg(tool.name())
        .arg("--config")
        .arg(cell_config)
        .arg("--events")
        .arg(out.join("twin-events.jsonl"))
        .arg("--calib-out")
        .arg(out.join("calib.toml"))
        .stdout(Stdio::piped())
        .spawn()
        .context("starting the twin")?;
    // The twin prints its link once the pty and the cameras are up.
    let mut line = String::new();
    BufReader::new(child.stdout.take().expect("piped")).read_line(&mut line)?;
    let twin = Twin(child);
    if line.trim().is_empty() {
        bail!("the twin exited before serving the arm");
    }
    Ok(twin)
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    // Absolute, so that the configuration written there reads back the
    // same from wherever it is used.
    let out = &std::fs::canonicalize(&args.out)?;
    let scene = match &args.scene {
        Some(path) => path.clone(),
        None => {
            let path = out.join("scene.toml");
            std::fs::write(&path, DEFAULT_SCENE)?;
            path
        }
    };
    let world = twin::scene::load(&scene)?;
    let model = out.join("segment.onnx");
    std::fs::write(&model, MODEL)?;

    let mut config = Config::default();
    config.arm.serial = out.join("dobot");
    config.arm.end_effector = args.tool.end_effector();
    config.calibration.file = out.join("calib.toml");
    config.service.state_dir = out.join("state");
    // A service of its own, so a demo never meets a running cell's frames.
    config.ipc.service = format!("pickcell/demo-{}", std::process::id());
    config.segment.model = model.clone();
    config.place.x_mm = world.tray.centre_mm[0];
    config.place.y_mm = world.tray.centre_mm[1];
    config.place.z_mm = world.stage_z_mm + 30.0;
    config.bin.size_mm = world.bin.size_mm;
    config.bin.wall_mm = world.bin.wall_mm;
    config.bin.centre_mm = world.bin.centre_mm;
    let mut config = super::plan::configured_for(&config, &world);
    // A debug build perceives several times slower than the production
    // budgets allow; the demo reports the real stage times instead of
    // faulting on them.
    config.budgets.stereo_ms = 5_000;
    config.budgets.segment_ms = 5_000;
    config.budgets.cycle_ms = 12_000;
    // The demo runs the configuration file it writes, checked as any cell's
    // is; the twin takes its tool sizes from the same file.
    let cell_config = out.join("pickcell.toml");
    std::fs::write(&cell_config, config.to_toml())
        .with_context(|| format!("writing {}", cell_config.display()))?;
    let config = Config::load(&cell_config)?;
    let twin = start_twin(out, &scene, args.speed, args.tool, &config, &cell_config)?;
    let rig = calib::StereoRig::load(&config.calibration.file)?;

    println!(
        "pickcell demo: {} workpieces in {}",
        world.in_bin().count(),
        scene.display()
    );
    let stop = StopRequest::install().context("installing the signal handlers")?;
    let summary: Summary = controller::run(RunOptions {
        config,
        rig,
        model,
        autostart: true,
        stop_for_technician: true,
        report: true,
        stop: Box::new(move || stop.requested()),
    })?;
    drop(twin);

    let (collisions, tray_count) = twin_outcome(&out.join("twin-events.jsonl"))?;
    let report = DemoSummary {
        scene: scene.display().to_string(),
        tool: args.tool.name(),
        workpieces: world.cubes.len(),
        picks: summary.picks,
        tray_count,
        failed_grasps: summary.failed_grasps,
        skipped: summary.skipped,
        collisions,
        faults: summary.faults,
        final_state: summary.final_state.clone(),
        needed_technician: summary.needed_technician,
        stuck_reason: summary.stuck_reason,
        perception: accuracy(&world, &summary.plans),
        cycle_ms: cycle_stats(&summary.cycle_times),
    };
    let json = serde_json::to_string_pretty(&report)?;
    std::fs::write(out.join("summary.json"), &json)?;
    println!("\n{json}");
    let emptied = summary.final_state == "Done" && tray_count as usize == world.cubes.len();
    Ok(if emptied && collisions == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
