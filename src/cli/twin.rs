//! `pickcell twin`: the digital twin of the cell. Without a subcommand it
//! serves the simulated DOBOT Magician on a pseudo-terminal; its
//! subcommands render stereo pairs and training data from scene files.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Context;
use twin::arm::tool::{ToolGeometry, ToolKind};
use twin::arm::ArmConfig;
use twin::events::EventLog;
use twin::faults::Faults;
use twin::render::ArmOccluder;
use twin::serve::{ServeOptions, Server, ToolState};
use twin::world::World;

use super::twin_render;
use crate::camera::twin_source::TwinPublisher;
use crate::config::{Config, EndEffector};
use crate::service::signals::StopRequest;

/// Serve the simulated arm: `pickcell twin --serial-link /tmp/pickcell-dobot`.
/// Any program that opens that path as a serial port (115200 8N1) talks to
/// the arm. Stop it with Ctrl-C or SIGTERM; the event log then ends with
/// the world state.
#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    command: Option<TwinCommand>,
    #[command(flatten)]
    serve: ServeArgs,
}

#[derive(clap::Args, Debug)]
struct ServeArgs {
    /// Where to symlink the pty's slave, e.g. /tmp/pickcell-dobot.
    #[arg(long, value_name = "PATH")]
    serial_link: Option<PathBuf>,
    /// Scene file (TOML) with the workpieces; default: an empty bin.
    #[arg(long, value_name = "FILE")]
    scene: Option<PathBuf>,
    /// Fault file (TOML, see twin/src/faults.rs for the kinds).
    #[arg(long, value_name = "FILE")]
    faults: Option<PathBuf>,
    /// One more fault, as TOML inline-table fields, e.g.
    /// 'kind = "drop_reply", nth = 3'. Repeatable.
    #[arg(long = "fault", value_name = "SPEC")]
    fault: Vec<String>,
    /// Simulated seconds per real second.
    #[arg(long, default_value_t = 1.0, value_parser = positive)]
    speed: f64,
    /// Write the event log (JSON lines) here.
    #[arg(long, value_name = "FILE")]
    events: Option<PathBuf>,
    /// The mounted end effector.
    #[arg(long, value_enum, default_value_t = Tool::Gripper)]
    tool: Tool,
    /// A collision pushes the workpiece out of the tool's way.
    #[arg(long)]
    push_aside: bool,
    /// Command queue capacity.
    #[arg(long, default_value_t = twin::arm::queue::DEFAULT_CAPACITY)]
    queue_capacity: usize,
    /// iceoryx2 service to publish the cameras' stereo pairs on.
    #[arg(long, value_name = "SERVICE", default_value = "pickcell/stereo")]
    frames: String,
    /// Calibration of the simulated cameras (calib.toml); default: the
    /// reference rig looking at the scene's bin.
    #[arg(long, value_name = "FILE")]
    calib: Option<PathBuf>,
    /// Write the calibration in use here, for the controller.
    #[arg(long, value_name = "FILE")]
    calib_out: Option<PathBuf>,
    /// Cell configuration (pickcell.toml) whose [gripper] and [suction]
    /// sizes the simulated tools take; default: the built-in defaults.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

/// The end effector the arm carries.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub(crate) enum Tool {
    Gripper,
    SuctionCup,
}

impl Tool {
    /// The cell's setting for this tool.
    pub(crate) fn end_effector(self) -> EndEffector {
        match self {
            Tool::Gripper => EndEffector::Gripper,
            Tool::SuctionCup => EndEffector::Suction,
        }
    }

    /// Its name on the command line.
    pub(crate) fn name(self) -> String {
        use clap::ValueEnum;
        self.to_possible_value()
            .expect("every tool has a name")
            .get_name()
            .to_owned()
    }
}

/// The twin's tools at the sizes of the cell's `[gripper]` and `[suction]`,
/// so that the twin judges the tool the plan checked contacts for.
pub(crate) fn tool_geometry(config: &Config) -> ToolGeometry {
    ToolGeometry {
        cup_radius_mm: config.suction.cup_diameter_mm / 2.0,
        jaw_open_mm: config.gripper.opening_mm,
        jaw_thickness_mm: config.gripper.jaw_depth_mm,
        jaw_width_mm: config.gripper.jaw_width_mm,
        ..ToolGeometry::default()
    }
}

fn positive(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v.is_finite() => Ok(v),
        _ => Err(format!("`{s}` is not a positive number")),
    }
}

#[derive(clap::Subcommand, Debug)]
enum TwinCommand {
    /// Render a scene as the stereo rig sees it, with its ground truth.
    Render(twin_render::RenderArgs),
    /// Make segmentation training data: random heaps, COCO top-face masks.
    Dataset(twin_render::DatasetArgs),
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        Some(TwinCommand::Render(args)) => twin_render::run_render(args),
        Some(TwinCommand::Dataset(args)) => twin_render::run_dataset(args),
        None => serve(args.serve),
    }
}

fn serve(args: ServeArgs) -> anyhow::Result<ExitCode> {
    let link = args.serial_link.context(
        "--serial-link PATH is needed to serve the arm (or give a subcommand; see --help)",
    )?;
    let world = match &args.scene {
        Some(path) => twin::scene::load(path)?,
        None => twin::scene::parse("", "<empty scene>")?,
    };
    let mut faults = match &args.faults {
        Some(path) => Faults::from_file(path)?,
        None => Faults::default(),
    };
    for spec in &args.fault {
        faults.add(Faults::parse_spec(spec)?);
    }
    let events = match &args.events {
        Some(path) => EventLog::create(path)?,
        None => EventLog::none(),
    };
    let tool = match args.tool {
        Tool::Gripper => ToolKind::Gripper,
        Tool::SuctionCup => ToolKind::SuctionCup,
    };
    let cell = match &args.config {
        Some(path) => Config::load(path)?,
        None => Config::default(),
    };
    let arm = ArmConfig {
        tool,
        queue_capacity: args.queue_capacity,
        geometry: ToolGeometry {
            push_aside: args.push_aside,
            ..tool_geometry(&cell)
        },
        ..ArmConfig::default()
    };
    let stop = StopRequest::install().context("installing the signal handlers")?;
    let options = ServeOptions {
        link,
        speed: args.speed,
        arm,
        faults,
        events,
    };
    let rig = twin_render::rig_for(&world, args.calib.as_deref())?;
    if let Some(out) = &args.calib_out {
        rig.save(out)?;
    }
    let world = Arc::new(Mutex::new(world));
    let mut server = Server::open(options, Arc::clone(&world))?;
    let changed = Arc::new(AtomicBool::new(true));
    let flag = Arc::clone(&changed);
    server.on_world_change(Box::new(move || flag.store(true, Ordering::Relaxed)));
    let cameras = {
        let (stop, tool, service) = (stop.clone(), server.tool_state(), args.frames.clone());
        std::thread::Builder::new()
            .name("twin-cameras".into())
            .spawn(move || publish_frames(&service, rig, &world, &tool, &changed, &stop))?
    };
    println!("{}", server.link().display());
    server.run(|| stop.requested())?;
    cameras
        .join()
        .map_err(|_| anyhow::anyhow!("the twin's camera thread panicked"))??;
    Ok(ExitCode::SUCCESS)
}

/// The twin's cameras: a new pair after every change of the world and on
/// every request. The world is copied out of its lock before rendering, so
/// the arm never waits for a render.
fn publish_frames(
    service: &str,
    rig: calib::StereoRig,
    world: &Mutex<World>,
    tool: &Mutex<ToolState>,
    changed: &AtomicBool,
    stop: &StopRequest,
) -> anyhow::Result<()> {
    let mut publisher = TwinPublisher::new(service, rig)?;
    while !stop.requested() {
        let requested = publisher.wait_for_request(Duration::from_millis(50))?;
        if requested || changed.swap(false, Ordering::Relaxed) {
            let snapshot = world.lock().expect("world lock").clone();
            let arm = ArmOccluder {
                tool: tool.lock().expect("tool lock").frame,
            };
            publisher.publish(&snapshot, Some(&arm))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_twin_and_the_cell_default_to_the_same_tools() {
        assert_eq!(tool_geometry(&Config::default()), ToolGeometry::default());
    }

    #[test]
    fn the_twin_takes_the_cells_tool_sizes() {
        let mut config = Config::default();
        config.gripper.opening_mm = 14.0;
        config.suction.cup_diameter_mm = 4.0;
        let g = tool_geometry(&config);
        assert_eq!((g.jaw_open_mm, g.cup_radius_mm), (14.0, 2.0));
    }
}
