//! The params of each command: typed structs and their little-endian
//! layout. Field names follow DobotType.h.
use core::fmt;

use crate::frame::MAX_PARAMS_LEN;
use crate::wire::{Reader, Writer};
use crate::{CommandId, Error, ExpectedLen};

/// Longest string a frame can carry: the params field minus the NUL.
pub const MAX_STRING_LEN: usize = MAX_PARAMS_LEN - 1;

/// A device serial number or name.
///
/// On the wire it is NUL-terminated; parsing stops at the first NUL, so a
/// string that contains one does not survive a round trip.
pub type DeviceString = heapless::String<MAX_STRING_LEN>;

/// How a params type reads and writes itself.
pub(crate) trait Params: Sized {
    fn parse(id: CommandId, params: &[u8]) -> Result<Self, Error>;
    fn params_len(&self) -> usize;
    fn write(&self, w: &mut Writer<'_>);
}

/// Object-safe view of [`Params`], so that one match over a message's
/// variants can both size and write its params.
pub(crate) trait DynParams {
    fn len_dyn(&self) -> usize;
    fn write_dyn(&self, w: &mut Writer<'_>);
}

impl<T: Params> DynParams for T {
    fn len_dyn(&self) -> usize {
        self.params_len()
    }
    fn write_dyn(&self, w: &mut Writer<'_>) {
        self.write(w)
    }
}

/// A params type with one fixed length.
pub(crate) trait Fixed: Sized {
    const LEN: usize;
    fn read(r: &mut Reader<'_>) -> Option<Self>;
    fn write(&self, w: &mut Writer<'_>);
}

impl<T: Fixed> Params for T {
    fn parse(id: CommandId, params: &[u8]) -> Result<T, Error> {
        let mut r = Reader::new(params);
        match T::read(&mut r) {
            Some(value) if r.is_empty() => Ok(value),
            _ => Err(bad_len(id, ExpectedLen::Exactly(T::LEN), params)),
        }
    }

    fn params_len(&self) -> usize {
        T::LEN
    }

    fn write(&self, w: &mut Writer<'_>) {
        Fixed::write(self, w)
    }
}

fn bad_len(id: CommandId, expected: ExpectedLen, params: &[u8]) -> Error {
    Error::BadParamsLength {
        id: id.byte(),
        expected,
        found: params.len(),
    }
}

/// No params at all.
impl Fixed for () {
    const LEN: usize = 0;
    fn read(_: &mut Reader<'_>) -> Option<()> {
        Some(())
    }
    fn write(&self, _: &mut Writer<'_>) {}
}

/// A C bool byte (motion finished, homing done).
impl Fixed for bool {
    const LEN: usize = 1;
    fn read(r: &mut Reader<'_>) -> Option<bool> {
        r.bool()
    }
    fn write(&self, w: &mut Writer<'_>) {
        w.bool(*self)
    }
}

/// A u32 (WAIT milliseconds).
impl Fixed for u32 {
    const LEN: usize = 4;
    fn read(r: &mut Reader<'_>) -> Option<u32> {
        r.u32()
    }
    fn write(&self, w: &mut Writer<'_>) {
        w.u32(*self)
    }
}

/// A u64 (queued command index).
impl Fixed for u64 {
    const LEN: usize = 8;
    fn read(r: &mut Reader<'_>) -> Option<u64> {
        r.u64()
    }
    fn write(&self, w: &mut Writer<'_>) {
        w.u64(*self)
    }
}

impl Params for DeviceString {
    fn parse(id: CommandId, params: &[u8]) -> Result<DeviceString, Error> {
        let text = params.split(|&b| b == 0).next().unwrap_or_default();
        let text = core::str::from_utf8(text).map_err(|_| Error::BadString { id: id.byte() })?;
        // A params field is at most MAX_PARAMS_LEN bytes; only a field
        // without NUL can reach that, one byte over the string's capacity.
        DeviceString::try_from(text)
            .map_err(|_| bad_len(id, ExpectedLen::Exactly(MAX_STRING_LEN + 1), params))
    }

    fn params_len(&self) -> usize {
        self.len() + 1
    }

    fn write(&self, w: &mut Writer<'_>) {
        w.bytes(self.as_bytes());
        w.u8(0);
    }
}

/// Firmware version. Older firmware sends major, minor, revision; newer
/// sends more (a hardware version byte, at an offset that differs between
/// clients), which is kept raw in `extra`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Version {
    pub major: u8,
    pub minor: u8,
    pub revision: u8,
    pub extra: heapless::Vec<u8, { MAX_PARAMS_LEN - 3 }>,
}

impl Params for Version {
    fn parse(id: CommandId, params: &[u8]) -> Result<Version, Error> {
        let mut r = Reader::new(params);
        let bad = || bad_len(id, ExpectedLen::AtLeast(3), params);
        let (major, minor, revision) = (
            r.u8().ok_or_else(bad)?,
            r.u8().ok_or_else(bad)?,
            r.u8().ok_or_else(bad)?,
        );
        let extra = heapless::Vec::from_slice(r.rest()).map_err(|_| bad())?;
        Ok(Version {
            major,
            minor,
            revision,
            extra,
        })
    }

    fn params_len(&self) -> usize {
        3 + self.extra.len()
    }

    fn write(&self, w: &mut Writer<'_>) {
        w.bytes(&[self.major, self.minor, self.revision]);
        w.bytes(&self.extra);
    }
}

impl fmt::Display for Version {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}.{}", self.major, self.minor, self.revision)?;
        if !self.extra.is_empty() {
            write!(f, " (extra bytes:")?;
            for b in &self.extra {
                write!(f, " {b:02X}")?;
            }
            write!(f, ")")?;
        }
        Ok(())
    }
}

/// The arm's pose: Cartesian (mm, deg) and the four joint angles (deg).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Pose {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub r: f32,
    pub joints: [f32; 4],
}

impl Fixed for Pose {
    const LEN: usize = 32;
    fn read(r: &mut Reader<'_>) -> Option<Pose> {
        let [x, y, z, rr] = r.f32s()?;
        Some(Pose {
            x,
            y,
            z,
            r: rr,
            joints: r.f32s()?,
        })
    }
    fn write(&self, w: &mut Writer<'_>) {
        w.f32s(&[self.x, self.y, self.z, self.r]);
        w.f32s(&self.joints);
    }
}

impl fmt::Display for Pose {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [j1, j2, j3, j4] = self.joints;
        write!(
            f,
            "x={} y={} z={} r={} j1={j1} j2={j2} j3={j3} j4={j4}",
            self.x, self.y, self.z, self.r
        )
    }
}

/// ResetPose: re-reference the arm angles (manual = use the given angles).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ResetPose {
    pub manual: bool,
    pub rear_arm_angle: f32,
    pub front_arm_angle: f32,
}

impl Fixed for ResetPose {
    const LEN: usize = 9;
    fn read(r: &mut Reader<'_>) -> Option<ResetPose> {
        Some(ResetPose {
            manual: r.bool()?,
            rear_arm_angle: r.f32()?,
            front_arm_angle: r.f32()?,
        })
    }
    fn write(&self, w: &mut Writer<'_>) {
        w.bool(self.manual);
        w.f32s(&[self.rear_arm_angle, self.front_arm_angle]);
    }
}

/// Where SetHOMECmd goes.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct HomeParams {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub r: f32,
}

impl Fixed for HomeParams {
    const LEN: usize = 16;
    fn read(r: &mut Reader<'_>) -> Option<HomeParams> {
        let [x, y, z, rr] = r.f32s()?;
        Some(HomeParams { x, y, z, r: rr })
    }
    fn write(&self, w: &mut Writer<'_>) {
        w.f32s(&[self.x, self.y, self.z, self.r]);
    }
}

/// SetHOMECmd's params: the DLL sends a reserved u32, DobotLink and
/// pydobotplus send none. Both are accepted; `None` emits no params.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct HomeCmd {
    pub reserved: Option<u32>,
}

impl Params for HomeCmd {
    fn parse(id: CommandId, params: &[u8]) -> Result<HomeCmd, Error> {
        let mut r = Reader::new(params);
        match params.len() {
            0 => Ok(HomeCmd { reserved: None }),
            4 => Ok(HomeCmd { reserved: r.u32() }),
            _ => Err(bad_len(id, ExpectedLen::OneOf(0, 4), params)),
        }
    }

    fn params_len(&self) -> usize {
        if self.reserved.is_some() {
            4
        } else {
            0
        }
    }

    fn write(&self, w: &mut Writer<'_>) {
        if let Some(reserved) = self.reserved {
            w.u32(reserved);
        }
    }
}

/// Offset of the tool tip from the flange (mm).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct EndEffectorParams {
    pub x_bias: f32,
    pub y_bias: f32,
    pub z_bias: f32,
}

impl Fixed for EndEffectorParams {
    const LEN: usize = 12;
    fn read(r: &mut Reader<'_>) -> Option<EndEffectorParams> {
        let [x_bias, y_bias, z_bias] = r.f32s()?;
        Some(EndEffectorParams {
            x_bias,
            y_bias,
            z_bias,
        })
    }
    fn write(&self, w: &mut Writer<'_>) {
        w.f32s(&[self.x_bias, self.y_bias, self.z_bias]);
    }
}

/// Suction cup or gripper: `enable_ctrl` powers the pump, `on` sucks or
/// grips. enable_ctrl with on = false releases.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct EndEffectorState {
    pub enable_ctrl: bool,
    pub on: bool,
}

impl Fixed for EndEffectorState {
    const LEN: usize = 2;
    fn read(r: &mut Reader<'_>) -> Option<EndEffectorState> {
        Some(EndEffectorState {
            enable_ctrl: r.bool()?,
            on: r.bool()?,
        })
    }
    fn write(&self, w: &mut Writer<'_>) {
        w.bool(self.enable_ctrl);
        w.bool(self.on);
    }
}

impl fmt::Display for EndEffectorState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let state = match (self.enable_ctrl, self.on) {
            (false, _) => "disabled",
            (true, false) => "off",
            (true, true) => "on",
        };
        write!(f, "{state}")
    }
}

/// Per-joint PTP velocity (deg/s) and acceleration (deg/s²).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct PtpJointParams {
    pub velocity: [f32; 4],
    pub acceleration: [f32; 4],
}

impl Fixed for PtpJointParams {
    const LEN: usize = 32;
    fn read(r: &mut Reader<'_>) -> Option<PtpJointParams> {
        Some(PtpJointParams {
            velocity: r.f32s()?,
            acceleration: r.f32s()?,
        })
    }
    fn write(&self, w: &mut Writer<'_>) {
        w.f32s(&self.velocity);
        w.f32s(&self.acceleration);
    }
}

/// Cartesian PTP velocity and acceleration.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct PtpCoordinateParams {
    pub xyz_velocity: f32,
    pub r_velocity: f32,
    pub xyz_acceleration: f32,
    pub r_acceleration: f32,
}

impl Fixed for PtpCoordinateParams {
    const LEN: usize = 16;
    fn read(r: &mut Reader<'_>) -> Option<PtpCoordinateParams> {
        let [xyz_velocity, r_velocity, xyz_acceleration, r_acceleration] = r.f32s()?;
        Some(PtpCoordinateParams {
            xyz_velocity,
            r_velocity,
            xyz_acceleration,
            r_acceleration,
        })
    }
    fn write(&self, w: &mut Writer<'_>) {
        w.f32s(&[
            self.xyz_velocity,
            self.r_velocity,
            self.xyz_acceleration,
            self.r_acceleration,
        ]);
    }
}

/// JUMP moves: lift height and the maximum lift height (mm).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct PtpJumpParams {
    pub jump_height: f32,
    pub z_limit: f32,
}

impl Fixed for PtpJumpParams {
    const LEN: usize = 8;
    fn read(r: &mut Reader<'_>) -> Option<PtpJumpParams> {
        let [jump_height, z_limit] = r.f32s()?;
        Some(PtpJumpParams {
            jump_height,
            z_limit,
        })
    }
    fn write(&self, w: &mut Writer<'_>) {
        w.f32s(&[self.jump_height, self.z_limit]);
    }
}

/// Velocity and acceleration ratios (%) applied to every PTP move.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct PtpCommonParams {
    pub velocity_ratio: f32,
    pub acceleration_ratio: f32,
}

impl Fixed for PtpCommonParams {
    const LEN: usize = 8;
    fn read(r: &mut Reader<'_>) -> Option<PtpCommonParams> {
        let [velocity_ratio, acceleration_ratio] = r.f32s()?;
        Some(PtpCommonParams {
            velocity_ratio,
            acceleration_ratio,
        })
    }
    fn write(&self, w: &mut Writer<'_>) {
        w.f32s(&[self.velocity_ratio, self.acceleration_ratio]);
    }
}

/// SetPTPCmd's ptpMode (DobotType.h).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum PtpMode {
    JumpXyz = 0,
    MovjXyz = 1,
    MovlXyz = 2,
    JumpAngle = 3,
    MovjAngle = 4,
    MovlAngle = 5,
    MovjAngleInc = 6,
    MovlXyzInc = 7,
    MovjXyzInc = 8,
    JumpMovlXyz = 9,
}

impl PtpMode {
    pub const ALL: [PtpMode; 10] = [
        PtpMode::JumpXyz,
        PtpMode::MovjXyz,
        PtpMode::MovlXyz,
        PtpMode::JumpAngle,
        PtpMode::MovjAngle,
        PtpMode::MovlAngle,
        PtpMode::MovjAngleInc,
        PtpMode::MovlXyzInc,
        PtpMode::MovjXyzInc,
        PtpMode::JumpMovlXyz,
    ];

    /// The DobotType.h name, e.g. `MOVJ_XYZ`.
    pub const fn name(self) -> &'static str {
        match self {
            PtpMode::JumpXyz => "JUMP_XYZ",
            PtpMode::MovjXyz => "MOVJ_XYZ",
            PtpMode::MovlXyz => "MOVL_XYZ",
            PtpMode::JumpAngle => "JUMP_ANGLE",
            PtpMode::MovjAngle => "MOVJ_ANGLE",
            PtpMode::MovlAngle => "MOVL_ANGLE",
            PtpMode::MovjAngleInc => "MOVJ_ANGLE_INC",
            PtpMode::MovlXyzInc => "MOVL_XYZ_INC",
            PtpMode::MovjXyzInc => "MOVJ_XYZ_INC",
            PtpMode::JumpMovlXyz => "JUMP_MOVL_XYZ",
        }
    }

    /// Whether x, y, z, r are joint angles j1..j4 rather than Cartesian.
    pub const fn is_joint(self) -> bool {
        matches!(
            self,
            PtpMode::JumpAngle | PtpMode::MovjAngle | PtpMode::MovlAngle | PtpMode::MovjAngleInc
        )
    }

    /// Whether the target is relative to the current position.
    pub const fn is_incremental(self) -> bool {
        matches!(
            self,
            PtpMode::MovjAngleInc | PtpMode::MovlXyzInc | PtpMode::MovjXyzInc
        )
    }
}

impl TryFrom<u8> for PtpMode {
    type Error = Error;

    fn try_from(mode: u8) -> Result<PtpMode, Error> {
        PtpMode::ALL
            .get(usize::from(mode))
            .copied()
            .ok_or(Error::BadPtpMode { mode })
    }
}

/// A point-to-point move. In the angle modes x, y, z, r are j1..j4.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PtpCmd {
    pub mode: PtpMode,
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub r: f32,
}

impl Params for PtpCmd {
    fn parse(id: CommandId, params: &[u8]) -> Result<PtpCmd, Error> {
        let mut r = Reader::new(params);
        let fields = (r.u8(), r.f32s::<4>());
        match fields {
            (Some(mode), Some([x, y, z, rr])) if r.is_empty() => Ok(PtpCmd {
                mode: PtpMode::try_from(mode)?,
                x,
                y,
                z,
                r: rr,
            }),
            _ => Err(bad_len(id, ExpectedLen::Exactly(17), params)),
        }
    }

    fn params_len(&self) -> usize {
        17
    }

    fn write(&self, w: &mut Writer<'_>) {
        w.u8(self.mode as u8);
        w.f32s(&[self.x, self.y, self.z, self.r]);
    }
}

impl fmt::Display for PtpCmd {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mode = self.mode.name();
        if self.mode.is_joint() {
            write!(
                f,
                "{mode} j1={} j2={} j3={} j4={}",
                self.x, self.y, self.z, self.r
            )
        } else {
            write!(
                f,
                "{mode} x={} y={} z={} r={}",
                self.x, self.y, self.z, self.r
            )
        }
    }
}

/// QueuedCmdStartDownload. The DLL sends two u32, DobotLink two u8; both
/// are accepted and kept as sent.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StartDownload {
    U32 { total_loop: u32, line_per_loop: u32 },
    U8 { total_loop: u8, line_per_loop: u8 },
}

impl Params for StartDownload {
    fn parse(id: CommandId, params: &[u8]) -> Result<StartDownload, Error> {
        let mut r = Reader::new(params);
        match params.len() {
            8 => r
                .u32()
                .zip(r.u32())
                .map(|(total_loop, line_per_loop)| StartDownload::U32 {
                    total_loop,
                    line_per_loop,
                }),
            2 => r
                .u8()
                .zip(r.u8())
                .map(|(total_loop, line_per_loop)| StartDownload::U8 {
                    total_loop,
                    line_per_loop,
                }),
            _ => None,
        }
        .ok_or_else(|| bad_len(id, ExpectedLen::OneOf(8, 2), params))
    }

    fn params_len(&self) -> usize {
        match self {
            StartDownload::U32 { .. } => 8,
            StartDownload::U8 { .. } => 2,
        }
    }

    fn write(&self, w: &mut Writer<'_>) {
        match *self {
            StartDownload::U32 {
                total_loop,
                line_per_loop,
            } => {
                w.u32(total_loop);
                w.u32(line_per_loop);
            }
            StartDownload::U8 {
                total_loop,
                line_per_loop,
            } => w.bytes(&[total_loop, line_per_loop]),
        }
    }
}

/// Free queue slots. The firmware sends a u32; DobotLink also accepts a
/// u64, so both are parsed and kept as sent.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LeftSpace {
    U32(u32),
    U64(u64),
}

impl LeftSpace {
    pub fn slots(self) -> u64 {
        match self {
            LeftSpace::U32(n) => u64::from(n),
            LeftSpace::U64(n) => n,
        }
    }
}

impl Params for LeftSpace {
    fn parse(id: CommandId, params: &[u8]) -> Result<LeftSpace, Error> {
        let mut r = Reader::new(params);
        match params.len() {
            4 => r.u32().map(LeftSpace::U32),
            8 => r.u64().map(LeftSpace::U64),
            _ => None,
        }
        .ok_or_else(|| bad_len(id, ExpectedLen::OneOf(4, 8), params))
    }

    fn params_len(&self) -> usize {
        match self {
            LeftSpace::U32(_) => 4,
            LeftSpace::U64(_) => 8,
        }
    }

    fn write(&self, w: &mut Writer<'_>) {
        match *self {
            LeftSpace::U32(n) => w.u32(n),
            LeftSpace::U64(n) => w.u64(n),
        }
    }
}

/// The alarm state is 16 bytes on the wire.
impl Fixed for crate::Alarms {
    const LEN: usize = crate::alarm::ALARM_BYTES;
    fn read(r: &mut Reader<'_>) -> Option<crate::Alarms> {
        let mut bytes = [0u8; crate::alarm::ALARM_BYTES];
        for b in &mut bytes {
            *b = r.u8()?;
        }
        Some(crate::Alarms::from_bytes(bytes))
    }
    fn write(&self, w: &mut Writer<'_>) {
        w.bytes(self.as_bytes());
    }
}
