//! `pickcell calib`: bring calibrations made by other tools into our TOML.
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use calib::{opencv_yaml, ros_yaml, StereoRig};

/// Calibration files.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Import a stereo calibration from OpenCV FileStorage YAML (K1 D1 K2 D2
    /// R T, or M1/M2, with image_width/image_height or imageSize; T in mm) or
    /// from the two ROS camera_info YAML files, and write it as calib.toml.
    ///
    /// Those formats do not place the rig in the cell, so the left camera's
    /// pose in the cell (cell_from_left) and the stage height (stage_z_mm)
    /// are taken from the calib.toml given by --cell-from, or else from the
    /// existing --out file, which this then updates in place.
    Import(Import),
}

#[derive(clap::Args)]
struct Import {
    /// An OpenCV FileStorage YAML stereo calibration.
    #[arg(long, conflicts_with_all = ["ros_left", "ros_right"])]
    opencv: Option<PathBuf>,
    /// The left camera's ROS camera_info YAML (needs --ros-right).
    #[arg(long, requires = "ros_right")]
    ros_left: Option<PathBuf>,
    /// The right camera's ROS camera_info YAML (needs --ros-left).
    #[arg(long, requires = "ros_left")]
    ros_right: Option<PathBuf>,
    /// The calib.toml to write.
    #[arg(long)]
    out: PathBuf,
    /// A calib.toml whose cell_from_left and stage_z_mm the new file keeps
    /// (default: the existing --out file).
    #[arg(long)]
    cell_from: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        Command::Import(import) => run_import(import),
    }
}

fn run_import(args: Import) -> anyhow::Result<ExitCode> {
    let cameras = match (&args.opencv, &args.ros_left, &args.ros_right) {
        (Some(file), _, _) => opencv_yaml::load(file)?,
        (None, Some(left), Some(right)) => ros_yaml::load(left, right)?,
        _ => anyhow::bail!("give --opencv FILE, or --ros-left L and --ros-right R"),
    };
    let placement_file = match &args.cell_from {
        Some(file) => file,
        None if args.out.exists() => &args.out,
        None => anyhow::bail!(
            "{} does not exist yet: give --cell-from CALIB.toml for the camera's pose in the cell and the stage height",
            args.out.display()
        ),
    };
    let placement = StereoRig::load(placement_file).with_context(|| {
        format!(
            "reading the cell placement from {}",
            placement_file.display()
        )
    })?;
    let rig = cameras.placed_as(&placement);
    rig.save(&args.out)?;
    println!(
        "wrote {}: baseline {:.2} mm, placement from {}",
        args.out.display(),
        rig.baseline_mm(),
        placement_file.display()
    );
    Ok(ExitCode::SUCCESS)
}
