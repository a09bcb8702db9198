//! Preparing a run: the scenario checked, the operator and the integrator
//! built, the camera, the measurement points, the event times.

use super::{Integrator, Simulation, disturbance_cells, sort_dedup};
use crate::ambient::AmbientPath;
use crate::camera::CameraSim;
use crate::error::SimError;
use crate::summary::RunSummary;
use plate_model::{ActuatorModel, FaultKind, Grid, Method, N_PATCHES, PerPatch, RigParams, Scenario, Sink};
use plate_solver::{Operator, ReducedModel, ReducedParams};

impl Simulation {
    /// Prepares a run; `seed` overrides the scenario's.
    pub fn new(scenario: &Scenario, seed: Option<u64>) -> Result<Self, SimError> {
        let errors = scenario.validate();
        if !errors.is_empty() {
            return Err(SimError::Invalid(errors));
        }
        let seed = seed.unwrap_or(scenario.run.seed);
        let rig = operator_rig(&scenario.rig());
        let grid = Grid::new(&rig.plate, scenario.grid.nx, scenario.grid.ny);
        let op = Operator::new(&rig, &grid)?;
        let duration = scenario.run.duration_s;
        let faults = scenario.faults.clone();
        let camera = scenario.camera.enabled.then(|| {
            CameraSim::new(&scenario.camera, &rig.plate, &grid, rig.losses.ambient_c, duration, &faults, seed)
        });
        let centres = rig.patches.centres(&rig.plate);
        let point_pixels = camera.as_ref().map(|_| scenario.point_pixels());
        let (point_functionals, point_background): (Vec<_>, Vec<_>) = match (&camera, &point_pixels) {
            (Some(cam), Some(px)) => {
                px.iter().map(|&(c, r)| cam.footprints().pixel_functional(&grid, c, r)).unzip()
            }
            _ => centres.iter().map(|c| (grid.interpolation_weights(c[0], c[1]), 0.0)).unzip(),
        };
        let ambient = AmbientPath::new(rig.losses.ambient_c, &scenario.ambient, duration, seed);
        let mut state = vec![scenario.initial_temperature_c(); op.n_states()];
        if let (Sink::Lumped { initial_c, .. }, Some(last)) = (rig.sink, state.last_mut()) {
            *last = initial_c.unwrap_or(rig.losses.ambient_c);
        }
        let disturbances = faults
            .iter()
            .filter(|f| f.kind == FaultKind::Disturbance)
            .map(|f| (*f, disturbance_cells(&rig, &grid, f.channel)))
            .collect::<Vec<_>>();
        let integ = match scenario.solver.method {
            Method::Reduced => {
                if matches!(rig.patches.actuator, ActuatorModel::Peltier(_)) {
                    return Err(SimError::NotLinear("the thermoelectric actuator model is nonlinear"));
                }
                if !disturbances.is_empty() {
                    return Err(SimError::NotLinear("a disturbance fault changes the operator"));
                }
                let (model, _info) = ReducedModel::build(&op, &point_functionals, &ReducedParams::default())?;
                let z = Box::new(model.init(&state)?);
                Integrator::Reduced { model: Box::new(model), z }
            }
            m => Integrator::Full {
                stepper: plate_solver::make_stepper(&op, m)?,
                source: vec![0.0; op.n_states()],
            },
        };
        let mut breakpoints: Vec<f64> =
            scenario.inputs.iter().flat_map(|i| i.breakpoints(duration)).collect();
        breakpoints.extend(faults.iter().flat_map(|f| [f.t_start_s, f.t_end_s]));
        if let Some(pi) = &scenario.controller {
            breakpoints.extend(pi.setpoints.iter().map(|s| s.t_s));
        }
        let mut field_times = scenario.run.field_times_s.clone();
        if scenario.run.field_interval_s > 0.0 {
            let n = (duration / scenario.run.field_interval_s).floor() as usize;
            field_times.extend((0..=n).map(|k| k as f64 * scenario.run.field_interval_s));
        }
        sort_dedup(&mut field_times, duration);
        breakpoints.extend(&field_times);
        breakpoints.push(duration);
        sort_dedup(&mut breakpoints, duration);
        Ok(Self {
            scenario: scenario.clone(),
            rig,
            grid,
            op,
            integ,
            state,
            state_fresh: true,
            t_s: 0.0,
            camera,
            ambient,
            next_ambient_record_s: 0.0,
            controller: plate_control::build_controller(scenario)?,
            faults,
            disturbances,
            point_pixels,
            point_functionals,
            point_background,
            breakpoints,
            next_bp: 0,
            field_times,
            next_field: 0,
            commands: [0; N_PATCHES],
            external: None,
            pending_commands: Vec::new(),
            measured: [None; N_PATCHES],
            measured_flags: 0,
            measured_image: Vec::new(),
            last_controller: [0.0; N_PATCHES],
            summary: RunSummary::empty(),
            tracking_sum: 0.0,
            tracking_n: 0,
            started: false,
            truth_image_c: Vec::new(),
            lazy: None,
        })
    }
}

/// The rig as the operator needs it: with the thermoelectric model, the
/// module's own conductance K_m takes the place of the patch's sink
/// conductance (spread over its footprint).
fn operator_rig(rig: &RigParams) -> RigParams {
    let mut r = rig.clone();
    if let ActuatorModel::Peltier(pp) = rig.patches.actuator {
        let area = rig.patches.size_m[0] * rig.patches.size_m[1];
        r.patches.sink_conductance_w_per_m2_k = PerPatch::All(pp.conductance_w_per_k / area);
    }
    r
}
