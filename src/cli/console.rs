//! `pickcell console`: tools for the maintenance console.
use std::io::BufRead;
use std::process::ExitCode;

use anyhow::Context;

use crate::console::auth;

/// Tools for the technicians' maintenance console.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Read a new technician PIN from standard input (one line, so that it
    /// stays out of the shell history) and print its Argon2 hash for
    /// `console.pin_hash` in the configuration.
    HashPin,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        Command::HashPin => {
            let mut pin = String::new();
            std::io::stdin()
                .lock()
                .read_line(&mut pin)
                .context("reading the PIN from standard input")?;
            let pin = pin.trim_end_matches(['\r', '\n']);
            auth::check_pin(pin)?;
            println!("{}", auth::hash_pin(pin));
            Ok(ExitCode::SUCCESS)
        }
    }
}
