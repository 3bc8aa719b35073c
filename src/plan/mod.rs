//! The picking plan (method.md A.7 and A.8): from the instances of one
//! frame, their fused faces and angles, estimate contacts and choose the
//! workpiece to take. [`Planner`] runs fusion, Harris, angle, contacts and
//! selection on one frame; [`table`] and [`overlay`] present the result.
//!
//! Pure computation: the caller supplies the rectified left image, the
//! disparity, the point map and the instances.

pub mod centre;
pub mod contacts;
pub mod overlay;
pub mod select;
pub mod spill;
pub mod table;

use crate::vision::angle::{self, AngleFailure, AngleParams, AngleScratch, EdgeAngle};
use crate::vision::corners::{self, Corner, CornerError, GrayView, Harris, HarrisParams};
use crate::vision::fuse::{
    inside_border, DepthFlag, DisparityView, FaceDepth, FuseError, FuseParams, FusedFace, Fuser,
    PointMap, HIGHER_INSIDE_SHARE, INVALID_DISPARITY,
};
use crate::vision::instance::{CubeClass, Instance, Mask, Span};
use crate::vision::layers::{classify_edge, layer_of};
use contacts::{
    ContactError, Contacts, Footprint, GripperParams, Obstacle, SuctionParams, Target, Thing,
};
use select::{Choice, Status};

/// The end effector in use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Tool {
    Gripper(GripperParams),
    Suction(SuctionParams),
}

impl Tool {
    /// Largest face tilt the tool can still take, degrees.
    pub fn max_tilt_deg(&self) -> f32 {
        match self {
            Tool::Gripper(g) => g.max_tilt_deg,
            Tool::Suction(s) => s.max_tilt_deg,
        }
    }
}

/// Everything the plan stage is configured with.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanParams {
    pub fuse: FuseParams,
    pub harris: HarrisParams,
    pub angle: AngleParams,
    pub tool: Tool,
    /// The bin: its walls are obstacles, and its centre is the tie-break's
    /// reference point.
    pub bin: contacts::Bin,
    /// The workpiece edges the cell is configured for, mm
    /// ([`classify_edge`]); empty: the segmenter's class decides.
    pub edges_mm: Vec<f32>,
    /// Slack of the size classification, mm.
    pub edge_tolerance_mm: f32,
}

impl Default for PlanParams {
    fn default() -> Self {
        Self {
            fuse: FuseParams::default(),
            harris: HarrisParams::default(),
            angle: AngleParams::default(),
            tool: Tool::Gripper(GripperParams::default()),
            // No walls: a bare stage.
            bin: contacts::Bin {
                centre_mm: [200.0, 0.0],
                size_mm: [120.0, 100.0],
                wall_mm: 0.0,
            },
            edges_mm: Vec::new(),
            edge_tolerance_mm: 1.5,
        }
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PlanError {
    #[error(transparent)]
    Fuse(#[from] FuseError),
    #[error(transparent)]
    Corners(#[from] CornerError),
    #[error(transparent)]
    Tool(#[from] ContactError),
    #[error("left image is {image:?} px but the disparity is {disparity:?} px")]
    SizeMismatch {
        image: [usize; 2],
        disparity: [usize; 2],
    },
}

/// One workpiece of the plan: one row of the plan table.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The instance's id (the table's `No`).
    pub no: u32,
    /// The segmenter's class.
    pub class: CubeClass,
    /// The workpiece's edge, mm: the configured one, or of several the one
    /// its measured size fits ([`classify_edge`]); the segmenter's class
    /// where no edge is configured.
    pub edge_mm: f32,
    /// The fused face; its `centre_mm` is the whole face's centre
    /// ([`centre::FaceExtent::whole_centre`]) where the angle is known.
    pub depth: FaceDepth,
    /// Estimated layer (EL), when the face has a depth.
    pub layer: Option<u32>,
    /// What of the face is in view, when its depth and angle are known.
    pub visible: Option<centre::Visible>,
    /// Face angle in the image (estimator output).
    pub image_angle: Result<EdgeAngle, AngleFailure>,
    /// Face angle in the cell frame, [0, 90) degrees, when both the depth
    /// and the image angle are known.
    pub angle_deg: Option<f32>,
    /// `None` where they cannot be estimated (no depth; for the gripper,
    /// no angle).
    pub contacts: Option<Contacts>,
    pub status: Status,
}

impl Row {
    pub fn face(&self) -> Option<&FusedFace> {
        match &self.depth {
            FaceDepth::Fused(face) => Some(face),
            FaceDepth::Flagged(_) => None,
        }
    }
}

/// A picking plan for one frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Plan {
    pub rows: Vec<Row>,
    pub choice: Choice,
}

/// Runs the plan stage, keeping its buffers from frame to frame.
#[derive(Debug)]
pub struct Planner {
    params: PlanParams,
    fuser: Fuser,
    harris: Harris,
    candidates: Vec<Corner>,
    per_instance: Vec<Vec<Corner>>,
    scratch: AngleScratch,
    /// The mask of the instance being planned, less its pixels off the face
    /// (and, where it has taken in a neighbour's face, cut to the face).
    face_mask: Mask,
    /// `face_mask` before that cut.
    uncut_mask: Mask,
    /// The pixels with depth on the face of the instance being planned, and
    /// their convex hull ([`taken_in`]).
    on_face_px: Vec<[f64; 2]>,
    hull: Vec<[f64; 2]>,
    obstacles: Vec<Obstacle>,
    /// Per row without depth, the bound on its top from the half-occlusion
    /// it lies in ([`hidden_top`]).
    hidden_tops: Vec<Option<f32>>,
    /// The rows with a fused face, and its disparity.
    faces: Vec<(usize, u16)>,
    /// One image row's runs of those faces ([`face_runs`]).
    runs: Vec<(u32, u32, u16)>,
    spill: spill::SpillCheck,
    /// The rows whose depths are another's.
    spilled: Vec<(usize, spill::Spill)>,
}

impl Planner {
    pub fn new(params: PlanParams) -> Result<Self, PlanError> {
        if let Tool::Gripper(g) = &params.tool {
            g.check()?;
        }
        Ok(Self {
            fuser: Fuser::new(params.fuse.clone())?,
            harris: Harris::new(params.harris)?,
            spill: spill::SpillCheck::new(
                params.fuse.border_margin_px[0],
                params.tool.max_tilt_deg(),
            ),
            params,
            candidates: Vec::new(),
            per_instance: Vec::new(),
            scratch: AngleScratch::default(),
            face_mask: Mask::new(),
            uncut_mask: Mask::new(),
            on_face_px: Vec::new(),
            hull: Vec::new(),
            obstacles: Vec::new(),
            hidden_tops: Vec::new(),
            faces: Vec::new(),
            runs: Vec::new(),
            spilled: Vec::new(),
        })
    }

    pub fn params(&self) -> &PlanParams {
        &self.params
    }

    /// Allocate the frame-sized buffers for `width` x `height` images now
    /// rather than on the first frame.
    pub fn size_for(&mut self, width: usize, height: usize) {
        self.harris.size_for(width, height);
    }

    /// Per row of the last plan, the top that the half-occlusion it lies in
    /// gave a row without depth ([`hidden_top`]; for the bench, which checks
    /// them against the truth).
    pub fn hidden_tops(&self) -> &[Option<f32>] {
        &self.hidden_tops
    }

    /// The Harris candidates of the last frame, per instance (for the overlay).
    pub fn corners(&self) -> &[Vec<Corner>] {
        &self.per_instance
    }

    /// Plan one frame into `plan` (its rows are replaced).
    pub fn plan(
        &mut self,
        image: GrayView<'_>,
        disparity: &DisparityView<'_>,
        map: &impl PointMap,
        instances: &[Instance],
        plan: &mut Plan,
    ) -> Result<(), PlanError> {
        if [image.width(), image.height()] != [disparity.width(), disparity.height()] {
            return Err(PlanError::SizeMismatch {
                image: [image.width(), image.height()],
                disparity: [disparity.width(), disparity.height()],
            });
        }
        // Only candidates inside masks are used: the response inside the
        // instances' boxes is enough.
        self.harris
            .response_in(image, instances.iter().map(|inst| inst.bbox));
        self.harris.candidates(&mut self.candidates);
        corners::assign_to_instances(&self.candidates, instances, &mut self.per_instance);
        plan.rows.clear();
        // An occluder lies within the largest edge of the side it hides.
        let reach_mm = self
            .params
            .edges_mm
            .iter()
            .copied()
            .fold(CubeClass::Edge10.edge_mm(), f32::max);
        // A top face lies at least half an edge above the stage (a cube
        // lying on it, tilted as far as a top face can be); lower, the
        // mask's depths are a neighbour's or the floor's. The smallest
        // configured workpiece decides (of the classes, where none is), as
        // the face's own size is not known yet.
        let least_mm = self
            .params
            .edges_mm
            .iter()
            .copied()
            .reduce(f32::min)
            .unwrap_or(CubeClass::Edge5.edge_mm())
            / 2.0;
        let limit_deg = self.params.tool.max_tilt_deg();
        for (inst, corners) in instances.iter().zip(&self.per_instance) {
            let mut depth = self.fuser.fuse(inst, disparity, map)?;
            if let FaceDepth::Fused(face) = depth {
                // The next layer begins half an edge higher.
                let (at_height, higher) = self.fuser.inside_at_and_above(face.z_mm, least_mm);
                if face.z_mm < least_mm {
                    depth = FaceDepth::Flagged(DepthFlag::BelowTopFaces {
                        z_mm: face.z_mm,
                        min_mm: least_mm,
                    });
                } else if higher >= self.params.fuse.min_valid_pixels
                    && higher as f32 >= HIGHER_INSIDE_SHARE * at_height as f32
                {
                    depth = FaceDepth::Flagged(DepthFlag::HigherInside {
                        z_mm: face.z_mm,
                        higher,
                        at_height,
                    });
                }
            }
            let face = match &depth {
                FaceDepth::Fused(face) => Some(*face),
                FaceDepth::Flagged(_) => None,
            };
            // The angle is read from the face's own outline: mask pixels
            // whose depth puts them off the face are left out. Where a lower
            // neighbour's visible part was merged into the mask, its edges
            // gave the face the neighbour's angle. A mask that has taken in a
            // neighbour's face is cut to the hull of its on-face depths, and
            // that is the face whose extent is measured too.
            let (outline, extent_mask) = match &face {
                Some(f) => {
                    let on_face = &mut self.on_face_px;
                    on_face.clear();
                    let (mut off, mut blind) = (0, 0);
                    self.face_mask.refill(inst.bbox, |u, v| {
                        if !inst.mask.contains(u, v) {
                            return false;
                        }
                        match centre::on_face(f.z_mm, u, v, disparity, map) {
                            Some(true) => {
                                on_face.push([f64::from(u), f64::from(v)]);
                                true
                            }
                            Some(false) => {
                                off += 1;
                                false
                            }
                            None => {
                                blind += 1;
                                true
                            }
                        }
                    });
                    let min = self.params.fuse.min_valid_pixels;
                    let on = self.on_face_px.len();
                    let by_depths = taken_in(off, min, on);
                    let merged = (by_depths || taken_in(blind, min, on))
                        && on >= 3
                        && {
                            angle::convex_hull(&mut self.on_face_px, &mut self.hull);
                            self.hull.len() >= 3
                        }
                        && (by_depths || {
                            let unseen = seen_without_depth(
                                &inst.mask,
                                &self.hull,
                                f.centre_disp16,
                                disparity,
                            );
                            taken_in(unseen, min, on)
                        });
                    if merged {
                        std::mem::swap(&mut self.face_mask, &mut self.uncut_mask);
                        let (uncut, hull) = (&self.uncut_mask, &self.hull);
                        self.face_mask.refill(inst.bbox, |u, v| {
                            uncut.contains(u, v) && within_hull(hull, u, v, HULL_MARGIN_PX)
                        });
                    }
                    let extent_mask = if merged { &self.face_mask } else { &inst.mask };
                    (&self.face_mask, extent_mask)
                }
                None => (&inst.mask, &inst.mask),
            };
            let image_angle = angle::estimate(
                &self.params.angle,
                image,
                outline,
                corners,
                &mut self.scratch,
            );
            let angle_deg = match (&face, &image_angle) {
                (Some(face), Ok(a)) => cell_angle(face, a, map),
                _ => None,
            };
            let extent = match (&face, angle_deg, &image_angle) {
                (Some(face), Some(a), Ok(lines)) => centre::FaceExtent::measure(
                    face,
                    a,
                    lines,
                    reach_mm,
                    extent_mask,
                    disparity,
                    map,
                ),
                _ => None,
            };
            let edge_mm = self.edge_of(inst, face.as_ref(), extent.as_ref());
            // A face cut short by nothing, tilted past the tool's limit at a
            // height between layers, is a surface the matcher invented over a
            // low-texture sliver (docs/plan-bench.md, session 15). No one of
            // the three is reason enough: the segmenter finds some faces only
            // in part, and a sliver's plane fit tilts 15-20 deg on faces at
            // their right height; a cube leaning on the pile shows a real
            // tilted face between layers, but whole or cut by its occluder.
            let uncut = match (&face, &extent) {
                (Some(f), Some(e))
                    if f.tilt_deg > limit_deg
                        && between_layers(f.z_mm, edge_mm)
                        && e.cut_by_nothing(edge_mm) =>
                {
                    Some(DepthFlag::TiltedUncut {
                        z_mm: f.z_mm,
                        tilt_deg: f.tilt_deg,
                        limit_deg,
                    })
                }
                _ => None,
            };
            let (face, extent, angle_deg) = match uncut {
                Some(flag) => {
                    depth = FaceDepth::Flagged(flag);
                    (None, None, None)
                }
                None => (face, extent, angle_deg),
            };
            // The tool goes to the whole face's centre, not the centroid of
            // its visible part.
            if let (FaceDepth::Fused(face), Some(extent)) = (&mut depth, &extent) {
                face.centre_mm = extent.whole_centre(edge_mm);
            }
            plan.rows.push(Row {
                no: inst.id,
                class: inst.class,
                edge_mm,
                depth,
                layer: face.map(|f| layer_of(f.z_mm, edge_mm)),
                visible: extent.map(|e| e.visible()),
                image_angle,
                angle_deg,
                contacts: None,
                // Set below, once every row's contacts are known.
                status: Status::Pickable { free_ways: 0 },
            });
        }
        // Decided on every row before any is changed, so that the order of
        // the rows does not matter.
        self.spilled.clear();
        for i in 0..plan.rows.len() {
            let owner = self
                .spill
                .owner_of_depths(&plan.rows, instances, i, disparity, map);
            self.spilled.extend(owner.map(|s| (i, s)));
        }
        for &(i, s) in &self.spilled {
            let row = &mut plan.rows[i];
            row.depth = FaceDepth::Flagged(DepthFlag::OnNeighboursFace { no: s.owner });
            row.layer = None;
            row.visible = None;
            row.angle_deg = None;
        }
        self.faces.clear();
        let faced = plan.rows.iter().enumerate();
        self.faces
            .extend(faced.filter_map(|(k, row)| Some((k, row.face()?.centre_disp16))));
        self.hidden_tops.clear();
        for (row, inst) in plan.rows.iter().zip(instances) {
            let top = match row.face() {
                Some(_) => None,
                None => hidden_top(
                    &inst.mask,
                    (instances, &self.faces),
                    &mut self.runs,
                    self.params.fuse.border_margin_px,
                    disparity,
                    map,
                ),
            };
            self.hidden_tops.push(top);
        }
        for i in 0..plan.rows.len() {
            let contacts = self.contacts_of(i, &plan.rows, instances, disparity, map);
            plan.rows[i].contacts = contacts;
        }
        for row in &mut plan.rows {
            row.status = select::status(row, &self.params.tool);
        }
        plan.choice = select::choose(&plan.rows, &self.params.tool, self.params.bin.centre_mm);
        Ok(())
    }

    /// The edge of `inst`: from the configured edges, by its measured size
    /// and height where it has them; else the configured edge nearest the
    /// segmenter's class.
    fn edge_of(
        &self,
        inst: &Instance,
        face: Option<&FusedFace>,
        extent: Option<&centre::FaceExtent>,
    ) -> f32 {
        let edges = &self.params.edges_mm;
        let class = inst.class.edge_mm();
        let tolerance = self.params.edge_tolerance_mm;
        match face {
            Some(face) => classify_edge(edges, extent.map(|e| e.size()), face.z_mm, tolerance),
            None => edges
                .iter()
                .copied()
                .min_by(|a, b| (a - class).abs().total_cmp(&(b - class).abs())),
        }
        .unwrap_or(class)
    }

    /// Contacts of row `i` against every other instance of the frame.
    fn contacts_of(
        &mut self,
        i: usize,
        rows: &[Row],
        instances: &[Instance],
        disparity: &DisparityView<'_>,
        map: &impl PointMap,
    ) -> Option<Contacts> {
        let face = rows[i].face()?;
        self.obstacles.clear();
        for (j, (row, inst)) in rows.iter().zip(instances).enumerate() {
            let piece = self.spilled.iter().any(|&(k, s)| k == j && s.piece);
            if j == i || piece {
                continue;
            }
            obstacles(
                row,
                inst,
                self.hidden_tops[j],
                face,
                map,
                &mut self.obstacles,
            );
        }
        self.obstacles.extend(self.params.bin.walls());
        let target = |angle_deg| Target {
            centre: face.centre_mm,
            z_mm: face.z_mm,
            angle_deg,
            edge_mm: rows[i].edge_mm,
        };
        // The jaws need the face's angle; the cup takes any.
        match &self.params.tool {
            Tool::Gripper(g) => {
                let target = target(rows[i].angle_deg?);
                Some(contacts::gripper_contacts(g, &target, &self.obstacles))
            }
            Tool::Suction(s) => {
                let target = target(rows[i].angle_deg.unwrap_or(0.0));
                let contacts = contacts::suction_contacts(s, &target, &self.obstacles);
                // The obstacles are estimates (one without depth is assumed
                // infinitely tall, one partly hidden as wide as a whole cube);
                // what the camera sees of the target is not. Measured only
                // where the estimates block it.
                let seen = contacts.free_ways() == 0
                    && reach_seen_on_face(
                        &instances[i].mask,
                        face,
                        s.cup_diameter_mm / 2.0 + s.clearance_mm,
                        disparity,
                        map,
                    );
                Some(if seen {
                    Contacts::Suction {
                        touched: Default::default(),
                    }
                } else {
                    contacts
                })
            }
        }
    }
}

/// Another row as obstacles for a target whose face is `target`, pushed
/// onto `out`. A workpiece without a depth is placed by mapping its mask
/// centroid at the target's disparity (neighbours are close in height, so
/// the error in their relative position is small) and treated as of
/// unknown height, so that it is in the way of anything near it, unless
/// it lies in a taller surface's half-occlusion: then `hidden_top` bounds
/// it (see [`hidden_top`]). A workpiece of unknown angle is its
/// circumscribed disc.
///
/// Besides its face, a row stands in the way wherever its mask is, up to the
/// same top ([`mask_cover`]): a mask merged over two faces (#6) gets one
/// face's depth and centre, and the other face, or a cube hidden under the
/// join, would otherwise be no obstacle at all (session 17: a pick the
/// twin's jaws found blocked, and a jaw collision in the gripper demo).
fn obstacles(
    row: &Row,
    inst: &Instance,
    hidden_top: Option<f32>,
    target: &FusedFace,
    map: &impl PointMap,
    out: &mut Vec<Obstacle>,
) {
    let edge = row.edge_mm;
    let footprint = match row.angle_deg {
        Some(angle_deg) => Footprint::square(edge, angle_deg),
        None => Footprint::Disc {
            radius: edge * std::f32::consts::FRAC_1_SQRT_2,
        },
    };
    let (face, disp16) = match row.face() {
        Some(face) => (
            Obstacle {
                what: Thing::Workpiece(row.no),
                centre: face.centre_mm,
                footprint,
                z: [face.z_mm - edge, face.z_mm],
            },
            face.centre_disp16,
        ),
        None => {
            let Some(p) = inst
                .mask
                .centroid()
                .and_then(|[u, v]| map.point(u, v, target.centre_disp16))
            else {
                return;
            };
            let face = Obstacle {
                what: Thing::Workpiece(row.no),
                centre: [p[0], p[1]],
                footprint,
                z: [f32::NEG_INFINITY, hidden_top.unwrap_or(f32::INFINITY)],
            };
            (face, target.centre_disp16)
        }
    };
    // The whole cube lies within its edge of every pixel seen of it, along
    // its own axes (within the diagonal along any others), so where a mask
    // shows less than a whole face, its cube reaches that much further:
    // under a neighbour, or beyond what the segmenter found.
    let (angle_deg, reach) = match row.angle_deg {
        Some(deg) => (deg, edge),
        None => (0.0, edge * std::f32::consts::SQRT_2),
    };
    if let Some((centre, mut half)) = mask_cover(&inst.mask, angle_deg, disp16, map) {
        half = half.map(|h| h.max(reach - h));
        out.push(Obstacle {
            what: Thing::Workpiece(row.no),
            centre,
            footprint: Footprint::Rect { half, angle_deg },
            z: [f32::NEG_INFINITY, face.z[1]],
        });
    }
    out.push(face);
}

/// The rectangle along axes turned by `angle_deg` around every pixel of
/// `mask` mapped at disparity `disp16`: its centre and half extents. The
/// extremes along a direction lie at the ends of the mask's runs.
fn mask_cover(
    mask: &Mask,
    angle_deg: f32,
    disp16: u16,
    map: &impl PointMap,
) -> Option<([f32; 2], [f32; 2])> {
    let (s, c) = angle_deg.to_radians().sin_cos();
    let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    for span in mask.spans() {
        for x in [span.x0, span.x1 - 1] {
            let p = map.point(x as f32, span.y as f32, disp16)?;
            let local = [c * p[0] + s * p[1], -s * p[0] + c * p[1]];
            for k in 0..2 {
                lo[k] = lo[k].min(local[k]);
                hi[k] = hi[k].max(local[k]);
            }
        }
    }
    if lo[0] > hi[0] {
        return None;
    }
    let mid = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let centre = [c * mid[0] - s * mid[1], s * mid[0] + c * mid[1]];
    let half = [(hi[0] - lo[0]) / 2.0, (hi[1] - lo[1]) / 2.0];
    Some((centre, half))
}

/// Whether a face at `z_mm` lies further than [`centre::ON_FACE_MM`] from
/// every layer of cubes of edge `edge_mm` lying flat on each other.
fn between_layers(z_mm: f32, edge_mm: f32) -> bool {
    (z_mm - layer_of(z_mm, edge_mm) as f32 * edge_mm).abs() > centre::ON_FACE_MM
}

/// How far a mask's border may lie from the face's, px (masks are drawn
/// from a half-resolution grid).
const MASK_BORDER_PX: u32 = 3;

/// A mask with depths off its face in this share of the number on it has
/// taken in a neighbour's face ([`taken_in`]).
const MERGED_OFF_FACE_SHARE: f32 = 0.2;

/// How far a face's depths run past its border, and its own border pixels
/// can lack depth, px: half the census window (4 px) at the cell's
/// half-resolution matching.
const BORDER_DEPTH_PX: u32 = 8;

/// How far outside the hull of a merged mask's on-face depths the face may
/// reach, px: [`BORDER_DEPTH_PX`]. Within the hull's depths alone a face
/// was found 1.5 mm off (docs/plan-bench.md, session 21).
const HULL_MARGIN_PX: f64 = BORDER_DEPTH_PX as f64;

/// Walks the pixels of `span` right to left, from the image's right edge,
/// calling `visit(x, depth, shadow)` for each: its disparity (`None`
/// without one), and the highest disparity a surface at `x` may have and
/// still be hidden from the right camera by the surfaces to its right
/// (`None` where nothing to its right has depth). The left image is the
/// reference and the right camera sits to its right, so a surface `k`
/// columns left of one at disparity `D` is hidden from it if its own
/// disparity is at most `D - k`: the shadow is the largest disparity to
/// the right less 16 (1/16 px) per column between.
///
/// `faces` are runs `(x0, x1, disparity)` of this row where a fused face
/// lies, sorted right to left: where they lack depth (a face's border, a
/// dark part), the face still rises there. Without them the shadow of a
/// face whose border has no depth would start further right, and so
/// lower, than the face.
fn walk_shadow(
    span: &Span,
    disparity: &DisparityView<'_>,
    faces: &[(u32, u32, u16)],
    mut visit: impl FnMut(u32, Option<u16>, Option<i32>),
) {
    let mut shadow: Option<i32> = None;
    let mut next = 0;
    for x in (span.x0..disparity.width() as u32).rev() {
        let d = disparity.get(x, span.y).filter(|&d| d != INVALID_DISPARITY);
        if x < span.x1 {
            visit(x, d, shadow);
        }
        while faces.get(next).is_some_and(|f| f.0 > x) {
            next += 1;
        }
        let face = faces.get(next).filter(|f| f.1 > x).map(|f| i32::from(f.2));
        shadow = shadow.max(d.map(i32::from)).max(face).map(|s| s - 16);
    }
}

/// The fused faces of a frame: its instances, and which of them have a
/// face at what disparity.
type Faces<'a> = (&'a [Instance], &'a [(usize, u16)]);

/// The runs of row `y` where the fused `faces` lie, right to left, into
/// `out` (for [`walk_shadow`]).
fn face_runs((instances, faces): Faces<'_>, y: u32, out: &mut Vec<(u32, u32, u16)>) {
    out.clear();
    for &(k, d) in faces {
        out.extend(instances[k].mask.row(y).iter().map(|s| (s.x0, s.x1, d)));
    }
    out.sort_unstable_by_key(|run| std::cmp::Reverse(run.0));
}

/// An upper bound on the top of a workpiece without depth, from the
/// half-occlusion it lies in, or `None`.
///
/// If every pixel of its `mask` that lacks depth is hidden from the right
/// camera, which is why stereo found none, then its surface lies no higher
/// than the lowest of their shadows ([`walk_shadow`], with the fused
/// `faces`), plus [`BORDER_DEPTH_PX`] for what the faces' runs miss of
/// their borders, or than the highest depth the mask has further inside
/// than `margin_px` ([`crate::vision::fuse::FuseParams::border_margin_px`]).
/// Where a pixel would be seen even at the stage (less [`MASK_BORDER_PX`]
/// for the masks' borders), its depth is missing for another reason, and
/// nothing bounds the workpiece. This is how the top face of a cube under
/// a turned cube, peeking out on the left, stops blocking the cube on top,
/// and the slivers of the lower layers left of a stack stop blocking the
/// stack's top cube (docs/plan-bench.md, session 22).
///
/// The lowest shadow holds for one flat face whose pixels without depth
/// are hidden. A thin plain sliver that stereo missed, or a mask over
/// slivers of two layers, breaks that: `bench plan` checks these tops
/// against the truth, and about one in six falls more than 0.5 mm short.
fn hidden_top(
    mask: &Mask,
    faces: Faces<'_>,
    runs: &mut Vec<(u32, u32, u16)>,
    margin_px: [u32; 2],
    disparity: &DisparityView<'_>,
    map: &impl PointMap,
) -> Option<f32> {
    let mut lowest: Option<(i32, u32, u32)> = None;
    let mut highest: Option<(u16, u32, u32)> = None;
    let mut seen = false;
    for span in mask.spans() {
        face_runs(faces, span.y, runs);
        walk_shadow(span, disparity, runs, |x, depth, shadow| {
            match (depth, shadow) {
                (Some(d), _) => {
                    let inside = inside_border(mask, span, x, margin_px);
                    if inside && highest.is_none_or(|(h, _, _)| d > h) {
                        highest = Some((d, x, span.y));
                    }
                }
                (None, None) => seen = true,
                (None, Some(s)) => {
                    if lowest.is_none_or(|(l, _, _)| s < l) {
                        lowest = Some((s, x, span.y));
                    }
                }
            }
        });
    }
    let (shadow, x, y) = lowest.filter(|_| !seen)?;
    let z_at = |px: u32| {
        let d = u16::try_from(shadow + 16 * px as i32).ok()?;
        map.point(x as f32, y as f32, d).map(|p| p[2])
    };
    if z_at(MASK_BORDER_PX)? < 0.0 {
        return None;
    }
    // What depths the mask has further inside than the border margin are
    // seen where they are: the workpiece reaches at least as high. (At its
    // border they can be a neighbour's, smeared over by the matcher.)
    let seen_top = match highest {
        Some((d, u, v)) => map.point(u as f32, v as f32, d)?[2],
        None => f32::NEG_INFINITY,
    };
    Some(z_at(BORDER_DEPTH_PX)?.max(seen_top))
}

/// Share of the pixels within the cup's reach that may be off the face by
/// their depth: stereo blunders inside a face, not a surface above it
/// (which would take the pixels from the mask).
const SEEN_OFF_FACE_SHARE: f32 = 0.01;

/// Whether `n` pixels of a mask that are not its face, beside `on` pixels
/// with depth on the face, mean that the mask has taken in a neighbour's
/// face: at least [`MERGED_OFF_FACE_SHARE`] of `on`, and at least `min`.
/// The face's own outline then lies within the convex hull of its on-face
/// depths: the mask's pixels beyond it (a side face, the rest of the
/// neighbour) are not the face, and their edges gave it the neighbour's
/// angle.
fn taken_in(n: usize, min: usize, on: usize) -> bool {
    n >= min && n as f32 >= MERGED_OFF_FACE_SHARE * on as f32
}

/// The pixels of `mask` beyond [`HULL_MARGIN_PX`] of `hull` that have no
/// depth, though the right camera would have seen them at the face's
/// disparity `face_disp16`: nothing to their right on their row rises high
/// enough to hide them (a surface `k` columns to the right hides a pixel
/// at disparity `d` if its own disparity is at least `d + k`, less
/// [`MASK_BORDER_PX`]; [`walk_shadow`]). They are
/// not the face. A lower face that the segmenter joined to this one is
/// such a surface: hidden from the right camera by the raised faces beside
/// it, it has no depth at all, and so no depth off the face to count
/// (seed 4 scene 47 of `bench plan`, docs/plan-bench.md session 22).
fn seen_without_depth(
    mask: &Mask,
    hull: &[[f64; 2]],
    face_disp16: u16,
    disparity: &DisparityView<'_>,
) -> usize {
    let needed = i32::from(face_disp16) - 16 * MASK_BORDER_PX as i32;
    let mut seen = 0;
    for span in mask.spans() {
        walk_shadow(span, disparity, &[], |x, depth, shadow| {
            if depth.is_none()
                && shadow.is_none_or(|s| s < needed)
                && !within_hull(hull, x, span.y, HULL_MARGIN_PX)
            {
                seen += 1;
            }
        });
    }
    seen
}

/// Whether pixel `(u, v)` lies within `margin_px` of the convex polygon
/// `hull` (counter-clockwise in image coordinates, as
/// [`angle::convex_hull`] gives it) or inside it.
fn within_hull(hull: &[[f64; 2]], u: u32, v: u32, margin_px: f64) -> bool {
    let p = [f64::from(u), f64::from(v)];
    hull.iter().zip(hull.iter().cycle().skip(1)).all(|(a, b)| {
        let e = [b[0] - a[0], b[1] - a[1]];
        let cross = e[0] * (p[1] - a[1]) - e[1] * (p[0] - a[0]);
        cross >= -margin_px * e[0].hypot(e[1])
    })
}

/// Whether everything within `reach_mm` of the face's centre (in the cell
/// frame, at the face's height) is the face itself, as the left camera sees
/// it: every pixel there in the target's `mask`, and almost none with a
/// depth off the face.
///
/// Anything standing above a point of the face would hide that point from
/// the cameras above the bin, so nothing stands above the face within the
/// reach, whatever the obstacles' estimates say. (An object resting higher
/// up, with a gap beneath it, can overhang the face by up to the gap times
/// the camera ray's slope, about a third; cubes in a heap rest on what is
/// under them.) This is how the cup takes the top cube of a stack beside a
/// sliver that has no depth, which as an obstacle of unknown height blocks
/// everything within a cube's reach of it.
fn reach_seen_on_face(
    mask: &Mask,
    face: &FusedFace,
    reach_mm: f32,
    disparity: &DisparityView<'_>,
    map: &impl PointMap,
) -> bool {
    let d = face.centre_disp16;
    let [u0, v0] = face.centre_px;
    let (Some(p0), Some(pu), Some(pv)) = (
        map.point(u0, v0, d),
        map.point(u0 + 1.0, v0, d),
        map.point(u0, v0 + 1.0, d),
    ) else {
        return false;
    };
    // The target's centre (the whole face's, which may lie off the mask's
    // centroid) in the image, through the map's Jacobian at the centroid.
    let ju = [pu[0] - p0[0], pu[1] - p0[1]];
    let jv = [pv[0] - p0[0], pv[1] - p0[1]];
    let det = ju[0] * jv[1] - ju[1] * jv[0];
    if det.abs() < f32::EPSILON {
        return false;
    }
    let [dx, dy] = [face.centre_mm[0] - p0[0], face.centre_mm[1] - p0[1]];
    let uc = u0 + (dx * jv[1] - dy * jv[0]) / det;
    let vc = v0 + (ju[0] * dy - ju[1] * dx) / det;
    let px_mm = ju[0].hypot(ju[1]).min(jv[0].hypot(jv[1]));
    let r = (reach_mm / px_mm).ceil() + 1.0;
    let (mut within, mut off) = (0u32, 0u32);
    for v in (vc - r).floor() as i64..=(vc + r).ceil() as i64 {
        for u in (uc - r).floor() as i64..=(uc + r).ceil() as i64 {
            let Some(p) = map.point(u as f32, v as f32, d) else {
                return false;
            };
            if (p[0] - face.centre_mm[0]).hypot(p[1] - face.centre_mm[1]) > reach_mm {
                continue;
            }
            let (Ok(x), Ok(y)) = (u32::try_from(u), u32::try_from(v)) else {
                return false;
            };
            if !mask.contains(x, y) {
                return false;
            }
            within += 1;
            off += u32::from(centre::on_face(face.z_mm, x, y, disparity, map) == Some(false));
        }
    }
    within > 0 && off as f32 <= SEEN_OFF_FACE_SHARE * within as f32
}

/// The image angle carried into the cell frame: map the face centre and a
/// point 10 px along the edge direction at the face's disparity, and take
/// the angle of the resulting cell-frame vector (any rotation or mirroring
/// between image and cell is thereby accounted for).
fn cell_angle(face: &FusedFace, angle: &EdgeAngle, map: &impl PointMap) -> Option<f32> {
    let [a, b] = angle.edge;
    let len = (b[0] - a[0]).hypot(b[1] - a[1]);
    let dir = if len > 0.0 {
        [(b[0] - a[0]) / len, (b[1] - a[1]) / len]
    } else {
        let (s, c) = angle.deg.to_radians().sin_cos();
        [c, s]
    };
    let [u, v] = face.centre_px;
    let p = map.point(u, v, face.centre_disp16)?;
    let q = map.point(u + 10.0 * dir[0], v + 10.0 * dir[1], face.centre_disp16)?;
    Some(angle::fold90((q[1] - p[1]).atan2(q[0] - p[0]).to_degrees()))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::vision::angle::tests::render;
    use crate::vision::fuse::tests::DownCamera;
    use crate::vision::instance::BBox;

    /// A scene of squares in a 1280 x 1024 view with their top-face heights:
    /// `(u, v, side px, image angle, z mm)`, later squares lying on earlier
    /// ones (their pixels leave the earlier masks). Pixels outside every
    /// square are the stage (z = 0). Returns the image, the disparity and
    /// the instances.
    pub(crate) fn scene(
        squares: &[(f32, f32, f32, f32, f32)],
    ) -> (Vec<u8>, Vec<u16>, Vec<Instance>) {
        let cam = DownCamera::standard();
        let geometry: Vec<(f32, f32, f32, f32)> =
            squares.iter().map(|q| (q.0, q.1, q.2, q.3)).collect();
        let mut synth = render(1280, 1024, &geometry);
        let masks: Vec<_> = synth.instances.iter().map(|i| i.mask.clone()).collect();
        for (i, inst) in synth.instances.iter_mut().enumerate() {
            let bbox = inst.mask.bbox();
            let own = inst.mask.clone();
            inst.mask = crate::vision::instance::Mask::from_fn(bbox, |x, y| {
                own.contains(x, y) && !masks[i + 1..].iter().any(|m| m.contains(x, y))
            });
        }
        let mut disp = vec![cam.disp16(0.0).round() as u16; 1280 * 1024];
        for (inst, q) in synth.instances.iter().zip(squares) {
            for (x, y) in inst.mask.pixels() {
                disp[y as usize * 1280 + x as usize] = cam.disp16(q.4).round() as u16;
            }
        }
        (synth.image, disp, synth.instances)
    }

    fn run(squares: &[(f32, f32, f32, f32, f32)], params: PlanParams) -> Plan {
        let (image, disp, instances) = scene(squares);
        plan_of(&image, &disp, &instances, params)
    }

    /// The squares with the `blind`-th one's depths removed.
    fn run_without_depth(squares: &[(f32, f32, f32, f32, f32)], blind: usize) -> Plan {
        run_without_depth_with(squares, blind, PlanParams::default())
    }

    fn run_without_depth_with(
        squares: &[(f32, f32, f32, f32, f32)],
        blind: usize,
        params: PlanParams,
    ) -> Plan {
        let (image, mut disp, instances) = scene(squares);
        for (x, y) in instances[blind].mask.pixels() {
            disp[y as usize * 1280 + x as usize] = INVALID_DISPARITY;
        }
        plan_of(&image, &disp, &instances, params)
    }

    /// One mask over the pixels of both: a merge by the segmenter.
    fn union(a: &Mask, b: &Mask) -> Mask {
        let (p, q) = (a.bbox(), b.bbox());
        let bbox = BBox {
            x0: p.x0.min(q.x0),
            y0: p.y0.min(q.y0),
            x1: p.x1.max(q.x1),
            y1: p.y1.max(q.y1),
        };
        Mask::from_fn(bbox, |x, y| a.contains(x, y) || b.contains(x, y))
    }

    fn plan_of(image: &[u8], disp: &[u16], instances: &[Instance], params: PlanParams) -> Plan {
        let mut planner = Planner::new(params).unwrap();
        let mut plan = Plan::default();
        planner
            .plan(
                GrayView::new(1280, 1024, image).unwrap(),
                &DisparityView::new(1280, 1024, disp).unwrap(),
                &DownCamera::standard(),
                instances,
                &mut plan,
            )
            .unwrap();
        plan
    }

    /// A face left of a taller neighbour, in the band the right camera does
    /// not see past it, with depths at the neighbour's height: tilted past
    /// the tool's limit, those depths are taken for the neighbour's (the
    /// matcher carried them over); level, it is a face of that layer. A
    /// tilted face a layer lower there keeps its depths.
    #[test]
    fn tilted_depths_in_a_taller_neighbours_band_are_the_neighbours() {
        // The neighbour's band at 30 mm is 83 px wide (DownCamera); the
        // face ends 26 px (6 mm) left of it, off its square.
        let owner = |z_mm: f32, tilt_deg: f32| {
            let params = PlanParams {
                edges_mm: vec![10.0],
                ..PlanParams::default()
            };
            let squares = [
                (585.0, 500.0, 30.0, 0.0, z_mm),
                (650.0, 500.0, 48.0, 0.0, 30.0),
            ];
            let (image, disp, instances) = scene(&squares);
            let mut plan = plan_of(&image, &disp, &instances, params);
            let FaceDepth::Fused(face) = &mut plan.rows[0].depth else {
                panic!("{:?}", plan.rows[0].depth)
            };
            face.tilt_deg = tilt_deg;
            let view = DisparityView::new(1280, 1024, &disp).unwrap();
            let mut check = spill::SpillCheck::new(8, 15.0);
            let cam = DownCamera::standard();
            let owner = check.owner_of_depths(&plan.rows, &instances, 0, &view, &cam);
            (owner, plan.rows[1].no)
        };
        assert_eq!(owner(29.8, 1.0).0, None);
        let (tilted, no) = owner(29.8, 20.0);
        assert_eq!(
            tilted,
            Some(spill::Spill {
                owner: no,
                piece: false
            })
        );
        assert_eq!(owner(20.0, 20.0).0, None);
    }

    /// A mask the segmenter merged over a layer-1 face and the layer-2 face
    /// beside it has depths at both heights well inside its border: it is
    /// flagged, not given the larger face's height. The layer-1 face's own
    /// mask is not.
    #[test]
    fn a_mask_over_faces_of_two_layers_is_flagged() {
        let params = PlanParams {
            edges_mm: vec![10.0],
            ..PlanParams::default()
        };
        let squares = [
            (600.0, 500.0, 48.0, 0.0, 10.0),
            (650.0, 500.0, 36.0, 0.0, 20.0),
        ];
        let (image, disp, mut instances) = scene(&squares);
        let alone = plan_of(&image, &disp, &instances, params.clone());
        assert_eq!(alone.rows[0].layer, Some(1));
        assert_eq!(alone.rows[1].layer, Some(2));
        let upper = instances.pop().unwrap().mask;
        instances[0].mask = union(&instances[0].mask, &upper);
        let merged = plan_of(&image, &disp, &instances, params);
        let FaceDepth::Flagged(DepthFlag::HigherInside {
            z_mm,
            higher,
            at_height,
        }) = merged.rows[0].depth
        else {
            panic!("{:?}", merged.rows[0].depth);
        };
        assert!((z_mm - 10.0).abs() < 0.3, "{z_mm}");
        assert!(
            higher > at_height / 4 && higher < at_height,
            "{higher} {at_height}"
        );
    }

    /// A mask the segmenter merged over a top face and the lower face it
    /// lies on, part of which has no depth (a side face, a shadow): the
    /// face is cut to the hull of its own depths, so its angle and centre
    /// are the top face's and it is picked. Without the cut the depth-less
    /// part's edges and extent are taken for the face's.
    #[test]
    fn a_face_merged_with_the_one_below_is_cut_to_its_own_depths() {
        assert_merged_top_face_is_picked(600.0, |x| x >= 590);
    }

    /// The same merge where the lower face has no depth at all, though
    /// the right camera sees it (nothing to its right rises high enough to
    /// hide it): there is no depth off the face to count, and the pixels
    /// the right camera should have matched are what tells the merge. Cut,
    /// the face is the top one's; uncut, its centre and angle took in the
    /// lower face's.
    #[test]
    fn a_face_merged_with_a_lower_one_without_depth_is_cut_too() {
        assert_merged_top_face_is_picked(590.0, |_| true);
    }

    /// One mask over a 10 mm face at 20 mm turned 30 deg (at u = 625) and
    /// the face at 10 mm it lies on (at `lower_u`), whose pixels in columns
    /// where `blind` holds have no depth: the plan must give the row the
    /// top face's layer, angle and centre, and pick it.
    fn assert_merged_top_face_is_picked(lower_u: f32, blind: impl Fn(u32) -> bool) {
        let cam = DownCamera::standard();
        let squares = [
            (lower_u, 500.0, 48.0, 0.0, 10.0),
            (625.0, 500.0, 42.0, 30.0, 20.0),
        ];
        let (image, mut disp, instances) = scene(&squares);
        let (lower, upper) = (&instances[0].mask, &instances[1].mask);
        for (x, y) in lower.pixels().filter(|&(x, _)| blind(x)) {
            disp[y as usize * 1280 + x as usize] = INVALID_DISPARITY;
        }
        let mask = union(lower, upper);
        let merged = Instance {
            bbox: mask.bbox(),
            mask,
            ..instances[1].clone()
        };
        let params = PlanParams {
            edges_mm: vec![10.0],
            ..PlanParams::default()
        };
        let plan = plan_of(&image, &disp, &[merged], params);
        let row = &plan.rows[0];
        assert_eq!(row.layer, Some(2));
        let angle = row.angle_deg.expect("an angle");
        assert!(angle::error_mod90(angle, 30.0) < 2.0, "{angle}");
        let truth = cam
            .point(625.0, 500.0, cam.disp16(20.0).round() as u16)
            .unwrap();
        let centre = row.face().unwrap().centre_mm;
        let off = (centre[0] - truth[0]).hypot(centre[1] - truth[1]);
        assert!(off < 0.5, "{centre:?} against {truth:?}");
        assert_eq!(plan.choice.picked(), Some(row.no), "{:?}", row.status);
    }

    /// A face whose right part has no depth because a cube two layers
    /// higher stands just right of it, and the right camera cannot see past
    /// that cube: those pixels are hidden, not another surface, and the
    /// face keeps its whole mask (the area it measures is the one it has
    /// with every depth).
    #[test]
    fn a_face_half_hidden_from_the_right_camera_keeps_its_whole_mask() {
        let cam = DownCamera::standard();
        let squares = [
            (600.0, 500.0, 48.0, 0.0, 10.0),
            (660.0, 500.0, 40.0, 0.0, 30.0),
        ];
        let (image, mut disp, instances) = scene(&squares);
        let params = PlanParams {
            edges_mm: vec![10.0],
            ..PlanParams::default()
        };
        let whole = plan_of(&image, &disp, &instances, params.clone());
        let hidden_from = 640 - (cam.disp16(30.0) - cam.disp16(10.0)) as u32 / 16;
        for (x, y) in instances[0]
            .mask
            .pixels()
            .filter(|&(x, _)| x >= hidden_from)
        {
            disp[y as usize * 1280 + x as usize] = INVALID_DISPARITY;
        }
        let plan = plan_of(&image, &disp, &instances, params);
        let area = |plan: &Plan| plan.rows[0].visible.map(|v| v.mask_mm2);
        assert!(area(&whole).is_some());
        assert_eq!(area(&plan), area(&whole));
    }

    /// A mask the segmenter merged over two 10 mm faces side by side at
    /// 20 mm (84 x 42 px): what stands in the way is the whole of it, about
    /// 20 x 10 mm, turned with the face, not one face's square.
    #[test]
    fn a_mask_over_two_faces_covers_both() {
        let cam = DownCamera::standard();
        let bbox = BBox {
            x0: 600,
            y0: 500,
            x1: 684,
            y1: 542,
        };
        let mask = Mask::from_fn(bbox, |_, _| true);
        let disp16 = cam.disp16(20.0).round() as u16;
        let (centre, half) = mask_cover(&mask, 0.0, disp16, &cam).unwrap();
        // Pixel centres 83 and 41 px apart, 0.2375 mm each.
        assert!((half[0] - 9.86).abs() < 0.05 && (half[1] - 4.87).abs() < 0.05);
        let mid = cam.point(641.5, 520.5, disp16).unwrap();
        assert!((centre[0] - mid[0]).abs() < 0.01 && (centre[1] - mid[1]).abs() < 0.01);
        // Turned by 90 deg the same mask is 10 x 20 mm along its axes.
        let (_, half) = mask_cover(&mask, 90.0, disp16, &cam).unwrap();
        assert!((half[0] - 4.87).abs() < 0.05 && (half[1] - 9.86).abs() < 0.05);
    }

    /// 10 mm is 42 px at 20 mm height with the standard camera
    /// (0.2375 mm / px), 40 px at 10 mm.
    #[test]
    fn top_layer_free_workpiece_is_chosen() {
        let plan = run(
            &[
                (400.0, 400.0, 40.0, 10.0, 10.0),
                (700.0, 400.0, 42.0, 25.0, 20.0),
                (400.0, 700.0, 40.0, 60.0, 10.0),
            ],
            PlanParams::default(),
        );
        let layers: Vec<Option<u32>> = plan.rows.iter().map(|r| r.layer).collect();
        assert_eq!(layers, [Some(1), Some(2), Some(1)]);
        for (row, want) in plan.rows.iter().zip([10.0, 25.0, 60.0]) {
            let got = row.angle_deg.unwrap();
            assert!(
                angle::error_mod90(got, want) < 2.0,
                "row {} angle {got}",
                row.no
            );
            assert_eq!(row.contacts.as_ref().unwrap().to_string(), "no");
        }
        assert_eq!(plan.choice.picked(), Some(1));
    }

    #[test]
    fn a_cube_under_another_is_blocked_and_the_top_one_taken() {
        let plan = run(
            &[
                (600.0, 500.0, 40.0, 0.0, 10.0),
                (620.0, 500.0, 42.0, 0.0, 20.0),
            ],
            PlanParams::default(),
        );
        assert_eq!(plan.rows[0].layer, Some(1));
        assert_eq!(plan.rows[1].layer, Some(2));
        assert_eq!(
            plan.rows[0].status,
            Status::Unpickable(select::Why::Blocked)
        );
        assert_eq!(
            plan.rows[0].contacts.as_ref().unwrap().to_string(),
            "c:1 or cc:1"
        );
        assert_eq!(plan.choice.picked(), Some(1));
    }

    /// The lower cube's face peeks out left of the cube on it, where the
    /// right camera cannot see it: no depth, but provably lower.
    #[test]
    fn a_face_without_depth_in_the_half_occlusion_does_not_block() {
        let plan = run_without_depth(
            &[
                (600.0, 500.0, 40.0, 0.0, 10.0),
                (616.0, 500.0, 42.0, 0.0, 20.0),
            ],
            0,
        );
        assert!(plan.rows[0].face().is_none());
        assert_eq!(plan.rows[1].contacts.as_ref().unwrap().to_string(), "no");
        assert_eq!(plan.choice.picked(), Some(1));
    }

    /// A lower face without depth, peeking out left of a stack that hides
    /// it from the right camera, beside a target that is not that stack:
    /// the stack's shadow bounds its height, below the target's jaws.
    #[test]
    fn a_face_without_depth_in_a_neighbours_half_occlusion_does_not_block() {
        let squares = [
            (608.0, 500.0, 40.0, 0.0, 10.0),
            (640.0, 500.0, 40.0, 0.0, 30.0),
            (608.0, 450.0, 40.0, 0.0, 30.0),
        ];
        let plan = run_without_depth(&squares, 0);
        assert!(plan.rows[0].face().is_none());
        assert_eq!(plan.rows[2].contacts.as_ref().unwrap().to_string(), "no");
    }

    /// The bound from a half-occlusion holds where the occluder's own
    /// border has no depth: its face still rises there.
    #[test]
    fn a_half_occlusion_bounds_from_the_occluders_face_not_its_depths() {
        let cam = DownCamera::standard();
        let squares = [
            (608.0, 500.0, 40.0, 0.0, 10.0),
            (640.0, 500.0, 40.0, 0.0, 30.0),
        ];
        let (_, mut disp, instances) = scene(&squares);
        for inst in &instances {
            for (x, y) in inst.mask.pixels().filter(|&(x, _)| x < 640) {
                disp[y as usize * 1280 + x as usize] = INVALID_DISPARITY;
            }
        }
        let view = DisparityView::new(1280, 1024, &disp).unwrap();
        let faces = [(1, cam.disp16(30.0).round() as u16)];
        let mut runs = Vec::new();
        let top = hidden_top(
            &instances[0].mask,
            (&instances, &faces),
            &mut runs,
            [0, 0],
            &view,
            &cam,
        );
        let top = top.expect("a bound");
        assert!((10.0..20.0).contains(&top), "{top}");
    }

    #[test]
    fn a_face_without_depth_is_flagged_and_in_the_way() {
        let plan = run_without_depth(
            &[
                (600.0, 500.0, 42.0, 0.0, 20.0),
                (645.0, 500.0, 42.0, 0.0, 20.0),
            ],
            1,
        );
        assert!(matches!(
            plan.rows[1].status,
            Status::Unpickable(select::Why::NoDepth(_))
        ));
        assert_eq!(
            plan.rows[0].contacts.as_ref().unwrap().to_string(),
            "c:1 or cc:1"
        );
        assert!(matches!(plan.choice, Choice::None(_)), "{:?}", plan.choice);
    }

    /// For the cup only the face under it counts: a neighbour without depth
    /// is of unknown height, but nothing stands above the part of the
    /// target that the camera sees. A square without depth lying over the
    /// target's centre blocks it.
    #[test]
    fn the_cup_takes_a_face_it_sees_whole_within_its_reach() {
        let cup = || PlanParams {
            tool: Tool::Suction(SuctionParams::default()),
            ..PlanParams::default()
        };
        let beside = [
            (600.0, 500.0, 42.0, 0.0, 20.0),
            (645.0, 500.0, 42.0, 0.0, 20.0),
        ];
        let plan = run_without_depth_with(&beside, 1, cup());
        assert_eq!(plan.rows[0].contacts.as_ref().unwrap().to_string(), "no");
        assert_eq!(plan.choice.picked(), Some(0));
        let over = [
            (600.0, 500.0, 42.0, 0.0, 20.0),
            (612.0, 500.0, 42.0, 0.0, 30.0),
        ];
        let plan = run_without_depth_with(&over, 1, cup());
        assert_eq!(plan.rows[0].contacts.as_ref().unwrap().to_string(), "s:1");
        assert!(matches!(plan.choice, Choice::None(_)), "{:?}", plan.choice);
    }

    /// A mask whose depths are the stage's (a sliver whose own depths the
    /// matcher lost to the floor): no top face lies there.
    #[test]
    fn a_face_at_the_stage_height_is_flagged_not_layer_0() {
        let params = PlanParams {
            edges_mm: vec![10.0],
            ..PlanParams::default()
        };
        let plan = run(
            &[
                (600.0, 500.0, 40.0, 0.0, 10.0),
                (800.0, 500.0, 40.0, 0.0, 4.0),
            ],
            params,
        );
        assert_eq!(plan.rows[0].layer, Some(1));
        assert_eq!(plan.rows[1].layer, None);
        let Status::Unpickable(why) = plan.rows[1].status else {
            panic!("{:?}", plan.rows[1].status);
        };
        assert_eq!(
            why.to_string(),
            "not the face's depth: 4.0 mm above the stage, no top face under 5.0"
        );
        assert_eq!(plan.choice.picked(), Some(0));
    }

    /// A strip 12 px wide of a square (the segmenter found only part of the
    /// face), nothing higher around it, its depths on a plane that rises
    /// 27 deg towards +u from `z_mm` at its left border.
    fn tilted_strip_plan(z_mm: f32) -> Plan {
        let cam = DownCamera::standard();
        let (image, mut disp, mut instances) = scene(&[(600.0, 500.0, 40.0, 0.0, z_mm)]);
        let whole = instances[0].mask.clone();
        let x0 = whole.bbox().x0;
        instances[0].mask = Mask::from_fn(whole.bbox(), |x, y| whole.contains(x, y) && x < x0 + 12);
        let rise_per_px = 0.24 * 27f32.to_radians().tan();
        for (x, y) in instances[0].mask.pixels() {
            let z = z_mm + (x - x0) as f32 * rise_per_px;
            disp[y as usize * 1280 + x as usize] = cam.disp16(z).round() as u16;
        }
        let params = PlanParams {
            edges_mm: vec![10.0],
            ..PlanParams::default()
        };
        plan_of(&image, &disp, &instances, params)
    }

    /// Between layers the strip is a surface the matcher invented; on a
    /// layer it is a face found in part whose plane fit tilts, and keeps
    /// its depth (too tilted for the gripper to take).
    #[test]
    fn a_tilted_part_face_between_layers_is_not_given_its_depth() {
        let invented = tilted_strip_plan(11.5);
        assert!(
            matches!(
                invented.rows[0].depth,
                FaceDepth::Flagged(DepthFlag::TiltedUncut { .. })
            ),
            "{:?}",
            invented.rows[0].depth
        );
        let on_layer = tilted_strip_plan(9.4);
        let face = on_layer.rows[0].face().expect("a depth on the layer");
        assert_eq!(on_layer.rows[0].layer, Some(1));
        assert!(face.tilt_deg > 15.0, "{face:?}");
    }

    /// Two squares at 10 mm, turned 30 deg and nearly touching; with
    /// `strip` > 0 the left one's own pixels have no depth (hidden from the
    /// right camera) and the segmenter gave it the right one's first
    /// `strip` columns.
    fn neighbours_plan(strip: u32) -> Plan {
        let squares = [
            (555.0, 500.0, 40.0, 30.0, 10.0),
            (610.0, 500.0, 40.0, 30.0, 10.0),
        ];
        let (image, mut disp, mut instances) = scene(&squares);
        let [own, other] = [0, 1].map(|i| instances[i].mask.clone());
        if strip > 0 {
            for (x, y) in own.pixels() {
                disp[y as usize * 1280 + x as usize] = INVALID_DISPARITY;
            }
        }
        let (a, b) = (own.bbox(), other.bbox());
        let spilled = |x: u32, y: u32| other.contains(x, y) && x < b.x0 + strip;
        let bbox = BBox {
            x0: a.x0.min(b.x0),
            y0: a.y0.min(b.y0),
            x1: a.x1.max(b.x1),
            y1: a.y1.max(b.y1),
        };
        instances[0].mask = Mask::from_fn(bbox, |x, y| own.contains(x, y) || spilled(x, y));
        instances[1].mask = Mask::from_fn(bbox, |x, y| other.contains(x, y) && !spilled(x, y));
        let mut params = PlanParams::default();
        // The cell's smear at half-resolution stereo: about 2 mm here.
        params.fuse.border_margin_px = [8, 6];
        plan_of(&image, &disp, &instances, params)
    }

    #[test]
    fn a_mask_over_a_neighbours_face_is_not_given_its_depth() {
        let plan = neighbours_plan(24);
        assert_eq!(plan.rows[1].layer, Some(1));
        assert_eq!(plan.rows[0].layer, None, "{:?}", plan.rows[0].depth);
        assert_eq!(
            plan.rows[0].status.to_string(),
            format!(
                "not the face's depth: its depths lie on {}",
                plan.rows[1].no
            )
        );
    }

    /// The segmenter split one face: a strip of it is a second instance.
    /// The strip has no face of its own, and it does not block the face.
    #[test]
    fn a_piece_of_a_face_is_not_in_its_way() {
        let (image, disp, mut instances) = scene(&[(600.0, 500.0, 40.0, 0.0, 10.0)]);
        let whole = instances[0].mask.clone();
        // On the right: a strip on the left would lie in the face's
        // half-occlusion and be bounded below it anyway.
        let x1 = whole.bbox().x1;
        let strip = |x: u32, y: u32| whole.contains(x, y) && x + 12 >= x1;
        let mut piece = instances[0].clone();
        piece.id = 7;
        piece.mask = Mask::from_fn(whole.bbox(), strip);
        piece.bbox = piece.mask.bbox();
        instances[0].mask =
            Mask::from_fn(whole.bbox(), |x, y| whole.contains(x, y) && !strip(x, y));
        instances.push(piece);
        let plan = plan_of(&image, &disp, &instances, PlanParams::default());
        assert_eq!(
            plan.rows[1].status.to_string(),
            format!(
                "not the face's depth: its depths lie on {}",
                plan.rows[0].no
            )
        );
        assert_eq!(plan.rows[0].contacts.as_ref().unwrap().to_string(), "no");
    }

    #[test]
    fn a_neighbour_at_the_same_height_keeps_its_own_depth() {
        let plan = neighbours_plan(0);
        for row in &plan.rows {
            assert_eq!(row.layer, Some(1), "{:?}", row.depth);
        }
    }
}
