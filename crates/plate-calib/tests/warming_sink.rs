//! The staged fit of a warming sink (`CalibrateOptions::staged_sink_fit`):
//! on a recording of a rig whose lumped sink warms with the modules' Joule
//! heat, the iteration from the nominal start ends in a poor local minimum,
//! and the staged fit (plate first, a scan of the sink's time constant and
//! conductance, joint fits from the best points) reaches the true model's
//! fit.

#![allow(clippy::unwrap_used)]

mod common;

use std::path::Path;

use common::calibration::{uniform_draws, validation_gap};
use plate_calib::calibrate::{
    CalibrateOptions, CalibrationReport, Evaluation, FitParam, calibrate, evaluate,
};
use plate_io::recording::rfc3339_utc;
use plate_model::{N_PATCHES, PerPatch, RigParams, Sink};

/// A rig drawn as validation/calibration/study.py's `--dynamic --joule`
/// draws them (k 120..200, h 5..20, gains 0.5..1.5 W, g_p 100..400, cooling
/// 0.7..0.9 of heating, G_sa 1..3 W/K, tau 100..300 s, Joule 0.3..1 W) from
/// `seed` (a xorshift).
fn drawn(seed: u64) -> RigParams {
    let mut u = uniform_draws(seed);
    let mut rig = RigParams::default();
    rig.material.conductivity_w_per_m_k = u(120.0, 200.0);
    rig.losses.loss_w_per_m2_k = u(5.0, 20.0);
    let gains: Vec<f64> = (0..N_PATCHES).map(|_| u(0.5, 1.5)).collect();
    rig.patches.gain_cooling_w = Some(PerPatch::Each(gains.iter().map(|g| g * u(0.7, 0.9)).collect()));
    rig.patches.gain_w = PerPatch::Each(gains);
    rig.patches.sink_conductance_w_per_m2_k =
        PerPatch::Each((0..N_PATCHES).map(|_| u(100.0, 400.0)).collect());
    let g = u(1.0, 3.0);
    rig.sink = Sink::Lumped {
        capacity_j_per_k: g * u(100.0, 300.0),
        conductance_to_ambient_w_per_k: g,
        initial_c: None,
    };
    rig.patches.joule_w_at_full_duty = PerPatch::All(u(0.3, 1.0));
    rig
}

/// `rig` on an `n` x `n` grid, integrated exactly, driven by a +/-4000 PRBS
/// of 3 s bits on every channel, 0.05 K noise, FFC every 180 s.
fn record(rig: &RigParams, n: usize, duration_s: f64, seed: u64, path: &Path) {
    let s = plate_test_kit::prbs_scenario("warming-sink", rig, n, duration_s, seed, 4000.0, 0.0);
    let created = rfc3339_utc(std::time::SystemTime::now());
    plate_test_kit::record_frames(&s, path, "warming-sink test", &created);
}

fn options() -> CalibrateOptions {
    let mut fit = FitParam::defaults();
    fit.extend([FitParam::GainCooling, FitParam::SinkDynamics, FitParam::Joule]);
    CalibrateOptions {
        fit,
        grid: [20, 20],
        pixels_all: true,
        frame_stride: 2,
        window_s: Some([0.0, 600.0]),
        validate_s: Some([600.0, 800.0]),
        grid_error: false,
        ..CalibrateOptions::default()
    }
}

fn summary(what: &str, r: &CalibrationReport, ceiling: &Evaluation, t: &RigParams) -> String {
    let p = &r.parameters;
    let k = p.conductivity_w_per_m_k.value.unwrap_or(f64::NAN);
    let c = p.sink_capacity_j_per_k.as_ref().and_then(|e| e.value).unwrap_or(f64::NAN);
    let g = p.sink_conductance_to_ambient_w_per_k.as_ref().and_then(|e| e.value).unwrap_or(f64::NAN);
    let Sink::Lumped { capacity_j_per_k: ct, conductance_to_ambient_w_per_k: gt, .. } = t.sink else {
        unreachable!()
    };
    format!(
        "{what}: {:?} after {} it, rmse {:.5} K (ceiling {:.5}), validation gap {:+.3}, k {k:.2} ({:.2}), C {c:.1} ({ct:.1}), G {g:.3} ({gt:.3})",
        r.stop_reason,
        r.iterations,
        r.fit.rmse_k,
        ceiling.fit.rmse_k,
        validation_gap(r, ceiling),
        t.material.conductivity_w_per_m_k
    )
}

/// The acceptance of the staged fit's path on a warming sink with Joule
/// heat: from the base's values the calibration reaches the true model's
/// fit (RMSE within 0.5 %, validation FIT % of every point within 0.2
/// point), with k within 3 % and the gains within 5 % (a 20 x 20 fit of a
/// 40 x 40 truth biases them by 2-3 %: tests/calibrate.rs), and the report lists the starts with the chosen one marked.
/// Before the derivatives carried the fitted Joule heat, the same
/// recording ended `no_decrease` after 1 iteration: at 0.0873 K from the
/// base's values alone, 0.0769 K through the staged fit, against the
/// ceiling's 0.0520 K.
#[test]
fn a_warming_sink_with_joule_heat_reaches_the_true_models_fit() {
    let dir = tempfile::tempdir().unwrap();
    let t = drawn(1);
    let path = dir.path().join("warm.h5");
    record(&t, 40, 800.0, 1, &path);
    let o = options();
    let ceiling = evaluate(&path, &t, &o).unwrap();
    let r = calibrate(&path, &o).unwrap();
    eprintln!("{}", summary("staged", &r, &ceiling, &t));
    for s in &r.starts {
        eprintln!("    {s:?}");
    }
    assert!(r.converged, "stopped: {:?}", r.stop_reason);
    assert!(
        r.fit.rmse_k < 1.005 * ceiling.fit.rmse_k,
        "RMSE {} against {}",
        r.fit.rmse_k,
        ceiling.fit.rmse_k
    );
    let gap = validation_gap(&r, &ceiling);
    assert!(gap > -0.2, "validation FIT % {gap:+.3} points from the ceiling");
    let p = &r.parameters;
    let err = |v: Option<f64>, truth: f64| 100.0 * (v.unwrap() / truth - 1.0);
    let k = err(p.conductivity_w_per_m_k.value, t.material.conductivity_w_per_m_k);
    eprintln!("k {k:+.2} %");
    assert!(k.abs() < 3.0, "k {k:+.2} %");
    let cooling = p.gain_cooling_w.as_ref().unwrap();
    let cool_t = t.patches.gain_cooling_w.as_ref().unwrap();
    for i in 0..N_PATCHES {
        let g = err(p.gain_w[i].value, t.patches.gain_w.get(i));
        let c = err(cooling[i].value, cool_t.get(i));
        eprintln!("gain {i}: {g:+.2} %, cooling {c:+.2} %");
        assert!(g.abs() < 5.0 && c.abs() < 5.0, "gain {i}: {g:+.2} %, cooling {c:+.2} %");
    }
    // The staged fit's starts: the base's values and the scan's best.
    assert_eq!(r.starts.len(), 4, "{:?}", r.starts);
    assert_eq!(r.starts.iter().filter(|s| s.chosen).count(), 1);
    assert_eq!(r.starts[0].label, "nominal start");
    // Without the sink node there are no starts to report.
    let plain = calibrate(&path, &CalibrateOptions { fit: FitParam::defaults(), ..o }).unwrap();
    assert!(plain.starts.is_empty());
}
