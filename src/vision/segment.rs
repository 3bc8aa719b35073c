//! Instance segmentation of the workpieces' visible top faces in the left
//! image, with the small network in `models/` run by tract on one core.
//!
//! The network sees the region of interest scaled to its fixed input size and
//! answers, per cell of a half-resolution grid, two logits: "face" (the cell
//! lies on a top face) and "core" (it lies in the eroded centre of one). Cores
//! of touching faces are kept apart by the erosion, so each connected core is
//! one instance; the face cells are then given to the nearest core by a
//! breadth-first growth; two grown instances whose border runs through the
//! middle of a face (high core probability along it) are pieces of one face
//! and are merged; and the grid labels are mapped back to image pixels:
//! inside an instance by the cell each pixel lies in, and along its border by
//! the face logit interpolated at the pixel, so that a border runs between
//! cells instead of following their blocks.
//! Everything per frame runs in buffers allocated when the model is loaded.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use tract_onnx::prelude::*;

use super::instance::{BBox, CubeClass, Instance, Mask};

/// What can go wrong loading the model or segmenting a frame.
#[derive(Debug, thiserror::Error)]
pub enum SegmentError {
    #[error("cannot load segmentation model {path}: {message}")]
    Load { path: PathBuf, message: String },
    #[error("segmentation model {path}: {message}")]
    Model { path: PathBuf, message: String },
    #[error("image buffer holds {got} bytes, but {width}x{height} needs {want}")]
    ImageBuffer {
        got: usize,
        want: usize,
        width: u32,
        height: u32,
    },
    #[error("region of interest {roi:?} does not lie inside the {width}x{height} image")]
    Roi { roi: Roi, width: u32, height: u32 },
    #[error("invalid segmentation setting: {0}")]
    Config(String),
    #[error("segmentation inference failed: {0}")]
    Run(String),
}

/// A rectangle of image pixels: `x..x+width`, `y..y+height`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Roi {
    pub x: u32,
    pub y: u32,
    pub width: u32,
    pub height: u32,
}

/// Post-processing settings. Thresholds are probabilities.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentConfig {
    /// Region of the image the network looks at; `None` is the whole image.
    pub roi: Option<Roi>,
    /// A grid cell is on a top face above this probability.
    pub face_threshold: f32,
    /// A grid cell is in a face's core above this probability.
    pub core_threshold: f32,
    /// Cores of fewer grid cells are noise, not instances (at least 2).
    pub min_core_cells: u32,
    /// Two touching instances are one face, split by its core, when the mean
    /// core probability along their border reaches this (two faces touch
    /// at their rims, where the core is low) ...
    pub merge_core: f32,
    /// ... and the border is at least this many cells per square root of
    /// the smaller instance's cells (about its width).
    pub merge_border: f32,
    /// Instances whose mean face probability is below this are dropped. On
    /// the validation twin set (seed 5) no found face scores under 0.7,
    /// while a third of the false detections (cast shadows, slivers) do.
    pub min_score: f32,
    /// Instances smaller than this (image pixels) are dropped: smaller ones
    /// are nearly all slivers or noise, and a face this small (under a fifth
    /// of a 5 mm face at the reference rig) is no grip anyway. 300 rather
    /// than 400 finds 3 more faces on the validation set for 2 more false
    /// detections.
    pub min_area_px: f32,
    /// An instance whose bounding box's longer side (image pixels) reaches
    /// this is a 10 mm cube, below it a 5 mm one. The longer side, not the
    /// area, because a half-hidden cube still shows one whole edge. The
    /// default suits the reference rig 300 mm above the stage, where a 5 mm
    /// cube spans about 40-65 px and a 10 mm one 85-130 px.
    pub split_side_px: f32,
}

impl Default for SegmentConfig {
    fn default() -> Self {
        Self {
            roi: None,
            face_threshold: 0.5,
            core_threshold: 0.5,
            min_core_cells: 2,
            merge_core: 0.3,
            merge_border: 1.0,
            min_score: 0.7,
            min_area_px: 300.0,
            split_side_px: 75.0,
        }
    }
}

impl SegmentConfig {
    fn validate(&self) -> Result<(), SegmentError> {
        let prob = |name: &str, p: f32| {
            if p > 0.0 && p < 1.0 {
                Ok(())
            } else {
                Err(SegmentError::Config(format!(
                    "{name} = {p} must lie strictly between 0 and 1"
                )))
            }
        };
        prob("face_threshold", self.face_threshold)?;
        prob("core_threshold", self.core_threshold)?;
        if !(self.merge_core > 0.0 && self.merge_core <= 1.0) {
            return Err(SegmentError::Config(format!(
                "merge_core = {} must lie in 0..=1 (above 0)",
                self.merge_core
            )));
        }
        if !(self.merge_border >= 0.0 && self.merge_border.is_finite()) {
            return Err(SegmentError::Config(format!(
                "merge_border = {} must be finite and at least 0",
                self.merge_border
            )));
        }
        if !(0.0..1.0).contains(&self.min_score) {
            return Err(SegmentError::Config(format!(
                "min_score = {} must lie in 0..1",
                self.min_score
            )));
        }
        if !(self.min_area_px >= 0.0 && self.min_area_px.is_finite()) {
            return Err(SegmentError::Config(format!(
                "min_area_px = {} must be a finite number of pixels, at least 0",
                self.min_area_px
            )));
        }
        // Two cells per seed keep the instance count below u16::MAX.
        if self.min_core_cells < 2 {
            return Err(SegmentError::Config(format!(
                "min_core_cells = {} must be at least 2",
                self.min_core_cells
            )));
        }
        if self.split_side_px.is_nan() || self.split_side_px <= 0.0 {
            return Err(SegmentError::Config(format!(
                "split_side_px = {} must be positive",
                self.split_side_px
            )));
        }
        Ok(())
    }
}

/// Where the time of the last frame went, for the stage budget and the
/// benchmark.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SegmentTimes {
    /// Crop and scale into the network's input.
    pub pre: Duration,
    /// The network in tract.
    pub network: Duration,
    /// Seeds, growth, labels and masks.
    pub post: Duration,
}

/// The result of one frame, borrowed from the segmenter's buffers.
#[derive(Debug)]
pub struct Segmentation<'a> {
    /// Numbered 1..n, in the order of `labels`.
    pub instances: &'a [Instance],
    /// Instance id per image pixel (0 = background), row-major,
    /// `width * height`.
    pub labels: &'a [u16],
    pub width: u32,
    pub height: u32,
}

const FACE: usize = 0;
const CORE: usize = 1;
const NO_SEED: u16 = 0;

/// Per-instance sums while an instance is being built.
#[derive(Debug, Clone, Copy, Default)]
struct Tally {
    cells: u32,
    prob_sum: f32,
    keep_as: u16,
    /// The id this one was merged into (its own if none); see
    /// `merge_pieces`.
    parent: u16,
    area: u32,
    x0: u32,
    y0: u32,
    x1: u32,
    y1: u32,
}

/// The loaded, optimised network and every buffer a frame needs.
pub struct Segmenter {
    config: SegmentConfig,
    state: TypedSimpleState,
    input: Arc<Tensor>,
    in_w: usize,
    in_h: usize,
    out_w: usize,
    out_h: usize,
    image_w: u32,
    image_h: u32,
    roi: Roi,
    // Bilinear source taps per input column / row (cv2 INTER_LINEAR rule, so
    // that training and inference scale identically).
    col_taps: Vec<(u32, u32, f32)>,
    row_taps: Vec<(u32, u32, f32)>,
    // Grid cell per ROI column / row, for mapping labels back to pixels, and
    // the two grid cells around each (cv2 rule) for interpolating the face
    // logit along instance borders.
    col_cell: Vec<u32>,
    row_cell: Vec<u32>,
    col_grid_taps: Vec<(u32, u32, f32)>,
    row_grid_taps: Vec<(u32, u32, f32)>,
    buf: GridBuffers,
    // A pool: `instances[..n_instances]` is the current frame; entries past
    // it keep their mask allocations for later frames.
    instances: Vec<Instance>,
    n_instances: usize,
    labels: Vec<u16>,
    times: SegmentTimes,
}

impl Segmenter {
    /// Loads and optimises the model once, for frames of `image_w` x
    /// `image_h` pixels.
    pub fn load(
        path: &Path,
        config: SegmentConfig,
        image_w: u32,
        image_h: u32,
    ) -> Result<Self, SegmentError> {
        config.validate()?;
        let load_err = |e: TractError| SegmentError::Load {
            path: path.to_owned(),
            message: format!("{e:#}"),
        };
        let model_err = |message: String| SegmentError::Model {
            path: path.to_owned(),
            message,
        };
        let plan = tract_onnx::onnx()
            .model_for_path(path)
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .map_err(load_err)?;
        let shape_of = |fact: TractResult<&TypedFact>, what: &str| -> Result<Vec<usize>, _> {
            let fact = fact.map_err(|e| model_err(format!("no {what}: {e}")))?;
            fact.shape
                .as_concrete()
                .map(|s| s.to_vec())
                .ok_or_else(|| model_err(format!("{what} shape {:?} is not fixed", fact.shape)))
        };
        let in_shape = shape_of(plan.model().input_fact(0), "input")?;
        let out_shape = shape_of(plan.model().output_fact(0), "output")?;
        let [1, 1, in_h, in_w] = in_shape[..] else {
            return Err(model_err(format!(
                "input shape {in_shape:?} is not 1x1xHxW (one grayscale image)"
            )));
        };
        let [1, 2, out_h, out_w] = out_shape[..] else {
            return Err(model_err(format!(
                "output shape {out_shape:?} is not 1x2xHxW (face and core logits)"
            )));
        };
        let roi = config.roi.unwrap_or(Roi {
            x: 0,
            y: 0,
            width: image_w,
            height: image_h,
        });
        let inside = roi.width > 0
            && roi.height > 0
            && u64::from(roi.x) + u64::from(roi.width) <= u64::from(image_w)
            && u64::from(roi.y) + u64::from(roi.height) <= u64::from(image_h);
        if !inside {
            return Err(SegmentError::Roi {
                roi,
                width: image_w,
                height: image_h,
            });
        }
        let state = plan
            .spawn()
            .map_err(|e| model_err(format!("cannot start a session: {e:#}")))?;
        let cells = out_w * out_h;
        Ok(Self {
            state,
            input: Arc::new(Tensor::zero::<f32>(&[1, 1, in_h, in_w]).map_err(load_err)?),
            in_w,
            in_h,
            out_w,
            out_h,
            image_w,
            image_h,
            col_taps: bilinear_taps(roi.x, roi.width, in_w),
            row_taps: bilinear_taps(roi.y, roi.height, in_h),
            col_cell: nearest_cells(roi.width, out_w),
            row_cell: nearest_cells(roi.height, out_h),
            col_grid_taps: bilinear_taps(0, out_w as u32, roi.width as usize),
            row_grid_taps: bilinear_taps(0, out_h as u32, roi.height as usize),
            roi,
            buf: GridBuffers::new(cells),
            instances: Vec::with_capacity(1024),
            n_instances: 0,
            times: SegmentTimes::default(),
            labels: vec![0; image_w as usize * image_h as usize],
            config,
        })
    }

    /// The network's fixed input size, width by height.
    pub fn input_size(&self) -> (usize, usize) {
        (self.in_w, self.in_h)
    }

    /// Where the time of the last [`Segmenter::segment`] call went.
    pub fn last_times(&self) -> SegmentTimes {
        self.times
    }

    /// Segments one 8-bit grayscale frame (row-major, no padding).
    pub fn segment(&mut self, pixels: &[u8]) -> Result<Segmentation<'_>, SegmentError> {
        let want = self.image_w as usize * self.image_h as usize;
        if pixels.len() != want {
            return Err(SegmentError::ImageBuffer {
                got: pixels.len(),
                want,
                width: self.image_w,
                height: self.image_h,
            });
        }
        let t0 = Instant::now();
        self.fill_input(pixels);
        let t1 = Instant::now();
        // The session gets a shared handle on the input tensor and drops it
        // after the run, so the next frame refills the same allocation.
        let outputs = self
            .state
            .run(tvec![TValue::from_const(self.input.clone())])
            .map_err(|e| SegmentError::Run(format!("{e:#}")))?;
        let t2 = Instant::now();
        let view = outputs[0]
            .try_as_plain_ram()
            .map_err(|e| SegmentError::Run(format!("output is not readable: {e:#}")))?;
        let logits = view
            .as_slice::<f32>()
            .map_err(|e| SegmentError::Run(format!("output is not f32: {e:#}")))?;
        self.label_grid(logits);
        self.paint_labels(&logits[FACE * self.out_w * self.out_h..][..self.out_w * self.out_h]);
        self.times = SegmentTimes {
            pre: t1 - t0,
            network: t2 - t1,
            post: t2.elapsed(),
        };
        Ok(Segmentation {
            instances: &self.instances[..self.n_instances],
            labels: &self.labels,
            width: self.image_w,
            height: self.image_h,
        })
    }

    fn fill_input(&mut self, pixels: &[u8]) {
        let input = Arc::make_mut(&mut self.input);
        let mut view = input
            .try_as_plain_ram_mut()
            .expect("the input tensor is allocated in plain memory");
        let data = view
            .as_slice_mut::<f32>()
            .expect("the input tensor is allocated as f32");
        let stride = self.image_w as usize;
        for (row, &(y0, y1, fy)) in data.chunks_exact_mut(self.in_w).zip(&self.row_taps) {
            let top = &pixels[y0 as usize * stride..][..stride];
            let bottom = &pixels[y1 as usize * stride..][..stride];
            for (out, &(x0, x1, fx)) in row.iter_mut().zip(&self.col_taps) {
                let (x0, x1) = (x0 as usize, x1 as usize);
                let t = f32::from(top[x0]) * (1.0 - fx) + f32::from(top[x1]) * fx;
                let b = f32::from(bottom[x0]) * (1.0 - fx) + f32::from(bottom[x1]) * fx;
                *out = (t * (1.0 - fy) + b * fy) * (1.0 / 255.0);
            }
        }
    }

    /// Seeds from connected cores, growth over face cells, per-instance
    /// score; fills `grid` with kept instance ids.
    fn label_grid(&mut self, logits: &[f32]) {
        let cell_px = (self.roi.width * self.roi.height) as f32 / (self.out_w * self.out_h) as f32;
        label_grid(
            logits,
            (self.out_w, self.out_h),
            cell_px,
            &self.config,
            &mut self.buf,
        );
    }

    /// Maps grid labels to image pixels and measures each instance in
    /// pixels. A pixel whose four surrounding cells carry one label takes
    /// it; elsewhere (along borders) it is on a face where the face logit
    /// interpolated at it passes the threshold, and then takes the label of
    /// the cell it lies in, or else of the nearest labelled cell around it.
    fn paint_labels(&mut self, face: &[f32]) {
        self.labels.fill(0);
        let n_kept = self
            .buf
            .tallies
            .iter()
            .map(|t| t.keep_as)
            .max()
            .unwrap_or(0) as usize;
        // Move each kept instance's tally (its root's) down to its new id
        // (never above its old one, so no root is overwritten before it is
        // moved).
        let scores = &mut self.buf.tallies;
        for old in 1..scores.len() {
            let new = scores[old].keep_as as usize;
            if new != 0 && scores[old].parent as usize == old {
                let t = scores[old];
                scores[new] = Tally {
                    area: 0,
                    x0: u32::MAX,
                    y0: u32::MAX,
                    x1: 0,
                    y1: 0,
                    ..t
                };
            }
        }
        scores.truncate(n_kept + 1);
        let stride = self.image_w as usize;
        let face_logit = logit(self.config.face_threshold);
        let out_w = self.out_w;
        let grid_row = |cy: u32| &self.buf.grid[cy as usize * out_w..][..out_w];
        let face_row = |cy: u32| &face[cy as usize * out_w..][..out_w];
        let columns = self.col_cell.iter().zip(&self.col_grid_taps);
        for (ry, (&cy, &(gy0, gy1, fy))) in
            self.row_cell.iter().zip(&self.row_grid_taps).enumerate()
        {
            let y = self.roi.y + ry as u32;
            let (own, top, bottom) = (grid_row(cy), grid_row(gy0), grid_row(gy1));
            let (face_top, face_bottom) = (face_row(gy0), face_row(gy1));
            let row = &mut self.labels[y as usize * stride + self.roi.x as usize..]
                [..self.roi.width as usize];
            for (rx, (px, (&cx, &(gx0, gx1, fx)))) in
                row.iter_mut().zip(columns.clone()).enumerate()
            {
                let (x0, x1) = (gx0 as usize, gx1 as usize);
                let id = pixel_label(
                    [top[x0], top[x1], bottom[x0], bottom[x1]],
                    own[cx as usize],
                    [face_top[x0], face_top[x1], face_bottom[x0], face_bottom[x1]],
                    (fx, fy),
                    face_logit,
                );
                if id == 0 {
                    continue;
                }
                *px = id;
                let x = self.roi.x + rx as u32;
                let t = &mut scores[id as usize];
                t.area += 1;
                t.x0 = t.x0.min(x);
                t.y0 = t.y0.min(y);
                t.x1 = t.x1.max(x + 1);
                t.y1 = t.y1.max(y + 1);
            }
        }
        self.n_instances = scores.len() - 1;
        for (id, t) in scores.iter().enumerate().skip(1) {
            let bbox = BBox {
                x0: t.x0,
                y0: t.y0,
                x1: t.x1,
                y1: t.y1,
            };
            let long_side = t.x1.saturating_sub(t.x0).max(t.y1.saturating_sub(t.y0)) as f32;
            let class = if long_side >= self.config.split_side_px {
                CubeClass::Edge10
            } else {
                CubeClass::Edge5
            };
            if self.instances.len() < id {
                self.instances.push(Instance {
                    id: 0,
                    class,
                    score: 0.0,
                    bbox,
                    mask: Mask::new(),
                });
            }
            let inst = &mut self.instances[id - 1];
            inst.id = id as u32;
            inst.class = class;
            inst.score = t.prob_sum / t.cells as f32;
            inst.bbox = bbox;
            let labels = &self.labels;
            inst.mask.refill(bbox, |x, y| {
                labels[y as usize * stride + x as usize] == id as u16
            });
        }
    }
}

/// The grid-resolution buffers of [`label_grid`], allocated at load.
#[derive(Debug)]
struct GridBuffers {
    /// Instance id per grid cell.
    grid: Vec<u16>,
    /// Seed cells, then the growth front.
    queue: VecDeque<u32>,
    /// Index = id before renumbering; [0] stands for the background.
    tallies: Vec<Tally>,
    /// Borders between touching instances.
    borders: Vec<Border>,
}

impl GridBuffers {
    fn new(cells: usize) -> Self {
        Self {
            grid: vec![NO_SEED; cells],
            queue: VecDeque::with_capacity(cells),
            tallies: Vec::with_capacity(1024),
            borders: Vec::with_capacity(1024),
        }
    }
}

/// Where two grown instances touch: how many 4-neighbour cell pairs, and the
/// sum over them of the larger core probability of the pair.
#[derive(Debug, Clone, Copy)]
struct Border {
    a: u16,
    b: u16,
    pairs: u32,
    core_sum: f32,
}

/// Seeds from connected cores, growth over face cells, merging of pieces of
/// one face,
/// per-instance score; leaves kept instance ids (1..n) in `buf.grid` and
/// their tallies in `buf.tallies` (index = old id, `keep_as` = new id, and
/// only roots, `parent == own id`, carry an instance's sums).
fn label_grid(
    logits: &[f32],
    (w, h): (usize, usize),
    cell_px: f32,
    config: &SegmentConfig,
    buf: &mut GridBuffers,
) {
    let cells = w * h;
    let face = &logits[FACE * cells..][..cells];
    let core = &logits[CORE * cells..][..cells];
    let face_logit = logit(config.face_threshold);
    let core_logit = logit(config.core_threshold);
    let GridBuffers {
        grid,
        queue,
        tallies,
        borders,
    } = buf;
    grid.fill(NO_SEED);
    queue.clear();
    tallies.clear();
    // tallies[0] stands for the background so that ids index directly.
    tallies.push(Tally::default());

    // 1. Connected cores (4-neighbour) become seeds; the cells of each
    //    component sit contiguously in `queue`, so a too-small one is
    //    undone in place.
    for start in 0..cells {
        if grid[start] != NO_SEED || core[start] <= core_logit || face[start] <= face_logit {
            continue;
        }
        let id = tallies.len() as u16;
        let first = queue.len();
        grid[start] = id;
        queue.push_back(start as u32);
        let mut next = first;
        while next < queue.len() {
            let cell = queue[next] as usize;
            next += 1;
            for n in neighbours(cell, w, h).into_iter().flatten() {
                if grid[n] == NO_SEED && core[n] > core_logit && face[n] > face_logit {
                    grid[n] = id;
                    queue.push_back(n as u32);
                }
            }
        }
        if (queue.len() - first) < config.min_core_cells as usize {
            for cell in queue.drain(first..) {
                grid[cell as usize] = NO_SEED;
            }
        } else {
            tallies.push(Tally {
                parent: id,
                ..Tally::default()
            });
        }
    }

    // 2. Grow all seeds at once over face cells: each face cell joins the
    //    seed that reaches it first, i.e. the nearest along the face.
    while let Some(cell) = queue.pop_front() {
        let cell = cell as usize;
        let id = grid[cell];
        let t = &mut tallies[id as usize];
        t.cells += 1;
        t.prob_sum += sigmoid(face[cell]);
        for n in neighbours(cell, w, h).into_iter().flatten() {
            if grid[n] == NO_SEED && face[n] > face_logit {
                grid[n] = id;
                queue.push_back(n as u32);
            }
        }
    }

    // 3. Merge pieces of one face: two instances that touch along a border
    //    through the middle of a face (high core probability on it, where
    //    two faces meet only at their rims) over a good part of the smaller
    //    one's width.
    merge_pieces(grid, core, (w, h), config, tallies, borders);

    // 4. Keep confident, large enough instances, renumbered 1..n.
    let mut kept = 0u16;
    for (id, t) in tallies.iter_mut().enumerate().skip(1) {
        if t.parent as usize != id {
            continue;
        }
        let n = t.cells as f32;
        if t.prob_sum / n >= config.min_score && n * cell_px >= config.min_area_px {
            kept += 1;
            t.keep_as = kept;
        }
    }
    for id in 1..tallies.len() {
        let root = tallies[id].parent as usize;
        tallies[id].keep_as = tallies[root].keep_as;
    }
    for g in grid.iter_mut() {
        *g = tallies[*g as usize].keep_as;
    }
}

/// Step 3 of [`label_grid`]: collects the borders between touching
/// instances and joins the ones through a face, by union into the lower id
/// (each tally's `parent` ends pointing at its root, which holds the sums).
fn merge_pieces(
    grid: &[u16],
    core: &[f32],
    (w, h): (usize, usize),
    config: &SegmentConfig,
    tallies: &mut [Tally],
    borders: &mut Vec<Border>,
) {
    borders.clear();
    let mut add = |a: u16, b: u16, core_a: f32, core_b: f32| {
        let (a, b) = (a.min(b), a.max(b));
        let p = sigmoid(core_a.max(core_b));
        match borders.iter_mut().find(|e| e.a == a && e.b == b) {
            Some(e) => {
                e.pairs += 1;
                e.core_sum += p;
            }
            None => borders.push(Border {
                a,
                b,
                pairs: 1,
                core_sum: p,
            }),
        }
    };
    for y in 0..h {
        for x in 0..w {
            let c = y * w + x;
            let g = grid[c];
            if g == NO_SEED {
                continue;
            }
            if x + 1 < w && grid[c + 1] != NO_SEED && grid[c + 1] != g {
                add(g, grid[c + 1], core[c], core[c + 1]);
            }
            if y + 1 < h && grid[c + w] != NO_SEED && grid[c + w] != g {
                add(g, grid[c + w], core[c], core[c + w]);
            }
        }
    }
    // Whether a border merges depends on the pieces as grown, not on
    // earlier merges, so the order of the borders does not matter.
    let root = |tallies: &[Tally], mut id: u16| {
        while tallies[id as usize].parent != id {
            id = tallies[id as usize].parent;
        }
        id
    };
    for e in borders.iter() {
        let smaller = tallies[e.a as usize].cells.min(tallies[e.b as usize].cells) as f32;
        let long = e.pairs as f32 >= config.merge_border * smaller.sqrt();
        if !long || e.core_sum / (e.pairs as f32) < config.merge_core {
            continue;
        }
        let (ra, rb) = (root(tallies, e.a), root(tallies, e.b));
        if ra == rb {
            continue;
        }
        let (keep, join) = (ra.min(rb) as usize, ra.max(rb) as usize);
        tallies[join].parent = keep as u16;
        tallies[keep].cells += tallies[join].cells;
        tallies[keep].prob_sum += tallies[join].prob_sum;
    }
    for id in 1..tallies.len() {
        let r = root(tallies, id as u16);
        tallies[id].parent = r;
    }
}

/// The label of one pixel from the labels and face logits of the four grid
/// cells around it (top-left, top-right, bottom-left, bottom-right), the
/// label of the cell it lies in (`own`), and its position `(fx, fy)` between
/// the cells' centres: see [`Segmenter::paint_labels`].
fn pixel_label(
    around: [u16; 4],
    own: u16,
    face: [f32; 4],
    (fx, fy): (f32, f32),
    face_logit: f32,
) -> u16 {
    if around.iter().all(|&a| a == around[0]) {
        // Inside an instance or the background: every labelled cell is a
        // face cell, so the interpolated logit would agree.
        return around[0];
    }
    let weights = [
        (1.0 - fx) * (1.0 - fy),
        fx * (1.0 - fy),
        (1.0 - fx) * fy,
        fx * fy,
    ];
    let logit: f32 = face.iter().zip(weights).map(|(f, w)| f * w).sum();
    if logit <= face_logit {
        0
    } else if own != 0 {
        own
    } else {
        around
            .into_iter()
            .zip(weights)
            .filter(|&(a, _)| a != 0)
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map_or(0, |(a, _)| a)
    }
}

/// Source taps for scaling `len` pixels starting at `start` to `out` samples,
/// with pixel centres aligned as cv2.resize INTER_LINEAR does.
fn bilinear_taps(start: u32, len: u32, out: usize) -> Vec<(u32, u32, f32)> {
    let scale = len as f32 / out as f32;
    (0..out)
        .map(|i| {
            let s = ((i as f32 + 0.5) * scale - 0.5).max(0.0);
            let i0 = (s.floor() as u32).min(len - 1);
            let i1 = (i0 + 1).min(len - 1);
            let f = if i0 == len - 1 { 0.0 } else { s - i0 as f32 };
            (start + i0, start + i1, f)
        })
        .collect()
}

/// The grid cell whose area covers each of `len` pixels.
fn nearest_cells(len: u32, cells: usize) -> Vec<u32> {
    (0..len)
        .map(|i| ((u64::from(i) * cells as u64) / u64::from(len)) as u32)
        .collect()
}

fn neighbours(cell: usize, w: usize, h: usize) -> [Option<usize>; 4] {
    let (x, y) = (cell % w, cell / w);
    [
        (x > 0).then(|| cell - 1),
        (x + 1 < w).then(|| cell + 1),
        (y > 0).then(|| cell - w),
        (y + 1 < h).then(|| cell + w),
    ]
}

fn logit(p: f32) -> f32 {
    (p / (1.0 - p)).ln()
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn taps_match_cv2_half_scale() {
        // cv2.resize to half size samples between each pixel pair.
        let taps = bilinear_taps(10, 8, 4);
        assert_eq!(taps[0], (10, 11, 0.5));
        assert_eq!(taps[3], (16, 17, 0.5));
    }

    #[test]
    fn taps_clamp_at_the_edges() {
        let taps = bilinear_taps(0, 4, 8);
        assert_eq!(taps[0], (0, 1, 0.0));
        assert_eq!(taps[7], (3, 3, 0.0));
    }

    #[test]
    fn border_pixels_follow_the_interpolated_face_logit() {
        // Left cells instance 1 (logit 3), right cells background (-1).
        let (around, face) = ([1, 0, 1, 0], [3.0, -1.0, 3.0, -1.0]);
        // A quarter of the way across: logit 2, on the face, in cell 1.
        assert_eq!(pixel_label(around, 1, face, (0.25, 0.5), 0.0), 1);
        // Past the zero crossing at 0.75 but still in the right cell: off.
        assert_eq!(pixel_label(around, 0, face, (0.8, 0.5), 0.0), 0);
        // Before the crossing but in the background cell: the nearest
        // labelled cell gives the label.
        assert_eq!(pixel_label(around, 0, face, (0.6, 0.5), 0.0), 1);
        // Four equal labels are taken as they are.
        assert_eq!(pixel_label([2; 4], 2, [0.5; 4], (0.5, 0.5), 0.0), 2);
    }

    #[test]
    fn nearest_cells_cover_the_grid_evenly() {
        assert_eq!(nearest_cells(6, 3), vec![0, 0, 1, 1, 2, 2]);
    }

    /// Logits for a w x h grid: face where `face(x, y)`, core where `core`.
    fn logits(
        (w, h): (usize, usize),
        face: impl Fn(usize, usize) -> bool,
        core: impl Fn(usize, usize) -> bool,
    ) -> Vec<f32> {
        let plane = |f: &dyn Fn(usize, usize) -> bool| -> Vec<f32> {
            (0..w * h)
                .map(|i| if f(i % w, i / w) { 4.0 } else { -4.0 })
                .collect()
        };
        [plane(&face), plane(&core)].concat()
    }

    /// Labels a grid whose cells are 4 x 4 image pixels.
    fn run_grid(
        logits: &[f32],
        size: (usize, usize),
        config: &SegmentConfig,
    ) -> (Vec<u16>, Vec<Tally>) {
        let mut buf = GridBuffers::new(size.0 * size.1);
        label_grid(logits, size, 16.0, config, &mut buf);
        (buf.grid, buf.tallies)
    }

    /// Two 6x6 faces side by side with no gap; cores 2x2 in each centre.
    fn touching_faces() -> ((usize, usize), Vec<f32>) {
        let size = (14, 8);
        let l = logits(
            size,
            |x, y| (1..13).contains(&x) && (1..7).contains(&y),
            |x, y| (x == 3 || x == 4 || x == 9 || x == 10) && (y == 3 || y == 4),
        );
        (size, l)
    }

    #[test]
    fn touching_faces_with_separate_cores_are_two_instances() {
        let (size, l) = touching_faces();
        let (grid, tallies) = run_grid(&l, size, &SegmentConfig::default());
        let at = |x: usize, y: usize| grid[y * size.0 + x];
        assert_eq!(at(1, 1), 1);
        assert_eq!(at(6, 6), 1);
        assert_eq!(at(7, 1), 2);
        assert_eq!(at(12, 6), 2);
        assert_eq!(at(0, 0), 0);
        // Each instance got exactly its 36 face cells.
        assert_eq!(tallies[1].cells, 36);
        assert_eq!(tallies[2].cells, 36);
    }

    #[test]
    fn instances_below_the_minimum_area_are_dropped() {
        // Each face is 36 cells of 16 px = 576 px.
        let (size, l) = touching_faces();
        let config = |min_area_px| SegmentConfig {
            min_area_px,
            ..SegmentConfig::default()
        };
        let (grid, _) = run_grid(&l, size, &config(576.0));
        assert_eq!(grid.iter().max(), Some(&2));
        let (grid, _) = run_grid(&l, size, &config(577.0));
        assert!(grid.iter().all(|&g| g == 0));
    }

    /// A 12x6 face at x 1..13, y 1..7 whose core logit is `core(x)` in rows
    /// 3 and 4 and -4 elsewhere.
    fn one_long_face(core: impl Fn(usize) -> f32) -> ((usize, usize), Vec<f32>) {
        let size = (14, 8);
        let face = |x: usize, y: usize| (1..13).contains(&x) && (1..7).contains(&y);
        let mut l = logits(size, face, |_, _| false);
        for y in 3..5 {
            for x in 1..13 {
                l[size.0 * size.1 + y * size.0 + x] = core(x);
            }
        }
        (size, l)
    }

    #[test]
    fn pieces_of_one_face_split_through_its_core_are_merged() {
        // Two cores on one face, apart, with a fair core probability (0.45)
        // between them: the border of the two grown pieces runs through the
        // middle of the face.
        let (size, l) = one_long_face(|x| match x {
            3 | 4 | 9 | 10 => 4.0,
            5..=8 => logit(0.45),
            _ => -4.0,
        });
        let merging = SegmentConfig {
            merge_core: 0.15,
            merge_border: 0.2,
            ..SegmentConfig::default()
        };
        let (grid, tallies) = run_grid(&l, size, &merging);
        assert_eq!(grid.iter().max(), Some(&1));
        assert_eq!(tallies[1].cells, 72);
        // The border is 6 cells, across columns 6 and 7; its mean core
        // probability is (2 * 0.45 + 4 * sigmoid(-4)) / 6, about 0.16.
        let strict = SegmentConfig {
            merge_core: 0.2,
            ..merging
        };
        let (grid, _) = run_grid(&l, size, &strict);
        assert_eq!(grid.iter().max(), Some(&2));
    }

    #[test]
    fn faces_without_a_core_and_lone_core_cells_are_dropped() {
        let size = (10, 10);
        // A face with no core at all, and one whose core is a single cell.
        let l = logits(
            size,
            |x, y| (x < 3 && y < 3) || (x > 5 && y > 5),
            |x, y| x == 8 && y == 8,
        );
        let config = SegmentConfig {
            min_area_px: 0.0,
            ..SegmentConfig::default()
        };
        let (grid, _) = run_grid(&l, size, &config);
        assert!(grid.iter().all(|&g| g == 0));
    }

    #[test]
    fn config_rejects_bad_thresholds() {
        let bad = SegmentConfig {
            face_threshold: 1.0,
            ..SegmentConfig::default()
        };
        assert!(
            matches!(bad.validate(), Err(SegmentError::Config(m)) if m.contains("face_threshold"))
        );
        let bad = SegmentConfig {
            min_core_cells: 1,
            ..SegmentConfig::default()
        };
        assert!(bad.validate().is_err());
        let bad = SegmentConfig {
            min_area_px: f32::NAN,
            ..SegmentConfig::default()
        };
        assert!(
            matches!(bad.validate(), Err(SegmentError::Config(m)) if m.contains("min_area_px"))
        );
    }
}
