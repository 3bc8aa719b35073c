//! `pickcell service`: diagnostics of the systemd integration.
use std::path::PathBuf;
use std::process::ExitCode;
use std::thread::sleep;
use std::time::{Duration, Instant};

use anyhow::Context;

use crate::config::Config;
use crate::service::production_log::ProductionLog;
use crate::service::signals::StopRequest;
use crate::service::watchdog::Watchdog;
use crate::service::{notify, state_dir};

/// Diagnostics of the systemd integration.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Exercise the service mechanics of `pickcell run` without the arm or
    /// the cameras: open the production log in the state directory, notify
    /// READY, ping the watchdog, and on SIGTERM or SIGINT notify STOPPING
    /// and exit 0. Run it as a unit's ExecStart= (or with systemd-run) to
    /// prove a unit's sandbox, readiness, restart and watchdog settings.
    Selftest(SelftestArgs),
}

#[derive(clap::Args)]
struct SelftestArgs {
    /// Configuration file; its service.state_dir is used when systemd sets
    /// no STATE_DIRECTORY. Without it, the default /var/lib/pickcell.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Stop pinging the watchdog after SECS, as a hung control loop would,
    /// to check that systemd notices (WatchdogSec=) and restarts the unit.
    #[arg(long, value_name = "SECS")]
    stop_pinging_after: Option<f64>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        Command::Selftest(args) => selftest(args),
    }
}

fn selftest(args: SelftestArgs) -> anyhow::Result<ExitCode> {
    let stop = StopRequest::install().context("installing the signal handlers")?;
    let config = match &args.config {
        Some(path) => Config::load(path)?,
        None => Config::default(),
    };
    let stop_pinging_after = args
        .stop_pinging_after
        .map(Duration::try_from_secs_f64)
        .transpose()
        .context("--stop-pinging-after")?;
    let dir = state_dir::open(&config.service.state_dir)?;
    let (_log, totals) = ProductionLog::open(&dir)?;
    let mut watchdog = Watchdog::from_env();
    let status = format!(
        "selftest ready: state in {}, {} picks logged, watchdog {}",
        dir.display(),
        totals.picks,
        watchdog
            .period()
            .map_or("off".to_owned(), |p| format!("pinged every {p:?}"))
    );
    eprintln!("{status}");
    notify::ready(&status).context("notifying READY")?;

    // Tick well inside the ping period so that a ping is never late.
    let tick = watchdog.period().map_or(Duration::from_millis(200), |p| {
        (p / 4).min(Duration::from_millis(200))
    });
    let start = Instant::now();
    let mut pinging = true;
    while !stop.requested() {
        let now = Instant::now();
        if pinging && stop_pinging_after.is_some_and(|after| now - start >= after) {
            pinging = false;
            let status = "selftest: watchdog pings stopped on request";
            eprintln!("{status}");
            notify::status(status).context("notifying STATUS")?;
        }
        if pinging {
            watchdog.healthy(now).context("pinging the watchdog")?;
        }
        sleep(tick);
    }
    let status = "selftest: stop requested, stopping";
    eprintln!("{status}");
    notify::stopping(status).context("notifying STOPPING")?;
    Ok(ExitCode::SUCCESS)
}
