//! `plate-benches`: the plate twin against its peers, side by side in one
//! run, written as a markdown table to benches/results.md (and printed).
//!
//! ```sh
//! bash benches/peers/setup.sh && cargo run --release -p plate-benches [-- --quick]
//! ```
//!
//! Cases (benches/README.md): 1 full FV Crank-Nicolson vs scipy; 2 the
//! patch centres at camera rate vs the fastest peer; 3 the paper-step
//! scenario through `twin run`; 4 point-only prediction, reduced vs full;
//! 5 a 64-run sweep on one and two threads. Timings never gate CI.

mod calib_time;
mod camera_rate;
mod cli;
mod cn80;
mod dashboard_load;
mod mpc_step;
mod peers;
mod prbs;
mod reference;
mod report;
mod solver_timing;
mod stencil;
mod timing;
mod twin;
mod twin_step;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// Errors end the benchmark with their message.
pub type Res<T> = Result<T, Box<dyn std::error::Error>>;

/// What every case needs.
pub struct Ctx {
    /// The workspace root.
    pub root: PathBuf,
    /// The peers' interpreter (.venv/bin/python).
    pub python: PathBuf,
    /// The `twin` binary (target/release/twin).
    pub twin: PathBuf,
    /// Repetitions of in-process timings.
    pub reps: usize,
    /// Repetitions of subprocess timings (peers, `twin`).
    pub sub_reps: usize,
}

const USAGE: &str = "\
usage: plate-benches [--quick] [--cases 1,2,3,4,5] [--out FILE] [--no-build]
       plate-benches --micro [--quick]
       plate-benches --solver-timing [--quick]
       plate-benches --dashboard [--quick]
       plate-benches --mpc [--quick]
       plate-benches --calib [--quick]
       plate-benches --twin-step [--quick]

  --quick      fewer repetitions (2 in process, 1 per subprocess instead of 5 and 3)
  --cases      run only these cases (default all; the file then holds only them)
  --out FILE   where to write the markdown (default benches/results.md)
  --no-build   use target/release/twin as it is (default: cargo build --release -p twin-cli first)
  --micro      only case 2's in-process loops (reduced model, dedicated stencil), printed per
               frame; no peers, no report
  --solver-timing  only the solver's own timings (Crank-Nicolson 80x80 next to a plain faer
               Cholesky solve; the reduced model's 30-minute loop on 40x40 and 80x80), printed

  --dashboard  only the live page's cost to the detector: per-frame p50/p99 with the page on
               and off in alternate blocks of each replay, 0, 1 and 5 viewers, and a null
               (no page in either arm) (needs target/release/twin), printed
  --mpc        only the MPC's step time (filter + QP) p50/p99 over a 30-minute closed loop,
               next to the LQI's in the same run, printed (--quick: 5 minutes)
  --calib      only `twin calibrate`'s time on a 20-minute recording (defaults, and --pixels
               points) next to `twin run` of it (needs target/release/twin), printed
  --twin-step  only the work of one Python `Twin.advance(1/8.7)` (reduced model), in process:
               points every frame with the image when read, next to every frame rendered, printed

The twin binary is taken from $CARGO_TARGET_DIR/release (default target/release).

Needs the peers' venv: bash benches/peers/setup.sh";

struct Args {
    quick: bool,
    cases: Vec<u32>,
    out: Option<PathBuf>,
    build: bool,
    micro: bool,
    solver_timing: bool,
    dashboard: bool,
    mpc: bool,
    calib: bool,
    twin_step: bool,
}

fn parse_args() -> Res<Args> {
    let mut a = Args {
        quick: false,
        cases: vec![1, 2, 3, 4, 5],
        out: None,
        build: true,
        micro: false,
        solver_timing: false,
        dashboard: false,
        mpc: false,
        calib: false,
        twin_step: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        match arg.as_str() {
            "--quick" => a.quick = true,
            "--no-build" => a.build = false,
            "--micro" => a.micro = true,
            "--solver-timing" => a.solver_timing = true,
            "--dashboard" => a.dashboard = true,
            "--mpc" => a.mpc = true,
            "--calib" => a.calib = true,
            "--twin-step" => a.twin_step = true,
            "--cases" => {
                let v = it.next().ok_or("--cases needs a list, e.g. 1,3")?;
                a.cases = v
                    .split(',')
                    .map(|c| c.trim().parse().ok().filter(|n| (1..=5).contains(n)))
                    .collect::<Option<_>>()
                    .ok_or_else(|| format!("--cases {v}: expected case numbers 1..5, e.g. 1,3"))?;
            }
            "--out" => a.out = Some(it.next().ok_or("--out needs a file")?.into()),
            "-h" | "--help" => {
                println!("{USAGE}");
                std::process::exit(0);
            }
            other => return Err(format!("unknown argument `{other}`\n{USAGE}").into()),
        }
    }
    Ok(a)
}

/// A command's first line of output, or `fallback`.
fn first_line(cmd: &mut Command, fallback: &str) -> String {
    cmd.output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8_lossy(&o.stdout).lines().next().map(|l| l.trim().to_string()))
        .unwrap_or_else(|| fallback.into())
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, m)| m.trim().into())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|t| t.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

fn revision(root: &Path) -> String {
    let rev =
        first_line(Command::new("git").args(["rev-parse", "--short", "HEAD"]).current_dir(root), "unknown");
    let dirty = first_line(Command::new("git").args(["status", "--porcelain"]).current_dir(root), "");
    format!("git {rev}{}", if dirty.is_empty() { "" } else { " (with uncommitted changes)" })
}

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run() -> Res<()> {
    let args = parse_args()?;
    let t_start = Instant::now();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").canonicalize()?;
    let reps = if args.quick { 2 } else { 5 };
    if args.micro {
        let ctx = Ctx { root, python: PathBuf::new(), twin: PathBuf::new(), reps, sub_reps: 1 };
        return camera_rate::micro(&ctx);
    }
    if args.solver_timing {
        let ctx = Ctx { root, python: PathBuf::new(), twin: PathBuf::new(), reps, sub_reps: 1 };
        return solver_timing::run(&ctx);
    }
    if args.mpc {
        return mpc_step::run(&root, args.quick);
    }
    if args.twin_step {
        return twin_step::run(args.quick);
    }
    if args.calib {
        let target_dir =
            std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), PathBuf::from);
        return calib_time::run(&target_dir.join("release/twin"), args.quick);
    }
    if args.dashboard {
        let target_dir =
            std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), PathBuf::from);
        return dashboard_load::run(&target_dir.join("release/twin"), args.quick);
    }
    let python = root.join(".venv/bin/python");
    if !python.exists() {
        return Err(
            format!("{} is missing: run `bash benches/peers/setup.sh` first", python.display()).into()
        );
    }
    // Where `cargo build` below puts it: CARGO_TARGET_DIR if set.
    let target_dir = std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), PathBuf::from);
    let twin = target_dir.join("release/twin");
    if args.build {
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        eprintln!("building the twin binary (cargo build --release -p twin-cli)...");
        let status =
            Command::new(cargo).args(["build", "--release", "-p", "twin-cli"]).current_dir(&root).status()?;
        if !status.success() {
            return Err("cargo build --release -p twin-cli failed".into());
        }
    }
    if !twin.exists() {
        return Err(format!("{} is missing: cargo build --release -p twin-cli", twin.display()).into());
    }
    let ctx = Ctx { root: root.clone(), python, twin, reps, sub_reps: if args.quick { 1 } else { 3 } };

    let load_before = load_average();
    // The sweep (case 5) needs both cores and is the most sensitive to
    // other jobs on the machine: it runs first, while the load measured
    // just before still holds. The report lists the cases in order.
    let mut order = args.cases.clone();
    order.sort_by_key(|&c| (c != 5, c));
    order.dedup();
    let mut sections = Vec::new();
    for case in &order {
        eprintln!("case {case}...");
        let t0 = Instant::now();
        let sec = match case {
            1 => cn80::run(&ctx),
            2 => camera_rate::run(&ctx),
            3 => cli::paper_step(&ctx),
            4 => prbs::run(&ctx),
            _ => cli::sweep(&ctx),
        }
        .map_err(|e| format!("case {case}: {e}"))?;
        eprintln!("case {case} done in {}", timing::fmt_s(timing::since(t0)));
        sections.push((*case, sec));
    }
    sections.sort_by_key(|(c, _)| *c);
    let sections: Vec<_> = sections.into_iter().map(|(_, s)| s).collect();

    let header = report::Header {
        nproc: std::thread::available_parallelism().map_or(1, |n| n.get()),
        cpu: cpu_model(),
        date: first_line(Command::new("date").args(["-u", "+%Y-%m-%d %H:%M UTC"]), "unknown date"),
        command: std::iter::once("cargo run --release -p plate-benches --".to_string())
            .chain(std::env::args().skip(1))
            .collect::<Vec<_>>()
            .join(" ")
            .trim_end_matches(" --")
            .to_string(),
        revision: revision(&root),
        load: (load_before, load_average()),
        reps: (ctx.reps, ctx.sub_reps),
        total_s: timing::since(t_start),
    };
    let md = report::render(&header, &sections);
    print!("{md}");
    let out = args.out.unwrap_or_else(|| root.join("benches/results.md"));
    std::fs::write(&out, &md).map_err(|e| format!("{}: {e}", out.display()))?;
    eprintln!("wrote {}", out.display());
    Ok(())
}
