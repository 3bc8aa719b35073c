//! Import of a stereo calibration from the two ROS camera_info YAML files
//! that `camera_calibration` writes (`left.yaml`, `right.yaml`).
//!
//! Those files hold no extrinsics as such, only the rectification: each
//! camera's rotation into the common rectified frame, `X_rect_i = R_i X_i`
//! (`rectification_matrix`), and the rectified projections, where the right
//! camera's `P[0][3] = -fx' B` (and `P[1][3] = -fy' B_y` for a vertical rig)
//! places its rectified frame at `X_rect_r = X_rect_l + t`,
//! `t = (P[0][3] / fx', P[1][3] / fy', P[2][3])`. Then
//! `X_r = R_r^T (R_l X_l + t)`, so the stereo extrinsics are
//! `R = R_r^T R_l`, `T = R_r^T t`: what `cv::stereoRectify` started from.

use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::opencv_yaml::Doc;
use crate::{CalibError, Camera, StereoCameras};

/// One camera_info file, parsed.
struct CameraInfo {
    camera: Camera,
    rectification: Matrix3<f64>,
    /// `t` above, from the projection matrix.
    rectified_offset: Vector3<f64>,
}

fn camera_info(text: &str, path: &str) -> Result<CameraInfo, CalibError> {
    let doc = Doc::parse(text, path)?;
    let (_, model) = doc.first_of(&["distortion_model"])?;
    if !matches!(model.as_str(), Some("plumb_bob" | "rational_polynomial")) {
        return Err(doc.invalid(
            "distortion_model",
            format!("{model:?} is not supported (plumb_bob is)"),
        ));
    }
    let camera = Camera {
        width: doc.uint("image_width")?,
        height: doc.uint("image_height")?,
        intrinsics: doc.intrinsics(&["camera_matrix"])?,
        distortion: doc.distortion(&["distortion_coefficients"])?,
    };
    let rectification = doc.matrix3(&["rectification_matrix"])?;
    let (key, rows, cols, p) = doc.matrix(&["projection_matrix"])?;
    if (rows, cols) != (3, 4) {
        return Err(doc.invalid(key, format!("expected 3x4, found {rows}x{cols}")));
    }
    let (fx, fy) = (p[0], p[5]);
    if !(fx > 0.0 && fy > 0.0) {
        return Err(doc.invalid(key, "focal lengths must be positive"));
    }
    Ok(CameraInfo {
        camera,
        rectification,
        rectified_offset: Vector3::new(p[3] / fx, p[7] / fy, p[11]),
    })
}

/// Read a stereo calibration from the left and right camera_info files;
/// the paths are only used in error messages.
pub fn from_ros_yaml_strs(
    left_text: &str,
    left_path: &str,
    right_text: &str,
    right_path: &str,
) -> Result<StereoCameras, CalibError> {
    let left = camera_info(left_text, left_path)?;
    let right = camera_info(right_text, right_path)?;
    let rotation_of = |info: &CameraInfo, path: &str| {
        let m = info.rectification;
        let orthogonality = (m.transpose() * m - Matrix3::identity()).abs().max();
        if orthogonality > 1e-6 || (m.determinant() - 1.0).abs() > 1e-6 {
            return Err(CalibError::Invalid {
                path: path.to_string(),
                key: "rectification_matrix".into(),
                message: format!("not a rotation (|R^T R - I| = {orthogonality:.2e})"),
            });
        }
        Ok(Rotation3::from_matrix_unchecked(m))
    };
    let r_left = rotation_of(&left, left_path)?;
    let r_right = rotation_of(&right, right_path)?;
    if left.rectified_offset.norm() > 1e-9 {
        return Err(CalibError::Invalid {
            path: left_path.to_string(),
            key: "projection_matrix".into(),
            message: "the left camera's P must have a zero last column (is this the right camera's file?)".into(),
        });
    }
    let rotation = r_right.inverse() * r_left;
    let translation = r_right.inverse() * (right.rectified_offset - left.rectified_offset);
    Ok(StereoCameras {
        left: left.camera,
        right: right.camera,
        right_from_left: Isometry3::from_parts(
            Translation3::from(translation),
            UnitQuaternion::from_rotation_matrix(&rotation),
        ),
    })
}

/// Read a stereo calibration from the left and right camera_info files.
pub fn load(left: &Path, right: &Path) -> Result<StereoCameras, CalibError> {
    let (left_text, left_shown) = crate::read(left)?;
    let (right_text, right_shown) = crate::read(right)?;
    from_ros_yaml_strs(&left_text, &left_shown, &right_text, &right_shown)
}
