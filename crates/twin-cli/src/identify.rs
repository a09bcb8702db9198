//! `twin identify`: the paper's transfer functions from step data, from a
//! recording or from the twin itself (`--from-twin`).

use crate::cli::IdentifyArgs;
use anyhow::{Context, bail};
use plate_calib::{ChannelSelection, IdentifyOptions, InputUnit, ModelKind, WattGains};
use plate_io::recording::WriterOptions;
use plate_model::Scenario;
use plate_sim::file_recorder::FileRecorder;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// The identification protocol the twin runs for `--from-twin`.
const PROTOCOL: &str = include_str!("../../../scenarios/identification.toml");

/// The `twin identify` command.
pub fn identify(a: IdentifyArgs) -> anyhow::Result<()> {
    let model: ModelKind = a.model.parse().map_err(|e| anyhow::anyhow!("--model {}: {e}", a.model))?;
    let channels: ChannelSelection =
        a.channels.parse().map_err(|e| anyhow::anyhow!("--channels {}: {e}", a.channels))?;
    let params = a.params.as_deref().or(a.from_twin.as_deref()).map(plate_io::load_params).transpose()?;
    let input_unit = match a.input_unit.as_str() {
        "percent" => InputUnit::Percent,
        "counts" => InputUnit::Counts,
        "watts" => {
            let rig = params
                .as_ref()
                .map(|p| p.rig.clone())
                .context("--input-unit watts needs --params FILE (the gains)")?;
            InputUnit::Watts(WattGains {
                heating_w: rig.patches.heating_gains_w(),
                cooling_w: rig.patches.cooling_gains_w(),
            })
        }
        u => bail!("--input-unit {u}: allowed: percent, counts, watts"),
    };
    let options = IdentifyOptions { model, channels, input_unit, ..Default::default() };
    let recording = match (&a.recording, &a.from_twin) {
        (Some(r), _) => r.clone(),
        (None, Some(pfile)) => {
            let path = tempdir_path("twin-identify")?.join("identification.h5");
            run_protocol(pfile, &a.grid, &path)?;
            eprintln!("identification protocol run on the twin -> {}", path.display());
            path
        }
        (None, None) => bail!("give a RECORDING or --from-twin PARAMS"),
    };
    let report = plate_calib::identify_recording(&recording, &options)?;
    std::fs::write(&a.output, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("writing {}", a.output.display()))?;
    out!("{}", plate_calib::format_table(&report));
    if !report.not_excited.is_empty() {
        eprintln!("warning: channels never stepped alone (not identified): {:?}", report.not_excited);
    }
    outln!("-> {}", a.output.display());
    Ok(())
}

fn run_protocol(params: &Path, grid: &str, out: &Path) -> anyhow::Result<()> {
    let mut s: Scenario = toml::from_str(PROTOCOL).context("the built-in identification protocol")?;
    plate_io::load_params(params)?.apply_to(&mut s);
    let (nx, ny) = crate::run::parse_grid(grid)?;
    s.grid.nx = nx;
    s.grid.ny = ny;
    let errors = s.validate();
    if !errors.is_empty() {
        bail!(
            "{}: {}",
            params.display(),
            errors.iter().map(|e| e.to_string()).collect::<Vec<_>>().join("; ")
        );
    }
    let mut sim = plate_sim::Simulation::new(&s, None)?;
    let mut rec =
        FileRecorder::create(out, &sim, &WriterOptions::default(), Arc::new(AtomicBool::new(false)), true)?;
    let res = sim.run(&mut rec);
    rec.finish()?;
    res?;
    Ok(())
}

fn tempdir_path(prefix: &str) -> anyhow::Result<std::path::PathBuf> {
    let p = std::env::temp_dir().join(format!("{prefix}-{}", std::process::id()));
    std::fs::create_dir_all(&p).with_context(|| format!("creating {}", p.display()))?;
    Ok(p)
}
