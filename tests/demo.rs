//! `pickcell demo` end to end: the twin's arm on a pty, its cameras on
//! iceoryx2, the whole perception chain and the cell, on the 5 mm
//! reference scene with either tool, on random heaps with the cup and the
//! jaws, and on a bin with a cube out of the arm's reach.

use std::path::Path;
use std::process::Command;

const REF_5MM: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/scenes/ref-5mm.toml");
const RANDOM_10MM: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/config/scenes/random-10mm-seed7.toml"
);
const RANDOM_5MM: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/config/scenes/random-5mm-seed3.toml"
);

fn demo(tool: &str, scene: &Path, out: &Path) -> (bool, serde_json::Value) {
    let status = Command::new(env!("CARGO_BIN_EXE_pickcell"))
        .args(["demo", "--speed", "20", "--tool", tool, "--scene"])
        .arg(scene)
        .arg("--out")
        .arg(out)
        .status()
        .expect("running pickcell demo");
    let summary = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    (status.success(), serde_json::from_str(&summary).unwrap())
}

/// Runs the demo and checks that `tool` emptied the bin of `scene`'s
/// `count` cubes without a collision; returns the summary.
fn assert_empties(tool: &str, scene: &str, count: u32) -> serde_json::Value {
    let out = tempfile::tempdir().unwrap();
    let (ok, summary) = demo(tool, Path::new(scene), out.path());
    assert!(ok, "{summary:#}");
    assert_eq!(summary["final_state"], "Done");
    assert_eq!(summary["tray_count"], count);
    assert_eq!(summary["collisions"], 0);
    summary
}

#[test]
fn the_cup_empties_the_5mm_reference_bin() {
    let summary = assert_empties("suction-cup", REF_5MM, 5);
    assert_eq!(summary["perception"]["layer_accuracy_percent"], 100.0);
}

/// Ten 10 mm cubes heaped in three layers. As the heap comes down, slivers
/// of cubes under others have no depth; the cup still takes a cube whose
/// whole face it sees within its reach, so the bin is emptied.
#[test]
fn the_cup_empties_a_random_10mm_heap() {
    assert_empties("suction-cup", RANDOM_10MM, 10);
}

/// The top cube of this heap shares one mask with a lower face and its own
/// side face (the segmenter merged them); the plan cuts it to its own
/// depths, and the cup takes it and then the rest.
#[test]
fn the_cup_empties_a_random_5mm_heap() {
    assert_empties("suction-cup", RANDOM_5MM, 8);
}

/// The same ten-cube heap with the jaws. As it comes down, slivers of the
/// lower layers left of the stack have no depth; the stack's own cubes
/// hide them from the right camera, which bounds how high they reach, so
/// they do not block the jaws at the stack's top and the bin is emptied.
#[test]
fn the_gripper_empties_a_random_10mm_heap() {
    assert_empties("gripper", RANDOM_10MM, 10);
}

/// The three 5 mm cubes of layer 1 stand about 1 to 3 mm apart, too close
/// for 4 mm jaws: once the two on top are taken, the gripper cell is stuck.
/// With no technician the demo stops it safely and says why.
#[test]
fn the_gripper_stops_safely_where_its_jaws_do_not_fit() {
    let out = tempfile::tempdir().unwrap();
    let (ok, summary) = demo("gripper", Path::new(REF_5MM), out.path());
    assert!(!ok, "{summary:#}");
    assert_eq!(summary["tool"], "gripper");
    assert_eq!(summary["needed_technician"], "stuck");
    assert_eq!(summary["final_state"], "Stopped");
    assert_eq!(summary["tray_count"], 2);
    assert_eq!(summary["collisions"], 0);
}

/// Two cubes in the default bin: one in its middle, one at its inner edge, 152 mm
/// from the arm's base, where the Magician reaches no lower than about
/// z -48 mm and the stage lies at -60. The cell takes the first, then stops
/// as stuck because the other is out of reach. Sent there, the arm (the
/// twin's, by the same kinematics) would stop with a limit alarm: a fault.
#[test]
fn a_cube_out_of_reach_stops_the_cell_as_stuck_not_as_a_fault() {
    let out = tempfile::tempdir().unwrap();
    let scene = out.path().join("edge.toml");
    std::fs::write(
        &scene,
        r#"
[[cube]]
edge_mm = 10.0
centre_mm = [225.0, 60.0, 5.0]
yaw_deg = 10.0

[[cube]]
edge_mm = 10.0
centre_mm = [151.0, 15.0, 5.0]
yaw_deg = 0.0
"#,
    )
    .unwrap();
    let (ok, summary) = demo("suction-cup", &scene, &out.path().join("run"));
    assert!(!ok, "{summary:#}");
    assert_eq!(summary["needed_technician"], "stuck");
    assert_eq!(summary["stuck_reason"], "Unreachable");
    assert_eq!(summary["tray_count"], 1);
    assert_eq!(summary["faults"], 0);
    assert_eq!(summary["collisions"], 0);
}
