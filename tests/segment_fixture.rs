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

fn iou(a: &[u16], a_id: u16, b: &[u16], b_id: u16) -> f64 {
    let (mut inter, mut union) = (0u32, 0u32);
    for (&x, &y) in a.iter().zip(b) {
        let (ia, ib) = (x == a_id, y == b_id);
        inter += u32::from(ia && ib);
        union += u32::from(ia || ib);
    }
    f64::from(inter) / f64::from(union.max(1))
}

#[test]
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

    // Every cube that is at least half in view is found, as a 5 mm cube.
    for cube in truth.iter().filter(|c| c.visible_fraction >= 0.5) {
        let best = seg
            .instances
            .iter()
            .map(|i| (i, iou(masks.as_raw(), cube.id, seg.labels, i.id as u16)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or_else(|| panic!("no instances at all, cube {} missed", cube.id));
        assert!(best.1 >= 0.5, "cube {} best IoU {:.2}", cube.id, best.1);
        assert_eq!(cube.edge_mm < 7.5, best.0.class == CubeClass::Edge5);
    }
    // Nothing is found that is not a cube.
    for inst in seg.instances {
        let best = truth
            .iter()
            .map(|c| iou(masks.as_raw(), c.id, seg.labels, inst.id as u16))
            .fold(0.0, f64::max);
        assert!(
            best >= 0.5,
            "instance {} matches no cube (IoU {best:.2})",
            inst.id
        );
        assert_eq!(
            inst.mask.area(),
            seg.labels.iter().filter(|&&l| l == inst.id as u16).count()
        );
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
