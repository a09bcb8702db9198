//! Calibration against synthetic recordings of `plate_sim`: a truth on a
//! finer grid than the fit (80 x 80 against the default 40 x 40), camera
//! noise, 0.01 K quantization, FFC every 180 s, jittered frame times, a
//! dropout and the default camera (mirrored in y); bad input; the report's
//! shape and the parameter file.
//!
//! The recordings are written without `/params` and `/labels`: calibration
//! must not need them.

#![allow(clippy::unwrap_used)]

mod common;

use std::path::Path;

use common::calibration::{drawn_truth, record, scenario, truth, validation_gap};
use plate_calib::calibrate::{
    CalibError, CalibrateOptions, CalibrationReport, Estimate, EstimateStatus, Evaluation, FitParam,
    calibrate, evaluate, fitted_series,
};
use plate_model::{InputSpec, N_PATCHES, PerPatch, RigParams, Scenario, Sink};

/// The FIT criterion: on every point, in the fit and the
/// validation window, the calibration scores within 1 point of what the
/// true parameters score on the same data (`ceiling`).
fn assert_fit_within_a_point_of_the_ceiling(r: &CalibrationReport, ceiling: &Evaluation) {
    let windows = [
        ("fit", &r.fit, &ceiling.fit),
        ("validation", r.validation.as_ref().unwrap(), ceiling.validation.as_ref().unwrap()),
    ];
    for (window, a, b) in windows {
        for i in 0..N_PATCHES {
            assert!(
                a.fit_percent[i] > b.fit_percent[i] - 1.0,
                "{window} window, point {i}: FIT {} vs {}",
                a.fit_percent[i],
                b.fit_percent[i]
            );
        }
    }
}

/// The truth's per-patch loss g_p A_p + h A / 16, W/K.
fn patch_loss(t: &RigParams, p: usize) -> f64 {
    let a_p = t.patches.size_m[0] * t.patches.size_m[1];
    t.patches.sink_conductance_w_per_m2_k.get(p) * a_p + t.losses.loss_w_per_m2_k * t.plate.area_m2() / 16.0
}

/// Every fitted estimate against the truth: (name, estimate, truth).
fn compare<'a>(r: &'a CalibrationReport, t: &RigParams) -> Vec<(String, &'a Estimate, f64)> {
    let p = &r.parameters;
    let mut out = vec![
        ("k".to_string(), &p.conductivity_w_per_m_k, t.material.conductivity_w_per_m_k),
        ("h".to_string(), &p.loss_w_per_m2_k, t.losses.loss_w_per_m2_k),
    ];
    for i in 0..N_PATCHES {
        out.push((format!("G{i}"), &p.gain_w[i], t.patches.gain_w.get(i)));
        out.push((
            format!("g{i}"),
            &p.sink_conductance_w_per_m2_k[i],
            t.patches.sink_conductance_w_per_m2_k.get(i),
        ));
    }
    out.retain(|e| e.1.status == EstimateStatus::Fitted);
    out
}

fn err_pct(e: &Estimate, truth: f64) -> f64 {
    100.0 * (e.value.unwrap() - truth) / truth
}

fn covers(e: &Estimate, truth: f64) -> bool {
    let [lo, hi] = e.ci95.unwrap();
    lo <= truth && truth <= hi
}

/// Prints the comparison and returns the number of intervals that cover the truth.
fn print_comparison(r: &CalibrationReport, t: &RigParams) -> usize {
    eprintln!(
        "calibrated in {:.2} s: {} iterations, {} evaluations, stop {:?}, s = {:.4} K",
        r.wall_s, r.iterations, r.evaluations, r.stop_reason, r.noise_std_k
    );
    let rows = compare(r, t);
    let mut covered = 0;
    for (name, e, tr) in &rows {
        let ok = covers(e, *tr);
        covered += usize::from(ok);
        let [lo, hi] = e.ci95.unwrap();
        eprintln!(
            "{name:>4} {:10.4} truth {tr:10.4} err {:+7.2} % ci95 [{lo:.4}, {hi:.4}]{}",
            e.value.unwrap(),
            err_pct(e, *tr),
            if ok { "" } else { " (misses)" }
        );
    }
    eprintln!("95 % intervals cover the truth for {covered} of {}", rows.len());
    covered
}

#[test]
fn recovers_a_finer_grid_truth_from_a_20_minute_prbs_recording() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("prbs.h5");
    let t = truth();
    let t0 = std::time::Instant::now();
    record(&scenario(&t, 80, 1200.0, 11), &path, None);
    eprintln!("80 x 80 truth simulated and written in {:.1} s", t0.elapsed().as_secs_f64());

    let opts = CalibrateOptions {
        window_s: Some([0.0, 900.0]),
        validate_s: Some([900.0, 1200.0]),
        ..CalibrateOptions::default()
    };
    let r = calibrate(&path, &opts).unwrap();
    let covered = print_comparison(&r, &t);
    // What the true parameters score on the same data with the same
    // (40 x 40) predictor: the ceiling of FIT %.
    let ceiling = evaluate(&path, &t, &opts).unwrap();
    let val = r.validation.as_ref().unwrap();
    let val_ceiling = ceiling.validation.as_ref().unwrap();
    for i in 0..N_PATCHES {
        eprintln!(
            "point {i:2}: FIT {:.2} % (truth {:.2} %), validation {:.2} % (truth {:.2} %)",
            r.fit.fit_percent[i], ceiling.fit.fit_percent[i], val.fit_percent[i], val_ceiling.fit_percent[i]
        );
    }
    eprintln!(
        "rmse {:.4} K (truth {:.4} K), validation {:.4} K (truth {:.4} K)",
        r.fit.rmse_k, ceiling.fit.rmse_k, val.rmse_k, val_ceiling.rmse_k
    );

    assert!(r.converged, "stopped: {:?}", r.stop_reason);
    assert_eq!(r.ffc_intervals, 5, "FFCs at 180, 360, 540, 720 s split [0, 900] s into 5 intervals");
    let p = &r.parameters;
    let k = &p.conductivity_w_per_m_k;
    assert!(err_pct(k, 152.0).abs() < 2.0, "k = {:?}", k.value);
    for i in 0..N_PATCHES {
        let e = &p.gain_w[i];
        assert!(err_pct(e, t.patches.gain_w.get(i)).abs() < 2.0, "gain_w[{i}] = {:?}", e.value);
        // h and the g_p are strongly anti-correlated with 16 points (see
        // `Derived`); what each patch loses in all is well determined.
        let l = &r.derived.patch_loss_w_per_k[i];
        assert!(err_pct(l, patch_loss(&t, i)).abs() < 10.0, "patch_loss[{i}] = {:?}", l.value);
        let g = &p.sink_conductance_w_per_m2_k[i];
        assert!(
            err_pct(g, t.patches.sink_conductance_w_per_m2_k.get(i)).abs() < 30.0,
            "g[{i}] = {:?}",
            g.value
        );
    }
    let total: f64 = (0..N_PATCHES).map(|i| patch_loss(&t, i)).sum();
    assert!(err_pct(&r.derived.total_loss_w_per_k, total).abs() < 2.0);
    assert_fit_within_a_point_of_the_ceiling(&r, &ceiling);
    let n = compare(&r, &t).len();
    assert!(covered * 10 >= n * 7, "the 95 % intervals cover the truth for {covered} of {n}");
}

#[test]
fn intervals_are_calibrated_when_the_model_is_exact() {
    // Truth and fit on the same grid: no model error, so the 95 % intervals
    // should cover the truth about 95 % of the time.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("matched.h5");
    let t = truth();
    record(&scenario(&t, 40, 1200.0, 5), &path, None);
    let r = calibrate(&path, &CalibrateOptions::default()).unwrap();
    let covered = print_comparison(&r, &t);
    assert!(r.converged, "stopped: {:?}", r.stop_reason);
    let rows = compare(&r, &t);
    assert!(
        covered * 10 >= rows.len() * 8,
        "the 95 % intervals cover the truth for {covered} of {}",
        rows.len()
    );
    for (name, e, tr) in &rows {
        let z = (e.value.unwrap() - tr) / e.std.unwrap();
        assert!(z.abs() < 4.0, "{name}: {} is {z:.1} standard errors from the truth {tr}", e.value.unwrap());
        // With the 16 points alone h and the g_p trade off (see `Derived`): a
        // g_p's 95 % interval is often +-25 % or more, and the z test above
        // is its check (a fixed 10 % held or failed with the noise drawn).
        // Where the fit claims +-10 % it must deliver it.
        if name.starts_with('g') && 1.96 * e.std.unwrap() < 0.10 * tr {
            assert!(err_pct(e, *tr).abs() < 10.0, "{name}: {:?} vs {tr}", e.value);
        }
        if name.starts_with('G') || name == "k" {
            assert!(err_pct(e, *tr).abs() < 1.0, "{name}: {:?} vs {tr}", e.value);
        }
    }
}

/// A short recording for the option and error tests: 20 x 20 truth, 150 s.
fn short(dir: &Path, name: &str, edit: impl FnOnce(&mut Scenario)) -> std::path::PathBuf {
    let mut s = scenario(&truth(), 20, 150.0, 3);
    edit(&mut s);
    let path = dir.join(name);
    record(&s, &path, None);
    path
}

fn quick() -> CalibrateOptions {
    CalibrateOptions { grid: [20, 20], max_iterations: 3, ..CalibrateOptions::default() }
}

#[test]
fn bad_input_gets_an_error_naming_the_file_or_the_option() {
    let dir = tempfile::tempdir().unwrap();
    let path = short(dir.path(), "ok.h5", |_| {});

    let e = FitParam::parse_list("conductivity,gian").unwrap_err();
    assert!(matches!(e, CalibError::UnknownParameter { .. }), "{e}");
    assert!(e.to_string().contains("`gian`") && e.to_string().contains("gain_cooling"), "{e}");

    for (window, validate, option) in
        [(Some([5000.0, 6000.0]), None, "window"), (None, Some([100.0, 50.0]), "validate")]
    {
        let o = CalibrateOptions { window_s: window, validate_s: validate, ..quick() };
        let e = calibrate(&path, &o).unwrap_err();
        assert!(matches!(e, CalibError::WindowOutsideData { .. }), "{e}");
        let msg = e.to_string();
        assert!(msg.contains(&format!("`{option}`")) && msg.contains("ok.h5"), "{msg}");
    }

    let o = CalibrateOptions { grid: [0, 20], ..quick() };
    assert!(matches!(calibrate(&path, &o).unwrap_err(), CalibError::InvalidOption { option: "grid", .. }));

    let quiet = short(dir.path(), "quiet.h5", |s| s.inputs.clear());
    let e = calibrate(&quiet, &quick()).unwrap_err();
    assert!(matches!(e, CalibError::NoCommands { .. }), "{e}");
    assert!(e.to_string().contains("quiet.h5"), "{e}");

    let text = dir.path().join("notes.h5");
    std::fs::write(&text, "not a recording").unwrap();
    let e = calibrate(&text, &quick()).unwrap_err();
    assert!(matches!(e, CalibError::Recording(_)) && e.to_string().contains("notes.h5"), "{e}");
}

#[test]
fn a_channel_never_driven_is_reported_unidentified() {
    let dir = tempfile::tempdir().unwrap();
    let path = short(dir.path(), "no5.h5", |s| {
        if let InputSpec::Prbs { channels, .. } = &mut s.inputs[0] {
            *channels = Some((0..N_PATCHES).filter(|&c| c != 5).collect());
        }
    });
    let r = calibrate(&path, &quick()).unwrap();
    let g5 = &r.parameters.gain_w[5];
    assert_eq!(g5.status, EstimateStatus::Unidentified);
    assert!(g5.value.is_none() && g5.std.is_none());
    assert!(
        r.warnings.iter().any(|w| w.contains("gain_w[5]") && w.contains("unidentified")),
        "{:?}",
        r.warnings
    );
    assert!(r.parameters.gain_w[4].value.is_some());
    // The parameter file keeps the base value (1 W) for it.
    assert_eq!(r.params_file.rig.patches.gain_w.get(5), 1.0);
    assert!(!r.correlation.names.iter().any(|n| n == "gain_w[5]"));
}

#[test]
fn the_report_has_the_documented_json_shape_and_the_parameter_file_runs() {
    let dir = tempfile::tempdir().unwrap();
    let path = short(dir.path(), "shape.h5", |_| {});
    let o = CalibrateOptions {
        fit: FitParam::parse_list("conductivity,gain,gain_cooling,sink_conductance,loss,camera_bias")
            .unwrap(),
        validate_s: Some([100.0, 150.0]),
        window_s: Some([0.0, 100.0]),
        ..quick()
    };
    let r = calibrate(&path, &o).unwrap();
    let j = serde_json::to_value(&r).unwrap();
    let p = &j["parameters"];
    for key in ["conductivity_w_per_m_k", "loss_w_per_m2_k"] {
        assert!(p[key]["value"].is_number() && p[key]["std"].is_number(), "{key}: {}", p[key]);
        assert_eq!(p[key]["ci95"].as_array().unwrap().len(), 2);
    }
    for key in ["gain_w", "sink_conductance_w_per_m2_k", "gain_cooling_w"] {
        assert_eq!(p[key].as_array().unwrap().len(), 16, "{key}");
    }
    // The PRBS of 0..4000 counts never cools: the cooling gains are unidentified.
    assert!(p["gain_cooling_w"][0]["value"].is_null());
    assert!(r.warnings.iter().any(|w| w.contains("gain_cooling_w[0]")), "{:?}", r.warnings);
    // Without /ambient the bias cannot be told from the ambient level.
    assert_eq!(p["camera_bias_k"]["status"], "unidentified");
    assert!(r.warnings.iter().any(|w| w.starts_with("camera_bias")), "{:?}", r.warnings);
    for w in ["fit", "validation"] {
        assert_eq!(j[w]["fit_percent"].as_array().unwrap().len(), 16, "{w}");
        assert!(j[w]["rmse_k"].is_number(), "{w}");
    }
    assert!(j["converged"].is_boolean() && j["iterations"].is_number() && j["wall_s"].is_number());
    assert!(j["stop_reason"].is_string());
    let names = j["correlation"]["names"].as_array().unwrap().len();
    assert_eq!(j["correlation"]["matrix"].as_array().unwrap().len(), names);

    // The parameter file loads, carries the recording's camera mapping, and
    // a scenario that uses it passes `twin run`'s loader.
    let pf_path = dir.path().join("fitted.toml");
    plate_io::write_params(&pf_path, &r.params_file).unwrap();
    let back = plate_io::load_params(&pf_path).unwrap();
    assert_eq!(back.rig, r.params_file.rig);
    let cam = back.camera.unwrap();
    let rec = plate_io::RecordingReader::open(&path).unwrap();
    assert_eq!(cam.plate_corners_px, rec.meta().camera.plate_corners_px);
    assert_eq!(
        back.rig.material.conductivity_w_per_m_k,
        p["conductivity_w_per_m_k"]["value"].as_f64().unwrap()
    );
    let sc = dir.path().join("run.toml");
    std::fs::write(&sc, "params_file = \"fitted.toml\"\n[run]\nduration_s = 10.0\n").unwrap();
    let s = plate_io::load_scenario(&sc, &[]).unwrap();
    assert_eq!(s.patches.gain_w, r.params_file.rig.patches.gain_w);
}

#[test]
fn a_camera_bias_is_fitted_when_the_recording_has_the_ambient() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = scenario(&truth(), 20, 300.0, 9);
    s.camera.bias_k = 0.3;
    // Mirrored in x this time (the default camera is mirrored in y).
    s.camera.plate_corners_px = [[66.0, 6.0], [14.0, 58.0]];
    let path = dir.path().join("bias.h5");
    record(&s, &path, Some(25.0));
    let mut fit = FitParam::defaults();
    fit.push(FitParam::CameraBias);
    let o = CalibrateOptions { fit, grid: [20, 20], ..CalibrateOptions::default() };
    let r = calibrate(&path, &o).unwrap();
    let b = r.parameters.camera_bias_k.as_ref().unwrap();
    let v = b.value.unwrap();
    eprintln!("bias {v:.4} +/- {:.4} K", b.std.unwrap());
    assert!((v - 0.3).abs() < 0.03 && (v - 0.3).abs() < 4.0 * b.std.unwrap(), "bias {v}");
    assert_eq!(r.parameters.ambient_c.value, Some(25.0));
    let k = r.parameters.conductivity_w_per_m_k.value.unwrap();
    assert!((k - 152.0).abs() < 0.01 * 152.0, "k = {k}");
}

#[test]
fn pixels_all_fits_every_plate_pixel_in_blocks() {
    let dir = tempfile::tempdir().unwrap();
    let path = short(dir.path(), "all.h5", |_| {});
    let o = CalibrateOptions { pixels_all: true, pixel_bin: 4, frame_stride: 2, ..quick() };
    let r = calibrate(&path, &o).unwrap();
    // The 52 x 52 pixels of the plate in 13 x 13 blocks, after the 16 points.
    assert_eq!(r.outputs, 16 + 169);
    assert_eq!(r.fit.fit_percent.len(), 16);
    let ceiling = evaluate(&path, &truth(), &o).unwrap();
    assert!((r.fit.rmse_k - ceiling.fit.rmse_k).abs() < 0.002, "{} vs {}", r.fit.rmse_k, ceiling.fit.rmse_k);
}

/// The series behind `twin calibrate --plot`: with the true parameters the
/// points' predictions score what `evaluate` reports, and the residual at
/// every plate pixel is the camera's noise (0.05 K RMS, zero mean); with a
/// conductivity 40 % off the map shows a misfit well above the noise.
#[test]
fn fitted_series_match_evaluate_and_map_the_residual_over_the_plate() {
    let dir = tempfile::tempdir().unwrap();
    let path = short(dir.path(), "series.h5", |_| {});
    let o = CalibrateOptions { validate_s: Some([100.0, 150.0]), window_s: Some([0.0, 100.0]), ..quick() };
    let t = truth();
    let series = fitted_series(&path, &t, &o, 300).unwrap();
    let ev = evaluate(&path, &t, &o).unwrap();
    let fit_pct = |w: &plate_calib::calibrate::WindowSeries, p: usize| {
        let n = w.time_s.len() as f64;
        let mean = w.measured_c.iter().map(|m| m[p]).sum::<f64>() / n;
        let e2: f64 = w.measured_c.iter().zip(&w.predicted_c).map(|(m, y)| (m[p] - y[p]).powi(2)).sum();
        let v2: f64 = w.measured_c.iter().map(|m| (m[p] - mean).powi(2)).sum();
        100.0 * (1.0 - (e2 / v2).sqrt())
    };
    let val = series.validation.as_ref().unwrap();
    assert_eq!(series.fit.time_s.len(), ev.fit.frames);
    assert!(series.fit.time_s.windows(2).all(|w| w[0] <= w[1]) && series.fit.time_s[0] >= 0.0);
    assert!(val.time_s.iter().all(|&t| (100.0..=150.0).contains(&t)));
    for p in 0..N_PATCHES {
        assert!((fit_pct(&series.fit, p) - ev.fit.fit_percent[p]).abs() < 1e-9, "point {p}");
        assert!((fit_pct(val, p) - ev.validation.as_ref().unwrap().fit_percent[p]).abs() < 1e-9);
    }
    let m = &series.residual_map;
    assert_eq!((m.width, m.height, m.rms_k.len()), (80, 60, 4800));
    assert!(m.frames <= 300 && m.frames >= 250, "{} frames", m.frames);
    let on: Vec<usize> = (0..m.rms_k.len()).filter(|&i| m.rms_k[i].is_finite()).collect();
    // The default camera sees the plate as 52 x 52 pixels wholly inside it.
    assert_eq!(on.len(), 52 * 52);
    let mean_rms = on.iter().map(|&i| m.rms_k[i]).sum::<f64>() / on.len() as f64;
    assert!((mean_rms - 0.05).abs() < 0.004, "mean RMS {mean_rms}");
    let worst_mean = on.iter().map(|&i| m.mean_k[i].abs()).fold(0.0, f64::max);
    // 5 standard errors of a mean of ~290 noisy frames, with room for the 20 x 20 fit grid.
    assert!(worst_mean < 5.0 * 0.05 / 250f64.sqrt() + 0.005, "worst mean residual {worst_mean}");

    let mut wrong = t.clone();
    wrong.material.conductivity_w_per_m_k *= 1.4;
    let bad = fitted_series(&path, &wrong, &o, 300).unwrap().residual_map;
    let bad_rms = on.iter().map(|&i| bad.rms_k[i]).sum::<f64>() / on.len() as f64;
    assert!(bad_rms > mean_rms + 0.01, "k 40 % off: mean RMS {bad_rms} vs {mean_rms}");
}

/// A value whose 95 % interval spans more than a factor 2 either way is
/// named in a warning (or in the one of a value at its bound), and only
/// such values: on a 150 s recording with 16
/// points, some of the losses are, k is not.
#[test]
fn poorly_determined_values_are_named_in_warnings() {
    let dir = tempfile::tempdir().unwrap();
    let path = short(dir.path(), "poor.h5", |_| {});
    let r = calibrate(&path, &quick()).unwrap();
    let p = &r.parameters;
    let mut named = vec![("loss_w_per_m2_k".to_string(), &p.loss_w_per_m2_k)];
    named.push(("conductivity_w_per_m_k".to_string(), &p.conductivity_w_per_m_k));
    for (i, e) in p.sink_conductance_w_per_m2_k.iter().enumerate() {
        named.push((format!("sink_conductance_w_per_m2_k[{i}]"), e));
    }
    let mut poor = 0;
    for (name, e) in named {
        let [_, hi] = e.ci95.unwrap();
        let wide = hi / e.value.unwrap() > (1.96f64 * 0.35).exp();
        let warned = r.warnings.iter().any(|w| {
            w.starts_with(&format!("{name} ="))
                && (w.contains("poorly determined") || w.contains("at its bound"))
        });
        assert_eq!(wide, warned, "{name}: interval {:?}, warnings {:?}", e.ci95, r.warnings);
        poor += usize::from(wide);
    }
    assert!(poor > 0, "a 150 s recording determines every loss: {:?}", r.warnings);
    assert!(!r.warnings.iter().any(|w| w.starts_with("conductivity_w_per_m_k")));
}

#[test]
fn every_plate_pixel_separates_h_from_the_sink_conductances() {
    // The fast version of validation/calibration/study.py: two drawn
    // truths on a 60 x 60 grid, 6-minute recordings, fitted on 40 x 40 with
    // every plate pixel. With the 16 points alone h and the g_p lie on a
    // nearly flat valley (tens of per cent); the whole plate pins them.
    let dir = tempfile::tempdir().unwrap();
    let (mut covered, mut total) = (0, 0);
    for seed in [1u64, 2] {
        let t = drawn_truth(seed);
        let path = dir.path().join(format!("drawn{seed}.h5"));
        record(&scenario(&t, 60, 360.0, 20 + seed), &path, None);
        let o = CalibrateOptions {
            pixels_all: true,
            frame_stride: 2,
            window_s: Some([0.0, 270.0]),
            validate_s: Some([270.0, 360.0]),
            ..CalibrateOptions::default()
        };
        let r = calibrate(&path, &o).unwrap();
        covered += print_comparison(&r, &t);
        assert!(r.converged, "stopped: {:?}", r.stop_reason);
        for (name, e, tr) in compare(&r, &t) {
            total += 1;
            let bound = if name == "h" || name.starts_with('g') { 10.0 } else { 2.0 };
            assert!(err_pct(e, tr).abs() < bound, "seed {seed}: {name} = {:?}, truth {tr}", e.value);
            assert!(e.grid_error.is_some(), "{name}: the grid error is estimated by default");
        }
        let ceiling = evaluate(&path, &t, &o).unwrap();
        assert_fit_within_a_point_of_the_ceiling(&r, &ceiling);
    }
    assert!(covered * 10 >= total * 9, "the 95 % intervals cover the truth for {covered} of {total}");
}

#[test]
fn a_lumped_sink_and_unequal_cooling_gains_are_fitted() {
    // The truth has a sink node (tau = 120 s) and cooling gains 80 % of the
    // heating ones; a +/-4000 PRBS drives both. Without `sink_dynamics`
    // and `gain_cooling` the validation FIT % falls far below what the
    // truth scores; with them it is back within a point.
    let dir = tempfile::tempdir().unwrap();
    let mut t = truth();
    t.patches.gain_cooling_w =
        Some(PerPatch::Each((0..N_PATCHES).map(|p| 0.8 * t.patches.gain_w.get(p)).collect()));
    t.sink = Sink::Lumped { capacity_j_per_k: 240.0, conductance_to_ambient_w_per_k: 2.0, initial_c: None };
    let mut s = scenario(&t, 40, 600.0, 31);
    if let InputSpec::Prbs { amplitude_counts, offset_counts, .. } = &mut s.inputs[0] {
        *amplitude_counts = 4000.0;
        *offset_counts = 0.0;
    }
    let path = dir.path().join("lumped.h5");
    record(&s, &path, None);
    let base = CalibrateOptions {
        grid: [20, 20],
        frame_stride: 2,
        window_s: Some([0.0, 450.0]),
        validate_s: Some([450.0, 600.0]),
        ..CalibrateOptions::default()
    };
    let ceiling = evaluate(&path, &t, &base).unwrap();
    let plain = calibrate(&path, &base).unwrap();
    let mut fit = FitParam::defaults();
    fit.extend([FitParam::GainCooling, FitParam::SinkDynamics]);
    let full = calibrate(&path, &CalibrateOptions { fit, ..base.clone() }).unwrap();
    let gap = |r: &CalibrationReport| validation_gap(r, &ceiling);
    eprintln!(
        "validation FIT % - ceiling: {:.2} without, {:.3} with the sink node and cooling gains",
        gap(&plain),
        gap(&full)
    );
    assert!(gap(&plain) < -3.0, "the plain model should miss the sink dynamics: {}", gap(&plain));
    assert!(gap(&full) > -1.0, "{}", gap(&full));
    assert!(full.converged, "stopped: {:?}", full.stop_reason);
    let p = &full.parameters;
    let c = p.sink_capacity_j_per_k.as_ref().unwrap();
    let g = p.sink_conductance_to_ambient_w_per_k.as_ref().unwrap();
    // Not asserted: this short, coarse recording does not determine the
    // sink's capacity and conductance one by one (measured: with the 16
    // points C 74 J/K and G 0.45 W/K, with every pixel 150 and 1.0, each
    // with the FIT % at the ceiling); the 20-minute study measures them
    // (validation/calibration/results-dynamic.md).
    eprintln!("sink {:?} J/K, {:?} W/K (truth 240, 2)", c.value, g.value);
    assert!(c.ci95.is_some() && g.ci95.is_some());
    for i in 0..N_PATCHES {
        let gc = &p.gain_cooling_w.as_ref().unwrap()[i];
        let want = 0.8 * t.patches.gain_w.get(i);
        // 5 %: a 20 x 20 fit of a 40 x 40 truth biases the gains by 2-3 %
        // (the study's 40 x 40 fit of 80 x 80 truths: within 0.3 %).
        assert!(err_pct(gc, want).abs() < 5.0, "gain_cooling_w[{i}] = {:?}, truth {want}", gc.value);
    }
    // The parameter file carries the fitted sink node.
    assert!(matches!(full.params_file.rig.sink, Sink::Lumped { .. }));
    assert!(plain.parameters.sink_capacity_j_per_k.is_none());
}

/// The coverage study: 20 recordings of the 80 x 80 truth (different noise,
/// FFC steps and PRBS), each calibrated on 40 x 40. Run with
/// `cargo test --release -p plate-calib --test calibrate -- --ignored --nocapture`.
#[test]
#[ignore = "about 5 minutes: a study, not a check"]
fn coverage_study_over_20_recordings() {
    let dir = tempfile::tempdir().unwrap();
    let t = truth();
    let mut stats: std::collections::BTreeMap<&str, (usize, usize, f64)> = Default::default();
    let mut wall = Vec::new();
    for seed in 0..20u64 {
        let path = dir.path().join(format!("cov{seed}.h5"));
        record(&scenario(&t, 80, 1200.0, 1000 + seed), &path, None);
        let r = calibrate(&path, &CalibrateOptions::default()).unwrap();
        wall.push(r.wall_s);
        for (name, e, tr) in compare(&r, &t) {
            let kind = match name.chars().next() {
                Some('G') => "gain",
                Some('g') => "sink_conductance",
                _ if name == "k" => "conductivity",
                _ => "loss",
            };
            let s = stats.entry(kind).or_default();
            s.0 += usize::from(covers(e, tr));
            s.1 += 1;
            s.2 = s.2.max(err_pct(e, tr).abs());
        }
        for (i, l) in r.derived.patch_loss_w_per_k.iter().enumerate() {
            let s = stats.entry("patch_loss").or_default();
            s.0 += usize::from(covers(l, patch_loss(&t, i)));
            s.1 += 1;
            s.2 = s.2.max(err_pct(l, patch_loss(&t, i)).abs());
        }
        std::fs::remove_file(&path).unwrap();
    }
    for (kind, (c, n, e)) in &stats {
        eprintln!(
            "{kind:>16}: 95 % intervals cover {c}/{n} ({:.0} %), largest error {e:.2} %",
            100.0 * *c as f64 / *n as f64
        );
    }
    wall.sort_by(f64::total_cmp);
    eprintln!("wall time per calibration: median {:.1} s, max {:.1} s", wall[10], wall[19]);
}

/// A raised `cancel` flag stops a calibration with `Cancelled`: before it
/// starts, and from another thread in the middle of a full-size fit (which
/// takes seconds: it would return a report if nothing looked at the flag).
#[test]
fn a_raised_cancel_flag_stops_the_calibration() {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    let dir = tempfile::tempdir().unwrap();
    let path = short(dir.path(), "cancel.h5", |_| {});
    let flag = Arc::new(AtomicBool::new(true));
    let o = CalibrateOptions { cancel: Some(flag.clone()), ..quick() };
    assert!(matches!(calibrate(&path, &o), Err(CalibError::Cancelled)));

    flag.store(false, Ordering::Relaxed);
    let o = CalibrateOptions { cancel: Some(flag.clone()), ..CalibrateOptions::default() };
    let raiser = {
        let flag = flag.clone();
        std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(150));
            flag.store(true, Ordering::Relaxed);
        })
    };
    let r = calibrate(&path, &o);
    raiser.join().unwrap();
    assert!(matches!(r, Err(CalibError::Cancelled)), "{:?}", r.map(|r| r.fit.frames));
}
