//! The MPC fed by the camera in pixel blocks, run by the simulator: its
//! measured points reach their setpoints on a plate whose modules and
//! sink conductances are not the design's. A block filter has 16
//! disturbances for its 36 blocks, so it fits them in the least-squares
//! sense and leaves the points off where the plate's field shape is not
//! the model's; the MPC takes the points' mean residual out of its
//! targets (`design.filter_point_bias_s`).

mod common;

use plate_model::{ControllerKind, Method, N_PATCHES, PerPatch, PiParams, Scenario, Setpoint};
use plate_sim::{Recorder, Simulation};

struct Nothing;
impl Recorder for Nothing {}

/// A plate16-like rig on a 20 x 20 grid, 600 s, a noise-free camera (the
/// filter is still designed for 0.05 K): what is left at the end is bias.
fn rig() -> Scenario {
    let mut s = common::plate16_20x20(600.0);
    s.camera.noise_std_k = 0.0;
    s
}

/// The largest noise-free point error at the end, K, of a block-fed MPC
/// designed on `rig()` (the points' residual kept over `bias_s`) run on a
/// plate with +-20 % module gains and sink conductances and 0.8 x the
/// conductivity, stepped by Crank-Nicolson (the design's model is the
/// reduced one), to ambient + 5 K.
fn final_point_error_k(bias_s: Option<f64>) -> f64 {
    let design_rig = rig();
    let opts = plate_control::DesignOptions {
        filter_block_px: Some(8),
        filter_point_bias_s: bias_s,
        horizon: 30,
        ..Default::default()
    };
    let file = plate_control::design_mpc(&design_rig, &opts, &plate_control::MpcOptions::default())
        .expect("designs");
    let mut s = rig();
    let gains: [f64; N_PATCHES] = std::array::from_fn(|p| 0.8 + 0.4 * ((p * 7) % 16) as f64 / 15.0);
    let sinks: [f64; N_PATCHES] = std::array::from_fn(|p| 200.0 * (1.2 - 0.4 * ((p * 5) % 16) as f64 / 15.0));
    s.patches.gain_w = PerPatch::Each(gains.to_vec());
    s.patches.sink_conductance_w_per_m2_k = PerPatch::Each(sinks.to_vec());
    s.material.conductivity_w_per_m_k *= 0.8;
    s.solver.method = Method::CrankNicolson;
    s.controller = Some(PiParams {
        kind: ControllerKind::Mpc,
        file: Some("mpc.toml".into()),
        file_text: Some(file.to_toml().expect("toml")),
        allow_other_params: true,
        kp_percent_per_k: PerPatch::All(0.0),
        ki_percent_per_k_s: PerPatch::All(0.0),
        limit_percent: 100.0,
        setpoints: vec![Setpoint { t_s: 10.0, value_c: None, offset_k: Some(5.0), channels: None }],
    });
    let summary = Simulation::new(&s, Some(3)).expect("builds").run(&mut Nothing).expect("runs");
    let target = s.losses.ambient_c + 5.0;
    summary.final_points_c.iter().map(|y| (y - target).abs()).fold(0.0, f64::max)
}

/// With the residual kept (the default) every point ends within 1 mK of
/// its setpoint (the camera's point, a pixel's mean, and the point's cell
/// differ by about half that on this grid); without it the worst point
/// stays off by more than twice what it is with it (1.8 mK against 0.5
/// when this was written).
#[test]
fn a_block_fed_mpc_brings_the_measured_points_to_their_setpoints() {
    let with = final_point_error_k(None);
    let without = final_point_error_k(Some(0.0));
    assert!(with < 0.001, "worst point {with} K off with the residual kept");
    assert!(
        without > 2.0 * with,
        "worst point {without} K off without, {with} K with: the residual changes nothing"
    );
}
