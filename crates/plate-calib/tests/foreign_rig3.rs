//! Calibration of a rig the twin did not simulate: shared/samples/
//! foreign-rig3-calibration.h5 (an independent simulator: 120 x 120 cells,
//! TR-BDF2, a lumped sink that warms with the modules' Joule heat, cooling
//! gains below heating; true parameters in foreign-rig3.json). CI has a
//! copy of shared/ beside the clone.

#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use plate_calib::calibrate::{CalibrateOptions, Estimate, FitParam, calibrate};
use plate_model::N_PATCHES;

fn samples() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/samples")
}

fn truth() -> serde_json::Value {
    let p = samples().join("foreign-rig3.json");
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn num(v: &serde_json::Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("foreign-rig3.json: `{key}` is not a number"))
}

fn list(v: &serde_json::Value, key: &str) -> Vec<f64> {
    v[key]
        .as_array()
        .unwrap_or_else(|| panic!("foreign-rig3.json: `{key}` is not a list"))
        .iter()
        .map(|x| x.as_f64().unwrap_or(f64::NAN))
        .collect()
}

fn err_pct(e: &Estimate, truth: f64) -> f64 {
    100.0 * (e.value.unwrap_or(f64::NAN) / truth - 1.0)
}

fn covers(e: &Estimate, truth: f64) -> bool {
    e.ci95.is_some_and(|[lo, hi]| lo <= truth && truth <= hi)
}

/// The acceptance run: `--window 0..900 --validate 900..1200 --fit
/// conductivity,gain,gain_cooling,sink_conductance,loss,sink_dynamics,joule`.
/// With the true model's structure (a lumped sink with Joule heat, cooling
/// gains apart) the fit must reach the camera's noise (0.05 K, the
/// recording's `/camera` noise_std_k) within 2 %, k and every gain within
/// 2 % of the truth, every interval cover the truth unless the report
/// names the parameter poorly determined, and the validation FIT % of
/// every point lie within 1 point of the true model's (the JSON's
/// `validate_900_1200`).
#[test]
fn a_warming_sink_with_joule_heat_is_calibrated_on_a_foreign_rig() {
    let path = samples().join("foreign-rig3-calibration.h5");
    assert!(path.exists(), "the acceptance recording is missing at {}", path.display());
    let t = truth();
    let tp = &t["parameters"];
    let fit =
        FitParam::parse_list("conductivity,gain,gain_cooling,sink_conductance,loss,sink_dynamics,joule")
            .unwrap();
    let o = CalibrateOptions {
        fit,
        window_s: Some([0.0, 900.0]),
        validate_s: Some([900.0, 1200.0]),
        ..CalibrateOptions::default()
    };
    let r = calibrate(&path, &o).unwrap();
    let p = &r.parameters;
    for w in &r.warnings {
        eprintln!("warning: {w}");
    }
    eprintln!(
        "wall {:.1} s, {} iterations ({:?}); RMSE {:.5} K; poorly determined {:?}",
        r.wall_s, r.iterations, r.stop_reason, r.fit.rmse_k, r.poorly_determined
    );
    assert!(r.converged, "stopped: {:?}", r.stop_reason);

    // (name, estimate, truth) of every fitted value with a known truth.
    let mut rows: Vec<(String, &Estimate, f64)> = vec![
        ("conductivity_w_per_m_k".into(), &p.conductivity_w_per_m_k, num(tp, "k")),
        ("loss_w_per_m2_k".into(), &p.loss_w_per_m2_k, num(tp, "h")),
        (
            "sink_capacity_j_per_k".into(),
            p.sink_capacity_j_per_k.as_ref().unwrap(),
            num(tp, "sink_capacity_j_k"),
        ),
        (
            "sink_conductance_to_ambient_w_per_k".into(),
            p.sink_conductance_to_ambient_w_per_k.as_ref().unwrap(),
            num(tp, "sink_conductance_w_k"),
        ),
        (
            "joule_w_at_full_duty".into(),
            p.joule_w_at_full_duty.as_ref().unwrap(),
            list(tp, "joule_w_full")[0],
        ),
    ];
    let (heat, cool, g) = (list(tp, "G_heat"), list(tp, "G_cool"), list(tp, "g"));
    let cooling = p.gain_cooling_w.as_ref().unwrap();
    for i in 0..N_PATCHES {
        rows.push((format!("gain_w[{i}]"), &p.gain_w[i], heat[i]));
        rows.push((format!("gain_cooling_w[{i}]"), &cooling[i], cool[i]));
        rows.push((format!("sink_conductance_w_per_m2_k[{i}]"), &p.sink_conductance_w_per_m2_k[i], g[i]));
    }
    for (name, e, tr) in &rows {
        eprintln!(
            "{name:>38}: {:>10.4} (truth {tr:>8.4}, {:+6.2} %), 95 % {:?}{}",
            e.value.unwrap_or(f64::NAN),
            err_pct(e, *tr),
            e.ci95,
            if covers(e, *tr) { "" } else { "  NOT COVERED" }
        );
    }
    for (name, e, tr) in &rows {
        if name.starts_with("conductivity") || name.starts_with("gain") {
            assert!(err_pct(e, *tr).abs() < 2.0, "{name} = {:?}, truth {tr}", e.value);
        }
        let named = r.poorly_determined.iter().any(|n| n == name);
        assert!(
            covers(e, *tr) || named,
            "{name}: interval {:?} misses the truth {tr} and is not named",
            e.ci95
        );
    }
    // The camera's noise: 0.05 K (quantization to 0.01 K adds 0.3 %).
    let noise_k = 0.05;
    assert!(
        (r.fit.rmse_k / noise_k - 1.0).abs() < 0.02,
        "fit RMSE {} K against {noise_k} K of noise",
        r.fit.rmse_k
    );
    let ceiling = list(&t["calibration"]["true_model_fit_percent"], "validate_900_1200");
    let val = r.validation.as_ref().unwrap();
    for i in 0..N_PATCHES {
        eprintln!("point {i:2}: validation FIT {:.2} % (true model {:.2} %)", val.fit_percent[i], ceiling[i]);
        assert!(
            val.fit_percent[i] > ceiling[i] - 1.0,
            "point {i}: {} against {}",
            val.fit_percent[i],
            ceiling[i]
        );
    }
    // The parameter file carries the fitted Joule heat.
    let j = p.joule_w_at_full_duty.as_ref().unwrap().value.unwrap();
    assert_eq!(r.params_file.rig.patches.joule_w_at_full_duty.get(0), j);
}
