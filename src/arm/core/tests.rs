//! Scripted byte exchanges with the core: what it sends, what the "arm"
//! answers (or does not), and the events that follow.
use std::time::{Duration, Instant};

use firmware_protocol::params::{EndEffectorState, Pose, PtpCmd, PtpMode};
use firmware_protocol::{AlarmCode, Alarms, Command, CommandId, Frame, Reply, Request};

use super::{ArmEvent, Core, Fault, Op, Rejection};
use crate::arm::ArmTimeouts;

const MS: Duration = Duration::from_millis(1);

struct Script {
    core: Core,
    t0: Instant,
    now: Instant,
}

impl Script {
    fn new() -> Script {
        Script::with(ArmTimeouts {
            alarm_poll: Duration::from_secs(3600),
            ..ArmTimeouts::default()
        })
    }

    fn with(timeouts: ArmTimeouts) -> Script {
        let t0 = Instant::now();
        Script {
            core: Core::new(timeouts),
            t0,
            now: t0,
        }
    }

    /// Moves the clock to `ms` after the start and lets timers fire.
    fn at(&mut self, ms: u64) {
        self.now = self.t0 + MS * ms as u32;
        self.core.handle_timeout(self.now);
    }

    fn submit(&mut self, op: u64, what: Op) {
        self.core.submit(self.now, op, what);
    }

    /// The frame the core wants to send, as a request.
    fn sent(&mut self) -> Request {
        let frame = self.core.poll_transmit().expect("a frame to send");
        Request::parse(&Frame::new_checked(&frame[..]).unwrap()).unwrap()
    }

    fn nothing_sent(&mut self) {
        assert_eq!(self.core.poll_transmit(), None);
    }

    fn input(&mut self, bytes: &[u8]) {
        self.core.handle_input(self.now, bytes);
    }

    fn reply(&mut self, reply: Reply) {
        let bytes = reply.encode().unwrap();
        self.input(&bytes);
    }

    fn events(&mut self) -> Vec<ArmEvent> {
        std::iter::from_fn(|| self.core.poll_event()).collect()
    }

    /// Expects an index read and answers it.
    fn index(&mut self, current: u64) {
        assert_eq!(self.sent().command, Command::GetQueueCurrentIndex);
        self.reply(Reply::QueueCurrentIndex(current));
    }

    /// Expects the safe stop: force-stop, then clear; nothing touches the
    /// end effector.
    fn safe_stop(&mut self) {
        assert_eq!(self.sent().command, Command::QueueForceStop);
        self.reply(Reply::Ack(CommandId::QueueForceStop));
        assert_eq!(self.sent().command, Command::QueueClear);
        self.reply(Reply::Ack(CommandId::QueueClear));
        assert!(self.events().contains(&ArmEvent::SafeStopped));
    }
}

fn movj(x: f32, y: f32, z: f32) -> Command {
    Command::Ptp(PtpCmd {
        mode: PtpMode::MovjXyz,
        x,
        y,
        z,
        r: 0.0,
    })
}

fn pose(x: f32, y: f32, z: f32) -> Pose {
    Pose {
        x,
        y,
        z,
        ..Pose::default()
    }
}

fn one_second_move() -> Op {
    Op::Queue {
        command: movj(200.0, 0.0, 50.0),
        expected: Duration::from_secs(1),
    }
}

/// Submits a move as op 1 with the arm at index 7, and lets it queue as
/// index 8 unless `reply` is false.
fn queue_move(s: &mut Script, reply: bool) {
    s.submit(1, one_second_move());
    s.index(7);
    let sent = s.sent();
    assert!(sent.queued);
    assert_eq!(sent.command, movj(200.0, 0.0, 50.0));
    if reply {
        s.reply(Reply::Queued {
            id: CommandId::PtpCmd,
            index: 8,
        });
        assert_eq!(s.events(), vec![ArmEvent::Queued { op: 1, index: 8 }]);
    }
}

#[test]
fn read_is_matched_and_a_wrong_reply_ignored() {
    let mut s = Script::new();
    s.submit(1, Op::Read(Command::GetPose));
    assert_eq!(s.sent(), Request::immediate(Command::GetPose));
    // A reply with another ID answers nothing.
    s.reply(Reply::QueueCurrentIndex(3));
    assert!(matches!(s.events()[..], [ArmEvent::Ignored { .. }]));
    s.reply(Reply::Pose(pose(1.0, 2.0, 3.0)));
    assert_eq!(
        s.events(),
        vec![ArmEvent::Reply {
            op: 1,
            reply: Reply::Pose(pose(1.0, 2.0, 3.0))
        }]
    );
}

#[test]
fn garbage_and_split_frames_are_handled() {
    let mut s = Script::new();
    s.submit(1, Op::Read(Command::GetAlarms));
    s.sent();
    let frame = Reply::Alarms(Alarms::default()).encode().unwrap();
    let mut bytes = b"\nM10\n".to_vec();
    bytes.extend(&frame[..5]);
    s.input(&bytes);
    s.input(&frame[5..]);
    let events = s.events();
    assert!(matches!(events[0], ArmEvent::Skipped(_)), "{events:?}");
    assert!(
        matches!(events[1], ArmEvent::Reply { op: 1, .. }),
        "{events:?}"
    );
}

#[test]
fn read_is_retried_after_a_timeout() {
    let mut s = Script::new();
    s.submit(1, Op::Read(Command::GetPose));
    s.sent();
    s.at(399);
    s.nothing_sent();
    s.at(400);
    assert_eq!(s.sent().command, Command::GetPose);
    s.reply(Reply::Pose(pose(0.0, 0.0, 0.0)));
    assert!(matches!(s.events()[..], [ArmEvent::Reply { op: 1, .. }]));
}

#[test]
fn read_without_any_reply_faults_and_stops_safely() {
    let mut s = Script::new();
    s.submit(1, Op::Read(Command::GetPose));
    for attempt in 1..=3 {
        assert_eq!(s.sent().command, Command::GetPose, "attempt {attempt}");
        s.at(400 * attempt);
    }
    let events = s.events();
    assert!(events.contains(&ArmEvent::Aborted { op: 1 }), "{events:?}");
    assert!(events.contains(&ArmEvent::Fault(Fault::NoReply { command: "GetPose" })));
    assert!(s.core.is_faulted());
    s.safe_stop();
}

#[test]
fn queued_move_is_tracked_until_done() {
    let mut s = Script::new();
    queue_move(&mut s, true);
    s.at(100);
    s.index(7);
    assert_eq!(s.events(), vec![]);
    s.at(200);
    s.index(8);
    assert_eq!(s.events(), vec![ArmEvent::Done { op: 1, index: 8 }]);
    // Nothing is tracked: no more polls.
    s.at(1000);
    s.nothing_sent();
}

#[test]
fn a_reply_with_the_wrong_ctrl_does_not_answer_a_queued_write() {
    let mut s = Script::new();
    queue_move(&mut s, false);
    // Same ID, but an immediate setter's ack (ctrl 0x01).
    s.reply(Reply::Ack(CommandId::PtpCmd));
    assert!(matches!(s.events()[..], [ArmEvent::Ignored { .. }]));
}

#[test]
fn lost_reply_to_a_queued_move_is_reconciled_not_resent() {
    let mut s = Script::new();
    queue_move(&mut s, false);
    s.at(400);
    // No second SetPTPCmd: the index tells whether it was queued.
    s.index(7);
    s.at(500);
    s.index(8);
    assert_eq!(s.sent().command, Command::GetPose);
    s.reply(Reply::Pose(pose(200.0, 0.0, 50.0)));
    assert_eq!(
        s.events(),
        vec![ArmEvent::Reconciled {
            op: 1,
            executed: true,
            pose: pose(200.0, 0.0, 50.0)
        }]
    );
    assert!(!s.core.is_faulted());
}

#[test]
fn lost_queued_move_that_never_ran_is_reported_not_executed() {
    let mut s = Script::new();
    queue_move(&mut s, false);
    s.at(400);
    s.index(7);
    let mut t = 400;
    // Deadline: 1 s × 2 + 2 s after the loss.
    while t < 4400 {
        t += 100;
        s.at(t);
        s.index(7);
    }
    assert_eq!(s.sent().command, Command::GetPose);
    s.reply(Reply::Pose(pose(150.0, 0.0, 80.0)));
    assert_eq!(
        s.events(),
        vec![ArmEvent::Reconciled {
            op: 1,
            executed: false,
            pose: pose(150.0, 0.0, 80.0)
        }]
    );
}

#[test]
fn index_says_done_but_pose_disagrees_faults() {
    let mut s = Script::new();
    queue_move(&mut s, false);
    s.at(400);
    s.index(8);
    assert_eq!(s.sent().command, Command::GetPose);
    s.reply(Reply::Pose(pose(150.0, 0.0, 80.0)));
    let events = s.events();
    assert!(events.contains(&ArmEvent::Fault(Fault::Unreconciled { op: 1 })));
    s.safe_stop();
}

#[test]
fn late_reply_settles_the_reconciliation() {
    let mut s = Script::new();
    queue_move(&mut s, false);
    s.at(400);
    assert_eq!(s.sent().command, Command::GetQueueCurrentIndex);
    // The lost reply turns up while the index read is in flight.
    s.reply(Reply::Queued {
        id: CommandId::PtpCmd,
        index: 8,
    });
    s.reply(Reply::QueueCurrentIndex(8));
    assert_eq!(s.sent().command, Command::GetPose);
    s.reply(Reply::Pose(pose(200.0, 0.0, 50.0)));
    assert!(matches!(
        s.events()[..],
        [ArmEvent::Reconciled {
            op: 1,
            executed: true,
            ..
        }]
    ));
}

#[test]
fn motion_past_its_deadline_is_a_fault_and_keeps_the_workpiece() {
    let mut s = Script::new();
    // Hold a workpiece first.
    s.submit(
        1,
        Op::Queue {
            command: Command::SetSuctionCup(EndEffectorState {
                enable_ctrl: true,
                on: true,
            }),
            expected: Duration::ZERO,
        },
    );
    s.index(6);
    s.sent();
    s.reply(Reply::Queued {
        id: CommandId::SuctionCup,
        index: 7,
    });
    s.at(100);
    s.index(7);
    s.events();
    s.submit(2, one_second_move());
    s.sent();
    s.reply(Reply::Queued {
        id: CommandId::PtpCmd,
        index: 8,
    });
    // The arm never gets there: deadline 1 s × 2 + 2 s.
    let mut t = 100;
    loop {
        t += 100;
        s.at(t);
        if s.core.is_faulted() {
            break;
        }
        if let Some(frame) = s.core.poll_transmit() {
            let request = Request::parse(&Frame::new_checked(&frame[..]).unwrap()).unwrap();
            assert_eq!(request.command, Command::GetQueueCurrentIndex);
            s.reply(Reply::QueueCurrentIndex(7));
        }
    }
    assert!(t >= 4100, "faulted at {t} ms");
    let events = s.events();
    assert!(events.contains(&ArmEvent::Fault(Fault::MotionDeadline { op: 2 })));
    assert!(events.contains(&ArmEvent::Aborted { op: 2 }));
    // Force-stop and clear, and no suction-off.
    s.safe_stop();
    s.at(t + 10_000);
    s.nothing_sent();
}

#[test]
fn alarm_poll_faults_and_fault_refuses_motion_until_acknowledged() {
    let mut s = Script::with(ArmTimeouts::default());
    queue_move(&mut s, true);
    s.at(100);
    s.index(7);
    s.at(500);
    s.index(7);
    assert_eq!(s.sent().command, Command::GetAlarms);
    let alarms: Alarms = [AlarmCode::PLAN_INVERSE_CALC].into_iter().collect();
    s.reply(Reply::Alarms(alarms));
    let events = s.events();
    assert!(events.contains(&ArmEvent::Alarms(alarms)), "{events:?}");
    assert!(events.contains(&ArmEvent::Fault(Fault::Alarm(alarms))));
    assert!(events.contains(&ArmEvent::Aborted { op: 1 }));
    s.safe_stop();

    s.submit(2, one_second_move());
    assert_eq!(
        s.events(),
        vec![ArmEvent::Rejected {
            op: 2,
            why: Rejection::Faulted
        }]
    );
    // Reads and clearing the alarms are allowed in Fault.
    s.submit(3, Op::Set(Command::ClearAlarms));
    assert_eq!(s.sent(), Request::immediate(Command::ClearAlarms));
    s.reply(Reply::Ack(CommandId::Alarms));
    assert!(matches!(s.events()[..], [ArmEvent::Reply { op: 3, .. }]));

    s.core.acknowledge(s.now);
    s.submit(4, one_second_move());
    // Indices were forgotten at the clear: read afresh before queueing.
    s.index(0);
    assert!(s.sent().queued);
}

#[test]
fn lost_link_resends_reads_and_reconciles_queued_writes() {
    let mut s = Script::new();
    s.submit(1, Op::Read(Command::GetPose));
    s.sent();
    s.core.handle_link(s.now, false);
    s.nothing_sent();
    s.core.handle_link(s.now, true);
    assert_eq!(s.sent().command, Command::GetPose);
    s.reply(Reply::Pose(pose(0.0, 0.0, 0.0)));
    let events = s.events();
    assert_eq!(events[0], ArmEvent::LinkLost);
    assert_eq!(events[1], ArmEvent::LinkRestored);

    queue_move(&mut s, false);
    s.core.handle_link(s.now, false);
    s.core.handle_link(s.now, true);
    // Not re-sent: the index is read instead.
    s.at(1);
    s.index(8);
    assert_eq!(s.sent().command, Command::GetPose);
}

#[test]
fn requested_safe_stop_never_touches_the_tool() {
    let mut s = Script::new();
    queue_move(&mut s, true);
    s.core.safe_stop(s.now);
    let events = s.events();
    assert!(events.contains(&ArmEvent::Fault(Fault::Requested)));
    assert!(events.contains(&ArmEvent::Aborted { op: 1 }));
    s.safe_stop();
}
