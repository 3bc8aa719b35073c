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
    /// Start the twin and the controller together and empty a bin.
    Demo(cli::demo::Args),
    /// Run the cell controller: pick until the bin is empty.
    Run(cli::run::Args),
    /// Calibration files: import OpenCV or ROS stereo calibrations.
    Calib(cli::calib::Args),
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
    /// Plan one raw stereo pair: the whole perception chain, the plan table.
    Plan(cli::plan::Args),
    /// Measure a pipeline stage's speed and quality.
    Bench(cli::bench::Args),
    /// The digital twin of the cell: serve the simulated arm on a pty, render
    /// scenes, make training data.
    Twin(cli::twin::Args),
}

impl Command {
    /// Whether the command prints a report and ends, rather than running a
    /// cell process (controller, camera, twin, service checks, the demo).
    fn is_report(&self) -> bool {
        matches!(
            self,
            Command::Calib(_)
                | Command::Config(_)
                | Command::Console(_)
                | Command::Dobot(_)
                | Command::Replay(_)
                | Command::Segment(_)
                | Command::Stereo(_)
                | Command::Plan(_)
                | Command::Bench(_)
        )
    }
}

/// Let a report end quietly when its reader goes away, as other Unix tools
/// do (`pickcell bench plan ... | head`): Rust ignores SIGPIPE, so the next
/// `println!` would panic with a backtrace instead. The cell's processes
/// keep it ignored: a peer that goes away is an error they handle.
fn die_of_sigpipe() {
    // SAFETY: called at the start of main, before any thread exists, with
    // the default disposition, which needs no handler.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// Logs go to stderr: readable text on a terminal; under systemd
/// (JOURNAL_STREAM set) plain lines without colour or time, which journald
/// stamps itself. RUST_LOG overrides the level (default info).
fn init_logging() {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    if std::env::var_os("JOURNAL_STREAM").is_some() {
        builder.with_ansi(false).without_time().init();
    } else {
        builder.init();
    }
}

/// The error and its causes, each once. Our error types put their source's
/// text in their own message (for logs that print one level), so a cause
/// that already ends the message before it is not repeated.
fn report(err: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in err.chain() {
        let msg = cause.to_string();
        if !out.ends_with(&msg) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&msg);
        }
    }
    out
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    if cli.command.is_report() {
        die_of_sigpipe();
    }
    init_logging();
    let result = match cli.command {
        Command::Calib(args) => cli::calib::run(args),
        Command::Camera(args) => cli::camera::run(args),
        Command::Demo(args) => cli::demo::run(args),
        Command::Run(args) => cli::run::run(args),
        Command::Config(args) => cli::config::run(args),
        Command::Console(args) => cli::console::run(args),
        Command::Dobot(args) => cli::dobot::run(args),
        Command::Service(args) => cli::service::run(args),
        Command::Replay(args) => cli::replay::run(args),
        Command::Segment(args) => cli::segment::run(args),
        Command::Stereo(args) => cli::stereo::run(args),
        Command::Plan(args) => cli::plan::run(args),
        Command::Bench(args) => cli::bench::run(args),
        Command::Twin(args) => cli::twin::run(args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {}", report(&err));
            std::process::ExitCode::FAILURE
        }
    }
}
