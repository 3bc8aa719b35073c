//! The perception chain of one picking cycle (method.md A, steps 1-8):
//! rectify both images, match them, segment the left one, then fuse, find
//! corners and angles, estimate contacts and choose the pick.
//!
//! Everything a frame needs is allocated in [`Perception::new`], for one
//! image size and band, so a steady-state cycle allocates nothing but what
//! the plan's rows grow into on the first frames. Masks and disparities
//! share the left rectified image's pixels, so segmentation runs on the
//! rectified left image, on a persistent thread of its own while the right
//! image is rectified and the pair matched (the results are those of the
//! sequential chain: segmentation reads nothing else).

use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, SyncSender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use calib::StereoRig;

use crate::config::{Config, EndEffector, StereoResolution};
use crate::plan::contacts::{self, GripperParams, SuctionParams};
use crate::plan::select::{self, NoPick, Pick, Status, Why};
use crate::plan::{Plan, PlanError, PlanParams, Planner, Row, Tool};
use crate::vision::corners::GrayView;
use crate::vision::depth::Reprojector;
use crate::vision::fuse::FuseParams;
use crate::vision::fuse::{DisparityView, PointMap};
use crate::vision::instance::Instance;
use crate::vision::rectify::{
    Rectification, RectifyError, RemapTable, WorkingVolume, DEFAULT_ALPHA,
};
use crate::vision::segment::{SegmentConfig, SegmentError, Segmenter};
use crate::vision::stereo::{FlatPenalties, Resolution, StereoError, StereoMatcher, StereoParams};

/// Pixels of margin around the working volume's projection and band.
const VOLUME_MARGIN_PX: f64 = 8.0;

#[derive(Debug, thiserror::Error)]
pub enum PerceptionError {
    #[error("rectification: {0}")]
    Rectify(#[from] RectifyError),
    #[error("stereo: {0}")]
    Stereo(#[from] StereoError),
    #[error("segmentation: {0}")]
    Segment(#[from] SegmentError),
    #[error("plan: {0}")]
    Plan(#[from] PlanError),
    #[error("the segmentation thread has stopped")]
    SegmentThread,
    #[error("frame is {got:?} px, the calibration is {expected:?} px")]
    FrameSize {
        got: [usize; 2],
        expected: [usize; 2],
    },
}

/// Wall time of each stage of the last frame. Segmentation runs on its own
/// thread while the right image is rectified and matched, so the stages
/// overlap and `total` is less than their sum.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct StageTimes {
    /// Both images.
    pub rectify: Duration,
    pub stereo: Duration,
    /// On the segmentation thread, from its start to its result.
    pub segment: Duration,
    /// Fusion, corners, angles, contacts and selection.
    pub plan: Duration,
    /// Capture to plan: the whole of [`Perception::perceive`].
    pub total: Duration,
}

impl StageTimes {
    pub fn total(&self) -> Duration {
        self.total
    }
}

/// The perception chain's settings, as the cell configuration gives them.
pub struct PerceptionSettings {
    pub volume: WorkingVolume,
    pub stereo: StereoParams,
    pub segment: SegmentConfig,
    pub plan: PlanParams,
}

impl PerceptionSettings {
    pub fn from_config(config: &Config, rig: &StereoRig) -> PerceptionSettings {
        let bin = &config.bin;
        // 5 and 10 mm cubes are told apart by their image size: the split
        // is a 7.5 mm edge seen at the bin floor's distance.
        let floor = nalgebra::Point3::new(bin.centre_mm[0], bin.centre_mm[1], rig.stage_z_mm);
        let distance = (rig.cell_from_left.translation.vector - floor.coords).norm();
        let split_side_px = (rig.left.intrinsics.fx * 7.5 / distance) as f32;
        let workpiece = &config.workpiece;
        let edges_mm: Vec<f32> = workpiece.edges_mm().map(|e| e as f32).collect();
        // Deep enough for the smallest configured size.
        let smallest = edges_mm.iter().copied().fold(f32::MAX, f32::min);
        let largest = workpiece.edges_mm().fold(0.0, f64::max);
        let tool = match config.arm.end_effector {
            EndEffector::Gripper => Tool::Gripper(GripperParams {
                jaw_width_mm: config.gripper.jaw_width_mm as f32,
                jaw_depth_mm: config.gripper.jaw_depth_mm as f32,
                jaw_height_mm: config.gripper.jaw_height_mm as f32,
                opening_mm: config.gripper.opening_mm as f32,
                grasp_depth_mm: smallest / 2.0,
                ..GripperParams::default()
            }),
            EndEffector::Suction => Tool::Suction(SuctionParams {
                cup_diameter_mm: config.suction.cup_diameter_mm as f32,
                clearance_mm: config.suction.clearance_mm as f32,
                max_tilt_deg: config.suction.max_tilt_deg as f32,
            }),
        };
        PerceptionSettings {
            // From the floor to the rim, and higher: a stack may stand up to
            // two edges above a shallow bin's rim.
            volume: WorkingVolume::rectangle(
                bin.centre_mm,
                bin.size_mm,
                0.0,
                bin.wall_mm.max(3.0 * largest) + 2.0 * largest,
            ),
            stereo: StereoParams {
                p1: config.stereo.p1,
                p2: config.stereo.p2,
                flat: (config.stereo.flat_step > 0).then_some(FlatPenalties {
                    step: config.stereo.flat_step,
                    p1: config.stereo.flat_p1,
                    p2: config.stereo.flat_p2,
                }),
                uniqueness_percent: config.stereo.uniqueness,
                threads: 2,
                resolution: match config.stereo.resolution {
                    StereoResolution::Full => Resolution::Full,
                    StereoResolution::Half => Resolution::Half,
                },
                ..StereoParams::default()
            },
            segment: SegmentConfig {
                min_score: config.segment.min_score,
                split_side_px,
                ..SegmentConfig::default()
            },
            plan: PlanParams {
                fuse: FuseParams {
                    bin_width_mm: config.fusion.bin_width_mm as f32,
                    min_valid_pixels: config.fusion.min_valid_pixels as usize,
                    min_confidence: config.fusion.min_confidence as f32,
                    border_margin_px: border_margin_px(config.stereo.resolution),
                    ..FuseParams::default()
                },
                tool,
                bin: contacts::Bin {
                    centre_mm: bin.centre_mm.map(|v| v as f32),
                    size_mm: bin.size_mm.map(|v| v as f32),
                    wall_mm: bin.wall_mm as f32,
                },
                edges_mm,
                edge_tolerance_mm: workpiece.edge_tolerance_mm as f32,
                ..PlanParams::default()
            },
        }
    }
}

/// The census window's half width and height in full-resolution pixels:
/// how far the matcher reaches across a mask's border
/// ([`FuseParams::border_margin_px`]).
fn border_margin_px(resolution: StereoResolution) -> [u32; 2] {
    use crate::vision::stereo::census::{HALF_H, HALF_W};
    let scale = match resolution {
        StereoResolution::Full => 1,
        StereoResolution::Half => 2,
    };
    [HALF_W * scale, HALF_H * scale].map(|m| m as u32)
}

/// The cell-frame geometry of the rectified left image.
impl PointMap for Reprojector {
    fn point(&self, u: f32, v: f32, disp16: u16) -> Option<[f32; 3]> {
        let p = self.cell_point(f64::from(u), f64::from(v), disp16)?;
        Some([p.x as f32, p.y as f32, p.z as f32])
    }
}

/// One frame for the segmentation thread: the rectified left image (shared
/// with the stereo matcher, read only) and the instance buffers to fill.
struct SegmentJob {
    image: Arc<Vec<u8>>,
    instances: Vec<Instance>,
}

/// The thread's answer: the buffers back, filled, and the time it took.
struct SegmentDone {
    instances: Vec<Instance>,
    result: Result<Duration, SegmentError>,
}

/// The segmenter on a persistent thread of its own. Jobs and answers pass
/// through one-slot channels, which allocate nothing per frame; the
/// buffers travel with them and come back, so nothing is copied either.
struct SegmentThread {
    jobs: Option<SyncSender<SegmentJob>>,
    done: Receiver<SegmentDone>,
    thread: Option<JoinHandle<()>>,
}

impl SegmentThread {
    /// Load the model on a new thread; its load error is returned here.
    fn start(
        model: &Path,
        config: SegmentConfig,
        width: u32,
        height: u32,
    ) -> Result<SegmentThread, PerceptionError> {
        let (jobs, job_rx) = mpsc::sync_channel::<SegmentJob>(1);
        let (done_tx, done) = mpsc::sync_channel::<SegmentDone>(1);
        let (ready_tx, ready) = mpsc::sync_channel::<Result<(), SegmentError>>(1);
        let model: PathBuf = model.to_owned();
        let thread = std::thread::Builder::new()
            .name("pickcell-segment".into())
            .spawn(move || {
                let mut segmenter = match Segmenter::load(&model, config, width, height) {
                    Ok(s) => {
                        let _ = ready_tx.send(Ok(()));
                        s
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                for SegmentJob {
                    image,
                    mut instances,
                } in job_rx
                {
                    let started = Instant::now();
                    let result = segmenter.segment(&image).map(|found| {
                        let found = found.instances;
                        instances.truncate(found.len());
                        for (kept, new) in instances.iter_mut().zip(found) {
                            // Reuses the mask's buffer.
                            kept.clone_from(new);
                        }
                        let kept = instances.len();
                        instances.extend_from_slice(&found[kept..]);
                        started.elapsed()
                    });
                    // Let go of the image before answering, so that the
                    // caller holds the only handle again.
                    drop(image);
                    if done_tx.send(SegmentDone { instances, result }).is_err() {
                        return;
                    }
                }
            })
            .map_err(|_| PerceptionError::SegmentThread)?;
        ready.recv().map_err(|_| PerceptionError::SegmentThread)??;
        Ok(SegmentThread {
            jobs: Some(jobs),
            done,
            thread: Some(thread),
        })
    }

    fn submit(&self, job: SegmentJob) -> Result<(), PerceptionError> {
        let jobs = self.jobs.as_ref().ok_or(PerceptionError::SegmentThread)?;
        jobs.send(job).map_err(|_| PerceptionError::SegmentThread)
    }

    fn wait(&self) -> Result<SegmentDone, PerceptionError> {
        self.done.recv().map_err(|_| PerceptionError::SegmentThread)
    }
}

impl Drop for SegmentThread {
    fn drop(&mut self) {
        // Closing the job channel ends the thread's loop.
        self.jobs = None;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

pub struct Perception {
    width: usize,
    height: usize,
    maps: (RemapTable, RemapTable),
    /// Shared with the segmentation thread during a frame; unique between
    /// frames.
    rect_left: Arc<Vec<u8>>,
    rect_right: Vec<u8>,
    matcher: StereoMatcher,
    disparity: Vec<u16>,
    segmenter: SegmentThread,
    // The last frame's instances, copied out of the segmenter's pool into
    // buffers reused from frame to frame.
    instances: Vec<Instance>,
    planner: Planner,
    reprojector: Reprojector,
    plan: Plan,
    times: StageTimes,
}

impl Perception {
    /// Set up for the rig's image size; the band and region of interest are
    /// derived from the working volume (the bin from floor to rim).
    pub fn new(
        rig: &StereoRig,
        settings: PerceptionSettings,
        model: &Path,
    ) -> Result<Perception, PerceptionError> {
        let PerceptionSettings {
            volume,
            stereo,
            segment,
            plan,
        } = settings;
        let volume = &volume;
        let mut rect = Rectification::new(rig, DEFAULT_ALPHA)?;
        let (band, roi) = rect.fit_working_volume(rig, volume, VOLUME_MARGIN_PX)?;
        let (width, height) = (rig.left.width as usize, rig.left.height as usize);
        let matcher = StereoMatcher::new(width, height, band, roi, stereo)?;
        let segmenter = SegmentThread::start(model, segment, rig.left.width, rig.left.height)?;
        let mut planner = Planner::new(plan)?;
        planner.size_for(width, height);
        Ok(Perception {
            width,
            height,
            maps: rect.maps(rig),
            rect_left: Arc::new(vec![0; width * height]),
            rect_right: vec![0; width * height],
            matcher,
            disparity: vec![0; width * height],
            segmenter,
            instances: Vec::new(),
            planner,
            reprojector: Reprojector::new(rig, &rect),
            plan: Plan::default(),
            times: StageTimes::default(),
        })
    }

    /// Run the whole chain on one raw (unrectified) intensity pair.
    pub fn perceive(&mut self, left: &[u8], right: &[u8]) -> Result<&Plan, PerceptionError> {
        let n = self.width * self.height;
        if left.len() != n || right.len() != n {
            return Err(PerceptionError::FrameSize {
                got: [left.len(), right.len()],
                expected: [self.width, self.height],
            });
        }
        let t0 = Instant::now();
        // The segmentation thread gave its handle back with its last answer.
        let rect_left = Arc::get_mut(&mut self.rect_left).ok_or(PerceptionError::SegmentThread)?;
        self.maps.0.apply(left, rect_left);
        let t1 = Instant::now();
        // Segmentation needs only the left image: it runs while the right
        // one is rectified and the pair matched.
        self.segmenter.submit(SegmentJob {
            image: Arc::clone(&self.rect_left),
            instances: std::mem::take(&mut self.instances),
        })?;
        let t2 = Instant::now();
        self.maps.1.apply(right, &mut self.rect_right);
        let t3 = Instant::now();
        let stereo = self
            .matcher
            .compute(&self.rect_left, &self.rect_right, &mut self.disparity);
        let t4 = Instant::now();
        // Always collect the answer, even after a stereo error, so that the
        // buffers are back for the next frame.
        let done = self.segmenter.wait()?;
        self.instances = done.instances;
        stereo?;
        let segment = done.result?;
        let t5 = Instant::now();
        let image =
            GrayView::new(self.width, self.height, &self.rect_left).expect("sized at start-up");
        let disparity = DisparityView::new(self.width, self.height, &self.disparity)
            .expect("sized at start-up");
        self.planner.plan(
            image,
            &disparity,
            &self.reprojector,
            &self.instances,
            &mut self.plan,
        )?;
        let t6 = Instant::now();
        self.times = StageTimes {
            rectify: (t1 - t0) + (t3 - t2),
            stereo: t4 - t3,
            segment,
            plan: t6 - t5,
            total: t6 - t0,
        };
        Ok(&self.plan)
    }

    pub fn times(&self) -> StageTimes {
        self.times
    }

    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Rule out the workpieces the cell gave up on (their places in the
    /// cell frame, mm) and choose again among the rest.
    pub fn exclude(&mut self, places: &[[f32; 2]], within_mm: f32) {
        let mut changed = false;
        for row in &mut self.plan.rows {
            let near = row.face().is_some_and(|f| {
                places
                    .iter()
                    .any(|p| (f.centre_mm[0] - p[0]).hypot(f.centre_mm[1] - p[1]) < within_mm)
            });
            if near {
                row.status = Status::Unpickable(Why::Skipped);
                changed = true;
            }
        }
        if changed {
            let params = self.planner.params();
            self.plan.choice = select::choose(&self.plan.rows, &params.tool, params.bin.centre_mm);
        }
    }

    /// Choose again, passing each choice to `accept`, which rules out what
    /// the cell cannot do ([`select::choose_accepted`]).
    pub fn choose_accepted<T>(
        &mut self,
        accept: impl FnMut(&Row, &Pick) -> Result<T, Why>,
    ) -> Result<T, NoPick> {
        let params = self.planner.params();
        let (choice, accepted) = select::choose_accepted(
            &mut self.plan.rows,
            &params.tool,
            params.bin.centre_mm,
            accept,
        );
        self.plan.choice = choice;
        accepted
    }

    /// The left camera's rectification (rectified pixel to raw pixel).
    pub fn left_remap(&self) -> &RemapTable {
        &self.maps.0
    }

    /// The last frame's rectified left image (what masks and corners refer to).
    pub fn rectified_left(&self) -> &[u8] {
        &self.rect_left
    }

    /// The last frame's top-face instances, in the order of the plan's rows.
    pub fn instances(&self) -> &[Instance] {
        &self.instances
    }

    /// Rectified-left pixel and disparity to cell frame.
    pub fn point_map(&self) -> &Reprojector {
        &self.reprojector
    }

    pub fn disparity(&self) -> &[u16] {
        &self.disparity
    }

    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The Harris candidates of the last frame, per instance.
    pub fn planner(&self) -> &Planner {
        &self.planner
    }
}
