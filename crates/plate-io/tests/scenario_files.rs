//! Scenario and parameter files: every shipped scenario loads, and every
//! kind of bad input ends in one message naming the file, line and key,
//! what was found and what is allowed.

use plate_io::{ParamsFile, ScenarioError, load_params, load_scenario, write_params};
use std::path::{Path, PathBuf};

fn scenarios_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios")
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write temp file");
    p
}

fn message(r: Result<plate_model::Scenario, ScenarioError>) -> String {
    match r {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn every_shipped_scenario_loads_and_validates() {
    let mut n = 0;
    for entry in std::fs::read_dir(scenarios_dir()).expect("scenarios/") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "toml") {
            let s = load_scenario(&path, &[]).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(!s.name.is_empty());
            n += 1;
        }
    }
    assert!(n >= 4, "expected at least the four shipped scenarios, found {n}");
}

#[test]
fn unknown_key_names_file_line_and_allowed_keys() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = write(dir.path(), "typo.toml", "[material]\nconductivty_w_per_m_k = 150.0\n");
    let m = message(load_scenario(&p, &[]));
    assert!(m.contains("typo.toml"), "{m}");
    assert!(m.contains("line 2"), "{m}");
    assert!(m.contains("unknown field `conductivty_w_per_m_k`"), "{m}");
    assert!(m.contains("conductivity_w_per_m_k"), "names the allowed keys: {m}");
}

#[test]
fn wrong_type_names_the_line_and_expected_type() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = write(dir.path(), "type.toml", "name = \"x\"\n\n[grid]\nnx = \"forty\"\n");
    let m = message(load_scenario(&p, &[]));
    assert!(m.contains("type.toml") && m.contains("line 4"), "{m}");
    assert!(m.contains("invalid type"), "{m}");
}

#[test]
fn negative_conductivity_is_rejected_with_its_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = write(
        dir.path(),
        "neg.toml",
        "[plate]\nthickness_m = 0.003\n\n[material]\nconductivity_w_per_m_k = -5.0\n",
    );
    let m = message(load_scenario(&p, &[]));
    assert!(m.contains("neg.toml:5:"), "{m}");
    assert!(m.contains("`material.conductivity_w_per_m_k` is -5"), "{m}");
    assert!(m.contains("allowed: a finite number > 0"), "{m}");
}

#[test]
fn patch_off_the_plate_is_rejected() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut centres: Vec<String> = (0..16)
        .map(|p| format!("[{}, {}]", 0.0125 + 0.025 * (p % 4) as f64, 0.0125 + 0.025 * (p / 4) as f64))
        .collect();
    centres[3] = "[0.099, 0.0125]".into();
    let text = format!("[patches]\ncentres_m = [{}]\n", centres.join(", "));
    let p = write(dir.path(), "off.toml", &text);
    let m = message(load_scenario(&p, &[]));
    assert!(m.contains("`patches.centres_m[3]`"), "{m}");
    assert!(m.contains("off the plate"), "{m}");
    assert!(m.contains("off.toml:2:"), "{m}");
}

#[test]
fn zero_grid_is_rejected() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = write(dir.path(), "grid.toml", "[grid]\nnx = 0\nny = 10\n");
    let m = message(load_scenario(&p, &[]));
    assert!(m.contains("grid.toml:2: `grid.nx` is 0; allowed: an integer 1..2000"), "{m}");
}

#[test]
fn bad_fault_channel_and_unknown_kind_are_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p =
        write(dir.path(), "f.toml", "[[faults]]\nkind = \"peltier_open\"\nchannel = 16\nt_start_s = 1.0\n");
    let m = message(load_scenario(&p, &[]));
    assert!(m.contains("f.toml:3: `faults[0].channel` is 16; allowed: a patch index 0..15"), "{m}");
    let p = write(dir.path(), "k.toml", "[[faults]]\nkind = \"peltier_melted\"\nt_start_s = 1.0\n");
    let m = message(load_scenario(&p, &[]));
    assert!(m.contains("k.toml") && m.contains("peltier_melted") && m.contains("peltier_open"), "{m}");
}

#[test]
fn set_overrides_apply_and_bad_ones_are_named() {
    let path = scenarios_dir().join("plate16.toml");
    let s =
        load_scenario(&path, &["material.conductivity_w_per_m_k=150".into(), "solver.method=bdf2".into()])
            .expect("valid overrides");
    assert_eq!(s.material.conductivity_w_per_m_k, 150.0);
    assert_eq!(s.solver.method, plate_model::Method::Bdf2);
    let m = message(load_scenario(&path, &["material.conductivity_w_per_m_k=-1".into()]));
    assert!(
        m.contains("--set material.conductivity_w_per_m_k=-1: `material.conductivity_w_per_m_k` is -1"),
        "{m}"
    );
    let m = message(load_scenario(&path, &["no_equals_sign".into()]));
    assert!(m.contains("--set no_equals_sign: expected key.path=value"), "{m}");
    let m = message(load_scenario(&path, &["grid.nx=\"many\"".into()]));
    assert!(m.contains("--set") && m.contains("invalid type"), "{m}");
}

#[test]
fn params_file_is_merged_under_the_scenario() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut pf = ParamsFile::default();
    pf.rig.material.conductivity_w_per_m_k = 140.0;
    pf.rig.losses.loss_w_per_m2_k = 7.0;
    write_params(&dir.path().join("fitted.toml"), &pf).expect("writes");
    let back = load_params(&dir.path().join("fitted.toml")).expect("reads back");
    assert_eq!(back, pf);
    let p = write(dir.path(), "s.toml", "params_file = \"fitted.toml\"\n[losses]\nloss_w_per_m2_k = 12.0\n");
    let s = load_scenario(&p, &[]).expect("merges");
    assert_eq!(s.material.conductivity_w_per_m_k, 140.0, "from the parameter file");
    assert_eq!(s.losses.loss_w_per_m2_k, 12.0, "the scenario wins");
    // A bad value in the parameter file is reported against that file.
    std::fs::write(dir.path().join("fitted.toml"), "[material]\nconductivity_w_per_m_k = -3.0\n")
        .expect("write");
    let m = message(load_scenario(&p, &[]));
    assert!(m.contains("fitted.toml:2:"), "{m}");
}

#[test]
fn unknown_section_in_params_file_is_rejected() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = write(dir.path(), "p.toml", "[materials]\nconductivity_w_per_m_k = 1.0\n");
    let e = load_params(&p).expect_err("unknown section");
    let m = e.to_string();
    assert!(m.contains("p.toml") && m.contains("line 1") && m.contains("`materials`"), "{m}");
}

#[test]
fn command_tables_are_read_and_bad_rows_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    let header = "t_s,u0,u1,u2,u3,u4,u5,u6,u7,u8,u9,u10,u11,u12,u13,u14,u15";
    let row = |t: f64, v: i32| format!("{t},{}", vec![v.to_string(); 16].join(","));
    write(dir.path(), "cmd.csv", &format!("{header}\n{}\n{}\n", row(0.0, 100), row(5.0, -300)));
    let p = write(dir.path(), "t.toml", "[[inputs]]\nkind = \"table\"\nfile = \"cmd.csv\"\n");
    let s = load_scenario(&p, &[]).expect("table loads");
    let mut u = [0.0; 16];
    s.inputs[0].add_counts(6.0, &mut u);
    assert_eq!(u[7], -300.0);
    write(dir.path(), "cmd.csv", &format!("{header}\n{}\n1.0,2,x\n", row(0.0, 100)));
    let m = message(load_scenario(&p, &[]));
    assert!(m.contains("cmd.csv:3:") && m.contains("17"), "{m}");
    write(dir.path(), "cmd.csv", &format!("{header}\n{}\n", row(0.0, 5000)));
    let m = message(load_scenario(&p, &[]));
    assert!(m.contains("-4000..4000"), "{m}");
}

#[test]
fn missing_file_is_named() {
    let m = message(load_scenario(Path::new("/nonexistent/s.toml"), &[]));
    assert!(m.contains("/nonexistent/s.toml: cannot read"), "{m}");
}
