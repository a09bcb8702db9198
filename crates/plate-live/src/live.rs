//! The live sources: the camera stream with the tap (passive) or with the
//! actuator link (active), on one loop.
//!
//! # The loop
//!
//! One thread polls the clients: the command link's events are drained
//! first, then the camera is waited on for up to [`POLL`]. Both clients stamp
//! what they receive with the runner's monotonic clock, so the order in
//! which they are polled does not matter: frames are placed on the camera
//! clock by their own `t_capture_us` ([`CameraSide`]), commands by the
//! [`ClockSync`] map of their receive time, and a command waits in a queue
//! until the first frame that is not before it. After [`TICK_AFTER`] of wall
//! time without a frame, the detector gets a tick at the camera time of
//! [`TICK_AFTER`] ago, which raises `camera_dropout` when it is due. A tick
//! moves neither the session clock nor the command queue: frames delayed by
//! a stall of the camera host, arriving later in a burst, are still newer
//! than the last frame and are kept.
//!
//! In passive mode, frames are not used until the first `APPLIED` line:
//! the tap reports changes only, so before one the applied commands are
//! unknown (a twin fed zeros under a rig at full power would see faults).
//! The session, and its clock, start with the first frame after it. A rig
//! whose commands never change therefore never starts a passive session;
//! restart its controller with the runner already listening.
//!
//! # Active mode: what is sent, and when
//!
//! - **Commands** come from the scenario exactly as the simulator computes
//!   them ([`ScenarioDriver`]: its inputs at the frame's session time plus the
//!   PI controller's update on the frame's 16 points, rounded and clamped
//!   by [`to_pwm_counts`]), once per frame; a schedule breakpoint between two
//!   frames therefore takes effect at the next frame.
//! - **One PWM in flight.** A `PWM` is sent only when the last one was
//!   answered (`OK`, or `ERR` for it), because the Arduino reads lines into a
//!   64-byte buffer. Only the newest wanted commands are sent: values that
//!   changed twice while a PWM was in flight are sent once.
//! - **Resend.** A `PWM` not answered within [`resend_after`] (0.5 s of
//!   camera time, i.e. 25 ms of wall time at 20x, at least 20 ms and at most
//!   0.5 s of wall time) is taken as lost and the newest commands are sent
//!   again with a new seq. After an `ERR <seq>` (for instance
//!   `another_controller`) the runner waits 1 s of wall time before trying
//!   again. A reopened link resends at once.
//! - **Liveness.** A `PING` whenever nothing was sent for a quarter of the
//!   watchdog period (0.5 s of camera time, at most 0.5 s of wall time) and
//!   no PWM is in flight (its reply feeds the watchdog already).
//! - **What the rig holds** is the last `OK`ed PWM or `APPLIED` line,
//!   whichever came last; when it differs from the wanted commands (after
//!   a watchdog, another client's PWM, a rig reboot) they are sent again.
//! - **STOP** on exit (end of the scenario or `duration_s`, Ctrl-C, an error
//!   of the pipeline), when no live image came for `camera_timeout_s` of wall
//!   time (no frame, or frames with the shutter closed or repeating the one
//!   before: the over-temperature guard cannot see through them; the runner then holds the rig at 0 and resumes when a live image comes back,
//!   the controller restarting from rest, as the simulator does when it
//!   takes control back), and when a point reads above `max_temp_c` (the
//!   session then ends with [`Outcome::OverTemperature`]). The `STOP` on exit
//!   is sent again every [`STOP_RESEND`] (and at once on a reopened link)
//!   until the rig confirms zeros (an `APPLIED` of zeros, or the `OK` of one
//!   of those STOPs: the spec's `OK` means applied), for at most
//!   [`STOP_DEADLINE`]; the confirmed zeros go to the pipeline, so the
//!   session recording's `/actuators` ends at 0. If the rig never answers,
//!   its own watchdog zeroes the outputs 2 s after the last line.
//! - **STOP on every way out.** The exit STOP lives in the driver's `Drop`
//!   as well: a panic unwinding through the loop, or any early return,
//!   still stops the rig (not recorded then: the pipeline may be what
//!   failed). The CLI turns INT, TERM, HUP and a panic in another thread
//!   into the stop flag, so they all end through the recorded STOP.
//! - The commands the detector and the recording get are the rig's
//!   `APPLIED` lines, not what was sent.

pub use crate::camera::{CLOCK_JUMP_S, CameraSide, FRAME_BACKLOG};
use crate::observe::LinkState;
use crate::pipeline::{Event, FrameInput};
use crate::session::{ExitStop, WATCHDOG_PERIOD_S};
use crate::{Control, LiveError, Outcome, Pipeline};
use plate_model::inputs::to_pwm_counts;
use plate_model::{Controller, InputSpec, N_PATCHES, Scenario};
use rig_link::actuator_client::{ActuatorClient, LinkOptions, RigEvent, TapClient, Transport};
use rig_link::actuator_wire::RigLine;
use rig_link::camera_client::CameraEvent;
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Longest wait on the camera per loop turn.
pub const POLL: Duration = Duration::from_millis(10);
/// Wall time without a frame after which the detector gets ticks.
pub const TICK_AFTER: Duration = Duration::from_millis(100);
/// Longest wall time the exit STOP is retried for before the runner gives
/// up and leaves the rig to its watchdog.
pub const STOP_DEADLINE: Duration = Duration::from_secs(3);
/// The actuator link is declared lost (and reopened) after this long without
/// a line: four of the runner's ping periods (at most 0.5 s, see [`ping_after`]).
pub const LINK_SILENCE: Duration = Duration::from_secs(2);
/// Wall time between two exit STOPs while none is confirmed.
pub const STOP_RESEND: Duration = Duration::from_millis(250);

/// Options of the live modes.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveOptions {
    /// Camera stream address, `host:port`.
    pub camera_addr: String,
    /// Image size the camera mapping expects; other frames are refused.
    pub image_size: (u32, u32),
    /// The 16 measurement pixels (col, row).
    pub point_pixels: [(usize, usize); N_PATCHES],
    /// Active mode: no frame for this long (wall) stops the rig.
    pub camera_timeout: Duration,
    /// Active mode: a point above this stops the rig and ends the session, deg C.
    pub max_temp_c: f64,
    /// End the session ([`Outcome::RigGone`], with the exit STOP in active
    /// mode) when neither the camera nor the command link has delivered a
    /// frame or a line for this long of wall time (None: never). Unlike
    /// `duration_s` it needs no assumption about the camera clock, which
    /// falls behind the rig's when frames are lost.
    pub rig_gone_after: Option<Duration>,
}

/// Commands waiting for the frame they precede.
#[derive(Debug, Default)]
struct PendingCommands {
    /// (camera time, or None when no frame had come yet; counts, or None
    /// for "the commands are unknown from here", see [`WATCHDOG_PERIOD_S`]).
    queue: VecDeque<(Option<f64>, Option<[i16; N_PATCHES]>)>,
}

impl PendingCommands {
    fn push(&mut self, t_s: Option<f64>, counts: [i16; N_PATCHES]) {
        if t_s.is_none() {
            // Before the first frame only the last one matters.
            self.queue.retain(|(t, _)| t.is_some());
        }
        self.queue.push_back((t_s, Some(counts)));
    }

    /// The commands are unknown from `t_s` until the next one.
    fn push_unknown(&mut self, t_s: f64) {
        self.queue.push_back((Some(t_s), None));
    }

    /// The rig answered before its watchdog could fire: nothing was unknown.
    fn cancel_unknown(&mut self) {
        self.queue.retain(|(_, c)| c.is_some());
    }

    /// Hands every command due by `t_s` to the pipeline (an undated one at `t_s`).
    fn release(&mut self, t_s: f64, pipe: &mut Pipeline) -> Result<(), LiveError> {
        while let Some(&(t, counts)) = self.queue.front() {
            match t {
                Some(t) if t > t_s => break,
                _ => {
                    self.queue.pop_front();
                    let t = t.unwrap_or(t_s).min(t_s);
                    match counts {
                        Some(counts) => {
                            pipe.handle(Event::Command { t_s: t, counts })?;
                        }
                        None => pipe.commands_unknown(t),
                    }
                }
            }
        }
        Ok(())
    }
}

/// The scenario's commands as the simulator computes them: its inputs at
/// time `t_s` plus the controller's output on the measured points
/// (`plate_model`'s [`InputSpec::add_counts`], the scenario's
/// [`Controller`] built by [`plate_control::build_controller`],
/// [`to_pwm_counts`]).
#[derive(Debug)]
pub struct ScenarioDriver {
    inputs: Vec<InputSpec>,
    controller: Option<Box<dyn Controller>>,
    ambient_c: f64,
    duration_s: f64,
}

impl ScenarioDriver {
    /// The driver of `scenario`'s inputs and controller.
    pub fn new(scenario: &Scenario) -> Result<Self, LiveError> {
        Ok(Self {
            inputs: scenario.inputs.clone(),
            controller: plate_control::build_controller(scenario)?,
            ambient_c: scenario.losses.ambient_c,
            duration_s: scenario.run.duration_s,
        })
    }

    /// The scenario's duration, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Restarts the controller from rest (after the runner held the rig at 0).
    pub fn restart(&mut self) {
        if let Some(c) = &mut self.controller {
            c.restart();
        }
    }

    /// The commands at session time `t_s` given the frame's points and flags.
    pub fn commands(&mut self, t_s: f64, points_c: &[f64; N_PATCHES], flags: u16) -> [i16; N_PATCHES] {
        let mut counts = [0.0; N_PATCHES];
        for inp in &self.inputs {
            inp.add_counts(t_s, &mut counts);
        }
        if let Some(ctl) = &mut self.controller {
            let u = ctl.update(t_s, &points_c.map(Some), flags, self.ambient_c);
            counts.iter_mut().zip(u).for_each(|(c, u)| *c += u);
        }
        to_pwm_counts(&counts)
    }
}

/// Wall time after which an unanswered PWM is sent again, given the clock rate.
pub fn resend_after(rate: f64) -> Duration {
    Duration::from_secs_f64((0.5 / rate.max(1e-3)).clamp(0.02, 0.5))
}

/// Wall time of silence after which a PING is sent, given the clock rate:
/// a quarter of the 2 s watchdog in camera time, at most 0.5 s of wall time.
fn ping_after(rate: f64) -> Duration {
    Duration::from_secs_f64((0.5 / rate.max(1e-3)).clamp(0.01, 0.5))
}

/// Active mode's side of the actuator link.
struct Driver {
    client: ActuatorClient,
    scenario: ScenarioDriver,
    wanted: [i16; N_PATCHES],
    acked: Option<[i16; N_PATCHES]>,
    in_flight: Option<(u32, [i16; N_PATCHES], Instant)>,
    retry_at: Option<Instant>,
    last_sent: Option<Instant>,
    /// Held at 0 because the camera was lost.
    held: bool,
    /// The last `APPLIED` handed to the pipeline (what `/actuators` ends with).
    recorded: Option<[i16; N_PATCHES]>,
    /// The exit STOP was done (confirmed or given up): `Drop` need not send it.
    exit_stop_done: bool,
    /// When the last line was handed to the link: the rig heard nothing
    /// later, so its watchdog has zeroed the modules one period after it.
    last_written: Option<Instant>,
}

impl Driver {
    fn new(transport: Transport, scenario: ScenarioDriver) -> Self {
        Self {
            client: ActuatorClient::spawn_with(
                transport,
                LinkOptions { silence_timeout: Some(LINK_SILENCE), ..LinkOptions::default() },
            ),
            scenario,
            wanted: [0; N_PATCHES],
            acked: None,
            in_flight: None,
            retry_at: None,
            last_sent: None,
            held: false,
            recorded: None,
            exit_stop_done: false,
            last_written: None,
        }
    }

    /// Handles a rig line addressed to the host (replies). Returns the
    /// commands an `OK` proves applied when they differ from the last ones
    /// recorded (after a reopened link, whose outage may have hidden an
    /// `APPLIED`: the spec's `OK` means applied).
    fn reply(&mut self, line: &RigLine) -> Option<[i16; N_PATCHES]> {
        match line {
            RigLine::Ok { seq } => {
                if let Some((s, counts, _)) = self.in_flight
                    && s == *seq
                {
                    self.acked = Some(counts);
                    self.in_flight = None;
                    if self.recorded != Some(counts) {
                        self.recorded = Some(counts);
                        return Some(counts);
                    }
                }
            }
            RigLine::Err { seq, reason } => {
                if let Some((s, _, _)) = self.in_flight
                    && (s == *seq || *seq == 0)
                {
                    log::warn!("actuator link: PWM {s} refused: {reason}; retrying in 1 s");
                    self.in_flight = None;
                    self.retry_at = Some(Instant::now() + Duration::from_secs(1));
                } else {
                    log::warn!("actuator link: ERR {seq} {reason}");
                }
            }
            _ => {}
        }
        None
    }

    /// After an outage what the rig holds is unknown (its watchdog may have
    /// fired unheard): nothing is taken as acknowledged, and the next `OK`
    /// or `APPLIED` says what is applied.
    fn link_reopened(&mut self) {
        self.acked = None;
        self.recorded = None;
        self.in_flight = None;
        self.retry_at = None;
    }

    /// Sends what is due: the newest PWM, a resend, or a PING.
    fn pump(&mut self, rate: f64) {
        if !self.client.is_connected() {
            return;
        }
        let now = Instant::now();
        if let Some((seq, _, at)) = self.in_flight
            && now.duration_since(at) >= resend_after(rate)
        {
            log::warn!("actuator link: no reply to PWM {seq}; sending again");
            self.in_flight = None;
        }
        let retry_ok = self.retry_at.is_none_or(|t| now >= t);
        if self.in_flight.is_none() && retry_ok && self.acked != Some(self.wanted) {
            self.retry_at = None;
            match self.client.send_pwm(&self.wanted) {
                Ok(seq) => {
                    self.in_flight = Some((seq, self.wanted, now));
                    self.last_written = Some(now);
                }
                Err(e) => log::warn!("actuator link: PWM not sent: {e}"),
            }
            self.last_sent = Some(now);
            return;
        }
        let quiet = self.last_sent.is_none_or(|t| now.duration_since(t) >= ping_after(rate));
        if self.in_flight.is_none() && quiet {
            match self.client.send_ping() {
                Ok(_) => self.last_written = Some(now),
                Err(e) => log::debug!("actuator link: PING not sent: {e}"),
            }
            self.last_sent = Some(now);
        }
    }

    /// Sends STOP now (wanted commands become 0), even with a PWM in flight:
    /// stopping the rig comes before the board's buffer.
    fn stop_now(&mut self, why: &str) {
        self.wanted = [0; N_PATCHES];
        match self.client.send_stop() {
            Ok(seq) => {
                log::warn!("actuator link: STOP {seq} sent ({why})");
                self.in_flight = Some((seq, [0; N_PATCHES], Instant::now()));
                self.last_sent = Some(Instant::now());
                self.last_written = self.last_sent;
            }
            Err(e) => log::error!("actuator link: STOP not sent ({why}): {e}"),
        }
    }
}

/// The command side of a live session.
enum Commands {
    Tap(TapClient),
    Active(Box<Driver>),
}

impl Commands {
    fn next_event(&mut self) -> Option<RigEvent> {
        match self {
            Commands::Tap(t) => t.recv_timeout(Duration::ZERO),
            Commands::Active(d) => d.client.recv_timeout(Duration::ZERO),
        }
    }
}

/// Passive shadow mode: the camera stream and the tap at `tap_addr`. Never
/// sends a byte to the rig. Runs until `ctl` stops it or `duration_s` of
/// camera time has passed.
pub fn run_passive(
    opts: &LiveOptions,
    tap_addr: &str,
    pipe: &mut Pipeline,
    ctl: &mut Control<'_>,
) -> Result<Outcome, LiveError> {
    let tap = TapClient::spawn(tap_addr.to_string());
    run_loop(opts, Commands::Tap(tap), pipe, ctl)
}

/// Active mode: the camera stream and the actuator link `transport`; the
/// runner drives the rig with `scenario`'s inputs and controller (see the
/// module docs for what is sent and when). Ends at the scenario's duration,
/// `duration_s`, a stop, or an over-temperature; sends STOP in every case.
pub fn run_active(
    opts: &LiveOptions,
    transport: Transport,
    scenario: &Scenario,
    pipe: &mut Pipeline,
    ctl: &mut Control<'_>,
) -> Result<Outcome, LiveError> {
    let driver = Driver::new(transport, ScenarioDriver::new(scenario)?);
    run_loop(opts, Commands::Active(Box::new(driver)), pipe, ctl)
}

fn run_loop(
    opts: &LiveOptions,
    mut commands: Commands,
    pipe: &mut Pipeline,
    ctl: &mut Control<'_>,
) -> Result<Outcome, LiveError> {
    let epoch = Instant::now();
    let mut cam = CameraSide::spawn(&opts.camera_addr, opts.image_size, opts.point_pixels, epoch);
    let mut pending = PendingCommands::default();
    let mut last_status = Instant::now();
    let mut link_opened = 0u64;
    // Active mode knows the commands from the start (the rig reports each
    // change it makes on the runner's PWM); passive mode must hear one first.
    let mut applied_seen = matches!(commands, Commands::Active(_));
    let mut told_waiting = false;
    // When either link last delivered a frame or a line (the rig-gone end).
    let mut last_heard = Instant::now();
    // Active mode: the last line from the rig, and after losing the link the
    // camera time from which its watchdog may have zeroed the modules unheard.
    let mut last_rig_line: Option<Instant> = None;
    let mut unknown_from: Option<f64> = None;
    let result = (|| -> Result<Outcome, LiveError> {
        loop {
            if ctl.stopped() {
                return Ok(Outcome::Stopped);
            }
            if let Some(limit) = opts.rig_gone_after
                && last_heard.elapsed() >= limit
            {
                let silent_s = last_heard.elapsed().as_secs_f64();
                log::warn!(
                    "no camera frame and no rig line for {silent_s:.1} s: the rig is gone, ending the session"
                );
                return Ok(Outcome::RigGone { silent_s });
            }
            // The command link first: its lines carry their own receive times.
            while let Some(ev) = commands.next_event() {
                if matches!(ev, RigEvent::Line { .. } | RigEvent::Malformed { .. }) {
                    last_heard = Instant::now();
                }
                if let (Commands::Active(_), RigEvent::Line { line, received }) = (&commands, &ev) {
                    last_rig_line = Some(*received);
                    // The first reply after an outage: the rig heard a line of ours by
                    // then, so its watchdog did not fire if that is before the mark.
                    if matches!(line, RigLine::Ok { .. } | RigLine::Err { .. } | RigLine::Pong { .. })
                        && let Some(t_u) = unknown_from.take()
                        && cam.camera_s(*received).is_some_and(|t| t < t_u)
                    {
                        pending.cancel_unknown();
                    }
                }
                match ev {
                    RigEvent::Connected => {
                        link_opened += 1;
                        if link_opened > 1 {
                            pipe.counters_mut().reconnects += 1;
                        }
                        match &mut commands {
                            Commands::Active(d) => d.link_reopened(),
                            // The tap only reports changes: after an outage the
                            // commands are unknown until the next APPLIED.
                            Commands::Tap(_) if link_opened > 1 => {
                                applied_seen = false;
                                told_waiting = false;
                            }
                            Commands::Tap(_) => {}
                        }
                    }
                    RigEvent::Line { line: RigLine::Applied { counts, .. }, received } => {
                        applied_seen = true;
                        if let Commands::Active(d) = &mut commands {
                            // What the rig holds now (a watchdog's zeros included):
                            // the next pump resends if it is not what is wanted.
                            d.acked = Some(counts);
                            d.recorded = Some(counts);
                        }
                        pending.push(cam.camera_s(received), counts);
                    }
                    RigEvent::Line { line: RigLine::Watchdog { rig_ms }, .. } => {
                        log::warn!("rig watchdog fired (rig_ms {rig_ms}): every command set to 0");
                    }
                    RigEvent::Line { line, received } => {
                        if let Commands::Active(d) = &mut commands
                            && let Some(counts) = d.reply(&line)
                        {
                            pending.push(cam.camera_s(received), counts);
                        }
                    }
                    RigEvent::Malformed { text, reason } => {
                        log::warn!("rig line refused ({reason}): {text:?}");
                    }
                    RigEvent::Lost { reason } => {
                        log::warn!("command link lost: {reason}");
                        // The rig's watchdog zeroes the modules one period after the
                        // last line it heard, and nobody hears it say so: from then
                        // until it reports again the detector must not trust the commands.
                        if let (Commands::Active(_), Some(at)) = (&commands, last_rig_line)
                            && let Some(t) = cam.camera_s(at)
                        {
                            let t_u = t + WATCHDOG_PERIOD_S;
                            // Reopened and lost again without a line: the same stretch.
                            if unknown_from != Some(t_u) {
                                pending.push_unknown(t_u);
                                unknown_from = Some(t_u);
                            }
                        }
                    }
                }
            }
            let camera_event = cam.recv_timeout(POLL);
            if matches!(camera_event, Some(CameraEvent::Frame(_))) {
                last_heard = Instant::now();
            }
            match camera_event {
                Some(CameraEvent::Frame(_)) if !applied_seen => {
                    // The tap only reports changes: until one comes, what the
                    // plate is given is unknown, and a twin fed zeros would
                    // see faults. The session starts with the first frame after it.
                    if !told_waiting {
                        told_waiting = true;
                        log::warn!(
                            "waiting for the first APPLIED line before using frames (the tap only reports changes)"
                        );
                    }
                    pipe.counters_mut().frames_unused += 1;
                }
                Some(CameraEvent::Frame(rf)) => {
                    let received = rf.received;
                    let (input, dropped) = cam.place(rf, pipe.wants_pixels(), pipe.last_t_s());
                    pipe.counters_mut().frames_dropped += dropped;
                    if let Some(f) = &input {
                        let clock = cam.clock();
                        let lag_s = cam.camera_s(received).map_or(0.0, |c| c - f.t_s);
                        pipe.set_link(LinkState {
                            clock_rate: clock.rate(),
                            clock_ready: clock.is_ready(),
                            lag_s,
                        });
                    }
                    // A frozen image (shutter closed, repeated frames) is no image.
                    let live = cam.last_live_at().is_some_and(|t| t.elapsed() < opts.camera_timeout);
                    if let Some(f) = input
                        && let Some(o) = on_frame(f, live, &mut commands, &mut pending, pipe, opts, ctl)?
                    {
                        return Ok(o);
                    }
                }
                Some(CameraEvent::Connected { connection }) if connection > 1 => {
                    pipe.counters_mut().reconnects += 1;
                }
                Some(CameraEvent::Lost { reason }) => log::warn!("camera lost: {reason}"),
                Some(CameraEvent::Connected { .. }) | None => {}
            }
            pipe.counters_mut().frames_superseded = cam.superseded();
            let silent = cam.last_frame_at().map(|t| t.elapsed());
            if let Some(s) = silent
                && s >= TICK_AFTER
                && let Some(t) = cam.camera_s(Instant::now() - TICK_AFTER)
            {
                // Only the dropout timer: a tick neither moves the session
                // clock nor releases commands, so frames delayed by a stall
                // and arriving in a burst are still in order and kept.
                pipe.handle(Event::Tick { t_s: t })?;
            }
            if let Commands::Active(d) = &mut commands {
                // A frozen image (shutter closed, repeated frames) is no image.
                let blind = cam.last_live_at().or(cam.last_frame_at()).map(|t| t.elapsed());
                if blind.is_some_and(|s| s >= opts.camera_timeout) && !d.held {
                    d.held = true;
                    let why = if silent.is_some_and(|s| s >= opts.camera_timeout) {
                        "no camera frame"
                    } else {
                        "camera image frozen"
                    };
                    d.stop_now(why);
                }
                d.pump(cam.clock().rate());
            }
            pipe.idle()?;
            ctl.status_due(pipe, &mut last_status);
        }
    })();
    if let Commands::Active(d) = &mut commands {
        let why = match &result {
            Ok(Outcome::OverTemperature { .. }) => "over-temperature",
            Ok(Outcome::Stopped) => "stopped",
            Ok(_) => "end of the session",
            Err(_) => "error",
        };
        final_stop(d, why, &cam, &mut pending, pipe);
    }
    // Commands still waiting for a frame happened: record them.
    let t_end = cam.camera_s(Instant::now()).unwrap_or(pipe.last_t_s()).max(pipe.last_t_s());
    if let Err(e) = pending.release(t_end, pipe) {
        log::error!("the last applied commands could not be recorded: {e}");
    }
    result
}

/// Everything one frame causes: commands due before it, the frame itself,
/// and in active mode the over-temperature check and the next commands
/// (none while the rig is held at 0 and the image is not `live` again).
fn on_frame(
    f: FrameInput,
    live: bool,
    commands: &mut Commands,
    pending: &mut PendingCommands,
    pipe: &mut Pipeline,
    opts: &LiveOptions,
    ctl: &Control<'_>,
) -> Result<Option<Outcome>, LiveError> {
    let (t, points, flags) = (f.t_s, f.points_c, f.flags);
    pending.release(t, pipe)?;
    pipe.handle(Event::Frame(f))?;
    // The session's first frame is at 0: `t` is the time since it.
    let elapsed = t;
    if let Commands::Active(d) = commands {
        if let Some((channel, &temp_c)) = points.iter().enumerate().find(|(_, v)| **v > opts.max_temp_c) {
            d.stop_now("over-temperature");
            return Ok(Some(Outcome::OverTemperature { t_s: t, channel, temp_c }));
        }
        if elapsed >= d.scenario.duration_s() {
            return Ok(Some(Outcome::Finished));
        }
        if d.held && live {
            d.held = false;
            d.scenario.restart();
            log::warn!("a live camera image again at t = {t:.2} s: resuming control");
        }
        if !d.held {
            d.wanted = d.scenario.commands(elapsed, &points, flags);
        }
    }
    if ctl.duration_s.is_some_and(|dur| elapsed >= dur) {
        return Ok(Some(Outcome::DurationReached));
    }
    Ok(None)
}

/// STOP on the way out ([`Driver::stop_until_confirmed`]), the rig's
/// confirmation handed to the pipeline at its camera time so that the
/// recording's `/actuators` ends with it, and what was known of it
/// ([`ExitStop`]: confirmed or not, and when the rig's watchdog zeroes the
/// modules if not) recorded in `/twin/exit_stop`.
fn final_stop(
    d: &mut Driver,
    why: &str,
    cam: &CameraSide,
    pending: &mut PendingCommands,
    pipe: &mut Pipeline,
) {
    let mut record = |received: Instant, counts: [i16; N_PATCHES]| {
        let t = cam.camera_s(received).unwrap_or(pipe.last_t_s()).max(pipe.last_t_s());
        let done = pending.release(t, pipe).and_then(|()| pipe.handle(Event::Command { t_s: t, counts }));
        if let Err(e) = done {
            log::error!("the exit STOP's zeros could not be recorded: {e}");
        }
    };
    let started = Instant::now();
    let (confirmed, stops_sent) = d.stop_until_confirmed(why, &mut record);
    let session_s = |at: Instant| cam.camera_s(at).map(|t| t.max(pipe.last_t_s()));
    let last_t = if pipe.last_t_s().is_finite() { pipe.last_t_s() } else { 0.0 };
    let exit = ExitStop {
        t_s: session_s(started).unwrap_or(last_t),
        confirmed,
        stops_sent,
        last_line_s: d.last_written.and_then(|at| cam.camera_s(at)),
    };
    if let Err(e) = pipe.record_exit_stop(&exit) {
        log::error!("the exit STOP could not be recorded: {e}");
    }
}

impl Driver {
    /// Sends STOP until the rig confirms zeros or [`STOP_DEADLINE`] passes
    /// (see the module docs); `record` gets every `APPLIED` that comes
    /// meanwhile, and the zeros an `OK` confirms when no `APPLIED` said so.
    /// Returns whether the rig confirmed, and how many STOPs were sent.
    fn stop_until_confirmed(
        &mut self,
        why: &str,
        record: &mut dyn FnMut(Instant, [i16; N_PATCHES]),
    ) -> (bool, u32) {
        self.exit_stop_done = true;
        self.wanted = [0; N_PATCHES];
        let started = Instant::now();
        let deadline = started + STOP_DEADLINE;
        let mut stops: Vec<u32> = Vec::new();
        let mut next_send = started;
        while Instant::now() < deadline {
            if Instant::now() >= next_send && self.client.is_connected() {
                match self.client.send_stop() {
                    Ok(seq) => {
                        stops.push(seq);
                        self.last_written = Some(Instant::now());
                    }
                    Err(e) => log::debug!("actuator link: STOP on exit not sent: {e}"),
                }
                next_send = Instant::now() + STOP_RESEND;
            }
            match self.client.recv_timeout(Duration::from_millis(10)) {
                Some(RigEvent::Line { line: RigLine::Applied { counts, .. }, received }) => {
                    if self.recorded != Some(counts) {
                        self.recorded = Some(counts);
                        record(received, counts);
                    }
                    if counts == [0; N_PATCHES] && !stops.is_empty() {
                        log::info!("actuator link: rig at 0 after STOP on exit ({why})");
                        return (true, stops.len() as u32);
                    }
                }
                Some(RigEvent::Line { line: RigLine::Ok { seq }, received }) if stops.contains(&seq) => {
                    if self.recorded != Some([0; N_PATCHES]) {
                        self.recorded = Some([0; N_PATCHES]);
                        record(received, [0; N_PATCHES]);
                    }
                    log::info!("actuator link: STOP {seq} acknowledged ({why})");
                    return (true, stops.len() as u32);
                }
                // A reopened link: send at once.
                Some(RigEvent::Connected) => next_send = Instant::now(),
                _ => {}
            }
        }
        log::error!(
            "actuator link: STOP on exit ({why}) not confirmed within {} s ({} sent); \
             the rig's watchdog will zero it",
            STOP_DEADLINE.as_secs_f64(),
            stops.len()
        );
        (false, stops.len() as u32)
    }
}

impl Drop for Driver {
    /// The exit STOP on a way out that skipped [`final_stop`] (a panic
    /// unwinding through the loop): sent, retried, not recorded.
    fn drop(&mut self) {
        if !self.exit_stop_done {
            log::error!("live runner left its loop abnormally: stopping the rig");
            self.stop_until_confirmed("abnormal exit", &mut |_, _| {});
        }
    }
}
