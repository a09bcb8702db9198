//! The sweep's summary CSV: its header, one row per run, reading rows back
//! (resume, merge, progress) and writing a sorted file atomically. Also the
//! manifest a sweep leaves in its output directory, which says how many
//! runs the whole sweep has (a merge needs it to name the missing ones).

use crate::run::RunReport;
use crate::sweep::SweepRun;
use anyhow::{Context, bail};
use plate_model::{N_PATCHES, Scenario};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The manifest's file name in a sweep's output directory.
pub const MANIFEST: &str = "sweep-manifest.toml";

/// What every run of a sweep writes beside its rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// The sweep's name (runs are `<name>-<i:04>`).
    pub name: String,
    /// Runs in the whole sweep.
    pub runs: usize,
    /// The sweep file, as given.
    pub sweep: PathBuf,
}

/// Writes DIR/sweep-manifest.toml (every shard writes the same one; through
/// a temporary file, so a reader never sees half of it).
pub fn write_manifest(dir: &Path, m: &Manifest) -> anyhow::Result<()> {
    let path = dir.join(MANIFEST);
    let text = toml::to_string(m).context("serializing the sweep manifest")?;
    let tmp = dir.join(format!(".{MANIFEST}.{}", std::process::id()));
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &path).with_context(|| format!("writing {}", path.display()))
}

/// Reads DIR/sweep-manifest.toml.
pub fn read_manifest(dir: &Path) -> anyhow::Result<Manifest> {
    let path = dir.join(MANIFEST);
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!("reading {} (written by `twin sweep` into its output directory)", path.display())
    })?;
    toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// The summary's columns: run, name, seed, the swept keys, results, `extra`.
pub fn header(keys: &[String], extra: &[&str]) -> Vec<String> {
    let mut h = vec!["run".to_string(), "name".into(), "seed".into()];
    h.extend(keys.iter().cloned());
    h.extend(["status", "simulated_s", "wall_s", "final_mean_c"].map(String::from));
    h.extend((0..N_PATCHES).map(|p| format!("final_p{p}_c")));
    h.extend(["peak_max_c", "tracking_rms_k", "pumped_heat_j", "recording"].map(String::from));
    h.extend(extra.iter().map(|c| c.to_string()));
    h
}

/// A control study's columns (sweep/control.rs): run, name, seed, the swept
/// and drawn keys, status, wall_s, then the controllers' `cells`.
pub fn control_header(keys: &[String], columns: &[String]) -> Vec<String> {
    let mut h = vec!["run".to_string(), "name".into(), "seed".into()];
    h.extend(keys.iter().cloned());
    h.extend(["status", "wall_s"].map(String::from));
    h.extend(columns.iter().cloned());
    h
}

/// A control study's row.
pub fn control_row(r: &SweepRun, s: &Scenario, wall_s: f64, cells: &[String]) -> Vec<String> {
    let mut row = identity(r, s);
    row.push("ok".into());
    row.push(format!("{wall_s:.3}"));
    row.extend(cells.iter().cloned());
    row
}

/// The leading cells that identify a run: index, name, seed, values. A row
/// read back is this run's only when they match (not a stale row of an
/// earlier, different sweep into the same directory).
pub fn identity(r: &SweepRun, s: &Scenario) -> Vec<String> {
    let mut row = vec![r.index.to_string(), s.name.clone(), s.run.seed.to_string()];
    row.extend(r.values.iter().map(|(_, v)| v.clone()));
    row
}

/// A finished run's row (`extra`: the shadow columns, when asked for).
pub fn row(r: &SweepRun, s: &Scenario, rep: &RunReport, extra: &[String]) -> Vec<String> {
    let mut row = identity(r, s);
    let f = rep.summary.final_points_c;
    row.push(if rep.summary.stopped_early { "stopped" } else { "ok" }.into());
    row.push(format!("{:.3}", rep.summary.simulated_s));
    row.push(format!("{:.3}", rep.wall_s));
    row.push(format!("{:.4}", f.iter().sum::<f64>() / N_PATCHES as f64));
    row.extend(f.iter().map(|v| format!("{v:.4}")));
    row.push(format!("{:.4}", rep.summary.peak_points_c.iter().cloned().fold(f64::NEG_INFINITY, f64::max)));
    row.push(rep.summary.tracking_rms_k.map_or(String::new(), |t| format!("{t:.4}")));
    row.push(format!("{:.2}", rep.summary.pumped_heat_j));
    row.push(rep.path.display().to_string());
    row.extend(extra.iter().cloned());
    row
}

/// A failed run's row: the error in `status`, the rest empty.
pub fn error_row(r: &SweepRun, s: &Scenario, e: &anyhow::Error, width: usize) -> Vec<String> {
    let mut row = identity(r, s);
    row.push(format!("error: {e}"));
    row.resize(width, String::new());
    row
}

/// The rows of a summary CSV: its header and every complete row (a row cut
/// short by a killed writer, the last one, is left out).
pub fn read_rows(path: &Path) -> anyhow::Result<(Vec<String>, Vec<Vec<String>>)> {
    let mut rd = csv::ReaderBuilder::new()
        .flexible(true)
        .from_path(path)
        .with_context(|| format!("reading {}", path.display()))?;
    let header: Vec<String> = rd
        .headers()
        .with_context(|| format!("{}: header", path.display()))?
        .iter()
        .map(String::from)
        .collect();
    let mut rows = Vec::new();
    for rec in rd.records() {
        match rec {
            Ok(r) if r.len() == header.len() => rows.push(r.iter().map(String::from).collect()),
            // Cut short (killed mid-write): not a row.
            Ok(_) | Err(_) => {}
        }
    }
    Ok((header, rows))
}

/// Writes `rows` sorted by run index under `header`, through a temporary
/// file renamed over `path`: the file is whole or the old one stays.
pub fn write_sorted(path: &Path, header: &[String], mut rows: Vec<Vec<String>>) -> anyhow::Result<()> {
    rows.sort_by_key(|r| r.first().and_then(|i| i.parse::<usize>().ok()).unwrap_or(usize::MAX));
    let name = path.file_name().map_or("summary.csv".into(), |n| n.to_string_lossy().into_owned());
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let mut w = csv::Writer::from_path(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    w.write_record(header)?;
    for r in &rows {
        w.write_record(r)?;
    }
    w.flush().with_context(|| format!("writing {}", tmp.display()))?;
    drop(w);
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
}

/// Whether a row says the run finished and its recording can be opened;
/// or, for a shadow study that deletes its recordings once scored
/// (`recordings_kept` false), that it was scored and its alarms are there.
pub fn row_is_complete(header: &[String], row: &[String], recordings_kept: bool) -> bool {
    let col = |name: &str| header.iter().position(|h| h == name).and_then(|i| row.get(i));
    if col("status").map(String::as_str) != Some("ok") {
        return false;
    }
    // A control study records nothing: its row is the result.
    if !header.iter().any(|h| h == "recording") {
        return true;
    }
    match col("recording") {
        Some(p) if !p.is_empty() && recordings_kept => plate_io::RecordingReader::open(p).is_ok(),
        Some(p) if !p.is_empty() => {
            col("scored_h").is_some_and(|c| !c.is_empty())
                && super::shadow::alarms_path(Path::new(p)).is_file()
        }
        _ => false,
    }
}

/// Checks a header read back against the one this sweep writes.
pub fn check_header(path: &Path, found: &[String], want: &[String]) -> anyhow::Result<()> {
    if found != want {
        bail!(
            "{}: its columns ({}) are not this sweep's ({}); a different sweep wrote it",
            path.display(),
            found.join(","),
            want.join(",")
        );
    }
    Ok(())
}
