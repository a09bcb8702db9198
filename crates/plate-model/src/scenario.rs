//! A scenario: a rig, an experiment on it (inputs, controller, faults), and
//! how to simulate and record it. The TOML file format is this struct
//! (plate-io reads it with spans for error messages); [`Scenario::validate`]
//! checks every value against what is physically allowed.

use crate::ambient::AmbientDrift;
use crate::camera::CameraParams;
use crate::control::PiParams;
use crate::fault::{Fault, FaultKind};
use crate::geometry::{PlateGeometry, Rect};
use crate::inputs::InputSpec;
use crate::rig::{ActuatorModel, Losses, Material, Patches, PerPatch, RigParams, Sink};
use crate::{N_PATCHES, PWM_FULL_COUNTS};
use serde::{Deserialize, Serialize};
use std::fmt;

/// Time-stepping method of the plate solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Backward Euler (first order, L-stable).
    BackwardEuler,
    /// Crank-Nicolson: second order, A-stable (not L-stable: the stiffest
    /// modes decay slowly and change sign each step when dt is large).
    #[default]
    CrankNicolson,
    /// Variable-step BDF2: second order, L-stable. Restarts with one
    /// backward-Euler step whenever the source changes (a zero-order-hold
    /// switch would otherwise cost it an order).
    Bdf2,
    /// Explicit Euler with an automatic stable sub-step.
    ExplicitEuler,
    /// Exact exponential integrator on a reduced basis (linear models only).
    Reduced,
}

/// `[grid]`: the finite-volume grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GridSpec {
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
}

impl Default for GridSpec {
    fn default() -> Self {
        Self { nx: 40, ny: 40 }
    }
}

/// `[solver]`: time stepping.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverSpec {
    /// The method.
    pub method: Method,
    /// Largest time step, s (steps are shortened to land on events:
    /// frames, command changes, field outputs).
    pub dt_s: f64,
}

impl Default for SolverSpec {
    fn default() -> Self {
        Self { method: Method::CrankNicolson, dt_s: 0.1 }
    }
}

/// `[initial]`: the state at t = 0.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialSpec {
    /// Uniform initial plate temperature, deg C (default: ambient).
    pub temperature_c: Option<f64>,
}

/// `[run]`: duration, seed and outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunSpec {
    /// Simulated duration, s.
    pub duration_s: f64,
    /// Seed of every random draw (noise, FFC offsets); `--seed` overrides it.
    pub seed: u64,
    /// Times at which `/field` stores the plate state, s.
    pub field_times_s: Vec<f64>,
    /// Or: store `/field` every this many seconds (0: only `field_times_s`).
    pub field_interval_s: f64,
}

impl Default for RunSpec {
    fn default() -> Self {
        Self { duration_s: 600.0, seed: 1, field_times_s: Vec::new(), field_interval_s: 0.0 }
    }
}

/// A whole scenario file.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Short name (default: the file stem).
    pub name: String,
    /// What the scenario is for.
    pub description: String,
    /// A parameter file whose sections this scenario's own sections
    /// override, relative to the scenario file.
    pub params_file: Option<String>,
    /// Plate geometry.
    pub plate: PlateGeometry,
    /// Plate material.
    pub material: Material,
    /// Losses to ambient.
    pub losses: Losses,
    /// Heat sink.
    pub sink: Sink,
    /// How the air temperature drifts around `losses.ambient_c`.
    pub ambient: AmbientDrift,
    /// Peltier patches.
    pub patches: Patches,
    /// Initial state.
    pub initial: InitialSpec,
    /// Grid.
    pub grid: GridSpec,
    /// Solver.
    pub solver: SolverSpec,
    /// Camera.
    pub camera: CameraParams,
    /// Duration, seed, outputs.
    pub run: RunSpec,
    /// Input schedules; their commands add up.
    pub inputs: Vec<InputSpec>,
    /// Optional closed-loop controller; its output adds to the inputs.
    pub controller: Option<PiParams>,
    /// Fault schedule (written to `/labels`).
    pub faults: Vec<Fault>,
}

/// One value of a scenario outside what is allowed.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidationError {
    /// Dotted key path (`patches.gain_w[3]`, `faults[1].channel`).
    pub key: String,
    /// What was found.
    pub found: String,
    /// What is allowed.
    pub allowed: String,
}

impl fmt::Display for ValidationError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "`{}` is {}; allowed: {}", self.key, self.found, self.allowed)
    }
}

#[derive(Default)]
struct Checker {
    errors: Vec<ValidationError>,
}

impl Checker {
    fn fail(&mut self, key: impl Into<String>, found: impl fmt::Display, allowed: impl Into<String>) {
        self.errors.push(ValidationError {
            key: key.into(),
            found: found.to_string(),
            allowed: allowed.into(),
        });
    }
    fn positive(&mut self, key: &str, v: f64) {
        if !(v.is_finite() && v > 0.0) {
            self.fail(key, v, "a finite number > 0");
        }
    }
    fn non_negative(&mut self, key: &str, v: f64) {
        if !(v.is_finite() && v >= 0.0) {
            self.fail(key, v, "a finite number >= 0");
        }
    }
    fn finite(&mut self, key: &str, v: f64) {
        if !v.is_finite() {
            self.fail(key, v, "a finite number");
        }
    }
    fn per_patch(&mut self, key: &str, v: &PerPatch, check: fn(&mut Checker, &str, f64)) {
        if let Some(n) = v.len_given().filter(|&n| n != N_PATCHES) {
            self.fail(key, format!("a list of {n} values"), "one number, or a list of 16 (one per patch)");
            return;
        }
        match v {
            PerPatch::All(x) => check(self, key, *x),
            PerPatch::Each(xs) => {
                xs.iter().enumerate().for_each(|(p, x)| check(self, &format!("{key}[{p}]"), *x))
            }
        }
    }
    fn channels(&mut self, key: &str, chans: &Option<Vec<usize>>) {
        for (k, &c) in chans.iter().flatten().enumerate() {
            if c >= N_PATCHES {
                self.fail(format!("{key}[{k}]"), c, "a patch index 0..15");
            }
        }
    }
}

impl Scenario {
    /// Makes this a scenario driven from outside (the Python `Twin`, a
    /// benchmark of its step): no scheduled inputs and no controller (the
    /// caller sets the commands), no field snapshots, and a run of
    /// `horizon_s`, as long as any session driven so may last.
    pub fn drive_from_outside(&mut self, horizon_s: f64) {
        self.inputs.clear();
        self.controller = None;
        self.run.duration_s = horizon_s;
        self.run.field_times_s.clear();
        self.run.field_interval_s = 0.0;
    }

    /// The physical parameters of the rig.
    pub fn rig(&self) -> RigParams {
        RigParams {
            plate: self.plate,
            material: self.material.clone(),
            losses: self.losses,
            sink: self.sink,
            patches: self.patches.clone(),
        }
    }

    /// The image pixel (col, row) each of the 16 points is read from: the
    /// camera's points (default: the patch centres mapped), floored.
    pub fn point_pixels(&self) -> [(usize, usize); N_PATCHES] {
        self.camera.mapping().point_pixels(&self.plate, &self.patches.centres(&self.plate))
    }

    /// Replaces the physical parameters of the rig (the parts of a
    /// parameter file).
    pub fn set_rig(&mut self, rig: &RigParams) {
        self.plate = rig.plate;
        self.material = rig.material.clone();
        self.losses = rig.losses;
        self.sink = rig.sink;
        self.patches = rig.patches.clone();
    }

    /// Initial plate temperature, deg C.
    pub fn initial_temperature_c(&self) -> f64 {
        self.initial.temperature_c.unwrap_or(self.losses.ambient_c)
    }

    /// Every value outside what is allowed (empty when the scenario is sound).
    pub fn validate(&self) -> Vec<ValidationError> {
        let mut c = Checker::default();
        let plate = &self.plate;
        c.positive("plate.length_x_m", plate.length_x_m);
        c.positive("plate.length_y_m", plate.length_y_m);
        c.positive("plate.thickness_m", plate.thickness_m);
        c.positive("material.conductivity_w_per_m_k", self.material.conductivity_w_per_m_k);
        c.positive("material.density_kg_per_m3", self.material.density_kg_per_m3);
        c.positive("material.specific_heat_j_per_kg_k", self.material.specific_heat_j_per_kg_k);
        for (k, r) in self.material.regions.iter().enumerate() {
            c.positive(&format!("material.regions[{k}].conductivity_w_per_m_k"), r.conductivity_w_per_m_k);
            if !(r.x_min_m < r.x_max_m && r.y_min_m < r.y_max_m) {
                c.fail(
                    format!("material.regions[{k}]"),
                    "an empty rectangle",
                    "x_min_m < x_max_m and y_min_m < y_max_m",
                );
            }
        }
        c.non_negative("losses.loss_w_per_m2_k", self.losses.loss_w_per_m2_k);
        c.non_negative("losses.edge_loss_w_per_m2_k", self.losses.edge_loss_w_per_m2_k);
        c.finite("losses.ambient_c", self.losses.ambient_c);
        for (key, found, allowed) in self.ambient.problems() {
            c.fail(format!("ambient.{key}"), found, allowed);
        }
        match self.sink {
            Sink::Constant { temperature_c } => c.finite("sink.temperature_c", temperature_c),
            Sink::Lumped { capacity_j_per_k, conductance_to_ambient_w_per_k, initial_c } => {
                c.positive("sink.capacity_j_per_k", capacity_j_per_k);
                c.non_negative("sink.conductance_to_ambient_w_per_k", conductance_to_ambient_w_per_k);
                if let Some(t) = initial_c {
                    c.finite("sink.initial_c", t);
                }
            }
        }
        self.validate_patches(&mut c);
        for (key, n) in [("grid.nx", self.grid.nx), ("grid.ny", self.grid.ny)] {
            if !(1..=2000).contains(&n) {
                c.fail(key, n, "an integer 1..2000");
            }
        }
        c.positive("solver.dt_s", self.solver.dt_s);
        if let Some(t) = self.initial.temperature_c {
            c.finite("initial.temperature_c", t);
        }
        self.validate_camera(&mut c);
        let d = self.run.duration_s;
        c.positive("run.duration_s", d);
        c.non_negative("run.field_interval_s", self.run.field_interval_s);
        for (k, &t) in self.run.field_times_s.iter().enumerate() {
            if !(t.is_finite() && (0.0..=d).contains(&t)) {
                c.fail(format!("run.field_times_s[{k}]"), t, format!("a time within the run, 0..{d} s"));
            }
        }
        for (k, inp) in self.inputs.iter().enumerate() {
            validate_input(&mut c, &format!("inputs[{k}]"), inp);
        }
        if let Some(pi) = &self.controller {
            match (pi.kind, &pi.file) {
                (crate::ControllerKind::Pi, Some(f)) => c.fail(
                    "controller.file",
                    format!("\"{f}\" with kind = \"pi\""),
                    "no file for the PI (its gains are keys of [controller]); kind = \"lqi\" or \"mpc\" for a designed controller",
                ),
                (k, None) if k != crate::ControllerKind::Pi => c.fail(
                    "controller.file",
                    "none",
                    format!("the controller file of `twin control design --kind {k}`"),
                ),
                _ => {}
            }
            c.per_patch("controller.kp_percent_per_k", &pi.kp_percent_per_k, Checker::non_negative);
            c.per_patch("controller.ki_percent_per_k_s", &pi.ki_percent_per_k_s, Checker::non_negative);
            c.positive("controller.limit_percent", pi.limit_percent);
            if pi.limit_percent > 100.0 {
                c.fail("controller.limit_percent", pi.limit_percent, "at most 100 (% duty)");
            }
            if pi.setpoints.is_empty() {
                c.fail("controller.setpoints", "an empty list", "at least one {t_s, value_c | offset_k}");
            }
            for (k, s) in pi.setpoints.iter().enumerate() {
                let key = format!("controller.setpoints[{k}]");
                c.non_negative(&format!("{key}.t_s"), s.t_s);
                if s.value_c.is_some() == s.offset_k.is_some() {
                    c.fail(
                        &key,
                        "neither or both of value_c and offset_k",
                        "exactly one of value_c, offset_k",
                    );
                }
                c.channels(&format!("{key}.channels"), &s.channels);
            }
        }
        for (k, f) in self.faults.iter().enumerate() {
            validate_fault(&mut c, &format!("faults[{k}]"), f);
        }
        c.errors
    }

    fn validate_patches(&self, c: &mut Checker) {
        let p = &self.patches;
        c.positive("patches.size_m[0]", p.size_m[0]);
        c.positive("patches.size_m[1]", p.size_m[1]);
        if let Some(cs) = p.centres_m.as_ref().filter(|cs| cs.len() != N_PATCHES) {
            c.fail(
                "patches.centres_m",
                format!("a list of {} points", cs.len()),
                "16 [x, y] points in patch order",
            );
        }
        let whole = Rect {
            x_min_m: 0.0,
            x_max_m: self.plate.length_x_m,
            y_min_m: 0.0,
            y_max_m: self.plate.length_y_m,
        };
        let tol = 1e-12;
        for (k, r) in p.rects(&self.plate).iter().enumerate() {
            let inside = r.x_min_m >= whole.x_min_m - tol
                && r.x_max_m <= whole.x_max_m + tol
                && r.y_min_m >= whole.y_min_m - tol
                && r.y_max_m <= whole.y_max_m + tol;
            if !inside {
                c.fail(
                    format!("patches.centres_m[{k}]"),
                    format!(
                        "a footprint x {:.4}..{:.4} m, y {:.4}..{:.4} m reaching off the plate",
                        r.x_min_m, r.x_max_m, r.y_min_m, r.y_max_m
                    ),
                    format!("a footprint within 0..{} m x 0..{} m", whole.x_max_m, whole.y_max_m),
                );
            }
        }
        c.per_patch("patches.gain_w", &p.gain_w, Checker::non_negative);
        if let Some(g) = &p.gain_cooling_w {
            c.per_patch("patches.gain_cooling_w", g, Checker::non_negative);
        }
        c.per_patch(
            "patches.sink_conductance_w_per_m2_k",
            &p.sink_conductance_w_per_m2_k,
            Checker::non_negative,
        );
        c.per_patch("patches.joule_w_at_full_duty", &p.joule_w_at_full_duty, Checker::non_negative);
        if let ActuatorModel::Peltier(pp) = p.actuator {
            c.positive("patches.actuator.seebeck_v_per_k", pp.seebeck_v_per_k);
            c.non_negative("patches.actuator.resistance_ohm", pp.resistance_ohm);
            c.non_negative("patches.actuator.conductance_w_per_k", pp.conductance_w_per_k);
            c.positive("patches.actuator.max_current_a", pp.max_current_a);
        }
    }

    fn validate_camera(&self, c: &mut Checker) {
        let cam = &self.camera;
        for (key, n) in [("camera.width", cam.width), ("camera.height", cam.height)] {
            if !(1..=1024).contains(&n) {
                c.fail(key, n, "an integer 1..1024 (pixels)");
            }
        }
        let [[c0, r0], [c1, r1]] = cam.plate_corners_px;
        if !(c0.is_finite() && c1.is_finite() && r0.is_finite() && r1.is_finite()) || c0 == c1 || r0 == r1 {
            c.fail(
                "camera.plate_corners_px",
                format!("[[{c0}, {r0}], [{c1}, {r1}]]"),
                "two finite corners that differ in both col and row",
            );
        }
        if let Some(p) = &cam.points_px {
            if p.len() != N_PATCHES {
                c.fail("camera.points_px", format!("a list of {} points", p.len()), "16 [col, row] points");
            }
            for (k, [x, y]) in p.iter().enumerate() {
                if !(*x >= 0.0 && *x < cam.width as f64 && *y >= 0.0 && *y < cam.height as f64) {
                    c.fail(
                        format!("camera.points_px[{k}]"),
                        format!("[{x}, {y}]"),
                        "a point inside the image",
                    );
                }
            }
        }
        c.positive("camera.frame_rate_hz", cam.frame_rate_hz);
        if cam.frame_rate_hz > 1000.0 {
            c.fail("camera.frame_rate_hz", cam.frame_rate_hz, "at most 1000");
        }
        c.non_negative("camera.frame_jitter_s", cam.frame_jitter_s);
        if cam.frame_rate_hz > 0.0 && cam.frame_jitter_s > 0.25 / cam.frame_rate_hz {
            c.fail("camera.frame_jitter_s", cam.frame_jitter_s, "at most a quarter of the frame period");
        }
        c.non_negative("camera.noise_std_k", cam.noise_std_k);
        c.finite("camera.bias_k", cam.bias_k);
        c.non_negative("camera.quantization_k", cam.quantization_k);
        if let Some(b) = cam.background_c {
            c.finite("camera.background_c", b);
        }
        c.non_negative("camera.ffc_interval_s", cam.ffc_interval_s);
        c.non_negative("camera.ffc_duration_s", cam.ffc_duration_s);
        c.non_negative("camera.ffc_imminent_s", cam.ffc_imminent_s);
        c.non_negative("camera.ffc_offset_step_std_k", cam.ffc_offset_step_std_k);
        for (k, &t) in cam.ffc_times_s.iter().enumerate() {
            c.non_negative(&format!("camera.ffc_times_s[{k}]"), t);
        }
    }
}

fn validate_input(c: &mut Checker, key: &str, inp: &InputSpec) {
    let lim = PWM_FULL_COUNTS as f64;
    let counts = |c: &mut Checker, k: &str, v: f64| {
        if !(v.is_finite() && v.abs() <= lim) {
            c.fail(k, v, "a command in -4000..4000 counts");
        }
    };
    match inp {
        InputSpec::Constant { channels, counts: v, t_start_s } => {
            c.channels(&format!("{key}.channels"), channels);
            counts(c, &format!("{key}.counts"), *v);
            c.non_negative(&format!("{key}.t_start_s"), *t_start_s);
        }
        InputSpec::Steps { channels, times_s, counts: levels } => {
            c.channels(&format!("{key}.channels"), channels);
            if times_s.len() != levels.len() {
                c.fail(
                    format!("{key}.counts"),
                    format!("{} levels for {} times", levels.len(), times_s.len()),
                    "one level per switching time",
                );
            }
            if times_s.windows(2).any(|w| w[1] < w[0]) || times_s.iter().any(|t| !t.is_finite()) {
                c.fail(format!("{key}.times_s"), format!("{times_s:?}"), "finite times in increasing order");
            }
            for (k, &v) in levels.iter().enumerate() {
                counts(c, &format!("{key}.counts[{k}]"), v);
            }
        }
        InputSpec::Ramp { channels, t_start_s, t_end_s, from_counts, to_counts } => {
            c.channels(&format!("{key}.channels"), channels);
            c.non_negative(&format!("{key}.t_start_s"), *t_start_s);
            if !(t_end_s > t_start_s && t_end_s.is_finite()) {
                c.fail(
                    format!("{key}.t_end_s"),
                    t_end_s,
                    format!("a finite time after t_start_s = {t_start_s}"),
                );
            }
            counts(c, &format!("{key}.from_counts"), *from_counts);
            counts(c, &format!("{key}.to_counts"), *to_counts);
        }
        InputSpec::Prbs {
            channels,
            amplitude_counts,
            offset_counts,
            bit_period_s,
            t_start_s,
            t_end_s,
            ..
        } => {
            c.channels(&format!("{key}.channels"), channels);
            counts(c, &format!("{key}.amplitude_counts"), *amplitude_counts);
            counts(c, &format!("{key}.offset_counts"), *offset_counts);
            c.positive(&format!("{key}.bit_period_s"), *bit_period_s);
            c.non_negative(&format!("{key}.t_start_s"), *t_start_s);
            if t_end_s <= t_start_s {
                c.fail(format!("{key}.t_end_s"), t_end_s, format!("a time after t_start_s = {t_start_s}"));
            }
        }
        InputSpec::Table { file, rows } => {
            if rows.windows(2).any(|w| w[1].t_s < w[0].t_s) {
                c.fail(
                    format!("{key}.file"),
                    format!("`{file}` with times out of order"),
                    "rows in time order",
                );
            }
            for (k, r) in rows.iter().enumerate() {
                for (p, &v) in r.counts.iter().enumerate() {
                    counts(c, &format!("{key}.file `{file}` row {} column u{p}", k + 1), v);
                }
            }
        }
        InputSpec::Identification { channels, amplitudes_counts, step_s, rest_s, t_start_s, .. } => {
            c.channels(&format!("{key}.channels"), channels);
            if amplitudes_counts.is_empty() {
                c.fail(format!("{key}.amplitudes_counts"), "an empty list", "at least one amplitude");
            }
            for (k, &v) in amplitudes_counts.iter().enumerate() {
                counts(c, &format!("{key}.amplitudes_counts[{k}]"), v);
            }
            c.positive(&format!("{key}.step_s"), *step_s);
            c.non_negative(&format!("{key}.rest_s"), *rest_s);
            c.non_negative(&format!("{key}.t_start_s"), *t_start_s);
        }
    }
}

fn validate_fault(c: &mut Checker, key: &str, f: &Fault) {
    if f.kind.needs_channel() {
        if !(0..N_PATCHES as i32).contains(&f.channel) {
            c.fail(format!("{key}.channel"), f.channel, format!("a patch index 0..15 for `{}`", f.kind));
        }
    } else if f.kind == FaultKind::Disturbance {
        if !(-1..N_PATCHES as i32).contains(&f.channel) {
            c.fail(format!("{key}.channel"), f.channel, "-1 (spread) or the nearest patch 0..15");
        }
    } else if f.channel != -1 {
        c.fail(format!("{key}.channel"), f.channel, format!("-1 (whole rig / camera) for `{}`", f.kind));
    }
    c.non_negative(&format!("{key}.t_start_s"), f.t_start_s);
    if f.t_end_s <= f.t_start_s || f.t_end_s.is_nan() {
        c.fail(
            format!("{key}.t_end_s"),
            f.t_end_s,
            format!("a time after t_start_s = {}, or inf", f.t_start_s),
        );
    }
    let m = f.magnitude;
    let mkey = format!("{key}.magnitude");
    match f.kind {
        FaultKind::PeltierDegraded if !(m.is_finite() && (0.0..=1.0).contains(&m)) => {
            c.fail(mkey, m, "the remaining fraction of the gain, 0..1")
        }
        FaultKind::PeltierStuck if !(m.is_finite() && m.abs() <= PWM_FULL_COUNTS as f64) => {
            c.fail(mkey, m, "the stuck command, -4000..4000 counts")
        }
        FaultKind::CameraBias | FaultKind::CameraFfc if !m.is_nan() && !m.is_finite() => {
            c.fail(mkey, m, "an offset in K (or nan for a drawn FFC step)")
        }
        FaultKind::CameraBias if m.is_nan() => c.fail(mkey, m, "an offset in K"),
        FaultKind::Disturbance if !(m.is_finite() && m >= 0.0) => {
            c.fail(mkey, m, "an extra loss >= 0, W/(m^2 K)")
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_scenario_is_valid() {
        assert_eq!(Scenario::default().validate(), vec![]);
    }

    #[test]
    fn bad_values_are_named_by_key() {
        let mut s = Scenario::default();
        s.material.conductivity_w_per_m_k = -1.0;
        s.grid.nx = 0;
        s.patches.centres_m = Some(vec![[0.001, 0.05]; 16]);
        s.faults.push(Fault {
            kind: FaultKind::PeltierOpen,
            channel: 16,
            t_start_s: 5.0,
            t_end_s: 1.0,
            magnitude: f64::NAN,
        });
        let keys: Vec<String> = s.validate().into_iter().map(|e| e.key).collect();
        assert!(keys.contains(&"material.conductivity_w_per_m_k".to_string()));
        assert!(keys.contains(&"grid.nx".to_string()));
        assert!(keys.contains(&"patches.centres_m[0]".to_string()));
        assert!(keys.contains(&"faults[0].channel".to_string()));
        assert!(keys.contains(&"faults[0].t_end_s".to_string()));
    }
}
