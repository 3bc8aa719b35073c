//! `pickcell bench segment --dataset`: the truth it counts per row is the
//! dataset's, whatever the model finds.

use std::path::Path;
use std::process::Command;

const PICKCELL: &str = env!("CARGO_BIN_EXE_pickcell");

/// `(found, truths)` of the report line that starts with `label`.
fn row(report: &str, label: &str) -> (usize, usize) {
    let line = report
        .lines()
        .find(|l| l.trim_start().starts_with(label))
        .unwrap_or_else(|| panic!("no line {label:?} in\n{report}"));
    let counts = line.rsplit('(').next().unwrap().trim_end_matches(')');
    let (found, truths) = counts.split_once(" / ").unwrap();
    (found.parse().unwrap(), truths.trim().parse().unwrap())
}

#[test]
fn recall_rows_count_the_faces_by_their_visible_share() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let status = Command::new(PICKCELL)
        .args(["twin", "dataset", "--count", "3", "--seed", "5", "--out"])
        .arg(&data)
        .status()
        .unwrap();
    assert!(status.success());
    let out = Command::new(PICKCELL)
        .args(["bench", "segment", "--dataset"])
        .arg(&data)
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")))
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let report = String::from_utf8(out.stdout).unwrap();

    let text = std::fs::read_to_string(data.join("annotations.json")).unwrap();
    let coco: serde_json::Value = serde_json::from_str(&text).unwrap();
    let shares: Vec<f64> = coco["annotations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| {
            a["attributes"]["top_face_visible_fraction"]
                .as_f64()
                .unwrap()
        })
        .collect();
    let at_least = |s: f64| shares.iter().filter(|&&v| v >= s).count();

    let all = row(&report, "recall   ");
    let visible = row(&report, "recall, >= 25 % visible");
    let whole = row(&report, "recall, >= 90 % visible");
    assert_eq!(all.1, shares.len());
    assert_eq!(visible.1, at_least(0.25));
    assert_eq!(whole.1, at_least(0.9));
    // The scenes hold partly hidden faces, so the three rows differ.
    assert!(whole.1 < visible.1 && visible.1 < all.1, "{report}");
    assert!(whole.0 <= visible.0 && visible.0 <= all.0, "{report}");
    assert!(whole.0 <= whole.1);
}
