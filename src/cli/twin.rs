//! `pickcell twin`: the digital twin of the cell. Its subcommands render
//! stereo pairs and training data from scene files.

use std::process::ExitCode;

use super::twin_render;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    command: Option<TwinCommand>,
}

#[derive(clap::Subcommand, Debug)]
enum TwinCommand {
    /// Render a scene as the stereo rig sees it, with its ground truth.
    Render(twin_render::RenderArgs),
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        Some(TwinCommand::Render(args)) => twin_render::run_render(args),
        None => anyhow::bail!("serving the twin is not built yet; see `pickcell twin --help`"),
    }
}
