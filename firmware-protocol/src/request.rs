//! Typed requests: what the controller sends and the twin receives.
use core::fmt;

use crate::frame::{self, Ctrl, Frame, FrameBytes};
use crate::params::{
    DeviceString, DynParams, EndEffectorParams, EndEffectorState, HomeCmd, HomeParams, Params,
    PtpCmd, PtpCommonParams, PtpCoordinateParams, PtpJointParams, PtpJumpParams, ResetPose,
    StartDownload,
};
use crate::wire::Writer;
use crate::{CommandId, Error};

/// One command with its params. Getters carry none.
#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    GetDeviceSn,
    GetDeviceName,
    SetDeviceName(DeviceString),
    GetDeviceVersion,
    GetPose,
    ResetPose(ResetPose),
    GetAlarms,
    /// ClearAllAlarmsState: ID 20 with rw = 1.
    ClearAlarms,
    GetHomeParams,
    SetHomeParams(HomeParams),
    Home(HomeCmd),
    GetHomeStatus,
    GetEndEffectorParams,
    SetEndEffectorParams(EndEffectorParams),
    GetSuctionCup,
    SetSuctionCup(EndEffectorState),
    GetGripper,
    SetGripper(EndEffectorState),
    GetPtpJointParams,
    SetPtpJointParams(PtpJointParams),
    GetPtpCoordinateParams,
    SetPtpCoordinateParams(PtpCoordinateParams),
    GetPtpJumpParams,
    SetPtpJumpParams(PtpJumpParams),
    GetPtpCommonParams,
    SetPtpCommonParams(PtpCommonParams),
    Ptp(PtpCmd),
    /// SetWAITCmd: pause the queue for `ms` milliseconds.
    Wait {
        ms: u32,
    },
    QueueStart,
    QueueStop,
    QueueForceStop,
    QueueStartDownload(StartDownload),
    QueueStopDownload,
    QueueClear,
    GetQueueCurrentIndex,
    GetQueueLeftSpace,
    GetQueueMotionFinish,
}

impl Command {
    pub fn id(&self) -> CommandId {
        use Command::*;
        match self {
            GetDeviceSn => CommandId::DeviceSn,
            GetDeviceName | SetDeviceName(_) => CommandId::DeviceName,
            GetDeviceVersion => CommandId::DeviceVersion,
            GetPose => CommandId::Pose,
            ResetPose(_) => CommandId::ResetPose,
            GetAlarms | ClearAlarms => CommandId::Alarms,
            GetHomeParams | SetHomeParams(_) => CommandId::HomeParams,
            Home(_) => CommandId::HomeCmd,
            GetHomeStatus => CommandId::HomeStatus,
            GetEndEffectorParams | SetEndEffectorParams(_) => CommandId::EndEffectorParams,
            GetSuctionCup | SetSuctionCup(_) => CommandId::SuctionCup,
            GetGripper | SetGripper(_) => CommandId::Gripper,
            GetPtpJointParams | SetPtpJointParams(_) => CommandId::PtpJointParams,
            GetPtpCoordinateParams | SetPtpCoordinateParams(_) => CommandId::PtpCoordinateParams,
            GetPtpJumpParams | SetPtpJumpParams(_) => CommandId::PtpJumpParams,
            GetPtpCommonParams | SetPtpCommonParams(_) => CommandId::PtpCommonParams,
            Ptp(_) => CommandId::PtpCmd,
            Wait { .. } => CommandId::WaitCmd,
            QueueStart => CommandId::QueueStart,
            QueueStop => CommandId::QueueStop,
            QueueForceStop => CommandId::QueueForceStop,
            QueueStartDownload(_) => CommandId::QueueStartDownload,
            QueueStopDownload => CommandId::QueueStopDownload,
            QueueClear => CommandId::QueueClear,
            GetQueueCurrentIndex => CommandId::QueueCurrentIndex,
            GetQueueLeftSpace => CommandId::QueueLeftSpace,
            GetQueueMotionFinish => CommandId::QueueMotionFinish,
        }
    }

    /// rw bit: whether this is a set command.
    pub fn is_write(&self) -> bool {
        use Command::*;
        match self {
            GetDeviceSn
            | GetDeviceName
            | GetDeviceVersion
            | GetPose
            | GetAlarms
            | GetHomeParams
            | GetHomeStatus
            | GetEndEffectorParams
            | GetSuctionCup
            | GetGripper
            | GetPtpJointParams
            | GetPtpCoordinateParams
            | GetPtpJumpParams
            | GetPtpCommonParams
            | GetQueueCurrentIndex
            | GetQueueLeftSpace
            | GetQueueMotionFinish => false,
            SetDeviceName(_)
            | ResetPose(_)
            | ClearAlarms
            | SetHomeParams(_)
            | Home(_)
            | SetEndEffectorParams(_)
            | SetSuctionCup(_)
            | SetGripper(_)
            | SetPtpJointParams(_)
            | SetPtpCoordinateParams(_)
            | SetPtpJumpParams(_)
            | SetPtpCommonParams(_)
            | Ptp(_)
            | Wait { .. }
            | QueueStart
            | QueueStop
            | QueueForceStop
            | QueueStartDownload(_)
            | QueueStopDownload
            | QueueClear => true,
        }
    }

    /// The DLL's name, e.g. `SetPTPCmd`.
    pub fn name(&self) -> &'static str {
        self.id().name(self.is_write())
    }

    /// Length of the params field.
    pub fn params_len(&self) -> usize {
        self.with_params(|p| p.map_or(0, |p| p.len_dyn()))
    }

    fn write_params(&self, w: &mut Writer<'_>) {
        self.with_params(|p| {
            if let Some(p) = p {
                p.write_dyn(w)
            }
        })
    }

    /// Calls `f` with the params as a trait object, so that length and
    /// writing share one match.
    fn with_params<R>(&self, f: impl FnOnce(Option<&dyn DynParams>) -> R) -> R {
        use Command::*;
        match self {
            SetDeviceName(p) => f(Some(p)),
            ResetPose(p) => f(Some(p)),
            SetHomeParams(p) => f(Some(p)),
            Home(p) => f(Some(p)),
            SetEndEffectorParams(p) => f(Some(p)),
            SetSuctionCup(p) | SetGripper(p) => f(Some(p)),
            SetPtpJointParams(p) => f(Some(p)),
            SetPtpCoordinateParams(p) => f(Some(p)),
            SetPtpJumpParams(p) => f(Some(p)),
            SetPtpCommonParams(p) => f(Some(p)),
            Ptp(p) => f(Some(p)),
            Wait { ms } => f(Some(ms)),
            QueueStartDownload(p) => f(Some(p)),
            _ => f(None),
        }
    }

    /// Parses the params of command `id` in direction `write`.
    pub fn parse(id: CommandId, write: bool, params: &[u8]) -> Result<Command, Error> {
        use CommandId as I;
        let none = |command: Command| <()>::parse(id, params).map(|()| command);
        if !write {
            return none(match id {
                I::DeviceSn => Command::GetDeviceSn,
                I::DeviceName => Command::GetDeviceName,
                I::DeviceVersion => Command::GetDeviceVersion,
                I::Pose => Command::GetPose,
                I::Alarms => Command::GetAlarms,
                I::HomeParams => Command::GetHomeParams,
                I::HomeStatus => Command::GetHomeStatus,
                I::EndEffectorParams => Command::GetEndEffectorParams,
                I::SuctionCup => Command::GetSuctionCup,
                I::Gripper => Command::GetGripper,
                I::PtpJointParams => Command::GetPtpJointParams,
                I::PtpCoordinateParams => Command::GetPtpCoordinateParams,
                I::PtpJumpParams => Command::GetPtpJumpParams,
                I::PtpCommonParams => Command::GetPtpCommonParams,
                I::QueueCurrentIndex => Command::GetQueueCurrentIndex,
                I::QueueLeftSpace => Command::GetQueueLeftSpace,
                I::QueueMotionFinish => Command::GetQueueMotionFinish,
                I::ResetPose
                | I::HomeCmd
                | I::PtpCmd
                | I::WaitCmd
                | I::QueueStart
                | I::QueueStop
                | I::QueueForceStop
                | I::QueueStartDownload
                | I::QueueStopDownload
                | I::QueueClear => {
                    return Err(Error::UnsupportedCtrl {
                        id: id.byte(),
                        ctrl: Ctrl::GET,
                    })
                }
            });
        }
        Ok(match id {
            I::DeviceName => Command::SetDeviceName(Params::parse(id, params)?),
            I::ResetPose => Command::ResetPose(Params::parse(id, params)?),
            I::Alarms => none(Command::ClearAlarms)?,
            I::HomeParams => Command::SetHomeParams(Params::parse(id, params)?),
            I::HomeCmd => Command::Home(Params::parse(id, params)?),
            I::EndEffectorParams => Command::SetEndEffectorParams(Params::parse(id, params)?),
            I::SuctionCup => Command::SetSuctionCup(Params::parse(id, params)?),
            I::Gripper => Command::SetGripper(Params::parse(id, params)?),
            I::PtpJointParams => Command::SetPtpJointParams(Params::parse(id, params)?),
            I::PtpCoordinateParams => Command::SetPtpCoordinateParams(Params::parse(id, params)?),
            I::PtpJumpParams => Command::SetPtpJumpParams(Params::parse(id, params)?),
            I::PtpCommonParams => Command::SetPtpCommonParams(Params::parse(id, params)?),
            I::PtpCmd => Command::Ptp(Params::parse(id, params)?),
            I::WaitCmd => Command::Wait {
                ms: Params::parse(id, params)?,
            },
            I::QueueStart => none(Command::QueueStart)?,
            I::QueueStop => none(Command::QueueStop)?,
            I::QueueForceStop => none(Command::QueueForceStop)?,
            I::QueueStartDownload => Command::QueueStartDownload(Params::parse(id, params)?),
            I::QueueStopDownload => none(Command::QueueStopDownload)?,
            I::QueueClear => none(Command::QueueClear)?,
            I::DeviceSn
            | I::DeviceVersion
            | I::Pose
            | I::HomeStatus
            | I::QueueCurrentIndex
            | I::QueueLeftSpace
            | I::QueueMotionFinish => {
                return Err(Error::UnsupportedCtrl {
                    id: id.byte(),
                    ctrl: Ctrl::SET,
                })
            }
        })
    }
}

/// A command as sent: the command and whether it goes into the arm's queue
/// (ctrl bit 1). Only setters can be queued.
#[derive(Clone, Debug, PartialEq)]
pub struct Request {
    pub command: Command,
    pub queued: bool,
}

impl Request {
    /// Sent for immediate execution (ctrl 0x00 for a get, 0x01 for a set).
    pub fn immediate(command: Command) -> Request {
        Request {
            command,
            queued: false,
        }
    }

    /// Sent into the arm's command queue (ctrl 0x03); the reply carries the
    /// queued command index. Getters are never queued.
    pub fn queued(command: Command) -> Request {
        let queued = command.is_write();
        Request { command, queued }
    }

    pub fn id(&self) -> CommandId {
        self.command.id()
    }

    pub fn ctrl(&self) -> Ctrl {
        Ctrl::new(self.command.is_write(), self.queued)
    }

    /// Length of the whole frame.
    pub fn buffer_len(&self) -> usize {
        frame::HEADER_LEN + 2 + self.command.params_len() + 1
    }

    /// Parses a frame: checksum, ID, ctrl, then the params.
    pub fn parse<T: AsRef<[u8]>>(frame: &Frame<T>) -> Result<Request, Error> {
        frame.check()?;
        frame.check_checksum()?;
        let id = CommandId::try_from(frame.id())?;
        let ctrl = frame.ctrl();
        id.check_ctrl(ctrl)?;
        Ok(Request {
            command: Command::parse(id, ctrl.is_write(), frame.params())?,
            queued: ctrl.is_queued(),
        })
    }

    /// Writes the whole frame into the start of `frame`'s buffer.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, frame: &mut Frame<T>) -> Result<(), Error> {
        frame::emit(
            frame,
            self.id().byte(),
            self.ctrl(),
            self.command.params_len(),
            |params| self.command.write_params(&mut Writer::new(params)),
        )
    }

    /// The frame's bytes.
    pub fn encode(&self) -> Result<FrameBytes, Error> {
        frame::encode(|frame| self.emit(frame), self.buffer_len())
    }
}

impl fmt::Display for Request {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use Command::*;
        write!(f, "{}", self.command.name())?;
        match &self.command {
            SetDeviceName(name) => write!(f, " {name:?}")?,
            ResetPose(p) => write!(
                f,
                " manual={} rear_arm_angle={} front_arm_angle={}",
                p.manual, p.rear_arm_angle, p.front_arm_angle
            )?,
            SetHomeParams(p) => write!(f, " x={} y={} z={} r={}", p.x, p.y, p.z, p.r)?,
            Home(HomeCmd {
                reserved: Some(reserved),
            }) => write!(f, " reserved={reserved}")?,
            SetEndEffectorParams(p) => write!(
                f,
                " x_bias={} y_bias={} z_bias={}",
                p.x_bias, p.y_bias, p.z_bias
            )?,
            SetSuctionCup(p) | SetGripper(p) => write!(f, " {p}")?,
            SetPtpJointParams(p) => write!(
                f,
                " velocity={:?} acceleration={:?}",
                p.velocity, p.acceleration
            )?,
            SetPtpCoordinateParams(p) => write!(
                f,
                " xyz_velocity={} r_velocity={} xyz_acceleration={} r_acceleration={}",
                p.xyz_velocity, p.r_velocity, p.xyz_acceleration, p.r_acceleration
            )?,
            SetPtpJumpParams(p) => {
                write!(f, " jump_height={} z_limit={}", p.jump_height, p.z_limit)?
            }
            SetPtpCommonParams(p) => write!(
                f,
                " velocity_ratio={} acceleration_ratio={}",
                p.velocity_ratio, p.acceleration_ratio
            )?,
            Ptp(p) => write!(f, " {p}")?,
            Wait { ms } => write!(f, " {ms} ms")?,
            QueueStartDownload(p) => write!(f, " {p:?}")?,
            _ => {}
        }
        if self.queued {
            write!(f, " (queued)")?;
        }
        Ok(())
    }
}
