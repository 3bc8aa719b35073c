//! `pickcell camera`: the camera service (see `camera::capture`).
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use crate::camera::capture;
use crate::config::Config;
use crate::service::{notify, signals::StopRequest};

/// Capture the two cameras (V4L2), pair left and right frames and publish
/// the pairs on the iceoryx2 frame service. Runs until SIGTERM or Ctrl-C.
#[derive(clap::Args)]
pub struct Args {
    /// The cell configuration ([cameras] and [ipc] are used).
    #[arg(long, default_value = "/etc/pickcell/pickcell.toml")]
    config: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let config = Config::load(&args.config)?;
    let stop = StopRequest::install().context("installing the signal handlers")?;
    let cameras = capture::CameraService::open(&config.cameras, &config.ipc.service)?;
    notify::ready("capturing").context("notifying systemd")?;
    cameras.run(|| stop.requested())?;
    notify::stopping("cameras stopped").context("notifying systemd")?;
    Ok(ExitCode::SUCCESS)
}
