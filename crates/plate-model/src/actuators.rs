//! From host commands to the solver's inputs: the actuator faults of the
//! label table, the linear or thermoelectric module model, and the input
//! vector `w` of the plate model C dT/dt = -K T + B w (16 patch powers,
//! ambient, sink) that the simulator, the shadow model and calibration
//! all build here.

use crate::{ActuatorModel, Fault, FaultKind, KELVIN_OFFSET, N_PATCHES, PWM_FULL_COUNTS, RigParams, Sink};

/// Number of inputs of the linear plate model: 16 patch powers, ambient, sink.
pub const N_INPUTS: usize = N_PATCHES + 2;
/// Index of the ambient temperature (deg C) in the input vector.
pub const INPUT_AMBIENT: usize = N_PATCHES;
/// Index of the sink input in the input vector: the sink temperature (deg C)
/// with a constant sink, the heat into the sink node (W) with a lumped one.
pub const INPUT_SINK: usize = N_PATCHES + 1;

/// The input vector from its parts: the heat into the plate under each
/// patch, W; the ambient, deg C; the sink input ([`INPUT_SINK`]).
pub fn input_vector(patch_w: &[f64; N_PATCHES], ambient_c: f64, sink: f64) -> [f64; N_INPUTS] {
    let mut w = [0.0; N_INPUTS];
    w[..N_PATCHES].copy_from_slice(patch_w);
    w[INPUT_AMBIENT] = ambient_c;
    w[INPUT_SINK] = sink;
    w
}

/// What the modules do at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModuleOutput {
    /// Heat pumped into the plate by each module, W.
    pub plate_w: [f64; N_PATCHES],
    /// Heat each module puts into the heat sink (pumped heat taken from it,
    /// negative when heating the plate, plus Joule heat), W.
    pub sink_w: [f64; N_PATCHES],
}

impl ModuleOutput {
    /// The input vector of `rig` under this module heat: the patch powers,
    /// the rig's ambient, and as sink input the sink's temperature (a
    /// constant sink) or the total heat the modules put into the sink node
    /// (a lumped sink).
    pub fn inputs(&self, rig: &RigParams) -> [f64; N_INPUTS] {
        let sink = match rig.sink {
            Sink::Constant { temperature_c } => temperature_c,
            Sink::Lumped { .. } => self.sink_w.iter().sum(),
        };
        input_vector(&self.plate_w, rig.losses.ambient_c, sink)
    }
}

/// The commands the modules really act on, after the faults active at `t_s`,
/// and each module's gain factor (degraded: the remaining fraction; open or
/// no supply: 0).
pub fn effective_commands(
    commands: &[i16; N_PATCHES],
    faults: &[Fault],
    t_s: f64,
) -> ([f64; N_PATCHES], [f64; N_PATCHES]) {
    let mut u: [f64; N_PATCHES] = std::array::from_fn(|p| commands[p] as f64);
    let mut factor = [1.0; N_PATCHES];
    for f in faults.iter().filter(|f| f.active_at(t_s)) {
        let ch = usize::try_from(f.channel).ok().filter(|&c| c < N_PATCHES);
        match (f.kind, ch) {
            (FaultKind::PeltierDegraded, Some(c)) => factor[c] *= f.magnitude,
            (FaultKind::PeltierOpen, Some(c)) => factor[c] = 0.0,
            (FaultKind::PeltierStuck, Some(c)) => u[c] = f.magnitude,
            (FaultKind::PeltierReversed, Some(c)) => u[c] = -u[c],
            (FaultKind::SupplyInterruption, _) => factor = [0.0; N_PATCHES],
            _ => {}
        }
    }
    (u, factor)
}

/// Heat of every module for effective commands `u` (counts) and gain
/// factors, given the patch-mean plate temperatures and the sink
/// temperature (used by the thermoelectric model only), deg C.
pub fn module_heat(
    rig: &RigParams,
    u: &[f64; N_PATCHES],
    factor: &[f64; N_PATCHES],
    patch_c: &[f64; N_PATCHES],
    sink_c: f64,
) -> ModuleOutput {
    let mut out = ModuleOutput { plate_w: [0.0; N_PATCHES], sink_w: [0.0; N_PATCHES] };
    let joule = rig.patches.joule_w_at_full_duty.values();
    for p in 0..N_PATCHES {
        let duty = u[p] / PWM_FULL_COUNTS as f64;
        match rig.patches.actuator {
            ActuatorModel::Linear => {
                let q = rig.patches.linear_power_w(p, u[p]) * factor[p];
                out.plate_w[p] = q;
                // A degraded module still draws its current; an open one none.
                let powered = if factor[p] > 0.0 { 1.0 } else { 0.0 };
                out.sink_w[p] = -q + joule[p] * duty * duty * powered;
            }
            ActuatorModel::Peltier(pp) => {
                // A degraded module passes a fraction of its current; an open one none.
                let i = pp.max_current_a * duty * factor[p];
                let tp = patch_c[p] + KELVIN_OFFSET;
                let ts = sink_c + KELVIN_OFFSET;
                let joule_half = 0.5 * i * i * pp.resistance_ohm;
                out.plate_w[p] = pp.seebeck_v_per_k * i * tp + joule_half;
                out.sink_w[p] = -pp.seebeck_v_per_k * i * ts + joule_half;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::PerPatch;

    fn fault(kind: FaultKind, channel: i32, magnitude: f64) -> Fault {
        Fault { kind, channel, t_start_s: 10.0, t_end_s: 20.0, magnitude }
    }

    #[test]
    fn each_actuator_fault_changes_only_what_it_should() {
        let cmd = [2000i16; N_PATCHES];
        let faults = [
            fault(FaultKind::PeltierDegraded, 1, 0.5),
            fault(FaultKind::PeltierOpen, 2, f64::NAN),
            fault(FaultKind::PeltierStuck, 3, -4000.0),
            fault(FaultKind::PeltierReversed, 4, f64::NAN),
        ];
        let (u, f) = effective_commands(&cmd, &faults, 15.0);
        assert_eq!((f[1], f[2], u[3], u[4], u[0], f[0]), (0.5, 0.0, -4000.0, -2000.0, 2000.0, 1.0));
        let (u, f) = effective_commands(&cmd, &faults, 25.0);
        assert_eq!((f[1], u[3], u[4]), (1.0, 2000.0, 2000.0));
        let (_, f) = effective_commands(&cmd, &[fault(FaultKind::SupplyInterruption, -1, f64::NAN)], 10.0);
        assert_eq!(f, [0.0; N_PATCHES]);
    }

    #[test]
    fn linear_model_uses_heating_and_cooling_gains_and_conserves_pumped_heat() {
        let mut rig = RigParams::default();
        rig.patches.gain_w = PerPatch::All(2.0);
        rig.patches.gain_cooling_w = Some(PerPatch::All(1.0));
        let mut u = [0.0; N_PATCHES];
        u[0] = 4000.0;
        u[1] = -2000.0;
        let out = module_heat(&rig, &u, &[1.0; N_PATCHES], &[25.0; N_PATCHES], 25.0);
        assert_eq!((out.plate_w[0], out.plate_w[1]), (2.0, -0.5));
        assert_eq!((out.sink_w[0], out.sink_w[1]), (-2.0, 0.5));
    }

    #[test]
    fn the_input_vector_puts_patches_ambient_and_sink_in_their_places() {
        let patch_w: [f64; N_PATCHES] = std::array::from_fn(|p| p as f64 + 0.5);
        let w = input_vector(&patch_w, 21.0, -3.0);
        assert_eq!(w[..N_PATCHES], patch_w);
        assert_eq!((w[INPUT_AMBIENT], w[INPUT_SINK], w.len()), (21.0, -3.0, 18));
    }

    #[test]
    fn the_sink_input_is_the_temperature_of_a_constant_sink_and_the_heat_into_a_lumped_one() {
        let out = ModuleOutput { plate_w: [1.0; N_PATCHES], sink_w: std::array::from_fn(|p| p as f64) };
        let mut rig = RigParams::default();
        rig.losses.ambient_c = 22.0;
        rig.sink = Sink::Constant { temperature_c: 18.0 };
        let w = out.inputs(&rig);
        assert_eq!((w[0], w[INPUT_AMBIENT], w[INPUT_SINK]), (1.0, 22.0, 18.0));
        rig.sink =
            Sink::Lumped { capacity_j_per_k: 500.0, conductance_to_ambient_w_per_k: 2.0, initial_c: None };
        // 0 + 1 + ... + 15 W into the sink node.
        assert_eq!(out.inputs(&rig)[INPUT_SINK], 120.0);
    }
}
