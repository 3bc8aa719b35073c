//! Command IDs (ProtocolID.h) and which directions each one has.
use core::fmt;

use crate::Error;

/// The ID byte of every command this crate knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum CommandId {
    DeviceSn = 0,
    DeviceName = 1,
    DeviceVersion = 2,
    Pose = 10,
    ResetPose = 11,
    /// Get with rw = 0, clear with rw = 1. There is no ID 21.
    Alarms = 20,
    HomeParams = 30,
    HomeCmd = 31,
    /// Newer DLL and DobotLink only; unverified on a Magician.
    HomeStatus = 33,
    EndEffectorParams = 60,
    SuctionCup = 62,
    Gripper = 63,
    PtpJointParams = 80,
    PtpCoordinateParams = 81,
    PtpJumpParams = 82,
    PtpCommonParams = 83,
    PtpCmd = 84,
    WaitCmd = 110,
    QueueStart = 240,
    QueueStop = 241,
    QueueForceStop = 242,
    QueueStartDownload = 243,
    QueueStopDownload = 244,
    QueueClear = 245,
    QueueCurrentIndex = 246,
    QueueLeftSpace = 247,
    /// Newer DLL and DobotLink only; unverified on a Magician.
    QueueMotionFinish = 248,
}

impl CommandId {
    pub const ALL: [CommandId; 27] = [
        CommandId::DeviceSn,
        CommandId::DeviceName,
        CommandId::DeviceVersion,
        CommandId::Pose,
        CommandId::ResetPose,
        CommandId::Alarms,
        CommandId::HomeParams,
        CommandId::HomeCmd,
        CommandId::HomeStatus,
        CommandId::EndEffectorParams,
        CommandId::SuctionCup,
        CommandId::Gripper,
        CommandId::PtpJointParams,
        CommandId::PtpCoordinateParams,
        CommandId::PtpJumpParams,
        CommandId::PtpCommonParams,
        CommandId::PtpCmd,
        CommandId::WaitCmd,
        CommandId::QueueStart,
        CommandId::QueueStop,
        CommandId::QueueForceStop,
        CommandId::QueueStartDownload,
        CommandId::QueueStopDownload,
        CommandId::QueueClear,
        CommandId::QueueCurrentIndex,
        CommandId::QueueLeftSpace,
        CommandId::QueueMotionFinish,
    ];

    pub const fn byte(self) -> u8 {
        self as u8
    }

    /// Whether the command exists as a get (rw = 0).
    pub const fn has_get(self) -> bool {
        use CommandId::*;
        !matches!(
            self,
            ResetPose
                | HomeCmd
                | PtpCmd
                | WaitCmd
                | QueueStart
                | QueueStop
                | QueueForceStop
                | QueueStartDownload
                | QueueStopDownload
                | QueueClear
        )
    }

    /// Whether the command exists as a set (rw = 1).
    pub const fn has_set(self) -> bool {
        use CommandId::*;
        !matches!(
            self,
            DeviceSn
                | DeviceVersion
                | Pose
                | HomeStatus
                | QueueCurrentIndex
                | QueueLeftSpace
                | QueueMotionFinish
        )
    }

    /// Checks that `ctrl` is one a Magician accepts for this command: the
    /// direction exists and only setters are queued.
    pub(crate) fn check_ctrl(self, ctrl: crate::Ctrl) -> Result<(), Error> {
        let valid = ctrl.is_magician()
            && if ctrl.is_write() {
                self.has_set()
            } else {
                self.has_get() && !ctrl.is_queued()
            };
        if valid {
            Ok(())
        } else {
            Err(Error::UnsupportedCtrl {
                id: self.byte(),
                ctrl,
            })
        }
    }

    /// The DLL's name for the command in the direction `write`.
    pub const fn name(self, write: bool) -> &'static str {
        use CommandId::*;
        match (self, write) {
            (DeviceSn, _) => "GetDeviceSN",
            (DeviceName, false) => "GetDeviceName",
            (DeviceName, true) => "SetDeviceName",
            (DeviceVersion, _) => "GetDeviceVersion",
            (Pose, _) => "GetPose",
            (ResetPose, _) => "ResetPose",
            (Alarms, false) => "GetAlarmsState",
            (Alarms, true) => "ClearAllAlarmsState",
            (HomeParams, false) => "GetHOMEParams",
            (HomeParams, true) => "SetHOMEParams",
            (HomeCmd, _) => "SetHOMECmd",
            (HomeStatus, _) => "GetGoHomeStatus",
            (EndEffectorParams, false) => "GetEndEffectorParams",
            (EndEffectorParams, true) => "SetEndEffectorParams",
            (SuctionCup, false) => "GetEndEffectorSuctionCup",
            (SuctionCup, true) => "SetEndEffectorSuctionCup",
            (Gripper, false) => "GetEndEffectorGripper",
            (Gripper, true) => "SetEndEffectorGripper",
            (PtpJointParams, false) => "GetPTPJointParams",
            (PtpJointParams, true) => "SetPTPJointParams",
            (PtpCoordinateParams, false) => "GetPTPCoordinateParams",
            (PtpCoordinateParams, true) => "SetPTPCoordinateParams",
            (PtpJumpParams, false) => "GetPTPJumpParams",
            (PtpJumpParams, true) => "SetPTPJumpParams",
            (PtpCommonParams, false) => "GetPTPCommonParams",
            (PtpCommonParams, true) => "SetPTPCommonParams",
            (PtpCmd, _) => "SetPTPCmd",
            (WaitCmd, _) => "SetWAITCmd",
            (QueueStart, _) => "SetQueuedCmdStartExec",
            (QueueStop, _) => "SetQueuedCmdStopExec",
            (QueueForceStop, _) => "SetQueuedCmdForceStopExec",
            (QueueStartDownload, _) => "SetQueuedCmdStartDownload",
            (QueueStopDownload, _) => "SetQueuedCmdStopDownload",
            (QueueClear, _) => "SetQueuedCmdClear",
            (QueueCurrentIndex, _) => "GetQueuedCmdCurrentIndex",
            (QueueLeftSpace, _) => "GetQueuedCmdLeftSpace",
            (QueueMotionFinish, _) => "GetQueuedCmdMotionFinish",
        }
    }
}

impl TryFrom<u8> for CommandId {
    type Error = Error;

    fn try_from(id: u8) -> Result<CommandId, Error> {
        CommandId::ALL
            .into_iter()
            .find(|c| c.byte() == id)
            .ok_or(Error::UnknownId { id })
    }
}

impl fmt::Display for CommandId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.byte())
    }
}
