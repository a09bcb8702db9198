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
