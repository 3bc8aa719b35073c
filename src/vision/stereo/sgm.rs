//! Semi-global matching of one horizontal band of rows, in fixed point.
//!
//! Costs are census Hamming distances in u16 (padding lanes get
//! [`PAD_COST`] more), path costs are u16:
//! `L(p, d) = C(p, d) + min(L(p-r, d), L(p-r, d±1) + P1, min_k L(p-r, k) + P2) - min_k L(p-r, k)`.
//!
//! Two passes over the band:
//! - downwards: the paths from the row above (vertical, plus both
//!   diagonals with 8 paths), each stored in one byte per cost into the
//!   volume `down`. A path cost is at most `C + P2 <= 62 + 193 = 255`, so the
//!   bytes hold the real disparities exactly (padding lanes saturate, still
//!   far above any real sum); half the memory traffic of a u16 volume.
//! - upwards, two rows at a time: per row, the stored paths, the paths from
//!   the row below and both horizontal paths are summed into a row buffer
//!   (the horizontal paths of both rows run interleaved); each row is then
//!   complete, and winner-take-all, uniqueness, subpixel and the left-right
//!   check run on it at once.

use super::census;
use super::simd::Lanes;
use super::{Band, Roi, StereoParams};
use crate::vision::fuse::INVALID_DISPARITY;

/// Added to the Hamming distance of the padding lanes above the band: high
/// enough never to win, low enough that eight paths of it still fit a u16.
pub const PAD_COST: u16 = 1024;

/// Largest P2 whose path costs (`C + P2`) still fit the byte volume.
pub const MAX_P2: u16 = 255 - census::BITS;

/// How many disparities the band has, rounded up to whole vectors.
pub fn padded(count: usize) -> usize {
    count.div_ceil(super::simd::MAX_LANES) * super::simd::MAX_LANES
}

/// Image geometry and band shared by every worker.
#[derive(Clone, Copy, Debug)]
pub struct Geometry {
    pub width: usize,
    pub height: usize,
    pub roi: Roi,
    pub band: Band,
}

impl Geometry {
    fn count(&self) -> usize {
        usize::from(self.band.dmax - self.band.dmin)
    }
    fn padded(&self) -> usize {
        padded(self.count())
    }
    fn roi_width(&self) -> usize {
        self.roi.x1 - self.roi.x0
    }
}

/// The buffers of one worker, sized once for its band of rows.
pub struct Workspace {
    rows: usize,
    census_left: Vec<u64>,
    /// Per row, four planes of 16 bits of the right codes, each row reversed
    /// (see [`cost_row`]) and followed by `dp` zeros.
    census_right_rev: Vec<u16>,
    census_tmp: Vec<u64>,
    planes: Vec<u8>,
    /// [`PAD_COST`] on the padding lanes of a disparity vector, else 0.
    pad: Vec<u16>,
    cost: Vec<u16>,
    /// Rows x vertical directions x ROI width x padded band: the downward paths.
    down: Vec<u8>,
    total: Vec<u16>,
    horizontal: Vec<u16>,
    vertical_prev: Vec<u16>,
    vertical_cur: Vec<u16>,
    vertical_prev_min: Vec<u16>,
    vertical_cur_min: Vec<u16>,
    right_disp: Vec<i32>,
    right_cost: Vec<u16>,
}

/// Row directions of the vertical paths: the column offset of the
/// predecessor in the previous row.
fn vertical_dirs(paths: super::Paths) -> &'static [isize] {
    match paths {
        super::Paths::Four => &[0],
        super::Paths::Eight => &[-1, 0, 1],
    }
}

impl Workspace {
    /// Buffers for up to `rows` rows (band plus overlap).
    pub fn new(geometry: &Geometry, rows: usize, paths: super::Paths) -> Workspace {
        let (w, dp, rw) = (geometry.width, geometry.padded(), geometry.roi_width());
        let dirs = vertical_dirs(paths).len();
        let d = geometry.count();
        Workspace {
            rows,
            census_left: vec![0; rows * w],
            census_right_rev: vec![0; rows * PLANES * (w + dp)],
            census_tmp: vec![0; w],
            planes: vec![0; 8 * w],
            pad: (0..dp).map(|k| if k < d { 0 } else { PAD_COST }).collect(),
            cost: vec![0; GROUP * rw * dp],
            down: vec![0; rows * dirs * rw * dp],
            total: vec![0; GROUP * rw * dp],
            horizontal: vec![0; 2 * GROUP * dp],
            vertical_prev: guarded_slots(dirs * (rw + 2), dp),
            vertical_cur: guarded_slots(dirs * (rw + 2), dp),
            vertical_prev_min: vec![0; dirs * (rw + 2)],
            vertical_cur_min: vec![0; dirs * (rw + 2)],
            right_disp: vec![0; w],
            right_cost: vec![0; w],
        }
    }
}

/// u16::MAX elements before every vertical-path slot (and after the last):
/// the d - 1 and d + 1 neighbours are then plain unaligned loads.
const GUARD: usize = super::simd::MAX_LANES;

/// `slots` zeroed vectors of `dp` costs, each after a guard.
fn guarded_slots(slots: usize, dp: usize) -> Vec<u16> {
    let mut v = vec![0; slots * (dp + GUARD) + GUARD];
    reset_guarded(&mut v, dp);
    v
}

/// Zero every slot (a path starts at the edge), keep the guards.
fn reset_guarded(v: &mut [u16], dp: usize) {
    for chunk in v.chunks_mut(dp + GUARD) {
        let (guard, data) = chunk.split_at_mut(GUARD.min(chunk.len()));
        guard.fill(u16::MAX);
        data.fill(0);
    }
}

/// One path step for one pixel: reads the predecessor's costs `prev`
/// (whose minimum is `prev_min`), writes this pixel's into `cur` (may be
/// `prev`: every vector is read before it is overwritten) and hands each
/// vector of them, with its offset, to `emit`. Returns their minimum.
///
/// # Safety
/// All pointers valid for `dp` elements, `dp` a multiple of `L::N`; with
/// `guarded`, `prev[-1]` and `prev[dp]` are readable and u16::MAX (this
/// reads the neighbours from memory instead of shuffling; not for `cur ==
/// prev`, where the loads would wait on the stores just made).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn step<L: Lanes>(
    cost: *const u16,
    prev: *const u16,
    prev_min: u16,
    cur: *mut u16,
    guarded: bool,
    mut emit: impl FnMut(usize, L::V),
    dp: usize,
    p1: u16,
    p2: u16,
) -> u16 {
    let n = dp / L::N;
    let pm = L::splat(prev_min);
    let cap = L::splat(prev_min.saturating_add(p2));
    let p1 = L::splat(p1);
    let sentinel = L::splat(u16::MAX);
    let mut new_min = sentinel;
    let mut before = sentinel;
    // SAFETY: every offset below is < dp, the caller's bound.
    unsafe {
        let mut here = L::load(prev);
        for k in 0..n {
            let after = if k + 1 < n {
                L::load(prev.add((k + 1) * L::N))
            } else {
                sentinel
            };
            let neighbours = if guarded {
                let at = prev.add(k * L::N);
                L::min(L::load(at.sub(1)), L::load(at.add(1)))
            } else {
                L::min(L::shift_up(before, here), L::shift_down(here, after))
            };
            // Every term is >= prev_min, so the subtraction cannot wrap.
            let best = L::min(L::min(here, L::adds(neighbours, p1)), cap);
            let value = L::add(L::load(cost.add(k * L::N)), L::sub(best, pm));
            L::store(cur.add(k * L::N), value);
            emit(k * L::N, value);
            new_min = L::min(new_min, value);
            before = here;
            here = after;
        }
    }
    L::hmin(new_min)
}

/// `emit` for [`step`]: add the vector to `dp` u16 at `sum`.
///
/// # Safety
/// `sum` valid for the offsets `step` hands out.
#[inline(always)]
unsafe fn add_into<L: Lanes>(sum: *mut u16) -> impl FnMut(usize, L::V) {
    // SAFETY: the caller's contract.
    move |o, v| unsafe { L::store(sum.add(o), L::add(L::load(sum.add(o)), v)) }
}

/// The census codes are split into this many planes of 16 bits.
const PLANES: usize = 4;

/// Matching costs of band row `r` for every ROI pixel into row `slot` of
/// `cost`; the padding lanes get [`PAD_COST`] on top of their Hamming
/// distance.
#[inline(always)]
unsafe fn cost_row<L: Lanes>(g: &Geometry, ws: &mut Workspace, r: usize, slot: usize) {
    let (w, dp, d) = (g.width, g.padded(), g.count());
    let stride = w + dp;
    let left = &ws.census_left[r * w..(r + 1) * w];
    let right = &ws.census_right_rev[r * PLANES * stride..(r + 1) * PLANES * stride];
    let pad = ws.pad.as_ptr();
    let cost = &mut ws.cost[slot * g.roi_width() * dp..(slot + 1) * g.roi_width() * dp];
    for (i, x) in (g.roi.x0..g.roi.x1).enumerate() {
        // Reversed right row: right code of x - dmin - k sits at
        // w - 1 - x + dmin + k, so the band is one contiguous run.
        let start = w - 1 - x + usize::from(g.band.dmin);
        let out = cost[i * dp..(i + 1) * dp].as_mut_ptr();
        let code = left[x];
        let planes = [0, 1, 2, 3].map(|b| L::splat((code >> (16 * b)) as u16));
        for k in (0..dp / L::N).map(|k| k * L::N) {
            debug_assert!((PLANES - 1) * stride + start + k + L::N <= right.len());
            // SAFETY: start + dp <= stride (the ROI keeps x >= dmax - 1), so
            // every plane read stays in this row; out and pad hold dp.
            unsafe {
                let h = L::hamming(&planes, right.as_ptr().add(start + k), stride);
                let h = if k + L::N > d {
                    L::adds(h, L::load(pad.add(k)))
                } else {
                    h
                };
                L::store(out.add(k), h);
            }
        }
    }
}

/// Census codes of band rows `[y_start, y_end)` of both images.
fn census_rows(
    g: &Geometry,
    ws: &mut Workspace,
    left: &[u8],
    right: &[u8],
    y_start: usize,
    y_end: usize,
) {
    let (w, h, dp) = (g.width, g.height, g.padded());
    let stride = w + dp;
    for (r, y) in (y_start..y_end).enumerate() {
        census::census_row(
            left,
            w,
            h,
            y,
            &mut ws.planes,
            &mut ws.census_left[r * w..(r + 1) * w],
        );
        census::census_row(right, w, h, y, &mut ws.planes, &mut ws.census_tmp);
        let rev = &mut ws.census_right_rev[r * PLANES * stride..(r + 1) * PLANES * stride];
        for (b, plane) in rev.chunks_exact_mut(stride).enumerate() {
            for (dst, src) in plane.iter_mut().zip(ws.census_tmp.iter().rev()) {
                *dst = (src >> (16 * b)) as u16;
            }
            plane[w..].fill(0);
        }
    }
}

/// Match rows `[y_start, y_end)` (the band with its overlap) and write the
/// disparities of rows `[out_start, out_end)` into `out` (those rows of the
/// full-width output image, 1/16 px).
///
/// # Safety
/// The CPU supports the instructions of `L`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub unsafe fn match_band<L: Lanes>(
    g: &Geometry,
    params: &StereoParams,
    ws: &mut Workspace,
    left: &[u8],
    right: &[u8],
    y_start: usize,
    y_end: usize,
    out_start: usize,
    out: &mut [u16],
) {
    let rows = y_end - y_start;
    assert!(
        rows <= ws.rows,
        "band of {rows} rows exceeds its workspace of {}",
        ws.rows
    );
    let (dp, rw) = (g.padded(), g.roi_width());
    let (p1, p2) = (params.p1, params.p2);
    let dirs = vertical_dirs(params.paths);
    census_rows(g, ws, left, right, y_start, y_end);
    let plane = rw * dp;
    let row_bytes = dirs.len() * plane;

    // Downwards: the paths from the row above, stored per direction.
    reset_guarded(&mut ws.vertical_prev, dp);
    ws.vertical_prev_min.fill(0);
    for r in 0..rows {
        // SAFETY: the CPU supports L (the caller's contract).
        unsafe { cost_row::<L>(g, ws, r, 0) };
        for (k, &dx) in dirs.iter().enumerate() {
            let down = ws.down[r * row_bytes + k * plane..][..plane].as_mut_ptr();
            vertical_path::<L>(ws, 0, k, dx, rw, dp, p1, p2, |i, o, v| {
                // SAFETY: i < rw and o < dp: inside this direction's plane.
                unsafe { L::store_u8(down.add(i * dp + o), v) }
            });
        }
        swap_vertical(ws);
    }

    // Upwards, GROUP rows at a time: per row, the stored paths plus the
    // paths from the row below, summed into that row's buffer; then both
    // horizontal paths of every row of the group (2 * GROUP independent
    // dependency chains), then the decisions.
    reset_guarded(&mut ws.vertical_prev, dp);
    ws.vertical_prev_min.fill(0);
    let mut top = rows;
    while top > 0 {
        let group = top.min(GROUP);
        for q in 0..group {
            let r = top - 1 - q;
            // SAFETY: as above.
            unsafe { cost_row::<L>(g, ws, r, q) };
            let down = &ws.down[r * row_bytes..(r + 1) * row_bytes];
            let total = ws.total[q * plane..(q + 1) * plane].as_mut_ptr();
            for j in (0..plane).step_by(L::N) {
                let mut acc = L::splat(0);
                for k in 0..dirs.len() {
                    // SAFETY: k * plane + j + N <= row_bytes; total holds plane u16.
                    acc = L::add(acc, unsafe { L::load_u8(down.as_ptr().add(k * plane + j)) });
                }
                // SAFETY: as above.
                unsafe { L::store(total.add(j), acc) };
            }
            for (k, &dx) in dirs.iter().enumerate() {
                // Going up, a diagonal that came down-right returns up-left.
                vertical_path::<L>(ws, q, k, -dx, rw, dp, p1, p2, |i, o, v| {
                    // SAFETY: i < rw, o < dp: inside the row buffer.
                    unsafe { add_into::<L>(total.add(i * dp))(o, v) }
                });
            }
            swap_vertical(ws);
        }
        if group == GROUP {
            horizontal::<L, GROUP>(ws, rw, dp, p1, p2);
        } else {
            horizontal::<L, 1>(ws, rw, dp, p1, p2);
        }
        for q in 0..group {
            let y = y_start + top - 1 - q;
            if y >= out_start && y - out_start < out.len() / g.width {
                let row = &mut out[(y - out_start) * g.width..(y - out_start + 1) * g.width];
                decide_row::<L>(g, params, ws, q, row);
            }
        }
        top -= group;
    }
}

/// Rows whose horizontal paths run together (see [`horizontal`]).
const GROUP: usize = 2;

/// Both horizontal paths (left to right and right to left, interleaved) of
/// the first `G` rows of the cost and sum buffers, added into the sums:
/// `2 * G` independent dependency chains per column step, so that one
/// chain's reduction (`hmin`, then the broadcast) overlaps the others.
#[inline(always)]
fn horizontal<L: Lanes, const G: usize>(
    ws: &mut Workspace,
    rw: usize,
    dp: usize,
    p1: u16,
    p2: u16,
) {
    let plane = rw * dp;
    ws.horizontal.fill(0);
    let h = ws.horizontal.as_mut_ptr();
    let (cost, total) = (ws.cost.as_ptr(), ws.total.as_mut_ptr());
    let mut mins = [[0u16; 2]; G];
    for j in 0..rw {
        let at = [j * dp, (rw - 1 - j) * dp];
        for (q, min) in mins.iter_mut().enumerate() {
            for (c, m) in min.iter_mut().enumerate() {
                let o = q * plane + at[c];
                // SAFETY: o + dp <= G * plane: cost and total hold GROUP
                // rows of rw vectors of dp; horizontal holds 2 * GROUP.
                unsafe {
                    let hp = h.add((2 * q + c) * dp);
                    *m = step::<L>(
                        cost.add(o),
                        hp,
                        *m,
                        hp,
                        false,
                        add_into::<L>(total.add(o)),
                        dp,
                        p1,
                        p2,
                    );
                }
            }
        }
    }
}

/// One path arriving from the previous row (above when going down, below
/// when going up), direction slot `k` with column offset `dx`: steps every
/// ROI pixel of cost row `cost_slot` and hands `emit` the pixel index, the
/// offset in its vector and the costs.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn vertical_path<L: Lanes>(
    ws: &mut Workspace,
    cost_slot: usize,
    k: usize,
    dx: isize,
    rw: usize,
    dp: usize,
    p1: u16,
    p2: u16,
    mut emit: impl FnMut(usize, usize, L::V),
) {
    let slot = dp + GUARD;
    // Direction k's slots, each after its guard, plus the guard that follows.
    let span = k * (rw + 2) * slot..(k + 1) * (rw + 2) * slot + GUARD;
    let prev = &ws.vertical_prev[span.clone()];
    let prev_min = &ws.vertical_prev_min[k * (rw + 2)..(k + 1) * (rw + 2)];
    let cur = &mut ws.vertical_cur[span];
    let cur_min = &mut ws.vertical_cur_min[k * (rw + 2)..(k + 1) * (rw + 2)];
    let cost = &ws.cost[cost_slot * rw * dp..(cost_slot + 1) * rw * dp];
    for i in 0..rw {
        // Slot 0 and slot rw + 1 stay zero: a path starting at the edge.
        let from = (i as isize + 1 + dx) as usize;
        // SAFETY: from and i + 1 are < rw + 2 guarded slots; the cost row
        // holds rw vectors of dp.
        cur_min[i + 1] = unsafe {
            step::<L>(
                cost.as_ptr().add(i * dp),
                prev.as_ptr().add(from * slot + GUARD),
                prev_min[from],
                cur.as_mut_ptr().add((i + 1) * slot + GUARD),
                true,
                |o, v| emit(i, o, v),
                dp,
                p1,
                p2,
            )
        };
    }
}

/// The current row of vertical paths becomes the previous one.
fn swap_vertical(ws: &mut Workspace) {
    std::mem::swap(&mut ws.vertical_prev, &mut ws.vertical_cur);
    std::mem::swap(&mut ws.vertical_prev_min, &mut ws.vertical_cur_min);
}

/// Lane indices 0, 1, 2, ...
static IOTA: [u16; super::simd::MAX_LANES] = {
    let mut t = [0; super::simd::MAX_LANES];
    let mut i = 0;
    while i < t.len() {
        t[i] = i as u16;
        i += 1;
    }
    t
};

/// Winner-take-all with uniqueness and subpixel refinement on the complete
/// sums of one row (row `slot` of `total`), then the left-right check (as OpenCV's SGBM does
/// it: the right disparity of a column is the best left match landing on
/// it). Writes one full-width image row.
#[inline(always)]
fn decide_row<L: Lanes>(
    g: &Geometry,
    params: &StereoParams,
    ws: &mut Workspace,
    slot: usize,
    row: &mut [u16],
) {
    let (dp, rw, d) = (g.padded(), g.roi_width(), g.count());
    let dmin = i32::from(g.band.dmin);
    let sum = &ws.total[slot * rw * dp..(slot + 1) * rw * dp];
    row.fill(INVALID_DISPARITY);
    ws.right_disp.fill(-1);
    ws.right_cost.fill(u16::MAX);
    let uniqueness = u32::from(params.uniqueness_percent);
    for i in 0..rw {
        let s = &sum[i * dp..(i + 1) * dp];
        let mut vmin = L::splat(u16::MAX);
        for k in (0..dp / L::N).map(|k| k * L::N) {
            // SAFETY: k + N <= dp = s.len().
            vmin = L::min(vmin, unsafe { L::load(s.as_ptr().add(k)) });
        }
        let min_cost = L::hmin(vmin);
        // The first lane holding the minimum, without a data-dependent
        // branch: later vectors first, so the lowest index stays.
        let mut best = 0;
        for k in (0..dp / L::N).rev().map(|k| k * L::N) {
            // SAFETY: as above.
            let lane = L::first_eq(unsafe { L::load(s.as_ptr().add(k)) }, min_cost);
            best = if lane < L::N { k + lane } else { best };
        }
        let unique = uniqueness == 0 || {
            // The smallest cost at least two disparities away from the best:
            // lanes k + i with lo <= k + i <= hi become u16::MAX (the offset
            // wraps below lo and stays above hi - lo).
            let (lo, hi) = (best.saturating_sub(1), best + 1);
            let (lo_v, span) = (L::splat(lo as u16), L::splat((hi - lo) as u16));
            // SAFETY: IOTA holds MAX_LANES >= N elements.
            let index = unsafe { L::load(IOTA.as_ptr()) };
            let mut vsecond = L::splat(u16::MAX);
            for k in (0..dp / L::N).map(|k| k * L::N) {
                // SAFETY: k + N <= dp = s.len().
                let v = unsafe { L::load(s.as_ptr().add(k)) };
                let off = L::sub(L::add(index, L::splat(k as u16)), lo_v);
                vsecond = L::min(vsecond, L::or(v, L::le(off, span)));
            }
            let second = u32::from(L::hmin(vsecond));
            second * (100 - uniqueness) >= u32::from(min_cost) * 100
        };
        let x = g.roi.x0 + i;
        let xr = x - (usize::from(g.band.dmin) + best);
        let take = unique && ws.right_cost[xr] > min_cost;
        ws.right_cost[xr] = if take { min_cost } else { ws.right_cost[xr] };
        ws.right_disp[xr] = if take {
            dmin + best as i32
        } else {
            ws.right_disp[xr]
        };
        // Parabola through the neighbours, where both are real disparities.
        let (sp, sn, sc) = (
            i32::from(s[best.saturating_sub(1)]),
            i32::from(s[(best + 1).min(dp - 1)]),
            i32::from(min_cost),
        );
        let denom2 = (sp + sn - 2 * sc).max(1);
        let offset = ((sp - sn) * 16 + denom2) / (denom2 * 2);
        let inner = best > 0 && best + 1 < d;
        let d16 = (dmin + best as i32) * 16 + if inner { offset } else { 0 };
        row[x] = if unique {
            d16 as u16
        } else {
            INVALID_DISPARITY
        };
    }
    if let Some(max_diff) = params.lr_max_diff {
        let max_diff = i32::from(max_diff);
        let width = g.width as i32;
        let right = &ws.right_disp;
        let consistent = |xr: i32, d: i32| {
            !(0..width).contains(&xr)
                || right[xr as usize] < dmin
                || (right[xr as usize] - d).abs() <= max_diff
        };
        for (x, d) in row.iter_mut().enumerate().take(g.roi.x1).skip(g.roi.x0) {
            if *d == INVALID_DISPARITY {
                continue;
            }
            let (lo, hi) = (i32::from(*d) >> 4, (i32::from(*d) + 15) >> 4);
            if !consistent(x as i32 - lo, lo) && !consistent(x as i32 - hi, hi) {
                *d = INVALID_DISPARITY;
            }
        }
    }
}
