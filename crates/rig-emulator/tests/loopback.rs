//! The emulator over loopback at 20x real time: a small plate (16 x 16, CN)
//! served on ephemeral ports, driven by raw TCP clients that speak the
//! protocol byte for byte. Bounds on timing are loose (factors of 2 on
//! ratios) and every wait has a deadline, so that a loaded machine slows the
//! tests without failing them.

#![allow(clippy::field_reassign_with_default)] // tests tweak defaults one field at a time

use plate_model::{Fault, FaultKind, InputSpec, Method, N_PATCHES, Scenario};
use plate_sim::Simulation;
use plate_test_kit::Collect;
use rig_emulator::{Emulator, EmulatorEvent, EmulatorOptions, EmulatorSummary, RigClocks};
use rig_link::actuator_wire::{RigLine, parse_rig_line};
use rig_link::camera_wire::{WireFrame, read_frame};
use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

const SPEED: f64 = 20.0;
/// Generous: the emulator thread shares two cores with other test binaries.
const DEADLINE: Duration = Duration::from_secs(10);

/// What the emulator thread hands back.
struct Finished {
    summary: EmulatorSummary,
    rec: Collect,
    labels: Vec<Fault>,
    events: Vec<EmulatorEvent>,
    sim: Simulation,
}

struct Running {
    camera: SocketAddr,
    actuator: SocketAddr,
    tap: SocketAddr,
    stop: Arc<AtomicBool>,
    go: std::sync::mpsc::Sender<()>,
    thread: JoinHandle<Finished>,
}

impl Running {
    /// Starts the emulation (clients that must see its first lines connect before).
    fn go(&self) {
        self.go.send(()).expect("the emulator thread waits");
    }

    fn finish(self) -> Finished {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().expect("the emulator thread does not panic")
    }
}

fn small_plate(duration_s: f64) -> Scenario {
    let mut s = Scenario::default();
    s.grid.nx = 16;
    s.grid.ny = 16;
    s.solver.method = Method::CrankNicolson;
    s.run.duration_s = duration_s;
    s.camera.ffc_interval_s = 0.0;
    s
}

/// An emulator bound and waiting for [`Running::go`].
fn start(s: Scenario, internal_control: bool) -> Running {
    start_with(s, internal_control, EmulatorOptions::default().watchdog_ms)
}

fn start_with(s: Scenario, internal_control: bool, watchdog_ms: u32) -> Running {
    let opts = EmulatorOptions {
        watchdog_ms,
        camera_listen: "127.0.0.1:0".into(),
        actuator_listen: "127.0.0.1:0".into(),
        tap_listen: "127.0.0.1:0".into(),
        speed: SPEED,
        internal_control,
        ..EmulatorOptions::default()
    };
    let sim = Simulation::new(&s, None).expect("valid scenario");
    let mut emu = Emulator::new(sim, opts).expect("binds ephemeral ports");
    let (camera, actuator, tap) = (emu.camera_addr(), emu.actuator_addr(), emu.tap_addr());
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let (go, wait) = std::sync::mpsc::channel();
    let thread = std::thread::spawn(move || {
        let _ = wait.recv();
        let mut rec = Collect::default();
        let mut events = Vec::new();
        let summary = emu.run(&mut rec, &flag, &mut |e| events.push(e.clone())).expect("the emulation runs");
        let labels = emu.labels();
        Finished { summary, rec, labels, events, sim: emu.into_simulation() }
    });
    Running { camera, actuator, tap, stop, go, thread }
}

/// A line client (actuator link or tap) with a read deadline per line.
struct Lines {
    stream: TcpStream,
    reader: BufReader<TcpStream>,
}

impl Lines {
    fn connect(addr: SocketAddr) -> Lines {
        let stream = TcpStream::connect(addr).expect("connects");
        stream.set_read_timeout(Some(Duration::from_millis(50))).expect("timeout");
        let reader = BufReader::new(stream.try_clone().expect("clone"));
        Lines { stream, reader }
    }

    fn send(&mut self, line: &str) {
        self.stream.write_all(format!("{line}\n").as_bytes()).expect("writes");
    }

    /// The next line, or None if none comes within `within`.
    fn next(&mut self, within: Duration) -> Option<RigLine> {
        let deadline = Instant::now() + within;
        let mut buf = String::new();
        while Instant::now() < deadline {
            match self.reader.read_line(&mut buf) {
                Ok(0) => return None,
                Ok(_) if buf.ends_with('\n') => {
                    return Some(parse_rig_line(buf.trim_end()).unwrap_or_else(|e| panic!("{buf:?}: {e:?}")));
                }
                Ok(_) => {}
                Err(e)
                    if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
                Err(e) => panic!("read failed: {e}"),
            }
        }
        None
    }

    /// Lines until one matches `want`; panics at the deadline.
    fn until(&mut self, what: &str, want: impl Fn(&RigLine) -> bool) -> (RigLine, Vec<RigLine>) {
        let deadline = Instant::now() + DEADLINE;
        let mut before = Vec::new();
        while Instant::now() < deadline {
            if let Some(l) = self.next(Duration::from_millis(100)) {
                if want(&l) {
                    return (l, before);
                }
                before.push(l);
            }
        }
        panic!("no {what} within {DEADLINE:?}; got {before:?}")
    }
}

fn pwm(seq: u32, counts: i16) -> String {
    format!("PWM {seq}{}", format!(" {counts}").repeat(N_PATCHES))
}

fn is_applied(l: &RigLine) -> bool {
    matches!(l, RigLine::Applied { .. })
}

#[test]
fn frames_come_paced_at_speed_and_stamped_in_simulated_time() {
    let run = start(small_plate(30.0), false);
    run.go();
    let mut cam = TcpStream::connect(run.camera).expect("connects");
    cam.set_read_timeout(Some(DEADLINE)).expect("timeout");
    let mut frames: Vec<(Instant, WireFrame)> = Vec::new();
    while frames.len() < 60 {
        let f = read_frame(&mut cam).expect("a whole frame");
        frames.push((Instant::now(), f));
    }
    let fin = run.finish();
    let period_us = 1e6 / 8.7;
    let (first, last) = (&frames[0], &frames[frames.len() - 1]);
    assert_eq!((first.1.width, first.1.height, first.1.pixels.len()), (80, 60, 4800));
    assert!(
        first.1.t_capture_us >= RigClocks::default().camera_start_us,
        "the camera clock does not start at 0"
    );
    for w in frames.windows(2) {
        let ids = w[1].1.frame_id.wrapping_sub(w[0].1.frame_id);
        assert!(ids >= 1, "frame ids increase");
        let step_us = (w[1].1.t_capture_us - w[0].1.t_capture_us) as f64 / ids as f64;
        assert!((0.5..2.0).contains(&(step_us / period_us)), "t_capture step {step_us} us per frame id");
    }
    // Plate at ambient: pixels are centikelvin near 298.15 K.
    let mid = first.1.pixels[30 * 80 + 40];
    assert!((29_700..29_930).contains(&mid), "centre pixel {mid} ck");
    let sim_span_s = (last.1.t_capture_us - first.1.t_capture_us) as f64 * 1e-6;
    let wall_span_s = last.0.duration_since(first.0).as_secs_f64();
    let ratio = sim_span_s / wall_span_s;
    assert!((SPEED / 2.0..SPEED * 2.0).contains(&ratio), "simulated/wall = {ratio} at speed {SPEED}");
    assert!(fin.summary.frames >= 60, "{:?}", fin.summary);
    assert_eq!(
        fin.rec.frames.len() as u64,
        fin.summary.frames + fin.summary.frames_late,
        "all frames recorded"
    );
}

#[test]
fn pwm_gets_ok_then_applied_and_warms_the_plate_from_the_applied_time() {
    // No watchdog here: the test must not depend on feeding it in time.
    let run = start_with(small_plate(60.0), false, 0);
    run.go();
    let mut act = Lines::connect(run.actuator);
    let (hello, _) = act.until("HELLO", |l| matches!(l, RigLine::Hello { .. }));
    assert!(matches!(hello, RigLine::Hello { n_channels: 16, .. }));
    act.send(&pwm(7, 4000));
    assert_eq!(act.next(DEADLINE), Some(RigLine::Ok { seq: 7 }), "OK first");
    let applied = act.next(DEADLINE).expect("then APPLIED");
    let RigLine::Applied { rig_ms, counts } = applied else { panic!("APPLIED expected, got {applied:?}") };
    assert_eq!(counts, [4000; N_PATCHES]);
    // About 8 s simulated of heating.
    std::thread::sleep(Duration::from_secs_f64(8.0 / SPEED));
    let mut fin = run.finish();
    let (t_on, row) = fin.rec.commands[1];
    assert_eq!(row, [4000; N_PATCHES]);
    assert_eq!(
        RigClocks::default().rig_ms(t_on),
        rig_ms,
        "APPLIED carries the time the plate saw the change"
    );
    let rise: Vec<f64> = fin.sim.points_c().iter().map(|t| t - 25.0).collect();
    assert!(rise.iter().all(|&r| r > 0.3), "every point warms under full heating: {rise:?}");
}

#[test]
fn silence_gives_one_watchdog_and_zeros_and_the_tap_sees_it_all() {
    let run = start(small_plate(60.0), false);
    let mut tap = Lines::connect(run.tap);
    let mut act = Lines::connect(run.actuator);
    tap.until("HELLO on the tap", |l| matches!(l, RigLine::Hello { .. }));
    act.until("HELLO", |l| matches!(l, RigLine::Hello { .. }));
    run.go();
    act.send(&pwm(1, 1500));
    let (ok, _) = act.until("OK", |l| matches!(l, RigLine::Ok { .. }));
    assert_eq!(ok, RigLine::Ok { seq: 1 });
    act.until("APPLIED 1500", is_applied);
    let (wd, between) = act.until("WATCHDOG", |l| matches!(l, RigLine::Watchdog { .. }));
    assert!(between.is_empty(), "nothing between APPLIED and WATCHDOG: {between:?}");
    let zeros = act.next(DEADLINE).expect("APPLIED after WATCHDOG");
    assert!(matches!(zeros, RigLine::Applied { counts, .. } if counts == [0; N_PATCHES]), "{zeros:?}");
    // Another 5 s simulated of silence: no second WATCHDOG.
    let quiet = act.next(Duration::from_secs_f64(5.0 / SPEED));
    assert_eq!(quiet, None, "one WATCHDOG per silence");
    let fin = run.finish();
    let tap_lines: Vec<RigLine> = std::iter::from_fn(|| tap.next(Duration::from_millis(300))).collect();
    let want = vec![
        RigLine::Applied { rig_ms: applied_ms(&fin, 1), counts: [1500; N_PATCHES] },
        wd.clone(),
        zeros.clone(),
    ];
    assert_eq!(tap_lines, want, "the tap carries APPLIED, WATCHDOG, APPLIED");
    assert_eq!(fin.summary.watchdogs, 1);
    assert_eq!(fin.events.iter().filter(|e| matches!(e, EmulatorEvent::Watchdog { .. })).count(), 1);
    // The plate saw the zeros about 2 s after the PWM (the watchdog is checked every
    // 5 ms of wall time = 0.1 s simulated; allow for a slow machine).
    let (t_pwm, t_zero) = (fin.rec.commands[1].0, fin.rec.commands[2].0);
    assert_eq!(fin.rec.commands[2].1, [0; N_PATCHES]);
    assert!((2.0..4.0).contains(&(t_zero - t_pwm)), "watchdog after {} s simulated", t_zero - t_pwm);
}

/// The rig_ms of command row `i` of the recording.
fn applied_ms(fin: &Finished, i: usize) -> u32 {
    RigClocks::default().rig_ms(fin.rec.commands[i].0)
}

#[test]
fn a_fault_line_is_injected_into_the_plate_and_its_labels() {
    let run = start(small_plate(60.0), false);
    run.go();
    let mut act = Lines::connect(run.actuator);
    act.send("FAULT 9 peltier_open 5 nan inf");
    let (ok, _) = act.until("OK 9", |l| matches!(l, RigLine::Ok { .. } | RigLine::Err { .. }));
    assert_eq!(ok, RigLine::Ok { seq: 9 });
    act.send("FAULT 10 camera_bias 3 0.5 1");
    act.send("FAULT 11 warp_drive -1 nan inf");
    let (e10, _) = act.until("ERR 10", |l| matches!(l, RigLine::Err { .. }));
    let (e11, _) = act.until("ERR 11", |l| matches!(l, RigLine::Err { .. }));
    assert_eq!(
        e10,
        RigLine::Err { seq: 10, reason: "invalid_fault".into() },
        "camera faults take channel -1"
    );
    assert_eq!(e11, RigLine::Err { seq: 11, reason: "unknown_kind".into() });
    act.send("FAULT 12 camera_bias -1 0.5 2.5");
    let (ok, _) = act.until("OK 12", |l| matches!(l, RigLine::Ok { .. } | RigLine::Err { .. }));
    assert_eq!(ok, RigLine::Ok { seq: 12 });
    let fin = run.finish();
    let injected: Vec<(FaultKind, i32)> = fin.labels.iter().map(|f| (f.kind, f.channel)).collect();
    assert_eq!(injected, vec![(FaultKind::PeltierOpen, 5), (FaultKind::CameraBias, -1)]);
    let bias = fin.labels[1];
    assert!((bias.t_end_s - bias.t_start_s - 2.5).abs() < 1e-9 && bias.magnitude == 0.5, "{bias:?}");
    assert!(fin.labels[0].t_start_s >= 0.0 && fin.labels[0].t_end_s.is_infinite());
    assert_eq!(fin.summary.faults_injected, 2);
}

#[test]
fn malformed_and_refused_lines_get_err_and_change_nothing() {
    let run = start(small_plate(60.0), false);
    run.go();
    let mut act = Lines::connect(run.actuator);
    act.until("HELLO", |l| matches!(l, RigLine::Hello { .. }));
    act.send("PWM x 1 2");
    act.send(&pwm(3, 5000));
    act.send("JUMP 4");
    act.send("PING 5");
    let replies: Vec<RigLine> = (0..4).map(|_| act.next(DEADLINE).expect("a reply per line")).collect();
    assert!(matches!(&replies[0], RigLine::Err { seq: 0, .. }), "{replies:?}");
    assert_eq!(replies[1], RigLine::Err { seq: 3, reason: "out_of_range".into() });
    assert!(matches!(&replies[2], RigLine::Err { seq: 0, .. }), "{replies:?}");
    assert!(matches!(&replies[3], RigLine::Pong { seq: 5, .. }), "{replies:?}");
    let fin = run.finish();
    assert_eq!(fin.rec.commands, vec![(0.0, [0; N_PATCHES])], "the plate only ever saw zeros");
}

#[test]
fn a_client_that_leaves_mid_line_does_not_stop_the_emulator() {
    let run = start(small_plate(60.0), false);
    run.go();
    {
        let mut gone = TcpStream::connect(run.actuator).expect("connects");
        gone.write_all(b"PWM 4 100 100 10").expect("writes");
        // Dropped here, mid-line.
    }
    let mut cam = TcpStream::connect(run.camera).expect("connects");
    cam.set_read_timeout(Some(DEADLINE)).expect("timeout");
    drop(read_frame(&mut cam).expect("a frame").pixels);
    drop(cam); // and a camera client that leaves between frames
    let mut act = Lines::connect(run.actuator);
    act.send("PING 6");
    let (pong, _) = act.until("PONG", |l| matches!(l, RigLine::Pong { .. }));
    assert!(matches!(pong, RigLine::Pong { seq: 6, .. }));
    let mut cam = TcpStream::connect(run.camera).expect("reconnects");
    cam.set_read_timeout(Some(DEADLINE)).expect("timeout");
    read_frame(&mut cam).expect("frames still flow");
    let fin = run.finish();
    assert_eq!(fin.rec.commands, vec![(0.0, [0; N_PATCHES])], "the half line applied nothing");
    assert!(fin.summary.stopped_early, "stopped by the flag, not by a client");
}

#[test]
fn internal_control_drives_the_rig_and_refuses_the_host() {
    let mut s = small_plate(60.0);
    s.inputs.push(InputSpec::Constant { channels: Some(vec![0]), counts: 2000.0, t_start_s: 1.0 });
    let run = start(s, true);
    let mut tap = Lines::connect(run.tap);
    let mut act = Lines::connect(run.actuator);
    tap.until("HELLO on the tap", |l| matches!(l, RigLine::Hello { .. }));
    run.go();
    let (applied, _) = tap.until("APPLIED on the tap", is_applied);
    let mut want = [0; N_PATCHES];
    want[0] = 2000;
    assert!(matches!(applied, RigLine::Applied { counts, .. } if counts == want), "{applied:?}");
    act.send(&pwm(21, 100));
    let (err, _) = act.until("ERR 21", |l| matches!(l, RigLine::Err { .. }));
    assert_eq!(err, RigLine::Err { seq: 21, reason: "another_controller".into() });
    let fin = run.finish();
    assert_eq!(fin.summary.watchdogs, 0, "no watchdog while another controller is in charge");
    let rows: Vec<[i16; N_PATCHES]> = fin.rec.commands.iter().map(|c| c.1).collect();
    assert_eq!(rows, vec![[0; N_PATCHES], want], "the scenario's input, not the host's PWM");
}

/// A client writing lines as fast as it can (and reading its replies, so the
/// server keeps it) must not stop the camera stream: the emulator handles at
/// most `LINES_PER_TURN` lines between two looks at the frames, and the line
/// server's queue is bounded.
#[test]
fn a_client_flooding_the_line_server_does_not_stop_the_frames() {
    let run = start(small_plate(60.0), false);
    run.go();
    let flood = TcpStream::connect(run.actuator).expect("connects");
    let mut replies = flood.try_clone().expect("clone");
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let writer = std::thread::spawn(move || {
        let mut w = flood;
        let burst = "PING 7\n".repeat(512);
        let mut lines = 0u64;
        while !s.load(Ordering::Relaxed) && w.write_all(burst.as_bytes()).is_ok() {
            lines += 512;
        }
        lines
    });
    std::thread::spawn(move || std::io::copy(&mut replies, &mut std::io::sink()));
    std::thread::sleep(Duration::from_millis(300));
    let mut cam = TcpStream::connect(run.camera).expect("connects");
    cam.set_read_timeout(Some(DEADLINE)).expect("timeout");
    // 2 s of wall time at 20x is 40 s simulated: about 340 frames.
    let started = Instant::now();
    let mut frames = 0;
    while started.elapsed() < Duration::from_secs(2) {
        read_frame(&mut cam).expect("frames keep coming under the flood");
        frames += 1;
    }
    stop.store(true, Ordering::Relaxed);
    let lines = writer.join().expect("writer");
    let _ = run.finish();
    assert!(lines > 10_000, "the flood was only {lines} lines: the test proves nothing");
    assert!(frames >= 50, "only {frames} frames in 2 s of wall time under a flood of {lines} lines");
}
