//! The [`Emulator`]: its servers and firmware, the paced loop that advances
//! the twin frame by frame, and the frames it publishes (see the crate
//! docs). What it does with actuator lines is in `lines.rs`.

mod lines;

use crate::error::EmulatorError;
use crate::events::{EmulatorEvent, EmulatorSummary};
use crate::options::{EmulatorOptions, Link};
use crate::pacing::Pacer;
use crate::tee::Tee;
use crate::wire::wire_frame;
use plate_model::Fault;
use plate_sim::{Recorder, Simulation};
use rig_link::camera_wire::MAX_DIM;
use rig_link::firmware::{Firmware, FirmwareOptions};
use rig_link::server::{CameraServer, LineServer, TapServer};
use std::collections::BTreeSet;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Wall time behind schedule beyond which the simulated clock slips instead
/// of frames being dropped, s.
pub const MAX_LATENESS_S: f64 = 0.5;

/// Actuator lines handled at most between two looks at the frame schedule.
pub const LINES_PER_TURN: usize = 64;

/// Events closer than this (simulated) are the same instant, s.
const SAME_INSTANT_S: f64 = 1e-9;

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
}
