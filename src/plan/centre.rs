//! The extent of a top face along its own edges, its size, and the centre
//! of the whole face from its visible part.
//!
//! A face partly hidden by a cube above it shows only part of its square,
//! and the centroid of that part is off the face centre by up to half an
//! edge: the tool would miss. The face's angle is known, so the visible
//! pixels that lie on the face (within [`ON_FACE_MM`] of its height) are
//! projected onto the face's two axes in the cell frame. Along each axis a
//! side is hidden when the surface just beyond it is higher than the face
//! (the occluder); a side beyond which the surface is lower, or unknown, is
//! the true border. The largest extent is the face's measured size (a lower
//! bound when one of its sides is hidden), and each axis shorter than the
//! edge is completed to a full edge from its true border.

use crate::vision::fuse::{DisparityView, FusedFace, PointMap, INVALID_DISPARITY};
use crate::vision::instance::Mask;
use crate::vision::layers::MeasuredSize;

/// Step of the walk beyond a side, px.
const PROBE_STEP_PX: f32 = 2.0;
/// A surface this much above the face hides it, mm.
const HIGHER_MM: f32 = 1.0;
/// A pixel within this height of the face lies on it, mm.
pub const ON_FACE_MM: f32 = 1.0;

/// One axis of a face: the smallest and largest projection of its on-face
/// pixels (mm from the fused centre) and the pixels there.
#[derive(Debug, Clone, Copy)]
struct Axis {
    dir: [f32; 2],
    lo: f32,
    lo_px: [f32; 2],
    hi: f32,
    hi_px: [f32; 2],
    /// The surface beyond the low / high side is higher than the face.
    hidden: [bool; 2],
}

/// The visible part of a face along its two edge directions.
#[derive(Debug, Clone, Copy)]
pub struct FaceExtent {
    axes: [Axis; 2],
    /// Cell millimetres per pixel at the face.
    px_mm: f32,
    centre_mm: [f32; 2],
}

impl FaceExtent {
    /// Measure the face of `mask` at cell angle `angle_deg`, looking up to
    /// `reach_mm` beyond its sides for an occluder (the largest workpiece
    /// edge); `None` when the point map refuses the face's pixels or none
    /// lies on the face.
    pub fn measure(
        face: &FusedFace,
        angle_deg: f32,
        reach_mm: f32,
        mask: &Mask,
        disparity: &DisparityView<'_>,
        map: &impl PointMap,
    ) -> Option<FaceExtent> {
        let d = face.centre_disp16;
        let [u0, v0] = face.centre_px;
        // Cell millimetres per pixel step (the face is nearly flat, so one
        // Jacobian at its centre holds over the face).
        let p0 = map.point(u0, v0, d)?;
        let pu = map.point(u0 + 1.0, v0, d)?;
        let pv = map.point(u0, v0 + 1.0, d)?;
        let j = [
            [pu[0] - p0[0], pv[0] - p0[0]],
            [pu[1] - p0[1], pv[1] - p0[1]],
        ];
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        if det.abs() < 1e-12 {
            return None;
        }
        // Pixel step per cell millimetre.
        let inv = [
            [j[1][1] / det, -j[0][1] / det],
            [-j[1][0] / det, j[0][0] / det],
        ];
        let (s, c) = angle_deg.to_radians().sin_cos();
        let mut axes = [[c, s], [-s, c]].map(|dir| Axis {
            dir,
            lo: f32::INFINITY,
            lo_px: [0.0; 2],
            hi: f32::NEG_INFINITY,
            hi_px: [0.0; 2],
            hidden: [false; 2],
        });
        let z = face.z_mm;
        // Only pixels that lie on the face count: a mask that spills onto a
        // neighbour's face (two faces merged by the segmentation) would
        // otherwise stretch the extent.
        let on_face = |u: u32, v: u32| match disparity.get(u, v) {
            Some(q) if q != INVALID_DISPARITY => map
                .point(u as f32, v as f32, q)
                .is_some_and(|p| (p[2] - z).abs() <= ON_FACE_MM),
            _ => false,
        };
        for (u, v) in mask.pixels().filter(|&(u, v)| on_face(u, v)) {
            let (u, v) = (u as f32, v as f32);
            let (du, dv) = (u - u0, v - v0);
            let x = j[0][0] * du + j[0][1] * dv;
            let y = j[1][0] * du + j[1][1] * dv;
            for a in &mut axes {
                let t = x * a.dir[0] + y * a.dir[1];
                if t < a.lo {
                    (a.lo, a.lo_px) = (t, [u, v]);
                }
                if t > a.hi {
                    (a.hi, a.hi_px) = (t, [u, v]);
                }
            }
        }
        if !axes[0].lo.is_finite() {
            return None;
        }
        // Is the surface beyond pixel `at`, `dir` (cell mm, unit) outwards,
        // higher than the face? Walk outwards up to `reach_mm`: the first
        // surface clearly above or below the face decides. Pixels without
        // depth (a stereo occlusion beside a cube is common on both kinds
        // of side) and pixels at the face's height are passed over.
        let px_mm = det.abs().sqrt();
        let higher_beyond = |at: [f32; 2], dir: [f32; 2]| {
            let step = [
                inv[0][0] * dir[0] + inv[0][1] * dir[1],
                inv[1][0] * dir[0] + inv[1][1] * dir[1],
            ];
            let len = step[0].hypot(step[1]);
            let steps = (reach_mm / px_mm / PROBE_STEP_PX).ceil() as usize;
            for k in 1..=steps {
                let k = k as f32 * PROBE_STEP_PX;
                let u = (at[0] + step[0] / len * k).round();
                let v = (at[1] + step[1] / len * k).round();
                if u < 0.0 || v < 0.0 {
                    return false;
                }
                match disparity.get(u as u32, v as u32) {
                    Some(q) if q != INVALID_DISPARITY => match map.point(u, v, q) {
                        Some(p) if p[2] > z + HIGHER_MM => return true,
                        Some(p) if p[2] < z - HIGHER_MM => return false,
                        _ => {}
                    },
                    Some(_) => {}
                    None => return false,
                }
            }
            false
        };
        for a in &mut axes {
            a.hidden = [
                higher_beyond(a.lo_px, [-a.dir[0], -a.dir[1]]),
                higher_beyond(a.hi_px, a.dir),
            ];
        }
        Some(FaceExtent {
            axes,
            px_mm,
            centre_mm: face.centre_mm,
        })
    }

    /// Visible length along axis `k`, mm: half a pixel beyond the extreme
    /// pixel centres on either side.
    fn length(&self, k: usize) -> f32 {
        self.axes[k].hi - self.axes[k].lo + self.px_mm
    }

    /// The face's measured size: its longer visible extent, a lower bound
    /// when a higher surface cuts that extent short.
    pub fn size(&self) -> MeasuredSize {
        let k = usize::from(self.length(1) > self.length(0));
        MeasuredSize {
            extent_mm: self.length(k),
            at_least: self.axes[k].hidden.iter().any(|&h| h),
        }
    }

    /// The whole face's centre in the cell frame (x, y mm) for a face of
    /// edge `edge_mm`.
    pub fn whole_centre(&self, edge_mm: f32) -> [f32; 2] {
        let mut offset = [0.0f32; 2];
        for (k, a) in self.axes.iter().enumerate() {
            let (lo, hi) = (a.lo - self.px_mm / 2.0, a.hi + self.px_mm / 2.0);
            let mid = (lo + hi) / 2.0;
            offset[k] = if hi - lo >= edge_mm {
                mid
            } else {
                match a.hidden {
                    [true, false] => hi - edge_mm / 2.0,
                    [false, true] => lo + edge_mm / 2.0,
                    _ => mid,
                }
            };
        }
        let [cx, cy] = self.centre_mm;
        let [a, b] = [self.axes[0].dir, self.axes[1].dir];
        [
            cx + offset[0] * a[0] + offset[1] * b[0],
            cy + offset[0] * a[1] + offset[1] * b[1],
        ]
    }
}
