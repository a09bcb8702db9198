//! Controller studies in a sweep: with a `[control]` table, each run's
//! scenario (its plant: the swept and perturbed rig) is run once per
//! controller file, as `twin control compare` runs them, with metrics from
//! the noise-free simulation (`plate_control::metrics`), instead of one
//! recorded run:
//!
//! ```toml
//! [control]
//! controllers = ["../paper/paper-pi.toml", "lqi.toml"]  # relative to the sweep file
//! allow_other_params = true   # designed files on plants other than their design's
//! # from_s (default: the first setpoint), transient_s = 300, steady_s = 300,
//! # sample_s = 0.5, tolerance_k = 0.1, max_overshoot_k = 1.0
//! ```
//!
//! Per controller NAME (the file's stem) the summary gets `NAME_stable`
//! (bounded and converged: every point within `tolerance_k` of its setpoint
//! over the steady window, no overshoot beyond `max_overshoot_k`),
//! `NAME_peak_steady_error_k`, `NAME_overshoot_k`, `NAME_itae`,
//! `NAME_itae_after_rise`, `NAME_maxmin_transient_k`, `NAME_maxmin_steady_k`,
//! `NAME_max_command`; no recording is written.

use crate::control::{run_sampled, with_controller};
use anyhow::{Context, bail};
use plate_control::metrics::{metrics, stability};
use plate_model::Scenario;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The metric columns per controller, after its name and `_`.
const METRICS: [&str; 8] = [
    "stable",
    "peak_steady_error_k",
    "overshoot_k",
    "itae",
    "itae_after_rise",
    "maxmin_transient_k",
    "maxmin_steady_k",
    "max_command",
];

/// The sweep file's `[control]` table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlSpec {
    controllers: Vec<PathBuf>,
    #[serde(default)]
    allow_other_params: bool,
    from_s: Option<f64>,
    #[serde(default = "default_window_s")]
    transient_s: f64,
    #[serde(default = "default_window_s")]
    steady_s: f64,
    #[serde(default = "default_sample_s")]
    sample_s: f64,
    #[serde(default = "default_tolerance_k")]
    tolerance_k: f64,
    #[serde(default = "default_overshoot_k")]
    max_overshoot_k: f64,
}

fn default_window_s() -> f64 {
    300.0
}
fn default_sample_s() -> f64 {
    0.5
}
fn default_tolerance_k() -> f64 {
    0.1
}
fn default_overshoot_k() -> f64 {
    1.0
}

/// The loaded study: controller names and files (sweep-relative paths resolved).
#[derive(Debug, Clone)]
pub struct ControlStudy {
    spec: ControlSpec,
    controllers: Vec<(String, PathBuf)>,
}

impl ControlStudy {
    /// Checks `spec` (in the sweep file `path`, whose directory the files are relative to).
    pub fn load(spec: &ControlSpec, path: &Path) -> anyhow::Result<ControlStudy> {
        let p = path.display();
        let dir = path.parent().unwrap_or(Path::new("."));
        if spec.controllers.is_empty() {
            bail!("{p}: control.controllers is empty; give at least one controller file");
        }
        for (k, v) in [
            ("transient_s", spec.transient_s),
            ("steady_s", spec.steady_s),
            ("sample_s", spec.sample_s),
            ("tolerance_k", spec.tolerance_k),
            ("max_overshoot_k", spec.max_overshoot_k),
        ] {
            if !(v.is_finite() && v > 0.0) {
                bail!("{p}: control.{k} = {v}: allowed a positive number");
            }
        }
        let mut controllers: Vec<(String, PathBuf)> = Vec::new();
        for c in &spec.controllers {
            let file = dir.join(c);
            if !file.is_file() {
                bail!("{p}: control.controllers: {} is not a file", file.display());
            }
            let name = file.file_stem().map_or("controller".into(), |s| s.to_string_lossy().into_owned());
            if controllers.iter().any(|(n, _)| *n == name) {
                bail!("{p}: control.controllers: two files named {name}; their columns would clash");
            }
            controllers.push((name, file));
        }
        Ok(ControlStudy { spec: spec.clone(), controllers })
    }

    /// The columns the study adds.
    pub fn columns(&self) -> Vec<String> {
        self.controllers.iter().flat_map(|(n, _)| METRICS.iter().map(move |m| format!("{n}_{m}"))).collect()
    }

    /// Checks that every controller fits `s` (before anything runs).
    pub fn check(&self, s: &Scenario) -> anyhow::Result<()> {
        self.scenarios(s).map(|_| ())
    }

    fn scenarios(&self, s: &Scenario) -> anyhow::Result<Vec<Scenario>> {
        let Some(spec) = &s.controller else {
            bail!("{}: no [controller] section: its setpoints are what the controllers are run on", s.name);
        };
        self.controllers
            .iter()
            .map(|(_, file)| with_controller(s, spec, file, self.spec.allow_other_params))
            .collect()
    }

    /// Runs every controller on `s`; the [`ControlStudy::columns`] cells.
    pub fn run(&self, s: &Scenario) -> anyhow::Result<Vec<String>> {
        let c = &self.spec;
        let mut cells = Vec::new();
        for ((name, _), sc) in self.controllers.iter().zip(self.scenarios(s)?) {
            let from_s = c.from_s.unwrap_or_else(|| {
                sc.controller
                    .as_ref()
                    .map_or(0.0, |k| k.setpoints.iter().map(|p| p.t_s).fold(f64::INFINITY, f64::min))
            });
            let (trace, energy) =
                run_sampled(&sc, c.sample_s, from_s).with_context(|| format!("controller {name}"))?;
            let m = metrics(&trace, from_s, c.transient_s, c.steady_s, energy);
            let st = stability(&trace, from_s, c.steady_s, c.tolerance_k, c.max_overshoot_k);
            cells.extend([
                st.stable().to_string(),
                format!("{:.5}", st.peak_steady_error_k),
                format!("{:.4}", st.overshoot_k),
                format!("{:.1}", m.itae),
                format!("{:.1}", m.itae_after_rise),
                format!("{:.5}", m.maxmin_transient_k),
                format!("{:.5}", m.maxmin_steady_k),
                m.max_command_counts.to_string(),
            ]);
        }
        Ok(cells)
    }
}
