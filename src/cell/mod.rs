//! The cell controller's deterministic core.
//!
//! `Cell` is a sans-I/O state machine in the shape of quinn-proto's
//! `Connection`: the I/O loop feeds it `handle(now, event)` (and
//! `handle_timeout(now)` when `poll_timeout` is due) and drains
//! `poll_action`. It reads no clock, touches no device and allocates
//! nothing, so the same inputs always give the same outputs and a recorded
//! run replays bit for bit (see `crate::replay`). The transitions are
//! tabulated in notes/cell.md.
//!
//! Plan validity: every world change (a pick starting, homing, a pause, a
//! fault, maintenance) bumps `epoch` and forgets the current frame. A plan
//! is accepted only in state Plan, for the frame the cell asked about, with
//! the epoch it asked with; anything else is stale and dropped.
//!
//! Fail safe: any fault (alarm, lost link, failed command, missed deadline,
//! operator stop) safe-stops the arm and enters Fault. The end effector is
//! never switched off on the way: a held workpiece stays held until the
//! technician's Ack and a Resume take it to the tray.

mod action;
mod config;
mod event;
mod state;

pub use action::{Action, MotionMode, Notify, Record};
pub use config::{CellConfig, Timeouts};
pub use event::{Command, Event, Millis, NoPickReason, PickTarget, Pose, Stage, ToolKind};
pub use state::{FaultCause, State};

use heapless::{Deque, Vec};
use serde::{Deserialize, Serialize};

/// Most actions one event can produce; the caller drains them all after
/// every `handle`.
pub const MAX_ACTIONS: usize = 8;
/// Workpieces the cell can give up on before it faults.
pub const MAX_SKIPPED: usize = 32;

/// Counters for the status line and the production log.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counts {
    pub picks: u32,
    pub failed_grasps: u32,
    pub faults: u32,
    pub overruns: u32,
}

/// The pick in progress, from the accepted plan to its verification.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
struct Pick {
    target: PickTarget,
    attempt: u8,
    /// Counts of the frame the plan came from, the baseline of Verify.
    in_bin: u16,
    in_tray: u16,
    /// The end effector was switched on: the pick must be verified even if
    /// a fault interrupts it.
    grasped: bool,
}

/// The last failed grasp, to count attempts on the same workpiece.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
struct Retry {
    pose: Pose,
    attempts: u8,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Cell {
    config: CellConfig,
    state: State,
    fault: Option<FaultCause>,
    epoch: u32,
    last_id: u32,
    /// The arm command the current state waits for.
    pending: Option<u32>,
    /// When the current state faults for lack of an answer.
    deadline: Option<Millis>,
    /// When the end effector has settled (Grasp, Release).
    settle: Option<Millis>,
    watchdog: Millis,
    /// Frames captured before this instant are stale.
    requested_at: Millis,
    last_frame: Option<u64>,
    /// The frame of this epoch that perception and planning work on.
    frame: Option<u64>,
    /// Counts of the last perceived frame.
    in_bin: u16,
    in_tray: u16,
    pick: Option<Pick>,
    retry: Option<Retry>,
    held: Option<ToolKind>,
    link_up: bool,
    ready_sent: bool,
    pause_pending: bool,
    run_after_home: bool,
    nothing_streak: u8,
    overrun_streak: u16,
    counts: Counts,
    skipped: Vec<PickTarget, MAX_SKIPPED>,
    /// Drained by the caller after every event, so never part of a snapshot.
    #[serde(skip)]
    out: Deque<Action, MAX_ACTIONS>,
}

impl Cell {
    pub fn new(config: CellConfig, now: Millis) -> Cell {
        Cell {
            state: State::Boot,
            fault: None,
            epoch: 0,
            last_id: 0,
            pending: None,
            deadline: Some(now.after(config.timeouts.boot_ms)),
            settle: None,
            watchdog: now.after(config.watchdog_ms),
            requested_at: now,
            last_frame: None,
            frame: None,
            in_bin: 0,
            in_tray: 0,
            pick: None,
            retry: None,
            held: None,
            link_up: false,
            ready_sent: false,
            pause_pending: false,
            run_after_home: false,
            nothing_streak: 0,
            overrun_streak: 0,
            counts: Counts::default(),
            skipped: Vec::new(),
            out: Deque::new(),
            config,
        }
    }

    pub fn state(&self) -> State {
        self.state
    }

    pub fn fault(&self) -> Option<FaultCause> {
        self.fault
    }

    pub fn epoch(&self) -> u32 {
        self.epoch
    }

    pub fn counts(&self) -> Counts {
        self.counts
    }

    /// Workpieces given up on; the planner must not choose them again.
    pub fn skipped(&self) -> &[PickTarget] {
        &self.skipped
    }

    /// A pause was asked for during a pick or a homing; it takes effect at
    /// the next safe point.
    pub fn pause_pending(&self) -> bool {
        self.pause_pending
    }

    /// The end effector the cell believes is holding a workpiece.
    pub fn holding(&self) -> Option<ToolKind> {
        self.held
    }

    pub fn config(&self) -> &CellConfig {
        &self.config
    }

    pub fn poll_action(&mut self) -> Option<Action> {
        self.out.pop_front()
    }

    /// The next instant `handle_timeout` must be called.
    pub fn poll_timeout(&self) -> Option<Millis> {
        let watchdog = (self.state != State::Stopped).then_some(self.watchdog);
        [self.deadline, self.settle, watchdog]
            .into_iter()
            .flatten()
            .min()
    }

    pub fn handle_timeout(&mut self, now: Millis) {
        self.handle(now, Event::Tick);
    }

    pub fn handle(&mut self, now: Millis, event: Event) {
        match event {
            Event::Tick => self.tick(now),
            Event::ArmReady { holding } => self.arm_ready(now, holding),
            Event::CommandDone { id } => {
                if self.pending == Some(id) {
                    self.pending = None;
                    self.deadline = None;
                    self.command_done(now);
                }
            }
            Event::CommandFailed { id } => self.fail(FaultCause::CommandFailed { id }),
            Event::Alarm { code } => self.fail(FaultCause::Alarm { code }),
            Event::LinkLost => {
                self.link_up = false;
                self.fail(FaultCause::LinkLost);
            }
            Event::FrameArrived { seq, captured } => self.frame_arrived(now, seq, captured),
            Event::Perceived {
                frame_seq,
                in_bin,
                in_tray,
                occupied,
            } => self.perceived(now, frame_seq, in_bin, in_tray, occupied),
            Event::PlanReady {
                epoch,
                frame_seq,
                target,
            } => {
                if self.plan_is_current(epoch, frame_seq) {
                    self.start_pick(now, target);
                }
            }
            Event::NothingPickable {
                epoch,
                frame_seq,
                reason,
            } => {
                if self.plan_is_current(epoch, frame_seq) {
                    self.nothing_pickable(now, reason);
                }
            }
            Event::Overrun { stage } => {
                self.counts.overruns += 1;
                self.overrun_streak += 1;
                if self.overrun_streak > self.config.max_overruns {
                    self.overrun_streak = 0;
                    self.fail(FaultCause::Overruns { stage });
                }
            }
            Event::Console(command) => self.console(now, command),
            Event::Shutdown => {
                if self.state != State::Stopped {
                    self.emit(Action::SafeStop);
                    self.emit(Action::Notify(Notify::Stopping));
                    self.forget_motion();
                    self.state = State::Stopped;
                }
            }
        }
    }

    fn emit(&mut self, action: Action) {
        self.out
            .push_back(action)
            .expect("cell output queue full: drain poll_action after every handle");
    }

    /// The world may have changed: plans and frames from before are stale.
    fn world_changed(&mut self) {
        self.epoch = self.epoch.wrapping_add(1);
        self.frame = None;
    }

    /// Drop every wait of the current state (after a safe stop).
    fn forget_motion(&mut self) {
        self.world_changed();
        self.pending = None;
        self.deadline = None;
        self.settle = None;
        self.pause_pending = false;
    }

    fn enter(&mut self, now: Millis, state: State) {
        let t = &self.config.timeouts;
        let timeout = match state {
            State::Boot => Some(t.boot_ms),
            State::Homing => Some(t.home_ms),
            State::Capture | State::Verify => Some(t.frame_ms),
            State::Perceive => Some(t.perceive_ms),
            State::Plan => Some(t.plan_ms),
            State::Approach | State::Descend | State::Lift | State::Place | State::Park => {
                Some(t.motion_ms)
            }
            State::Grasp | State::Release => Some(t.tool_ms),
            State::Idle
            | State::Paused
            | State::Fault
            | State::Maintenance
            | State::Done
            | State::Stopped => None,
        };
        self.state = state;
        self.deadline = timeout.map(|ms| now.after(ms));
    }

    fn fail(&mut self, cause: FaultCause) {
        self.emit(Action::SafeStop);
        self.emit(Action::Log(Record::Fault {
            cause,
            state: self.state,
        }));
        self.counts.faults += 1;
        self.forget_motion();
        if self.pick.is_some_and(|p| !p.grasped) {
            self.pick = None;
        }
        if self.state != State::Stopped {
            self.state = State::Fault;
            self.fault = Some(cause);
        }
    }

    fn tick(&mut self, now: Millis) {
        if self.state != State::Stopped && now >= self.watchdog {
            self.emit(Action::Notify(Notify::Watchdog));
            self.watchdog = now.after(self.config.watchdog_ms);
        }
        if self.settle.is_some_and(|at| now >= at) {
            self.settle = None;
            self.settled(now);
        }
        if self.deadline.is_some_and(|at| now >= at) {
            self.fail(FaultCause::Timeout { state: self.state });
        }
    }

    fn arm_ready(&mut self, now: Millis, holding: Option<ToolKind>) {
        self.link_up = true;
        match self.state {
            State::Boot if holding.is_some() => {
                self.held = holding;
                self.fail(FaultCause::HeldAtBoot);
            }
            State::Boot => self.home(now, true),
            // Reconnected while faulted: the arm's word on the end effector
            // is the truth now.
            State::Fault => self.held = holding,
            _ => {}
        }
    }

    fn next_id(&mut self) -> u32 {
        self.last_id = self.last_id.wrapping_add(1);
        self.last_id
    }

    fn home(&mut self, now: Millis, run: bool) {
        self.world_changed();
        self.run_after_home = run;
        let id = self.next_id();
        self.pending = Some(id);
        self.emit(Action::Home { id });
        self.enter(now, State::Homing);
    }

    fn move_to(&mut self, now: Millis, state: State, pose: Pose, mode: MotionMode) {
        let id = self.next_id();
        self.pending = Some(id);
        self.emit(Action::MoveTo { id, pose, mode });
        self.enter(now, state);
    }

    fn switch_tool(&mut self, now: Millis, state: State, tool: ToolKind, on: bool) {
        let id = self.next_id();
        self.pending = Some(id);
        self.emit(Action::Tool { id, tool, on });
        self.enter(now, state);
    }

    fn above(&self, pose: Pose) -> Pose {
        Pose {
            z_um: pose.z_um.saturating_add(self.config.approach_clearance_um),
            ..pose
        }
    }

    fn command_done(&mut self, now: Millis) {
        match self.state {
            State::Homing if self.run_after_home => self.safe_point(now),
            State::Homing => self.enter(now, State::Idle),
            State::Approach => {
                if let Some(pick) = self.pick {
                    self.move_to(now, State::Descend, pick.target.pose, MotionMode::Linear);
                }
            }
            State::Descend => {
                if let Some(pick) = &mut self.pick {
                    pick.grasped = true;
                    let tool = pick.target.tool;
                    self.held = Some(tool);
                    self.switch_tool(now, State::Grasp, tool, true);
                }
            }
            State::Grasp => self.settle = Some(now.after(self.config.tool_settle_ms)),
            State::Release => {
                self.held = None;
                self.settle = Some(now.after(self.config.tool_settle_ms));
            }
            State::Lift => self.move_to(now, State::Place, self.config.tray, MotionMode::Jump),
            State::Place => match self.held {
                Some(tool) => self.switch_tool(now, State::Release, tool, false),
                None => self.move_to(now, State::Park, self.config.park, MotionMode::Jump),
            },
            State::Park => self.safe_point(now),
            _ => {}
        }
    }

    fn settled(&mut self, now: Millis) {
        match (self.state, self.pick) {
            (State::Grasp, Some(pick)) => {
                let pose = self.above(pick.target.pose);
                self.move_to(now, State::Lift, pose, MotionMode::Linear);
            }
            (State::Release, _) => {
                self.move_to(now, State::Park, self.config.park, MotionMode::Jump)
            }
            _ => {}
        }
    }

    /// The arm is parked or homed, nothing in flight: take a deferred pause
    /// here, else finish what is unfinished (a held workpiece, an unverified
    /// pick) before the next cycle.
    fn safe_point(&mut self, now: Millis) {
        if self.pause_pending {
            self.pause_pending = false;
            self.world_changed();
            self.enter(now, State::Paused);
        } else if self.held.is_some() {
            self.move_to(now, State::Place, self.config.tray, MotionMode::Jump);
        } else if self.pick.is_some() {
            self.request_frame(now, State::Verify);
        } else {
            self.request_frame(now, State::Capture);
        }
    }

    fn request_frame(&mut self, now: Millis, state: State) {
        self.requested_at = now;
        self.emit(Action::RequestFrame);
        self.enter(now, state);
    }

    fn frame_arrived(&mut self, now: Millis, seq: u64, captured: Millis) {
        let waiting =
            self.state == State::Capture || (self.state == State::Verify && self.frame.is_none());
        let fresh = captured >= self.requested_at && self.last_frame.is_none_or(|last| seq > last);
        if !waiting || !fresh {
            return;
        }
        self.last_frame = Some(seq);
        self.frame = Some(seq);
        if !self.ready_sent {
            self.ready_sent = true;
            self.emit(Action::Notify(Notify::Ready));
        }
        let check = match self.state {
            State::Verify => self.pick.map(|p| p.target),
            _ => None,
        };
        self.emit(Action::Perceive {
            frame_seq: seq,
            check,
        });
        if self.state == State::Capture {
            self.enter(now, State::Perceive);
        } else {
            self.deadline = Some(now.after(self.config.timeouts.perceive_ms));
        }
    }

    fn perceived(
        &mut self,
        now: Millis,
        frame_seq: u64,
        in_bin: u16,
        in_tray: u16,
        occupied: bool,
    ) {
        let waiting =
            self.state == State::Perceive || (self.state == State::Verify && self.frame.is_some());
        if !waiting || self.frame != Some(frame_seq) {
            return;
        }
        if self.state == State::Verify {
            if let Some(pick) = self.pick.take() {
                if !self.judge(pick, in_bin, in_tray, occupied) {
                    return;
                }
            }
        }
        self.in_bin = in_bin;
        self.in_tray = in_tray;
        if in_bin == 0 {
            self.emit(Action::Log(Record::BinEmpty {
                picks: self.counts.picks,
                skipped: self.skipped.len() as u16,
            }));
            self.enter(now, State::Done);
        } else {
            self.emit(Action::Plan {
                frame_seq,
                epoch: self.epoch,
            });
            self.enter(now, State::Plan);
        }
    }

    /// Verify a pick against the next frame. Returns false when the result
    /// is a fault.
    ///
    /// | left its place | tray count up | verdict                          |
    /// |----------------|---------------|----------------------------------|
    /// | any            | yes           | PickDone                         |
    /// | no             | no            | failed grasp                     |
    /// | yes, bin same  | no            | failed grasp (nudged in the bin) |
    /// | yes, bin fewer | no            | Fault: WorkpieceLost             |
    fn judge(&mut self, pick: Pick, in_bin: u16, in_tray: u16, occupied: bool) -> bool {
        let target = pick.target;
        if in_tray > pick.in_tray {
            self.counts.picks += 1;
            self.overrun_streak = 0;
            self.retry = None;
            self.emit(Action::Log(Record::PickDone {
                target,
                attempt: pick.attempt,
                picks: self.counts.picks,
            }));
            return true;
        }
        if !occupied && in_bin < pick.in_bin {
            self.fail(FaultCause::WorkpieceLost);
            return false;
        }
        self.counts.failed_grasps += 1;
        if pick.attempt < self.config.max_grasp_attempts {
            self.retry = Some(Retry {
                pose: target.pose,
                attempts: pick.attempt,
            });
            self.emit(Action::Log(Record::FailedGrasp {
                target,
                attempt: pick.attempt,
            }));
            return true;
        }
        self.retry = None;
        if self.skipped.push(target).is_err() {
            self.fail(FaultCause::TooManySkipped);
            return false;
        }
        self.emit(Action::Log(Record::Skipped {
            target,
            attempts: pick.attempt,
        }));
        true
    }

    fn plan_is_current(&self, epoch: u32, frame_seq: u64) -> bool {
        self.state == State::Plan && epoch == self.epoch && self.frame == Some(frame_seq)
    }

    fn start_pick(&mut self, now: Millis, target: PickTarget) {
        self.nothing_streak = 0;
        let near = |a: Pose, b: Pose| {
            let d = self.config.same_workpiece_um;
            (a.x_um - b.x_um).abs() <= d && (a.y_um - b.y_um).abs() <= d
        };
        let attempt = match self.retry {
            Some(r) if near(r.pose, target.pose) => r.attempts.saturating_add(1),
            _ => 1,
        };
        self.pick = Some(Pick {
            target,
            attempt,
            in_bin: self.in_bin,
            in_tray: self.in_tray,
            grasped: false,
        });
        // The plan is consumed: from here on the bin changes.
        self.world_changed();
        let pose = self.above(target.pose);
        self.move_to(now, State::Approach, pose, MotionMode::Jump);
    }

    fn nothing_pickable(&mut self, now: Millis, reason: NoPickReason) {
        self.nothing_streak += 1;
        if self.nothing_streak >= self.config.max_nothing_pickable {
            self.nothing_streak = 0;
            self.emit(Action::Log(Record::Stuck { reason }));
            self.world_changed();
            self.enter(now, State::Idle);
        } else {
            self.request_frame(now, State::Capture);
        }
    }

    fn console(&mut self, now: Millis, command: Command) {
        use State::*;
        match (command, self.state) {
            (Command::Pause, Capture | Perceive | Plan | Verify) => {
                self.world_changed();
                self.enter(now, Paused);
            }
            (Command::Pause, Homing) if self.run_after_home => self.pause_pending = true,
            (Command::Pause, Approach | Descend | Grasp | Lift | Place | Release | Park) => {
                self.pause_pending = true
            }
            (Command::Resume, Paused) if self.pick.is_some() => self.request_frame(now, Verify),
            (Command::Resume, Paused) => self.request_frame(now, Capture),
            (Command::Resume, Idle | Done) => self.home(now, true),
            (Command::Resume, _) => self.pause_pending = false,
            // Ack needs the arm connected, else the next move would fail.
            (Command::Ack, Fault) if self.link_up => {
                self.fault = None;
                self.enter(now, Idle);
            }
            (Command::Stop, _) => self.fail(FaultCause::OperatorStop),
            (Command::EnterMaintenance, Idle | Paused | Done) => {
                self.world_changed();
                self.enter(now, Maintenance);
            }
            (Command::ExitMaintenance, Maintenance) => self.enter(now, Idle),
            (Command::Home, Idle | Paused | Done) => self.home(now, false),
            _ => {}
        }
    }
}
