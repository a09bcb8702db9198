//! The failure mode of the twin's protocol: every channel's response still
//! relaxing when the next channel starts, seen by every output.
//!
//! Six channels in a row, with the first six diagonal models of the PHELP
//! paper's Table 2 (time scales `T^(1/alpha)` of 29 to 430 s), each coupled
//! to every other output: neighbours by `0.4 / (25 s^0.7 + 1)`, the others
//! by a slow `0.15 / (60 s^0.9 + 1)` (the plate's common mode). Steps of
//! +50, -50, +100, -100 % held 40 s with rests of 40 s, far shorter than
//! the settling times: when channel `j` starts, every output still carries
//! the tails of channels `0..j` (at output `j` up to a quarter of its own
//! response). The camera's FFCs shift every pixel by random offset steps
//! (0.2 K rms, adding up over the recording). The former fit per segment,
//! from the mean of the 10 s before it, missed channels 2-6 by +96 % to
//! +5e7 % in K and by up to -0.26 in alpha (channel 4 on the bound
//! T = 1e7), channel 1 by +4 % in K (the offsets). Claim: the joint model recovers every diagonal
//! channel with K and T within 3 % and alpha within 0.03 (measured: within
//! 1.1 % and 0.003), and `channels: All` the neighbour couplings within 3 %
//! (measured: 2.1 % and 0.005).

#![allow(clippy::unwrap_used)]

mod common;

use common::{Path_, protocol, write_recording_with};
use plate_calib::{ChannelSelection, IdentifyOptions, format_table, identify_recording};

/// K (deg C per % duty), T, alpha of channels 1-6 of Table 2.
const DIAG: [(f64, f64, f64); 6] = [
    (1.30, 12.36, 0.5),
    (1.61, 20.13, 0.75),
    (0.79, 17.89, 0.86),
    (1.83, 20.82, 0.5),
    (1.45, 21.51, 0.65),
    (0.67, 35.43, 0.85),
];
const NEIGHBOUR: (f64, f64, f64) = (0.4, 25.0, 0.7);
const FAR: (f64, f64, f64) = (0.15, 60.0, 0.9);

fn plant() -> Vec<Path_> {
    let mut out = Vec::new();
    for input in 0..6usize {
        for output in 0..6 {
            let (k, t, alpha) = match input.abs_diff(output) {
                0 => DIAG[input],
                1 => NEIGHBOUR,
                _ => FAR,
            };
            out.push(Path_ { input, output, k, t, alpha });
        }
    }
    out
}

fn check(name: &str, found: &plate_calib::ChannelModel, (k, t, alpha): (f64, f64, f64)) -> (f64, f64, f64) {
    let (ek, et, ea) = (found.model.k / k - 1.0, found.model.t / t - 1.0, found.model.alpha - alpha);
    eprintln!(
        "{name}: K {:+.2} %, T {:+.2} %, alpha {:+.4}, FIT {:.2} %",
        100.0 * ek,
        100.0 * et,
        ea,
        found.fit_percent
    );
    assert!(found.converged && !found.at_bound, "{name}: {found:?}");
    assert!(ek.abs() < 0.03 && et.abs() < 0.03 && ea.abs() < 0.03, "{name}: {found:?}");
    (ek.abs(), et.abs(), ea.abs())
}

#[test]
fn every_channel_is_recovered_under_the_tails_of_the_earlier_ones() {
    let (rows, end) = protocol(&[0, 1, 2, 3, 4, 5], |_| 40.0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tails.h5");
    write_recording_with(&path, &plant(), &rows, end, false, 0.2);

    // The failure mode is there: at the start of each later segment the
    // output is far from rest and still moving.
    let tails = plant();
    for j in 1..6 {
        let start = 20.37 + 320.0 * j as f64;
        let tail = |t: f64| -> f64 {
            tails
                .iter()
                .filter(|p| p.output == j)
                .map(|p| {
                    let ml = plate_calib::special::MittagLeffler::new(p.alpha);
                    rows.iter()
                        .filter(|r| r.1 == p.input && r.0 < start)
                        .scan(0.0, |prev, r| {
                            let u = f64::from(r.2) / 40.0;
                            let du = u - *prev;
                            *prev = u;
                            Some(p.k * du * ml.step_response(p.t, t - r.0))
                        })
                        .sum::<f64>()
                })
                .sum()
        };
        let (at_start, later) = (tail(start), tail(start + 320.0));
        let own = DIAG[j].0 * 50.0 * 0.5;
        eprintln!(
            "channel {}: tail {at_start:.2} -> {later:.2} K over the segment, own step {own:.1} K",
            j + 1
        );
        assert!((at_start - later).abs() > 0.05 * own, "channel {j}: tail {at_start} -> {later}");
    }

    let start = std::time::Instant::now();
    let report = identify_recording(&path, &IdentifyOptions::default()).unwrap();
    eprintln!("{}", format_table(&report));
    eprintln!("{end:.0} s recorded; identify (diag) {:.1?}", start.elapsed());
    assert_eq!(report.channels.len(), 6);
    let mut worst = (0f64, 0f64, 0f64);
    for c in &report.channels {
        assert_eq!(c.input, c.output);
        let e = check(&format!("G_{0},{0}", c.input + 1), c, DIAG[c.input]);
        worst = (worst.0.max(e.0), worst.1.max(e.1), worst.2.max(e.2));
    }
    eprintln!("worst: K {:.2} %, T {:.2} %, alpha {:.4}", 100.0 * worst.0, 100.0 * worst.1, worst.2);

    let start = std::time::Instant::now();
    let all = IdentifyOptions { channels: ChannelSelection::All, ..IdentifyOptions::default() };
    let report = identify_recording(&path, &all).unwrap();
    eprintln!("identify (all) {:.1?}", start.elapsed());
    let get = |i: usize, o: usize| report.channels.iter().find(|c| c.input == i && c.output == o).unwrap();
    for i in 0..6 {
        check(&format!("G_{0},{0} (all)", i + 1), get(i, i), DIAG[i]);
        for o in [i.wrapping_sub(1), i + 1].into_iter().filter(|&o| o < 6) {
            check(&format!("G_{},{}", o + 1, i + 1), get(i, o), NEIGHBOUR);
        }
    }
}
