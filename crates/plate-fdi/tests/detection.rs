//! End to end on simulated rigs: the shipped fault scenario (every label
//! kind, PI control at ambient + 8 K, noise, FFC every 180 s) is run by
//! the simulator on a 32 x 32 grid, and a detector on a 24 x 24 shadow
//! model watches its frames and commands. Checks the numbers on
//! this one dataset (the 20-dataset study with calibrated parameters is
//! in validation/shadow/).

use common::watch;
use plate_fdi::score::score;
use plate_fdi::{Alarm, AlarmEvent};
use plate_model::FaultKind;
use plate_test_kit::scenario;

mod common;

#[test]
fn every_fault_kind_is_detected_and_isolated_without_false_alarms() {
    let sc = scenario("faults.toml");
    let (alarms, labels) = watch(&sc, 24);
    let report = score(&alarms, &labels, sc.run.duration_s, 30.0);
    let s = &report.summary;
    let table: Vec<String> = report
        .faults
        .iter()
        .map(|f| format!("{:?} ch {} delay {:?} isolated {}", f.kind, f.channel, f.delay_s, f.isolated))
        .collect();
    assert_eq!(s.faults, 8, "{table:#?}");
    assert_eq!(s.detected, s.faults, "every fault detected: {table:#?}");
    assert!(s.isolated_fraction.unwrap_or(0.0) >= 0.9, "isolated >= 90 %: {table:#?}");
    assert!(s.median_delay_s.unwrap_or(f64::INFINITY) < 20.0, "median delay < 20 s: {s:?}");
    assert!(s.max_delay_s.unwrap_or(f64::INFINITY) < 60.0, "worst delay < 60 s: {s:?}");
    assert_eq!(s.false_alarms, 0, "no false alarm (FFC every 180 s included): {:?}", s.false_alarm_times);
    // Each raise is eventually cleared after its fault ends.
    for f in report.faults.iter().filter(|f| f.kind != FaultKind::CameraFfc) {
        assert!(f.cleared_at.is_some(), "{:?} ch {} never cleared: {alarms:#?}", f.kind, f.channel);
    }
}

#[test]
fn a_fault_free_hour_with_ffc_raises_nothing() {
    let mut sc = scenario("faults.toml");
    sc.faults.clear();
    sc.run.duration_s = 3600.0;
    sc.run.seed = 77;
    let (alarms, _) = watch(&sc, 24);
    let raises: Vec<&Alarm> = alarms.iter().filter(|a| a.event == AlarmEvent::Raise).collect();
    assert!(raises.is_empty(), "{raises:#?}");
}
