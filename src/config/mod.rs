//! The configuration of one cell, loaded from a TOML file such as
//! `config/pickcell.toml`.
//!
//! Every table and key has a default (the shipped file spells them all
//! out), unknown keys are refused, and every value is range-checked after
//! parsing. Errors name the file, the line and column, and the key path.
//! Relative paths in the file resolve against the file's directory, so a
//! cell's configuration folder can be moved as a whole.

mod locate;
mod validate;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// A configuration file could not be read or is invalid.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}:{line}:{column}: {}{message}", path.display(), key.as_deref().map(|k| format!("{k}: ")).unwrap_or_default())]
    Invalid {
        path: PathBuf,
        line: usize,
        column: usize,
        /// Dotted key path (`arm.timeouts.read_ms`), where the error has one.
        key: Option<String>,
        message: String,
    },
}

/// The configuration of one cell.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub arm: Arm,
    pub cameras: Cameras,
    pub calibration: Calibration,
    pub workpiece: Workpiece,
    pub gripper: Gripper,
    pub suction: Suction,
    pub speeds: Speeds,
    pub budgets: Budgets,
    pub stereo: Stereo,
    pub fusion: Fusion,
    pub console: Console,
    pub service: Service,
    pub place: Place,
    pub park: Park,
    pub cell: Cell,
    pub ipc: Ipc,
    pub bin: Bin,
    pub segment: Segment,
}

/// Which end effector is mounted on the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EndEffector {
    #[default]
    Gripper,
    Suction,
}

/// The DOBOT Magician on its serial line (115200 8N1, fixed by the firmware).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Arm {
    /// Serial device; `/dev/dobot` is the udev name from systemd/99-pickcell.rules.
    pub serial: PathBuf,
    pub end_effector: EndEffector,
    pub timeouts: ArmTimeouts,
}

impl Default for Arm {
    fn default() -> Self {
        Arm {
            serial: PathBuf::from("/dev/dobot"),
            end_effector: EndEffector::Gripper,
            timeouts: ArmTimeouts::default(),
        }
    }
}

/// Per-command timeouts and retries of the arm driver.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArmTimeouts {
    /// Reply to a read (GetPose, alarms, queue index, left space).
    pub read_ms: u32,
    /// Reads are idempotent, so a lost reply is asked again this many times.
    pub read_retries: u32,
    /// Reply to a write. Queued writes are never re-sent; a lost reply is
    /// reconciled through the queue index and the pose.
    pub write_ms: u32,
    /// Completion of SetHOMECmd (DobotLink's Magician budget is 30 s).
    pub home_ms: u32,
    /// Slack added to a motion's expected duration to give its deadline.
    pub motion_margin_ms: u32,
    /// Interval of queue-index and alarm polling while the arm moves.
    pub poll_ms: u32,
    /// Wait before reopening a lost serial link.
    pub reconnect_ms: u32,
    /// A queued move's deadline is its expected duration times this
    /// factor, plus `motion_margin_ms`.
    pub motion_factor: f64,
    /// Interval of alarm polling while the driver is active.
    pub alarm_poll_ms: u32,
}

impl Default for ArmTimeouts {
    fn default() -> Self {
        ArmTimeouts {
            read_ms: 400,
            read_retries: 3,
            write_ms: 400,
            home_ms: 30_000,
            motion_margin_ms: 2_000,
            poll_ms: 200,
            reconnect_ms: 1_000,
            motion_factor: 2.0,
            alarm_poll_ms: 500,
        }
    }
}

/// V4L2 pixel formats the cameras offer (DFK 33U: Bayer RGGB, Y800, YUY2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum PixelFormat {
    /// 8-bit Bayer, RGGB order.
    #[default]
    #[serde(rename = "RGGB")]
    Rggb,
    /// 8-bit grey (The Imaging Source's Y800).
    #[serde(rename = "GREY")]
    Grey,
    /// YUV 4:2:2 (YUY2).
    #[serde(rename = "YUYV")]
    Yuyv,
}

/// The stereo camera pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Cameras {
    pub left: PathBuf,
    pub right: PathBuf,
    pub pixel_format: PixelFormat,
    pub width: u32,
    pub height: u32,
    /// Without a hardware trigger, left and right frames pair by nearest
    /// timestamp; farther apart than this they do not pair.
    pub pairing_tolerance_us: u32,
}

impl Default for Cameras {
    fn default() -> Self {
        Cameras {
            left: PathBuf::from("/dev/pickcell-cam-left"),
            right: PathBuf::from("/dev/pickcell-cam-right"),
            pixel_format: PixelFormat::Rggb,
            width: 1280,
            height: 1024,
            pairing_tolerance_us: 2_000,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Calibration {
    /// Intrinsics, extrinsics and the camera-to-cell transform.
    pub file: PathBuf,
}

impl Default for Calibration {
    fn default() -> Self {
        Calibration {
            file: PathBuf::from("calib.toml"),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Workpiece {
    /// Edge of the cubic workpiece; also the layer height.
    pub edge_mm: f64,
    /// Further sizes sharing the bin with `edge_mm` (a mixed bin), mm;
    /// empty when every workpiece has edge `edge_mm`. With several sizes a
    /// face gets the one nearest its measured extent.
    pub other_edges_mm: Vec<f64>,
    /// A segmented instance whose measured edge differs from `edge_mm` by
    /// more than this is not a workpiece (or not a whole one).
    pub edge_tolerance_mm: f64,
    /// Verify: a workpiece seen again within this distance of the picked
    /// one means the grasp failed.
    pub position_tolerance_mm: f64,
}

impl Default for Workpiece {
    fn default() -> Self {
        Workpiece {
            edge_mm: 10.0,
            other_edges_mm: Vec::new(),
            edge_tolerance_mm: 1.5,
            position_tolerance_mm: 3.0,
        }
    }
}

/// Geometry of the two-jaw gripper, for contact estimation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Gripper {
    /// Jaw size along the closing direction's normal.
    pub jaw_width_mm: f64,
    /// Jaw thickness along the closing direction.
    pub jaw_depth_mm: f64,
    /// How far the jaws reach down past the grasp point.
    pub jaw_height_mm: f64,
    /// Distance between the jaws when open.
    pub opening_mm: f64,
    /// The servo turns the jaws at most this far either way.
    pub max_angle_deg: f64,
}

impl Default for Gripper {
    fn default() -> Self {
        Gripper {
            jaw_width_mm: 8.0,
            jaw_depth_mm: 4.0,
            jaw_height_mm: 15.0,
            opening_mm: 20.0,
            max_angle_deg: 90.0,
        }
    }
}

/// Geometry of the suction cup, for contact estimation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Suction {
    pub cup_diameter_mm: f64,
    /// Free space needed around the cup.
    pub clearance_mm: f64,
    /// A top face tilted more than this does not seal.
    pub max_tilt_deg: f64,
}

impl Default for Suction {
    fn default() -> Self {
        Suction {
            cup_diameter_mm: 6.0,
            clearance_mm: 1.0,
            max_tilt_deg: 15.0,
        }
    }
}

/// Motion parameters (SetPTPCommonParams and SetPTPJumpParams).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Speeds {
    /// Percent of the arm's maximum velocity.
    pub velocity_ratio: f64,
    /// Percent of the arm's maximum acceleration.
    pub acceleration_ratio: f64,
    /// Lift of a JUMP move.
    pub jump_height_mm: f64,
    /// Highest z a JUMP move may reach.
    pub jump_z_limit_mm: f64,
}

impl Default for Speeds {
    fn default() -> Self {
        Speeds {
            velocity_ratio: 50.0,
            acceleration_ratio: 50.0,
            jump_height_mm: 20.0,
            jump_z_limit_mm: 100.0,
        }
    }
}

/// Time budget of each perception stage and of the whole perception cycle.
/// An overrun is an event for the state machine, and it is counted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Budgets {
    pub capture_ms: u32,
    pub rectify_ms: u32,
    pub stereo_ms: u32,
    pub segment_ms: u32,
    pub fuse_ms: u32,
    pub plan_ms: u32,
    /// Capture to plan; at least the sum of the stage budgets.
    pub cycle_ms: u32,
}

impl Default for Budgets {
    fn default() -> Self {
        Budgets {
            capture_ms: 100,
            rectify_ms: 30,
            stereo_ms: 300,
            segment_ms: 300,
            fuse_ms: 20,
            plan_ms: 50,
            cycle_ms: 1_000,
        }
    }
}

/// The disparity range the matcher searches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Disparity {
    /// Derived from the calibration and the bin's depth range.
    #[default]
    Auto,
    /// `[min, max]` in pixels, `min` included, `max` excluded.
    Band { min: u16, max: u16 },
}

impl Serialize for Disparity {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Disparity::Auto => s.serialize_str("auto"),
            Disparity::Band { min, max } => [*min, *max].serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for Disparity {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = Disparity;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("\"auto\" or [min, max] in pixels")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Disparity, E> {
                match v {
                    "auto" => Ok(Disparity::Auto),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)),
                }
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<Disparity, A::Error> {
                let mut next = |i| {
                    seq.next_element::<u16>()?
                        .ok_or_else(|| serde::de::Error::invalid_length(i, &self))
                };
                let min = next(0)?;
                let max = next(1)?;
                if seq.next_element::<u16>()?.is_some() {
                    return Err(serde::de::Error::invalid_length(3, &self));
                }
                Ok(Disparity::Band { min, max })
            }
        }
        d.deserialize_any(Visitor)
    }
}

/// Semi-global matching on census costs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Stereo {
    pub disparity: Disparity,
    /// Penalty for a disparity step of one pixel between neighbours.
    pub p1: u16,
    /// Penalty for a larger step; above `p1`.
    pub p2: u16,
    /// Where neighbouring pixels differ by less than this many grey levels
    /// (low-texture surfaces), `flat_p1` and `flat_p2` apply instead; 0:
    /// `p1` and `p2` everywhere.
    pub flat_step: u8,
    pub flat_p1: u16,
    pub flat_p2: u16,
    /// Percent by which the best cost must beat the second best.
    pub uniqueness: u8,
    /// Match the rectified pair at full or half resolution.
    pub resolution: StereoResolution,
}

/// Half resolution (2 x 2 averaged) is the default: at the default rig it
/// matches in a sixth of the time with a depth error of the same order
/// (docs/stereo.md), which is what keeps a cycle inside its budget.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StereoResolution {
    Full,
    Half,
}

impl Default for Stereo {
    fn default() -> Self {
        Stereo {
            disparity: Disparity::Auto,
            p1: 10,
            p2: 120,
            flat_step: 0,
            flat_p1: 120,
            flat_p2: 193,
            uniqueness: 10,
            resolution: StereoResolution::Half,
        }
    }
}

/// Fusion of the depths inside one instance mask into one top-face depth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Fusion {
    /// Width of a depth histogram bin; the face depth is the modal bin.
    pub bin_width_mm: f64,
    /// An instance with fewer valid depths is not located.
    pub min_valid_pixels: u32,
    /// Nor one with a smaller share of its valid depths within half a bin
    /// of its depth: its depths are spread over several heights.
    pub min_confidence: f64,
}

impl Default for Fusion {
    fn default() -> Self {
        Fusion {
            bin_width_mm: 0.5,
            min_valid_pixels: 30,
            min_confidence: 0.3,
        }
    }
}

/// The technicians' maintenance console on a serial TTY.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Console {
    /// The TTY the console is served on; none when left out
    /// (`pickcell run --console PATH` gives one too).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tty: Option<PathBuf>,
    pub baud: u32,
    /// Argon2 hash of the technician PIN in PHC string form
    /// (`pickcell console hash-pin` makes one).
    pub pin_hash: String,
}

impl Default for Console {
    fn default() -> Self {
        Console {
            tty: None,
            baud: 115_200,
            // The factory PIN 2468; the shipped file tells to change it.
            pin_hash: "$argon2id$v=19$m=19456,t=2,p=1$qtl9znklQrM0bhGdhOJpfQ$QpNENOw4drRPWQme8D7opPCQBH4x2ysVQMQzNdLhO+I".to_owned(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Service {
    /// Production log and other persistent state. Under systemd the unit's
    /// StateDirectory= (the STATE_DIRECTORY variable) takes precedence.
    pub state_dir: PathBuf,
}

impl Default for Service {
    fn default() -> Self {
        Service {
            state_dir: PathBuf::from("/var/lib/pickcell"),
        }
    }
}

/// Where picked workpieces are put down, in the cell frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Place {
    pub x_mm: f64,
    pub y_mm: f64,
    pub z_mm: f64,
    pub r_deg: f64,
}

impl Default for Place {
    fn default() -> Self {
        Place {
            x_mm: 150.0,
            y_mm: -180.0,
            z_mm: -40.0,
            r_deg: 0.0,
        }
    }
}

/// Where the arm waits for a frame, out of the cameras' view, in the cell
/// frame; low enough that a jump from it to above the bin stays within the
/// arm's reach (config/pickcell.toml).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Park {
    pub x_mm: f64,
    pub y_mm: f64,
    pub z_mm: f64,
    pub r_deg: f64,
}

impl Default for Park {
    fn default() -> Self {
        Park {
            x_mm: 150.0,
            y_mm: 150.0,
            z_mm: 0.0,
            r_deg: 0.0,
        }
    }
}

/// Retries and limits of the cell state machine.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Cell {
    /// Grasps of one workpiece before it is skipped and reported.
    pub max_grasp_attempts: u8,
    /// "Nothing pickable" plans in a row before the cell waits, Idle, for
    /// a technician.
    pub max_nothing_pickable: u8,
    /// Perception overruns between two picks before the cell faults.
    pub max_overruns: u16,
    /// Dwell after the end effector switches (vacuum build-up, release).
    pub tool_settle_ms: u32,
    /// Height above the target of the approach and lift poses.
    pub approach_clearance_mm: f64,
    /// Interval of the control loop's systemd watchdog pings.
    pub watchdog_ms: u32,
    pub timeouts: CellTimeouts,
}

impl Default for Cell {
    fn default() -> Self {
        Cell {
            max_grasp_attempts: 3,
            max_nothing_pickable: 3,
            max_overruns: 5,
            tool_settle_ms: 300,
            approach_clearance_mm: 20.0,
            watchdog_ms: 1_000,
            timeouts: CellTimeouts::default(),
        }
    }
}

/// How long each state of the cell waits for its answer before it faults
/// (safe stop). Homing waits `arm.timeouts.home_ms`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CellTimeouts {
    /// The arm driver's first connection and reconciliation.
    pub boot_ms: u32,
    /// One queued move (approach, descend, lift, place, park).
    pub motion_ms: u32,
    /// One end effector command (grasp, release).
    pub tool_ms: u32,
    /// A frame captured after the request.
    pub frame_ms: u32,
    /// Perception of one frame; never less than twice the sum of the
    /// stage budgets (an overrun is an event, not a fault).
    pub perceive_ms: u32,
    /// The planner's answer.
    pub plan_ms: u32,
}

impl Default for CellTimeouts {
    fn default() -> Self {
        CellTimeouts {
            boot_ms: 10_000,
            motion_ms: 10_000,
            tool_ms: 2_000,
            frame_ms: 2_000,
            perceive_ms: 5_000,
            plan_ms: 2_000,
        }
    }
}

/// The bin the workpieces lie in: its floor and rim bound the volume the
/// stereo matcher searches.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Bin {
    /// Floor size (x, y), mm.
    pub size_mm: [f64; 2],
    /// Wall height above the stage, mm.
    pub wall_mm: f64,
    /// Floor centre in the cell frame (x, y), mm.
    pub centre_mm: [f64; 2],
}

impl Default for Bin {
    fn default() -> Self {
        Bin {
            size_mm: [120.0, 100.0],
            wall_mm: 20.0,
            centre_mm: [200.0, 50.0],
        }
    }
}

/// The instance segmentation network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Segment {
    /// The ONNX model; relative paths resolve against this file.
    pub model: PathBuf,
    /// Detections below this score are dropped.
    pub min_score: f32,
}

impl Default for Segment {
    fn default() -> Self {
        Segment {
            model: PathBuf::from("../models/segment.onnx"),
            min_score: 0.7,
        }
    }
}

/// Inter-process communication between `pickcell camera` and `pickcell run`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Ipc {
    /// iceoryx2 publish-subscribe service of stereo frames.
    pub service: String,
}

impl Default for Ipc {
    fn default() -> Self {
        Ipc {
            service: "pickcell/stereo".to_owned(),
        }
    }
}

impl Workpiece {
    /// Every configured edge: `edge_mm`, then `other_edges_mm`.
    pub fn edges_mm(&self) -> impl Iterator<Item = f64> + '_ {
        std::iter::once(self.edge_mm).chain(self.other_edges_mm.iter().copied())
    }
}

impl Config {
    /// Reads, parses and checks a configuration file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Config::parse(&text, path)
    }

    /// Parses and checks `text`, the contents of the file at `path`; `path`
    /// names the file in errors and is the base of relative paths.
    pub fn parse(text: &str, path: &Path) -> Result<Config, ConfigError> {
        let invalid = |offset: usize, key: Option<String>, message: String| {
            let (line, column) = locate::line_column(text, offset);
            ConfigError::Invalid {
                path: path.to_owned(),
                line,
                column,
                key,
                message,
            }
        };
        let mut config: Config = toml::from_str(text).map_err(|err| {
            let message = err.message().to_owned();
            match err.span() {
                Some(span) => invalid(span.start, locate::key_at(text, span.start), message),
                None => invalid(0, None, message),
            }
        })?;
        if let Err(err) = validate::check(&config) {
            let offset = locate::offset_of(text, &err.key);
            return Err(invalid(offset, Some(err.key), err.message));
        }
        config.resolve_paths(path.parent().unwrap_or(Path::new("")));
        Ok(config)
    }

    /// The configuration as TOML, every key spelled out.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a Config always serialises")
    }

    fn resolve_paths(&mut self, base: &Path) {
        for path in [
            &mut self.arm.serial,
            &mut self.cameras.left,
            &mut self.cameras.right,
            &mut self.calibration.file,
            &mut self.service.state_dir,
            &mut self.segment.model,
        ]
        .into_iter()
        .chain(self.console.tty.as_mut())
        {
            if path.is_relative() {
                *path = base.join(&*path);
            }
        }
    }
}

#[cfg(test)]
mod tests;
