//! Recordings that survive the disk, through the binary: `twin run` and
//! `twin live --record` on a full file system (a small tmpfs: ENOSPC) and
//! under a file-size limit (`prlimit --fsize`: EFBIG) fail with an error
//! naming the file and leave a file that opens and holds only rows of the
//! run (the same frames, times and pixels as a run on a roomy disk); and
//! `twin live --record` refuses an existing file without `--force`.
//!
//! The tmpfs tests need root to mount (CI runs as root) and print why they
//! skip otherwise.

#![allow(clippy::unwrap_used)]

use assert_cmd::Command;
use plate_io::RecordingReader;
use plate_test_kit::{Tmpfs, root};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// One mount or limited child at a time: every test here fills a disk.
static SERIAL: Mutex<()> = Mutex::new(());

fn twin() -> Command {
    let mut c = Command::cargo_bin("twin").expect("binary");
    c.current_dir(root());
    c
}

/// The `twin` binary under a file-size limit of `bytes` (RLIMIT_FSIZE).
fn twin_with_fsize(bytes: u64) -> Command {
    let mut c = Command::new("prlimit");
    c.current_dir(root()).arg(format!("--fsize={bytes}")).arg(assert_cmd::cargo::cargo_bin("twin"));
    c
}

/// 600 s at 9 Hz on a 12 x 12 grid: 5400 frames of 80 x 60, about 52 MB,
/// far more than the small disks below.
const SCENARIO: &str = r#"
name = "full-disk-test"
[grid]
nx = 12
ny = 12
[solver]
method = "crank_nicolson"
dt_s = 0.5
[camera]
noise_std_k = 0.05
[run]
duration_s = 600.0
[controller]
setpoints = [{ t_s = 0.0, offset_k = 8.0 }]
"#;

/// The scenario file and its run on a roomy disk (the reference).
fn reference(dir: &Path) -> (PathBuf, PathBuf) {
    let sc = dir.join("s.toml");
    std::fs::write(&sc, SCENARIO).unwrap();
    let rec = dir.join("reference.h5");
    twin().args(["run", "-q"]).arg(&sc).arg("-o").arg(&rec).assert().success();
    (sc, rec)
}

/// Checks that `out` opens and holds a strict prefix of the reference's
/// frames (ids, times, flags, every pixel) and of its command rows; returns
/// the number of frames.
fn check_prefix(out: &Path, reference: &Path) -> usize {
    let got = RecordingReader::open(out).unwrap_or_else(|e| panic!("the file on a full disk must open: {e}"));
    let want = RecordingReader::open(reference).unwrap();
    let n = got.n_frames();
    assert!(n > 0 && n < want.n_frames(), "{n} frames kept of {}", want.n_frames());
    assert_eq!(got.frame_ids(), &want.frame_ids()[..n]);
    assert_eq!(got.frame_times(), &want.frame_times()[..n]);
    assert_eq!(got.frame_flags(), &want.frame_flags()[..n]);
    // Block by block: every pixel of every frame kept is the run's.
    for start in (0..n).step_by(256) {
        let r = start..(start + 256).min(n);
        assert!(got.read_frames(r.clone()).unwrap() == want.read_frames(r.clone()).unwrap(), "frames {r:?}");
    }
    let ((t1, c1), (t2, c2)) = (got.commands(), want.commands());
    assert!(!c1.is_empty() && c1.len() <= c2.len(), "{} command rows of {}", c1.len(), c2.len());
    assert_eq!(t1, &t2[..t1.len()]);
    assert_eq!(c1, &c2[..c1.len()]);
    n
}

/// The error line names the file and says why.
fn check_error(stderr: &[u8], out: &Path, limit: &str) -> String {
    let err = String::from_utf8_lossy(stderr).to_string();
    assert!(err.contains(&out.display().to_string()), "the error names the file: {err}");
    assert!(err.contains("recording stopped") && err.contains(limit), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.matches("recording stopped").count(), 1, "the cause is said once: {err}");
    err
}

#[test]
fn a_file_size_limit_below_the_first_write_is_an_error_not_a_signal() {
    // With SIGXFSZ at its default, the first HDF5 write past a 1-byte limit
    // kills the process (exit 153) with nothing said.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tiny.h5");
    let sc = root().join("scenarios/paper-step.toml");
    let a = twin_with_fsize(1).args(["run", "-q"]).arg(&sc).arg("-o").arg(&out).assert().failure();
    let output = a.get_output();
    assert_eq!(output.status.code(), Some(1), "an error exit, not a signal: {:?}", output.status);
    let err = String::from_utf8_lossy(&output.stderr);
    assert!(err.contains(&out.display().to_string()), "the error names the file: {err}");
}

#[test]
fn twin_run_on_a_full_tmpfs_keeps_a_readable_prefix() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(fs) = Tmpfs::mount("3m") else { return };
    let dir = tempfile::tempdir().unwrap();
    let (sc, reference) = reference(dir.path());
    let out = fs.path().join("run.h5");
    let a = twin().args(["run", "-q"]).arg(&sc).arg("-o").arg(&out).assert().failure();
    let err = check_error(&a.get_output().stderr, &out, "free on its file system");
    let n = check_prefix(&out, &reference);
    eprintln!("twin run on a 3 MiB tmpfs: {n} frames kept\n{err}");
}

#[test]
fn twin_run_under_a_file_size_limit_keeps_a_readable_prefix() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (sc, reference) = reference(dir.path());
    let out = dir.path().join("run.h5");
    let a = twin_with_fsize(2_000_000).args(["run", "-q"]).arg(&sc).arg("-o").arg(&out).assert().failure();
    let err = check_error(&a.get_output().stderr, &out, "RLIMIT_FSIZE");
    assert!(std::fs::metadata(&out).unwrap().len() <= 2_000_000);
    let n = check_prefix(&out, &reference);
    eprintln!("twin run under a 2 MB file-size limit: {n} frames kept\n{err}");
}

#[test]
fn twin_live_record_on_a_full_tmpfs_keeps_a_readable_prefix() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(fs) = Tmpfs::mount("3m") else { return };
    let dir = tempfile::tempdir().unwrap();
    let (_, reference) = reference(dir.path());
    let out = fs.path().join("session.h5");
    let a = twin()
        .args(["live", "--grid", "12x12", "--alarms", "/dev/null", "--replay"])
        .arg(&reference)
        .arg("--record")
        .arg(&out)
        .assert()
        .failure();
    let err = check_error(&a.get_output().stderr, &out, "free on its file system");
    assert!(!err.contains("while closing"), "the first error, not the close's: {err}");
    let n = check_prefix(&out, &reference);
    eprintln!("twin live --record on a 3 MiB tmpfs: {n} frames kept\n{err}");
}

#[test]
fn twin_live_record_under_a_file_size_limit_keeps_a_readable_prefix() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (_, reference) = reference(dir.path());
    let out = dir.path().join("session.h5");
    let a = twin_with_fsize(2_000_000)
        .args(["live", "--grid", "12x12", "--alarms", "-", "--replay"])
        .arg(&reference)
        .arg("--record")
        .arg(&out)
        .assert()
        .failure();
    let err = check_error(&a.get_output().stderr, &out, "RLIMIT_FSIZE");
    let n = check_prefix(&out, &reference);
    eprintln!("twin live --record under a 2 MB file-size limit: {n} frames kept\n{err}");
}

#[test]
fn twin_live_record_refuses_an_existing_file_without_force() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (_, reference) = reference(dir.path());
    let out = dir.path().join("session.h5");
    std::fs::write(&out, b"an earlier session").unwrap();
    let live = || {
        let mut c = twin();
        c.args(["live", "--grid", "12x12", "--alarms", "/dev/null", "--replay"])
            .arg(&reference)
            .arg("--record")
            .arg(&out);
        c
    };
    let a = live().assert().failure();
    let err = String::from_utf8_lossy(&a.get_output().stderr).to_string();
    assert!(
        err.contains(&out.display().to_string()) && err.contains("exists") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(std::fs::read(&out).unwrap(), b"an earlier session", "the file is untouched");
    live().arg("--force").assert().success();
    assert_eq!(
        RecordingReader::open(&out).unwrap().n_frames(),
        RecordingReader::open(&reference).unwrap().n_frames()
    );
    // `twin run -o` keeps overwriting: a simulation is reproducible.
    let sc = dir.path().join("s.toml");
    twin().args(["run", "-q"]).arg(&sc).arg("-o").arg(&out).assert().success();
}
