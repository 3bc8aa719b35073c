//! `pickcell plan` as a technician runs it on a rendered pair: the table,
//! and `--dump` writing what the plan was made from.

use std::path::Path;
use std::process::Command;

use pickcell::vision::pfm::Pfm;

const PICKCELL: &str = env!("CARGO_BIN_EXE_pickcell");

fn pickcell(args: &[&str]) -> std::process::Output {
    let out = Command::new(PICKCELL)
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("running pickcell");
    assert!(
        out.status.success(),
        "pickcell {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn path(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 temporary path")
}

#[test]
fn plan_dumps_the_rectified_image_disparity_and_masks_of_its_rows() {
    let dir = tempfile::tempdir().unwrap();
    let render = dir.path().join("render");
    let dump = dir.path().join("dump");
    pickcell(&[
        "twin",
        "render",
        "--scene",
        "config/scenes/ref-10mm.toml",
        "--out",
        path(&render),
    ]);
    let out = pickcell(&[
        "plan",
        "--left",
        path(&render.join("left.png")),
        "--right",
        path(&render.join("right.png")),
        "--calib",
        path(&render.join("calib.toml")),
        "--json",
        "--dump",
        path(&dump),
    ]);
    let mut rows: Vec<u16> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|line| {
            let row: serde_json::Value = serde_json::from_str(line).unwrap();
            row["no"].as_u64().unwrap() as u16
        })
        .collect();
    rows.sort_unstable();
    assert!(!rows.is_empty());

    let left = image::open(dump.join("left.png")).unwrap().to_luma8();
    assert_eq!(left.dimensions(), (1280, 1024));
    let bytes = std::fs::read(dump.join("disparity.pfm")).unwrap();
    let disparity = Pfm::from_bytes(&bytes, "disparity.pfm").unwrap();
    assert_eq!((disparity.width, disparity.height), (1280, 1024));
    assert!(disparity.data.iter().any(|d| d.is_finite()));
    let masks = image::open(dump.join("masks.png")).unwrap().to_luma16();
    let mut labels: Vec<u16> = masks.pixels().map(|p| p.0[0]).filter(|&l| l > 0).collect();
    labels.sort_unstable();
    labels.dedup();
    assert_eq!(labels, rows, "every row's mask, and nothing else");
}
