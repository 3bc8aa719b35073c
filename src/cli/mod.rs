//! Subcommands of the `pickcell` binary. Each module owns its clap `Args`
//! and a `run` function; `main.rs` only dispatches.

pub mod dobot;
