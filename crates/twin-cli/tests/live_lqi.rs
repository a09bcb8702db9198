//! Active mode with the LQI: `twin live` runs a scenario whose
//! `[controller]` is a `twin control design` file and drives `twin emulate`
//! over loopback (camera stream and actuator link, the rig's protocols).
//! The session's recording must show commands within the limits, the STOP
//! last, and the 16 measured points settled on the setpoint.

#![allow(clippy::unwrap_used)]

mod common;

use common::{
    assert_commands_within_limits, assert_settled_on_the_setpoint, designed_session, designed_session_on,
};

#[test]
fn active_mode_with_the_lqi_drives_the_emulator_to_the_setpoint_within_limits() {
    let design = ["control", "design", "--scenario", "plant.toml", "-o", "lqi.toml"];
    let (_dir, r, log) = designed_session("lqi", &design);
    assert_commands_within_limits(&r, "LQI", &log);
    assert_settled_on_the_setpoint(&r, &log);
}

/// The live runner hands a filter on pixel blocks (`--filter-blocks`) the
/// camera's images: the emulated rig's sink is 2 K colder than the design's,
/// which only the filter's measurements can tell the LQI (were the images
/// not handed over, the filter would take no frame in and the integrators,
/// which count only frames the filter used, would not run: the points
/// would settle ~1 K low, not on the setpoint).
#[test]
fn active_mode_feeds_a_block_filter_the_camera_images() {
    let design = ["control", "design", "--scenario", "plant.toml", "--filter-blocks", "8", "-o", "lqi.toml"];
    let colder_sink = "[sink]\nkind = \"constant\"\ntemperature_c = 23.0\n";
    let (_dir, r, log) = designed_session_on("lqi", &design, colder_sink);
    assert_commands_within_limits(&r, "LQI on blocks", &log);
    assert_settled_on_the_setpoint(&r, &log);
}
