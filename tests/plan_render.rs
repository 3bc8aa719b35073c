//! The whole perception chain on small rendered scenes: layers, positions
//! and angles against the twin's ground truth, within the issue's targets.

use std::path::{Path, PathBuf};

use pickcell::cli::plan::{configured_for, Evaluator, SceneResult};
use pickcell::config::Config;
use pickcell::vision::angle::error_mod90;
use twin::world::World;

/// One free cube on the stage and a stack of two (the lower one's top face
/// hidden), 10 mm cubes, in the default bin.
const SCENE: &str = r#"
[[cube]]
edge_mm = 10.0
centre_mm = [185.0, 35.0, 5.0]
yaw_deg = 12.0

[[cube]]
edge_mm = 10.0
centre_mm = [215.0, 62.0, 5.0]
yaw_deg = 30.0

[[cube]]
edge_mm = 10.0
centre_mm = [215.0, 62.0, 15.0]
yaw_deg = 30.0
"#;

/// The issue's target.
const ANGLE_LIMIT_DEG: f32 = 3.0;

fn model() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models/segment.onnx")
}

fn world(scene: &str) -> World {
    twin::scene::parse(scene, "plan_render scene").unwrap()
}

/// An evaluator for the rig over `world`'s bin, configured as `config`.
fn evaluator(config: &Config, world: &World) -> Evaluator {
    let [x, y] = world.bin.centre_mm;
    let rig = calib::StereoRig::default_rig(nalgebra::Point3::new(x, y, world.stage_z_mm));
    Evaluator::new(config, &model(), rig).unwrap()
}

/// Plan `scene` with the default configuration.
fn run(scene: &str) -> (Evaluator, SceneResult) {
    let world = world(scene);
    let mut eval = evaluator(&Config::default(), &world);
    let result = eval.run(&world, 0).unwrap();
    (eval, result)
}

#[test]
fn rendered_scene_is_planned_within_the_targets() {
    let (_, result) = run(SCENE);
    let score = &result.chain;
    assert_eq!(score.visible, 2, "the free cube and the top of the stack");
    assert_eq!(
        score.matches.len(),
        2,
        "both visible faces found: {score:?}"
    );
    assert_eq!(score.detections, 2, "no false detections: {score:?}");
    for m in &score.matches {
        let t = &m.truth;
        assert_eq!(m.layer, t.layer, "cube {}", t.id);
        let dxy = m.xy_error_mm();
        let dz = (m.centre_mm[2] - t.centre_mm[2]).abs();
        assert!(dxy <= 0.5, "cube {}: xy error {dxy:.2} mm", t.id);
        assert!(dz <= 1.0, "cube {}: z error {dz:.2} mm", t.id);
        let angle = m.angle_deg.expect("an angle for a fully visible face");
        let da = error_mod90(angle, t.yaw_deg);
        assert!(
            da <= ANGLE_LIMIT_DEG,
            "cube {}: angle {angle:.1} vs {:.1} deg",
            t.id,
            t.yaw_deg
        );
    }
    assert!(score.pick().is_some(), "a visible cube is chosen");
}

/// Free 10 mm cubes at yaws across the quarter turn and across the bin: the
/// edge-line estimator and the image-to-cell conversion together stay
/// within the target (the histogram alone was up to 6 degrees off here).
#[test]
fn free_cubes_get_their_angle_within_the_target() {
    let cubes = [
        (165.0, 20.0, 3.0),
        (200.0, 22.0, 12.0),
        (235.0, 25.0, 25.0),
        (165.0, 50.0, 40.0),
        (200.0, 52.0, 51.0),
        (235.0, 50.0, 60.0),
        (165.0, 80.0, 72.0),
        (200.0, 80.0, 80.0),
        (235.0, 78.0, 88.0),
    ];
    let scene: String = cubes
        .iter()
        .map(|(x, y, yaw)| {
            format!("[[cube]]\nedge_mm = 10.0\ncentre_mm = [{x}, {y}, 5.0]\nyaw_deg = {yaw}\n")
        })
        .collect();
    let score = run(&scene).1.chain;
    assert!(
        score.matches.len() >= 8,
        "most free cubes found: {} of {}",
        score.matches.len(),
        cubes.len()
    );
    for m in &score.matches {
        let angle = m.angle_deg.expect("an angle for a free cube");
        let da = error_mod90(angle, m.truth.yaw_deg);
        assert!(
            da <= ANGLE_LIMIT_DEG,
            "cube {} at yaw {:.1}: angle {angle:.2}",
            m.truth.id,
            m.truth.yaw_deg
        );
    }
}

/// A 10 mm cube mostly hidden under another looks like a small face; the
/// configured edge still gives every face 10 mm and the right layer.
#[test]
fn the_configured_edge_decides_size_and_layer() {
    let scene = r#"
[[cube]]
edge_mm = 10.0
centre_mm = [200.0, 50.0, 5.0]
yaw_deg = 5.0

[[cube]]
edge_mm = 10.0
centre_mm = [205.5, 50.0, 15.0]
yaw_deg = 5.0
"#;
    let (eval, result) = run(scene);
    for row in &eval.plan().rows {
        assert_eq!(row.edge_mm, 10.0, "row {}", row.no);
    }
    assert!(!result.chain.matches.is_empty());
    for m in &result.chain.matches {
        assert_eq!(
            m.layer, m.truth.layer,
            "cube {} (visible {:.2})",
            m.truth.id, m.truth.visible_fraction
        );
    }
}

/// A mixed bin (10 and 5 mm configured): each face is sized by its extent
/// in millimetres at its depth, so a 5 mm cube on a 10 mm one (top at
/// 15 mm, three layers of 5 mm) and a 10 mm cube on the stage both get
/// their size and layer.
#[test]
fn a_mixed_bin_sizes_faces_by_metric_extent() {
    let scene = r#"
[[cube]]
edge_mm = 10.0
centre_mm = [185.0, 40.0, 5.0]
yaw_deg = 20.0

[[cube]]
edge_mm = 10.0
centre_mm = [215.0, 60.0, 5.0]
yaw_deg = 10.0

[[cube]]
edge_mm = 5.0
centre_mm = [215.0, 60.0, 12.5]
yaw_deg = 35.0

[[cube]]
edge_mm = 5.0
centre_mm = [200.0, 75.0, 2.5]
yaw_deg = 60.0
"#;
    let world = world(scene);
    let config = configured_for(&Config::default(), &world);
    assert_eq!(config.workpiece.edges_mm().collect::<Vec<_>>(), [10.0, 5.0]);
    let mut eval = evaluator(&config, &world);
    let result = eval.run(&world, 0).unwrap();
    assert!(result.chain.matches.len() >= 2, "{:?}", result.chain);
    let rows = &eval.plan().rows;
    for m in &result.chain.matches {
        let row = &rows[m.row.expect("a plan row")];
        assert_eq!(row.edge_mm, m.truth.edge_mm, "cube {}", m.truth.id);
        // Layers count in the cube's own edge: the 5 mm cube on the 10 mm
        // one tops at 15 mm, layer 3.
        assert_eq!(m.layer, m.truth.layer, "cube {}", m.truth.id);
    }
}

/// Held-out scene 161 of `bench plan --seed 5`: a 5 mm cube on layer 2,
/// partly under a layer-3 cube, whose mask takes in the visible part of
/// the layer-1 cube beside and below it. Read from the whole mask's
/// outline, its angle was that lower cube's (12.5 deg for a yaw of 70.1)
/// and the face was pickable; read from the pixels at the face's height it
/// is its own.
#[test]
fn a_raised_face_keeps_its_angle_when_its_mask_takes_in_the_cube_below() {
    let world = pickcell::cli::plan::random_scene(5, 161, false).unwrap();
    let config = configured_for(&Config::default(), &world);
    let mut eval = evaluator(&config, &world);
    let result = eval.run(&world, 161).unwrap();
    let m = result
        .chain
        .matches
        .iter()
        .find(|m| m.truth.id == 8)
        .expect("the raised cube is found");
    let angle = m.angle_deg.expect("an angle");
    let da = error_mod90(angle, m.truth.yaw_deg);
    assert!(
        da <= ANGLE_LIMIT_DEG,
        "angle {angle:.1} vs {:.1} deg",
        m.truth.yaw_deg
    );
}
