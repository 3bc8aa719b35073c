//! The extent of a top face along its own edges, its size, and the centre
//! of the whole face from its visible part.
//!
//! A face partly hidden by a cube above it shows only part of its square,
//! and the centroid of that part is off the face centre by up to half an
//! edge: the tool would miss. The face's angle is known, so the visible
//! pixels that lie on the face (within [`ON_FACE_MM`] of its height) are
//! projected onto the face's two axes in the cell frame. Along each axis a
//! side is hidden when the surface just beyond it is higher than the face
//! (the occluder) along more of its length than beyond the other side,
//! probed from the outermost pixel of every lane across the axis; a side
//! beyond which the surface is lower, or unknown, is the true border. The
//! largest extent is the face's measured size (a lower bound when one of
//! its sides is hidden), and each axis shorter than the edge is completed
//! to a full edge from its true border.
//!
//! An axis at least an edge long is whole, and its centre is the middle of
//! its two borders. The extreme pixels are not those borders: a mask that
//! spills a thin wedge over one side (a sliver of a side face carrying the
//! top face's disparity) moves that extreme by up to a millimetre, and the
//! middle of the extremes by half that. The mask's profile along the axis
//! (its pixel count across the face, pixels without depth included, so that
//! a face short of depth does not thin out) shows such a wedge as a thin
//! tail beyond where the count falls to half its median. The length in
//! excess of the edge is taken off the sides in proportion to their tails,
//! evenly when neither has one (the rule before).
//!
//! Better than any of that are the face's sides themselves: the angle
//! estimator fits a straight line to each side's image edge, to a fraction
//! of a pixel, wherever the side shows one that agrees with the angle
//! ([`EdgeAngle::sides_px`]). An axis with both sides' lines an edge apart
//! is centred between them; an axis with one line that runs along the
//! mask's border on its side is centred half an edge inwards from it, which
//! also completes a partly hidden face or one the segmentation found only in
//! part. The mask's extent decides only where the lines do not (no line,
//! a pair not an edge apart, a lone line away from the mask's border). On
//! 200 random held-out scenes per seed this took the measured faces' xy
//! error from 0.08 to 0.01 mm at the mean, and the 95th percentile from
//! 0.16-0.18 to 0.02-0.03 mm (docs/plan-bench.md, 2026-12-17 session 7).

use crate::vision::angle::{EdgeAngle, MIN_LINES};
use crate::vision::fuse::{DisparityView, FusedFace, PointMap, INVALID_DISPARITY};
use crate::vision::instance::Mask;
use crate::vision::layers::MeasuredSize;

/// Step of the walk beyond a side, px.
const PROBE_STEP_PX: f32 = 2.0;
/// A surface this much above the face hides it, mm.
const HIGHER_MM: f32 = 1.0;
/// A pixel within this height of the face lies on it, mm.
pub const ON_FACE_MM: f32 = 1.0;
/// Bins of an axis's profile, [`PROFILE_BIN_PX`] pixels wide each,
/// centred on the fused centre; pixels beyond fall into the end bins.
const PROFILE_BINS: usize = 256;
/// Width of a profile bin, px.
const PROFILE_BIN_PX: f32 = 2.0;
/// Lanes across an axis, [`LANE_MM`] wide each, centred on the fused
/// centre (pixels beyond fall into the end lanes): each side of the axis is
/// probed from every lane's outermost on-face pixel.
const LANES: usize = 32;
/// Width of a lane, mm.
const LANE_MM: f32 = 0.5;
/// A visible length this much short of the edge shows a face partly
/// hidden, mm: its centre is a completion (whole faces measure within
/// about 0.4 mm below their edge).
const SHORT_MM: f32 = 1.0;
/// A visible length past the edge by more than this share of it is a
/// mask that reaches beyond the face: merged with a neighbour, or spilled
/// over a side.
const LONG_SHARE: f32 = 0.3;
/// A mask this much larger than the face (area over edge squared) holds
/// more than the face: a neighbour's visible part merged into it, or a wide
/// spill. Whole faces measure 0.98 at the median, 1.33-1.38 at the 99th
/// percentile.
const MAX_AREA_RATIO: f32 = 1.4;
/// Both lengths past the edge by more than this share of it: a square
/// measured along the wrong axes (at 45 degrees both span 1.41 edges).
const SQUARE_SHARE: f32 = 0.2;

/// Two side lines of an axis further than this from an edge apart are not
/// both the face's borders, mm (whole faces measure within 0.1 mm, the
/// 99.5th percentile of 5 mm faces 0.3).
const LINE_WIDTH_MM: f32 = 0.4;
/// A single side line further than this from the mask's border on its side
/// is not the face's border, mm.
const LINE_NEAR_MM: f32 = 1.0;

/// Whether pixel `(u, v)` lies on a face at height `z_mm`: within
/// [`ON_FACE_MM`] of it; `None` where it has no depth.
pub fn on_face(
    z_mm: f32,
    u: u32,
    v: u32,
    disparity: &DisparityView<'_>,
    map: &impl PointMap,
) -> Option<bool> {
    match disparity.get(u, v) {
        Some(q) if q != INVALID_DISPARITY => map
            .point(u as f32, v as f32, q)
            .map(|p| (p[2] - z_mm).abs() <= ON_FACE_MM),
        _ => None,
    }
}

/// Whether what is `visible` of a face shows the whole face of edge
/// `edge_mm` at its angle, and only that face, so that its centre is
/// measured, not completed from a part or taken from a mask that is not
/// one face. The completion is good enough for an obstacle's place, not
/// for the tool: on partly hidden faces it is off by 1-4 mm wherever the
/// hidden side or the true border is misjudged.
pub fn shows_whole_face(visible: &Visible, edge_mm: f32) -> bool {
    let [a, b] = visible.lengths_mm;
    let (short, long) = (a.min(b), a.max(b));
    short >= edge_mm - SHORT_MM
        && long <= edge_mm * (1.0 + LONG_SHARE)
        && short <= edge_mm * (1.0 + SQUARE_SHARE)
        && visible.mask_mm2 <= MAX_AREA_RATIO * edge_mm * edge_mm
}

/// One axis of a face: the smallest and largest projection of its on-face
/// pixels (mm from the fused centre).
#[derive(Debug, Clone, Copy)]
struct Axis {
    dir: [f32; 2],
    lo: f32,
    hi: f32,
    /// The surface beyond the low / high side is higher than the face
    /// (along more lanes than beyond the other side).
    hidden: [bool; 2],
    /// A higher surface lies beyond either side along at least one lane:
    /// something can hide part of the face along this axis.
    cut: bool,
    /// The low and high borders where the profile falls to half its
    /// median, mm from the fused centre ([`Profile::core`]).
    core: [f32; 2],
    /// The low and high sides' straight lines in the image (the angle
    /// estimator's), as borders, mm from the fused centre.
    line: [Option<f32>; 2],
    /// The smallest and largest projection of the mask pixels not off the
    /// face, with or without depth: how far the mask reaches.
    reach: [f32; 2],
}

impl Axis {
    /// Middle of an axis at least `edge_mm` long between `lo` and `hi` (the
    /// outer edges of its extreme pixels). The excess over the edge is
    /// spill and fringe, given up by the two sides in proportion to their
    /// thin tails (beyond the profile's `core`, less one bin of `bin_mm`
    /// for where a border falls inside its bin), evenly where neither side
    /// has one.
    /// Middle of the axis from its sides' image lines, where they can be
    /// trusted: two lines an edge apart (within [`LINE_WIDTH_MM`]), or one
    /// line that runs along the mask's border on its side (within
    /// [`LINE_NEAR_MM`] of the outer edge of the mask's extreme pixel there,
    /// pixels without depth included: a border of a raised face often has
    /// none), half an edge inwards. A line two borders apart from its pair,
    /// or away from the mask, follows another edge: a neighbour's, an
    /// occluder's, a black line.
    fn line_mid(&self, px_mm: f32, edge_mm: f32) -> Option<f32> {
        let (lo, hi) = (self.reach[0] - px_mm / 2.0, self.reach[1] + px_mm / 2.0);
        match self.line {
            [Some(l), Some(h)] => {
                ((h - l - edge_mm).abs() <= LINE_WIDTH_MM).then_some((l + h) / 2.0)
            }
            [Some(l), None] => ((l - lo).abs() <= LINE_NEAR_MM).then_some(l + edge_mm / 2.0),
            [None, Some(h)] => ((h - hi).abs() <= LINE_NEAR_MM).then_some(h - edge_mm / 2.0),
            [None, None] => None,
        }
    }

    fn whole_mid(&self, lo: f32, hi: f32, edge_mm: f32, bin_mm: f32) -> f32 {
        let excess = hi - lo - edge_mm;
        let tails = [
            (self.core[0] - lo - bin_mm).max(0.0),
            (hi - self.core[1] - bin_mm).max(0.0),
        ];
        let sum = tails[0] + tails[1];
        let share = if sum > 0.0 {
            (excess / sum).min(1.0)
        } else {
            0.0
        };
        (lo + share * tails[0] + hi - share * tails[1]) / 2.0
    }
}

/// Pixel count along one axis of the mask pixels not known to be off the
/// face (on it, or without depth), in bins of `width` mm centred on the
/// fused centre.
struct Profile {
    width: f32,
    counts: [u32; PROFILE_BINS],
}

impl Profile {
    fn new(width: f32) -> Profile {
        Profile {
            width,
            counts: [0; PROFILE_BINS],
        }
    }

    fn bin(&self, t: f32) -> usize {
        let half = (PROFILE_BINS / 2) as f32;
        (t / self.width + half).floor().clamp(0.0, half * 2.0 - 1.0) as usize
    }

    fn add(&mut self, t: f32) {
        let b = self.bin(t);
        self.counts[b] += 1;
    }

    /// Low edge of bin `b`, mm.
    fn start(&self, b: usize) -> f32 {
        (b as f32 - (PROFILE_BINS / 2) as f32) * self.width
    }

    /// Centre of bin `b`, mm.
    fn centre(&self, b: usize) -> f32 {
        self.start(b) + self.width / 2.0
    }

    /// The borders between `lo` and `hi` (mm, the extreme projections)
    /// where the count falls to half the median count between them,
    /// interpolated linearly between bin centres, within `pad` beyond the
    /// extremes; an end bin at least that full keeps its extreme, `pad`
    /// beyond it.
    fn core(&self, lo: f32, hi: f32, pad: f32) -> [f32; 2] {
        let (first, last) = (self.bin(lo), self.bin(hi));
        let span = &self.counts[first..=last];
        let mut sorted = [0u32; PROFILE_BINS];
        let sorted = &mut sorted[..span.len()];
        sorted.copy_from_slice(span);
        // At least one, so that a sparse profile keeps its extremes (the end
        // bins hold the extreme pixels).
        let half = (*sorted.select_nth_unstable(span.len() / 2).1).max(1) as f32 / 2.0;
        let dense = |b: &usize| self.counts[*b] as f32 >= half;
        // Where the count falls from bin `b` (dense) to bin `out` (not).
        let crossing = |b: usize, out: usize| {
            let (cb, co) = (self.counts[b] as f32, self.counts[out] as f32);
            let t = (cb - half) / (cb - co);
            self.centre(b) + t * (self.centre(out) - self.centre(b))
        };
        let lo_bin = (first..=last).find(dense).unwrap_or(first);
        let hi_bin = (first..=last).rev().find(dense).unwrap_or(last);
        [
            if lo_bin == first {
                lo - pad
            } else {
                crossing(lo_bin, lo_bin - 1).max(lo - pad)
            },
            if hi_bin == last {
                hi + pad
            } else {
                crossing(hi_bin, hi_bin + 1).min(hi + pad)
            },
        ]
    }
}

/// The visible part of a face along its two edge directions.
#[derive(Debug, Clone, Copy)]
pub struct FaceExtent {
    axes: [Axis; 2],
    /// Cell millimetres per pixel at the face.
    px_mm: f32,
    centre_mm: [f32; 2],
    /// The whole mask's area, mm^2.
    mask_mm2: f32,
}

/// What of a face is in view: its visible lengths along its two edges
/// (the first at its angle) and its mask's area.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Visible {
    pub lengths_mm: [f32; 2],
    pub mask_mm2: f32,
}

impl FaceExtent {
    /// Measure the face of `mask` at cell angle `angle_deg`, looking up to
    /// `reach_mm` beyond its sides for an occluder (the largest workpiece
    /// edge); `None` when the point map refuses the face's pixels or none
    /// lies on the face.
    pub fn measure(
        face: &FusedFace,
        angle_deg: f32,
        lines: &EdgeAngle,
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
        let px_mm = det.abs().sqrt();
        let (s, c) = angle_deg.to_radians().sin_cos();
        let mut axes = [[c, s], [-s, c]].map(|dir| Axis {
            dir,
            lo: f32::INFINITY,
            hi: f32::NEG_INFINITY,
            hidden: [false; 2],
            cut: false,
            core: [0.0; 2],
            line: [None; 2],
            reach: [f32::INFINITY, f32::NEG_INFINITY],
        });
        let mut profiles = [(); 2].map(|_| Profile::new(PROFILE_BIN_PX * px_mm));
        // Per axis and lane, the lowest and highest projection of an on-face
        // pixel and that pixel.
        let mut lanes = [[[
            (f32::INFINITY, [0.0f32; 2]),
            (f32::NEG_INFINITY, [0.0f32; 2]),
        ]; LANES]; 2];
        let lane_of = |t: f32| {
            let half = (LANES / 2) as f32;
            (t / LANE_MM + half).floor().clamp(0.0, half * 2.0 - 1.0) as usize
        };
        let z = face.z_mm;
        // Only pixels that lie on the face set the extent: a mask that
        // spills onto a neighbour's face (two faces merged by the
        // segmentation) would otherwise stretch it. Pixels without depth are
        // no evidence for the extent either (they may lie on a side face),
        // but they count in the profile, which must not thin out where the
        // face itself lacks depth (low texture, a stereo occlusion).
        for (u, v) in mask.pixels() {
            let on = on_face(z, u, v, disparity, map);
            if on == Some(false) {
                continue;
            }
            let (u, v) = (u as f32, v as f32);
            let (du, dv) = (u - u0, v - v0);
            let x = j[0][0] * du + j[0][1] * dv;
            let y = j[1][0] * du + j[1][1] * dv;
            let ts = axes.map(|a| x * a.dir[0] + y * a.dir[1]);
            for (k, (a, profile)) in axes.iter_mut().zip(&mut profiles).enumerate() {
                let t = ts[k];
                profile.add(t);
                a.reach = [a.reach[0].min(t), a.reach[1].max(t)];
                if on.is_none() {
                    continue;
                }
                a.lo = a.lo.min(t);
                a.hi = a.hi.max(t);
                let lane = &mut lanes[k][lane_of(ts[1 - k])];
                if t < lane[0].0 {
                    lane[0] = (t, [u, v]);
                }
                if t > lane[1].0 {
                    lane[1] = (t, [u, v]);
                }
            }
        }
        if !axes[0].lo.is_finite() {
            return None;
        }
        for (a, profile) in axes.iter_mut().zip(&profiles) {
            a.core = profile.core(a.lo, a.hi, px_mm / 2.0);
        }
        // Each side line of the image, through its point nearest the mask
        // centroid, on the axis its normal runs along. Only where at least
        // [`MIN_LINES`] sides agree on the angle: a line alone sets both the
        // angle and the border, and nothing confirms either (on a partly
        // hidden face it may be the occluder's edge, at the occluder's angle).
        let [cu, cv] = lines.edge[0];
        let confirmed = lines.lines.is_some_and(|n| n >= MIN_LINES);
        for (side, offset) in lines.sides_px.iter().enumerate() {
            if !confirmed {
                break;
            }
            let Some(offset) = *offset else { continue };
            let (s, c) = (lines.deg + 90.0 * side as f32).to_radians().sin_cos();
            let (du, dv) = (cu + offset * c - u0, cv + offset * s - v0);
            let at = [j[0][0] * du + j[0][1] * dv, j[1][0] * du + j[1][1] * dv];
            let normal = [j[0][0] * c + j[0][1] * s, j[1][0] * c + j[1][1] * s];
            let along = axes.map(|a| normal[0] * a.dir[0] + normal[1] * a.dir[1]);
            let k = usize::from(along[1].abs() > along[0].abs());
            let a = &mut axes[k];
            a.line[usize::from(along[k] > 0.0)] = Some(at[0] * a.dir[0] + at[1] * a.dir[1]);
        }
        // Is the surface beyond pixel `at`, `dir` (cell mm, unit) outwards,
        // higher than the face? Walk outwards up to `reach_mm`: the first
        // surface clearly above or below the face decides. Pixels without
        // depth (a stereo occlusion beside a cube is common on both kinds
        // of side) and pixels at the face's height are passed over.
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
        // An occluder over part of a side leaves that side's outline along
        // its own edge, which need not be parallel to the face's: a single
        // walk from the extreme pixel can pass beside it (through its stereo
        // shadow, without depth) to the stage. So every lane's outermost
        // pixel is probed, and the side with more lanes against a higher
        // surface is the hidden one; a tie hides neither (a neighbour
        // standing higher beyond a true border is met by a few lanes, an
        // occluder by many).
        for (a, lanes) in axes.iter_mut().zip(&lanes) {
            let out = [[-a.dir[0], -a.dir[1]], a.dir];
            let higher = [0, 1].map(|side| {
                lanes
                    .iter()
                    .filter(|lane| {
                        lane[side].0.is_finite() && higher_beyond(lane[side].1, out[side])
                    })
                    .count()
            });
            a.hidden = [higher[0] > higher[1], higher[1] > higher[0]];
            a.cut = higher[0] + higher[1] > 0;
        }
        Some(FaceExtent {
            axes,
            px_mm,
            centre_mm: face.centre_mm,
            mask_mm2: mask.area() as f32 * px_mm * px_mm,
        })
    }

    /// Visible length along axis `k`, mm: half a pixel beyond the extreme
    /// pixel centres on either side.
    fn length(&self, k: usize) -> f32 {
        self.axes[k].hi - self.axes[k].lo + self.px_mm
    }

    /// What of the face is in view.
    pub fn visible(&self) -> Visible {
        Visible {
            lengths_mm: [self.length(0), self.length(1)],
            mask_mm2: self.mask_mm2,
        }
    }

    /// Whether the face shows less than `edge_mm` along an axis with no
    /// higher surface beyond either side. Only a higher surface hides part
    /// of a face, so such a face contradicts its own depths: they, or its
    /// mask, are not the face's (or the segmenter found only part of it).
    pub fn cut_by_nothing(&self, edge_mm: f32) -> bool {
        (0..2).any(|k| self.length(k) < edge_mm - SHORT_MM && !self.axes[k].cut)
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
    /// edge `edge_mm`: along each axis from the side lines where they can
    /// be trusted ([`Axis::line_mid`]), else from the extent.
    pub fn whole_centre(&self, edge_mm: f32) -> [f32; 2] {
        let mut offset = [0.0f32; 2];
        for (k, a) in self.axes.iter().enumerate() {
            let (lo, hi) = (a.lo - self.px_mm / 2.0, a.hi + self.px_mm / 2.0);
            let mid = (lo + hi) / 2.0;
            offset[k] = if let Some(m) = a.line_mid(self.px_mm, edge_mm) {
                m
            } else if hi - lo >= edge_mm {
                a.whole_mid(lo, hi, edge_mm, PROFILE_BIN_PX * self.px_mm)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::fuse::tests::DownCamera;
    use crate::vision::instance::BBox;

    const W: usize = 1280;
    const H: usize = 1024;
    const Z_MM: f32 = 10.0;

    /// A 43 px (10.5 mm) square face at 10 mm, pixels (579..=621,
    /// 479..=521), centre (600, 500); the mask is the square's pixels where
    /// `occluder` does not hold, plus the `extra` pixels, all at the face's
    /// disparity except where `blind` holds (no depth). `occluder` pixels
    /// are a surface at 20 mm, the rest the stage. Returns the centre
    /// `whole_centre` finds for a 10 mm edge and the true centre, cell mm.
    fn centre_of(
        extra: impl Fn(u32, u32) -> bool,
        blind: impl Fn(u32, u32) -> bool,
        occluder: impl Fn(u32, u32) -> bool,
    ) -> ([f32; 2], [f32; 2]) {
        let cover = |u: u32, v: u32| occluder(u, v).then_some(2.0 * Z_MM);
        centre_with_lines(extra, blind, cover, [None; 4], 10.0)
    }

    /// The face's borders in the image: the square's pixels end half a
    /// pixel beyond these.
    const RIGHT: f32 = 621.5;
    const LOWER: f32 = 521.5;
    const LEFT: f32 = 578.5;
    const UPPER: f32 = 478.5;

    /// As [`centre_of`], with the square's pixels where `cover` gives a
    /// height left out of the mask and at that height, the image lines of
    /// the sides at `borders` (the right, lower, left and upper side: u, v,
    /// u, v px; the angle estimator's sides 0 to 3 at 0 degrees) and an edge
    /// of `edge_mm`.
    fn centre_with_lines(
        extra: impl Fn(u32, u32) -> bool,
        blind: impl Fn(u32, u32) -> bool,
        cover: impl Fn(u32, u32) -> Option<f32>,
        borders: [Option<f32>; 4],
        edge_mm: f32,
    ) -> ([f32; 2], [f32; 2]) {
        let (extent, truth) = extent_of(extra, blind, cover, borders);
        (extent.whole_centre(edge_mm), truth)
    }

    /// The extent [`centre_with_lines`] measures, and the true centre.
    fn extent_of(
        extra: impl Fn(u32, u32) -> bool,
        blind: impl Fn(u32, u32) -> bool,
        cover: impl Fn(u32, u32) -> Option<f32>,
        borders: [Option<f32>; 4],
    ) -> (FaceExtent, [f32; 2]) {
        let cam = DownCamera::standard();
        let d = cam.disp16(Z_MM).round() as u16;
        let square = |u: u32, v: u32| (579..=621).contains(&u) && (479..=521).contains(&v);
        let inside = |u: u32, v: u32| (square(u, v) && cover(u, v).is_none()) || extra(u, v);
        let bbox = BBox {
            x0: 560,
            y0: 460,
            x1: 640,
            y1: 540,
        };
        let mask = Mask::from_fn(bbox, inside);
        let mut disp = vec![cam.disp16(0.0).round() as u16; W * H];
        for v in 440..580 {
            for u in 540..680 {
                if let Some(z) = cover(u, v) {
                    disp[v as usize * W + u as usize] = cam.disp16(z).round() as u16;
                }
            }
        }
        for (u, v) in mask.pixels() {
            disp[v as usize * W + u as usize] = match blind(u, v) {
                true => INVALID_DISPARITY,
                false => d,
            };
        }
        let [cu, cv] = mask.centroid().unwrap();
        let centre = cam.point(cu, cv, d).unwrap();
        let face = FusedFace {
            z_mm: Z_MM,
            centre_mm: [centre[0], centre[1]],
            centre_px: [cu, cv],
            centre_disp16: d,
            tilt_deg: 0.0,
            valid_pixels: mask.area(),
            mask_pixels: mask.area(),
            confidence: 1.0,
        };
        let disparity = DisparityView::new(W, H, &disp).unwrap();
        let [right, lower, left, upper] = borders;
        let lines = EdgeAngle {
            deg: 0.0,
            edge: [[cu, cv], [cu + 1.0, cv]],
            lines: Some(borders.iter().flatten().count() as u8),
            sides_px: [
                right.map(|u| u - cu),
                lower.map(|v| v - cv),
                left.map(|u| cu - u),
                upper.map(|v| cv - v),
            ],
        };
        let extent =
            FaceExtent::measure(&face, 0.0, &lines, 10.0, &mask, &disparity, &cam).unwrap();
        let truth = cam.point(600.0, 500.0, d).unwrap();
        (extent, [truth[0], truth[1]])
    }

    fn distance(a: [f32; 2], b: [f32; 2]) -> f32 {
        (a[0] - b[0]).hypot(a[1] - b[1])
    }

    #[test]
    fn a_whole_square_is_centred() {
        let (got, want) = centre_of(|_, _| false, |_, _| false, |_, _| false);
        assert!(distance(got, want) < 0.05, "{got:?} for {want:?}");
    }

    /// The shape checks on what is visible of a 5 mm face.
    #[test]
    fn only_one_whole_face_in_view_has_a_measured_centre() {
        let whole = |lengths_mm: [f32; 2], mask_mm2: f32| {
            shows_whole_face(
                &Visible {
                    lengths_mm,
                    mask_mm2,
                },
                5.0,
            )
        };
        // As whole faces measure: a little large, a little spill.
        assert!(whole([5.3, 5.3], 27.0));
        assert!(whole([4.6, 6.2], 30.0));
        // Partly hidden: one side 1.2 mm short.
        assert!(!whole([3.8, 5.3], 20.0));
        // A mask past the face on one side.
        assert!(!whole([5.3, 6.8], 34.0));
        // Both sides long: measured along the wrong axes.
        assert!(!whole([6.2, 6.3], 30.0));
        // Sides of a face, area of more than a face (a neighbour merged).
        assert!(!whole([5.9, 5.9], 40.0));
    }

    /// A face short of its edge is explained by a higher surface beyond
    /// the short side, and by nothing where the mask just ends there.
    #[test]
    fn a_short_face_is_cut_by_a_higher_surface_or_by_nothing() {
        let none = |_: u32, _: u32| false;
        let (whole, _) = extent_of(none, none, |_, _| None, [None; 4]);
        assert!(!whole.cut_by_nothing(10.0));
        // A cube at 20 mm over the face's lower half.
        let cover = |_: u32, v: u32| (v > 500).then_some(2.0 * Z_MM);
        let (hidden, _) = extent_of(none, none, cover, [None; 4]);
        assert!(!hidden.cut_by_nothing(10.0));
        // The same half missing from the mask, the stage beyond it.
        let missing = |_: u32, v: u32| (v > 500).then_some(0.0);
        let (part, _) = extent_of(none, none, missing, [None; 4]);
        assert!(part.cut_by_nothing(10.0));
    }

    /// The mask spills a wedge 8 rows deep (2 mm) below the face, at the
    /// face's height: the middle of the extreme pixels is 1 mm off; what
    /// stays of the tail (a bin's allowance and the bin it ends in) keeps
    /// 0.4 mm of that, within the 0.5 mm target.
    #[test]
    fn a_thin_wedge_beyond_a_side_does_not_move_the_centre() {
        let wedge =
            |u: u32, v: u32| (522..530).contains(&v) && (590..606 - 2 * (v - 522)).contains(&u);
        let (got, want) = centre_of(wedge, |_, _| false, |_, _| false);
        assert!(distance(got, want) < 0.5, "{got:?} for {want:?}");
    }

    /// A quarter of the face has no depth: its profile does not thin out
    /// there, so the centre stays.
    #[test]
    fn a_face_short_of_depth_near_a_side_keeps_its_centre() {
        let blind = |u: u32, v: u32| u < 600 && v > 505;
        let (got, want) = centre_of(|_, _| false, blind, |_, _| false);
        assert!(distance(got, want) < 0.05, "{got:?} for {want:?}");
    }

    /// A cube at 20 mm covers the face's lower part up to a slanted edge
    /// (row 508 at column 582, rising to the right), and not its leftmost
    /// three columns, which have no depth below row 508 (its stereo shadow).
    /// The face's lowest on-face pixels are in those columns, and the walk
    /// down from them meets only the stage: one walk from the extreme pixel
    /// would call that side a true border and centre the visible part,
    /// 1.6 mm off. Most lanes meet the cube, so the face is completed from
    /// its upper border.
    #[test]
    fn an_occluder_beside_the_extreme_pixel_still_hides_its_side() {
        let occluder = |u: u32, v: u32| u >= 582 && v as f32 > 508.0 - 0.3 * (u as f32 - 582.0);
        let blind = |u: u32, v: u32| u < 582 && v > 508;
        let (got, want) = centre_of(|_, _| false, blind, occluder);
        assert!(distance(got, want) < 0.5, "{got:?} for {want:?}");
    }

    /// The mask spills 5 rows (1.2 mm) over the whole lower side at the
    /// face's height (a raised face's disparity running onto the cube
    /// below), too wide for a thin tail: the extent centre is 0.6 mm off.
    /// The side lines are the face's borders, and put it back.
    #[test]
    fn side_lines_centre_a_mask_that_spills_over_a_side() {
        let spill = |u: u32, v: u32| (522..527).contains(&v) && (579..=621).contains(&u);
        let none = |_: u32, _: u32| false;
        let (got, want) = centre_with_lines(spill, none, |_, _| None, [None; 4], 10.5);
        assert!(distance(got, want) > 0.3, "{got:?} for {want:?}");
        let borders = [Some(RIGHT), Some(LOWER), Some(LEFT), Some(UPPER)];
        let (got, want) = centre_with_lines(spill, none, |_, _| None, borders, 10.5);
        assert!(distance(got, want) < 0.05, "{got:?} for {want:?}");
    }

    /// The mask lost the face's lower half (a segmentation that found the
    /// face only in part). Beyond the cut the face goes on at its height to
    /// the stage, so the extent takes the cut for a true border and
    /// centres the upper half, 2.6 mm off. The upper side's line runs along
    /// the mask and, half an edge down, gives the centre.
    #[test]
    fn one_side_line_completes_a_face_found_in_part() {
        let lost = |_: u32, v: u32| (v > 500).then_some(Z_MM);
        let none = |_: u32, _: u32| false;
        let (got, want) = centre_with_lines(none, none, lost, [None; 4], 10.5);
        assert!(distance(got, want) > 2.0, "{got:?} for {want:?}");
        let borders = [Some(RIGHT), None, Some(LEFT), Some(UPPER)];
        let (got, want) = centre_with_lines(none, none, lost, borders, 10.5);
        assert!(distance(got, want) < 0.05, "{got:?} for {want:?}");
    }

    /// Lines that are not the face's borders: a lower line 2 mm beyond the
    /// face (a neighbour's edge: the pair is an edge and 2 mm apart), and
    /// an upper line alone 2 mm inside the mask (a black line; the right
    /// side's line confirms the angle). Either would move the centre by a
    /// millimetre; both are left out, and the extent centres the square.
    #[test]
    fn side_lines_off_the_face_borders_are_left_out() {
        let none = |_: u32, _: u32| false;
        let bare = |_: u32, _: u32| None;
        let neighbour = [None, Some(LOWER + 8.0), None, Some(UPPER)];
        let black_line = [Some(RIGHT), None, None, Some(UPPER + 8.0)];
        for borders in [neighbour, black_line] {
            let (got, want) = centre_with_lines(none, none, bare, borders, 10.5);
            assert!(
                distance(got, want) < 0.05,
                "{borders:?}: {got:?} for {want:?}"
            );
        }
    }

    /// A line alone both sets the angle and would set the border: nothing
    /// confirms it (on a partly hidden face it may be the occluder's edge).
    /// It is left out.
    #[test]
    fn a_lone_unconfirmed_line_is_left_out() {
        let none = |_: u32, _: u32| false;
        let lost = |_: u32, v: u32| (v > 500).then_some(Z_MM);
        let (plain, _) = centre_with_lines(none, none, lost, [None; 4], 10.5);
        let (got, _) = centre_with_lines(none, none, lost, [None, None, None, Some(UPPER)], 10.5);
        assert_eq!(got, plain);
    }
}
