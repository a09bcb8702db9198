//! `--calib`: how long `twin calibrate` takes on a 20-minute open-loop
//! recording at 8.7 Hz (issue 10: under 20 s, goal 5 s), with its defaults
//! (every plate pixel, the 40 x 40 reduced model) and with `--pixels
//! points`, next to `twin run` simulating the same 20 minutes on the same
//! machine in the same run (the yardstick: the ratio holds across loads
//! better than the seconds do).

use crate::Res;
use crate::timing::{best_of, fmt_s};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

/// A PRBS on every channel (0..4000 counts), 80 x 80 Crank-Nicolson truth,
/// 0.05 K noise, FFC every 180 s: the calibration study's recordings.
const SCENARIO: &str = r#"name = "calib-bench"
[grid]
nx = 80
ny = 80
[solver]
method = "crank_nicolson"
dt_s = 0.2
[camera]
noise_std_k = 0.05
ffc_interval_s = 180.0
[run]
duration_s = 1200.0
field_interval_s = 0.0
seed = 3000
[[inputs]]
kind = "prbs"
amplitude_counts = 2000
offset_counts = 2000
bit_period_s = 3.0
t_start_s = 2.0
seed = 7000
"#;

fn timed(twin: &Path, args: &[&str]) -> Res<(f64, ())> {
    let t0 = Instant::now();
    let out = Command::new(twin).args(args).stdout(Stdio::null()).stderr(Stdio::piped()).output()?;
    if !out.status.success() {
        return Err(format!("twin {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr)).into());
    }
    Ok((t0.elapsed().as_secs_f64(), ()))
}

/// Runs the bench and prints its table.
pub fn run(twin: &Path, quick: bool) -> Res<()> {
    if !twin.exists() {
        return Err(format!(
            "{} is missing: cargo build --release -p twin-cli (or set CARGO_TARGET_DIR to where it is)",
            twin.display()
        )
        .into());
    }
    let dir = std::env::temp_dir().join(format!("plate-bench-calib-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let sc = dir.join("calib-bench.toml");
    std::fs::write(&sc, SCENARIO)?;
    let (rec, fitted) = (dir.join("calib-bench.h5"), dir.join("fitted.toml"));
    let (rec_s, fitted_s, sc_s) =
        (rec.display().to_string(), fitted.display().to_string(), sc.display().to_string());
    // The JSON report goes beside the rest, not into the working directory.
    let report_s = dir.join("calibration.json").display().to_string();
    let reps = if quick { 1 } else { 3 };
    let run_args = ["run", "-q", sc_s.as_str(), "-o", rec_s.as_str()];
    let (t_run, ()) = best_of(reps, || timed(twin, &run_args))?;
    let base = [
        "calibrate",
        rec_s.as_str(),
        "--window",
        "0..900",
        "--validate",
        "900..1200",
        "-o",
        fitted_s.as_str(),
        "--report",
        report_s.as_str(),
    ];
    let (t_all, ()) = best_of(reps, || timed(twin, &base))?;
    let mut points = base.to_vec();
    points.extend(["--pixels", "points"]);
    let (t_points, ()) = best_of(reps, || timed(twin, &points))?;
    let _ = std::fs::remove_dir_all(&dir);
    println!("| what (20 min at 8.7 Hz, best of {reps}) | wall | / `twin run` |");
    println!("| --- | --- | --- |");
    println!("| `twin run` of the recording (80 x 80 CN) | {} | 1.00 |", fmt_s(t_run));
    println!(
        "| `twin calibrate` (defaults: every plate pixel, 40 x 40) | {} | {:.2} |",
        fmt_s(t_all),
        t_all / t_run
    );
    println!("| `twin calibrate --pixels points` | {} | {:.2} |", fmt_s(t_points), t_points / t_run);
    Ok(())
}
