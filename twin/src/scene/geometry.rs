//! Oriented boxes: the solid shape of a cube, a bin wall or an arm link, with
//! the two questions the scene checks ask of them (do two boxes overlap, how
//! high is a box's top under a point) and the ray cast the renderer uses.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::world::Cube;

/// A box given by its pose (centre and axes) and half edge lengths, mm.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrientedBox {
    pub pose: Isometry3<f64>,
    pub half: Vector3<f64>,
}

impl OrientedBox {
    pub fn of_cube(cube: &Cube) -> Self {
        OrientedBox {
            pose: cube.pose,
            half: cube.size_mm / 2.0,
        }
    }

    /// The same box with every half edge changed by `by` mm (negative shrinks).
    pub fn grown(&self, by: f64) -> Self {
        OrientedBox {
            pose: self.pose,
            half: self.half.map(|h| (h + by).max(0.0)),
        }
    }

    pub fn axis(&self, i: usize) -> Vector3<f64> {
        self.pose.rotation * Vector3::ith(i, 1.0)
    }

    pub fn corners(&self) -> [Point3<f64>; 8] {
        let h = self.half;
        std::array::from_fn(|i| {
            let sign = |bit: usize| if i & (1 << bit) == 0 { -1.0 } else { 1.0 };
            self.pose * Point3::new(sign(0) * h.x, sign(1) * h.y, sign(2) * h.z)
        })
    }

    /// Lowest z of the box.
    pub fn bottom_z(&self) -> f64 {
        self.corners()
            .iter()
            .map(|c| c.z)
            .fold(f64::INFINITY, f64::min)
    }

    /// Half the extent of the box along a unit direction.
    fn radius_along(&self, dir: &Vector3<f64>) -> f64 {
        (0..3)
            .map(|i| self.half[i] * self.axis(i).dot(dir).abs())
            .sum()
    }

    /// Separating-axis test: true when the interiors intersect.
    pub fn overlaps(&self, other: &OrientedBox) -> bool {
        let d = other.pose.translation.vector - self.pose.translation.vector;
        let mut axes: Vec<Vector3<f64>> = Vec::with_capacity(15);
        for i in 0..3 {
            axes.push(self.axis(i));
            axes.push(other.axis(i));
            for j in 0..3 {
                let cross = self.axis(i).cross(&other.axis(j));
                // Parallel edges give no axis; the face axes cover that case.
                if cross.norm_squared() > 1e-12 {
                    axes.push(cross.normalize());
                }
            }
        }
        axes.iter()
            .all(|axis| d.dot(axis).abs() < self.radius_along(axis) + other.radius_along(axis))
    }

    /// Entry distance of the ray `origin + t dir` (t > 0) into the box, with
    /// the index of the face it enters (0..6: -x, +x, -y, +y, -z, +z).
    pub fn ray_entry(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<(f64, usize)> {
        let o = self.pose.inverse_transform_point(origin);
        let d = self.pose.inverse_transform_vector(dir);
        let (mut t_in, mut t_out, mut face) = (f64::NEG_INFINITY, f64::INFINITY, 0);
        for i in 0..3 {
            if d[i].abs() < 1e-12 {
                if o[i].abs() > self.half[i] {
                    return None;
                }
                continue;
            }
            let (t0, t1) = ((-self.half[i] - o[i]) / d[i], (self.half[i] - o[i]) / d[i]);
            let (near, near_face) = if t0 < t1 {
                (t0, 2 * i)
            } else {
                (t1, 2 * i + 1)
            };
            if near > t_in {
                t_in = near;
                face = near_face;
            }
            t_out = t_out.min(t0.max(t1));
        }
        (t_in <= t_out && t_in > 0.0).then_some((t_in, face))
    }

    /// z of the box's upper surface straight above or below (x, y), if any.
    pub fn top_z_at(&self, x: f64, y: f64) -> Option<f64> {
        let origin = Point3::new(x, y, 1e6);
        self.ray_entry(&origin, &-Vector3::z())
            .map(|(t, _)| 1e6 - t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_at(x: f64, y: f64, z: f64, yaw: f64) -> OrientedBox {
        OrientedBox {
            pose: Isometry3::new(Vector3::new(x, y, z), Vector3::new(0.0, 0.0, yaw)),
            half: Vector3::repeat(5.0),
        }
    }

    #[test]
    fn boxes_side_by_side_touch_but_do_not_overlap() {
        assert!(!unit_at(0.0, 0.0, 5.0, 0.0).overlaps(&unit_at(10.0, 0.0, 5.0, 0.0)));
        assert!(unit_at(0.0, 0.0, 5.0, 0.0).overlaps(&unit_at(9.5, 0.0, 5.0, 0.0)));
        // A 45 degree turned box reaches 7.07 mm out along x.
        assert!(unit_at(0.0, 0.0, 5.0, 0.0).overlaps(&unit_at(11.5, 0.0, 5.0, 0.785)));
        assert!(!unit_at(0.0, 0.0, 5.0, 0.0).overlaps(&unit_at(12.5, 0.0, 5.0, 0.785)));
    }

    #[test]
    fn top_height_and_ray_entry() {
        let b = unit_at(0.0, 0.0, 5.0, 0.3);
        assert!((b.top_z_at(1.0, 1.0).unwrap() - 10.0).abs() < 1e-9);
        assert_eq!(b.top_z_at(9.0, 0.0), None);
        let (t, face) = b
            .ray_entry(&Point3::new(0.0, 0.0, 100.0), &-Vector3::z())
            .unwrap();
        assert!((t - 90.0).abs() < 1e-9);
        assert_eq!(face, 5);
        assert!((b.bottom_z()).abs() < 1e-9);
    }
}
