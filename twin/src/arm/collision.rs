//! Collisions: the tool (cup or jaws) meeting a workpiece it is not holding,
//! including pressing down into the stack, or a bin wall.

use nalgebra::{Isometry3, Point3, Vector2, Vector3};

use super::tool::{cup_points, inside, jaw_points, ToolGeometry, ToolKind};
use crate::world::{Place, World};

/// The ids of the workpieces in the bin that the tool at `tool` meets.
/// `jaw_gap` is the gap between the gripper's jaws.
pub fn touching(
    world: &World,
    tool: &Isometry3<f64>,
    kind: ToolKind,
    jaw_gap: f64,
    g: &ToolGeometry,
) -> Vec<u32> {
    world
        .cubes
        .iter()
        .filter(|c| c.place == Place::Bin && near(c.centre(), tool, c.size_mm.max(), g))
        .filter(|c| tool_points(tool, kind, jaw_gap, g).any(|p| inside(c, &p, g.contact_mm)))
        .map(|c| c.id)
        .collect()
}

/// Whether the tool at `tool` presses into a bin wall.
pub fn meets_wall(
    world: &World,
    tool: &Isometry3<f64>,
    kind: ToolKind,
    jaw_gap: f64,
    g: &ToolGeometry,
) -> bool {
    tool_points(tool, kind, jaw_gap, g).any(|p| world.bin.in_wall(&p, g.contact_mm))
}

fn tool_points<'a>(
    tool: &'a Isometry3<f64>,
    kind: ToolKind,
    jaw_gap: f64,
    g: &'a ToolGeometry,
) -> Box<dyn Iterator<Item = Point3<f64>> + 'a> {
    match kind {
        ToolKind::SuctionCup => Box::new(cup_points(tool, g)),
        ToolKind::Gripper => Box::new(jaw_points(tool, jaw_gap, g)),
    }
}

/// A cheap bound before sampling: is the cube anywhere near the tool?
fn near(centre: Point3<f64>, tool: &Isometry3<f64>, edge: f64, g: &ToolGeometry) -> bool {
    let reach = edge + g.jaw_open_mm + 2.0 * g.jaw_thickness_mm + g.cup_radius_mm;
    let tip = tool.translation.vector;
    (centre.coords.xy() - tip.xy()).norm() <= reach
        && centre.z >= tip.z - edge
        && centre.z <= tip.z + g.body_length_mm + edge
}

/// Pushes workpiece `id` horizontally away from the tool axis until the
/// tool no longer meets it. Returns whether it moved. A workpiece the tool
/// presses on from above (its axis over the workpiece) stays put.
pub fn push_aside(
    world: &mut World,
    id: u32,
    tool: &Isometry3<f64>,
    kind: ToolKind,
    jaw_gap: f64,
    g: &ToolGeometry,
) -> bool {
    const STEP_MM: f64 = 0.5;
    const MAX_PUSH_MM: f64 = 30.0;
    let Some(cube) = world.cube_mut(id) else {
        return false;
    };
    let axis = cube
        .pose
        .inverse_transform_point(&Point3::from(tool.translation.vector));
    if axis.x.abs() < cube.size_mm.x / 2.0 && axis.y.abs() < cube.size_mm.y / 2.0 {
        return false;
    }
    let away = cube.centre().coords.xy() - tool.translation.vector.xy();
    let dir = if away.norm() > 1e-9 {
        away.normalize()
    } else {
        Vector2::x()
    };
    let mut moved = 0.0;
    while moved < MAX_PUSH_MM
        && tool_points(tool, kind, jaw_gap, g).any(|p| inside(cube, &p, g.contact_mm))
    {
        cube.pose.translation.vector += Vector3::new(dir.x, dir.y, 0.0) * STEP_MM;
        moved += STEP_MM;
    }
    moved > 0.0
}
