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
//! ```
//!
//! Run i (0-based, in expansion order: keys sorted, the last key fastest,
//! seeds innermost) is named `<name>-<i:04>`. `--shard I/N` keeps the runs
//! with i mod N = I - 1; shards write `summary-shard-I-of-N.csv` with the
//! same header, so that concatenating them (minus repeated headers) and
//! sorting by `run` gives the whole sweep.

use crate::cli::SweepArgs;
use crate::progress;
use crate::run::run_one;
use anyhow::{Context, bail};
use plate_model::N_PATCHES;
use rayon::prelude::*;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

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

/// The `twin sweep` command.
pub fn sweep(args: SweepArgs) -> anyhow::Result<()> {
    let text =
        std::fs::read_to_string(&args.sweep).with_context(|| format!("reading {}", args.sweep.display()))?;
    let file: SweepFile =
        toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", args.sweep.display()))?;
    let dir = args.sweep.parent().unwrap_or(Path::new("."));
    let base = dir.join(&file.base);
    let name = file
        .name
        .clone()
        .unwrap_or_else(|| args.sweep.file_stem().map_or("sweep".into(), |s| s.to_string_lossy().into()));
    let mut runs = expand(&file, &args.sweep)?;
    let shard = args.shard.as_deref().map(parse_shard).transpose()?;
    if let Some((i, n)) = shard {
        runs.retain(|r| r.index % n == i - 1);
    }
    // Load every run's scenario first: a bad value fails before anything runs.
    let mut scenarios = Vec::with_capacity(runs.len());
    for r in &runs {
        let mut overrides = file.set.clone();
        overrides.extend(r.values.iter().map(|(k, v)| format!("{k}={v}")));
        let mut s =
            plate_io::load_scenario(&base, &overrides).with_context(|| format!("sweep run {}", r.index))?;
        if let Some(seed) = r.seed {
            s.run.seed = seed;
        }
        s.name = format!("{name}-{:04}", r.index);
        scenarios.push(s);
    }
    let out_dir = args.output.clone().unwrap_or_else(|| Path::new("out").join(&name));
    std::fs::create_dir_all(&out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let stop = progress::install_ctrlc()?;
    let multi = progress::multi(args.quiet);
    let bar = progress::count_bar(&multi, scenarios.len());
    let jobs =
        args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs).build()?;
    let t0 = std::time::Instant::now();
    let results: Vec<_> = pool.install(|| {
        scenarios
            .par_iter()
            .map(|s| {
                let r = run_one(
                    s,
                    &out_dir.join(format!("{}.h5", s.name)),
                    &Default::default(),
                    None,
                    stop.clone(),
                );
                if let Some(b) = &bar {
                    b.inc(1);
                }
                r
            })
            .collect()
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let csv_name = match shard {
        Some((i, n)) => format!("summary-shard-{i}-of-{n}.csv"),
        None => "summary.csv".into(),
    };
    let csv_path = out_dir.join(csv_name);
    let mut w =
        csv::Writer::from_path(&csv_path).with_context(|| format!("creating {}", csv_path.display()))?;
    let keys: Vec<String> = file.values.keys().cloned().collect();
    let mut header = vec!["run".to_string(), "name".into(), "seed".into()];
    header.extend(keys.iter().cloned());
    header.extend(["status", "simulated_s", "wall_s", "final_mean_c"].map(String::from));
    header.extend((0..N_PATCHES).map(|p| format!("final_p{p}_c")));
    header.extend(["peak_max_c", "tracking_rms_k", "pumped_heat_j", "recording"].map(String::from));
    w.write_record(&header)?;
    let mut failed = 0;
    for ((r, s), res) in runs.iter().zip(&scenarios).zip(&results) {
        let mut row = vec![r.index.to_string(), s.name.clone(), s.run.seed.to_string()];
        row.extend(r.values.iter().map(|(_, v)| v.clone()));
        match res {
            Ok(rep) => {
                let f = rep.summary.final_points_c;
                row.push(if rep.summary.stopped_early { "stopped" } else { "ok" }.into());
                row.push(format!("{:.3}", rep.summary.simulated_s));
                row.push(format!("{:.3}", rep.wall_s));
                row.push(format!("{:.4}", f.iter().sum::<f64>() / N_PATCHES as f64));
                row.extend(f.iter().map(|v| format!("{v:.4}")));
                row.push(format!(
                    "{:.4}",
                    rep.summary.peak_points_c.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
                ));
                row.push(rep.summary.tracking_rms_k.map_or(String::new(), |t| format!("{t:.4}")));
                row.push(format!("{:.2}", rep.summary.pumped_heat_j));
                row.push(rep.path.display().to_string());
            }
            Err(e) => {
                failed += 1;
                eprintln!("error: {}: {e:#}", s.name);
                row.push(format!("error: {e}"));
                row.resize(header.len(), String::new());
            }
        }
        w.write_record(&row)?;
    }
    w.flush()?;
    let wall = t0.elapsed().as_secs_f64();
    outln!(
        "{name}: {} runs in {wall:.2} s wall on {jobs} threads ({:.2} runs/s) -> {}",
        runs.len(),
        runs.len() as f64 / wall.max(1e-9),
        csv_path.display()
    );
    if failed > 0 {
        bail!("{failed} of {} runs failed", runs.len());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(combine: Combine) -> SweepFile {
        let mut values = BTreeMap::new();
        values.insert("a".into(), vec![toml::Value::Integer(1), toml::Value::Integer(2)]);
        values.insert("b".into(), vec![toml::Value::Float(0.5), toml::Value::Float(1.5)]);
        SweepFile { name: None, base: "x.toml".into(), combine, seeds: vec![7, 8], set: vec![], values }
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
