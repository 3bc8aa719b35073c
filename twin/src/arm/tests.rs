//! The simulated arm as a whole: requests in, simulated time, the world.

use firmware_protocol::params::{
    EndEffectorState, PtpCmd, PtpCommonParams, PtpCoordinateParams, PtpMode,
};
use firmware_protocol::{AlarmCode, Command, Reply, Request};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use super::*;
use crate::world::{Bin, Cube, Place, Tray, World};

/// Stage plane at arm z = −50; 10 mm cubes; the bin's floor spans x 140 to
/// 260 and y −50 to 50.
fn world(cubes: &[(u32, [f64; 2], f64)]) -> World {
    World {
        stage_z_mm: -50.0,
        bin: Bin {
            centre_mm: [200.0, 0.0],
            ..Bin::default()
        },
        tray: Tray::default(),
        cubes: cubes
            .iter()
            .map(|&(id, xy, yaw)| cube(id, [xy[0], xy[1], 5.0], yaw, 0.0))
            .collect(),
    }
}

fn cube(id: u32, centre: [f64; 3], yaw_deg: f64, tilt_deg: f64) -> Cube {
    let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_deg.to_radians())
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt_deg.to_radians());
    Cube {
        id,
        size_mm: Vector3::repeat(10.0),
        pose: Isometry3::from_parts(Translation3::new(centre[0], centre[1], centre[2]), rotation),
        colour: [200, 200, 200],
        defects: Vec::new(),
        place: Place::Bin,
    }
}

fn arm(tool: ToolKind) -> Arm {
    Arm::new(ArmConfig {
        tool,
        ..ArmConfig::default()
    })
}

fn send(arm: &mut Arm, w: &mut World, command: Command) -> Reply {
    arm.handle(&Request::immediate(command), w)
}

fn queue(arm: &mut Arm, w: &mut World, command: Command) -> u64 {
    match arm.handle(&Request::queued(command), w) {
        Reply::Queued { index, .. } => index,
        other => panic!("not queued: {other:?}"),
    }
}

fn movl(x: f64, y: f64, z: f64, r: f64) -> Command {
    ptp(PtpMode::MovlXyz, x, y, z, r)
}

fn ptp(mode: PtpMode, x: f64, y: f64, z: f64, r: f64) -> Command {
    Command::Ptp(PtpCmd {
        mode,
        x: x as f32,
        y: y as f32,
        z: z as f32,
        r: r as f32,
    })
}

fn suction(on: bool) -> Command {
    Command::SetSuctionCup(EndEffectorState {
        enable_ctrl: true,
        on,
    })
}

fn gripper(on: bool) -> Command {
    Command::SetGripper(EndEffectorState {
        enable_ctrl: true,
        on,
    })
}

fn current(arm: &mut Arm, w: &mut World) -> u64 {
    match send(arm, w, Command::GetQueueCurrentIndex) {
        Reply::QueueCurrentIndex(i) => i,
        other => panic!("{other:?}"),
    }
}

/// Runs the queue until `index` completes (or a minute of simulated time).
fn run_until(arm: &mut Arm, w: &mut World, index: u64) {
    let deadline = arm.now() + 60.0;
    while current(arm, w) < index && arm.now() < deadline {
        let t = arm.now() + 0.1;
        arm.advance(t, w);
    }
    assert!(current(arm, w) >= index, "command {index} did not complete");
}

fn events(arm: &mut Arm) -> Vec<ArmEvent> {
    arm.drain_events().into_iter().map(|(_, e)| e).collect()
}

fn close_to(p: Pose, x: f64, y: f64, z: f64) -> bool {
    (p.x - x).abs() < 1e-3 && (p.y - y).abs() < 1e-3 && (p.z - z).abs() < 1e-3
}

#[test]
fn nothing_runs_until_the_queue_is_started() {
    let (mut a, mut w) = (arm(ToolKind::Gripper), world(&[]));
    let index = queue(&mut a, &mut w, movl(200.0, 0.0, 0.0, 0.0));
    a.advance(10.0, &mut w);
    assert_eq!(current(&mut a, &mut w), 0);
    assert!(close_to(a.pose(), 259.104, 0.0, -8.485), "{:?}", a.pose());
    send(&mut a, &mut w, Command::QueueStart);
    run_until(&mut a, &mut w, index);
    assert!(close_to(a.pose(), 200.0, 0.0, 0.0), "{:?}", a.pose());
}

#[test]
fn moves_take_the_time_their_parameters_give() {
    let (mut a, mut w) = (arm(ToolKind::Gripper), world(&[]));
    send(&mut a, &mut w, Command::QueueStart);
    send(
        &mut a,
        &mut w,
        Command::SetPtpCoordinateParams(PtpCoordinateParams {
            xyz_velocity: 50.0,
            r_velocity: 50.0,
            xyz_acceleration: 100.0,
            r_acceleration: 100.0,
        }),
    );
    // 100 mm straight down at 50 mm/s, 100 mm/s²: d/v + v/a = 2.5 s.
    let index = queue(&mut a, &mut w, movl(259.104, 0.0, -108.485, 0.0));
    a.advance(2.45, &mut w);
    assert_eq!(current(&mut a, &mut w), 0);
    a.advance(2.51, &mut w);
    assert_eq!(current(&mut a, &mut w), index);
    // At 50 % velocity and acceleration the way back takes 4 s + 0.5 s.
    send(
        &mut a,
        &mut w,
        Command::SetPtpCommonParams(PtpCommonParams {
            velocity_ratio: 50.0,
            acceleration_ratio: 50.0,
        }),
    );
    let index = queue(&mut a, &mut w, movl(259.104, 0.0, -8.485, 0.0));
    a.advance(2.51 + 4.45, &mut w);
    assert_eq!(current(&mut a, &mut w), index - 1);
    a.advance(2.51 + 4.52, &mut w);
    assert_eq!(current(&mut a, &mut w), index);
}

#[test]
fn stop_lets_the_running_command_finish_and_holds_the_rest() {
    let (mut a, mut w) = (arm(ToolKind::Gripper), world(&[]));
    send(&mut a, &mut w, Command::QueueStart);
    let first = queue(&mut a, &mut w, movl(200.0, 0.0, 0.0, 0.0));
    let second = queue(&mut a, &mut w, movl(200.0, 50.0, 0.0, 0.0));
    a.advance(0.1, &mut w);
    send(&mut a, &mut w, Command::QueueStop);
    a.advance(20.0, &mut w);
    assert_eq!(current(&mut a, &mut w), first);
    assert!(close_to(a.pose(), 200.0, 0.0, 0.0));
    send(&mut a, &mut w, Command::QueueStart);
    run_until(&mut a, &mut w, second);
}

#[test]
fn force_stop_aborts_the_running_move_where_it_is() {
    let (mut a, mut w) = (arm(ToolKind::Gripper), world(&[]));
    send(&mut a, &mut w, Command::QueueStart);
    queue(&mut a, &mut w, movl(200.0, 0.0, 0.0, 0.0));
    a.advance(0.3, &mut w);
    send(&mut a, &mut w, Command::QueueForceStop);
    let stopped = a.pose();
    a.advance(20.0, &mut w);
    assert_eq!(a.pose(), stopped);
    assert_eq!(current(&mut a, &mut w), 0);
    assert!(stopped.x > 200.5 && stopped.x < 259.0, "{stopped:?}");
}

#[test]
fn clear_empties_the_queue_and_left_space_counts() {
    let (mut a, mut w) = (
        Arm::new(ArmConfig {
            queue_capacity: 3,
            ..ArmConfig::default()
        }),
        world(&[]),
    );
    let left = |a: &mut Arm, w: &mut World| match send(a, w, Command::GetQueueLeftSpace) {
        Reply::QueueLeftSpace(n) => n.slots(),
        other => panic!("{other:?}"),
    };
    assert_eq!(left(&mut a, &mut w), 3);
    let indices: Vec<u64> = (0..3)
        .map(|k| queue(&mut a, &mut w, Command::Wait { ms: k }))
        .collect();
    assert_eq!(left(&mut a, &mut w), 0);
    // A full queue drops the command and repeats the last index.
    assert_eq!(queue(&mut a, &mut w, Command::Wait { ms: 1 }), indices[2]);
    assert!(events(&mut a)
        .iter()
        .any(|e| matches!(e, ArmEvent::QueueFull { .. })));
    send(&mut a, &mut w, Command::QueueClear);
    assert_eq!(left(&mut a, &mut w), 3);
    send(&mut a, &mut w, Command::QueueStart);
    a.advance(5.0, &mut w);
    assert_eq!(current(&mut a, &mut w), 0, "cleared commands never run");
    assert!(queue(&mut a, &mut w, Command::Wait { ms: 10 }) > indices[2]);
}

#[test]
fn out_of_reach_raises_0x11_and_the_arm_stays() {
    let (mut a, mut w) = (arm(ToolKind::Gripper), world(&[]));
    send(&mut a, &mut w, Command::QueueStart);
    let bad = queue(&mut a, &mut w, movl(400.0, 0.0, 0.0, 0.0));
    let next = queue(&mut a, &mut w, movl(200.0, 0.0, 0.0, 0.0));
    a.advance(5.0, &mut w);
    assert!(a.alarms().contains(AlarmCode::PLAN_INVERSE_CALC));
    assert_eq!(
        current(&mut a, &mut w),
        bad,
        "the rejected move is consumed"
    );
    assert!(close_to(a.pose(), 259.104, 0.0, -8.485), "not executed");
    // The queue holds while the alarm is active; clearing it (ID 20) lets it run.
    let Reply::Alarms(alarms) = send(&mut a, &mut w, Command::GetAlarms) else {
        panic!()
    };
    assert_eq!(alarms.iter().collect::<Vec<_>>(), vec![AlarmCode(0x11)]);
    send(&mut a, &mut w, Command::ClearAlarms);
    assert!(a.alarms().is_empty());
    run_until(&mut a, &mut w, next);
}

#[test]
fn joint_limits_raise_their_own_alarms() {
    let (mut a, mut w) = (arm(ToolKind::Gripper), world(&[]));
    send(&mut a, &mut w, Command::QueueStart);
    queue(
        &mut a,
        &mut w,
        ptp(PtpMode::MovjXyz, -150.0, 20.0, 0.0, 0.0),
    );
    a.advance(1.0, &mut w);
    assert!(a.alarms().contains(AlarmCode(0x40)), "J1+: {}", a.alarms());
    send(&mut a, &mut w, Command::ClearAlarms);
    queue(
        &mut a,
        &mut w,
        ptp(PtpMode::MovjAngle, 0.0, 95.0, 10.0, 0.0),
    );
    a.advance(2.0, &mut w);
    assert!(a.alarms().contains(AlarmCode(0x42)), "J2+: {}", a.alarms());
    send(&mut a, &mut w, Command::ClearAlarms);
    queue(
        &mut a,
        &mut w,
        ptp(PtpMode::MovjAngleInc, 0.0, 0.0, -60.0, 0.0),
    );
    a.advance(3.0, &mut w);
    assert!(a.alarms().contains(AlarmCode(0x45)), "J3−: {}", a.alarms());
}

#[test]
fn homing_takes_simulated_time_and_clears_alarms() {
    let (mut a, mut w) = (arm(ToolKind::Gripper), world(&[]));
    send(&mut a, &mut w, Command::QueueStart);
    queue(&mut a, &mut w, movl(200.0, 40.0, 20.0, 30.0));
    a.advance(3.0, &mut w);
    a.raise_alarm(AlarmCode(0x50));
    let home = queue(
        &mut a,
        &mut w,
        Command::Home(firmware_protocol::params::HomeCmd { reserved: None }),
    );
    a.advance(3.0 + 5.0, &mut w);
    assert!(current(&mut a, &mut w) < home);
    assert!(a.alarms().is_empty());
    a.advance(3.0 + 12.1, &mut w);
    assert_eq!(current(&mut a, &mut w), home);
    assert_eq!(a.joints(), FACTORY_HOME);
    assert_eq!(
        send(&mut a, &mut w, Command::GetHomeStatus),
        Reply::HomeStatus(true)
    );
}

/// Suction cup over cube 1 (centre 200, 0; top face at arm z −40).
fn suction_at(dx: f64, tilt_deg: f64) -> (Arm, World, Vec<ArmEvent>) {
    let mut w = world(&[]);
    w.cubes.push(cube(1, [200.0, 0.0, 5.0], 0.0, tilt_deg));
    let mut a = arm(ToolKind::SuctionCup);
    send(&mut a, &mut w, Command::QueueStart);
    let top = w.cubes[0].top_face().1.z + w.stage_z_mm;
    queue(&mut a, &mut w, movl(200.0 + dx, 0.0, top + 5.0, 0.0));
    queue(&mut a, &mut w, suction(true));
    let down = queue(&mut a, &mut w, movl(200.0 + dx, 0.0, top, 0.0));
    run_until(&mut a, &mut w, down);
    let events = events(&mut a);
    (a, w, events)
}

#[test]
fn suction_takes_a_cube_within_its_radius() {
    let (a, w, events) = suction_at(1.5, 0.0);
    assert_eq!(a.held(), Some(1));
    assert_eq!(w.cubes[0].place, Place::Held);
    assert!(
        events.contains(&ArmEvent::Pick {
            id: 1,
            tool: ToolKind::SuctionCup
        }),
        "{events:?}"
    );
}

#[test]
fn suction_misses_off_centre_and_tilted_faces() {
    let (a, w, events) = suction_at(2.5, 0.0);
    assert_eq!(a.held(), None);
    assert_eq!(w.cubes[0].place, Place::Bin);
    assert!(
        !events
            .iter()
            .any(|e| matches!(e, ArmEvent::Collision { .. })),
        "contact is not a collision: {events:?}"
    );
    let (a, _, _) = suction_at(0.0, 20.0);
    assert_eq!(a.held(), None, "20° tilt is past the 15° limit");
    let (a, _, _) = suction_at(0.0, 10.0);
    assert_eq!(a.held(), Some(1), "10° tilt is within it");
}

#[test]
fn a_held_cube_follows_the_tool_and_lands_in_the_tray() {
    let (mut a, mut w, _) = suction_at(0.0, 0.0);
    let tray = w.tray.centre_mm;
    let over = queue(
        &mut a,
        &mut w,
        ptp(PtpMode::JumpXyz, tray[0], tray[1], -20.0, 0.0),
    );
    a.advance(a.now() + 0.3, &mut w);
    let moving = w.cubes[0].centre();
    let tool = a.tool_frame(&w).translation.vector;
    // Taken on contact, within the contact band above the face.
    let contact = ToolGeometry::default().contact_mm;
    assert!(
        (moving.z - (tool.z - 5.0)).abs() <= contact && (moving.x - tool.x).abs() < 1e-6,
        "{moving:?} vs {tool:?}"
    );
    run_until(&mut a, &mut w, over);
    let release = queue(&mut a, &mut w, suction(false));
    run_until(&mut a, &mut w, release);
    assert_eq!(w.cubes[0].place, Place::Tray);
    assert_eq!(w.tray_count(), 1);
    assert!(
        (w.cubes[0].centre().z - 5.0).abs() < 1e-6,
        "rests on the stage"
    );
    assert!(a.take_world_changed());
    assert!(events(&mut a).iter().any(|e| matches!(
        e,
        ArmEvent::Release {
            id: 1,
            place: "tray",
            ..
        }
    )));
}

/// Gripper lowered around cube 1 at (200, 0) with yaw `yaw`, jaws at r = 0,
/// then closed.
fn grip(yaw: f64, neighbour: Option<[f64; 2]>) -> (Arm, Vec<ArmEvent>) {
    let mut cubes = vec![(1, [200.0, 0.0], yaw)];
    if let Some(xy) = neighbour {
        cubes.push((2, xy, 0.0));
    }
    let mut w = world(&cubes);
    let mut a = arm(ToolKind::Gripper);
    send(&mut a, &mut w, Command::QueueStart);
    queue(&mut a, &mut w, movl(200.0, 0.0, -20.0, 0.0));
    queue(&mut a, &mut w, movl(200.0, 0.0, -47.0, 0.0));
    let close = queue(&mut a, &mut w, gripper(true));
    run_until(&mut a, &mut w, close);
    let events = events(&mut a);
    (a, events)
}

#[test]
fn gripper_takes_an_aligned_cube() {
    let (a, events) = grip(4.0, None);
    assert_eq!(a.held(), Some(1), "{events:?}");
    // 90° turned is the other face pair.
    assert_eq!(grip(87.0, None).0.held(), Some(1));
}

#[test]
fn gripper_misses_a_misaligned_cube_and_its_jaws_hit_it() {
    let (a, events) = grip(30.0, None);
    assert_eq!(a.held(), None);
    assert!(
        events
            .iter()
            .any(|e| matches!(e, ArmEvent::Collision { ids, .. } if ids == &vec![1])),
        "{events:?}"
    );
}

#[test]
fn gripper_jaws_blocked_by_a_neighbour() {
    // Cube 2 lies beside cube 1 along the closing axis: the open jaw
    // comes down on it.
    let (a, events) = grip(0.0, Some([210.5, 0.0]));
    assert_eq!(a.held(), None, "{events:?}");
    assert!(
        events
            .iter()
            .any(|e| matches!(e, ArmEvent::Collision { ids, .. } if ids == &vec![2])),
        "{events:?}"
    );
    assert!(
        events.iter().any(|e| matches!(e, ArmEvent::Missed { miss: tool::Miss::Blocked { id: 1, by }, .. } if by == &vec![2])),
        "{events:?}"
    );
}

#[test]
fn jaws_beside_a_wall_hit_it_and_take_nothing() {
    // Cube 1's side lies 4 mm from the wall at x = 260: the open jaw (4 mm
    // thick, 5 mm out from the side) comes down into the wall.
    let mut w = world(&[(1, [251.0, 0.0], 0.0)]);
    let mut a = arm(ToolKind::Gripper);
    send(&mut a, &mut w, Command::QueueStart);
    queue(&mut a, &mut w, movl(251.0, 0.0, -20.0, 0.0));
    queue(&mut a, &mut w, movl(251.0, 0.0, -47.0, 0.0));
    let close = queue(&mut a, &mut w, gripper(true));
    run_until(&mut a, &mut w, close);
    let events = events(&mut a);
    assert_eq!(a.held(), None, "{events:?}");
    assert!(
        events
            .iter()
            .any(|e| matches!(e, ArmEvent::Collision { ids, wall: true, .. } if ids.is_empty())),
        "{events:?}"
    );
    assert!(
        events.iter().any(|e| matches!(
            e,
            ArmEvent::Missed {
                miss: tool::Miss::AgainstWall { id: 1 },
                ..
            }
        )),
        "{events:?}"
    );
    // Turned a quarter, the jaws close along the wall and take it.
    let frame = tool::tool_frame(251.0, 0.0, 3.0, 90.0);
    assert_eq!(
        tool::gripper_pick(&w, &frame, &ToolGeometry::default()),
        Ok(1)
    );
}

#[test]
fn pressing_into_the_stack_is_a_collision() {
    // Cube 2 reaches 1 mm into the cup's 3 mm radius (its side at y = 2).
    let mut w = world(&[(1, [200.0, 0.0], 0.0), (2, [200.0, 7.0], 0.0)]);
    w.cubes[1].pose.translation.vector.z = 15.0;
    let mut a = Arm::new(ArmConfig {
        tool: ToolKind::SuctionCup,
        geometry: ToolGeometry {
            push_aside: true,
            ..ToolGeometry::default()
        },
        ..ArmConfig::default()
    });
    send(&mut a, &mut w, Command::QueueStart);
    queue(&mut a, &mut w, movl(200.0, 0.0, -20.0, 0.0));
    // Down to 3 mm into cube 1's top face, past cube 2's side.
    let down = queue(&mut a, &mut w, movl(200.0, 0.0, -43.0, 0.0));
    run_until(&mut a, &mut w, down);
    let events = events(&mut a);
    let collided: Vec<u32> = events
        .iter()
        .filter_map(|e| match e {
            ArmEvent::Collision { ids, .. } => Some(ids.clone()),
            _ => None,
        })
        .flatten()
        .collect();
    assert!(collided.contains(&1) && collided.contains(&2), "{events:?}");
    assert!(
        w.cubes[1].centre().y > 7.4,
        "cube 2 pushed aside: {:?}",
        w.cubes[1].centre()
    );
    assert_eq!(
        w.cubes[0].centre().xy(),
        nalgebra::Point2::new(200.0, 0.0),
        "cube 1 is pressed, not pushed"
    );
}

#[test]
fn a_stalled_joint_never_completes_its_move() {
    let (mut a, mut w) = (arm(ToolKind::Gripper), world(&[]));
    send(&mut a, &mut w, Command::QueueStart);
    a.stall_joint(1);
    queue(&mut a, &mut w, movl(200.0, 40.0, 0.0, 0.0));
    a.advance(60.0, &mut w);
    assert_eq!(current(&mut a, &mut w), 0);
    assert_eq!(a.joints().0[1], FACTORY_HOME.0[1]);
}

#[test]
fn power_cycle_resets_the_firmware_and_drops_the_workpiece() {
    let (mut a, mut w, _) = suction_at(0.0, 0.0);
    a.raise_alarm(AlarmCode(0x20));
    let pose = a.pose();
    a.power_cycle(&mut w);
    assert_eq!(a.held(), None);
    assert_eq!(w.cubes[0].place, Place::Bin);
    assert!(a.alarms().is_empty());
    assert_eq!(current(&mut a, &mut w), 0);
    assert_eq!(a.pose(), pose);
}
