//! Disparity to depth to cell-frame points: `Q` of the rectification takes
//! a left rectified pixel and its disparity to the rectified left camera
//! frame, `R1` back to the left camera, the calibration's `cell_from_left`
//! into the cell frame; z is then reported above the stage, as in the plan
//! tables.

use calib::StereoRig;
use nalgebra::{Isometry3, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion, Vector4};

use super::fuse::INVALID_DISPARITY;
use super::rectify::Rectification;

/// A point in the cell frame: x, y (mm) and z above the stage (mm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellPoint {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// Reprojects disparities of one rectified left image.
#[derive(Clone, Debug)]
pub struct Reprojector {
    q: Matrix4<f64>,
    cell_from_rect: Isometry3<f64>,
    stage_z_mm: f64,
}

impl Reprojector {
    pub fn new(rig: &StereoRig, rect: &Rectification) -> Reprojector {
        // Rectified left frame -> left camera is R1^T.
        let rect_to_left =
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&rect.r1.transpose()));
        let left_from_rect = Isometry3::from_parts(Translation3::identity(), rect_to_left);
        Reprojector {
            q: rect.q,
            cell_from_rect: rig.cell_from_left * left_from_rect,
            stage_z_mm: rig.stage_z_mm,
        }
    }

    /// The point in the rectified left camera frame (mm), or `None` for an
    /// invalid disparity or one at or beyond infinity.
    pub fn rectified(&self, u: f64, v: f64, disp16: u16) -> Option<Point3<f64>> {
        if disp16 == INVALID_DISPARITY {
            return None;
        }
        let h = self.q * Vector4::new(u, v, f64::from(disp16) / 16.0, 1.0);
        (h.w.abs() > 1e-12 && h.z / h.w > 0.0).then(|| Point3::new(h.x / h.w, h.y / h.w, h.z / h.w))
    }

    /// Depth along the rectified optical axis, mm.
    pub fn depth_mm(&self, u: f64, v: f64, disp16: u16) -> Option<f64> {
        self.rectified(u, v, disp16).map(|p| p.z)
    }

    /// The cell-frame point (z above the stage) seen at left rectified
    /// pixel (u, v) with disparity `disp16` (1/16 px).
    pub fn cell_point(&self, u: f64, v: f64, disp16: u16) -> Option<CellPoint> {
        let p = self.cell_from_rect * self.rectified(u, v, disp16)?;
        Some(CellPoint {
            x: p.x,
            y: p.y,
            z: p.z - self.stage_z_mm,
        })
    }

    /// All valid points of a disparity image (row-major, `width` wide) into
    /// `out` (cleared first; keeps its capacity between frames).
    pub fn cell_points(&self, disp: &[u16], width: usize, out: &mut Vec<(u32, u32, CellPoint)>) {
        out.clear();
        for (i, &d) in disp.iter().enumerate() {
            let (u, v) = (i % width, i / width);
            if let Some(p) = self.cell_point(u as f64, v as f64, d) {
                out.push((u as u32, v as u32, p));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use calib::{Camera, Distortion, Intrinsics};
    use nalgebra::Vector3;

    #[test]
    fn a_cell_point_survives_rectified_projection_and_reprojection() {
        let cam = Camera {
            width: 1280,
            height: 1024,
            intrinsics: Intrinsics {
                fx: 2700.0,
                fy: 2700.0,
                cx: 640.0,
                cy: 512.0,
            },
            distortion: Distortion::default(),
        };
        let rig = StereoRig {
            left: cam,
            right: cam,
            right_from_left: Isometry3::new(
                Vector3::new(-160.0, 0.0, 0.0),
                Vector3::new(0.0, -0.1, 0.0),
            ),
            cell_from_left: Isometry3::new(
                Vector3::new(120.0, 50.0, 250.0),
                Vector3::new(std::f64::consts::PI, 0.0, 0.0),
            ),
            stage_z_mm: -50.0,
        };
        let mut rect = Rectification::new(&rig, -1.0).unwrap();
        rect.shift_disparity(300);
        let re = Reprojector::new(&rig, &rect);
        let truth = Point3::new(150.0, 40.0, -40.0);
        let p_left = rig.cell_from_left.inverse_transform_point(&truth);
        let (px, d) = rect.project_left(&rig, &p_left).unwrap();
        let got = re
            .cell_point(px.x, px.y, (d * 16.0).round() as u16)
            .unwrap();
        // 1/32 px of disparity rounding at ~300 mm is well under 0.1 mm.
        assert!(
            (got.x - truth.x).abs() < 0.1 && (got.y - truth.y).abs() < 0.1,
            "{got:?}"
        );
        assert!((got.z - (truth.z - rig.stage_z_mm)).abs() < 0.1, "{got:?}");
        assert_eq!(re.cell_point(px.x, px.y, INVALID_DISPARITY), None);
    }
}
