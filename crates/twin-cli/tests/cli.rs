//! The `twin` binary as a user runs it: run, info, sweep, bad input.

use assert_cmd::Command;
use plate_test_kit::root;
use predicates::prelude::*;

fn twin() -> Command {
    let mut c = Command::cargo_bin("twin").expect("binary");
    c.current_dir(root());
    c
}

#[test]
fn run_writes_a_recording_that_info_reads_back() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("p16.h5");
    twin()
        .args(["run", "scenarios/plate16.toml", "--grid", "20x20", "--set", "run.duration_s=29.9", "--set"])
        .arg("run.field_times_s=[10.0, 29.9]")
        .arg("-o")
        .arg(&out)
        .assert()
        .success()
        .stdout(predicate::str::contains("plate16: 29.9 s simulated"))
        .stdout(predicate::str::contains("real time"))
        .stdout(predicate::str::contains("p0 "));
    twin()
        .arg("info")
        .arg(&out)
        .assert()
        .success()
        .stdout(predicate::str::contains("recording from `twin`"))
        .stdout(predicate::str::contains("frames: 261"))
        .stdout(predicate::str::contains("field: 2 snapshots of 20 x 20 cells"))
        .stdout(predicate::str::contains("mirrored in y"));
}

#[test]
fn info_reads_a_recording_written_by_another_program() {
    let sample = root().join("../shared/samples/foreign-rig-sample.h5");
    twin()
        .arg("info")
        .arg(&sample)
        .assert()
        .success()
        .stdout(predicate::str::contains("frames: 954"))
        .stdout(predicate::str::contains("3 dropped by frame_id"))
        .stdout(predicate::str::contains("peltier_degraded"));
}

#[test]
fn info_fails_clearly_on_a_file_that_is_not_a_recording() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = dir.path().join("x.h5");
    std::fs::write(&p, b"not hdf5 at all").expect("write");
    twin()
        .arg("info")
        .arg(&p)
        .assert()
        .failure()
        .stderr(predicate::str::contains("x.h5"))
        .stderr(predicate::str::contains("HDF5"));
}

#[test]
fn a_bad_scenario_fails_before_anything_runs_naming_file_line_and_key() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = dir.path().join("bad.toml");
    std::fs::write(&p, "[material]\nconductivity_w_per_m_k = -1.0\n").expect("write");
    twin().arg("run").arg(&p).arg("-o").arg(dir.path().join("o.h5")).assert().failure().stderr(
        predicate::str::contains(
            "bad.toml:2: `material.conductivity_w_per_m_k` is -1; allowed: a finite number > 0",
        ),
    );
    assert!(!dir.path().join("o.h5").exists(), "nothing is written for a bad scenario");
    twin()
        .args(["run", "scenarios/plate16.toml", "--grid", "80by80"])
        .assert()
        .failure()
        .stderr(predicate::str::contains("--grid 80by80"));
}

#[test]
fn sweep_runs_a_grid_in_parallel_and_shards_split_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let sweep = dir.path().join("k.toml");
    let base = root().join("scenarios/plate16.toml");
    std::fs::write(
        &sweep,
        format!(
            "name = \"k\"\nbase = {:?}\nseeds = [1, 2]\nset = [\"grid.nx=10\", \"grid.ny=10\", \"run.duration_s=20\", \"run.field_times_s=[]\"]\n[values]\n\"material.conductivity_w_per_m_k\" = [120.0, 200.0]\n",
            base.display().to_string()
        ),
    )
    .expect("write");
    let out = dir.path().join("out");
    twin().arg("sweep").arg(&sweep).arg("-o").arg(&out).args(["--jobs", "2"]).assert().success();
    let csv = std::fs::read_to_string(out.join("summary.csv")).expect("summary");
    assert_eq!(csv.lines().count(), 5, "{csv}");
    assert!(
        csv.lines()
            .next()
            .is_some_and(|h| h.starts_with("run,name,seed,material.conductivity_w_per_m_k,status"))
    );
    assert!(out.join("k-0003.h5").exists());
    twin().arg("sweep").arg(&sweep).arg("-o").arg(&out).args(["--shard", "2/2"]).assert().success();
    let shard = std::fs::read_to_string(out.join("summary-shard-2-of-2.csv")).expect("shard summary");
    let runs: Vec<&str> = shard.lines().skip(1).map(|l| l.split(',').next().unwrap_or("")).collect();
    assert_eq!(runs, vec!["1", "3"]);
}

#[test]
fn tune_checks_the_papers_gains_and_writes_a_controller_a_scenario_accepts() {
    twin()
        .args(["tune", "validation/paper/table2.json", "--check", "validation/paper/paper-pi.toml"])
        .assert()
        .success()
        .stdout(predicate::str::contains("| 16 | 83.33 | 4.45 |"))
        .stdout(predicate::str::contains(", inf] |"));
    let dir = tempfile::tempdir().expect("tempdir");
    let pi = dir.path().join("pi.toml");
    let out = twin()
        .args(["tune", "validation/paper/table2.json", "--horizon-s", "200", "-o"])
        .arg(&pi)
        .assert()
        .success()
        .stdout(predicate::str::contains("| 1 |"))
        .stdout(predicate::str::contains("closed loop on the twin (nominal rig)"))
        .get_output()
        .stdout
        .clone();
    // The closed-loop table: 16 rows, each settled (a number, not "> 200")
    // with a final error under 0.1 K.
    let text = String::from_utf8(out).expect("utf-8");
    let table = text.split("closed loop on the twin").nth(1).expect("closed-loop table");
    let rows: Vec<Vec<&str>> = table
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| ch"))
        .map(|l| l.split('|').map(str::trim).collect())
        .collect();
    assert_eq!(rows.len(), 16, "{table}");
    for r in &rows {
        assert!(r[3].parse::<f64>().is_ok(), "settled: {r:?}");
        let e: f64 = r[5].parse().expect("final error");
        assert!(e.abs() < 0.1, "final error {e} K: {r:?}");
    }
    // The written section is a scenario's [controller]: it loads and validates.
    let scenario = dir.path().join("s.toml");
    std::fs::write(&scenario, std::fs::read_to_string(&pi).expect("pi.toml")).expect("write");
    let s = plate_io::load_scenario(&scenario, &[]).expect("a valid scenario");
    let c = s.controller.expect("controller");
    assert!(c.kp_percent_per_k.values().iter().all(|&k| k > 0.0));
}

#[test]
fn calibrate_recovers_conductivity_from_a_recording_and_run_accepts_the_fit() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rec = dir.path().join("cal.h5");
    twin()
        .args(["run", "benches/prbs30.toml", "-q", "--grid", "24x24", "--set", "run.duration_s=300"])
        .args(["--set", "material.conductivity_w_per_m_k=150", "--set", "solver.dt_s=0.1", "-o"])
        .arg(&rec)
        .assert()
        .success();
    let fitted = dir.path().join("fitted.toml");
    let report = dir.path().join("cal.json");
    twin()
        .arg("calibrate")
        .arg(&rec)
        .args(["--grid", "24x24", "--fit", "conductivity,gain", "-o"])
        .arg(&fitted)
        .arg("--report")
        .arg(&report)
        .arg("--plot")
        .arg(dir.path().join("plots"))
        .assert()
        .success()
        .stdout(predicate::str::contains("converged"));
    // The figures of --plot: PNGs of the default size (their content is
    // checked by plate-calib's fitted_series test and by eye).
    for name in [
        "calibration_points.png",
        "calibration_residuals.png",
        "calibration_residual_rms.png",
        "calibration_residual_mean.png",
    ] {
        let png = std::fs::read(dir.path().join("plots").join(name)).expect(name);
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{name} is not a PNG");
        let (w, h) = (
            u32::from_be_bytes(png[16..20].try_into().expect("width")),
            u32::from_be_bytes(png[20..24].try_into().expect("height")),
        );
        assert_eq!((w, h), (1600, 1000), "{name}");
    }
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).expect("report")).expect("json");
    let k = r["parameters"]["conductivity_w_per_m_k"]["value"].as_f64().expect("k");
    assert!((k - 150.0).abs() < 3.0, "fitted k {k}, truth 150");
    // By default every pixel on the plate is fitted, not only the 16 points.
    let outputs = r["outputs"].as_u64().expect("outputs");
    assert!(outputs > 100, "the default fits the plate's pixel blocks too: {outputs} outputs");
    let scen = dir.path().join("s.toml");
    std::fs::write(&scen, "params_file = \"fitted.toml\"\n[run]\nduration_s = 5.0\n").expect("write");
    twin().arg("run").arg(&scen).arg("-q").arg("-o").arg(dir.path().join("o.h5")).assert().success();
    twin()
        .arg("calibrate")
        .arg(&rec)
        .args(["--fit", "conductivity,wobble"])
        .assert()
        .failure()
        .stderr(predicate::str::contains("wobble"));
}

/// `twin control design --disturbance` reaches the filter's design (the
/// file's [design] says it, and the gain differs from the default's), and a
/// drift the filter cannot use is refused with the key named.
#[test]
fn control_design_takes_the_disturbance_drift_and_refuses_a_bad_one() {
    let dir = tempfile::tempdir().expect("tempdir");
    let design = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        twin()
            .args(["control", "design", "--scenario", "scenarios/paper-step.toml"])
            .args(extra)
            .arg("-o")
            .arg(&out)
            .assert()
            .success();
        std::fs::read_to_string(out).expect("controller file")
    };
    let fast = design("fast.toml", &["--disturbance", "0.02"]);
    let default = design("default.toml", &[]);
    assert!(fast.contains("disturbance_w_per_sqrt_s = 0.02"), "{fast}");
    assert!(default.contains("disturbance_w_per_sqrt_s = 0.002"), "{default}");
    let kalman = |f: &str| f[f.find("[kalman]").expect("[kalman]")..].to_string();
    assert_ne!(kalman(&fast), kalman(&default), "the filter's gain ignores --disturbance");
    twin()
        .args(["control", "design", "--scenario", "scenarios/paper-step.toml", "--disturbance", "0", "-o"])
        .arg(dir.path().join("bad.toml"))
        .assert()
        .failure()
        .stderr(predicate::str::contains(
            "design.disturbance_w_per_sqrt_s` = 0; allowed: a finite value > 0",
        ));
}

/// `--band-fraction` and `--band-disturbance` go into the MPC's options,
/// with the band filter's gain, and the design says where the band
/// starts on the design rig; a fraction out of range is refused by name.
#[test]
fn control_design_feeds_the_filter_pixel_blocks() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("blocks.toml");
    twin()
        .args(["control", "design", "--scenario", "scenarios/paper-step.toml", "--filter-blocks", "8", "-o"])
        .arg(&out)
        .assert()
        .success()
        .stdout(
            predicate::str::contains("filter: the means of")
                .and(predicate::str::contains("of the 80 x 60 image")),
        );
    let file = std::fs::read_to_string(&out).expect("controller file");
    for key in ["filter_block_px = 8", "[kalman.blocks]", "block_rows = [["] {
        assert!(file.contains(key), "{key} missing from {file}");
    }
    twin()
        .args(["control", "design", "--scenario", "scenarios/paper-step.toml", "--filter-blocks", "0", "-o"])
        .arg(dir.path().join("bad.toml"))
        .assert()
        .failure()
        .stderr(predicate::str::contains("design.filter_block_px"));
    // A block-fed MPC keeps the points' residual for its targets (over 60 s
    // unless told), and refuses a negative time constant.
    let mpc = ["control", "design", "--kind", "mpc", "--scenario", "scenarios/paper-step.toml"];
    twin()
        .args(mpc)
        .args(["--filter-blocks", "8", "--filter-point-bias", "90", "-o"])
        .arg(dir.path().join("mpc.toml"))
        .assert()
        .success()
        .stdout(predicate::str::contains(
            "targets: less the points' mean residual from the blocks' estimate, over 90 s",
        ));
    let file = std::fs::read_to_string(dir.path().join("mpc.toml")).expect("controller file");
    assert!(file.contains("filter_point_bias_s = 90.0"), "{file}");
    twin()
        .args(mpc)
        .args(["--filter-blocks", "8", "--filter-point-bias=-1", "-o"])
        .arg(dir.path().join("bad.toml"))
        .assert()
        .failure()
        .stderr(predicate::str::contains("design.filter_point_bias_s"));
}

#[test]
fn control_design_takes_a_plant_scaled_band_with_its_own_filter() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("scaled.toml");
    let args =
        ["control", "design", "--kind", "mpc", "--scenario", "scenarios/paper-step.toml", "--band", "0.15"];
    twin()
        .args(args)
        .args(["--band-fraction", "0.45", "--band-disturbance", "0.02", "--band-cell-set", "extremes", "-o"])
        .arg(&out)
        .assert()
        .success()
        .stdout(predicate::str::contains(
            "band: 0.45 x the predicted spread of a full-power rise of +13.00 K",
        ));
    let file = std::fs::read_to_string(&out).expect("controller file");
    for key in ["band_fraction = 0.45", "band_disturbance_w_per_sqrt_s = 0.02", "band_filter_gain = [["] {
        assert!(file.contains(key), "{key} missing from {file}");
    }
    twin()
        .args(args)
        .args(["--band-fraction", "1.5", "-o"])
        .arg(dir.path().join("bad.toml"))
        .assert()
        .failure()
        .stderr(
            predicate::str::contains("mpc.options.band_fraction")
                .and(predicate::str::contains("a fraction in (0, 1]")),
        );
}
