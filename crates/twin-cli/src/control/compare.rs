//! `twin control compare`: every controller on the same scenario, metrics
//! from the noise-free simulation (points and field), a table, JSON and
//! figures.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use plate_control::ControllerFile;
use plate_control::metrics::{Metrics, Trace, metrics, spread};
use plate_model::{ControllerKind, PiParams, Scenario, setpoints_at};
use plate_sim::{NullRecorder, Simulation};
use rayon::prelude::*;

/// `twin control compare`.
#[derive(Debug, Args)]
pub struct CompareArgs {
    /// The scenario (its setpoints, faults and camera are every controller's).
    pub scenario: PathBuf,
    /// Controller files, comma separated: PI sections (like
    /// validation/paper/paper-pi.toml) or `twin control design` files.
    #[arg(long, value_delimiter = ',', required = true)]
    pub controllers: Vec<PathBuf>,
    /// Judge the step at this time, s (default: the first setpoint's).
    #[arg(long)]
    pub from: Option<f64>,
    /// Length of the transient window after the step, s.
    #[arg(long, default_value_t = 300.0)]
    pub transient_s: f64,
    /// Length of the steady window at the end of the run, s.
    #[arg(long, default_value_t = 300.0)]
    pub steady_s: f64,
    /// Sampling period of the metrics, s.
    #[arg(long, default_value_t = 0.5)]
    pub sample_s: f64,
    /// Run designed files on a scenario whose rig differs from theirs.
    #[arg(long)]
    pub allow_other_params: bool,
    /// Scenario overrides, KEY=VALUE (as `twin run --set`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Write the metrics as JSON here too.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Output directory (table and figures).
    #[arg(short, long, default_value = "compare")]
    pub output: PathBuf,
}

/// One controller's run.
pub(crate) struct Run {
    pub(crate) name: String,
    pub(crate) trace: Trace,
    pub(crate) metrics: Metrics,
}

pub fn compare(a: CompareArgs) -> Result<()> {
    let base = plate_io::load_scenario(&a.scenario, &a.set)?;
    let Some(spec) = base.controller.clone() else {
        bail!(
            "{}: no [controller] section: its setpoints are what the controllers are compared on",
            a.scenario.display()
        );
    };
    if !(a.sample_s > 0.0 && a.sample_s.is_finite()) {
        bail!("--sample-s {}: allowed a positive period, s", a.sample_s);
    }
    let from_s = a.from.unwrap_or_else(|| spec.setpoints.iter().map(|s| s.t_s).fold(f64::INFINITY, f64::min));
    let mut scenarios = Vec::new();
    for path in &a.controllers {
        scenarios.push((name_of(path), with_controller(&base, &spec, path, a.allow_other_params)?));
    }
    std::fs::create_dir_all(&a.output).with_context(|| format!("creating {}", a.output.display()))?;
    let runs: Vec<Result<Run>> = scenarios
        .par_iter()
        .map(|(name, s)| {
            let (trace, energy) =
                run_sampled(s, a.sample_s, from_s).with_context(|| format!("controller {name}"))?;
            let metrics = metrics(&trace, from_s, a.transient_s, a.steady_s, energy);
            Ok(Run { name: name.clone(), trace, metrics })
        })
        .collect();
    let runs = runs.into_iter().collect::<Result<Vec<_>>>()?;
    let table = table(&runs, &a, from_s);
    let md = a.output.join("compare.md");
    std::fs::write(&md, &table).with_context(|| format!("writing {}", md.display()))?;
    let json = serde_json::json!({
        "scenario": a.scenario.display().to_string(),
        "from_s": from_s,
        "transient_s": a.transient_s,
        "steady_s": a.steady_s,
        "controllers": runs.iter().map(|r| (r.name.clone(), serde_json::to_value(&r.metrics).unwrap_or_default()))
            .collect::<serde_json::Map<_, _>>(),
    });
    let text = serde_json::to_string_pretty(&json)?;
    for path in a.json.iter().chain([&a.output.join("compare.json")]) {
        std::fs::write(path, &text).with_context(|| format!("writing {}", path.display()))?;
    }
    let figures = crate::plot::control::plot_compare(&runs, from_s, &a.output)?;
    out!("{table}");
    for f in figures {
        outln!("{}", f.display());
    }
    Ok(())
}

fn name_of(path: &Path) -> String {
    path.file_stem().map_or_else(|| path.display().to_string(), |s| s.to_string_lossy().into_owned())
}

/// `base` with the controller of `path`, on `spec`'s setpoints and limit.
pub(crate) fn with_controller(
    base: &Scenario,
    spec: &PiParams,
    path: &Path,
    allow_other: bool,
) -> Result<Scenario> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let table: toml::Table =
        toml::from_str(&text).with_context(|| format!("{}: not TOML", path.display()))?;
    let mut s = base.clone();
    let mut ctl = if let Some(section) = table.get("controller") {
        let mut pi: PiParams = section
            .clone()
            .try_into()
            .with_context(|| format!("{}: the [controller] section", path.display()))?;
        pi.kind = ControllerKind::Pi;
        pi
    } else {
        let file = ControllerFile::parse(&text).with_context(|| format!("{}", path.display()))?;
        PiParams {
            kind: file.kind,
            file: Some(path.display().to_string()),
            file_text: Some(text),
            allow_other_params: allow_other,
            ..spec.clone()
        }
    };
    ctl.setpoints = spec.setpoints.clone();
    ctl.limit_percent = spec.limit_percent;
    s.controller = Some(ctl);
    let errors = s.validate();
    if !errors.is_empty() {
        let list: Vec<String> = errors.iter().map(|e| e.to_string()).collect();
        bail!("{} in {}: {}", path.display(), base.name, list.join("; "));
    }
    Ok(s)
}

/// Runs `s`, sampling the noise-free points, the field's spread and the
/// commands every `sample_s`; returns the trace and the module energy from `from_s`, J.
pub(crate) fn run_sampled(s: &Scenario, sample_s: f64, from_s: f64) -> Result<(Trace, f64)> {
    let mut sim = Simulation::new(s, None)?;
    let spec = s.controller.as_ref().map(|c| c.setpoints.clone()).unwrap_or_default();
    let ambient = s.losses.ambient_c;
    let n = (s.run.duration_s / sample_s).floor() as usize;
    let mut tr = Trace::default();
    let mut energy_at_from = None;
    for k in 0..=n {
        let t = k as f64 * sample_s;
        sim.advance_to(t, &mut NullRecorder)?;
        if energy_at_from.is_none() && t >= from_s - 1e-9 {
            energy_at_from = Some(sim.summary().pumped_heat_j);
        }
        tr.t_s.push(t);
        tr.points_c.push(sim.points_c());
        tr.setpoints_c.push(setpoints_at(&spec, t, ambient));
        let (mm, sd) = spread(sim.field_c());
        tr.maxmin_k.push(mm);
        tr.std_k.push(sd);
        tr.commands.push(sim.commands());
    }
    let energy = sim.summary().pumped_heat_j - energy_at_from.unwrap_or(0.0);
    Ok((tr, energy))
}

fn opt(v: Option<f64>) -> String {
    v.map_or("never".into(), |x| format!("{x:.1}"))
}

fn table(runs: &[Run], a: &CompareArgs, from_s: f64) -> String {
    let mut t = format!(
        "# twin control compare {}\n\nStep judged from t = {from_s} s; transient window {} s, steady window the last {} s; \
         noise-free points and field sampled every {} s. Channel metrics are means over the 16 channels.\n\n\
         | controller | ITAE K s^2 | ITAE after rise | rise s | IAE K s | settling s (2 %) | overshoot K | max-min transient K | max-min steady K | std transient K | steady error K | energy J | saturated s | max cmd |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
        a.scenario.display(),
        a.transient_s,
        a.steady_s,
        a.sample_s
    );
    for r in runs {
        let m = &r.metrics;
        t.push_str(&format!(
            "| {} | {:.0} | {:.0} | {} | {:.1} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.4} | {:.0} | {:.1} | {} |\n",
            r.name,
            m.itae,
            m.itae_after_rise,
            opt(m.rise_s),
            m.iae,
            opt(m.settling_s),
            m.overshoot_k,
            m.maxmin_transient_k,
            m.maxmin_steady_k,
            m.std_transient_k,
            m.steady_error_k,
            m.energy_j,
            m.saturated_s,
            m.max_command_counts
        ));
    }
    t
}
