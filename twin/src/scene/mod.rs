//! Scene files: the TOML description of a bin of cubes that drives the
//! renderer, the simulated arm and the ground truth.
//!
//! ```toml
//! stage_z_mm = -60.0            # optional: z of the stage in the arm's base frame
//! [bin]                         # optional
//! size_mm = [120.0, 100.0]
//! wall_mm = 20.0
//! centre_mm = [200.0, 50.0]
//! [[cube]]
//! edge_mm = 10.0
//! centre_mm = [200.0, 40.0, 5.0]   # cell x, y; z of the centre above the stage
//! yaw_deg = 12.0                   # optional
//! tilt_deg = [0.0, 0.0]            # optional roll, pitch about the cube's own x, y
//! colour = "#c8b89a"               # optional
//! defects = ["black-line", "dent", "chipped-corner"]   # optional
//! size_error = 0.03                # optional, +-3 % per edge
//! [generate]                    # optional, adds cubes to the [[cube]] ones
//! count = 10
//! edge_mm = 10.0
//! layers = 3
//! seed = 7
//! anywhere = false              # true: the heap stands anywhere on the floor
//! ```
//!
//! Cube ids are 1, 2, ... in file order, generated cubes last, so that an id
//! is also the cube's value in the 16-bit instance masks (0 = background).
//! Cubes must rest on the stage or on other cubes and must not overlap; the
//! checks allow for hand-made cubes (see [`tolerance_mm`]).

pub mod generate;
pub mod geometry;

use std::path::Path;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{rngs::ChaCha8Rng, RngExt, SeedableRng};
use serde::Deserialize;
use toml::Spanned;

use crate::world::{Bin, Cube, Defect, Place, Tray, World};
use geometry::OrientedBox;

/// z of the stage in the arm's base frame when a scene does not say.
pub const DEFAULT_STAGE_Z_MM: f64 = -60.0;
/// Resin cubes (10 mm) and anything without a colour.
pub const DEFAULT_COLOUR: [u8; 3] = [0xc8, 0xb8, 0x9a];

/// Why a scene could not be loaded. Every variant names the file and line.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {message}")]
    Parse {
        path: String,
        line: usize,
        message: String,
    },
    #[error("{path}:{line}: {field}: {message}")]
    Invalid {
        path: String,
        line: usize,
        field: String,
        message: String,
    },
    #[error("{path}:{line}: cube {a} overlaps cube {b} (line {line_b})")]
    Overlap {
        path: String,
        line: usize,
        a: u32,
        b: u32,
        line_b: usize,
    },
    #[error(
        "{path}:{line}: cube {cube} floats: its lowest point is {gap_mm:.2} mm above the stage \
         and it touches no cube below it"
    )]
    Floating {
        path: String,
        line: usize,
        cube: u32,
        gap_mm: f64,
    },
    #[error("{path}:{line}: generate: {message}")]
    Generate {
        path: String,
        line: usize,
        message: String,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    stage_z_mm: Option<f64>,
    bin: Option<BinSpec>,
    #[serde(default)]
    cube: Vec<Spanned<CubeSpec>>,
    generate: Option<Spanned<generate::GenerateSpec>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BinSpec {
    size_mm: Option<Spanned<[f64; 2]>>,
    wall_mm: Option<Spanned<f64>>,
    centre_mm: Option<[f64; 2]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CubeSpec {
    edge_mm: Spanned<f64>,
    centre_mm: [f64; 3],
    #[serde(default)]
    yaw_deg: f64,
    #[serde(default)]
    tilt_deg: [f64; 2],
    colour: Option<Spanned<String>>,
    #[serde(default)]
    defects: Vec<Spanned<String>>,
    size_error: Option<Spanned<f64>>,
}

/// Read and check a scene file.
pub fn load(path: &Path) -> Result<World, SceneError> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io {
        path: shown.clone(),
        source,
    })?;
    parse(&text, &shown)
}

/// Parse and check scene text; `path` names it in errors.
pub fn parse(text: &str, path: &str) -> Result<World, SceneError> {
    let ctx = Ctx { text, path };
    let file: SceneFile = toml::from_str(text).map_err(|e| SceneError::Parse {
        path: path.to_string(),
        line: e.span().map_or(1, |s| ctx.line(s.start)),
        message: e.message().to_string(),
    })?;

    let mut bin = Bin::default();
    if let Some(spec) = &file.bin {
        if let Some(size) = &spec.size_mm {
            if size.get_ref().iter().any(|&s| s.is_nan() || s <= 0.0) {
                return Err(ctx.invalid(size.span().start, "bin.size_mm", "must be positive"));
            }
            bin.size_mm = *size.get_ref();
        }
        if let Some(wall) = &spec.wall_mm {
            if !(0.0..).contains(wall.get_ref()) {
                return Err(ctx.invalid(wall.span().start, "bin.wall_mm", "must not be negative"));
            }
            bin.wall_mm = *wall.get_ref();
        }
        if let Some(centre) = spec.centre_mm {
            bin.centre_mm = centre;
        }
    }

    // Each cube remembers the line it came from, for the checks below.
    let mut cubes = Vec::new();
    let mut lines = Vec::new();
    for (i, spec) in file.cube.iter().enumerate() {
        let id = i as u32 + 1;
        cubes.push(ctx.cube(id, spec.get_ref())?);
        lines.push(ctx.line(spec.span().start));
    }
    if let Some(spec) = &file.generate {
        let line = ctx.line(spec.span().start);
        let generated = generate::generate(spec.get_ref(), &bin, &cubes).map_err(|message| {
            SceneError::Generate {
                path: path.to_string(),
                line,
                message,
            }
        })?;
        lines.extend(std::iter::repeat_n(line, generated.len()));
        cubes.extend(generated);
    }

    check_contacts(&cubes, &|i| lines[i], path)?;
    Ok(World {
        stage_z_mm: file.stage_z_mm.unwrap_or(DEFAULT_STAGE_Z_MM),
        bin,
        tray: Tray::default(),
        cubes,
    })
}

struct Ctx<'a> {
    text: &'a str,
    path: &'a str,
}

impl Ctx<'_> {
    fn line(&self, offset: usize) -> usize {
        self.text[..offset.min(self.text.len())]
            .matches('\n')
            .count()
            + 1
    }

    fn invalid(&self, offset: usize, field: &str, message: &str) -> SceneError {
        SceneError::Invalid {
            path: self.path.to_string(),
            line: self.line(offset),
            field: field.to_string(),
            message: message.to_string(),
        }
    }

    fn cube(&self, id: u32, spec: &CubeSpec) -> Result<Cube, SceneError> {
        let edge = *spec.edge_mm.get_ref();
        if !(edge > 0.0 && edge < 100.0) {
            return Err(self.invalid(
                spec.edge_mm.span().start,
                "edge_mm",
                "must be in (0, 100) mm",
            ));
        }
        let size_error = match &spec.size_error {
            Some(s) if !(0.0..0.2).contains(s.get_ref()) => {
                return Err(self.invalid(s.span().start, "size_error", "must be in [0, 0.2)"));
            }
            Some(s) => *s.get_ref(),
            None => 0.0,
        };
        let colour = match &spec.colour {
            Some(c) => parse_colour(c.get_ref())
                .ok_or_else(|| self.invalid(c.span().start, "colour", "expected \"#rrggbb\""))?,
            None => DEFAULT_COLOUR,
        };
        let defects = spec
            .defects
            .iter()
            .map(|d| {
                parse_defect(d.get_ref()).ok_or_else(|| {
                    self.invalid(
                        d.span().start,
                        "defects",
                        "unknown defect (known: black-line, dent, chipped-corner)",
                    )
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        // A hand-made cube's edges are drawn once per cube id, so the same
        // file always gives the same cubes.
        let mut rng = ChaCha8Rng::seed_from_u64(0x5eed_0000 + u64::from(id));
        let [roll, pitch] = spec.tilt_deg.map(f64::to_radians);
        Ok(Cube {
            id,
            size_mm: irregular_size(edge, size_error, &mut rng),
            pose: cube_pose(spec.centre_mm, spec.yaw_deg.to_radians(), roll, pitch),
            colour,
            defects,
            place: Place::Bin,
        })
    }
}

/// The pose of a cube from its centre (z above the stage), yaw and tilt:
/// roll about the cube's own x, then pitch about its y, then yaw about vertical.
pub fn cube_pose(centre_mm: [f64; 3], yaw: f64, roll: f64, pitch: f64) -> Isometry3<f64> {
    let [x, y, z] = centre_mm;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    )
}

/// Edge lengths of a cube whose every edge is off by up to `size_error`.
pub fn irregular_size(edge: f64, size_error: f64, rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::from_fn(|_, _| {
        if size_error > 0.0 {
            edge * (1.0 + rng.random_range(-size_error..=size_error))
        } else {
            edge
        }
    })
}

fn parse_colour(text: &str) -> Option<[u8; 3]> {
    let hex = text.strip_prefix('#')?;
    if hex.len() != 6 || !hex.is_ascii() {
        return None;
    }
    let byte = |i: usize| u8::from_str_radix(&hex[i..i + 2], 16).ok();
    Some([byte(0)?, byte(2)?, byte(4)?])
}

fn parse_defect(text: &str) -> Option<Defect> {
    match text {
        "black-line" => Some(Defect::BlackLine),
        "dent" => Some(Defect::Dent),
        "chipped-corner" => Some(Defect::ChippedCorner),
        _ => None,
    }
}

/// How far a cube may sink into, or hover over, what it rests on: hand-made
/// cubes are irregular by their size error, and no scene file is written to
/// a hundredth of a millimetre.
pub fn tolerance_mm(cube: &Cube) -> f64 {
    let edge = cube.edge_mm();
    let spread = cube.size_mm.max() - cube.size_mm.min();
    0.1 + 0.01 * edge + spread
}

/// The layer of a cube, 1 = on the stage: its centre height in whole edges.
pub fn layer(cube: &Cube) -> u32 {
    (cube.centre().z / cube.edge_mm()).floor().max(0.0) as u32 + 1
}

/// Overlapping and floating cubes are errors; `line` gives each cube's line.
pub fn check_contacts(
    cubes: &[Cube],
    line: &dyn Fn(usize) -> usize,
    path: &str,
) -> Result<(), SceneError> {
    let solid: Vec<OrientedBox> = cubes.iter().map(OrientedBox::of_cube).collect();
    for (i, a) in cubes.iter().enumerate() {
        for (j, b) in cubes.iter().enumerate().skip(i + 1) {
            let (ta, tb) = (tolerance_mm(a), tolerance_mm(b));
            if solid[i].grown(-ta).overlaps(&solid[j].grown(-tb)) {
                return Err(SceneError::Overlap {
                    path: path.to_string(),
                    line: line(j),
                    a: b.id,
                    b: a.id,
                    line_b: line(i),
                });
            }
        }
    }
    for (i, cube) in cubes.iter().enumerate() {
        let tol = tolerance_mm(cube);
        let gap = solid[i].bottom_z();
        if gap <= tol {
            continue;
        }
        let supported = cubes.iter().enumerate().any(|(j, other)| {
            j != i
                && other.centre().z < cube.centre().z
                && solid[i]
                    .grown(tol)
                    .overlaps(&solid[j].grown(tolerance_mm(other)))
        });
        if !supported {
            return Err(SceneError::Floating {
                path: path.to_string(),
                line: line(i),
                cube: cube.id,
                gap_mm: gap,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO: &str = r##"
[bin]
size_mm = [120.0, 100.0]

[[cube]]
edge_mm = 10.0
centre_mm = [200.0, 40.0, 5.0]
yaw_deg = 12.0
colour = "#102030"
defects = ["black-line", "dent"]

[[cube]]
edge_mm = 10.0
centre_mm = [201.0, 41.0, 15.0]
"##;

    #[test]
    fn a_scene_parses_into_the_world() {
        let world = parse(TWO, "two.toml").unwrap();
        assert_eq!(world.cubes.len(), 2);
        let c = &world.cubes[0];
        assert_eq!((c.id, c.colour), (1, [0x10, 0x20, 0x30]));
        assert_eq!(c.defects, vec![Defect::BlackLine, Defect::Dent]);
        assert!((c.pose.rotation.euler_angles().2.to_degrees() - 12.0).abs() < 1e-9);
        assert_eq!((layer(c), layer(&world.cubes[1])), (1, 2));
        assert_eq!(world.stage_z_mm, DEFAULT_STAGE_Z_MM);
    }

    #[test]
    fn a_bad_field_is_named_with_its_line() {
        let text = TWO.replace("\"#102030\"", "\"blue\"");
        let err = parse(&text, "two.toml").unwrap_err().to_string();
        assert_eq!(err, "two.toml:9: colour: expected \"#rrggbb\"");
        let text = TWO.replace("yaw_deg = 12.0", "yaw = 12.0");
        let err = parse(&text, "two.toml").unwrap_err().to_string();
        assert!(err.starts_with("two.toml:8: unknown field `yaw`"), "{err}");
        let text = TWO.replace("\"dent\"", "\"crack\"");
        let err = parse(&text, "two.toml").unwrap_err().to_string();
        assert!(
            err.starts_with("two.toml:10: defects: unknown defect"),
            "{err}"
        );
    }

    #[test]
    fn overlapping_and_floating_cubes_are_errors() {
        let text = TWO.replace("15.0]", "9.0]");
        let err = parse(&text, "two.toml").unwrap_err().to_string();
        assert_eq!(err, "two.toml:12: cube 2 overlaps cube 1 (line 5)");
        let text = TWO.replace("15.0]", "17.0]");
        let err = parse(&text, "two.toml").unwrap_err().to_string();
        assert!(err.starts_with("two.toml:12: cube 2 floats"), "{err}");
    }

    fn shipped(name: &str) -> World {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/scenes");
        load(&dir.join(name)).unwrap()
    }

    fn layer_counts(world: &World) -> Vec<usize> {
        let top = world.cubes.iter().map(layer).max().unwrap_or(0);
        (1..=top)
            .map(|l| world.cubes.iter().filter(|c| layer(c) == l).count())
            .collect()
    }

    #[test]
    fn the_shipped_scenes_load() {
        assert_eq!(layer_counts(&shipped("ref-10mm.toml")), vec![6, 3, 1]);
        let five = shipped("ref-5mm.toml");
        assert_eq!(layer_counts(&five), vec![3, 1, 1]);
        assert!(five.cubes[4].tilt_deg() > 10.0);
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/scenes");
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            let world = load(&path).unwrap_or_else(|e| panic!("{e}"));
            assert!(!world.cubes.is_empty(), "{}", path.display());
        }
    }

    #[test]
    fn a_tilted_cube_touching_another_is_supported() {
        // Pitched by 5 degrees, its lowest edge is 5.417 mm below its centre.
        let text = "[[cube]]\nedge_mm = 10.0\ncentre_mm = [200.0, 40.0, 5.0]\n\
                    [[cube]]\nedge_mm = 10.0\ncentre_mm = [200.0, 40.0, 15.42]\ntilt_deg = [0.0, 5.0]\n";
        let world = parse(text, "tilt.toml").unwrap();
        assert!((world.cubes[1].tilt_deg() - 5.0).abs() < 1e-9);
        let floating = text.replace("15.42", "16.0");
        assert!(parse(&floating, "tilt.toml").is_err());
    }
}
