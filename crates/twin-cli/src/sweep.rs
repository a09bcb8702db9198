//! `twin sweep`: a base scenario expanded over parameter values and seeds.
//!
//! ```toml
//! name = "k-sweep"
//! base = "../scenarios/plate16.toml"   # relative to this file
//! combine = "grid"                      # or "zip": lists taken in step
//! seeds = [1, 2, 3]                     # default: the base scenario's seed
//! set = ["camera.noise_std_k=0.02"]     # fixed overrides for every run
//! [values]
//! "material.conductivity_w_per_m_k" = [150.0, 167.0, 190.0]
//! "losses.loss_w_per_m2_k" = [10, 15]
//! [shadow]                              # optional: a study (sweep/shadow.rs)
//! params = "fitted.toml"                # detector's parameters; adds score columns
//! keep_recordings = false               # delete each recording once scored (default true)
//! [perturb]                             # optional: random plants (sweep/perturb.rs)
//! [control]                             # optional: controllers per plant (sweep/control.rs)
//! ```
//!
//! Run i (0-based, in expansion order: keys sorted, the last key fastest,
//! seeds innermost) is named `<name>-<i:04>`. `--shard I/N` keeps the runs
//! with i mod N = I - 1; shards write `summary-shard-I-of-N.csv` with the
//! same header, so that concatenating them (minus repeated headers) and
//! sorting by `run` gives the whole sweep (`twin sweep merge DIR`, in
//! sweep/merge.rs). `--slurm` submits the shards as a job array
//! (sweep/slurm.rs); `--resume DIR` keeps the runs already complete there.

pub mod control;
mod merge;
pub mod perturb;
pub mod shadow;
mod slurm;
mod slurm_wait;
pub mod summary;

use crate::cli::{SweepArgs, SweepCommand};
use crate::progress;
use crate::run::run_one;
use anyhow::{Context, bail};
use plate_model::Scenario;
use rayon::prelude::*;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    name: Option<String>,
    base: PathBuf,
    #[serde(default)]
    combine: Combine,
    #[serde(default)]
    seeds: Vec<u64>,
    #[serde(default)]
    set: Vec<String>,
    #[serde(default)]
    values: BTreeMap<String, Vec<toml::Value>>,
    /// Each run's recording replayed through the detector and scored (sweep/shadow.rs).
    #[serde(default)]
    shadow: Option<shadow::ShadowSpec>,
    /// Parameters drawn per run from its seed (sweep/perturb.rs).
    #[serde(default)]
    perturb: Option<perturb::PerturbSpec>,
    /// Controller files run on each run's plant (sweep/control.rs).
    #[serde(default)]
    control: Option<control::ControlSpec>,
}

#[derive(Debug, Default, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case")]
enum Combine {
    #[default]
    Grid,
    Zip,
}

/// One run of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRun {
    /// Index in the whole sweep.
    pub index: usize,
    /// `(key, value)` overrides of this run, TOML literals.
    pub values: Vec<(String, String)>,
    /// Seed (None: the base scenario's).
    pub seed: Option<u64>,
}

/// Parses `I/N` (1-based).
pub fn parse_shard(s: &str) -> anyhow::Result<(usize, usize)> {
    let parsed = s.split_once('/').and_then(|(i, n)| Some((i.trim().parse().ok()?, n.trim().parse().ok()?)));
    match parsed {
        Some((i, n)) if n >= 1 && (1..=n).contains(&i) => Ok((i, n)),
        _ => bail!("--shard {s}: expected I/N with 1 <= I <= N, e.g. 2/4"),
    }
}

fn expand(f: &SweepFile, path: &Path) -> anyhow::Result<Vec<SweepRun>> {
    let keys: Vec<&String> = f.values.keys().collect();
    let lists: Vec<Vec<String>> =
        f.values.values().map(|v| v.iter().map(|x| x.to_string()).collect()).collect();
    if let Some((k, _)) = f.values.iter().find(|(_, v)| v.is_empty()) {
        bail!("{}: values.\"{k}\" is an empty list; give at least one value", path.display());
    }
    let combos: Vec<Vec<String>> = match f.combine {
        Combine::Grid => lists.iter().fold(vec![vec![]], |acc, list| {
            acc.iter()
                .flat_map(|prefix| list.iter().map(move |v| [prefix.clone(), vec![v.clone()]].concat()))
                .collect()
        }),
        Combine::Zip => {
            let n = lists.first().map_or(1, Vec::len);
            if let Some((k, v)) = f.values.iter().find(|(_, v)| v.len() != n) {
                bail!(
                    "{}: combine = \"zip\" needs lists of one length; values.\"{k}\" has {} values, the first has {n}",
                    path.display(),
                    v.len()
                );
            }
            (0..n).map(|i| lists.iter().map(|l| l[i].clone()).collect()).collect()
        }
    };
    let seeds: Vec<Option<u64>> =
        if f.seeds.is_empty() { vec![None] } else { f.seeds.iter().map(|&s| Some(s)).collect() };
    let mut runs = Vec::new();
    for combo in &combos {
        for &seed in &seeds {
            let values = keys.iter().zip(combo).map(|(k, v)| ((*k).clone(), v.clone())).collect();
            runs.push(SweepRun { index: runs.len(), values, seed });
        }
    }
    Ok(runs)
}

/// A sweep file read and expanded, every run's scenario loaded.
pub struct Plan {
    /// The sweep file, as given.
    pub path: PathBuf,
    /// The sweep's name.
    pub name: String,
    /// The swept keys, in column order.
    pub keys: Vec<String>,
    /// Every run of the whole sweep.
    pub runs: Vec<SweepRun>,
    /// The scenario of each run (same order).
    pub scenarios: Vec<Scenario>,
    /// The detector each run's recording is replayed through, if asked for.
    pub shadow: Option<shadow::Shadow>,
    /// The controllers run on each run's plant instead of one recorded run, if asked for.
    pub control: Option<control::ControlStudy>,
}

impl Plan {
    /// Reads and expands `path`; loads every run's scenario, so that a bad
    /// value fails before anything runs (or is submitted).
    pub fn load(path: &Path) -> anyhow::Result<Plan> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let file: SweepFile =
            toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let base = dir.join(&file.base);
        let name = file
            .name
            .clone()
            .unwrap_or_else(|| path.file_stem().map_or("sweep".into(), |s| s.to_string_lossy().into()));
        let mut runs = expand(&file, path)?;
        if file.shadow.is_some() && file.control.is_some() {
            bail!(
                "{}: [shadow] and [control] cannot be combined (a control study records no run)",
                path.display()
            );
        }
        if let Some(p) = &file.perturb {
            p.check(path)?;
        }
        let control = file.control.as_ref().map(|c| control::ControlStudy::load(c, path)).transpose()?;
        let mut scenarios = Vec::with_capacity(runs.len());
        for r in &mut runs {
            let mut overrides = file.set.clone();
            overrides.extend(r.values.iter().map(|(k, v)| format!("{k}={v}")));
            let index = r.index;
            let load = |overrides: &[String]| {
                plate_io::load_scenario(&base, overrides).with_context(|| format!("sweep run {index}"))
            };
            let mut s = load(&overrides)?;
            if let Some(p) = &file.perturb {
                let seed = r.seed.unwrap_or(s.run.seed);
                let (cells, drawn) = p.draw(seed, &s).with_context(|| format!("sweep run {index}"))?;
                overrides.extend(drawn);
                s = load(&overrides)?;
                r.values.extend(cells);
            }
            if let Some(seed) = r.seed {
                s.run.seed = seed;
            }
            s.name = format!("{name}-{:04}", r.index);
            if let Some(c) = &control {
                c.check(&s).with_context(|| format!("sweep run {}", r.index))?;
            }
            scenarios.push(s);
        }
        let mut keys: Vec<String> = file.values.keys().cloned().collect();
        keys.extend(file.perturb.iter().flat_map(perturb::PerturbSpec::columns));
        let shadow = file.shadow.as_ref().map(|sp| shadow::Shadow::load(sp, dir)).transpose()?;
        Ok(Plan { path: path.to_owned(), name, keys, runs, scenarios, shadow, control })
    }

    /// The summary's columns.
    pub fn header(&self) -> Vec<String> {
        if let Some(c) = &self.control {
            return summary::control_header(&self.keys, &c.columns());
        }
        let extra: &[&str] = if self.shadow.is_some() { &shadow::COLUMNS } else { &[] };
        summary::header(&self.keys, extra)
    }

    /// The summary CSV's file name for a shard (or the whole sweep).
    pub fn csv_name(shard: Option<(usize, usize)>) -> String {
        match shard {
            Some((i, n)) => format!("summary-shard-{i}-of-{n}.csv"),
            None => "summary.csv".into(),
        }
    }

    /// False when a shadow study deletes each recording once it is scored.
    pub fn recordings_kept(&self) -> bool {
        self.shadow.as_ref().is_none_or(|s| s.keep_recordings)
    }

    /// The rows already in `csv` that are complete and belong to this
    /// sweep's runs, by run index.
    pub fn complete_rows(&self, csv: &Path) -> anyhow::Result<BTreeMap<usize, Vec<String>>> {
        let mut done = BTreeMap::new();
        if !csv.exists() {
            return Ok(done);
        }
        let (header, rows) = summary::read_rows(csv)?;
        summary::check_header(csv, &header, &self.header())?;
        for row in rows {
            let Some(i) = row.first().and_then(|c| c.parse::<usize>().ok()) else { continue };
            let Some((r, s)) = self.runs.get(i).zip(self.scenarios.get(i)) else { continue };
            let id = summary::identity(r, s);
            if row.len() >= id.len()
                && row[..id.len()] == id[..]
                && summary::row_is_complete(&header, &row, self.recordings_kept())
            {
                done.insert(i, row);
            }
        }
        Ok(done)
    }
}

/// The `twin sweep` command.
pub fn sweep(args: SweepArgs) -> anyhow::Result<()> {
    if let Some(SweepCommand::Merge { dir }) = &args.command {
        return merge::merge(dir);
    }
    let Some(path) = args.sweep.clone() else { bail!("twin sweep: give a sweep file (or `merge DIR`)") };
    let plan = Plan::load(&path)?;
    if args.slurm.slurm {
        return slurm::submit(&args, &plan);
    }
    run_local(&args, &plan)
}

fn run_local(args: &SweepArgs, plan: &Plan) -> anyhow::Result<()> {
    let shard = args.shard.as_deref().map(parse_shard).transpose()?;
    let out_dir = match (&args.resume, &args.output) {
        (Some(r), Some(o)) if r != o => {
            bail!("--resume {} and -o {}: give one directory", r.display(), o.display())
        }
        (Some(d), _) | (None, Some(d)) => d.clone(),
        (None, None) => Path::new("out").join(&plan.name),
    };
    std::fs::create_dir_all(&out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let manifest =
        summary::Manifest { name: plan.name.clone(), runs: plan.runs.len(), sweep: plan.path.clone() };
    summary::write_manifest(&out_dir, &manifest)?;
    let csv_path = out_dir.join(Plan::csv_name(shard));
    let header = plan.header();
    // Resume: rows already complete are kept as they are, their runs not run again.
    let kept = if args.resume.is_some() { plan.complete_rows(&csv_path)? } else { BTreeMap::new() };
    let todo: Vec<usize> = (0..plan.runs.len())
        .filter(|&i| shard.is_none_or(|(k, n)| i % n == k - 1) && !kept.contains_key(&i))
        .collect();
    let n_shard = todo.len() + kept.len();
    // Rows go to the CSV as runs finish (a killed task keeps what it
    // finished; `--wait` counts them), then the file is rewritten sorted.
    let mut w =
        csv::Writer::from_path(&csv_path).with_context(|| format!("creating {}", csv_path.display()))?;
    w.write_record(&header)?;
    for row in kept.values() {
        w.write_record(row)?;
    }
    w.flush()?;
    let writer = Mutex::new(w);
    let stop = progress::install_ctrlc()?;
    let multi = progress::multi(args.quiet);
    let bar = progress::count_bar(&multi, todo.len());
    let jobs =
        args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs).build()?;
    let t0 = std::time::Instant::now();
    let rows: Vec<anyhow::Result<Vec<String>>> = pool.install(|| {
        todo.par_iter()
            .map(|&i| {
                let (r, s) = (&plan.runs[i], &plan.scenarios[i]);
                let out = out_dir.join(format!("{}.h5", s.name));
                let shadowed = |rep: crate::run::RunReport| match &plan.shadow {
                    Some(sh) => sh.run(&rep.path, &stop).map(|cells| summary::row(r, s, &rep, &cells)),
                    None => Ok(summary::row(r, s, &rep, &[])),
                };
                let result = match &plan.control {
                    Some(c) => run_control(c, r, s),
                    None => run_one(s, &out, &Default::default(), None, stop.clone()).and_then(shadowed),
                };
                let row = match result {
                    Ok(row) => Ok(row),
                    Err(e) => {
                        eprintln!("error: {}: {}", s.name, crate::error_chain(&e));
                        Err(e)
                    }
                };
                let line =
                    row.as_ref().map_or_else(|e| summary::error_row(r, s, e, header.len()), Clone::clone);
                let mut w = writer.lock().map_err(|_| anyhow::anyhow!("summary writer poisoned"))?;
                w.write_record(&line)
                    .and_then(|()| Ok(w.flush()?))
                    .with_context(|| format!("writing {}", csv_path.display()))?;
                if let Some(b) = &bar {
                    b.inc(1);
                }
                row.map(|_| line)
            })
            .collect()
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    drop(writer);
    let failed = rows.iter().filter(|r| r.is_err()).count();
    let mut all: Vec<Vec<String>> = kept.into_values().collect();
    for (&i, r) in todo.iter().zip(&rows) {
        all.push(match r {
            Ok(row) => row.clone(),
            Err(e) => summary::error_row(&plan.runs[i], &plan.scenarios[i], e, header.len()),
        });
    }
    summary::write_sorted(&csv_path, &header, all)?;
    let wall = t0.elapsed().as_secs_f64();
    outln!(
        "{}: {} runs in {wall:.2} s wall on {jobs} threads ({:.2} runs/s){} -> {}",
        plan.name,
        todo.len(),
        todo.len() as f64 / wall.max(1e-9),
        if n_shard > todo.len() {
            format!(", {} kept from before", n_shard - todo.len())
        } else {
            String::new()
        },
        csv_path.display()
    );
    if failed > 0 {
        bail!("{failed} of {} runs failed", todo.len());
    }
    Ok(())
}

/// A control study's row for one run (its plant): every controller's metrics.
fn run_control(c: &control::ControlStudy, r: &SweepRun, s: &Scenario) -> anyhow::Result<Vec<String>> {
    let t0 = std::time::Instant::now();
    let cells = c.run(s)?;
    Ok(summary::control_row(r, s, t0.elapsed().as_secs_f64(), &cells))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(combine: Combine) -> SweepFile {
        let mut values = BTreeMap::new();
        values.insert("a".into(), vec![toml::Value::Integer(1), toml::Value::Integer(2)]);
        values.insert("b".into(), vec![toml::Value::Float(0.5), toml::Value::Float(1.5)]);
        SweepFile {
            name: None,
            base: "x.toml".into(),
            combine,
            seeds: vec![7, 8],
            set: vec![],
            values,
            shadow: None,
            perturb: None,
            control: None,
        }
    }

    #[test]
    fn grid_expands_the_product_with_seeds_innermost() {
        let runs = expand(&file(Combine::Grid), Path::new("s.toml")).expect("expands");
        assert_eq!(runs.len(), 8);
        assert_eq!(runs[0].values, vec![("a".into(), "1".into()), ("b".into(), "0.5".into())]);
        assert_eq!((runs[0].seed, runs[1].seed), (Some(7), Some(8)));
        assert_eq!(runs[2].values[1].1, "1.5");
        assert_eq!(runs[7].values, vec![("a".into(), "2".into()), ("b".into(), "1.5".into())]);
    }

    #[test]
    fn zip_takes_lists_in_step_and_shards_partition_the_runs() {
        let runs = expand(&file(Combine::Zip), Path::new("s.toml")).expect("expands");
        assert_eq!(runs.len(), 4);
        assert_eq!(runs[2].values, vec![("a".into(), "2".into()), ("b".into(), "1.5".into())]);
        let (i, n) = parse_shard("2/3").expect("valid");
        let mut all: Vec<usize> = Vec::new();
        for k in 1..=n {
            all.extend(runs.iter().filter(|r| r.index % n == k - 1).map(|r| r.index));
        }
        all.sort();
        assert_eq!(all, vec![0, 1, 2, 3]);
        assert_eq!(i, 2);
        assert!(parse_shard("0/3").is_err() && parse_shard("4/3").is_err() && parse_shard("x").is_err());
    }
}
