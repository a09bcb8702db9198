//! `twin calibrate`: fits the twin's parameters to a recording and writes a
//! parameter file (`twin run`'s `params_file`) and a JSON report.

use crate::cli::CalibrateArgs;
use anyhow::Context;
use plate_calib::calibrate::{CalibrateOptions, FitParam};

fn window(s: &Option<String>, flag: &str) -> anyhow::Result<Option<[f64; 2]>> {
    s.as_deref()
        .map(|w| {
            w.split_once("..")
                .and_then(|(a, b)| Some([a.trim().parse().ok()?, b.trim().parse().ok()?]))
                .filter(|[a, b]: &[f64; 2]| a < b)
                .with_context(|| format!("{flag} {w}: expected T0..T1 in seconds with T0 < T1, e.g. 0..600"))
        })
        .transpose()
}

/// Frames of the fit window the residual map averages over at most (every
/// n-th): enough for a steady RMS, and a map of every plate pixel stays a
/// second's work.
const MAP_FRAMES: usize = 800;

/// The `twin calibrate` command.
pub fn calibrate(a: CalibrateArgs) -> anyhow::Result<()> {
    let mut opts = CalibrateOptions { fit: FitParam::parse_list(&a.fit)?, ..CalibrateOptions::default() };
    opts.window_s = window(&a.window, "--window")?;
    opts.validate_s = window(&a.validate, "--validate")?;
    opts.pixels_all = a.pixels_all || a.pixels == "all";
    if let Some(g) = &a.grid {
        let (nx, ny) = crate::run::parse_grid(g)?;
        opts.grid = [nx, ny];
    }
    if let Some(p) = &a.init {
        opts.base = Some(plate_io::load_params(p)?.rig);
    }
    let report = plate_calib::calibrate::calibrate(&a.recording, &opts)?;
    plate_io::write_params(&a.output, &report.params_file)?;
    std::fs::write(&a.report, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("writing {}", a.report.display()))?;
    for w in &report.warnings {
        eprintln!("warning: {w}");
    }
    outln!(
        "{}: {} after {} iterations ({:?}) in {:.2} s; fit RMSE {:.4} K, FIT % {:.1}..{:.1}",
        a.recording.display(),
        if report.converged { "converged" } else { "NOT converged" },
        report.iterations,
        report.stop_reason,
        report.wall_s,
        report.fit.rmse_k,
        report.fit.fit_percent.iter().cloned().fold(f64::INFINITY, f64::min),
        report.fit.fit_percent.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
    );
    if let Some(s) = report.starts.iter().find(|s| s.chosen) {
        outln!(
            "start: {} (best of {} staged starts, RMSE {:.4} K on the thinned fit)",
            s.label,
            report.starts.len(),
            s.rmse_k
        );
    }
    outln!("-> {} (parameters), {} (report)", a.output.display(), a.report.display());
    if let Some(dir) = &a.plot {
        let series =
            plate_calib::calibrate::fitted_series(&a.recording, &report.params_file.rig, &opts, MAP_FRAMES)?;
        let files = crate::plot::calibration::plot_calibration(
            &a.recording,
            &report,
            &series,
            &crate::plot::PlotOptions::new(dir),
        )?;
        for f in files {
            outln!("-> {}", f.display());
        }
    }
    Ok(())
}
