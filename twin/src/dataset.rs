//! Training data for the top-face segmentation: random heaps rendered
//! under randomised lighting, surfaces, defects, camera pose, noise and
//! blur, with instance masks in COCO JSON.
//!
//! Layout of the output directory:
//! - `images/NNNNNN.png`: left images, 8-bit grayscale;
//! - `top_faces/NNNNNN.png`: 16-bit ids of the visible top-face pixels (0 =
//!   none), the same pixels as the COCO masks;
//! - `instances/NNNNNN.png`: 16-bit ids of all visible cube pixels;
//! - `annotations.json`: COCO, one annotation per cube whose visible top
//!   face has at least [`MIN_AREA_PX`] pixels; `segmentation` is COCO's
//!   uncompressed RLE (column-major run lengths, starting with a background
//!   run) of the visible top face, categories `5mm` (1) and `10mm` (2).
//!   Each annotation also carries `defects` (the cube's, as `pickcell bench
//!   segment` reads them) and an `attributes` object: the cube's id, edge,
//!   layer, tilt, defects, the defects drawn on its top face, and how much
//!   of the cube and of its top face is visible (see docs/twin.md).
//!
//! Image i depends only on (seed, i), so a data set can be regrown or
//! extended exactly.

use std::path::Path;

use calib::StereoRig;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{rngs::ChaCha8Rng, RngExt, SeedableRng};
use serde::Serialize;

use crate::render::output::{defect_name, save_gray16, save_gray8, OutputError};
use crate::render::{
    defects_on_face, top_local_face, Coverage, Eye, Light, RenderConfig, Renderer, Truth,
};
use crate::scene::generate::{generate, GenerateSpec};
use crate::scene::layer;
use crate::world::{Bin, Defect, Tray, World};

/// Smaller top faces are left out: too few pixels to learn a shape from.
pub const MIN_AREA_PX: u32 = 30;

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
}

#[derive(Serialize)]
struct Coco {
    info: CocoInfo,
    images: Vec<CocoImage>,
    annotations: Vec<CocoAnnotation>,
    categories: Vec<CocoCategory>,
}

#[derive(Serialize)]
struct CocoInfo {
    description: String,
    seed: u64,
}

#[derive(Serialize)]
struct CocoImage {
    id: u64,
    file_name: String,
    width: u32,
    height: u32,
}

#[derive(Serialize)]
struct CocoCategory {
    id: u32,
    name: &'static str,
    supercategory: &'static str,
}

#[derive(Serialize)]
struct CocoAnnotation {
    id: u64,
    image_id: u64,
    category_id: u32,
    segmentation: Rle,
    area: u32,
    bbox: [u32; 4],
    iscrowd: u8,
    /// Not COCO: the cube's id in the masks, its layer and tilt (also in
    /// `attributes`, kept here for older readers).
    cube_id: u16,
    layer: u32,
    tilt_deg: f64,
    /// Not COCO: the cube's defects, as `models/defect_scenes.py` writes them.
    defects: Vec<&'static str>,
    attributes: CubeAttributes,
}

/// Not COCO: what an evaluation may want to split its figures by.
#[derive(Serialize)]
struct CubeAttributes {
    cube_id: u16,
    /// Nominal edge (mean of the three), mm.
    edge_mm: f64,
    /// 1 = on the stage.
    layer: u32,
    /// Tilt of the top face from horizontal.
    tilt_deg: f64,
    /// All of the cube's defects, as in the scene.
    defects: Vec<&'static str>,
    /// Those of them drawn on the annotated (top) face.
    top_face_defects: Vec<&'static str>,
    /// Share of the whole cube's image not hidden by anything (truth.json's
    /// `visible_fraction`), and its pixels.
    visible_fraction: f64,
    visible_pixels: u32,
    /// Share of the top face's image not hidden: `area` over the pixels
    /// whose ray enters the cube through its top face.
    top_face_visible_fraction: f64,
}

#[derive(Serialize)]
struct Rle {
    counts: Vec<u32>,
    size: [u32; 2],
}

/// What was written.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DatasetSummary {
    pub images: usize,
    pub annotations: usize,
}

/// Write `count` images starting from `rig` (jittered per image) into `out`.
pub fn write_dataset(
    out: &Path,
    count: usize,
    seed: u64,
    rig: &StereoRig,
) -> Result<DatasetSummary, DatasetError> {
    for sub in ["images", "top_faces", "instances"] {
        let dir = out.join(sub);
        std::fs::create_dir_all(&dir).map_err(|source| DatasetError::Io {
            path: dir.display().to_string(),
            source,
        })?;
    }
    let (w, h) = (rig.left.width, rig.left.height);
    let mut renderer = Renderer::new(rig.clone(), RenderConfig::default());
    let mut truth = Truth::new(w as usize, h as usize);
    let mut image = vec![0u8; w as usize * h as usize];
    let mut coco = Coco {
        info: CocoInfo {
            description: "pickcell twin: top faces of cubes, left camera".into(),
            seed,
        },
        images: Vec::new(),
        annotations: Vec::new(),
        categories: vec![
            CocoCategory {
                id: 1,
                name: "5mm",
                supercategory: "cube",
            },
            CocoCategory {
                id: 2,
                name: "10mm",
                supercategory: "cube",
            },
        ],
    };
    for i in 0..count {
        let mut rng = ChaCha8Rng::seed_from_u64(
            seed.wrapping_mul(0x9e37_79b9_7f4a_7c15)
                .wrapping_add(i as u64),
        );
        let world = random_world(&mut rng);
        renderer.set_config(random_config(&mut rng));
        renderer.set_cell_from_left(jitter(&mut rng, rig, &world));
        let coverage = renderer.render(
            Eye::Left,
            &world,
            None,
            rng.random(),
            &mut image,
            Some(&mut truth),
        );

        let id = i as u64 + 1;
        let name = format!("{i:06}.png");
        // The three PNGs and the masks' encoding on both cores.
        let save = |dir: &str, gray8: Option<&[u8]>, gray16: &[u16]| {
            let path = out.join(dir).join(&name);
            match gray8 {
                Some(data) => save_gray8(&path, w, h, data),
                None => save_gray16(&path, w, h, gray16),
            }
        };
        let ((saved_image, saved_top), (saved_instances, annotations)) = rayon::join(
            || {
                rayon::join(
                    || save("images", Some(&image), &[]),
                    || save("top_faces", None, &truth.top_face),
                )
            },
            || {
                rayon::join(
                    || save("instances", None, &truth.instance),
                    || annotate(&world, &coverage, &truth.top_face, w, h, id),
                )
            },
        );
        saved_image?;
        saved_top?;
        saved_instances?;
        coco.images.push(CocoImage {
            id,
            file_name: format!("images/{name}"),
            width: w,
            height: h,
        });
        for mut annotation in annotations {
            annotation.id = coco.annotations.len() as u64 + 1;
            coco.annotations.push(annotation);
        }
    }
    let path = out.join("annotations.json");
    let json = serde_json::to_string(&coco).expect("COCO always serialises");
    std::fs::write(&path, json).map_err(|source| DatasetError::Io {
        path: path.display().to_string(),
        source,
    })?;
    Ok(DatasetSummary {
        images: coco.images.len(),
        annotations: coco.annotations.len(),
    })
}

/// The annotations of one image (ids still 0): every cube whose visible
/// top face has at least [`MIN_AREA_PX`] pixels.
fn annotate(
    world: &World,
    coverage: &Coverage,
    top_faces: &[u16],
    w: u32,
    h: u32,
    image_id: u64,
) -> Vec<CocoAnnotation> {
    let boxes = bounding_boxes(top_faces, w as usize);
    let mut annotations = Vec::new();
    for (index, cube) in world.cubes.iter().enumerate() {
        let cube_id = u16::try_from(cube.id).unwrap_or(u16::MAX);
        let Some(&bbox) = boxes.get(&cube_id) else {
            continue;
        };
        let (rle, area) = encode_mask(top_faces, w, h, cube_id, bbox);
        if area < MIN_AREA_PX {
            continue;
        }
        let (normal, _) = cube.top_face();
        let tilt_deg = normal.z.clamp(-1.0, 1.0).acos().to_degrees();
        let defects: Vec<&'static str> = cube.defects.iter().map(defect_name).collect();
        let top_face_defects = defects_on_face(cube, top_local_face(cube))
            .iter()
            .map(defect_name)
            .collect();
        let footprint = coverage.top_face_footprint[index];
        annotations.push(CocoAnnotation {
            id: 0,
            image_id,
            category_id: if cube.edge_mm() < 7.5 { 1 } else { 2 },
            segmentation: rle,
            area,
            bbox: [
                bbox[0],
                bbox[1],
                bbox[2] - bbox[0] + 1,
                bbox[3] - bbox[1] + 1,
            ],
            iscrowd: 0,
            cube_id,
            layer: layer(cube),
            tilt_deg,
            defects: defects.clone(),
            attributes: CubeAttributes {
                cube_id,
                edge_mm: cube.edge_mm(),
                layer: layer(cube),
                tilt_deg,
                defects,
                top_face_defects,
                visible_fraction: coverage.visible_fraction(index),
                visible_pixels: coverage.visible[index],
                top_face_visible_fraction: if footprint == 0 {
                    0.0
                } else {
                    (f64::from(area) / f64::from(footprint)).min(1.0)
                },
            },
        });
    }
    annotations
}

/// The pixel box [x0, y0, x1, y1] (inclusive) of every non-zero id, in one
/// row-major pass.
fn bounding_boxes(mask: &[u16], w: usize) -> std::collections::HashMap<u16, [u32; 4]> {
    let mut boxes = std::collections::HashMap::new();
    for (y, row) in mask.chunks(w).enumerate() {
        let y = y as u32;
        for (x, &id) in row.iter().enumerate() {
            if id != 0 {
                let x = x as u32;
                let b = boxes.entry(id).or_insert([x, y, x, y]);
                *b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
            }
        }
    }
    boxes
}

/// COCO uncompressed RLE and area of the pixels equal to `id`, which all lie
/// in `bbox` ([x0, y0, x1, y1], inclusive): only the box is read, the rest
/// is background.
fn encode_mask(mask: &[u16], w: u32, h: u32, id: u16, bbox: [u32; 4]) -> (Rle, u32) {
    let (w, h) = (w as usize, h as usize);
    let [x0, y0, x1, y1] = bbox.map(|v| v as usize);
    let mut runs = Runs::default();
    let mut area = 0u32;
    // COCO runs go down the columns, starting with a run of background.
    runs.add(false, x0 * h);
    for x in x0..=x1 {
        runs.add(false, y0);
        for y in y0..=y1 {
            let on = mask[y * w + x] == id;
            area += u32::from(on);
            runs.add(on, 1);
        }
        runs.add(false, h - 1 - y1);
    }
    runs.add(false, (w - 1 - x1) * h);
    (
        Rle {
            counts: runs.finish(),
            size: [h as u32, w as u32],
        },
        area,
    )
}

/// Run lengths of alternating background and mask, background first.
#[derive(Default)]
struct Runs {
    counts: Vec<u32>,
    run: u32,
    inside: bool,
}

impl Runs {
    fn add(&mut self, on: bool, n: usize) {
        if n == 0 {
            return;
        }
        if on != self.inside {
            self.counts.push(self.run);
            self.run = 0;
            self.inside = on;
        }
        self.run += n as u32;
    }

    fn finish(mut self) -> Vec<u32> {
        self.counts.push(self.run);
        self.counts
    }
}

/// A random heap of 5 or 10 mm cubes with random colours and defects.
fn random_world(rng: &mut ChaCha8Rng) -> World {
    let five = rng.random_bool(0.5);
    let bin = Bin {
        size_mm: [
            rng.random_range(100.0..130.0),
            rng.random_range(85.0..110.0),
        ],
        wall_mm: rng.random_range(12.0..30.0),
        centre_mm: [
            200.0 + rng.random_range(-8.0..8.0),
            50.0 + rng.random_range(-8.0..8.0),
        ],
    };
    let mut count = if five {
        rng.random_range(3..14)
    } else {
        rng.random_range(3..15)
    };
    let cubes = loop {
        let spec = GenerateSpec {
            count,
            edge_mm: if five { 5.0 } else { 10.0 },
            layers: rng.random_range(1..=3u32).min(count),
            seed: rng.random(),
            colour: None,
            size_error: if five {
                rng.random_range(0.0..0.04)
            } else {
                rng.random_range(0.0..0.01)
            },
            anywhere: false,
        };
        match generate(&spec, &bin, &[]) {
            Ok(cubes) => break cubes,
            // A crowded heap found no place for a cube: make a smaller one.
            Err(_) => count = (count - 1).max(1),
        }
    };
    let base = random_colour(rng);
    let cubes = cubes
        .into_iter()
        .map(|mut cube| {
            cube.colour = if rng.random_bool(0.7) {
                vary(rng, base)
            } else {
                random_colour(rng)
            };
            for (defect, p) in [
                (Defect::BlackLine, 0.12),
                (Defect::Dent, 0.12),
                (Defect::ChippedCorner, 0.08),
            ] {
                if rng.random_bool(p) {
                    cube.defects.push(defect);
                }
            }
            cube
        })
        .collect();
    World {
        stage_z_mm: -60.0,
        bin,
        tray: Tray::default(),
        cubes,
    }
}

fn random_colour(rng: &mut ChaCha8Rng) -> [u8; 3] {
    std::array::from_fn(|_| rng.random_range(60..=240))
}

fn vary(rng: &mut ChaCha8Rng, c: [u8; 3]) -> [u8; 3] {
    c.map(|v| (i32::from(v) + rng.random_range(-12..=12)).clamp(0, 255) as u8)
}

fn random_config(rng: &mut ChaCha8Rng) -> RenderConfig {
    let lights = (0..rng.random_range(1..=3))
        .map(|_| Light {
            offset_mm: [
                rng.random_range(-250.0..250.0),
                rng.random_range(-250.0..250.0),
                rng.random_range(250.0..650.0),
            ],
            intensity: rng.random_range(0.2..0.9),
        })
        .collect();
    RenderConfig {
        lights,
        ambient: rng.random_range(0.05..0.35),
        exposure: rng.random_range(0.7..1.5),
        noise: rng.random_range(0.3..4.0),
        blur_px: rng.random_range(0.0..1.4),
        stage_albedo: rng.random_range(0.15..0.7),
        bin_albedo: rng.random_range(0.05..0.5),
        texture_contrast: rng.random_range(0.0..0.5),
        texture_seed: rng.random(),
        wall_thickness_mm: rng.random_range(2.0..5.0),
    }
}

/// The rig's left pose turned by up to 2 degrees about the bin centre and
/// moved by up to 10 mm.
fn jitter(rng: &mut ChaCha8Rng, rig: &StereoRig, world: &World) -> Isometry3<f64> {
    let mut angle = || rng.random_range(-2.0f64..2.0).to_radians();
    let turn = UnitQuaternion::from_euler_angles(angle(), angle(), angle());
    let shift = Vector3::from_fn(|_, _| rng.random_range(-10.0..10.0));
    let [cx, cy] = world.bin.centre_mm;
    let pivot = Translation3::new(cx, cy, world.stage_z_mm);
    Translation3::from(shift) * pivot * turn * pivot.inverse() * rig.cell_from_left
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn rle_runs_go_down_the_columns() {
        // 3 x 2 image, id 7 at (1, 0) and (1, 1) and (2, 1).
        let mask = [0, 7, 0, 0, 7, 7];
        let boxes = bounding_boxes(&mask, 3);
        assert_eq!(boxes.len(), 1);
        assert_eq!(boxes[&7], [1, 0, 2, 1]);
        let (rle, area) = encode_mask(&mask, 3, 2, 7, boxes[&7]);
        assert_eq!(rle.counts, vec![2, 2, 1, 1]);
        assert_eq!(rle.size, [2, 3]);
        assert_eq!(area, 3);
        // A mask starting at the first pixel starts with an empty background run.
        let (rle, _) = encode_mask(&[5, 0, 0, 0], 2, 2, 5, [0, 0, 0, 0]);
        assert_eq!(rle.counts, vec![0, 1, 3]);
    }

    #[test]
    fn a_small_dataset_has_images_and_top_face_annotations() {
        let dir = std::env::temp_dir().join(format!("pickcell-dataset-{}", std::process::id()));
        let rig = StereoRig::default_rig(Point3::new(200.0, 50.0, -60.0));
        let summary = write_dataset(&dir, 2, 5, &rig).unwrap();
        assert_eq!(summary.images, 2);
        assert!(summary.annotations >= 2, "{summary:?}");
        let coco: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("annotations.json")).unwrap())
                .unwrap();
        let ann = &coco["annotations"][0];
        let counts: u64 = ann["segmentation"]["counts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_u64().unwrap())
            .sum();
        assert_eq!(counts, 1280 * 1024);
        for ann in coco["annotations"].as_array().unwrap() {
            let a = &ann["attributes"];
            assert_eq!(a["cube_id"], ann["cube_id"]);
            assert!([5.0, 10.0]
                .iter()
                .any(|e| (a["edge_mm"].as_f64().unwrap() - e).abs() < 0.5));
            for key in ["visible_fraction", "top_face_visible_fraction"] {
                let f = a[key].as_f64().unwrap();
                assert!(f > 0.0 && f <= 1.0, "{key} {f}");
            }
            let defects = a["defects"].as_array().unwrap();
            assert_eq!(&ann["defects"], &a["defects"]);
            assert!(a["top_face_defects"]
                .as_array()
                .unwrap()
                .iter()
                .all(|d| defects.contains(d)));
        }
        assert!(dir.join("top_faces/000001.png").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
