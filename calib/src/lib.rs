//! The calibration model of the pickcell stereo rig, shared by the controller
//! (rectification, triangulation) and the twin (rendering), so that both use
//! the very same projection.
//!
//! Conventions are OpenCV's: pixel centres at integer coordinates, distortion
//! `(k1, k2, p1, p2, k3)`, and the stereo extrinsics `(R, T)` map a point from
//! the left camera frame into the right one: `X_r = R X_l + T` (mm).
//! The cell frame is the arm's base frame (x forward, y left, z up, mm); the
//! stage plane lies at `stage_z_mm` in it.

use std::path::Path;

pub mod opencv_yaml;
pub mod ros_yaml;

use nalgebra::{
    Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};
use serde::{Deserialize, Serialize};

/// Why a calibration could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("{path}: {key}: {message}")]
    Invalid {
        path: String,
        key: String,
        message: String,
    },
}

/// Pinhole intrinsics in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// OpenCV's five-coefficient radial-tangential distortion.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
    pub k3: f64,
}

impl Distortion {
    /// Distort a normalised image point (x/z, y/z).
    pub fn apply(&self, p: Point2<f64>) -> Point2<f64> {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        Point2::new(xd, yd)
    }

    /// Invert [`Distortion::apply`] by fixed-point iteration, as OpenCV's
    /// undistortPoints does; converges for the mild lenses of the rig.
    pub fn remove(&self, pd: Point2<f64>) -> Point2<f64> {
        let mut p = pd;
        for _ in 0..20 {
            let d = self.apply(p);
            p = Point2::new(p.x + (pd.x - d.x), p.y + (pd.y - d.y));
        }
        p
    }
}

/// One calibrated camera.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    #[serde(flatten)]
    pub intrinsics: Intrinsics,
    #[serde(default)]
    pub distortion: Distortion,
}

impl Camera {
    /// The 3x3 camera matrix K.
    pub fn k(&self) -> Matrix3<f64> {
        let i = &self.intrinsics;
        Matrix3::new(i.fx, 0.0, i.cx, 0.0, i.fy, i.cy, 0.0, 0.0, 1.0)
    }

    /// Project a point given in this camera's frame (mm) to a pixel, with
    /// distortion. `None` when the point is not in front of the camera.
    pub fn project(&self, p: &Point3<f64>) -> Option<Point2<f64>> {
        if p.z <= 1e-9 {
            return None;
        }
        let d = self.distortion.apply(Point2::new(p.x / p.z, p.y / p.z));
        let i = &self.intrinsics;
        Some(Point2::new(i.fx * d.x + i.cx, i.fy * d.y + i.cy))
    }

    /// The undistorted normalised ray direction (x, y, 1) through a pixel.
    pub fn ray(&self, pixel: Point2<f64>) -> Vector3<f64> {
        let i = &self.intrinsics;
        let pd = Point2::new((pixel.x - i.cx) / i.fx, (pixel.y - i.cy) / i.fy);
        let p = self.distortion.remove(pd);
        Vector3::new(p.x, p.y, 1.0)
    }
}

/// A rigid transform as stored in the file: a rotation matrix (row-major)
/// and a translation in mm.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Transform {
    pub rotation: [[f64; 3]; 3],
    pub translation_mm: [f64; 3],
}

impl Transform {
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        let m = iso.rotation.to_rotation_matrix().into_inner();
        let t = iso.translation.vector;
        Transform {
            rotation: [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
            ],
            translation_mm: [t.x, t.y, t.z],
        }
    }

    pub fn matrix(&self) -> Matrix3<f64> {
        let r = &self.rotation;
        Matrix3::new(
            r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
        )
    }

    /// The isometry; fails when the matrix is not a rotation (a typo in a
    /// hand-edited file must not silently skew every depth).
    pub fn isometry(&self) -> Result<Isometry3<f64>, String> {
        let m = self.matrix();
        let orthogonality = (m.transpose() * m - Matrix3::identity()).abs().max();
        if orthogonality > 1e-6 || (m.determinant() - 1.0).abs() > 1e-6 {
            return Err(format!(
                "rotation is not a proper rotation matrix (|R^T R - I| = {orthogonality:.2e}, det = {:.6})",
                m.determinant()
            ));
        }
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
        let t = self.translation_mm;
        Ok(Isometry3::from_parts(
            Translation3::new(t[0], t[1], t[2]),
            rot,
        ))
    }
}

/// The file layout of `calib.toml`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibFile {
    left: Camera,
    right: Camera,
    /// OpenCV stereo extrinsics: `X_r = R X_l + T`.
    stereo: Transform,
    /// Pose of the left camera in the cell frame: `X_cell = M X_l`.
    cell_from_left: Transform,
    /// z of the stage plane in the cell frame, mm.
    stage_z_mm: f64,
}

/// The part of a rig that OpenCV's and ROS's calibration files hold: the two
/// cameras and the stereo extrinsics, not yet placed in the cell.
#[derive(Clone, Debug, PartialEq)]
pub struct StereoCameras {
    pub left: Camera,
    pub right: Camera,
    /// Maps left-camera coordinates into right-camera coordinates.
    pub right_from_left: Isometry3<f64>,
}

impl StereoCameras {
    /// The rig with these cameras, placed in the cell as `placement` is.
    pub fn placed_as(self, placement: &StereoRig) -> StereoRig {
        StereoRig {
            left: self.left,
            right: self.right,
            right_from_left: self.right_from_left,
            cell_from_left: placement.cell_from_left,
            stage_z_mm: placement.stage_z_mm,
        }
    }
}

/// The text of a file, with the path shown as errors name it.
pub(crate) fn read(path: &Path) -> Result<(String, String), CalibError> {
    let shown = path.display().to_string();
    match std::fs::read_to_string(path) {
        Ok(text) => Ok((text, shown)),
        Err(source) => Err(CalibError::Io {
            path: shown,
            source,
        }),
    }
}

/// A calibrated stereo rig placed in the cell.
#[derive(Clone, Debug, PartialEq)]
pub struct StereoRig {
    pub left: Camera,
    pub right: Camera,
    /// Maps left-camera coordinates into right-camera coordinates.
    pub right_from_left: Isometry3<f64>,
    /// Maps left-camera coordinates into the cell frame.
    pub cell_from_left: Isometry3<f64>,
    /// z of the stage plane in the cell frame, mm.
    pub stage_z_mm: f64,
}

impl StereoRig {
    /// The reference rig: two 1280 x 1024 cameras with 12 mm lenses (f = 2500
    /// px at 4.8 um pixels), baseline 160 mm along the cell x axis, 300 mm
    /// above `target` (a cell-frame point on the stage at the bin centre),
    /// each turned towards it. Image x runs along cell +x, image y along
    /// cell -y. The stage lies at `target.z`.
    pub fn default_rig(target: Point3<f64>) -> StereoRig {
        const HEIGHT_MM: f64 = 300.0;
        const BASELINE_MM: f64 = 160.0;
        let camera = |fx: f64, cx: f64, cy: f64, k1: f64, p1: f64| Camera {
            width: 1280,
            height: 1024,
            intrinsics: Intrinsics { fx, fy: fx, cx, cy },
            distortion: Distortion {
                k1,
                k2: 0.12,
                p1,
                p2: -0.0003,
                k3: 0.0,
            },
        };
        // Looking straight down: camera z = -cell z, x = cell x, y = -cell y.
        let down = Rotation3::from_matrix_unchecked(Matrix3::new(
            1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0,
        ));
        let toe_in = (BASELINE_MM / 2.0 / HEIGHT_MM).atan();
        let pose = |side: f64| {
            let centre = target + Vector3::new(side * BASELINE_MM / 2.0, 0.0, HEIGHT_MM);
            // A turn about the camera's own y axis points it at the target.
            let turn = Rotation3::from_axis_angle(&Vector3::y_axis(), -side * toe_in);
            Isometry3::from_parts(
                Translation3::from(centre.coords),
                UnitQuaternion::from_rotation_matrix(&(down * turn)),
            )
        };
        let (cell_from_left, cell_from_right) = (pose(-1.0), pose(1.0));
        StereoRig {
            left: camera(2500.0, 639.5, 511.5, -0.08, 0.0005),
            right: camera(2504.0, 642.0, 509.0, -0.075, 0.0003),
            right_from_left: cell_from_right.inverse() * cell_from_left,
            cell_from_left,
            stage_z_mm: target.z,
        }
    }

    /// Baseline length in mm.
    pub fn baseline_mm(&self) -> f64 {
        self.right_from_left.translation.vector.norm()
    }

    /// Parse the TOML form; `path` is only used in error messages.
    pub fn from_toml_str(text: &str, path: &str) -> Result<Self, CalibError> {
        let file: CalibFile = toml::from_str(text).map_err(|e| CalibError::Parse {
            path: path.to_string(),
            message: e.to_string(),
        })?;
        let invalid = |key: &str, message: String| CalibError::Invalid {
            path: path.to_string(),
            key: key.to_string(),
            message,
        };
        for (key, cam) in [("left", &file.left), ("right", &file.right)] {
            let i = cam.intrinsics;
            if !(i.fx > 0.0 && i.fy > 0.0) || cam.width == 0 || cam.height == 0 {
                return Err(invalid(
                    key,
                    "focal lengths and image size must be positive".into(),
                ));
            }
        }
        Ok(StereoRig {
            left: file.left,
            right: file.right,
            right_from_left: file
                .stereo
                .isometry()
                .map_err(|m| invalid("stereo.rotation", m))?,
            cell_from_left: file
                .cell_from_left
                .isometry()
                .map_err(|m| invalid("cell_from_left.rotation", m))?,
            stage_z_mm: file.stage_z_mm,
        })
    }

    pub fn load(path: &Path) -> Result<Self, CalibError> {
        let (text, shown) = read(path)?;
        Self::from_toml_str(&text, &shown)
    }

    pub fn to_toml_string(&self) -> String {
        let file = CalibFile {
            left: self.left,
            right: self.right,
            stereo: Transform::from_isometry(&self.right_from_left),
            cell_from_left: Transform::from_isometry(&self.cell_from_left),
            stage_z_mm: self.stage_z_mm,
        };
        toml::to_string(&file).expect("calibration always serialises")
    }

    pub fn save(&self, path: &Path) -> Result<(), CalibError> {
        std::fs::write(path, self.to_toml_string()).map_err(|source| CalibError::Io {
            path: path.display().to_string(),
            source,
        })
    }

    /// Project a cell-frame point into the left and right images.
    pub fn project_cell(&self, p_cell: &Point3<f64>) -> Option<(Point2<f64>, Point2<f64>)> {
        let p_left = self.cell_from_left.inverse_transform_point(p_cell);
        let p_right = self.right_from_left.transform_point(&p_left);
        Some((self.left.project(&p_left)?, self.right.project(&p_right)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig() -> StereoRig {
        let cam = Camera {
            width: 1280,
            height: 1024,
            intrinsics: Intrinsics {
                fx: 2000.0,
                fy: 2000.0,
                cx: 640.0,
                cy: 512.0,
            },
            distortion: Distortion {
                k1: -0.1,
                k2: 0.05,
                p1: 0.001,
                p2: -0.0005,
                k3: 0.0,
            },
        };
        StereoRig {
            left: cam,
            right: cam,
            right_from_left: Isometry3::translation(-160.0, 0.0, 0.0),
            cell_from_left: Isometry3::new(
                Vector3::new(200.0, 130.0, 240.0),
                Vector3::new(std::f64::consts::PI, 0.0, 0.0),
            ),
            stage_z_mm: -60.0,
        }
    }

    #[test]
    fn toml_round_trip_keeps_the_rig() {
        let rig = rig();
        let back = StereoRig::from_toml_str(&rig.to_toml_string(), "mem").unwrap();
        assert_eq!(back.left, rig.left);
        assert!(
            (back.right_from_left.translation.vector - rig.right_from_left.translation.vector)
                .norm()
                < 1e-9
        );
        assert!(
            back.cell_from_left
                .rotation
                .angle_to(&rig.cell_from_left.rotation)
                < 1e-9
        );
    }

    #[test]
    fn the_default_rig_looks_at_its_target_from_both_cameras() {
        let target = Point3::new(200.0, 50.0, -60.0);
        let rig = StereoRig::default_rig(target);
        assert!((rig.baseline_mm() - 160.0).abs() < 1e-9);
        let (l, r) = rig.project_cell(&target).unwrap();
        assert!((l - Point2::new(639.5, 511.5)).norm() < 1e-6, "{l}");
        assert!((r - Point2::new(642.0, 509.0)).norm() < 1e-6, "{r}");
        // Cell +x is image right, cell +y is image up.
        let (lx, _) = rig
            .project_cell(&(target + Vector3::new(10.0, 0.0, 0.0)))
            .unwrap();
        let (ly, _) = rig
            .project_cell(&(target + Vector3::new(0.0, 10.0, 0.0)))
            .unwrap();
        assert!(lx.x > l.x + 50.0 && ly.y < l.y - 50.0);
    }

    #[test]
    fn distortion_inverts() {
        let d = rig().left.distortion;
        let p = Point2::new(0.21, -0.17);
        let back = d.remove(d.apply(p));
        assert!((back - p).norm() < 1e-10);
    }

    #[test]
    fn projection_and_ray_agree() {
        let cam = rig().left;
        let p = Point3::new(12.0, -30.0, 300.0);
        let px = cam.project(&p).unwrap();
        let ray = cam.ray(px);
        assert!((ray * p.z - p.coords).norm() < 1e-6);
    }

    #[test]
    fn a_skewed_rotation_is_rejected_with_its_key() {
        let text = rig()
            .to_toml_string()
            .replacen("rotation = [[1.0", "rotation = [[1.5", 1);
        let err = StereoRig::from_toml_str(&text, "calib.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("calib.toml: stereo.rotation"), "{err}");
    }
}
