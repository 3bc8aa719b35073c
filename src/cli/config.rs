//! `pickcell config`: check a configuration file.
use std::path::PathBuf;
use std::process::ExitCode;

use crate::config::Config;

/// Check a cell configuration file.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Validate FILE and print the effective configuration (defaults filled
    /// in, relative paths resolved) as TOML. Exits non-zero and names the
    /// line and key of the first error.
    Check {
        /// The configuration file, e.g. config/pickcell.toml.
        file: PathBuf,
    },
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        Command::Check { file } => {
            let config = Config::load(&file)?;
            print!("{}", config.to_toml());
            Ok(ExitCode::SUCCESS)
        }
    }
}
