//! The cell's arm actions as driver operations, and the driver's events as
//! cell events. The mapping is the only place that knows both vocabularies.

use std::collections::HashMap;
use std::time::Duration;

use firmware_protocol::params::{
    EndEffectorState, HomeCmd, PtpCmd, PtpCommonParams, PtpJumpParams, PtpMode,
};
use firmware_protocol::{Command, Reply};

use crate::arm::{Arm, ArmError, ArmEvent, Fault, Op, OpId};
use crate::cell::{Event, MotionMode, Pose, ToolKind};
use crate::config::Speeds;

/// A conservative Cartesian speed of the Magician at 100 % ratio, mm/s,
/// used only to size a motion's deadline (the driver adds its margin).
const NOMINAL_SPEED_MM_S: f64 = 100.0;

/// Maps cell command ids to driver operation ids and back.
#[derive(Default)]
pub struct ArmLink {
    ops: HashMap<OpId, u32>,
    /// The last commanded pose, to estimate the next motion's duration.
    last: Option<Pose>,
}

fn mm(um: i32) -> f32 {
    um as f32 / 1000.0
}

fn tool_command(tool: ToolKind, on: bool) -> Command {
    let state = EndEffectorState {
        enable_ctrl: true,
        on,
    };
    match tool {
        ToolKind::Suction => Command::SetSuctionCup(state),
        ToolKind::Gripper => Command::SetGripper(state),
    }
}

impl ArmLink {
    /// Bring the arm to a known state before anything moves: clear
    /// alarms, start the queue, set speeds, and learn whether the tool is
    /// on (a workpiece possibly held from before a restart). Returns the
    /// cell's ArmReady event.
    pub fn prepare(
        arm: &mut Arm,
        tool: ToolKind,
        speeds: &Speeds,
        timeout: Duration,
    ) -> Result<Event, ArmError> {
        let mut set = |command| arm.call(Op::Set(command), timeout).map(drop);
        set(Command::ClearAlarms)?;
        set(Command::QueueStart)?;
        set(Command::SetPtpCommonParams(PtpCommonParams {
            velocity_ratio: speeds.velocity_ratio as f32,
            acceleration_ratio: speeds.acceleration_ratio as f32,
        }))?;
        set(Command::SetPtpJumpParams(PtpJumpParams {
            jump_height: speeds.jump_height_mm as f32,
            z_limit: speeds.jump_z_limit_mm as f32,
        }))?;
        let read = match tool {
            ToolKind::Suction => Command::GetSuctionCup,
            ToolKind::Gripper => Command::GetGripper,
        };
        let on = match arm.call(Op::Read(read), timeout)? {
            ArmEvent::Reply {
                reply: Reply::SuctionCup(s) | Reply::Gripper(s),
                ..
            } => s.enable_ctrl && s.on,
            _ => false,
        };
        Ok(Event::ArmReady {
            holding: on.then_some(tool),
        })
    }

    pub fn home(&mut self, arm: &mut Arm, id: u32) -> Result<(), ArmError> {
        self.last = None;
        let op = arm.submit(Op::Queue {
            command: Command::Home(HomeCmd { reserved: Some(0) }),
            expected: Duration::from_secs(15),
        })?;
        self.ops.insert(op, id);
        Ok(())
    }

    pub fn move_to(
        &mut self,
        arm: &mut Arm,
        id: u32,
        pose: Pose,
        mode: MotionMode,
        speeds: &Speeds,
    ) -> Result<(), ArmError> {
        let distance = self.last.map_or(300.0, |p| {
            let d = |a: i32, b: i32| f64::from(a - b) / 1000.0;
            (d(pose.x_um, p.x_um).powi(2)
                + d(pose.y_um, p.y_um).powi(2)
                + d(pose.z_um, p.z_um).powi(2))
            .sqrt()
        });
        let lift = if mode == MotionMode::Jump {
            2.0 * speeds.jump_height_mm
        } else {
            0.0
        };
        let speed = NOMINAL_SPEED_MM_S * speeds.velocity_ratio.max(1.0) / 100.0;
        let expected = Duration::from_secs_f64(0.3 + (distance + lift) / speed);
        self.last = Some(pose);
        let ptp = PtpCmd {
            mode: match mode {
                MotionMode::Jump => PtpMode::JumpXyz,
                MotionMode::Linear => PtpMode::MovlXyz,
            },
            x: mm(pose.x_um),
            y: mm(pose.y_um),
            z: mm(pose.z_um),
            r: pose.r_mdeg as f32 / 1000.0,
        };
        let op = arm.submit(Op::Queue {
            command: Command::Ptp(ptp),
            expected,
        })?;
        self.ops.insert(op, id);
        Ok(())
    }

    pub fn tool(
        &mut self,
        arm: &mut Arm,
        id: u32,
        tool: ToolKind,
        on: bool,
    ) -> Result<(), ArmError> {
        let op = arm.submit(Op::Queue {
            command: tool_command(tool, on),
            expected: Duration::from_millis(200),
        })?;
        self.ops.insert(op, id);
        Ok(())
    }

    /// The cell event for a driver event, if the cell cares.
    pub fn translate(&mut self, event: &ArmEvent) -> Option<Event> {
        let mut finish = |op: &OpId, ok: bool| {
            self.ops.remove(op).map(|id| {
                if ok {
                    Event::CommandDone { id }
                } else {
                    Event::CommandFailed { id }
                }
            })
        };
        match event {
            ArmEvent::Done { op, .. } => finish(op, true),
            ArmEvent::Reconciled { op, executed, .. } => finish(op, *executed),
            ArmEvent::Rejected { op, .. } | ArmEvent::Aborted { op } => finish(op, false),
            ArmEvent::Alarms(alarms) => Some(Event::Alarm {
                code: alarms.iter().next().map_or(0, |c| u16::from(c.0)),
            }),
            ArmEvent::LinkLost => Some(Event::LinkLost),
            // A requested safe stop is the cell's own doing, and an alarm
            // fault comes as `Alarms` too: forwarding either would fault the
            // cell a second time for the same cause.
            ArmEvent::Fault(Fault::Requested | Fault::Alarm(_)) => None,
            ArmEvent::Fault(_) => Some(Event::CommandFailed { id: 0 }),
            _ => None,
        }
    }
}
