//! `pickcell twin`: the digital twin of the cell. Without a subcommand it
//! serves the simulated DOBOT Magician on a pseudo-terminal; its
//! subcommands render stereo pairs and training data from scene files.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};

use anyhow::Context;
use twin::arm::tool::{ToolGeometry, ToolKind};
use twin::arm::ArmConfig;
use twin::events::EventLog;
use twin::faults::Faults;
use twin::serve::{ServeOptions, Server};

use super::twin_render;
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
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum Tool {
    Gripper,
    SuctionCup,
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
    let link = args
        .serial_link
        .context("--serial-link PATH is needed to serve the arm (or give a subcommand; see --help)")?;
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
    let arm = ArmConfig {
        tool,
        queue_capacity: args.queue_capacity,
        geometry: ToolGeometry { push_aside: args.push_aside, ..ToolGeometry::default() },
        ..ArmConfig::default()
    };
    let stop = StopRequest::install().context("installing the signal handlers")?;
    let options = ServeOptions { link, speed: args.speed, arm, faults, events };
    let mut server = Server::open(options, Arc::new(Mutex::new(world)))?;
    println!("{}", server.link().display());
    server.run(|| stop.requested())?;
    Ok(ExitCode::SUCCESS)
}
