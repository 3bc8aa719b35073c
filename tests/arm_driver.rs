//! The DOBOT driver (`pickcell::arm`) against the simulated arm of the twin
//! on a pseudo-terminal, with faults injected by the twin.
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use firmware_protocol::params::{Pose, PtpCmd, PtpMode};
use firmware_protocol::{Command, Reply};
use pickcell::arm::{Arm, ArmEvent, ArmTimeouts, Fault, Op};
use twin::arm::ArmConfig;
use twin::events::EventLog;
use twin::faults::Faults;
use twin::serve::{ServeOptions, Server};

const WAIT: Duration = Duration::from_secs(20);

/// The twin serving the reference scene at a fresh link path.
struct Twin {
    link: PathBuf,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Twin {
    fn start(name: &str, faults: &[&str]) -> Twin {
        let link = std::env::temp_dir().join(format!("pickcell-arm-{name}-{}", std::process::id()));
        let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/config/scenes/ref-10mm.toml");
        let world = twin::scene::load(std::path::Path::new(scene)).expect("reference scene");
        let mut injected = Faults::default();
        for spec in faults {
            injected.add(Faults::parse_spec(spec).expect("fault spec"));
        }
        let options = ServeOptions {
            link: link.clone(),
            speed: 4.0,
            arm: ArmConfig::default(),
            faults: injected,
            events: EventLog::none(),
        };
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready) = mpsc::channel();
        let stopping = Arc::clone(&stop);
        let thread = std::thread::spawn(move || {
            let mut server = Server::open(options, Arc::new(Mutex::new(world))).expect("twin pty");
            ready_tx.send(()).unwrap();
            server
                .run(|| stopping.load(Ordering::SeqCst))
                .expect("twin serve");
        });
        ready.recv().expect("twin started");
        Twin {
            link,
            stop,
            thread: Some(thread),
        }
    }

    fn arm(&self) -> Arm {
        self.arm_with(ArmTimeouts::default())
    }

    fn arm_with(&self, timeouts: ArmTimeouts) -> Arm {
        Arm::open(&self.link, timeouts).expect("open the twin's pty")
    }
}

impl Drop for Twin {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

fn pose(arm: &mut Arm) -> Pose {
    match arm.call(Op::Read(Command::GetPose), WAIT).unwrap() {
        ArmEvent::Reply {
            reply: Reply::Pose(pose),
            ..
        } => pose,
        other => panic!("GetPose: {other:?}"),
    }
}

fn start_queue(arm: &mut Arm) {
    let started = arm.call(Op::Set(Command::QueueStart), WAIT).unwrap();
    assert!(matches!(started, ArmEvent::Reply { .. }), "{started:?}");
}

/// A move 10 mm up from `from`.
fn up(from: &Pose) -> Op {
    Op::Queue {
        command: Command::Ptp(PtpCmd {
            mode: PtpMode::MovjXyz,
            x: from.x,
            y: from.y,
            z: from.z + 10.0,
            r: from.r,
        }),
        expected: Duration::from_secs(1),
    }
}

/// Events until one matches, or panics after WAIT.
fn wait_for(arm: &mut Arm, what: &str, found: impl Fn(&ArmEvent) -> bool) -> Vec<ArmEvent> {
    let mut seen = Vec::new();
    let until = std::time::Instant::now() + WAIT;
    while std::time::Instant::now() < until {
        if let Some(event) = arm.next_event(Duration::from_millis(50)).unwrap() {
            let hit = found(&event);
            seen.push(event);
            if hit {
                return seen;
            }
        }
    }
    panic!("no {what} within {WAIT:?}: {seen:?}");
}

#[test]
fn reads_and_a_queued_move() {
    let twin = Twin::start("move", &[]);
    let mut arm = twin.arm();
    let before = pose(&mut arm);
    start_queue(&mut arm);
    let done = arm.call(up(&before), WAIT).unwrap();
    assert!(matches!(done, ArmEvent::Done { .. }), "{done:?}");
    let after = pose(&mut arm);
    assert!(
        (after.z - (before.z + 10.0)).abs() < 0.5,
        "{before:?} -> {after:?}"
    );
}

#[test]
fn lost_reply_to_a_queued_move_is_reconciled_not_resent() {
    // Replies: 1 GetPose, 2 StartExec, 3 the index read before the first
    // queued write, 4 SetPTPCmd: lost.
    let twin = Twin::start("lost", &[r#"kind = "drop_reply", nth = 4"#]);
    // No alarm poll in between, so that the 4th reply is the move's.
    let mut arm = twin.arm_with(ArmTimeouts {
        alarm_poll: Duration::from_secs(600),
        ..ArmTimeouts::default()
    });
    let before = pose(&mut arm);
    start_queue(&mut arm);
    let outcome = arm.call(up(&before), WAIT).unwrap();
    let ArmEvent::Reconciled { executed, pose, .. } = outcome else {
        panic!("expected a reconciliation: {outcome:?}");
    };
    assert!(executed);
    assert!((pose.z - (before.z + 10.0)).abs() < 0.5, "{pose:?}");
    // The driver's view of the queue is intact: the next move queues and
    // completes normally.
    let second = arm.call(up(&pose), WAIT).unwrap();
    assert!(matches!(second, ArmEvent::Done { .. }), "{second:?}");
}

#[test]
fn garbage_on_the_line_is_skipped() {
    let twin = Twin::start("garbage", &[r#"kind = "corrupt_reply", nth = 1"#]);
    let mut arm = twin.arm();
    // The corrupted reply is skipped, the read is retried and answered.
    let _ = pose(&mut arm);
    let events = wait_for(&mut arm, "a skip report", |e| {
        matches!(e, ArmEvent::Skipped(_))
    });
    assert!(!events.is_empty());
}

#[test]
fn silent_arm_is_a_fault() {
    let twin = Twin::start("silent", &[r#"kind = "silence", at_s = 0.0"#]);
    let mut arm = twin.arm();
    let outcome = arm.call(Op::Read(Command::GetPose), WAIT).unwrap();
    assert!(matches!(outcome, ArmEvent::Aborted { .. }), "{outcome:?}");
    wait_for(&mut arm, "the fault", |e| {
        matches!(e, ArmEvent::Fault(Fault::NoReply { .. }))
    });
    // In Fault, motion is refused.
    let refused = arm.call(up(&Pose::default()), WAIT).unwrap();
    assert!(matches!(refused, ArmEvent::Rejected { .. }), "{refused:?}");
}

#[test]
fn alarm_is_polled_and_stops_the_arm() {
    let twin = Twin::start("alarm", &[r#"kind = "alarm", at_s = 0.0, code = 0x50"#]);
    let mut arm = twin.arm();
    let before = pose(&mut arm);
    start_queue(&mut arm);
    arm.submit(up(&before)).unwrap();
    wait_for(&mut arm, "the alarm fault", |e| {
        matches!(e, ArmEvent::Fault(Fault::Alarm(_)))
    });
    wait_for(&mut arm, "the safe stop", |e| *e == ArmEvent::SafeStopped);
}

#[test]
fn lost_link_is_reopened() {
    // The twin hangs up its pty 0.5 s in (simulated 2 s at speed 4) and
    // comes back at the same path 0.5 s later.
    let twin = Twin::start(
        "replug",
        &[r#"kind = "power_cycle", at_s = 2.0, off_s = 2.0"#],
    );
    let mut arm = twin.arm_with(ArmTimeouts {
        reconnect: Duration::from_millis(100),
        alarm_poll: Duration::from_secs(600),
        ..ArmTimeouts::default()
    });
    let _ = pose(&mut arm);
    wait_for(&mut arm, "the lost link", |e| *e == ArmEvent::LinkLost);
    wait_for(&mut arm, "the reopened link", |e| {
        *e == ArmEvent::LinkRestored
    });
    let _ = pose(&mut arm);
}
