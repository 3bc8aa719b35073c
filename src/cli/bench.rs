//! `pickcell bench`: measure speed and accuracy of a pipeline stage on
//! recorded or rendered data. Each stage's benchmark lives with its CLI.

use std::process::ExitCode;

/// Measure a pipeline stage (speed and quality).
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub stage: Stage,
}

#[derive(Debug, clap::Subcommand)]
pub enum Stage {
    /// Segmentation: tract speed on one core, and quality on a twin dataset.
    Segment(super::segment::BenchArgs),
    /// Stereo: matcher time per frame on a pair, 1 and 2 threads (JSON).
    Stereo(super::stereo::BenchArgs),
    /// The whole chain against twin ground truth, with the fusion ablation.
    Plan(super::plan::BenchArgs),
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.stage {
        Stage::Segment(a) => super::segment::bench(a),
        Stage::Stereo(a) => super::stereo::bench(a),
        Stage::Plan(a) => super::plan::bench(a),
    }
}
