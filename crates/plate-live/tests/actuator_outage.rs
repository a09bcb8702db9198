//! An outage of the actuator link in active mode, long enough for the rig's
//! 2 s watchdog to zero every module while nobody hears its `WATCHDOG` and
//! `APPLIED` lines: the twin must be told the commands were unknown (the
//! runner marks them so from the last rig line + the watchdog period until
//! the rig reports again), and raise no supply interruption or module fault
//! for what the watchdog did. The emulator runs the paper's PI target
//! (ambient + 8 K) on the kit's small plate at 20x; a relay cuts the link.

#![allow(clippy::unwrap_used)]

mod common;

use common::*;
use plate_fdi::AlarmEvent;
use std::time::Duration;

#[test]
fn an_actuator_outage_that_the_watchdog_zeroes_raises_no_module_alarm() {
    let dir = tempfile::tempdir().unwrap();
    let (s, _) = scenario(dir.path(), 2000.0, PI);
    let emu = Emu::start(&s, false, 2000, None);
    let relay = Relay::start(emu.actuator);
    let runner = run(&s, emu.camera, Mode::Active(Box::new(s.clone()), relay.addr), None, 420.0, |_| {});
    // Past the detector's 60 s warm-up and the PI's rise (160 s of camera time),
    // the link is cut for 1.5 s of wall time: 30 s at 20x, the watchdog fires after 2.
    std::thread::sleep(Duration::from_secs(8));
    relay.cut_for(Duration::from_millis(1500));
    let (outcome, counters, alarms) = join(runner, Duration::from_secs(90));
    let summary = emu.kill().summary();
    assert_eq!(outcome, plate_live::Outcome::DurationReached, "{counters:?}");
    assert!(summary.watchdogs >= 1, "the cut did not last past the watchdog: {summary:?}");
    assert!(counters.reconnects >= 1, "{counters:?}");
    let false_alarms: Vec<_> = alarms
        .iter()
        .filter(|a| {
            a.event == AlarmEvent::Raise
                && (a.kind.as_str() == "supply_interruption" || a.kind.as_str().starts_with("peltier_"))
        })
        .collect();
    assert!(false_alarms.is_empty(), "the watchdog's zeros were taken for a fault: {false_alarms:?}");
}
