//! Properties of the cell state machine over arbitrary event sequences.
//!
//! The generator mostly answers what the cell asked for (the last command
//! id, the last plan request, fresh frames), so that random runs reach deep
//! into picks, and otherwise sends stale or random answers.
use pickcell::cell::{
    Action, Cell, CellConfig, Command, Event, Millis, NoPickReason, PickTarget, Pose, Stage, State,
    ToolKind,
};
use proptest::prelude::*;
use proptest::strategy::ValueTree;

#[derive(Clone, Debug)]
enum Input {
    /// Whatever the cell waits for, with random content.
    Answer {
        in_bin: u8,
        in_tray: u8,
        occupied: bool,
        x: i16,
        flip: bool,
    },
    Tick,
    ArmReady {
        holding: bool,
    },
    Done {
        echo: bool,
        id: u8,
    },
    Failed,
    Alarm,
    LinkLost,
    Frame {
        fresh: bool,
        seq: u8,
        age: u8,
    },
    Perceived {
        echo: bool,
        seq: u8,
        in_bin: u8,
        in_tray: u8,
        occupied: bool,
    },
    Plan {
        echo_epoch: bool,
        echo_frame: bool,
        epoch: u8,
        seq: u8,
        x: i16,
    },
    Nothing {
        echo: bool,
    },
    Overrun,
    Console(u8),
    Shutdown,
}

fn input() -> impl Strategy<Value = Input> {
    prop_oneof![
        150 => (0..6u8, 0..6u8, any::<bool>(), any::<i16>(), any::<bool>()).prop_map(
            |(in_bin, in_tray, occupied, x, flip)| Input::Answer { in_bin, in_tray, occupied, x, flip }
        ),
        6 => Just(Input::Tick),
        1 => any::<bool>().prop_map(|holding| Input::ArmReady { holding }),
        12 => (prop::bool::weighted(0.9), any::<u8>()).prop_map(|(echo, id)| Input::Done { echo, id }),
        1 => Just(Input::Failed),
        1 => Just(Input::Alarm),
        1 => Just(Input::LinkLost),
        6 => (prop::bool::weighted(0.8), 0..8u8, 0..50u8)
            .prop_map(|(fresh, seq, age)| Input::Frame { fresh, seq, age }),
        6 => (prop::bool::weighted(0.8), 0..8u8, 0..4u8, 0..4u8, any::<bool>())
            .prop_map(|(echo, seq, in_bin, in_tray, occupied)| Input::Perceived { echo, seq, in_bin, in_tray, occupied }),
        6 => (prop::bool::weighted(0.7), prop::bool::weighted(0.7), 0..8u8, 0..8u8, any::<i16>())
            .prop_map(|(echo_epoch, echo_frame, epoch, seq, x)| Input::Plan { echo_epoch, echo_frame, epoch, seq, x }),
        1 => any::<bool>().prop_map(|echo| Input::Nothing { echo }),
        1 => Just(Input::Overrun),
        3 => (0..7u8).prop_map(Input::Console),
        // Rare: it ends the run.
        1 => Just(Input::Shutdown),
    ]
}

/// The harness: plays the world and remembers what the cell asked for.
struct World {
    cell: Cell,
    now: Millis,
    last_cmd: u32,
    plan_req: (u64, u32),
    perceive_req: u64,
    awaiting_perception: bool,
    /// The last arm command was answered already.
    answered: bool,
    next_frame: u64,
}

fn target(x: i16) -> PickTarget {
    PickTarget {
        workpiece: x as u16,
        pose: Pose {
            x_um: x as i32 * 10,
            y_um: 1000,
            z_um: 2000,
            r_mdeg: 0,
        },
        tool: ToolKind::Suction,
    }
}

impl World {
    fn event(&mut self, input: &Input) -> Event {
        match *input {
            Input::Answer {
                in_bin,
                in_tray,
                occupied,
                x,
                flip,
            } => self.answer(in_bin, in_tray, occupied, x, flip),
            Input::Tick => Event::Tick,
            Input::ArmReady { holding } => Event::ArmReady {
                holding: holding.then_some(ToolKind::Suction),
            },
            Input::Done { echo, id } => Event::CommandDone {
                id: if echo { self.last_cmd } else { id as u32 },
            },
            Input::Failed => Event::CommandFailed { id: self.last_cmd },
            Input::Alarm => Event::Alarm { code: 3 },
            Input::LinkLost => Event::LinkLost,
            Input::Frame { fresh, seq, age } => {
                let seq = if fresh {
                    self.next_frame += 1;
                    self.next_frame
                } else {
                    seq as u64
                };
                Event::FrameArrived {
                    seq,
                    captured: Millis(self.now.0.saturating_sub(age as u64 * (!fresh) as u64)),
                }
            }
            Input::Perceived {
                echo,
                seq,
                in_bin,
                in_tray,
                occupied,
            } => {
                let frame_seq = if echo { self.perceive_req } else { seq as u64 };
                self.perceived(frame_seq, in_bin, in_tray, occupied)
            }
            Input::Plan {
                echo_epoch,
                echo_frame,
                epoch,
                seq,
                x,
            } => Event::PlanReady {
                epoch: if echo_epoch {
                    self.plan_req.1
                } else {
                    epoch as u32
                },
                frame_seq: if echo_frame {
                    self.plan_req.0
                } else {
                    seq as u64
                },
                target: target(x),
            },
            Input::Nothing { echo } => Event::NothingPickable {
                epoch: self.plan_req.1.wrapping_add(!echo as u32),
                frame_seq: self.plan_req.0,
                reason: NoPickReason::Blocked,
            },
            Input::Overrun => Event::Overrun {
                stage: Stage::Perceive,
            },
            Input::Console(i) => Event::Console(
                [
                    Command::Pause,
                    Command::Resume,
                    Command::Ack,
                    Command::Stop,
                    Command::EnterMaintenance,
                    Command::ExitMaintenance,
                    Command::Home,
                ][i as usize],
            ),
            Input::Shutdown => Event::Shutdown,
        }
    }

    fn perceived(&mut self, frame_seq: u64, in_bin: u8, in_tray: u8, occupied: bool) -> Event {
        self.awaiting_perception = false;
        Event::Perceived {
            frame_seq,
            in_bin: in_bin as u16,
            in_tray: in_tray as u16,
            occupied,
        }
    }

    fn fresh_frame(&mut self) -> Event {
        self.next_frame += 1;
        Event::FrameArrived {
            seq: self.next_frame,
            captured: self.now,
        }
    }

    fn answer(&mut self, in_bin: u8, in_tray: u8, occupied: bool, x: i16, flip: bool) -> Event {
        match self.cell.state() {
            State::Boot => Event::ArmReady { holding: None },
            State::Homing
            | State::Approach
            | State::Descend
            | State::Grasp
            | State::Lift
            | State::Place
            | State::Release
            | State::Park
                if !self.answered =>
            {
                self.answered = true;
                Event::CommandDone { id: self.last_cmd }
            }
            State::Capture => self.fresh_frame(),
            State::Verify if !self.awaiting_perception => self.fresh_frame(),
            State::Perceive | State::Verify => {
                self.perceived(self.perceive_req, in_bin, in_tray, occupied)
            }
            State::Plan => Event::PlanReady {
                epoch: self.plan_req.1,
                frame_seq: self.plan_req.0,
                target: target(x),
            },
            State::Fault if flip => Event::ArmReady { holding: None },
            State::Fault => Event::Console(Command::Ack),
            State::Idle | State::Paused | State::Done => Event::Console(Command::Resume),
            State::Maintenance => Event::Console(Command::ExitMaintenance),
            _ => Event::Tick,
        }
    }

    fn step(&mut self, dt: u64, input: &Input) -> (Event, Vec<Action>) {
        self.now = self.now.after(dt);
        let event = self.event(input);
        self.cell.handle(self.now, event);
        let actions: Vec<Action> = std::iter::from_fn(|| self.cell.poll_action()).collect();
        for action in &actions {
            match *action {
                Action::Home { id } | Action::MoveTo { id, .. } | Action::Tool { id, .. } => {
                    self.last_cmd = id;
                    self.answered = false;
                }
                Action::Plan { frame_seq, epoch } => self.plan_req = (frame_seq, epoch),
                Action::Perceive { frame_seq, .. } => {
                    self.perceive_req = frame_seq;
                    self.awaiting_perception = true;
                }
                _ => {}
            }
        }
        (event, actions)
    }
}

fn run(inputs: &[(u64, Input)], mut check: impl FnMut(&World, State, &Event, &[Action])) {
    let config = CellConfig {
        max_grasp_attempts: 2,
        ..CellConfig::default()
    };
    let mut world = World {
        cell: Cell::new(config, Millis(0)),
        now: Millis(0),
        last_cmd: 0,
        plan_req: (0, 0),
        perceive_req: 0,
        awaiting_perception: false,
        answered: false,
        next_frame: 10,
    };
    for (dt, input) in inputs {
        let before = world.cell.state();
        let (event, actions) = world.step(*dt, input);
        check(&world, before, &event, &actions);
    }
}

fn inputs() -> impl Strategy<Value = Vec<(u64, Input)>> {
    prop::collection::vec((0..400u64, input()), 1..300)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// Motion into the bin (Approach, Descend) only ever follows a plan for
    /// a frame captured after the last change of the world.
    #[test]
    fn no_motion_from_a_stale_plan(inputs in inputs()) {
        // Model, kept from what is visible outside the cell: when the world
        // last changed, which frames were captured since, the plan in use.
        let mut changed_at = Millis(0);
        let mut fresh_frames: Vec<u64> = Vec::new();
        let mut plan: Option<PickTarget> = None;
        run(&inputs, |world, _before, event, actions| {
            let after = world.cell.state();
            for action in actions {
                let Action::MoveTo { pose, .. } = *action else { continue };
                match after {
                    State::Approach => {
                        let Event::PlanReady { frame_seq, target, .. } = *event else {
                            panic!("approach without a plan: {event:?}");
                        };
                        assert!(fresh_frames.contains(&frame_seq),
                            "plan for frame {frame_seq}, fresh frames {fresh_frames:?}");
                        assert_eq!((pose.x_um, pose.y_um), (target.pose.x_um, target.pose.y_um));
                        plan = Some(target);
                    }
                    State::Descend => {
                        let target = plan.expect("descend without a current plan");
                        assert_eq!(pose, target.pose);
                    }
                    _ => {}
                }
            }
            let world_changed = actions.iter().any(|a| {
                matches!(a, Action::Tool { .. } | Action::SafeStop | Action::Home { .. })
            }) || matches!(
                after,
                State::Paused | State::Fault | State::Maintenance | State::Idle | State::Stopped
            );
            if world_changed {
                changed_at = world.now;
                fresh_frames.clear();
                plan = None;
            }
            if let Event::FrameArrived { seq, captured } = *event {
                if captured >= changed_at && !world_changed {
                    fresh_frames.push(seq);
                }
            }
        });
    }

    /// No end effector release while in Fault, or after a fault until Ack.
    #[test]
    fn no_release_after_a_fault_until_ack(inputs in inputs()) {
        let mut faulted = false;
        run(&inputs, |world, before, event, actions| {
            let after = world.cell.state();
            let released = actions.iter().any(|a| matches!(a, Action::Tool { on: false, .. }));
            let safe_stop = actions.contains(&Action::SafeStop);
            assert!(!(released && (faulted || safe_stop || after == State::Fault)),
                "released in {before:?} -> {after:?} on {event:?} (faulted: {faulted})");
            if released {
                assert_eq!(after, State::Release);
            }
            if safe_stop {
                faulted = true;
            }
            if *event == Event::Console(Command::Ack) && before == State::Fault && after != State::Fault {
                faulted = false;
            }
        });
    }
}

/// The generator reaches deep states: a property over runs that never pick
/// would prove nothing.
#[test]
fn the_generator_reaches_picks_and_releases() {
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let (mut approaches, mut releases, mut faults_then_release) = (0, 0, 0);
    for _ in 0..200 {
        let inputs = inputs().new_tree(&mut runner).unwrap().current();
        let mut faulted = false;
        run(&inputs, |world, _, _, actions| {
            let after = world.cell.state();
            if after == State::Approach
                && actions.iter().any(|a| matches!(a, Action::MoveTo { .. }))
            {
                approaches += 1;
            }
            if actions
                .iter()
                .any(|a| matches!(a, Action::Tool { on: false, .. }))
            {
                releases += 1;
                faults_then_release += faulted as u32;
            }
            faulted |= actions.contains(&Action::SafeStop);
        });
    }
    eprintln!("{approaches} approaches, {releases} releases, {faults_then_release} after faults");
    assert!(approaches > 50, "{approaches} approaches");
    assert!(releases > 20, "{releases} releases");
    assert!(
        faults_then_release > 5,
        "{faults_then_release} releases after an acked fault"
    );
}
