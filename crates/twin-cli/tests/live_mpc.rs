//! Active mode with the MPC: `twin live` runs a scenario whose
//! `[controller]` is a `twin control design --kind mpc` file (the QP solved
//! every frame) and drives `twin emulate` over loopback (camera stream and
//! actuator link, the rig's protocols). The session's recording must show
//! commands within the limits and the rate limit, the STOP last, and the
//! 16 measured points settled on the setpoint.

#![allow(clippy::unwrap_used)]

mod common;

use common::active_session;
use plate_io::RecordingReader;
use std::process::Command;

/// The plant the emulator serves: the default rig on a 12 x 12 grid, 0.05 K
/// camera noise, no FFC, `duration_s` long (the emulator's: long enough never to end).
fn plant_toml(duration_s: f64) -> String {
    plate_test_kit::small_plate_toml("mpc-plant", 12, duration_s, "")
}

/// The session: the same rig (the controller file is checked against it),
/// 120 s of camera time to ambient + 5 K under the MPC.
const SESSION: &str = r#"
[controller]
kind = "mpc"
file = "mpc.toml"
setpoints = [{ t_s = 0.0, offset_k = 5.0 }]
"#;

const SETPOINT_C: f64 = 25.0 + 5.0;

#[test]
fn active_mode_with_the_mpc_drives_the_emulator_to_the_setpoint_within_limits() {
    let dir = tempfile::tempdir().unwrap();
    let plant = dir.path().join("plant.toml");
    std::fs::write(&plant, plant_toml(100000.0)).unwrap();
    let design = Command::new(env!("CARGO_BIN_EXE_twin"))
        .current_dir(dir.path())
        .args(["control", "design", "--kind", "mpc", "--scenario", "plant.toml", "-o", "mpc.toml"])
        // A 20-step horizon of 18 frames (36 s ahead), 4 moves, 8000 counts/s.
        .args(["--horizon", "20", "--block-frames", "18", "--move-blocks", "4", "--rate-limit", "8000"])
        .output()
        .unwrap();
    assert!(design.status.success(), "design: {}", String::from_utf8_lossy(&design.stderr));
    let session = dir.path().join("session.toml");
    let text = plant_toml(120.0) + SESSION;
    std::fs::write(&session, text).unwrap();

    // 120 s of camera time at 10x is 12 s of wall time.
    let rec = dir.path().join("session.h5");
    let log = active_session(&plant, &session, &rec);

    let r = RecordingReader::open(&rec).unwrap_or_else(|e| panic!("{e}\n{log}"));
    let (times, rows) = r.commands();
    // Within the limits (limit_percent 100: +-4000 counts), at full power in
    // the rise (the controller really drives), and the STOP last.
    let peak = rows.iter().flatten().map(|c| c.unsigned_abs()).max().unwrap_or(0);
    assert!(peak <= 4000, "a command of {peak} counts\n{log}");
    assert!(peak >= 3000, "the MPC never drove hard: peak {peak} counts\n{log}");
    assert!(rows.last().is_some_and(|row| row.iter().all(|&c| c == 0)), "no STOP last\n{log}");
    assert!(times.len() > 100, "only {} command rows\n{log}", times.len());
    // The rate limit, 8000 counts/s: 920 counts per camera frame (1/8.7 s).
    // The QP bounds each move against the last one it applied; a row of the
    // recording may stand for several frames' moves (a command superseded
    // before it was sent), and a row's time is when it was sent, not its
    // frame's time, so the bound is per frame of time between rows plus one
    // frame of jitter (+1 for rounding to counts); the STOP is exempt.
    let n = rows.len() - 1;
    for k in 1..n {
        let frames = ((times[k] - times[k - 1]) * 8.7).round() + 1.0;
        let allowed = 8000.0 / 8.7 * frames + 1.0;
        for p in 0..16 {
            let step = f64::from(rows[k][p]) - f64::from(rows[k - 1][p]);
            assert!(
                step.abs() <= allowed,
                "channel {p}: a move of {step} counts over {frames} frames at {} s\n{log}",
                times[k]
            );
        }
    }

    // Settled: as the LQI's loop, over the last 30 s of the session every
    // point's mean must sit on the setpoint. Tolerance 0.05 K: the
    // camera's one-frame noise (0.05 K) averaged over ~260 frames leaves
    // 0.003 K, and the noise-free steady error is 0.003 K; 0.05 K is the
    // issue's "within the noise", and it is 1 % of the 5 K step.
    let ft = r.frame_times();
    let t_end = *ft.last().unwrap();
    assert!(t_end > 100.0, "the session ended at {t_end} s of camera time\n{log}");
    let series = r.read_pixel_series(&r.meta().camera.point_pixels()).unwrap();
    let last: Vec<usize> = (0..ft.len()).filter(|&k| ft[k] >= t_end - 30.0).collect();
    assert!(last.len() > 150, "{} frames in the last 30 s", last.len());
    for p in 0..16 {
        let mean = last.iter().map(|&k| series[[k, p]]).sum::<f64>() / last.len() as f64;
        assert!(
            (mean - SETPOINT_C).abs() < 0.05,
            "point {p}: mean {mean:.3} deg C over the last 30 s\n{log}"
        );
    }
}
