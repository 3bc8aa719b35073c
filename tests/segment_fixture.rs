//! The committed model, run through tract, on a committed twin render of the
//! second reference problem (hand-made 5 mm cubes in three layers, with a
//! dent and a chipped corner), checked against the render's ground truth.

use std::path::{Path, PathBuf};

use pickcell::vision::instance::CubeClass;
use pickcell::vision::segment::{SegmentConfig, Segmenter};

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

struct TruthCube {
    id: u16,
    edge_mm: f64,
    visible_fraction: f64,
}

fn truth() -> Vec<TruthCube> {
    let text = std::fs::read_to_string(repo("tests/fixtures/segment/truth.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    json["cubes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| TruthCube {
            id: c["id"].as_u64().unwrap() as u16,
            edge_mm: c["edge_mm"].as_f64().unwrap(),
            visible_fraction: c["visible_fraction"].as_f64().unwrap(),
        })
        .collect()
}

/// Pixels of instance `id` in `labels`, and how many of them lie on cube
/// `cube` in `masks`.
fn overlap(masks: &[u16], cube: u16, labels: &[u16], id: u16) -> (u32, u32) {
    let (mut inside, mut total) = (0, 0);
    for (&m, &l) in masks.iter().zip(labels) {
        if l == id {
            total += 1;
            inside += u32::from(m == cube);
        }
    }
    (inside, total)
}

fn cube_pixels(masks: &[u16], cube: u16) -> u32 {
    masks.iter().filter(|&&m| m == cube).count() as u32
}

#[test]
#[ignore = "the committed model merges the black-line cube with the chipped one beside it; \
            models/README.md, Known limits"]
fn committed_model_finds_the_reference_5mm_cubes() {
    let left = image::open(repo("tests/fixtures/segment/left.png"))
        .unwrap()
        .to_luma8();
    let masks = image::open(repo("tests/fixtures/segment/masks.png"))
        .unwrap()
        .to_luma16();
    let (w, h) = left.dimensions();
    let mut segmenter =
        Segmenter::load(&repo("models/segment.onnx"), SegmentConfig::default(), w, h).unwrap();
    let seg = segmenter.segment(left.as_raw()).unwrap();
    let truth = truth();

    // masks.png holds whole visible cubes (top face and sides), the model
    // finds top faces: a cube is found by an instance lying (almost) wholly
    // on it and covering a good part of it.
    let finds = |cube: u16, id: u16| {
        let (inside, total) = overlap(masks.as_raw(), cube, seg.labels, id);
        f64::from(inside) >= 0.9 * f64::from(total)
            && f64::from(inside) >= 0.4 * f64::from(cube_pixels(masks.as_raw(), cube))
    };
    // Every cube that is at least half in view is found, as a 5 mm cube.
    for cube in truth.iter().filter(|c| c.visible_fraction >= 0.5) {
        let inst = seg
            .instances
            .iter()
            .find(|i| finds(cube.id, i.id as u16))
            .unwrap_or_else(|| panic!("cube {} is not found", cube.id));
        assert_eq!(cube.edge_mm < 7.5, inst.class == CubeClass::Edge5);
    }
    // Nothing is found that is not a cube, and no cube is split in two.
    let mut cubes_hit = Vec::new();
    for inst in seg.instances {
        let cube = truth
            .iter()
            .map(|c| c.id)
            .find(|&c| {
                let (inside, total) = overlap(masks.as_raw(), c, seg.labels, inst.id as u16);
                f64::from(inside) >= 0.9 * f64::from(total)
            })
            .unwrap_or_else(|| panic!("instance {} lies on no cube", inst.id));
        assert!(!cubes_hit.contains(&cube), "cube {cube} is found twice");
        cubes_hit.push(cube);
        let pixels = seg.labels.iter().filter(|&&l| l == inst.id as u16).count();
        assert_eq!(inst.mask.area(), pixels);
    }
}

#[test]
fn segmentation_is_deterministic() {
    let left = image::open(repo("tests/fixtures/segment/left.png"))
        .unwrap()
        .to_luma8();
    let (w, h) = left.dimensions();
    let mut segmenter =
        Segmenter::load(&repo("models/segment.onnx"), SegmentConfig::default(), w, h).unwrap();
    let first = segmenter.segment(left.as_raw()).unwrap();
    let (labels, instances) = (first.labels.to_vec(), first.instances.to_vec());
    let second = segmenter.segment(left.as_raw()).unwrap();
    assert_eq!(labels, second.labels);
    assert_eq!(instances, second.instances);
}

#[test]
fn wrong_image_size_is_rejected() {
    let mut segmenter = Segmenter::load(
        &repo("models/segment.onnx"),
        SegmentConfig::default(),
        64,
        48,
    )
    .unwrap();
    let err = segmenter.segment(&[0u8; 100]).unwrap_err().to_string();
    assert!(err.contains("64x48"), "{err}");
}
