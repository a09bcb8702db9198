//! `--mpc`: the MPC's step time next to the LQI's, in the same run. Both
//! are designed for scenarios/paper-step.toml (40 x 40, 8.7 Hz, 24 modes);
//! each runs its 30-minute closed loop (the paper's +8 K step, then -5 K at
//! 900 s) against the designed modal plant with module gains x0.9 (so the
//! disturbance estimate has work to do) and measurement noise; the wall
//! time of every `Controller::update` (filter + QP or law) gives p50 and
//! p99. The MPC runs its default design (condensed QP: horizon 30 steps of
//! 9 frames, 6 independent moves, 96 variables), and with the study's
//! soft band on max - min over the plant's extreme cells (0.15 K on
//! prediction steps 1..6, `mpc-band-early.toml`, the design that meets the
//! nominal rig's uniformity goal; and on steps 1 and 2,
//! `mpc-band-early2.toml`), and the robustness study's design: that band
//! scaled to the plant, on two filters fed by the camera's pixel blocks
//! (`robust/scaled/blocks-offset-free.toml`; these get a camera image).

use crate::Res;
use plate_control::{ControllerFile, MpcOptions, TruePlant, design_mpc, lqi_from_file, mpc_from_file};
use plate_model::{Controller, ControllerKind, KELVIN_OFFSET, N_PATCHES, Setpoint};
use std::path::Path;
use std::time::Instant;

/// Per-update wall times (s) of `ctl` over the closed loop; a controller
/// on pixel blocks gets an 80 x 60 image each frame (every block's pixels
/// at its value plus the same noise, the rest at 25 deg C). `after` sees
/// the controller after each update.
fn run_loop<C: Controller>(
    ctl: &mut C,
    file: &ControllerFile,
    frames: usize,
    dt: f64,
    mut after: impl FnMut(&C),
) -> Res<Vec<f64>> {
    // The file's own modal plant, module gains x0.9.
    let plant = file.plant()?;
    let blocks = file.filter_blocks(plant.n_states())?;
    let mut image = blocks.as_ref().map(|b| vec![0u16; b.blocks.width * b.blocks.height]);
    let mut truth = TruePlant::new(&plant, 0.9);
    let mut seed: u64 = 7;
    let mut noise = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.1
    };
    let mut times = Vec::with_capacity(frames);
    for k in 0..frames {
        let y = truth.points_c();
        let meas: [Option<f64>; N_PATCHES] = std::array::from_fn(|p| Some(y[p] + noise()));
        if let (Some(b), Some(img)) = (&blocks, image.as_mut()) {
            let counts = |c: f64| ((c + KELVIN_OFFSET) * 100.0).round() as u16;
            img.fill(counts(25.0));
            let values = b.values_c(truth.modes());
            for (v, &[c0, r0, w, h]) in values.iter().zip(&b.blocks.rects) {
                for r in r0..r0 + h {
                    for c in c0..c0 + w {
                        img[r * b.blocks.width + c] = counts(v + noise());
                    }
                }
            }
        }
        let t0 = Instant::now();
        let counts = ctl.update_with_image(k as f64 * dt, &meas, image.as_deref(), 0, 25.0);
        times.push(t0.elapsed().as_secs_f64());
        after(ctl);
        // Powers from counts with the file's gains (what the plant receives).
        truth.step(&plant.powers_w(&counts));
    }
    Ok(times)
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn summary(name: &str, mut t: Vec<f64>) -> (f64, f64) {
    t.sort_by(f64::total_cmp);
    let (p50, p99, max) = (quantile(&t, 0.5), quantile(&t, 0.99), t[t.len() - 1]);
    println!("{name:<34} p50 {:>9.3} ms  p99 {:>9.3} ms  max {:>9.3} ms", p50 * 1e3, p99 * 1e3, max * 1e3);
    (p50, p99)
}

/// Runs the comparison and prints it.
pub fn run(root: &Path, quick: bool) -> Res<()> {
    let scenario = plate_io::load_scenario(&root.join("scenarios/paper-step.toml"), &[])?;
    let dt = 1.0 / scenario.camera.frame_rate_hz;
    let duration_s = if quick { 300.0 } else { 1800.0 };
    let frames = (duration_s / dt) as usize;
    let setpoints = vec![
        Setpoint { t_s: 0.0, value_c: None, offset_k: Some(8.0), channels: None },
        Setpoint { t_s: 900.0, value_c: None, offset_k: Some(3.0), channels: None },
    ];
    let opts = plate_control::DesignOptions { horizon: 30, ..Default::default() };
    let t0 = Instant::now();
    let lqi_file = plate_control::design(&scenario, ControllerKind::Lqi, &opts)?;
    let mpc_file = design_mpc(&scenario, &opts, &MpcOptions::default())?;
    // The study's banded designs (validation/control/mpc-band-early.toml
    // and mpc-band-early2.toml): a soft 0.15 K band over the plant's
    // extreme cells on prediction steps 1..=until.
    let early_band = |until: usize| MpcOptions {
        band_k: Some(0.15),
        band_cell_set: plate_control::BandCellSet::Extremes,
        band_until_step: Some(until),
        band_every_blocks: 1,
        band_penalty_per_k: 1e5,
        ..MpcOptions::default()
    };
    let band6_file = design_mpc(&scenario, &opts, &early_band(6))?;
    let band2_file = design_mpc(&scenario, &opts, &early_band(2))?;
    // The robustness study's design (validation/control/robust/scaled/
    // blocks-offset-free.toml): the band at 0.40 of the predicted
    // full-power spread, judged on a filter of its own, both filters on
    // the camera's 8 x 8-pixel blocks.
    let robust_opts = plate_control::DesignOptions { filter_block_px: Some(8), ..opts.clone() };
    let robust =
        MpcOptions { band_fraction: Some(0.40), band_disturbance_w_per_sqrt_s: Some(0.02), ..early_band(6) };
    let robust_file = design_mpc(&scenario, &robust_opts, &robust)?;
    println!(
        "designs (LQI, MPC, 3 MPCs with band): {:.2} s; {frames} frames each",
        t0.elapsed().as_secs_f64()
    );
    let mut lqi = lqi_from_file(&lqi_file, setpoints.clone(), 100.0)?;
    let t_lqi = run_loop(&mut lqi, &lqi_file, frames, dt, |_| {})?;
    let (l50, l99) = summary("LQI (filter + law)", t_lqi);
    let mut met = true;
    for (name, file) in [
        ("MPC N=30 x 9 frames, 6 moves", &mpc_file),
        ("MPC early band 0.15 K, steps 1..6", &band6_file),
        ("MPC early band 0.15 K, steps 1..2", &band2_file),
        ("MPC scaled band, block filters", &robust_file),
    ] {
        let mut mpc = mpc_from_file(file, setpoints.clone(), 100.0)?;
        // Which frames the dense interior point planned.
        let mut by_ipm = Vec::with_capacity(frames);
        let times = run_loop(&mut mpc, file, frames, dt, |m| {
            by_ipm.push(m.stats().last_solve.is_some_and(|s| s.dense_interior_point))
        })?;
        let pick =
            |ipm: bool| times.iter().zip(&by_ipm).filter(|(_, b)| **b == ipm).map(|(t, _)| *t).collect();
        let (ipm_times, admm_times): (Vec<f64>, Vec<f64>) = (pick(true), pick(false));
        let (m50, m99) = summary(name, times);
        let s = mpc.stats();
        let pct = |k: usize| 100.0 * k as f64 / s.solves.max(1) as f64;
        println!(
            "  {} QPs solved ({} polished; {} = {:.1} % by the dense interior point, {} = {:.1} % by Clarabel), {} frames without a plan; ADMM iterations mean {:.1}, max {}; vs LQI p50 {:.0}x, p99 {:.0}x",
            s.solves,
            s.polished_solves,
            s.dense_interior_point_solves,
            pct(s.dense_interior_point_solves),
            s.interior_point_solves,
            pct(s.interior_point_solves),
            s.failures,
            s.iterations_total as f64 / s.solves.max(1) as f64,
            s.iterations_max,
            m50 / l50,
            m99 / l99
        );
        if !ipm_times.is_empty() {
            let stage = |name: &str, mut t: Vec<f64>| {
                t.sort_by(f64::total_cmp);
                println!(
                    "  {name}: p50 {:.3} ms  p90 {:.3} ms  max {:.3} ms",
                    quantile(&t, 0.5) * 1e3,
                    quantile(&t, 0.9) * 1e3,
                    t[t.len() - 1] * 1e3
                );
            };
            stage("frames by the dense interior point", ipm_times);
            stage("frames by the ADMM", admm_times);
        }
        met &= m99 < 0.010 && s.failures == 0;
    }
    println!(
        "target: every MPC p99 < 10 ms with a plan every frame: {}",
        if met { "met" } else { "NOT met" }
    );
    Ok(())
}
