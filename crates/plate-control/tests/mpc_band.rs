//! A band on max - min over the first prediction steps only, on the cells
//! the plant itself picks (`band_cell_set = "extremes"`), holds in closed
//! loop: a step from rest to +6 K, where every module wants full power at
//! once and the spread peaks, keeps the plate's max - min over ALL cells
//! within the band (the truth is the file's own modal model, so what the
//! band cells see is what the plate does) where the MPC without the band
//! exceeds it; every frame's QP is solved and the rise still ends on the
//! setpoint.

mod common;

use common::{scenario, step_to, true_plant};
use plate_control::{
    BandCellSet, DesignOptions, DiscretePlant, MpcOptions, PlantOptions, design_mpc, mpc_from_file,
};
use plate_model::Controller;

const DT_S: f64 = 1.0 / 8.7;

/// Peak max - min over all cells, the points' worst error at the end, and
/// (solves, failures) of a 120 s closed loop.
fn closed_loop(mpc: &MpcOptions) -> (f64, f64, (usize, usize)) {
    let s = scenario();
    let opts = DesignOptions { horizon: 6, ..DesignOptions::default() };
    let file = design_mpc(&s, &opts, mpc).expect("designs");
    let all: Vec<usize> = (0..s.grid.nx * s.grid.ny).collect();
    let (_, cells) =
        DiscretePlant::from_scenario_with_cells(&s, &PlantOptions { n_modes: opts.n_modes }, &all)
            .expect("cell rows");
    let mut ctl = mpc_from_file(&file, step_to(6.0), 100.0).expect("controller");
    let mut truth = true_plant(&file, 1.0);
    assert_eq!(cells.rows.ncols(), truth.modes().len(), "the same kept modes");
    let mut peak = 0.0f64;
    for k in 0..(120.0 / DT_S) as usize {
        ctl.update(k as f64 * DT_S, &truth.points_c().map(Some), 0, 25.0);
        truth.step(&ctl.applied_w());
        let x = truth.modes();
        let (lo, hi) = (0..all.len()).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), c| {
            let v = cells.rest_c[c] + (0..x.len()).map(|l| cells.rows[(c, l)] * x[l]).sum::<f64>();
            (lo.min(v), hi.max(v))
        });
        peak = peak.max(hi - lo);
    }
    let err = truth.points_c().iter().map(|v| (v - 31.0).abs()).fold(0.0, f64::max);
    let st = ctl.stats();
    (peak, err, (st.solves, st.failures))
}

#[test]
fn a_band_on_the_first_steps_over_the_extreme_cells_holds_the_rise_within_it() {
    let base = MpcOptions { block_frames: 27, ..MpcOptions::default() };
    let (free_peak, free_err, (_, free_failures)) = closed_loop(&base);
    assert_eq!(free_failures, 0);
    assert!(free_err < 0.05, "the free MPC settles: error {free_err} K");
    let band_k = 0.7 * free_peak;
    let banded = MpcOptions {
        band_k: Some(band_k),
        band_cell_set: BandCellSet::Extremes,
        band_until_step: Some(3),
        band_every_blocks: 1,
        band_penalty_per_k: 1e5,
        ..base
    };
    let (peak, err, (solves, failures)) = closed_loop(&banded);
    assert_eq!((solves, failures), ((120.0 / DT_S) as usize, 0), "every frame's QP solved");
    assert!(
        peak <= band_k * 1.02,
        "max - min over all cells peaked at {peak:.4} K with a {band_k:.4} K band (free MPC {free_peak:.4} K)"
    );
    assert!(err < 0.05, "the banded MPC still settles: error {err} K");
}

/// Every module at full heat from rest on `plant` plus `extra_w`, stepped
/// until the points' mean has risen `offset_k`: the cells' max - min then.
fn stepped_full_power_spread(
    plant: &DiscretePlant,
    cells: &plate_control::plant::CellRows,
    extra_w: &[f64; 16],
    offset_k: f64,
) -> f64 {
    let mut truth = plate_control::TruePlant::new(plant, 1.0);
    let u: [f64; 16] = std::array::from_fn(|p| plant.gain_heat_w[p] + extra_w[p]);
    let mean_rise = |t: &plate_control::TruePlant| {
        t.points_c().iter().zip(&plant.y_rest_c).map(|(y, r)| y - r).sum::<f64>() / 16.0
    };
    while mean_rise(&truth) < offset_k {
        truth.step(&u);
    }
    let x = truth.modes();
    let v: Vec<f64> = (0..cells.rest_c.len())
        .map(|c| cells.rest_c[c] + (0..x.len()).map(|l| cells.rows[(c, l)] * x[l]).sum::<f64>())
        .collect();
    v.iter().copied().fold(f64::NEG_INFINITY, f64::max) - v.iter().copied().fold(f64::INFINITY, f64::min)
}

/// The band scaled to the plant (`band_fraction`) predicts the spread of
/// the full-power rise: the closed form against the same model stepped
/// frame by frame, with no extra power, a module 20 % stronger (what the
/// filter's disturbance state learns of a gain error) and every module 20 %
/// stronger; one strong module widens it (its area runs ahead) more than
/// the same gain on every module does (the same drive pattern, the mean
/// reached sooner with less time to even out); the band is the
/// fraction of it, never below the floor, and the floor with no setpoint.
#[test]
fn the_plant_scaled_band_predicts_the_full_power_rise_s_spread() {
    let s = scenario();
    let all: Vec<usize> = (0..s.grid.nx * s.grid.ny).collect();
    let (plant, cells) =
        DiscretePlant::from_scenario_with_cells(&s, &PlantOptions::default(), &all).expect("cells");
    let limits: [(f64, f64); 16] = std::array::from_fn(|p| (-plant.gain_cool_w[p], plant.gain_heat_w[p]));
    let band = plate_control::mpc_band::PlantScaledBand::new(
        &plant,
        0.5,
        0.02,
        cells.rows.clone(),
        cells.rest_c.clone(),
        limits,
    );
    let none = [0.0; 16];
    let mut one = [0.0; 16];
    one[5] = 0.2 * plant.gain_heat_w[5];
    let every: [f64; 16] = std::array::from_fn(|p| 0.2 * plant.gain_heat_w[p]);
    let mut spreads = Vec::new();
    for (what, d) in [("no extra power", &none), ("module 5 +20 %", &one), ("every module +20 %", &every)] {
        let predicted = band.full_power_spread_k(d, 6.0);
        let stepped = stepped_full_power_spread(&plant, &cells, d, 6.0);
        assert!(
            (predicted - stepped).abs() <= 0.02 * stepped,
            "{what}: predicted {predicted:.4} K, stepped {stepped:.4} K"
        );
        spreads.push(predicted);
    }
    assert!(spreads[1] > 1.5 * spreads[0], "a strong module widens the spread: {spreads:?}");
    assert!(
        spreads[1] - spreads[0] > 2.0 * (spreads[2] - spreads[0]),
        "one strong module widens it more than the same gain on every module: {spreads:?}"
    );
    assert_eq!(band.band_k(&one, 6.0), 0.5 * spreads[1]);
    assert_eq!(band.band_k(&none, 0.0), 0.02, "no setpoint: the floor");
    let tiny = plate_control::mpc_band::PlantScaledBand::new(
        &plant,
        0.01,
        0.02,
        cells.rows.clone(),
        cells.rest_c,
        limits,
    );
    assert_eq!(tiny.band_k(&none, 6.0), 0.02, "never below the floor");
}

/// The MPC with a plant-scaled band runs it every frame: on its own plant
/// (no gain error, so the filter's disturbance stays near zero) the band
/// stays at the fraction of the nominal full-power spread over the band
/// cells, every QP is solved, and the plate's spread over all cells stays
/// within it while the rise still ends on the setpoint.
#[test]
fn a_plant_scaled_band_is_set_every_frame_and_holds() {
    let base = MpcOptions { block_frames: 27, ..MpcOptions::default() };
    let banded = MpcOptions {
        band_k: Some(0.005),
        band_fraction: Some(0.8),
        band_cell_set: BandCellSet::Extremes,
        band_until_step: Some(3),
        band_every_blocks: 1,
        band_penalty_per_k: 1e5,
        ..base
    };
    let s = scenario();
    let opts = DesignOptions { horizon: 6, ..DesignOptions::default() };
    let file = design_mpc(&s, &opts, &banded).expect("designs");
    let ctl = mpc_from_file(&file, step_to(6.0), 100.0).expect("controller");
    assert_eq!(ctl.stats().band_k_last, None, "no frame yet");
    let (peak, err, (solves, failures)) = closed_loop(&banded);
    assert_eq!((solves, failures), ((120.0 / DT_S) as usize, 0), "every frame's QP solved");
    // The band the controller set, against the band cells' nominal prediction.
    let nominal =
        plate_control::scaled_band(&file).expect("file").expect("a scaled band").band_k(&[0.0; 16], 6.0);
    let (free_peak, ..) = closed_loop(&base);
    assert!(
        nominal < 0.9 * free_peak,
        "the band {nominal:.4} K binds: the free MPC peaks at {free_peak:.4} K"
    );
    let mut ctl = mpc_from_file(&file, step_to(6.0), 100.0).expect("controller");
    let mut truth = true_plant(&file, 1.0);
    for k in 0..(120.0 / DT_S) as usize {
        ctl.update(k as f64 * DT_S, &truth.points_c().map(Some), 0, 25.0);
        truth.step(&ctl.applied_w());
    }
    let (lo, hi) = ctl.stats().band_k_range.expect("a band every frame");
    assert!(
        lo >= 0.9 * nominal && hi <= 1.1 * nominal,
        "band {lo:.4}..{hi:.4} K against the nominal {nominal:.4} K"
    );
    assert!(peak <= hi * 1.05 + 0.01, "max - min over all cells peaked at {peak:.4} K, band up to {hi:.4} K");
    assert!(
        err < 0.05,
        "the banded MPC still settles: error {err} K (band {lo:.4}..{hi:.4} K, peak {peak:.4} K)"
    );
}

/// A plant-scaled band needs a fraction in (0, 1], its floor (`band_k`)
/// and a soft band; each refusal names the key and what is allowed.
#[test]
fn a_band_fraction_is_refused_out_of_range_without_a_floor_or_with_a_hard_band() {
    let ok = MpcOptions { band_k: Some(0.05), band_fraction: Some(0.45), ..MpcOptions::default() };
    assert!(ok.validate(6).is_ok());
    for (opts, allowed) in [
        (MpcOptions { band_fraction: Some(0.0), ..ok.clone() }, "a fraction in (0, 1]"),
        (MpcOptions { band_fraction: Some(1.5), ..ok.clone() }, "a fraction in (0, 1]"),
        (MpcOptions { band_fraction: Some(f64::NAN), ..ok.clone() }, "a fraction in (0, 1]"),
        (MpcOptions { band_k: None, ..ok.clone() }, "with band_k set"),
        (MpcOptions { band_hard: true, ..ok.clone() }, "with a soft band"),
    ] {
        let e = opts.validate(6).expect_err("refused").to_string();
        assert!(e.contains("mpc.options.band_fraction") && e.contains(allowed), "{e}");
    }
}

/// The band's own filter (`band_disturbance_w_per_sqrt_s`) learns a
/// module's gain error within the rise and the band widens with it, while
/// the control filter (its drift 10 times slower) has learnt less by
/// then (both agree at the end): on
/// the design's plant with module 5 20 % stronger than designed, the band
/// rises above its nominal level, every QP solved, the rise on the
/// setpoint.
#[test]
fn the_band_s_own_filter_learns_a_strong_module_and_widens_the_band() {
    let banded = MpcOptions {
        block_frames: 27,
        band_k: Some(0.005),
        band_fraction: Some(0.8),
        band_disturbance_w_per_sqrt_s: Some(0.02),
        band_cell_set: BandCellSet::Extremes,
        band_until_step: Some(3),
        band_every_blocks: 1,
        band_penalty_per_k: 1e5,
        ..MpcOptions::default()
    };
    let s = scenario();
    let opts = DesignOptions { horizon: 6, ..DesignOptions::default() };
    let file = design_mpc(&s, &opts, &banded).expect("designs");
    let m = file.mpc.as_ref().expect("mpc section");
    assert_eq!((m.band_filter_gain.len(), m.band_filter_gain[0].len()), (opts.n_modes + 16, 16));
    let nominal =
        plate_control::scaled_band(&file).expect("file").expect("a scaled band").band_k(&[0.0; 16], 6.0);
    let mut ctl = mpc_from_file(&file, step_to(6.0), 100.0).expect("controller");
    let mut truth = true_plant(&file, 1.0);
    let d5 = |c: &plate_control::MpcController| {
        (c.band_estimator().expect("band filter").disturbance_w()[5], c.estimator().disturbance_w()[5])
    };
    let mut early = (0.0, 0.0);
    for k in 0..(180.0 / DT_S) as usize {
        ctl.update(k as f64 * DT_S, &truth.points_c().map(Some), 0, 25.0);
        let mut u = ctl.applied_w();
        u[5] *= 1.2;
        truth.step(&u);
        if k == (20.0 / DT_S) as usize {
            early = d5(&ctl);
        }
    }
    let st = ctl.stats();
    assert_eq!(st.failures, 0, "every frame's QP solved");
    let (_, widest) = st.band_k_range.expect("a band");
    assert!(widest > 1.2 * nominal, "band up to {widest:.4} K against the nominal {nominal:.4} K");
    let late = d5(&ctl);
    assert!(
        early.0 > 1.5 * early.1.abs(),
        "module 5's extra power at 20 s: band filter {:.4} W, control filter {:.4} W",
        early.0,
        early.1
    );
    assert!((late.0 - late.1).abs() < 0.1 * late.0, "both learn it in the end: {late:?} W");
    let err = truth.points_c().iter().map(|v| (v - 31.0).abs()).fold(0.0, f64::max);
    assert!(err < 0.05, "the rise ends on the setpoint: error {err} K");
}

/// A file whose options ask for the band's own filter but that holds no
/// gain for it is refused, naming the key.
#[test]
fn a_band_filter_without_its_gain_is_refused() {
    let banded = MpcOptions {
        band_k: Some(0.05),
        band_disturbance_w_per_sqrt_s: Some(0.02),
        ..MpcOptions { block_frames: 27, ..MpcOptions::default() }
    };
    let opts = DesignOptions { horizon: 6, ..DesignOptions::default() };
    let mut file = design_mpc(&scenario(), &opts, &banded).expect("designs");
    file.mpc.as_mut().expect("mpc").band_filter_gain.clear();
    let e = mpc_from_file(&file, step_to(6.0), 100.0).expect_err("refused").to_string();
    assert!(e.contains("mpc.band_filter_gain"), "{e}");
    let bad = MpcOptions { band_k: None, ..banded.clone() };
    let e = bad.validate(6).expect_err("refused").to_string();
    assert!(e.contains("band_disturbance_w_per_sqrt_s") && e.contains("with band_k set"), "{e}");
    let bad = MpcOptions { band_disturbance_w_per_sqrt_s: Some(-1.0), ..banded };
    assert!(bad.validate(6).expect_err("refused").to_string().contains("a finite drift > 0"));
}
