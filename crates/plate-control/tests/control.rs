//! plate-control on plate16-like plants: the estimator on known data
//! (convergence, an FFC, a dropout), the LQI in closed loop (stable,
//! within the limits, on the nominal plant and on one with other gains),
//! and the controller file's validation.

mod common;

use common::{Noise, scenario, step_to, true_plant};
use plate_control::{
    ControlError, ControllerFile, DesignOptions, Estimator, LqiController, TruePlant, design, lqi_from_file,
};
use plate_model::{Controller, ControllerKind, N_PATCHES, PerPatch, Scenario, Setpoint, frame_flags};

fn lqi_file(s: &Scenario) -> ControllerFile {
    design(s, ControllerKind::Lqi, &DesignOptions::default()).expect("designs")
}

fn estimator(file: &ControllerFile) -> Estimator {
    let r = file.plant.rates_per_s.len();
    let gain = faer::Mat::from_fn(r + N_PATCHES, N_PATCHES, |i, j| file.kalman.gain[i][j]);
    Estimator::new(file.plant().expect("plant"), gain).expect("estimator")
}

fn max_err(a: &[f64; N_PATCHES], b: &[f64; N_PATCHES]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn the_estimator_converges_to_the_true_points_and_finds_an_input_disturbance() {
    let file = lqi_file(&scenario());
    let mut truth = true_plant(&file, 1.0);
    let mut est = estimator(&file);
    let mut noise = Noise(7);
    // Known inputs (a slow square wave on every patch) plus a hidden 0.2 W
    // extra on patch 5 that the filter is never told about.
    let mut dist = [0.0; N_PATCHES];
    dist[5] = 0.2;
    for k in 0..20_000 {
        let u: [f64; N_PATCHES] = std::array::from_fn(|p| if (k / 800 + p) % 2 == 0 { 0.5 } else { -0.3 });
        let y = truth.points_c();
        let meas = y.map(|v| Some(v + 0.05 * noise.next()));
        est.correct(&meas, 0);
        if k > 15_000 {
            assert!(max_err(&est.points_c(), &y) < 0.05, "step {k}: {:?} vs {:?}", est.points_c(), y);
        }
        est.predict(&u);
        truth.step(&std::array::from_fn(|p| u[p] + dist[p]));
    }
    let d = est.disturbance_w();
    assert!((d[5] - 0.2).abs() < 0.05, "disturbance estimate {d:?}");
    assert!(d.iter().enumerate().all(|(p, v)| p == 5 || v.abs() < 0.05), "{d:?}");
}

#[test]
fn an_ffc_offset_step_and_a_dropout_do_not_reach_the_field_estimate() {
    let file = lqi_file(&scenario());
    let mut truth = true_plant(&file, 1.0);
    let mut est = estimator(&file);
    let mut noise = Noise(11);
    let u = [0.6; N_PATCHES];
    let (mut offset, mut frozen) = (0.0, None);
    let mut worst_after = 0.0f64;
    for k in 0..12_000 {
        let y = truth.points_c();
        let (meas, flags) = match k {
            // FFC: five frozen frames repeating the last image, then a 0.4 K step.
            6000..=6004 => {
                let f = *frozen.get_or_insert(y.map(|v| v + offset));
                (f.map(Some), frame_flags::FFC_IN_PROGRESS)
            }
            6005 => {
                offset = 0.4;
                (y.map(|v| Some(v + offset + 0.05 * noise.next())), frame_flags::FFC_FINISHED)
            }
            // A dropout of 3 s.
            8000..=8025 => ([None; N_PATCHES], 0),
            _ => (y.map(|v| Some(v + offset + 0.05 * noise.next())), 0),
        };
        est.correct(&meas, flags);
        if k >= 5000 {
            worst_after = worst_after.max(max_err(&est.points_c(), &y));
        }
        est.predict(&u);
        truth.step(&u);
    }
    assert!((est.offset_k() - 0.4).abs() < 0.05, "offset taken out: {}", est.offset_k());
    // Without the FFC handling the estimate would follow the step (0.4 K);
    // with it, it stays within the noise through the FFC and the dropout.
    assert!(worst_after < 0.08, "largest point error after 5000 frames: {worst_after}");
}

/// Runs the LQI against `truth` for `n` frames; returns the last points and
/// the largest |command| seen, counts.
fn closed_loop(
    ctl: &mut LqiController,
    truth: &mut TruePlant,
    n: usize,
    noise_k: f64,
) -> ([f64; N_PATCHES], f64) {
    let mut noise = Noise(3);
    let dt = 1.0 / 8.7;
    let mut peak = 0.0f64;
    for k in 0..n {
        let y = truth.points_c();
        let meas = y.map(|v| Some(v + noise_k * noise.next()));
        let counts = ctl.update(k as f64 * dt, &meas, 0, 25.0);
        peak = counts.iter().fold(peak, |m, c| m.max(c.abs()));
        truth.step(&ctl.applied_w());
    }
    (truth.points_c(), peak)
}

#[test]
fn lqi_tracks_a_step_within_the_limits_on_the_nominal_and_on_a_perturbed_plant() {
    let s = scenario();
    let file = lqi_file(&s);
    for gain_scale in [1.0, 0.8, 1.2] {
        let mut ctl = lqi_from_file(&file, step_to(8.0), 100.0).expect("controller");
        let mut truth = true_plant(&file, gain_scale);
        let (y, peak) = closed_loop(&mut ctl, &mut truth, 8.7 as usize * 1200, 0.05);
        assert!(peak <= 4000.0 + 1e-9, "gain x{gain_scale}: a command of {peak} counts");
        let target = ctl.setpoints_c(1e9, 25.0)[0].expect("setpoint");
        assert!(max_err(&y, &[target; N_PATCHES]) < 0.05, "gain x{gain_scale}: {y:?} vs {target}");
    }
}

#[test]
fn lqi_respects_a_lower_limit_and_its_integrators_do_not_wind_up() {
    let file = lqi_file(&scenario());
    // 30 % duty cannot reach +13 K: for 600 s the commands sit at the
    // limit; then the setpoint comes back within reach (25.5 deg C).
    let sp = vec![
        Setpoint { t_s: 0.0, value_c: None, offset_k: Some(13.0), channels: None },
        Setpoint { t_s: 600.0, value_c: Some(25.5), offset_k: None, channels: None },
    ];
    let mut ctl = lqi_from_file(&file, sp, 30.0).expect("controller");
    let mut truth = true_plant(&file, 1.0);
    let dt = 1.0 / 8.7;
    let (mut peak, mut at_limit_before, mut first_below) = (0.0f64, 0usize, None);
    for k in 0..(8.7 * 900.0) as usize {
        let t = k as f64 * dt;
        let counts = ctl.update(t, &truth.points_c().map(Some), 0, 25.0);
        peak = counts.iter().fold(peak, |m, c| m.max(c.abs()));
        if (300.0..600.0).contains(&t) && counts.iter().all(|c| (c - 1200.0).abs() < 1e-6) {
            at_limit_before += 1;
        }
        if t >= 600.0 && first_below.is_none() && counts.iter().all(|c| *c < 1200.0 - 1.0) {
            first_below = Some(t - 600.0);
        }
        truth.step(&ctl.applied_w());
    }
    assert!(peak <= 0.3 * 4000.0 + 1e-9, "{peak}");
    assert!(at_limit_before > 2500, "saturated frames in 300..600 s: {at_limit_before}");
    // A wound-up integrator would hold the commands at the limit for long
    // after the target drops; conditional integration lets go at once.
    let released = first_below.expect("the commands leave the limit");
    assert!(released < 1.0, "left the limit {released} s after the setpoint change");
    let y = truth.points_c();
    assert!(max_err(&y, &[25.5; N_PATCHES]) < 0.05, "{y:?}");
}

#[test]
fn the_controller_file_round_trips_through_toml() {
    let file = lqi_file(&scenario());
    let text = file.to_toml().expect("toml");
    let back = ControllerFile::parse(&text).expect("parses");
    assert_eq!(back, file);
}

fn key_of(e: ControlError) -> String {
    match e {
        ControlError::Design { key, .. } | ControlError::File { key, .. } => key,
        other => panic!("not a keyed error: {other}"),
    }
}

#[test]
fn bad_weights_a_zero_horizon_and_a_file_for_another_plant_are_errors_naming_the_key() {
    let s = scenario();
    let bad = DesignOptions { q_uniformity_per_k2: -1.0, ..DesignOptions::default() };
    assert_eq!(
        key_of(design(&s, ControllerKind::Lqi, &bad).expect_err("refused")),
        "design.q_uniformity_per_k2"
    );
    let bad = DesignOptions { r_per_w2: 0.0, ..DesignOptions::default() };
    assert_eq!(key_of(design(&s, ControllerKind::Lqi, &bad).expect_err("refused")), "design.r_per_w2");
    let bad = DesignOptions { r_per_w2: f64::NAN, ..DesignOptions::default() };
    assert_eq!(key_of(design(&s, ControllerKind::Lqi, &bad).expect_err("refused")), "design.r_per_w2");
    let zero = DesignOptions { horizon: 0, ..DesignOptions::default() };
    assert_eq!(key_of(design(&s, ControllerKind::Mpc, &zero).expect_err("refused")), "design.horizon");

    let file = lqi_file(&s);
    let mut other_grid = s.clone();
    other_grid.grid.nx = 40;
    let e = file.check_against(&other_grid, false).expect_err("refused");
    assert!(e.to_string().contains("20 x 20") && e.to_string().contains("40 x 20"), "{e}");
    assert_eq!(key_of(e), "plant.grid_nx");
    // The controller sees the plate through the camera only: another grid
    // (a finer truth) is allowed as other parameters are.
    file.check_against(&other_grid, true).expect("another grid allowed for a robustness study");
    let mut other_params = s.clone();
    other_params.losses.loss_w_per_m2_k = 12.0;
    assert_eq!(key_of(file.check_against(&other_params, false).expect_err("refused")), "plant.params_digest");
    file.check_against(&other_params, true).expect("allowed for a robustness study");
    let mut other_rate = s.clone();
    other_rate.camera.frame_rate_hz = 9.0;
    assert_eq!(key_of(file.check_against(&other_rate, true).expect_err("refused")), "plant.dt_s");

    // A damaged matrix in the file.
    let mut damaged = file.clone();
    damaged.lqi.k_x.pop();
    assert_eq!(key_of(lqi_from_file(&damaged, step_to(1.0), 100.0).expect_err("refused")), "lqi.k_x");
    let text = file.to_toml().expect("toml").replace("q_points_per_k2 = 1.0", "q_points_per_k2 = -2.0");
    assert_eq!(key_of(ControllerFile::parse(&text).expect_err("refused")), "design.q_points_per_k2");
}

#[test]
fn a_file_for_another_camera_mapping_is_refused_even_for_a_robustness_study() {
    let s = scenario();
    let file = lqi_file(&s);
    // Rig 3's camera (shared/samples): the plate 56 x 52 px from (12.5, 55.5).
    let mut rig3_camera = s.clone();
    rig3_camera.camera.plate_corners_px = [[12.5, 55.5], [68.5, 3.5]];
    let e = file.check_against(&rig3_camera, true).expect_err("refused");
    assert!(
        e.to_string().contains("(14, 58) .. (66, 6) px") && e.to_string().contains("(12.5, 55.5)"),
        "{e}"
    );
    assert_eq!(key_of(e), "plant.camera_plate_corners_px");
    // A quarter pixel is within the tolerance, and the points' pixels stay.
    let mut nudged = s.clone();
    nudged.camera.plate_corners_px = [[14.25, 58.0], [66.25, 6.0]];
    file.check_against(&nudged, false).expect("a quarter pixel is the same mapping");
    // The corners kept, one point moved to the next pixel.
    let mut moved = s.clone();
    let mut points = moved.camera.mapping().default_points(&moved.plate).to_vec();
    points[5][0] += 1.0;
    moved.camera.points_px = Some(points);
    let e = file.check_against(&moved, true).expect_err("refused");
    assert_eq!(key_of(e), "plant.camera_point_pixels[5]");
    // A design through that camera runs on it.
    lqi_file(&rig3_camera).check_against(&rig3_camera, false).expect("its own camera");
    // A file written before the mapping was kept reads as the default mapping.
    let text = file.to_toml().expect("toml");
    let old: String = text
        .lines()
        .filter(|l| !l.starts_with("camera_plate_corners_px") && !l.starts_with("camera_point_pixels"))
        .collect::<Vec<_>>()
        .join("\n");
    assert_ne!(old, text, "the fields were written");
    let back = ControllerFile::parse(&old).expect("an older file parses");
    assert_eq!(back.plant.camera_plate_corners_px, file.plant.camera_plate_corners_px);
    assert_eq!(back.plant.camera_point_pixels, file.plant.camera_point_pixels);
}

#[test]
fn a_scenario_runs_its_lqi_through_build_controller_and_refuses_a_mismatched_file() {
    let mut s = scenario();
    let text = lqi_file(&s).to_toml().expect("toml");
    s.controller = Some(plate_model::PiParams {
        kind: ControllerKind::Lqi,
        file: Some("c.toml".into()),
        file_text: Some(text),
        allow_other_params: false,
        kp_percent_per_k: PerPatch::All(0.0),
        ki_percent_per_k_s: PerPatch::All(0.0),
        limit_percent: 100.0,
        setpoints: step_to(5.0),
    });
    assert!(plate_control::build_controller(&s).expect("builds").is_some());
    s.grid.nx = 30;
    let e = plate_control::build_controller(&s).expect_err("refused");
    assert!(e.to_string().contains("plant.grid_nx"), "{e}");
}
