//! End to end through the binary: the plate16 reference problem against
//! the independent Fourier solution, and what an interrupted or killed run
//! leaves on disk.

use plate_io::RecordingReader;
use plate_model::{Grid, N_PATCHES, PlateGeometry};
use plate_test_kit::root;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

fn twin() -> Command {
    let mut c = Command::new(assert_cmd::cargo::cargo_bin("twin"));
    c.current_dir(root());
    c
}

/// The acceptance test: `twin run scenarios/plate16.toml --grid
/// 80x80` matches the cosine-series solution of the continuous problem
/// (validation/plate16/reference.py, not FV code) within 0.02 K at every
/// patch centre (bilinear interpolation of the cells) and 0.001 K in the
/// mean, at t = 60, 300 and 600 s.
#[test]
fn plate16_at_80x80_matches_the_independent_reference() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("plate16.h5");
    let status = twin()
        .args(["run", "scenarios/plate16.toml", "--grid", "80x80", "-q", "-o"])
        .arg(&out)
        .stdout(Stdio::null())
        .status()
        .expect("runs");
    assert!(status.success());
    let reference: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("validation/plate16/reference.json")).expect("reference.json"),
    )
    .expect("json");
    let rec = RecordingReader::open(&out).expect("recording");
    let (times, field) = rec.field().expect("reads").expect("has /field");
    assert_eq!(times, vec![60.0, 300.0, 600.0]);
    let grid = Grid::new(&PlateGeometry::default(), 80, 80);
    let centres = rec.meta().patch_centres_m;
    for (k, t) in times.iter().enumerate() {
        let cells: Vec<f64> = field.slice(ndarray::s![k, .., ..]).iter().map(|&v| v as f64).collect();
        let key = format!("{}", *t as i64);
        let want = &reference["patch_centres_C"][&key];
        for p in 0..N_PATCHES {
            let got = grid.interpolate(&cells, centres[p][0], centres[p][1]);
            let exact = want[p].as_f64().expect("number");
            assert!((got - exact).abs() < 0.02, "t {t} s patch {p}: {got} vs {exact}");
        }
        let mean = cells.iter().sum::<f64>() / cells.len() as f64;
        let exact_mean = reference["mean_C"][&key].as_f64().expect("number");
        assert!((mean - exact_mean).abs() < 1e-3, "t {t} s mean: {mean} vs {exact_mean}");
    }
}

fn long_run(out: &Path) -> std::process::Child {
    twin()
        .args(["run", "scenarios/identification.toml", "--grid", "16x16", "-q", "-o"])
        .arg(out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawns")
}

#[test]
fn ctrl_c_stops_the_run_and_closes_a_complete_recording() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("int.h5");
    let child = long_run(&out);
    std::thread::sleep(Duration::from_millis(2500));
    let ok = Command::new("kill").args(["-INT", &child.id().to_string()]).status().expect("kill");
    assert!(ok.success());
    let output = child.wait_with_output().expect("exits");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{stdout} {}", String::from_utf8_lossy(&output.stderr));
    assert!(stdout.contains("stopped early"), "{stdout}");
    let rec = RecordingReader::open(&out).expect("a complete recording");
    let n = rec.n_frames();
    assert!(n > 100, "frames {n}");
    let t_last = rec.frame_times()[n - 1];
    assert!(t_last < 7700.0, "stopped before the end: {t_last}");
    assert!(rec.labels().is_some_and(|l| !l.is_empty()), "labels are written up front");
}

#[test]
fn kill_9_leaves_a_readable_recording_up_to_the_last_flush() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("kill.h5");
    let mut child = long_run(&out);
    std::thread::sleep(Duration::from_millis(3000));
    child.kill().expect("SIGKILL");
    let _ = child.wait();
    let rec = RecordingReader::open(&out).expect("readable after kill -9");
    let n = rec.n_frames();
    assert!(n > 0, "the last flush (once a second) holds frames");
    let times = rec.frame_times();
    assert!(times.windows(2).all(|w| w[1] > w[0]), "consistent, ordered frames");
    let (ct, _) = rec.commands();
    assert!(!ct.is_empty(), "commands up to the flush");
    let frames = rec.read_frames(n - 1..n).expect("the last frame reads");
    assert_eq!(frames.shape(), &[1, 60, 80]);
}
