//! Active mode with the LQI: `twin live` runs a scenario whose
//! `[controller]` is a `twin control design` file and drives `twin emulate`
//! over loopback (camera stream and actuator link, the rig's protocols).
//! The session's recording must show commands within the limits, the STOP
//! last, and the 16 measured points settled on the setpoint.

#![allow(clippy::unwrap_used)]

mod common;

use common::{assert_commands_within_limits, assert_settled_on_the_setpoint, designed_session};

#[test]
fn active_mode_with_the_lqi_drives_the_emulator_to_the_setpoint_within_limits() {
    let design = ["control", "design", "--scenario", "plant.toml", "-o", "lqi.toml"];
    let (_dir, r, log) = designed_session("lqi", &design);
    assert_commands_within_limits(&r, "LQI", &log);
    assert_settled_on_the_setpoint(&r, &log);
}
