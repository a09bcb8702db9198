//! What the loopback tests share: the kit's small plate as a scenario, the
//! rig emulator on a thread, and a live session on a thread of its own
//! (against the emulator, or a hand-driven camera server and tap).

#![allow(clippy::unwrap_used, dead_code)]

use plate_fdi::{Alarm, AlarmEvent, Detector, parse_alarm_lines};
use plate_live::{Control, Counters, LiveOptions, Outcome, Pipeline, SessionRecorder, StatusLine};
use plate_model::Scenario;
use plate_sim::{NullRecorder, Simulation};
use rig_emulator::{Emulator, EmulatorOptions};
use rig_link::actuator_client::Transport;
use rig_link::server::{CameraServer, TapServer};
use std::io::Write;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub const SPEED: f64 = 20.0;

/// The kit's small 16 x 16 plate with `extra` TOML appended, written to
/// `dir`, loaded.
pub fn scenario(dir: &Path, duration_s: f64, extra: &str) -> (Scenario, PathBuf) {
    let path = dir.join("scenario.toml");
    std::fs::write(&path, plate_test_kit::small_plate_toml("loopback", 16, duration_s, extra)).unwrap();
    (plate_io::load_scenario(&path, &[]).unwrap(), path)
}

pub const PI: &str = plate_test_kit::PI_AT_8K;

/// An emulator serving `s` on a thread until stopped.
pub struct Emu {
    pub camera: SocketAddr,
    pub actuator: SocketAddr,
    pub tap: SocketAddr,
    pub stop: Arc<AtomicBool>,
    pub thread: JoinHandle<Emulator>,
}

impl Emu {
    /// Binds (ports 0: ephemeral) and runs. `watchdog_ms = 0` disables the
    /// watchdog, so that commands going to 0 prove a STOP.
    pub fn start(
        s: &Scenario,
        internal_control: bool,
        watchdog_ms: u32,
        addrs: Option<[SocketAddr; 3]>,
    ) -> Emu {
        let a = |i: usize| addrs.map_or("127.0.0.1:0".to_string(), |a| a[i].to_string());
        let opts = EmulatorOptions {
            camera_listen: a(0),
            actuator_listen: a(1),
            tap_listen: a(2),
            speed: SPEED,
            internal_control,
            watchdog_ms,
            ..EmulatorOptions::default()
        };
        let sim = Simulation::new(s, None).unwrap();
        // A restarted emulator rebinds the ports the old one just closed.
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut emu = loop {
            match Emulator::new(sim.clone_for_test(), opts.clone()) {
                Ok(e) => break e,
                Err(e) if Instant::now() < deadline => {
                    let _ = e;
                    std::thread::sleep(Duration::from_millis(50));
                }
                Err(e) => panic!("emulator cannot start: {e}"),
            }
        };
        let (camera, actuator, tap) = (emu.camera_addr(), emu.actuator_addr(), emu.tap_addr());
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::spawn(move || {
            emu.run(&mut NullRecorder, &flag, &mut |_| {}).unwrap();
            emu
        });
        Emu { camera, actuator, tap, stop, thread }
    }

    pub fn addrs(&self) -> [SocketAddr; 3] {
        [self.camera, self.actuator, self.tap]
    }

    /// Stops the emulation and closes its sockets (as a killed process would).
    pub fn kill(self) -> Emulator {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().unwrap()
    }
}

/// Building a simulation twice from one scenario.
pub trait CloneForTest {
    fn clone_for_test(&self) -> Simulation;
}
impl CloneForTest for Simulation {
    fn clone_for_test(&self) -> Simulation {
        Simulation::new(self.scenario(), None).unwrap()
    }
}

/// Alarm lines collected in memory.
#[derive(Clone, Default)]
pub struct Shared(Arc<Mutex<Vec<u8>>>);
impl Write for Shared {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}
impl Shared {
    pub fn alarms(&self) -> Vec<Alarm> {
        parse_alarm_lines(&String::from_utf8_lossy(&self.0.lock().unwrap())).unwrap()
    }
}

pub struct Runner {
    pub alarms: Shared,
    pub stop: Arc<AtomicBool>,
    pub thread: JoinHandle<(Outcome, Counters)>,
}

pub enum Mode {
    Passive(SocketAddr),
    Active(Box<Scenario>, SocketAddr),
}

/// Starts a session against `camera` with the scenario's rig and mapping,
/// recording to `record` if given, for `duration_s` of camera time.
pub fn run(
    s: &Scenario,
    camera: SocketAddr,
    mode: Mode,
    record: Option<PathBuf>,
    duration_s: f64,
    opts_edit: impl FnOnce(&mut LiveOptions),
) -> Runner {
    let rig = s.rig();
    let mapping = s.camera.mapping();
    let det = plate_live::build_detector(&rig, &mapping, 16, 16).unwrap();
    let mut opts = LiveOptions {
        camera_addr: camera.to_string(),
        image_size: (mapping.width, mapping.height),
        point_pixels: det.shadow().point_pixels(),
        camera_timeout: Duration::from_secs(3),
        max_temp_c: 60.0,
        rig_gone_after: None,
    };
    opts_edit(&mut opts);
    let recorder = record.map(|p| {
        let meta = plate_live::session_meta(&rig, &mapping, "rig", "2026-12-13T00:00:00Z", "test", (16, 16));
        SessionRecorder::create(&p, &meta, true).unwrap()
    });
    let alarms = Shared::default();
    let mut pipe = Pipeline::new(det, Box::new(alarms.clone()), recorder);
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let thread = std::thread::spawn(move || {
        let mut on_status = |_: &StatusLine| {};
        let mut ctl = Control {
            stop: &flag,
            duration_s: Some(duration_s),
            status_every: None,
            on_status: &mut on_status,
        };
        let outcome = match mode {
            Mode::Passive(tap) => plate_live::run_passive(&opts, &tap.to_string(), &mut pipe, &mut ctl),
            Mode::Active(sc, act) => {
                plate_live::run_active(&opts, Transport::Tcp(act.to_string()), &sc, &mut pipe, &mut ctl)
            }
        };
        (outcome.unwrap(), pipe.finish().unwrap())
    });
    Runner { alarms, stop, thread }
}

/// A session's options on a hand-driven camera server: `det`'s points in
/// an image of `image_size`, 80 deg C at most, no rig-gone bound.
pub fn camera_options(
    cam: &CameraServer,
    image_size: (u32, u32),
    det: &Detector,
    camera_timeout: Duration,
) -> LiveOptions {
    LiveOptions {
        camera_addr: cam.local_addr().to_string(),
        image_size,
        point_pixels: det.shadow().point_pixels(),
        camera_timeout,
        max_temp_c: 80.0,
        rig_gone_after: None,
    }
}

/// A passive session of `det` on a hand-driven camera server and tap, on a
/// thread until the returned flag is raised (no duration, alarms dropped,
/// a 3 s camera timeout, 80 deg C at most), recording into `recorder` if
/// given: the runner the camera-host tests feed frame by frame. The thread
/// gives the session's counters.
pub fn passive_runner(
    cam: &CameraServer,
    tap: &TapServer,
    image_size: (u32, u32),
    det: Detector,
    recorder: Option<SessionRecorder>,
) -> (Arc<AtomicBool>, JoinHandle<Counters>) {
    let opts = camera_options(cam, image_size, &det, Duration::from_secs(3));
    let tap_addr = tap.local_addr().to_string();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let runner = std::thread::spawn(move || {
        let mut pipe = Pipeline::new(det, Box::new(std::io::sink()), recorder);
        let mut quiet = |_: &StatusLine| {};
        let mut ctl = Control { stop: &flag, duration_s: None, status_every: None, on_status: &mut quiet };
        plate_live::run_passive(&opts, &tap_addr, &mut pipe, &mut ctl).unwrap();
        pipe.finish().unwrap()
    });
    (stop, runner)
}

/// Waits for the runner to end by itself (its duration), within `limit`.
pub fn join(r: Runner, limit: Duration) -> (Outcome, Counters, Vec<Alarm>) {
    let deadline = Instant::now() + limit;
    while !r.thread.is_finished() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    r.stop.store(true, Ordering::Relaxed);
    let (o, c) = r.thread.join().unwrap();
    (o, c, r.alarms.alarms())
}

pub fn raised(alarms: &[Alarm], kind: &str) -> Vec<Alarm> {
    alarms.iter().filter(|a| a.event == AlarmEvent::Raise && a.kind.as_str() == kind).cloned().collect()
}

/// A TCP relay to `upstream` that can cut its link: [`Relay::cut_for`]
/// closes the connections and refuses new ones (accepted, then closed at
/// once) for a while, as a cable pulled and plugged back in.
pub struct Relay {
    pub addr: SocketAddr,
    refuse_until: Arc<Mutex<Option<Instant>>>,
    live: Arc<Mutex<Vec<std::net::TcpStream>>>,
}

impl Relay {
    pub fn start(upstream: SocketAddr) -> Relay {
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let refuse_until: Arc<Mutex<Option<Instant>>> = Arc::default();
        let live: Arc<Mutex<Vec<std::net::TcpStream>>> = Arc::default();
        let (refuse, open) = (refuse_until.clone(), live.clone());
        std::thread::spawn(move || {
            for client in listener.incoming() {
                let Ok(client) = client else { return };
                if refuse.lock().unwrap().is_some_and(|t| Instant::now() < t) {
                    drop(client);
                    continue;
                }
                let Ok(up) = std::net::TcpStream::connect(upstream) else { continue };
                open.lock().unwrap().extend([client.try_clone().unwrap(), up.try_clone().unwrap()]);
                for (mut from, mut to) in
                    [(client.try_clone().unwrap(), up.try_clone().unwrap()), (up, client)]
                {
                    std::thread::spawn(move || {
                        let _ = std::io::copy(&mut from, &mut to);
                        let _ = to.shutdown(std::net::Shutdown::Both);
                        let _ = from.shutdown(std::net::Shutdown::Both);
                    });
                }
            }
        });
        Relay { addr, refuse_until, live }
    }

    /// Cuts every connection now and refuses new ones for `d`.
    pub fn cut_for(&self, d: Duration) {
        *self.refuse_until.lock().unwrap() = Some(Instant::now() + d);
        for s in self.live.lock().unwrap().drain(..) {
            let _ = s.shutdown(std::net::Shutdown::Both);
        }
    }
}
