//! `pickcell demo` end to end: the twin's arm on a pty, its cameras on
//! iceoryx2, the whole perception chain and the cell, on the 5 mm
//! reference scene, with either tool.

use std::path::Path;
use std::process::Command;

fn demo(tool: &str, out: &Path) -> (bool, serde_json::Value) {
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/config/scenes/ref-5mm.toml");
    let status = Command::new(env!("CARGO_BIN_EXE_pickcell"))
        .args(["demo", "--speed", "20", "--tool", tool, "--scene", scene])
        .arg("--out")
        .arg(out)
        .status()
        .expect("running pickcell demo");
    let summary = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    (status.success(), serde_json::from_str(&summary).unwrap())
}

#[test]
fn the_cup_empties_the_5mm_reference_bin() {
    let out = tempfile::tempdir().unwrap();
    let (ok, summary) = demo("suction-cup", out.path());
    assert!(ok, "{summary:#}");
    assert_eq!(summary["final_state"], "Done");
    assert_eq!(summary["tray_count"], 5);
    assert_eq!(summary["collisions"], 0);
    assert_eq!(summary["perception"]["layer_accuracy_percent"], 100.0);
}

/// The three 5 mm cubes of layer 1 stand about 1 to 3 mm apart, too close
/// for 4 mm jaws: once the two on top are taken, the gripper cell is stuck.
/// With no technician the demo stops it safely and says why.
#[test]
fn the_gripper_stops_safely_where_its_jaws_do_not_fit() {
    let out = tempfile::tempdir().unwrap();
    let (ok, summary) = demo("gripper", out.path());
    assert!(!ok, "{summary:#}");
    assert_eq!(summary["tool"], "gripper");
    assert_eq!(summary["needed_technician"], "stuck");
    assert_eq!(summary["final_state"], "Stopped");
    assert_eq!(summary["tray_count"], 2);
    assert_eq!(summary["collisions"], 0);
}
