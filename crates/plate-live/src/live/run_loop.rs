//! The live loop (see the module docs of [`crate::live`]): the command link
//! drained, the camera waited on, ticks, the active side pumped; what one
//! frame causes; the exit STOP on the way out.

use super::driver::Driver;
use super::options::LiveOptions;
use super::pending::PendingCommands;
use super::scenario_driver::ScenarioDriver;
use crate::camera::CameraSide;
use crate::observe::LinkState;
use crate::pipeline::{Event, FrameInput};
use crate::session::{ExitStop, WATCHDOG_PERIOD_S};
use crate::{Control, LiveError, Outcome, Pipeline};
use plate_model::{N_PATCHES, Scenario};
use rig_link::actuator_client::{RigEvent, TapClient, Transport};
use rig_link::actuator_wire::RigLine;
use rig_link::camera_client::CameraEvent;
use std::time::{Duration, Instant};

/// Longest wait on the camera per loop turn.
pub const POLL: Duration = Duration::from_millis(10);
/// Wall time without a frame after which the detector gets ticks.
pub const TICK_AFTER: Duration = Duration::from_millis(100);

/// The command side of a live session.
enum Commands {
    Tap(TapClient),
    Active(Box<Driver>),
}

impl Commands {
    /// Whether active mode's controller reads whole images (the frames must keep them).
    fn reads_image(&self) -> bool {
        matches!(self, Commands::Active(d) if d.scenario.reads_image())
    }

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
                    let with_pixels = pipe.wants_pixels() || commands.reads_image();
                    let (input, dropped) = cam.place(rf, with_pixels, pipe.last_t_s());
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
    // The image goes to the pipeline with the frame; a controller that reads it keeps a copy.
    let image = if commands.reads_image() { f.pixels.clone() } else { None };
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
            d.wanted = d.scenario.commands(elapsed, &points, image.as_deref(), flags);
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
