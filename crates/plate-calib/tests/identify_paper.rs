//! Acceptance: the 16 diagonal models of the PHELP paper's Table 2 are
//! recovered from a recording of the identification protocol.
//!
//! The generator (`common`) is independent of the fitter: the plate's
//! response is the exact one, by superposition of the Mittag-Leffler step
//! response `K [1 - E_alpha(-(t - t_k)^alpha / T)]` at every command change
//! (the commands are piecewise constant), whereas the fitter simulates with
//! Grünwald-Letnikov. Protocol: channel after channel, steps of +50 %,
//! -50 %, +100 %, -100 % duty, each held `clamp(5 T, 40 s, 100 s)` and
//! followed by a rest as long (9858 s in all); camera at 8.7 frames/s with
//! Gaussian noise of 0.05 K, quantized to 0.01 K, an FFC (0.5 s of frozen,
//! flagged frames) every 180 s. Claim: K and T within 3 %, alpha within
//! 0.03 on every channel (measured: within 0.9 % and 0.005).

#![allow(clippy::unwrap_used)]

mod common;

use common::{Path_, protocol, write_recording};
use plate_calib::{IdentifyOptions, format_table, identify_recording};

/// Table 2 of the PHELP paper (docs/design.md): K (deg C per % duty), T, alpha.
const PAPER_K: [f64; 16] =
    [1.30, 1.61, 0.79, 1.83, 1.45, 0.67, 0.26, 0.72, 1.11, 1.41, 0.92, 0.61, 0.94, 0.69, 0.30, 0.73];
const PAPER_T: [f64; 16] = [
    12.36, 20.13, 17.89, 20.82, 21.51, 35.43, 9.10, 11.60, 23.12, 18.38, 28.27, 16.58, 8.41, 15.62, 7.57,
    5.34,
];
const PAPER_ALPHA: [f64; 16] =
    [0.5, 0.75, 0.86, 0.5, 0.65, 0.85, 0.65, 0.65, 0.61, 0.5, 1.0, 0.9, 0.65, 0.5, 0.5, 0.9];

#[test]
fn paper_table_2_is_recovered_from_a_stepped_recording() {
    let start = std::time::Instant::now();
    let channels: Vec<usize> = (0..16).collect();
    let (rows, end) = protocol(&channels, |ch| (5.0 * PAPER_T[ch]).clamp(40.0, 100.0));
    let plant: Vec<Path_> = (0..16)
        .map(|i| Path_ { input: i, output: i, k: PAPER_K[i], t: PAPER_T[i], alpha: PAPER_ALPHA[i] })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ident.h5");
    write_recording(&path, &plant, &rows, end, false);
    let written = start.elapsed();

    let report = identify_recording(&path, &IdentifyOptions::default()).unwrap();
    let identified = start.elapsed() - written;
    eprintln!("{}", format_table(&report));
    eprintln!("{end:.0} s recorded; generate and write {written:.1?}, identify {identified:.1?}");

    assert_eq!(report.channels.len(), 16);
    assert!(report.not_excited.is_empty());
    let (mut worst_k, mut worst_t, mut worst_a) = (0f64, 0f64, 0f64);
    for c in &report.channels {
        let i = c.input;
        assert_eq!(c.output, i);
        let ek = c.model.k / PAPER_K[i] - 1.0;
        let et = c.model.t / PAPER_T[i] - 1.0;
        let ea = c.model.alpha - PAPER_ALPHA[i];
        eprintln!(
            "channel {:2}: K {:+.2} %, T {:+.2} %, alpha {:+.4}, FIT {:.2} %, converged {}",
            i + 1,
            100.0 * ek,
            100.0 * et,
            ea,
            c.fit_percent,
            c.converged
        );
        worst_k = worst_k.max(ek.abs());
        worst_t = worst_t.max(et.abs());
        worst_a = worst_a.max(ea.abs());
        assert!(c.converged, "channel {} did not converge", i + 1);
        assert!(ek.abs() < 0.03 && et.abs() < 0.03 && ea.abs() < 0.03, "channel {}: {c:?}", i + 1);
        assert_eq!(c.model.l, 0.0);
    }
    eprintln!("worst: K {:.2} %, T {:.2} %, alpha {:.4}", 100.0 * worst_k, 100.0 * worst_t, worst_a);

    // The JSON keys the CLI documents.
    let json = serde_json::to_value(&report).unwrap();
    let first = &json["channels"][0];
    for key in ["input", "output", "K", "T", "alpha", "L", "fit_percent", "converged"] {
        assert!(first.get(key).is_some(), "missing key {key} in {first}");
    }
}
