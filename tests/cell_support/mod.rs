//! A scripted stand-in for the I/O loop around `Cell`: it plays the arm,
//! the camera and perception, and drives the cell into any state.
#![allow(dead_code)] // each test file uses a different part

use pickcell::cell::{
    Action, Cell, CellConfig, Command, Event, Millis, PickTarget, Pose, State, ToolKind,
};
use pickcell::replay::RotatingLog;

pub const TARGET: PickTarget = PickTarget {
    workpiece: 4,
    pose: Pose {
        x_um: 200_000,
        y_um: 10_000,
        z_um: 5_000,
        r_mdeg: 30_000,
    },
    tool: ToolKind::Suction,
};

pub struct Sim {
    pub cell: Cell,
    pub now: Millis,
    /// Every step: time, event, actions.
    pub steps: Vec<(Millis, Event, Vec<Action>)>,
    /// The arm command the cell sent last.
    pub last_cmd: Option<u32>,
    /// The last `Action::Plan` request: (frame_seq, epoch).
    pub plan_req: Option<(u64, u32)>,
    pub next_frame: u64,
    /// Counts the scripted perception reports.
    pub in_bin: u16,
    pub in_tray: u16,
    /// Where every step is recorded, as the controller does.
    pub log: Option<RotatingLog>,
}

impl Sim {
    pub fn new() -> Sim {
        Sim::with_config(CellConfig::default())
    }

    pub fn with_config(config: CellConfig) -> Sim {
        Sim {
            cell: Cell::new(config, Millis(0)),
            now: Millis(0),
            steps: Vec::new(),
            last_cmd: None,
            plan_req: None,
            next_frame: 1,
            in_bin: 5,
            in_tray: 0,
            log: None,
        }
    }

    pub fn state(&self) -> State {
        self.cell.state()
    }

    pub fn send(&mut self, event: Event) -> Vec<Action> {
        self.cell.handle(self.now, event);
        let actions: Vec<Action> = std::iter::from_fn(|| self.cell.poll_action()).collect();
        for action in &actions {
            match *action {
                Action::Home { id } | Action::MoveTo { id, .. } | Action::Tool { id, .. } => {
                    self.last_cmd = Some(id)
                }
                Action::Plan { frame_seq, epoch } => self.plan_req = Some((frame_seq, epoch)),
                _ => {}
            }
        }
        if let Some(log) = &mut self.log {
            log.record(self.now, &event, &actions, &self.cell)
                .expect("recording a step");
        }
        self.steps.push((self.now, event, actions.clone()));
        actions
    }

    pub fn advance(&mut self, ms: u64) -> Vec<Action> {
        self.now = self.now.after(ms);
        self.send(Event::Tick)
    }

    pub fn console(&mut self, command: Command) -> Vec<Action> {
        self.send(Event::Console(command))
    }

    /// The arm finishes the last command.
    pub fn complete(&mut self) -> Vec<Action> {
        let id = self.last_cmd.expect("no arm command sent");
        self.send(Event::CommandDone { id })
    }

    pub fn settle(&mut self) -> Vec<Action> {
        self.advance(self.cell.config().tool_settle_ms)
    }

    pub fn frame(&mut self) -> Vec<Action> {
        let seq = self.next_frame;
        self.next_frame += 1;
        self.send(Event::FrameArrived {
            seq,
            captured: self.now,
        })
    }

    pub fn last_frame(&self) -> u64 {
        self.next_frame - 1
    }

    pub fn perceived(&mut self, occupied: bool) -> Vec<Action> {
        self.send(Event::Perceived {
            frame_seq: self.last_frame(),
            in_bin: self.in_bin,
            in_tray: self.in_tray,
            occupied,
        })
    }

    pub fn plan(&mut self, target: PickTarget) -> Vec<Action> {
        let (frame_seq, epoch) = self.plan_req.expect("no plan requested");
        self.send(Event::PlanReady {
            epoch,
            frame_seq,
            target,
        })
    }

    pub fn boot(&mut self) {
        self.send(Event::ArmReady { holding: None });
        self.complete();
        assert_eq!(self.state(), State::Capture);
    }

    /// From Capture to Plan.
    pub fn capture_and_perceive(&mut self) {
        self.frame();
        self.perceived(false);
        assert_eq!(self.state(), State::Plan);
    }

    /// From Plan through a whole pick to Verify waiting for its frame.
    pub fn pick(&mut self, target: PickTarget) {
        self.plan(target); // Approach
        self.complete(); // Descend
        self.complete(); // Grasp
        self.complete();
        self.settle(); // Lift
        self.complete(); // Place
        self.complete(); // Release
        self.complete();
        self.settle(); // Park
        self.complete(); // Verify
        assert_eq!(self.state(), State::Verify);
    }

    /// Verify: the scripted world either moved the workpiece to the tray or
    /// left it where it was.
    pub fn verify(&mut self, success: bool) -> Vec<Action> {
        if success {
            self.in_bin -= 1;
            self.in_tray += 1;
        }
        self.frame();
        self.perceived(!success)
    }

    /// A sim whose cell is in `state`, reached by ordinary events.
    pub fn in_state(state: State) -> Sim {
        let mut sim = Sim::new();
        let path = [
            State::Homing,
            State::Capture,
            State::Perceive,
            State::Plan,
            State::Approach,
            State::Descend,
            State::Grasp,
            State::Lift,
            State::Place,
            State::Release,
            State::Park,
            State::Verify,
        ];
        match state {
            State::Boot => {}
            State::Paused => {
                sim.boot();
                sim.console(Command::Pause);
            }
            State::Idle => {
                sim.boot();
                sim.console(Command::Pause);
                sim.console(Command::Home);
                sim.complete();
            }
            State::Maintenance => {
                let mut idle = Sim::in_state(State::Idle);
                idle.console(Command::EnterMaintenance);
                sim = idle;
            }
            State::Fault => {
                sim.boot();
                sim.send(Event::Alarm { code: 1 });
            }
            State::Done => {
                sim.boot();
                sim.in_bin = 0;
                sim.frame();
                sim.perceived(false);
            }
            State::Stopped => {
                sim.boot();
                sim.send(Event::Shutdown);
            }
            _ => {
                let steps = path
                    .iter()
                    .position(|s| *s == state)
                    .expect("on the pick path");
                sim.step_along(steps + 1);
            }
        }
        assert_eq!(sim.state(), state);
        sim
    }

    /// Take `n` steps of the happy path from Boot.
    fn step_along(&mut self, n: usize) {
        let mut steps: Vec<fn(&mut Sim)> = vec![
            |s| drop(s.send(Event::ArmReady { holding: None })),
            |s| drop(s.complete()),
            |s| drop(s.frame()),
            |s| drop(s.perceived(false)),
            |s| drop(s.plan(TARGET)),
            |s| drop(s.complete()),
            |s| drop(s.complete()),
            |s| {
                s.complete();
                s.settle();
            },
            |s| drop(s.complete()),
            |s| drop(s.complete()),
            |s| {
                s.complete();
                s.settle();
            },
            |s| drop(s.complete()),
        ];
        steps.truncate(n);
        for step in steps {
            step(self);
        }
    }
}

pub fn has(actions: &[Action], wanted: impl Fn(&Action) -> bool) -> bool {
    actions.iter().any(wanted)
}

pub fn releases(actions: &[Action]) -> bool {
    has(actions, |a| matches!(a, Action::Tool { on: false, .. }))
}
