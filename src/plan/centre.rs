//! The centre of a whole top face from its visible part.
//!
//! A face partly hidden by a cube above it shows only part of its square,
//! and the centroid of that part is off the face centre by up to half an
//! edge: the tool would miss. The face's edge length (its class) and its
//! angle are known, so along each of the face's two axes the visible extent
//! is completed to a full edge from the side that is really the face's
//! border. A side is hidden when the surface just beyond it is higher than
//! the face (the occluder); a side beyond which the surface is lower, or
//! unknown, is taken as the true border.

use crate::vision::fuse::{DisparityView, FusedFace, PointMap, INVALID_DISPARITY};
use crate::vision::instance::Mask;

/// How far beyond a side the surface is looked at, px.
const PROBE_PX: [f32; 3] = [3.0, 5.0, 8.0];
/// A surface this much above the face hides it, mm.
const HIGHER_MM: f32 = 1.0;
/// A pixel within this height of the face lies on it, mm.
const ON_FACE_MM: f32 = 1.0;

/// The whole face's centre in the cell frame (x, y mm), for a face of edge
/// `edge_mm` at cell angle `angle_deg`; `None` when the point map refuses
/// the face's pixels.
pub fn whole_face_centre(
    face: &FusedFace,
    angle_deg: f32,
    edge_mm: f32,
    mask: &Mask,
    disparity: &DisparityView<'_>,
    map: &impl PointMap,
) -> Option<[f32; 2]> {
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
    let px_mm = (j[0][0] * j[1][1] - j[0][1] * j[1][0]).abs().sqrt();
    let (s, c) = angle_deg.to_radians().sin_cos();
    let axes = [[c, s], [-s, c]];
    let [cx, cy] = face.centre_mm;
    // Extremes along each axis: (min value, pixel there, max value, pixel).
    let mut ext = [(f32::INFINITY, [0.0; 2], f32::NEG_INFINITY, [0.0; 2]); 2];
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
        for (e, a) in ext.iter_mut().zip(axes) {
            let t = x * a[0] + y * a[1];
            if t < e.0 {
                *e = (t, [u, v], e.2, e.3);
            }
            if t > e.2 {
                *e = (e.0, e.1, t, [u, v]);
            }
        }
    }
    if !ext[0].0.is_finite() {
        return None;
    }
    // Is the surface beyond pixel `at`, `dir` (cell mm, unit) outwards, higher?
    let hidden = |at: [f32; 2], dir: [f32; 2]| {
        let step = [
            inv[0][0] * dir[0] + inv[0][1] * dir[1],
            inv[1][0] * dir[0] + inv[1][1] * dir[1],
        ];
        let len = step[0].hypot(step[1]);
        PROBE_PX.iter().any(|&k| {
            let u = (at[0] + step[0] / len * k).round();
            let v = (at[1] + step[1] / len * k).round();
            if u < 0.0 || v < 0.0 {
                return false;
            }
            match disparity.get(u as u32, v as u32) {
                Some(q) if q != INVALID_DISPARITY => {
                    map.point(u, v, q).is_some_and(|p| p[2] > z + HIGHER_MM)
                }
                _ => false,
            }
        })
    };
    let mut offset = [0.0f32; 2];
    for (k, (e, a)) in ext.iter().zip(axes).enumerate() {
        // Borders of the visible part, half a pixel beyond the extreme
        // pixel centres.
        let (lo, hi) = (e.0 - px_mm / 2.0, e.2 + px_mm / 2.0);
        let mid = (lo + hi) / 2.0;
        offset[k] = if hi - lo >= edge_mm {
            mid
        } else {
            match (hidden(e.1, [-a[0], -a[1]]), hidden(e.3, a)) {
                (true, false) => hi - edge_mm / 2.0,
                (false, true) => lo + edge_mm / 2.0,
                _ => mid,
            }
        };
    }
    Some([
        cx + offset[0] * axes[0][0] + offset[1] * axes[1][0],
        cy + offset[0] * axes[0][1] + offset[1] * axes[1][1],
    ])
}
