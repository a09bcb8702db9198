//! `twin run`: loads every scenario first (so a typo fails before anything
//! runs), then runs them in parallel, one progress bar each.

use crate::cli::RunArgs;
use crate::progress;
use anyhow::{Context, bail};
use plate_io::recording::WriterOptions;
use plate_model::Scenario;
use plate_sim::file_recorder::FileRecorder;
use plate_sim::{RunSummary, Simulation};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// What one finished run reports.
pub struct RunReport {
    /// Scenario name.
    pub name: String,
    /// The recording written.
    pub path: PathBuf,
    /// The simulator's summary.
    pub summary: RunSummary,
    /// Wall time of the run, s.
    pub wall_s: f64,
}

/// Parses `--grid 80x80`.
pub fn parse_grid(grid: &str) -> anyhow::Result<(usize, usize)> {
    grid.split_once(['x', 'X'])
        .and_then(|(a, b)| Some((a.trim().parse::<usize>().ok()?, b.trim().parse::<usize>().ok()?)))
        .with_context(|| format!("--grid {grid}: expected NXxNY with two whole numbers, e.g. 80x80"))
}

/// `--grid 80x80` as two `--set` overrides.
pub fn grid_overrides(grid: &str) -> anyhow::Result<Vec<String>> {
    let (nx, ny) = parse_grid(grid)?;
    Ok(vec![format!("grid.nx={nx}"), format!("grid.ny={ny}")])
}

/// The `twin run` command.
pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let mut overrides = args.set.clone();
    if let Some(g) = &args.grid {
        overrides.extend(grid_overrides(g)?);
    }
    let mut scenarios = Vec::new();
    for path in &args.scenarios {
        let mut s = plate_io::load_scenario(path, &overrides)?;
        if let Some(seed) = args.seed {
            s.run.seed = seed;
        }
        scenarios.push(s);
    }
    let outputs = output_paths(&scenarios, args.output.as_deref())?;
    let writer_options = WriterOptions { frame_deflate_level: args.compress.then_some(1) };
    let stop = progress::install_ctrlc()?;
    let multi = progress::multi(args.quiet);
    let jobs =
        args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs).build()?;
    let results: Vec<anyhow::Result<RunReport>> = pool.install(|| {
        scenarios
            .par_iter()
            .zip(&outputs)
            .map(|(s, out)| {
                let bar = progress::run_bar(&multi, &s.name, s.run.duration_s);
                run_one(s, out, &writer_options, bar, stop.clone())
            })
            .collect()
    });
    let mut failed = 0;
    for r in &results {
        match r {
            Ok(rep) => print_report(rep),
            Err(e) => {
                failed += 1;
                eprintln!("error: {}", crate::error_chain(e));
            }
        }
    }
    if let Some(dir) = &args.plot {
        for rep in results.iter().flatten() {
            let out = if results.len() > 1 { dir.join(&rep.name) } else { dir.clone() };
            let files = crate::plot::plot_recording(&rep.path, &crate::plot::PlotOptions::new(out))?;
            outln!(
                "  figures: {}",
                files.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
            );
        }
    }
    if failed > 0 {
        bail!("{failed} of {} runs failed", results.len());
    }
    Ok(())
}

/// Runs one scenario into a recording; the recording is closed properly
/// whatever happens, so that everything simulated so far is kept.
pub fn run_one(
    s: &Scenario,
    out: &Path,
    options: &WriterOptions,
    bar: Option<indicatif::ProgressBar>,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<RunReport> {
    let t0 = Instant::now();
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut sim = Simulation::new(s, None).with_context(|| format!("scenario `{}`", s.name))?;
    let mut rec = FileRecorder::create(out, &sim, options, stop, true)?;
    if let Some(bar) = bar.clone() {
        rec = rec.on_progress(Box::new(move |t_s| bar.set_position(t_s as u64)));
    }
    let result = sim.run(&mut rec);
    let closed = rec.finish();
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    let summary = result.with_context(|| format!("scenario `{}` ({} kept)", s.name, out.display()))?;
    closed?;
    Ok(RunReport { name: s.name.clone(), path: out.to_owned(), summary, wall_s: t0.elapsed().as_secs_f64() })
}

fn output_paths(scenarios: &[Scenario], output: Option<&Path>) -> anyhow::Result<Vec<PathBuf>> {
    if scenarios.len() == 1 {
        let p =
            output.map_or_else(|| Path::new("out").join(format!("{}.h5", scenarios[0].name)), Path::to_owned);
        return Ok(vec![p]);
    }
    let dir = output.unwrap_or(Path::new("out"));
    if dir.extension().is_some_and(|e| e == "h5") {
        bail!("-o {}: several scenarios need an output directory, not a file", dir.display());
    }
    let mut seen = std::collections::HashSet::new();
    scenarios
        .iter()
        .map(|s| {
            if !seen.insert(s.name.clone()) {
                bail!("two scenarios are named `{}`; their recordings would overwrite each other", s.name);
            }
            Ok(dir.join(format!("{}.h5", s.name)))
        })
        .collect()
}

/// Prints a run's summary: times, speed, final point temperatures.
pub fn print_report(rep: &RunReport) {
    let s = &rep.summary;
    let rtf = if rep.wall_s > 0.0 { s.simulated_s / rep.wall_s } else { f64::INFINITY };
    outln!(
        "{}: {:.1} s simulated in {:.2} s wall ({:.0}x real time), {} frames, {} steps -> {}{}",
        rep.name,
        s.simulated_s,
        rep.wall_s,
        rtf,
        s.frames,
        s.steps,
        rep.path.display(),
        if s.stopped_early { " (stopped early; the recording holds everything up to then)" } else { "" }
    );
    outln!("  final point temperatures, deg C (noise-free; rows of patches 12-15 down to 0-3):");
    for row in (0..4).rev() {
        let cells: Vec<String> =
            (0..4).map(|c| format!("p{:<2} {:7.3}", 4 * row + c, s.final_points_c[4 * row + c])).collect();
        outln!("    {}", cells.join("   "));
    }
    if let Some(t) = s.tracking_rms_k {
        outln!("  tracking error (RMS, setpoint - point): {t:.3} K");
    }
}
