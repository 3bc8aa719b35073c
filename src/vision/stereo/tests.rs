use super::*;

/// A textured pair whose true disparity is `disp(x, y)` px (integer).
fn pair(width: usize, height: usize, disp: impl Fn(usize, usize) -> usize) -> (Vec<u8>, Vec<u8>) {
    let texture = |x: usize, y: usize| -> u8 {
        let h = (x as u32).wrapping_mul(2_654_435_761) ^ (y as u32).wrapping_mul(2_246_822_519);
        (h >> 24) as u8
    };
    let mut left = vec![0; width * height];
    let mut right = vec![0; width * height];
    for y in 0..height {
        for x in 0..width {
            // A right pixel at xr sees the scene point that the left image
            // shows at xr + d.
            right[y * width + x] = texture(x + 1000, y);
        }
        for x in 0..width {
            let d = disp(x, y);
            left[y * width + x] = if x >= d {
                right[y * width + x - d]
            } else {
                texture(x, y + 5000)
            };
        }
    }
    (left, right)
}

fn params(threads: usize, paths: Paths) -> StereoParams {
    StereoParams {
        threads,
        paths,
        ..StereoParams::default()
    }
}

#[test]
fn a_fronto_parallel_plane_is_found_to_an_eighth() {
    let (w, h) = (160, 96);
    let (left, right) = pair(w, h, |_, _| 23);
    let band = Band { dmin: 10, dmax: 42 };
    for paths in [Paths::Four, Paths::FourDown] {
        let mut m = StereoMatcher::new(w, h, band, Roi::full(w, h), params(1, paths)).unwrap();
        let mut out = vec![0; w * h];
        m.compute(&left, &right, &mut out).unwrap();
        plane_is_found(&m, paths, &out, w);
    }
}

/// The inner ROI of `out` holds the plane at 23 px (right of the band's
/// width, where every searched match is in view), outside it nothing.
fn plane_is_found(m: &StereoMatcher, paths: Paths, out: &[u16], w: usize) {
    let roi = m.roi();
    let first = match paths {
        Paths::FourDown => 41,
        Paths::Four | Paths::Eight => 10,
    };
    assert_eq!(roi.x0, first);
    let inner: Vec<u16> = (roi.y0 + 4..roi.y1 - 4)
        .flat_map(|y| (41 + 5..roi.x1 - 5).map(move |x| (x, y)))
        .map(|(x, y)| out[y * w + x])
        .collect();
    let good = inner.iter().filter(|&&d| d.abs_diff(23 * 16) <= 2).count();
    assert!(
        good * 100 >= inner.len() * 98,
        "{good} of {} within 1/8 px",
        inner.len()
    );
    assert!(
        out[..roi.x0].iter().all(|&d| d == INVALID_DISPARITY),
        "left of the ROI is invalid"
    );
}

/// Left of the band's width some searched matches lie past the right
/// image's edge; the two-pass kernels still match there, among the rest
/// (the cell's bin has its near side in that strip). Where the true match
/// itself is out of view (x < 14 here) nothing is promised: like an
/// occlusion, the left-right check refuses only some of it.
#[test]
fn pixels_left_of_the_band_width_are_matched_where_their_match_is_in_view() {
    let (w, h) = (160, 96);
    let (left, right) = pair(w, h, |_, _| 14);
    let band = Band { dmin: 10, dmax: 42 };
    for paths in [Paths::Four, Paths::Eight] {
        let mut m = StereoMatcher::new(w, h, band, Roi::full(w, h), params(1, paths)).unwrap();
        let mut out = vec![0; w * h];
        m.compute(&left, &right, &mut out).unwrap();
        let out = &out;
        let at = |x: usize| (4..h - 4).map(move |y| out[y * w + x]);
        let strip: Vec<u16> = (14 + 5..41).flat_map(at).collect();
        let good = strip.iter().filter(|&&d| d.abs_diff(14 * 16) <= 2).count();
        assert!(
            good * 100 >= strip.len() * 98,
            "{paths:?}: {good} of {} within 1/8 px",
            strip.len()
        );
    }
}

#[test]
fn a_step_keeps_both_sides() {
    let (w, h) = (160, 80);
    let (left, right) = pair(w, h, |x, _| if x < 90 { 14 } else { 30 });
    let band = Band { dmin: 8, dmax: 40 };
    let mut m = StereoMatcher::new(w, h, band, Roi::full(w, h), params(2, Paths::Eight)).unwrap();
    let mut out = vec![0; w * h];
    m.compute(&left, &right, &mut out).unwrap();
    let y = 40;
    assert!(
        out[y * w + 60].abs_diff(14 * 16) <= 2,
        "{}",
        out[y * w + 60]
    );
    assert!(
        out[y * w + 130].abs_diff(30 * 16) <= 2,
        "{}",
        out[y * w + 130]
    );
}

#[test]
fn every_backend_gives_the_same_bits() {
    let (w, h) = (140, 70);
    // A slanted surface gives subpixel disparities and a ramp of winners.
    let (left, right) = pair(w, h, |x, y| 12 + (x + 2 * y) / 20);
    // 37 disparities pad to 64 (a width the kernel is specialised for),
    // 70 to 96 (the general path); the padding lanes are exercised too.
    // The same pair in a sixteenth of the contrast: most steps are flat, so
    // both penalty levels are used.
    let faint = |img: &[u8]| img.iter().map(|&v| v / 16).collect::<Vec<u8>>();
    let pairs = [(left.clone(), right.clone()), (faint(&left), faint(&right))];
    let bands = [Band { dmin: 5, dmax: 42 }, Band { dmin: 3, dmax: 73 }];
    for ((left, right), band, paths) in pairs.iter().flat_map(|pair| {
        bands
            .into_iter()
            .flat_map(move |b| [Paths::Four, Paths::FourDown, Paths::Eight].map(|p| (pair, b, p)))
    }) {
        let mut reference = None;
        for backend in Backend::all_supported() {
            let mut m =
                StereoMatcher::with_backend(w, h, band, Roi::full(w, h), params(2, paths), backend)
                    .unwrap();
            let mut out = vec![0; w * h];
            m.compute(left, right, &mut out).unwrap();
            match &reference {
                None => reference = Some(out),
                Some(r) => assert!(
                    r == &out,
                    "{backend:?} differs from scalar with {paths:?}, {band:?}"
                ),
            }
        }
    }
}

/// A faint, smooth texture (a few grey levels, as a bin floor or a top
/// face shows) with one bit of independent noise in each image: the flat
/// penalties hold the plane where one pair of penalties lets the
/// disparity wander.
#[test]
fn flat_penalties_hold_a_faint_noisy_plane() {
    let (w, h) = (200, 120);
    let noise = |seed: u32, i: usize| ((i as u32 ^ seed).wrapping_mul(2_654_435_761) >> 31) as u8;
    let base = |x: f32, y: f32| {
        100.0
            + 2.0
                * ((0.31 * x + 0.17 * y).sin()
                    + 0.8 * (0.13 * x - 0.29 * y).sin()
                    + 0.6 * (0.53 * x + 0.41 * y).sin())
    };
    let (mut left, mut right) = (vec![0; w * h], vec![0; w * h]);
    for (i, (l, r)) in left.iter_mut().zip(&mut right).enumerate() {
        let (x, y) = ((i % w) as f32, (i / w) as f32);
        *r = base(x, y).round() as u8 + noise(7, i);
        *l = base(x - 23.0, y).round() as u8 + noise(1, i);
    }
    let band = Band { dmin: 10, dmax: 42 };
    let within_half_px = |flat| {
        let params = StereoParams {
            flat,
            ..params(1, Paths::Four)
        };
        let mut m = StereoMatcher::new(w, h, band, Roi::full(w, h), params).unwrap();
        let mut out = vec![0; w * h];
        m.compute(&left, &right, &mut out).unwrap();
        let roi = m.roi();
        let out = &out;
        let inner: Vec<u16> = (roi.y0 + 4..roi.y1 - 4)
            .flat_map(|y| (usize::from(band.dmax) + 5..roi.x1 - 5).map(move |x| out[y * w + x]))
            .collect();
        let good = inner.iter().filter(|&&d| d.abs_diff(23 * 16) <= 8).count();
        good as f64 / inner.len() as f64
    };
    let (without, with) = (
        within_half_px(None),
        within_half_px(StereoParams::default().flat),
    );
    // Measured: 0.847 without, 1.000 with.
    assert!(
        with > 0.95 && without < 0.9,
        "within 1/2 px: {with:.3} with flat penalties, {without:.3} without"
    );
}

#[test]
fn bad_sizes_and_bands_are_named() {
    let err = StereoMatcher::new(
        64,
        32,
        Band { dmin: 20, dmax: 20 },
        Roi::full(64, 32),
        StereoParams::default(),
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("[20, 20)"), "{err}");
    // Narrow, but far enough out that 1/16 px would not fit in u16
    // (4099 x 16 = 65 584).
    let far = Band {
        dmin: 4090,
        dmax: 4100,
    };
    let err = StereoMatcher::new(8192, 4, far, Roi::full(8192, 4), StereoParams::default())
        .err()
        .unwrap();
    assert!(err.to_string().contains("past 4000 px"), "{err}");
    let error_with = |params| {
        let band = Band { dmin: 2, dmax: 18 };
        match StereoMatcher::new(64, 32, band, Roi::full(64, 32), params) {
            Err(err) => err.to_string(),
            Ok(_) => panic!("accepted"),
        }
    };
    let too_steep = StereoParams {
        p2: MAX_P2 + 1,
        ..StereoParams::default()
    };
    let err = error_with(too_steep);
    assert!(err.contains("p1/p2: need p1 <= p2 <= 193"), "{err}");
    let too_steep_when_flat = StereoParams {
        flat: Some(FlatPenalties {
            step: 4,
            p1: 50,
            p2: MAX_P2 + 1,
        }),
        ..StereoParams::default()
    };
    let err = error_with(too_steep_when_flat);
    assert!(err.contains("flat p1/p2: need p1 <= p2 <= 193"), "{err}");
    let mut m = StereoMatcher::new(
        64,
        32,
        Band { dmin: 2, dmax: 18 },
        Roi::full(64, 32),
        StereoParams::default(),
    )
    .unwrap();
    let img = vec![0; 64 * 32];
    let err = m
        .compute(&img, &img[1..], &mut vec![0; 64 * 32])
        .unwrap_err();
    assert!(err.to_string().contains("right image"), "{err}");
}

#[test]
fn the_worker_pool_gives_the_same_bits_every_frame() {
    let (w, h) = (120, 60);
    let (left, right) = pair(w, h, |x, _| 10 + x / 30);
    let band = Band { dmin: 4, dmax: 30 };
    let mut m = StereoMatcher::new(w, h, band, Roi::full(w, h), params(3, Paths::Four)).unwrap();
    let mut first = vec![0; w * h];
    m.compute(&left, &right, &mut first).unwrap();
    assert!(first.iter().any(|&d| d != INVALID_DISPARITY));
    for _ in 0..3 {
        let mut again = vec![0; w * h];
        m.compute(&left, &right, &mut again).unwrap();
        assert!(again == first, "a later frame differs from the first");
    }
    // Dropping the matcher stops and joins its worker threads.
    drop(m);
}
