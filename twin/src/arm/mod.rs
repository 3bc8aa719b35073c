//! The simulated DOBOT Magician: the firmware's state machine in simulated
//! time, sans I/O. The server feeds it requests ([`Arm::handle`]) and the
//! clock ([`Arm::advance`]); it changes the [`World`] it is given and
//! reports what happened as [`ArmEvent`]s.
//!
//! Where the real firmware's behaviour is unknown (§4 of the protocol
//! notes), the twin picks the strict reading, so that a controller that
//! works against it also works against the arm:
//! - while an alarm is active the queue starts no new command (homing
//!   excepted: it runs, and clears the alarms);
//! - a move rejected with an alarm is consumed: its index counts as
//!   completed although the arm did not move;
//! - force-stop drops the running command without completing its index;
//! - a queued command sent into a full queue is dropped, and the reply
//!   carries the last index accepted.

pub mod collision;
pub mod kinematics;
pub mod motion;
pub mod queue;
pub mod tool;

use firmware_protocol::params::{
    DeviceString, EndEffectorParams, EndEffectorState, HomeParams, Pose as WirePose,
    PtpCommonParams, PtpCoordinateParams, PtpJointParams, PtpJumpParams, Version,
};
use firmware_protocol::{AlarmCode, Alarms, Command, Reply, Request};
use nalgebra::Isometry3;
use serde::Serialize;

use crate::world::{Place, World};
use kinematics::{forward, inverse, Joints, Pose, ToolBias};
use motion::{plan_ptp, Plan, PtpParams};
use queue::Queue;
use tool::{Miss, ToolGeometry, ToolKind};

/// The joints the arm starts at and homes to unless SetHOMEParams says
/// otherwise: the factory home, pose (259.1, 0, −8.5, 0).
pub const FACTORY_HOME: Joints = Joints([0.0, 45.0, 45.0, 0.0]);

/// Physics step: collisions and suction contact are checked this often
/// (simulated time) while the arm moves.
const STEP_S: f64 = 0.005;

#[derive(Clone, Debug, PartialEq)]
pub struct ArmConfig {
    pub queue_capacity: usize,
    pub tool: ToolKind,
    pub geometry: ToolGeometry,
    /// Simulated duration of SetHOMECmd. Undocumented (§4); the arm seeks
    /// its limit switches, and DobotLink allows 30 s.
    pub homing_s: f64,
    pub serial_number: String,
}

impl Default for ArmConfig {
    fn default() -> Self {
        ArmConfig {
            queue_capacity: queue::DEFAULT_CAPACITY,
            tool: ToolKind::Gripper,
            geometry: ToolGeometry::default(),
            homing_s: 12.0,
            serial_number: "PICKCELL-TWIN-0001".to_owned(),
        }
    }
}

/// Something physical that happened in the cell.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum ArmEvent {
    Pick {
        id: u32,
        tool: ToolKind,
    },
    Release {
        id: u32,
        place: &'static str,
        x: f64,
        y: f64,
        z: f64,
    },
    /// The tool was actuated and took nothing.
    Missed {
        tool: ToolKind,
        #[serde(flatten)]
        miss: Miss,
    },
    /// The tool met workpieces it does not hold, or a bin wall.
    Collision {
        tool: ToolKind,
        ids: Vec<u32>,
        pushed: Vec<u32>,
        wall: bool,
    },
    Alarm {
        code: u8,
        index: Option<u64>,
    },
    QueueFull {
        dropped: &'static str,
    },
    CommandDone {
        index: u64,
    },
}

/// A command the queue is running.
#[derive(Clone, Debug)]
struct Running {
    index: u64,
    started: f64,
    plan: Plan,
    /// Time spent standing after the plan (WAIT, homing's switch search).
    dwell: f64,
}

impl Running {
    fn end(&self) -> f64 {
        self.started + self.plan.duration() + self.dwell
    }
}

#[derive(Clone, Debug)]
struct Held {
    id: u32,
    /// The workpiece's pose in the tool frame, fixed at the pick.
    grasp: Isometry3<f64>,
}

pub struct Arm {
    config: ArmConfig,
    now: f64,
    joints: Joints,
    bias: ToolBias,
    params: PtpParams,
    home: Option<Pose>,
    homed: bool,
    alarms: Alarms,
    queue: Queue<Command>,
    running: Option<Running>,
    suction: EndEffectorState,
    gripper: EndEffectorState,
    held: Option<Held>,
    touching: Vec<u32>,
    /// Whether the tool was in a bin wall at the last physics step.
    in_wall: bool,
    stalled: Option<usize>,
    name: DeviceString,
    events: Vec<(f64, ArmEvent)>,
    world_changed: bool,
}

impl Arm {
    pub fn new(config: ArmConfig) -> Arm {
        let queue = Queue::new(config.queue_capacity);
        Arm {
            config,
            now: 0.0,
            joints: FACTORY_HOME,
            bias: ToolBias::default(),
            params: PtpParams::default(),
            home: None,
            homed: false,
            alarms: Alarms::default(),
            queue,
            running: None,
            suction: EndEffectorState {
                enable_ctrl: false,
                on: false,
            },
            gripper: EndEffectorState {
                enable_ctrl: false,
                on: false,
            },
            held: None,
            touching: Vec::new(),
            in_wall: false,
            stalled: None,
            name: DeviceString::try_from("Dobot Magician").unwrap_or_default(),
            events: Vec::new(),
            world_changed: false,
        }
    }

    pub fn now(&self) -> f64 {
        self.now
    }

    pub fn joints(&self) -> Joints {
        self.joints
    }

    pub fn pose(&self) -> Pose {
        forward(&self.joints, &self.bias)
    }

    pub fn alarms(&self) -> Alarms {
        self.alarms
    }

    pub fn held(&self) -> Option<u32> {
        self.held.as_ref().map(|h| h.id)
    }

    /// The tool frame in the world frame (z above the stage).
    pub fn tool_frame(&self, world: &World) -> Isometry3<f64> {
        let p = self.pose();
        tool::tool_frame(p.x, p.y, p.z - world.stage_z_mm, p.r)
    }

    /// What happened since the last call, with simulated times.
    pub fn drain_events(&mut self) -> Vec<(f64, ArmEvent)> {
        std::mem::take(&mut self.events)
    }

    /// Whether a workpiece was picked, released or pushed since the last call.
    pub fn take_world_changed(&mut self) -> bool {
        std::mem::take(&mut self.world_changed)
    }

    /// Answers one request at the current simulated time.
    pub fn handle(&mut self, request: &Request, world: &mut World) -> Reply {
        use Command as C;
        if request.command.is_write() && (request.queued || is_motion(&request.command)) {
            // Motion commands always go through the queue; their reply
            // follows the request's ctrl.
            let index = match self.queue.push(request.command.clone()) {
                Some(index) => index,
                None => {
                    self.emit(ArmEvent::QueueFull {
                        dropped: request.command.name(),
                    });
                    self.queue.last_index()
                }
            };
            return Reply::to_setter(request, index).unwrap_or(Reply::Ack(request.id()));
        }
        match &request.command {
            C::GetDeviceSn => Reply::DeviceSn(
                DeviceString::try_from(self.config.serial_number.as_str()).unwrap_or_default(),
            ),
            C::GetDeviceName => Reply::DeviceName(self.name.clone()),
            C::GetDeviceVersion => Reply::DeviceVersion(Version {
                major: 3,
                minor: 7,
                revision: 0,
                extra: heapless::Vec::new(),
            }),
            C::GetPose => Reply::Pose(self.wire_pose()),
            C::GetAlarms => Reply::Alarms(self.alarms),
            C::GetHomeParams => {
                let h = self
                    .home
                    .unwrap_or_else(|| forward(&FACTORY_HOME, &self.bias));
                Reply::HomeParams(HomeParams {
                    x: h.x as f32,
                    y: h.y as f32,
                    z: h.z as f32,
                    r: h.r as f32,
                })
            }
            C::GetHomeStatus => Reply::HomeStatus(self.homed),
            C::GetEndEffectorParams => Reply::EndEffectorParams(EndEffectorParams {
                x_bias: self.bias.x as f32,
                y_bias: self.bias.y as f32,
                z_bias: self.bias.z as f32,
            }),
            C::GetSuctionCup => Reply::SuctionCup(self.suction),
            C::GetGripper => Reply::Gripper(self.gripper),
            C::GetPtpJointParams => Reply::PtpJointParams(PtpJointParams {
                velocity: self.params.joint_velocity.map(|v| v as f32),
                acceleration: self.params.joint_acceleration.map(|v| v as f32),
            }),
            C::GetPtpCoordinateParams => Reply::PtpCoordinateParams(PtpCoordinateParams {
                xyz_velocity: self.params.xyz_velocity as f32,
                r_velocity: self.params.r_velocity as f32,
                xyz_acceleration: self.params.xyz_acceleration as f32,
                r_acceleration: self.params.r_acceleration as f32,
            }),
            C::GetPtpJumpParams => Reply::PtpJumpParams(PtpJumpParams {
                jump_height: self.params.jump_height as f32,
                z_limit: self.params.jump_z_limit as f32,
            }),
            C::GetPtpCommonParams => Reply::PtpCommonParams(PtpCommonParams {
                velocity_ratio: self.params.velocity_ratio as f32,
                acceleration_ratio: self.params.acceleration_ratio as f32,
            }),
            C::GetQueueCurrentIndex => Reply::QueueCurrentIndex(self.queue.current_index()),
            C::GetQueueLeftSpace => Reply::QueueLeftSpace(
                firmware_protocol::params::LeftSpace::U32(self.queue.left_space() as u32),
            ),
            C::GetQueueMotionFinish => {
                Reply::QueueMotionFinish(self.running.is_none() && self.queue.is_empty())
            }
            setter => {
                self.apply(setter, world);
                Reply::Ack(request.id())
            }
        }
    }

    fn wire_pose(&self) -> WirePose {
        let p = self.pose();
        WirePose {
            x: p.x as f32,
            y: p.y as f32,
            z: p.z as f32,
            r: p.r as f32,
            joints: self.joints.0.map(|j| j as f32),
        }
    }

    /// Runs a setter now: sent immediately, or reached in the queue.
    fn apply(&mut self, command: &Command, world: &mut World) {
        use Command as C;
        match command {
            C::SetDeviceName(name) => self.name = name.clone(),
            // Automatic (not manual) reset reads the angle sensors, which
            // in the twin always agree with the joints.
            C::ResetPose(p) if p.manual => {
                self.joints.0[1] = f64::from(p.rear_arm_angle);
                self.joints.0[2] = f64::from(p.front_arm_angle);
            }
            C::ClearAlarms => self.alarms = Alarms::default(),
            C::SetHomeParams(h) => {
                self.home = Some(Pose {
                    x: h.x.into(),
                    y: h.y.into(),
                    z: h.z.into(),
                    r: h.r.into(),
                })
            }
            C::SetEndEffectorParams(b) => {
                self.bias = ToolBias {
                    x: b.x_bias.into(),
                    y: b.y_bias.into(),
                    z: b.z_bias.into(),
                }
            }
            C::SetSuctionCup(state) => {
                self.suction = *state;
                if self.config.tool == ToolKind::SuctionCup {
                    self.actuate(world);
                }
            }
            C::SetGripper(state) => {
                self.gripper = *state;
                if self.config.tool == ToolKind::Gripper {
                    self.actuate(world);
                    // Closing or opening jaws can meet a workpiece too.
                    self.physics(world);
                }
            }
            C::SetPtpJointParams(p) => {
                self.params.joint_velocity = p.velocity.map(f64::from);
                self.params.joint_acceleration = p.acceleration.map(f64::from);
            }
            C::SetPtpCoordinateParams(p) => {
                self.params.xyz_velocity = p.xyz_velocity.into();
                self.params.r_velocity = p.r_velocity.into();
                self.params.xyz_acceleration = p.xyz_acceleration.into();
                self.params.r_acceleration = p.r_acceleration.into();
            }
            C::SetPtpJumpParams(p) => {
                self.params.jump_height = p.jump_height.into();
                self.params.jump_z_limit = p.z_limit.into();
            }
            C::SetPtpCommonParams(p) => {
                self.params.velocity_ratio = p.velocity_ratio.into();
                self.params.acceleration_ratio = p.acceleration_ratio.into();
            }
            C::QueueStart => self.queue.start(),
            C::QueueStop => self.queue.stop(),
            C::QueueForceStop => {
                self.queue.stop();
                self.running = None;
            }
            C::QueueClear => self.queue.clear(),
            // Offline download mode is not simulated: the commands still
            // queue and run as usual.
            C::QueueStartDownload(_) | C::QueueStopDownload => {}
            // Getters and motion commands do not reach here.
            _ => {}
        }
    }

    pub fn tool_kind(&self) -> ToolKind {
        self.config.tool
    }

    /// Whether the tool is sucking or gripping.
    pub fn tool_active(&self) -> bool {
        let state = match self.config.tool {
            ToolKind::SuctionCup => self.suction,
            ToolKind::Gripper => self.gripper,
        };
        state.enable_ctrl && state.on
    }

    /// The tool was switched: take or release a workpiece.
    fn actuate(&mut self, world: &mut World) {
        let active = self.tool_active();
        match (active, self.held.is_some()) {
            (false, true) => self.release(world),
            (true, false) => {
                let frame = self.tool_frame(world);
                let g = &self.config.geometry;
                let taken = match self.config.tool {
                    ToolKind::SuctionCup => tool::suction_pick(world, &frame, g),
                    ToolKind::Gripper => tool::gripper_pick(world, &frame, g),
                };
                match taken {
                    Ok(id) => self.pick(id, world),
                    // A cup switched on in the air picks on contact later.
                    Err(Miss::NothingThere) if self.config.tool == ToolKind::SuctionCup => {}
                    Err(miss) => self.emit(ArmEvent::Missed {
                        tool: self.config.tool,
                        miss,
                    }),
                }
            }
            _ => {}
        }
    }

    fn pick(&mut self, id: u32, world: &mut World) {
        let frame = self.tool_frame(world);
        if let Some(cube) = world.cube_mut(id) {
            cube.place = Place::Held;
            self.held = Some(Held {
                id,
                grasp: frame.inverse() * cube.pose,
            });
            self.world_changed = true;
            self.emit(ArmEvent::Pick {
                id,
                tool: self.config.tool,
            });
        }
    }

    fn release(&mut self, world: &mut World) {
        let Some(held) = self.held.take() else {
            return;
        };
        tool::settle(world, held.id);
        if let Some(cube) = world.cubes.iter().find(|c| c.id == held.id) {
            let c = cube.centre();
            let place = if cube.place == Place::Tray {
                "tray"
            } else {
                "bin"
            };
            self.emit(ArmEvent::Release {
                id: held.id,
                place,
                x: c.x,
                y: c.y,
                z: c.z,
            });
        }
        self.world_changed = true;
    }

    fn emit(&mut self, event: ArmEvent) {
        self.events.push((self.now, event));
    }

    /// Raises an alarm now (fault injection; the firmware's own alarms are
    /// raised by planning).
    pub fn raise_alarm(&mut self, code: AlarmCode) {
        self.alarms.insert(code);
        self.emit(ArmEvent::Alarm {
            code: code.0,
            index: None,
        });
    }

    /// The held workpiece slips off the tool (fault injection).
    pub fn lose_held(&mut self, world: &mut World) -> Option<u32> {
        let id = self.held()?;
        self.release(world);
        Some(id)
    }

    /// Joint `joint` (0-based) stops following its commands, so the running
    /// and every later move never completes (fault injection).
    pub fn stall_joint(&mut self, joint: usize) {
        self.stalled = Some(joint.min(3));
    }

    /// Power cycle: the controller board restarts. The arm stays where it
    /// is; the queue, parameters and alarms start afresh, and a held
    /// workpiece falls when the pump stops.
    pub fn power_cycle(&mut self, world: &mut World) {
        self.release(world);
        let joints = self.joints;
        let now = self.now;
        let config = self.config.clone();
        *self = Arm::new(config);
        self.joints = joints;
        self.now = now;
    }

    /// Runs the queue and the physics up to simulated time `to`.
    pub fn advance(&mut self, to: f64, world: &mut World) {
        while self.now < to {
            if self.running.is_none() && !self.start_next(world) {
                self.now = to;
                break;
            }
            let Some(running) = &self.running else {
                continue;
            };
            // A stalled joint never reaches its target; a WAIT still ends.
            let stalled = self.stalled.is_some() && !running.plan.segments.is_empty();
            let end = if stalled {
                f64::INFINITY
            } else {
                running.end()
            };
            let t = to.min(self.now + STEP_S).min(end);
            let index = running.index;
            if let Some(j) = running.plan.joints_at(t - running.started, &self.bias) {
                let frozen = self.stalled.map(|s| (s, self.joints.0[s]));
                self.joints = j;
                if let Some((s, angle)) = frozen {
                    self.joints.0[s] = angle;
                }
            }
            self.now = t;
            self.physics(world);
            if t >= end {
                self.running = None;
                self.queue.complete(index);
                self.emit(ArmEvent::CommandDone { index });
            }
        }
    }

    /// Takes the next queued command, if the queue may run one. Returns
    /// whether a command is now running.
    fn start_next(&mut self, world: &mut World) -> bool {
        loop {
            let next_is_home = matches!(self.queue.peek(), Some(Command::Home(_)));
            if !self.alarms.is_empty() && !next_is_home {
                return false;
            }
            let Some((index, command)) = self.queue.pop_next() else {
                return false;
            };
            let started = self.now;
            let planned = match &command {
                Command::Ptp(p) => {
                    let target = [p.x, p.y, p.z, p.r].map(f64::from);
                    plan_ptp(p.mode, target, self.joints, &self.bias, &self.params)
                        .map(|plan| (plan, 0.0))
                }
                Command::Home(_) => {
                    self.alarms = Alarms::default();
                    let to = match self.home {
                        Some(pose) => inverse(&pose, &self.bias),
                        None => Ok(FACTORY_HOME),
                    };
                    to.map(|to| {
                        let plan = Plan {
                            segments: vec![motion::joint_segment(self.joints, to, &self.params)],
                        };
                        let dwell = (self.config.homing_s - plan.duration()).max(0.0);
                        (plan, dwell)
                    })
                }
                Command::Wait { ms } => Ok((
                    Plan {
                        segments: Vec::new(),
                    },
                    f64::from(*ms) / 1000.0,
                )),
                setter => {
                    self.apply(setter, world);
                    self.queue.complete(index);
                    self.emit(ArmEvent::CommandDone { index });
                    continue;
                }
            };
            match planned {
                Ok((plan, dwell)) => {
                    if matches!(command, Command::Home(_)) {
                        self.homed = true;
                    }
                    self.running = Some(Running {
                        index,
                        started,
                        plan,
                        dwell,
                    });
                    return true;
                }
                Err(unreachable) => {
                    let code = unreachable.alarm_code();
                    self.alarms.insert(code);
                    self.emit(ArmEvent::Alarm {
                        code: code.0,
                        index: Some(index),
                    });
                    self.queue.complete(index);
                }
            }
        }
    }

    /// The held workpiece follows the tool; the cup takes what it touches;
    /// the tool meeting other workpieces is a collision.
    fn physics(&mut self, world: &mut World) {
        let frame = self.tool_frame(world);
        if let Some(held) = &self.held {
            if let Some(cube) = world.cube_mut(held.id) {
                cube.pose = frame * held.grasp;
            }
        } else if self.config.tool == ToolKind::SuctionCup && self.tool_active() {
            if let Ok(id) = tool::suction_pick(world, &frame, &self.config.geometry) {
                self.pick(id, world);
            }
        }
        let jaw_gap = self.jaw_gap(world);
        let g = self.config.geometry;
        let now = collision::touching(world, &frame, self.config.tool, jaw_gap, &g);
        let new: Vec<u32> = now
            .iter()
            .copied()
            .filter(|id| !self.touching.contains(id))
            .collect();
        let in_wall = collision::meets_wall(world, &frame, self.config.tool, jaw_gap, &g);
        let wall = in_wall && !self.in_wall;
        self.in_wall = in_wall;
        if !new.is_empty() || wall {
            let mut pushed = Vec::new();
            if g.push_aside {
                for &id in &new {
                    if collision::push_aside(world, id, &frame, self.config.tool, jaw_gap, &g) {
                        pushed.push(id);
                    }
                }
                self.world_changed |= !pushed.is_empty();
            }
            self.emit(ArmEvent::Collision {
                tool: self.config.tool,
                ids: new,
                pushed,
                wall,
            });
        }
        self.touching = now;
    }

    /// The gap between the gripper's jaws: open, closed on the held
    /// workpiece, or shut.
    fn jaw_gap(&self, world: &World) -> f64 {
        if !self.tool_active() {
            return self.config.geometry.jaw_open_mm;
        }
        let Some(held) = &self.held else {
            return 0.0;
        };
        let axis = held.grasp.rotation.inverse() * nalgebra::Vector3::x();
        world
            .cubes
            .iter()
            .find(|c| c.id == held.id)
            .map(|c| (0..3).map(|i| axis[i].abs() * c.size_mm[i]).sum())
            .unwrap_or(0.0)
    }
}

fn is_motion(command: &Command) -> bool {
    matches!(
        command,
        Command::Ptp(_) | Command::Home(_) | Command::Wait { .. }
    )
}

#[cfg(test)]
mod tests;
