//! Inputs of the cell state machine: everything the world tells the
//! controller. Positions are integers (micrometres, millidegrees) so that a
//! recorded run replays exactly, with no float formatting in between.
use serde::{Deserialize, Serialize};

/// Monotonic time in milliseconds, as the I/O loop read it from its clock.
/// The state machine never reads a clock itself.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
#[serde(transparent)]
pub struct Millis(pub u64);

impl Millis {
    pub fn after(self, ms: u64) -> Millis {
        Millis(self.0.saturating_add(ms))
    }
}

/// A tool pose in the cell frame (the arm's base frame): x, y, z in
/// micrometres, r (the end effector's rotation) in millidegrees.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Pose {
    pub x_um: i32,
    pub y_um: i32,
    pub z_um: i32,
    pub r_mdeg: i32,
}

/// The end effector a pick uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ToolKind {
    Suction,
    Gripper,
}

/// One workpiece chosen by the planner: where to grasp it and with what.
/// `workpiece` is the perception's id, used in the production log only.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PickTarget {
    pub workpiece: u16,
    pub pose: Pose,
    pub tool: ToolKind,
}

/// Why the planner found nothing to pick although the bin is not empty.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum NoPickReason {
    /// Every candidate touches a neighbour.
    Blocked,
    /// Every candidate is outside the arm's reach.
    Unreachable,
    /// Every candidate is on the cell's skip list.
    Skipped,
    /// Nothing is blocked, but no candidate could be measured well enough
    /// to take: too little or spread depth, no or a weak angle, or only
    /// part of its face in view. The plan does not guess.
    Unmeasured,
}

/// The controller's own stages whose time budget the I/O loop watches.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Stage {
    Capture,
    Perceive,
    Plan,
}

/// Console commands of the technician.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Command {
    /// Stop at the end of the current pick (a cycle stop).
    Pause,
    /// Continue after Pause; from Idle or Done, home and start picking.
    Resume,
    /// Acknowledge a fault: Fault -> Idle.
    Ack,
    /// Operator stop: safe stop now, then Fault until Ack.
    Stop,
    EnterMaintenance,
    ExitMaintenance,
    /// Home the arm and stay Idle.
    Home,
}

/// One input of the state machine.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Event {
    /// The clock moved: fire whatever deadline has passed
    /// (`Cell::handle_timeout` sends this).
    Tick,
    /// The driver opened the arm and reconciled with it (at boot and after
    /// every reconnect). `holding`: the end effector is on, a workpiece may
    /// be held.
    ArmReady {
        holding: Option<ToolKind>,
    },
    /// A queued arm command (move, home, tool) finished.
    CommandDone {
        id: u32,
    },
    /// A queued arm command failed or was refused.
    CommandFailed {
        id: u32,
    },
    /// The arm reports an alarm (collision, limit, ...).
    Alarm {
        code: u16,
    },
    /// The serial link to the arm is gone.
    LinkLost,
    /// A stereo frame was captured at `captured` (the loop's clock).
    FrameArrived {
        seq: u64,
        captured: Millis,
    },
    /// Perception of frame `frame_seq`: workpieces in the bin and in the
    /// tray, and whether the location asked for in `Action::Perceive::check`
    /// is still occupied (false when nothing was asked).
    Perceived {
        frame_seq: u64,
        in_bin: u16,
        in_tray: u16,
        occupied: bool,
    },
    /// The planner's answer to `Action::Plan { frame_seq, epoch }`.
    PlanReady {
        epoch: u32,
        frame_seq: u64,
        target: PickTarget,
    },
    NothingPickable {
        epoch: u32,
        frame_seq: u64,
        reason: NoPickReason,
    },
    /// A stage took longer than its budget.
    Overrun {
        stage: Stage,
    },
    Console(Command),
    /// SIGTERM: safe stop and stop for good.
    Shutdown,
}
