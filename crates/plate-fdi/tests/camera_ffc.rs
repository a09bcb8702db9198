//! The detector and the camera's flat-field corrections: offset steps up
//! to 1 K (what a Lepton does, docs/design.md) raise nothing, while a
//! camera bias that appears outside an FFC is raised and isolated. Checked
//! on a recording the twin did not write (shared/samples/foreign-rig3-
//! faults.h5: an independent simulator, FFC steps up to 0.8 K, eight
//! faults) with rig 3's true parameters, and on the twin's own simulator
//! with FFC steps of a full kelvin.

mod common;

use plate_fdi::score::score;
use plate_fdi::{Alarm, AlarmEvent, Detector, DetectorConfig, ShadowModel};
use plate_io::RecordingReader;
use plate_model::{CameraMapping, Fault, FaultKind, N_PATCHES};
use std::path::{Path, PathBuf};

fn samples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/samples")
}

/// Feeds a recording to `det` as `twin live --replay` does: commands and
/// frames in time order (a command at a frame's time first), a tick where
/// frames stop for longer than the dropout time.
fn replay(rec: &RecordingReader, det: &mut Detector) -> Vec<Alarm> {
    let pixels = det.shadow().point_pixels();
    let points = rec.read_pixel_series(&pixels).expect("points read");
    let (ctimes, crows) = rec.commands();
    let (times, flags) = (rec.frame_times(), rec.frame_flags());
    let dropout_s = det.config().dropout_after_s;
    let mut next_cmd = 0;
    let mut out = Vec::new();
    for k in 0..times.len() {
        while next_cmd < ctimes.len() && ctimes[next_cmd] <= times[k] {
            det.command(ctimes[next_cmd], &crows[next_cmd]);
            next_cmd += 1;
        }
        let pts: [f64; N_PATCHES] = std::array::from_fn(|p| points[[k, p]]);
        out.extend(det.frame(times[k], &pts, flags[k]));
        if let Some(&t_next) = times.get(k + 1)
            && t_next - times[k] > dropout_s
        {
            let t_tick = times[k] + dropout_s;
            while next_cmd < ctimes.len() && ctimes[next_cmd] <= t_tick {
                det.command(ctimes[next_cmd], &crows[next_cmd]);
                next_cmd += 1;
            }
            out.extend(det.tick(t_tick));
        }
    }
    out
}

fn mapping_of(rec: &RecordingReader) -> CameraMapping {
    let cam = &rec.meta().camera;
    CameraMapping {
        width: cam.width,
        height: cam.height,
        plate_corners_px: cam.plate_corners_px,
        points_px: Some(cam.points_px.to_vec()),
    }
}

/// Raises within `[t_start, t_end + after_s]` of an FFC label.
fn raises_at_ffcs(alarms: &[Alarm], labels: &[Fault], after_s: f64) -> Vec<String> {
    let ffcs: Vec<&Fault> = labels.iter().filter(|l| l.kind == FaultKind::CameraFfc).collect();
    alarms
        .iter()
        .filter(|a| a.event == AlarmEvent::Raise)
        .filter(|a| ffcs.iter().any(|f| a.t >= f.t_start_s && a.t <= f.t_end_s + after_s))
        .map(|a| format!("{:.1} s {} {}: {}", a.t, a.kind.as_str(), a.channel, a.message))
        .collect()
}

#[test]
fn foreign_rig3_ffc_steps_raise_nothing_and_its_camera_bias_is_isolated() {
    let rec = RecordingReader::open(samples().join("foreign-rig3-faults.h5")).expect("rig 3 fault recording");
    let params = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/foreign-rig3-true.toml");
    let rig = plate_io::load_params(&params).expect("rig 3 parameters").rig;
    let shadow = ShadowModel::new(&rig, &mapping_of(&rec), 24, 24).expect("shadow model");
    let mut det = Detector::new(shadow, DetectorConfig::default());
    let alarms = replay(&rec, &mut det);
    let labels = rec.labels().expect("labels").to_vec();
    let steps: Vec<f64> =
        labels.iter().filter(|l| l.kind == FaultKind::CameraFfc).map(|l| l.magnitude.abs()).collect();
    assert!(steps.iter().any(|&s| s > 0.6), "the recording has FFC steps over 0.6 K: {steps:?}");
    let at_ffc = raises_at_ffcs(&alarms, &labels, 10.0);
    assert!(at_ffc.is_empty(), "raises at FFCs: {at_ffc:#?}");
    let duration_s = rec.frame_times().last().copied().unwrap_or(0.0);
    let report = score(&alarms, &labels, duration_s, 30.0);
    let bias = report.faults.iter().find(|f| f.kind == FaultKind::CameraBias).expect("a bias label");
    assert!(bias.isolated, "the -1.2 K bias at 1400 s (outside an FFC) is isolated: {bias:?}");
    assert_eq!(report.summary.false_alarms, 0, "false alarms: {:?}", report.summary);
}

/// 15 minutes under the PI at ambient + 8 K with FFCs stepping the offset
/// by a full kelvin and more than once in the same direction, then a
/// 1.2 K camera bias that starts 40 s after an FFC.
fn ffc_steps() -> String {
    let ffc = |t: f64, step_k: f64| {
        format!(
            "[[faults]]\nkind = \"camera_ffc\"\nchannel = -1\nt_start_s = {t:?}\nmagnitude = {step_k:?}\n"
        )
    };
    let steps = [(150.0, 1.0), (240.0, 1.0), (330.0, -0.95), (420.0, -1.0), (510.0, 0.8), (600.0, -1.0)];
    let mut extra = plate_test_kit::PI_AT_8K.to_string();
    extra.extend(steps.iter().map(|&(t, k)| ffc(t, k)));
    extra.push_str("[[faults]]\nkind = \"camera_bias\"\nchannel = -1\nt_start_s = 640.0\nt_end_s = 760.0\nmagnitude = 1.2\n");
    plate_test_kit::small_plate_toml("ffc-steps", 16, 900.0, &extra)
}

#[test]
fn ffc_steps_of_a_kelvin_raise_nothing_and_a_bias_between_ffcs_is_isolated() {
    let path = std::env::temp_dir().join(format!("plate-fdi-ffc-steps-{}.toml", std::process::id()));
    std::fs::write(&path, ffc_steps()).expect("scenario written");
    let sc = plate_io::load_scenario(&path, &[]).expect("scenario loads");
    let _ = std::fs::remove_file(&path);
    let (alarms, labels) = common::watch(&sc, 16);
    let report = score(&alarms, &labels, sc.run.duration_s, 30.0);
    let lines: Vec<String> =
        alarms.iter().map(|a| format!("{:.1} {:?} {}", a.t, a.event, a.message)).collect();
    assert_eq!(report.summary.false_alarms, 0, "{lines:#?}");
    let bias = report.faults.iter().find(|f| f.kind == FaultKind::CameraBias).expect("a bias label");
    assert!(bias.isolated, "{lines:#?}");
    let raised = alarms.iter().find(|a| a.event == AlarmEvent::Raise).expect("a raise");
    // The bias is reported against the right offset: its own size, not
    // the FFCs' steps as well.
    let reads_k: f64 = raised
        .message
        .split("reads ")
        .nth(1)
        .and_then(|s| s.split(" K").next())
        .and_then(|s| s.parse().ok())
        .expect("offset in the message");
    assert!((reads_k - 1.2).abs() < 0.15, "{}", raised.message);
}
