//! Identification of off-diagonal pairs (`channels: All`), in other units,
//! and the exclusion of frames flagged "FFC in progress".

#![allow(clippy::unwrap_used)]

mod common;

use common::{Path_, protocol, write_recording};
use plate_calib::{ChannelSelection, IdentifyOptions, InputUnit, ModelKind, WattGains, identify_recording};

/// Channels 1 and 6 (0-based 0 and 5) with their Table 2 models, and a
/// coupling from input 0 to output 1.
fn plant() -> Vec<Path_> {
    vec![
        Path_ { input: 0, output: 0, k: 1.30, t: 12.36, alpha: 0.5 },
        Path_ { input: 5, output: 5, k: 0.67, t: 35.43, alpha: 0.85 },
        Path_ { input: 0, output: 1, k: 0.40, t: 25.0, alpha: 0.7 },
    ]
}

fn close(found: f64, want: f64, rel: f64) -> bool {
    (found / want - 1.0).abs() < rel
}

#[test]
fn all_pairs_find_the_coupling_and_ignore_frozen_ffc_frames() {
    let (rows, end) = protocol(&[0, 5], |ch| if ch == 0 { 62.0 } else { 100.0 });
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cross.h5");
    // FFC frames read 0 deg C here: used, they would wreck the fit.
    write_recording(&path, &plant(), &rows, end, true);

    let opts = IdentifyOptions { channels: ChannelSelection::All, ..IdentifyOptions::default() };
    let report = identify_recording(&path, &opts).unwrap();
    assert_eq!(report.channels.len(), 32);
    assert_eq!(report.not_excited, (0..16).filter(|&i| i != 0 && i != 5).collect::<Vec<_>>());
    let get = |i: usize, j: usize| report.channels.iter().find(|c| c.input == i && c.output == j).unwrap();
    for p in plant() {
        let c = get(p.input, p.output);
        assert!(c.converged, "{c:?}");
        assert!(
            close(c.model.k, p.k, 0.03)
                && close(c.model.t, p.t, 0.03)
                && (c.model.alpha - p.alpha).abs() < 0.03,
            "{p:?}: {c:?}"
        );
        assert!(c.fit_percent > 95.0, "{c:?}");
    }
    // An output that does not respond: its "model" explains nothing.
    // Outputs that do not respond: the "models" explain nothing, and are
    // flagged when they run onto a bound.
    for c in
        report.channels.iter().filter(|c| !plant().iter().any(|p| p.input == c.input && p.output == c.output))
    {
        assert!(c.fit_percent < 5.0, "{c:?}");
    }
    assert!(report.channels.iter().filter(|c| c.at_bound).count() > 20);
    for p in plant() {
        assert!(!get(p.input, p.output).at_bound);
    }
    let table = plate_calib::format_table(&report);
    // Off-diagonal pairs are listed as G_(output, input), numbered from 1.
    assert!(
        table.lines().any(|l| l.starts_with("| G_2,1 | 0.39") || l.starts_with("| G_2,1 | 0.40")),
        "{table}"
    );
}

#[test]
fn gain_scales_with_the_input_unit_and_fopdt_runs() {
    let (rows, end) = protocol(&[0], |_| 62.0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("units.h5");
    write_recording(&path, &plant()[..1], &rows, end, false);

    let counts = IdentifyOptions { input_unit: InputUnit::Counts, ..IdentifyOptions::default() };
    let c = identify_recording(&path, &counts).unwrap().channels[0].clone();
    assert!(close(c.model.k, 1.30 / 40.0, 0.03), "{c:?}");
    // 2 W heating, 1 W cooling at full duty: u = +-2 W or -1 W etc.; the
    // plant is linear in duty, so with unequal gains the fit is worse, but
    // with equal gains of 4 W, K is K_percent * 100 / 4.
    let gains = WattGains { heating_w: [4.0; 16], cooling_w: [4.0; 16] };
    let watts = IdentifyOptions { input_unit: InputUnit::Watts(gains), ..IdentifyOptions::default() };
    let report = identify_recording(&path, &watts).unwrap();
    assert_eq!(report.input_unit, "W");
    assert!(close(report.channels[0].model.k, 1.30 * 100.0 / 4.0, 0.03), "{:?}", report.channels[0]);

    let fopdt = IdentifyOptions { model: ModelKind::Fopdt, ..IdentifyOptions::default() };
    let c = identify_recording(&path, &fopdt).unwrap().channels[0].clone();
    assert_eq!(c.model.alpha, 1.0);
    assert!(c.model.l >= 0.0 && c.model.t > 0.0 && c.fit_percent < 99.0, "{c:?}");
}
