//! `pickcell dobot`: a technician's frame tool. It encodes commands into
//! DOBOT Magician frames, decodes hex dumps (from a serial sniffer or a
//! log) and explains what is wrong with malformed ones, and demonstrates
//! the protocol crate on the reference frames.
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::{Subcommand, ValueEnum};
use firmware_protocol::params::{
    EndEffectorParams, EndEffectorState, HomeCmd, HomeParams, PtpCmd, PtpCommonParams,
    PtpCoordinateParams, PtpJointParams, PtpJumpParams, PtpMode, ResetPose, StartDownload,
};
use firmware_protocol::reference::{Message, VECTORS};
use firmware_protocol::{Command, Decoder, Event, Frame, OwnedFrame, Reply, Request};

/// Encode and decode DOBOT Magician protocol frames.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    action: Action,
}

#[derive(Subcommand)]
enum Action {
    /// Print the frame of one command as hex bytes.
    ///
    /// Motion and end-effector setters go queued (ctrl 0x03), as pydobot
    /// sends them; queue control, alarms and device setters go immediate
    /// (0x01). --queued and --immediate override that.
    Encode(EncodeArgs),
    /// Decode hex bytes into frames, and explain anything malformed.
    ///
    /// Accepts "AA AA 02 0A 00 F6", "AAAA020A00F6", "0xAA,0xAA,..." and
    /// several arguments. Exits non-zero if any byte is not part of a
    /// valid frame (bad checksum, bad length, truncated, garbage).
    Decode(DecodeArgs),
    /// Encode the reference frames, decode them back and check them.
    Demo,
}

#[derive(clap::Args)]
struct EncodeArgs {
    /// Send a setter into the arm's queue (ctrl 0x03).
    #[arg(long, global = true, conflicts_with = "immediate")]
    queued: bool,
    /// Send a setter for immediate execution (ctrl 0x01).
    #[arg(long, global = true)]
    immediate: bool,
    #[command(subcommand)]
    command: EncodeCommand,
}

#[derive(Subcommand)]
enum EncodeCommand {
    /// GetDeviceSN (ID 0).
    Sn,
    /// GetDeviceName, or SetDeviceName with NAME (ID 1).
    Name { name: Option<String> },
    /// GetDeviceVersion (ID 2).
    Version,
    /// GetPose (ID 10).
    GetPose,
    /// ResetPose (ID 11): re-reference the arm angles.
    ResetPose {
        /// Take the given angles (manual reset).
        #[arg(long)]
        manual: bool,
        #[arg(allow_negative_numbers = true)]
        rear_arm_angle: f32,
        #[arg(allow_negative_numbers = true)]
        front_arm_angle: f32,
    },
    /// GetAlarmsState or ClearAllAlarmsState (both ID 20).
    Alarms { action: AlarmsAction },
    /// SetHOMECmd (ID 31): go home.
    Home {
        /// Send the DLL's reserved u32 (DobotLink sends no params).
        #[arg(long)]
        reserved: Option<u32>,
    },
    /// GetHOMEParams, or SetHOMEParams with X Y Z R (ID 30).
    HomeParams {
        #[arg(allow_negative_numbers = true)]
        xyzr: Vec<f32>,
    },
    /// GetGoHomeStatus (ID 33; newer firmware only).
    HomeStatus,
    /// GetEndEffectorParams, or SetEndEffectorParams with X Y Z bias (ID 60).
    EndEffector {
        #[arg(allow_negative_numbers = true)]
        bias: Vec<f32>,
    },
    /// The suction cup (ID 62): on sucks, off releases, disable cuts the pump.
    Suction { state: ToolState },
    /// The gripper (ID 63): on grips, off releases, disable cuts the pump.
    Gripper { state: ToolState },
    /// SetPTPCmd (ID 84) MODE X Y Z R, or `ptp params ...` (IDs 80-83).
    Ptp(PtpArgs),
    /// SetWAITCmd (ID 110): pause the queue for MS milliseconds.
    Wait { ms: u32 },
    /// Queue control and queue state (IDs 240-248).
    Queue {
        #[command(subcommand)]
        action: QueueAction,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum AlarmsAction {
    Get,
    Clear,
}

#[derive(Clone, Copy, ValueEnum)]
enum ToolState {
    On,
    Off,
    Disable,
    Get,
}

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
struct PtpArgs {
    #[command(subcommand)]
    params: Option<PtpParamsCommand>,
    /// Motion mode.
    #[arg(value_enum, required = true)]
    mode: Option<Mode>,
    /// x (mm), or j1 (deg) in the angle modes.
    #[arg(required = true, allow_negative_numbers = true)]
    x: Option<f32>,
    /// y (mm), or j2 (deg).
    #[arg(required = true, allow_negative_numbers = true)]
    y: Option<f32>,
    /// z (mm), or j3 (deg).
    #[arg(required = true, allow_negative_numbers = true)]
    z: Option<f32>,
    /// r (deg), or j4 (deg).
    #[arg(required = true, allow_negative_numbers = true)]
    r: Option<f32>,
}

#[derive(Subcommand)]
enum PtpParamsCommand {
    /// Set the PTP parameters, or read them when no values are given.
    Params {
        #[command(subcommand)]
        kind: PtpParamsKind,
    },
}

#[derive(Subcommand)]
enum PtpParamsKind {
    /// ID 80: velocity of J1..J4 then acceleration of J1..J4 (8 values).
    Joint {
        #[arg(allow_negative_numbers = true)]
        values: Vec<f32>,
    },
    /// ID 81: xyz velocity, r velocity, xyz acceleration, r acceleration.
    Coordinate {
        #[arg(allow_negative_numbers = true)]
        values: Vec<f32>,
    },
    /// ID 82: jump height, z limit (mm).
    Jump {
        #[arg(allow_negative_numbers = true)]
        values: Vec<f32>,
    },
    /// ID 83: velocity ratio, acceleration ratio (%).
    Common {
        #[arg(allow_negative_numbers = true)]
        values: Vec<f32>,
    },
}

/// SetPTPCmd's ten modes, named as in DobotType.h.
#[derive(Clone, Copy, ValueEnum)]
enum Mode {
    JumpXyz,
    MovjXyz,
    MovlXyz,
    JumpAngle,
    MovjAngle,
    MovlAngle,
    MovjAngleInc,
    MovlXyzInc,
    MovjXyzInc,
    JumpMovlXyz,
}

impl From<Mode> for PtpMode {
    fn from(mode: Mode) -> PtpMode {
        match mode {
            Mode::JumpXyz => PtpMode::JumpXyz,
            Mode::MovjXyz => PtpMode::MovjXyz,
            Mode::MovlXyz => PtpMode::MovlXyz,
            Mode::JumpAngle => PtpMode::JumpAngle,
            Mode::MovjAngle => PtpMode::MovjAngle,
            Mode::MovlAngle => PtpMode::MovlAngle,
            Mode::MovjAngleInc => PtpMode::MovjAngleInc,
            Mode::MovlXyzInc => PtpMode::MovlXyzInc,
            Mode::MovjXyzInc => PtpMode::MovjXyzInc,
            Mode::JumpMovlXyz => PtpMode::JumpMovlXyz,
        }
    }
}

#[derive(Subcommand)]
enum QueueAction {
    /// SetQueuedCmdStartExec: run the queue (needed before anything moves).
    Start,
    /// SetQueuedCmdStopExec: stop after the running command.
    Stop,
    /// SetQueuedCmdForceStopExec: abort the running command now.
    ForceStop,
    /// SetQueuedCmdClear: empty the queue.
    Clear,
    /// SetQueuedCmdStartDownload (DLL form: two u32).
    StartDownload {
        total_loop: u32,
        line_per_loop: u32,
        /// Send DobotLink's form: two u8.
        #[arg(long)]
        u8: bool,
    },
    /// SetQueuedCmdStopDownload.
    StopDownload,
    /// GetQueuedCmdCurrentIndex: the last completed queued command.
    Index,
    /// GetQueuedCmdLeftSpace: free queue slots.
    LeftSpace,
    /// GetQueuedCmdMotionFinish (newer firmware only).
    MotionFinish,
}

#[derive(clap::Args)]
struct DecodeArgs {
    /// The bytes, in hex.
    #[arg(required = true, num_args = 1..)]
    hex: Vec<String>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.action {
        Action::Encode(args) => encode(args),
        Action::Decode(args) => decode(args),
        Action::Demo => demo(),
    }
}

fn encode(args: EncodeArgs) -> anyhow::Result<ExitCode> {
    let (command, queued_by_default) = command(args.command)?;
    let queued = if args.queued {
        if !command.is_write() {
            bail!(
                "{} is a getter, and getters cannot be queued",
                command.name()
            );
        }
        true
    } else {
        queued_by_default && !args.immediate
    };
    let request = Request { command, queued };
    let bytes = request
        .encode()
        .with_context(|| format!("encoding {request}"))?;
    println!("{}", hex(&bytes));
    Ok(ExitCode::SUCCESS)
}

/// The command, and whether it goes queued unless the user says otherwise.
fn command(cmd: EncodeCommand) -> anyhow::Result<(Command, bool)> {
    use EncodeCommand as E;
    Ok(match cmd {
        E::Sn => (Command::GetDeviceSn, false),
        E::Name { name: None } => (Command::GetDeviceName, false),
        E::Name { name: Some(name) } => {
            let name = name.as_str().try_into().map_err(|_| {
                anyhow::anyhow!(
                    "device name is {} bytes, a frame holds at most {}",
                    name.len(),
                    firmware_protocol::params::MAX_STRING_LEN
                )
            })?;
            (Command::SetDeviceName(name), false)
        }
        E::Version => (Command::GetDeviceVersion, false),
        E::GetPose => (Command::GetPose, false),
        E::ResetPose {
            manual,
            rear_arm_angle,
            front_arm_angle,
        } => (
            Command::ResetPose(ResetPose {
                manual,
                rear_arm_angle,
                front_arm_angle,
            }),
            false,
        ),
        E::Alarms {
            action: AlarmsAction::Get,
        } => (Command::GetAlarms, false),
        E::Alarms {
            action: AlarmsAction::Clear,
        } => (Command::ClearAlarms, false),
        E::Home { reserved } => (Command::Home(HomeCmd { reserved }), true),
        E::HomeParams { xyzr } => match values::<4>("home-params", "x y z r", &xyzr)? {
            None => (Command::GetHomeParams, false),
            Some([x, y, z, r]) => (Command::SetHomeParams(HomeParams { x, y, z, r }), true),
        },
        E::HomeStatus => (Command::GetHomeStatus, false),
        E::EndEffector { bias } => match values::<3>("end-effector", "x y z bias", &bias)? {
            None => (Command::GetEndEffectorParams, false),
            Some([x_bias, y_bias, z_bias]) => (
                Command::SetEndEffectorParams(EndEffectorParams {
                    x_bias,
                    y_bias,
                    z_bias,
                }),
                true,
            ),
        },
        E::Suction { state } => match tool_state(state) {
            None => (Command::GetSuctionCup, false),
            Some(state) => (Command::SetSuctionCup(state), true),
        },
        E::Gripper { state } => match tool_state(state) {
            None => (Command::GetGripper, false),
            Some(state) => (Command::SetGripper(state), true),
        },
        E::Ptp(args) => ptp_command(args)?,
        E::Wait { ms } => (Command::Wait { ms }, true),
        E::Queue { action } => (queue_command(action)?, false),
    })
}

/// None for `get`, else the state to set.
fn tool_state(state: ToolState) -> Option<EndEffectorState> {
    let (enable_ctrl, on) = match state {
        ToolState::Get => return None,
        ToolState::On => (true, true),
        ToolState::Off => (true, false),
        ToolState::Disable => (false, false),
    };
    Some(EndEffectorState { enable_ctrl, on })
}

/// No values means "get"; otherwise exactly N.
fn values<const N: usize>(
    what: &str,
    names: &str,
    given: &[f32],
) -> anyhow::Result<Option<[f32; N]>> {
    if given.is_empty() {
        return Ok(None);
    }
    let values: [f32; N] = given.try_into().map_err(|_| {
        anyhow::anyhow!(
            "{what} takes no values (to read) or {N} ({names}), got {}",
            given.len()
        )
    })?;
    Ok(Some(values))
}

fn ptp_command(args: PtpArgs) -> anyhow::Result<(Command, bool)> {
    let Some(PtpParamsCommand::Params { kind }) = args.params else {
        // clap requires all five when there is no `params` subcommand.
        let (Some(mode), Some(x), Some(y), Some(z), Some(r)) =
            (args.mode, args.x, args.y, args.z, args.r)
        else {
            bail!("ptp needs MODE X Y Z R, or `params`");
        };
        let mode = mode.into();
        return Ok((Command::Ptp(PtpCmd { mode, x, y, z, r }), true));
    };
    use PtpParamsKind as K;
    Ok(match kind {
        K::Joint { values: v } => {
            match values::<8>("ptp params joint", "4 velocities, 4 accelerations", &v)? {
                None => (Command::GetPtpJointParams, false),
                Some([v1, v2, v3, v4, a1, a2, a3, a4]) => (
                    Command::SetPtpJointParams(PtpJointParams {
                        velocity: [v1, v2, v3, v4],
                        acceleration: [a1, a2, a3, a4],
                    }),
                    true,
                ),
            }
        }
        K::Coordinate { values: v } => match values::<4>(
            "ptp params coordinate",
            "xyz velocity, r velocity, xyz acceleration, r acceleration",
            &v,
        )? {
            None => (Command::GetPtpCoordinateParams, false),
            Some([a, b, c, d]) => (
                Command::SetPtpCoordinateParams(PtpCoordinateParams {
                    xyz_velocity: a,
                    r_velocity: b,
                    xyz_acceleration: c,
                    r_acceleration: d,
                }),
                true,
            ),
        },
        K::Jump { values: v } => {
            match values::<2>("ptp params jump", "jump height, z limit", &v)? {
                None => (Command::GetPtpJumpParams, false),
                Some([jump_height, z_limit]) => (
                    Command::SetPtpJumpParams(PtpJumpParams {
                        jump_height,
                        z_limit,
                    }),
                    true,
                ),
            }
        }
        K::Common { values: v } => match values::<2>(
            "ptp params common",
            "velocity ratio, acceleration ratio",
            &v,
        )? {
            None => (Command::GetPtpCommonParams, false),
            Some([velocity_ratio, acceleration_ratio]) => (
                Command::SetPtpCommonParams(PtpCommonParams {
                    velocity_ratio,
                    acceleration_ratio,
                }),
                true,
            ),
        },
    })
}

fn queue_command(action: QueueAction) -> anyhow::Result<Command> {
    let small = |what: &str, n: u32| {
        u8::try_from(n).with_context(|| format!("{what} {n} does not fit the --u8 form (0..=255)"))
    };
    Ok(match action {
        QueueAction::Start => Command::QueueStart,
        QueueAction::Stop => Command::QueueStop,
        QueueAction::ForceStop => Command::QueueForceStop,
        QueueAction::Clear => Command::QueueClear,
        QueueAction::StartDownload {
            total_loop,
            line_per_loop,
            u8: false,
        } => Command::QueueStartDownload(StartDownload::U32 {
            total_loop,
            line_per_loop,
        }),
        QueueAction::StartDownload {
            total_loop,
            line_per_loop,
            u8: true,
        } => Command::QueueStartDownload(StartDownload::U8 {
            total_loop: small("total_loop", total_loop)?,
            line_per_loop: small("line_per_loop", line_per_loop)?,
        }),
        QueueAction::StopDownload => Command::QueueStopDownload,
        QueueAction::Index => Command::GetQueueCurrentIndex,
        QueueAction::LeftSpace => Command::GetQueueLeftSpace,
        QueueAction::MotionFinish => Command::GetQueueMotionFinish,
    })
}

fn hex(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|b| format!("{b:02X}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Parses hex bytes from the arguments. Tokens are separated by blanks,
/// commas or colons and may carry a 0x prefix; a token of more than one
/// digit is read two digits per byte.
fn parse_hex(args: &[String]) -> anyhow::Result<Vec<u8>> {
    let mut bytes = Vec::new();
    for (n, arg) in args.iter().enumerate() {
        for token in arg.split(|c: char| c.is_whitespace() || c == ',' || c == ':') {
            let digits = token
                .strip_prefix("0x")
                .or_else(|| token.strip_prefix("0X"))
                .unwrap_or(token);
            if let Some(bad) = digits.chars().find(|c| !c.is_ascii_hexdigit()) {
                bail!(
                    "argument {}: {bad:?} in {token:?} is not a hex digit",
                    n + 1
                );
            }
            match digits.len() {
                0 => {}
                1 => bytes.push(u8::from_str_radix(digits, 16)?),
                len if len % 2 == 1 => bail!(
                    "argument {}: {token:?} has an odd number of hex digits ({len})",
                    n + 1
                ),
                _ => {
                    for pair in digits.as_bytes().chunks(2) {
                        bytes.push(u8::from_str_radix(std::str::from_utf8(pair)?, 16)?);
                    }
                }
            }
        }
    }
    Ok(bytes)
}

fn decode(args: DecodeArgs) -> anyhow::Result<ExitCode> {
    let bytes = parse_hex(&args.hex)?;
    let mut decoder = Decoder::new();
    let mut problems = 0;
    let mut events: Vec<Event> = decoder.feed(&bytes).collect();
    events.extend(decoder.finish().map(Event::Skipped));
    for event in events {
        match event {
            Event::Frame { offset, frame } => {
                println!("offset {offset}: {}", hex(frame.as_bytes()));
                match describe(&frame) {
                    Ok(lines) => lines.iter().for_each(|line| println!("  {line}")),
                    Err(why) => {
                        println!("  malformed: {why}");
                        problems += 1;
                    }
                }
            }
            Event::Skipped(skip) => {
                println!("malformed: {skip}");
                problems += 1;
            }
        }
    }
    if bytes.is_empty() {
        bail!("no bytes given");
    }
    if problems > 0 {
        eprintln!("{problems} malformed part(s) in {} bytes", bytes.len());
        return Ok(ExitCode::FAILURE);
    }
    Ok(ExitCode::SUCCESS)
}

/// The frame read as a request and as a reply: the readings that parse,
/// or why neither does.
fn describe(frame: &OwnedFrame) -> Result<Vec<String>, String> {
    let header = format!(
        "ID {} ({}), ctrl {}, {} param bytes",
        frame.id(),
        firmware_protocol::CommandId::try_from(frame.id())
            .map(|id| id.name(frame.ctrl().is_write()))
            .unwrap_or("unknown"),
        frame.ctrl(),
        frame.params().len()
    );
    let request = Request::parse(frame);
    let reply = Reply::parse(frame);
    let mut lines = vec![header];
    match (request, reply) {
        (Err(a), Err(b)) if a == b => return Err(format!("{}: {a}", lines[0])),
        (Err(a), Err(b)) => {
            return Err(format!(
                "{}: not a request ({a}) nor a reply ({b})",
                lines[0]
            ))
        }
        (request, reply) => {
            if let Ok(request) = request {
                lines.push(format!("as a request: {request}"));
            }
            if let Ok(reply) = reply {
                lines.push(format!("as a {reply}"));
            }
        }
    }
    Ok(lines)
}

/// Bytes per read in the demo, like a serial port's: frames and garbage
/// runs cross chunk boundaries.
const CHUNK: usize = 16;

/// Encodes every reference frame from its typed message, decodes it back,
/// then runs them all through the streaming decoder after connect-probe
/// garbage and with a corrupted frame among them.
fn demo() -> anyhow::Result<ExitCode> {
    println!("Reference frames (dobot-protocol.md §7): typed message -> bytes -> message");
    let mut failures = 0;
    for v in &VECTORS {
        let (encoded, decoded) = match &v.message {
            Message::Request(r) => (
                r.encode(),
                Request::parse(&Frame::new_unchecked(v.bytes)).map(Message::Request),
            ),
            Message::Reply(r) => (
                r.encode(),
                Reply::parse(&Frame::new_unchecked(v.bytes)).map(Message::Reply),
            ),
        };
        let bytes_ok = encoded.as_deref() == Ok(v.bytes);
        let message_ok = decoded.as_ref() == Ok(&v.message);
        let verdict = if bytes_ok && message_ok {
            "ok  "
        } else {
            "FAIL"
        };
        failures += usize::from(!(bytes_ok && message_ok));
        println!("  {verdict} {:<40} {}", v.name, hex(v.bytes));
        if !bytes_ok {
            println!("       encoded as {:?}", encoded.map(|b| hex(&b)));
        }
        if !message_ok {
            println!("       decoded as {decoded:?}");
        }
    }

    let mut bad = VECTORS[2].bytes.to_vec();
    *bad.last_mut().context("GetPose vector is empty")? ^= 0x01;
    let mut stream = b"\nM10\nM10\nM10\nM10\nM10\n".to_vec();
    stream.extend(&bad);
    for v in &VECTORS {
        stream.extend(v.bytes);
    }
    println!(
        "\nStreaming decoder: connect probe text, a GetPose with a bad checksum, then all {} \
         frames, {} bytes fed {CHUNK} at a time",
        VECTORS.len(),
        stream.len()
    );
    let mut decoder = Decoder::new();
    let mut frames = Vec::new();
    for chunk in stream.chunks(CHUNK) {
        for event in decoder.feed(chunk) {
            match event {
                Event::Frame { frame, .. } => frames.push(frame.as_bytes().to_vec()),
                Event::Skipped(skip) => println!("  skipped: {skip}"),
            }
        }
    }
    let all_found = frames
        .iter()
        .map(Vec::as_slice)
        .eq(VECTORS.iter().map(|v| v.bytes));
    failures += usize::from(!all_found);
    println!(
        "  {} {} of {} frames found after the skipped bytes",
        if all_found { "ok  " } else { "FAIL" },
        frames.len(),
        VECTORS.len()
    );

    if failures > 0 {
        println!("\n{failures} check(s) failed");
        return Ok(ExitCode::FAILURE);
    }
    println!(
        "\nAll {} reference frames and the resync check pass.",
        VECTORS.len()
    );
    Ok(ExitCode::SUCCESS)
}
