//! The states of the cell and the causes of a fault.
use serde::{Deserialize, Serialize};

use super::event::Stage;

/// Where the cell is. The data of a state (the pick in progress, the frame,
/// the fault cause) lives in `Cell`, so that states stay plain names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum State {
    /// Waiting for the arm driver to connect and reconcile.
    Boot,
    Homing,
    /// Homed or acknowledged, not picking; waits for Resume.
    Idle,
    /// Waiting for a frame captured after the request.
    Capture,
    Perceive,
    Plan,
    /// Jump to above the target.
    Approach,
    /// Straight down onto the target.
    Descend,
    /// End effector on, then settle.
    Grasp,
    /// Straight up to above the target.
    Lift,
    /// Jump to the tray.
    Place,
    /// End effector off, then settle.
    Release,
    /// Jump to the park pose, out of the cameras' view.
    Park,
    /// Capture and perceive the next frame, judge the pick.
    Verify,
    Paused,
    /// Safe-stopped; waits for the technician's Ack.
    Fault,
    Maintenance,
    /// The bin is empty.
    Done,
    /// Shut down (SIGTERM); terminal.
    Stopped,
}

impl State {
    pub const ALL: [State; 19] = [
        State::Boot,
        State::Homing,
        State::Idle,
        State::Capture,
        State::Perceive,
        State::Plan,
        State::Approach,
        State::Descend,
        State::Grasp,
        State::Lift,
        State::Place,
        State::Release,
        State::Park,
        State::Verify,
        State::Paused,
        State::Fault,
        State::Maintenance,
        State::Done,
        State::Stopped,
    ];
}

/// Why the cell entered Fault.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum FaultCause {
    Alarm {
        code: u16,
    },
    LinkLost,
    CommandFailed {
        id: u32,
    },
    /// The state's deadline passed.
    Timeout {
        state: State,
    },
    /// The arm's end effector was on at boot: a workpiece may be held.
    HeldAtBoot,
    /// A workpiece left the bin but did not reach the tray.
    WorkpieceLost,
    /// More overruns between two picks than the config allows.
    Overruns {
        stage: Stage,
    },
    /// The skip list is full.
    TooManySkipped,
    OperatorStop,
}
