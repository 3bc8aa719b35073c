//! `pickcell segment`: find the workpieces' top faces in one left image and
//! write the instance mask, the instance list and an overlay to look at.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use image::{GrayImage, ImageBuffer, Luma, Rgb, RgbImage};
use serde::{Deserialize, Serialize};

use crate::vision::instance::{CubeClass, Instance};
use crate::vision::segment::{Roi, SegmentConfig, SegmentTimes, Segmentation, Segmenter};

/// The committed model, relative to the repository root.
pub const DEFAULT_MODEL: &str = "models/segment.onnx";

/// Segment the workpieces' visible top faces in a left image.
///
/// Writes DIR/masks.png (16-bit instance ids, 0 = background),
/// DIR/instances.json and DIR/overlay.png (numbered instances with scores).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Left image (PNG, 8-bit grayscale or colour; colour is converted).
    #[arg(long)]
    pub image: PathBuf,
    /// ONNX segmentation model.
    #[arg(long, default_value = DEFAULT_MODEL)]
    pub model: PathBuf,
    /// Region of interest "x,y,width,height" in pixels (default: whole image).
    #[arg(long, value_parser = parse_roi)]
    pub roi: Option<Roi>,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let image = load_gray(&args.image)?;
    let config = SegmentConfig {
        roi: args.roi,
        ..SegmentConfig::default()
    };
    let mut segmenter = Segmenter::load(&args.model, config, image.width(), image.height())?;
    let seg = segmenter
        .segment(image.as_raw())
        .with_context(|| format!("segmenting {}", args.image.display()))?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating output directory {}", args.out.display()))?;
    write_outputs(&args, &image, &seg)?;
    println!(
        "{} instances -> {}",
        seg.instances.len(),
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn write_outputs(args: &Args, image: &GrayImage, seg: &Segmentation<'_>) -> anyhow::Result<()> {
    let masks: ImageBuffer<Luma<u16>, Vec<u16>> =
        ImageBuffer::from_raw(seg.width, seg.height, seg.labels.to_vec())
            .context("label image size does not match the frame")?;
    let path = args.out.join("masks.png");
    masks
        .save(&path)
        .with_context(|| format!("writing {}", path.display()))?;

    let list = InstanceList {
        image: &args.image,
        model: &args.model,
        width: seg.width,
        height: seg.height,
        instances: seg.instances.iter().map(InstanceJson::from).collect(),
    };
    let path = args.out.join("instances.json");
    let json = serde_json::to_string_pretty(&list)?;
    std::fs::write(&path, json + "\n").with_context(|| format!("writing {}", path.display()))?;

    let path = args.out.join("overlay.png");
    overlay(image, seg)
        .save(&path)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Loads a PNG as 8-bit grayscale.
pub fn load_gray(path: &Path) -> anyhow::Result<GrayImage> {
    Ok(image::open(path)
        .with_context(|| format!("reading image {}", path.display()))?
        .to_luma8())
}

fn parse_roi(s: &str) -> Result<Roi, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [x, y, width, height] = parts[..] else {
        return Err(format!("ROI {s:?} is not x,y,width,height"));
    };
    let num = |name: &str, v: &str| {
        v.parse::<u32>()
            .map_err(|e| format!("ROI {name} {v:?} is not a pixel count: {e}"))
    };
    Ok(Roi {
        x: num("x", x)?,
        y: num("y", y)?,
        width: num("width", width)?,
        height: num("height", height)?,
    })
}

#[derive(Serialize)]
struct InstanceList<'a> {
    image: &'a Path,
    model: &'a Path,
    width: u32,
    height: u32,
    instances: Vec<InstanceJson>,
}

#[derive(Serialize)]
struct InstanceJson {
    id: u32,
    class: &'static str,
    score: f32,
    /// x0, y0, x1, y1 (end exclusive).
    bbox: [u32; 4],
    area_px: usize,
    centroid: Option<[f32; 2]>,
}

impl From<&Instance> for InstanceJson {
    fn from(i: &Instance) -> Self {
        Self {
            id: i.id,
            class: match i.class {
                CubeClass::Edge5 => "5mm",
                CubeClass::Edge10 => "10mm",
            },
            score: (i.score * 1000.0).round() / 1000.0,
            bbox: [i.bbox.x0, i.bbox.y0, i.bbox.x1, i.bbox.y1],
            area_px: i.mask.area(),
            centroid: i.mask.centroid(),
        }
    }
}

/// The image in gray with each instance tinted, outlined, and labelled
/// "id score" at its top-left corner.
fn overlay(image: &GrayImage, seg: &Segmentation<'_>) -> RgbImage {
    let (w, h) = (seg.width, seg.height);
    let label = |x: u32, y: u32| seg.labels[(y * w + x) as usize];
    let mut out = RgbImage::from_fn(w, h, |x, y| {
        let g = image.get_pixel(x, y)[0];
        let id = label(x, y);
        if id == 0 {
            return Rgb([g, g, g]);
        }
        let c = colour(id);
        let edge = [
            (x.wrapping_sub(1), y),
            (x + 1, y),
            (x, y.wrapping_sub(1)),
            (x, y + 1),
        ]
        .into_iter()
        .any(|(nx, ny)| nx >= w || ny >= h || label(nx, ny) != id);
        if edge {
            Rgb(c)
        } else {
            Rgb(c.map(|v| ((u16::from(v) + u16::from(g)) / 2) as u8))
        }
    });
    for inst in seg.instances {
        let text = format!("{} {:.2}", inst.id, inst.score);
        let y = inst.bbox.y0.saturating_sub(GLYPH_H * SCALE + 2);
        draw_text(&mut out, inst.bbox.x0, y, &text, Rgb([255, 255, 0]));
    }
    out
}

fn colour(id: u16) -> [u8; 3] {
    const PALETTE: [[u8; 3]; 6] = [
        [230, 25, 75],
        [60, 180, 75],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
    ];
    PALETTE[usize::from(id) % PALETTE.len()]
}

const GLYPH_W: u32 = 3;
const GLYPH_H: u32 = 5;
const SCALE: u32 = 2;

/// 3x5 bitmaps of the characters the overlay writes, one row per u8 (low
/// three bits, leftmost pixel in bit 2).
fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        _ => [0; 5],
    }
}

fn draw_text(img: &mut RgbImage, x: u32, y: u32, text: &str, colour: Rgb<u8>) {
    for (i, c) in text.chars().enumerate() {
        let gx = x + i as u32 * (GLYPH_W + 1) * SCALE;
        for (row, bits) in glyph(c).into_iter().enumerate() {
            for col in 0..GLYPH_W {
                if bits & (4 >> col) == 0 {
                    continue;
                }
                for dy in 0..SCALE {
                    for dx in 0..SCALE {
                        let px = gx + col * SCALE + dx;
                        let py = y + row as u32 * SCALE + dy;
                        if px < img.width() && py < img.height() {
                            img.put_pixel(px, py, colour);
                        }
                    }
                }
            }
        }
    }
}

/// Time the segmenter (tract, one core) and, given a dataset, measure its
/// quality against the dataset's top-face masks.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// ONNX segmentation model.
    #[arg(long, default_value = DEFAULT_MODEL)]
    pub model: PathBuf,
    /// Image to time on (the same one models/bench_ort.py reads).
    #[arg(long, required_unless_present = "dataset")]
    pub image: Option<PathBuf>,
    /// COCO dataset directory from `pickcell twin dataset` (RLE masks):
    /// recall, precision and mask IoU over all its images.
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Region of interest "x,y,width,height" in pixels (default: whole image).
    #[arg(long, value_parser = parse_roi)]
    pub roi: Option<Roi>,
    /// Timed runs on --image after three warm-up runs.
    #[arg(long, default_value_t = 50)]
    pub runs: usize,
    /// The dataset's masks are whole visible cubes (`pickcell twin render`
    /// masks.png, as models/defect_scenes.py collects them), not top faces:
    /// a cube then counts as found when an instance lies at least 90 % inside
    /// it and covers at least 40 % of it.
    #[arg(long)]
    pub whole_cube_truth: bool,
    /// Drop instances whose score (mean face probability) is below this
    /// (default: the segmenter's default).
    #[arg(long)]
    pub min_score: Option<f32>,
    /// Write an overlay of every image with a missed or spurious face here,
    /// under the image's own file name, and list those faces on stdout.
    #[arg(long)]
    pub failures: Option<PathBuf>,
}

pub fn bench(args: BenchArgs) -> anyhow::Result<ExitCode> {
    let defaults = SegmentConfig::default();
    let config = SegmentConfig {
        roi: args.roi,
        min_score: args.min_score.unwrap_or(defaults.min_score),
        ..defaults
    };
    if let Some(path) = &args.image {
        let image = load_gray(path)?;
        let load_start = std::time::Instant::now();
        let mut segmenter =
            Segmenter::load(&args.model, config.clone(), image.width(), image.height())?;
        let load_time = load_start.elapsed();
        let (in_w, in_h) = segmenter.input_size();
        let mut times = Vec::with_capacity(args.runs);
        for i in 0..args.runs + 3 {
            segmenter.segment(image.as_raw())?;
            if i >= 3 {
                times.push(segmenter.last_times());
            }
        }
        println!(
            "model {} input 1x1x{in_h}x{in_w}, load+optimise {:.0} ms, {} runs on {}",
            args.model.display(),
            ms(load_time),
            times.len(),
            path.display()
        );
        print_times(&times);
    }
    if let Some(dir) = &args.dataset {
        let report = evaluate(&args, dir, config)?;
        report.print();
    }
    Ok(ExitCode::SUCCESS)
}

fn ms(d: std::time::Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn print_times(times: &[SegmentTimes]) {
    type Stage = (&'static str, fn(&SegmentTimes) -> f64);
    let stages: [Stage; 4] = [
        ("pre", |t| ms(t.pre)),
        ("network", |t| ms(t.network)),
        ("post", |t| ms(t.post)),
        ("total", |t| ms(t.pre + t.network + t.post)),
    ];
    for (name, f) in stages {
        let mut v: Vec<f64> = times.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        println!(
            "  {name:8} median {:7.2} ms  min {:7.2} ms",
            v[v.len() / 2],
            v[0]
        );
    }
}

/// The parts of a COCO file the benchmark reads.
#[derive(Deserialize)]
struct Coco {
    images: Vec<CocoImage>,
    annotations: Vec<CocoAnnotation>,
    categories: Vec<CocoCategory>,
}

#[derive(Deserialize)]
struct CocoImage {
    id: u64,
    file_name: String,
}

#[derive(Deserialize)]
struct CocoCategory {
    id: u64,
    name: String,
}

#[derive(Deserialize)]
struct CocoAnnotation {
    image_id: u64,
    category_id: u64,
    segmentation: CocoRle,
    #[serde(default)]
    defects: Vec<String>,
    #[serde(default)]
    attributes: Option<CocoAttributes>,
}

/// `pickcell twin dataset`'s extra annotation fields that the bench reads.
#[derive(Deserialize)]
struct CocoAttributes {
    /// Share of the top face's image not hidden by anything.
    top_face_visible_fraction: Option<f64>,
}

#[derive(Deserialize)]
struct CocoRle {
    /// Height, width.
    size: [u32; 2],
    counts: RleCounts,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RleCounts {
    Runs(Vec<u32>),
    Compressed(String),
}

impl RleCounts {
    /// Run lengths, alternating background and mask, column-major.
    fn runs(&self) -> anyhow::Result<Vec<u32>> {
        match self {
            RleCounts::Runs(r) => Ok(r.clone()),
            RleCounts::Compressed(s) => decode_compressed_rle(s),
        }
    }
}

/// The string form of COCO RLE (pycocotools `rleFrString`): each count is
/// 5-bit groups, least significant first, 0x20 = more groups follow, sign
/// in 0x10 of the last group; from the third on, counts are deltas.
fn decode_compressed_rle(s: &str) -> anyhow::Result<Vec<u32>> {
    let bytes = s.as_bytes();
    let mut counts: Vec<i64> = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let (mut x, mut k) = (0i64, 0);
        loop {
            let Some(c) = bytes.get(i).map(|b| i64::from(*b) - 48) else {
                bail!("compressed RLE {s:?} ends inside a count");
            };
            x |= (c & 0x1f) << (5 * k);
            i += 1;
            k += 1;
            if c & 0x20 == 0 {
                if c & 0x10 != 0 {
                    x |= -1i64 << (5 * k);
                }
                break;
            }
        }
        if counts.len() > 2 {
            x += counts[counts.len() - 2];
        }
        counts.push(x);
    }
    counts
        .into_iter()
        .map(|c| u32::try_from(c).with_context(|| format!("negative run in RLE {s:?}")))
        .collect()
}

/// One truth face as the bench sees it.
struct TruthFace {
    small: bool,
    defect: bool,
    area: u32,
    /// Share of the face not hidden, where the dataset records it.
    visible_share: Option<f64>,
    /// Overlap with each predicted id (index = id).
    overlap: Vec<u32>,
}

/// About half a 5 mm top face seen from the reference rig: faces smaller
/// than this are mostly hidden slivers, reported apart.
const LARGE_FACE_PX: u32 = 1000;

/// A top face showing less than this share of itself (the dataset's
/// `top_face_visible_fraction`; where a dataset lacks it, the share of the
/// largest face of its size in the same image, which is nearly always
/// whole) is mostly hidden: recall is also reported without such faces. A
/// quarter is the share below which `models/defect_scenes.py` leaves a cube
/// out as no pick candidate.
const VISIBLE_SHARE: f64 = 0.25;

/// A top face showing at least this share of itself is whole but for a
/// neighbour's edge or shadow: the faces the plan can pick, whose cube
/// nothing lies on. Recall over them is what the cell's throughput rests on.
const WHOLE_SHARE: f64 = 0.9;

#[derive(Default)]
struct Report {
    criterion: &'static str,
    images: usize,
    truths: usize,
    found: usize,
    truths_5mm: usize,
    found_5mm: usize,
    truths_large: usize,
    found_large: usize,
    truths_visible: usize,
    found_visible: usize,
    truths_whole: usize,
    found_whole: usize,
    defect_5mm: usize,
    found_defect_5mm: usize,
    predictions: usize,
    true_positives: usize,
    class_right: usize,
    iou_sum: f64,
    times: Vec<SegmentTimes>,
}

impl Report {
    fn print(&self) {
        let pct = |a: usize, b: usize| 100.0 * a as f64 / b.max(1) as f64;
        println!(
            "{} images, {} truth faces; found = {}",
            self.images, self.truths, self.criterion
        );
        // One line per rate: its label, the share, and the counts behind it.
        let rate = |label: &str, a: usize, b: usize| {
            println!("  {label:<25}{:6.2} % ({a} / {b})", pct(a, b));
        };
        let visible = |share: f64| format!("recall, >= {:.0} % visible", share * 100.0);
        rate("recall", self.found, self.truths);
        rate(
            &format!("recall, faces >= {LARGE_FACE_PX} px"),
            self.found_large,
            self.truths_large,
        );
        rate(
            &visible(VISIBLE_SHARE),
            self.found_visible,
            self.truths_visible,
        );
        rate(&visible(WHOLE_SHARE), self.found_whole, self.truths_whole);
        rate("recall 5 mm", self.found_5mm, self.truths_5mm);
        rate(
            "recall 5 mm with defect",
            self.found_defect_5mm,
            self.defect_5mm,
        );
        rate("precision", self.true_positives, self.predictions);
        println!(
            "  mean mask IoU (found)    {:6.3}",
            self.iou_sum / self.found.max(1) as f64
        );
        println!(
            "  class right (found)      {:6.2} %",
            pct(self.class_right, self.found)
        );
        print_times(&self.times);
    }
}

fn evaluate(args: &BenchArgs, dir: &Path, config: SegmentConfig) -> anyhow::Result<Report> {
    let json_path = std::fs::read_dir(dir)
        .with_context(|| format!("reading dataset directory {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|x| x == "json"))
        .with_context(|| format!("no COCO .json file in {}", dir.display()))?;
    let text = std::fs::read_to_string(&json_path)
        .with_context(|| format!("reading {}", json_path.display()))?;
    let coco: Coco = serde_json::from_str(&text)
        .with_context(|| format!("parsing COCO file {}", json_path.display()))?;
    let small_category: std::collections::HashMap<u64, bool> = coco
        .categories
        .iter()
        .map(|c| (c.id, !c.name.contains("10")))
        .collect();
    let mut report = Report {
        criterion: if args.whole_cube_truth {
            "an instance >= 90 % inside the cube covering >= 40 % of it"
        } else {
            "mask IoU >= 0.5"
        },
        ..Report::default()
    };
    let mut segmenter: Option<Segmenter> = None;
    for img in &coco.images {
        let path = dir.join(&img.file_name);
        let image = load_gray(&path)?;
        let seg_ref = match &mut segmenter {
            Some(s) => s,
            None => segmenter.insert(Segmenter::load(
                &args.model,
                config.clone(),
                image.width(),
                image.height(),
            )?),
        };
        let seg = seg_ref
            .segment(image.as_raw())
            .with_context(|| format!("segmenting {}", path.display()))?;
        let n_pred = seg.instances.len();
        let mut pred_area = vec![0u32; n_pred + 1];
        for &l in seg.labels {
            pred_area[usize::from(l)] += 1;
        }
        let mut faces = Vec::new();
        for ann in coco.annotations.iter().filter(|a| a.image_id == img.id) {
            let [h, w] = ann.segmentation.size;
            anyhow::ensure!(
                (w, h) == (seg.width, seg.height),
                "annotation of image {} is {w}x{h}, the image {}x{}",
                img.id,
                seg.width,
                seg.height
            );
            let mut face = TruthFace {
                small: *small_category.get(&ann.category_id).with_context(|| {
                    format!("annotation names unknown category {}", ann.category_id)
                })?,
                defect: ann
                    .defects
                    .iter()
                    .any(|d| d.contains("line") || d.contains("dent")),
                area: 0,
                visible_share: ann
                    .attributes
                    .as_ref()
                    .and_then(|a| a.top_face_visible_fraction),
                overlap: vec![0; n_pred + 1],
            };
            // Column-major runs: position p is pixel (p / h, p % h).
            let (mut pos, mut inside) = (0u64, false);
            for run in ann.segmentation.counts.runs()? {
                if inside {
                    for p in pos..pos + u64::from(run) {
                        let (x, y) = ((p / u64::from(h)) as u32, (p % u64::from(h)) as u32);
                        let label = seg.labels[(y * w + x) as usize];
                        face.overlap[usize::from(label)] += 1;
                    }
                    face.area += run;
                }
                pos += u64::from(run);
                inside = !inside;
            }
            faces.push(face);
        }
        let largest = |small: bool| {
            faces
                .iter()
                .filter(|f| f.small == small)
                .map(|f| f.area)
                .max()
                .unwrap_or(0)
        };
        let (largest_5mm, largest_10mm) = (largest(true), largest(false));
        let mut pred_matched = vec![false; n_pred + 1];
        let mut notes = String::new();
        for face in &faces {
            let largest = if face.small {
                largest_5mm
            } else {
                largest_10mm
            };
            let share = face
                .visible_share
                .unwrap_or(f64::from(face.area) / f64::from(largest.max(1)));
            let visible = share >= VISIBLE_SHARE;
            let whole = share >= WHOLE_SHARE;
            let best = (1..=n_pred)
                .map(|id| {
                    let inter = face.overlap[id];
                    let union = face.area + pred_area[id] - inter;
                    (id, f64::from(inter) / f64::from(union.max(1)))
                })
                .max_by(|a, b| a.1.total_cmp(&b.1));
            let found = if args.whole_cube_truth {
                (1..=n_pred)
                    .find(|&id| {
                        let inter = f64::from(face.overlap[id]);
                        inter >= 0.9 * f64::from(pred_area[id])
                            && inter >= 0.4 * f64::from(face.area)
                    })
                    .map(|id| {
                        let inter = face.overlap[id];
                        let union = face.area + pred_area[id] - inter;
                        (id, f64::from(inter) / f64::from(union.max(1)))
                    })
            } else {
                best.filter(|(_, iou)| *iou >= 0.5)
            };
            report.truths += 1;
            report.truths_5mm += usize::from(face.small);
            report.truths_large += usize::from(face.area >= LARGE_FACE_PX);
            report.truths_visible += usize::from(visible);
            report.truths_whole += usize::from(whole);
            report.defect_5mm += usize::from(face.small && face.defect);
            if let Some((id, iou)) = found {
                report.found += 1;
                report.found_5mm += usize::from(face.small);
                report.found_large += usize::from(face.area >= LARGE_FACE_PX);
                report.found_visible += usize::from(visible);
                report.found_whole += usize::from(whole);
                report.found_defect_5mm += usize::from(face.small && face.defect);
                report.iou_sum += iou;
                pred_matched[id] = true;
                let small = seg.instances[id - 1].class == CubeClass::Edge5;
                report.class_right += usize::from(small == face.small);
            } else {
                let iou = best.map_or(0.0, |b| b.1);
                notes += &format!(
                    " missed(area {} share {share:.2} best IoU {iou:.2})",
                    face.area
                );
            }
        }
        for inst in seg
            .instances
            .iter()
            .filter(|i| !pred_matched[i.id as usize])
        {
            notes += &format!(
                " spurious(id {} area {} score {:.2})",
                inst.id,
                inst.mask.area(),
                inst.score
            );
        }
        report.predictions += n_pred;
        report.true_positives += pred_matched.iter().filter(|m| **m).count();
        report.images += 1;
        if let Some(fail_dir) = &args.failures {
            if !notes.is_empty() {
                println!("image {} ({}):{notes}", img.id, img.file_name);
                std::fs::create_dir_all(fail_dir)
                    .with_context(|| format!("creating {}", fail_dir.display()))?;
                // Named as the image it overlays, so that the two are found
                // side by side (ids count from 1, the file names from 0).
                let name = Path::new(&img.file_name)
                    .file_name()
                    .with_context(|| format!("image {} has no file name", img.id))?;
                let out = fail_dir.join(name);
                overlay(&image, &seg)
                    .save(&out)
                    .with_context(|| format!("writing {}", out.display()))?;
            }
        }
        report.times.push(seg_ref.last_times());
    }
    anyhow::ensure!(report.images > 0, "{} lists no images", json_path.display());
    Ok(report)
}
