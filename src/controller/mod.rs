//! The cell controller's I/O loop around the deterministic core
//! ([`crate::cell::Cell`]): it feeds the cell the arm's and the perception
//! thread's events and the time, carries out the cell's actions, records
//! every step for replay, commits the production log and talks to systemd.

mod arm_link;
mod console;
pub(crate) mod perceiver;
pub(crate) mod reach;

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use calib::StereoRig;

use crate::arm::{Arm, ArmTimeouts};
use crate::cell::{
    Action, Cell, CellConfig, Command, Event, Millis, NoPickReason, Notify, Pose, Record, State,
    Timeouts, ToolKind,
};
use crate::config::{self, Config};
use crate::console::tty::{self as console_tty, Request};
use crate::perception::{Perception, PerceptionSettings, StageTimes};
use crate::replay::record::{LogLimits, RotatingLog};
use crate::service::production_log::{self, ProductionLog};
use crate::service::{notify, state_dir, watchdog::Watchdog};
use arm_link::ArmLink;
pub use perceiver::Face;
use perceiver::{Job, Outcome, Perceiver, PickGeometry};

/// Every event into the cell is recorded for `pickcell replay`: at most
/// 8 files of 16 MiB in the state directory's `events/`.
const EVENT_LOG_LIMITS: LogLimits = LogLimits {
    max_bytes: 16 << 20,
    max_files: 8,
};

/// How the controller is run.
pub struct RunOptions {
    pub config: Config,
    pub rig: StereoRig,
    pub model: PathBuf,
    /// Start picking once homed, without waiting for the console's Resume.
    pub autostart: bool,
    /// Print each stage's plan table and a progress line, and keep every
    /// plan's faces in the summary.
    pub report: bool,
    /// Stop the cell safely when it needs a technician (stuck: nothing it
    /// can pick safely; or a fault to acknowledge) instead of waiting for
    /// one: the demo has none.
    pub stop_for_technician: bool,
    /// Polled every loop; true asks for a safe stop and exit.
    pub stop: Box<dyn Fn() -> bool>,
}

/// What a run did, for the demo's summary.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    pub final_state: String,
    /// Why the cell was stopped for want of a technician
    /// (`stop_for_technician`): "stuck" or "fault".
    pub needed_technician: Option<&'static str>,
    /// The reason of the cell's last `Stuck` record, if it gave up.
    pub stuck_reason: Option<NoPickReason>,
    pub picks: u32,
    pub failed_grasps: u32,
    pub faults: u32,
    pub overruns: u32,
    pub skipped: usize,
    /// Per perceived frame.
    pub cycle_times: Vec<StageTimes>,
    /// Per perceived frame, with `report`: the located faces.
    pub plans: Vec<Vec<Face>>,
}

pub(crate) fn tool_of(config: &Config) -> ToolKind {
    match config.arm.end_effector {
        config::EndEffector::Gripper => ToolKind::Gripper,
        config::EndEffector::Suction => ToolKind::Suction,
    }
}

fn arm_timeouts(t: &config::ArmTimeouts) -> ArmTimeouts {
    let ms = |v: u32| Duration::from_millis(u64::from(v));
    ArmTimeouts {
        reply: ms(t.read_ms),
        write_reply: ms(t.write_ms),
        attempts: t.read_retries + 1,
        motion_factor: t.motion_factor,
        motion_margin: ms(t.motion_margin_ms),
        home: ms(t.home_ms),
        index_poll: ms(t.poll_ms),
        alarm_poll: ms(t.alarm_poll_ms),
        reconnect: ms(t.reconnect_ms),
    }
}

/// The time budget of the whole perception chain, ms.
fn perception_budget_ms(config: &Config) -> u64 {
    let b = &config.budgets;
    u64::from(b.rectify_ms + b.stereo_ms + b.segment_ms + b.fuse_ms + b.plan_ms)
}

/// The state machine's tunables, every one from the configuration.
fn cell_config(config: &Config) -> CellConfig {
    let um = |mm: f64| (mm * 1000.0).round() as i32;
    let ms = u64::from;
    let pose = |x_mm, y_mm, z_mm, r_deg| Pose {
        x_um: um(x_mm),
        y_um: um(y_mm),
        z_um: um(z_mm),
        r_mdeg: um(r_deg),
    };
    let (c, t, place, park) = (
        &config.cell,
        &config.cell.timeouts,
        &config.place,
        &config.park,
    );
    CellConfig {
        timeouts: Timeouts {
            boot_ms: ms(t.boot_ms),
            home_ms: ms(config.arm.timeouts.home_ms),
            motion_ms: ms(t.motion_ms),
            tool_ms: ms(t.tool_ms),
            frame_ms: ms(t.frame_ms),
            // An overrun is an event; only a perception that takes twice
            // its whole budget is a fault.
            perceive_ms: ms(t.perceive_ms).max(2 * perception_budget_ms(config)),
            plan_ms: ms(t.plan_ms),
        },
        max_grasp_attempts: c.max_grasp_attempts,
        max_nothing_pickable: c.max_nothing_pickable,
        max_overruns: c.max_overruns,
        watchdog_ms: ms(c.watchdog_ms),
        tool_settle_ms: ms(c.tool_settle_ms),
        approach_clearance_um: um(c.approach_clearance_mm),
        same_workpiece_um: um(config.workpiece.position_tolerance_mm),
        tray: pose(place.x_mm, place.y_mm, place.z_mm, place.r_deg),
        park: pose(park.x_mm, park.y_mm, park.z_mm, park.r_deg),
    }
}

/// The production log's record for a cell record, where it has one.
fn production_record(record: &Record) -> Option<production_log::Record> {
    let mm = |um: i32| f64::from(um) / 1000.0;
    Some(match record {
        Record::PickDone { target, .. } => production_log::Record::Pick {
            x_mm: mm(target.pose.x_um),
            y_mm: mm(target.pose.y_um),
            layer: 0,
        },
        Record::FailedGrasp { target, attempt } => production_log::Record::FailedGrasp {
            x_mm: mm(target.pose.x_um),
            y_mm: mm(target.pose.y_um),
            attempt: u32::from(*attempt),
        },
        Record::Skipped { target, attempts } => production_log::Record::Skipped {
            x_mm: mm(target.pose.x_um),
            y_mm: mm(target.pose.y_um),
            attempts: u32::from(*attempts),
        },
        Record::Fault { cause, state } => production_log::Record::Fault {
            reason: format!("{cause:?} in {state:?}"),
        },
        Record::Stuck { .. } | Record::BinEmpty { .. } => return None,
    })
}

/// Run the cell until the bin is empty, a stop is requested, or a fault
/// stays unacknowledged past the stop request.
pub fn run(options: RunOptions) -> anyhow::Result<Summary> {
    let RunOptions {
        config,
        rig,
        model,
        autostart,
        report,
        stop_for_technician,
        stop,
    } = options;
    let tool = tool_of(&config);
    let state = state_dir::open(&config.service.state_dir)?;
    let (production, totals) = ProductionLog::open(&state).context("opening the production log")?;
    tracing::info!(?totals, dir = %state.display(), "production log open");

    let timeouts = arm_timeouts(&config.arm.timeouts);
    let mut arm = Arm::open(&config.arm.serial, timeouts)
        .with_context(|| format!("opening the arm at {}", config.arm.serial.display()))?;
    let ready = ArmLink::prepare(&mut arm, tool, &config.speeds, timeouts.call_budget())
        .context("preparing the arm")?;

    let (jobs_tx, jobs) = mpsc::channel::<Job>();
    let (outcomes_tx, outcomes) = mpsc::channel::<Outcome>();
    let perceiver_thread = spawn_perceiver(&config, &rig, &model, tool, report, jobs, outcomes_tx)?;

    let start = Instant::now();
    let now = || Millis(start.elapsed().as_millis() as u64);
    let mut cell = Cell::new(cell_config(&config), now());
    let mut recorder = RotatingLog::open(&state.join("events"), EVENT_LOG_LIMITS, &cell)
        .context("opening the event log")?;
    let console = match &config.console.tty {
        Some(tty) => Some(
            console_tty::spawn(
                tty.clone(),
                config.console.baud,
                config.console.pin_hash.clone(),
            )
            .context("starting the console thread")?,
        ),
        None => None,
    };
    // A console command's reply (the state it led to) waits until the
    // command has been handled.
    let mut console_command = false;
    let mut io = Io {
        arm,
        link: ArmLink::default(),
        jobs: jobs_tx,
        production,
        watchdog: Watchdog::from_env(),
        speeds: config.speeds.clone(),
        verifying: false,
        skipped: perceiver::Skipped::new(),
        ready_sent: false,
    };
    let mut summary = Summary {
        final_state: String::new(),
        needed_technician: None,
        stuck_reason: None,
        picks: 0,
        failed_grasps: 0,
        faults: 0,
        overruns: 0,
        skipped: 0,
        cycle_times: Vec::new(),
        plans: Vec::new(),
    };
    // The Magician has no tray sensor: a verified pick whose workpiece left
    // its place is taken to be in the tray. A workpiece dropped outside the
    // bin on the way is therefore not told from a placed one.
    let mut in_tray: u16 = 0;
    let mut last_in_bin = 0u16;
    let mut started = false;
    let mut stuck = None;
    let mut stopping = false;
    let mut actions = Vec::with_capacity(crate::cell::MAX_ACTIONS);
    let mut pending = vec![ready];
    if !autostart {
        // The boot homing runs on into picking; a pause asked for now
        // takes effect once homed: the cell waits, Paused, for Resume.
        pending.push(Event::Console(Command::Pause));
    }

    loop {
        for event in pending.drain(..) {
            let t = now();
            cell.handle(t, event);
            actions.clear();
            while let Some(action) = cell.poll_action() {
                actions.push(action);
            }
            recorder.record(t, &event, &actions, &cell)?;
            stuck = gave_up(&actions).or(stuck);
            io.note_skipped(&cell);
            for action in &actions {
                io.execute(action)?;
            }
        }
        if let Some((link, _)) = console.as_ref().filter(|_| console_command) {
            link.reply(vec![console::state_line(&cell)]);
            console_command = false;
        }
        // READY normally follows the first verified frame. A cell that
        // faults before that (a workpiece held at boot) is still up and
        // waiting for the technician: without READY systemd would kill and
        // restart it in a loop, never giving the technician a window.
        if cell.state() == State::Fault && !io.ready_sent {
            notify::ready("fault: acknowledge on the console")?;
            io.ready_sent = true;
        }
        if cell.state() == State::Idle && autostart && !started {
            started = true;
            pending.push(Event::Console(Command::Resume));
            continue;
        }
        if cell.state() == State::Done || cell.state() == State::Stopped {
            break;
        }
        let needs = match cell.state() {
            State::Fault => Some("fault"),
            _ if stuck.is_some() => Some("stuck"),
            _ => None,
        };
        if stop_for_technician && needs.is_some() && !stopping {
            summary.needed_technician = needs;
            summary.stuck_reason = stuck;
            stopping = true;
            pending.push(Event::Shutdown);
            continue;
        }
        if stop() && !stopping {
            stopping = true;
            pending.push(Event::Shutdown);
            continue;
        }
        if let Some(due) = cell.poll_timeout() {
            if now() >= due {
                let t = now();
                cell.handle_timeout(t);
                let mut fired = Vec::new();
                while let Some(action) = cell.poll_action() {
                    fired.push(action);
                }
                recorder.record(t, &Event::Tick, &fired, &cell)?;
                stuck = gave_up(&fired).or(stuck);
                for action in &fired {
                    io.execute(action)?;
                }
            }
        }
        if let Some(event) = io.arm.next_event(Duration::from_millis(2))? {
            tracing::debug!(?event, "arm");
            if let Some(e) = io.link.translate(&event) {
                pending.push(e);
            }
        }
        while let Ok(outcome) = outcomes.try_recv() {
            match outcome {
                Outcome::Frame { seq } => pending.push(Event::FrameArrived {
                    seq,
                    captured: now(),
                }),
                Outcome::Perceived {
                    frame_seq,
                    in_bin,
                    occupied,
                    times,
                    report,
                } => {
                    if let Some((table, faces)) = report {
                        println!("\n{table}");
                        summary.plans.push(faces);
                    }
                    if io.verifying && !occupied {
                        in_tray += 1;
                    }
                    last_in_bin = in_bin;
                    summary.cycle_times.push(times);
                    pending.push(Event::Perceived {
                        frame_seq,
                        in_bin,
                        in_tray,
                        occupied,
                    });
                }
                Outcome::Planned {
                    epoch,
                    frame_seq,
                    pick,
                } => pending.push(match pick {
                    Ok(target) => Event::PlanReady {
                        epoch,
                        frame_seq,
                        target,
                    },
                    Err(reason) => Event::NothingPickable {
                        epoch,
                        frame_seq,
                        reason,
                    },
                }),
                Outcome::Overrun(stage) => pending.push(Event::Overrun { stage }),
                Outcome::Failed(why) => tracing::warn!("perception: {why}"),
            }
        }
        if let Some((link, _)) = &console {
            if let Some(request) = link.request() {
                match request {
                    Request::Command(command) => {
                        pending.push(Event::Console(command));
                        console_command = true;
                    }
                    Request::Status => {
                        link.reply(console::status(&cell, io.production.totals(), last_in_bin))
                    }
                    Request::Log { count } => {
                        link.reply(console::log(&state.join(production_log::FILE_NAME), count))
                    }
                    Request::Config => link.reply(console::config(&config)),
                }
            }
        }
        if report && !pending.is_empty() {
            let c = cell.counts();
            if c.picks as usize != summary.picks as usize {
                summary.picks = c.picks;
                println!("progress: {} picked, {} in view", c.picks, last_in_bin);
            }
        }
    }
    recorder.flush()?;
    let c = cell.counts();
    summary.final_state = format!("{:?}", cell.state());
    summary.picks = c.picks;
    summary.failed_grasps = c.failed_grasps;
    summary.faults = c.faults;
    summary.overruns = c.overruns;
    summary.skipped = cell.skipped().len();
    drop(io);
    if perceiver_thread.join().is_err() {
        bail!("the perception thread panicked");
    }
    if let Some((link, thread)) = console {
        drop(link);
        if thread.join().is_err() {
            bail!("the console thread panicked");
        }
    }
    Ok(summary)
}

/// Why the cell gave up among these actions, if it did (it then waits,
/// Idle).
fn gave_up(actions: &[Action]) -> Option<NoPickReason> {
    actions.iter().find_map(|a| match a {
        Action::Log(Record::Stuck { reason }) => Some(*reason),
        _ => None,
    })
}

fn spawn_perceiver(
    config: &Config,
    rig: &StereoRig,
    model: &Path,
    tool: ToolKind,
    report: bool,
    jobs: mpsc::Receiver<Job>,
    out: mpsc::Sender<Outcome>,
) -> anyhow::Result<std::thread::JoinHandle<()>> {
    let subscriber = crate::camera::subscriber::StereoSubscriber::new(&config.ipc.service)?;
    let perception = Perception::new(rig, PerceptionSettings::from_config(config, rig), model)?;
    let geometry = PickGeometry::new(config, rig, tool);
    let perceiver = Perceiver {
        subscriber,
        perception,
        geometry,
        frame_timeout: Duration::from_millis(u64::from(config.cell.timeouts.frame_ms)),
        budget: Duration::from_millis(perception_budget_ms(config)),
        report,
    };
    Ok(std::thread::Builder::new()
        .name("perception".into())
        .spawn(move || perceiver.serve(jobs, out))?)
}

/// Where the cell's actions go.
struct Io {
    arm: Arm,
    link: ArmLink,
    jobs: mpsc::Sender<Job>,
    production: ProductionLog,
    watchdog: Watchdog,
    speeds: config::Speeds,
    /// The last Perceive verifies a pick.
    verifying: bool,
    /// The cell's skipped workpieces, as of the last event.
    skipped: perceiver::Skipped,
    ready_sent: bool,
}

impl Io {
    fn note_skipped(&mut self, cell: &Cell) {
        if cell.skipped().len() != self.skipped.len() {
            let mm = |um: i32| um as f32 / 1000.0;
            self.skipped = cell
                .skipped()
                .iter()
                .map(|t| [mm(t.pose.x_um), mm(t.pose.y_um)])
                .collect();
        }
    }

    fn execute(&mut self, action: &Action) -> anyhow::Result<()> {
        let perception_gone = |_| anyhow::anyhow!("the perception thread stopped");
        match *action {
            Action::Home { id } => self.link.home(&mut self.arm, id)?,
            Action::MoveTo { id, pose, mode } => {
                self.link
                    .move_to(&mut self.arm, id, pose, mode, &self.speeds)?
            }
            Action::Tool { id, tool, on } => self.link.tool(&mut self.arm, id, tool, on)?,
            Action::SafeStop => {
                tracing::warn!("safe stop");
                self.arm.safe_stop()?
            }
            Action::RequestFrame => self.jobs.send(Job::Capture).map_err(perception_gone)?,
            Action::Perceive { frame_seq, check } => {
                self.verifying = check.is_some();
                self.jobs
                    .send(Job::Perceive { frame_seq, check })
                    .map_err(perception_gone)?
            }
            Action::Plan { frame_seq, epoch } => {
                let skipped = self.skipped.clone();
                self.jobs
                    .send(Job::Plan {
                        frame_seq,
                        epoch,
                        skipped,
                    })
                    .map_err(perception_gone)?
            }
            Action::Log(record) => {
                tracing::info!(?record, "cell");
                if let Some(r) = production_record(&record) {
                    self.production
                        .append(r)
                        .context("committing to the production log")?;
                }
            }
            Action::Notify(Notify::Ready) => {
                notify::ready("picking")?;
                self.ready_sent = true;
            }
            Action::Notify(Notify::Watchdog) => {
                self.watchdog.healthy(Instant::now())?;
            }
            Action::Notify(Notify::Stopping) => notify::stopping("safe stop")?,
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CELL_KEYS: &str = r#"
[arm.timeouts]
read_ms = 300
read_retries = 2
write_ms = 500
home_ms = 40000
motion_margin_ms = 1500
poll_ms = 150
reconnect_ms = 700
motion_factor = 1.5
alarm_poll_ms = 250

[workpiece]
position_tolerance_mm = 2.0

[place]
x_mm = 200.0
y_mm = -120.0
z_mm = -30.0
r_deg = 5.0

[park]
x_mm = 160.0
y_mm = 140.0
z_mm = 50.0
r_deg = -10.0

[cell]
max_grasp_attempts = 4
max_nothing_pickable = 6
max_overruns = 7
tool_settle_ms = 450
approach_clearance_mm = 12.5
watchdog_ms = 800

[cell.timeouts]
boot_ms = 11000
motion_ms = 9000
tool_ms = 1500
frame_ms = 2500
perceive_ms = 60000
plan_ms = 3000
"#;

    fn parse(text: &str) -> Config {
        Config::parse(text, Path::new("cell.toml")).unwrap()
    }

    #[test]
    fn every_cell_tunable_comes_from_the_configuration() {
        let pose = |x_um, y_um, z_um, r_mdeg| Pose {
            x_um,
            y_um,
            z_um,
            r_mdeg,
        };
        let expected = CellConfig {
            timeouts: Timeouts {
                boot_ms: 11_000,
                home_ms: 40_000,
                motion_ms: 9_000,
                tool_ms: 1_500,
                frame_ms: 2_500,
                perceive_ms: 60_000,
                plan_ms: 3_000,
            },
            max_grasp_attempts: 4,
            max_nothing_pickable: 6,
            max_overruns: 7,
            watchdog_ms: 800,
            tool_settle_ms: 450,
            approach_clearance_um: 12_500,
            same_workpiece_um: 2_000,
            tray: pose(200_000, -120_000, -30_000, 5_000),
            park: pose(160_000, 140_000, 50_000, -10_000),
        };
        assert_eq!(cell_config(&parse(CELL_KEYS)), expected);
        // The shipped defaults are the state machine's own.
        assert_eq!(
            cell_config(&parse("")).timeouts,
            CellConfig::default().timeouts
        );
    }

    #[test]
    fn perception_may_take_twice_its_budget_before_the_cell_faults() {
        let config = parse("[cell.timeouts]\nperceive_ms = 100\n[budgets]\nstereo_ms = 5000\nsegment_ms = 5000\ncycle_ms = 12000\n");
        let budget = 30 + 5_000 + 5_000 + 20 + 50;
        assert_eq!(cell_config(&config).timeouts.perceive_ms, 2 * budget);
    }

    #[test]
    fn every_driver_timeout_comes_from_the_configuration() {
        let ms = Duration::from_millis;
        let expected = ArmTimeouts {
            reply: ms(300),
            write_reply: ms(500),
            attempts: 3,
            motion_factor: 1.5,
            motion_margin: ms(1_500),
            home: ms(40_000),
            index_poll: ms(150),
            alarm_poll: ms(250),
            reconnect: ms(700),
        };
        let timeouts = arm_timeouts(&parse(CELL_KEYS).arm.timeouts);
        assert_eq!(timeouts, expected);
        assert_eq!(timeouts.call_budget(), ms(2_000));
    }
}
