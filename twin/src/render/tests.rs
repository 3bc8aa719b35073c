//! The renderer's geometry against the calibration: every check here goes
//! from pixels back to the world through `calib` alone.

use std::path::Path;
use std::sync::OnceLock;

use nalgebra::{Isometry3, Point2, Point3, Vector3};

use super::output::{render_pair, RenderedPair};
use super::{ArmOccluder, Eye, RenderConfig, Renderer};
use crate::scene::geometry::OrientedBox;
use crate::world::World;
use calib::StereoRig;

fn scene(name: &str) -> World {
    crate::scene::load(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../config/scenes")
            .join(name),
    )
    .unwrap()
}

/// One noise-free, sharp renderer for all tests (its pixel rays take a while).
fn renderer() -> &'static Renderer {
    static R: OnceLock<Renderer> = OnceLock::new();
    R.get_or_init(|| {
        let world = scene("ref-10mm.toml");
        let rig = StereoRig::default_rig(Point3::new(200.0, 50.0, world.stage_z_mm));
        Renderer::new(
            rig,
            RenderConfig {
                noise: 0.0,
                blur_px: 0.0,
                ..RenderConfig::default()
            },
        )
    })
}

fn ref10() -> &'static (World, RenderedPair) {
    static P: OnceLock<(World, RenderedPair)> = OnceLock::new();
    P.get_or_init(|| {
        let world = scene("ref-10mm.toml");
        let pair = render_pair(renderer(), &world, None, 1);
        (world, pair)
    })
}

/// The world point (z above the stage) seen at a left pixel with a depth.
fn back_project(world: &World, x: usize, y: usize, depth: f32) -> Point3<f64> {
    let rig = renderer().rig();
    let p_cam = Point3::from(rig.left.ray(Point2::new(x as f64, y as f64)) * f64::from(depth));
    let p = rig.cell_from_left * p_cam;
    Point3::new(p.x, p.y, p.z - world.stage_z_mm)
}

/// Area centroid of the image of a cube's top face, from its four corners
/// projected by the calibration (perspective shifts it from the image of
/// the face centre by up to a quarter pixel here).
fn projected_top_face_centroid(world: &World, cube: &crate::world::Cube) -> Point2<f64> {
    let (normal, centre) = cube.top_face();
    let axes: Vec<usize> = (0..3)
        .filter(|&k| {
            (cube.pose.rotation * Vector3::ith(k, 1.0))
                .dot(&normal)
                .abs()
                < 0.5
        })
        .collect();
    let edge = |k: usize| cube.pose.rotation * Vector3::ith(k, cube.size_mm[k] / 2.0);
    let (a, b) = (edge(axes[0]), edge(axes[1]));
    let corners: Vec<Point2<f64>> = [a + b, a - b, -a - b, -a + b]
        .iter()
        .map(|d| renderer().project(Eye::Left, world, &(centre + d)).unwrap())
        .collect();
    let (mut area, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..4 {
        let (p, q) = (corners[i], corners[(i + 1) % 4]);
        let cross = p.x * q.y - q.x * p.y;
        area += cross;
        cx += (p.x + q.x) * cross;
        cy += (p.y + q.y) * cross;
    }
    Point2::new(cx / (3.0 * area), cy / (3.0 * area))
}

#[test]
fn top_face_masks_sit_where_the_calibration_projects_them() {
    let (world, pair) = ref10();
    let w = renderer().rig().left.width as usize;
    let mut checked = 0;
    for (cube, truth) in world.cubes.iter().zip(&pair.file.cubes) {
        let centre_px = renderer()
            .project(Eye::Left, world, &cube.top_face().1)
            .unwrap();
        assert_eq!(truth.top_face_centre_px, Some([centre_px.x, centre_px.y]));
        if truth.visible_fraction < 1.0 {
            continue;
        }
        let (mut n, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for (i, &id) in pair.truth.top_face.iter().enumerate() {
            if u32::from(id) == cube.id {
                n += 1.0;
                sx += (i % w) as f64;
                sy += (i / w) as f64;
            }
        }
        let expected = projected_top_face_centroid(world, cube);
        let err = (sx / n - expected.x).hypot(sy / n - expected.y);
        assert!(
            err < 0.25,
            "cube {}: top-face mask centroid is {err:.3} px off",
            cube.id
        );
        checked += 1;
    }
    assert!(checked >= 4, "only {checked} fully visible cubes");
}

#[test]
fn rendered_depth_lies_on_the_scene_surfaces() {
    let (world, pair) = ref10();
    let w = renderer().rig().left.width as usize;
    let (mut on_stage, mut on_tops) = (0, 0);
    for (i, (&depth, &id)) in pair
        .truth
        .depth
        .iter()
        .zip(&pair.truth.top_face)
        .enumerate()
    {
        let p = back_project(world, i % w, i / w, depth);
        if id != 0 {
            let cube = world.cubes.iter().find(|c| c.id == u32::from(id)).unwrap();
            let (normal, centre) = cube.top_face();
            let off = (p - centre).dot(&normal);
            assert!(
                off.abs() < 0.02,
                "pixel {i} is {off:.3} mm off cube {id}'s top face"
            );
            on_tops += 1;
        } else if pair.truth.instance[i] == 0
            && (p.x - 200.0).abs() < 50.0
            && (p.y - 50.0).abs() < 40.0
        {
            assert!(
                p.z.abs() < 0.02,
                "pixel {i} on the bin floor is at z = {:.3} mm",
                p.z
            );
            on_stage += 1;
        }
    }
    assert!(
        on_stage > 100_000 && on_tops > 30_000,
        "{on_stage} floor and {on_tops} top-face pixels"
    );
}

#[test]
fn masks_show_exactly_the_visible_cubes() {
    let (world, pair) = ref10();
    let w = renderer().rig().left.width as usize;
    for (cube, truth) in world.cubes.iter().zip(&pair.file.cubes) {
        let solid = OrientedBox::of_cube(cube).grown(0.02);
        let mut count = 0;
        for (i, &id) in pair.truth.instance.iter().enumerate() {
            if u32::from(id) == cube.id {
                count += 1;
                let p = back_project(world, i % w, i / w, pair.truth.depth[i]);
                let local = solid.pose.inverse_transform_point(&p);
                assert!(
                    (0..3).all(|k| local[k].abs() <= solid.half[k]),
                    "mask pixel {i} of cube {} is not on it",
                    cube.id
                );
            }
        }
        assert_eq!(count, truth.visible_pixels, "cube {}", cube.id);
        assert_eq!(count > 0, truth.visible_fraction > 0.0);
    }
    // The cube on top hides parts of those below; the one on top is whole.
    let fractions: Vec<f64> = pair.file.cubes.iter().map(|c| c.visible_fraction).collect();
    assert_eq!(fractions[9], 1.0);
    assert!(fractions[6] < 0.9 && fractions[7] < 0.9, "{fractions:?}");
}

#[test]
fn the_arm_over_the_bin_hides_the_cubes_below_it() {
    let world = scene("ref-10mm.toml");
    let top = world.cubes[9].centre();
    // The tool tip 2 mm above the top face of the cube on top.
    let arm = ArmOccluder {
        tool: Isometry3::translation(top.x, top.y, top.z + 7.0),
    };
    let pair = render_pair(renderer(), &world, Some(&arm), 1);
    let hidden = &pair.file.cubes[9];
    assert!(hidden.visible_fraction < 0.2, "{}", hidden.visible_fraction);
    let free = &pair.file.cubes[5];
    assert_eq!(free.visible_fraction, 1.0, "cube 6 lies far from the arm");
}

#[test]
fn pixel_rays_are_the_calibration_rays() {
    let rig = renderer().rig();
    // A strong lens too, where the undistortion needs all its steps.
    let mut strong = rig.left;
    strong.distortion.k1 = -0.35;
    strong.distortion.k2 = 0.3;
    for cam in [&rig.left, &rig.right, &strong] {
        for y in (0..cam.height).step_by(37).chain([cam.height - 1]) {
            for x in (0..cam.width).step_by(29).chain([cam.width - 1]) {
                let pixel = Point2::new(f64::from(x), f64::from(y));
                let expected: Vector3<f32> = cam.ray(pixel).cast();
                assert_eq!(super::pixel_ray(cam, pixel), expected, "pixel {x}, {y}");
            }
        }
    }
}

#[test]
fn the_blur_is_the_direct_gaussian_sum() {
    let (w, h) = (23, 17);
    let image: Vec<u8> = (0..w * h)
        .map(|i| crate::render::texture::hash3(i as u32, 5, 9) as u8)
        .collect();
    for sigma in [0.3f32, 0.6, 1.4] {
        let radius = (2.5 * sigma).ceil() as isize;
        let kernel: Vec<f32> = (-radius..=radius)
            .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
            .collect();
        let sum: f32 = kernel.iter().sum();
        let tap = |v: isize, k: usize, n: usize| (v + k as isize - radius).clamp(0, n as isize - 1);
        let rows: Vec<f32> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as isize, i / w);
                kernel
                    .iter()
                    .enumerate()
                    .map(|(k, wt)| wt / sum * f32::from(image[y * w + tap(x, k, w) as usize]))
                    .sum()
            })
            .collect();
        let expected: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, (i / w) as isize);
                let v: f32 = kernel
                    .iter()
                    .enumerate()
                    .map(|(k, wt)| wt / sum * rows[tap(y, k, h) as usize * w + x])
                    .sum();
                (v + 0.5) as u8
            })
            .collect();
        let mut blurred = image.clone();
        super::blur(&mut blurred, w, sigma);
        assert_eq!(blurred, expected, "sigma {sigma}");
    }
}
