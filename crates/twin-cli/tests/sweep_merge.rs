//! `twin sweep merge DIR` and `[shadow]` studies, without Slurm: shards run
//! by hand merge into the local sweep's summary; a missing or duplicated run
//! is refused by name; a shadowed sweep scores each run's alarms.

use assert_cmd::Command;
use plate_test_kit::root;
use predicates::prelude::*;
use std::path::{Path, PathBuf};

fn twin() -> Command {
    let mut c = Command::cargo_bin("twin").expect("twin binary");
    c.current_dir(root());
    c
}

fn sweep_file(dir: &Path, extra: &str, base: &str, set: &str, seeds: &str) -> PathBuf {
    let path = dir.join("s.toml");
    let text = format!(
        "name = \"s\"\nbase = {:?}\nseeds = [{seeds}]\nset = [{set}]\n{extra}",
        root().join(base).display().to_string()
    );
    std::fs::write(&path, text).expect("write sweep");
    path
}

/// Rows without wall_s (differs between runs).
fn rows(path: &Path) -> Vec<Vec<String>> {
    let mut rd = csv::Reader::from_path(path).expect("csv");
    let h: Vec<String> = rd.headers().expect("header").iter().map(String::from).collect();
    let wall = h.iter().position(|c| c == "wall_s").expect("wall_s");
    let mut out = vec![h];
    for r in rd.records() {
        let mut r: Vec<String> = r.expect("row").iter().map(String::from).collect();
        r[wall].clear();
        out.push(r);
    }
    out
}

#[test]
fn shards_by_hand_merge_into_the_local_summary_and_gaps_or_twins_are_refused() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let set = "\"grid.nx=10\", \"grid.ny=10\", \"run.duration_s=20\", \"run.field_times_s=[]\"";
    let sweep = sweep_file(tmp.path(), "", "scenarios/plate16.toml", set, "1, 2, 3, 4, 5");
    let out = tmp.path().join("out");
    twin().arg("sweep").arg(&sweep).args(["-q", "-o"]).arg(&out).assert().success();
    let local = rows(&out.join("summary.csv"));
    std::fs::remove_file(out.join("summary.csv")).expect("rm");
    for k in 1..=2 {
        twin()
            .arg("sweep")
            .arg(&sweep)
            .args(["-q", "--shard", &format!("{k}/3"), "-o"])
            .arg(&out)
            .assert()
            .success();
    }
    twin()
        .args(["sweep", "merge"])
        .arg(&out)
        .assert()
        .failure()
        .stderr(predicate::str::contains("1 of 5 runs have no row in the shard summaries: s-0002"));
    twin().arg("sweep").arg(&sweep).args(["-q", "--shard", "3/3", "-o"]).arg(&out).assert().success();
    twin().args(["sweep", "merge"]).arg(&out).assert().success();
    assert_eq!(rows(&out.join("summary.csv")), local, "merged shards differ from the local sweep");
    // A shard of another split covers runs already there.
    twin().arg("sweep").arg(&sweep).args(["-q", "--shard", "1/2", "-o"]).arg(&out).assert().success();
    twin().args(["sweep", "merge"]).arg(&out).assert().failure().stderr(predicate::str::contains(
        "3 runs appear twice: s-0000 (in summary-shard-1-of-2.csv and summary-shard-1-of-3.csv)",
    ));
}

#[test]
fn a_shadowed_sweep_scores_each_runs_alarms_against_its_labels() {
    let tmp = tempfile::tempdir().expect("tempdir");
    // The scenario's rig is the nominal one: an empty parameter file is its truth.
    std::fs::write(tmp.path().join("nominal.toml"), "name = \"nominal\"\n").expect("params");
    let set = "\"grid.nx=24\", \"grid.ny=24\", \"run.duration_s=560\", \"run.field_interval_s=0\"";
    let sweep =
        sweep_file(tmp.path(), "[shadow]\nparams = \"nominal.toml\"\n", "scenarios/faults.toml", set, "1");
    let out = tmp.path().join("out");
    twin().arg("sweep").arg(&sweep).args(["-q", "-o"]).arg(&out).assert().success();
    let r = rows(&out.join("summary.csv"));
    let col = |name: &str| r[0].iter().position(|c| c == name).unwrap_or_else(|| panic!("no column {name}"));
    // faults.toml: module 5 degraded from 300 to 500 s, then no fault until 650 s.
    assert_eq!(r[1][col("detected")], "1", "{r:?}");
    assert_eq!(r[1][col("isolated")], "1", "{r:?}");
    assert_eq!(r[1][col("false_alarms")], "0", "{r:?}");
    let delay: f64 = r[1][col("median_delay_s")].parse().expect("delay");
    assert!(delay > 0.0 && delay < 30.0, "delay {delay}");
    assert!(out.join("s-0000-alarms.jsonl").exists());
}

#[test]
fn a_study_that_deletes_its_recordings_keeps_scores_and_alarms_and_resumes_from_them() {
    let tmp = tempfile::tempdir().expect("tempdir");
    std::fs::write(tmp.path().join("nominal.toml"), "name = \"nominal\"\n").expect("params");
    let set = "\"grid.nx=12\", \"grid.ny=12\", \"run.duration_s=40\", \"run.field_times_s=[]\"";
    let shadow = "[shadow]\nparams = \"nominal.toml\"\nkeep_recordings = false\n";
    let sweep = sweep_file(tmp.path(), shadow, "scenarios/plate16.toml", set, "1, 2");
    let out = tmp.path().join("out");
    twin().arg("sweep").arg(&sweep).args(["-q", "-o"]).arg(&out).assert().success();
    let r = rows(&out.join("summary.csv"));
    let col = |name: &str| r[0].iter().position(|c| c == name).unwrap_or_else(|| panic!("no column {name}"));
    for (k, row) in r[1..].iter().enumerate() {
        assert_eq!(row[col("status")], "ok", "{row:?}");
        assert!(row[col("scored_h")].parse::<f64>().expect("scored_h") > 0.0, "{row:?}");
        assert!(!out.join(format!("s-000{k}.h5")).exists(), "run {k}'s recording was kept");
        assert!(out.join(format!("s-000{k}-alarms.jsonl")).is_file(), "run {k}'s alarms are gone");
    }
    // Resume: scored rows with their alarms are complete without a recording;
    // a run whose alarms went missing is run (and scored) again.
    std::fs::remove_file(out.join("s-0001-alarms.jsonl")).expect("rm alarms");
    twin()
        .arg("sweep")
        .arg(&sweep)
        .arg("--resume")
        .arg(&out)
        .assert()
        .success()
        .stdout(predicate::str::contains("1 runs").and(predicate::str::contains("1 kept from before")));
    assert!(out.join("s-0001-alarms.jsonl").is_file());
    assert_eq!(rows(&out.join("summary.csv")), r, "the resumed summary differs");
}
