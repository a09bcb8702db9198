//! A lab's air that swings fast (a 4 K sine of 5 minutes: an HVAC unit
//! cycling next to the rig) leaves a common-mode residual on all 16 points
//! when the twin assumes a constant air; validation/false-alarm found it
//! raising `supply_interruption` alarms. Handed the measured air
//! (`/ambient`, sampled every 10 s), the detector stays quiet.

mod common;

use plate_test_kit::{PI_AT_8K, small_plate_toml};

const N: usize = 16;

fn swinging_air() -> plate_model::Scenario {
    let extra = format!(
        "{PI_AT_8K}[ambient]\nsine_amplitude_k = 4.0\nsine_period_s = 300.0\nrecord_interval_s = 10.0\n"
    );
    let text = small_plate_toml("air-swing", N, 1800.0, &extra);
    plate_io::load_scenario_text(std::path::Path::new("air-swing.toml"), &text, &[]).expect("valid scenario")
}

#[test]
fn the_measured_air_keeps_a_fast_air_swing_out_of_the_alarms() {
    let sc = swinging_air();
    let (blind, labels) = common::watch(&sc, N);
    assert!(labels.is_empty(), "a fault-free run: {labels:?}");
    let raised =
        |a: &[plate_fdi::Alarm]| a.iter().filter(|a| a.event == plate_fdi::AlarmEvent::Raise).count();
    // The swing is seen: without the air the twin misreads it (the test could not fail otherwise).
    assert!(raised(&blind) >= 1, "a 4 K air swing raised nothing without the measured air: {blind:?}");
    let (seeing, _) = common::watch_air(&sc, N, true);
    eprintln!("raised: {} without the air, {} with it", raised(&blind), raised(&seeing));
    assert_eq!(raised(&seeing), 0, "false alarms with the measured air: {seeing:?}");
}
