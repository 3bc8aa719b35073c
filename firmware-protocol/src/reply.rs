//! Typed replies: what the arm sends back.
//!
//! A reply carries the same ID and ctrl as its request, which is how the two
//! are matched ([`Reply::answers`]). What the params hold follows from ctrl:
//! nothing for an immediate setter, the u64 queued command index for a
//! queued setter, the data for a getter.
use core::fmt;

use crate::frame::{self, Ctrl, Frame, FrameBytes};
use crate::params::{
    DeviceString, DynParams, EndEffectorParams, EndEffectorState, HomeParams, LeftSpace, Params,
    Pose, PtpCommonParams, PtpCoordinateParams, PtpJointParams, PtpJumpParams, Version,
};
use crate::wire::Writer;
use crate::{Alarms, CommandId, Error, Request};

#[derive(Clone, Debug, PartialEq)]
pub enum Reply {
    /// An immediate setter was done (empty params).
    Ack(CommandId),
    /// A queued setter was queued as command `index`.
    Queued {
        id: CommandId,
        index: u64,
    },
    DeviceSn(DeviceString),
    DeviceName(DeviceString),
    DeviceVersion(Version),
    Pose(Pose),
    Alarms(Alarms),
    HomeParams(HomeParams),
    HomeStatus(bool),
    EndEffectorParams(EndEffectorParams),
    SuctionCup(EndEffectorState),
    Gripper(EndEffectorState),
    PtpJointParams(PtpJointParams),
    PtpCoordinateParams(PtpCoordinateParams),
    PtpJumpParams(PtpJumpParams),
    PtpCommonParams(PtpCommonParams),
    /// The index of the last completed queued command.
    QueueCurrentIndex(u64),
    QueueLeftSpace(LeftSpace),
    QueueMotionFinish(bool),
}

impl Reply {
    /// The reply a Magician gives to a setter: an ack, or the queued index.
    /// `None` for a getter, whose reply carries data.
    pub fn to_setter(request: &Request, index: u64) -> Option<Reply> {
        let id = request.id();
        match (request.command.is_write(), request.queued) {
            (false, _) => None,
            (true, false) => Some(Reply::Ack(id)),
            (true, true) => Some(Reply::Queued { id, index }),
        }
    }

    pub fn id(&self) -> CommandId {
        use Reply::*;
        match self {
            Ack(id) | Queued { id, .. } => *id,
            DeviceSn(_) => CommandId::DeviceSn,
            DeviceName(_) => CommandId::DeviceName,
            DeviceVersion(_) => CommandId::DeviceVersion,
            Pose(_) => CommandId::Pose,
            Alarms(_) => CommandId::Alarms,
            HomeParams(_) => CommandId::HomeParams,
            HomeStatus(_) => CommandId::HomeStatus,
            EndEffectorParams(_) => CommandId::EndEffectorParams,
            SuctionCup(_) => CommandId::SuctionCup,
            Gripper(_) => CommandId::Gripper,
            PtpJointParams(_) => CommandId::PtpJointParams,
            PtpCoordinateParams(_) => CommandId::PtpCoordinateParams,
            PtpJumpParams(_) => CommandId::PtpJumpParams,
            PtpCommonParams(_) => CommandId::PtpCommonParams,
            QueueCurrentIndex(_) => CommandId::QueueCurrentIndex,
            QueueLeftSpace(_) => CommandId::QueueLeftSpace,
            QueueMotionFinish(_) => CommandId::QueueMotionFinish,
        }
    }

    pub fn ctrl(&self) -> Ctrl {
        match self {
            Reply::Ack(_) => Ctrl::SET,
            Reply::Queued { .. } => Ctrl::SET_QUEUED,
            _ => Ctrl::GET,
        }
    }

    /// Whether this is the reply to `request`: same ID and same ctrl.
    pub fn answers(&self, request: &Request) -> bool {
        self.id() == request.id() && self.ctrl() == request.ctrl()
    }

    /// Length of the whole frame.
    pub fn buffer_len(&self) -> usize {
        frame::HEADER_LEN + 2 + self.params_len() + 1
    }

    fn params_len(&self) -> usize {
        self.with_params(|p| p.len_dyn())
    }

    fn with_params<R>(&self, f: impl FnOnce(&dyn DynParams) -> R) -> R {
        use Reply::*;
        match self {
            Ack(_) => f(&()),
            Queued { index, .. } | QueueCurrentIndex(index) => f(index),
            DeviceSn(s) | DeviceName(s) => f(s),
            DeviceVersion(v) => f(v),
            Pose(p) => f(p),
            Alarms(a) => f(a),
            HomeParams(p) => f(p),
            HomeStatus(b) | QueueMotionFinish(b) => f(b),
            EndEffectorParams(p) => f(p),
            SuctionCup(s) | Gripper(s) => f(s),
            PtpJointParams(p) => f(p),
            PtpCoordinateParams(p) => f(p),
            PtpJumpParams(p) => f(p),
            PtpCommonParams(p) => f(p),
            QueueLeftSpace(n) => f(n),
        }
    }

    /// Parses a frame: checksum, ID, ctrl, then the params.
    pub fn parse<T: AsRef<[u8]>>(frame: &Frame<T>) -> Result<Reply, Error> {
        frame.check()?;
        frame.check_checksum()?;
        let id = CommandId::try_from(frame.id())?;
        let ctrl = frame.ctrl();
        id.check_ctrl(ctrl)?;
        let p = frame.params();
        if ctrl.is_write() {
            return if ctrl.is_queued() {
                Ok(Reply::Queued {
                    id,
                    index: Params::parse(id, p)?,
                })
            } else {
                <()>::parse(id, p).map(|()| Reply::Ack(id))
            };
        }
        use CommandId as I;
        Ok(match id {
            I::DeviceSn => Reply::DeviceSn(Params::parse(id, p)?),
            I::DeviceName => Reply::DeviceName(Params::parse(id, p)?),
            I::DeviceVersion => Reply::DeviceVersion(Params::parse(id, p)?),
            I::Pose => Reply::Pose(Params::parse(id, p)?),
            I::Alarms => Reply::Alarms(Params::parse(id, p)?),
            I::HomeParams => Reply::HomeParams(Params::parse(id, p)?),
            I::HomeStatus => Reply::HomeStatus(Params::parse(id, p)?),
            I::EndEffectorParams => Reply::EndEffectorParams(Params::parse(id, p)?),
            I::SuctionCup => Reply::SuctionCup(Params::parse(id, p)?),
            I::Gripper => Reply::Gripper(Params::parse(id, p)?),
            I::PtpJointParams => Reply::PtpJointParams(Params::parse(id, p)?),
            I::PtpCoordinateParams => Reply::PtpCoordinateParams(Params::parse(id, p)?),
            I::PtpJumpParams => Reply::PtpJumpParams(Params::parse(id, p)?),
            I::PtpCommonParams => Reply::PtpCommonParams(Params::parse(id, p)?),
            I::QueueCurrentIndex => Reply::QueueCurrentIndex(Params::parse(id, p)?),
            I::QueueLeftSpace => Reply::QueueLeftSpace(Params::parse(id, p)?),
            I::QueueMotionFinish => Reply::QueueMotionFinish(Params::parse(id, p)?),
            // check_ctrl let through only IDs that have a getter.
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
                    ctrl,
                })
            }
        })
    }

    /// Writes the whole frame into the start of `frame`'s buffer.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, frame: &mut Frame<T>) -> Result<(), Error> {
        frame::emit(
            frame,
            self.id().byte(),
            self.ctrl(),
            self.params_len(),
            |params| self.with_params(|p| p.write_dyn(&mut Writer::new(params))),
        )
    }

    /// The frame's bytes.
    pub fn encode(&self) -> Result<FrameBytes, Error> {
        frame::encode(|frame| self.emit(frame), self.buffer_len())
    }
}

impl fmt::Display for Reply {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use Reply::*;
        let name = self.id().name(self.ctrl().is_write());
        write!(f, "reply to {name}: ")?;
        match self {
            Ack(_) => write!(f, "done"),
            Queued { index, .. } => write!(f, "queued as index {index}"),
            DeviceSn(s) | DeviceName(s) => write!(f, "{s:?}"),
            DeviceVersion(v) => write!(f, "{v}"),
            Pose(p) => write!(f, "{p}"),
            Alarms(a) => write!(f, "{a}"),
            HomeParams(p) => write!(f, "x={} y={} z={} r={}", p.x, p.y, p.z, p.r),
            HomeStatus(done) => write!(f, "homed={done}"),
            EndEffectorParams(p) => write!(
                f,
                "x_bias={} y_bias={} z_bias={}",
                p.x_bias, p.y_bias, p.z_bias
            ),
            SuctionCup(s) | Gripper(s) => write!(f, "{s}"),
            PtpJointParams(p) => write!(
                f,
                "velocity={:?} acceleration={:?}",
                p.velocity, p.acceleration
            ),
            PtpCoordinateParams(p) => write!(
                f,
                "xyz_velocity={} r_velocity={} xyz_acceleration={} r_acceleration={}",
                p.xyz_velocity, p.r_velocity, p.xyz_acceleration, p.r_acceleration
            ),
            PtpJumpParams(p) => write!(f, "jump_height={} z_limit={}", p.jump_height, p.z_limit),
            PtpCommonParams(p) => write!(
                f,
                "velocity_ratio={} acceleration_ratio={}",
                p.velocity_ratio, p.acceleration_ratio
            ),
            QueueCurrentIndex(index) => write!(f, "current index {index}"),
            QueueLeftSpace(n) => write!(f, "{} free slots", n.slots()),
            QueueMotionFinish(done) => write!(f, "finished={done}"),
        }
    }
}
