//! PTP motion planning and timing: every move is a list of segments, each
//! a straight line in joint space (MOVJ) or in Cartesian space (MOVL), timed
//! with a trapezoidal velocity profile from the PTP parameters.

pub use firmware_protocol::params::PtpMode;

use super::kinematics::{self, forward, inverse, Joints, Pose, ToolBias, Unreachable};

/// Highest joint speeds of the Magician datasheet (250 g load): J1..J3
/// 320 °/s, the servo J4 480 °/s. Parameters above them are clamped, so a
/// client cannot make the twin faster than the arm.
pub const MAX_JOINT_DEG_S: [f64; 4] = [320.0, 320.0, 320.0, 480.0];

/// The PTP parameters (IDs 80..83), as the firmware keeps them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PtpParams {
    pub joint_velocity: [f64; 4],
    pub joint_acceleration: [f64; 4],
    pub xyz_velocity: f64,
    pub r_velocity: f64,
    pub xyz_acceleration: f64,
    pub r_acceleration: f64,
    pub jump_height: f64,
    /// Highest z a JUMP may lift to.
    pub jump_z_limit: f64,
    /// Percent.
    pub velocity_ratio: f64,
    /// Percent.
    pub acceleration_ratio: f64,
}

impl Default for PtpParams {
    fn default() -> Self {
        PtpParams {
            joint_velocity: [200.0; 4],
            joint_acceleration: [200.0; 4],
            xyz_velocity: 200.0,
            r_velocity: 200.0,
            xyz_acceleration: 200.0,
            r_acceleration: 200.0,
            jump_height: 20.0,
            jump_z_limit: 150.0,
            velocity_ratio: 100.0,
            acceleration_ratio: 100.0,
        }
    }
}

impl PtpParams {
    fn scale(&self, v: f64, a: f64) -> (f64, f64) {
        // A zero or negative parameter would freeze the arm forever; the
        // firmware's behaviour is unknown, so the twin keeps a crawl.
        const FLOOR: f64 = 0.1;
        (
            (v * self.velocity_ratio / 100.0).max(FLOOR),
            (a * self.acceleration_ratio / 100.0).max(FLOOR),
        )
    }
}

/// A trapezoidal (or, for short moves, triangular) velocity profile over a
/// distance `d`: accelerate at `a` up to `v`, cruise, decelerate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Trapezoid {
    d: f64,
    v: f64,
    a: f64,
}

impl Trapezoid {
    pub fn new(d: f64, v: f64, a: f64) -> Trapezoid {
        let d = d.abs();
        // Short move: the peak speed is reached only at the middle.
        let v = v.min((d * a).sqrt());
        Trapezoid { d, v, a }
    }

    pub fn duration(&self) -> f64 {
        if self.d == 0.0 {
            0.0
        } else {
            self.d / self.v + self.v / self.a
        }
    }

    /// Fraction of the distance covered at time t.
    pub fn progress(&self, t: f64) -> f64 {
        let total = self.duration();
        if t >= total || self.d == 0.0 {
            return 1.0;
        }
        let ramp = self.v / self.a;
        let covered = if t <= ramp {
            0.5 * self.a * t * t
        } else if t <= total - ramp {
            0.5 * self.a * ramp * ramp + self.v * (t - ramp)
        } else {
            let left = total - t;
            self.d - 0.5 * self.a * left * left
        };
        (covered / self.d).clamp(0.0, 1.0)
    }

    /// The same shape stretched to take `k` times as long.
    fn stretched(&self, k: f64) -> Trapezoid {
        Trapezoid {
            d: self.d,
            v: self.v / k,
            a: self.a / (k * k),
        }
    }
}

/// A straight line in joint or Cartesian space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Path {
    Joint {
        from: Joints,
        to: Joints,
    },
    /// `end` is the joint solution of `to`, computed once when planned.
    Linear {
        from: Pose,
        to: Pose,
        end: Joints,
    },
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    pub path: Path,
    /// The profile of the slowest axis; every axis follows its shape.
    pub profile: Trapezoid,
}

impl Segment {
    pub fn duration(&self) -> f64 {
        self.profile.duration()
    }

    pub fn joints_at(&self, t: f64, bias: &ToolBias) -> Joints {
        let s = self.profile.progress(t);
        match self.path {
            Path::Joint { from, to } => Joints(lerp4(from.0, to.0, s)),
            Path::Linear { from, to, end } => {
                let p = Pose::from_array(lerp4(from.as_array(), to.as_array(), s));
                // The line was checked at close intervals when planned; a
                // rounding miss between checks holds the end solution.
                inverse(&p, bias).unwrap_or(end)
            }
        }
    }

    pub fn end_joints(&self) -> Joints {
        match self.path {
            Path::Joint { to, .. } => to,
            Path::Linear { end, .. } => end,
        }
    }
}

fn lerp4(a: [f64; 4], b: [f64; 4], s: f64) -> [f64; 4] {
    std::array::from_fn(|i| a[i] + (b[i] - a[i]) * s)
}

/// A planned move: segments run one after another.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    pub segments: Vec<Segment>,
}

impl Plan {
    pub fn duration(&self) -> f64 {
        self.segments.iter().map(Segment::duration).sum()
    }

    /// Joints `t` seconds after the start.
    pub fn joints_at(&self, mut t: f64, bias: &ToolBias) -> Option<Joints> {
        for seg in &self.segments {
            if t <= seg.duration() {
                return Some(seg.joints_at(t, bias));
            }
            t -= seg.duration();
        }
        self.segments.last().map(Segment::end_joints)
    }
}

/// Plans a SetPTPCmd from the current joints. A target (or a waypoint of a
/// straight line) the arm cannot reach is the alarm the firmware raises.
pub fn plan_ptp(
    mode: PtpMode,
    target: [f64; 4],
    start: Joints,
    bias: &ToolBias,
    params: &PtpParams,
) -> Result<Plan, Unreachable> {
    use PtpMode::*;
    let here = forward(&start, bias);
    let add = |a: [f64; 4]| std::array::from_fn(|i| a[i] + target[i]);
    let segments = match mode {
        MovjXyz => vec![joint_segment(
            start,
            inverse(&Pose::from_array(target), bias)?,
            params,
        )],
        MovjXyzInc => vec![joint_segment(
            start,
            inverse(&Pose::from_array(add(here.as_array())), bias)?,
            params,
        )],
        MovjAngle => vec![joint_segment(start, limited(Joints(target))?, params)],
        MovjAngleInc => vec![joint_segment(start, limited(Joints(add(start.0)))?, params)],
        MovlXyz => vec![linear_segment(
            here,
            Pose::from_array(target),
            bias,
            params,
        )?],
        MovlXyzInc => vec![linear_segment(
            here,
            Pose::from_array(add(here.as_array())),
            bias,
            params,
        )?],
        MovlAngle => {
            let to = forward(&limited(Joints(target))?, bias);
            vec![linear_segment(here, to, bias, params)?]
        }
        JumpXyz | JumpMovlXyz => jump(
            here,
            Pose::from_array(target),
            mode == JumpMovlXyz,
            bias,
            params,
        )?,
        JumpAngle => {
            let to = forward(&limited(Joints(target))?, bias);
            jump(here, to, false, bias, params)?
        }
    };
    Ok(Plan { segments })
}

fn limited(j: Joints) -> Result<Joints, Unreachable> {
    kinematics::check_limits(&j).map(|()| j)
}

/// The z a JUMP between ends at `from_z` and `to_z` lifts to: the jump
/// height above the higher end, never above the z limit (unless an end
/// already is).
pub fn jump_top(from_z: f64, to_z: f64, jump_height: f64, jump_z_limit: f64) -> f64 {
    let higher = from_z.max(to_z);
    (higher + jump_height).min(jump_z_limit.max(higher))
}

/// JUMP: straight up to [`jump_top`], across, straight down.
fn jump(
    from: Pose,
    to: Pose,
    linear_across: bool,
    bias: &ToolBias,
    params: &PtpParams,
) -> Result<Vec<Segment>, Unreachable> {
    let top = jump_top(from.z, to.z, params.jump_height, params.jump_z_limit);
    let lifted = Pose { z: top, ..from };
    let above = Pose { z: top, ..to };
    let up = linear_segment(from, lifted, bias, params)?;
    let across = if linear_across {
        linear_segment(lifted, above, bias, params)?
    } else {
        joint_segment(inverse(&lifted, bias)?, inverse(&above, bias)?, params)
    };
    let down = linear_segment(above, to, bias, params)?;
    Ok(vec![up, across, down])
}

pub(crate) fn joint_segment(from: Joints, to: Joints, params: &PtpParams) -> Segment {
    let profiles = (0..4).map(|i| {
        let (v, a) = params.scale(params.joint_velocity[i], params.joint_acceleration[i]);
        Trapezoid::new(to.0[i] - from.0[i], v.min(MAX_JOINT_DEG_S[i]), a)
    });
    Segment {
        path: Path::Joint { from, to },
        profile: slowest(profiles),
    }
}

fn linear_segment(
    from: Pose,
    to: Pose,
    bias: &ToolBias,
    params: &PtpParams,
) -> Result<Segment, Unreachable> {
    // Every point of a straight line must be reachable, not only its end.
    const CHECKS: usize = 32;
    let mut joints = Vec::with_capacity(CHECKS + 1);
    for k in 0..=CHECKS {
        let s = k as f64 / CHECKS as f64;
        joints.push(inverse(
            &Pose::from_array(lerp4(from.as_array(), to.as_array(), s)),
            bias,
        )?);
    }
    let xyz = ((to.x - from.x).powi(2) + (to.y - from.y).powi(2) + (to.z - from.z).powi(2)).sqrt();
    let (v, a) = params.scale(params.xyz_velocity, params.xyz_acceleration);
    let (rv, ra) = params.scale(params.r_velocity, params.r_acceleration);
    let mut profile = slowest(
        [
            Trapezoid::new(xyz, v, a),
            Trapezoid::new(to.r - from.r, rv, ra),
        ]
        .into_iter(),
    );
    // Near the edge of the workspace a straight line needs fast joints;
    // slow the whole line down where it would exceed their top speed.
    if profile.d > 0.0 {
        let peak_progress_rate = profile.v / profile.d;
        let mut k: f64 = 1.0;
        for w in joints.windows(2) {
            for ((a, b), max) in w[0].0.iter().zip(w[1].0.iter()).zip(MAX_JOINT_DEG_S) {
                let joint_per_progress = (b - a).abs() * CHECKS as f64;
                k = k.max(joint_per_progress * peak_progress_rate / max);
            }
        }
        profile = profile.stretched(k);
    }
    let end = joints[CHECKS];
    Ok(Segment {
        path: Path::Linear { from, to, end },
        profile,
    })
}

fn slowest(profiles: impl Iterator<Item = Trapezoid>) -> Trapezoid {
    profiles.fold(Trapezoid::new(0.0, 1.0, 1.0), |best, p| {
        if p.duration() > best.duration() {
            p
        } else {
            best
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn home() -> Joints {
        Joints([0.0, 45.0, 45.0, 0.0])
    }

    #[test]
    fn trapezoid_timing() {
        // 200 mm at 100 mm/s, 100 mm/s²: 1 s up, 1 s down, 1 s cruise.
        let t = Trapezoid::new(200.0, 100.0, 100.0);
        assert!((t.duration() - 3.0).abs() < 1e-12);
        assert!((t.progress(1.0) - 0.25).abs() < 1e-12);
        assert!((t.progress(1.5) - 0.5).abs() < 1e-12);
        // Too short to cruise: triangle, 2·sqrt(d/a).
        let tri = Trapezoid::new(4.0, 100.0, 100.0);
        assert!((tri.duration() - 0.4).abs() < 1e-12);
        assert_eq!(Trapezoid::new(0.0, 1.0, 1.0).duration(), 0.0);
    }

    #[test]
    fn lower_velocity_ratio_makes_moves_slower() {
        let bias = ToolBias::default();
        let target = [200.0, 50.0, 20.0, 0.0];
        let fast = plan_ptp(
            PtpMode::MovlXyz,
            target,
            home(),
            &bias,
            &PtpParams::default(),
        )
        .unwrap();
        let slow_params = PtpParams {
            velocity_ratio: 25.0,
            acceleration_ratio: 25.0,
            ..PtpParams::default()
        };
        let slow = plan_ptp(PtpMode::MovlXyz, target, home(), &bias, &slow_params).unwrap();
        // A quarter of the speed and acceleration: a triangular profile takes
        // twice as long, a cruising one longer still.
        assert!(
            slow.duration() > 1.9 * fast.duration(),
            "{} vs {}",
            slow.duration(),
            fast.duration()
        );
    }

    #[test]
    fn every_mode_ends_at_its_target() {
        let bias = ToolBias::default();
        let params = PtpParams::default();
        let start_pose = forward(&home(), &bias);
        let xyz = [220.0, -40.0, 10.0, 15.0];
        let angles = [10.0, 30.0, 40.0, 5.0];
        let cases: [(u8, [f64; 4], Pose); 10] = [
            (0, xyz, Pose::from_array(xyz)),
            (1, xyz, Pose::from_array(xyz)),
            (2, xyz, Pose::from_array(xyz)),
            (3, angles, forward(&Joints(angles), &bias)),
            (4, angles, forward(&Joints(angles), &bias)),
            (5, angles, forward(&Joints(angles), &bias)),
            (
                6,
                [5.0, -5.0, 5.0, 5.0],
                forward(&Joints([5.0, 40.0, 50.0, 5.0]), &bias),
            ),
            (
                7,
                [10.0, 0.0, -10.0, 0.0],
                Pose {
                    x: start_pose.x + 10.0,
                    z: start_pose.z - 10.0,
                    ..start_pose
                },
            ),
            (
                8,
                [0.0, 20.0, 0.0, 0.0],
                Pose {
                    y: start_pose.y + 20.0,
                    ..start_pose
                },
            ),
            (9, xyz, Pose::from_array(xyz)),
        ];
        for (code, target, want) in cases {
            let plan = plan_ptp(
                PtpMode::try_from(code).unwrap(),
                target,
                home(),
                &bias,
                &params,
            )
            .unwrap();
            let end = forward(&plan.joints_at(plan.duration(), &bias).unwrap(), &bias);
            for (a, b) in end.as_array().iter().zip(want.as_array().iter()) {
                assert!((a - b).abs() < 1e-6, "mode {code}: {end:?} != {want:?}");
            }
        }
    }

    #[test]
    fn jump_lifts_to_the_jump_height_then_descends() {
        let bias = ToolBias::default();
        let params = PtpParams {
            jump_height: 30.0,
            ..PtpParams::default()
        };
        let plan = plan_ptp(
            PtpMode::JumpXyz,
            [200.0, 60.0, -20.0, 0.0],
            home(),
            &bias,
            &params,
        )
        .unwrap();
        assert_eq!(plan.segments.len(), 3);
        let top = -8.485 + 30.0;
        for (seg, z) in [(0, top), (1, top), (2, -20.0)] {
            let end = forward(&plan.segments[seg].end_joints(), &bias);
            assert!((end.z - z).abs() < 0.01, "segment {seg} ends at {end:?}");
        }
        // Straight up: x and y hold while lifting.
        let lifted = forward(&plan.segments[0].end_joints(), &bias);
        assert!(
            (lifted.x - 259.104).abs() < 0.01 && lifted.y.abs() < 1e-9,
            "{lifted:?}"
        );
        let capped = PtpParams {
            jump_height: 30.0,
            jump_z_limit: 0.0,
            ..PtpParams::default()
        };
        let plan = plan_ptp(
            PtpMode::JumpXyz,
            [200.0, 60.0, -20.0, 0.0],
            home(),
            &bias,
            &capped,
        )
        .unwrap();
        let lifted = forward(&plan.segments[0].end_joints(), &bias);
        assert!((lifted.z - 0.0).abs() < 1e-6, "{lifted:?}");
    }

    #[test]
    fn an_unreachable_waypoint_of_a_line_is_rejected() {
        let bias = ToolBias::default();
        // Both ends reachable; the straight line between them passes too
        // close to the base.
        let start = inverse(
            &Pose {
                x: 100.0,
                y: 150.0,
                z: 0.0,
                r: 0.0,
            },
            &bias,
        )
        .unwrap();
        let err = plan_ptp(
            PtpMode::MovlXyz,
            [100.0, -150.0, 0.0, 0.0],
            start,
            &bias,
            &PtpParams::default(),
        );
        assert!(err.is_err());
        assert!(plan_ptp(
            PtpMode::MovjXyz,
            [100.0, -150.0, 0.0, 0.0],
            start,
            &bias,
            &PtpParams::default()
        )
        .is_ok());
    }
}
