//! `pickcell dobot`: a technician's frame tool.
use std::process::ExitCode;

/// Encode and decode DOBOT Magician protocol frames.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    Ok(ExitCode::SUCCESS)
}
