//! The plan as the reference prints it (`No | x | y | z | EL | angle |
//! contacts`, the chosen row marked) and as JSON lines, one object per row.

use std::fmt;

use super::contacts::Turn;
use super::select::{doubt, pose_measured, Choice, Status, Why};
use super::{Plan, Row};
use crate::vision::instance::CubeClass;

/// x, y and angle, where the plan measured them ([`pose_measured`]).
fn reported_pose(row: &Row) -> [Option<f32>; 3] {
    match row.face() {
        Some(f) if pose_measured(row) => {
            [Some(f.centre_mm[0]), Some(f.centre_mm[1]), row.angle_deg]
        }
        _ => [None; 3],
    }
}

fn opt(v: Option<f32>, width: usize) -> String {
    v.map_or_else(|| format!("{:>width$}", "-"), |v| format!("{v:>width$.1}"))
}

/// Write the plan table: x, y in the cell frame and z above the stage (mm,
/// one decimal), EL the estimated layer, angle in the cell frame [0, 90).
/// x, y and angle are `-` where the plan did not measure them
/// ([`pose_measured`]). Unpickable rows say why after the contacts; the
/// chosen row ends with `<- pick` and the turn to make. Without a pick, a
/// last line says why.
pub fn write_table(plan: &Plan, out: &mut impl fmt::Write) -> fmt::Result {
    writeln!(out, "No  |   x mm |   y mm |  z mm | EL | angle | contacts")?;
    for (i, row) in plan.rows.iter().enumerate() {
        let face = row.face();
        let [x, y, angle] = reported_pose(row);
        let contacts = row
            .contacts
            .as_ref()
            .map_or("-".to_string(), |c| c.to_string());
        let el = row.layer.map_or("-".to_string(), |l| l.to_string());
        write!(
            out,
            "{:<3} | {} | {} | {} | {el:>2} | {} | {contacts}",
            row.no,
            opt(x, 6),
            opt(y, 6),
            opt(face.map(|f| f.z_mm), 5),
            opt(angle, 5),
        )?;
        match (&plan.choice, row.status) {
            (Choice::Pick(p), _) if p.row == i => {
                write!(out, "  <- pick")?;
                if let Some((turn, jaw)) = p.turn {
                    let way = if turn == Turn::Clockwise { "cw" } else { "ccw" };
                    write!(out, " (turn {way} to {jaw:.1} deg)")?;
                }
            }
            // The contacts say why a blocked row waits; say too why its
            // pose is not given.
            (_, Status::Unpickable(Why::Blocked)) => match doubt(row) {
                Some(why) if row.face().is_some() => write!(out, "  ({why})")?,
                _ => {}
            },
            (_, Status::Pickable { .. }) => {}
            (_, Status::Unpickable(why)) => write!(out, "  ({why})")?,
        }
        writeln!(out)?;
    }
    if let Choice::None(why) = &plan.choice {
        writeln!(out, "{why}")?;
    }
    Ok(())
}

/// The table as a string.
pub fn table(plan: &Plan) -> String {
    let mut s = String::new();
    write_table(plan, &mut s).expect("writing to a String cannot fail");
    s
}

/// One row of the JSON-lines form.
#[derive(Debug, serde::Serialize)]
pub struct JsonRow {
    pub no: u32,
    /// The segmenter's class.
    pub class: CubeClass,
    /// The edge the plan uses (the configured one, see [`Row::edge_mm`]).
    pub edge_mm: f32,
    /// x, y and angle only where the plan measured them ([`pose_measured`]).
    pub x_mm: Option<f32>,
    pub y_mm: Option<f32>,
    pub z_mm: Option<f32>,
    pub layer: Option<u32>,
    pub angle_deg: Option<f32>,
    pub tilt_deg: Option<f32>,
    pub confidence: Option<f32>,
    pub valid_pixels: Option<usize>,
    /// Visible length along the face's two edges, mm.
    pub visible_mm: Option<[f32; 2]>,
    /// The image angle: how many face edges' lines agree with it (edge
    /// histogram only).
    pub edge_lines: Option<u8>,
    pub contacts: Option<String>,
    /// `pickable` or the reason it is not.
    pub status: String,
    pub picked: bool,
    /// For the chosen row with the gripper: the turn and the jaw angle.
    pub turn: Option<Turn>,
    pub jaw_angle_deg: Option<f32>,
}

impl JsonRow {
    pub fn new(plan: &Plan, index: usize) -> Self {
        let row: &Row = &plan.rows[index];
        let face = row.face();
        let [x_mm, y_mm, angle_deg] = reported_pose(row);
        let pick = match &plan.choice {
            Choice::Pick(p) if p.row == index => Some(p),
            _ => None,
        };
        let valid_pixels = match row.depth {
            crate::vision::fuse::FaceDepth::Fused(f) => Some(f.valid_pixels),
            crate::vision::fuse::FaceDepth::Flagged(_) => None,
        };
        Self {
            no: row.no,
            class: row.class,
            edge_mm: row.edge_mm,
            x_mm,
            y_mm,
            z_mm: face.map(|f| f.z_mm),
            layer: row.layer,
            angle_deg,
            tilt_deg: face.map(|f| f.tilt_deg),
            confidence: face.map(|f| f.confidence),
            valid_pixels,
            visible_mm: row.visible.map(|v| v.lengths_mm),
            edge_lines: row.image_angle.ok().and_then(|a| a.lines),
            contacts: row.contacts.as_ref().map(|c| c.to_string()),
            status: row.status.to_string(),
            picked: pick.is_some(),
            turn: pick.and_then(|p| p.turn).map(|t| t.0),
            jaw_angle_deg: pick.and_then(|p| p.turn).map(|t| t.1),
        }
    }
}

/// Write the plan as JSON lines, one object per row ([`JsonRow`]).
pub fn write_json_lines(plan: &Plan, out: &mut impl std::io::Write) -> std::io::Result<()> {
    for i in 0..plan.rows.len() {
        serde_json::to_writer(&mut *out, &JsonRow::new(plan, i))?;
        out.write_all(b"\n")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::centre::Visible;
    use crate::plan::contacts::{Contacts, Thing, Touched};
    use crate::plan::select::{NoPick, Pick};
    use crate::vision::angle::EdgeAngle;
    use crate::vision::fuse::{DepthFlag, FaceDepth, FusedFace};

    fn plan() -> Plan {
        let face = |x, y, z| {
            FaceDepth::Fused(FusedFace {
                z_mm: z,
                centre_mm: [x, y],
                centre_px: [0.0; 2],
                centre_disp16: 1000,
                tilt_deg: 1.0,
                valid_pixels: 900,
                mask_pixels: 1000,
                confidence: 0.8,
            })
        };
        let mut ccw = Touched::default();
        ccw.add(Thing::Workpiece(5));
        let mut blocked = Touched::default();
        blocked.add(Thing::Workpiece(4));
        let whole = Visible {
            lengths_mm: [10.0; 2],
            mask_mm2: 100.0,
        };
        let row = |no, depth, layer, angle_deg, contacts, status| Row {
            no,
            class: CubeClass::Edge10,
            edge_mm: 10.0,
            depth,
            layer,
            visible: Some(whole),
            image_angle: Ok(EdgeAngle {
                deg: 0.0,
                edge: [[0.0; 2]; 2],
                lines: Some(4),
                sides_px: [None; 4],
            }),
            angle_deg,
            contacts,
            status,
        };
        let free = Contacts::Gripper {
            cw: Touched::default(),
            ccw: Touched::default(),
        };
        let flag = DepthFlag::TooFewDepths {
            valid_pixels: 4,
            mask_pixels: 800,
            required: 30,
        };
        Plan {
            rows: vec![
                row(
                    3,
                    face(196.04, 43.0, 21.0),
                    Some(2),
                    Some(54.0),
                    Some(Contacts::Gripper {
                        cw: Touched::default(),
                        ccw,
                    }),
                    Status::Pickable { free_ways: 1 },
                ),
                row(
                    4,
                    face(202.0, 61.0, 31.0),
                    Some(3),
                    Some(83.0),
                    Some(free),
                    Status::Pickable { free_ways: 2 },
                ),
                row(
                    6,
                    FaceDepth::Flagged(flag),
                    None,
                    None,
                    None,
                    Status::Unpickable(Why::NoDepth(flag)),
                ),
                Row {
                    visible: Some(Visible {
                        lengths_mm: [4.0, 10.0],
                        mask_mm2: 40.0,
                    }),
                    ..row(
                        7,
                        face(190.0, 50.0, 11.0),
                        Some(1),
                        Some(30.0),
                        Some(Contacts::Gripper {
                            cw: blocked.clone(),
                            ccw: blocked,
                        }),
                        Status::Unpickable(Why::Blocked),
                    )
                },
            ],
            choice: Choice::Pick(Pick {
                row: 1,
                no: 4,
                turn: Some((Turn::Clockwise, -83.0)),
            }),
        }
    }

    #[test]
    fn table_like_the_reference() {
        let want = "\
No  |   x mm |   y mm |  z mm | EL | angle | contacts
3   |  196.0 |   43.0 |  21.0 |  2 |  54.0 | cc:5
4   |  202.0 |   61.0 |  31.0 |  3 |  83.0 | no  <- pick (turn cw to -83.0 deg)
6   |      - |      - |     - |  - |     - | -  (too little depth: 4 of 800 px valid, 30 needed)
7   |      - |      - |  11.0 |  1 |     - | c:4 or cc:4  (centre uncertain: 4.0 x 10.0 mm visible of a 10 mm face)
";
        assert_eq!(table(&plan()), want);
        let mut p = plan();
        p.choice = Choice::None(NoPick::EmptyBin);
        assert!(table(&p).ends_with("no workpiece detected\n"));
    }

    #[test]
    fn json_lines_one_object_per_row() {
        let mut out = Vec::new();
        write_json_lines(&plan(), &mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 4);
        assert_eq!(lines[0]["contacts"], "cc:5");
        assert_eq!(lines[1]["picked"], true);
        assert_eq!(lines[1]["turn"], "Clockwise");
        assert_eq!(lines[1]["layer"], 3);
        assert_eq!(lines[2]["z_mm"], serde_json::Value::Null);
        assert_eq!(
            lines[2]["status"],
            "too little depth: 4 of 800 px valid, 30 needed"
        );
        // A pose the plan did not measure is not given.
        assert_eq!(lines[3]["z_mm"], 11.0);
        for key in ["x_mm", "y_mm", "angle_deg"] {
            assert_eq!(lines[3][key], serde_json::Value::Null, "{key}");
        }
    }
}
