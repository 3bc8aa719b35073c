//! One detected workpiece in the left (rectified) image: what segmentation
//! produces and what the twin's ground truth provides, so that everything
//! downstream (fusion, corners, angle, plan) works the same on both.

/// The kind of cube a detection is, which fixes its edge length.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum CubeClass {
    /// Rubber cube, 5 mm edge (hand made, slightly irregular).
    Edge5,
    /// Resin cube, 10 mm edge.
    Edge10,
}

impl CubeClass {
    /// Nominal edge length in mm.
    pub fn edge_mm(self) -> f32 {
        match self {
            CubeClass::Edge5 => 5.0,
            CubeClass::Edge10 => 10.0,
        }
    }
}

/// Axis-aligned pixel box, half-open: columns `x0..x1`, rows `y0..y1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BBox {
    pub x0: u32,
    pub y0: u32,
    pub x1: u32,
    pub y1: u32,
}

impl BBox {
    pub fn width(&self) -> u32 {
        self.x1.saturating_sub(self.x0)
    }

    pub fn height(&self) -> u32 {
        self.y1.saturating_sub(self.y0)
    }

    pub fn contains(&self, x: u32, y: u32) -> bool {
        x >= self.x0 && x < self.x1 && y >= self.y0 && y < self.y1
    }
}

/// One horizontal run of mask pixels: row `y`, columns `x0..x1` (half-open),
/// in image coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Span {
    pub y: u32,
    pub x0: u32,
    pub x1: u32,
}

/// A filled mask stored as row runs, sorted by row then column, never
/// overlapping or touching. Runs are compact for convex blobs (one per row),
/// quick to iterate, and `refill` reuses the allocation every cycle.
#[derive(Debug, Default, PartialEq, Eq)]
pub struct Mask {
    spans: Vec<Span>,
}

// By hand, because the derived `clone_from` would allocate anew instead of
// reusing the runs' buffer, and the cell copies masks every frame.
impl Clone for Mask {
    fn clone(&self) -> Self {
        Mask {
            spans: self.spans.clone(),
        }
    }

    fn clone_from(&mut self, source: &Self) {
        self.spans.clone_from(&source.spans);
    }
}

impl Mask {
    pub fn new() -> Self {
        Self::default()
    }

    /// Build a mask from a per-pixel predicate evaluated over `bbox`.
    pub fn from_fn(bbox: BBox, inside: impl FnMut(u32, u32) -> bool) -> Self {
        let mut mask = Self::new();
        mask.refill(bbox, inside);
        mask
    }

    /// Replace the contents with the pixels of `bbox` for which `inside`
    /// holds, keeping the allocation.
    pub fn refill(&mut self, bbox: BBox, mut inside: impl FnMut(u32, u32) -> bool) {
        self.spans.clear();
        for y in bbox.y0..bbox.y1 {
            let mut start = None;
            for x in bbox.x0..bbox.x1 {
                match (inside(x, y), start) {
                    (true, None) => start = Some(x),
                    (false, Some(x0)) => {
                        self.spans.push(Span { y, x0, x1: x });
                        start = None;
                    }
                    _ => {}
                }
            }
            if let Some(x0) = start {
                self.spans.push(Span { y, x0, x1: bbox.x1 });
            }
        }
    }

    pub fn spans(&self) -> &[Span] {
        &self.spans
    }

    pub fn is_empty(&self) -> bool {
        self.spans.is_empty()
    }

    /// Number of pixels.
    pub fn area(&self) -> usize {
        self.spans.iter().map(|s| (s.x1 - s.x0) as usize).sum()
    }

    /// Every pixel `(x, y)`, row by row.
    pub fn pixels(&self) -> impl Iterator<Item = (u32, u32)> + '_ {
        self.spans
            .iter()
            .flat_map(|s| (s.x0..s.x1).map(move |x| (x, s.y)))
    }

    /// The runs on row `y`, left to right.
    pub fn row(&self, y: u32) -> &[Span] {
        let start = self.spans.partition_point(|s| s.y < y);
        let end = self.spans.partition_point(|s| s.y <= y);
        &self.spans[start..end]
    }

    /// Whether pixel `(x, y)` is in the mask (binary search over the runs).
    pub fn contains(&self, x: u32, y: u32) -> bool {
        let i = self.spans.partition_point(|s| (s.y, s.x1) <= (y, x));
        self.spans
            .get(i)
            .is_some_and(|s| s.y == y && s.x0 <= x && x < s.x1)
    }

    /// Tight bounding box (all zero for an empty mask).
    pub fn bbox(&self) -> BBox {
        let (Some(first), Some(last)) = (self.spans.first(), self.spans.last()) else {
            return BBox::default();
        };
        let x0 = self.spans.iter().map(|s| s.x0).min().unwrap_or(0);
        let x1 = self.spans.iter().map(|s| s.x1).max().unwrap_or(0);
        BBox {
            x0,
            y0: first.y,
            x1,
            y1: last.y + 1,
        }
    }

    /// Centroid of the pixel centres, in pixels (pixel `(x, y)` has its
    /// centre at `(x, y)`), or `None` for an empty mask.
    pub fn centroid(&self) -> Option<[f32; 2]> {
        let (mut n, mut sx, mut sy) = (0f64, 0f64, 0f64);
        for s in &self.spans {
            let len = f64::from(s.x1 - s.x0);
            // Sum of x over x0..x1 is len * (x0 + x1 - 1) / 2.
            sx += len * (f64::from(s.x0) + f64::from(s.x1) - 1.0) / 2.0;
            sy += len * f64::from(s.y);
            n += len;
        }
        (n > 0.0).then(|| [(sx / n) as f32, (sy / n) as f32])
    }
}

/// One workpiece detection.
#[derive(Debug, PartialEq)]
pub struct Instance {
    /// Stable number within one frame (the plan table's `No`).
    pub id: u32,
    pub class: CubeClass,
    /// Detection confidence in 0..=1 (1 for ground truth).
    pub score: f32,
    pub bbox: BBox,
    /// The filled top-face mask in image coordinates.
    pub mask: Mask,
}

// By hand so that `clone_from` reuses the mask's buffer (see `Mask`).
impl Clone for Instance {
    fn clone(&self) -> Self {
        Instance {
            id: self.id,
            class: self.class,
            score: self.score,
            bbox: self.bbox,
            mask: self.mask.clone(),
        }
    }

    fn clone_from(&mut self, source: &Self) {
        let Instance {
            id,
            class,
            score,
            bbox,
            mask,
        } = source;
        (self.id, self.class, self.score, self.bbox) = (*id, *class, *score, *bbox);
        self.mask.clone_from(mask);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn disc() -> Mask {
        let bbox = BBox {
            x0: 0,
            y0: 0,
            x1: 20,
            y1: 20,
        };
        Mask::from_fn(bbox, |x, y| {
            let (dx, dy) = (x as f32 - 10.0, y as f32 - 8.0);
            dx * dx + dy * dy <= 25.0
        })
    }

    #[test]
    fn mask_runs_match_the_predicate() {
        let m = disc();
        let count = (0..20u32)
            .flat_map(|y| (0..20u32).map(move |x| (x, y)))
            .filter(|&(x, y)| {
                let (dx, dy) = (x as f32 - 10.0, y as f32 - 8.0);
                let inside = dx * dx + dy * dy <= 25.0;
                assert_eq!(m.contains(x, y), inside, "pixel {x},{y}");
                inside
            })
            .count();
        assert_eq!(m.area(), count);
        assert_eq!(m.pixels().count(), count);
        let c = m.centroid().unwrap();
        assert!((c[0] - 10.0).abs() < 1e-4 && (c[1] - 8.0).abs() < 1e-4);
        assert_eq!(
            m.bbox(),
            BBox {
                x0: 5,
                y0: 3,
                x1: 16,
                y1: 14
            }
        );
    }

    #[test]
    fn runs_touching_the_box_edge_are_closed() {
        let bbox = BBox {
            x0: 2,
            y0: 1,
            x1: 6,
            y1: 3,
        };
        let m = Mask::from_fn(bbox, |x, _| x != 3);
        assert_eq!(
            m.spans(),
            &[
                Span { y: 1, x0: 2, x1: 3 },
                Span { y: 1, x0: 4, x1: 6 },
                Span { y: 2, x0: 2, x1: 3 },
                Span { y: 2, x0: 4, x1: 6 },
            ]
        );
        assert!(!m.contains(3, 1) && m.contains(5, 2) && !m.contains(6, 2));
        assert!(Mask::new().centroid().is_none());
    }
}
