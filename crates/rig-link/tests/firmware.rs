//! The firmware state machine: replies per the spec table, bad lines answered with the
//! specified ERR and changing nothing (outputs and watchdog alike), OK before APPLIED,
//! the watchdog firing once per silence and re-arming (also across the u32 wrap of
//! rig_ms), FAULT lines only when enabled, and the lock for another controller.

#![allow(clippy::unwrap_used)]

use rig_link::actuator_wire::{HostLine, LineReadError, RigLine};
use rig_link::firmware::{Action, Firmware, FirmwareOptions, Outcome};

fn fw() -> Firmware {
    Firmware::new(FirmwareOptions::default())
}

fn pwm(seq: u32, counts: [i16; 16]) -> String {
    HostLine::Pwm { seq, counts }.to_string()
}

fn ramp() -> [i16; 16] {
    std::array::from_fn(|i| 100 * i as i16 - 700)
}

fn applied(rig_ms: u32, counts: [i16; 16]) -> RigLine {
    RigLine::Applied { rig_ms, counts }
}

fn err(seq: u32, reason: &str) -> RigLine {
    RigLine::Err { seq, reason: reason.into() }
}

#[test]
fn hello_names_the_firmware_in_one_word() {
    let f =
        Firmware::new(FirmwareOptions { firmware_name: "plate emu 2".into(), ..FirmwareOptions::default() });
    assert_eq!(f.hello(), RigLine::Hello { firmware: "plate_emu_2".into(), n_channels: 16 });
    assert_eq!(f.hello().to_string(), "HELLO plate_emu_2 16");
}

#[test]
fn pwm_answers_ok_first_then_applied_only_when_outputs_change() {
    let mut f = fw();
    let out = f.handle_line(&pwm(1, ramp()), 10);
    assert_eq!(out.replies, vec![RigLine::Ok { seq: 1 }, applied(10, ramp())]);
    assert_eq!(out.broadcast, vec![applied(10, ramp())]);
    assert_eq!(out.action, None);
    assert_eq!(f.applied(), ramp());
    // Same values again: OK only.
    let out = f.handle_line(&pwm(2, ramp()), 20);
    assert_eq!(out.replies, vec![RigLine::Ok { seq: 2 }]);
    assert!(out.broadcast.is_empty());
    // STOP zeroes them.
    let out = f.handle_line("STOP 3", 30);
    assert_eq!(out.replies, vec![RigLine::Ok { seq: 3 }, applied(30, [0; 16])]);
    assert_eq!(f.applied(), [0; 16]);
    let out = f.handle_line("STOP 4", 40);
    assert_eq!(out.replies, vec![RigLine::Ok { seq: 4 }]);
}

#[test]
fn ping_answers_pong_with_rig_ms() {
    let mut f = fw();
    let out = f.handle_line("PING 77", 123_456);
    assert_eq!(
        out,
        Outcome { replies: vec![RigLine::Pong { seq: 77, rig_ms: 123_456 }], ..Outcome::default() }
    );
}

#[test]
fn bad_lines_get_the_specified_err_and_change_nothing() {
    let mut zeros15 = vec!["0"; 15];
    let mut vals = vec!["0"; 16];
    vals[3] = "4001";
    let cases: Vec<(String, RigLine)> = vec![
        ("garbage".into(), err(0, "unknown_verb")),
        ("".into(), err(0, "malformed")),
        ("PWM x 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0".into(), err(0, "malformed")),
        (format!("PWM 5 {}", zeros15.join(" ")), err(0, "malformed")),
        (
            {
                zeros15.push("1.5");
                format!("PWM 6 {}", zeros15.join(" "))
            },
            err(0, "malformed"),
        ),
        (format!("PWM 7 {}", vals.join(" ")), err(7, "out_of_range")),
        ("PING".into(), err(0, "malformed")),
        ("STOP 1 2".into(), err(0, "malformed")),
        ("FAULT 9 peltier_open 0 nan inf".into(), err(0, "unknown_verb")),
        ("OK 1".into(), err(0, "unknown_verb")),
    ];
    let mut f = fw();
    f.handle_line(&pwm(1, ramp()), 0);
    for (line, reply) in cases {
        let out = f.handle_line(&line, 1500);
        assert_eq!(out.replies, vec![reply], "line {line:?}");
        assert!(out.broadcast.is_empty() && out.action.is_none(), "line {line:?}");
        assert_eq!(f.applied(), ramp(), "line {line:?} changed the outputs");
    }
    // Nor did they feed the watchdog: it still falls due 2000 ms after the PWM.
    let out = f.tick(2000);
    assert_eq!(out.replies, vec![RigLine::Watchdog { rig_ms: 2000 }, applied(2000, [0; 16])]);
}

#[test]
fn framing_errors_get_err_0() {
    let mut f = fw();
    assert_eq!(
        f.handle_read_error(&LineReadError::TooLong { len: 300 }, 5).replies,
        vec![err(0, "too_long")]
    );
    assert_eq!(f.handle_read_error(&LineReadError::NotUtf8 { len: 3 }, 5).replies, vec![err(0, "not_utf8")]);
    let io = LineReadError::Io(std::io::ErrorKind::TimedOut.into());
    assert!(f.handle_read_error(&io, 5).is_empty());
}

#[test]
fn watchdog_fires_once_per_silence_and_rearms() {
    let mut f = fw();
    // Not armed at boot.
    assert!(f.tick(100_000).is_empty());
    f.handle_line(&pwm(1, ramp()), 100_000);
    assert!(f.tick(101_999).is_empty());
    let out = f.tick(102_000);
    let expected = vec![RigLine::Watchdog { rig_ms: 102_000 }, applied(102_000, [0; 16])];
    assert_eq!(out.replies, expected);
    assert_eq!(out.broadcast, expected);
    assert_eq!(f.applied(), [0; 16]);
    // Once per silence.
    for t in [102_001, 104_000, 110_000, 1_000_000] {
        assert!(f.tick(t).is_empty(), "fired again at {t}");
    }
    // A PING re-arms it; the outputs are already 0, so WATCHDOG comes alone.
    f.handle_line("PING 2", 1_000_000);
    assert!(f.tick(1_001_999).is_empty());
    assert_eq!(f.tick(1_002_000).replies, vec![RigLine::Watchdog { rig_ms: 1_002_000 }]);
    // A STOP re-arms it too, and each accepted line restarts the period.
    f.handle_line("STOP 3", 2_000_000);
    f.handle_line(&pwm(4, ramp()), 2_001_500);
    assert!(f.tick(2_003_000).is_empty());
    assert_eq!(f.tick(2_003_500).replies.len(), 2);
}

#[test]
fn watchdog_due_is_reported_before_a_late_line() {
    let mut f = fw();
    f.handle_line(&pwm(1, ramp()), 0);
    // No tick in between: the line at 5000 finds the watchdog due.
    let out = f.handle_line("PING 2", 5000);
    assert_eq!(
        out.replies,
        vec![
            RigLine::Watchdog { rig_ms: 5000 },
            applied(5000, [0; 16]),
            RigLine::Pong { seq: 2, rig_ms: 5000 }
        ]
    );
}

#[test]
fn watchdog_counts_across_the_rig_ms_wrap() {
    let mut f = fw();
    let t0 = u32::MAX - 500;
    f.handle_line(&pwm(1, ramp()), t0);
    assert!(f.tick(t0.wrapping_add(1999)).is_empty());
    assert_eq!(t0.wrapping_add(1999), 1498);
    let out = f.tick(1499);
    assert_eq!(out.replies[0], RigLine::Watchdog { rig_ms: 1499 });
    assert_eq!(f.applied(), [0; 16]);
}

#[test]
fn watchdog_can_be_disabled() {
    let mut f = Firmware::new(FirmwareOptions { watchdog_ms: 0, ..FirmwareOptions::default() });
    f.handle_line(&pwm(1, ramp()), 0);
    assert!(f.tick(u32::MAX).is_empty());
    assert_eq!(f.applied(), ramp());
}

#[test]
fn fault_lines_only_when_enabled() {
    let line = "FAULT 12 peltier_stuck 4 2500 inf";
    assert_eq!(fw().handle_line(line, 0).replies, vec![err(0, "unknown_verb")]);
    let mut f = Firmware::new(FirmwareOptions { accept_fault_lines: true, ..FirmwareOptions::default() });
    let out = f.handle_line(line, 0);
    assert_eq!(out.replies, vec![RigLine::Ok { seq: 12 }]);
    assert_eq!(
        out.action,
        Some(Action::Fault {
            kind: "peltier_stuck".into(),
            channel: 4,
            magnitude: 2500.0,
            duration_s: f64::INFINITY
        })
    );
    assert_eq!(f.handle_line("FAULT 13 peltier_stuck 16 1 1", 0).replies, vec![err(13, "out_of_range")]);
    // FAULT does not feed the watchdog.
    f.handle_line("PING 14", 0);
    f.handle_line(line, 1999);
    assert_eq!(f.tick(2000).replies, vec![RigLine::Watchdog { rig_ms: 2000 }]);
}

#[test]
fn another_controller_in_charge_locks_out_pwm_and_stop() {
    let mut f = fw();
    let out = f.set_local(ramp(), 5);
    assert_eq!(out.replies, vec![applied(5, ramp())]);
    assert_eq!(out.broadcast, vec![applied(5, ramp())]);
    f.set_host_locked(true);
    assert_eq!(f.handle_line(&pwm(1, [0; 16]), 10).replies, vec![err(1, "another_controller")]);
    assert_eq!(f.handle_line("STOP 2", 10).replies, vec![err(2, "another_controller")]);
    assert_eq!(f.handle_line("PING 3", 10).replies, vec![RigLine::Pong { seq: 3, rig_ms: 10 }]);
    // The watchdog is not the host's to trigger while locked.
    assert!(f.tick(1_000_000).is_empty());
    assert_eq!(f.applied(), ramp());
    f.set_host_locked(false);
    assert_eq!(f.handle_line("STOP 4", 1_000_000).replies.len(), 2);
}

#[test]
fn set_local_clamps_to_the_command_limit() {
    let mut f = fw();
    let mut c = [0i16; 16];
    c[0] = i16::MAX;
    c[1] = i16::MIN;
    f.set_local(c, 0);
    assert_eq!(f.applied()[..2], [4000, -4000]);
    assert!(f.set_local(f.applied(), 1).is_empty(), "no change, no APPLIED");
}
