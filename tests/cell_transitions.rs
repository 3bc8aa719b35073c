//! Every transition of the cell state machine (see notes/cell.md).
mod cell_support;

use cell_support::{has, releases, Sim, TARGET};
use pickcell::cell::{
    Action, CellConfig, Command, Event, FaultCause, Millis, MotionMode, NoPickReason, Notify,
    PickTarget, Pose, Record, Stage, State, ToolKind,
};

fn moved_to(actions: &[Action]) -> Option<(Pose, MotionMode)> {
    actions.iter().find_map(|a| match *a {
        Action::MoveTo { pose, mode, .. } => Some((pose, mode)),
        _ => None,
    })
}

fn above(pose: Pose) -> Pose {
    Pose {
        z_um: pose.z_um + CellConfig::default().approach_clearance_um,
        ..pose
    }
}

#[test]
fn boot_homes_and_starts_capturing() {
    let mut sim = Sim::new();
    assert_eq!(sim.state(), State::Boot);
    let a = sim.send(Event::ArmReady { holding: None });
    assert!(has(&a, |a| matches!(a, Action::Home { .. })));
    assert_eq!(sim.state(), State::Homing);
    let a = sim.complete();
    assert_eq!(a, vec![Action::RequestFrame]);
    assert_eq!(sim.state(), State::Capture);
}

#[test]
fn ready_is_sent_once_with_the_first_frame() {
    let mut sim = Sim::new();
    sim.boot();
    let a = sim.frame();
    assert_eq!(a[0], Action::Notify(Notify::Ready));
    assert_eq!(
        a[1],
        Action::Perceive {
            frame_seq: 1,
            check: None
        }
    );
    sim.perceived(false);
    sim.send(Event::NothingPickable {
        epoch: sim.cell.epoch(),
        frame_seq: 1,
        reason: NoPickReason::Blocked,
    });
    let a = sim.frame();
    assert!(!has(&a, |a| matches!(a, Action::Notify(Notify::Ready))));
}

#[test]
fn a_whole_pick_moves_through_every_phase_and_is_verified() {
    let mut sim = Sim::new();
    sim.boot();
    sim.capture_and_perceive();
    let a = sim.plan(TARGET);
    assert_eq!(sim.state(), State::Approach);
    assert_eq!(moved_to(&a), Some((above(TARGET.pose), MotionMode::Jump)));
    let a = sim.complete();
    assert_eq!(sim.state(), State::Descend);
    assert_eq!(moved_to(&a), Some((TARGET.pose, MotionMode::Linear)));
    let a = sim.complete();
    assert_eq!(sim.state(), State::Grasp);
    assert!(has(&a, |a| matches!(
        a,
        Action::Tool {
            on: true,
            tool: ToolKind::Suction,
            ..
        }
    )));
    assert_eq!(sim.cell.holding(), Some(ToolKind::Suction));
    assert!(sim.complete().is_empty(), "the grasp settles first");
    let a = sim.settle();
    assert_eq!(sim.state(), State::Lift);
    assert_eq!(moved_to(&a), Some((above(TARGET.pose), MotionMode::Linear)));
    let a = sim.complete();
    assert_eq!(sim.state(), State::Place);
    assert_eq!(
        moved_to(&a),
        Some((CellConfig::default().tray, MotionMode::Jump))
    );
    let a = sim.complete();
    assert_eq!(sim.state(), State::Release);
    assert!(releases(&a));
    assert!(sim.complete().is_empty(), "the release settles first");
    assert_eq!(sim.cell.holding(), None);
    let a = sim.settle();
    assert_eq!(sim.state(), State::Park);
    assert_eq!(
        moved_to(&a),
        Some((CellConfig::default().park, MotionMode::Jump))
    );
    let a = sim.complete();
    assert_eq!(sim.state(), State::Verify);
    assert_eq!(a, vec![Action::RequestFrame]);
    let a = sim.frame();
    assert!(has(&a, |a| *a
        == Action::Perceive {
            frame_seq: 2,
            check: Some(TARGET)
        }));
    let a = sim.verify_perceived(true);
    assert_eq!(
        a,
        vec![
            Action::Log(Record::PickDone {
                target: TARGET,
                attempt: 1,
                picks: 1
            }),
            Action::Plan {
                frame_seq: 2,
                epoch: sim.cell.epoch()
            }
        ]
    );
    assert_eq!(sim.state(), State::Plan, "the verify frame is planned on");
    assert_eq!(sim.cell.counts().picks, 1);
}

trait VerifyPerceived {
    fn verify_perceived(&mut self, success: bool) -> Vec<Action>;
}

impl VerifyPerceived for Sim {
    /// Perception of the verify frame that has already arrived.
    fn verify_perceived(&mut self, success: bool) -> Vec<Action> {
        if success {
            self.in_bin -= 1;
            self.in_tray += 1;
        }
        self.perceived(!success)
    }
}

#[test]
fn frames_captured_before_the_request_or_repeated_are_ignored() {
    let mut sim = Sim::new();
    sim.now = Millis(100);
    sim.boot();
    let stale = sim.send(Event::FrameArrived {
        seq: 1,
        captured: Millis(99),
    });
    assert!(stale.is_empty());
    assert_eq!(sim.state(), State::Capture);
    sim.send(Event::FrameArrived {
        seq: 1,
        captured: Millis(100),
    });
    assert_eq!(sim.state(), State::Perceive);
    // Back to Capture; the same sequence number again is not a new frame.
    sim.send(Event::Perceived {
        frame_seq: 1,
        in_bin: 3,
        in_tray: 0,
        occupied: false,
    });
    sim.send(Event::NothingPickable {
        epoch: sim.cell.epoch(),
        frame_seq: 1,
        reason: NoPickReason::Blocked,
    });
    assert_eq!(sim.state(), State::Capture);
    let repeated = sim.send(Event::FrameArrived {
        seq: 1,
        captured: Millis(100),
    });
    assert!(repeated.is_empty());
}

#[test]
fn perception_of_another_frame_is_ignored() {
    let mut sim = Sim::new();
    sim.boot();
    sim.frame();
    let a = sim.send(Event::Perceived {
        frame_seq: 9,
        in_bin: 3,
        in_tray: 0,
        occupied: false,
    });
    assert!(a.is_empty());
    assert_eq!(sim.state(), State::Perceive);
}

#[test]
fn plans_for_another_epoch_or_frame_are_rejected() {
    let mut sim = Sim::new();
    sim.boot();
    sim.capture_and_perceive();
    let (frame_seq, epoch) = sim.plan_req.unwrap();
    for (e, f) in [(epoch.wrapping_sub(1), frame_seq), (epoch, frame_seq + 1)] {
        let a = sim.send(Event::PlanReady {
            epoch: e,
            frame_seq: f,
            target: TARGET,
        });
        assert!(a.is_empty(), "stale plan ({e}, {f}) accepted");
        assert_eq!(sim.state(), State::Plan);
    }
    // The plan of a frame from before a pause is stale after it.
    sim.console(Command::Pause);
    sim.console(Command::Resume);
    sim.capture_and_perceive();
    let a = sim.send(Event::PlanReady {
        epoch,
        frame_seq,
        target: TARGET,
    });
    assert!(a.is_empty());
    // After a pick the verify frame needs a new plan as well.
    sim.pick(TARGET);
    sim.verify(true);
    let (old_frame, old_epoch) = (frame_seq, epoch);
    let a = sim.send(Event::PlanReady {
        epoch: old_epoch,
        frame_seq: old_frame,
        target: TARGET,
    });
    assert!(a.is_empty());
}

#[test]
fn a_failed_grasp_is_retried_then_the_workpiece_is_skipped() {
    let mut sim = Sim::new();
    sim.boot();
    sim.capture_and_perceive();
    // The workpiece moves a little between attempts: still the same one.
    let nudged = |dx| PickTarget {
        pose: Pose {
            x_um: TARGET.pose.x_um + dx,
            ..TARGET.pose
        },
        ..TARGET
    };
    for attempt in 1..=2u8 {
        sim.pick(nudged(attempt as i32 * 500));
        let a = sim.verify(false);
        assert_eq!(
            a[0],
            Action::Log(Record::FailedGrasp {
                target: nudged(attempt as i32 * 500),
                attempt
            })
        );
        assert_eq!(sim.state(), State::Plan);
    }
    sim.pick(TARGET);
    let a = sim.verify(false);
    assert_eq!(
        a[0],
        Action::Log(Record::Skipped {
            target: TARGET,
            attempts: 3
        })
    );
    assert_eq!(sim.cell.skipped(), &[TARGET]);
    assert_eq!(sim.cell.counts().failed_grasps, 3);
    // Another workpiece starts counting from 1 again.
    let other = PickTarget {
        pose: Pose {
            x_um: 100_000,
            ..TARGET.pose
        },
        ..TARGET
    };
    sim.pick(other);
    let a = sim.verify(false);
    assert_eq!(
        a[0],
        Action::Log(Record::FailedGrasp {
            target: other,
            attempt: 1
        })
    );
}

#[test]
fn a_full_skip_list_faults() {
    let config = CellConfig {
        max_grasp_attempts: 1,
        ..CellConfig::default()
    };
    let mut sim = Sim::with_config(config);
    sim.boot();
    sim.capture_and_perceive();
    for i in 0..pickcell::cell::MAX_SKIPPED as i32 {
        let target = PickTarget {
            pose: Pose {
                x_um: i * 10_000,
                ..TARGET.pose
            },
            ..TARGET
        };
        sim.pick(target);
        sim.verify(false);
        assert_eq!(sim.state(), State::Plan);
    }
    sim.pick(TARGET);
    let a = sim.verify(false);
    assert!(has(&a, |a| *a == Action::SafeStop));
    assert_eq!(sim.cell.fault(), Some(FaultCause::TooManySkipped));
}

#[test]
fn a_workpiece_that_left_the_bin_but_missed_the_tray_is_a_fault() {
    let mut sim = Sim::in_state(State::Verify);
    sim.frame();
    sim.in_bin -= 1;
    let a = sim.perceived(false);
    assert!(has(&a, |a| *a == Action::SafeStop));
    assert_eq!(sim.state(), State::Fault);
    assert_eq!(sim.cell.fault(), Some(FaultCause::WorkpieceLost));
}

#[test]
fn a_workpiece_nudged_within_the_bin_is_a_failed_grasp() {
    let mut sim = Sim::in_state(State::Verify);
    sim.frame();
    let a = sim.perceived(false);
    assert_eq!(
        a[0],
        Action::Log(Record::FailedGrasp {
            target: TARGET,
            attempt: 1
        })
    );
}

#[test]
fn nothing_pickable_recaptures_then_goes_idle_as_stuck() {
    let mut sim = Sim::new();
    sim.boot();
    for _ in 1..CellConfig::default().max_nothing_pickable {
        sim.capture_and_perceive();
        let (frame_seq, epoch) = sim.plan_req.unwrap();
        let a = sim.send(Event::NothingPickable {
            epoch,
            frame_seq,
            reason: NoPickReason::Blocked,
        });
        assert_eq!(a, vec![Action::RequestFrame]);
        assert_eq!(sim.state(), State::Capture);
    }
    sim.capture_and_perceive();
    let (frame_seq, epoch) = sim.plan_req.unwrap();
    let a = sim.send(Event::NothingPickable {
        epoch,
        frame_seq,
        reason: NoPickReason::Skipped,
    });
    assert_eq!(
        a,
        vec![Action::Log(Record::Stuck {
            reason: NoPickReason::Skipped
        })]
    );
    assert_eq!(sim.state(), State::Idle);
    let a = sim.console(Command::Resume);
    assert!(has(&a, |a| matches!(a, Action::Home { .. })));
}

#[test]
fn an_empty_bin_is_done_and_resume_starts_a_new_bin() {
    let mut sim = Sim::new();
    sim.boot();
    sim.capture_and_perceive();
    sim.in_bin = 1;
    sim.pick(TARGET);
    let a = sim.verify(true);
    assert_eq!(
        a[1],
        Action::Log(Record::BinEmpty {
            picks: 1,
            skipped: 0
        })
    );
    assert_eq!(sim.state(), State::Done);
    sim.console(Command::Resume);
    assert_eq!(sim.state(), State::Homing);
    assert_eq!(sim.complete(), vec![Action::RequestFrame]);
}

#[test]
fn pause_during_a_pick_waits_for_park_and_resumes_with_verify() {
    let mut sim = Sim::in_state(State::Descend);
    assert!(sim.console(Command::Pause).is_empty());
    assert_eq!(sim.state(), State::Descend, "the pick finishes first");
    sim.complete();
    sim.complete();
    sim.settle();
    sim.complete();
    sim.complete();
    sim.complete();
    sim.settle();
    assert_eq!(sim.state(), State::Park);
    assert!(sim.complete().is_empty());
    assert_eq!(sim.state(), State::Paused);
    assert_eq!(sim.console(Command::Resume), vec![Action::RequestFrame]);
    assert_eq!(sim.state(), State::Verify);
    let a = sim.verify(true);
    assert!(has(&a, |a| matches!(
        a,
        Action::Log(Record::PickDone { .. })
    )));
}

#[test]
fn resume_before_the_pick_ends_cancels_the_pause() {
    let mut sim = Sim::in_state(State::Lift);
    sim.console(Command::Pause);
    sim.console(Command::Resume);
    sim.complete();
    sim.complete();
    sim.complete();
    sim.settle();
    sim.complete();
    assert_eq!(sim.state(), State::Verify);
}

#[test]
fn pause_while_homing_to_run_pauses_after_homing() {
    let mut sim = Sim::in_state(State::Homing);
    sim.console(Command::Pause);
    assert!(sim.complete().is_empty());
    assert_eq!(sim.state(), State::Paused);
    assert_eq!(sim.console(Command::Resume), vec![Action::RequestFrame]);
    assert_eq!(sim.state(), State::Capture);
}

#[test]
fn pause_without_motion_is_immediate() {
    for state in [State::Capture, State::Perceive, State::Plan, State::Verify] {
        let mut sim = Sim::in_state(state);
        let epoch = sim.cell.epoch();
        assert!(sim.console(Command::Pause).is_empty());
        assert_eq!(sim.state(), State::Paused);
        assert_ne!(sim.cell.epoch(), epoch, "a pause changes the world");
    }
}

#[test]
fn home_from_paused_or_done_homes_and_stays_idle() {
    for state in [State::Paused, State::Done, State::Idle] {
        let mut sim = Sim::in_state(state);
        let a = sim.console(Command::Home);
        assert!(has(&a, |a| matches!(a, Action::Home { .. })));
        assert!(sim.complete().is_empty());
        assert_eq!(sim.state(), State::Idle);
    }
}

#[test]
fn maintenance_is_entered_only_when_not_running_and_exits_to_idle() {
    for state in [State::Idle, State::Paused, State::Done] {
        let mut sim = Sim::in_state(state);
        assert!(sim.console(Command::EnterMaintenance).is_empty());
        assert_eq!(sim.state(), State::Maintenance);
        sim.console(Command::Resume);
        assert_eq!(sim.state(), State::Maintenance);
        sim.console(Command::ExitMaintenance);
        assert_eq!(sim.state(), State::Idle);
    }
    for state in [State::Capture, State::Approach, State::Fault, State::Homing] {
        let mut sim = Sim::in_state(state);
        sim.console(Command::EnterMaintenance);
        assert_eq!(sim.state(), state);
    }
}

#[test]
fn commands_that_do_not_apply_are_ignored() {
    let cases = [
        (State::Boot, Command::Resume),
        (State::Capture, Command::Ack),
        (State::Capture, Command::Home),
        (State::Idle, Command::Pause),
        (State::Idle, Command::ExitMaintenance),
        (State::Approach, Command::Home),
        (State::Fault, Command::Resume),
        (State::Stopped, Command::Resume),
    ];
    for (state, command) in cases {
        let mut sim = Sim::in_state(state);
        assert!(sim.console(command).is_empty(), "{command:?} in {state:?}");
        assert_eq!(sim.state(), state);
    }
}

#[test]
fn stop_while_holding_keeps_the_workpiece_until_ack_and_resume() {
    let mut sim = Sim::in_state(State::Lift);
    let a = sim.console(Command::Stop);
    assert_eq!(a[0], Action::SafeStop);
    assert!(!releases(&a));
    assert_eq!(sim.cell.fault(), Some(FaultCause::OperatorStop));
    assert_eq!(sim.cell.holding(), Some(ToolKind::Suction));
    sim.console(Command::Ack);
    assert_eq!(sim.state(), State::Idle);
    let a = sim.console(Command::Resume);
    assert!(has(&a, |a| matches!(a, Action::Home { .. })));
    let a = sim.complete();
    assert_eq!(sim.state(), State::Place);
    assert_eq!(moved_to(&a).unwrap().0, CellConfig::default().tray);
    assert!(releases(&sim.complete()));
    sim.complete();
    sim.settle();
    sim.complete();
    assert_eq!(
        sim.state(),
        State::Verify,
        "the interrupted pick is verified"
    );
    let a = sim.verify(true);
    assert!(has(&a, |a| matches!(
        a,
        Action::Log(Record::PickDone { .. })
    )));
}

#[test]
fn a_fault_before_the_grasp_forgets_the_pick() {
    let mut sim = Sim::in_state(State::Descend);
    sim.send(Event::Alarm { code: 2 });
    sim.console(Command::Ack);
    sim.console(Command::Resume);
    assert_eq!(sim.complete(), vec![Action::RequestFrame]);
    assert_eq!(sim.state(), State::Capture);
}

#[test]
fn a_workpiece_held_at_boot_faults_then_goes_to_the_tray() {
    let mut sim = Sim::new();
    let a = sim.send(Event::ArmReady {
        holding: Some(ToolKind::Gripper),
    });
    assert_eq!(a[0], Action::SafeStop);
    assert_eq!(sim.cell.fault(), Some(FaultCause::HeldAtBoot));
    sim.console(Command::Ack);
    sim.console(Command::Resume);
    sim.complete();
    assert_eq!(sim.state(), State::Place);
    let a = sim.complete();
    assert!(has(&a, |a| matches!(
        a,
        Action::Tool {
            on: false,
            tool: ToolKind::Gripper,
            ..
        }
    )));
    sim.complete();
    sim.settle();
    assert_eq!(sim.complete(), vec![Action::RequestFrame]);
    assert_eq!(sim.state(), State::Capture, "nothing known to verify");
}

#[test]
fn ack_waits_for_the_arm_to_be_back() {
    let mut sim = Sim::in_state(State::Capture);
    sim.send(Event::LinkLost);
    sim.console(Command::Ack);
    assert_eq!(sim.state(), State::Fault);
    sim.send(Event::ArmReady { holding: None });
    assert_eq!(sim.state(), State::Fault);
    sim.console(Command::Ack);
    assert_eq!(sim.state(), State::Idle);
    assert_eq!(sim.cell.fault(), None);
}

#[test]
fn arm_ready_when_reconnected_tells_the_fault_what_is_held() {
    let mut sim = Sim::in_state(State::Fault);
    sim.send(Event::ArmReady {
        holding: Some(ToolKind::Suction),
    });
    assert_eq!(sim.cell.holding(), Some(ToolKind::Suction));
    // Outside Boot and Fault it changes nothing.
    let mut sim = Sim::in_state(State::Approach);
    assert!(sim.send(Event::ArmReady { holding: None }).is_empty());
    assert_eq!(sim.state(), State::Approach);
}

#[test]
fn replies_to_other_commands_are_ignored() {
    let mut sim = Sim::in_state(State::Approach);
    let id = sim.last_cmd.unwrap();
    assert!(sim.send(Event::CommandDone { id: id + 7 }).is_empty());
    assert_eq!(sim.state(), State::Approach);
}

#[test]
fn overruns_fault_only_when_too_many_between_picks() {
    let mut sim = Sim::in_state(State::Perceive);
    let max = CellConfig::default().max_overruns;
    for _ in 0..max {
        assert!(sim
            .send(Event::Overrun {
                stage: Stage::Perceive
            })
            .is_empty());
    }
    let a = sim.send(Event::Overrun { stage: Stage::Plan });
    assert!(has(&a, |a| *a == Action::SafeStop));
    assert_eq!(
        sim.cell.fault(),
        Some(FaultCause::Overruns { stage: Stage::Plan })
    );
    assert_eq!(sim.cell.counts().overruns, max as u32 + 1);

    let mut sim = Sim::in_state(State::Verify);
    for _ in 0..max {
        sim.send(Event::Overrun {
            stage: Stage::Capture,
        });
    }
    sim.verify(true);
    for _ in 0..max {
        sim.send(Event::Overrun {
            stage: Stage::Capture,
        });
    }
    assert_eq!(sim.state(), State::Plan, "a pick resets the streak");
}

#[test]
fn shutdown_safe_stops_and_ends_everything() {
    let mut sim = Sim::in_state(State::Grasp);
    let a = sim.send(Event::Shutdown);
    assert_eq!(a, vec![Action::SafeStop, Action::Notify(Notify::Stopping)]);
    assert_eq!(sim.state(), State::Stopped);
    assert_eq!(sim.cell.poll_timeout(), None);
    assert!(sim.advance(60_000).is_empty(), "no watchdog once stopping");
    assert!(sim.frame().is_empty());
    assert!(sim.send(Event::Shutdown).is_empty());
}

#[test]
fn the_watchdog_is_pinged_every_interval() {
    let mut sim = Sim::in_state(State::Idle);
    let interval = CellConfig::default().watchdog_ms;
    let start = sim.now;
    let mut pings = 0;
    while sim.now.0 < start.0 + 10 * interval {
        let next = sim.cell.poll_timeout().unwrap();
        sim.now = next;
        let a = sim.send(Event::Tick);
        pings += a
            .iter()
            .filter(|a| **a == Action::Notify(Notify::Watchdog))
            .count();
    }
    assert_eq!(pings, 10);
}

/// The faults every state must answer with a safe stop.
fn faults() -> [(Event, FaultCause); 4] {
    [
        (Event::Alarm { code: 17 }, FaultCause::Alarm { code: 17 }),
        (Event::LinkLost, FaultCause::LinkLost),
        (
            Event::CommandFailed { id: 1234 },
            FaultCause::CommandFailed { id: 1234 },
        ),
        (Event::Console(Command::Stop), FaultCause::OperatorStop),
    ]
}

#[test]
fn every_fault_in_every_state_safe_stops_without_releasing() {
    for state in State::ALL {
        for (event, cause) in faults() {
            let mut sim = Sim::in_state(state);
            let held = sim.cell.holding();
            let a = sim.send(event);
            assert_eq!(a[0], Action::SafeStop, "{event:?} in {state:?}");
            assert_eq!(
                a[1],
                Action::Log(Record::Fault { cause, state }),
                "{event:?} in {state:?}"
            );
            assert!(!releases(&a), "{event:?} in {state:?} released");
            assert_eq!(sim.cell.holding(), held, "{event:?} in {state:?}");
            if state == State::Stopped {
                assert_eq!(sim.state(), State::Stopped, "stopped is terminal");
                continue;
            }
            assert_eq!(sim.state(), State::Fault, "{event:?} in {state:?}");
            assert_eq!(sim.cell.fault(), Some(cause));
            // Nothing but Ack leaves Fault, and nothing moves before it.
            let a: Vec<Action> = [
                Event::Console(Command::Resume),
                Event::Console(Command::Home),
                Event::Console(Command::Pause),
                Event::Console(Command::ExitMaintenance),
                Event::CommandDone {
                    id: sim.last_cmd.unwrap_or(0),
                },
                Event::FrameArrived {
                    seq: 99,
                    captured: sim.now,
                },
            ]
            .into_iter()
            .flat_map(|e| sim.send(e))
            .collect();
            assert!(a.is_empty(), "{event:?} in {state:?}: {a:?}");
            assert_eq!(sim.state(), State::Fault);
        }
    }
}

/// Waiting states and how long they wait.
fn timeout_of(state: State) -> Option<u64> {
    let t = CellConfig::default().timeouts;
    match state {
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
    }
}

#[test]
fn every_waiting_state_times_out_into_a_safe_stop() {
    for state in State::ALL {
        let mut sim = Sim::in_state(state);
        let entered = sim.now;
        let held = sim.cell.holding();
        let mut seen = Vec::new();
        // Follow poll_timeout, as the I/O loop does, for a minute.
        while let Some(next) = sim.cell.poll_timeout() {
            if next.0 > entered.0 + 60_000 {
                break;
            }
            sim.now = next;
            seen.extend(sim.send(Event::Tick));
            if sim.state() != state {
                break;
            }
        }
        assert!(!releases(&seen), "{state:?}");
        assert_eq!(sim.cell.holding(), held, "{state:?}");
        match timeout_of(state) {
            Some(ms) => {
                assert_eq!(sim.state(), State::Fault, "{state:?}");
                assert_eq!(sim.cell.fault(), Some(FaultCause::Timeout { state }));
                assert_eq!(sim.now, entered.after(ms), "{state:?}");
                assert!(seen.contains(&Action::SafeStop));
            }
            None => {
                assert_eq!(sim.state(), state);
                assert!(seen.iter().all(|a| *a == Action::Notify(Notify::Watchdog)));
            }
        }
    }
}

#[test]
fn grasp_and_release_do_not_time_out_while_settling() {
    for state in [State::Grasp, State::Release] {
        let mut sim = Sim::in_state(state);
        sim.complete();
        sim.advance(CellConfig::default().tool_settle_ms - 1);
        assert_eq!(sim.state(), state);
        sim.advance(1);
        assert_ne!(sim.state(), State::Fault);
    }
}
