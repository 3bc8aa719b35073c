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
use super::simd::{Lanes, MAX_LANES};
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
    /// Per row, four planes of 16 bits of the right codes, each followed by
    /// `dp` zeros; reversed for the two-pass kernel (see [`cost_row`]), in
    /// image order for the one-pass one.
    census_right: Vec<u16>,
    census_tmp: Vec<u16>,
    /// `dp` zeros, then `dp` times [`PAD_COST`]: read from `dp - n`, the
    /// lanes from `n` on get it ([`cost_row`]: the padding lanes above the
    /// band, and the disparities past the right image's edge).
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
    /// The one-pass kernel's buffers (empty for the two-pass one).
    wave: Wavefront,
}

/// Row directions of the vertical paths: the column offset of the
/// predecessor in the previous row.
fn vertical_dirs(paths: super::Paths) -> &'static [isize] {
    match paths {
        super::Paths::Four => &[0],
        // The one-pass kernel keeps its paths in its own buffers.
        super::Paths::FourDown => &[],
        super::Paths::Eight => &[-1, 0, 1],
    }
}

impl Workspace {
    /// Buffers for up to `rows` rows (band plus overlap).
    pub fn new(geometry: &Geometry, rows: usize, params: &StereoParams) -> Workspace {
        let paths = params.paths;
        let (w, dp, rw) = (geometry.width, geometry.padded(), geometry.roi_width());
        let dirs = vertical_dirs(paths).len();
        // Rows of costs and sums the two-pass kernel keeps (the one-pass
        // kernel has its own, in `wave`).
        let group = match paths {
            super::Paths::FourDown => 0,
            super::Paths::Four | super::Paths::Eight => GROUP,
        };
        Workspace {
            rows,
            census_left: vec![0; rows * PLANES * w],
            census_right: vec![0; rows * PLANES * (w + dp)],
            census_tmp: vec![0; PLANES * w],
            pad: (0..2 * dp)
                .map(|k| if k < dp { 0 } else { PAD_COST })
                .collect(),
            cost: vec![0; group * rw * dp],
            // Only the two-pass kernel keeps the downward paths.
            down: match paths {
                super::Paths::FourDown => Vec::new(),
                super::Paths::Four | super::Paths::Eight => vec![0; rows * dirs * rw * dp],
            },
            total: vec![0; group * rw * dp],
            horizontal: vec![0; 2 * group * dp],
            vertical_prev: guarded_slots(dirs * (rw + 2), dp),
            vertical_cur: guarded_slots(dirs * (rw + 2), dp),
            vertical_prev_min: vec![0; dirs * (rw + 2)],
            vertical_cur_min: vec![0; dirs * (rw + 2)],
            right: RightWinners::new(w),
            penalties: vec![0; 2 * group * rw],
            below: uniqueness_bounds(params),
            wave: match paths {
                super::Paths::FourDown => Wavefront::new(geometry),
                super::Paths::Four | super::Paths::Eight => Wavefront::default(),
            },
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
/// `cost`; the padding lanes, and the disparities that reach past the
/// right image's left edge (`x - d < 0`, read from the zeros after the
/// reversed row), get [`PAD_COST`] on top of their Hamming distance.
#[inline(always)]
unsafe fn cost_row<L: Lanes>(g: &Geometry, ws: &mut Workspace, r: usize, slot: usize, dp: usize) {
    let (w, d) = (g.width, g.count());
    let stride = w + dp;
    let left = &ws.census_left[r * PLANES * w..(r + 1) * PLANES * w];
    let right = &ws.census_right[r * PLANES * stride..(r + 1) * PLANES * stride];
    let pad = ws.pad.as_ptr();
    let cost = &mut ws.cost[slot * g.roi_width() * dp..(slot + 1) * g.roi_width() * dp];
    for (i, x) in (g.roi.x0..g.roi.x1).enumerate() {
        // Reversed right row: right code of x - dmin - k sits at
        // w - 1 - x + dmin + k, so the band is one contiguous run.
        let start = w - 1 - x + usize::from(g.band.dmin);
        // The real disparities: in the band and inside the right image;
        // the lanes from `inside` on are padding or reach past its left edge.
        let inside = (x + 1 - usize::from(g.band.dmin)).min(d);
        let out = cost[i * dp..(i + 1) * dp].as_mut_ptr();
        // Not `array::map`: see [`steps`].
        let mut planes = [L::splat(0); PLANES];
        for (b, plane) in planes.iter_mut().enumerate() {
            *plane = L::splat(left[b * w + x]);
        }
        for k in (0..dp / L::N).map(|k| k * L::N) {
            debug_assert!((PLANES - 1) * stride + start + k + L::N <= right.len());
            // SAFETY: start + dp <= stride (the ROI keeps x >= dmin), so
            // every plane read stays in this row; out holds dp, pad 2 dp,
            // and dp - inside + k + N <= 2 dp.
            unsafe {
                let h = L::hamming(&planes, right.as_ptr().add(start + k), stride);
                let h = if k + L::N > inside {
                    L::adds(h, L::load(pad.add(dp - inside + k)))
                } else {
                    h
                };
                L::store(out.add(k), h);
            }
        }
    }
}

/// Census codes of band rows `[y_start, y_end)` of both images; the right
/// rows `reversed` or in image order (see [`Workspace::census_right`]).
fn census_rows(
    g: &Geometry,
    ws: &mut Workspace,
    left: &[u8],
    right: &[u8],
    y_start: usize,
    y_end: usize,
    reversed: bool,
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
        let dst = &mut ws.census_right[r * PLANES * stride..(r + 1) * PLANES * stride];
        for (plane, codes) in dst
            .chunks_exact_mut(stride)
            .zip(ws.census_tmp.chunks_exact(w))
        {
            if reversed {
                for (dst, &src) in plane.iter_mut().zip(codes.iter().rev()) {
                    *dst = src;
                }
            } else {
                plane[..w].copy_from_slice(codes);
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
    let reversed = params.paths != super::Paths::FourDown;
    census_rows(g, ws, left, right, y_start, y_end, reversed);
    // SAFETY: the caller's contract.
    unsafe {
        match params.paths {
            super::Paths::FourDown => {
                one_pass::<L>(g, params, ws, left, rows, y_start, out_start, out)
            }
            super::Paths::Four | super::Paths::Eight => {
                two_pass::<L>(g, params, ws, left, rows, y_start, out_start, out)
            }
        }
    }
}

/// The buffers of [`one_pass`], sized for blocks of [`MAX_LANES`] rows
/// (a backend with fewer lanes uses a part of each).
#[derive(Default)]
struct Wavefront {
    /// Per census plane and step `t`, lane `i`: the left code of block row
    /// `i` at ROI column `t - i`, where that lies in the ROI (see
    /// [`skew_block`]).
    left_codes: Vec<u16>,
    /// Per census plane and index `s`, lane `i`: the right code of block
    /// row `i` at image column `x0 - dmax + 1 + s - i`, where an active lane
    /// reads it: step `t` at band disparity `k` reads `s = t + D - 1 - k`.
    right_codes: Vec<u16>,
    /// Per step `t` from -2, lanes `j = 0..=N`: the grey level of block
    /// row `j - 1` at ROI column `t + 1 - j`, clamped into the image: lanes
    /// `1..=N` are the block's pixels, lanes `0..N` the pixels above them.
    grey: Vec<u16>,
    /// Per step, u16::MAX in the lanes whose pixel lies in the ROI, else 0.
    active: Vec<u16>,
    /// Per step and disparity: the sum of the three forward paths shifted
    /// up by [`COST_BITS`], the cost in the bits below (each path is at
    /// most 255, so the sum fits the 10 bits left).
    packed: Vec<u16>,
    /// Rings of path costs (see [`ring_at`]): the path from above at the
    /// last two steps, the one from above-left at the last three, each
    /// horizontal path at the last two.
    above: Vec<u16>,
    above_left: Vec<u16>,
    left_path: Vec<u16>,
    right_path: Vec<u16>,
    /// The minima of the paths from above and above-left at the last two
    /// and three steps, each after a guard (see [`ring_at`]).
    above_min: Vec<u16>,
    above_left_min: Vec<u16>,
    /// The complete sums of the current step, D vectors.
    sums: Vec<u16>,
    /// The last row of the previous block: its paths from above per ROI
    /// column, and from above-left per ROI column from -1 (a zero column:
    /// the path starts at the edge).
    row_above: Vec<u16>,
    row_above_min: Vec<u16>,
    row_above_left: Vec<u16>,
    row_above_left_min: Vec<u16>,
    /// The right image's winners of every block row.
    rights: Vec<RightWinners>,
}

/// Bits of the cost in [`Wavefront::packed`] (costs are at most 62).
const COST_BITS: i32 = 6;

impl Wavefront {
    fn new(geometry: &Geometry) -> Wavefront {
        let (rw, d) = (geometry.roi_width(), geometry.count());
        let steps = rw + MAX_LANES - 1;
        // Ring steps of guarded (2 N) and plain (N) vectors, see `ring_at`.
        let (guarded, ring, plain) = (2 * MAX_LANES, (d + 2) * 2 * MAX_LANES, (d + 2) * MAX_LANES);
        Wavefront {
            left_codes: vec![0; PLANES * steps * MAX_LANES],
            right_codes: vec![0; PLANES * (steps + d - 1) * MAX_LANES],
            grey: vec![0; (steps + 4) * (MAX_LANES + 1)],
            active: vec![0; steps * MAX_LANES],
            packed: vec![0; steps * d * MAX_LANES],
            above: vec![0; 2 * ring],
            above_left: vec![0; 3 * ring],
            left_path: vec![0; 2 * plain],
            right_path: vec![0; 2 * plain],
            above_min: vec![0; 2 * guarded],
            above_left_min: vec![0; 3 * guarded],
            sums: vec![0; d * MAX_LANES],
            row_above: vec![0; rw * d],
            row_above_min: vec![0; rw],
            row_above_left: vec![0; (rw + 1) * d],
            row_above_left_min: vec![0; rw + 1],
            rights: (0..MAX_LANES)
                .map(|_| RightWinners::new(geometry.width))
                .collect(),
        }
    }
}

/// Four paths in one pass down the band, on blocks of `N` rows (one row a
/// lane) skewed into a wavefront: at step `t`, lane `i` holds row `i`'s
/// pixel at ROI column `t - i`. Then a pixel's predecessor on the left is
/// its own lane one step before, the one above is the lane before one step
/// before, and the one above-left the lane before two steps before, so all
/// three arrive together in one sweep over the steps, and the sweep back
/// brings the right-to-left path. Every vector holds one disparity of `N`
/// pixels: the neighbours at d ± 1 are the adjacent vectors, and the
/// minimum over the disparities, which the next step of each path needs,
/// is a lane-wise running minimum, not a reduction inside a vector. The
/// decision is lane-wise too (the first minimum, its neighbours and the
/// uniqueness count), up to the scalar parabola and the right image's
/// winners. The arithmetic is that of [`steps`], which the two-pass kernel
/// runs per pixel (the same recurrences on the same integers), so the
/// output is that of a per-pixel kernel.
///
/// The one-lane shifts are unaligned loads: each vector of the paths from
/// above is stored after a guard element that holds lane 0's predecessor,
/// the previous block's last row (kept per column), so that the load one
/// element early is the shifted vector.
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
) {
    let n = L::N;
    let (w, rw) = (g.width, g.roi_width());
    let steps = rw + n - 1;
    // Band rows [first, end) are decided; those above only warm up the
    // vertical paths.
    let first = out_start - y_start;
    let end = (first + out.len() / w).min(rows);
    let wf = &mut ws.wave;
    for (t, lanes) in wf.active[..steps * n].chunks_exact_mut(n).enumerate() {
        for (i, lane) in lanes.iter_mut().enumerate() {
            *lane = if t >= i && t - i < rw { u16::MAX } else { 0 };
        }
    }
    // The band's first row starts its vertical paths.
    wf.row_above.fill(0);
    wf.row_above_min.fill(0);
    wf.row_above_left.fill(0);
    wf.row_above_left_min.fill(0);
    for r0 in (0..rows).step_by(n) {
        skew_block::<L>(g, ws, image, r0, rows, y_start);
        let wf = &mut ws.wave;
        // The block's decided lanes, and their rows of `out`.
        let decided = first.clamp(r0, r0 + n) - r0..end.clamp(r0, r0 + n) - r0;
        let out_row = |i: usize| (r0 + i - first) * w;
        for i in decided.clone() {
            out[out_row(i)..out_row(i) + w].fill(INVALID_DISPARITY);
            wf.rights[i].reset();
        }
        // SAFETY: the caller's contract; the block's buffers are filled.
        unsafe {
            forward_block::<L>(g, params, wf);
            backward_block::<L>(g, params, wf, &ws.below, decided.clone(), |i, x, d16| {
                out[out_row(i) + x] = d16;
            });
        }
        for i in decided {
            lr_check(
                g,
                params,
                &wf.rights[i],
                &mut out[out_row(i)..out_row(i) + w],
            );
        }
    }
}

/// The block of `L::N` rows from band row `r0` skewed into the
/// wavefront's codes and grey levels (see [`Wavefront`]); rows past the
/// band repeat its last one (their lanes are never decided). Only the codes
/// that an active lane reads are written (the others' costs are masked).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn skew_block<L: Lanes>(
    g: &Geometry,
    ws: &mut Workspace,
    image: &[u8],
    r0: usize,
    rows: usize,
    y_start: usize,
) {
    let n = L::N;
    let (w, h, rw, x0, d) = (g.width, g.height, g.roi_width(), g.roi.x0, g.count());
    let steps = rw + n - 1;
    let right_steps = steps + d - 1;
    let stride = w + g.padded();
    let row = |i: usize| (r0 + i).min(rows - 1);
    let wf = &mut ws.wave;
    for p in 0..PLANES {
        // Lane i is active at steps [i, i + rw) and reads right indices
        // [i, i + rw + d - 1) there, from column x0 - dmax + 1 of lane 0.
        let left = ws.census_left.as_ptr();
        skew_plane::<L>(&mut wf.left_codes[p * steps * n..], steps, rw, |i| {
            left.wrapping_add((row(i) * PLANES + p) * w + x0)
        });
        let right = ws.census_right.as_ptr();
        let first_right = x0 + 1 - usize::from(g.band.dmax);
        skew_plane::<L>(
            &mut wf.right_codes[p * right_steps * n..],
            right_steps,
            rw + d - 1,
            |i| right.wrapping_add(row(i) * PLANES * stride + p * stride + first_right),
        );
    }
    for j in 0..=n {
        let y = (y_start + r0 + j).saturating_sub(1).min(h - 1);
        let row = &image[y * w..(y + 1) * w];
        for (slot, t) in (-2..steps as isize + 2).enumerate() {
            let x = (x0 as isize + t + 1 - j as isize).clamp(0, w as isize - 1);
            wf.grey[slot * (n + 1) + j] = u16::from(row[x as usize]);
        }
    }
}

/// One plane of codes skewed: for the `total` steps `t`, lane `i` takes
/// element `t - i` of `start(i)` where that lies in `[0, len)`. In 16 x 16
/// tiles, transposed whole where every element is wanted.
#[inline(always)]
fn skew_plane<L: Lanes>(
    dst: &mut [u16],
    total: usize,
    len: usize,
    start: impl Fn(usize) -> *const u16,
) {
    let n = L::N;
    assert!(dst.len() >= total * n && n % 16 == 0);
    for i0 in (0..n).step_by(16) {
        for t0 in (0..total).step_by(16) {
            // SAFETY: t - i < len, which the caller's rows hold; dst holds
            // total * n (asserted above).
            unsafe {
                if t0 >= i0 + 15 && t0 + 16 <= (i0 + len).min(total) {
                    let mut src = [std::ptr::null(); 16];
                    for (k, s) in src.iter_mut().enumerate() {
                        *s = start(i0 + k).add(t0 - (i0 + k));
                    }
                    L::transpose16(&src, dst.as_mut_ptr().add(t0 * n + i0), n);
                } else {
                    for i in i0..i0 + 16 {
                        for t in t0.max(i)..(t0 + 16).min(i + len).min(total) {
                            dst[t * n + i] = *start(i).add(t - i);
                        }
                    }
                }
            }
        }
    }
}

/// Per lane, the penalties (P1, P2) of a path step from `pred` to `cur`
/// (grey levels): the flat ones where they differ by less than the flat step.
#[derive(Clone, Copy)]
struct LanePenalties<L: Lanes> {
    edge: (L::V, L::V),
    flat: (L::V, L::V),
    step: L::V,
}

impl<L: Lanes> LanePenalties<L> {
    #[inline(always)]
    fn new(params: &StereoParams) -> Self {
        let pen = Penalties::new(params);
        let splat = |p| {
            let (p1, p2) = Penalties::unpack(p);
            (L::splat(p1), L::splat(p2))
        };
        LanePenalties {
            edge: splat(pen.edge),
            flat: splat(pen.flat),
            step: L::splat(u16::from(pen.flat_below)),
        }
    }

    #[inline(always)]
    fn at(&self, cur: L::V, pred: L::V) -> (L::V, L::V) {
        let diff = L::or(L::subs(cur, pred), L::subs(pred, cur));
        let edge = L::ge(diff, self.step);
        (
            L::select(edge, self.edge.0, self.flat.0),
            L::select(edge, self.edge.1, self.flat.1),
        )
    }
}

/// Vector `k` of step slot `slot` of a path ring: per step D + 2 vectors,
/// the first and the last u16::MAX (the neighbours at d = -1 and d = D),
/// each at the end of a block of `block` elements: `2 N` for the paths
/// from above, so that the element before the lanes can hold a guard (see
/// [`one_pass`]), `N` for the horizontal paths (a smaller footprint in the
/// L1 cache: measured 4 % faster than `2 N` for all).
#[inline(always)]
fn ring_at(ring: *mut u16, block: usize, n: usize, d: usize, slot: usize, k: usize) -> *mut u16 {
    ring.wrapping_add((slot * (d + 2) + k + 1) * block + block - n)
}

/// `slots` steps of a path ring at the start of a path: zeros between
/// the sentinels.
fn reset_ring(ring: &mut [u16], block: usize, d: usize, slots: usize) {
    for (b, block) in ring[..slots * (d + 2) * block]
        .chunks_exact_mut(block)
        .enumerate()
    {
        let k = b % (d + 2);
        block.fill(if k == 0 || k == d + 1 { u16::MAX } else { 0 });
    }
}

/// One path step on a vector, from the predecessor's costs at `from`
/// (ring vectors, see [`ring_at`]):
/// `C + min(L, L(d ± 1) + P1, min L + P2) - min L` (`cap` is `min L + P2`,
/// saturated; every term is >= `prev_min`, so the subtraction cannot wrap).
///
/// # Safety
/// `from` and the vectors `block` elements before and after it readable.
#[inline(always)]
unsafe fn path_step<L: Lanes>(
    c: L::V,
    from: *const u16,
    block: usize,
    p1: L::V,
    cap: L::V,
    prev_min: L::V,
) -> L::V {
    // SAFETY: the caller's contract.
    let (before, here, after) = unsafe {
        (
            L::load(from.sub(block)),
            L::load(from),
            L::load(from.add(block)),
        )
    };
    let best = L::min(L::min(here, L::adds(L::min(before, after), p1)), cap);
    L::add(c, L::sub(best, prev_min))
}

/// The forward sweep over one block: costs, the paths from above, above-left
/// and left, their sums packed with the costs into [`Wavefront::packed`],
/// and the block's last row kept for the next block.
///
/// # Safety
/// The CPU supports the instructions of `L`; the block is skewed.
#[inline(always)]
unsafe fn forward_block<L: Lanes>(g: &Geometry, params: &StereoParams, wf: &mut Wavefront) {
    let n = L::N;
    let (rw, d) = (g.roi_width(), g.count());
    let steps = rw + n - 1;
    let (right_steps, guarded) = (steps + d - 1, 2 * n);
    let pen = LanePenalties::<L>::new(params);
    let sentinel = L::splat(u16::MAX);
    // Every path starts at the block's left edge (the guards are set per step).
    reset_ring(&mut wf.above, guarded, d, 2);
    reset_ring(&mut wf.above_left, guarded, d, 3);
    reset_ring(&mut wf.left_path, n, d, 2);
    wf.above_min.fill(0);
    wf.above_left_min.fill(0);
    let mut left_min = L::splat(0);
    let grey = wf.grey.as_ptr();
    let (above, above_min) = (wf.above.as_mut_ptr(), wf.above_min.as_mut_ptr());
    let (above_left, above_left_min) = (wf.above_left.as_mut_ptr(), wf.above_left_min.as_mut_ptr());
    let left_path = wf.left_path.as_mut_ptr();
    // SAFETY: every offset below stays inside its buffer as sized by
    // `Wavefront::new` (steps, d and n <= MAX_LANES lanes).
    unsafe {
        let grey_at = |t: usize, k: usize| grey.add(t * (n + 1) + k);
        for t in 0..steps {
            // Grey slot t + 2 is step t.
            let cur = L::load(grey_at(t + 2, 1));
            let (a1, a2) = pen.at(cur, L::load(grey_at(t + 1, 0)));
            let (al1, al2) = pen.at(cur, L::load(grey_at(t, 0)));
            let (l1, l2) = pen.at(cur, L::load(grey_at(t + 1, 1)));
            // Ring slots of steps t - 1 and t (above, left), t - 2 and t
            // (above-left).
            let (prev, now) = ((t + 1) % 2, t % 2);
            let (al_prev, al_now) = ((t + 1) % 3, t % 3);
            // Lane 0's predecessors: the previous block's last row, in the
            // guards (one element before each vector).
            if t < rw {
                for k in 0..d {
                    *ring_at(above, guarded, n, d, prev, k).sub(1) = wf.row_above[t * d + k];
                }
                *above_min.add(prev * guarded + n - 1) = wf.row_above_min[t];
            }
            if t <= rw {
                for k in 0..d {
                    *ring_at(above_left, guarded, n, d, al_prev, k).sub(1) =
                        wf.row_above_left[t * d + k];
                }
                *above_left_min.add(al_prev * guarded + n - 1) = wf.row_above_left_min[t];
            }
            let a_pm = L::load(above_min.add(prev * guarded + n - 1));
            let al_pm = L::load(above_left_min.add(al_prev * guarded + n - 1));
            let (a_cap, al_cap, l_cap) = (
                L::adds(a_pm, a2),
                L::adds(al_pm, al2),
                L::adds(left_min, l2),
            );
            // The predecessors one element early: shifted by one lane.
            let a_from = ring_at(above, guarded, n, d, prev, 0).sub(1);
            let al_from = ring_at(above_left, guarded, n, d, al_prev, 0).sub(1);
            let l_from = ring_at(left_path, n, n, d, prev, 0);
            let (a_to, al_to, l_to) = (
                ring_at(above, guarded, n, d, now, 0),
                ring_at(above_left, guarded, n, d, al_now, 0),
                ring_at(left_path, n, n, d, now, 0),
            );
            // Not `array::map`: see [`steps`].
            let mut codes = [sentinel; PLANES];
            for (p, code) in codes.iter_mut().enumerate() {
                *code = L::load(wf.left_codes.as_ptr().add((p * steps + t) * n));
            }
            let active = L::load(wf.active.as_ptr().add(t * n));
            let right = wf.right_codes.as_ptr().add((t + d - 1) * n);
            let packed = wf.packed.as_mut_ptr().add(t * d * n);
            let (mut a_min, mut al_min, mut l_min) = (sentinel, sentinel, sentinel);
            for k in 0..d {
                let c = L::and(
                    L::hamming(&codes, right.sub(k * n), right_steps * n),
                    active,
                );
                let o = k * guarded;
                let a = path_step::<L>(c, a_from.add(o), guarded, a1, a_cap, a_pm);
                let al = path_step::<L>(c, al_from.add(o), guarded, al1, al_cap, al_pm);
                let l = path_step::<L>(c, l_from.add(k * n), n, l1, l_cap, left_min);
                L::store(a_to.add(o), a);
                L::store(al_to.add(o), al);
                L::store(l_to.add(k * n), l);
                (a_min, al_min, l_min) = (L::min(a_min, a), L::min(al_min, al), L::min(l_min, l));
                let sum = L::add(L::add(a, al), l);
                L::store(packed.add(k * n), L::or(L::shl::<COST_BITS>(sum), c));
            }
            L::store(above_min.add(now * guarded + n), a_min);
            L::store(above_left_min.add(al_now * guarded + n), al_min);
            left_min = l_min;
            // The block's last lane is the next block's row above.
            if t >= n - 1 {
                let x = t - (n - 1);
                for k in 0..d {
                    wf.row_above[x * d + k] = *a_to.add(k * guarded + n - 1);
                    wf.row_above_left[(x + 1) * d + k] = *al_to.add(k * guarded + n - 1);
                }
                wf.row_above_min[x] = *above_min.add(now * guarded + 2 * n - 1);
                wf.row_above_left_min[x + 1] = *above_left_min.add(al_now * guarded + 2 * n - 1);
            }
        }
    }
}

/// The sweep back over one block: the right-to-left path, the complete
/// sums and each pixel's decision, handed to `emit` (lane, image column,
/// disparity in 1/16 px) for the lanes in `decided`; right to left along
/// every row, as the right image's winners need.
///
/// # Safety
/// The CPU supports the instructions of `L`; [`forward_block`] ran.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn backward_block<L: Lanes>(
    g: &Geometry,
    params: &StereoParams,
    wf: &mut Wavefront,
    below: &[u16],
    decided: std::ops::Range<usize>,
    mut emit: impl FnMut(usize, usize, u16),
) {
    let n = L::N;
    let (rw, d) = (g.roi_width(), g.count());
    let steps = rw + n - 1;
    let pen = LanePenalties::<L>::new(params);
    let (sentinel, zero) = (L::splat(u16::MAX), L::splat(0));
    let cost_mask = L::splat((1 << COST_BITS) - 1);
    let all = L::ge(zero, zero);
    reset_ring(&mut wf.right_path, n, d, 2);
    let mut right_min = zero;
    let mut lanes = [[0u16; MAX_LANES]; 5];
    let grey = wf.grey.as_ptr();
    let right_path = wf.right_path.as_mut_ptr();
    let sums = wf.sums.as_mut_ptr();
    // SAFETY: as in `forward_block`; the lane arrays hold MAX_LANES >= n.
    unsafe {
        let grey_at = |t: usize, k: usize| grey.add(t * (n + 1) + k);
        for t in (0..steps).rev() {
            let cur = L::load(grey_at(t + 2, 1));
            let (p1, p2) = pen.at(cur, L::load(grey_at(t + 3, 1)));
            let cap = L::adds(right_min, p2);
            let packed = wf.packed.as_ptr().add(t * d * n);
            let (from, to) = (
                ring_at(right_path, n, n, d, (t + 1) % 2, 0),
                ring_at(right_path, n, n, d, t % 2, 0),
            );
            let mut new_min = sentinel;
            // The first minimum (lowest d on ties) and its neighbours' sums;
            // `sn` is u16::MAX while the minimum is the last disparity seen.
            let (mut min, mut best, mut sp, mut sn) = (sentinel, zero, sentinel, sentinel);
            let (mut prev_sum, mut kept) = (sentinel, all);
            for k in 0..d {
                let p = L::load(packed.add(k * n));
                let c = L::and(p, cost_mask);
                let v = path_step::<L>(c, from.add(k * n), n, p1, cap, right_min);
                L::store(to.add(k * n), v);
                new_min = L::min(new_min, v);
                let sum = L::add(L::shr::<COST_BITS>(p), v);
                L::store(sums.add(k * n), sum);
                let keep = L::ge(sum, min);
                min = L::min(min, sum);
                best = L::select(keep, best, L::splat(k as u16));
                sp = L::select(keep, sp, prev_sum);
                sn = L::select(keep, L::select(kept, sn, sum), sentinel);
                (prev_sum, kept) = (sum, keep);
            }
            right_min = new_min;
            for (lane, v) in lanes.iter_mut().zip([min, best, sp, sn]) {
                L::store(lane.as_mut_ptr(), v);
            }
            let [mins, bests, sps, sns, uniques] = &mut lanes;
            // Unique: no sum at least two disparities away from the best
            // below `ceil(min * 100 / (100 - u))` (see `decide_pixel`), that
            // is, all but the best and its neighbours (where they are below)
            // at or above it. `sp` and `sn` are u16::MAX where the best has
            // no neighbour in the band, so they count as at or above.
            if params.uniqueness_percent != 0 {
                for (u, &m) in uniques.iter_mut().zip(mins.iter()).take(n) {
                    *u = below.get(usize::from(m)).copied().unwrap_or(u16::MAX);
                }
                let bounds = L::load(uniques.as_ptr());
                let mut at_least = L::splat(3);
                for k in 0..d {
                    at_least = L::count(at_least, L::ge(L::load(sums.add(k * n)), bounds));
                }
                let mut near_at_least = L::splat(d as u16);
                for v in [min, sp, sn] {
                    near_at_least = L::count(near_at_least, L::ge(v, bounds));
                }
                // Unique where the sums below the bound are just the near
                // ones below it: d - (at_least - 3) == 3 - (near_at_least - d).
                // The near ones are some of those below, so `>=` says `==`.
                let unique = L::ge(at_least, near_at_least);
                L::store(uniques.as_mut_ptr(), L::select(unique, L::splat(1), zero));
            }
            // The decided lanes whose pixel lies in the ROI, right to left
            // in every row.
            for i in t.saturating_sub(rw - 1).max(decided.start)..(t + 1).min(decided.end) {
                let (min_cost, best) = (mins[i], usize::from(bests[i]));
                let (sp, sn) = (sps[i], sns[i]);
                let unique = params.uniqueness_percent == 0 || uniques[i] != 0;
                let x = g.roi.x0 + t - i;
                let d16 = finish_pixel(
                    g,
                    min_cost,
                    best,
                    sp,
                    sn,
                    unique,
                    x,
                    &mut wf.rights[i],
                    true,
                );
                emit(i, x, d16);
            }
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
/// match landing on it, the lowest such `x` on ties; the row is walked
/// from left to right). Returns the disparity in 1/16 px.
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
) -> u16 {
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
    finish_pixel(g, min_cost, best, sp, sn, unique, x, right, false)
}

/// The end of a pixel's decision, from its minimum sum, the first
/// disparity index holding it, the sums at the indices either side (where
/// they lie in the band) and the uniqueness test: enters the match into the
/// right image's winners (`backward`: the row is walked from right to
/// left, so that a tie goes to the later pixel) and returns the disparity
/// in 1/16 px (see [`decide_pixel`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn finish_pixel(
    g: &Geometry,
    min_cost: u16,
    best: usize,
    sp: u16,
    sn: u16,
    unique: bool,
    x: usize,
    right: &mut RightWinners,
    backward: bool,
) -> u16 {
    let d = g.count();
    let dmin = i32::from(g.band.dmin);
    let xr = x - (usize::from(g.band.dmin) + best);
    let held = right.cost[xr];
    let take = unique && (min_cost < held || (backward && min_cost == held));
    right.cost[xr] = if take { min_cost } else { held };
    right.disp[xr] = if take {
        dmin + best as i32
    } else {
        right.disp[xr]
    };
    // Parabola through the neighbours, where both are real disparities
    // (in the band, and inside the right image: `cost_row`).
    let (sp, sn, sc) = (i32::from(sp), i32::from(sn), i32::from(min_cost));
    let denom2 = (sp + sn - 2 * sc).max(1);
    let offset = ((sp - sn) * 16 + denom2) / (denom2 * 2);
    let inside = d.min(x + 1 - usize::from(g.band.dmin));
    let inner = best > 0 && best + 1 < inside;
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
            )
        };
    }
    lr_check(g, params, &ws.right, row);
}
