//! Queue semantics, alarms, grasp tolerance and collisions of the twin,
//! seen from another process over its pty.

use std::time::Duration;

use firmware_protocol::params::{EndEffectorState, HomeCmd, PtpCmd, PtpCommonParams, PtpMode};
use firmware_protocol::{AlarmCode, Command, Reply};
use hil_tests::{named, Port, Twin};

const WAIT: Duration = Duration::from_secs(10);

fn ptp(mode: PtpMode, x: f32, y: f32, z: f32) -> Command {
    Command::Ptp(PtpCmd {
        mode,
        x,
        y,
        z,
        r: 0.0,
    })
}

fn left_space(port: &mut Port) -> u64 {
    match port.get(Command::GetQueueLeftSpace) {
        Reply::QueueLeftSpace(n) => n.slots(),
        other => panic!("{other:?}"),
    }
}

fn pose_xyz(port: &mut Port) -> [f32; 3] {
    match port.get(Command::GetPose) {
        Reply::Pose(p) => [p.x, p.y, p.z],
        other => panic!("{other:?}"),
    }
}

fn alarms(port: &mut Port) -> Vec<u8> {
    match port.get(Command::GetAlarms) {
        Reply::Alarms(a) => a.iter().map(|c| c.0).collect(),
        other => panic!("{other:?}"),
    }
}

#[test]
fn queue_start_stop_force_stop_clear_and_left_space() {
    let twin = Twin::start(&["--speed", "10", "--queue-capacity", "8"]);
    let mut port = twin.open();
    assert_eq!(left_space(&mut port), 8);
    let first = port.queue(ptp(PtpMode::MovlXyz, 200.0, 0.0, 0.0));
    let second = port.queue(ptp(PtpMode::MovlXyz, 200.0, 60.0, 0.0));
    assert_eq!(second, first + 1);
    assert_eq!(left_space(&mut port), 6);
    // Nothing runs until started.
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(port.current_index(), 0);
    port.get(Command::QueueStart);
    // Stop while the first runs: it finishes, the second waits.
    port.get(Command::QueueStop);
    assert!(port.wait_for(first, WAIT));
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(port.current_index(), first);
    port.get(Command::QueueStart);
    assert!(port.wait_for(second, WAIT));
    // Force-stop aborts a move midway: the pose stops between the ends.
    // At 10 % speed the move takes 7 s simulated, long enough to catch.
    port.get(Command::SetPtpCommonParams(PtpCommonParams {
        velocity_ratio: 10.0,
        acceleration_ratio: 10.0,
    }));
    let third = port.queue(ptp(PtpMode::MovlXyz, 200.0, -60.0, 0.0));
    std::thread::sleep(Duration::from_millis(100));
    port.get(Command::QueueForceStop);
    let stopped = pose_xyz(&mut port);
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(pose_xyz(&mut port), stopped);
    assert!(stopped[1] < 60.0 && stopped[1] > -60.0, "{stopped:?}");
    assert!(port.current_index() < third);
    // Clear drops what waits; indices go on.
    let waiting = port.queue(ptp(PtpMode::MovlXyz, 220.0, 0.0, 0.0));
    port.get(Command::QueueClear);
    assert_eq!(left_space(&mut port), 8);
    port.get(Command::QueueStart);
    let after = port.queue(Command::Wait { ms: 10 });
    assert!(after > waiting);
    assert!(port.wait_for(after, WAIT));
    twin.stop();
}

#[test]
fn out_of_workspace_and_joint_limit_alarms() {
    let twin = Twin::start(&["--speed", "10"]);
    let mut port = twin.open();
    port.get(Command::QueueStart);
    let before = pose_xyz(&mut port);
    let far = port.queue(ptp(PtpMode::MovjXyz, 400.0, 0.0, 0.0));
    assert!(port.wait_for(far, WAIT));
    assert_eq!(alarms(&mut port), vec![AlarmCode::PLAN_INVERSE_CALC.0]);
    assert_eq!(pose_xyz(&mut port), before, "the target is not executed");
    port.get(Command::ClearAlarms);
    assert_eq!(alarms(&mut port), Vec::<u8>::new());
    let behind = port.queue(ptp(PtpMode::MovjXyz, -150.0, 20.0, 0.0));
    assert!(port.wait_for(behind, WAIT));
    assert_eq!(alarms(&mut port), vec![0x40], "J1+ limit");
    // While the alarm stands the queue holds; homing runs and clears it.
    let held = port.queue(ptp(PtpMode::MovjXyz, 200.0, 0.0, 0.0));
    std::thread::sleep(Duration::from_millis(300));
    assert!(port.current_index() < held);
    port.get(Command::ClearAlarms);
    assert!(port.wait_for(held, WAIT));
    let home = port.queue(Command::Home(HomeCmd { reserved: None }));
    std::thread::sleep(Duration::from_millis(300));
    assert!(port.current_index() < home, "homing takes simulated time");
    assert!(port.wait_for(home, Duration::from_secs(5)));
    let events = twin.stop();
    assert_eq!(named(&events, "alarm").len(), 2);
}

/// One 10 mm cube on the stage (arm z −60), top face at arm z −50.
/// One cube in the middle of a bin whose floor spans y -50 to 50 (the
/// default bin's starts at y 0, where the cube would stand in its wall).
const ONE_CUBE: &str =
    "[bin]\ncentre_mm = [200.0, 0.0]\n\n[[cube]]\nedge_mm = 10.0\ncentre_mm = [200.0, 0.0, 5.0]\n";

fn suction_pick_at(dx: f32) -> Vec<serde_json::Value> {
    let twin = Twin::start_with_scene(Some(ONE_CUBE), &["--speed", "10", "--tool", "suction-cup"]);
    let mut port = twin.open();
    port.get(Command::QueueStart);
    port.queue(ptp(PtpMode::JumpXyz, 200.0 + dx, 0.0, -50.0));
    port.queue(Command::SetSuctionCup(EndEffectorState {
        enable_ctrl: true,
        on: true,
    }));
    let tray = port.queue(ptp(PtpMode::JumpXyz, 200.0, -120.0, -30.0));
    let release = port.queue(Command::SetSuctionCup(EndEffectorState {
        enable_ctrl: true,
        on: false,
    }));
    assert!(port.wait_for(tray.max(release), WAIT));
    twin.stop()
}

#[test]
fn suction_grasp_inside_and_outside_its_tolerance() {
    let inside = suction_pick_at(1.5);
    assert_eq!(named(&inside, "pick").len(), 1, "{inside:?}");
    let world = named(&inside, "world")[0];
    assert_eq!(world["tray_count"], 1);
    assert_eq!(world["cubes"][0]["place"], "tray");
    let outside = suction_pick_at(3.0);
    assert!(named(&outside, "pick").is_empty());
    assert_eq!(named(&outside, "world")[0]["cubes"][0]["place"], "bin");
}

#[test]
fn gripper_grasp_aligned_and_misaligned() {
    let grip = |yaw: f32| {
        let scene = format!("{ONE_CUBE}yaw_deg = {yaw}\n");
        let twin = Twin::start_with_scene(Some(&scene), &["--speed", "10"]);
        let mut port = twin.open();
        port.get(Command::QueueStart);
        port.queue(ptp(PtpMode::JumpXyz, 200.0, 0.0, -57.0));
        let close = port.queue(Command::SetGripper(EndEffectorState {
            enable_ctrl: true,
            on: true,
        }));
        let up = port.queue(ptp(PtpMode::MovlXyz, 200.0, 0.0, -20.0));
        assert!(port.wait_for(close.max(up), WAIT));
        twin.stop()
    };
    let aligned = grip(5.0);
    assert_eq!(named(&aligned, "pick").len(), 1, "{aligned:?}");
    assert_eq!(named(&aligned, "world")[0]["cubes"][0]["place"], "held");
    let misaligned = grip(30.0);
    assert!(named(&misaligned, "pick").is_empty());
    assert_eq!(named(&misaligned, "missed")[0]["reason"], "misaligned");
}

#[test]
fn jaws_coming_down_on_a_neighbour_collide() {
    let scene = format!("{ONE_CUBE}[[cube]]\nedge_mm = 10.0\ncentre_mm = [210.5, 0.0, 5.0]\n");
    let twin = Twin::start_with_scene(Some(&scene), &["--speed", "10", "--push-aside"]);
    let mut port = twin.open();
    port.get(Command::QueueStart);
    let down = port.queue(ptp(PtpMode::JumpXyz, 200.0, 0.0, -57.0));
    assert!(port.wait_for(down, WAIT));
    let events = twin.stop();
    let collisions = named(&events, "collision");
    assert_eq!(collisions.len(), 1, "{events:?}");
    assert_eq!(collisions[0]["ids"], serde_json::json!([2]));
    assert_eq!(collisions[0]["pushed"], serde_json::json!([2]));
    let x = named(&events, "world")[0]["cubes"][1]["x"]
        .as_f64()
        .unwrap();
    assert!(x > 210.5, "pushed aside to x = {x}");
}
