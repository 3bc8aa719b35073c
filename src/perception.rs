//! The perception chain of one picking cycle (method.md A, steps 1-8):
//! rectify both images, match them, segment the left one, then fuse, find
//! corners and angles, estimate contacts and choose the pick.
//!
//! Everything a frame needs is allocated in [`Perception::new`], for one
//! image size and band, so a steady-state cycle allocates nothing but what
//! the plan's rows grow into on the first frames. Masks and disparities
//! share the left rectified image's pixels, so segmentation runs on the
//! rectified left image.

use std::path::Path;
use std::time::{Duration, Instant};

use calib::StereoRig;

use crate::config::{Config, EndEffector};
use crate::plan::contacts::{GripperParams, SuctionParams};
use crate::plan::select::{self, Status, Why};
use crate::plan::{Plan, PlanError, PlanParams, Planner, Tool};
use crate::vision::corners::GrayView;
use crate::vision::depth::Reprojector;
use crate::vision::fuse::FuseParams;
use crate::vision::fuse::{DisparityView, PointMap};
use crate::vision::instance::Instance;
use crate::vision::rectify::{
    Rectification, RectifyError, RemapTable, WorkingVolume, DEFAULT_ALPHA,
};
use crate::vision::segment::{SegmentConfig, SegmentError, Segmenter};
use crate::vision::stereo::{StereoError, StereoMatcher, StereoParams};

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
    #[error("frame is {got:?} px, the calibration is {expected:?} px")]
    FrameSize {
        got: [usize; 2],
        expected: [usize; 2],
    },
}

/// Wall time of each stage of the last frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct StageTimes {
    pub rectify: Duration,
    pub stereo: Duration,
    pub segment: Duration,
    /// Fusion, corners, angles, contacts and selection.
    pub plan: Duration,
}

impl StageTimes {
    pub fn total(&self) -> Duration {
        self.rectify + self.stereo + self.segment + self.plan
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
        let edge = config.workpiece.edge_mm as f32;
        let tool = match config.arm.end_effector {
            EndEffector::Gripper => Tool::Gripper(GripperParams {
                jaw_width_mm: config.gripper.jaw_width_mm as f32,
                jaw_depth_mm: config.gripper.jaw_depth_mm as f32,
                jaw_height_mm: config.gripper.jaw_height_mm as f32,
                opening_mm: config.gripper.opening_mm as f32,
                grasp_depth_mm: edge / 2.0,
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
                bin.wall_mm.max(3.0 * config.workpiece.edge_mm) + 2.0 * config.workpiece.edge_mm,
            ),
            stereo: StereoParams {
                p1: config.stereo.p1,
                p2: config.stereo.p2,
                uniqueness_percent: config.stereo.uniqueness,
                threads: 2,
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
                    ..FuseParams::default()
                },
                tool,
                bin_centre_mm: [bin.centre_mm[0] as f32, bin.centre_mm[1] as f32],
                ..PlanParams::default()
            },
        }
    }
}

/// The cell-frame geometry of the rectified left image.
impl PointMap for Reprojector {
    fn point(&self, u: f32, v: f32, disp16: u16) -> Option<[f32; 3]> {
        let p = self.cell_point(f64::from(u), f64::from(v), disp16)?;
        Some([p.x as f32, p.y as f32, p.z as f32])
    }
}

pub struct Perception {
    width: usize,
    height: usize,
    maps: (RemapTable, RemapTable),
    rect_left: Vec<u8>,
    rect_right: Vec<u8>,
    matcher: StereoMatcher,
    disparity: Vec<u16>,
    segmenter: Segmenter,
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
        let segmenter = Segmenter::load(model, segment, rig.left.width, rig.left.height)?;
        Ok(Perception {
            width,
            height,
            maps: rect.maps(rig),
            rect_left: vec![0; width * height],
            rect_right: vec![0; width * height],
            matcher,
            disparity: vec![0; width * height],
            segmenter,
            instances: Vec::new(),
            planner: Planner::new(plan)?,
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
        self.maps.0.apply(left, &mut self.rect_left);
        self.maps.1.apply(right, &mut self.rect_right);
        let t1 = Instant::now();
        self.matcher
            .compute(&self.rect_left, &self.rect_right, &mut self.disparity)?;
        let t2 = Instant::now();
        let segmentation = self.segmenter.segment(&self.rect_left)?;
        let found = segmentation.instances;
        self.instances.truncate(found.len());
        for (kept, new) in self.instances.iter_mut().zip(found) {
            // Field by field: a derived clone_from would reallocate the mask.
            kept.id = new.id;
            kept.class = new.class;
            kept.score = new.score;
            kept.bbox = new.bbox;
            kept.mask
                .refill(new.mask.bbox(), |x, y| new.mask.contains(x, y));
        }
        self.instances
            .extend_from_slice(&found[self.instances.len()..]);
        let t3 = Instant::now();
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
        let t4 = Instant::now();
        self.times = StageTimes {
            rectify: t1 - t0,
            stereo: t2 - t1,
            segment: t3 - t2,
            plan: t4 - t3,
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
            self.plan.choice = select::choose(&self.plan.rows, &params.tool, params.bin_centre_mm);
        }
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
