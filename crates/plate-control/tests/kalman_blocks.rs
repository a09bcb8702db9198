//! The filter fed by the camera's plate pixels in blocks
//! (`design.filter_block_px`): the blocks tile the pixels wholly on the
//! plate; on known data it converges and finds a hidden input disturbance
//! sooner than the filter on the 16 points with the same noise and drift;
//! an FFC's offset step, a dropout and an image of the wrong size do not
//! reach the field estimate; a file on blocks is refused by a scenario
//! with another camera.

mod common;

use common::{Noise, scenario, true_plant};
use plate_control::blocks::BlockOutputs;
use plate_control::{ControlError, ControllerFile, DesignOptions, Estimator, TruePlant, design};
use plate_model::{ControllerKind, KELVIN_OFFSET, N_PATCHES, frame_flags};

fn file(block_px: Option<usize>) -> ControllerFile {
    let opts = DesignOptions { filter_block_px: block_px, ..DesignOptions::default() };
    design(&scenario(), ControllerKind::Lqi, &opts).expect("designs")
}

fn estimator(f: &ControllerFile) -> Estimator {
    f.estimator("kalman.gain", &f.kalman.gain).expect("estimator")
}

/// A camera image of `truth` as the blocks see it: every block's pixels at
/// its true mean plus pixel noise, `offset_k` added, the rest at 20 deg C.
fn image(b: &BlockOutputs, truth: &TruePlant, offset_k: f64, noise: &mut Noise, sigma_k: f64) -> Vec<u16> {
    let pb = &b.blocks;
    let counts = |c: f64| ((c + KELVIN_OFFSET) * 100.0).round() as u16;
    let mut img = vec![counts(20.0); pb.width * pb.height];
    let values = b.values_c(truth.modes());
    for (k, &[c0, r0, w, h]) in pb.rects.iter().enumerate() {
        let v = values[k] + offset_k;
        for r in r0..r0 + h {
            for c in c0..c0 + w {
                img[r * pb.width + c] = counts(v + sigma_k * noise.next());
            }
        }
    }
    img
}

fn max_err(a: &[f64; N_PATCHES], b: &[f64; N_PATCHES]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn the_blocks_tile_the_plate_pixels_and_refuse_what_cannot_be_tiled() {
    let f = file(Some(8));
    let b = f.filter_blocks(f.plant.rates_per_s.len()).expect("valid").expect("blocks");
    let pb = &b.blocks;
    assert!(pb.rects.len() >= 16, "{} blocks", pb.rects.len());
    let mut seen = vec![0u8; pb.width * pb.height];
    for &[c0, r0, w, h] in &pb.rects {
        assert!(w >= 8 && h >= 8 && w < 16 && h < 16, "block {w} x {h}");
        for r in r0..r0 + h {
            for c in c0..c0 + w {
                seen[r * pb.width + c] += 1;
            }
        }
    }
    assert!(seen.iter().all(|&n| n <= 1), "blocks overlap");
    // At rest the blocks read near the rest points' temperatures (same plate).
    let (lo, hi) = f.plant.y_rest_c.iter().fold((f64::MAX, f64::MIN), |(l, h), &v| (l.min(v), h.max(v)));
    assert!(b.rest_c.iter().all(|&v| v > lo - 0.5 && v < hi + 0.5), "{:?} vs {lo}..{hi}", b.rest_c);
    let key = |e: ControlError| match e {
        ControlError::Design { key, .. } => key,
        e => panic!("{e}"),
    };
    let zero = DesignOptions { filter_block_px: Some(0), ..DesignOptions::default() };
    assert_eq!(
        key(design(&scenario(), ControllerKind::Lqi, &zero).expect_err("refused")),
        "design.filter_block_px"
    );
    let huge = DesignOptions { filter_block_px: Some(500), ..DesignOptions::default() };
    assert_eq!(
        key(design(&scenario(), ControllerKind::Lqi, &huge).expect_err("refused")),
        "design.filter_block_px"
    );
    let mut blind = scenario();
    blind.camera.enabled = false;
    let err = design(
        &blind,
        ControllerKind::Lqi,
        &DesignOptions { filter_block_px: Some(8), ..Default::default() },
    );
    assert_eq!(key(err.expect_err("refused")), "design.filter_block_px");
    // A file on blocks in a scenario whose camera is another size.
    let mut other = scenario();
    other.camera.width = 160;
    other.camera.height = 120;
    match f.check_against(&other, true) {
        Err(ControlError::File { key, .. }) => assert_eq!(key, "kalman.blocks"),
        r => panic!("{r:?}"),
    }
}

#[test]
fn the_block_filter_converges_and_finds_a_hidden_disturbance_sooner_than_the_points() {
    let fb = file(Some(8));
    let fp = file(None);
    let blocks = fb.filter_blocks(fb.plant.rates_per_s.len()).expect("valid").expect("blocks");
    let mut truth = true_plant(&fb, 1.0);
    let (mut eb, mut ep) = (estimator(&fb), estimator(&fp));
    assert!(eb.reads_image() && !ep.reads_image());
    let mut noise = Noise(7);
    // Known inputs plus a hidden 0.2 W extra on patch 5.
    let mut dist = [0.0; N_PATCHES];
    dist[5] = 0.2;
    let mut at_2000 = (0.0, 0.0);
    for k in 0..12_000 {
        let u: [f64; N_PATCHES] = std::array::from_fn(|p| if (k / 800 + p) % 2 == 0 { 0.5 } else { -0.3 });
        let y = truth.points_c();
        let img = image(&blocks, &truth, 0.0, &mut noise, 0.05);
        assert!(eb.correct_frame(&y.map(Some), Some(&img), 0));
        ep.correct(&y.map(|v| Some(v + 0.05 * noise.next())), 0);
        if k > 8_000 {
            assert!(max_err(&eb.points_c(), &y) < 0.03, "step {k}: {:?} vs {y:?}", eb.points_c());
        }
        if k == 2000 {
            at_2000 = ((eb.disturbance_w()[5] - 0.2).abs(), (ep.disturbance_w()[5] - 0.2).abs());
        }
        eb.predict(&u);
        ep.predict(&u);
        truth.step(&std::array::from_fn(|p| u[p] + dist[p]));
    }
    let d = eb.disturbance_w();
    assert!((d[5] - 0.2).abs() < 0.03, "disturbance estimate {d:?}");
    assert!(d.iter().enumerate().all(|(p, v)| p == 5 || v.abs() < 0.03), "{d:?}");
    assert!(
        at_2000.0 < 0.5 * at_2000.1,
        "after 2000 frames: blocks off by {} W, points by {} W",
        at_2000.0,
        at_2000.1
    );
    assert_eq!(eb.images_unusable(), 0);
}

#[test]
fn an_ffc_step_a_dropout_and_a_wrong_image_do_not_reach_the_block_filters_estimate() {
    let f = file(Some(8));
    let blocks = f.filter_blocks(f.plant.rates_per_s.len()).expect("valid").expect("blocks");
    let mut truth = true_plant(&f, 1.0);
    let mut est = estimator(&f);
    let mut noise = Noise(11);
    let u = [0.6; N_PATCHES];
    let (mut offset, mut frozen) = (0.0, None::<Vec<u16>>);
    let mut worst_after = 0.0f64;
    for k in 0..9_000 {
        let y = truth.points_c();
        let live = image(&blocks, &truth, offset, &mut noise, 0.05);
        let (img, points, flags) = match k {
            // FFC: five frozen frames repeating the last image, then a 0.4 K step.
            6000..=6004 => (frozen.get_or_insert(live).clone(), Some(()), frame_flags::FFC_IN_PROGRESS),
            6005 => {
                offset = 0.4;
                (image(&blocks, &truth, offset, &mut noise, 0.05), Some(()), frame_flags::FFC_FINISHED)
            }
            // A dropout of 3 s.
            7000..=7025 => (live, None, 0),
            // An image of another size: not used, counted.
            7500 => (live[..100].to_vec(), Some(()), 0),
            _ => (live, Some(()), 0),
        };
        let meas = match points {
            Some(()) => y.map(|v| Some(v + offset)),
            None => [None; N_PATCHES],
        };
        let used = est.correct_frame(&meas, points.map(|_| &img[..]), flags);
        assert_eq!(used, !matches!(k, 6000..=6004 | 7000..=7025 | 7500), "frame {k}");
        if k >= 5000 {
            worst_after = worst_after.max(max_err(&est.points_c(), &y));
        }
        est.predict(&u);
        truth.step(&u);
    }
    assert!((est.offset_k() - 0.4).abs() < 0.02, "offset taken out: {}", est.offset_k());
    assert!(worst_after < 0.05, "largest point error after 5000 frames: {worst_after}");
    assert_eq!(est.images_unusable(), 1);
}

/// The block filter keeps the measured points' mean residual from its
/// estimate (what the MPC takes out of its targets): a point that reads
/// 0.02 K above what the blocks imply (a pixel the model's field shape
/// gets wrong) shows there, the others near 0, through an FFC's 0.4 K
/// step and a dropout; a filter on the points keeps none.
#[test]
fn the_block_filter_keeps_the_points_residual_through_an_ffc() {
    let f = file(Some(8));
    let blocks = f.filter_blocks(f.plant.rates_per_s.len()).expect("valid").expect("blocks");
    let mut truth = true_plant(&f, 1.0);
    let (mut est, mut points_filter) = (estimator(&f), estimator(&file(None)));
    est.set_point_bias_time_s(60.0);
    points_filter.set_point_bias_time_s(60.0);
    let mut noise = Noise(13);
    let u = [0.6; N_PATCHES];
    let mut offset = 0.0;
    for k in 0..8_000 {
        let flags = match k {
            3000 => {
                offset = 0.4;
                frame_flags::FFC_FINISHED
            }
            _ => 0,
        };
        let img = image(&blocks, &truth, offset, &mut noise, 0.05);
        let mut y = truth.points_c().map(|v| v + offset + 0.05 * noise.next());
        y[3] += 0.02;
        let dropout = (5000..5030).contains(&k);
        let meas = if dropout { [None; N_PATCHES] } else { y.map(Some) };
        est.correct_frame(&meas, (!dropout).then_some(&img[..]), flags);
        points_filter.correct(&meas, flags);
        est.predict(&u);
        points_filter.predict(&u);
        truth.step(&u);
    }
    let b = est.point_bias_k();
    assert!((b[3] - 0.02).abs() < 0.005, "point 3's residual {} K, 0.02 K put in", b[3]);
    assert!(b.iter().enumerate().all(|(p, v)| p == 3 || v.abs() < 0.005), "{b:?}");
    assert_eq!(points_filter.point_bias_k(), [0.0; N_PATCHES]);
}
