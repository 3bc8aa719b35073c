//! The end effectors: when a suction cup or a gripper takes a workpiece,
//! and where a released one comes to rest.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::world::{Cube, Place, World};

/// Which end effector is mounted. The Magician carries one at a time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ToolKind {
    SuctionCup,
    Gripper,
}

/// Tool geometry and grasp tolerances.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ToolGeometry {
    /// The cup takes a workpiece whose top-face centre is within this of
    /// the cup centre, horizontally.
    pub suction_radius_mm: f64,
    /// Either tool takes only a workpiece whose top face is tilted less
    /// than this.
    pub max_tilt_deg: f64,
    pub cup_radius_mm: f64,
    /// Height of the tool body above the tool point that can hit things.
    pub body_length_mm: f64,
    /// Distance within which the tool touches a face without pressing into
    /// it: closer than this is contact, deeper is a collision.
    pub contact_mm: f64,
    /// Gap between the open jaws.
    pub jaw_open_mm: f64,
    pub jaw_thickness_mm: f64,
    /// Jaw extent across the closing axis.
    pub jaw_width_mm: f64,
    /// The jaws grip only a face pair within this angle of the closing axis.
    pub jaw_angle_tolerance_deg: f64,
    /// ... and only a workpiece whose centre is this close to the tool axis.
    pub jaw_centre_tolerance_mm: f64,
    /// Whether a collision pushes the workpiece out of the tool's way.
    pub push_aside: bool,
}

/// The defaults are the cell's default `[gripper]` and `[suction]` sizes
/// (config/pickcell.toml), so a twin and a cell left at their defaults
/// agree on the tool.
impl Default for ToolGeometry {
    fn default() -> Self {
        ToolGeometry {
            suction_radius_mm: 2.0,
            max_tilt_deg: 15.0,
            cup_radius_mm: 3.0,
            body_length_mm: 30.0,
            contact_mm: 0.6,
            jaw_open_mm: 20.0,
            jaw_thickness_mm: 4.0,
            jaw_width_mm: 8.0,
            jaw_angle_tolerance_deg: 8.0,
            jaw_centre_tolerance_mm: 3.0,
            push_aside: false,
        }
    }
}

/// The tool point in the world frame (z above the stage) with the tool's
/// rotation r about z. The gripper's jaws close along the tool's x axis.
pub fn tool_frame(x: f64, y: f64, z_above_stage: f64, r_deg: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z_above_stage),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), r_deg.to_radians()),
    )
}

/// Why a tool actuation took nothing.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum Miss {
    /// Nothing under or between the tool.
    NothingThere,
    OffCentre {
        id: u32,
        offset_mm: f64,
    },
    Tilted {
        id: u32,
        tilt_deg: f64,
    },
    Misaligned {
        id: u32,
        angle_deg: f64,
    },
    TooWide {
        id: u32,
        width_mm: f64,
    },
    Blocked {
        id: u32,
        by: Vec<u32>,
    },
    /// The tool would press into a bin wall taking workpiece `id`.
    AgainstWall {
        id: u32,
    },
}

/// The workpiece the suction cup takes at `tool`, or why it takes none.
pub fn suction_pick(world: &World, tool: &Isometry3<f64>, g: &ToolGeometry) -> Result<u32, Miss> {
    let tip = Point3::from(tool.translation.vector);
    let mut best = Err(Miss::NothingThere);
    for cube in world.in_bin() {
        let (normal, face) = cube.top_face();
        // In contact: the tip is at the face height (within the contact
        // band) and over the face.
        if (tip.z - face.z).abs() > g.contact_mm || !over_face(cube, &tip, g.cup_radius_mm) {
            continue;
        }
        let offset = (tip.xy() - face.xy()).norm();
        let tilt = normal.z.clamp(-1.0, 1.0).acos().to_degrees();
        if offset > g.suction_radius_mm {
            best = Err(Miss::OffCentre {
                id: cube.id,
                offset_mm: offset,
            });
        } else if tilt > g.max_tilt_deg {
            best = Err(Miss::Tilted {
                id: cube.id,
                tilt_deg: tilt,
            });
        } else if cup_points(tool, g).any(|p| world.bin.in_wall(&p, g.contact_mm)) {
            return Err(Miss::AgainstWall { id: cube.id });
        } else {
            return Ok(cube.id);
        }
    }
    best
}

fn over_face(cube: &Cube, tip: &Point3<f64>, margin: f64) -> bool {
    let reach = cube.size_mm.max() / 2.0 * std::f64::consts::SQRT_2 + margin;
    (tip.xy() - cube.centre().xy()).norm() <= reach
}

/// The workpiece the closing gripper takes at `tool`, or why it takes none.
pub fn gripper_pick(world: &World, tool: &Isometry3<f64>, g: &ToolGeometry) -> Result<u32, Miss> {
    let tip = Point3::from(tool.translation.vector);
    let closing = tool.rotation * Vector3::x();
    let between = world.in_bin().find(|c| {
        let (_, top) = c.top_face();
        let bottom_z = 2.0 * c.centre().z - top.z;
        (c.centre().xy() - tip.xy()).norm() <= g.jaw_centre_tolerance_mm
            && tip.z < top.z
            && tip.z > bottom_z - g.contact_mm
    });
    let Some(cube) = between else {
        return Err(Miss::NothingThere);
    };
    let tilt = cube.tilt_deg();
    if tilt > g.max_tilt_deg {
        return Err(Miss::Tilted {
            id: cube.id,
            tilt_deg: tilt,
        });
    }
    // The side faces: the two cube axes that are most horizontal.
    let (top_axis, _) = (0..3)
        .map(|i| (i, (cube.pose.rotation * Vector3::ith(i, 1.0)).z.abs()))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap_or((2, 1.0));
    let side = (0..3)
        .filter(|&i| i != top_axis)
        .map(|i| {
            let n = cube.pose.rotation * Vector3::ith(i, 1.0);
            let cos = n
                .xy()
                .normalize()
                .dot(&closing.xy().normalize())
                .abs()
                .clamp(0.0, 1.0);
            (i, cos.acos().to_degrees())
        })
        .min_by(|a, b| a.1.total_cmp(&b.1));
    let Some((axis, angle)) = side else {
        return Err(Miss::NothingThere);
    };
    if angle > g.jaw_angle_tolerance_deg {
        return Err(Miss::Misaligned {
            id: cube.id,
            angle_deg: angle,
        });
    }
    let width = cube.size_mm[axis];
    if width > g.jaw_open_mm {
        return Err(Miss::TooWide {
            id: cube.id,
            width_mm: width,
        });
    }
    // The jaws sweep from open to the faces; anything in that space blocks.
    let mut by: Vec<u32> = Vec::new();
    let mut wall = false;
    for step in 0..=4 {
        let gap = g.jaw_open_mm + (width - g.jaw_open_mm) * step as f64 / 4.0;
        wall |= jaw_points(tool, gap, g).any(|p| world.bin.in_wall(&p, g.contact_mm));
        for other in world.in_bin().filter(|o| o.id != cube.id) {
            if !by.contains(&other.id)
                && jaw_points(tool, gap, g).any(|p| inside(other, &p, g.contact_mm))
            {
                by.push(other.id);
            }
        }
    }
    if !by.is_empty() {
        Err(Miss::Blocked { id: cube.id, by })
    } else if wall {
        Err(Miss::AgainstWall { id: cube.id })
    } else {
        Ok(cube.id)
    }
}

/// Sample points filling both jaws when they stand `gap` apart.
pub fn jaw_points<'a>(
    tool: &'a Isometry3<f64>,
    gap: f64,
    g: &'a ToolGeometry,
) -> impl Iterator<Item = Point3<f64>> + 'a {
    let half_t = g.jaw_thickness_mm / 2.0;
    let centre = gap / 2.0 + half_t;
    let heights = (g.body_length_mm / 1.5).ceil() as usize;
    [-1.0, 1.0].into_iter().flat_map(move |side| {
        (0..=heights).flat_map(move |k| {
            let z = g.body_length_mm * k as f64 / heights as f64;
            [-half_t, 0.0, half_t].into_iter().flat_map(move |dx| {
                [-0.5, 0.0, 0.5]
                    .into_iter()
                    .map(move |fy| tool * Point3::new(side * (centre + dx), fy * g.jaw_width_mm, z))
            })
        })
    })
}

/// Sample points filling the suction cup and its nozzle.
pub fn cup_points<'a>(
    tool: &'a Isometry3<f64>,
    g: &'a ToolGeometry,
) -> impl Iterator<Item = Point3<f64>> + 'a {
    let heights = (g.body_length_mm / 1.5).ceil() as usize;
    (0..=heights).flat_map(move |k| {
        let z = g.body_length_mm * k as f64 / heights as f64;
        (0..9).map(move |a| {
            let (radius, angle) = if a == 0 {
                (0.0, 0.0)
            } else {
                (g.cup_radius_mm, a as f64 * std::f64::consts::FRAC_PI_4)
            };
            tool * Point3::new(radius * angle.cos(), radius * angle.sin(), z)
        })
    })
}

/// Whether `p` lies inside the cube shrunk by `margin` on every side.
pub fn inside(cube: &Cube, p: &Point3<f64>, margin: f64) -> bool {
    let local = cube.pose.inverse_transform_point(p);
    (0..3).all(|i| local[i].abs() < cube.size_mm[i] / 2.0 - margin)
}

/// Lets a released workpiece fall straight down onto the stage or onto the
/// highest workpiece under it, and counts it in the tray if it lands there.
pub fn settle(world: &mut World, id: u32) {
    let Some(index) = world.cubes.iter().position(|c| c.id == id) else {
        return;
    };
    let dropped = world.cubes[index].clone();
    let (lo, hi) = xy_extent(&dropped);
    let half_height = (hi.z - lo.z) / 2.0;
    let support = world
        .cubes
        .iter()
        .filter(|c| c.id != id && c.place != Place::Held)
        .filter(|c| {
            let (clo, chi) = xy_extent(c);
            clo.x < hi.x
                && chi.x > lo.x
                && clo.y < hi.y
                && chi.y > lo.y
                && chi.z <= dropped.centre().z
        })
        .map(|c| xy_extent(c).1.z)
        .fold(0.0, f64::max);
    let cube = &mut world.cubes[index];
    cube.pose.translation.vector.z = support + half_height;
    let c = cube.centre();
    cube.place = if world.tray.contains_xy(c.x, c.y) {
        Place::Tray
    } else {
        Place::Bin
    };
}

/// The axis-aligned bounds of a cube.
fn xy_extent(cube: &Cube) -> (Point3<f64>, Point3<f64>) {
    let half = cube.size_mm / 2.0;
    let mut lo = Point3::new(f64::MAX, f64::MAX, f64::MAX);
    let mut hi = Point3::new(f64::MIN, f64::MIN, f64::MIN);
    for corner in 0..8 {
        let local = Point3::new(
            if corner & 1 == 0 { -half.x } else { half.x },
            if corner & 2 == 0 { -half.y } else { half.y },
            if corner & 4 == 0 { -half.z } else { half.z },
        );
        let p = cube.pose * local;
        lo = lo.inf(&p);
        hi = hi.sup(&p);
    }
    (lo, hi)
}
