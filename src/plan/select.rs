//! Pick selection (method.md A.8): which workpiece to take now, or why
//! none can be taken. Never a blind pick: a workpiece is only a candidate
//! when its depth, its tilt, its angle (for the gripper), its centre (the
//! whole face is in view) and its contacts are all known and fine.
//!
//! Order among the candidates:
//! 1. highest layer first (the reference takes the top layer);
//! 2. then contact-free both ways before free one way only (a free turn in
//!    either direction leaves a margin for error in the angle);
//! 3. then the highest fusion confidence (the best measured depth);
//! 4. then nearest the bin centre (away from the walls);
//! 5. then the lowest number, so that the choice is deterministic.
//!
//! When every top-layer workpiece is blocked, a free workpiece of a lower
//! layer is taken: the contact check has shown nothing is on or beside it
//! within the tool's reach, and taking it often frees the top.

use std::fmt;

use super::centre::shows_whole_face;
use super::contacts::{turns, Contacts, Turn};
use super::{Row, Tool};
use crate::vision::angle::{EdgeAngle, MIN_LINES};
use crate::vision::fuse::DepthFlag;
use twin::arm::kinematics::Unreachable;

/// Why a workpiece cannot be taken now.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Why {
    /// The face has no trustworthy depth.
    NoDepth(DepthFlag),
    /// The gripper needs the face angle and none was found.
    NoAngle,
    /// The angle rests on fewer than [`MIN_LINES`] of the face's sides.
    WeakAngle { lines: u8 },
    /// The visible part does not show one whole face at its angle (partly
    /// hidden, or a mask past the face): its centre is not measured
    /// ([`super::centre::shows_whole_face`]).
    CentreUncertain { visible_mm: [f32; 2], edge_mm: f32 },
    /// The face's extent could not be measured, so neither is its centre.
    NoExtent,
    /// The face is tilted past the tool's limit.
    Tilted { tilt_deg: f32, limit_deg: f32 },
    /// Every way of taking it touches another workpiece.
    Blocked,
    /// The gripper's jaws do not fit this size of cube.
    ToolDoesNotFit,
    /// The cell gave up on the workpiece at this place after failed grasps.
    Skipped,
    /// The arm cannot make the moves of taking it (set by the cell, which
    /// knows the arm: [`crate::controller::reach`]).
    OutOfReach(Unreachable),
}

impl fmt::Display for Why {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Why::NoDepth(DepthFlag::TooFewDepths {
                valid_pixels,
                mask_pixels,
                required,
            }) => write!(
                f,
                "too little depth: {valid_pixels} of {mask_pixels} px valid, {required} needed"
            ),
            Why::NoDepth(DepthFlag::NoPlane { .. }) => f.write_str("too little depth: no plane"),
            Why::NoDepth(DepthFlag::Spread {
                confidence,
                required,
            }) => write!(
                f,
                "depth spread: {:.0} % of the depths at the face's height, {:.0} % needed",
                confidence * 100.0,
                required * 100.0
            ),
            Why::NoDepth(DepthFlag::Steep {
                tilt_deg,
                limit_deg,
            }) => write!(
                f,
                "not a top face: depths on a plane tilted {tilt_deg:.0} deg, a top face at most {limit_deg:.0}"
            ),
            Why::NoDepth(DepthFlag::OnlyNearBorder {
                inside,
                required,
                margin_px: [mx, my],
            }) => write!(
                f,
                "too little depth: {inside} at the face's height {mx} x {my} px inside the mask's border, {required} needed"
            ),
            Why::NoDepth(DepthFlag::BelowTopFaces { z_mm, min_mm }) => write!(
                f,
                "not the face's depth: {z_mm:.1} mm above the stage, no top face under {min_mm:.1}"
            ),
            Why::NoDepth(DepthFlag::TiltedUncut {
                z_mm,
                tilt_deg,
                limit_deg,
            }) => write!(
                f,
                "not the face's depth: {z_mm:.1} mm, between layers, tilted {tilt_deg:.0} deg (limit {limit_deg:.0}), on a face that nothing higher cuts short"
            ),
            Why::NoDepth(DepthFlag::HigherInside {
                z_mm,
                higher,
                at_height,
            }) => write!(
                f,
                "two heights: {at_height} depths inside the mask at {z_mm:.1} mm, {higher} a layer or more higher"
            ),
            Why::NoDepth(DepthFlag::OnNeighboursFace { no }) => {
                write!(f, "not the face's depth: its depths lie on {no}")
            }
            Why::NoDepth(DepthFlag::CentreUnmapped) => {
                f.write_str("too little depth: centre unmapped")
            }
            Why::NoAngle => f.write_str("no angle"),
            Why::WeakAngle { lines } => write!(
                f,
                "weak angle: {lines} face edge(s) agree, {MIN_LINES} needed"
            ),
            Why::CentreUncertain {
                visible_mm: [a, b],
                edge_mm,
            } => write!(
                f,
                "centre uncertain: {a:.1} x {b:.1} mm visible of a {edge_mm} mm face"
            ),
            Why::NoExtent => f.write_str("centre not measured: the face's extent is unknown"),
            Why::Tilted {
                tilt_deg,
                limit_deg,
            } => write!(f, "tilted {tilt_deg:.0} deg, limit {limit_deg:.0}"),
            Why::Blocked => f.write_str("blocked"),
            Why::ToolDoesNotFit => f.write_str("the gripper does not fit this cube"),
            Why::Skipped => f.write_str("given up after failed grasps"),
            Why::OutOfReach(why) => write!(f, "out of the arm's reach: {why}"),
        }
    }
}

/// A row's verdict.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Status {
    /// Can be taken; `free_ways` is 2 when the gripper may turn either way
    /// (always 1 for the suction cup).
    Pickable {
        free_ways: u8,
    },
    Unpickable(Why),
}

impl fmt::Display for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Status::Pickable { .. } => f.write_str("pickable"),
            Status::Unpickable(why) => why.fmt(f),
        }
    }
}

/// The chosen workpiece and how to take it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Pick {
    /// Index into the plan's rows.
    pub row: usize,
    /// The workpiece's number.
    pub no: u32,
    /// Gripper only: which way to turn, and the jaw orientation to turn to
    /// (cell frame, degrees).
    pub turn: Option<(Turn, f32)>,
}

/// Why nothing is picked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum NoPick {
    /// No workpiece was detected.
    EmptyBin,
    /// Every workpiece is unpickable; how many for each reason.
    Unpickable {
        blocked: usize,
        tilted: usize,
        no_depth: usize,
        no_angle: usize,
        weak_angle: usize,
        /// Partly hidden, not one face, or of unknown extent.
        centre_uncertain: usize,
        tool_does_not_fit: usize,
        skipped: usize,
        out_of_reach: usize,
    },
}

impl NoPick {
    /// How many workpieces were unpickable for each reason, with the
    /// reason's words; all 0 for an empty bin.
    pub fn reasons(&self) -> [(usize, &'static str); 9] {
        const WORDS: [&str; 9] = [
            "blocked",
            "tilted past the tool's limit",
            "too little depth",
            "no angle",
            "a weak angle",
            "partly hidden or not one face",
            "too big or small for the gripper",
            "given up after failed grasps",
            "out of the arm's reach",
        ];
        let counts = match *self {
            NoPick::EmptyBin => [0; 9],
            NoPick::Unpickable {
                blocked,
                tilted,
                no_depth,
                no_angle,
                weak_angle,
                centre_uncertain,
                tool_does_not_fit,
                skipped,
                out_of_reach,
            } => [
                blocked,
                tilted,
                no_depth,
                no_angle,
                weak_angle,
                centre_uncertain,
                tool_does_not_fit,
                skipped,
                out_of_reach,
            ],
        };
        std::array::from_fn(|k| (counts[k], WORDS[k]))
    }
}

impl fmt::Display for NoPick {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if *self == NoPick::EmptyBin {
            return f.write_str("no workpiece detected");
        }
        let parts = self.reasons();
        let total: usize = parts.iter().map(|p| p.0).sum();
        f.write_str("nothing can be picked safely:")?;
        for (i, (n, what)) in parts.iter().filter(|p| p.0 > 0).enumerate() {
            let sep = if i == 0 { " " } else { ", " };
            write!(f, "{sep}{n} of {total} {what}")?;
        }
        Ok(())
    }
}

/// The outcome of selection.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Choice {
    Pick(Pick),
    None(NoPick),
}

impl Default for Choice {
    fn default() -> Self {
        Choice::None(NoPick::EmptyBin)
    }
}

impl Choice {
    /// Number of the chosen workpiece.
    pub fn picked(&self) -> Option<u32> {
        match self {
            Choice::Pick(p) => Some(p.no),
            Choice::None(_) => None,
        }
    }
}

/// The verdict on one row, given its depth, angle and contacts.
pub fn status(row: &Row, tool: &Tool) -> Status {
    let face = match row.depth {
        crate::vision::fuse::FaceDepth::Fused(face) => face,
        crate::vision::fuse::FaceDepth::Flagged(flag) => {
            return Status::Unpickable(Why::NoDepth(flag))
        }
    };
    let limit_deg = tool.max_tilt_deg();
    if let Tool::Gripper(g) = tool {
        if !g.fits(row.edge_mm) {
            return Status::Unpickable(Why::ToolDoesNotFit);
        }
    }
    if face.tilt_deg > limit_deg {
        return Status::Unpickable(Why::Tilted {
            tilt_deg: face.tilt_deg,
            limit_deg,
        });
    }
    // Blocked first: a partly hidden face is most often under its occluder.
    match &row.contacts {
        None => Status::Unpickable(Why::NoAngle),
        Some(c) if c.free_ways() == 0 => Status::Unpickable(Why::Blocked),
        Some(c) => match doubt(row) {
            Some(why) => Status::Unpickable(why),
            None => Status::Pickable {
                free_ways: c.free_ways(),
            },
        },
    }
}

/// Why the plan doubts a row's angle or centre, if it does: the angle
/// rests on too few face edges, the face's extent is unknown, or the
/// visible part is not one whole face ([`shows_whole_face`]). The tool
/// needs both; a doubted row is still an obstacle at its estimated place,
/// but the plan does not report that estimate ([`pose_measured`]).
pub fn doubt(row: &Row) -> Option<Why> {
    if let Ok(EdgeAngle {
        lines: Some(lines), ..
    }) = row.image_angle
    {
        if lines < MIN_LINES {
            return Some(Why::WeakAngle { lines });
        }
    }
    let Some(visible) = row.visible else {
        return Some(Why::NoExtent);
    };
    (!shows_whole_face(&visible, row.edge_mm)).then_some(Why::CentreUncertain {
        visible_mm: visible.lengths_mm,
        edge_mm: row.edge_mm,
    })
}

/// Whether the plan measured the row's pose: x, y and angle. The table and
/// the JSON lines give them only then, as the reference gives an angle only
/// where it measured one; the estimate that places a doubted row as an
/// obstacle is not reported, so that no printed position is a guess.
pub fn pose_measured(row: &Row) -> bool {
    doubt(row).is_none()
}

/// Choose among the rows (statuses already set); see the module docs for
/// the order.
pub fn choose(rows: &[Row], tool: &Tool, bin_centre_mm: [f32; 2]) -> Choice {
    if rows.is_empty() {
        return Choice::None(NoPick::EmptyBin);
    }
    let key = |row: &Row| {
        let face = row.face().expect("pickable rows have a face");
        let free = match row.status {
            Status::Pickable { free_ways } => free_ways,
            Status::Unpickable(_) => 0,
        };
        let [x, y] = face.centre_mm;
        let dist = (x - bin_centre_mm[0]).hypot(y - bin_centre_mm[1]);
        (row.layer.unwrap_or(0), free, face.confidence, dist, row.no)
    };
    let best = rows
        .iter()
        .enumerate()
        .filter(|(_, r)| matches!(r.status, Status::Pickable { .. }))
        .min_by(|(_, a), (_, b)| {
            let (ka, kb) = (key(a), key(b));
            kb.0.cmp(&ka.0)
                .then(kb.1.cmp(&ka.1))
                .then(kb.2.total_cmp(&ka.2))
                .then(ka.3.total_cmp(&kb.3))
                .then(ka.4.cmp(&kb.4))
        });
    let Some((index, row)) = best else {
        let count = |f: fn(&Why) -> bool| {
            rows.iter()
                .filter(|r| matches!(r.status, Status::Unpickable(w) if f(&w)))
                .count()
        };
        return Choice::None(NoPick::Unpickable {
            blocked: count(|w| matches!(w, Why::Blocked)),
            tilted: count(|w| matches!(w, Why::Tilted { .. })),
            no_depth: count(|w| matches!(w, Why::NoDepth(_))),
            no_angle: count(|w| matches!(w, Why::NoAngle)),
            weak_angle: count(|w| matches!(w, Why::WeakAngle { .. })),
            centre_uncertain: count(|w| matches!(w, Why::CentreUncertain { .. } | Why::NoExtent)),
            tool_does_not_fit: count(|w| matches!(w, Why::ToolDoesNotFit)),
            skipped: count(|w| matches!(w, Why::Skipped)),
            out_of_reach: count(|w| matches!(w, Why::OutOfReach(_))),
        });
    };
    let turn = match (tool, &row.contacts, row.angle_deg) {
        (Tool::Gripper(g), Some(Contacts::Gripper { cw, ccw }), Some(angle)) => {
            let (by_cw, by_ccw) = turns(g.jaw_angle_deg, angle);
            // Both free: the shorter turn (clockwise on a tie).
            let clockwise = cw.is_empty() && (!ccw.is_empty() || by_cw <= by_ccw);
            Some(match clockwise {
                true => (Turn::Clockwise, g.jaw_angle_deg - by_cw),
                false => (Turn::CounterClockwise, g.jaw_angle_deg + by_ccw),
            })
        }
        _ => None,
    };
    Choice::Pick(Pick {
        row: index,
        no: row.no,
        turn,
    })
}

/// [`choose`], then `accept` on the choice: a pick it refuses is ruled out
/// with the reason it gives (the cell's own, such as the arm's reach) and
/// the next best is chosen, until one is accepted or none is left.
pub fn choose_accepted<T>(
    rows: &mut [Row],
    tool: &Tool,
    bin_centre_mm: [f32; 2],
    mut accept: impl FnMut(&Row, &Pick) -> Result<T, Why>,
) -> (Choice, Result<T, NoPick>) {
    loop {
        let choice = choose(rows, tool, bin_centre_mm);
        let pick = match choice {
            Choice::Pick(pick) => pick,
            Choice::None(why) => return (choice, Err(why)),
        };
        match accept(&rows[pick.row], &pick) {
            Ok(accepted) => return (choice, Ok(accepted)),
            Err(why) => rows[pick.row].status = Status::Unpickable(why),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::plan::centre::Visible;
    use crate::plan::contacts::{GripperParams, SuctionParams, Thing, Touched};
    use crate::vision::angle::AngleFailure;
    use crate::vision::fuse::{FaceDepth, FusedFace};
    use crate::vision::instance::CubeClass;

    /// A located 10 mm face at angle 30 deg; `contacts` is "cw|ccw" ids.
    pub(crate) fn row(no: u32, layer: u32, confidence: f32, x: f32, contacts: &str) -> Row {
        let face = FusedFace {
            z_mm: layer as f32 * 10.0,
            centre_mm: [x, 0.0],
            centre_px: [0.0; 2],
            centre_disp16: 1000,
            tilt_deg: 0.0,
            valid_pixels: 100,
            mask_pixels: 100,
            confidence,
        };
        let touched = |s: &str| {
            let mut t = Touched::default();
            for id in s.split(',').filter(|s| !s.is_empty()) {
                t.add(Thing::Workpiece(id.parse().unwrap()));
            }
            t
        };
        let (cw, ccw) = contacts.split_once('|').unwrap();
        Row {
            no,
            class: CubeClass::Edge10,
            edge_mm: 10.0,
            depth: FaceDepth::Fused(face),
            layer: Some(layer),
            visible: Some(Visible {
                lengths_mm: [10.0, 10.0],
                mask_mm2: 100.0,
            }),
            image_angle: Ok(EdgeAngle {
                deg: 30.0,
                edge: [[0.0; 2], [1.0, 0.0]],
                lines: Some(4),
                sides_px: [None; 4],
            }),
            angle_deg: Some(30.0),
            contacts: Some(Contacts::Gripper {
                cw: touched(cw),
                ccw: touched(ccw),
            }),
            status: Status::Pickable { free_ways: 0 },
        }
    }

    fn decide(mut rows: Vec<Row>, tool: &Tool) -> (Vec<Row>, Choice) {
        for r in &mut rows {
            r.status = status(r, tool);
        }
        let choice = choose(&rows, tool, [0.0, 0.0]);
        (rows, choice)
    }

    fn gripper() -> Tool {
        Tool::Gripper(GripperParams::default())
    }

    #[test]
    fn order_layer_then_free_ways_then_confidence_then_centre() {
        let g = gripper();
        // Layer beats everything.
        let (_, c) = decide(
            vec![row(0, 1, 1.0, 0.0, "|"), row(1, 2, 0.5, 50.0, "3|")],
            &g,
        );
        assert_eq!(c.picked(), Some(1));
        // Same layer: free both ways beats free one way.
        let (_, c) = decide(
            vec![row(0, 2, 1.0, 0.0, "3|"), row(1, 2, 0.5, 50.0, "|")],
            &g,
        );
        assert_eq!(c.picked(), Some(1));
        // Then confidence, then distance to the bin centre.
        let (_, c) = decide(
            vec![row(0, 2, 0.8, 0.0, "|"), row(1, 2, 0.9, 50.0, "|")],
            &g,
        );
        assert_eq!(c.picked(), Some(1));
        let (_, c) = decide(
            vec![row(0, 2, 0.9, 30.0, "|"), row(1, 2, 0.9, -20.0, "|")],
            &g,
        );
        assert_eq!(c.picked(), Some(1));
        // A blocked top-layer piece gives way to a free one below.
        let (rows, c) = decide(
            vec![row(0, 3, 1.0, 0.0, "1|2"), row(1, 1, 0.5, 0.0, "|")],
            &g,
        );
        assert_eq!(rows[0].status, Status::Unpickable(Why::Blocked));
        assert_eq!(c.picked(), Some(1));
    }

    #[test]
    fn turn_goes_the_free_way_or_the_short_way() {
        let g = gripper();
        // Jaws at 0, face at 30: counter-clockwise is 30 deg, clockwise 60.
        let (_, c) = decide(vec![row(0, 1, 1.0, 0.0, "|")], &g);
        let Choice::Pick(p) = c else { panic!() };
        assert_eq!(p.turn, Some((Turn::CounterClockwise, 30.0)));
        let (_, c) = decide(vec![row(0, 1, 1.0, 0.0, "|4")], &g);
        let Choice::Pick(p) = c else { panic!() };
        assert_eq!(p.turn, Some((Turn::Clockwise, -60.0)));
    }

    #[test]
    fn nothing_pickable_says_why() {
        let g = gripper();
        let (_, c) = decide(vec![], &g);
        assert_eq!(c, Choice::None(NoPick::EmptyBin));
        let mut tilted = row(1, 2, 1.0, 0.0, "|");
        if let FaceDepth::Fused(f) = &mut tilted.depth {
            f.tilt_deg = 30.0;
        }
        let mut no_angle = row(2, 2, 1.0, 0.0, "|");
        no_angle.image_angle = Err(AngleFailure::TooFewCorners { corners: 1 });
        no_angle.angle_deg = None;
        no_angle.contacts = None;
        let mut no_depth = row(3, 1, 1.0, 0.0, "|");
        no_depth.depth = FaceDepth::Flagged(DepthFlag::TooFewDepths {
            valid_pixels: 3,
            mask_pixels: 400,
            required: 30,
        });
        // The top layer's free pieces, each doubted: one angle read from a
        // single face edge, one face partly hidden.
        let mut weak = row(4, 3, 1.0, 0.0, "|");
        weak.image_angle = Ok(EdgeAngle {
            lines: Some(1),
            ..weak.image_angle.unwrap()
        });
        let mut hidden = row(5, 3, 1.0, 0.0, "|");
        hidden.visible = Some(Visible {
            lengths_mm: [10.2, 6.1],
            mask_mm2: 62.0,
        });
        let rows = vec![
            row(0, 2, 1.0, 0.0, "1|1"),
            tilted,
            no_angle,
            no_depth,
            weak,
            hidden,
        ];
        let (rows, c) = decide(rows, &g);
        assert_eq!(
            c,
            Choice::None(NoPick::Unpickable {
                blocked: 1,
                tilted: 1,
                no_depth: 1,
                no_angle: 1,
                weak_angle: 1,
                centre_uncertain: 1,
                tool_does_not_fit: 0,
                skipped: 0,
                out_of_reach: 0,
            })
        );
        let Choice::None(why) = c else { panic!() };
        assert_eq!(
            why.to_string(),
            "nothing can be picked safely: 1 of 6 blocked, 1 of 6 tilted past the tool's limit, \
             1 of 6 too little depth, 1 of 6 no angle, 1 of 6 a weak angle, \
             1 of 6 partly hidden or not one face"
        );
        assert_eq!(
            rows[4].status.to_string(),
            "weak angle: 1 face edge(s) agree, 2 needed"
        );
        assert_eq!(
            rows[5].status.to_string(),
            "centre uncertain: 10.2 x 6.1 mm visible of a 10 mm face"
        );
        assert_eq!(
            rows[3].status.to_string(),
            "too little depth: 3 of 400 px valid, 30 needed"
        );
        // The suction cup's tilt limit is its own.
        let s = Tool::Suction(SuctionParams {
            max_tilt_deg: 40.0,
            ..SuctionParams::default()
        });
        let mut r = row(0, 1, 1.0, 0.0, "|");
        if let FaceDepth::Fused(f) = &mut r.depth {
            f.tilt_deg = 30.0;
        }
        r.contacts = Some(Contacts::Suction {
            touched: Touched::default(),
        });
        let (_, c) = decide(vec![r], &s);
        assert_eq!(c.picked(), Some(0));
    }

    /// The cell refuses the best pick (out of the arm's reach): it is ruled
    /// out with that reason and the next best is chosen; with every pick
    /// refused, the plan counts why.
    #[test]
    fn a_refused_pick_gives_way_to_the_next_best() {
        let g = gripper();
        let (mut rows, _) = decide(vec![row(1, 2, 1.0, 0.0, "|"), row(2, 1, 1.0, 0.0, "|")], &g);
        let far = Why::OutOfReach(Unreachable::OutOfWorkspace);
        let refuse_1 = |r: &Row, p: &Pick| if r.no == 1 { Err(far) } else { Ok(p.no) };
        let (choice, taken) = choose_accepted(&mut rows, &g, [0.0; 2], refuse_1);
        assert_eq!(taken, Ok(2));
        assert_eq!(choice.picked(), Some(2));
        assert_eq!(rows[0].status, Status::Unpickable(far));
        let (choice, taken) = choose_accepted(&mut rows, &g, [0.0; 2], |_, _| Err::<(), _>(far));
        let Choice::None(why @ NoPick::Unpickable { out_of_reach, .. }) = choice else {
            panic!("{choice:?}");
        };
        assert_eq!(out_of_reach, 2);
        assert_eq!(taken, Err(why));
    }
}
