//! `twin sweep --slurm` against a real Slurm (scripts/slurm-local.sh up).
//! With TWIN_SLURM_TESTS=1 (set by .ci/run) Slurm is required and a missing
//! one fails the tests; otherwise they print "skipped: no Slurm" and return.

use assert_cmd::Command;
use plate_test_kit::root;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn twin() -> Command {
    let mut c = Command::cargo_bin("twin").expect("twin binary");
    c.current_dir(root());
    c
}

/// Whether a Slurm controller answers; panics when one is required.
fn slurm_up(test: &str) -> bool {
    let ok = std::process::Command::new("sinfo").arg("-h").output().is_ok_and(|o| o.status.success());
    if !ok {
        if std::env::var("TWIN_SLURM_TESTS").is_ok_and(|v| v == "1") {
            panic!("TWIN_SLURM_TESTS=1 but sinfo fails: start Slurm with scripts/slurm-local.sh up");
        }
        eprintln!(
            "{test}: skipped: no Slurm (scripts/slurm-local.sh up; TWIN_SLURM_TESTS=1 makes this fail)"
        );
    }
    ok
}

/// Summary rows as cells, without wall_s and with recordings by file name:
/// the two columns that differ between two directories and two runs.
fn comparable(csv_path: &Path) -> Vec<Vec<String>> {
    let mut rd = csv::Reader::from_path(csv_path).expect("summary");
    let header: Vec<String> = rd.headers().expect("header").iter().map(String::from).collect();
    let mut rows = vec![header.clone()];
    for rec in rd.records() {
        let rec = rec.expect("row");
        rows.push(
            header
                .iter()
                .zip(rec.iter())
                .filter(|(h, _)| *h != "wall_s")
                .map(
                    |(h, v)| {
                        if h == "recording" {
                            v.rsplit('/').next().unwrap_or("").to_owned()
                        } else {
                            v.into()
                        }
                    },
                )
                .collect(),
        );
    }
    rows
}

fn small_sweep(dir: &Path, name: &str, runs: usize, duration_s: f64) -> PathBuf {
    let path = dir.join(format!("{name}.toml"));
    let seeds: Vec<String> = (1..=runs).map(|s| s.to_string()).collect();
    let text = format!(
        "name = \"{name}\"\nbase = {:?}\nseeds = [{}]\nset = [\"grid.nx=24\", \"grid.ny=24\", \"run.duration_s={duration_s}\", \"run.field_times_s=[]\"]\n",
        root().join("scenarios/plate16.toml").display().to_string(),
        seeds.join(", ")
    );
    std::fs::write(&path, text).expect("write sweep");
    path
}

/// A Slurm test's start: `None` (said why, or panics when Slurm is
/// required) without a Slurm, else a temporary directory with a
/// [`small_sweep`] in it and the sweep's output directory `out` beside it.
fn slurm_sweep(
    test: &str,
    name: &str,
    runs: usize,
    duration_s: f64,
) -> Option<(tempfile::TempDir, PathBuf, PathBuf)> {
    if !slurm_up(test) {
        return None;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let sweep = small_sweep(tmp.path(), name, runs, duration_s);
    let out = tmp.path().join("out");
    Some((tmp, sweep, out))
}

/// The submitted array's record, `slurm/jobs.toml` under `out`.
fn read_jobs(out: &Path) -> toml::Value {
    toml::from_str(&std::fs::read_to_string(out.join("slurm/jobs.toml")).expect("jobs.toml")).expect("toml")
}

fn rows_in(path: &Path) -> usize {
    std::fs::read_to_string(path).map_or(0, |t| t.lines().count().saturating_sub(1))
}

/// Rows whose status is `ok` (a task stopped by the scheduler's TERM writes
/// its unfinished runs as `stopped`).
fn ok_rows_in(path: &Path) -> usize {
    std::fs::read_to_string(path).map_or(0, |t| t.lines().filter(|l| l.contains(",ok,")).count())
}

fn until(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn sweep64_through_slurm_equals_the_local_sweep() {
    if !slurm_up("sweep64_through_slurm_equals_the_local_sweep") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let (local, slurm) = (tmp.path().join("local"), tmp.path().join("slurm"));
    twin().args(["sweep", "benches/sweep64.toml", "--jobs", "2", "-q", "-o"]).arg(&local).assert().success();
    twin()
        .args(["sweep", "benches/sweep64.toml", "--slurm", "--wait", "--tasks", "4", "-q", "-o"])
        .arg(&slurm)
        .assert()
        .success();
    let (a, b) = (comparable(&local.join("summary.csv")), comparable(&slurm.join("summary.csv")));
    assert_eq!(a.len(), 65);
    assert_eq!(a, b, "the merged summary differs from the local one");
    for i in 0..4 {
        assert!(slurm.join(format!("slurm/task-{i}.log")).exists(), "task-{i}.log");
    }
    assert!(!slurm.join("slurm/task-4.log").exists());
}

#[test]
fn a_task_killed_mid_run_is_resumed_without_redoing_finished_runs() {
    let Some((_tmp, sweep, out)) =
        slurm_sweep("a_task_killed_mid_run_is_resumed_without_redoing_finished_runs", "kill", 6, 600.0)
    else {
        return;
    };
    twin()
        .arg("sweep")
        .arg(&sweep)
        .args(["--slurm", "--tasks", "2", "-q", "-o"])
        .arg(&out)
        .assert()
        .success();
    let jobs = read_jobs(&out);
    let array = jobs["array_job"].as_integer().expect("array id");
    let (shard1, shard2) = (out.join("summary-shard-1-of-2.csv"), out.join("summary-shard-2-of-2.csv"));
    // Kill task 1 once it has finished one of its three runs.
    until("task 1's first run", Duration::from_secs(120), || ok_rows_in(&shard2) >= 1);
    let status = std::process::Command::new("scancel").arg(format!("{array}_1")).status().expect("scancel");
    assert!(status.success());
    until("task 0 to finish", Duration::from_secs(120), || {
        out.join("summary-shard-1-of-2.csv").exists()
            && rows_in(&shard1) == 3
            && std::fs::read_to_string(out.join("slurm/task-0.log")).is_ok_and(|t| t.contains("runs in"))
    });
    std::thread::sleep(Duration::from_secs(1));
    let done_before = ok_rows_in(&shard2);
    assert!(done_before < 3, "task 1 finished before it was killed; the test needs longer runs");
    let kept: Vec<(PathBuf, std::time::SystemTime)> = (0..6)
        .map(|i| out.join(format!("kill-{i:04}.h5")))
        .filter(|p| p.exists())
        .map(|p| (p.clone(), std::fs::metadata(&p).and_then(|m| m.modified()).expect("mtime")))
        .collect();
    twin()
        .arg("sweep")
        .arg(&sweep)
        .args(["--slurm", "--wait", "-q", "--resume"])
        .arg(&out)
        .assert()
        .success();
    let jobs = read_jobs(&out);
    assert_eq!(jobs["indices"].as_array().map(Vec::len), Some(1), "only task 1 resubmitted: {jobs}");
    let rows = comparable(&out.join("summary.csv"));
    assert_eq!(rows.len(), 7);
    assert!(rows[1..].iter().all(|r| r[3] == "ok"), "{rows:?}");
    // Shard 1's runs (0, 2, 4) and task 1's finished ones were not run again.
    let unchanged = kept
        .iter()
        .filter(|(p, t)| std::fs::metadata(p).and_then(|m| m.modified()).is_ok_and(|m| m == *t))
        .count();
    assert!(unchanged >= 3 + done_before, "{unchanged} recordings untouched, want >= {}", 3 + done_before);
}

#[test]
fn a_failing_task_makes_wait_fail_naming_its_log() {
    let Some((_tmp, sweep, out)) =
        slurm_sweep("a_failing_task_makes_wait_fail_naming_its_log", "fail", 4, 20.0)
    else {
        return;
    };
    // Run 1 (shard 2, array task 1) cannot create its recording: a directory is in the way.
    std::fs::create_dir_all(out.join("fail-0001.h5")).expect("mkdir");
    let assert = twin()
        .arg("sweep")
        .arg(&sweep)
        .args(["--slurm", "--wait", "--tasks", "2", "-q", "-o"])
        .arg(&out)
        .assert()
        .failure();
    let stderr = String::from_utf8_lossy(&assert.get_output().stderr).into_owned();
    let log = out.join("slurm/task-1.log");
    assert!(
        stderr.contains(&format!("array task 1 FAILED (exit code 1:0): see {}", log.display())),
        "{stderr}"
    );
    assert!(!out.join("summary.csv").exists(), "no merge after a failed task");
}
