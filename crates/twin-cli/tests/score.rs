//! `twin score` through the binary: a tiny faulty run scored against a
//! hand-written alarm file, and the errors a user meets.

use assert_cmd::Command;
use plate_io::{RecordingReader, RecordingWriter};
use plate_test_kit::root;
use predicates::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

/// This binary's tests run one at a time. Some write or open recordings in
/// this process while the others spawn `twin` children, and the HDF5
/// library opens files without `O_CLOEXEC`: a child forked in the instant
/// between the library's open and plate-io marking the descriptor
/// close-on-exec inherits it, and with it the file's lock, so a later
/// `twin score` of that file fails as locked while the child lives (seen
/// once, under load: `session.h5 is locked by another process`).
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn twin() -> Command {
    let mut c = Command::cargo_bin("twin").expect("binary");
    c.current_dir(root());
    c
}

/// 100 s on an 8 x 8 grid: Peltier 3 open over 20..40 s, the camera biased
/// from 70 s on (never ending), one FFC at 50 s.
const SCENARIO: &str = r#"
name = "score-test"
[grid]
nx = 8
ny = 8
[camera]
ffc_interval_s = 0.0
ffc_times_s = [50.0]
[run]
duration_s = 100.0
[[faults]]
kind = "peltier_open"
channel = 3
t_start_s = 20.0
t_end_s = 40.0
[[faults]]
kind = "camera_bias"
channel = -1
t_start_s = 70.0
magnitude = 1.0
"#;

fn line(t: f64, event: &str, kind: &str, channel: i32) -> String {
    format!(
        r#"{{"t": {t}, "event": "{event}", "kind": "{kind}", "channel": {channel}, "score": 9.0, "message": "test"}}"#
    )
}

/// Runs the scenario into `dir/rec.h5`.
fn recording(dir: &Path) -> PathBuf {
    let scenario = dir.join("score-test.toml");
    std::fs::write(&scenario, SCENARIO).expect("write scenario");
    let out = dir.join("rec.h5");
    twin().arg("run").arg(&scenario).arg("-q").arg("-o").arg(&out).assert().success();
    out
}

#[test]
fn score_prints_the_table_and_writes_the_json_numbers() {
    let _serial = serial();
    let dir = tempfile::tempdir().expect("tempdir");
    let rec = recording(dir.path());
    let times = RecordingReader::open(&rec).expect("recording").frame_times().to_vec();
    let duration_s = times[times.len() - 1] - times[0];

    let alarms = [
        line(10.0, "raise", "peltier_degraded", 7), // before any fault: false
        line(22.5, "raise", "peltier_open", 3),     // detects and isolates, 2.5 s
        line(41.0, "clear", "peltier_open", 3),     // cleared after the end
        line(45.0, "raise", "peltier_stuck", 3),    // exactly at t_end + grace: still the fault's
        line(50.2, "raise", "camera_dropout", -1),  // during the FFC: false
        line(71.5, "raise", "disturbance", 4),      // detects the bias, wrong kind
    ];
    let alarms_path = dir.path().join("alarms.jsonl");
    std::fs::write(&alarms_path, alarms.join("\n") + "\n").expect("write alarms");
    let json_path = dir.path().join("score.json");

    twin()
        .arg("score")
        .arg(&alarms_path)
        .arg(&rec)
        .args(["--grace-s", "5"])
        .arg("--json")
        .arg(&json_path)
        .assert()
        .success()
        .stdout(
            predicate::str::is_match(r"peltier_open +3 +20\.0 +yes +2\.5  peltier_open ch 3").expect("re"),
        )
        .stdout(
            predicate::str::is_match(
                r"camera_bias +-1 +70\.0 +yes +1\.5  only detected \(raised disturbance ch 4\)",
            )
            .expect("re"),
        )
        .stdout(predicate::str::contains("faults: 2, detected 2 (100 %), isolated 1 (50 %), grace 5 s"))
        .stdout(predicate::str::contains("delay: median 2.0 s, max 2.5 s"))
        .stdout(predicate::str::contains(
            "at 10.0 s (peltier_degraded ch 7), 50.2 s (camera_dropout ch -1), 1 during an FFC",
        ))
        .stdout(predicate::str::contains("from the first to the last frame"));

    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_path).expect("json written")).expect("json");
    let s = &j["summary"];
    assert_eq!(s["faults"], 2);
    assert_eq!(s["detected"], 2);
    assert_eq!(s["isolated"], 1);
    assert_eq!(s["isolated_fraction"], 0.5);
    assert_eq!(s["median_delay_s"], 2.0);
    assert_eq!(s["max_delay_s"], 2.5);
    assert_eq!(s["false_alarms"], 2);
    assert_eq!(s["false_alarm_times"], serde_json::json!([10.0, 50.2]));
    assert_eq!(s["false_alarm_kinds"], serde_json::json!([["peltier_degraded", 7], ["camera_dropout", -1]]));
    assert_eq!(s["false_alarms_during_ffc"], 1);
    let rate = s["false_alarms_per_hour"].as_f64().expect("rate");
    assert!((rate - 2.0 * 3600.0 / duration_s).abs() < 1e-9, "{rate} for {duration_s} s");
    let f = &j["faults"];
    assert_eq!(f.as_array().map(Vec::len), Some(2), "the FFC label is no fault: {f}");
    assert_eq!(f[0]["kind"], "peltier_open");
    assert_eq!(f[0]["cleared_at"], 41.0);
    assert_eq!(f[1]["kind"], "camera_bias");
    assert!(f[1]["t_end"].is_null(), "+inf end: {}", f[1]);
    assert_eq!(f[1]["matched_kind"], "disturbance");
    assert_eq!(f[1]["matched_channel"], 4);
    assert!(f[1]["cleared_at"].is_null());

    // The same alarms from stdin, with the default grace of 30 s: the FFC
    // raise now falls in the open fault's window (40 + 30 s).
    twin()
        .arg("score")
        .arg("-")
        .arg(&rec)
        .write_stdin(alarms.join("\n"))
        .assert()
        .success()
        .stdout(predicate::str::contains("false alarms: 1 in"))
        .stdout(predicate::str::contains("at 10.0 s (peltier_degraded ch 7)\n"));
}

#[test]
fn score_names_the_bad_line_and_refuses_a_recording_without_labels() {
    let _serial = serial();
    let dir = tempfile::tempdir().expect("tempdir");
    let rec = recording(dir.path());
    let alarms_path = dir.path().join("bad.jsonl");
    std::fs::write(&alarms_path, format!("{}\n\n{{\"t\": 3}}\n", line(1.0, "raise", "peltier_open", 1)))
        .expect("write");
    twin()
        .arg("score")
        .arg(&alarms_path)
        .arg(&rec)
        .assert()
        .failure()
        .stderr(predicate::str::contains("bad.jsonl"))
        .stderr(predicate::str::contains("line 3: missing field"));
    twin()
        .arg("score")
        .arg(dir.path().join("absent.jsonl"))
        .arg(&rec)
        .assert()
        .failure()
        .stderr(predicate::str::contains("cannot read the alarms file"))
        .stderr(predicate::str::contains("absent.jsonl"));

    // The same rig, frames only: no /labels group at all.
    let unlabelled = dir.path().join("nolabels.h5");
    {
        let src = RecordingReader::open(&rec).expect("recording");
        let mut w = RecordingWriter::create(&unlabelled, src.meta()).expect("create");
        let frames = src.read_frames(0..2).expect("frames");
        for k in 0..2 {
            let px: Vec<u16> = frames.slice(ndarray::s![k, .., ..]).iter().copied().collect();
            w.push_frame(src.frame_times()[k], k as u32, 0, &px).expect("frame");
        }
        w.finish().expect("finish");
    }
    let good = dir.path().join("good.jsonl");
    std::fs::write(&good, line(1.0, "raise", "peltier_open", 1)).expect("write");
    twin()
        .arg("score")
        .arg(&good)
        .arg(&unlabelled)
        .assert()
        .failure()
        .stderr(predicate::str::contains("nolabels.h5 has no /labels: nothing to score against"));
}

/// `twin score ALARMS REC --session SESSION`, succeeding. (The session
/// files are written by this test process: see [`SERIAL`].)
fn score_with_session(alarms: &Path, rec: &Path, session: &Path) -> assert_cmd::assert::Assert {
    twin().arg("score").arg(alarms).arg(rec).arg("--session").arg(session).assert().success()
}

/// A live session joined the rig late: its clock starts at its first frame.
/// `--session` moves the alarms onto the truth's clock by that frame's
/// `frame_id`, and the fault then scores as detected on time.
#[test]
fn score_aligns_a_late_live_session_by_frame_id() {
    let _serial = serial();
    let dir = tempfile::tempdir().expect("tempdir");
    let rec = recording(dir.path());
    let src = RecordingReader::open(&rec).expect("recording");
    // The session saw the truth's frames from index 87 (t = 10 s) on, on a clock of its own.
    let first = 87;
    let session = dir.path().join("session.h5");
    {
        let mut w = RecordingWriter::create(&session, src.meta()).expect("create");
        let frames = src.read_frames(first..first + 20).expect("frames");
        for k in 0..20 {
            let px: Vec<u16> = frames.slice(ndarray::s![k, .., ..]).iter().copied().collect();
            let t = src.frame_times()[first + k] - src.frame_times()[first];
            w.push_frame(t, src.frame_ids()[first + k], 0, &px).expect("frame");
        }
        w.finish().expect("finish");
    }
    let shift = src.frame_times()[first];
    // Raised 2 s after the fault's start, on the session's clock.
    let alarms = dir.path().join("session.jsonl");
    std::fs::write(&alarms, line(20.0 + 2.0 - shift, "raise", "peltier_open", 3)).expect("write");
    score_with_session(&alarms, &rec, &session)
        .stdout(predicate::str::contains(format!("alarms moved by {shift:+.3} s")))
        .stdout(
            predicate::str::is_match(r"peltier_open +3 +20\.0 +yes +2\.0 +peltier_open ch 3").expect("regex"),
        );
}

/// A long live session's clock is re-based at link cuts and clock jumps,
/// so one shift does not hold for the whole session: each alarm is moved
/// by the shift of the session's last frame before it. Here the session
/// lost 5 s of frames and re-based its clock so that it lags the truth by
/// 4 s more; a raise after that scores as detected 2 s after the fault's
/// start only when moved by the later shift.
#[test]
fn score_follows_a_rebased_session_clock_frame_by_frame() {
    let _serial = serial();
    let dir = tempfile::tempdir().expect("tempdir");
    let rec = recording(dir.path());
    let src = RecordingReader::open(&rec).expect("recording");
    // Frames 0..40 (t < 4.6 s), then a cut, then frames 87.. (t = 10 s) on a clock that lost 4 s.
    let (before, after) = (0..40, 87..200);
    let lag_s = 4.0;
    let session = dir.path().join("session.h5");
    {
        let mut w = RecordingWriter::create(&session, src.meta()).expect("create");
        for (range, minus) in [(before, 0.0), (after, lag_s)] {
            let frames = src.read_frames(range.clone()).expect("frames");
            for (k, i) in range.enumerate() {
                let px: Vec<u16> = frames.slice(ndarray::s![k, .., ..]).iter().copied().collect();
                w.push_frame(src.frame_times()[i] - minus, src.frame_ids()[i], 0, &px).expect("frame");
            }
        }
        w.finish().expect("finish");
    }
    // Raised 2 s after the fault's start (20 s), on the session's clock (4 s behind by then).
    let alarms = dir.path().join("session.jsonl");
    std::fs::write(&alarms, line(20.0 + 2.0 - lag_s, "raise", "peltier_open", 3)).expect("write");
    score_with_session(&alarms, &rec, &session)
        .stdout(predicate::str::contains("alarms moved by +4.000 s"))
        .stdout(
            predicate::str::is_match(r"peltier_open +3 +20\.0 +yes +2\.0 +peltier_open ch 3").expect("regex"),
        );
}
