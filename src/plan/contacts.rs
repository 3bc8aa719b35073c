//! Contact estimation (method.md A.7): would the tool touch another
//! workpiece while taking this one?
//!
//! All geometry is in the cell frame (mm, z up), angles counter-clockwise
//! seen from above.
//!
//! Gripper model. Two jaws, each a box `jaw_depth_mm` thick along the closing
//! axis, `jaw_width_mm` wide across it and `jaw_height_mm` tall, open to an
//! inner gap of `opening_mm`. The cell turns the jaws in the air, during the
//! jump to above the target (`JumpXyz` carries the rotation), clockwise or
//! counter-clockwise from their current orientation to the nearest one that
//! faces a pair of the cube's faces; they descend open at that angle until
//! their tips are `grasp_depth_mm` below the top face, then close. So each
//! direction is one grasp, and it touches what lies in the space the jaws
//! fill from the faces they close on out to their open outer side. (The
//! reference turns over a range of angle Theta beside the target; here that
//! range is crossed above the bin, where nothing stands. Sessions up to 16
//! checked the turn at grasp depth, which the cell never makes, and left a
//! gripper cell stuck beside any neighbour within the jaws' turning circle.)
//! The jaws must open wider than the target's edge ([`GripperParams::fits`]).
//!
//! Suction model. A cup of `cup_diameter_mm` comes straight down onto the
//! centre of the top face; it touches any other workpiece that reaches
//! within `clearance_mm` of the cup's cylinder, laterally or from above.
//!
//! The bin's walls stand in the way of either tool like a workpiece does
//! ([`Bin::walls`]): a cube beside a wall is taken by the jaws closing along
//! it, or not at all.

use std::fmt;

/// Gripper geometry and current jaw orientation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperParams {
    pub jaw_width_mm: f32,
    pub jaw_depth_mm: f32,
    pub jaw_height_mm: f32,
    /// Inner distance between the open jaws.
    pub opening_mm: f32,
    /// How far below the top face the jaw tips go.
    pub grasp_depth_mm: f32,
    /// Safety margin added around the jaws.
    pub clearance_mm: f32,
    /// Current orientation of the closing axis in the cell frame, degrees.
    pub jaw_angle_deg: f32,
    /// Largest face tilt the jaws can still grasp, degrees.
    pub max_tilt_deg: f32,
}

impl Default for GripperParams {
    fn default() -> Self {
        // DOBOT Magician gripper kit: jaws open to about 27 mm.
        Self {
            jaw_width_mm: 8.0,
            jaw_depth_mm: 3.0,
            jaw_height_mm: 18.0,
            opening_mm: 18.0,
            grasp_depth_mm: 3.0,
            clearance_mm: 0.5,
            jaw_angle_deg: 0.0,
            max_tilt_deg: 15.0,
        }
    }
}

impl GripperParams {
    /// The dimensions must be positive numbers.
    pub fn check(&self) -> Result<(), ContactError> {
        let positive = [
            ("jaw_width_mm", self.jaw_width_mm),
            ("jaw_depth_mm", self.jaw_depth_mm),
            ("jaw_height_mm", self.jaw_height_mm),
            ("opening_mm", self.opening_mm),
            ("grasp_depth_mm", self.grasp_depth_mm),
        ];
        match positive.into_iter().find(|(_, v)| v.is_nan() || *v <= 0.0) {
            Some((name, value)) => Err(ContactError::Param { name, value }),
            None => Ok(()),
        }
    }

    /// Whether the jaws can take a cube of `edge_mm`: open, they must clear
    /// its edge (plus clearance) as they come down beside its faces, and the
    /// grasp must end above the cube's bottom.
    pub fn fits(&self, edge_mm: f32) -> bool {
        let need = edge_mm + 2.0 * self.clearance_mm;
        self.opening_mm > need && self.grasp_depth_mm < edge_mm
    }
}

/// Suction cup geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SuctionParams {
    pub cup_diameter_mm: f32,
    pub clearance_mm: f32,
    /// Largest face tilt the cup still seals on, degrees.
    pub max_tilt_deg: f32,
}

impl Default for SuctionParams {
    fn default() -> Self {
        Self {
            cup_diameter_mm: 4.0,
            clearance_mm: 0.5,
            max_tilt_deg: 20.0,
        }
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ContactError {
    #[error("tool parameter {name} = {value} is out of range")]
    Param { name: &'static str, value: f32 },
}

/// Ground-plan shape of a workpiece.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Footprint {
    /// A rectangle of half extents `half` along its own axes, turned by
    /// `angle_deg`: a face's square, or the space its mask covers.
    Rect { half: [f32; 2], angle_deg: f32 },
    /// A disc, for a workpiece whose orientation is unknown: its
    /// circumscribed circle.
    Disc { radius: f32 },
}

impl Footprint {
    pub fn square(edge: f32, angle_deg: f32) -> Footprint {
        Footprint::Rect {
            half: [edge / 2.0; 2],
            angle_deg,
        }
    }
}

/// What stands in the way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Thing {
    /// A workpiece, by its plan row's number.
    Workpiece(u32),
    Wall,
}

/// Another workpiece, or a wall, as an obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    pub what: Thing,
    pub centre: [f32; 2],
    pub footprint: Footprint,
    /// Vertical extent `[bottom, top]`, mm above the stage. An obstacle of
    /// unknown height is `[-inf, inf]`.
    pub z: [f32; 2],
}

/// The target to take.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    pub centre: [f32; 2],
    /// Top-face height.
    pub z_mm: f32,
    /// Face angle in the cell frame, degrees (any representative mod 90).
    pub angle_deg: f32,
    /// Edge of the face: the jaws close on faces this far apart.
    pub edge_mm: f32,
}

/// The bin as the tools meet it, in the cell frame: its floor (centre and
/// size, mm) and the height of its walls above the stage (0: none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bin {
    pub centre_mm: [f32; 2],
    pub size_mm: [f32; 2],
    pub wall_mm: f32,
}

/// How far out from the floor's edge a wall obstacle reaches: further than
/// any tool does, so that only the wall's inner face matters.
const WALL_SLAB_MM: f32 = 100.0;

impl Bin {
    /// The walls as obstacles: a slab from each edge of the floor outwards,
    /// from below the stage up to the rim. None when the walls have no
    /// height.
    pub fn walls(&self) -> impl Iterator<Item = Obstacle> + '_ {
        let [cx, cy] = self.centre_mm;
        let [hx, hy] = self.size_mm.map(|s| s / 2.0);
        let d = WALL_SLAB_MM / 2.0;
        let slabs = [
            ([cx + hx + d, cy], [d, hy + 2.0 * d]),
            ([cx - hx - d, cy], [d, hy + 2.0 * d]),
            ([cx, cy + hy + d], [hx + 2.0 * d, d]),
            ([cx, cy - hy - d], [hx + 2.0 * d, d]),
        ];
        let walled = self.wall_mm > 0.0;
        slabs
            .into_iter()
            .filter(move |_| walled)
            .map(|(centre, half)| Obstacle {
                what: Thing::Wall,
                centre,
                footprint: Footprint::Rect {
                    half,
                    angle_deg: 0.0,
                },
                z: [f32::NEG_INFINITY, self.wall_mm],
            })
    }
}

/// Up to this many touched workpieces are named; more are counted.
pub const MAX_NAMED: usize = 16;

/// The workpieces one way of taking a target would touch.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Touched {
    ids: heapless::Vec<u32, MAX_NAMED>,
    unnamed: usize,
    wall: bool,
}

impl Touched {
    /// Adds `thing` once: a workpiece can stand in the way as its face and
    /// as its mask, and two walls meet at a corner.
    pub(crate) fn add(&mut self, thing: Thing) {
        match thing {
            Thing::Wall => self.wall = true,
            Thing::Workpiece(id) if self.ids.contains(&id) => {}
            Thing::Workpiece(id) => {
                if self.ids.push(id).is_err() {
                    self.unnamed += 1;
                }
            }
        }
    }

    pub fn is_empty(&self) -> bool {
        self.ids.is_empty() && !self.wall
    }

    pub fn ids(&self) -> &[u32] {
        &self.ids
    }
}

impl fmt::Display for Touched {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, id) in self.ids.iter().enumerate() {
            write!(f, "{}{id}", if i == 0 { "" } else { "," })?;
        }
        if self.unnamed > 0 {
            write!(f, ",+{}", self.unnamed)?;
        }
        if self.wall {
            write!(f, "{}wall", if self.ids.is_empty() { "" } else { "," })?;
        }
        Ok(())
    }
}

/// The contacts of one target, in the reference notation: `no` (free),
/// `c:3` (the grasp the jaws turn clockwise to would touch 3), `cc:5` (the
/// counter-clockwise one would touch 5), `c:4 or cc:0` (both ways touch: not picked now). Several
/// workpieces are comma separated (`c:2,7`), a bin wall is `wall`
/// (`c:2,wall`). The suction cup does not turn: `s:3` means the cup would
/// touch 3.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Contacts {
    Gripper { cw: Touched, ccw: Touched },
    Suction { touched: Touched },
}

impl Contacts {
    /// How many ways of taking the target touch nothing (0, 1 or 2).
    pub fn free_ways(&self) -> u8 {
        match self {
            Contacts::Gripper { cw, ccw } => u8::from(cw.is_empty()) + u8::from(ccw.is_empty()),
            Contacts::Suction { touched } => u8::from(touched.is_empty()),
        }
    }
}

impl fmt::Display for Contacts {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Contacts::Gripper { cw, ccw } => match (cw.is_empty(), ccw.is_empty()) {
                (true, true) => f.write_str("no"),
                (false, true) => write!(f, "c:{cw}"),
                (true, false) => write!(f, "cc:{ccw}"),
                (false, false) => write!(f, "c:{cw} or cc:{ccw}"),
            },
            Contacts::Suction { touched } if touched.is_empty() => f.write_str("no"),
            Contacts::Suction { touched } => write!(f, "s:{touched}"),
        }
    }
}

/// Which way the jaws turn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Turn {
    Clockwise,
    CounterClockwise,
}

/// The two turns from `from_deg` to the nearest orientation facing a pair of
/// faces of a cube at `face_deg`: `(clockwise, counter-clockwise)` amounts in
/// degrees, each in [0, 90); they sum to 90 unless both are 0.
pub fn turns(from_deg: f32, face_deg: f32) -> (f32, f32) {
    let cw = crate::vision::angle::fold90(from_deg - face_deg);
    let ccw = crate::vision::angle::fold90(face_deg - from_deg);
    (cw, ccw)
}

/// An oriented rectangle: centre, half extents along its own axes, angle.
#[derive(Debug, Clone, Copy)]
struct Rect {
    centre: [f32; 2],
    half: [f32; 2],
    angle: f32,
}

impl Rect {
    fn axes(&self) -> [[f32; 2]; 2] {
        let (s, c) = self.angle.sin_cos();
        [[c, s], [-s, c]]
    }

    /// Half the extent of the rectangle projected on unit vector `axis`.
    fn radius_along(&self, axis: [f32; 2]) -> f32 {
        let [a, b] = self.axes();
        self.half[0] * dot(a, axis).abs() + self.half[1] * dot(b, axis).abs()
    }

    /// Distance from `p` to the rectangle (0 inside).
    fn distance_to(&self, p: [f32; 2]) -> f32 {
        let d = [p[0] - self.centre[0], p[1] - self.centre[1]];
        let [a, b] = self.axes();
        let (u, v) = (
            dot(d, a).abs() - self.half[0],
            dot(d, b).abs() - self.half[1],
        );
        u.max(0.0).hypot(v.max(0.0))
    }
}

fn dot(a: [f32; 2], b: [f32; 2]) -> f32 {
    a[0] * b[0] + a[1] * b[1]
}

/// Separating-axis test of two oriented rectangles.
fn rects_overlap(p: &Rect, q: &Rect) -> bool {
    let d = [q.centre[0] - p.centre[0], q.centre[1] - p.centre[1]];
    p.axes()
        .into_iter()
        .chain(q.axes())
        .all(|axis| dot(d, axis).abs() <= p.radius_along(axis) + q.radius_along(axis))
}

fn touches(jaw: &Rect, obstacle: &Obstacle) -> bool {
    match obstacle.footprint {
        Footprint::Rect { half, angle_deg } => rects_overlap(
            jaw,
            &Rect {
                centre: obstacle.centre,
                half,
                angle: angle_deg.to_radians(),
            },
        ),
        Footprint::Disc { radius } => jaw.distance_to(obstacle.centre) <= radius,
    }
}

/// The space the two jaws fill taking `target` with the closing axis at
/// `deg`: from the faces they close on out to the open jaws' outer side,
/// grown by the clearance. It holds the open jaws as they descend, and what
/// they sweep closing (session 16: a neighbour a millimetre off the face is
/// missed by the open jaws and hit by the closing ones).
fn jaws(g: &GripperParams, target: &Target, deg: f32) -> [Rect; 2] {
    let a = deg.to_radians();
    let inner = target.edge_mm / 2.0;
    let outer = g.opening_mm / 2.0 + g.jaw_depth_mm;
    let offset = (inner + outer) / 2.0;
    let half = [
        (outer - inner) / 2.0 + g.clearance_mm,
        g.jaw_width_mm / 2.0 + g.clearance_mm,
    ];
    [1.0, -1.0].map(|side| Rect {
        centre: [
            target.centre[0] + side * offset * a.cos(),
            target.centre[1] + side * offset * a.sin(),
        ],
        half,
        angle: a,
    })
}

/// Gripper contacts of `target` among `obstacles` (the target itself must
/// not be among them).
pub fn gripper_contacts(g: &GripperParams, target: &Target, obstacles: &[Obstacle]) -> Contacts {
    let tip = target.z_mm - g.grasp_depth_mm;
    let jaw_z = [tip, tip + g.jaw_height_mm];
    let (cw_amount, ccw_amount) = turns(g.jaw_angle_deg, target.angle_deg);
    let grasp = |deg: f32| {
        let space = jaws(g, target, deg);
        let mut touched = Touched::default();
        for o in obstacles {
            let overlaps_z = o.z[1] > jaw_z[0] && o.z[0] < jaw_z[1];
            if overlaps_z && space.iter().any(|jaw| touches(jaw, o)) {
                touched.add(o.what);
            }
        }
        touched
    };
    Contacts::Gripper {
        cw: grasp(g.jaw_angle_deg - cw_amount),
        ccw: grasp(g.jaw_angle_deg + ccw_amount),
    }
}

/// Suction contacts of `target` among `obstacles`.
pub fn suction_contacts(s: &SuctionParams, target: &Target, obstacles: &[Obstacle]) -> Contacts {
    let cup = Rect {
        centre: target.centre,
        half: [0.0; 2],
        angle: 0.0,
    };
    let reach = s.cup_diameter_mm / 2.0 + s.clearance_mm;
    let mut touched = Touched::default();
    for o in obstacles {
        let above = o.z[1] > target.z_mm - s.clearance_mm;
        let near = match o.footprint {
            Footprint::Rect { half, angle_deg } => {
                let rect = Rect {
                    centre: o.centre,
                    half,
                    angle: angle_deg.to_radians(),
                };
                rect.distance_to(cup.centre) <= reach
            }
            Footprint::Disc { radius } => {
                let d = (o.centre[0] - cup.centre[0]).hypot(o.centre[1] - cup.centre[1]);
                d <= reach + radius
            }
        };
        if above && near {
            touched.add(o.what);
        }
    }
    Contacts::Suction { touched }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube(id: u32, x: f32, y: f32, top: f32, angle_deg: f32) -> Obstacle {
        Obstacle {
            what: Thing::Workpiece(id),
            centre: [x, y],
            footprint: Footprint::square(10.0, angle_deg),
            z: [top - 10.0, top],
        }
    }

    fn target(angle_deg: f32) -> Target {
        Target {
            centre: [0.0, 0.0],
            z_mm: 10.0,
            angle_deg,
            edge_mm: 10.0,
        }
    }

    #[test]
    fn notation() {
        let t = |ids: &[u32]| {
            let mut t = Touched::default();
            ids.iter().for_each(|&i| t.add(Thing::Workpiece(i)));
            t
        };
        let g = |cw: &[u32], ccw: &[u32]| {
            Contacts::Gripper {
                cw: t(cw),
                ccw: t(ccw),
            }
            .to_string()
        };
        assert_eq!(g(&[], &[]), "no");
        assert_eq!(g(&[3], &[]), "c:3");
        assert_eq!(g(&[], &[5]), "cc:5");
        assert_eq!(g(&[4], &[0]), "c:4 or cc:0");
        assert_eq!(g(&[2, 7], &[]), "c:2,7");
        let many: Vec<u32> = (0..20).collect();
        assert!(g(&many, &[]).ends_with(",15,+4"));
        let s = Contacts::Suction { touched: t(&[3]) };
        assert_eq!(s.to_string(), "s:3");
        assert_eq!(s.free_ways(), 0);
        let mut walled = t(&[2]);
        walled.add(Thing::Wall);
        walled.add(Thing::Wall);
        assert_eq!(
            Contacts::Gripper {
                cw: walled,
                ccw: t(&[])
            }
            .to_string(),
            "c:2,wall"
        );
    }

    /// A cube 4 mm off the wall at x = 60 (a floor from -60 to 60): the
    /// jaws closing across the wall reach into it, those closing along it
    /// do not. In a corner both do. The cup on the face's centre clears it.
    #[test]
    fn a_wall_beside_the_cube_blocks_the_jaws_that_close_across_it() {
        let bin = Bin {
            centre_mm: [0.0, 0.0],
            size_mm: [120.0, 120.0],
            wall_mm: 20.0,
        };
        let walls: Vec<Obstacle> = bin.walls().collect();
        // From 45 deg the jaws turn clockwise to close along x, across the
        // wall, and counter-clockwise to close along y.
        let g = GripperParams {
            jaw_angle_deg: 45.0,
            ..GripperParams::default()
        };
        let beside = Target {
            centre: [51.0, 0.0],
            ..target(0.0)
        };
        let c = gripper_contacts(&g, &beside, &walls);
        assert_eq!(c.to_string(), "c:wall");
        assert_eq!(c.free_ways(), 1);
        let corner = Target {
            centre: [51.0, 51.0],
            ..target(0.0)
        };
        assert_eq!(
            gripper_contacts(&g, &corner, &walls).to_string(),
            "c:wall or cc:wall"
        );
        let s = SuctionParams::default();
        assert_eq!(suction_contacts(&s, &corner, &walls).to_string(), "no");
        let flat = Bin {
            wall_mm: 0.0,
            ..bin
        };
        assert_eq!(flat.walls().count(), 0);
    }

    #[test]
    fn turn_amounts() {
        assert_eq!(turns(0.0, 30.0), (60.0, 30.0));
        assert_eq!(turns(0.0, 80.0), (10.0, 80.0));
        assert_eq!(turns(10.0, 100.0), (0.0, 0.0));
    }

    #[test]
    fn isolated_cube_is_free() {
        let g = GripperParams::default();
        g.check().unwrap();
        let far = [
            cube(1, 40.0, 0.0, 10.0, 0.0),
            cube(2, 0.0, -40.0, 20.0, 10.0),
        ];
        assert_eq!(gripper_contacts(&g, &target(30.0), &far).to_string(), "no");
    }

    #[test]
    fn lower_layer_neighbour_is_below_the_jaws() {
        let g = GripperParams::default();
        // In the jaw path but one layer down: its top (10 mm) is below the
        // jaw tips (17 mm).
        let low = [cube(1, 15.0, 0.0, 10.0, 0.0)];
        let on_layer_2 = Target {
            z_mm: 20.0,
            ..target(0.0)
        };
        assert_eq!(gripper_contacts(&g, &on_layer_2, &low).to_string(), "no");
    }

    /// The jaws start at 0 deg and turn in the air, so a neighbour where
    /// they start blocks only the grasp that ends there too.
    #[test]
    fn a_neighbour_at_the_start_angle_blocks_only_the_grasp_there() {
        let g = GripperParams::default();
        // Target at 30 deg: the grasps are at -60 deg (clockwise) and
        // 30 deg. A cube centred at 15 mm on the x axis is 13 mm off the
        // -60 deg axis, beyond the jaws' 4.5 mm half width with clearance.
        let obstacles = [cube(4, 15.0, 0.0, 10.0, 0.0)];
        assert_eq!(
            gripper_contacts(&g, &target(30.0), &obstacles).to_string(),
            "cc:4"
        );
        // A cube that stands in both grasps.
        let both = [cube(4, 0.0, 0.0, 10.0, 0.0)];
        let c = gripper_contacts(&g, &target(30.0), &both);
        assert_eq!(c.to_string(), "c:4 or cc:4");
        assert_eq!(c.free_ways(), 0);
    }

    /// A 5 mm target with a 5 mm neighbour 0.5 mm off its face along the
    /// closing axis (x from 3 to 8 mm): the open jaws (9 to 12 mm, grown by
    /// the clearance) miss it, but closing on the faces they sweep into it,
    /// so the grasp is blocked (random-5mm-seed3 in the twin). Beyond the
    /// open jaws it is free.
    #[test]
    fn a_neighbour_in_the_closing_path_blocks() {
        let g = GripperParams::default();
        let small = Target {
            edge_mm: 5.0,
            ..target(0.0)
        };
        let five = |x| Obstacle {
            footprint: Footprint::square(5.0, 0.0),
            ..cube(2, x, 0.0, 10.0, 0.0)
        };
        let closing = gripper_contacts(&g, &small, &[five(5.5)]);
        assert_eq!(closing.to_string(), "c:2 or cc:2");
        assert_eq!(
            gripper_contacts(&g, &small, &[five(16.0)]).to_string(),
            "no"
        );
    }

    #[test]
    fn turning_direction_decides() {
        let g = GripperParams::default();
        // Target at 40 deg: clockwise the jaws turn to -50 deg, counter-
        // clockwise to 40 deg. A small cube 12.5 mm out at polar angle
        // 45 deg is in the counter-clockwise grasp only, one at -32 deg in
        // the clockwise one only.
        let at = |id, deg: f32| {
            let r = 12.5f32;
            let (s, c) = deg.to_radians().sin_cos();
            Obstacle {
                what: Thing::Workpiece(id),
                centre: [r * c, r * s],
                footprint: Footprint::Disc { radius: 1.0 },
                z: [0.0, 10.0],
            }
        };
        let ccw_only = gripper_contacts(&g, &target(40.0), &[at(5, 45.0)]);
        assert_eq!(ccw_only.to_string(), "cc:5");
        assert_eq!(ccw_only.free_ways(), 1);
        let cw_only = gripper_contacts(&g, &target(40.0), &[at(3, -32.0)]);
        assert_eq!(cw_only.to_string(), "c:3");
        // At 5 deg it is between the start (0 deg) and the
        // counter-clockwise grasp: the jaws pass it above the bin, turning
        // on the way there, and come down with it 7.2 mm off their axis.
        let passed = gripper_contacts(&g, &target(40.0), &[at(1, 5.0)]);
        assert_eq!(passed.to_string(), "no");
    }

    #[test]
    fn opening_must_clear_the_edge() {
        let g = GripperParams {
            opening_mm: 10.5,
            ..GripperParams::default()
        };
        assert!(!g.fits(10.0) && g.fits(5.0));
        let deep = GripperParams {
            grasp_depth_mm: 5.0,
            ..GripperParams::default()
        };
        assert!(deep.fits(10.0) && !deep.fits(5.0));
        let bad = GripperParams {
            jaw_depth_mm: 0.0,
            ..GripperParams::default()
        };
        assert_eq!(
            bad.check(),
            Err(ContactError::Param {
                name: "jaw_depth_mm",
                value: 0.0
            })
        );
    }

    #[test]
    fn suction_cup() {
        let s = SuctionParams::default();
        let t = target(0.0);
        // Same layer, faces 1 mm apart: the 4 mm cup on the target's centre
        // stays 6 mm away.
        assert_eq!(
            suction_contacts(&s, &t, &[cube(1, 11.0, 0.0, 10.0, 0.0)]).to_string(),
            "no"
        );
        // A cube lying half over the target, higher up.
        let over = [cube(2, 6.0, 0.0, 20.0, 0.0)];
        assert_eq!(suction_contacts(&s, &t, &over).to_string(), "s:2");
        // Unknown height and position close by: assumed in the way.
        let unknown = [Obstacle {
            what: Thing::Workpiece(7),
            centre: [3.0, 3.0],
            footprint: Footprint::Disc { radius: 3.0 },
            z: [f32::NEG_INFINITY, f32::INFINITY],
        }];
        assert_eq!(suction_contacts(&s, &t, &unknown).to_string(), "s:7");
    }
}
