//! `pickcell replay`: re-run a recorded controller run and report the first
//! step where the state machine now decides differently.
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use crate::replay::{log_files, replay_file, Outcome};

/// Re-run the cell state machine's decisions from an event log and compare
/// them with the recorded actions. Exits 1 at the first divergence.
#[derive(clap::Args)]
pub struct Args {
    /// Event log files (events-NNNNNN.jsonl) or directories of them; each
    /// file starts from its own snapshot.
    #[arg(required = true, value_name = "LOG")]
    logs: Vec<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut files = Vec::new();
    for log in args.logs {
        if log.is_dir() {
            let found = log_files(&log).with_context(|| format!("reading {}", log.display()))?;
            anyhow::ensure!(
                !found.is_empty(),
                "{}: no events-*.jsonl files",
                log.display()
            );
            files.extend(found);
        } else {
            files.push(log);
        }
    }
    for file in files {
        match replay_file(&file)? {
            Outcome::Identical { steps } => {
                println!("{}: {steps} steps, identical", file.display())
            }
            Outcome::Diverged(d) => {
                println!(
                    "{}: diverged at step {} (line {})\n  recorded: {}\n  replayed: {}",
                    file.display(),
                    d.step,
                    d.line,
                    d.recorded,
                    d.replayed
                );
                return Ok(ExitCode::FAILURE);
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
