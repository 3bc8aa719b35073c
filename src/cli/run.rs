//! `pickcell run`: the cell controller.
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use crate::config::Config;
use crate::controller::{self, RunOptions};
use crate::service::signals::StopRequest;

/// Run the cell: home the arm, then capture, perceive, plan and pick until
/// the bin is empty. Stops safely on SIGTERM or Ctrl-C.
#[derive(clap::Args)]
pub struct Args {
    /// The cell configuration.
    #[arg(long, default_value = "/etc/pickcell/pickcell.toml")]
    config: PathBuf,
    /// After homing, wait (Paused) for the technician's `resume` on the
    /// console instead of starting to pick.
    #[arg(long)]
    hold: bool,
    /// Print each plan table and a progress line on stdout.
    #[arg(long)]
    print_plans: bool,
    /// Serve the maintenance console on this TTY (instead of the
    /// configuration's `console.tty`).
    #[arg(long, value_name = "TTY")]
    console: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut config = Config::load(&args.config)?;
    if let Some(tty) = args.console {
        config.console.tty = Some(tty);
    }
    let rig = calib::StereoRig::load(&config.calibration.file)?;
    let model = config.segment.model.clone();
    let stop = StopRequest::install().context("installing the signal handlers")?;
    let summary = controller::run(RunOptions {
        config,
        rig,
        model,
        autostart: !args.hold,
        stop_for_technician: false,
        report: args.print_plans,
        stop: Box::new(move || stop.requested()),
    })?;
    tracing::info!(?summary, "stopped");
    // Done (bin empty) and Stopped (a requested stop, safely carried out)
    // are both a clean end; faults and errors surface as Err above.
    Ok(ExitCode::SUCCESS)
}
