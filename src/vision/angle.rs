//! Rotation of a cube's top face in the image (method.md A.6), as the angle
//! of one face edge with the image's u axis, folded into [0, 90) degrees
//! (a square looks the same every quarter turn). Measured from +u towards
//! +v, i.e. clockwise on screen because v points down. The plan converts it
//! to the cell frame.
//!
//! Estimators (compared in notes/plan.md, `angle_error_table` test):
//! - [`AngleEstimator::Reference`]: the reference's corner-extremes rule on
//!   the Harris candidates of the instance, made precise (see
//!   [`reference_angle`]);
//! - [`AngleEstimator::MinAreaRect`]: the minimum-area rectangle around the
//!   mask, which uses every boundary pixel instead of two corners, but only
//!   the mask;
//! - [`AngleEstimator::EdgeHistogram`]: a histogram of the image's gradient
//!   orientations in a band along the mask outline, which uses the sharp
//!   image edges and only needs the mask roughly right.

use super::corners::{Corner, GrayView};
use super::instance::Mask;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum AngleEstimator {
    Reference,
    MinAreaRect,
    EdgeHistogram,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngleParams {
    pub estimator: AngleEstimator,
    /// Corner candidates closer than this (px) belong to one corner.
    pub corner_merge_px: f32,
    /// Corners within this many px of an extreme coordinate share it.
    pub extreme_tolerance_px: f32,
    /// Two corners closer than this (px) cannot span a face edge.
    pub min_edge_px: f32,
    /// Half width of the band along the mask outline whose gradients the
    /// edge histogram uses, px.
    pub band_px: u32,
}

impl Default for AngleParams {
    fn default() -> Self {
        Self {
            estimator: AngleEstimator::EdgeHistogram,
            corner_merge_px: 3.0,
            extreme_tolerance_px: 2.0,
            min_edge_px: 5.0,
            band_px: 2,
        }
    }
}

/// An estimated face angle and the edge it was read from (image px,
/// pixel centres at integer coordinates).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct EdgeAngle {
    pub deg: f32,
    pub edge: [[f32; 2]; 2],
    /// The edge histogram only: how many of the face's sides got a line
    /// that agrees with `deg` ([`refine_by_edge_lines`]; 0 when no side
    /// got one). `None` for the estimators that fit no lines.
    pub lines: Option<u8>,
    /// The edge histogram only: per side `k` (outward normal at `deg + 90 k`
    /// degrees), the distance of its line from `edge[0]` along that normal,
    /// px; `None` where the side got no line that agrees with `deg`.
    pub sides_px: [Option<f32>; 4],
}

/// An angle that fewer of the face's sides support than this is weak: one
/// line may follow a neighbour's edge, a black line or a dent rather than
/// the face's border. On 800 random held-out scenes (`bench plan --random
/// 200`, seeds 1-4), 3 of the 4 angles more than 3 degrees off on whole
/// faces had one supporting side, and 6 of the 3338 good ones.
pub const MIN_LINES: u8 = 2;

/// Why no angle could be estimated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum AngleFailure {
    /// The reference rule found fewer than two corners a face edge apart.
    TooFewCorners { corners: usize },
    /// The mask has too few pixels to have a shape.
    EmptyMask,
    /// No image gradient along the mask outline (no contrast).
    NoEdges,
}

/// Fold an angle in degrees into [0, 90).
pub fn fold90(deg: f32) -> f32 {
    let a = deg.rem_euclid(90.0);
    if a >= 90.0 {
        0.0
    } else {
        a
    }
}

/// Distance between two angles modulo 90 degrees, in [0, 45].
pub fn error_mod90(a: f32, b: f32) -> f32 {
    let d = fold90(a - b);
    d.min(90.0 - d)
}

/// Estimate with the chosen estimator from the image, an instance's mask
/// and its Harris candidates; `scratch` is reused between calls.
pub fn estimate(
    params: &AngleParams,
    image: GrayView<'_>,
    mask: &Mask,
    corners: &[Corner],
    scratch: &mut AngleScratch,
) -> Result<EdgeAngle, AngleFailure> {
    match params.estimator {
        AngleEstimator::Reference => reference_angle(params, corners, scratch),
        AngleEstimator::MinAreaRect => min_area_rect_angle(mask, scratch),
        AngleEstimator::EdgeHistogram => edge_histogram_angle(params, image, mask, scratch),
    }
}

/// Working buffers of the estimators.
#[derive(Debug, Default)]
pub struct AngleScratch {
    labels: Vec<usize>,
    slot: Vec<usize>,
    blobs: Vec<[f64; 3]>,
    points: Vec<[f64; 2]>,
    bins: Vec<f64>,
    hull: Vec<[f64; 2]>,
    /// Edge points of the line refinement: `[x, y, weight, side]`.
    edge_points: Vec<[f64; 4]>,
    raster: MaskRaster,
}

/// A mask's membership as one flag per pixel of its bounding box: the
/// outline tests look at every pixel near the outline and its neighbours,
/// and an index is much cheaper than a search through the mask's runs.
#[derive(Debug, Default)]
struct MaskRaster {
    x0: i64,
    y0: i64,
    width: i64,
    height: i64,
    inside: Vec<bool>,
}

impl MaskRaster {
    fn fill(&mut self, mask: &Mask) {
        let bb = mask.bbox();
        (self.x0, self.y0) = (i64::from(bb.x0), i64::from(bb.y0));
        (self.width, self.height) = (i64::from(bb.x1 - bb.x0), i64::from(bb.y1 - bb.y0));
        self.inside.clear();
        self.inside
            .resize((self.width * self.height) as usize, false);
        for s in mask.spans() {
            let row = (i64::from(s.y) - self.y0) * self.width;
            let at = |x: u32| (row + i64::from(x) - self.x0) as usize;
            self.inside[at(s.x0)..at(s.x1)].fill(true);
        }
    }

    /// Whether pixel `(x, y)` is in the mask (nothing outside its box is).
    fn contains(&self, x: i64, y: i64) -> bool {
        let (dx, dy) = (x - self.x0, y - self.y0);
        dx >= 0
            && dy >= 0
            && dx < self.width
            && dy < self.height
            && self.inside[(dy * self.width + dx) as usize]
    }
}

/// The reference's rule, read precisely:
///
/// 0. The candidates are several pixels per true corner, so first group
///    candidates closer than `corner_merge_px` (single linkage) and take each
///    group's response-weighted centroid as one corner.
/// 1. The extremes: the corners with the minimum x, maximum x, minimum y and
///    maximum y. A corner within `extreme_tolerance_px` of an extreme
///    coordinate belongs to that extreme's group too, so that an
///    axis-aligned square (two corners share each extreme) yields all four
///    corners, not one corner and a diagonal. The union of the groups,
///    without repeats, is the point set.
/// 2. Every pair of those points and its Euclidean distance.
/// 3. The pairs sorted by distance, ascending.
/// 4. The first pair at least `min_edge_px` apart: the shortest pair of
///    corners is adjacent (an edge is shorter than a diagonal).
/// 5. That edge's angle with the u axis; the reference's four cases (which
///    extremes the two points are) only decide the sign, which `atan2` and
///    folding into [0, 90) settle at once.
pub fn reference_angle(
    params: &AngleParams,
    corners: &[Corner],
    scratch: &mut AngleScratch,
) -> Result<EdgeAngle, AngleFailure> {
    merge_corners(corners, params.corner_merge_px, scratch);
    let blobs = &scratch.blobs;
    let too_few = AngleFailure::TooFewCorners {
        corners: blobs.len(),
    };
    if blobs.len() < 2 {
        return Err(too_few);
    }
    let tol = f64::from(params.extreme_tolerance_px);
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for b in blobs {
        for axis in 0..2 {
            lo[axis] = lo[axis].min(b[axis]);
            hi[axis] = hi[axis].max(b[axis]);
        }
    }
    scratch.points.clear();
    scratch.points.extend(
        blobs
            .iter()
            .filter(|b| (0..2).any(|a| b[a] - lo[a] <= tol || hi[a] - b[a] <= tol))
            .map(|b| [b[0], b[1]]),
    );
    let pts = &scratch.points;
    let min_edge = f64::from(params.min_edge_px);
    let mut best: Option<(f64, usize, usize)> = None;
    for i in 0..pts.len() {
        for j in i + 1..pts.len() {
            let d = (pts[i][0] - pts[j][0]).hypot(pts[i][1] - pts[j][1]);
            if d >= min_edge && best.is_none_or(|(bd, _, _)| d < bd) {
                best = Some((d, i, j));
            }
        }
    }
    let (_, i, j) = best.ok_or(too_few)?;
    Ok(edge_angle(pts[i], pts[j]))
}

fn edge_angle(a: [f64; 2], b: [f64; 2]) -> EdgeAngle {
    let deg = (b[1] - a[1]).atan2(b[0] - a[0]).to_degrees() as f32;
    EdgeAngle {
        deg: fold90(deg),
        edge: [a, b].map(|p| [p[0] as f32, p[1] as f32]),
        lines: None,
        sides_px: [None; 4],
    }
}

/// Single-linkage groups of candidates into `scratch.blobs` as
/// `[x, y, weight]`, response-weighted.
fn merge_corners(corners: &[Corner], merge_px: f32, scratch: &mut AngleScratch) {
    let labels = &mut scratch.labels;
    labels.clear();
    labels.extend(0..corners.len());
    fn root(labels: &mut [usize], mut i: usize) -> usize {
        while labels[i] != i {
            labels[i] = labels[labels[i]];
            i = labels[i];
        }
        i
    }
    let r2 = merge_px * merge_px;
    for i in 0..corners.len() {
        for j in i + 1..corners.len() {
            let (dx, dy) = (
                corners[i].x as f32 - corners[j].x as f32,
                corners[i].y as f32 - corners[j].y as f32,
            );
            if dx * dx + dy * dy <= r2 {
                let (a, b) = (root(labels, i), root(labels, j));
                labels[a.max(b)] = a.min(b);
            }
        }
    }
    scratch.blobs.clear();
    let slot = &mut scratch.slot;
    slot.clear();
    slot.resize(corners.len(), usize::MAX);
    for (i, c) in corners.iter().enumerate() {
        let r = root(labels, i);
        if slot[r] == usize::MAX {
            slot[r] = scratch.blobs.len();
            scratch.blobs.push([0.0; 3]);
        }
        let w = f64::from(c.response.max(f32::MIN_POSITIVE));
        let b = &mut scratch.blobs[slot[r]];
        b[0] += w * f64::from(c.x);
        b[1] += w * f64::from(c.y);
        b[2] += w;
    }
    for b in &mut scratch.blobs {
        b[0] /= b[2];
        b[1] /= b[2];
    }
}

/// The minimum-area rectangle around the mask's pixels (each pixel a unit
/// square): the convex hull of the pixel corners (Andrew's monotone chain),
/// then every hull edge's direction as a rectangle side (the optimum has a
/// side along a hull edge, the rotating-calipers theorem). The angle is
/// that side's; the returned edge is that side of the rectangle.
pub fn min_area_rect_angle(
    mask: &Mask,
    scratch: &mut AngleScratch,
) -> Result<EdgeAngle, AngleFailure> {
    let pts = &mut scratch.points;
    pts.clear();
    for s in mask.spans() {
        let (x0, x1, y) = (f64::from(s.x0), f64::from(s.x1), f64::from(s.y));
        pts.extend([[x0, y], [x1, y], [x0, y + 1.0], [x1, y + 1.0]]);
    }
    if mask.area() < 3 {
        return Err(AngleFailure::EmptyMask);
    }
    convex_hull(pts, &mut scratch.hull);
    let hull = &scratch.hull;
    let mut best: Option<(f64, [f64; 2], [f64; 4])> = None;
    for i in 0..hull.len() {
        let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        if len == 0.0 {
            continue;
        }
        let e = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
        let (mut lo_e, mut hi_e, mut lo_n, mut hi_n) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in hull {
            let (pe, pn) = (p[0] * e[0] + p[1] * e[1], -p[0] * e[1] + p[1] * e[0]);
            (lo_e, hi_e, lo_n, hi_n) = (lo_e.min(pe), hi_e.max(pe), lo_n.min(pn), hi_n.max(pn));
        }
        let area = (hi_e - lo_e) * (hi_n - lo_n);
        if best.is_none_or(|(ba, _, _)| area < ba) {
            best = Some((area, e, [lo_e, hi_e, lo_n, hi_n]));
        }
    }
    let (_, e, [lo_e, hi_e, lo_n, _]) = best.ok_or(AngleFailure::EmptyMask)?;
    // Back from (along e, along the normal) to image coordinates, shifted by
    // half a pixel to the pixel-centre convention.
    let at = |pe: f64, pn: f64| [pe * e[0] - pn * e[1] - 0.5, pe * e[1] + pn * e[0] - 0.5];
    Ok(edge_angle(at(lo_e, lo_n), at(hi_e, lo_n)))
}

/// Histogram of edge orientations, then straight lines through the edges:
///
/// 1. Coarse: the Scharr gradient of every image pixel within `band_px` of
///    the mask outline (a pixel whose membership differs from that of a
///    pixel `band_px` away in one of 8 directions), its direction folded
///    into [0, 90) (a square's four edge normals coincide there) and
///    weighted by the squared gradient magnitude, into 1-degree bins. The
///    fullest bin after a 5-bin circular smoothing, refined by the weighted
///    circular mean (over `4 theta`) of the gradients within 10 degrees of
///    it, is the coarse angle. Per-pixel gradient directions are biased
///    towards the pixel axes on a rendered or real (sampled) edge, by up to
///    6 degrees on the twin's cubes, so this is only a start.
/// 2. Lines ([`refine_by_edge_lines`]): the edge points of each of the
///    square's four sides, located to a fraction of a pixel, get a straight
///    line each; the lines' angles, combined, are the estimate. A line
///    through many points is not biased by the pixel grid.
///
/// The returned edge runs from the mask centroid along the estimated
/// direction.
pub fn edge_histogram_angle(
    params: &AngleParams,
    image: GrayView<'_>,
    mask: &Mask,
    scratch: &mut AngleScratch,
) -> Result<EdgeAngle, AngleFailure> {
    let centre = mask.centroid().ok_or(AngleFailure::EmptyMask)?;
    let (w, h) = (image.width() as i64, image.height() as i64);
    let r = i64::from(params.band_px.max(1));
    scratch.raster.fill(mask);
    let raster = &scratch.raster;
    let inside = |x: i64, y: i64| raster.contains(x, y);
    let px = |x: i64, y: i64| f64::from(image.data()[(y * w + x) as usize]);
    let bb = mask.bbox();
    let samples = &mut scratch.points;
    samples.clear();
    for y in (i64::from(bb.y0) - r).max(1)..(i64::from(bb.y1) + r).min(h - 1) {
        for x in (i64::from(bb.x0) - r).max(1)..(i64::from(bb.x1) + r).min(w - 1) {
            let here = inside(x, y);
            let near_outline = [
                (-r, 0),
                (r, 0),
                (0, -r),
                (0, r),
                (-r, -r),
                (r, r),
                (-r, r),
                (r, -r),
            ]
            .iter()
            .any(|&(dx, dy)| inside(x + dx, y + dy) != here);
            if !near_outline {
                continue;
            }
            // Scharr weights (3, 10, 3): far more rotation-invariant than
            // Sobel's (1, 2, 1), whose direction is biased by about a degree.
            let gx = 3.0 * (px(x + 1, y - 1) - px(x - 1, y - 1))
                + 10.0 * (px(x + 1, y) - px(x - 1, y))
                + 3.0 * (px(x + 1, y + 1) - px(x - 1, y + 1));
            let gy = 3.0 * (px(x - 1, y + 1) - px(x - 1, y - 1))
                + 10.0 * (px(x, y + 1) - px(x, y - 1))
                + 3.0 * (px(x + 1, y + 1) - px(x + 1, y - 1));
            let weight = gx * gx + gy * gy;
            if weight > 0.0 {
                samples.push([f64::from(fold90(gy.atan2(gx).to_degrees() as f32)), weight]);
            }
        }
    }
    let bins = &mut scratch.bins;
    bins.clear();
    bins.resize(90, 0.0);
    for &[deg, weight] in samples.iter() {
        bins[(deg as usize).min(89)] += weight;
    }
    let smoothed = |i: usize| -> f64 {
        [(-2i64, 1.0), (-1, 2.0), (0, 3.0), (1, 2.0), (2, 1.0)]
            .iter()
            .map(|&(d, k)| k * bins[(i as i64 + d).rem_euclid(90) as usize])
            .sum()
    };
    let peak =
        (0..90).map(|i| (i, smoothed(i))).fold(
            (0, 0.0),
            |best, (i, v)| if v > best.1 { (i, v) } else { best },
        );
    if peak.1 <= 0.0 {
        return Err(AngleFailure::NoEdges);
    }
    let coarse = peak.0 as f32 + 0.5;
    let (mut c, mut s) = (0.0, 0.0);
    for &[deg, weight] in samples.iter() {
        if error_mod90(deg as f32, coarse) <= 10.0 {
            let a = (4.0 * deg).to_radians();
            c += weight * a.cos();
            s += weight * a.sin();
        }
    }
    let coarse = fold90((s.atan2(c).to_degrees() / 4.0) as f32);
    let (deg, lines, sides_px) = refine_by_edge_lines(params, image, mask, centre, coarse, scratch)
        .unwrap_or((coarse, 0, [None; 4]));
    let len = (mask.area() as f32).sqrt() / 2.0;
    let (sin, cos) = deg.to_radians().sin_cos();
    Ok(EdgeAngle {
        deg,
        edge: [centre, [centre[0] + len * cos, centre[1] + len * sin]],
        lines: Some(lines),
        sides_px,
    })
}

/// A side's edge points must have a gradient within this angle of the
/// side's normal, degrees.
const SIDE_GATE_DEG: f64 = 20.0;
/// A side needs this many edge points for a line.
const MIN_SIDE_POINTS: usize = 8;
/// Edge points farther than this from their side's first line are dropped
/// before the second fit, px.
const LINE_INLIER_PX: f64 = 0.75;
/// Sides whose lines differ by more than this (mod 90) do not agree,
/// degrees.
const SIDE_AGREE_DEG: f32 = 2.0;

/// Refine `coarse` (degrees, [0, 90)) by fitting a line to each side of the
/// face. Search: every pixel within `band_px + 2` of the mask outline. Each
/// is given to the side whose outward normal (`coarse + k 90` degrees)
/// points most nearly from the mask centroid to it, and kept if its
/// gradient lies within [`SIDE_GATE_DEG`] of that normal (either sign, so
/// a face darker than its surroundings works too) and its gradient
/// magnitude is a maximum along the normal (non-maximum suppression); a
/// parabola through the three magnitudes puts the point to a fraction of a
/// pixel. Each side with at least [`MIN_SIDE_POINTS`] points gets a
/// magnitude-weighted total-least-squares line, refitted once without the
/// points farther than [`LINE_INLIER_PX`] from it. Of the sides' line
/// angles, those within [`SIDE_AGREE_DEG`] of the one with the most
/// support are combined by the weighted circular mean over `4 theta`, each
/// side weighted by its inliers' total magnitude. Returns the angle, the
/// number of sides combined and, for each of them, how far its line lies
/// from `centre` ([`EdgeAngle::sides_px`]); `None` when no side has enough
/// points.
pub fn refine_by_edge_lines(
    params: &AngleParams,
    image: GrayView<'_>,
    mask: &Mask,
    centre: [f32; 2],
    coarse: f32,
    scratch: &mut AngleScratch,
) -> Option<(f32, u8, [Option<f32>; 4])> {
    let (w, h) = (image.width() as i64, image.height() as i64);
    let r = i64::from(params.band_px.max(1)) + 2;
    scratch.raster.fill(mask);
    let raster = &scratch.raster;
    let inside = |x: i64, y: i64| raster.contains(x, y);
    let px = |x: i64, y: i64| f64::from(image.data()[(y * w + x) as usize]);
    let grad = |x: i64, y: i64| -> [f64; 2] {
        if x < 1 || y < 1 || x >= w - 1 || y >= h - 1 {
            return [0.0; 2];
        }
        [
            3.0 * (px(x + 1, y - 1) - px(x - 1, y - 1))
                + 10.0 * (px(x + 1, y) - px(x - 1, y))
                + 3.0 * (px(x + 1, y + 1) - px(x - 1, y + 1)),
            3.0 * (px(x - 1, y + 1) - px(x - 1, y - 1))
                + 10.0 * (px(x, y + 1) - px(x, y - 1))
                + 3.0 * (px(x + 1, y + 1) - px(x + 1, y - 1)),
        ]
    };
    let norm = |g: [f64; 2]| g[0].hypot(g[1]);
    let normals: [[f64; 2]; 4] = std::array::from_fn(|k| {
        let a = (f64::from(coarse) + 90.0 * k as f64).to_radians();
        [a.cos(), a.sin()]
    });
    let gate = SIDE_GATE_DEG.to_radians().cos();
    let [cu, cv] = centre.map(f64::from);
    let bb = mask.bbox();
    let points = &mut scratch.edge_points;
    points.clear();
    for y in (i64::from(bb.y0) - r).max(1)..(i64::from(bb.y1) + r).min(h - 1) {
        for x in (i64::from(bb.x0) - r).max(1)..(i64::from(bb.x1) + r).min(w - 1) {
            let here = inside(x, y);
            let near_outline = [(-r, 0), (r, 0), (0, -r), (0, r)]
                .iter()
                .any(|&(dx, dy)| inside(x + dx, y + dy) != here);
            if !near_outline {
                continue;
            }
            let (ox, oy) = (x as f64 - cu, y as f64 - cv);
            let side = (0..4)
                .max_by(|&a, &b| {
                    let da = ox * normals[a][0] + oy * normals[a][1];
                    let db = ox * normals[b][0] + oy * normals[b][1];
                    da.total_cmp(&db)
                })
                .expect("four sides");
            let n = normals[side];
            let g = grad(x, y);
            let m = norm(g);
            if m == 0.0 || (g[0] * n[0] + g[1] * n[1]).abs() < gate * m {
                continue;
            }
            // Magnitudes one step either way along the normal (nearest
            // pixel), for the suppression and the sub-pixel peak.
            let (sx, sy) = (n[0].round() as i64, n[1].round() as i64);
            let before = norm(grad(x - sx, y - sy));
            let after = norm(grad(x + sx, y + sy));
            if m < before || m < after {
                continue;
            }
            let curve = before - 2.0 * m + after;
            let offset = if curve < 0.0 {
                (0.5 * (before - after) / curve).clamp(-0.5, 0.5)
            } else {
                0.0
            };
            // The offset is in steps (one pixel along the axis or the
            // diagonal nearest the normal).
            points.push([
                x as f64 + offset * sx as f64,
                y as f64 + offset * sy as f64,
                m,
                side as f64,
            ]);
        }
    }
    // Each side's line angle (folded) and weight.
    let mut sides = [None; 4];
    for (side, slot) in sides.iter_mut().enumerate() {
        let of_side = |p: &&[f64; 4]| p[3] == side as f64;
        let Some(line) = fit_line(points.iter().filter(of_side), None) else {
            continue;
        };
        let Some((at, dir, weight)) =
            fit_line(points.iter().filter(of_side), Some((line, LINE_INLIER_PX)))
        else {
            continue;
        };
        *slot = Some((fold90(dir[1].atan2(dir[0]).to_degrees() as f32), weight, at));
    }
    // The sides that agree with the best-supported one: a side whose line
    // follows an occluder's edge or a neighbour's is left out.
    let support = |a: f32| -> f64 {
        sides
            .iter()
            .flatten()
            .filter(|(b, _, _)| error_mod90(a, *b) <= SIDE_AGREE_DEG)
            .map(|(_, w, _)| w)
            .sum()
    };
    let (anchor, _, _) = sides
        .iter()
        .flatten()
        .copied()
        .max_by(|a, b| support(a.0).total_cmp(&support(b.0)))?;
    let agrees = |side: &Option<(f32, f64, [f64; 2])>| {
        side.filter(|(a, _, _)| error_mod90(*a, anchor) <= SIDE_AGREE_DEG)
    };
    let (mut c4, mut s4, mut lines) = (0.0, 0.0, 0);
    for (a, weight, _) in sides.iter().filter_map(agrees) {
        let a = 4.0 * f64::from(a).to_radians();
        c4 += weight * a.cos();
        s4 += weight * a.sin();
        lines += 1;
    }
    let deg = fold90((s4.atan2(c4).to_degrees() / 4.0) as f32);
    // Side s was gathered around the normal at `coarse + 90 s`; with the
    // refined angle, which may have folded past 0 or 90 (a refined 0.3
    // next to a coarse 89.8), it is the side whose normal is at `deg + 90 k`
    // nearest that.
    let turn = f64::from(fold90(deg - coarse + 45.0) - 45.0);
    let shift = ((f64::from(coarse) + turn - f64::from(deg)) / 90.0).round() as i64;
    let mut offsets = [None; 4];
    for (s, side) in sides.iter().enumerate() {
        if let Some((_, _, at)) = agrees(side) {
            let k = (s as i64 + shift).rem_euclid(4) as usize;
            let a = (f64::from(deg) + 90.0 * k as f64).to_radians();
            offsets[k] = Some(((at[0] - cu) * a.cos() + (at[1] - cv) * a.sin()) as f32);
        }
    }
    Some((deg, lines, offsets))
}

/// A fitted line: centroid, unit direction and the points' total weight.
type Line = ([f64; 2], [f64; 2], f64);

/// A weighted total-least-squares line through `points` (`[x, y, weight,
/// _]`). With `keep`, only the points within its distance of its line
/// count. `None` with fewer than [`MIN_SIDE_POINTS`] points or no
/// direction.
fn fit_line<'a>(
    points: impl Iterator<Item = &'a [f64; 4]> + Clone,
    keep: Option<(Line, f64)>,
) -> Option<Line> {
    let near = |p: &&[f64; 4]| {
        keep.is_none_or(|((c, d, _), tol)| {
            ((p[0] - c[0]) * d[1] - (p[1] - c[1]) * d[0]).abs() <= tol
        })
    };
    let pts = points.filter(near);
    let (mut n, mut sw, mut sx, mut sy) = (0usize, 0.0, 0.0, 0.0);
    for p in pts.clone() {
        n += 1;
        sw += p[2];
        sx += p[2] * p[0];
        sy += p[2] * p[1];
    }
    if n < MIN_SIDE_POINTS || sw <= 0.0 {
        return None;
    }
    let (mx, my) = (sx / sw, sy / sw);
    let (mut xx, mut xy, mut yy) = (0.0, 0.0, 0.0);
    for p in pts {
        let (dx, dy) = (p[0] - mx, p[1] - my);
        xx += p[2] * dx * dx;
        xy += p[2] * dx * dy;
        yy += p[2] * dy * dy;
    }
    // The principal axis of the weighted scatter.
    let theta = 0.5 * (2.0 * xy).atan2(xx - yy);
    let spread = xx + yy;
    (spread > 0.0).then(|| ([mx, my], [theta.cos(), theta.sin()], sw))
}

/// Convex hull of `pts` (sorted in place) into `hull` (Andrew's monotone
/// chain), without collinear points. The sort is unstable because the
/// stable one allocates, and the plan runs this every frame.
pub(crate) fn convex_hull(pts: &mut [[f64; 2]], hull: &mut Vec<[f64; 2]>) {
    pts.sort_unstable_by(|a, b| a.partial_cmp(b).expect("finite pixel coordinates"));
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let push = |hull: &mut Vec<[f64; 2]>, floor: usize, p: [f64; 2]| {
        while hull.len() >= floor + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
        {
            hull.pop();
        }
        hull.push(p);
    };
    hull.clear();
    for &p in pts.iter() {
        push(hull, 0, p);
    }
    // The upper chain may not pop into the lower one.
    let floor = hull.len() - 1;
    for &p in pts.iter().rev().skip(1) {
        push(hull, floor, p);
    }
    hull.pop();
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::vision::corners::{assign_to_instances, GrayView, Harris, HarrisParams};
    use crate::vision::instance::{BBox, CubeClass, Instance};

    /// A rendered test scene: grey image with bright squares on a dark
    /// background (4 x 4 supersampled edges) and their instances (pixel
    /// centre inside the square).
    pub(crate) struct Synthetic {
        pub width: usize,
        pub height: usize,
        pub image: Vec<u8>,
        pub instances: Vec<Instance>,
    }

    /// Deterministic pseudo-random value in [-0.5, 0.5) for pixel `(x, y)`.
    fn jitter(x: usize, y: usize, salt: u32) -> f32 {
        let h = (x as u32).wrapping_mul(0x9E37_79B1) ^ (y as u32).wrapping_mul(0x85EB_CA77) ^ salt;
        let h = (h ^ (h >> 15)).wrapping_mul(0x2C1B_3C6D);
        (h >> 8) as f32 / (1u32 << 24) as f32 - 0.5
    }

    /// `squares`: (centre u, centre v, side px, angle deg from +u to +v).
    pub(crate) fn render(
        width: usize,
        height: usize,
        squares: &[(f32, f32, f32, f32)],
    ) -> Synthetic {
        render_with(width, height, squares, Look::default())
    }

    /// Imperfections of a rendered scene.
    #[derive(Clone, Copy, Default)]
    pub(crate) struct Look {
        /// Uniform grey noise, levels peak to peak.
        pub grey: f32,
        /// The mask outline moves in or out by up to `outline / 2` px per
        /// pixel (an imperfect segmentation).
        pub outline: f32,
        /// One corner chipped off, legs of this fraction of the side, in
        /// the image and the mask (a defect the twin also renders).
        pub chip: f32,
    }

    pub(crate) fn render_with(
        width: usize,
        height: usize,
        squares: &[(f32, f32, f32, f32)],
        look: Look,
    ) -> Synthetic {
        let Look {
            grey,
            outline,
            chip,
        } = look;
        let inside = |&(cu, cv, side, deg): &(f32, f32, f32, f32), x: f32, y: f32, grow: f32| {
            let (s, c) = deg.to_radians().sin_cos();
            let (dx, dy) = (x - cu, y - cv);
            let (a, b) = (dx * c + dy * s, -dx * s + dy * c);
            let half = side / 2.0 + grow;
            a.abs() <= half && b.abs() <= half && a + b <= 2.0 * half - chip * side
        };
        let mut image = vec![0u8; width * height];
        for y in 0..height {
            for x in 0..width {
                let mut cover = 0.0;
                for sy in 0..4 {
                    for sx in 0..4 {
                        let (px, py) = (
                            x as f32 - 0.375 + 0.25 * sx as f32,
                            y as f32 - 0.375 + 0.25 * sy as f32,
                        );
                        if squares.iter().any(|q| inside(q, px, py, 0.0)) {
                            cover += 1.0 / 16.0;
                        }
                    }
                }
                let noise = grey * jitter(x, y, 1);
                image[y * width + x] = (40.0 + 160.0 * cover + noise).clamp(0.0, 255.0) as u8;
            }
        }
        let bbox = BBox {
            x0: 0,
            y0: 0,
            x1: width as u32,
            y1: height as u32,
        };
        let instances = squares
            .iter()
            .enumerate()
            .map(|(i, q)| {
                let mask = Mask::from_fn(bbox, |x, y| {
                    let grow = outline * jitter(x as usize, y as usize, 2);
                    inside(q, x as f32, y as f32, grow)
                });
                Instance {
                    id: i as u32,
                    class: CubeClass::Edge10,
                    score: 1.0,
                    bbox: mask.bbox(),
                    mask,
                }
            })
            .collect();
        Synthetic {
            width,
            height,
            image,
            instances,
        }
    }

    /// The estimators on one square: `[reference, min-area, edge histogram]`
    /// errors mod 90, `None` where the estimator failed.
    fn errors(side: f32, deg: f32, look: Look) -> [Option<f32>; 3] {
        let n = (side * 2.0) as usize;
        let c = n as f32 / 2.0 - 0.3;
        let scene = render_with(n, n, &[(c, c + 0.2, side, deg)], look);
        let mut harris = Harris::new(HarrisParams::default()).unwrap();
        let image = GrayView::new(scene.width, scene.height, &scene.image).unwrap();
        harris.response(image);
        let mut cands = Vec::new();
        harris.candidates(&mut cands);
        let mut per = Vec::new();
        assign_to_instances(&cands, &scene.instances, &mut per);
        let mut scratch = AngleScratch::default();
        let params = AngleParams::default();
        let reference = reference_angle(&params, &per[0], &mut scratch).ok();
        let mask = &scene.instances[0].mask;
        let min_area = min_area_rect_angle(mask, &mut scratch).ok();
        let edges = edge_histogram_angle(&params, image, mask, &mut scratch).ok();
        let err = |a: Option<EdgeAngle>| a.map(|a| error_mod90(a.deg, deg));
        [err(reference), err(min_area), err(edges)]
    }

    #[test]
    fn the_raster_agrees_with_the_mask_around_it() {
        // A ring with a notch (several runs per row), touching column 0.
        let mask = Mask::from_fn(
            BBox {
                x0: 0,
                y0: 3,
                x1: 23,
                y1: 19,
            },
            |x, y| {
                let r2 = (x as i32 - 11).pow(2) + (y as i32 - 11).pow(2);
                (16..=121).contains(&r2) && !(x > 15 && y < 9)
            },
        );
        let mut raster = MaskRaster::default();
        raster.fill(&mask);
        for y in -4..26i64 {
            for x in -4..30i64 {
                let want = x >= 0 && y >= 0 && mask.contains(x as u32, y as u32);
                assert_eq!(raster.contains(x, y), want, "pixel ({x}, {y})");
            }
        }
    }

    #[test]
    fn folding_and_modular_error() {
        assert_eq!(fold90(-10.0), 80.0);
        assert_eq!(fold90(90.0), 0.0);
        assert_eq!(fold90(185.0), 5.0);
        assert_eq!(error_mod90(1.0, 89.0), 2.0);
        assert_eq!(error_mod90(44.0, 0.0), 44.0);
    }

    #[test]
    fn min_area_rect_of_an_axis_aligned_block() {
        let bbox = BBox {
            x0: 10,
            y0: 20,
            x1: 30,
            y1: 25,
        };
        let mut scratch = AngleScratch::default();
        let a = min_area_rect_angle(&Mask::from_fn(bbox, |_, _| true), &mut scratch).unwrap();
        assert_eq!(a.deg, 0.0);
        let empty = Mask::new();
        assert_eq!(
            min_area_rect_angle(&empty, &mut scratch),
            Err(AngleFailure::EmptyMask)
        );
    }

    #[test]
    fn reference_rule_needs_two_corners() {
        let c = |x, y| Corner {
            x,
            y,
            response: 1.0,
        };
        let mut scratch = AngleScratch::default();
        let params = AngleParams::default();
        // One corner of three adjacent pixels.
        let one = [c(10, 10), c(11, 10), c(11, 11)];
        assert_eq!(
            reference_angle(&params, &one, &mut scratch),
            Err(AngleFailure::TooFewCorners { corners: 1 })
        );
        // Four corners of a square rotated by atan(1/3) = 18.43 degrees.
        let sq = [c(10, 0), c(40, 10), c(30, 40), c(0, 30)];
        for points in [&sq[..], &sq[..3]] {
            let a = reference_angle(&params, points, &mut scratch).unwrap();
            assert!((a.deg - 18.435).abs() < 1e-3, "{}", a.deg);
        }
    }

    /// Prints the estimator comparison for notes/plan.md:
    /// `cargo test --workspace angle_error_table -- --nocapture`.
    /// "noisy": grey noise of 24 levels peak to peak on the image and the
    /// mask outline jittered by up to 0.75 px; "chipped": noisy, and one
    /// corner cut off with legs of a quarter side.
    #[test]
    fn angle_error_table() {
        println!("side px | scene   | estimator | mean err deg | max err deg | failures (of 90)");
        let noisy = Look {
            grey: 24.0,
            outline: 1.5,
            chip: 0.0,
        };
        let chipped = Look {
            chip: 0.25,
            ..noisy
        };
        for (scene, look) in [
            ("clean  ", Look::default()),
            ("noisy  ", noisy),
            ("chipped", chipped),
        ] {
            for side in [24.0f32, 48.0] {
                let runs: Vec<[Option<f32>; 3]> = (0..90)
                    .map(|i| errors(side, i as f32 + 0.37, look))
                    .collect();
                for (k, name) in ["reference", "min-area", "edge-hist"].iter().enumerate() {
                    let ok: Vec<f32> = runs.iter().filter_map(|r| r[k]).collect();
                    let mean = ok.iter().sum::<f32>() / ok.len().max(1) as f32;
                    let max = ok.iter().copied().fold(0.0, f32::max);
                    let fails = runs.len() - ok.len();
                    println!("{side:7} | {scene} | {name:9} | {mean:12.2} | {max:11.2} | {fails}");
                    if k == 2 {
                        assert_eq!(fails, 0, "{name} failed at side {side}");
                        assert!(max < 3.0, "{name} max error {max} at side {side}");
                    }
                }
            }
        }
    }

    /// Each side's line lies half a side out from the square's centre; seen
    /// from a point 3 px right of and 2 px above the centre, side k (outward
    /// normal at the angle + 90 k degrees) lies that point's offset along
    /// the normal nearer. At 89.8 degrees from a coarse 0.1 the refined
    /// angle folds past 90, and the sides must be renumbered with it.
    #[test]
    fn side_lines_are_numbered_from_the_refined_angle() {
        for (deg, coarse) in [(30.0f32, 31.0f32), (89.8, 0.1), (0.2, 89.9)] {
            let (c, side) = (100.0, 40.0);
            let scene = render(200, 200, &[(c, c, side, deg)]);
            let image = GrayView::new(scene.width, scene.height, &scene.image).unwrap();
            let mask = &scene.instances[0].mask;
            let from = [c + 3.0, c - 2.0];
            let params = AngleParams::default();
            let mut scratch = AngleScratch::default();
            let (got, lines, sides) =
                refine_by_edge_lines(&params, image, mask, from, coarse, &mut scratch).unwrap();
            assert!(error_mod90(got, deg) < 0.5, "{got} for {deg}");
            assert_eq!(lines, 4);
            for (k, offset) in sides.iter().enumerate() {
                let (s, co) = (got + 90.0 * k as f32).to_radians().sin_cos();
                let want = side / 2.0 - (3.0 * co - 2.0 * s);
                let offset = offset.unwrap();
                assert!(
                    (offset - want).abs() < 0.3,
                    "{deg}: side {k} at {offset}, not {want}"
                );
            }
        }
    }
}
