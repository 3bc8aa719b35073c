//! `pickcell bench stereo --save-rectified` writes the rectified pair the
//! matcher saw and the true disparity of every rectified pixel, so that
//! bench/compare_stereo.py can score OpenCV on the very same input. The
//! truth must agree with what the matcher finds on a twin render.

use std::path::Path;
use std::process::Command;

use pickcell::vision::pfm::Pfm;

fn pickcell(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_pickcell"))
        .args(args)
        .output()
        .expect("run pickcell");
    assert!(
        out.status.success(),
        "pickcell {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn saved_truth_disparity_matches_the_matcher_on_a_twin_render() {
    let dir = std::env::temp_dir().join(format!("pickcell-stereo-truth-{}", std::process::id()));
    let d = |name: &str| dir.join(name).to_str().unwrap().to_owned();
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/scenes/ref-10mm.toml");
    pickcell(&[
        "twin",
        "render",
        "--scene",
        scene.to_str().unwrap(),
        "--out",
        &d("raw"),
    ]);
    let raw = |name: &str| format!("{}/{name}", d("raw"));
    pickcell(&[
        "bench",
        "stereo",
        "--left",
        &raw("left.png"),
        "--right",
        &raw("right.png"),
        "--calib",
        &raw("calib.toml"),
        "--bin",
        "200,50,120,100,0,20",
        "--truth-depth",
        &raw("depth.pfm"),
        "--resolution",
        "half",
        "--thread-counts",
        "1",
        "--runs",
        "1",
        "--out",
        &d("ours.pfm"),
        "--save-rectified",
        &d("rect"),
    ]);

    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d("rect/rectification.json")).unwrap())
            .unwrap();
    let roi: Vec<usize> = saved["roi"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as usize)
        .collect();
    assert_eq!(saved["q"].as_array().map(Vec::len), Some(4), "Q is saved");
    for name in ["left.png", "right.png"] {
        let img = image::open(d(&format!("rect/{name}"))).unwrap();
        assert_eq!((img.width(), img.height()), (1280, 1024), "{name}");
    }

    let truth = Pfm::load(Path::new(&d("rect/truth-disparity.pfm"))).unwrap();
    let ours = Pfm::load(Path::new(&d("ours.pfm"))).unwrap();
    let mut errors = Vec::new();
    for y in roi[1]..roi[3] {
        for x in roi[0]..roi[2] {
            let (t, o) = (
                truth.data[y * truth.width + x],
                ours.data[y * ours.width + x],
            );
            assert!(t.is_infinite() || t > 0.0, "truth {t} at {x},{y}");
            if t.is_finite() && o.is_finite() {
                errors.push((t - o).abs());
            }
        }
    }
    let area = (roi[2] - roi[0]) * (roi[3] - roi[1]);
    assert!(
        errors.len() > area / 2,
        "{} of {area} ROI pixels compared",
        errors.len()
    );
    errors.sort_by(f32::total_cmp);
    let median = errors[errors.len() / 2];
    let within_1px = errors.iter().filter(|&&e| e <= 1.0).count() as f64 / errors.len() as f64;
    // With the bench's default penalties the matcher is within 1 px of
    // the truth on about 75 % of these pixels, median about 0.4 px: a
    // truth off by a pixel, or mirrored, fails here.
    assert!(median < 0.5, "median |truth - matched| {median} px");
    assert!(within_1px > 0.6, "{within_1px} within 1 px");
    std::fs::remove_dir_all(&dir).unwrap();
}
