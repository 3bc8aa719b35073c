//! Semi-global matching of one horizontal band of rows, in fixed point.
//!
//! Costs are census Hamming distances in u16 (padding lanes get
//! [`PAD_COST`] more), path costs are u16:
//! `L(p, d) = C(p, d) + min(L(p-r, d), L(p-r, d±1) + P1, min_k L(p-r, k) + P2) - min_k L(p-r, k)`,
//! where P1 and P2 are the flat ones if the intensities of p and p - r
//! differ by less than the flat step ([`StereoParams::flat`]).
//!
//! With [`Paths::FourDown`](super::Paths::FourDown) (left to right, right
//! to left, from above, from above-left), one pass down the band: see
//! [`one_pass`]. With four (left, right, above, below) or eight paths, two
//! passes:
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
    /// Per row, the [`census::PLANES`] planes of the left codes.
    census_left: Vec<u16>,
    /// Per row, four planes of 16 bits of the right codes, each row reversed
    /// (see [`cost_row`]) and followed by `dp` zeros.
    census_right_rev: Vec<u16>,
    census_tmp: Vec<u16>,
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
    right: RightWinners,
    /// Up to four rows of packed path penalties ([`Penalties::row`]).
    penalties: Vec<u32>,
    /// Per minimum cost `m`, the uniqueness bound `ceil(m * 100 / (100 - u))`
    /// (see [`decide_pixel`]; a table, not a division per pixel).
    below: Vec<u16>,
}

/// Row directions of the vertical paths: the column offset of the
/// predecessor in the previous row.
fn vertical_dirs(paths: super::Paths) -> &'static [isize] {
    match paths {
        super::Paths::Four => &[0],
        super::Paths::FourDown => &ONE_PASS_DIRS,
        super::Paths::Eight => &[-1, 0, 1],
    }
}

impl Workspace {
    /// Buffers for up to `rows` rows (band plus overlap).
    pub fn new(geometry: &Geometry, rows: usize, params: &StereoParams) -> Workspace {
        let paths = params.paths;
        let (w, dp, rw) = (geometry.width, geometry.padded(), geometry.roi_width());
        let dirs = vertical_dirs(paths).len();
        let d = geometry.count();
        Workspace {
            rows,
            census_left: vec![0; rows * PLANES * w],
            census_right_rev: vec![0; rows * PLANES * (w + dp)],
            census_tmp: vec![0; PLANES * w],
            pad: (0..dp).map(|k| if k < d { 0 } else { PAD_COST }).collect(),
            cost: vec![0; GROUP * rw * dp],
            // Only the two-pass kernel keeps the downward paths.
            down: match paths {
                super::Paths::FourDown => Vec::new(),
                super::Paths::Four | super::Paths::Eight => vec![0; rows * dirs * rw * dp],
            },
            total: vec![0; GROUP * rw * dp],
            horizontal: vec![0; 2 * GROUP * dp],
            vertical_prev: guarded_slots(dirs * (rw + 2), dp),
            vertical_cur: guarded_slots(dirs * (rw + 2), dp),
            vertical_prev_min: vec![0; dirs * (rw + 2)],
            vertical_cur_min: vec![0; dirs * (rw + 2)],
            right: RightWinners::new(w),
            penalties: vec![0; 4 * rw],
            below: uniqueness_bounds(params),
        }
    }
}

/// [`Workspace::below`]: one bound per possible minimum sum, that is up to
/// the number of paths times the largest path cost.
fn uniqueness_bounds(params: &StereoParams) -> Vec<u16> {
    let paths = match params.paths {
        super::Paths::Four | super::Paths::FourDown => 4,
        super::Paths::Eight => 8,
    };
    let keep = 100 - u32::from(params.uniqueness_percent.min(99));
    (0..=paths * u32::from(census::BITS + MAX_P2))
        .map(|m| (m * 100).div_ceil(keep).min(u32::from(u16::MAX)) as u16)
        .collect()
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

/// One path through one pixel: where its predecessor's costs are and
/// where this pixel's go.
#[derive(Clone, Copy)]
struct PathStep {
    /// The predecessor's `dp` costs; with `guarded`, `prev[-1]` and
    /// `prev[dp]` are readable and u16::MAX (the d - 1 and d + 1 neighbours
    /// are then read from memory instead of shuffled; not where `cur ==
    /// prev`, where the loads would wait on the stores just made).
    prev: *const u16,
    /// The minimum of `prev`.
    prev_min: u16,
    /// This pixel's `dp` costs (may be `prev`: every vector is read before
    /// it is overwritten).
    cur: *mut u16,
    guarded: bool,
    /// The path's penalties at this pixel.
    p1: u16,
    p2: u16,
}

/// `M` path steps through one pixel with matching costs `cost`, vector by
/// vector: each path's new costs are stored, and their sum over the paths
/// is handed to `emit` with its offset. Returns each path's minimum.
/// Several paths in one loop share the cost loads and the sum, and give the
/// CPU independent dependency chains.
///
/// # Safety
/// All pointers valid for `dp` elements, `dp` a multiple of `L::N`, and the
/// guards as [`PathStep::guarded`] describes.
#[inline(always)]
unsafe fn steps<L: Lanes, const M: usize>(
    cost: *const u16,
    paths: &[PathStep; M],
    mut emit: impl FnMut(usize, L::V),
    dp: usize,
) -> [u16; M] {
    // Plain loops, not `array::map`: a closure run by `map` is compiled
    // without the caller's target features, so the intrinsics in it would
    // become function calls.
    let n = dp / L::N;
    let sentinel = L::splat(u16::MAX);
    let (mut pm, mut cap, mut here) = ([sentinel; M], [sentinel; M], [sentinel; M]);
    let mut p1 = [sentinel; M];
    for (m, p) in paths.iter().enumerate() {
        pm[m] = L::splat(p.prev_min);
        p1[m] = L::splat(p.p1);
        cap[m] = L::splat(p.prev_min.saturating_add(p.p2));
        // SAFETY: prev holds dp >= N elements.
        here[m] = unsafe { L::load(p.prev) };
    }
    let mut new_min = [sentinel; M];
    let mut before = [sentinel; M];
    // SAFETY: every offset below is < dp, the caller's bound.
    unsafe {
        for k in 0..n {
            let c = L::load(cost.add(k * L::N));
            let mut sum = L::splat(0);
            for (m, p) in paths.iter().enumerate() {
                let after = if k + 1 < n {
                    L::load(p.prev.add((k + 1) * L::N))
                } else {
                    sentinel
                };
                let neighbours = if p.guarded {
                    let at = p.prev.add(k * L::N);
                    L::min(L::load(at.sub(1)), L::load(at.add(1)))
                } else {
                    L::min(
                        L::shift_up(before[m], here[m]),
                        L::shift_down(here[m], after),
                    )
                };
                // Every term is >= prev_min, so the subtraction cannot wrap.
                let best = L::min(L::min(here[m], L::adds(neighbours, p1[m])), cap[m]);
                let value = L::add(c, L::sub(best, pm[m]));
                L::store(p.cur.add(k * L::N), value);
                sum = L::add(sum, value);
                new_min[m] = L::min(new_min[m], value);
                before[m] = here[m];
                here[m] = after;
            }
            emit(k * L::N, sum);
        }
    }
    let mut mins = [0; M];
    for m in 0..M {
        mins[m] = L::hmin(new_min[m]);
    }
    mins
}

/// `emit` for [`steps`]: add the vector to `dp` u16 at `sum`.
///
/// # Safety
/// `sum` valid for the offsets `step` hands out.
#[inline(always)]
unsafe fn add_into<L: Lanes>(sum: *mut u16) -> impl FnMut(usize, L::V) {
    // SAFETY: the caller's contract.
    move |o, v| unsafe { L::store(sum.add(o), L::add(L::load(sum.add(o)), v)) }
}

use census::PLANES;

/// Matching costs of band row `r` for every ROI pixel (`dp` = `g.padded()` each) into row `slot` of
/// `cost`; the padding lanes get [`PAD_COST`] on top of their Hamming
/// distance.
#[inline(always)]
unsafe fn cost_row<L: Lanes>(g: &Geometry, ws: &mut Workspace, r: usize, slot: usize, dp: usize) {
    let (w, d) = (g.width, g.count());
    let stride = w + dp;
    let left = &ws.census_left[r * PLANES * w..(r + 1) * PLANES * w];
    let right = &ws.census_right_rev[r * PLANES * stride..(r + 1) * PLANES * stride];
    let pad = ws.pad.as_ptr();
    let cost = &mut ws.cost[slot * g.roi_width() * dp..(slot + 1) * g.roi_width() * dp];
    for (i, x) in (g.roi.x0..g.roi.x1).enumerate() {
        // Reversed right row: right code of x - dmin - k sits at
        // w - 1 - x + dmin + k, so the band is one contiguous run.
        let start = w - 1 - x + usize::from(g.band.dmin);
        let out = cost[i * dp..(i + 1) * dp].as_mut_ptr();
        // Not `array::map`: see [`steps`].
        let mut planes = [L::splat(0); PLANES];
        for (b, plane) in planes.iter_mut().enumerate() {
            *plane = L::splat(left[b * w + x]);
        }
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
            &mut ws.census_left[r * PLANES * w..(r + 1) * PLANES * w],
        );
        census::census_row(right, w, h, y, &mut ws.census_tmp);
        let rev = &mut ws.census_right_rev[r * PLANES * stride..(r + 1) * PLANES * stride];
        for (plane, codes) in rev
            .chunks_exact_mut(stride)
            .zip(ws.census_tmp.chunks_exact(w))
        {
            for (dst, &src) in plane.iter_mut().zip(codes.iter().rev()) {
                *dst = src;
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
    census_rows(g, ws, left, right, y_start, y_end);
    // SAFETY: the caller's contract.
    unsafe {
        match params.paths {
            // The common padded band widths as constants: the compiler then
            // unrolls the loops over a pixel's vectors.
            super::Paths::FourDown => match g.padded() {
                64 => one_pass::<L>(g, params, ws, left, rows, y_start, out_start, out, 64),
                128 => one_pass::<L>(g, params, ws, left, rows, y_start, out_start, out, 128),
                dp => one_pass::<L>(g, params, ws, left, rows, y_start, out_start, out, dp),
            },
            super::Paths::Four | super::Paths::Eight => {
                two_pass::<L>(g, params, ws, left, rows, y_start, out_start, out)
            }
        }
    }
}

/// Four paths in one pass down the band. Per row, a sweep from left to
/// right runs the paths from above and from above-left and the
/// left-to-right path, and stores their sum; a sweep back adds the
/// right-to-left path and decides each pixel as soon as its sum is
/// complete. Nothing is kept between rows but the previous row's vertical
/// paths.
///
/// Both horizontal paths are chains from pixel to pixel whose latency
/// (the step, then the minimum over d for the next step) exceeds the work
/// of one pixel, so the sweep back over row r - 1 runs in the same loop as
/// the sweep across row r, from the other end: two independent chains.
///
/// # Safety
/// The CPU supports the instructions of `L`; the census rows are computed.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn one_pass<L: Lanes>(
    g: &Geometry,
    params: &StereoParams,
    ws: &mut Workspace,
    image: &[u8],
    rows: usize,
    y_start: usize,
    out_start: usize,
    out: &mut [u16],
    dp: usize,
) {
    debug_assert_eq!(dp, g.padded());
    let (rw, w) = (g.roi_width(), g.width);
    let pen = Penalties::new(params);
    let image_row = |y| image_row(g, image, y);
    let out_rows = out.len() / w;
    let slot = dp + GUARD;
    let dir_slots = rw + 2;
    // Rows above the output only warm up the vertical paths.
    let decides = |r: usize| {
        let y = y_start + r;
        y >= out_start && y - out_start < out_rows
    };
    reset_guarded(&mut ws.vertical_prev, dp);
    ws.vertical_prev_min.fill(0);
    for r in 0..=rows {
        // Across row r (cost and sum slot r % 2), back over row r - 1.
        let across = r < rows;
        let back = r > 0 && decides(r - 1);
        let along = across && decides(r);
        if across {
            // SAFETY: the CPU supports L (the caller's contract).
            unsafe { cost_row::<L>(g, ws, r, r % 2, dp) };
        }
        // Per pixel of this row: above, above-left, left; of the row swept
        // back over: right. Only for the sweeps that run.
        let (y, up) = (y_start + r, (y_start + r).saturating_sub(1));
        let (pen_above, rest) = ws.penalties.split_at_mut(rw);
        let (pen_above_left, rest) = rest.split_at_mut(rw);
        let (pen_left, pen_right) = rest.split_at_mut(rw);
        if across {
            pen.row(g, image_row(y), image_row(up), ONE_PASS_DIRS[0], pen_above);
            pen.row(
                g,
                image_row(y),
                image_row(up),
                ONE_PASS_DIRS[1],
                pen_above_left,
            );
        }
        if along {
            pen.row(g, image_row(y), image_row(y), -1, pen_left);
        }
        if back {
            pen.row(g, image_row(up), image_row(up), 1, pen_right);
        }
        let plane = rw * dp;
        let (cost_a, cost_b) = (
            ws.cost[(r % 2) * plane..].as_ptr(),
            ws.cost[((r + 1) % 2) * plane..].as_ptr(),
        );
        let total = ws.total.as_mut_ptr();
        let (total_a, total_b) = (
            total.wrapping_add((r % 2) * plane),
            total.wrapping_add(((r + 1) % 2) * plane),
        );
        ws.horizontal[..2 * dp].fill(0);
        // Both from one pointer: a second `as_mut_ptr` would invalidate the first.
        let h_a = ws.horizontal.as_mut_ptr();
        let h_b = h_a.wrapping_add(dp);
        let (mut min_a, mut min_b) = (0, 0);
        let (prev, cur) = (ws.vertical_prev.as_ptr(), ws.vertical_cur.as_mut_ptr());
        let (prev_min, cur_min) = (&ws.vertical_prev_min, &mut ws.vertical_cur_min);
        let mut back_row = if back {
            let y = y_start + r - 1 - out_start;
            let row = &mut out[y * w..(y + 1) * w];
            row.fill(INVALID_DISPARITY);
            ws.right.reset();
            Some(row)
        } else {
            None
        };
        for i in 0..rw {
            if across {
                // Slot 0 stays zero: a path starting at the edge.
                let vertical = |k: usize, dx: isize, penalties: u32| {
                    let from = k * dir_slots + (i as isize + 1 + dx) as usize;
                    let (p1, p2) = Penalties::unpack(penalties);
                    // SAFETY: from and i + 1 are < rw + 2 guarded slots of direction k.
                    unsafe {
                        PathStep {
                            prev: prev.add(from * slot + GUARD),
                            prev_min: prev_min[from],
                            cur: cur.add((k * dir_slots + i + 1) * slot + GUARD),
                            guarded: true,
                            p1,
                            p2,
                        }
                    }
                };
                let above = vertical(0, ONE_PASS_DIRS[0], pen_above[i]);
                let above_left = vertical(1, ONE_PASS_DIRS[1], pen_above_left[i]);
                let (lp1, lp2) = Penalties::unpack(pen_left[i]);
                let o = i * dp;
                // SAFETY: pixel i's dp costs and sums lie inside their rows;
                // h_a holds dp.
                let mins = unsafe {
                    if along {
                        let left = PathStep {
                            prev: h_a,
                            prev_min: min_a,
                            cur: h_a,
                            guarded: false,
                            p1: lp1,
                            p2: lp2,
                        };
                        let [a, b, c] = steps::<L, 3>(
                            cost_a.add(o),
                            &[above, above_left, left],
                            |k, v| L::store(total_a.add(o + k), v),
                            dp,
                        );
                        min_a = c;
                        [a, b]
                    } else {
                        steps::<L, 2>(cost_a.add(o), &[above, above_left], |_, _| {}, dp)
                    }
                };
                cur_min[i + 1] = mins[0];
                cur_min[dir_slots + i + 1] = mins[1];
            }
            if let Some(row) = &mut back_row {
                let i = rw - 1 - i;
                let (o, x) = (i * dp, g.roi.x0 + i);
                let (rp1, rp2) = Penalties::unpack(pen_right[i]);
                let right_path = PathStep {
                    prev: h_b,
                    prev_min: min_b,
                    cur: h_b,
                    guarded: false,
                    p1: rp1,
                    p2: rp2,
                };
                // SAFETY: as above; h_b holds dp.
                unsafe {
                    [min_b] = steps::<L, 1>(
                        cost_b.add(o),
                        &[right_path],
                        add_into::<L>(total_b.add(o)),
                        dp,
                    );
                    row[x] = decide_pixel::<L>(
                        g,
                        params,
                        total_b.add(o),
                        dp,
                        x,
                        &ws.below,
                        &mut ws.right,
                        true,
                    );
                }
            }
        }
        if let Some(row) = back_row {
            lr_check(g, params, &ws.right, row);
        }
        if across {
            swap_vertical(ws);
        }
    }
}

/// The penalties of one path step, from the intensity step between the
/// pixel and its predecessor on the path (see [`StereoParams::flat`]).
/// They are worked out a row at a time, outside the pixel loops, as
/// `p1 | p2 << 16`.
#[derive(Clone, Copy)]
struct Penalties {
    edge: u32,
    flat: u32,
    /// Steps below this many grey levels are flat; 0: none is.
    flat_below: u8,
}

impl Penalties {
    fn new(params: &StereoParams) -> Penalties {
        let pack = |p1: u16, p2: u16| u32::from(p1) | u32::from(p2) << 16;
        let edge = pack(params.p1, params.p2);
        match params.flat {
            Some(f) => Penalties {
                edge,
                flat: pack(f.p1, f.p2),
                flat_below: f.step,
            },
            None => Penalties {
                edge,
                flat: edge,
                flat_below: 0,
            },
        }
    }

    /// Into `out[i]`, the penalties of every ROI pixel `i` of image row
    /// `row`, whose predecessor on the path lies in `prev_row` at column
    /// `x + dx` (clamped into the image).
    fn row(&self, g: &Geometry, row: &[u8], prev_row: &[u8], dx: isize, out: &mut [u32]) {
        if self.flat_below == 0 {
            out.fill(self.edge);
            return;
        }
        let (x0, x1) = (g.roi.x0, g.roi.x1);
        let at = |x: usize| (x as isize + dx).clamp(0, g.width as isize - 1) as usize;
        // The columns whose predecessor is clamped by themselves, so that
        // the rest is one shifted, vectorisable walk.
        let hi = x1.min(g.width - dx.max(0) as usize);
        let lo = x0.max((-dx).max(0) as usize).min(hi);
        let pick = |a: u8, b: u8| {
            if a.abs_diff(b) < self.flat_below {
                self.flat
            } else {
                self.edge
            }
        };
        for x in (x0..lo).chain(hi..x1) {
            out[x - x0] = pick(row[x], prev_row[at(x)]);
        }
        let from = (lo as isize + dx) as usize;
        for ((o, &a), &b) in out[lo - x0..hi - x0]
            .iter_mut()
            .zip(&row[lo..hi])
            .zip(&prev_row[from..from + (hi - lo)])
        {
            *o = pick(a, b);
        }
    }

    /// (P1, P2) of a packed entry.
    #[inline(always)]
    fn unpack(p: u32) -> (u16, u16) {
        (p as u16, (p >> 16) as u16)
    }
}

/// Image row `y`, clamped into the image: a path that starts at the
/// image's edge has no predecessor, and its penalties are not used.
fn image_row<'a>(g: &Geometry, image: &'a [u8], y: usize) -> &'a [u8] {
    let y = y.min(g.height - 1);
    &image[y * g.width..(y + 1) * g.width]
}

/// Column offsets of the vertical paths of [`one_pass`]: from the pixel
/// above, and from the one above-left.
const ONE_PASS_DIRS: [isize; 2] = [0, -1];

/// Four (left, right, above, below) or eight paths in two passes over the
/// band (see the module docs).
///
/// # Safety
/// The CPU supports the instructions of `L`; the census rows are computed.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn two_pass<L: Lanes>(
    g: &Geometry,
    params: &StereoParams,
    ws: &mut Workspace,
    image: &[u8],
    rows: usize,
    y_start: usize,
    out_start: usize,
    out: &mut [u16],
) {
    let (dp, rw) = (g.padded(), g.roi_width());
    let pen = Penalties::new(params);
    let image_row = |y| image_row(g, image, y);
    let dirs = vertical_dirs(params.paths);
    let plane = rw * dp;
    let row_bytes = dirs.len() * plane;

    // Downwards: the paths from the row above, stored per direction.
    reset_guarded(&mut ws.vertical_prev, dp);
    ws.vertical_prev_min.fill(0);
    for r in 0..rows {
        // SAFETY: the CPU supports L (the caller's contract).
        unsafe { cost_row::<L>(g, ws, r, 0, dp) };
        let y = y_start + r;
        let rows_here = [image_row(y), image_row(y.saturating_sub(1))];
        for (k, &dx) in dirs.iter().enumerate() {
            let down = ws.down[r * row_bytes + k * plane..][..plane].as_mut_ptr();
            vertical_path::<L>(ws, g, 0, k, dx, dp, &pen, rows_here, |i, o, v| {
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
            unsafe { cost_row::<L>(g, ws, r, q, dp) };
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
            let y = y_start + r;
            let rows_here = [image_row(y), image_row(y + 1)];
            for (k, &dx) in dirs.iter().enumerate() {
                // Going up, a diagonal that came down-right returns up-left.
                vertical_path::<L>(ws, g, q, k, -dx, dp, &pen, rows_here, |i, o, v| {
                    // SAFETY: i < rw, o < dp: inside the row buffer.
                    unsafe { add_into::<L>(total.add(i * dp))(o, v) }
                });
            }
            swap_vertical(ws);
        }
        // Row q of the group is band row top - 1 - q.
        let group_row = |q: usize| image_row(y_start + top - 1 - q);
        if group == GROUP {
            horizontal::<L, GROUP>(ws, g, dp, &pen, std::array::from_fn(group_row));
        } else {
            horizontal::<L, 1>(ws, g, dp, &pen, [group_row(0)]);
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
    g: &Geometry,
    dp: usize,
    pen: &Penalties,
    image_rows: [&[u8]; G],
) {
    let rw = g.roi_width();
    let plane = rw * dp;
    // Per row q, left to right (from x - 1) then right to left (from x + 1).
    let pens = &mut ws.penalties[..2 * G * rw];
    for (q, pair) in pens.chunks_exact_mut(2 * rw).enumerate() {
        let (l, r) = pair.split_at_mut(rw);
        pen.row(g, image_rows[q], image_rows[q], -1, l);
        pen.row(g, image_rows[q], image_rows[q], 1, r);
    }
    ws.horizontal.fill(0);
    let h = ws.horizontal.as_mut_ptr();
    let (cost, total) = (ws.cost.as_ptr(), ws.total.as_mut_ptr());
    let mut mins = [[0u16; 2]; G];
    for j in 0..rw {
        let at = [j, rw - 1 - j];
        for (q, min) in mins.iter_mut().enumerate() {
            for (c, m) in min.iter_mut().enumerate() {
                let o = q * plane + at[c] * dp;
                let (p1, p2) = Penalties::unpack(ws.penalties[(2 * q + c) * rw + at[c]]);
                // SAFETY: o + dp <= G * plane: cost and total hold GROUP
                // rows of rw vectors of dp; horizontal holds 2 * GROUP.
                unsafe {
                    let hp = h.add((2 * q + c) * dp);
                    let path = PathStep {
                        prev: hp,
                        prev_min: *m,
                        cur: hp,
                        guarded: false,
                        p1,
                        p2,
                    };
                    [*m] = steps::<L, 1>(cost.add(o), &[path], add_into::<L>(total.add(o)), dp);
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
    g: &Geometry,
    cost_slot: usize,
    k: usize,
    dx: isize,
    dp: usize,
    pen: &Penalties,
    [row, prev_row]: [&[u8]; 2],
    mut emit: impl FnMut(usize, usize, L::V),
) {
    let rw = g.roi_width();
    let slot = dp + GUARD;
    let pens = &mut ws.penalties[..rw];
    pen.row(g, row, prev_row, dx, pens);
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
        let (p1, p2) = Penalties::unpack(ws.penalties[i]);
        // SAFETY: from and i + 1 are < rw + 2 guarded slots; the cost row
        // holds rw vectors of dp.
        let path = PathStep {
            prev: unsafe { prev.as_ptr().add(from * slot + GUARD) },
            prev_min: prev_min[from],
            cur: unsafe { cur.as_mut_ptr().add((i + 1) * slot + GUARD) },
            guarded: true,
            p1,
            p2,
        };
        [cur_min[i + 1]] =
            unsafe { steps::<L, 1>(cost.as_ptr().add(i * dp), &[path], |o, v| emit(i, o, v), dp) };
    }
}

/// The current row of vertical paths becomes the previous one.
fn swap_vertical(ws: &mut Workspace) {
    std::mem::swap(&mut ws.vertical_prev, &mut ws.vertical_cur);
    std::mem::swap(&mut ws.vertical_prev_min, &mut ws.vertical_cur_min);
}

/// Winner-take-all with uniqueness and subpixel refinement on the complete
/// sums `s` (`dp` costs) of the pixel in column `x`; also enters the
/// pixel's match into the right image's winners for [`lr_check`] (as
/// OpenCV's SGBM does it: the right disparity of a column is the best left
/// match landing on it, the lowest such `x` on ties; `backward` says the
/// row is walked from right to left). Returns the disparity in 1/16 px.
///
/// # Safety
/// `s` valid for `dp` reads.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn decide_pixel<L: Lanes>(
    g: &Geometry,
    params: &StereoParams,
    s: *const u16,
    dp: usize,
    x: usize,
    below: &[u16],
    right: &mut RightWinners,
    backward: bool,
) -> u16 {
    let d = g.count();
    let dmin = i32::from(g.band.dmin);
    let uniqueness = params.uniqueness_percent;
    // SAFETY: every offset below is < dp, the caller's bound.
    let at = |k: usize| unsafe { L::load(s.add(k)) };
    let mut vmin = L::splat(u16::MAX);
    for k in (0..dp / L::N).map(|k| k * L::N) {
        vmin = L::min(vmin, at(k));
    }
    let min_cost = L::hmin(vmin);
    // The first lane holding the minimum, without a data-dependent
    // branch: later vectors first, so the lowest index stays.
    let mut best = 0;
    for k in (0..dp / L::N).rev().map(|k| k * L::N) {
        let lane = L::first_eq(at(k), min_cost);
        best = if lane < L::N { k + lane } else { best };
    }
    // Parabola neighbours (clamped into the band's vectors).
    // SAFETY: both indices are < dp.
    let (sp, sn) = unsafe {
        (
            *s.add(best.saturating_sub(1)),
            *s.add((best + 1).min(dp - 1)),
        )
    };
    // Unique: no cost at least two disparities away from the best with
    // `cost * (100 - u) < min_cost * 100`, i.e. below `ceil(min_cost * 100
    // / (100 - u))`. Count all lanes below that, then take off best - 1,
    // best and best + 1 (the padding lanes are far above it).
    let unique = uniqueness == 0 || {
        let below = below
            .get(usize::from(min_cost))
            .copied()
            .unwrap_or(u16::MAX);
        let mut count = 0;
        for k in (0..dp / L::N).map(|k| k * L::N) {
            count += L::count_below(at(k), below);
        }
        let near = u32::from(min_cost < below)
            + u32::from(best > 0 && sp < below)
            + u32::from(best + 1 < dp && sn < below);
        count == near
    };
    let xr = x - (usize::from(g.band.dmin) + best);
    let held = right.cost[xr];
    let take = unique && (min_cost < held || (backward && min_cost == held));
    right.cost[xr] = if take { min_cost } else { held };
    right.disp[xr] = if take {
        dmin + best as i32
    } else {
        right.disp[xr]
    };
    // Parabola through the neighbours, where both are real disparities.
    let (sp, sn, sc) = (i32::from(sp), i32::from(sn), i32::from(min_cost));
    let denom2 = (sp + sn - 2 * sc).max(1);
    let offset = ((sp - sn) * 16 + denom2) / (denom2 * 2);
    let inner = best > 0 && best + 1 < d;
    let d16 = (dmin + best as i32) * 16 + if inner { offset } else { 0 };
    if unique {
        d16 as u16
    } else {
        INVALID_DISPARITY
    }
}

/// The best left match landing on each right column of the current row.
struct RightWinners {
    disp: Vec<i32>,
    cost: Vec<u16>,
}

impl RightWinners {
    fn new(width: usize) -> RightWinners {
        RightWinners {
            disp: vec![-1; width],
            cost: vec![u16::MAX; width],
        }
    }

    fn reset(&mut self) {
        self.disp.fill(-1);
        self.cost.fill(u16::MAX);
    }
}

/// The left-right check on one decided image row.
fn lr_check(g: &Geometry, params: &StereoParams, right: &RightWinners, row: &mut [u16]) {
    let Some(max_diff) = params.lr_max_diff else {
        return;
    };
    let (max_diff, dmin) = (i32::from(max_diff), i32::from(g.band.dmin));
    let right = &right.disp;
    // Without branches on the data: an invalid pixel maps outside the
    // image (x - 4095), where every match counts as consistent.
    let consistent = |xr: i32, d: i32| {
        // A negative xr wraps far past the end: no right match.
        let r = right.get(xr as usize).copied().unwrap_or(-1);
        r < dmin || (r - d).abs() <= max_diff
    };
    for (x, d) in row.iter_mut().enumerate().take(g.roi.x1).skip(g.roi.x0) {
        let (lo, hi) = (i32::from(*d) >> 4, (i32::from(*d) + 15) >> 4);
        let ok = consistent(x as i32 - lo, lo) || consistent(x as i32 - hi, hi);
        *d = if ok { *d } else { INVALID_DISPARITY };
    }
}

/// Winner-take-all, uniqueness, subpixel and the left-right check on the
/// complete sums of one row (row `slot` of `total`), left to right. Writes
/// one full-width image row.
#[inline(always)]
fn decide_row<L: Lanes>(
    g: &Geometry,
    params: &StereoParams,
    ws: &mut Workspace,
    slot: usize,
    row: &mut [u16],
) {
    let (dp, rw) = (g.padded(), g.roi_width());
    let sum = &ws.total[slot * rw * dp..(slot + 1) * rw * dp];
    row.fill(INVALID_DISPARITY);
    ws.right.reset();
    for i in 0..rw {
        let x = g.roi.x0 + i;
        // SAFETY: pixel i's dp sums lie inside the row.
        row[x] = unsafe {
            decide_pixel::<L>(
                g,
                params,
                sum[i * dp..].as_ptr(),
                dp,
                x,
                &ws.below,
                &mut ws.right,
                false,
            )
        };
    }
    lr_check(g, params, &ws.right, row);
}
