//! The perception thread: it owns the frame subscriber and the whole
//! perception chain, so the control loop never blocks on a frame or a
//! network, and the chain's buffers are allocated once, on this thread.

use std::sync::mpsc::{Receiver, Sender};
use std::time::Duration;

use calib::StereoRig;

use crate::camera::frame::PixelFormat;
use crate::camera::subscriber::{FrameSample, StereoSubscriber};
use crate::cell::{NoPickReason, PickTarget, Pose, Stage, ToolKind};
use crate::config::Config;
use crate::perception::{Perception, StageTimes};
use crate::plan::contacts::Turn;
use crate::plan::select::{NoPick, Why};
use crate::plan::{table, Plan, Row};
use twin::arm::kinematics::Unreachable;

use super::reach::Reach;

/// What the control loop asks of the perception thread.
// `Plan` carries its bounded skip list by value (256 bytes): a job is sent
// a few times a cycle, and boxing it would allocate every cycle.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Job {
    /// Get a pair captured after now.
    Capture,
    /// Perceive the held pair; `check` is a pick being verified.
    Perceive {
        frame_seq: u64,
        check: Option<PickTarget>,
    },
    /// Turn the held pair's plan into a pick for `epoch`, never at the
    /// places of workpieces the cell gave up on.
    Plan {
        frame_seq: u64,
        epoch: u32,
        skipped: Skipped,
    },
}

/// Places (cell frame x, y, mm) of the workpieces the cell gave up on.
pub type Skipped = heapless::Vec<[f32; 2], { crate::cell::MAX_SKIPPED }>;

/// What it reports back.
#[derive(Debug)]
pub enum Outcome {
    Frame {
        seq: u64,
    },
    Perceived {
        frame_seq: u64,
        in_bin: u16,
        occupied: bool,
        times: StageTimes,
        /// With `report`: the plan table and its located faces.
        report: Option<(String, Vec<Face>)>,
    },
    Planned {
        epoch: u32,
        frame_seq: u64,
        pick: Result<PickTarget, NoPickReason>,
    },
    Overrun(Stage),
    /// No pair within the frame timeout, or a broken frame.
    Failed(String),
}

/// A located top face of a plan, for the demo's accuracy report.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Face {
    pub no: u32,
    pub x_mm: f32,
    pub y_mm: f32,
    /// Above the stage.
    pub z_mm: f32,
    pub layer: u32,
}

/// How picks are placed in the arm's frame.
#[derive(Debug, Clone, Copy)]
pub struct PickGeometry {
    pub tool: ToolKind,
    /// z of the stage in the arm's frame, mm.
    pub stage_z_mm: f64,
    /// How far below the top face the tool point goes: 0 for the cup,
    /// half an edge for the gripper's jaws.
    pub grasp_depth_mm: f64,
    /// Two faces closer than this are the same workpiece (Verify).
    pub same_workpiece_mm: f64,
    pub edge_mm: f64,
    /// The wrist (J4) turns the tool at most this far either way from the
    /// arm's radial direction (config `gripper.max_angle_deg`).
    pub max_wrist_deg: f64,
    pub reach: Reach,
}

impl PickGeometry {
    pub fn new(config: &Config, rig: &StereoRig, tool: ToolKind) -> PickGeometry {
        PickGeometry {
            tool,
            stage_z_mm: rig.stage_z_mm,
            grasp_depth_mm: match tool {
                ToolKind::Suction => 0.0,
                ToolKind::Gripper => config.workpiece.edge_mm / 2.0,
            },
            same_workpiece_mm: config.workpiece.position_tolerance_mm,
            edge_mm: config.workpiece.edge_mm,
            max_wrist_deg: config.gripper.max_angle_deg,
            reach: Reach::new(config),
        }
    }

    /// Where the tool takes the chosen row, in the arm's frame: over the
    /// face's centre, the grasp depth below it, and turned to the jaw
    /// orientation whose turn the plan checked for contacts (`turn`). The
    /// face's own angle is a quarter turn off for the other pair of sides,
    /// where the jaws can meet the neighbour the plan turned away from. The
    /// cup, which fits any turn, keeps the face's angle.
    ///
    /// The Magician's r is J1 + J4: the base's angle towards the pick plus
    /// the wrist's. The jaws take the same grasp every half turn, and the
    /// cup (round, on a face whose angle repeats every quarter turn) every
    /// quarter; of those, the pose asks for the wrist angle nearest its
    /// middle. Beyond `max_wrist_deg` the arm would stop with a J4 limit
    /// alarm, so that pick is unreachable, and so is one whose moves leave
    /// the arm's workspace ([`Reach::check`]).
    pub fn grasp_pose(&self, row: &Row, turn: Option<(Turn, f32)>) -> Result<Pose, Unreachable> {
        let face = row.face().expect("a chosen row has a face");
        let [x, y] = face.centre_mm.map(f64::from);
        let z = self.stage_z_mm + f64::from(face.z_mm) - self.grasp_depth_mm;
        let r = turn.map_or(row.angle_deg.unwrap_or(0.0), |(_, jaw_deg)| jaw_deg);
        let base = y.atan2(x).to_degrees();
        let period = match self.tool {
            ToolKind::Gripper => 180.0,
            ToolKind::Suction => 90.0,
        };
        let wrist = (f64::from(r) - base + period / 2.0).rem_euclid(period) - period / 2.0;
        if wrist.abs() > self.max_wrist_deg {
            return Err(Unreachable::JointLimit {
                joint: 4,
                upper: wrist > 0.0,
            });
        }
        let pose = Pose {
            x_um: um(x),
            y_um: um(y),
            z_um: um(z),
            r_mdeg: um(base + wrist),
        };
        self.reach.check(&pose).map(|()| pose)
    }

    /// The plan's pick and where the tool takes it; where the arm cannot,
    /// that workpiece is ruled out (`Why::OutOfReach`) and the plan's next
    /// choice is tried, until nothing is left and the plan says why.
    pub fn reachable_pick(&self, perception: &mut Perception) -> Result<(u32, Pose), NoPick> {
        perception.choose_accepted(|row, pick| {
            self.grasp_pose(row, pick.turn)
                .map(|pose| (pick.no, pose))
                .map_err(Why::OutOfReach)
        })
    }
}

pub struct Perceiver {
    pub subscriber: StereoSubscriber,
    pub perception: Perception,
    pub geometry: PickGeometry,
    pub frame_timeout: Duration,
    /// Budget of the whole chain; beyond it the frame still counts, and an
    /// overrun is reported.
    pub budget: Duration,
    /// Report each plan (table and faces); allocates, so off in production.
    pub report: bool,
}

fn faces(plan: &Plan) -> Vec<Face> {
    plan.rows
        .iter()
        .filter_map(|r| {
            let f = r.face()?;
            Some(Face {
                no: r.no,
                x_mm: f.centre_mm[0],
                y_mm: f.centre_mm[1],
                z_mm: f.z_mm,
                layer: r.layer?,
            })
        })
        .collect()
}

fn um(mm: f64) -> i32 {
    (mm * 1000.0).round() as i32
}

impl Perceiver {
    /// Serve jobs until the control loop hangs up.
    pub fn serve(mut self, jobs: Receiver<Job>, out: Sender<Outcome>) {
        let mut held: Option<FrameSample> = None;
        for job in jobs {
            let outcome = match job {
                Job::Capture => {
                    held = None;
                    self.capture(&mut held)
                }
                Job::Perceive { frame_seq, check } => {
                    self.perceive(held.as_ref(), frame_seq, check, &out)
                }
                Job::Plan {
                    frame_seq,
                    epoch,
                    skipped,
                } => {
                    let within = self.geometry.same_workpiece_mm as f32;
                    self.perception.exclude(&skipped, within);
                    Outcome::Planned {
                        epoch,
                        frame_seq,
                        pick: self.pick(),
                    }
                }
            };
            if out.send(outcome).is_err() {
                return;
            }
        }
    }

    fn capture(&mut self, held: &mut Option<FrameSample>) -> Outcome {
        // Pairs already waiting were captured before the request: stale.
        match self
            .subscriber
            .receive()
            .and_then(|_| self.subscriber.request())
        {
            Ok(()) => {}
            Err(e) => return Outcome::Failed(e.to_string()),
        }
        match self.subscriber.wait(self.frame_timeout) {
            Ok(Some(sample)) => {
                let seq = sample.payload().header.sequence;
                *held = Some(sample);
                Outcome::Frame { seq }
            }
            Ok(None) => Outcome::Failed(format!("no stereo pair within {:?}", self.frame_timeout)),
            Err(e) => Outcome::Failed(e.to_string()),
        }
    }

    fn perceive(
        &mut self,
        held: Option<&FrameSample>,
        frame_seq: u64,
        check: Option<PickTarget>,
        out: &Sender<Outcome>,
    ) -> Outcome {
        let Some(sample) = held.filter(|s| s.payload().header.sequence == frame_seq) else {
            return Outcome::Failed(format!("frame {frame_seq} is no longer held"));
        };
        let frame = sample.payload();
        if PixelFormat::from_u32(frame.header.pixel_format) != Some(PixelFormat::Mono8) {
            return Outcome::Failed(format!(
                "frame {frame_seq}: pixel format {} is not Mono8",
                frame.header.pixel_format
            ));
        }
        if let Err(e) = self
            .perception
            .perceive(frame.left_image(), frame.right_image())
        {
            return Outcome::Failed(format!("frame {frame_seq}: {e}"));
        }
        // So that the report shows the cell's choice, with the rows out of
        // the arm's reach ruled out; `Job::Plan` checks again after its
        // skip list.
        let _ = self.geometry.reachable_pick(&mut self.perception);
        let plan = self.perception.plan();
        let times = self.perception.times();
        if times.total() > self.budget {
            let _ = out.send(Outcome::Overrun(Stage::Perceive));
        }
        // The picked workpiece is still there if a face lies at its place and
        // height; a face at its place but a layer lower is the one it
        // uncovered.
        let g = self.geometry;
        let occupied = check.is_some_and(|t| {
            let (x, y) = (
                f64::from(t.pose.x_um) / 1000.0,
                f64::from(t.pose.y_um) / 1000.0,
            );
            let z = f64::from(t.pose.z_um) / 1000.0 + g.grasp_depth_mm - g.stage_z_mm;
            plan.rows.iter().filter_map(|r| r.face()).any(|f| {
                let beside = (f64::from(f.centre_mm[0]) - x).hypot(f64::from(f.centre_mm[1]) - y);
                beside < g.same_workpiece_mm && (f64::from(f.z_mm) - z).abs() < g.edge_mm / 2.0
            })
        });
        Outcome::Perceived {
            frame_seq,
            in_bin: plan.rows.len() as u16,
            occupied,
            times,
            report: self.report.then(|| (table::table(plan), faces(plan))),
        }
    }

    fn pick(&mut self) -> Result<PickTarget, NoPickReason> {
        let (no, pose) = self
            .geometry
            .reachable_pick(&mut self.perception)
            .map_err(|why| no_pick_reason(&why))?;
        Ok(PickTarget {
            workpiece: no as u16,
            pose,
            tool: self.geometry.tool,
        })
    }
}

/// The cell's reason for a plan without a pick: blocked where anything is
/// (taking a neighbour may free it), unmeasured where only the plan's own
/// doubts stand in the way, unreachable where the rest is out of the
/// arm's reach.
fn no_pick_reason(why: &NoPick) -> NoPickReason {
    match *why {
        NoPick::EmptyBin => NoPickReason::Skipped,
        NoPick::Unpickable {
            blocked: 0,
            no_depth,
            no_angle,
            weak_angle,
            centre_uncertain,
            ..
        } if no_depth + no_angle + weak_angle + centre_uncertain > 0 => NoPickReason::Unmeasured,
        NoPick::Unpickable {
            blocked: 0,
            out_of_reach,
            ..
        } if out_of_reach > 0 => NoPickReason::Unreachable,
        NoPick::Unpickable { .. } => NoPickReason::Blocked,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unpickable(
        blocked: usize,
        centre_uncertain: usize,
        tilted: usize,
        out_of_reach: usize,
    ) -> NoPick {
        NoPick::Unpickable {
            blocked,
            tilted,
            no_depth: 0,
            no_angle: 0,
            weak_angle: 0,
            centre_uncertain,
            tool_does_not_fit: 0,
            skipped: 0,
            out_of_reach,
        }
    }

    fn geometry(tool: ToolKind) -> PickGeometry {
        PickGeometry {
            tool,
            stage_z_mm: -60.0,
            grasp_depth_mm: 5.0,
            same_workpiece_mm: 3.0,
            edge_mm: 10.0,
            max_wrist_deg: 90.0,
            reach: Reach::new(&Config::default()),
        }
    }

    /// The plan checks contacts for the turn it chose, so the tool goes to
    /// that jaw angle (120 deg, the same grasp as -60 deg); the face's own
    /// angle (30 deg) would close the jaws on the other pair of sides, where
    /// a neighbour may stand.
    #[test]
    fn the_tool_turns_to_the_jaw_angle_the_plan_checked() {
        let row = crate::plan::select::tests::row(1, 2, 1.0, 200.0, "3|");
        let turned = Some((Turn::CounterClockwise, 120.0));
        let pose = geometry(ToolKind::Gripper)
            .grasp_pose(&row, turned)
            .unwrap();
        assert_eq!(
            pose,
            Pose {
                x_um: 200_000,
                y_um: 0,
                z_um: -45_000,
                r_mdeg: -60_000
            }
        );
        let cup = geometry(ToolKind::Suction).grasp_pose(&row, None).unwrap();
        assert_eq!(cup.r_mdeg, 30_000);
    }

    /// r is J1 + J4. At (201.5, 43) the base stands at 12.05 deg, so a jaw
    /// angle of -80.1 deg would take the wrist to -92.2 deg, past its
    /// -90 deg limit (the twin's alarm 0x47, seen in the gripper demo of
    /// ref-10mm); the same grasp at 99.9 deg keeps it at 87.8.
    #[test]
    fn the_wrist_stays_within_its_range() {
        let mut row = crate::plan::select::tests::row(1, 2, 1.0, 201.5, "|");
        if let crate::vision::fuse::FaceDepth::Fused(face) = &mut row.depth {
            face.centre_mm[1] = 43.0;
        }
        let turned = Some((Turn::Clockwise, -80.1));
        let gripper = geometry(ToolKind::Gripper);
        let pose = gripper.grasp_pose(&row, turned).unwrap();
        assert_eq!(pose.r_mdeg, 99_900);
        let wrist = f64::from(pose.r_mdeg) / 1000.0 - 43f64.atan2(201.5).to_degrees();
        assert!((wrist - 87.85).abs() < 0.01, "{wrist}");
        let stiff = PickGeometry {
            max_wrist_deg: 60.0,
            ..gripper
        };
        assert_eq!(
            stiff.grasp_pose(&row, turned),
            Err(Unreachable::JointLimit {
                joint: 4,
                upper: true
            })
        );
    }

    /// A face the arm cannot reach is no pick (the default stage at z -60,
    /// 140 mm from the base), and a plan left with only such faces says
    /// so: the arm would only raise an alarm.
    #[test]
    fn a_face_out_of_reach_is_no_pick() {
        let near_base = crate::plan::select::tests::row(1, 1, 1.0, 140.0, "|");
        let cup = geometry(ToolKind::Suction);
        assert!(matches!(
            cup.grasp_pose(&near_base, None),
            Err(Unreachable::JointLimit { .. })
        ));
        assert_eq!(
            no_pick_reason(&unpickable(0, 0, 0, 2)),
            NoPickReason::Unreachable
        );
        assert_eq!(
            no_pick_reason(&unpickable(1, 0, 0, 2)),
            NoPickReason::Blocked
        );
    }

    #[test]
    fn a_plan_stuck_on_its_own_doubts_says_so() {
        assert_eq!(
            no_pick_reason(&unpickable(0, 2, 0, 0)),
            NoPickReason::Unmeasured
        );
        assert_eq!(
            no_pick_reason(&unpickable(1, 2, 0, 0)),
            NoPickReason::Blocked
        );
        assert_eq!(
            no_pick_reason(&unpickable(0, 0, 1, 0)),
            NoPickReason::Blocked
        );
        assert_eq!(no_pick_reason(&NoPick::EmptyBin), NoPickReason::Skipped);
    }
}
