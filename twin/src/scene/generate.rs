//! Random but physically plausible stacks of cubes, deterministic per seed.
//!
//! Layer 1 is a cluster of cubes on the stage near the bin centre (or, with
//! `anywhere`, near a random point of the floor). A cube of
//! a higher layer is dropped near a cube of the layer below and settles as a
//! rigid block would: it comes to rest on the support points under its
//! footprint at the pose that puts its centre lowest. Full support leaves it
//! flat; partial support (say, across two cubes of unequal height) tilts it.
//! A drop that would tilt too far, leave the bin, overlap another cube or land
//! in the wrong layer is retried elsewhere.

use nalgebra::{Isometry3, Point2, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{rngs::ChaCha8Rng, RngExt, SeedableRng};
use serde::Deserialize;

use super::geometry::OrientedBox;
use super::{irregular_size, layer, parse_colour, tolerance_mm, DEFAULT_COLOUR};
use crate::world::{Bin, Cube, Place};

/// The `[generate]` table of a scene file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GenerateSpec {
    pub count: u32,
    pub edge_mm: f64,
    pub layers: u32,
    pub seed: u64,
    /// "#rrggbb"; default the resin colour.
    pub colour: Option<String>,
    #[serde(default)]
    pub size_error: f64,
    /// Layer 1 clusters around a point drawn anywhere on the floor, not
    /// around the bin centre: heaps against the walls and in the corners.
    #[serde(default)]
    pub anywhere: bool,
}

/// Steepest settled tilt accepted, degrees: steeper and the block would slide.
const MAX_TILT_DEG: f64 = 25.0;
const TRIES_PER_CUBE: usize = 2000;

/// Make `spec.count` cubes around the `existing` ones; ids follow theirs.
pub fn generate(spec: &GenerateSpec, bin: &Bin, existing: &[Cube]) -> Result<Vec<Cube>, String> {
    if !(spec.edge_mm > 0.0 && spec.edge_mm < 100.0) {
        return Err("edge_mm must be in (0, 100) mm".into());
    }
    if spec.layers == 0 || spec.layers > spec.count.max(1) {
        return Err(format!(
            "layers must be in 1..={} (count)",
            spec.count.max(1)
        ));
    }
    if !(0.0..0.2).contains(&spec.size_error) {
        return Err("size_error must be in [0, 0.2)".into());
    }
    let colour = match &spec.colour {
        Some(text) => parse_colour(text).ok_or("colour: expected \"#rrggbb\"")?,
        None => DEFAULT_COLOUR,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let heap_centre = if spec.anywhere {
        // Far enough from the walls that at least half of the heap's drop
        // square lies on the floor along each axis: in a corner, a heap of
        // the generated sizes finds room for its cubes.
        let [cx, cy] = bin.centre_mm;
        let inset = heap_radius(spec) / 2.0;
        let [hx, hy] = bin.size_mm.map(|s| (s / 2.0 - inset).max(0.0));
        [
            cx + rng.random_range(-hx..=hx),
            cy + rng.random_range(-hy..=hy),
        ]
    } else {
        bin.centre_mm
    };
    let mut placed: Vec<Cube> = existing.to_vec();
    let mut made = Vec::new();
    for (layer_index, n) in layer_counts(spec.count, spec.layers)
        .into_iter()
        .enumerate()
    {
        let target_layer = layer_index as u32 + 1;
        for _ in 0..n {
            let id = (placed.len() + 1) as u32;
            let size = irregular_size(spec.edge_mm, spec.size_error, &mut rng);
            let cube = (0..TRIES_PER_CUBE)
                .find_map(|_| {
                    let cube = Cube {
                        id,
                        size_mm: size,
                        pose: drop_pose(&mut rng, spec, heap_centre, &placed, target_layer, &size)?,
                        colour,
                        defects: Vec::new(),
                        place: Place::Bin,
                    };
                    fits(&cube, bin, &placed, target_layer).then_some(cube)
                })
                .ok_or_else(|| {
                    format!("found no place for cube {id} in layer {target_layer}; try fewer cubes or layers")
                })?;
            placed.push(cube.clone());
            made.push(cube);
        }
    }
    Ok(made)
}

/// Cubes per layer, halving upwards like a heap (10 in 3 layers: 6, 3, 1).
fn layer_counts(count: u32, layers: u32) -> Vec<u32> {
    let weights: Vec<f64> = (0..layers)
        .map(|k| 2f64.powi((layers - 1 - k) as i32))
        .collect();
    let total: f64 = weights.iter().sum();
    let mut counts: Vec<u32> = weights
        .iter()
        .map(|w| ((w / total * count as f64).round() as u32).max(1))
        .collect();
    // Rounding may miss the count by one or two: settle it on the bottom layer.
    let sum: u32 = counts.iter().sum();
    counts[0] = (counts[0] + count).saturating_sub(sum).max(1);
    counts
}

/// Half the side of the square that layer 1's cubes are dropped in.
fn heap_radius(spec: &GenerateSpec) -> f64 {
    let n_first = layer_counts(spec.count, spec.layers)[0] as f64;
    spec.edge_mm * (0.8 + 0.8 * n_first.sqrt())
}

/// A random drop position and the pose the cube settles into there.
fn drop_pose(
    rng: &mut ChaCha8Rng,
    spec: &GenerateSpec,
    heap_centre: [f64; 2],
    placed: &[Cube],
    target_layer: u32,
    size: &Vector3<f64>,
) -> Option<Isometry3<f64>> {
    let edge = spec.edge_mm;
    let yaw = rng.random_range(0.0..std::f64::consts::FRAC_PI_2);
    let (x, y) = if target_layer == 1 {
        // A heap, not a scatter: cubes cluster around one point.
        let radius = heap_radius(spec);
        let [cx, cy] = heap_centre;
        (
            cx + rng.random_range(-radius..radius),
            cy + rng.random_range(-radius..radius),
        )
    } else {
        let below: Vec<&Cube> = placed
            .iter()
            .filter(|c| layer(c) == target_layer - 1)
            .collect();
        if below.is_empty() {
            return None;
        }
        let base = below[rng.random_range(0..below.len())].centre();
        (
            base.x + rng.random_range(-0.6..0.6) * edge,
            base.y + rng.random_range(-0.6..0.6) * edge,
        )
    };
    settle(x, y, yaw, size, placed)
}

/// Lower a block of `size` with its centre over (x, y) and turned by `yaw`
/// until it rests on the stage or the cubes below, and return its pose.
///
/// The block rests on the plane z = a + b u + c v (u, v: offsets from the
/// centre) that lies on or above every support point under its footprint
/// and puts the centre lowest: a small linear programme in (a, b, c), solved
/// by trying the plane through every triple of support points.
fn settle(
    x: f64,
    y: f64,
    yaw: f64,
    size: &Vector3<f64>,
    placed: &[Cube],
) -> Option<Isometry3<f64>> {
    const N: usize = 5;
    let (s, c) = yaw.sin_cos();
    let mut points: Vec<(Point2<f64>, f64)> = Vec::with_capacity(N * N);
    for i in 0..N {
        for j in 0..N {
            let lx = (i as f64 / (N - 1) as f64 - 0.5) * size.x;
            let ly = (j as f64 / (N - 1) as f64 - 0.5) * size.y;
            let (u, v) = (c * lx - s * ly, s * lx + c * ly);
            let height = placed
                .iter()
                .filter_map(|cube| OrientedBox::of_cube(cube).top_z_at(x + u, y + v))
                .fold(0.0, f64::max);
            points.push((Point2::new(u, v), height));
        }
    }
    let max_slope = MAX_TILT_DEG.to_radians().tan();
    let half_height = size.z / 2.0;
    let mut best: Option<(f64, f64, f64, f64)> = None;
    for i in 0..points.len() {
        for j in i + 1..points.len() {
            for k in j + 1..points.len() {
                let Some((a, b, cc)) = plane_through(points[i], points[j], points[k]) else {
                    continue;
                };
                if b.hypot(cc) > max_slope
                    || points
                        .iter()
                        .any(|(p, h)| a + b * p.x + cc * p.y < h - 1e-9)
                {
                    continue;
                }
                // Potential energy: the height of the block's centre of mass.
                let norm = (1.0 + b * b + cc * cc).sqrt();
                let energy = a + half_height / norm;
                if best.is_some_and(|(e, ..)| energy >= e - 1e-9) {
                    continue;
                }
                // It rests only if its centre of mass is over its contacts.
                let com = Point2::new(-b, -cc) * (half_height / norm);
                let contacts: Vec<Point2<f64>> = points
                    .iter()
                    .filter(|(p, h)| (a + b * p.x + cc * p.y - h).abs() < 1e-6)
                    .map(|(p, _)| *p)
                    .collect();
                if surrounded(&com, &contacts, 0.05 * size.x) {
                    best = Some((energy, a, b, cc));
                }
            }
        }
    }
    let (_, a, b, cc) = best?;
    let normal = Unit::new_normalize(Vector3::new(-b, -cc, 1.0));
    let tilt = UnitQuaternion::rotation_between_axis(&Vector3::z_axis(), &normal)
        .unwrap_or_else(UnitQuaternion::identity);
    let rotation = tilt * UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
    let centre = Vector3::new(x, y, a) + normal.into_inner() * (size.z / 2.0);
    Some(Isometry3::from_parts(Translation3::from(centre), rotation))
}

/// Whether `p` lies inside a triangle of `points`, at least `margin` from
/// its edges.
fn surrounded(p: &Point2<f64>, points: &[Point2<f64>], margin: f64) -> bool {
    let side = |a: &Point2<f64>, b: &Point2<f64>| {
        let e = b - a;
        (e.x * (p.y - a.y) - e.y * (p.x - a.x)) / e.norm().max(1e-12)
    };
    for (i, a) in points.iter().enumerate() {
        for (j, b) in points.iter().enumerate().skip(i + 1) {
            for c in &points[j + 1..] {
                let d = [side(a, b), side(b, c), side(c, a)];
                if d.iter().all(|&x| x >= margin) || d.iter().all(|&x| x <= -margin) {
                    return true;
                }
            }
        }
    }
    false
}

/// The plane z = a + b u + c v through three points; None if they are collinear.
fn plane_through(
    p: (Point2<f64>, f64),
    q: (Point2<f64>, f64),
    r: (Point2<f64>, f64),
) -> Option<(f64, f64, f64)> {
    let (d1, d2) = (q.0 - p.0, r.0 - p.0);
    let det = d1.x * d2.y - d1.y * d2.x;
    if det.abs() < 1e-9 {
        return None;
    }
    let (h1, h2) = (q.1 - p.1, r.1 - p.1);
    let b = (h1 * d2.y - h2 * d1.y) / det;
    let c = (d1.x * h2 - d2.x * h1) / det;
    Some((p.1 - b * p.0.x - c * p.0.y, b, c))
}

/// Inside the bin, in the intended layer, clear of every placed cube.
fn fits(cube: &Cube, bin: &Bin, placed: &[Cube], target_layer: u32) -> bool {
    let solid = OrientedBox::of_cube(cube);
    let margin = 1.0;
    let inside = solid.corners().iter().all(|p| {
        (p.x - bin.centre_mm[0]).abs() <= bin.size_mm[0] / 2.0 - margin
            && (p.y - bin.centre_mm[1]).abs() <= bin.size_mm[1] / 2.0 - margin
    });
    let tol = tolerance_mm(cube);
    inside
        && layer(cube) == target_layer
        && placed.iter().all(|other| {
            !solid
                .grown(-tol)
                .overlaps(&OrientedBox::of_cube(other).grown(-tolerance_mm(other)))
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::check_contacts;

    fn spec(count: u32, layers: u32, seed: u64) -> GenerateSpec {
        GenerateSpec {
            count,
            edge_mm: 10.0,
            layers,
            seed,
            colour: None,
            size_error: 0.0,
            anywhere: false,
        }
    }

    #[test]
    fn layers_halve_upwards() {
        assert_eq!(layer_counts(10, 3), vec![6, 3, 1]);
        assert_eq!(layer_counts(5, 3), vec![3, 1, 1]);
        assert_eq!(layer_counts(4, 1), vec![4]);
    }

    #[test]
    fn generated_stacks_are_plausible_and_repeatable() {
        for seed in 0..4 {
            let cubes = generate(&spec(10, 3, seed), &Bin::default(), &[]).unwrap();
            let layers: Vec<u32> = cubes.iter().map(layer).collect();
            assert_eq!(layers.iter().filter(|&&l| l == 3).count(), 1, "{layers:?}");
            check_contacts(&cubes, &|_| 1, "gen").unwrap();
            assert_eq!(
                cubes,
                generate(&spec(10, 3, seed), &Bin::default(), &[]).unwrap()
            );
        }
    }

    /// Heaps anywhere reach the walls, which heaps around the centre of the
    /// 120 x 100 mm floor never come near.
    #[test]
    fn heaps_anywhere_reach_the_walls() {
        let bin = Bin::default();
        let nearest_wall = |anywhere| {
            (0..20)
                .flat_map(|seed| {
                    let spec = GenerateSpec {
                        anywhere,
                        ..spec(6, 2, seed)
                    };
                    generate(&spec, &bin, &[]).unwrap()
                })
                .map(|c| {
                    let p = c.centre();
                    let gap = |k: usize| bin.size_mm[k] / 2.0 - (p[k] - bin.centre_mm[k]).abs();
                    gap(0).min(gap(1))
                })
                .fold(f64::INFINITY, f64::min)
        };
        assert!(nearest_wall(false) > 15.0, "{}", nearest_wall(false));
        assert!(nearest_wall(true) < 8.0, "{}", nearest_wall(true));
    }

    #[test]
    fn a_block_across_unequal_supports_tilts() {
        let mk = |id, x: f64, h: f64| Cube {
            id,
            size_mm: Vector3::new(10.0, 10.0, h),
            pose: Isometry3::translation(x, 0.0, h / 2.0),
            colour: DEFAULT_COLOUR,
            defects: Vec::new(),
            place: Place::Bin,
        };
        let supports = [mk(1, -5.0, 10.0), mk(2, 5.1, 8.0)];
        let pose = settle(0.0, 0.0, 0.0, &Vector3::repeat(10.0), &supports).unwrap();
        let up = pose.rotation * Vector3::z();
        assert!(up.x > 0.1, "tilts towards the lower support: {up}");
        let flat = settle(-5.0, 0.0, 0.0, &Vector3::repeat(10.0), &supports[..1]).unwrap();
        assert!((flat.translation.vector.z - 15.0).abs() < 1e-9);
    }
}
