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
    /// The camera service: capture both cameras and publish stereo pairs.
    Camera(cli::camera::Args),
    /// Check a cell configuration file and print the effective configuration.
    Config(cli::config::Args),
    /// Tools for the technicians' maintenance console (PIN hashing).
    Console(cli::console::Args),
    /// Encode and decode DOBOT Magician protocol frames (technician's tool).
    Dobot(cli::dobot::Args),
    /// Diagnostics of the systemd integration (readiness, watchdog, stop).
    Service(cli::service::Args),
    /// Re-run the cell's decisions from an event log and report divergence.
    Replay(cli::replay::Args),
    /// Find the workpieces' top faces in a left image (instance segmentation).
    Segment(cli::segment::Args),
    /// Match a stereo pair into a disparity map (fixed-point census + SGM).
    Stereo(cli::stereo::Args),
    /// Measure a pipeline stage's speed and quality.
    Bench(cli::bench::Args),
    /// The digital twin of the cell: render scenes, make training data.
    Twin(cli::twin::Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Camera(args) => cli::camera::run(args),
        Command::Config(args) => cli::config::run(args),
        Command::Console(args) => cli::console::run(args),
        Command::Dobot(args) => cli::dobot::run(args),
        Command::Service(args) => cli::service::run(args),
        Command::Replay(args) => cli::replay::run(args),
        Command::Segment(args) => cli::segment::run(args),
        Command::Stereo(args) => cli::stereo::run(args),
        Command::Bench(args) => cli::bench::run(args),
        Command::Twin(args) => cli::twin::run(args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
