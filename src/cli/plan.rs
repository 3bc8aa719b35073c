//! `pickcell plan`: the whole perception chain on one raw stereo pair, and
//! `pickcell bench plan`: its accuracy against the twin's ground truth,
//! with the fusion ablation (stereo alone, mean, mode, plane).

use std::collections::VecDeque;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use calib::StereoRig;
use twin::arm::collision;
use twin::arm::tool::{
    gripper_pick, suction_pick, tool_frame, Miss, ToolGeometry, ToolKind as TwinTool,
};
use twin::render::output::{render_pair, CubeTruth};
use twin::render::{Eye, RenderConfig, Renderer};
use twin::world::World;

use super::twin::tool_geometry;
use crate::cell::{Pose, ToolKind};
use crate::config::Config;
use crate::controller::perceiver::PickGeometry;
use crate::controller::tool_of;
use crate::perception::{Perception, PerceptionSettings, StageTimes};
use crate::plan::contacts::{
    gripper_contacts, suction_contacts, Footprint, Obstacle, Target, Thing,
};
use crate::plan::select::{self, Choice, NoPick};
use crate::plan::{overlay, table, Plan, Planner, Tool};
use crate::vision::corners::GrayView;
use crate::vision::depth::Reprojector;
use crate::vision::fuse::{DepthMethod, DisparityView};
use crate::vision::instance::Instance;
use crate::vision::layers::layer_of;
use crate::vision::pfm::Pfm;
use crate::vision::rectify::RemapTable;

/// The shipped model, relative to the repository root.
const DEFAULT_MODEL: &str = "models/segment.onnx";

/// Plan one raw stereo pair: rectify, stereo, segment, fuse, corners, plan.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Raw left image (PNG; colour is converted to grey).
    #[arg(long)]
    pub left: PathBuf,
    /// Raw right image (PNG).
    #[arg(long)]
    pub right: PathBuf,
    /// Stereo calibration (calib.toml).
    #[arg(long)]
    pub calib: PathBuf,
    /// Cell configuration (pickcell.toml); default: the built-in defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Segmentation model; default: the configuration's, or
    /// models/segment.onnx without --config.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Print the plan as JSON lines instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write an overlay PNG (rectified-left coordinates): masks, numbers,
    /// corners and the chosen workpiece.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Write what the plan was made from into this directory (created if
    /// missing): left.png (the rectified left image), disparity.pfm
    /// (rectified, px, +inf invalid) and masks.png (16-bit instance ids,
    /// the table's `No`, 0 = none).
    #[arg(long)]
    pub dump: Option<PathBuf>,
}

fn load_gray(path: &Path) -> anyhow::Result<image::GrayImage> {
    Ok(image::open(path)
        .with_context(|| format!("reading image {}", path.display()))?
        .to_luma8())
}

fn load_config(path: Option<&Path>, model: Option<&Path>) -> anyhow::Result<(Config, PathBuf)> {
    let config = match path {
        Some(p) => Config::load(p).with_context(|| format!("loading {}", p.display()))?,
        None => Config::default(),
    };
    let model = match (model, path) {
        (Some(m), _) => m.to_path_buf(),
        (None, Some(_)) => config.segment.model.clone(),
        (None, None) => PathBuf::from(DEFAULT_MODEL),
    };
    Ok((config, model))
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn times_line(t: &StageTimes) -> String {
    format!(
        "times: rectify {:.1} ms, stereo {:.1} ms, segment {:.1} ms, plan {:.1} ms, total {:.1} ms",
        ms(t.rectify),
        ms(t.stereo),
        ms(t.segment),
        ms(t.plan),
        ms(t.total())
    )
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let (config, model) = load_config(args.config.as_deref(), args.model.as_deref())?;
    let rig = StereoRig::load(&args.calib)
        .with_context(|| format!("loading calibration {}", args.calib.display()))?;
    let left = load_gray(&args.left)?;
    let right = load_gray(&args.right)?;
    for (path, img) in [(&args.left, &left), (&args.right, &right)] {
        if img.dimensions() != (rig.left.width, rig.left.height) {
            anyhow::bail!(
                "{} is {}x{} px, the calibration {} is {}x{} px",
                path.display(),
                img.width(),
                img.height(),
                args.calib.display(),
                rig.left.width,
                rig.left.height
            );
        }
    }
    let settings = PerceptionSettings::from_config(&config, &rig);
    let mut perception = Perception::new(&rig, settings, &model)
        .with_context(|| format!("setting up perception with model {}", model.display()))?;
    perception.perceive(left.as_raw(), right.as_raw())?;
    // The cell's choice: picks out of the arm's reach are ruled out, and
    // the table says why; nothing-to-pick is in the table too.
    let _ = PickGeometry::new(&config, &rig, tool_of(&config)).reachable_pick(&mut perception);
    let plan = perception.plan().clone();
    let mut out = std::io::stdout().lock();
    if args.json {
        table::write_json_lines(&plan, &mut out)?;
    } else {
        write!(out, "{}", table::table(&plan))?;
    }
    if let Some(path) = &args.overlay {
        let (w, h) = perception.size();
        let image = GrayView::new(w, h, perception.rectified_left()).expect("sized at start-up");
        overlay::render(
            image,
            perception.instances(),
            &plan,
            perception.planner().corners(),
        )
        .save(path)
        .with_context(|| format!("writing overlay {}", path.display()))?;
    }
    if let Some(dir) = &args.dump {
        dump(&perception, dir)?;
    }
    // With --json stdout stays pure JSON lines.
    if args.json {
        eprintln!("{}", times_line(&perception.times()));
    } else {
        writeln!(out, "{}", times_line(&perception.times()))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The rectified left image, the disparity and the instance labels of the
/// last frame, for looking at a plan in other tools.
fn dump(perception: &Perception, dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("creating dump directory {}", dir.display()))?;
    let (w, h) = perception.size();
    let path = dir.join("left.png");
    image::GrayImage::from_raw(w as u32, h as u32, perception.rectified_left().to_vec())
        .context("rectified image size does not match the frame")?
        .save(&path)
        .with_context(|| format!("writing {}", path.display()))?;
    Pfm::from_disparity16(w, h, perception.disparity()).save(&dir.join("disparity.pfm"))?;
    let mut labels = vec![0u16; w * h];
    for inst in perception.instances() {
        for (x, y) in inst.mask.pixels() {
            labels[y as usize * w + x as usize] = u16::try_from(inst.id).unwrap_or(u16::MAX);
        }
    }
    let path = dir.join("masks.png");
    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(w as u32, h as u32, labels)
        .context("label image size does not match the frame")?
        .save(&path)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Accuracy of the whole chain on rendered twin scenes, against their
/// ground truth, with the fusion ablation.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Directory of scene files (*.toml), e.g. config/scenes.
    #[arg(long)]
    pub scenes: Option<PathBuf>,
    /// Also this many generated held-out scenes (5 and 10 mm cubes, 1-3
    /// layers).
    #[arg(long, default_value_t = 0)]
    pub random: u32,
    /// Seed of the generated scenes (their generator seeds are
    /// 7_000_000 + 1000 * seed + i, apart from the training data's).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Put each generated heap anywhere on the floor (against the walls, in
    /// the corners) instead of around the bin centre.
    #[arg(long)]
    pub anywhere: bool,
    /// Cell configuration; default: the built-in defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Segmentation model; default as for `pickcell plan`.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Print one line per scene.
    #[arg(long)]
    pub verbose: bool,
}

/// A generated held-out scene: `i` decides size, count and layers;
/// `anywhere` puts its heap anywhere on the floor.
pub fn random_scene(seed: u64, i: u32, anywhere: bool) -> anyhow::Result<World> {
    let edge = if i.is_multiple_of(2) { 10.0 } else { 5.0 };
    let layers = 1 + i % 3;
    let count = layers * 2 + (i / 3) % 5;
    let text = format!(
        "[generate]\ncount = {count}\nedge_mm = {edge:.1}\nlayers = {layers}\nseed = {}\nanywhere = {anywhere}\n",
        7_000_000 + 1000 * seed + u64::from(i)
    );
    Ok(twin::scene::parse(&text, &format!("random scene {i}"))?)
}

/// A visible cube's ground truth.
#[derive(Debug, Clone, Copy)]
pub struct TruthFace {
    pub id: u32,
    pub edge_mm: f32,
    pub centre_mm: [f32; 3],
    pub layer: u32,
    pub yaw_deg: f32,
    /// Share of the top face that the left camera sees: its visible
    /// top-face pixels over the area of the whole face's projection.
    pub visible_fraction: f32,
}

/// A located face of a plan (or of the stereo-alone baseline).
#[derive(Debug, Clone, Copy)]
pub struct Found {
    /// Index of the plan row; `None` for the stereo-alone baseline.
    pub row: Option<usize>,
    pub centre_mm: [f32; 3],
    pub layer: u32,
    pub angle_deg: Option<f32>,
    /// The plan trusts the row's angle and centre ([`select::doubt`]);
    /// false for the stereo-alone baseline.
    pub centre_measured: bool,
    /// The cube whose top-face pixels most of the row's mask shows (twin
    /// truth); `None` without a mask or where it shows none.
    pub covers: Option<u32>,
}

/// One detection matched to a truth face.
#[derive(Debug, Clone, Copy)]
pub struct Match {
    pub truth: TruthFace,
    pub row: Option<usize>,
    pub centre_mm: [f32; 3],
    pub layer: u32,
    pub angle_deg: Option<f32>,
    pub centre_measured: bool,
}

impl Match {
    pub fn xy_error_mm(&self) -> f32 {
        (self.centre_mm[0] - self.truth.centre_mm[0])
            .hypot(self.centre_mm[1] - self.truth.centre_mm[1])
    }

    pub fn angle_error_deg(&self) -> Option<f32> {
        self.angle_deg
            .map(|a| crate::vision::angle::error_mod90(a, self.truth.yaw_deg))
    }
}

/// Detections against the visible truth of one scene.
#[derive(Debug, Clone, Default)]
pub struct SceneScore {
    pub visible: usize,
    pub detections: usize,
    pub matches: Vec<Match>,
    /// The plan row chosen for picking, if the plan chose one.
    pub picked_row: Option<usize>,
    /// What the twin's tool takes at that pick ([`Evaluator::try_pick`]).
    pub trial: Option<Result<u32, Miss>>,
    /// Why the plan chose nothing, if it did.
    pub no_pick: Option<NoPick>,
    /// For a plan that chose nothing: a wholly visible cube the twin's tool
    /// takes at its true pose ([`Evaluator::free_in_truth`]).
    pub free_in_truth: Option<u32>,
    /// For a plan that chose nothing: a wholly visible cube the plan's own
    /// tool model finds free among the true cubes
    /// ([`Evaluator::free_by_plan_geometry`]).
    pub free_by_plan_geometry: Option<u32>,
    /// For a plan that chose nothing: its table, for `--verbose`.
    pub no_pick_table: Option<String>,
    /// Per row without depth that a half-occlusion gave a top
    /// ([`Planner::hidden_tops`]) and that shows a cube's top face: that
    /// top and the cube's true one, mm.
    pub hidden_tops: Vec<(f32, f32)>,
}

impl SceneScore {
    /// The truth face the chosen pick matched; `None` without a pick or
    /// when the pick matched no cube.
    pub fn pick(&self) -> Option<&Match> {
        let row = self.picked_row?;
        self.matches.iter().find(|m| m.row == Some(row))
    }
}

/// Greedy nearest matching: closest pairs first, each side once, only
/// within half the cube's edge; first in 3-D, then in xy for what is left
/// (a detection only with the face its mask shows).
fn match_faces(truth: &[TruthFace], found: &[Found], picked_row: Option<usize>) -> SceneScore {
    let mut pairs = Vec::new();
    for (i, t) in truth.iter().enumerate() {
        for (j, f) in found.iter().enumerate() {
            let d = (0..3)
                .map(|k| (t.centre_mm[k] - f.centre_mm[k]).powi(2))
                .sum::<f32>()
                .sqrt();
            if d <= t.edge_mm / 2.0 {
                pairs.push((d, i, j));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    // A second round pairs a detection with the face its mask shows, within
    // half an edge in xy alone: a face found at a wrong depth then counts as
    // a depth error (and a wrong layer, if it is that far off), not as a
    // false detection. A second piece of a face already paired, or a mask
    // mostly over another face, stays unpaired.
    let mut flat = Vec::new();
    for (i, t) in truth.iter().enumerate() {
        for (j, f) in found.iter().enumerate() {
            if f.covers != Some(t.id) {
                continue;
            }
            let d = (t.centre_mm[0] - f.centre_mm[0]).hypot(t.centre_mm[1] - f.centre_mm[1]);
            if d <= t.edge_mm / 2.0 {
                flat.push((d, i, j));
            }
        }
    }
    flat.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut t_used, mut f_used) = (vec![false; truth.len()], vec![false; found.len()]);
    let mut matches = Vec::new();
    for (_, i, j) in pairs.into_iter().chain(flat) {
        if !t_used[i] && !f_used[j] {
            t_used[i] = true;
            f_used[j] = true;
            let f = found[j];
            matches.push(Match {
                truth: truth[i],
                row: f.row,
                centre_mm: f.centre_mm,
                layer: f.layer,
                angle_deg: f.angle_deg,
                centre_measured: f.centre_measured,
            });
        }
    }
    SceneScore {
        visible: truth.len(),
        detections: found.len(),
        matches,
        picked_row,
        trial: None,
        no_pick: None,
        free_in_truth: None,
        free_by_plan_geometry: None,
        no_pick_table: None,
        hidden_tops: Vec::new(),
    }
}

/// The plan's fused rows; `covers` per row ([`Found::covers`]).
fn plan_faces(plan: &Plan, covers: &[Option<u32>]) -> Vec<Found> {
    plan.rows
        .iter()
        .enumerate()
        .filter_map(|(i, r)| {
            let f = r.face()?;
            Some(Found {
                row: Some(i),
                centre_mm: [f.centre_mm[0], f.centre_mm[1], f.z_mm],
                layer: r.layer?,
                angle_deg: r.angle_deg,
                centre_measured: select::pose_measured(r),
                covers: covers.get(i).copied().flatten(),
            })
        })
        .collect()
}

/// The table of a plan that chose nothing, and which of its rows the free
/// cubes of [`SceneScore`] are.
fn no_pick_table(plan: &Plan, score: &SceneScore) -> String {
    let mut text = table::table(plan);
    let row_of = |id: Option<u32>| {
        let m = score.matches.iter().find(|m| Some(m.truth.id) == id)?;
        m.row.map(|r| plan.rows[r].no)
    };
    for (whose, id) in [
        ("the twin's tool", score.free_in_truth),
        ("the plan's model", score.free_by_plan_geometry),
    ] {
        if id.is_some() {
            text += &format!("free by {whose}: cube {id:?}, row {:?}\n", row_of(id));
        }
    }
    text
}

/// Index of the plan's chosen row.
fn picked_row(plan: &Plan) -> Option<usize> {
    match plan.choice {
        Choice::Pick(p) => Some(p.row),
        Choice::None(_) => None,
    }
}

/// Stereo alone: 4-connected regions of valid points above the floor whose
/// neighbours differ by less than `step_mm` in z; each region of at least
/// `min_pixels` is one face at its median z and mean x, y. Without masks
/// there is no size class, so the layer uses `edge_mm`.
fn stereo_faces(
    disparity: &[u16],
    width: usize,
    map: &Reprojector,
    edge_mm: f32,
    min_pixels: usize,
) -> Vec<Found> {
    const STEP_MM: f64 = 1.0;
    let floor_mm = f64::from(edge_mm) / 2.0;
    let points: Vec<Option<[f64; 3]>> = disparity
        .iter()
        .enumerate()
        .map(|(i, &d)| {
            let p = map.cell_point((i % width) as f64, (i / width) as f64, d)?;
            (p.z > floor_mm && p.z < 150.0).then_some([p.x, p.y, p.z])
        })
        .collect();
    let height = disparity.len() / width;
    let mut seen = vec![false; points.len()];
    let mut queue = VecDeque::new();
    let mut faces = Vec::new();
    for start in 0..points.len() {
        if seen[start] || points[start].is_none() {
            continue;
        }
        seen[start] = true;
        queue.push_back(start);
        let mut region = Vec::new();
        while let Some(i) = queue.pop_front() {
            let p = points[i].expect("queued points are valid");
            region.push(p);
            let (u, v) = (i % width, i / width);
            let mut near = Vec::with_capacity(4);
            if u > 0 {
                near.push(i - 1);
            }
            if u + 1 < width {
                near.push(i + 1);
            }
            if v > 0 {
                near.push(i - width);
            }
            if v + 1 < height {
                near.push(i + width);
            }
            for j in near {
                if let Some(q) = points[j] {
                    if !seen[j] && (q[2] - p[2]).abs() < STEP_MM {
                        seen[j] = true;
                        queue.push_back(j);
                    }
                }
            }
        }
        if region.len() < min_pixels {
            continue;
        }
        let n = region.len() as f64;
        let x = region.iter().map(|p| p[0]).sum::<f64>() / n;
        let y = region.iter().map(|p| p[1]).sum::<f64>() / n;
        let mut zs: Vec<f64> = region.iter().map(|p| p[2]).collect();
        zs.sort_by(f64::total_cmp);
        let z = zs[zs.len() / 2] as f32;
        faces.push(Found {
            row: None,
            centre_mm: [x as f32, y as f32, z],
            layer: layer_of(z, edge_mm),
            angle_deg: None,
            centre_measured: false,
            covers: None,
        });
    }
    faces
}

/// Scores of one scene: the whole chain, then each ablation variant.
pub struct SceneResult {
    pub chain: SceneScore,
    pub capture_to_plan: Duration,
    /// The chain's own stage times of that frame.
    pub stages: StageTimes,
    /// Stereo alone, mean, mode, plane.
    pub ablation: [SceneScore; 4],
}

pub const VARIANTS: [&str; 4] = [
    "stereo alone",
    "masks + mean",
    "masks + mode",
    "masks + plane",
];

/// Renders scenes for one rig and scores the chain on them.
pub struct Evaluator {
    renderer: Renderer,
    perception: Perception,
    planners: [Planner; 3],
    min_pixels: usize,
    /// The configured workpiece edge (the stereo-alone baseline's layer
    /// height).
    edge_mm: f32,
    /// Where the cell puts the tool for a chosen pick.
    grasp: PickGeometry,
    /// The twin's tool at the configured sizes, which judges that pick.
    tool: ToolGeometry,
    /// The last scene's pick within the arm's reach: the row's number and
    /// where the cell puts the tool.
    picked: Option<(u32, Pose)>,
}

impl Evaluator {
    pub fn new(config: &Config, model: &Path, rig: StereoRig) -> anyhow::Result<Evaluator> {
        let settings = PerceptionSettings::from_config(config, &rig);
        let min_pixels = settings.plan.fuse.min_valid_pixels;
        let planner = |method| {
            let mut p = settings.plan.clone();
            p.fuse.method = method;
            Planner::new(p)
        };
        let planners = [
            planner(DepthMethod::Mean)?,
            planner(DepthMethod::Mode)?,
            planner(DepthMethod::Plane)?,
        ];
        let perception = Perception::new(&rig, settings, model)
            .with_context(|| format!("setting up perception with model {}", model.display()))?;
        let grasp = PickGeometry::new(config, &rig, tool_of(config));
        let renderer = Renderer::new(rig, RenderConfig::default());
        Ok(Evaluator {
            renderer,
            perception,
            planners,
            min_pixels,
            edge_mm: config.workpiece.edge_mm as f32,
            grasp,
            tool: tool_geometry(config),
            picked: None,
        })
    }

    /// Where the cell puts the tool for the last scene's chosen pick, and
    /// the row's number.
    pub fn pick_pose(&self) -> Option<(u32, Pose)> {
        self.picked
    }

    /// The chosen pick tried on the true scene: the twin's tool at the pose
    /// the cell commands for it ([`PickGeometry::grasp_pose`]), judged by the
    /// twin's own grasp rules, which the demo's arm follows too. Jaws that
    /// would sweep into a neighbour give `Miss::Blocked`, and so does a cup
    /// that takes its cube but meets another (in the demo, a collision).
    fn try_pick(&self, world: &World) -> Option<Result<u32, Miss>> {
        let (_, pose) = self.pick_pose()?;
        let mm = |um: i32| f64::from(um) / 1000.0;
        Some(self.trial_at(
            world,
            [mm(pose.x_um), mm(pose.y_um)],
            mm(pose.z_um) - self.grasp.stage_z_mm,
            mm(pose.r_mdeg),
        ))
    }

    /// The twin's tool at `xy`, `z_mm` above the stage, turned to `r_deg`.
    fn trial_at(&self, world: &World, xy: [f64; 2], z_mm: f64, r_deg: f64) -> Result<u32, Miss> {
        let frame = tool_frame(xy[0], xy[1], z_mm, r_deg);
        match self.grasp.tool {
            ToolKind::Gripper => gripper_pick(world, &frame, &self.tool),
            ToolKind::Suction => suction_pick(world, &frame, &self.tool).and_then(|id| {
                let by: Vec<u32> =
                    collision::touching(world, &frame, TwinTool::SuctionCup, 0.0, &self.tool)
                        .into_iter()
                        .filter(|&other| other != id)
                        .collect();
                if by.is_empty() {
                    Ok(id)
                } else {
                    Err(Miss::Blocked { id, by })
                }
            }),
        }
    }

    /// The first wholly visible face of `truth` that the twin's tool takes at
    /// its true pose (either pair of sides for the jaws): for a plan that
    /// chose nothing, a pick that was there to be had.
    fn free_in_truth(&self, world: &World, truth: &[TruthFace]) -> Option<u32> {
        truth
            .iter()
            .filter(|t| t.visible_fraction >= WHOLLY_VISIBLE)
            .find(|t| {
                let [x, y, z] = t.centre_mm.map(f64::from);
                let z = z - self.grasp.grasp_depth_mm;
                [0.0, 90.0].iter().any(|turn| {
                    self.trial_at(world, [x, y], z, f64::from(t.yaw_deg) + turn)
                        .is_ok_and(|id| id == t.id)
                })
            })
            .map(|t| t.id)
    }

    /// The first wholly visible face of `truth` that the plan's own tool
    /// model finds free when it is given the truth: every cube in the bin
    /// (`cubes`) as an obstacle at its true place, angle and height, and the
    /// bin's walls. For a plan that chose nothing, whether perfect
    /// perception would have had a pick.
    fn free_by_plan_geometry(&self, cubes: &[CubeTruth], truth: &[TruthFace]) -> Option<u32> {
        let params = self.perception.planner().params();
        let obstacle = |c: &CubeTruth| {
            let edge = c.edge_mm as f32;
            let top = c.top_face_centre_mm[2] as f32;
            Obstacle {
                what: Thing::Workpiece(c.id),
                centre: [c.centre_mm[0] as f32, c.centre_mm[1] as f32],
                footprint: Footprint::square(edge, c.yaw_deg as f32),
                z: [top - edge, top],
            }
        };
        truth
            .iter()
            .filter(|t| t.visible_fraction >= WHOLLY_VISIBLE)
            .find(|t| {
                let others: Vec<Obstacle> = cubes
                    .iter()
                    .filter(|c| c.place == "bin" && c.id != t.id)
                    .map(obstacle)
                    .chain(params.bin.walls())
                    .collect();
                let target = Target {
                    centre: [t.centre_mm[0], t.centre_mm[1]],
                    z_mm: t.centre_mm[2],
                    angle_deg: t.yaw_deg,
                    edge_mm: t.edge_mm,
                };
                let contacts = match &params.tool {
                    Tool::Gripper(g) => gripper_contacts(g, &target, &others),
                    Tool::Suction(s) => suction_contacts(s, &target, &others),
                };
                contacts.free_ways() > 0
            })
            .map(|t| t.id)
    }

    pub fn rig(&self) -> &StereoRig {
        self.renderer.rig()
    }

    /// The whole chain's plan of the last scene run.
    pub fn plan(&self) -> &Plan {
        self.perception.plan()
    }

    pub fn run(&mut self, world: &World, noise_seed: u64) -> anyhow::Result<SceneResult> {
        let pair = render_pair(&self.renderer, world, None, noise_seed);
        // Visible truth: cubes in the bin showing enough top face to fuse.
        let mut top_pixels = std::collections::HashMap::<u16, usize>::new();
        for &id in &pair.truth.top_face {
            if id != 0 {
                *top_pixels.entry(id).or_default() += 1;
            }
        }
        let truth: Vec<TruthFace> = pair
            .file
            .cubes
            .iter()
            .zip(&world.cubes)
            .filter(|(c, _)| c.place == "bin")
            .filter_map(|(c, cube)| {
                let pixels = top_pixels.get(&(c.id as u16)).copied().unwrap_or(0);
                (pixels >= self.min_pixels).then(|| TruthFace {
                    id: c.id,
                    edge_mm: c.edge_mm as f32,
                    centre_mm: c.top_face_centre_mm.map(|v| v as f32),
                    layer: c.layer,
                    yaw_deg: c.yaw_deg as f32,
                    visible_fraction: top_face_area_px(&self.renderer, world, cube)
                        .map_or(0.0, |area| (pixels as f64 / area).min(1.0) as f32),
                })
            })
            .collect();
        let started = Instant::now();
        self.perception.perceive(&pair.left, &pair.right)?;
        self.picked = self.grasp.reachable_pick(&mut self.perception).ok();
        let capture_to_plan = started.elapsed();
        let plan = self.perception.plan();
        let covers = covered_faces(
            self.perception.instances(),
            self.perception.left_remap(),
            &pair.truth.top_face,
        );
        let mut chain = match_faces(&truth, &plan_faces(plan, &covers), picked_row(plan));
        let tops = self.perception.planner().hidden_tops();
        chain.hidden_tops = (tops.iter().zip(&covers))
            .filter_map(|(&top, &id)| {
                let cube = pair.file.cubes.iter().find(|c| Some(c.id) == id)?;
                Some((top?, cube.top_face_centre_mm[2] as f32))
            })
            .collect();
        chain.trial = self.try_pick(world);
        if let Choice::None(why) = plan.choice {
            chain.no_pick = Some(why);
            chain.free_in_truth = self.free_in_truth(world, &truth);
            chain.free_by_plan_geometry = self.free_by_plan_geometry(&pair.file.cubes, &truth);
            chain.no_pick_table = Some(no_pick_table(plan, &chain));
        }
        let (w, h) = self.perception.size();
        let image =
            GrayView::new(w, h, self.perception.rectified_left()).expect("sized at start-up");
        let disparity =
            DisparityView::new(w, h, self.perception.disparity()).expect("sized at start-up");
        let mut scores = Vec::with_capacity(4);
        scores.push(match_faces(
            &truth,
            &stereo_faces(
                self.perception.disparity(),
                w,
                self.perception.point_map(),
                self.edge_mm,
                self.min_pixels,
            ),
            None,
        ));
        let mut plan = Plan::default();
        for planner in &mut self.planners {
            planner.plan(
                image,
                &disparity,
                self.perception.point_map(),
                self.perception.instances(),
                &mut plan,
            )?;
            scores.push(match_faces(
                &truth,
                &plan_faces(&plan, &covers),
                picked_row(&plan),
            ));
        }
        let ablation: [SceneScore; 4] = scores.try_into().expect("four variants");
        Ok(SceneResult {
            chain,
            capture_to_plan,
            stages: self.perception.times(),
            ablation,
        })
    }
}

/// Per instance, the cube whose top-face pixels (`top_face`: ids in the
/// raw left image, 0 for none) most of its rectified mask shows.
fn covered_faces(instances: &[Instance], remap: &RemapTable, top_face: &[u16]) -> Vec<Option<u32>> {
    let width = remap.width() as u32;
    instances
        .iter()
        .map(|inst| {
            let mut counts = std::collections::HashMap::<u16, usize>::new();
            for (u, v) in inst.mask.pixels() {
                let raw = remap.nearest_source((v * width + u) as usize);
                match raw.and_then(|i| top_face.get(i)) {
                    Some(&id) if id != 0 => *counts.entry(id).or_default() += 1,
                    _ => {}
                }
            }
            counts
                .into_iter()
                .max_by_key(|&(id, n)| (n, std::cmp::Reverse(id)))
                .map(|(id, _)| u32::from(id))
        })
        .collect()
}

/// Area in the left image (px) of the whole top face of `cube`, hidden
/// parts included: its four corners projected, the shoelace formula.
fn top_face_area_px(renderer: &Renderer, world: &World, cube: &twin::world::Cube) -> Option<f64> {
    let r = cube.pose.rotation;
    let up = (0..3)
        .max_by(|&a, &b| {
            let za = (r * nalgebra::Vector3::ith(a, 1.0)).z.abs();
            let zb = (r * nalgebra::Vector3::ith(b, 1.0)).z.abs();
            za.total_cmp(&zb)
        })
        .unwrap_or(2);
    let (j, k) = ((up + 1) % 3, (up + 2) % 3);
    let half_j = r * nalgebra::Vector3::ith(j, cube.size_mm[j] / 2.0);
    let half_k = r * nalgebra::Vector3::ith(k, cube.size_mm[k] / 2.0);
    let (_, centre) = cube.top_face();
    let mut corners = [nalgebra::Point2::origin(); 4];
    for (c, (sj, sk)) in
        corners
            .iter_mut()
            .zip([(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0)])
    {
        *c = renderer.project(Eye::Left, world, &(centre + half_j * sj + half_k * sk))?;
    }
    let twice: f64 = (0..4)
        .map(|i| {
            let (a, b) = (corners[i], corners[(i + 1) % 4]);
            a.x * b.y - b.x * a.y
        })
        .sum();
    Some(twice.abs() / 2.0)
}

/// A face this much visible (top-face share, see [`TruthFace`]) counts as
/// fully visible in the error tables.
pub const FULLY_VISIBLE: f32 = 0.9;

/// A face this much in view has nothing lying on it.
const WHOLLY_VISIBLE: f32 = 0.99;

/// Figures over a set of scenes.
#[derive(Debug, Default)]
pub struct Summary {
    pub scenes: usize,
    pub visible: usize,
    pub detections: usize,
    pub matched: usize,
    pub layer_exact: usize,
    pub el_over_al_sum: f64,
    pub max_z: f32,
    pub sum_z: f64,
    /// xy error of every matched face, mm.
    pub xy: Vec<f32>,
    /// xy error of the matched faces at least [`FULLY_VISIBLE`] visible.
    pub xy_visible: Vec<f32>,
    /// Angle error (mod 90) of every matched face with an angle, degrees.
    pub angle: Vec<f32>,
    pub angle_visible: Vec<f32>,
    /// xy and angle error of the matched faces whose centre the plan
    /// measured on the whole face (the rest are never picked).
    pub xy_measured: Vec<f32>,
    pub angle_measured: Vec<f32>,
    /// Plans that chose a pick.
    pub picks: usize,
    /// Chosen picks that matched no visible cube.
    pub picks_unmatched: usize,
    /// Chosen picks whose layer was wrong.
    pub picks_wrong_layer: usize,
    /// xy and angle error of the chosen picks that matched a cube.
    pub xy_pick: Vec<f32>,
    pub angle_pick: Vec<f32>,
    /// Chosen picks the twin's tool took: the cube the pick matched, or
    /// another one.
    pub trials_taken: usize,
    pub trials_other_cube: usize,
    /// Chosen picks the twin's tool missed, by reason.
    pub trial_misses: std::collections::BTreeMap<&'static str, usize>,
    /// The rows of the plans that chose nothing, by why each was
    /// unpickable (as the plan table words it).
    pub no_pick_rows: std::collections::BTreeMap<&'static str, usize>,
    /// Plans that chose nothing where a wholly visible cube could be taken:
    /// by the twin's tool, and by the plan's tool model given the truth.
    pub no_pick_free_in_truth: usize,
    pub no_pick_free_by_plan_geometry: usize,
    /// Rows without depth that a half-occlusion gave a top, and by how
    /// much each top lies below its cube's true one (mm, 0 if not).
    pub hidden_top_shortfalls: Vec<f32>,
    pub times: Vec<Duration>,
    pub stages: Vec<StageTimes>,
}

fn miss_reason(miss: &Miss) -> &'static str {
    match miss {
        Miss::NothingThere => "nothing there",
        Miss::OffCentre { .. } => "off centre",
        Miss::Tilted { .. } => "tilted",
        Miss::Misaligned { .. } => "misaligned",
        Miss::TooWide { .. } => "too wide",
        Miss::Blocked { .. } => "jaws blocked by a neighbour",
        Miss::AgainstWall { .. } => "against a bin wall",
    }
}

/// n, mean, median, 95th percentile and maximum of `v`.
#[derive(Debug, Clone, Copy, Default)]
pub struct Spread {
    pub n: usize,
    pub mean: f32,
    pub p50: f32,
    pub p95: f32,
    pub max: f32,
}

impl Spread {
    pub fn of(v: &[f32]) -> Spread {
        if v.is_empty() {
            return Spread::default();
        }
        let mut s = v.to_vec();
        s.sort_by(f32::total_cmp);
        let at = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
        Spread {
            n: s.len(),
            mean: (s.iter().map(|&x| f64::from(x)).sum::<f64>() / s.len() as f64) as f32,
            p50: at(0.5),
            p95: at(0.95),
            max: s[s.len() - 1],
        }
    }
}

impl Summary {
    pub fn add(&mut self, s: &SceneScore) {
        self.scenes += 1;
        self.visible += s.visible;
        self.detections += s.detections;
        for m in &s.matches {
            self.matched += 1;
            self.layer_exact += usize::from(m.layer == m.truth.layer);
            self.el_over_al_sum += f64::from(m.layer) / f64::from(m.truth.layer.max(1));
            let dz = (m.centre_mm[2] - m.truth.centre_mm[2]).abs();
            self.max_z = self.max_z.max(dz);
            self.sum_z += f64::from(dz);
            let full = m.truth.visible_fraction >= FULLY_VISIBLE;
            self.xy.push(m.xy_error_mm());
            if full {
                self.xy_visible.push(m.xy_error_mm());
            }
            if m.centre_measured {
                self.xy_measured.push(m.xy_error_mm());
            }
            if let Some(a) = m.angle_error_deg() {
                self.angle.push(a);
                if full {
                    self.angle_visible.push(a);
                }
                if m.centre_measured {
                    self.angle_measured.push(a);
                }
            }
        }
        if s.picked_row.is_some() {
            self.picks += 1;
            match s.pick() {
                None => self.picks_unmatched += 1,
                Some(m) => {
                    self.picks_wrong_layer += usize::from(m.layer != m.truth.layer);
                    self.xy_pick.push(m.xy_error_mm());
                    self.angle_pick.extend(m.angle_error_deg());
                }
            }
        }
        match &s.trial {
            None => {}
            Some(Ok(id)) if s.pick().is_some_and(|m| m.truth.id == *id) => self.trials_taken += 1,
            Some(Ok(_)) => self.trials_other_cube += 1,
            Some(Err(miss)) => *self.trial_misses.entry(miss_reason(miss)).or_default() += 1,
        }
        self.no_pick_free_in_truth += usize::from(s.free_in_truth.is_some());
        self.no_pick_free_by_plan_geometry += usize::from(s.free_by_plan_geometry.is_some());
        let shortfalls = s
            .hidden_tops
            .iter()
            .map(|&(top, truth)| (truth - top).max(0.0));
        self.hidden_top_shortfalls.extend(shortfalls);
        if let Some(why) = &s.no_pick {
            for (n, what) in why.reasons().into_iter().filter(|r| r.0 > 0) {
                *self.no_pick_rows.entry(what).or_default() += n;
            }
        }
    }

    fn share(n: usize, of: usize) -> f64 {
        n as f64 / of.max(1) as f64 * 100.0
    }

    pub fn layer_exact_percent(&self) -> f64 {
        Self::share(self.layer_exact, self.matched)
    }

    pub fn recall_percent(&self) -> f64 {
        Self::share(self.matched, self.visible)
    }

    pub fn precision_percent(&self) -> f64 {
        Self::share(self.matched, self.detections)
    }

    pub fn mean_z(&self) -> f64 {
        self.sum_z / self.matched.max(1) as f64
    }

    /// Share of the matched faces whose pose (x, y, angle) the plan
    /// reports ([`select::pose_measured`]).
    pub fn pose_reported_percent(&self) -> f64 {
        Self::share(self.xy_measured.len(), self.matched)
    }

    /// The xy and angle errors of the poses the plan reports.
    pub fn max_xy(&self) -> f32 {
        Spread::of(&self.xy_measured).max
    }

    pub fn mean_xy(&self) -> f32 {
        Spread::of(&self.xy_measured).mean
    }

    pub fn max_angle(&self) -> f32 {
        Spread::of(&self.angle_measured).max
    }

    fn el_al(&self) -> f64 {
        self.el_over_al_sum / self.matched.max(1) as f64 * 100.0
    }
}

fn print_set(name: &str, chain: &Summary, ablation: &[Summary; 4]) {
    let mut times = chain.times.clone();
    times.sort();
    let median = times.get(times.len() / 2).copied().unwrap_or_default();
    let max = times.last().copied().unwrap_or_default();
    println!(
        "## {name}: {} scenes, {} visible top faces",
        chain.scenes, chain.visible
    );
    println!("| layer exact % | EL/AL % | max |dz| mm | mean |dz| mm | pose reported % | max dxy mm | mean dxy mm | max angle err deg | recall % | precision % | capture-to-plan median / max ms |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    println!(
        "| {:.1} | {:.1} | {:.2} | {:.2} | {:.1} | {:.2} | {:.2} | {:.1} | {:.1} | {:.1} | {:.1} / {:.1} |",
        chain.layer_exact_percent(),
        chain.el_al(),
        chain.max_z,
        chain.mean_z(),
        chain.pose_reported_percent(),
        chain.max_xy(),
        chain.mean_xy(),
        chain.max_angle(),
        chain.recall_percent(),
        chain.precision_percent(),
        ms(median),
        ms(max)
    );
    println!();
    println!("| faces | n | xy mean mm | xy p50 | xy p95 | xy max | xy <= 0.5 % | angle n | angle mean deg | angle p50 | angle p95 | angle max | angle <= 3 % |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let visible = format!("visible >= {FULLY_VISIBLE}");
    for (what, xy, angle) in [
        (
            "all matched (with the estimates the plan does not report)",
            &chain.xy,
            &chain.angle,
        ),
        (visible.as_str(), &chain.xy_visible, &chain.angle_visible),
        (
            "reported (measured: whole face, angle from 2+ edges)",
            &chain.xy_measured,
            &chain.angle_measured,
        ),
        ("chosen picks", &chain.xy_pick, &chain.angle_pick),
    ] {
        let (x, a) = (Spread::of(xy), Spread::of(angle));
        let within = |v: &[f32], limit: f32| {
            Summary::share(v.iter().filter(|&&e| e <= limit).count(), v.len())
        };
        println!(
            "| {what} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
            x.n,
            x.mean,
            x.p50,
            x.p95,
            x.max,
            within(xy, 0.5),
            a.n,
            a.mean,
            a.p50,
            a.p95,
            a.max,
            within(angle, 3.0)
        );
    }
    println!();
    println!(
        "picks: {} of {} plans chose one; {} matched no visible cube, {} had the wrong layer",
        chain.picks, chain.scenes, chain.picks_unmatched, chain.picks_wrong_layer
    );
    let misses: Vec<String> = chain
        .trial_misses
        .iter()
        .map(|(why, n)| format!("{n} {why}"))
        .collect();
    println!(
        "picks tried on the true scene (the twin's grasp rules, at the pose the cell commands): {} taken, {} took another cube, missed: {}",
        chain.trials_taken,
        chain.trials_other_cube,
        if misses.is_empty() { "none".to_string() } else { misses.join(", ") }
    );
    let rows: Vec<String> = chain
        .no_pick_rows
        .iter()
        .map(|(why, n)| format!("{n} {why}"))
        .collect();
    println!(
        "plans without a pick: {} (with a wholly visible cube that the twin's tool takes at its true pose: {}; that the plan's tool model finds free among the true cubes: {}); their rows: {}",
        chain.scenes - chain.picks,
        chain.no_pick_free_in_truth,
        chain.no_pick_free_by_plan_geometry,
        if rows.is_empty() {
            "none".to_string()
        } else {
            rows.join(", ")
        }
    );
    // A top below the truth could let the tool into the cube: the
    // half-occlusion rule assumes that a row without depth in a shadow is
    // hidden there, and flat; the twin says whether it was.
    let short = &chain.hidden_top_shortfalls;
    println!(
        "rows without depth given a top by a half-occlusion: {}; below their cube's true top by more than 0.5 mm: {} (most by {:.2} mm)",
        short.len(),
        short.iter().filter(|&&s| s > 0.5).count(),
        short.iter().copied().fold(0.0, f32::max)
    );
    let stage = |f: fn(&StageTimes) -> Duration| {
        let mut v: Vec<f32> = chain.stages.iter().map(|t| ms(f(t)) as f32).collect();
        v.sort_by(f32::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or_default()
    };
    println!(
        "stage medians: rectify {:.1} ms, stereo {:.1} ms, segment {:.1} ms (concurrent with stereo), plan {:.1} ms",
        stage(|t| t.rectify),
        stage(|t| t.stereo),
        stage(|t| t.segment),
        stage(|t| t.plan)
    );
    println!();
    println!("| ablation | layer exact % | EL/AL % | max |dz| mm | mean |dz| mm | max dxy mm (all matched) | recall % | precision % |");
    println!("|---|---|---|---|---|---|---|---|");
    for (variant, s) in VARIANTS.iter().zip(ablation) {
        println!(
            "| {variant} | {:.1} | {:.1} | {:.2} | {:.2} | {:.2} | {:.1} | {:.1} |",
            s.layer_exact_percent(),
            s.el_al(),
            s.max_z,
            s.mean_z(),
            Spread::of(&s.xy).max,
            s.recall_percent(),
            s.precision_percent()
        );
    }
    println!();
}

/// `base` set up for the workpieces of `world`, as the cell running that
/// bin would be configured: its distinct nominal edges (to 0.5 mm), the
/// largest as `workpiece.edge_mm` and the others as `other_edges_mm`, a
/// cup narrower than the smallest face, as a cell set up for it would mount
/// (the configuration check refuses a wider one), and jaws that open to at
/// most twice the largest edge (the shipped 20 mm are for 10 mm cubes; on
/// 5 mm ones they would need 7.5 mm free beside each face).
pub fn configured_for(base: &Config, world: &World) -> Config {
    let mut edges: Vec<f64> = world
        .cubes
        .iter()
        .map(|c| (c.edge_mm() * 2.0).round() / 2.0)
        .collect();
    edges.sort_by(|a, b| b.total_cmp(a));
    edges.dedup();
    let mut config = base.clone();
    if let Some((&first, rest)) = edges.split_first() {
        config.workpiece.edge_mm = first;
        config.workpiece.other_edges_mm = rest.to_vec();
        config.gripper.opening_mm = config.gripper.opening_mm.min(2.0 * first);
    }
    if let Some(&smallest) = edges.last() {
        let s = &mut config.suction;
        s.cup_diameter_mm = s.cup_diameter_mm.min(0.8 * smallest);
        s.clearance_mm = s.clearance_mm.min(0.1 * smallest);
    }
    config
}

/// What an evaluator is set up for: the rig (`rig_key`) and the configured
/// edges (their bits).
type EvaluatorKey = ([u64; 3], Vec<u64>);

/// The reference rig for `world`, as `pickcell twin render` uses it.
fn rig_key(world: &World) -> [u64; 3] {
    [
        world.bin.centre_mm[0].to_bits(),
        world.bin.centre_mm[1].to_bits(),
        world.stage_z_mm.to_bits(),
    ]
}

pub fn bench(args: BenchArgs) -> anyhow::Result<ExitCode> {
    let (config, model) = load_config(args.config.as_deref(), args.model.as_deref())?;
    let mut sets: Vec<(String, Vec<(String, World)>)> = Vec::new();
    if let Some(dir) = &args.scenes {
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .with_context(|| format!("listing {}", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        files.sort();
        let worlds = files
            .iter()
            .map(|p| Ok((p.display().to_string(), twin::scene::load(p)?)))
            .collect::<anyhow::Result<Vec<_>>>()?;
        sets.push((format!("scene files in {}", dir.display()), worlds));
    }
    if args.random > 0 {
        let worlds = (0..args.random)
            .map(|i| {
                Ok((
                    format!("random {i}"),
                    random_scene(args.seed, i, args.anywhere)?,
                ))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        sets.push((
            format!(
                "{} random held-out scenes (seed {}{})",
                args.random,
                args.seed,
                if args.anywhere { ", anywhere" } else { "" }
            ),
            worlds,
        ));
    }
    if sets.is_empty() {
        anyhow::bail!("nothing to measure: give --scenes DIR and/or --random N");
    }
    // One evaluator per rig and workpiece configuration, kept for the
    // scenes that share them.
    let mut evaluators: Vec<(EvaluatorKey, Evaluator)> = Vec::new();
    for (name, worlds) in &sets {
        let mut chain = Summary::default();
        let mut ablation: [Summary; 4] = Default::default();
        for (i, (scene, world)) in worlds.iter().enumerate() {
            let cell = configured_for(&config, world);
            let edges = cell.workpiece.edges_mm().map(f64::to_bits).collect();
            let key = (rig_key(world), edges);
            let at = match evaluators.iter().position(|(k, _)| *k == key) {
                Some(at) => at,
                None => {
                    let rig = super::twin_render::rig_for(world, None)?;
                    evaluators.push((key, Evaluator::new(&cell, &model, rig)?));
                    evaluators.len() - 1
                }
            };
            let eval = &mut evaluators[at].1;
            let result = eval
                .run(world, i as u64)
                .with_context(|| format!("scene {scene}"))?;
            if args.verbose {
                for m in &result.chain.matches {
                    let t = &m.truth;
                    let dxy = m.xy_error_mm();
                    let da = m.angle_error_deg();
                    let dz = (m.centre_mm[2] - t.centre_mm[2]).abs();
                    if m.layer != t.layer || dz > 1.0 || dxy > 0.5 || da.is_some_and(|a| a > 3.0) {
                        println!(
                            "  cube {} (edge {:.0}, layer {}, top {:.1},{:.1},{:.1}, yaw {:.1}, visible {:.2}): row {:?} layer {} at {:.1},{:.1},{:.1}, angle {:?}, dxy {dxy:.2}{}",
                            t.id, t.edge_mm, t.layer, t.centre_mm[0], t.centre_mm[1], t.centre_mm[2],
                            t.yaw_deg, t.visible_fraction, m.row,
                            m.layer, m.centre_mm[0], m.centre_mm[1], m.centre_mm[2], m.angle_deg,
                            if m.row.is_some() && m.row == result.chain.picked_row { " PICKED" } else if m.centre_measured { "" } else { " (pose not reported)" }
                        );
                    }
                }
                if let (Some(Err(miss)), Some((no, pose))) = (&result.chain.trial, eval.pick_pose())
                {
                    println!(
                        "  chosen pick (row {no}) tried in the twin at x {:.1}, y {:.1}, z {:.1} mm (arm frame), r {:.1} deg: {miss:?}",
                        f64::from(pose.x_um) / 1000.0,
                        f64::from(pose.y_um) / 1000.0,
                        f64::from(pose.z_um) / 1000.0,
                        f64::from(pose.r_mdeg) / 1000.0,
                    );
                }
                if let Some(why) = &result.chain.no_pick {
                    println!(
                        "  no pick ({why}); free at its true pose, by the twin's tool: {:?}, by the plan's model among the true cubes: {:?}",
                        result.chain.free_in_truth, result.chain.free_by_plan_geometry
                    );
                    for line in result.chain.no_pick_table.iter().flat_map(|t| t.lines()) {
                        println!("    {line}");
                    }
                }
                let mut one = Summary::default();
                one.add(&result.chain);
                println!(
                    "{scene}: {}/{} found, layer {:.0} %, max dz {:.2} mm, reported poses: max dxy {:.2} mm, max angle {:.1} deg, {:.1} ms",
                    one.matched,
                    one.visible,
                    one.layer_exact_percent(),
                    one.max_z,
                    one.max_xy(),
                    one.max_angle(),
                    ms(result.capture_to_plan)
                );
            }
            chain.add(&result.chain);
            chain.times.push(result.capture_to_plan);
            chain.stages.push(result.stages);
            for (s, score) in ablation.iter_mut().zip(&result.ablation) {
                s.add(score);
            }
        }
        print_set(name, &chain, &ablation);
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(id: u32, centre_mm: [f32; 3]) -> TruthFace {
        TruthFace {
            id,
            edge_mm: 10.0,
            centre_mm,
            layer: (centre_mm[2] / 10.0).round() as u32,
            yaw_deg: 0.0,
            visible_fraction: 1.0,
        }
    }

    fn found(row: usize, centre_mm: [f32; 3]) -> Found {
        Found {
            row: Some(row),
            centre_mm,
            layer: (centre_mm[2] / 10.0).round() as u32,
            angle_deg: None,
            centre_measured: true,
            covers: None,
        }
    }

    fn showing(id: u32, f: Found) -> Found {
        Found {
            covers: Some(id),
            ..f
        }
    }

    #[test]
    fn a_face_found_at_a_wrong_depth_is_a_depth_error_not_a_false_detection() {
        let faces = [truth(1, [0.0, 0.0, 10.0]), truth(2, [30.0, 0.0, 20.0])];
        // Row 0 is cube 1 seen 6 mm too high: more than half an edge off in
        // 3-D. Row 1 is cube 2 where it is.
        let rows = [
            showing(1, found(0, [0.2, 0.0, 16.0])),
            showing(2, found(1, [30.0, 0.1, 20.0])),
        ];
        let score = match_faces(&faces, &rows, None);
        assert_eq!(score.matches.len(), 2);
        let wrong = score.matches.iter().find(|m| m.row == Some(0)).unwrap();
        assert_eq!(wrong.truth.id, 1);
        assert!((wrong.centre_mm[2] - wrong.truth.centre_mm[2] - 6.0).abs() < 1e-5);
    }

    #[test]
    fn the_3d_round_pairs_a_stacked_cube_before_the_xy_round() {
        // Cube 2 sits on cube 1, offset so that both top faces show and
        // their centres are within half an edge in xy. Only cube 2 is
        // found, nearer cube 1's centre in xy, its mask spilling over more
        // of cube 1 than it shows of cube 2.
        let faces = [truth(1, [0.0, 0.0, 10.0]), truth(2, [4.0, 0.0, 20.0])];
        let row = showing(1, found(0, [1.5, 0.0, 20.0]));
        let score = match_faces(&faces, &[row], None);
        assert_eq!(score.matches.len(), 1);
        assert_eq!(score.matches[0].truth.id, 2);
    }

    /// A bin of 5 mm cubes gets jaws that open to 10 mm; the shipped ones,
    /// for 10 mm cubes, are kept where those are in the bin.
    #[test]
    fn a_bin_of_small_cubes_gets_jaws_that_fit_them() {
        let bin = |cubes: &str| twin::scene::parse(cubes, "bin").unwrap();
        let small = bin("[[cube]]\nedge_mm = 5.0\ncentre_mm = [200.0, 50.0, 2.5]\n");
        let mixed = bin(concat!(
            "[[cube]]\nedge_mm = 5.0\ncentre_mm = [200.0, 50.0, 2.5]\n",
            "[[cube]]\nedge_mm = 10.0\ncentre_mm = [220.0, 50.0, 5.0]\n",
        ));
        let base = Config::default();
        assert_eq!(base.gripper.opening_mm, 20.0);
        assert_eq!(configured_for(&base, &small).gripper.opening_mm, 10.0);
        assert_eq!(configured_for(&base, &mixed).gripper.opening_mm, 20.0);
    }

    /// A bin of 5 mm cubes gets a cup that seals on their faces, so that a
    /// suction configuration passes the cell's own check.
    #[test]
    fn a_bin_of_small_cubes_gets_a_cup_that_fits_them() {
        let world = twin::scene::parse(
            "[[cube]]\nedge_mm = 5.0\ncentre_mm = [200.0, 50.0, 2.5]\n",
            "small",
        )
        .unwrap();
        let mut base = Config::default();
        base.arm.end_effector = crate::config::EndEffector::Suction;
        let checked = |c: &Config| Config::parse(&c.to_toml(), Path::new("cell.toml"));
        checked(&configured_for(&base, &world)).unwrap();
        let mut unfitted = base;
        unfitted.workpiece.edge_mm = 5.0;
        let err = checked(&unfitted).unwrap_err().to_string();
        assert!(err.contains("suction.cup_diameter_mm"), "{err}");
    }

    #[test]
    fn a_second_piece_of_a_found_face_stays_a_false_detection() {
        // Cube 2 on cube 1, and cube 2's mask split in two pieces that both
        // report its centre: the second piece is not cube 1 at a wrong depth.
        let faces = [truth(1, [0.0, 0.0, 10.0]), truth(2, [4.0, 0.0, 20.0])];
        let rows = [
            showing(2, found(0, [4.0, 0.0, 20.0])),
            showing(2, found(1, [4.1, 0.0, 20.0])),
        ];
        let score = match_faces(&faces, &rows, None);
        assert_eq!(score.matches.len(), 1);
        assert_eq!(score.matches[0].truth.id, 2);
    }
}
