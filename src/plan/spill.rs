//! Masks that spill onto a neighbour.
//!
//! A partly hidden face often has no depth of its own: its pixels next to
//! the taller cube that hides them are out of the right camera's view. When
//! its mask also reaches over a strip of a neighbour (its top face, a side
//! face, or the border where the matcher smears the neighbour's disparity
//! outwards), the strip's depths are valid, lie well inside the mask and
//! agree with each other, so fusion gives the face a height that is the
//! neighbour's, a layer or more off.
//!
//! Inside a workpiece's square the only surfaces are its top face and, at
//! least an edge higher, cubes lying on it; along the square's edges lie
//! its side faces and its smeared border. So a face whose depths at its
//! height mostly lie within a neighbour's square, grown by the matcher's
//! smear, is given no depth, unless it lies a layer or more above the
//! neighbour (half an edge: the half-height rule). The neighbour's square
//! must be placed (angle and extent known) and measured from more depths.
//!
//! The matcher can also carry a taller neighbour's disparity much further,
//! over the whole of a lower face's strip that the right camera cannot see:
//! its half-occlusion, left of the neighbour along the image rows, as wide as
//! the neighbour's disparity exceeds the floor's. Where the strip and the
//! neighbour's top are both plain resin, the left-right check lets it
//! through (session 19: slivers fused at a stack's height, 20 mm high). Those
//! depths lie off the neighbour's square, and a real face at the
//! neighbour's height can lie there too, so this counts only for a face at
//! the neighbour's layer whose depths are tilted past the tool's limit (which
//! could not be taken anyway): most of its depths at its height in the
//! neighbour's band make them the neighbour's.

use super::centre::ON_FACE_MM;
use super::Row;
use crate::vision::fuse::{DisparityView, PointMap, INVALID_DISPARITY};
use crate::vision::instance::Instance;

/// Finds the faces whose depths are a neighbour's, keeping its buffers
/// from frame to frame.
#[derive(Debug)]
pub struct SpillCheck {
    smear_px: u32,
    limit_deg: f32,
    squares: Vec<Square>,
    within: Vec<usize>,
    in_band: Vec<usize>,
}

/// A face whose depths are another workpiece's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spill {
    /// The workpiece whose depths they are.
    pub owner: u32,
    /// Nearly the whole mask lies on the owner's square, with depth: the
    /// mask is a piece of the owner, not a face of its own, so it is no
    /// obstacle (the owner stands for it).
    pub piece: bool,
}

/// Share of a mask's pixels that must lie, with depth, on the owner's
/// square for the mask to be a piece of the owner.
const PIECE_SHARE: f32 = 0.9;

impl SpillCheck {
    /// `smear_px` is how far the matcher carries a disparity over a depth
    /// edge, in pixels along the rows
    /// ([`crate::vision::fuse::FuseParams::border_margin_px`]); `limit_deg`
    /// is the tool's largest tilt.
    pub fn new(smear_px: u32, limit_deg: f32) -> Self {
        Self {
            smear_px,
            limit_deg,
            squares: Vec::new(),
            within: Vec::new(),
            in_band: Vec::new(),
        }
    }

    /// The workpiece within whose grown square most of row `i`'s depths
    /// at its height lie, if any (see the module docs).
    /// `rows[k]` is planned from `instances[k]`.
    pub fn owner_of_depths(
        &mut self,
        rows: &[Row],
        instances: &[Instance],
        i: usize,
        disparity: &DisparityView<'_>,
        map: &impl PointMap,
    ) -> Option<Spill> {
        let face = rows[i].face()?;
        // The smear in mm at the face's depth.
        let [cu, cv] = face.centre_px;
        let smear_mm = match (
            map.point(cu, cv, face.centre_disp16),
            map.point(cu + self.smear_px as f32, cv, face.centre_disp16),
        ) {
            (Some(a), Some(b)) => (a[0] - b[0]).hypot(a[1] - b[1]),
            _ => return None,
        };
        self.squares.clear();
        for (j, r) in rows.iter().enumerate() {
            let (Some(g), Some(_), Some(angle)) = (r.face(), r.visible, r.angle_deg) else {
                continue;
            };
            let below_next_layer = face.z_mm < g.z_mm + r.edge_mm.min(rows[i].edge_mm) / 2.0;
            if j != i && below_next_layer && g.valid_pixels > face.valid_pixels {
                let half = r.edge_mm / 2.0 + smear_mm;
                // Only depths at the neighbour's own layer can be its
                // disparity carried over.
                let same_layer = face.z_mm > g.z_mm - r.edge_mm.min(rows[i].edge_mm) / 2.0;
                let band_px = if same_layer && face.tilt_deg > self.limit_deg {
                    occlusion_px(g.centre_px, g.centre_disp16, map)
                } else {
                    0
                };
                self.squares
                    .push(Square::new(r.no, j, band_px, g.centre_mm, half, angle));
            }
        }
        if self.squares.is_empty() {
            return None;
        }
        self.within.clear();
        self.within.resize(self.squares.len(), 0);
        self.in_band.clear();
        self.in_band.resize(self.squares.len(), 0);
        let mut at_height = 0usize;
        for s in instances[i].mask.spans() {
            for u in s.x0..s.x1 {
                let point = disparity
                    .get(u, s.y)
                    .filter(|&d| d != INVALID_DISPARITY)
                    .and_then(|d| map.point(u as f32, s.y as f32, d));
                let Some(p) = point.filter(|p| (p[2] - face.z_mm).abs() <= ON_FACE_MM) else {
                    continue;
                };
                at_height += 1;
                for (k, sq) in self.squares.iter().enumerate() {
                    self.within[k] += usize::from(sq.holds([p[0], p[1]]));
                    let band =
                        sq.band_px > 0 && right_of(&instances[sq.index].mask, u, s.y, sq.band_px);
                    self.in_band[k] += usize::from(band);
                }
            }
        }
        let on_square = self
            .squares
            .iter()
            .zip(&self.within)
            .filter(|&(_, &n)| 2 * n > at_height)
            .max_by_key(|&(_, &n)| n)
            .map(|(sq, &n)| Spill {
                owner: sq.no,
                piece: n as f32 >= PIECE_SHARE * face.mask_pixels as f32,
            });
        // A face in the neighbour's band is a cube of its own, only without
        // depth: never a piece.
        on_square.or_else(|| {
            self.squares
                .iter()
                .zip(&self.in_band)
                .filter(|&(_, &n)| 2 * n > at_height)
                .max_by_key(|&(_, &n)| n)
                .map(|(sq, _)| Spill {
                    owner: sq.no,
                    piece: false,
                })
        })
    }
}

/// How many pixels, along the image rows, the right camera cannot see left
/// of a face at disparity `disp16` (1/16 px) seen at `centre_px`: its
/// disparity less the floor's beneath it.
fn occlusion_px(centre_px: [f32; 2], disp16: u16, map: &impl PointMap) -> u32 {
    let [u, v] = centre_px;
    let above_floor = |d: u16| map.point(u, v, d).is_some_and(|p| p[2] > 0.0);
    // Bisection for the floor's disparity: heights grow with disparity.
    let (mut lo, mut hi) = (1u16, disp16);
    if !above_floor(hi) || above_floor(lo) {
        return 0;
    }
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if above_floor(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    u32::from((disp16 - hi) / 16)
}

/// Whether `mask` has a pixel on row `y` within `band` pixels right of `x`.
fn right_of(mask: &crate::vision::instance::Mask, x: u32, y: u32, band: u32) -> bool {
    mask.spans()
        .iter()
        .any(|s| s.y == y && s.x1 > x + 1 && s.x0 <= x + band)
}

/// A neighbour's square in the cell frame, and the width of its band.
#[derive(Debug)]
struct Square {
    no: u32,
    /// The neighbour's index among the rows.
    index: usize,
    /// Its half-occlusion's width, px; 0 where the band is not looked at.
    band_px: u32,
    centre: [f32; 2],
    /// Unit vectors along its edges.
    axes: [[f32; 2]; 2],
    half: f32,
}

impl Square {
    fn new(
        no: u32,
        index: usize,
        band_px: u32,
        centre: [f32; 2],
        half: f32,
        angle_deg: f32,
    ) -> Self {
        let (s, c) = angle_deg.to_radians().sin_cos();
        Self {
            no,
            index,
            band_px,
            centre,
            axes: [[c, s], [-s, c]],
            half,
        }
    }

    fn holds(&self, p: [f32; 2]) -> bool {
        let d = [p[0] - self.centre[0], p[1] - self.centre[1]];
        self.axes
            .iter()
            .all(|a| (d[0] * a[0] + d[1] * a[1]).abs() <= self.half)
    }
}
