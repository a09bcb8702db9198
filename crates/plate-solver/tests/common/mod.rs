//! Shared problems for the integration tests: the plate16 case and helpers.
#![allow(dead_code)]

use plate_model::{Grid, Losses, Patches, PerPatch, RigParams, Sink};
use plate_solver::{Functional, N_INPUTS, Operator};

/// The plate16 problem: default 100 x 100 x 3 mm aluminium plate, h = 15
/// W/(m^2 K), insulated edges, no plate-sink conductance, ambient = initial
/// = 25 deg C; patches 0-7 pump +0.5 W, 8-15 -0.3 W.
pub fn plate16_rig() -> RigParams {
    RigParams {
        losses: Losses { loss_w_per_m2_k: 15.0, edge_loss_w_per_m2_k: 0.0, ambient_c: 25.0 },
        sink: Sink::Constant { temperature_c: 25.0 },
        patches: Patches { sink_conductance_w_per_m2_k: PerPatch::All(0.0), ..Patches::default() },
        ..RigParams::default()
    }
}

/// The plate16 inputs.
pub fn plate16_inputs() -> [f64; N_INPUTS] {
    let mut w = [0.0; N_INPUTS];
    for (p, wp) in w.iter_mut().enumerate().take(16) {
        *wp = if p < 8 { 0.5 } else { -0.3 };
    }
    w[16] = 25.0;
    w[17] = 25.0;
    w
}

pub fn operator(rig: &RigParams, nx: usize, ny: usize) -> Operator {
    Operator::new(rig, &Grid::new(&rig.plate, nx, ny)).expect("valid rig")
}

/// Bilinear point probes at the 16 patch centres.
pub fn centre_probes(rig: &RigParams, op: &Operator) -> Vec<Functional> {
    rig.patches.centres(&rig.plate).iter().map(|c| op.point_functional(c[0], c[1])).collect()
}

/// The default rig with a lumped sink (for energy balances).
pub fn lumped_rig() -> RigParams {
    RigParams {
        sink: Sink::Lumped {
            capacity_j_per_k: 150.0,
            conductance_to_ambient_w_per_k: 0.8,
            initial_c: Some(27.0),
        },
        losses: Losses { loss_w_per_m2_k: 10.0, edge_loss_w_per_m2_k: 12.0, ambient_c: 25.0 },
        ..RigParams::default()
    }
}

pub fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// Independent cosine-series (Fourier) solution of the continuous plate16
/// problem: rho c d dtheta/dt = k d lap(theta) + q(x, y) - h theta on the
/// square with insulated edges, theta(0) = 0, q = sum_p P_p chi_p / A_p.
/// With phi_mn = cos(m pi x/L) cos(n pi y/L), each coefficient relaxes
/// from 0 to q_mn / (k d pi^2 (m^2 + n^2)/L^2 + h) at the rate
/// (k d pi^2 (m^2 + n^2)/L^2 + h) / (rho c d). Uses only the rig's numbers
/// and the PHELP layout (centres at (2c+1)/8 L, 15 mm squares), not the
/// finite-volume code. Truncated at m, n <= `modes` (the tail is below
/// 1e-5 K for modes >= 400). Returns T (deg C) at each point and time.
pub fn plate16_fourier(points: &[[f64; 2]], times: &[f64], modes: usize) -> Vec<Vec<f64>> {
    use std::f64::consts::PI;
    let (l, d, k, rho, c, h) = (0.1f64, 0.003, 167.0, 2700.0, 896.0, 15.0);
    let size = 0.015;
    let w = plate16_inputs();
    let centres: Vec<f64> = (0..4).map(|i| (2.0 * i as f64 + 1.0) / 8.0 * l).collect();
    // 1-D integrals of cos(m pi x / L) over each patch interval, / norm.
    let integ = |m: usize, x0: f64, x1: f64| -> f64 {
        if m == 0 {
            (x1 - x0) / l
        } else {
            2.0 / (m as f64 * PI) * ((m as f64 * PI * x1 / l).sin() - (m as f64 * PI * x0 / l).sin())
        }
    };
    let mut ix = vec![[0.0; 4]; modes + 1];
    for m in 0..=modes {
        for (a, &xc) in centres.iter().enumerate() {
            ix[m][a] = integ(m, xc - size / 2.0, xc + size / 2.0);
        }
    }
    let area = size * size;
    let mut out = vec![vec![25.0; times.len()]; points.len()];
    let cosx: Vec<Vec<f64>> =
        points.iter().map(|p| (0..=modes).map(|m| (m as f64 * PI * p[0] / l).cos()).collect()).collect();
    let cosy: Vec<Vec<f64>> =
        points.iter().map(|p| (0..=modes).map(|m| (m as f64 * PI * p[1] / l).cos()).collect()).collect();
    for m in 0..=modes {
        for n in 0..=modes {
            // q_mn: sum over patches P_p / A_p * integral of phi_mn / norm.
            let mut q = 0.0;
            for row in 0..4 {
                for col in 0..4 {
                    q += w[4 * row + col] / area * ix[m][col] * ix[n][row];
                }
            }
            let kap = k * d * PI * PI * ((m * m + n * n) as f64) / (l * l) + h;
            let rate = kap / (rho * c * d);
            for (ti, &t) in times.iter().enumerate() {
                let amp = q / kap * (-(-rate * t).exp_m1());
                for (pi_, _) in points.iter().enumerate() {
                    out[pi_][ti] += amp * cosx[pi_][m] * cosy[pi_][n];
                }
            }
        }
    }
    out
}

/// The plate16 closed-form mean: 25 + 1.6/(15 * 0.01) (1 - exp(-15 t / (2700 * 896 * 0.003))).
pub fn plate16_mean(t: f64) -> f64 {
    25.0 + 1.6 / (15.0 * 0.01) * (1.0 - (-15.0 * t / (2700.0 * 896.0 * 0.003)).exp())
}

/// Observed order of convergence from errors at two resolutions h1 > h2.
pub fn order(e1: f64, e2: f64, h1: f64, h2: f64) -> f64 {
    (e1 / e2).ln() / (h1 / h2).ln()
}

/// validation/plate16, written by validation/plate16/reference.py (an
/// independent cosine-series solution in Python, 800 modes per axis).
pub fn validation_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../validation/plate16")
}

/// reference.json's patch-centre temperatures: (times, [time][patch]).
pub fn plate16_reference_centres() -> (Vec<f64>, Vec<Vec<f64>>) {
    let path = validation_dir().join("reference.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let v: serde_json::Value = serde_json::from_str(&text).expect("reference.json is JSON");
    let times: Vec<f64> =
        v["times_s"].as_array().expect("times_s").iter().map(|t| t.as_f64().expect("time")).collect();
    let vals = times
        .iter()
        .map(|t| {
            v["patch_centres_C"][format!("{}", *t as i64)]
                .as_array()
                .expect("patch_centres_C entry")
                .iter()
                .map(|x| x.as_f64().expect("value"))
                .collect()
        })
        .collect();
    (times, vals)
}

/// reference_points.csv: one row per camera frame k (t = k / 8.7 s),
/// the 16 patch-centre temperatures.
pub fn plate16_reference_points() -> Vec<(f64, Vec<f64>)> {
    let path = validation_dir().join("reference_points.csv");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.trim().parse().expect("number")).collect();
            (v[0], v[1..].to_vec())
        })
        .collect()
}

/// reference_field_80x80.csv: cell averages (t, cell index j*80+i, T).
pub fn plate16_reference_field() -> Vec<(f64, usize, f64)> {
    let path = validation_dir().join("reference_field_80x80.csv");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.trim().parse().expect("number")).collect();
            (v[0], v[2] as usize * 80 + v[1] as usize, v[3])
        })
        .collect()
}
