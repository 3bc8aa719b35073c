//! pickcell: the controller of a robotic bin-picking cell for tiny cubic
//! workpieces. The binary (`src/main.rs`) is a thin CLI over these modules.

pub mod cli;
