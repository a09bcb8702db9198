//! The recording of a scenario run: its metadata (`/params` holding the
//! rig's parameter-file values under their dotted names) and what is known
//! before the first frame (the field's grid, the labels, the controller's
//! setpoints). `twin run` and the Python package write runs the same way.

use super::{ParamValue, RecordingError, RecordingMeta, RecordingWriter, rfc3339_utc};
use crate::ParamsFile;
use plate_model::{Fault, N_PATCHES, PiController, Scenario};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// The recording metadata of a scenario (`source` = "twin", `created` now
/// or `SOURCE_DATE_EPOCH`).
pub fn run_meta(s: &Scenario) -> RecordingMeta {
    let mut meta = RecordingMeta::for_rig(&s.rig(), &s.camera.mapping(), "twin", &created_stamp());
    meta.camera.noise_std_k = Some(s.camera.noise_std_k);
    meta.params = params_attrs(s);
    meta
}

/// Writes what a run knows before its first event: `/field` on the
/// `grid` (nx, ny), `/labels` when given (None: the caller writes them at
/// the end, for faults injected during the run), and the controller's
/// setpoints (`/controller/time`, `/controller/setpoint_c`).
pub fn write_run_preamble(
    writer: &mut RecordingWriter,
    s: &Scenario,
    grid: (usize, usize),
    labels: Option<&[Fault]>,
) -> Result<(), RecordingError> {
    writer.enable_field(grid.0, grid.1)?;
    if let Some(labels) = labels {
        writer.write_labels(labels)?;
    }
    if let Some(pi) = &s.controller {
        let ctl = PiController::new(pi.clone());
        let mut times: Vec<f64> = pi.setpoints.iter().map(|s| s.t_s).collect();
        times.sort_by(f64::total_cmp);
        times.dedup();
        let ambient = s.losses.ambient_c;
        let values: Vec<f64> =
            times.iter().flat_map(|&t| ctl.setpoints_c(t, ambient).map(|v| v.unwrap_or(f64::NAN))).collect();
        writer.write_extra_f64("controller", "time", &times, &[times.len()])?;
        writer.write_extra_f64("controller", "setpoint_c", &values, &[times.len(), N_PATCHES])?;
    }
    Ok(())
}

/// `created`: now, or SOURCE_DATE_EPOCH when set, so that the same seed
/// gives the same file byte for byte where that matters.
fn created_stamp() -> String {
    let t = std::env::var("SOURCE_DATE_EPOCH")
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
        .map_or_else(SystemTime::now, |s| UNIX_EPOCH + Duration::from_secs(s));
    rfc3339_utc(t)
}

/// `/params`: the rig's parameter-file values under their dotted names
/// (`material.conductivity_w_per_m_k`), plus the scenario name and seed.
fn params_attrs(s: &Scenario) -> Vec<(String, ParamValue)> {
    let pf = ParamsFile { rig: s.rig(), camera: None, provenance: None };
    let mut out = vec![
        ("scenario.name".to_string(), ParamValue::Str(s.name.clone())),
        ("run.seed".to_string(), ParamValue::I64(s.run.seed as i64)),
        ("grid.nx".to_string(), ParamValue::I64(s.grid.nx as i64)),
        ("grid.ny".to_string(), ParamValue::I64(s.grid.ny as i64)),
    ];
    if let Ok(toml::Value::Table(t)) = toml::Value::try_from(&pf) {
        flatten("", &toml::Value::Table(t), &mut out);
    }
    out
}

fn flatten(prefix: &str, v: &toml::Value, out: &mut Vec<(String, ParamValue)>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                flatten(&key, v, out);
            }
        }
        toml::Value::Float(f) => out.push((prefix.into(), ParamValue::F64(*f))),
        toml::Value::Integer(i) => out.push((prefix.into(), ParamValue::F64(*i as f64))),
        toml::Value::String(s) => out.push((prefix.into(), ParamValue::Str(s.clone()))),
        toml::Value::Boolean(b) => out.push((prefix.into(), ParamValue::I64(*b as i64))),
        toml::Value::Array(a) => {
            let nums: Option<Vec<f64>> =
                a.iter().map(|x| x.as_float().or(x.as_integer().map(|i| i as f64))).collect();
            match nums {
                Some(n) => out.push((prefix.into(), ParamValue::F64s(n))),
                None => {
                    for (i, x) in a.iter().enumerate() {
                        flatten(&format!("{prefix}[{i}]"), x, out);
                    }
                }
            }
        }
        toml::Value::Datetime(d) => out.push((prefix.into(), ParamValue::Str(d.to_string()))),
    }
}
