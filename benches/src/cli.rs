//! Cases 3 and 5: the `twin` binary as a subprocess. Case 3 runs the
//! paper's closed-loop step with every camera frame synthesized and
//! written to HDF5; case 5 runs a 64-scenario sweep on one and on two
//! threads.

use crate::report::{Row, Section};
use crate::timing::{best_of, fmt_s, since};
use crate::{Ctx, Res};
use std::path::Path;
use std::process::Command;
use std::time::Instant;

/// What `twin run` printed about one run.
struct RunSummary {
    simulated_s: f64,
    wall_s: f64,
    process_s: f64,
    frames: u64,
    final_points: Vec<f64>,
    tracking_rms_k: Option<f64>,
}

fn twin(ctx: &Ctx, args: &[&str]) -> Res<(String, f64)> {
    let t0 = Instant::now();
    let out = Command::new(&ctx.twin)
        .args(args)
        .current_dir(&ctx.root)
        .output()
        .map_err(|e| format!("{}: {e}", ctx.twin.display()))?;
    let process_s = since(t0);
    if !out.status.success() {
        return Err(format!(
            "twin {} failed ({}): {}",
            args.join(" "),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        )
        .into());
    }
    Ok((String::from_utf8_lossy(&out.stdout).into_owned(), process_s))
}

/// The number just before `suffix` in `line` (`... 4.30 s wall` -> 4.30).
fn number_before(line: &str, suffix: &str) -> Option<f64> {
    let head = &line[..line.find(suffix)?];
    head.rsplit([' ', '(']).next()?.parse().ok()
}

/// Parses `NAME: 1800.0 s simulated in 4.30 s wall (418x real time), 15661 frames, ...`
/// and the final point temperatures and tracking error under it.
fn parse_run(stdout: &str, process_s: f64) -> Res<RunSummary> {
    let line = stdout.lines().find(|l| l.contains(" s simulated in ")).ok_or("no summary line")?;
    let simulated_s = number_before(line, " s simulated in ").ok_or("no simulated time")?;
    let wall_s = number_before(line, " s wall").ok_or("no wall time")?;
    let frames = number_before(line, " frames").ok_or("no frame count")? as u64;
    let mut final_points = vec![f64::NAN; 16];
    for l in stdout.lines().filter(|l| l.trim_start().starts_with('p')) {
        let toks: Vec<&str> = l.split_whitespace().collect();
        for pair in toks.chunks(2) {
            if let [name, v] = pair
                && let (Some(p), Ok(v)) =
                    (name.strip_prefix('p').and_then(|p| p.parse::<usize>().ok()), v.parse())
                && p < 16
            {
                final_points[p] = v;
            }
        }
    }
    let tracking_rms_k =
        stdout.lines().find(|l| l.contains("tracking error")).and_then(|l| number_before(l, " K"));
    Ok(RunSummary { simulated_s, wall_s, process_s, frames, final_points, tracking_rms_k })
}

/// Case 3: `twin run scenarios/paper-step.toml -q -o /tmp/bench-paper-step.h5`.
pub fn paper_step(ctx: &Ctx) -> Res<Section> {
    let out = std::env::temp_dir().join("bench-paper-step.h5");
    let out_s = out.to_string_lossy().into_owned();
    let mut runs = Vec::new();
    for method in [None, Some("solver.method=reduced")] {
        let mut args = vec!["run", "scenarios/paper-step.toml", "-q", "-o", &out_s];
        if let Some(m) = method {
            args.extend(["--set", m]);
        }
        let (_, s) = best_of(ctx.sub_reps, || {
            let (stdout, process_s) = twin(ctx, &args)?;
            let s = parse_run(&stdout, process_s)?;
            Ok((s.wall_s, s))
        })?;
        runs.push((args.join(" "), s));
    }
    std::fs::remove_file(&out).ok();
    let (cn, red) = (&runs[0].1, &runs[1].1);
    let final_diff =
        cn.final_points.iter().zip(&red.final_points).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    let rms = |s: &RunSummary| s.tracking_rms_k.map_or("-".into(), |t| format!("{t:.3} K"));
    let row = |label: &str, s: &RunSummary, target: &str, met: Option<bool>, acc: String| Row {
        case: label.into(),
        twin: format!("{} frames synthesized + written", s.frames),
        twin_s: s.wall_s,
        peer: "real time".into(),
        peer_s: s.simulated_s,
        accuracy: acc,
        target: target.into(),
        met,
    };
    let rtf = cn.simulated_s / cn.wall_s;
    Ok(Section {
        title: "3. paper-step, 30 min closed loop, every camera frame synthesized and written".into(),
        rows: vec![
            row(
                "3 paper-step (CN 40x40)",
                cn,
                ">= 500x real time",
                Some(rtf >= 500.0),
                format!("tracking RMS {}", rms(cn)),
            ),
            row(
                "3 paper-step, solver.method=reduced",
                red,
                "(information)",
                None,
                format!("tracking RMS {}; final points within {final_diff:.3} K of CN", rms(red)),
            ),
        ],
        notes: runs
            .iter()
            .map(|(cmd, s)| {
                format!(
                    "`twin {cmd}`: {:.1} s simulated in {} (twin's own wall clock, from loading to closing the \
                     recording; the whole process {}), {:.0}x real time.",
                    s.simulated_s,
                    fmt_s(s.wall_s),
                    fmt_s(s.process_s),
                    s.simulated_s / s.wall_s
                )
            })
            .collect(),
    })
}

/// `summary.csv` without the columns that legitimately differ between
/// runs (wall time, recording path).
fn summary_results(dir: &Path) -> Res<Vec<String>> {
    let path = dir.join("summary.csv");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().ok_or("empty summary.csv")?.split(',').collect();
    let skip: Vec<usize> = header
        .iter()
        .enumerate()
        .filter(|(_, h)| matches!(**h, "wall_s" | "recording"))
        .map(|(i, _)| i)
        .collect();
    Ok(lines
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(i, _)| !skip.contains(i))
                .map(|(_, v)| v)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect())
}

/// Both halves of the sweep as two single-threaded `twin sweep --shard`
/// processes at once: wall time from spawning both to both exiting, s.
fn two_shards(ctx: &Ctx) -> Res<f64> {
    let t0 = Instant::now();
    let children = (1..=2)
        .map(|i| {
            let dir = std::env::temp_dir().join("plate-benches-sweep64-shards");
            Command::new(&ctx.twin)
                .args([
                    "sweep",
                    "benches/sweep64.toml",
                    "--jobs",
                    "1",
                    "--shard",
                    &format!("{i}/2"),
                    "-q",
                    "-o",
                ])
                .arg(&dir)
                .current_dir(&ctx.root)
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .map_err(|e| format!("{}: {e}", ctx.twin.display()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    for c in children {
        let out = c.wait_with_output()?;
        if !out.status.success() {
            return Err(format!(
                "twin sweep --shard failed: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            )
            .into());
        }
    }
    let wall = since(t0);
    std::fs::remove_dir_all(std::env::temp_dir().join("plate-benches-sweep64-shards")).ok();
    Ok(wall)
}

/// Case 5: `twin sweep benches/sweep64.toml --jobs 1` and `--jobs 2`.
pub fn sweep(ctx: &Ctx) -> Res<Section> {
    let mut res = Vec::new();
    for jobs in ["1", "2"] {
        let dir = std::env::temp_dir().join(format!("plate-benches-sweep64-jobs{jobs}"));
        let dir_s = dir.to_string_lossy().into_owned();
        let args = ["sweep", "benches/sweep64.toml", "--jobs", jobs, "-q", "-o", &dir_s];
        let (wall, runs) = best_of(ctx.sub_reps, || {
            let (stdout, _) = twin(ctx, &args)?;
            let line = stdout.lines().find(|l| l.contains(" runs in ")).ok_or("no sweep summary line")?;
            let runs = number_before(line, " runs in ").ok_or("no run count")?;
            let wall = number_before(line, " s wall").ok_or("no wall time")?;
            Ok((wall, runs))
        })?;
        let results = summary_results(&dir)?;
        std::fs::remove_dir_all(&dir).ok();
        res.push((args.join(" "), wall, runs, results));
    }
    let (one, two) = (&res[0], &res[1]);
    let same = one.3 == two.3 && one.3.len() as f64 == one.2;
    let speedup = (two.2 / two.1) / (one.2 / one.1);
    let (shards_s, _) = best_of(ctx.sub_reps, || Ok((two_shards(ctx)?, ())))?;
    Ok(Section {
        title: "5. 64-scenario sweep on 1 and 2 threads".into(),
        rows: vec![
            Row {
                case: "5 sweep64 (plate16 24x24, 120 s, camera on)".into(),
                twin: format!("--jobs 2, {:.2} runs/s", two.2 / two.1),
                twin_s: two.1,
                peer: format!("--jobs 1, {:.2} runs/s", one.2 / one.1),
                peer_s: one.1,
                accuracy: if same {
                    "summary.csv identical on 1 and 2 threads".into()
                } else {
                    "**summaries differ**".into()
                },
                target: "throughput near 2x".into(),
                met: Some(speedup >= 1.8),
            },
            Row {
                case: "5 sweep64, machine ceiling".into(),
                twin: "2 processes --jobs 1 (shards 1/2 + 2/2) at once".into(),
                twin_s: shards_s,
                peer: "--jobs 1, one process".into(),
                peer_s: one.1,
                accuracy: "-".into(),
                target: "(information)".into(),
                met: None,
            },
        ],
        notes: vec![
            format!("`twin {}`: {:.0} runs in {}.", one.0, one.2, fmt_s(one.1)),
            format!(
                "`twin {}`: {:.0} runs in {}; throughput ratio {speedup:.2}x.",
                two.0,
                two.2,
                fmt_s(two.1)
            ),
            "The sweep (benches/sweep64.toml): 4 conductivities x 4 loss coefficients x 4 seeds of plate16, \
             24x24 grid, 120 s, camera on, one HDF5 recording per run; wall times are \
             the sweep's own (loading to summary.csv). Met means >= 1.8x."
                .into(),
            format!(
                "Ceiling of this machine for two independent jobs: the two halves of the sweep as two \
                 single-threaded processes at the same time take {} (timed from spawning both to both \
                 exiting), {:.2}x the throughput of one process.",
                fmt_s(shards_s),
                one.1 / shards_s
            ),
        ],
    })
}
