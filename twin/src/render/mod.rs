//! The twin's stereo cameras: a ray caster that renders the world as the
//! calibrated rig sees it, with the ground truth (depth, instance and
//! top-face masks) of the very same rays.
//!
//! Every pixel's ray comes from [`calib::Camera::ray`], the exact inverse of
//! the projection the controller uses, so a point of the world lands where
//! the calibration says it does. Cubes, bin walls and the arm are convex
//! boxes ([`solid`]); the stage is the plane z = 0. Shading is Lambertian
//! under point lights with ray-cast shadows, then exposure, a gamma of 2,
//! optical blur and sensor noise. Images are 8-bit grayscale (the cameras'
//! Y800 format): stereo and segmentation both work on intensity.
//!
//! Speed comes from two culls: a solid is only tested for the pixels inside
//! its projected bounding rectangle, and a shadow ray only against the solids
//! whose shadow (projected from the light onto the stage) covers the point
//! where that ray's line meets the stage.

pub mod output;
pub mod pfm;
pub mod solid;
pub mod texture;

#[cfg(test)]
mod tests;

use calib::{Camera, StereoRig};
use nalgebra::{Isometry3, Matrix3, Point2, Point3, Translation3, Vector3};
use rayon::prelude::*;
use serde::Deserialize;

use crate::scene::geometry::OrientedBox;
use crate::world::{Cube, Defect, Place, World};
use solid::{Face, Material, Solid, CHIP_FACE};
use texture::{hash3, unit, Lanes, Lattice, LANES};

/// A point light, placed relative to the bin centre on the stage (mm).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Light {
    pub offset_mm: [f64; 3],
    /// Irradiance on a surface facing it at the bin centre, relative.
    pub intensity: f32,
}

/// Lighting, surfaces and sensor; loadable from TOML, every key optional.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderConfig {
    pub lights: Vec<Light>,
    pub ambient: f32,
    /// Scales the light reaching the sensor before quantisation.
    pub exposure: f32,
    /// Standard deviation of the sensor noise at mid grey, in 8-bit levels.
    pub noise: f32,
    /// Standard deviation of the optical blur, pixels (0: sharp).
    pub blur_px: f32,
    /// Albedo of the table around the bin, of the bin, and the contrast of
    /// their mottled textures.
    pub stage_albedo: f32,
    pub bin_albedo: f32,
    pub texture_contrast: f32,
    /// Seeds the stage and bin textures.
    pub texture_seed: u32,
    /// Thickness of the bin walls, mm.
    pub wall_thickness_mm: f64,
}

impl Default for RenderConfig {
    fn default() -> Self {
        RenderConfig {
            lights: vec![
                Light {
                    offset_mm: [-150.0, 120.0, 450.0],
                    intensity: 0.75,
                },
                Light {
                    offset_mm: [160.0, -90.0, 380.0],
                    intensity: 0.35,
                },
            ],
            ambient: 0.2,
            exposure: 1.0,
            noise: 1.5,
            blur_px: 0.6,
            stage_albedo: 0.42,
            bin_albedo: 0.16,
            texture_contrast: 0.25,
            texture_seed: 1,
            wall_thickness_mm: 3.0,
        }
    }
}

/// The arm, as far as the cameras care: the tool and forearm as boxes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmOccluder {
    /// The tool frame in the world frame (z above the stage), as
    /// `Arm::tool_frame` gives it: the origin at the tool tip.
    pub tool: Isometry3<f64>,
}

impl ArmOccluder {
    /// Tool: a 16 mm square post 70 mm up from the tip; forearm: a 40 x 30
    /// mm beam from the post's top 150 mm towards the arm base.
    fn boxes(&self) -> [OrientedBox; 2] {
        let tip = self.tool.translation.vector;
        let tool = OrientedBox {
            pose: Isometry3::from_parts(
                Translation3::new(tip.x, tip.y, tip.z + 35.0),
                self.tool.rotation,
            ),
            half: Vector3::new(8.0, 8.0, 35.0),
        };
        let heading = tip.y.atan2(tip.x);
        let (s, c) = heading.sin_cos();
        let mid = Vector3::new(tip.x - 75.0 * c, tip.y - 75.0 * s, tip.z + 85.0);
        let forearm = OrientedBox {
            pose: Isometry3::new(mid, Vector3::new(0.0, 0.0, heading)),
            half: Vector3::new(75.0, 20.0, 15.0),
        };
        [tool, forearm]
    }
}

/// Which camera of the rig.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Eye {
    Left,
    Right,
}

/// Ground-truth images of one view, row-major like the image.
#[derive(Clone, Debug, PartialEq)]
pub struct Truth {
    /// Depth along the camera's optical axis (its z), mm; infinity where
    /// the ray hits nothing.
    pub depth: Vec<f32>,
    /// Cube id of every pixel that shows a cube, 0 elsewhere.
    pub instance: Vec<u16>,
    /// Like `instance`, but only the cube's upper-most face.
    pub top_face: Vec<u16>,
}

impl Truth {
    pub fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        Truth {
            depth: vec![0.0; n],
            instance: vec![0; n],
            top_face: vec![0; n],
        }
    }
}

/// Pixel counts per cube (indexed like `world.cubes`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Coverage {
    /// Pixels that show the cube.
    pub visible: Vec<u32>,
    /// Pixels whose ray passes through the cube, whatever is in front.
    pub footprint: Vec<u32>,
    /// Pixels whose ray enters the cube through its top face, whatever is
    /// in front.
    pub top_face_footprint: Vec<u32>,
}

impl Coverage {
    /// The share of the cube's image that is not hidden by anything else.
    pub fn visible_fraction(&self, index: usize) -> f64 {
        match self.footprint[index] {
            0 => 0.0,
            n => f64::from(self.visible[index]) / f64::from(n),
        }
    }

    fn merge(mut self, other: Coverage) -> Coverage {
        for (a, b) in self.visible.iter_mut().zip(&other.visible) {
            *a += b;
        }
        for (a, b) in self.footprint.iter_mut().zip(&other.footprint) {
            *a += b;
        }
        for (a, b) in self
            .top_face_footprint
            .iter_mut()
            .zip(&other.top_face_footprint)
        {
            *a += b;
        }
        self
    }
}

/// The renderer for one rig: the rays of every pixel are computed once.
pub struct Renderer {
    rig: StereoRig,
    config: RenderConfig,
    rays: [Vec<Vector3<f32>>; 2],
}

impl Renderer {
    pub fn new(rig: StereoRig, config: RenderConfig) -> Self {
        let rays = [pixel_rays(&rig.left), pixel_rays(&rig.right)];
        Renderer { rig, config, rays }
    }

    pub fn rig(&self) -> &StereoRig {
        &self.rig
    }

    pub fn config(&self) -> &RenderConfig {
        &self.config
    }

    pub fn set_config(&mut self, config: RenderConfig) {
        self.config = config;
    }

    /// Move the rig (camera pose jitter); the lenses stay as they are.
    pub fn set_cell_from_left(&mut self, cell_from_left: Isometry3<f64>) {
        self.rig.cell_from_left = cell_from_left;
    }

    pub fn camera(&self, eye: Eye) -> &Camera {
        match eye {
            Eye::Left => &self.rig.left,
            Eye::Right => &self.rig.right,
        }
    }

    /// Pose of a camera in the world frame (z above the stage).
    pub fn world_from_camera(&self, eye: Eye, world: &World) -> Isometry3<f64> {
        let cell_from_cam = match eye {
            Eye::Left => self.rig.cell_from_left,
            Eye::Right => self.rig.cell_from_left * self.rig.right_from_left.inverse(),
        };
        Translation3::new(0.0, 0.0, -world.stage_z_mm) * cell_from_cam
    }

    /// Project a world point (z above the stage) into a camera's image.
    pub fn project(&self, eye: Eye, world: &World, p: &Point3<f64>) -> Option<Point2<f64>> {
        let cam = self
            .world_from_camera(eye, world)
            .inverse_transform_point(p);
        self.camera(eye).project(&cam)
    }

    /// Render one camera's image into `image` (width x height bytes), and
    /// its ground truth into `truth` if given. `noise_seed` makes the sensor
    /// noise of this frame.
    pub fn render(
        &self,
        eye: Eye,
        world: &World,
        arm: Option<&ArmOccluder>,
        noise_seed: u64,
        image: &mut [u8],
        truth: Option<&mut Truth>,
    ) -> Coverage {
        let cam = self.camera(eye);
        let (w, h) = (cam.width as usize, cam.height as usize);
        assert_eq!(
            image.len(),
            w * h,
            "image buffer must be width x height bytes"
        );
        let view = View::new(self, eye, world, arm);
        let zero = || Coverage {
            visible: vec![0; world.cubes.len()],
            footprint: vec![0; world.cubes.len()],
            top_face_footprint: vec![0; world.cubes.len()],
        };
        // Each rayon job keeps its coverage counts and row buffers.
        let start = || (zero(), RowScratch::default());
        let coverage = match truth {
            Some(t) => {
                assert_eq!(t.depth.len(), w * h, "truth buffers must be width x height");
                image
                    .par_chunks_mut(w)
                    .zip(t.depth.par_chunks_mut(w))
                    .zip(t.instance.par_chunks_mut(w))
                    .zip(t.top_face.par_chunks_mut(w))
                    .enumerate()
                    .fold(
                        start,
                        |(mut cov, mut scratch), (y, (((img, depth), inst), top))| {
                            let truth = Some(RowTruth { depth, inst, top });
                            view.row(y, img, truth, &mut cov, &mut scratch);
                            (cov, scratch)
                        },
                    )
                    .map(|(cov, _)| cov)
                    .reduce(zero, Coverage::merge)
            }
            None => image
                .par_chunks_mut(w)
                .enumerate()
                .fold(start, |(mut cov, mut scratch), (y, img)| {
                    view.row(y, img, None, &mut cov, &mut scratch);
                    (cov, scratch)
                })
                .map(|(cov, _)| cov)
                .reduce(zero, Coverage::merge),
        };
        if self.config.blur_px > 0.0 {
            blur(image, w, self.config.blur_px);
        }
        if self.config.noise > 0.0 {
            add_noise(image, w, self.config.noise, noise_seed, eye);
        }
        coverage
    }
}

/// The undistorted ray (x, y, 1) of every pixel, in the camera frame.
fn pixel_rays(cam: &Camera) -> Vec<Vector3<f32>> {
    let (w, h) = (cam.width as usize, cam.height as usize);
    (0..w * h)
        .into_par_iter()
        .map(|i| pixel_ray(cam, Point2::new((i % w) as f64, (i / w) as f64)))
        .collect()
}

/// Exactly [`Camera::ray`] (the test `pixel_rays_are_the_calibration_rays`
/// holds it to that), but its fixed-point iteration stops once a step
/// leaves the point unchanged, bit for bit: every further step would too.
/// Most pixels get there in about half of the 20 steps.
fn pixel_ray(cam: &Camera, pixel: Point2<f64>) -> Vector3<f32> {
    let i = &cam.intrinsics;
    let pd = Point2::new((pixel.x - i.cx) / i.fx, (pixel.y - i.cy) / i.fy);
    let mut p = pd;
    for _ in 0..CALIB_UNDISTORT_STEPS {
        let d = cam.distortion.apply(p);
        let next = Point2::new(p.x + (pd.x - d.x), p.y + (pd.y - d.y));
        let same = next.x.to_bits() == p.x.to_bits() && next.y.to_bits() == p.y.to_bits();
        p = next;
        if same {
            break;
        }
    }
    Vector3::new(p.x, p.y, 1.0).cast()
}

/// The number of steps of `calib::Distortion::remove`.
const CALIB_UNDISTORT_STEPS: usize = 20;

struct RowTruth<'a> {
    depth: &'a mut [f32],
    inst: &'a mut [u16],
    top: &'a mut [u16],
}

/// The buffers of one row, kept from row to row.
#[derive(Default)]
struct RowScratch {
    /// Solids whose pixel rectangle spans the row.
    candidates: Vec<usize>,
    /// The row's pixels that show the bin floor, and those that show the
    /// table around the bin: shaded [`LANES`] at a time once the row's rays
    /// have been cast.
    floor: StagePoints,
    table: StagePoints,
}

/// Pixels of a row that show the stage plane, with the points they show.
#[derive(Default)]
struct StagePoints {
    x: Vec<usize>,
    p: [Vec<f32>; 3],
}

impl StagePoints {
    fn clear(&mut self) {
        self.x.clear();
        self.p.iter_mut().for_each(Vec::clear);
    }

    fn push(&mut self, x: usize, p: &Vector3<f32>) {
        self.x.push(x);
        for (c, v) in self.p.iter_mut().zip(p.iter()) {
            c.push(*v);
        }
    }

    /// Coordinate `c` of points `start..start + LANES`, the last point
    /// repeated past the end.
    fn lanes(&self, c: usize, start: usize) -> Lanes {
        let v = &self.p[c];
        std::array::from_fn(|k| v[(start + k).min(v.len() - 1)])
    }
}

/// What the shader needs to know about a cube.
struct CubeLook {
    albedo: f32,
    id: u16,
    top_face: Face,
    seed: u32,
    black_line: bool,
    dent: bool,
    edge: f32,
}

/// One camera looking at one state of the world.
struct View<'a> {
    rays: &'a [Vector3<f32>],
    width: usize,
    rot: Matrix3<f32>,
    origin: Vector3<f32>,
    solids: Vec<Solid>,
    /// The camera centre in each solid's local frame.
    local_origins: Vec<Vector3<f32>>,
    /// Pixel rectangle [x0, x1) x [y0, y1) of each solid.
    rects: Vec<[i32; 4]>,
    looks: Vec<Option<CubeLook>>,
    lights: Vec<LightView>,
    config: &'a RenderConfig,
    bin_min: [f32; 2],
    bin_max: [f32; 2],
    lattice: Lattice,
}

struct LightView {
    pos: Vector3<f32>,
    /// Intensity times the squared distance to the bin centre.
    power: f32,
    /// Stage-plane rectangle [x0, x1, y0, y1] of each solid's shadow.
    shadow_rects: Vec<[f32; 4]>,
    /// Which solids' shadow rectangles cover each 2 mm cell of the stage.
    grid: ShadowGrid,
}

/// A coarse index of shadow rectangles: a bit per solid (the first 64;
/// any further ones are always tested) for every cell of the stage plane.
struct ShadowGrid {
    origin: [f32; 2],
    /// `origin + size * SHADOW_CELL_MM`: the far corner.
    end: [f32; 2],
    size: [usize; 2],
    cells: Vec<u64>,
    /// Solids tested wherever the point is: unbounded shadows and any
    /// beyond the 64th.
    always: u64,
    overflow: bool,
}

const SHADOW_CELL_MM: f32 = 2.0;

impl ShadowGrid {
    fn new(rects: &[[f32; 4]]) -> Self {
        let bounded =
            |r: &[f32; 4]| r[0] > f32::MIN && r[1] < f32::MAX && r[2] > f32::MIN && r[3] < f32::MAX;
        let mut lo = [f32::MAX, f32::MAX];
        let mut hi = [f32::MIN, f32::MIN];
        for r in rects.iter().take(64).filter(|r| bounded(r)) {
            lo = [lo[0].min(r[0]), lo[1].min(r[2])];
            hi = [hi[0].max(r[1]), hi[1].max(r[3])];
        }
        let cells_along =
            |a: usize| ((hi[a] - lo[a]) / SHADOW_CELL_MM).ceil().clamp(0.0, 4096.0) as usize + 1;
        let size = if lo[0] <= hi[0] {
            [cells_along(0), cells_along(1)]
        } else {
            [0, 0]
        };
        let mut grid = ShadowGrid {
            origin: lo,
            end: [0, 1].map(|a| lo[a] + size[a] as f32 * SHADOW_CELL_MM),
            size,
            cells: vec![0; size[0] * size[1]],
            always: 0,
            overflow: rects.len() > 64,
        };
        for (i, r) in rects.iter().enumerate().take(64) {
            if !bounded(r) {
                grid.always |= 1 << i;
                continue;
            }
            let (x0, y0) = grid.cell(r[0], r[2]);
            let (x1, y1) = grid.cell(r[1], r[3]);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    grid.cells[y * size[0] + x] |= 1 << i;
                }
            }
        }
        grid
    }

    /// The cell of a point, clamped to the grid.
    fn cell(&self, x: f32, y: f32) -> (usize, usize) {
        let c = |v: f32, a: usize| {
            (((v - self.origin[a]) / SHADOW_CELL_MM).max(0.0) as usize).min(self.size[a] - 1)
        };
        (c(x, 0), c(y, 1))
    }

    /// The solids whose shadow may cover (x, y).
    fn candidates(&self, x: f32, y: f32) -> u64 {
        // An empty grid has origin f32::MAX and nothing is inside it.
        let inside =
            x >= self.origin[0] && y >= self.origin[1] && x < self.end[0] && y < self.end[1];
        if !inside {
            return self.always;
        }
        // Inside, the offsets are >= 0 and below 4097 cells: u32 is exact
        // and cheaper than usize.
        let c = |v: f32, a: usize| {
            (((v - self.origin[a]) / SHADOW_CELL_MM) as u32 as usize).min(self.size[a] - 1)
        };
        self.cells[c(y, 1) * self.size[0] + c(x, 0)] | self.always
    }
}

impl<'a> View<'a> {
    fn new(r: &'a Renderer, eye: Eye, world: &World, arm: Option<&ArmOccluder>) -> Self {
        let cam = r.camera(eye);
        let pose = r.world_from_camera(eye, world);
        let mut solids = Vec::new();
        let mut looks = Vec::new();
        for (index, cube) in world.cubes.iter().enumerate() {
            if cube.place == Place::Tray {
                continue;
            }
            let mut solid = Solid::new(&OrientedBox::of_cube(cube), Material::Cube { index });
            if cube.defects.contains(&Defect::ChippedCorner) {
                solid = solid.with_chip(0.3 * cube.edge_mm() as f32);
            }
            let top_face = top_local_face(cube);
            let [r8, g8, b8] = cube.colour.map(|c| (f32::from(c) / 255.0).powf(2.2));
            looks.push(Some(CubeLook {
                albedo: 0.2126 * r8 + 0.7152 * g8 + 0.0722 * b8,
                id: u16::try_from(cube.id).unwrap_or(u16::MAX),
                top_face,
                seed: hash3(cube.id, 0xc0be, 7),
                black_line: cube.defects.contains(&Defect::BlackLine),
                dent: cube.defects.contains(&Defect::Dent),
                edge: cube.edge_mm() as f32,
            }));
            solids.push(solid);
        }
        let bin = &world.bin;
        let t = r.config.wall_thickness_mm;
        let [sx, sy] = bin.size_mm;
        let [cx, cy] = bin.centre_mm;
        let wall = |x: f64, y: f64, hx: f64, hy: f64| OrientedBox {
            pose: Isometry3::translation(x, y, bin.wall_mm / 2.0),
            half: Vector3::new(hx, hy, bin.wall_mm / 2.0),
        };
        if bin.wall_mm > 0.0 {
            for b in [
                wall(cx, cy + (sy + t) / 2.0, sx / 2.0 + t, t / 2.0),
                wall(cx, cy - (sy + t) / 2.0, sx / 2.0 + t, t / 2.0),
                wall(cx + (sx + t) / 2.0, cy, t / 2.0, sy / 2.0),
                wall(cx - (sx + t) / 2.0, cy, t / 2.0, sy / 2.0),
            ] {
                solids.push(Solid::new(&b, Material::BinWall));
                looks.push(None);
            }
        }
        for b in arm.map(ArmOccluder::boxes).into_iter().flatten() {
            solids.push(Solid::new(&b, Material::Arm));
            looks.push(None);
        }

        let rects = solids.iter().map(|s| pixel_rect(s, cam, &pose)).collect();
        let centre = Vector3::new(cx as f32, cy as f32, 0.0);
        let lights = r
            .config
            .lights
            .iter()
            .map(|l| {
                let pos = centre + Vector3::from(l.offset_mm).cast();
                let shadow_rects: Vec<[f32; 4]> =
                    solids.iter().map(|s| shadow_rect(s, &pos)).collect();
                let grid = ShadowGrid::new(&shadow_rects);
                LightView {
                    pos,
                    power: l.intensity * pos.metric_distance(&centre).powi(2),
                    shadow_rects,
                    grid,
                }
            })
            .collect();
        let origin: Vector3<f32> = pose.translation.vector.cast();
        View {
            rays: &r.rays[eye as usize],
            width: cam.width as usize,
            rot: pose.rotation.to_rotation_matrix().into_inner().cast(),
            origin,
            local_origins: solids.iter().map(|s| s.to_local(&origin)).collect(),
            solids,
            rects,
            looks,
            lights,
            config: &r.config,
            bin_min: [(cx - sx / 2.0) as f32, (cy - sy / 2.0) as f32],
            bin_max: [(cx + sx / 2.0) as f32, (cy + sy / 2.0) as f32],
            lattice: Lattice::new(r.config.texture_seed),
        }
    }

    fn row(
        &self,
        y: usize,
        img: &mut [u8],
        mut truth: Option<RowTruth>,
        cov: &mut Coverage,
        scratch: &mut RowScratch,
    ) {
        let yi = y as i32;
        let RowScratch {
            candidates,
            floor,
            table,
        } = scratch;
        candidates.clear();
        candidates.extend(
            (0..self.solids.len()).filter(|&i| self.rects[i][2] <= yi && yi < self.rects[i][3]),
        );
        floor.clear();
        table.clear();
        let rays = &self.rays[y * self.width..(y + 1) * self.width];
        for (x, ray) in rays.iter().enumerate() {
            let xi = x as i32;
            let d = self.rot * ray;
            let mut best: Option<(usize, solid::Hit)> = None;
            for &i in candidates.iter() {
                let r = &self.rects[i];
                if xi < r[0] || xi >= r[1] {
                    continue;
                }
                let s = &self.solids[i];
                if let Some(hit) = s.hit_local(&self.local_origins[i], &(s.rot_t * d), 0.0) {
                    if let Material::Cube { index } = s.material {
                        cov.footprint[index] += 1;
                        if self.looks[i]
                            .as_ref()
                            .is_some_and(|l| l.top_face == hit.face)
                        {
                            cov.top_face_footprint[index] += 1;
                        }
                    }
                    if best.is_none_or(|(_, b)| hit.t < b.t) {
                        best = Some((i, hit));
                    }
                }
            }
            let stage_t = if d.z < 0.0 {
                -self.origin.z / d.z
            } else {
                f32::INFINITY
            };
            let (depth, id, top) = match best {
                Some((i, hit)) if hit.t < stage_t => {
                    let p = self.origin + d * hit.t;
                    let (radiance, id, top) = self.shade_solid(i, hit.face, &p);
                    if let Material::Cube { index } = self.solids[i].material {
                        cov.visible[index] += 1;
                    }
                    img[x] = self.level(radiance);
                    (hit.t, id, top)
                }
                _ if stage_t.is_finite() => {
                    let p = self.origin + d * stage_t;
                    let on_floor = p.x >= self.bin_min[0]
                        && p.x <= self.bin_max[0]
                        && p.y >= self.bin_min[1]
                        && p.y <= self.bin_max[1];
                    if on_floor { &mut *floor } else { &mut *table }.push(x, &p);
                    (stage_t, 0, false)
                }
                _ => {
                    img[x] = self.level(0.0);
                    (f32::INFINITY, 0, false)
                }
            };
            if let Some(t) = truth.as_mut() {
                t.depth[x] = depth;
                t.inst[x] = id;
                t.top[x] = if top { id } else { 0 };
            }
        }
        self.shade_stage(floor, true, img);
        self.shade_stage(table, false, img);
    }

    /// The 8-bit level of a radiance: exposure, clipping, a gamma of 2.
    fn level(&self, radiance: f32) -> u8 {
        let v = (self.config.exposure * radiance).clamp(0.0, 1.0).sqrt();
        // v * 255 + 0.5 is exact in f64 (v has 24 significant bits), so
        // rounding it to f32 once is `v.mul_add(255.0, 0.5)`, without the
        // library call that an FMA is on baseline x86-64.
        (f64::from(v) * 255.0 + 0.5) as f32 as u8
    }

    /// Radiance, cube id (0 for walls and arm) and whether it is a top face.
    fn shade_solid(&self, i: usize, face: Face, p: &Vector3<f32>) -> (f32, u16, bool) {
        let s = &self.solids[i];
        let local = s.to_local(p);
        let mut normal = s.local_normal(face);
        let (albedo, id, top) = match &self.looks[i] {
            Some(look) => {
                let (albedo, bent) = cube_surface(&self.lattice, look, s, face, &local);
                normal = bent;
                (albedo, look.id, face == look.top_face)
            }
            None if s.material == Material::Arm => (0.55, 0, false),
            None => {
                let m = self.lattice.mottle(p.x * 0.2 + 13.0, (p.y + p.z) * 0.2);
                (
                    self.config.bin_albedo * (1.0 + self.config.texture_contrast * m),
                    0,
                    false,
                )
            }
        };
        let n = s.rot * normal;
        (albedo * self.irradiance(p, &n, Some(i)), id, top)
    }

    /// Shade stage points [`LANES`] at a time into their pixels: the bin
    /// floor (`floor`) or the table around the bin.
    fn shade_stage(&self, points: &StagePoints, floor: bool, img: &mut [u8]) {
        let c = self.config.texture_contrast;
        let tex = &self.lattice;
        let lanes = |f: &dyn Fn(usize) -> f32| -> Lanes { std::array::from_fn(f) };
        for start in (0..points.x.len()).step_by(LANES) {
            let (px, py, pz) = (
                points.lanes(0, start),
                points.lanes(1, start),
                points.lanes(2, start),
            );
            let albedo = if floor {
                // Moulded plastic: a faint mottle and a fine grain.
                let grain =
                    tex.noise_lanes(&px.map(|x| x * 3.0 + 101.0), &py.map(|y| y * 3.0 + 33.0));
                let m = tex.mottle_lanes(&px.map(|x| x * 0.15 + 5.0), &py.map(|y| y * 0.15 + 9.0));
                lanes(&|k| self.config.bin_albedo * (1.0 + c * m[k] + 0.3 * c * (grain[k] - 0.5)))
            } else {
                // A wooden table: streaks along x, knots across.
                let streak = tex.mottle_lanes(&px.map(|x| x * 0.02 + 150.0), &py.map(|y| y * 0.6));
                let knots = tex.mottle_lanes(&px.map(|x| x * 0.1), &py.map(|y| y * 0.1 + 60.0));
                lanes(&|k| {
                    self.config.stage_albedo * (1.0 + c * (1.5 * streak[k] + 0.5 * knots[k]))
                })
            };
            let e = self.stage_irradiance(&px, &py, &pz);
            for (k, &x) in points.x[start..].iter().take(LANES).enumerate() {
                img[x] = self.level(albedo[k] * e[k]);
            }
        }
    }

    /// [`View::irradiance`] of stage points (normal +z, on no solid), lane
    /// by lane with the same arithmetic; a shadow ray is only cast where
    /// the shadow grid names a solid.
    fn stage_irradiance(&self, px: &Lanes, py: &Lanes, pz: &Lanes) -> Lanes {
        let mut e = [self.config.ambient * (0.6 + 0.4 * 1.0f32); LANES];
        for light in &self.lights {
            let l = light.pos;
            let (tx, ty, tz): (Lanes, Lanes, Lanes) = (
                std::array::from_fn(|k| l.x - px[k]),
                std::array::from_fn(|k| l.y - py[k]),
                std::array::from_fn(|k| l.z - pz[k]),
            );
            let dist2: Lanes =
                std::array::from_fn(|k| tx[k] * tx[k] + ty[k] * ty[k] + tz[k] * tz[k]);
            // n . to_light with n = +z is (0 + 0) + tz: tz, or a zero of either
            // sign where tz is zero, which is not lit either way.
            let cos: Lanes = std::array::from_fn(|k| tz[k] / dist2[k].sqrt());
            let s: Lanes = std::array::from_fn(|k| l.z / (l.z - pz[k]).max(1e-3));
            let (qx, qy): (Lanes, Lanes) = (
                std::array::from_fn(|k| l.x - tx[k] * s[k]),
                std::array::from_fn(|k| l.y - ty[k] * s[k]),
            );
            for k in 0..LANES {
                if cos[k] <= 0.0 {
                    continue;
                }
                let bits = light.grid.candidates(qx[k], qy[k]);
                if (bits != 0 || light.grid.overflow)
                    && self.shadowed(
                        &Vector3::new(px[k], py[k], pz[k]),
                        &Vector3::new(tx[k], ty[k], tz[k]),
                        light,
                        None,
                    )
                {
                    continue;
                }
                e[k] += light.power * cos[k] / dist2[k];
            }
        }
        e
    }

    /// Light arriving at `p` with normal `n`; `own` is the solid it lies on.
    fn irradiance(&self, p: &Vector3<f32>, n: &Vector3<f32>, own: Option<usize>) -> f32 {
        let mut e = self.config.ambient * (0.6 + 0.4 * n.z.max(0.0));
        for light in &self.lights {
            let to_light = light.pos - p;
            let dist2 = to_light.norm_squared();
            let cos = n.dot(&to_light) / dist2.sqrt();
            if cos <= 0.0 || self.shadowed(p, &to_light, light, own) {
                continue;
            }
            e += light.power * cos / dist2;
        }
        e
    }

    fn shadowed(
        &self,
        p: &Vector3<f32>,
        to_light: &Vector3<f32>,
        light: &LightView,
        own: Option<usize>,
    ) -> bool {
        // The line from the light through p meets the stage at q.
        let s = light.pos.z / (light.pos.z - p.z).max(1e-3);
        let q = light.pos - to_light * s;
        let mut bits = light.grid.candidates(q.x, q.y);
        if bits == 0 && !light.grid.overflow {
            return false;
        }
        let origin = p + to_light * 1e-4;
        let blocks = |i: usize| {
            let r = &light.shadow_rects[i];
            Some(i) != own
                && q.x >= r[0]
                && q.x <= r[1]
                && q.y >= r[2]
                && q.y <= r[3]
                && self.solids[i]
                    .hit(&origin, to_light, 0.0)
                    .is_some_and(|h| h.t < 1.0)
        };
        while bits != 0 {
            let i = bits.trailing_zeros() as usize;
            if blocks(i) {
                return true;
            }
            bits &= bits - 1;
        }
        light.grid.overflow && (64..light.shadow_rects.len()).any(blocks)
    }
}

/// Albedo and shading normal (local) of a point on a cube.
fn cube_surface(
    tex: &Lattice,
    look: &CubeLook,
    s: &Solid,
    face: Face,
    local: &Vector3<f32>,
) -> (f32, Vector3<f32>) {
    let normal = s.local_normal(face);
    // Face coordinates: the two local axes across the face.
    let axis = usize::from(face / 2).min(2);
    let (u_axis, v_axis) = ((axis + 1) % 3, (axis + 2) % 3);
    let (u, v) = (local[u_axis], local[v_axis]);
    // Each cube and face has its own patch of the texture.
    let seed = look
        .seed
        .wrapping_add(u32::from(face).wrapping_mul(0x9e37_79b1));
    let (ou, ov) = ((seed & 0xff) as f32, ((seed >> 8) & 0xff) as f32);
    let mut albedo = look.albedo * (1.0 + 0.12 * tex.mottle(u * 1.5 + ou, v * 1.5 + ov));
    if face == CHIP_FACE {
        // Broken material is rougher and lighter than the moulded skin.
        return (
            albedo * (1.15 + 0.3 * (tex.noise(u * 8.0 + ov, v * 8.0 + ou) - 0.5)),
            normal,
        );
    }
    // Edges are slightly rounded: they turn away from the light.
    let edge_dist = (s.half[u_axis] - u.abs()).min(s.half[v_axis] - v.abs());
    let bevel = 0.04 * look.edge;
    if edge_dist < bevel {
        albedo *= 0.75 + 0.25 * edge_dist / bevel;
    }
    if look.black_line {
        // A painted ring round the cube's local x axis, off-centre.
        let at = (unit(look.seed) - 0.5) * 0.5 * s.half.x * 2.0;
        let half_width = (0.03 * look.edge).max(0.15);
        if axis != 0 && (local.x - at).abs() < half_width {
            albedo = 0.03;
        }
    }
    if look.dent && face == 5 {
        // A shallow round dent in the local top face: its slopes face the
        // dent's centre.
        let radius = 0.28 * look.edge;
        let cu = (unit(look.seed >> 3) - 0.5) * 0.6 * s.half[u_axis];
        let cv = (unit(look.seed >> 5) - 0.5) * 0.6 * s.half[v_axis];
        let (du, dv) = (u - cu, v - cv);
        let r2 = (du * du + dv * dv) / (radius * radius);
        if r2 < 1.0 {
            let mut bent = normal;
            bent[u_axis] -= 0.9 * du / radius;
            bent[v_axis] -= 0.9 * dv / radius;
            return (albedo * 0.9, bent.normalize());
        }
    }
    (albedo, normal)
}

/// The local face of a cube that points most upwards (0..6: -x, +x, -y, +y,
/// -z, +z), as the renderer picks it for the top-face masks.
pub fn top_local_face(cube: &Cube) -> Face {
    let up = |f: Face| {
        let sign = if f.is_multiple_of(2) { -1.0 } else { 1.0 };
        (cube.pose.rotation * Vector3::ith(usize::from(f / 2), sign)).z
    };
    (0..6u8)
        .max_by(|&a, &b| up(a).total_cmp(&up(b)))
        .unwrap_or(5)
}

/// The cube's defects that [`cube_surface`] draws on a local face: the
/// black ring runs round the local x axis (faces across y and z), the dent
/// is in the local +z face, the chipped corner cuts the +x, +y, +z faces.
pub fn defects_on_face(cube: &Cube, face: Face) -> Vec<Defect> {
    cube.defects
        .iter()
        .copied()
        .filter(|d| match d {
            Defect::BlackLine => face / 2 != 0,
            Defect::Dent => face == 5,
            Defect::ChippedCorner => face % 2 == 1,
        })
        .collect()
}

/// The pixel rectangle a solid can cover, from its projected corners plus a
/// margin for the bulge of distorted edges; the whole image if a corner is
/// behind the camera.
fn pixel_rect(s: &Solid, cam: &Camera, world_from_cam: &Isometry3<f64>) -> [i32; 4] {
    let (w, h) = (cam.width as i32, cam.height as i32);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for c in s.corners() {
        let p = world_from_cam.inverse_transform_point(&Point3::from(c.cast::<f64>()));
        let Some(px) = cam.project(&p) else {
            return [0, w, 0, h];
        };
        x0 = x0.min(px.x);
        x1 = x1.max(px.x);
        y0 = y0.min(px.y);
        y1 = y1.max(px.y);
    }
    const MARGIN: f64 = 3.0;
    let clamp = |v: f64, hi: i32| (v as i32).clamp(0, hi);
    [
        clamp(x0 - MARGIN, w),
        clamp(x1 + MARGIN + 1.0, w),
        clamp(y0 - MARGIN, h),
        clamp(y1 + MARGIN + 1.0, h),
    ]
}

/// Where a solid's shadow from a point light falls on the stage plane, as a
/// rectangle; everything if part of the solid is above the light.
fn shadow_rect(s: &Solid, light: &Vector3<f32>) -> [f32; 4] {
    let mut r = [f32::MAX, f32::MIN, f32::MAX, f32::MIN];
    for c in s.corners() {
        if c.z >= light.z - 1e-3 {
            return [f32::MIN, f32::MAX, f32::MIN, f32::MAX];
        }
        let q = light + (c - light) * (light.z / (light.z - c.z));
        r = [r[0].min(q.x), r[1].max(q.x), r[2].min(q.y), r[3].max(q.y)];
    }
    // The stage hit point of a shadow ray is computed in single precision.
    [r[0] - 0.01, r[1] + 0.01, r[2] - 0.01, r[3] + 0.01]
}

/// Separable Gaussian blur in place, rows then columns, the image's
/// border pixels repeated outwards. Each output is the sum of its taps in
/// kernel order, computed for a whole row at a time (so that the compiler
/// vectorises it).
fn blur(image: &mut [u8], w: usize, sigma: f32) {
    let radius = (2.5 * sigma).ceil() as isize;
    let kernel: Vec<f32> = (-radius..=radius)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f32 = kernel.iter().sum();
    let kernel: Vec<f32> = kernel.iter().map(|k| k / sum).collect();
    let r = radius as usize;
    let h = image.len() / w;
    let mut tmp = vec![0f32; image.len()];
    tmp.par_chunks_mut(w)
        .zip(image.par_chunks(w))
        .for_each_init(
            || vec![0f32; w + 2 * r],
            |padded, (out, row)| {
                for (x, p) in padded.iter_mut().enumerate() {
                    *p = f32::from(row[x.saturating_sub(r).min(w - 1)]);
                }
                weighted_sum(out, &kernel, |k| &padded[k..k + w]);
            },
        );
    image.par_chunks_mut(w).enumerate().for_each_init(
        || vec![0f32; w],
        |acc, (y, row)| {
            weighted_sum(acc, &kernel, |k| {
                let ys = (y + k).saturating_sub(r).min(h - 1);
                &tmp[ys * w..(ys + 1) * w]
            });
            for (o, v) in row.iter_mut().zip(acc.iter()) {
                *o = (v + 0.5) as u8;
            }
        },
    );
}

/// `out[x] = sum over k of kernel[k] * tap(k)[x]`, added in order of k.
fn weighted_sum<'a>(out: &mut [f32], kernel: &[f32], tap: impl Fn(usize) -> &'a [f32]) {
    for (k, &wt) in kernel.iter().enumerate() {
        let src = &tap(k)[..out.len()];
        if k == 0 {
            for (o, &v) in out.iter_mut().zip(src) {
                *o = wt * v;
            }
        } else {
            for (o, &v) in out.iter_mut().zip(src) {
                *o += wt * v;
            }
        }
    }
}

/// Read noise plus shot noise, approximately Gaussian (a sum of three
/// uniform variates), different for every pixel, eye and seed.
fn add_noise(image: &mut [u8], w: usize, sigma: f32, seed: u64, eye: Eye) {
    let s = (seed as u32) ^ ((seed >> 32) as u32).rotate_left(7) ^ (eye as u32 * 0x6a09_e667);
    // The noise's standard deviation at each grey level.
    let sd: [f32; 256] =
        std::array::from_fn(|level| sigma * (0.4 + 0.6 * level as f32 / 128.0).sqrt());
    image.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, v) in row.iter_mut().enumerate() {
            // Three 10-bit uniforms from one hash.
            let h = hash3(x as u32, y as u32, s);
            let g = ((h & 1023) + ((h >> 10) & 1023) + ((h >> 20) & 1023)) as f32 / 1024.0 - 1.5;
            *v = round_to_u8(f32::from(*v) + 2.0 * g * sd[usize::from(*v)]);
        }
    });
}

/// `v.round().clamp(0.0, 255.0) as u8` (rounding half away from zero) for
/// |v| < 2^23, without the library call that `round` is on baseline x86-64.
fn round_to_u8(v: f32) -> u8 {
    let t = v as i32;
    // v - t is exact: both lie within one binade of v or t is 0.
    let r = t + i32::from(v - t as f32 >= 0.5);
    r.clamp(0, 255) as u8
}
