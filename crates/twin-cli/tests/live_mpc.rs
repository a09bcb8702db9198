//! Active mode with the MPC: `twin live` runs a scenario whose
//! `[controller]` is a `twin control design --kind mpc` file (the QP solved
//! every frame) and drives `twin emulate` over loopback (camera stream and
//! actuator link, the rig's protocols). The session's recording must show
//! commands within the limits and the rate limit, the STOP last, and the
//! 16 measured points settled on the setpoint.

#![allow(clippy::unwrap_used)]

mod common;

use common::{assert_commands_within_limits, assert_settled_on_the_setpoint, designed_session};

#[test]
fn active_mode_with_the_mpc_drives_the_emulator_to_the_setpoint_within_limits() {
    let design = [
        ["control", "design", "--kind", "mpc", "--scenario", "plant.toml", "-o", "mpc.toml"].as_slice(),
        // A 20-step horizon of 18 frames (36 s ahead), 4 moves, 8000 counts/s.
        &["--horizon", "20", "--block-frames", "18", "--move-blocks", "4", "--rate-limit", "8000"],
    ]
    .concat();
    let (_dir, r, log) = designed_session("mpc", &design);
    assert_commands_within_limits(&r, "MPC", &log);
    let (times, rows) = r.commands();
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

    assert_settled_on_the_setpoint(&r, &log);
}
