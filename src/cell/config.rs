//! Tunables of the cell state machine; the controller's config file
//! deserialises into this.
use serde::{Deserialize, Serialize};

use super::event::Pose;

/// How long each state may wait for its answer before the cell faults.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Timeouts {
    pub boot_ms: u64,
    pub home_ms: u64,
    /// One queued move (Approach, Descend, Lift, Place, Park).
    pub motion_ms: u64,
    /// One end effector command (Grasp, Release).
    pub tool_ms: u64,
    pub frame_ms: u64,
    pub perceive_ms: u64,
    pub plan_ms: u64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellConfig {
    pub timeouts: Timeouts,
    /// Grasps of one workpiece before it is skipped (at least 1).
    pub max_grasp_attempts: u8,
    /// NothingPickable answers in a row before the cell goes Idle.
    pub max_nothing_pickable: u8,
    /// Overruns between two picks before the cell faults.
    pub max_overruns: u16,
    pub watchdog_ms: u64,
    /// Dwell after the end effector switches (vacuum build-up, drop).
    pub tool_settle_ms: u64,
    /// Height above the target of the approach and lift poses.
    pub approach_clearance_um: i32,
    /// Two targets this close in x and y are the same workpiece.
    pub same_workpiece_um: i32,
    /// Drop pose above the tray.
    pub tray: Pose,
    /// Pose out of the cameras' view, where the arm waits for a frame.
    pub park: Pose,
}

impl Default for CellConfig {
    fn default() -> Self {
        CellConfig {
            timeouts: Timeouts {
                boot_ms: 10_000,
                home_ms: 30_000,
                motion_ms: 10_000,
                tool_ms: 2_000,
                frame_ms: 2_000,
                perceive_ms: 5_000,
                plan_ms: 2_000,
            },
            max_grasp_attempts: 3,
            max_nothing_pickable: 3,
            max_overruns: 5,
            watchdog_ms: 1_000,
            tool_settle_ms: 300,
            approach_clearance_um: 20_000,
            same_workpiece_um: 3_000,
            tray: Pose {
                x_um: 150_000,
                y_um: -150_000,
                z_um: 30_000,
                r_mdeg: 0,
            },
            // The configuration's default [park]: higher, and approaches
            // near the base pass J2's limit (session 17).
            park: Pose {
                x_um: 150_000,
                y_um: 150_000,
                z_um: 0,
                r_mdeg: 0,
            },
        }
    }
}
