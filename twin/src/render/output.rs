//! The files of a rendered view: images, calibration, ground truth.

use std::path::Path;

use nalgebra::Vector3;
use serde::Serialize;

use super::{pfm, ArmOccluder, Coverage, Eye, Renderer, Truth};
use crate::scene::layer;
use crate::world::{Defect, Place, World};

#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct OutputError {
    pub path: String,
    pub message: String,
}

fn out_err(path: &Path, e: impl std::fmt::Display) -> OutputError {
    OutputError {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// `truth.json`: what the rendered pair shows.
#[derive(Clone, Debug, Serialize)]
pub struct TruthFile {
    pub width: u32,
    pub height: u32,
    /// 8-bit grayscale, as the cameras' Y800 format.
    pub image_format: &'static str,
    pub stage_z_mm: f64,
    pub noise_seed: u64,
    pub cubes: Vec<CubeTruth>,
}

/// One cube: poses in the world frame (cell x, y; z above the stage).
#[derive(Clone, Debug, Serialize)]
pub struct CubeTruth {
    /// Also its value in `masks.png`.
    pub id: u32,
    pub edge_mm: f64,
    pub size_mm: [f64; 3],
    pub centre_mm: [f64; 3],
    /// The cube's rotation as a unit quaternion (w, x, y, z).
    pub rotation_wxyz: [f64; 4],
    /// Tilt of the upper-most face from horizontal.
    pub tilt_deg: f64,
    /// Angle of the top face's first edge from the cell x axis, 0..90.
    pub yaw_deg: f64,
    /// 1 = on the stage.
    pub layer: u32,
    pub place: &'static str,
    pub defects: Vec<&'static str>,
    /// Share of the cube's image in the left camera not hidden by anything.
    pub visible_fraction: f64,
    pub visible_pixels: u32,
    pub top_face_centre_mm: [f64; 3],
    /// Where the top-face centre projects in the left and right images.
    pub top_face_centre_px: Option<[f64; 2]>,
    pub top_face_centre_px_right: Option<[f64; 2]>,
}

impl TruthFile {
    pub fn new(renderer: &Renderer, world: &World, coverage: &Coverage, noise_seed: u64) -> Self {
        let cam = renderer.camera(Eye::Left);
        let cubes = world
            .cubes
            .iter()
            .enumerate()
            .map(|(i, cube)| {
                let (normal, top) = cube.top_face();
                let px = |eye| renderer.project(eye, world, &top).map(|p| [p.x, p.y]);
                let q = cube.pose.rotation;
                // The top face's in-plane edge direction, folded into 0..90.
                let edge = q * Vector3::x();
                let edge = if edge.cross(&normal).norm() < 0.5 {
                    q * Vector3::y()
                } else {
                    edge
                };
                CubeTruth {
                    id: cube.id,
                    edge_mm: cube.edge_mm(),
                    size_mm: cube.size_mm.into(),
                    centre_mm: cube.centre().coords.into(),
                    rotation_wxyz: [q.w, q.i, q.j, q.k],
                    tilt_deg: cube.tilt_deg(),
                    yaw_deg: edge.y.atan2(edge.x).to_degrees().rem_euclid(90.0),
                    layer: layer(cube),
                    place: match cube.place {
                        Place::Bin => "bin",
                        Place::Held => "held",
                        Place::Tray => "tray",
                    },
                    defects: cube.defects.iter().map(defect_name).collect(),
                    visible_fraction: coverage.visible_fraction(i),
                    visible_pixels: coverage.visible[i],
                    top_face_centre_mm: top.coords.into(),
                    top_face_centre_px: px(Eye::Left),
                    top_face_centre_px_right: px(Eye::Right),
                }
            })
            .collect();
        TruthFile {
            width: cam.width,
            height: cam.height,
            image_format: "gray8",
            stage_z_mm: world.stage_z_mm,
            noise_seed,
            cubes,
        }
    }
}

/// A defect as scene files and annotations spell it.
pub fn defect_name(defect: &Defect) -> &'static str {
    match defect {
        Defect::BlackLine => "black-line",
        Defect::Dent => "dent",
        Defect::ChippedCorner => "chipped-corner",
    }
}

/// Everything `pickcell twin render` writes for one stereo pair.
pub struct RenderedPair {
    pub left: Vec<u8>,
    pub right: Vec<u8>,
    pub truth: Truth,
    pub file: TruthFile,
}

/// Render both views of `world`, with the left view's ground truth.
pub fn render_pair(
    renderer: &Renderer,
    world: &World,
    arm: Option<&ArmOccluder>,
    seed: u64,
) -> RenderedPair {
    let cam = renderer.camera(Eye::Left);
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut truth = Truth::new(w, h);
    let mut left = vec![0u8; w * h];
    let rc = renderer.camera(Eye::Right);
    let mut right = vec![0u8; rc.width as usize * rc.height as usize];
    let coverage = renderer.render(Eye::Left, world, arm, seed, &mut left, Some(&mut truth));
    renderer.render(Eye::Right, world, arm, seed, &mut right, None);
    let file = TruthFile::new(renderer, world, &coverage, seed);
    RenderedPair {
        left,
        right,
        truth,
        file,
    }
}

/// Write `left.png`, `right.png`, `calib.toml`, `truth.json`, `masks.png`
/// (16-bit cube ids) and `depth.pfm` (left depth, mm) into `dir`.
pub fn write_pair(
    dir: &Path,
    renderer: &Renderer,
    world: &World,
    pair: &RenderedPair,
) -> Result<(), OutputError> {
    std::fs::create_dir_all(dir).map_err(|e| out_err(dir, e))?;
    let (lc, rc) = (renderer.camera(Eye::Left), renderer.camera(Eye::Right));
    save_gray8(&dir.join("left.png"), lc.width, lc.height, &pair.left)?;
    save_gray8(&dir.join("right.png"), rc.width, rc.height, &pair.right)?;
    save_gray16(
        &dir.join("masks.png"),
        lc.width,
        lc.height,
        &pair.truth.instance,
    )?;
    let depth = dir.join("depth.pfm");
    std::fs::write(
        &depth,
        pfm::encode(lc.width as usize, lc.height as usize, &pair.truth.depth),
    )
    .map_err(|e| out_err(&depth, e))?;
    let mut rig = renderer.rig().clone();
    rig.stage_z_mm = world.stage_z_mm;
    let calib = dir.join("calib.toml");
    rig.save(&calib).map_err(|e| out_err(&calib, e))?;
    let truth = dir.join("truth.json");
    let json = serde_json::to_string_pretty(&pair.file).map_err(|e| out_err(&truth, e))?;
    std::fs::write(&truth, json + "\n").map_err(|e| out_err(&truth, e))
}

pub fn save_gray8(path: &Path, width: u32, height: u32, data: &[u8]) -> Result<(), OutputError> {
    image::save_buffer(path, data, width, height, image::ExtendedColorType::L8)
        .map_err(|e| out_err(path, e))
}

pub fn save_gray16(path: &Path, width: u32, height: u32, data: &[u16]) -> Result<(), OutputError> {
    let buffer = image::ImageBuffer::<image::Luma<u16>, &[u16]>::from_raw(width, height, data)
        .ok_or_else(|| out_err(path, "mask size does not match the image"))?;
    buffer.save(path).map_err(|e| out_err(path, e))
}
