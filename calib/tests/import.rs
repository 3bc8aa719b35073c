//! The OpenCV and ROS importers against fixtures written by OpenCV itself
//! (tools/calib_fixtures.py): one synthetic rig, three files.

use std::path::{Path, PathBuf};

use calib::{opencv_yaml, ros_yaml, StereoCameras};
use nalgebra::{Rotation3, Vector3};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// The rig that tools/calib_fixtures.py wrote.
fn true_rotation() -> Rotation3<f64> {
    Rotation3::from_scaled_axis(Vector3::new(0.01, -0.12, 0.02))
}
const TRUE_T: [f64; 3] = [-158.0, 2.5, 41.0];

fn assert_extrinsics(cams: &StereoCameras) {
    let angle = cams
        .right_from_left
        .rotation
        .angle_to(&true_rotation().into());
    assert!(angle < 1e-9, "rotation off by {angle} rad");
    let t = cams.right_from_left.translation.vector;
    assert!((t - Vector3::from(TRUE_T)).norm() < 1e-6, "T = {t}");
}

#[test]
fn opencv_k1_d1_names_with_image_width() {
    let cams = opencv_yaml::load(&fixture("opencv_stereo.yml")).unwrap();
    assert_eq!((cams.left.width, cams.left.height), (1280, 1024));
    let i = cams.left.intrinsics;
    assert_eq!((i.fx, i.fy, i.cx, i.cy), (2500.0, 2501.0, 639.5, 511.5));
    assert_eq!(cams.right.intrinsics.fy, 2503.5);
    assert_eq!(cams.left.distortion.k1, -0.08);
    assert_eq!(cams.right.distortion.p2, -0.0002);
    assert_extrinsics(&cams);
}

#[test]
fn opencv_m1_names_with_image_size_and_old_directive() {
    let cams = opencv_yaml::load(&fixture("opencv_m1m2.yml")).unwrap();
    assert_eq!((cams.right.width, cams.right.height), (1280, 1024));
    assert_eq!(cams.right.intrinsics.cx, 642.0);
    // Four coefficients: k3 is zero.
    assert_eq!(cams.left.distortion.k3, 0.0);
    assert_eq!(cams.left.distortion.p1, 0.0005);
    assert_extrinsics(&cams);
}

#[test]
fn ros_rectification_gives_back_the_stereo_extrinsics() {
    let cams = ros_yaml::load(&fixture("ros_left.yaml"), &fixture("ros_right.yaml")).unwrap();
    let opencv = opencv_yaml::load(&fixture("opencv_stereo.yml")).unwrap();
    assert_eq!(cams.left, opencv.left);
    assert_eq!(cams.right, opencv.right);
    assert_extrinsics(&cams);
}

#[test]
fn ros_files_swapped_are_refused_naming_the_file() {
    let err = ros_yaml::load(&fixture("ros_right.yaml"), &fixture("ros_left.yaml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("ros_right.yaml: projection_matrix:"), "{err}");
}

#[test]
fn a_bad_rotation_in_opencv_yaml_names_r() {
    let text = std::fs::read_to_string(fixture("opencv_stereo.yml"))
        .unwrap()
        .replacen("data: [ 0.9926", "data: [ 1.9926", 1);
    let err = opencv_yaml::from_opencv_yaml_str(&text, "x.yml")
        .unwrap_err()
        .to_string();
    assert!(err.starts_with("x.yml: R: rotation is not"), "{err}");
}

#[test]
fn a_placed_rig_survives_our_toml() {
    let cams = opencv_yaml::load(&fixture("opencv_stereo.yml")).unwrap();
    let placement = calib::StereoRig::default_rig(nalgebra::Point3::new(200.0, 0.0, -60.0));
    let rig = cams.clone().placed_as(&placement);
    let back = calib::StereoRig::from_toml_str(&rig.to_toml_string(), "mem").unwrap();
    assert_eq!(back.left, cams.left);
    assert_eq!(back.stage_z_mm, -60.0);
    assert!(
        back.cell_from_left
            .rotation
            .angle_to(&placement.cell_from_left.rotation)
            < 1e-9
    );
}
