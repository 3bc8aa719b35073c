//! Forward and inverse kinematics of the DOBOT Magician
//! (shared/reference/dobot-protocol.md §5).
//!
//! The rear arm (J2) is measured from vertical, the forearm (J3) from
//! horizontal, positive downwards, so that the factory home J = (0, 45, 45, 0)
//! gives the well-known pose (259.1, 0, −8.5) with the default 59.7 mm tool
//! bias. The end-effector rotation r is J1 + J4, as the firmware reports it.

/// Rear arm length, mm.
pub const REAR_ARM_MM: f64 = 135.0;
/// Forearm length, mm.
pub const FOREARM_MM: f64 = 147.0;

/// Joint ranges, degrees, J1..J4 (User Guide V2.3.1 Table 2.2).
pub const JOINT_LIMITS_DEG: [(f64, f64); 4] =
    [(-90.0, 90.0), (0.0, 85.0), (-10.0, 90.0), (-90.0, 90.0)];

use firmware_protocol::AlarmCode;

/// Joint angles J1..J4, degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Joints(pub [f64; 4]);

/// Cartesian pose of the tool point: x, y, z in mm, r in degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub r: f64,
}

impl Pose {
    pub fn as_array(&self) -> [f64; 4] {
        [self.x, self.y, self.z, self.r]
    }

    pub fn from_array(a: [f64; 4]) -> Pose {
        Pose {
            x: a[0],
            y: a[1],
            z: a[2],
            r: a[3],
        }
    }
}

/// The end-effector bias (SetEndEffectorParams, ID 60): the tool point
/// relative to the end of the forearm, in the arm's radial frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ToolBias {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl Default for ToolBias {
    /// The bias most scripts set for the suction cup and gripper.
    fn default() -> Self {
        ToolBias {
            x: 59.7,
            y: 0.0,
            z: 0.0,
        }
    }
}

/// Why a target cannot be reached; each maps to the alarm the firmware raises.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error, serde::Serialize)]
pub enum Unreachable {
    #[error("target out of the workspace (no inverse solution)")]
    OutOfWorkspace,
    #[error("J{joint} beyond its {} limit", if *upper { "upper" } else { "lower" })]
    JointLimit { joint: u8, upper: bool },
}

impl Unreachable {
    pub fn alarm_code(&self) -> AlarmCode {
        match self {
            Unreachable::OutOfWorkspace => AlarmCode::PLAN_INVERSE_CALC,
            // The limit alarms run J1+, J1−, J2+, J2− ...
            Unreachable::JointLimit { joint, upper } => {
                AlarmCode(AlarmCode::LIMIT_J1_POS.0 + 2 * (joint - 1) + u8::from(!upper))
            }
        }
    }
}

pub fn forward(j: &Joints, bias: &ToolBias) -> Pose {
    let [j1, j2, j3, j4] = j.0.map(f64::to_radians);
    let radial = REAR_ARM_MM * j2.sin() + FOREARM_MM * j3.cos() + bias.x;
    Pose {
        x: radial * j1.cos() - bias.y * j1.sin(),
        y: radial * j1.sin() + bias.y * j1.cos(),
        z: REAR_ARM_MM * j2.cos() - FOREARM_MM * j3.sin() + bias.z,
        r: (j1 + j4).to_degrees(),
    }
}

/// The elbow-up solution the Magician uses, checked against the joint limits.
pub fn inverse(p: &Pose, bias: &ToolBias) -> Result<Joints, Unreachable> {
    let planar_sq = p.x * p.x + p.y * p.y - bias.y * bias.y;
    if planar_sq < 0.0 {
        return Err(Unreachable::OutOfWorkspace);
    }
    let radial = planar_sq.sqrt();
    let j1 = p.y.atan2(p.x) - bias.y.atan2(radial);
    // The wrist point relative to the J2 pivot.
    let (w_r, w_z) = (radial - bias.x, p.z - bias.z);
    let d = w_r.hypot(w_z);
    let (l1, l2) = (REAR_ARM_MM, FOREARM_MM);
    if d > l1 + l2 || d < (l1 - l2).abs() || d == 0.0 {
        return Err(Unreachable::OutOfWorkspace);
    }
    let cos_gamma = ((l1 * l1 + d * d - l2 * l2) / (2.0 * l1 * d)).clamp(-1.0, 1.0);
    let rear_elevation = w_z.atan2(w_r) + cos_gamma.acos();
    let (elbow_r, elbow_z) = (l1 * rear_elevation.cos(), l1 * rear_elevation.sin());
    let fore_elevation = (w_z - elbow_z).atan2(w_r - elbow_r);
    let j1_deg = j1.to_degrees();
    let joints = Joints([
        j1_deg,
        90.0 - rear_elevation.to_degrees(),
        -fore_elevation.to_degrees(),
        p.r - j1_deg,
    ]);
    check_limits(&joints)?;
    Ok(joints)
}

pub fn check_limits(j: &Joints) -> Result<(), Unreachable> {
    // A hair of slack so that a pose computed from in-range joints and
    // converted back is not rejected for rounding.
    const SLACK_DEG: f64 = 1e-6;
    for (i, (&angle, &(lo, hi))) in j.0.iter().zip(JOINT_LIMITS_DEG.iter()).enumerate() {
        let joint = i as u8 + 1;
        if angle > hi + SLACK_DEG {
            return Err(Unreachable::JointLimit { joint, upper: true });
        }
        if angle < lo - SLACK_DEG {
            return Err(Unreachable::JointLimit {
                joint,
                upper: false,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn factory_home_gives_the_known_pose() {
        let p = forward(&Joints([0.0, 45.0, 45.0, 0.0]), &ToolBias::default());
        assert!(close(p.x, 259.1, 0.05), "{p:?}");
        assert!(close(p.y, 0.0, 1e-9));
        assert!(close(p.z, -8.49, 0.01), "{p:?}");
        assert!(close(p.r, 0.0, 1e-9));
    }

    #[test]
    fn inverse_undoes_forward_over_the_joint_box() {
        let bias = ToolBias {
            x: 59.7,
            y: 3.0,
            z: -5.0,
        };
        for j1 in [-80.0, -30.0, 0.0, 45.0, 85.0] {
            for j2 in [5.0, 30.0, 60.0, 80.0] {
                for j3 in [-5.0, 20.0, 50.0, 85.0] {
                    let j = Joints([j1, j2, j3, 10.0]);
                    let p = forward(&j, &bias);
                    let back = inverse(&p, &bias).unwrap_or_else(|e| panic!("{j:?} -> {p:?}: {e}"));
                    for (a, b) in j.0.iter().zip(back.0.iter()) {
                        assert!(close(*a, *b, 1e-6), "{j:?} -> {back:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn beyond_reach_is_an_inverse_calc_alarm() {
        let far = Pose {
            x: 400.0,
            y: 0.0,
            z: 0.0,
            r: 0.0,
        };
        let err = inverse(&far, &ToolBias::default()).unwrap_err();
        assert_eq!(err, Unreachable::OutOfWorkspace);
        assert_eq!(err.alarm_code(), AlarmCode(0x11));
    }

    #[test]
    fn behind_the_base_is_a_j1_limit_alarm() {
        let behind = Pose {
            x: -200.0,
            y: 10.0,
            z: 0.0,
            r: 0.0,
        };
        let err = inverse(&behind, &ToolBias::default()).unwrap_err();
        assert_eq!(
            err,
            Unreachable::JointLimit {
                joint: 1,
                upper: true
            }
        );
        assert_eq!(err.alarm_code(), AlarmCode(0x40));
        let low_r = Pose {
            x: 200.0,
            y: 0.0,
            z: 0.0,
            r: -120.0,
        };
        assert_eq!(
            inverse(&low_r, &ToolBias::default())
                .unwrap_err()
                .alarm_code(),
            AlarmCode(0x47)
        );
    }
}
