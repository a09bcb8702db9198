//! The rig emulator: the plate twin behind the rig's three protocols
//! (`spec/rig-protocol.md`), so that a live runner, a shadow-mode monitor or
//! the firmware's own host software can be tested without hardware.
//!
//! An [`Emulator`] owns a [`Simulation`] of a scenario (its truth
//! parameters and fault schedule), a [`Firmware`] state machine and three
//! servers:
//!
//! - the camera stream (default port 5995): every frame the simulated camera
//!   takes becomes a [`WireFrame`], published when it is due;
//! - the actuator link (5996): each line goes through
//!   [`Firmware::handle_line`], clocked in simulated milliseconds; replies go
//!   to the sender, `APPLIED`/`WATCHDOG` also to the other connections and to
//!   the tap; the applied commands drive the plate through
//!   [`Simulation::set_external_commands`] from the simulated instant the
//!   line was handled;
//! - the tap (5997): `HELLO`, then every `APPLIED` and `WATCHDOG`.
//!
//! # Pacing
//!
//! Simulated time = wall time x `speed`. The emulator sleeps until each
//! frame is due, handling actuator lines and the 2 s watchdog meanwhile.
//! It never sends late frames in a burst. A frame that is ready more than
//! one frame period (wall) after it was due is not sent, as a camera host
//! drops frames it could not forward in time: the client sees the gap in
//! `frame_id`, and the clock map stays affine. Only when the twin is more
//! than [`MAX_LATENESS_S`] behind (a large grid at a high speed) does the
//! simulated clock slip: it is re-anchored to the late frame, which is sent
//! ([`EmulatorEvent::FellBehind`]), and the stream goes on at its spacing,
//! slower relative to wall time. The recorder gets every frame the camera
//! took, sent or not.
//!
//! # Clocks
//!
//! `t_capture_us` and `rig_ms` count simulated time from the non-zero starts
//! of [`RigClocks`] (two unrelated offsets, as two computers that booted
//! separately), so that clients cannot assume either starts at 0; `rig_ms`
//! wraps like the board's u32 counter. A line is handled at the simulated
//! time its event is taken off the server's queue.
//!
//! # Modes
//!
//! - Host control (default): the scenario's inputs and controller are
//!   replaced, from t = 0, by the commands the host sends (0 until the first
//!   `PWM`). The faults of the scenario still act downstream of them.
//! - [`EmulatorOptions::internal_control`]: the scenario's own inputs and
//!   controller drive the rig, as the original Simulink model would; host
//!   `PWM`/`STOP` get `ERR <seq> another_controller`, and every command
//!   change is announced as `APPLIED` on the tap and the actuator link, so
//!   passive shadow mode sees real traffic.
//!
//! # Faults at run time
//!
//! `FAULT <seq> <kind> <channel> <magnitude|nan> <duration_s|inf>` (an
//! emulator extension of the actuator link) injects a fault of the label
//! vocabulary at the current simulated time, for `duration_s`. It is answered
//! `OK <seq>` once injected, or `ERR <seq> <reason>` when the twin refuses
//! it: `unknown_kind`, `invalid_fault` (a channel or magnitude the kind does
//! not take, a zero duration), `unsupported` (a `disturbance` under the
//! reduced solver). Injected faults are part of
//! [`Simulation::labels`], so a recording's `/labels` must be written after
//! the run (see [`Emulator::labels`]).
//!
//! # Choices where the spec is silent
//!
//! - `fpa_temp_ck`: the twin has no model of the camera's own temperature;
//!   with telemetry on, frames carry the ambient air temperature (the camera
//!   sits in it), otherwise 0 (unknown).
//! - The end of the scenario ends the emulation; nothing special is sent
//!   (the connections close when the emulator is dropped).
//! - The watchdog is checked at least every [`EmulatorOptions::poll`] of wall
//!   time, so at a speed-up it fires up to `poll x speed` of simulated time
//!   after its 2 s; its `WATCHDOG`/`APPLIED` carry the simulated time at
//!   which it did fire, and the plate sees the zeros from that time.

mod pacing;

pub use pacing::{Pacer, RigClocks};

use plate_model::{Fault, FaultKind, N_PATCHES};
use plate_sim::camera::Frame;
use plate_sim::{Recorder, RecorderError, SimError, Simulation};
use rig_link::actuator_wire::RigLine;
use rig_link::camera_wire::{MAX_DIM, WireFrame};
use rig_link::firmware::{Action, Firmware, FirmwareOptions, Outcome};
use rig_link::server::{CameraServer, LineServer, ServerEvent, TapServer};
use std::collections::BTreeSet;
use std::fmt;
use std::net::SocketAddr;
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Wall time behind schedule beyond which the simulated clock slips instead
/// of frames being dropped, s.
pub const MAX_LATENESS_S: f64 = 0.5;

/// Actuator lines handled at most between two looks at the frame schedule.
pub const LINES_PER_TURN: usize = 64;

/// Events closer than this (simulated) are the same instant, s.
const SAME_INSTANT_S: f64 = 1e-9;

/// How an [`Emulator`] serves its scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorOptions {
    /// Camera stream address (`host:port`; port 0 picks a free one).
    pub camera_listen: String,
    /// Actuator link address.
    pub actuator_listen: String,
    /// Tap address.
    pub tap_listen: String,
    /// Simulated seconds per wall second (finite, > 0).
    pub speed: f64,
    /// The scenario's own inputs and controller drive the rig; host commands are refused.
    pub internal_control: bool,
    /// Host silence after which the firmware zeroes the commands, simulated ms (0: never).
    pub watchdog_ms: u32,
    /// Name in the `HELLO` lines.
    pub firmware_name: String,
    /// Start values of the camera's and the board's clocks.
    pub clocks: RigClocks,
    /// Longest wall time between two looks at the watchdog and the client counts.
    pub poll: Duration,
}

impl Default for EmulatorOptions {
    /// The protocol's default ports on loopback, real time, host control, 2 s watchdog.
    fn default() -> Self {
        Self {
            camera_listen: "127.0.0.1:5995".into(),
            actuator_listen: "127.0.0.1:5996".into(),
            tap_listen: "127.0.0.1:5997".into(),
            speed: 1.0,
            internal_control: false,
            watchdog_ms: 2000,
            firmware_name: format!("twin-emulator-{}", env!("CARGO_PKG_VERSION")),
            clocks: RigClocks::default(),
            poll: Duration::from_millis(5),
        }
    }
}

/// Which of the three servers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Link {
    /// The camera stream.
    Camera,
    /// The actuator link.
    Actuator,
    /// The tap.
    Tap,
}

impl fmt::Display for Link {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Link::Camera => "camera",
            Link::Actuator => "actuator",
            Link::Tap => "tap",
        })
    }
}

/// Why an emulator could not start or go on.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    /// A server could not listen.
    #[error("cannot listen for the {link} link on {addr}: {source}")]
    Bind {
        /// Which server.
        link: Link,
        /// The address asked for.
        addr: String,
        /// Why.
        source: std::io::Error,
    },
    /// The scenario has no camera: there is nothing to stream or pace by.
    #[error("the emulator needs the scenario's camera (camera.enabled = true)")]
    NoCamera,
    /// The camera image does not fit the wire format.
    #[error("camera image {width} x {height} does not fit the wire format (1..={MAX_DIM} per side)")]
    ImageSize {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },
    /// The speed is not a finite positive number.
    #[error("speed {0} must be a finite number > 0")]
    Speed(f64),
    /// The simulation failed (a recorder error included).
    #[error(transparent)]
    Sim(#[from] SimError),
}

/// Something worth telling the operator; [`Emulator::run`] hands each to its callback.
#[derive(Debug, Clone, PartialEq)]
pub enum EmulatorEvent {
    /// A client opened the actuator link.
    ActuatorConnected {
        /// Connection number.
        conn: u64,
        /// Its address.
        peer: SocketAddr,
    },
    /// A client of the actuator link went away.
    ActuatorDisconnected {
        /// Connection number.
        conn: u64,
        /// Why, in words.
        reason: String,
    },
    /// The number of camera or tap clients changed.
    Clients {
        /// Which server.
        link: Link,
        /// Clients connected now.
        n: usize,
    },
    /// The host was silent for the watchdog period: every command went to 0.
    Watchdog {
        /// Simulated time, s.
        t_s: f64,
        /// The board's clock.
        rig_ms: u32,
    },
    /// A `FAULT` line was injected into the twin.
    FaultInjected {
        /// The fault, on the simulated clock.
        fault: Fault,
    },
    /// A `FAULT` line was refused.
    FaultRefused {
        /// Simulated time, s.
        t_s: f64,
        /// Why.
        reason: String,
    },
    /// The simulation could not keep up: the simulated clock slipped.
    FellBehind {
        /// Simulated time of the late frame, s.
        t_s: f64,
        /// How late it was, wall seconds.
        late_s: f64,
    },
}

impl fmt::Display for EmulatorEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EmulatorEvent::ActuatorConnected { conn, peer } => {
                write!(f, "actuator: client {peer} connected (connection {conn})")
            }
            EmulatorEvent::ActuatorDisconnected { conn, reason } => {
                write!(f, "actuator: connection {conn} closed: {reason}")
            }
            EmulatorEvent::Clients { link, n } => write!(f, "{link}: {n} client(s) connected"),
            EmulatorEvent::Watchdog { t_s, rig_ms } => {
                write!(f, "t = {t_s:.3} s: watchdog fired (rig_ms {rig_ms}): every command set to 0")
            }
            EmulatorEvent::FaultInjected { fault } => write!(
                f,
                "t = {:.3} s: fault injected: {} channel {} magnitude {} until {} s",
                fault.t_start_s, fault.kind, fault.channel, fault.magnitude, fault.t_end_s
            ),
            EmulatorEvent::FaultRefused { t_s, reason } => {
                write!(f, "t = {t_s:.3} s: fault refused: {reason}")
            }
            EmulatorEvent::FellBehind { t_s, late_s } => write!(
                f,
                "t = {t_s:.3} s: the twin cannot keep up at this speed ({late_s:.3} s behind wall time); \
                 the simulated clock slipped"
            ),
        }
    }
}

/// What a finished (or stopped) emulation reports.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorSummary {
    /// Simulated time reached, s.
    pub simulated_s: f64,
    /// Whether it stopped before the scenario's end (stop flag or recorder).
    pub stopped_early: bool,
    /// Frames published on the camera stream.
    pub frames: u64,
    /// Frames not published because they were ready too late (a `frame_id` gap for clients).
    pub frames_late: u64,
    /// Times the watchdog fired.
    pub watchdogs: u64,
    /// Faults injected from `FAULT` lines.
    pub faults_injected: u64,
    /// Times the simulated clock slipped behind wall time x speed.
    pub slips: u64,
}

/// The scenario served over the rig's protocols; see the crate docs.
pub struct Emulator {
    sim: Simulation,
    firmware: Firmware,
    camera: CameraServer,
    actuator: LineServer,
    tap: TapServer,
    opts: EmulatorOptions,
    size: (u16, u16),
    fpa_temp_ck: u16,
    frame_period_s: f64,
    pacer: Pacer,
    conns: BTreeSet<u64>,
    n_camera: usize,
    n_tap: usize,
    summary: EmulatorSummary,
}

impl Emulator {
    /// Binds the three servers for `sim` (served from its current time, normally 0).
    pub fn new(sim: Simulation, opts: EmulatorOptions) -> Result<Self, EmulatorError> {
        if !(opts.speed.is_finite() && opts.speed > 0.0) {
            return Err(EmulatorError::Speed(opts.speed));
        }
        let cam = &sim.scenario().camera;
        if !cam.enabled {
            return Err(EmulatorError::NoCamera);
        }
        let fits = |v: u32| (1..=MAX_DIM as u32).contains(&v);
        if !(fits(cam.width) && fits(cam.height)) {
            return Err(EmulatorError::ImageSize { width: cam.width, height: cam.height });
        }
        let size = (cam.width as u16, cam.height as u16);
        let ambient_ck = (sim.rig().losses.ambient_c + plate_model::KELVIN_OFFSET) * 100.0;
        let fpa_temp_ck =
            if cam.telemetry { ambient_ck.round().clamp(0.0, u16::MAX as f64) as u16 } else { 0 };
        let frame_period_s = 1.0 / cam.frame_rate_hz;
        // Re-anchored when the run starts.
        let pacer = Pacer::new(Instant::now(), 0.0, opts.speed);
        let mut firmware = Firmware::new(FirmwareOptions {
            watchdog_ms: opts.watchdog_ms,
            firmware_name: opts.firmware_name.clone(),
            accept_fault_lines: true,
        });
        firmware.set_host_locked(opts.internal_control);
        let bind_err = |link, addr: &String| {
            let addr = addr.clone();
            move |source| EmulatorError::Bind { link, addr, source }
        };
        let camera =
            CameraServer::bind(&opts.camera_listen).map_err(bind_err(Link::Camera, &opts.camera_listen))?;
        let actuator = LineServer::bind_with_hello(&opts.actuator_listen, firmware.hello())
            .map_err(bind_err(Link::Actuator, &opts.actuator_listen))?;
        let tap = TapServer::bind(&opts.tap_listen, firmware.hello())
            .map_err(bind_err(Link::Tap, &opts.tap_listen))?;
        Ok(Self {
            sim,
            firmware,
            camera,
            actuator,
            tap,
            opts,
            size,
            fpa_temp_ck,
            frame_period_s,
            pacer,
            conns: BTreeSet::new(),
            n_camera: 0,
            n_tap: 0,
            summary: EmulatorSummary {
                simulated_s: 0.0,
                stopped_early: false,
                frames: 0,
                frames_late: 0,
                watchdogs: 0,
                faults_injected: 0,
                slips: 0,
            },
        })
    }

    /// The camera stream's bound address.
    pub fn camera_addr(&self) -> SocketAddr {
        self.camera.local_addr()
    }

    /// The actuator link's bound address.
    pub fn actuator_addr(&self) -> SocketAddr {
        self.actuator.local_addr()
    }

    /// The tap's bound address.
    pub fn tap_addr(&self) -> SocketAddr {
        self.tap.local_addr()
    }

    /// The simulation being served.
    pub fn simulation(&self) -> &Simulation {
        &self.sim
    }

    /// The simulation, to read its state after the run.
    pub fn into_simulation(self) -> Simulation {
        self.sim
    }

    /// The labels of the run so far: the scenario's faults, the FFCs and
    /// every fault injected at run time (write them after the run).
    pub fn labels(&self) -> Vec<Fault> {
        self.sim.labels()
    }

    /// The summary so far.
    pub fn summary(&self) -> EmulatorSummary {
        EmulatorSummary { simulated_s: self.sim.time_s(), ..self.summary.clone() }
    }

    /// Serves the scenario to its end, until `stop` is set, or until the
    /// recorder stops the run. `rec` receives the truth (noise-free field
    /// snapshots, every frame the camera took, the commands as applied); `on_event`
    /// hears of connections, watchdogs and faults.
    pub fn run(
        &mut self,
        rec: &mut dyn Recorder,
        stop: &AtomicBool,
        on_event: &mut dyn FnMut(&EmulatorEvent),
    ) -> Result<EmulatorSummary, EmulatorError> {
        let mut tee = Tee { inner: rec, frames: Vec::new(), commands: Vec::new(), stopped: false };
        if !self.opts.internal_control && self.sim.external_commands().is_none() {
            self.sim.set_external_commands(Some(self.firmware.applied()));
        }
        let end_s = self.sim.scenario().run.duration_s;
        let result = self.serve(&mut tee, stop, end_s, on_event);
        // Hand over a command change made after the last event.
        let flushed = self.sim.advance_to(self.sim.time_s(), &mut tee);
        result?;
        flushed?;
        self.summary.stopped_early = self.sim.time_s() < end_s - SAME_INSTANT_S;
        Ok(self.summary())
    }

    fn serve(
        &mut self,
        tee: &mut Tee<'_>,
        stop: &AtomicBool,
        end_s: f64,
        on_event: &mut dyn FnMut(&EmulatorEvent),
    ) -> Result<(), EmulatorError> {
        self.pacer = Pacer::new(Instant::now(), self.sim.time_s(), self.opts.speed);
        // The t = 0 event (first frame, first command).
        self.advance(self.sim.time_s(), tee, on_event)?;
        loop {
            self.poll_clients(on_event);
            if stop.load(Ordering::Relaxed) || tee.stopped || self.sim.time_s() >= end_s - SAME_INSTANT_S {
                return Ok(());
            }
            let t_frame = self.sim.next_frame_time_s().unwrap_or(end_s).min(end_s);
            let now = Instant::now();
            if self.pacer.sim_at(now) >= t_frame {
                self.advance(t_frame, tee, on_event)?;
                continue;
            }
            let wait = self.pacer.wall_at(t_frame).saturating_duration_since(now).min(self.opts.poll);
            let mut next = self.actuator.recv_timeout(wait);
            // At most LINES_PER_TURN lines between two looks at the frames: a
            // client flooding the link cannot stop the camera stream.
            let mut handled = 0;
            while let Some(ev) = next {
                let t_s = self.pacer.sim_at(Instant::now()).clamp(self.sim.time_s(), t_frame);
                self.server_event(ev, t_s, tee, on_event)?;
                handled += 1;
                next = if handled < LINES_PER_TURN { self.actuator.try_recv() } else { None };
            }
            let t_s = self.pacer.sim_at(Instant::now()).clamp(self.sim.time_s(), t_frame);
            let out = self.firmware.tick(self.opts.clocks.rig_ms(t_s));
            self.outcome(out, None, t_s, tee, on_event)?;
        }
    }

    /// Advances the twin to `t_s`, publishing the frames it took (see the
    /// crate docs on late frames) and, under internal control, announcing its
    /// command changes.
    fn advance(
        &mut self,
        t_s: f64,
        tee: &mut Tee<'_>,
        on_event: &mut dyn FnMut(&EmulatorEvent),
    ) -> Result<(), EmulatorError> {
        self.sim.advance_to(t_s, tee)?;
        let period_wall_s = self.frame_period_s / self.opts.speed;
        for f in tee.frames.drain(..) {
            let now = Instant::now();
            let late_s = self.pacer.lateness_s(f.time_s, now);
            if late_s > MAX_LATENESS_S {
                self.pacer.re_anchor(f.time_s, now);
                self.summary.slips += 1;
                log::warn!(
                    "emulator: {late_s:.3} s behind at t = {:.3} s; the simulated clock slips",
                    f.time_s
                );
                on_event(&EmulatorEvent::FellBehind { t_s: f.time_s, late_s });
            } else if late_s > period_wall_s {
                self.summary.frames_late += 1;
                log::debug!("emulator: frame {} ready {late_s:.4} s late, not sent", f.frame_id);
                continue;
            }
            self.camera.publish(&wire_frame(&f, self.size, self.fpa_temp_ck, &self.opts.clocks));
            self.summary.frames += 1;
        }
        for (t, cmd) in tee.commands.drain(..) {
            if self.opts.internal_control {
                let out = self.firmware.set_local(cmd, self.opts.clocks.rig_ms(t));
                self.send(&out, None);
            }
        }
        Ok(())
    }

    fn server_event(
        &mut self,
        ev: ServerEvent,
        t_s: f64,
        tee: &mut Tee<'_>,
        on_event: &mut dyn FnMut(&EmulatorEvent),
    ) -> Result<(), EmulatorError> {
        let now_ms = self.opts.clocks.rig_ms(t_s);
        match ev {
            ServerEvent::Connected { conn, peer } => {
                self.conns.insert(conn);
                on_event(&EmulatorEvent::ActuatorConnected { conn, peer });
            }
            ServerEvent::Disconnected { conn, reason } => {
                self.conns.remove(&conn);
                on_event(&EmulatorEvent::ActuatorDisconnected { conn, reason });
            }
            ServerEvent::Line(l) => {
                let out = match &l.line {
                    Ok(text) => self.firmware.handle_line(text, now_ms),
                    Err(e) => self.firmware.handle_read_error(e, now_ms),
                };
                self.outcome(out, Some(l.conn), t_s, tee, on_event)?;
            }
        }
        Ok(())
    }

    /// Acts on what the firmware decided at `t_s`: injects a fault, drives
    /// the plate with the applied commands, sends the lines.
    fn outcome(
        &mut self,
        mut out: Outcome,
        sender: Option<u64>,
        t_s: f64,
        tee: &mut Tee<'_>,
        on_event: &mut dyn FnMut(&EmulatorEvent),
    ) -> Result<(), EmulatorError> {
        for l in &out.broadcast {
            if let RigLine::Watchdog { rig_ms } = l {
                self.summary.watchdogs += 1;
                on_event(&EmulatorEvent::Watchdog { t_s, rig_ms: *rig_ms });
            }
        }
        let applied = self.firmware.applied();
        let drives = !self.opts.internal_control && self.sim.external_commands() != Some(applied);
        if drives || out.action.is_some() {
            self.advance(t_s, tee, on_event)?;
        }
        if drives {
            self.sim.set_external_commands(Some(applied));
        }
        if let Some(Action::Fault { kind, channel, magnitude, duration_s }) = out.action.take() {
            let refused = match self.inject(&kind, channel, magnitude, duration_s) {
                Ok(fault) => {
                    self.summary.faults_injected += 1;
                    on_event(&EmulatorEvent::FaultInjected { fault });
                    None
                }
                Err((word, why)) => {
                    log::info!("emulator: FAULT {kind} refused: {why}");
                    on_event(&EmulatorEvent::FaultRefused { t_s, reason: why });
                    Some(word)
                }
            };
            // The firmware acknowledged the line before the twin saw it: the twin's
            // refusal replaces that OK.
            if let Some(word) = refused {
                for r in &mut out.replies {
                    if let RigLine::Ok { seq } = *r {
                        *r = RigLine::Err { seq, reason: word.into() };
                    }
                }
            }
        }
        self.send(&out, sender);
        Ok(())
    }

    /// A fault from a `FAULT` line, from now for `duration_s`.
    fn inject(
        &mut self,
        kind: &str,
        channel: i32,
        magnitude: f64,
        duration_s: f64,
    ) -> Result<Fault, (&'static str, String)> {
        let kind: FaultKind =
            kind.parse().map_err(|e: plate_model::UnknownFaultKind| ("unknown_kind", e.to_string()))?;
        let t_start_s = self.sim.time_s();
        let fault = Fault { kind, channel, t_start_s, t_end_s: t_start_s + duration_s, magnitude };
        match self.sim.inject_fault(fault) {
            Ok(()) => Ok(fault),
            Err(e @ SimError::NotLinear(_)) => Err(("unsupported", e.to_string())),
            Err(e) => Err(("invalid_fault", e.to_string())),
        }
    }

    /// Replies to the sender (to every actuator connection when the firmware
    /// spoke on its own); the broadcast lines to the tap and to the other
    /// actuator connections.
    fn send(&self, out: &Outcome, sender: Option<u64>) {
        match sender {
            Some(conn) => {
                for l in &out.replies {
                    self.actuator.send(conn, l);
                }
                for l in &out.broadcast {
                    for &c in self.conns.iter().filter(|&&c| c != conn) {
                        self.actuator.send(c, l);
                    }
                }
            }
            None => {
                for l in &out.replies {
                    self.actuator.broadcast(l);
                }
            }
        }
        for l in &out.broadcast {
            self.tap.broadcast(l);
        }
    }

    fn poll_clients(&mut self, on_event: &mut dyn FnMut(&EmulatorEvent)) {
        let n = self.camera.n_clients();
        if n != self.n_camera {
            self.n_camera = n;
            on_event(&EmulatorEvent::Clients { link: Link::Camera, n });
        }
        let n = self.tap.n_clients();
        if n != self.n_tap {
            self.n_tap = n;
            on_event(&EmulatorEvent::Clients { link: Link::Tap, n });
        }
    }
}

/// A simulated camera frame as the camera host sends it: pixels in
/// centikelvin as recorded, flags as the frame has them, `t_capture_us` on
/// the camera host's clock.
pub fn wire_frame(frame: &Frame, size: (u16, u16), fpa_temp_ck: u16, clocks: &RigClocks) -> WireFrame {
    WireFrame {
        width: size.0,
        height: size.1,
        frame_id: frame.frame_id,
        t_capture_us: clocks.capture_us(frame.time_s),
        flags: frame.flags,
        fpa_temp_ck,
        pixels: frame.pixels.clone(),
    }
}

/// Passes everything on to the caller's recorder and keeps what the
/// emulator must serve: the frames and the command changes.
struct Tee<'a> {
    inner: &'a mut dyn Recorder,
    frames: Vec<Frame>,
    commands: Vec<(f64, [i16; N_PATCHES])>,
    stopped: bool,
}

impl Recorder for Tee<'_> {
    fn frame(&mut self, frame: &Frame) -> Result<(), RecorderError> {
        self.inner.frame(frame)?;
        self.frames.push(frame.clone());
        Ok(())
    }

    fn command(&mut self, t_s: f64, counts: &[i16; N_PATCHES]) -> Result<(), RecorderError> {
        self.inner.command(t_s, counts)?;
        self.commands.push((t_s, *counts));
        Ok(())
    }

    fn field(&mut self, t_s: f64, field_c: &[f64]) -> Result<(), RecorderError> {
        self.inner.field(t_s, field_c)
    }

    fn ambient(&mut self, t_s: f64, temp_c: f64) -> Result<(), RecorderError> {
        self.inner.ambient(t_s, temp_c)
    }

    fn wants_truth(&self) -> bool {
        self.inner.wants_truth()
    }

    fn truth(&mut self, t_s: f64, points_c: &[f64; N_PATCHES], image_c: &[f64]) -> Result<(), RecorderError> {
        self.inner.truth(t_s, points_c, image_c)
    }

    fn progress(&mut self, t_s: f64) -> ControlFlow<()> {
        let flow = self.inner.progress(t_s);
        self.stopped |= flow.is_break();
        flow
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plate_model::frame_flags as flags;

    /// rig-link keeps its own copy of the bits (it depends on no workspace
    /// crate): it must be plate-model's, which the simulator, the recording
    /// format and the detector use.
    #[test]
    fn the_models_flag_bits_are_the_protocols() {
        use rig_link::camera_wire::flags as wire;
        assert_eq!(
            [flags::FFC_IMMINENT, flags::FFC_IN_PROGRESS, flags::FFC_FINISHED, flags::TELEMETRY_VALID],
            [wire::FFC_IMMINENT, wire::FFC_IN_PROGRESS, wire::FFC_FINISHED, wire::TELEMETRY_VALID]
        );
    }

    #[test]
    fn a_frame_keeps_its_id_flags_and_pixels_and_moves_to_the_camera_clock() {
        let f = Frame { time_s: 2.5, frame_id: 21, flags: flags::FFC_FINISHED, pixels: vec![29815, 29816] };
        let clocks = RigClocks { camera_start_us: 1000, rig_start_ms: 0 };
        let w = wire_frame(&f, (2, 1), 0, &clocks);
        assert_eq!(
            (w.width, w.height, w.frame_id, w.t_capture_us, w.flags, w.pixels),
            (2, 1, 21, 2_501_000, flags::FFC_FINISHED, vec![29815, 29816])
        );
    }
}
