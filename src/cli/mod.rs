//! Subcommands of the `pickcell` binary. Each module owns its clap `Args`
//! and a `run` function; `main.rs` only dispatches.

pub mod bench;
pub mod calib;
pub mod camera;
pub mod config;
pub mod console;
pub mod demo;
pub mod dobot;
pub mod plan;
pub mod replay;
pub mod run;
pub mod segment;
pub mod service;
pub mod stereo;
pub mod twin;
pub mod twin_render;
