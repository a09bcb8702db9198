//! The pipeline every source feeds: commands, frames and clock ticks in
//! time order into the [`Detector`], alarms out as JSON lines, and the
//! session into an optional [`SessionRecorder`].

use crate::LiveError;
use crate::frame_times::FrameTimes;
use crate::observe::{FrameRow, FrameSnapshot, LinkState, Observed, Observer};
use crate::session::SessionRecorder;
use plate_fdi::{Alarm, AlarmEvent, Detector};
use plate_model::N_PATCHES;
use std::collections::BTreeSet;
use std::fmt;
use std::io::Write;

/// One camera frame, on the session's camera clock.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameInput {
    /// Camera time, s (the session clock: the recording's, first frame at 0 live).
    pub t_s: f64,
    /// The camera's frame counter.
    pub frame_id: u32,
    /// Frame flags (FFC bits, telemetry).
    pub flags: u16,
    /// Temperatures at the 16 measurement pixels, deg C.
    pub points_c: [f64; N_PATCHES],
    /// The whole image (row-major counts) when the session is recorded.
    pub pixels: Option<Vec<u16>>,
    /// The runner's receive time, s since the runner started (live modes).
    pub receive_s: Option<f64>,
}

/// What a source hands the pipeline.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// The applied commands changed at `t_s` (zero-order hold until the next).
    Command {
        /// Camera time, s.
        t_s: f64,
        /// PWM counts per Peltier.
        counts: [i16; N_PATCHES],
    },
    /// A camera frame.
    Frame(FrameInput),
    /// Camera time `t_s` has passed without a frame (raises `camera_dropout` when due).
    Tick {
        /// Camera time, s.
        t_s: f64,
    },
    /// The air near the rig was measured (a recording's `/ambient`; held until the next).
    Air {
        /// Camera time, s.
        t_s: f64,
        /// Air temperature, deg C.
        air_c: f64,
    },
}

impl Event {
    /// The event's camera time, s.
    pub fn t_s(&self) -> f64 {
        match self {
            Event::Command { t_s, .. } | Event::Tick { t_s } | Event::Air { t_s, .. } => *t_s,
            Event::Frame(f) => f.t_s,
        }
    }
}

/// Counters the sources report and the status line shows.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Counters {
    /// Frames handed to the detector.
    pub frames: u64,
    /// Frames the camera host dropped (frame-id gaps) or the runner refused.
    pub frames_dropped: u64,
    /// Frames the camera client replaced in its one-frame slot before the
    /// runner took them (the runner was busy and its queue full): lost, counted.
    pub frames_superseded: u64,
    /// Frames received before the applied commands were known (passive mode), not used.
    pub frames_unused: u64,
    /// Reconnections of the camera or the command link after the first connection.
    pub reconnects: u64,
    /// Commands handed to the detector.
    pub commands: u64,
    /// Air temperature samples handed to the detector.
    pub air_samples: u64,
    /// Alarm lines written.
    pub alarms: u64,
}

/// One status line: camera clock time, phase, frames, max CUSUM, noise,
/// active alarms, frames dropped, reconnects.
#[derive(Debug, Clone, PartialEq)]
pub struct StatusLine {
    /// Camera clock time of the last event, s.
    pub t_s: f64,
    /// The detector's phase (prints `warmup`, `monitor`, `confirm`, `alarm`).
    pub phase: plate_fdi::DetectorPhase,
    /// The counters.
    pub counters: Counters,
    /// Largest CUSUM statistic, standard deviations.
    pub max_cusum: f64,
    /// Camera noise estimate, K.
    pub noise_k: f64,
    /// Raised and not cleared, as `kind/channel`.
    pub active: Vec<String>,
}

impl fmt::Display for StatusLine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let c = &self.counters;
        write!(
            f,
            "t {:.1} s  {}  frames {}  max cusum {:.2}  noise {:.3} K  alarms [{}]  dropped {}  superseded {}  reconnects {}",
            self.t_s,
            self.phase,
            c.frames,
            self.max_cusum,
            self.noise_k,
            self.active.join(", "),
            c.frames_dropped,
            c.frames_superseded,
            c.reconnects
        )
    }
}

/// The detector, the alarm output and the session recorder.
pub struct Pipeline {
    det: Detector,
    alarms_out: Box<dyn Write + Send>,
    recorder: Option<SessionRecorder>,
    last_t_s: f64,
    active: BTreeSet<(&'static str, i32)>,
    counters: Counters,
    frame_times: FrameTimes,
    observer: Option<Box<dyn Observer>>,
    link: Option<LinkState>,
}

impl Pipeline {
    /// A pipeline writing alarm lines to `alarms_out` and, if given, the
    /// session to `recorder`.
    pub fn new(det: Detector, alarms_out: Box<dyn Write + Send>, recorder: Option<SessionRecorder>) -> Self {
        Self {
            det,
            alarms_out,
            recorder,
            last_t_s: f64::NEG_INFINITY,
            active: BTreeSet::new(),
            counters: Counters::default(),
            frame_times: FrameTimes::default(),
            observer: None,
            link: None,
        }
    }

    /// Adds a viewer of the session (the dashboard); it is told every
    /// frame, command and alarm on this thread and must not block.
    pub fn set_observer(&mut self, observer: Box<dyn Observer>) {
        self.observer = Some(observer);
    }

    /// Takes the observer off: the frames after are handed to nobody (the
    /// dashboard's cost bench alternates blocks of frames with and without it).
    pub fn take_observer(&mut self) -> Option<Box<dyn Observer>> {
        self.observer.take()
    }

    /// Whether the sources should pass whole frames (a recording or a viewer wants them).
    pub fn wants_pixels(&self) -> bool {
        self.recorder.is_some() || self.observer.as_ref().is_some_and(|o| o.wants_pixels())
    }

    /// The link as the live loop sees it, for the next frames' snapshots.
    pub fn set_link(&mut self, link: LinkState) {
        self.link = Some(link);
    }

    /// The detector.
    pub fn detector(&self) -> &Detector {
        &self.det
    }

    /// Whether the session is recorded (the sources then pass whole frames).
    pub fn records(&self) -> bool {
        self.recorder.is_some()
    }

    /// The applied commands are unknown from `t_s` until the next command
    /// (an outage of the actuator link): the detector tests no frame meanwhile.
    pub fn commands_unknown(&mut self, t_s: f64) {
        let t = t_s.max(self.last_t_s);
        if self.det.commands_are_unknown() {
            return;
        }
        log::warn!(
            "commands unknown from t = {t:.2} s (the actuator link was lost; the rig's watchdog may have \
             zeroed them): frames are not tested until the rig reports its commands again"
        );
        self.det.commands_unknown(t);
    }

    /// Records the active session's exit STOP (see [`crate::session`]);
    /// nothing without a recording.
    pub fn record_exit_stop(&mut self, stop: &crate::session::ExitStop) -> Result<(), LiveError> {
        if let Some(r) = &mut self.recorder {
            r.push_exit_stop(stop)?;
        }
        Ok(())
    }

    /// Camera time of the last event handled, s (-inf before the first).
    pub fn last_t_s(&self) -> f64 {
        self.last_t_s
    }

    /// Counters, for the caller to add to (dropped frames, reconnects).
    pub fn counters_mut(&mut self) -> &mut Counters {
        &mut self.counters
    }

    /// Per-frame processing times so far.
    pub fn frame_times(&self) -> &FrameTimes {
        &self.frame_times
    }

    /// The per-frame processing times so far, leaving none (to time blocks of frames apart).
    pub fn take_frame_times(&mut self) -> FrameTimes {
        std::mem::take(&mut self.frame_times)
    }

    /// The counters.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Handles one event and returns the alarms it decided (already written).
    ///
    /// Times must not go backwards; a command or tick older than the last
    /// event takes effect at that event's time. A frame older than the last
    /// event (only possible when a source placed a command ahead of it) is
    /// refused and counted as dropped: its time is the camera's and cannot
    /// be moved.
    pub fn handle(&mut self, ev: Event) -> Result<Vec<Alarm>, LiveError> {
        let alarms = match ev {
            Event::Command { t_s, counts } => {
                let t = t_s.max(self.last_t_s);
                self.last_t_s = t;
                if let Some(since) = self.det.commands_unknown_since_s() {
                    log::info!(
                        "commands known again at t = {t:.2} s, after {:.2} s unknown: the next frame re-joins the plate",
                        t - since
                    );
                }
                self.det.command(t, &counts);
                self.counters.commands += 1;
                if let Some(r) = &mut self.recorder {
                    r.push_command(t, &counts)?;
                }
                if let Some(o) = &mut self.observer {
                    o.observe(Observed::Command { t_s: t, counts });
                }
                Vec::new()
            }
            Event::Air { t_s, air_c } => {
                let t = t_s.max(self.last_t_s);
                self.last_t_s = t;
                self.det.air(t, air_c);
                self.counters.air_samples += 1;
                if let Some(r) = &mut self.recorder {
                    r.push_air(t, air_c)?;
                }
                Vec::new()
            }
            Event::Tick { t_s } => {
                // Not the session clock: a frame delayed in transit, older than
                // this tick but newer than the last frame, must still be taken.
                let a = self.det.tick(t_s.max(self.last_t_s));
                if let Some(r) = &mut self.recorder {
                    r.maybe_flush()?;
                }
                a
            }
            Event::Frame(f) => {
                if f.t_s < self.last_t_s || !f.t_s.is_finite() {
                    log::warn!(
                        "frame {} at t = {} s is behind the session clock ({} s); dropped",
                        f.frame_id,
                        f.t_s,
                        self.last_t_s
                    );
                    self.counters.frames_dropped += 1;
                    return Ok(Vec::new());
                }
                self.last_t_s = f.t_s;
                let started = std::time::Instant::now();
                let a = self.det.frame(f.t_s, &f.points_c, f.flags);
                self.counters.frames += 1;
                if let (Some(r), Some(px)) = (&mut self.recorder, &f.pixels) {
                    let (pred, resid) = (self.det.predicted_c(), self.det.residual_k());
                    r.push_frame(f.t_s, f.frame_id, f.flags, px, &pred, &resid, f.receive_s)?;
                }
                if self.observer.is_some() {
                    self.observe_frame(f);
                }
                self.frame_times.add(started.elapsed().as_secs_f64());
                a
            }
        };
        for a in &alarms {
            self.emit(a)?;
        }
        Ok(alarms)
    }

    /// Hands the frame just processed to the observer (the pixels moved,
    /// not copied; the snapshot one the observer handed back, if any).
    fn observe_frame(&mut self, f: FrameInput) {
        let Some(o) = &mut self.observer else { return };
        if !o.wants_snapshot() {
            o.observe(Observed::Row(FrameRow {
                t_s: f.t_s,
                frames: self.counters.frames,
                points_c: f.points_c.map(|v| v as f32),
                predicted_c: self.det.predicted_c().map(|v| v as f32),
                pixels: f.pixels,
            }));
            return;
        }
        let s = self.det.status();
        let mut snap = o.spare_snapshot().unwrap_or_else(|| Box::new(FrameSnapshot::blank()));
        let twin_coords = self.det.twin_coords().map(|z| {
            let mut v = snap.twin_coords.take().unwrap_or_default();
            v.clear();
            v.extend_from_slice(z);
            v
        });
        *snap = FrameSnapshot {
            t_s: f.t_s,
            frame_id: f.frame_id,
            flags: f.flags,
            points_c: f.points_c,
            predicted_c: self.det.predicted_c(),
            residual_k: self.det.residual_k(),
            cusum: self.det.cusum_by_point(),
            cusum_threshold: self.det.config().cusum_threshold,
            twin_coords,
            pixels: f.pixels,
            phase: s.phase,
            noise_k: s.noise_k,
            counters: self.counters.clone(),
            link: self.link,
        };
        o.observe(Observed::Frame(snap));
    }

    fn emit(&mut self, a: &Alarm) -> Result<(), LiveError> {
        if let Some(o) = &mut self.observer {
            o.observe(Observed::Alarm(a.clone()));
        }
        let key = (a.kind.as_str(), a.channel);
        match a.event {
            AlarmEvent::Raise => self.active.insert(key),
            AlarmEvent::Clear => self.active.remove(&key),
        };
        self.counters.alarms += 1;
        writeln!(self.alarms_out, "{}", a.to_json_line())
            .and_then(|()| self.alarms_out.flush())
            .map_err(LiveError::Alarms)
    }

    /// Flushes the recording if a second has passed (for idle loops).
    pub fn idle(&mut self) -> Result<(), LiveError> {
        if let Some(r) = &mut self.recorder {
            r.maybe_flush()?;
        }
        Ok(())
    }

    /// The status now.
    pub fn status(&self) -> StatusLine {
        let s = self.det.status();
        StatusLine {
            t_s: if self.last_t_s.is_finite() { self.last_t_s } else { 0.0 },
            phase: s.phase,
            counters: self.counters.clone(),
            max_cusum: s.max_cusum,
            noise_k: s.noise_k,
            active: self.active.iter().map(|(k, c)| format!("{k}/{c}")).collect(),
        }
    }

    /// Closes the recording (writing `/twin`) and returns the counters.
    pub fn finish(mut self) -> Result<Counters, LiveError> {
        let _ = self.alarms_out.flush();
        if let Some(r) = self.recorder.take() {
            r.finish()?;
        }
        Ok(self.counters)
    }
}
