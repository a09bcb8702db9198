//! `twin sweep merge DIR`: the shard summaries in DIR (`summary-shard-I-of-N.csv`,
//! from `--slurm`, from shards run by hand or by another scheduler) into one
//! DIR/summary.csv, rows sorted by run as a local sweep writes them. A set
//! with runs missing or present twice is refused, naming them.

use crate::sweep::summary::{self, MANIFEST};
use anyhow::{Context, bail};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The shard summaries in `dir`, sorted by name.
pub fn shard_files(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let path = entry?.path();
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if name.starts_with("summary-shard-") && name.ends_with(".csv") {
            files.push(path);
        }
    }
    files.sort();
    Ok(files)
}

/// At most `max` names, then "and K more".
fn list(names: &[String], max: usize) -> String {
    let mut s = names.iter().take(max).cloned().collect::<Vec<_>>().join(", ");
    if names.len() > max {
        s.push_str(&format!(" and {} more", names.len() - max));
    }
    s
}

/// Rows by run index.
type Rows = BTreeMap<usize, Vec<String>>;

/// Every row of the shard files, keyed by run index; refuses a header that
/// differs between files, a run index outside the sweep, and duplicates.
fn gather(dir: &Path, runs: usize, name: &str) -> anyhow::Result<(Vec<String>, Rows)> {
    let files = shard_files(dir)?;
    if files.is_empty() {
        bail!("{}: no summary-shard-*.csv to merge", dir.display());
    }
    let mut header: Option<(PathBuf, Vec<String>)> = None;
    let mut rows: BTreeMap<usize, (Vec<String>, PathBuf)> = BTreeMap::new();
    let mut dups: Vec<String> = Vec::new();
    for f in &files {
        let (h, file_rows) = summary::read_rows(f)?;
        match &header {
            None => header = Some((f.clone(), h)),
            Some((first, want)) if *want != h => bail!(
                "{}: its columns differ from {}'s; shards of different sweeps cannot be merged",
                f.display(),
                first.display()
            ),
            Some(_) => {}
        }
        for row in file_rows {
            let Some(i) = row.first().and_then(|c| c.parse::<usize>().ok()).filter(|&i| i < runs) else {
                bail!(
                    "{}: a row with run `{}`; this sweep's runs are 0 to {}",
                    f.display(),
                    row.first().map_or("", String::as_str),
                    runs.saturating_sub(1)
                );
            };
            if let Some((_, other)) = rows.get(&i) {
                dups.push(format!(
                    "{name}-{i:04} (in {} and {})",
                    other.file_name().map_or("?".into(), |n| n.to_string_lossy()),
                    f.file_name().map_or("?".into(), |n| n.to_string_lossy())
                ));
                continue;
            }
            rows.insert(i, (row, f.clone()));
        }
    }
    if !dups.is_empty() {
        bail!("{}: {} runs appear twice: {}", dir.display(), dups.len(), list(&dups, 10));
    }
    let missing: Vec<String> =
        (0..runs).filter(|i| !rows.contains_key(i)).map(|i| format!("{name}-{i:04}")).collect();
    if !missing.is_empty() {
        bail!(
            "{}: {} of {runs} runs have no row in the shard summaries: {} (rerun them: `twin sweep FILE --resume {}`)",
            dir.display(),
            missing.len(),
            list(&missing, 20),
            dir.display()
        );
    }
    let header = header.map(|(_, h)| h).unwrap_or_default();
    Ok((header, rows.into_iter().map(|(i, (r, _))| (i, r)).collect()))
}

/// Merges DIR's shard summaries into DIR/summary.csv; fails (after writing
/// it) when some runs failed, as a local sweep does.
pub fn merge(dir: &Path) -> anyhow::Result<()> {
    let m = summary::read_manifest(dir).with_context(|| format!("{} has no {MANIFEST}", dir.display()))?;
    let t0 = std::time::Instant::now();
    let (header, rows) = gather(dir, m.runs, &m.name)?;
    let status = header.iter().position(|h| h == "status");
    let failed: Vec<String> = rows
        .iter()
        .filter(|(_, r)| status.and_then(|c| r.get(c)).is_some_and(|s| s != "ok" && s != "stopped"))
        .map(|(i, _)| format!("{}-{i:04}", m.name))
        .collect();
    let out = dir.join("summary.csv");
    summary::write_sorted(&out, &header, rows.into_values().collect())?;
    outln!(
        "{}: {} runs merged from {} shard files in {:.3} s -> {}",
        m.name,
        m.runs,
        shard_files(dir)?.len(),
        t0.elapsed().as_secs_f64(),
        out.display()
    );
    if !failed.is_empty() {
        bail!("{} of {} runs failed: {}", failed.len(), m.runs, list(&failed, 20));
    }
    Ok(())
}

/// How many of the sweep's runs have a row in DIR's shard files (progress
/// of `--wait`; unreadable files count as none yet).
pub fn runs_done(dir: &Path) -> usize {
    let Ok(files) = shard_files(dir) else { return 0 };
    let mut seen = std::collections::BTreeSet::new();
    for f in files {
        if let Ok((_, rows)) = summary::read_rows(&f) {
            seen.extend(rows.iter().filter_map(|r| r.first().and_then(|c| c.parse::<usize>().ok())));
        }
    }
    seen.len()
}
