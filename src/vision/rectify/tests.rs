use super::*;
use calib::{Distortion, Intrinsics, Transform};
use serde_json::Value;

const FIXTURE: &str = include_str!("../../../bench/fixtures/rectify_opencv.json");

fn matrix(v: &Value) -> Vec<Vec<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|row| {
            row.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect()
}

fn camera(fix: &Value, k: &str, d: &str) -> Camera {
    let k = matrix(&fix[k]);
    let d: Vec<f64> = fix[d]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    Camera {
        width: fix["width"].as_u64().unwrap() as u32,
        height: fix["height"].as_u64().unwrap() as u32,
        intrinsics: Intrinsics {
            fx: k[0][0],
            fy: k[1][1],
            cx: k[0][2],
            cy: k[1][2],
        },
        distortion: Distortion {
            k1: d[0],
            k2: d[1],
            p1: d[2],
            p2: d[3],
            k3: d[4],
        },
    }
}

fn fixture_rig() -> (StereoRig, Value) {
    let fix: Value = serde_json::from_str(FIXTURE).unwrap();
    let r = matrix(&fix["r"]);
    let t: Vec<f64> = fix["t"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let stereo = Transform {
        rotation: [
            [r[0][0], r[0][1], r[0][2]],
            [r[1][0], r[1][1], r[1][2]],
            [r[2][0], r[2][1], r[2][2]],
        ],
        translation_mm: [t[0], t[1], t[2]],
    };
    // The fixture's world has z along the viewing direction with the bin
    // 300 mm away; the cell frame has z up from the bin floor.
    let rw = matrix(&fix["left_world_to_camera"]);
    let c: Vec<f64> = fix["left_centre"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let flip = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    let rw = Matrix3::new(
        rw[0][0], rw[0][1], rw[0][2], rw[1][0], rw[1][1], rw[1][2], rw[2][0], rw[2][1], rw[2][2],
    );
    let m = flip * rw.transpose();
    let pos = flip * Vector3::new(c[0], c[1], c[2]) + Vector3::new(0.0, 0.0, 300.0);
    let cell_from_left = Transform {
        rotation: [
            [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
            [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
            [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
        ],
        translation_mm: [pos.x, pos.y, pos.z],
    };
    let rig = StereoRig {
        left: camera(&fix, "k1", "d1"),
        right: camera(&fix, "k2", "d2"),
        right_from_left: stereo.isometry().unwrap(),
        cell_from_left: cell_from_left.isometry().unwrap(),
        stage_z_mm: 0.0,
    };
    (rig, fix)
}

fn assert_close(ours: &[f64], theirs: &[Vec<f64>], tol: f64, what: &str) {
    let flat: Vec<f64> = theirs.iter().flatten().copied().collect();
    assert_eq!(ours.len(), flat.len());
    for (i, (a, b)) in ours.iter().zip(&flat).enumerate() {
        assert!(
            (a - b).abs() <= tol * (1.0 + b.abs()),
            "{what}[{i}]: ours {a}, OpenCV {b}"
        );
    }
}

fn row_major<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> Vec<f64> {
    (0..R)
        .flat_map(|r| (0..C).map(move |c| m[(r, c)]))
        .collect()
}

#[test]
fn matches_opencv_stereo_rectify() {
    let (rig, fix) = fixture_rig();
    for case in fix["cases"].as_array().unwrap() {
        let alpha = case["alpha"].as_f64().unwrap();
        let rect = Rectification::new(&rig, alpha).unwrap();
        assert_close(&row_major(&rect.r1), &matrix(&case["r1"]), 1e-9, "R1");
        assert_close(&row_major(&rect.r2), &matrix(&case["r2"]), 1e-9, "R2");
        // OpenCV undistorts with 5 iterations, we converge fully.
        assert_close(&row_major(&rect.p1), &matrix(&case["p1"]), 1e-5, "P1");
        assert_close(&row_major(&rect.p2), &matrix(&case["p2"]), 1e-5, "P2");
        assert_close(&row_major(&rect.q), &matrix(&case["q"]), 1e-5, "Q");
    }
}

#[test]
fn rectified_rows_agree_and_the_volume_is_in_the_band() {
    let (rig, _) = fixture_rig();
    let mut rect = Rectification::new(&rig, -1.0).unwrap();
    let volume = WorkingVolume::rectangle([0.0, 0.0], [120.0, 100.0], 0.0, 20.0);
    let (band, roi) = rect.fit_working_volume(&rig, &volume, 4.0).unwrap();
    assert_eq!(band.dmin, 4);
    for &(x, y, z) in &[(10.0, -20.0, 5.0), (-50.0, 40.0, 18.0), (55.0, 45.0, 0.5)] {
        let p_left = rig
            .cell_from_left
            .inverse_transform_point(&Point3::new(x, y, z));
        let (pl, d) = rect.project_left(&rig, &p_left).unwrap();
        // The same point through the right rectified camera: same row.
        let b = rect.r2 * rig.right_from_left.transform_point(&p_left).coords;
        let f = rect.focal();
        let (ur, vr) = (
            f * b.x / b.z + rect.p2[(0, 2)],
            f * b.y / b.z + rect.p2[(1, 2)],
        );
        assert!((vr - pl.y).abs() < 1e-9);
        assert!((pl.x - ur - d).abs() < 1e-9);
        assert!(
            d >= f64::from(band.dmin) && d < f64::from(band.dmax),
            "{d} outside {band:?}"
        );
        assert!(
            pl.x >= roi.x0 as f64
                && pl.x < roi.x1 as f64
                && pl.y >= roi.y0 as f64
                && pl.y < roi.y1 as f64
        );
        // Q takes (u, v, d) back to the point.
        let h = rect.q * nalgebra::Vector4::new(pl.x, pl.y, d, 1.0);
        let back = rect.r1.transpose() * Vector3::new(h.x / h.w, h.y / h.w, h.z / h.w);
        assert!((back - p_left.coords).norm() < 1e-6, "{back} vs {p_left}");
    }
}

#[test]
fn the_remap_table_moves_a_dot_to_its_rectified_place() {
    let (rig, _) = fixture_rig();
    let rect = Rectification::new(&rig, -1.0).unwrap();
    let (left_map, _) = rect.maps(&rig);
    let p_left = rig
        .cell_from_left
        .inverse_transform_point(&Point3::new(12.0, -8.0, 3.0));
    let raw = rig.left.project(&p_left).unwrap();
    let (w, h) = (rig.left.width as usize, rig.left.height as usize);
    let mut src = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let r2 = (x as f64 - raw.x).powi(2) + (y as f64 - raw.y).powi(2);
            src[y * w + x] = (250.0 * (-r2 / 8.0).exp()) as u8;
        }
    }
    let mut dst = vec![0u8; w * h];
    left_map.apply(&src, &mut dst);
    let (mut sx, mut sy, mut sum) = (0.0, 0.0, 0.0);
    for y in 0..h {
        for x in 0..w {
            let v = f64::from(dst[y * w + x]);
            sx += v * x as f64;
            sy += v * y as f64;
            sum += v;
        }
    }
    let (pl, _) = rect.project_left(&rig, &p_left).unwrap();
    assert!(
        (sx / sum - pl.x).abs() < 0.2 && (sy / sum - pl.y).abs() < 0.2,
        "{} {} vs {pl}",
        sx / sum,
        sy / sum
    );
}

#[test]
fn the_nearest_source_of_a_rectified_point_is_its_raw_pixel() {
    let (rig, _) = fixture_rig();
    let rect = Rectification::new(&rig, -1.0).unwrap();
    let (left_map, _) = rect.maps(&rig);
    let w = rig.left.width as usize;
    let p_left = rig
        .cell_from_left
        .inverse_transform_point(&Point3::new(12.0, -8.0, 3.0));
    let raw = rig.left.project(&p_left).unwrap();
    let (pl, _) = rect.project_left(&rig, &p_left).unwrap();
    let i = pl.y.round() as usize * w + pl.x.round() as usize;
    let src = left_map.nearest_source(i).unwrap();
    // Rounding the rectified point moves its source by up to about a pixel.
    let (sx, sy) = ((src % w) as f64, (src / w) as f64);
    assert!(
        (sx - raw.x).abs() <= 1.5 && (sy - raw.y).abs() <= 1.5,
        "{sx} {sy} vs {raw}"
    );
    // A rectified pixel whose source lies outside the raw image has none.
    let outside = (0..w * rig.left.height as usize).find(|&i| left_map.weights[i] == [0; 4]);
    if let Some(i) = outside {
        assert_eq!(left_map.nearest_source(i), None);
    }
}

/// A `w` x `h` camera without distortion, principal point at the centre.
fn plain_camera(w: u32, h: u32, f: f64) -> Camera {
    Camera {
        width: w,
        height: h,
        intrinsics: Intrinsics {
            fx: f,
            fy: f,
            cx: f64::from(w - 1) / 2.0,
            cy: f64::from(h - 1) / 2.0,
        },
        distortion: Distortion {
            k1: 0.0,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        },
    }
}

/// Deterministic grey levels over the whole 0..=255 range.
fn noise_image(n: usize) -> Vec<u8> {
    (0..n)
        .map(|i| ((i as u64).wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect()
}

/// The walk the controller runs (SIMD where the CPU has it) against the
/// one-pixel-at-a-time walk over the same table.
fn assert_walks_agree(table: &RemapTable, src: &[u8]) -> Vec<u8> {
    let n = table.width() * table.height();
    let (mut fast, mut scalar) = (vec![1u8; n], vec![2u8; n]);
    table.apply(src, &mut fast);
    table.apply_scalar(src, &mut scalar, 0);
    if let Some(i) = (0..n).find(|&i| fast[i] != scalar[i]) {
        panic!(
            "pixel {i} ({}, {}): walk {} vs scalar {}",
            i % table.width(),
            i / table.width(),
            fast[i],
            scalar[i]
        );
    }
    fast
}

#[test]
fn the_identity_table_copies_the_image_up_to_its_last_row_and_column() {
    // 37 x 29 = 1073 pixels: the SIMD walk's 32-pixel steps leave a tail,
    // and the last row and column take the full-weight taps that read the
    // image's last bytes.
    // A power-of-two focal length keeps the round trip through the camera
    // exact, so that the last row and column do not fall just outside.
    let cam = plain_camera(37, 29, 32.0);
    let k = Matrix3x4::new(
        32.0, 0.0, 18.0, 0.0, 0.0, 32.0, 14.0, 0.0, 0.0, 0.0, 1.0, 0.0,
    );
    let table = RemapTable::new(&cam, &Matrix3::identity(), &k);
    let src = noise_image(37 * 29);
    assert_eq!(assert_walks_agree(&table, &src), src);
}

#[test]
fn the_walk_is_bit_identical_to_the_scalar_walk() {
    // A zoomed-out, rotated, distorted view: fractional weights everywhere
    // and outside pixels around the edges.
    let mut cam = plain_camera(203, 97, 150.0);
    cam.distortion.k1 = -0.2;
    cam.distortion.p1 = 0.01;
    let r = Rotation3::from_euler_angles(0.02, -0.03, 0.3).into_inner();
    let p = Matrix3x4::new(
        120.0, 0.0, 101.0, 0.0, 0.0, 120.0, 48.0, 0.0, 0.0, 0.0, 1.0, 0.0,
    );
    let table = RemapTable::new(&cam, &r, &p);
    let src = noise_image(203 * 97);
    let out = assert_walks_agree(&table, &src);
    assert_eq!(out[0], 0, "the top-left corner lies outside the source");
    // And the full-size tables of the fixture rig.
    let (rig, _) = fixture_rig();
    let rect = Rectification::new(&rig, -1.0).unwrap();
    let (left, right) = rect.maps(&rig);
    let src = noise_image(left.width() * left.height());
    assert_walks_agree(&left, &src);
    assert_walks_agree(&right, &src);
}
