//! The renderer's solids: convex boxes in single precision, optionally with
//! one corner cut off, and the ray casts against them.

use nalgebra::{Matrix3, Vector3};

use crate::scene::geometry::OrientedBox;

/// Index of the face a ray enters: 0..6 are -x, +x, -y, +y, -z, +z of the
/// box; [`CHIP_FACE`] is the cut of a chipped corner.
pub type Face = u8;
pub const CHIP_FACE: Face = 6;

/// What a solid is, for shading and the instance masks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Material {
    /// `world.cubes[index]`.
    Cube {
        index: usize,
    },
    BinWall,
    Arm,
}

#[derive(Clone, Debug)]
pub struct Solid {
    /// Local to world rotation, and its transpose.
    pub rot: Matrix3<f32>,
    pub rot_t: Matrix3<f32>,
    pub centre: Vector3<f32>,
    pub half: Vector3<f32>,
    /// The corner cut `n . p <= d` in local coordinates, if any.
    pub chip: Option<(Vector3<f32>, f32)>,
    pub material: Material,
}

/// A ray's way through a solid.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f32,
    pub face: Face,
}

impl Solid {
    pub fn new(b: &OrientedBox, material: Material) -> Self {
        let rot: Matrix3<f32> = b.pose.rotation.to_rotation_matrix().into_inner().cast();
        Solid {
            rot,
            rot_t: rot.transpose(),
            centre: b.pose.translation.vector.cast(),
            half: b.half.cast(),
            chip: None,
            material,
        }
    }

    /// Cut off the local (+x, +y, +z) corner, `depth` mm deep along the diagonal.
    pub fn with_chip(mut self, depth: f32) -> Self {
        let n = Vector3::repeat(1.0f32).normalize();
        self.chip = Some((n, n.dot(&self.half) - depth));
        self
    }

    pub fn to_local(&self, p: &Vector3<f32>) -> Vector3<f32> {
        self.rot_t * (p - self.centre)
    }

    /// The outward normal of a face, in local coordinates.
    pub fn local_normal(&self, face: Face) -> Vector3<f32> {
        match (face, self.chip) {
            (CHIP_FACE, Some((n, _))) => n,
            _ => {
                let sign = if face.is_multiple_of(2) { -1.0 } else { 1.0 };
                Vector3::ith(usize::from(face / 2), sign)
            }
        }
    }

    /// First entry of the ray `o + t d`, t > `t_min`, into the solid.
    pub fn hit(&self, o: &Vector3<f32>, d: &Vector3<f32>, t_min: f32) -> Option<Hit> {
        self.hit_local(&self.to_local(o), &(self.rot_t * d), t_min)
    }

    /// [`Solid::hit`] for a ray already in local coordinates: origin `lo`
    /// (as [`Solid::to_local`] gives it) and direction `ld` (`rot_t * d`).
    /// Primary rays share their origin, so a view computes `lo` once.
    pub fn hit_local(&self, lo: &Vector3<f32>, ld: &Vector3<f32>, t_min: f32) -> Option<Hit> {
        let (lo, ld) = (*lo, *ld);
        let (mut t_in, mut t_out, mut face) = (f32::NEG_INFINITY, f32::INFINITY, 0u8);
        for i in 0..3 {
            let inv = 1.0 / ld[i];
            let t0 = (-self.half[i] - lo[i]) * inv;
            let t1 = (self.half[i] - lo[i]) * inv;
            let (near, far, near_face) = if t0 < t1 {
                (t0, t1, 2 * i as u8)
            } else {
                (t1, t0, 2 * i as u8 + 1)
            };
            // A ray parallel to a slab outside it gives NaN or equal infinities.
            if near.is_nan() || far.is_nan() {
                if lo[i].abs() > self.half[i] {
                    return None;
                }
                continue;
            }
            if near > t_in {
                t_in = near;
                face = near_face;
            }
            t_out = t_out.min(far);
        }
        if let Some((n, dist)) = self.chip {
            let denom = n.dot(&ld);
            let t = (dist - n.dot(&lo)) / denom;
            if denom < 0.0 {
                if t > t_in {
                    t_in = t;
                    face = CHIP_FACE;
                }
            } else if denom > 0.0 {
                t_out = t_out.min(t);
            } else if n.dot(&lo) > dist {
                return None;
            }
        }
        (t_in <= t_out && t_in > t_min).then_some(Hit { t: t_in, face })
    }

    pub fn corners(&self) -> [Vector3<f32>; 8] {
        std::array::from_fn(|i| {
            let sign = |bit: usize| if i & (1 << bit) == 0 { -1.0 } else { 1.0 };
            let local = Vector3::new(
                sign(0) * self.half.x,
                sign(1) * self.half.y,
                sign(2) * self.half.z,
            );
            self.rot * local + self.centre
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Isometry3;

    fn cube() -> Solid {
        let b = OrientedBox {
            pose: Isometry3::translation(0.0, 0.0, 5.0),
            half: Vector3::repeat(5.0),
        };
        Solid::new(&b, Material::BinWall)
    }

    #[test]
    fn a_ray_from_above_enters_the_top_face() {
        let hit = cube()
            .hit(
                &Vector3::new(1.0, 2.0, 100.0),
                &Vector3::new(0.0, 0.0, -1.0),
                0.0,
            )
            .unwrap();
        assert_eq!(hit.face, 5);
        assert!((hit.t - 90.0).abs() < 1e-4);
        assert!(cube()
            .hit(
                &Vector3::new(6.0, 0.0, 100.0),
                &Vector3::new(0.0, 0.0, -1.0),
                0.0
            )
            .is_none());
    }

    #[test]
    fn a_chipped_corner_is_cut_away() {
        let chipped = cube().with_chip(3.0);
        let down = Vector3::new(0.0, 0.0, -1.0);
        let corner = chipped
            .hit(&Vector3::new(4.9, 4.9, 100.0), &down, 0.0)
            .unwrap();
        assert_eq!(corner.face, CHIP_FACE);
        assert!(corner.t > 90.0);
        let middle = chipped
            .hit(&Vector3::new(0.0, 0.0, 100.0), &down, 0.0)
            .unwrap();
        assert_eq!(middle.face, 5);
    }
}
