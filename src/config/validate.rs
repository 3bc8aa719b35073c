//! Range and consistency checks that run after parsing.

use std::fmt::Display;
use std::path::Path;

use super::{Config, Disparity, EndEffector};

/// The first value that failed a check, by dotted key path.
#[derive(Debug)]
pub struct Invalid {
    pub key: String,
    pub message: String,
}

fn invalid(key: &str, message: String) -> Invalid {
    Invalid {
        key: key.to_owned(),
        message,
    }
}

fn range<T: PartialOrd + Display>(key: &str, value: T, min: T, max: T) -> Result<(), Invalid> {
    // Written so that a NaN fails too.
    if min <= value && value <= max {
        Ok(())
    } else {
        Err(invalid(
            key,
            format!("must be between {min} and {max}, got {value}"),
        ))
    }
}

/// A cell-frame pose `[x, y, z, r]` (mm, deg) the arm can reach.
fn reachable_pose(key: &str, [x, y, z, r]: [f64; 4]) -> Result<(), Invalid> {
    let radius = x.hypot(y);
    if !(REACH_MM.0..=REACH_MM.1).contains(&radius) {
        return Err(invalid(
            key,
            format!(
                "({x}, {y}) is {radius:.1} mm from the arm's axis; the arm reaches {} to {} mm",
                REACH_MM.0, REACH_MM.1
            ),
        ));
    }
    range(&format!("{key}.z_mm"), z, Z_MM.0, Z_MM.1)?;
    range(&format!("{key}.r_deg"), r, -90.0, 90.0)
}

fn not_empty(key: &str, path: &Path) -> Result<(), Invalid> {
    if path.as_os_str().is_empty() {
        Err(invalid(key, "must not be empty".to_owned()))
    } else {
        Ok(())
    }
}

/// The Magician's reach around its base axis (dobot-protocol.md §5).
const REACH_MM: (f64, f64) = (85.0, 320.0);
/// The Magician's z range.
const Z_MM: (f64, f64) = (-170.0, 175.0);

/// At most this many sizes besides `workpiece.edge_mm`.
const MAX_OTHER_EDGES: usize = 3;

/// `workpiece.other_edges_mm`: few, in range, and told apart by more than
/// twice the edge tolerance from each other and from `edge_mm`.
fn check_other_edges(w: &super::Workpiece) -> Result<(), Invalid> {
    const KEY: &str = "workpiece.other_edges_mm";
    if w.other_edges_mm.len() > MAX_OTHER_EDGES {
        return Err(invalid(
            KEY,
            format!(
                "at most {MAX_OTHER_EDGES} sizes besides workpiece.edge_mm, got {}",
                w.other_edges_mm.len()
            ),
        ));
    }
    let apart = 2.0 * w.edge_tolerance_mm;
    for (i, &e) in w.other_edges_mm.iter().enumerate() {
        range(KEY, e, 1.0, 50.0)?;
        if let Some(near) = w.edges_mm().take(i + 1).find(|&o| (o - e).abs() <= apart) {
            return Err(invalid(
                KEY,
                format!(
                    "{e} is within twice workpiece.edge_tolerance_mm ({apart}) of the configured edge {near}: the sizes cannot be told apart"
                ),
            ));
        }
    }
    Ok(())
}

pub fn check(c: &Config) -> Result<(), Invalid> {
    not_empty("arm.serial", &c.arm.serial)?;
    let t = &c.arm.timeouts;
    range("arm.timeouts.read_ms", t.read_ms, 1, 60_000)?;
    range("arm.timeouts.read_retries", t.read_retries, 0, 10)?;
    range("arm.timeouts.write_ms", t.write_ms, 1, 60_000)?;
    range("arm.timeouts.home_ms", t.home_ms, 1_000, 120_000)?;
    range(
        "arm.timeouts.motion_margin_ms",
        t.motion_margin_ms,
        0,
        60_000,
    )?;
    range("arm.timeouts.poll_ms", t.poll_ms, 10, 5_000)?;
    range("arm.timeouts.reconnect_ms", t.reconnect_ms, 10, 60_000)?;
    range("arm.timeouts.motion_factor", t.motion_factor, 1.0, 10.0)?;
    range("arm.timeouts.alarm_poll_ms", t.alarm_poll_ms, 10, 60_000)?;

    let cam = &c.cameras;
    not_empty("cameras.left", &cam.left)?;
    not_empty("cameras.right", &cam.right)?;
    range("cameras.width", cam.width, 16, 8_192)?;
    range("cameras.height", cam.height, 16, 8_192)?;
    // A Bayer mosaic (and YUYV's pixel pairs) needs even sizes.
    for (key, size) in [("cameras.width", cam.width), ("cameras.height", cam.height)] {
        if !size.is_multiple_of(2) {
            return Err(invalid(key, format!("must be even, got {size}")));
        }
    }
    range(
        "cameras.pairing_tolerance_us",
        cam.pairing_tolerance_us,
        1,
        1_000_000,
    )?;

    not_empty("calibration.file", &c.calibration.file)?;

    let w = &c.workpiece;
    range("workpiece.edge_mm", w.edge_mm, 1.0, 50.0)?;
    range(
        "workpiece.edge_tolerance_mm",
        w.edge_tolerance_mm,
        0.0,
        w.edge_mm / 2.0,
    )?;
    range(
        "workpiece.position_tolerance_mm",
        w.position_tolerance_mm,
        0.1,
        w.edge_mm,
    )?;
    check_other_edges(w)?;
    let (smallest, largest) = w
        .edges_mm()
        .fold((f64::MAX, f64::MIN), |(lo, hi), e| (lo.min(e), hi.max(e)));

    let g = &c.gripper;
    range("gripper.jaw_width_mm", g.jaw_width_mm, 0.5, 50.0)?;
    range("gripper.jaw_depth_mm", g.jaw_depth_mm, 0.5, 50.0)?;
    range("gripper.jaw_height_mm", g.jaw_height_mm, 0.5, 100.0)?;
    range("gripper.opening_mm", g.opening_mm, 1.0, 100.0)?;
    range("gripper.max_angle_deg", g.max_angle_deg, 0.0, 180.0)?;
    if c.arm.end_effector == EndEffector::Gripper && g.opening_mm <= largest {
        return Err(invalid(
            "gripper.opening_mm",
            format!(
                "must exceed the largest workpiece edge ({largest}) for the jaws to close around it, got {}",
                g.opening_mm
            ),
        ));
    }

    let s = &c.suction;
    range("suction.cup_diameter_mm", s.cup_diameter_mm, 0.5, 50.0)?;
    range("suction.clearance_mm", s.clearance_mm, 0.0, 20.0)?;
    range("suction.max_tilt_deg", s.max_tilt_deg, 0.0, 60.0)?;
    if c.arm.end_effector == EndEffector::Suction && s.cup_diameter_mm > smallest {
        return Err(invalid(
            "suction.cup_diameter_mm",
            format!(
                "must not exceed the smallest workpiece edge ({smallest}) for the cup to seal on a top face, got {}",
                s.cup_diameter_mm
            ),
        ));
    }

    let v = &c.speeds;
    range("speeds.velocity_ratio", v.velocity_ratio, 1.0, 100.0)?;
    range(
        "speeds.acceleration_ratio",
        v.acceleration_ratio,
        1.0,
        100.0,
    )?;
    range("speeds.jump_height_mm", v.jump_height_mm, 0.0, 100.0)?;
    range("speeds.jump_z_limit_mm", v.jump_z_limit_mm, Z_MM.0, Z_MM.1)?;

    let b = &c.budgets;
    let stages = [
        ("budgets.capture_ms", b.capture_ms),
        ("budgets.rectify_ms", b.rectify_ms),
        ("budgets.stereo_ms", b.stereo_ms),
        ("budgets.segment_ms", b.segment_ms),
        ("budgets.fuse_ms", b.fuse_ms),
        ("budgets.plan_ms", b.plan_ms),
    ];
    for (key, ms) in stages {
        range(key, ms, 1, 60_000)?;
    }
    let sum: u32 = stages.iter().map(|(_, ms)| ms).sum();
    range("budgets.cycle_ms", b.cycle_ms, sum, 600_000)?;

    let st = &c.stereo;
    if let Disparity::Band { min, max } = st.disparity {
        if min >= max || max - min > 512 {
            return Err(invalid(
                "stereo.disparity",
                format!("must be \"auto\" or [min, max] with min < max and max - min <= 512, got [{min}, {max}]"),
            ));
        }
    }
    range("stereo.p1", st.p1, 1, 1_000)?;
    // Path costs are stored in a byte: the matcher takes at most MAX_P2.
    range(
        "stereo.p2",
        st.p2,
        st.p1.saturating_add(1),
        crate::vision::stereo::MAX_P2,
    )?;
    if st.flat_step > 0 {
        range("stereo.flat_p1", st.flat_p1, 1, 1_000)?;
        range(
            "stereo.flat_p2",
            st.flat_p2,
            st.flat_p1,
            crate::vision::stereo::MAX_P2,
        )?;
    }
    range("stereo.uniqueness", st.uniqueness, 0, 100)?;

    range("fusion.bin_width_mm", c.fusion.bin_width_mm, 0.05, 5.0)?;
    range(
        "fusion.min_valid_pixels",
        c.fusion.min_valid_pixels,
        1,
        1_000_000,
    )?;
    range("fusion.min_confidence", c.fusion.min_confidence, 0.0, 1.0)?;

    if let Some(tty) = &c.console.tty {
        not_empty("console.tty", tty)?;
    }
    range("console.baud", c.console.baud, 1_200, 4_000_000)?;
    crate::console::auth::check_hash(&c.console.pin_hash)
        .map_err(|err| invalid("console.pin_hash", err.to_string()))?;

    not_empty("service.state_dir", &c.service.state_dir)?;

    let (pl, pk) = (&c.place, &c.park);
    reachable_pose("place", [pl.x_mm, pl.y_mm, pl.z_mm, pl.r_deg])?;
    reachable_pose("park", [pk.x_mm, pk.y_mm, pk.z_mm, pk.r_deg])?;

    let cell = &c.cell;
    range("cell.max_grasp_attempts", cell.max_grasp_attempts, 1, 20)?;
    range(
        "cell.max_nothing_pickable",
        cell.max_nothing_pickable,
        1,
        100,
    )?;
    range("cell.max_overruns", cell.max_overruns, 1, 10_000)?;
    range("cell.tool_settle_ms", cell.tool_settle_ms, 0, 10_000)?;
    range(
        "cell.approach_clearance_mm",
        cell.approach_clearance_mm,
        0.0,
        100.0,
    )?;
    range("cell.watchdog_ms", cell.watchdog_ms, 10, 60_000)?;
    let ct = &cell.timeouts;
    for (key, ms) in [
        ("cell.timeouts.boot_ms", ct.boot_ms),
        ("cell.timeouts.motion_ms", ct.motion_ms),
        ("cell.timeouts.tool_ms", ct.tool_ms),
        ("cell.timeouts.frame_ms", ct.frame_ms),
        ("cell.timeouts.perceive_ms", ct.perceive_ms),
        ("cell.timeouts.plan_ms", ct.plan_ms),
    ] {
        range(key, ms, 10, 600_000)?;
    }

    let bin = &c.bin;
    range(
        "bin.size_mm",
        bin.size_mm[0].min(bin.size_mm[1]),
        10.0,
        400.0,
    )?;
    range(
        "bin.size_mm",
        bin.size_mm[0].max(bin.size_mm[1]),
        10.0,
        400.0,
    )?;
    range("bin.wall_mm", bin.wall_mm, 0.0, 200.0)?;
    let [x, y] = bin.centre_mm;
    let radius = x.hypot(y);
    if !(REACH_MM.0..=REACH_MM.1).contains(&radius) {
        return Err(invalid(
            "bin.centre_mm",
            format!(
                "({x}, {y}) is {radius:.1} mm from the arm's axis; the arm reaches {} to {} mm",
                REACH_MM.0, REACH_MM.1
            ),
        ));
    }

    not_empty("segment.model", &c.segment.model)?;
    range("segment.min_score", c.segment.min_score, 0.0, 1.0)?;

    // iceoryx2 service names are 1 to 255 bytes.
    let len = c.ipc.service.len();
    if !(1..=255).contains(&len) {
        return Err(invalid(
            "ipc.service",
            format!("must be 1 to 255 bytes long, got {len} bytes"),
        ));
    }
    Ok(())
}
