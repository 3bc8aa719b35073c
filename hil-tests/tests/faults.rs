//! Each fault kind of `pickcell twin --fault`, seen from a client.

use std::time::{Duration, Instant};

use firmware_protocol::params::{EndEffectorState, PtpCmd, PtpMode};
use firmware_protocol::{Command, Reply, Request};
use hil_tests::{named, unhex, Port, Twin};

const GET_POSE: &str = "AA AA 02 0A 00 F6";
const SHORT: Duration = Duration::from_millis(300);

fn pose_request() -> Request {
    Request::immediate(Command::GetPose)
}

fn fault_events(events: &[serde_json::Value], name: &str) -> usize {
    named(events, "fault")
        .iter()
        .filter(|e| e["fault"] == name)
        .count()
}

#[test]
fn drop_reply_on_the_nth_frame_and_partially() {
    let twin = Twin::start(&[
        "--fault",
        r#"kind = "drop_reply", nth = 2"#,
        "--fault",
        r#"kind = "drop_reply", nth = 3, bytes = 4"#,
    ]);
    let mut port = twin.open();
    assert!(port.try_call(&pose_request(), SHORT).is_some());
    port.write(&unhex(GET_POSE));
    assert!(port.read_for(SHORT).is_empty(), "the 2nd reply is dropped");
    port.write(&unhex(GET_POSE));
    assert_eq!(
        port.read_for(SHORT).len(),
        38 - 4,
        "the 3rd loses its last 4 bytes"
    );
    let events = twin.stop();
    assert_eq!(fault_events(&events, "reply"), 2);
}

#[test]
fn corrupt_reply_with_probability_one() {
    let twin = Twin::start(&["--fault", r#"kind = "corrupt_reply", probability = 1.0"#]);
    let mut port = twin.open();
    port.write(&unhex("AA AA 02 F0 01 0F"));
    assert_eq!(
        port.read_for(SHORT),
        unhex("AA AA 02 F0 01 F0"),
        "checksum flipped"
    );
    twin.stop();
}

#[test]
fn delay_reply() {
    let twin = Twin::start(&["--fault", r#"kind = "delay_reply", nth = 1, delay_s = 0.4"#]);
    let mut port = twin.open();
    let sent = Instant::now();
    let reply = port.try_call(&pose_request(), Duration::from_secs(2));
    assert!(reply.is_some());
    assert!(
        sent.elapsed() >= Duration::from_millis(400),
        "{:?}",
        sent.elapsed()
    );
    twin.stop();
}

#[test]
fn silence_for_a_period_then_answers_again() {
    let twin = Twin::start(&["--fault", r#"kind = "silence", at_s = 0.0, for_s = 1.5"#]);
    let mut port = twin.open();
    assert!(port.try_call(&pose_request(), SHORT).is_none());
    std::thread::sleep(Duration::from_millis(1400));
    assert!(port.try_call(&pose_request(), SHORT).is_some());
    let events = twin.stop();
    assert_eq!(fault_events(&events, "silence"), 1);
}

#[test]
fn silence_for_good() {
    let twin = Twin::start(&["--fault", r#"kind = "silence", at_s = 1.0"#]);
    let mut port = twin.open();
    assert!(port.try_call(&pose_request(), SHORT).is_some());
    std::thread::sleep(Duration::from_millis(1100));
    assert!(port.try_call(&pose_request(), SHORT).is_none());
    assert!(port
        .try_call(&pose_request(), Duration::from_secs(1))
        .is_none());
    twin.stop();
}

#[test]
fn power_cycle_hangs_up_and_comes_back_at_the_same_path() {
    let twin = Twin::start(&[
        "--fault",
        r#"kind = "power_cycle", at_s = 1.5, off_s = 1.0"#,
    ]);
    let mut port = twin.open();
    port.get(Command::QueueStart);
    let index = port.queue(Command::Wait { ms: 1 });
    assert!(port.wait_for(index, Duration::from_secs(1)));
    let until = |gone: bool| {
        let deadline = Instant::now() + Duration::from_secs(10);
        while twin.link.exists() == gone && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
        }
        twin.link.exists() != gone
    };
    assert!(until(true), "the link disappears while the arm is off");
    assert!(until(false), "and comes back");
    let mut port = Port::open(&twin.link);
    // A fresh controller board: the queue index starts again.
    assert_eq!(port.current_index(), 0);
    let events = twin.stop();
    assert_eq!(fault_events(&events, "power_cycle"), 2, "off, then back");
}

#[test]
fn alarm_at_a_given_time() {
    let twin = Twin::start(&["--fault", r#"kind = "alarm", at_s = 1.0, code = 0x50"#]);
    let mut port = twin.open();
    let alarms = |port: &mut Port| match port.get(Command::GetAlarms) {
        Reply::Alarms(a) => a.iter().map(|c| c.0).collect::<Vec<_>>(),
        other => panic!("{other:?}"),
    };
    assert!(alarms(&mut port).is_empty());
    std::thread::sleep(Duration::from_millis(1100));
    assert_eq!(alarms(&mut port), vec![0x50]);
    twin.stop();
}

#[test]
fn lose_the_held_workpiece() {
    let scene = "[bin]\ncentre_mm = [200.0, 0.0]\n\n[[cube]]\nedge_mm = 10.0\ncentre_mm = [200.0, 0.0, 5.0]\n";
    let twin = Twin::start_with_scene(
        Some(scene),
        // Picked within the first 4 simulated seconds, lost at 8 s up in the air.
        &[
            "--speed",
            "10",
            "--tool",
            "suction-cup",
            "--fault",
            r#"kind = "lose_workpiece", at_s = 8.0"#,
        ],
    );
    let mut port = twin.open();
    port.get(Command::QueueStart);
    port.queue(Command::Ptp(PtpCmd {
        mode: PtpMode::JumpXyz,
        x: 200.0,
        y: 0.0,
        z: -50.0,
        r: 0.0,
    }));
    port.queue(Command::SetSuctionCup(EndEffectorState {
        enable_ctrl: true,
        on: true,
    }));
    port.queue(Command::Ptp(PtpCmd {
        mode: PtpMode::MovlXyz,
        x: 200.0,
        y: 0.0,
        z: 0.0,
        r: 0.0,
    }));
    let wait = port.queue(Command::Wait { ms: 8000 });
    assert!(port.wait_for(wait, Duration::from_secs(10)));
    let events = twin.stop();
    assert_eq!(named(&events, "pick").len(), 1);
    assert_eq!(fault_events(&events, "lose_workpiece"), 1);
    let cube = &named(&events, "world")[0]["cubes"][0];
    assert_eq!(cube["place"], "bin");
    assert!(
        (cube["z"].as_f64().unwrap() - 5.0).abs() < 1e-6,
        "fell back onto the stage: {cube}"
    );
}

#[test]
fn stalled_joint_never_completes_its_move() {
    let twin = Twin::start(&[
        "--speed",
        "10",
        "--fault",
        r#"kind = "stall_joint", at_s = 0.0, joint = 2"#,
    ]);
    let mut port = twin.open();
    port.get(Command::QueueStart);
    let index = port.queue(Command::Ptp(PtpCmd {
        mode: PtpMode::MovjXyz,
        x: 200.0,
        y: 50.0,
        z: 20.0,
        r: 0.0,
    }));
    assert!(
        !port.wait_for(index, Duration::from_secs(2)),
        "20 s simulated and still moving"
    );
    let events = twin.stop();
    assert_eq!(fault_events(&events, "stall_joint"), 1);
}
