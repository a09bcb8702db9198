//! The MPC on plate16-like plants: closed-loop stable on the nominal plant
//! and with module gains x0.8 / x1.2, commands within the limits and the
//! rate limit, every frame's QP solved (status checked), a hard band that
//! cannot be met reported as a clear error (the soft band stays feasible
//! on the same data), and the file's validation.

mod common;

use common::{scenario, step_to, true_plant};
use plate_control::{
    ControlError, ControllerFile, DesignOptions, MpcError, MpcOptions, design, design_mpc, mpc_from_file,
};
use plate_model::{Controller, ControllerKind, N_PATCHES, PerPatch};

const DT_S: f64 = 1.0 / 8.7;

/// A short horizon (6 blocks of 27 frames, 20 s) keeps the tests quick;
/// benches/ times the default 30-block design.
fn opts() -> DesignOptions {
    DesignOptions { horizon: 6, ..DesignOptions::default() }
}

fn mpc_opts() -> MpcOptions {
    MpcOptions { block_frames: 27, ..MpcOptions::default() }
}

#[test]
fn mpc_tracks_a_step_within_the_limits_and_rate_on_the_nominal_and_perturbed_plants() {
    let s = scenario();
    let mpc = MpcOptions { rate_limit_counts_per_s: Some(2000.0), ..mpc_opts() };
    let file = design_mpc(&s, &opts(), &mpc).expect("designs");
    let frames = (200.0 / DT_S) as usize;
    for gain_scale in [1.0, 0.8, 1.2] {
        let mut ctl = mpc_from_file(&file, step_to(6.0), 100.0).expect("controller");
        let mut truth = true_plant(&file, gain_scale);
        let (mut peak, mut worst_rate, mut prev) = (0.0f64, 0.0f64, [0.0; N_PATCHES]);
        for k in 0..frames {
            let counts = ctl.update(k as f64 * DT_S, &truth.points_c().map(Some), 0, 25.0);
            peak = counts.iter().fold(peak, |m, c| m.max(c.abs()));
            worst_rate = (0..N_PATCHES).fold(worst_rate, |m, p| m.max((counts[p] - prev[p]).abs()));
            prev = counts;
            truth.step(&ctl.applied_w());
        }
        let st = ctl.stats();
        assert_eq!((st.solves, st.failures), (frames, 0), "gain x{gain_scale}: {:?}", st.last_error);
        assert!(peak <= 4000.0 + 1e-6, "gain x{gain_scale}: a command of {peak} counts");
        // 2000 counts/s at 8.7 Hz: at most 230 counts per frame.
        assert!(worst_rate <= 2000.0 * DT_S + 1e-6, "gain x{gain_scale}: a move of {worst_rate} counts");
        assert!(peak > 3000.0, "gain x{gain_scale}: the rise never used the power ({peak} counts)");
        let y = truth.points_c();
        let err = y.iter().map(|v| (v - 31.0).abs()).fold(0.0, f64::max);
        assert!(err < 0.05, "gain x{gain_scale}: points {y:?}, target 31");
    }
}

/// A plate with patch 0 1 K above the rest, as the points show it.
fn hot_corner(k: usize) -> [Option<f64>; N_PATCHES] {
    let warm = 1.0 - (-(k as f64) * DT_S / 5.0).exp();
    std::array::from_fn(|p| Some(25.0 + if p == 0 { warm } else { 0.0 }))
}

#[test]
fn a_hard_band_that_cannot_be_met_is_a_clear_error_and_a_soft_one_stays_feasible() {
    let s = scenario();
    let hard = MpcOptions { band_k: Some(0.01), band_hard: true, ..mpc_opts() };
    let file = design_mpc(&s, &opts(), &hard).expect("designs");
    let mut ctl = mpc_from_file(&file, step_to(0.0), 100.0).expect("controller");
    let mut first_err = None;
    for k in 0..200 {
        if let Err(e) = ctl.step(k as f64 * DT_S, &hot_corner(k), 0, 25.0) {
            first_err = Some((k, e));
            break;
        }
    }
    let (k, e) = first_err.expect("a 1 K hot corner cannot be held within 0.01 K");
    assert!(k > 0, "the plate at rest is within any band: {e:?}");
    assert!(matches!(e, MpcError::Infeasible { band_k, .. } if band_k == 0.01), "{e:?}");
    let msg = e.to_string();
    assert!(msg.contains("hard band") && msg.contains("0.01 K") && msg.contains("mpc.band_k"), "{msg}");
    // Behind the Controller trait the frame falls back, within the limits, and says so.
    let counts = ctl.update((k + 1) as f64 * DT_S, &hot_corner(k + 1), 0, 25.0);
    assert!(counts.iter().all(|c| c.is_finite() && c.abs() <= 4000.0), "{counts:?}");
    assert_eq!(ctl.stats().failures, 1);
    assert!(matches!(ctl.stats().last_error, Some(MpcError::Infeasible { .. })));

    let soft = MpcOptions { band_hard: false, ..hard };
    let file = design_mpc(&s, &opts(), &soft).expect("designs");
    let mut ctl = mpc_from_file(&file, step_to(0.0), 100.0).expect("controller");
    for k in 0..100 {
        ctl.step(k as f64 * DT_S, &hot_corner(k), 0, 25.0).expect("a soft band is always feasible");
    }
}

fn key_of(e: ControlError) -> String {
    match e {
        ControlError::Design { key, .. } | ControlError::File { key, .. } => key,
        other => panic!("not a keyed error: {other}"),
    }
}

#[test]
fn mpc_files_round_trip_and_bad_options_or_another_grid_are_errors_naming_the_key() {
    let s = scenario();
    let file = design(&s, ControllerKind::Mpc, &opts()).expect("designs with the default options");
    assert_eq!(file.kind, ControllerKind::Mpc);
    let text = file.to_toml().expect("toml");
    assert_eq!(ControllerFile::parse(&text).expect("parses"), file);

    let zero = DesignOptions { horizon: 0, ..opts() };
    assert_eq!(key_of(design_mpc(&s, &zero, &MpcOptions::default()).expect_err("refused")), "design.horizon");
    for (bad, key) in [
        (MpcOptions { block_frames: 0, ..MpcOptions::default() }, "mpc.options.block_frames"),
        (MpcOptions { band_k: Some(-0.1), ..MpcOptions::default() }, "mpc.options.band_k"),
        (
            MpcOptions { rate_limit_counts_per_s: Some(f64::NAN), ..MpcOptions::default() },
            "mpc.options.rate_limit_counts_per_s",
        ),
        (MpcOptions { r_rate_per_w2: -1.0, ..MpcOptions::default() }, "mpc.options.r_rate_per_w2"),
    ] {
        assert_eq!(key_of(design_mpc(&s, &opts(), &bad).expect_err("refused")), key);
    }
    // The same checks on a file's text, and a file without its [mpc] section.
    let zero_text = text.replace("horizon = 6", "horizon = 0");
    assert_eq!(key_of(ControllerFile::parse(&zero_text).expect_err("refused")), "design.horizon");
    let mut no_mpc = file.clone();
    no_mpc.mpc = None;
    let e = ControllerFile::parse(&no_mpc.to_toml().expect("toml")).expect_err("refused");
    assert!(e.to_string().contains("[mpc]"), "{e}");

    let mut other_grid = s.clone();
    other_grid.grid.nx = 40;
    assert_eq!(key_of(file.check_against(&other_grid, false).expect_err("refused")), "plant.grid_nx");
}

#[test]
fn a_scenario_runs_its_mpc_through_build_controller() {
    let mut s = scenario();
    let text = design(&s, ControllerKind::Mpc, &opts()).expect("designs").to_toml().expect("toml");
    s.controller = Some(plate_model::PiParams {
        kind: ControllerKind::Mpc,
        file: Some("c.toml".into()),
        file_text: Some(text.clone()),
        allow_other_params: false,
        kp_percent_per_k: PerPatch::All(0.0),
        ki_percent_per_k_s: PerPatch::All(0.0),
        limit_percent: 100.0,
        setpoints: step_to(5.0),
    });
    let mut ctl = plate_control::build_controller(&s).expect("builds").expect("a controller");
    let counts = ctl.update(0.0, &[Some(25.0); N_PATCHES], 0, 25.0);
    assert!(counts.iter().all(|c| *c > 0.0 && *c <= 4000.0), "heats towards +5 K: {counts:?}");
    // An MPC file under kind = "lqi" is refused.
    if let Some(c) = s.controller.as_mut() {
        c.kind = ControllerKind::Lqi;
    }
    let e = plate_control::build_controller(&s).expect_err("refused");
    assert!(e.to_string().contains("\"mpc\""), "{e}");
}
