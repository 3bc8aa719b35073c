//! Speckle removal: connected regions of similar disparity smaller than a
//! given size are set invalid (OpenCV's filterSpeckles rule). The label and
//! union-find buffers are allocated once for the image size.

use crate::vision::fuse::INVALID_DISPARITY;

pub struct SpeckleFilter {
    width: usize,
    height: usize,
    /// Per pixel, the run (a horizontal stretch of joined pixels) it lies in.
    run_of: Vec<u32>,
    /// Union-find over the runs: parent, and after flattening the root.
    parent: Vec<u32>,
    /// Pixels per root.
    size: Vec<u32>,
}

/// Run id of invalid pixels.
const NONE: u32 = u32::MAX;

impl SpeckleFilter {
    pub fn new(width: usize, height: usize) -> SpeckleFilter {
        SpeckleFilter {
            width,
            height,
            run_of: vec![NONE; width * height],
            // At most one run per pixel.
            parent: Vec::with_capacity(width * height),
            size: Vec::with_capacity(width * height),
        }
    }

    /// Invalidate every 4-connected region of `disp` (1/16 px) with fewer
    /// than `max_size` pixels, where neighbours join a region when they
    /// differ by at most `max_diff` (1/16 px).
    ///
    /// Two scans instead of a flood fill: the first labels runs of joined
    /// pixels along each row and unites a run with every run above it that
    /// a joined vertical pair connects (union-find); the second clears the
    /// pixels whose region is small. The regions are the same as a flood
    /// fill's, with sequential memory access.
    pub fn apply(&mut self, disp: &mut [u16], max_size: usize, max_diff: u16) {
        let (w, h) = (self.width, self.height);
        assert_eq!(
            disp.len(),
            w * h,
            "disparity image does not match the filter size"
        );
        if max_size == 0 {
            return;
        }
        let joined = |a: u16, b: u16| {
            a != INVALID_DISPARITY && b != INVALID_DISPARITY && a.abs_diff(b) <= max_diff
        };
        let (run_of, parent, size) = (&mut self.run_of, &mut self.parent, &mut self.size);
        parent.clear();
        size.clear();
        for y in 0..h {
            let row = &disp[y * w..(y + 1) * w];
            // The last pair of runs united: along a run, the pixels above
            // mostly lie in one run too, and uniting them again is a no-op.
            let mut united = (NONE, NONE);
            for x in 0..w {
                let p = y * w + x;
                let d = row[x];
                if d == INVALID_DISPARITY {
                    run_of[p] = NONE;
                    continue;
                }
                let run = if x > 0 && joined(row[x - 1], d) {
                    run_of[p - 1]
                } else {
                    parent.push(parent.len() as u32);
                    size.push(0);
                    (parent.len() - 1) as u32
                };
                run_of[p] = run;
                size[run as usize] += 1;
                if y > 0 && joined(disp[p - w], d) && united != (run, run_of[p - w]) {
                    united = (run, run_of[p - w]);
                    unite(parent, run, run_of[p - w]);
                }
            }
        }
        // Sizes onto the roots, then every run's root size.
        for r in 0..parent.len() {
            let root = find(parent, r as u32);
            parent[r] = root;
            if root as usize != r {
                size[root as usize] += size[r];
            }
        }
        for (d, &run) in disp.iter_mut().zip(run_of.iter()) {
            if run != NONE && (size[parent[run as usize] as usize] as usize) < max_size {
                *d = INVALID_DISPARITY;
            }
        }
    }
}

/// The root of `r`, halving the path on the way.
fn find(parent: &mut [u32], mut r: u32) -> u32 {
    while parent[r as usize] != r {
        let up = parent[parent[r as usize] as usize];
        parent[r as usize] = up;
        r = up;
    }
    r
}

/// Join the sets of `a` and `b` (the smaller root id becomes the root).
fn unite(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        let (lo, hi) = (ra.min(rb), ra.max(rb));
        parent[hi as usize] = lo;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_islands_go_and_large_regions_stay() {
        let (w, h) = (8, 6);
        let mut disp = vec![160u16; w * h];
        disp[2 * w + 3] = 400; // a one-pixel island
        disp[5 * w + 7] = INVALID_DISPARITY;
        let mut f = SpeckleFilter::new(w, h);
        f.apply(&mut disp, 4, 16);
        assert_eq!(disp[2 * w + 3], INVALID_DISPARITY);
        assert_eq!(disp[0], 160);
        assert_eq!(disp.iter().filter(|&&d| d == INVALID_DISPARITY).count(), 2);
    }

    /// The regions of a plain flood fill, as a reference.
    fn flood_fill_sizes(disp: &[u16], w: usize, max_diff: u16) -> Vec<usize> {
        let h = disp.len() / w;
        let mut label = vec![usize::MAX; disp.len()];
        let mut sizes = Vec::new();
        for start in 0..disp.len() {
            if label[start] != usize::MAX || disp[start] == INVALID_DISPARITY {
                continue;
            }
            let id = sizes.len();
            let mut stack = vec![start];
            label[start] = id;
            let mut n = 0;
            while let Some(p) = stack.pop() {
                n += 1;
                let (x, y) = (p % w, p / w);
                let mut near = vec![];
                if x > 0 {
                    near.push(p - 1);
                }
                if x + 1 < w {
                    near.push(p + 1);
                }
                if y > 0 {
                    near.push(p - w);
                }
                if y + 1 < h {
                    near.push(p + w);
                }
                for q in near {
                    if label[q] == usize::MAX
                        && disp[q] != INVALID_DISPARITY
                        && disp[q].abs_diff(disp[p]) <= max_diff
                    {
                        label[q] = id;
                        stack.push(q);
                    }
                }
            }
            sizes.push(n);
        }
        label
            .iter()
            .map(|&l| if l == usize::MAX { 0 } else { sizes[l] })
            .collect()
    }

    #[test]
    fn regions_are_those_of_a_flood_fill() {
        let (w, h) = (53, 41);
        let mut state = 12345u32;
        let disp: Vec<u16> = (0..w * h)
            .map(|_| {
                state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                match state >> 28 {
                    0 => INVALID_DISPARITY,
                    v => 100 + 10 * (v as u16 % 4),
                }
            })
            .collect();
        let sizes = flood_fill_sizes(&disp, w, 10);
        for max_size in [2, 5, 20, 200] {
            let mut filtered = disp.clone();
            SpeckleFilter::new(w, h).apply(&mut filtered, max_size, 10);
            for (p, (&before, &after)) in disp.iter().zip(&filtered).enumerate() {
                let expected = if before != INVALID_DISPARITY && sizes[p] < max_size {
                    INVALID_DISPARITY
                } else {
                    before
                };
                assert_eq!(after, expected, "pixel {p}, max_size {max_size}");
            }
        }
    }
}
