//! The one world that the simulated arm and the simulated cameras share: a
//! workpiece the arm takes disappears from the next rendered frame.
//!
//! Coordinates are the cell frame (the arm's base frame: x forward, y left,
//! z up, mm) except that z is measured from the stage plane, as in the scene
//! files and the plan tables. `World::stage_z_mm` converts to arm z.

use nalgebra::{Isometry3, Point3, Vector3};

/// A surface defect of a hand-made cube.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Defect {
    BlackLine,
    Dent,
    ChippedCorner,
}

/// Where a workpiece is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Place {
    /// In the bin (or anywhere on the stage outside the tray).
    Bin,
    /// Held by the tool; its pose follows the tool.
    Held,
    /// Landed in the place tray.
    Tray,
}

/// One cubic workpiece.
#[derive(Clone, Debug, PartialEq)]
pub struct Cube {
    pub id: u32,
    /// Edge lengths along the cube's own x, y, z axes (a hand-made cube is
    /// slightly irregular), mm.
    pub size_mm: Vector3<f64>,
    /// Pose of the cube centre: cell-frame x, y and z above the stage.
    pub pose: Isometry3<f64>,
    pub colour: [u8; 3],
    pub defects: Vec<Defect>,
    pub place: Place,
}

impl Cube {
    /// The nominal edge (the mean of the three).
    pub fn edge_mm(&self) -> f64 {
        self.size_mm.sum() / 3.0
    }

    pub fn centre(&self) -> Point3<f64> {
        Point3::from(self.pose.translation.vector)
    }

    /// The face that points most upwards: (outward normal, centre).
    pub fn top_face(&self) -> (Vector3<f64>, Point3<f64>) {
        let (axis, normal) = (0..3)
            .map(|i| (i, self.pose.rotation * Vector3::ith(i, 1.0)))
            .max_by(|a, b| a.1.z.abs().total_cmp(&b.1.z.abs()))
            .map(|(i, n)| (i, if n.z < 0.0 { -n } else { n }))
            .unwrap_or((2, Vector3::z()));
        (normal, self.centre() + normal * self.size_mm[axis] / 2.0)
    }

    /// Tilt of the cube's up-most face normal from vertical, degrees.
    pub fn tilt_deg(&self) -> f64 {
        self.top_face().0.z.clamp(-1.0, 1.0).acos().to_degrees()
    }
}

/// The bin: a floor rectangle with walls, centred in the cell frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bin {
    pub size_mm: [f64; 2],
    pub wall_mm: f64,
    pub centre_mm: [f64; 2],
}

impl Default for Bin {
    fn default() -> Self {
        Bin {
            size_mm: [120.0, 100.0],
            wall_mm: 20.0,
            centre_mm: [200.0, 50.0],
        }
    }
}

/// How far out from its inner face a wall is solid to the simulated tools:
/// at least as thick as any wall the renderer draws (3 mm by default, 2 to
/// 5 mm in datasets), so that a tool seen in a wall is in it.
pub const WALL_SOLID_MM: f64 = 5.0;

impl Bin {
    /// Whether `p` lies inside a wall, deeper than `margin`: below the rim,
    /// beyond the floor's edge and within [`WALL_SOLID_MM`] of it.
    pub fn in_wall(&self, p: &Point3<f64>, margin: f64) -> bool {
        let out = |k: usize| (p[k] - self.centre_mm[k]).abs() - self.size_mm[k] / 2.0;
        let (dx, dy) = (out(0), out(1));
        p.z < self.wall_mm - margin
            && dx.max(dy) > margin
            && dx < WALL_SOLID_MM
            && dy < WALL_SOLID_MM
    }
}

/// The place tray the arm drops finished picks into.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tray {
    pub centre_mm: [f64; 2],
    pub size_mm: [f64; 2],
}

impl Default for Tray {
    fn default() -> Self {
        Tray {
            centre_mm: [200.0, -120.0],
            size_mm: [80.0, 80.0],
        }
    }
}

impl Tray {
    pub fn contains_xy(&self, x: f64, y: f64) -> bool {
        (x - self.centre_mm[0]).abs() <= self.size_mm[0] / 2.0
            && (y - self.centre_mm[1]).abs() <= self.size_mm[1] / 2.0
    }
}

/// Everything physical in the cell.
#[derive(Clone, Debug, PartialEq)]
pub struct World {
    /// z of the stage plane in the arm's base frame, mm.
    pub stage_z_mm: f64,
    pub bin: Bin,
    pub tray: Tray,
    pub cubes: Vec<Cube>,
}

impl World {
    pub fn in_bin(&self) -> impl Iterator<Item = &Cube> {
        self.cubes.iter().filter(|c| c.place == Place::Bin)
    }

    pub fn tray_count(&self) -> usize {
        self.cubes.iter().filter(|c| c.place == Place::Tray).count()
    }

    pub fn cube_mut(&mut self, id: u32) -> Option<&mut Cube> {
        self.cubes.iter_mut().find(|c| c.id == id)
    }
}
