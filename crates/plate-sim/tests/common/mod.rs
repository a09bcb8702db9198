//! What the closed-loop tests share.

use plate_model::{Method, PerPatch, Scenario};

/// A plate16-like rig (1 W modules, 200 W/(m^2 K) to the sink) on a
/// 20 x 20 grid stepped by the reduced model, 0.05 K camera noise, run for
/// `duration_s`.
pub fn plate16_20x20(duration_s: f64) -> Scenario {
    let mut s = Scenario::default();
    s.grid.nx = 20;
    s.grid.ny = 20;
    s.solver.method = Method::Reduced;
    s.patches.gain_w = PerPatch::All(1.0);
    s.patches.sink_conductance_w_per_m2_k = PerPatch::All(200.0);
    s.camera.noise_std_k = 0.05;
    s.run.duration_s = duration_s;
    s
}
