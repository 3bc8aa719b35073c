use clap::{Parser, Subcommand};
use pickcell::cli;

/// pickcell: controller of an unattended robotic bin-picking cell.
#[derive(Parser)]
#[command(version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Encode and decode DOBOT Magician protocol frames (technician's tool).
    Dobot(cli::dobot::Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Dobot(args) => cli::dobot::run(args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
