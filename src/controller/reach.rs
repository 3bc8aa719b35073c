//! Whether the arm can make a pick's moves, checked before the cell commits
//! to it. Otherwise a workpiece near the bin's inner edge, where the
//! Magician's forearm runs out (140 mm from the base it reaches only z -38
//! to 11 mm), is commanded anyway, and the arm stops with an alarm: a fault
//! and a technician for a pick the plan could have told apart.
//!
//! The geometry is the Magician's (shared/reference/dobot-protocol.md §5)
//! in `twin::arm::kinematics`, the module the simulated arm moves by, so
//! that the check and the twin's alarms agree.

use twin::arm::kinematics::{inverse, Pose as ArmPose, ToolBias, Unreachable};
use twin::arm::motion::jump_top;

use crate::cell::Pose;
use crate::config::Config;

/// The moves of a pick that pass over its target: the JUMP to above it
/// lifts to its top, comes across and descends straight down, then the
/// cell goes straight down to the grasp and back up. The JUMP across runs
/// in joint space between two reachable ends, which keeps every joint
/// within its range; the straight parts are checked point by point, as
/// the arm's firmware plans them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reach {
    /// The tool point relative to the forearm's end: the arm's default end
    /// effector bias, which the cell does not change.
    pub bias: ToolBias,
    /// z the JUMP starts from: the park pose's, where the cell waits for
    /// the frame it plans from (arm frame, mm).
    pub park_z_mm: f64,
    /// The approach pose's height above the grasp.
    pub clearance_mm: f64,
    /// SetPTPJumpParams: the lift above the higher end, and its ceiling.
    pub jump_height_mm: f64,
    pub jump_z_limit_mm: f64,
}

/// Points checked per millimetre of a straight move (and at both ends).
const CHECKS_PER_MM: f64 = 1.0;

impl Reach {
    pub fn new(config: &Config) -> Reach {
        Reach {
            bias: ToolBias::default(),
            park_z_mm: config.park.z_mm,
            clearance_mm: config.cell.approach_clearance_mm,
            jump_height_mm: config.speeds.jump_height_mm,
            jump_z_limit_mm: config.speeds.jump_z_limit_mm,
        }
    }

    /// Whether the arm reaches every point of the vertical line above the
    /// grasp `pose` (arm frame) from the grasp up to the JUMP's top.
    pub fn check(&self, pose: &Pose) -> Result<(), Unreachable> {
        let mm = |um: i32| f64::from(um) / 1000.0;
        let grasp = ArmPose {
            x: mm(pose.x_um),
            y: mm(pose.y_um),
            z: mm(pose.z_um),
            r: mm(pose.r_mdeg),
        };
        // As the firmware plans a JUMP from the park pose to the approach.
        let top = jump_top(
            self.park_z_mm,
            grasp.z + self.clearance_mm,
            self.jump_height_mm,
            self.jump_z_limit_mm,
        );
        let steps = ((top - grasp.z) * CHECKS_PER_MM).ceil().max(1.0) as usize;
        (0..=steps).try_for_each(|k| {
            let z = grasp.z + (top - grasp.z) * k as f64 / steps as f64;
            inverse(&ArmPose { z, ..grasp }, &self.bias).map(|_| ())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reach() -> Reach {
        Reach::new(&Config::default())
    }

    fn at(x_mm: f64, z_mm: f64) -> Pose {
        let um = |mm: f64| (mm * 1000.0).round() as i32;
        Pose {
            x_um: um(x_mm),
            y_um: 0,
            z_um: um(z_mm),
            r_mdeg: 0,
        }
    }

    /// The default cell: stage at z -60, a 10 mm cube's face at -50, the
    /// grasp half an edge lower.
    #[test]
    fn the_middle_of_the_bin_is_in_reach_and_its_inner_edge_is_not() {
        assert_eq!(reach().check(&at(200.0, -55.0)), Ok(()));
        assert_eq!(reach().check(&at(260.0, -55.0)), Ok(()));
        // 140 mm out the forearm reaches no lower than about z -38.
        assert!(reach().check(&at(140.0, -55.0)).is_err());
        // Beyond the arm's length nothing is in reach.
        assert_eq!(
            reach().check(&at(400.0, -55.0)),
            Err(Unreachable::OutOfWorkspace)
        );
    }

    /// The grasp itself is in reach, but the JUMP's top above it is not:
    /// close to the base, the rear arm would have to lean back past J2's
    /// lower limit (alarm 0x43 with the old park height of z 60).
    #[test]
    fn the_whole_line_up_to_the_jump_top_counts() {
        let grasp = at(170.0, -30.0);
        assert_eq!(reach().check(&grasp), Ok(()));
        let high_park = Reach {
            park_z_mm: 60.0,
            ..reach()
        };
        assert_eq!(
            high_park.check(&grasp),
            Err(Unreachable::JointLimit {
                joint: 2,
                upper: false
            })
        );
    }
}
