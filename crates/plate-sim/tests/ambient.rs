//! A drifting `[ambient]` drives the plate's loss, the camera's background
//! and the recording's `/ambient`, checked against closed forms.

use plate_model::{AmbientDrift, Method, Scenario};
use plate_sim::Simulation;
use plate_test_kit::Collect;
use std::f64::consts::TAU;

/// plate16 with every module off: the plate only exchanges heat with the
/// air (h = 15 W/(m^2 K), no sink conductance), so its mean obeys
/// tau dT/dt = T_air(t) - T, tau = rho c d / h, whatever the grid.
fn still_plate(drift: AmbientDrift) -> Scenario {
    let mut s = plate_test_kit::scenario("plate16.toml");
    s.inputs.clear();
    s.grid.nx = 16;
    s.grid.ny = 16;
    s.camera.noise_std_k = 0.0;
    s.run.duration_s = 1800.0;
    s.run.field_times_s = vec![300.0, 900.0, 1800.0];
    s.ambient = drift;
    s
}

const RAMP_K_PER_H: f64 = 2.0;
const AMP_K: f64 = 0.8;
const PERIOD_S: f64 = 700.0;

/// The closed-form plate mean for air = 25 + ramp + sine, from 25 deg C.
fn mean_closed_form_c(t: f64) -> f64 {
    let tau = 2700.0 * 896.0 * 0.003 / 15.0;
    let r = RAMP_K_PER_H / 3600.0;
    let ramp = r * (t - tau * (1.0 - (-t / tau).exp()));
    let w = TAU / PERIOD_S;
    let d = 1.0 + (w * tau).powi(2);
    let sine = AMP_K / d * ((w * t).sin() - w * tau * (w * t).cos()) + AMP_K * w * tau / d * (-t / tau).exp();
    25.0 + ramp + sine
}

#[test]
fn the_plate_mean_follows_a_drifting_air_as_the_closed_form_says() {
    let drift = AmbientDrift {
        ramp_k_per_h: RAMP_K_PER_H,
        sine_amplitude_k: AMP_K,
        sine_period_s: PERIOD_S,
        record_interval_s: 60.0,
        ..Default::default()
    };
    for method in [Method::CrankNicolson, Method::Bdf2, Method::Reduced] {
        let mut s = still_plate(drift);
        s.solver.method = method;
        let mut sim = Simulation::new(&s, None).expect("valid");
        let mut rec = Collect::default();
        sim.run(&mut rec).expect("runs");
        for (t, f) in &rec.fields {
            let mean = f.iter().sum::<f64>() / f.len() as f64;
            let want = mean_closed_form_c(*t);
            // The drift moves the mean by ~1 K: a constant air would miss by that.
            assert!((mean - want).abs() < 2e-3, "{method:?}: mean {mean} at {t} s, closed form {want}");
        }
        // One sample a minute, t = 0 included, each the air at its time.
        assert_eq!(rec.ambient.len(), 31, "{method:?}");
        for &(t, v) in &rec.ambient {
            let want = 25.0 + drift.deterministic_offset_k(t);
            assert!((v - want).abs() < 1e-12, "{method:?}: /ambient {v} at {t} s, want {want}");
        }
        assert!((rec.ambient[30].0 - 1800.0).abs() < 0.2, "last sample at {}", rec.ambient[30].0);
        // The camera's off-plate corner pixel reads the air of its frame.
        let frame = rec.frames.last().expect("frames");
        let corner_c = frame.pixels[0] as f64 / 100.0 - plate_model::KELVIN_OFFSET;
        let air_c = 25.0 + drift.deterministic_offset_k(frame.time_s);
        assert!((corner_c - air_c).abs() < 0.011, "{method:?}: corner {corner_c}, air {air_c}");
    }
}

/// Without a camera nothing else makes events: the air must still be
/// followed step by step, not sampled once per field interval.
#[test]
fn the_reduced_model_follows_the_air_without_a_camera() {
    let drift = AmbientDrift {
        ramp_k_per_h: RAMP_K_PER_H,
        sine_amplitude_k: AMP_K,
        sine_period_s: PERIOD_S,
        ..Default::default()
    };
    let mut s = still_plate(drift);
    s.camera.enabled = false;
    s.solver.method = Method::Reduced;
    s.solver.dt_s = 1.0;
    let mut rec = Collect::default();
    Simulation::new(&s, None).expect("valid").run(&mut rec).expect("runs");
    for (t, f) in &rec.fields {
        let mean = f.iter().sum::<f64>() / f.len() as f64;
        let want = mean_closed_form_c(*t);
        assert!((mean - want).abs() < 2e-3, "mean {mean} at {t} s, closed form {want}");
    }
}

#[test]
fn without_drift_nothing_changes_and_nothing_is_recorded() {
    let mut s = still_plate(AmbientDrift::default());
    s.solver.method = Method::CrankNicolson;
    let mut rec = Collect::default();
    Simulation::new(&s, None).expect("valid").run(&mut rec).expect("runs");
    assert!(rec.ambient.is_empty());
    for (t, f) in &rec.fields {
        assert!(f.iter().all(|&v| (v - 25.0).abs() < 1e-9), "the plate moved at {t} s");
    }
}

#[test]
fn a_bad_drift_is_refused_naming_the_key() {
    let s = still_plate(AmbientDrift { sine_period_s: -5.0, ..Default::default() });
    let Err(e) = Simulation::new(&s, None) else { panic!("a negative period was accepted") };
    let msg = e.to_string();
    assert!(msg.contains("ambient.sine_period_s") && msg.contains("-5"), "{msg}");
}
