//! Helpers to drive the twin's solver in process: scenarios, inputs,
//! patch-centre probes.

use crate::Res;
use crate::reference::Points;
use plate_model::inputs::to_pwm_counts;
use plate_model::{Grid, N_PATCHES, Scenario};
use plate_solver::{Functional, N_INPUTS, Operator, apply_functional};
use std::path::Path;

/// Loads a scenario file with `--set` style overrides.
pub fn scenario(path: &Path, overrides: &[&str]) -> Res<Scenario> {
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    Ok(plate_io::load_scenario(path, &o)?)
}

/// The finite-volume operator of `s`'s rig on an `n` x `n` grid.
pub fn operator(s: &Scenario, n: usize) -> Res<Operator> {
    let rig = s.rig();
    Ok(Operator::new(&rig, &Grid::new(&rig.plate, n, n))?)
}

/// The input vector at `t_s`: the scenario's open-loop commands (summed,
/// rounded and clamped as the board does) through the linear actuator
/// model, plus ambient and sink from the operator's rest inputs.
pub fn inputs_at(s: &Scenario, op: &Operator, t_s: f64) -> [f64; N_INPUTS] {
    let mut counts = [0.0; N_PATCHES];
    for spec in &s.inputs {
        spec.add_counts(t_s, &mut counts);
    }
    let pwm = to_pwm_counts(&counts);
    let mut w = op.rest_inputs();
    for p in 0..N_PATCHES {
        w[p] = s.patches.linear_power_w(p, f64::from(pwm[p]));
    }
    w
}

/// Bilinear point functionals at the 16 patch centres.
pub fn centre_probes(s: &Scenario, op: &Operator) -> Vec<Functional> {
    s.patches.centres(&s.plate).iter().map(|c| op.point_functional(c[0], c[1])).collect()
}

/// The 16 probe values of a full state.
pub fn probe(probes: &[Functional], state: &[f64]) -> Points {
    std::array::from_fn(|p| apply_functional(&probes[p], state))
}
