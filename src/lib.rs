//! pickcell: the controller of a robotic bin-picking cell for tiny cubic
//! workpieces. The binary (`src/main.rs`) is a thin CLI over these modules.

pub mod arm;
pub mod camera;
pub mod cell;
pub mod cli;
pub mod config;
pub mod console;
pub mod controller;
pub mod perception;
pub mod plan;
pub mod replay;
pub mod service;
pub mod vision;
