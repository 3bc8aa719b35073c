//! Outputs of the cell state machine: what the I/O loop must do.
use serde::{Deserialize, Serialize};

use super::event::{NoPickReason, PickTarget, Pose, ToolKind};
use super::state::{FaultCause, State};

/// The DOBOT point-to-point modes the cell uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum MotionMode {
    /// Lift to the safe height, traverse, lower (JUMP_XYZ).
    Jump,
    /// Straight line in the cell frame (MOVL_XYZ).
    Linear,
}

/// A production log record (picks, failed grasps, faults and counts).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Record {
    PickDone {
        target: PickTarget,
        attempt: u8,
        picks: u32,
    },
    /// The grasp failed and will be retried.
    FailedGrasp {
        target: PickTarget,
        attempt: u8,
    },
    /// The grasp failed `attempts` times; the workpiece is left in the bin.
    Skipped {
        target: PickTarget,
        attempts: u8,
    },
    Fault {
        cause: FaultCause,
        state: State,
    },
    /// Nothing could be picked several times in a row: Idle until a technician
    /// resumes.
    Stuck {
        reason: NoPickReason,
    },
    BinEmpty {
        picks: u32,
        skipped: u16,
    },
}

/// systemd notifications.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Notify {
    /// READY=1: the arm is homed and frames arrive.
    Ready,
    /// WATCHDOG=1.
    Watchdog,
    /// STOPPING=1.
    Stopping,
}

/// One output of the state machine. Arm commands carry an id; the driver
/// answers with `Event::CommandDone { id }` or `CommandFailed { id }`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Action {
    Home {
        id: u32,
    },
    MoveTo {
        id: u32,
        pose: Pose,
        mode: MotionMode,
    },
    Tool {
        id: u32,
        tool: ToolKind,
        on: bool,
    },
    /// Force-stop and clear the arm's queue; leave the end effector as it is.
    SafeStop,
    /// Deliver the next frame captured from now on.
    RequestFrame,
    /// Run perception on a frame; `check`: report whether this target's
    /// location is still occupied (verification after a pick).
    Perceive {
        frame_seq: u64,
        check: Option<PickTarget>,
    },
    /// Plan a pick on a perceived frame, excluding `Cell::skipped()`; the
    /// answer must echo `frame_seq` and `epoch`.
    Plan {
        frame_seq: u64,
        epoch: u32,
    },
    Log(Record),
    Notify(Notify),
}
