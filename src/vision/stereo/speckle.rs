//! Speckle removal: connected regions of similar disparity smaller than a
//! given size are set invalid (OpenCV's filterSpeckles rule). The label and
//! stack buffers are allocated once for the image size.

use crate::vision::fuse::INVALID_DISPARITY;

pub struct SpeckleFilter {
    width: usize,
    height: usize,
    visited: Vec<bool>,
    /// The region being grown, in the order found (a breadth-first queue):
    /// pixel index and column.
    region: Vec<(u32, u32)>,
}

impl SpeckleFilter {
    pub fn new(width: usize, height: usize) -> SpeckleFilter {
        SpeckleFilter {
            width,
            height,
            visited: vec![false; width * height],
            region: Vec::with_capacity(width * height),
        }
    }

    /// Invalidate every 4-connected region of `disp` (1/16 px) with fewer
    /// than `max_size` pixels, where neighbours join a region when they
    /// differ by at most `max_diff` (1/16 px).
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
        self.visited.fill(false);
        let (visited, region) = (&mut self.visited, &mut self.region);
        for start in 0..w * h {
            if visited[start] || disp[start] == INVALID_DISPARITY {
                continue;
            }
            visited[start] = true;
            region.clear();
            region.push((start as u32, (start % w) as u32));
            let mut next = 0;
            while let Some(&(p, x)) = region.get(next) {
                next += 1;
                let (p, x) = (p as usize, x as usize);
                let here = disp[p];
                let mut visit = |q: usize, qx: usize| {
                    let dq = disp[q];
                    if !visited[q] && dq != INVALID_DISPARITY && dq.abs_diff(here) <= max_diff {
                        visited[q] = true;
                        region.push((q as u32, qx as u32));
                    }
                };
                if x > 0 {
                    visit(p - 1, x - 1);
                }
                if x + 1 < w {
                    visit(p + 1, x + 1);
                }
                if p >= w {
                    visit(p - w, x);
                }
                if p + w < w * h {
                    visit(p + w, x);
                }
            }
            if region.len() < max_size {
                for &(p, _) in region.iter() {
                    disp[p as usize] = INVALID_DISPARITY;
                }
            }
        }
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
}
