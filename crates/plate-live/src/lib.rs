//! The twin's live runner (`twin live`): one pipeline, three sources.
//!
//! - **Replay** ([`replay`]): a recording, as fast as possible or paced.
//! - **Passive** ([`live::run_passive`]): the camera stream and the rig's tap;
//!   never sends a byte to the rig.
//! - **Active** ([`live::run_active`]): the camera stream and the actuator
//!   link; the runner drives the rig with a scenario's inputs or PI
//!   controller and stops it on exit, on a lost camera and on over-temperature.
//!
//! Every source turns what it gets into [`Event`]s on the camera clock
//! (commands, frames, ticks) for the [`Pipeline`]: the detector of
//! `plate-fdi`, alarm lines out, and optionally the session as a recording
//! ([`session`]). The live sources put the runner's receive clock onto the
//! camera clock with [`clock::ClockSync`] (design stated there).
//!
//! # Choices where the specs are silent
//!
//! - **Session clock.** Live: camera time `t_capture_us` of the connection,
//!   shifted so the session's first frame is at 0 (the shift is taken in
//!   integer microseconds, then converted). When a frame's clock does not
//!   continue the session's (behind the last frame, or ahead of it by more
//!   than the wall-time gap at the estimated rate plus 10 s), after a
//!   reconnect or within one connection (a host clock stepped, a forwarder
//!   restarted), the clock is re-based from that frame so that it lands the
//!   wall-time gap (at the estimated rate) after the last one: session times
//!   stay monotonic, and an outage shows its length.
//!   Replay keeps the recording's own times, so alarms line up with its labels.
//! - **Commands on the camera clock.** An `APPLIED` line received at `r` is
//!   placed at `f(r)`, the clock map's camera time of its arrival (its
//!   latency, milliseconds, is not known and not subtracted). A command is
//!   handed to the detector just before the first later frame whose time is
//!   not before it, so frames and commands stay in time order even when a
//!   frame was slower in transit than the command line. Commands that arrive
//!   before the first frame take effect at time 0.
//! - **Recording.** `--record` writes frames, commands and the `/twin` table
//!   on the session clock, all streamed (see [`session`]); `source` is `rig`
//!   live and the replayed file's own in replay.

mod camera;
pub mod clock;
mod frame_times;
pub mod live;
pub mod observe;
pub mod pipeline;
pub mod replay;
pub mod session;

pub use clock::ClockSync;
pub use frame_times::FrameTimes;
pub use live::{LiveOptions, ScenarioDriver, run_active, run_passive};
pub use observe::{FrameRow, FrameSnapshot, LinkState, Observed, Observer};
pub use pipeline::{Counters, Event, FrameInput, Pipeline, StatusLine};
pub use replay::{ReplaySource, Speed, run_replay};
pub use session::{ExitStop, SessionRecorder};

use plate_fdi::{Detector, DetectorConfig, ShadowError, ShadowModel};
use plate_io::recording::{CameraMeta, ParamValue, RecordingError, RecordingMeta};
use plate_model::{CameraMapping, RigParams};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Why a session could not start or go on.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// Reading the replayed recording or writing the session's.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// The shadow model could not be built.
    #[error("shadow model: {0}")]
    Shadow(#[from] ShadowError),
    /// The alarm output failed.
    #[error("writing alarms: {0}")]
    Alarms(std::io::Error),
    /// Options that do not fit together or do not fit the data.
    #[error("{0}")]
    Usage(String),
    /// The scenario's controller could not be built.
    #[error(transparent)]
    Control(#[from] plate_control::ControlError),
}

/// How a session ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// The source ended (the end of a replayed file, of an active scenario).
    Finished,
    /// `duration_s` of camera time passed.
    DurationReached,
    /// The stop flag was raised (Ctrl-C).
    Stopped,
    /// Neither link delivered a frame or a line for [`LiveOptions::rig_gone_after`]
    /// of wall time: the rig's session is over (or the rig is unreachable).
    RigGone {
        /// Wall seconds of silence when the session ended.
        silent_s: f64,
    },
    /// A measurement point passed the over-temperature limit (active mode: the rig was stopped).
    OverTemperature {
        /// Camera time, s.
        t_s: f64,
        /// The point.
        channel: usize,
        /// What it read, deg C.
        temp_c: f64,
    },
}

/// What every run loop watches: the stop flag, the duration, the status cadence.
pub struct Control<'a> {
    /// Raised by the caller (Ctrl-C) to end the session cleanly.
    pub stop: &'a AtomicBool,
    /// Camera seconds after the first event at which to stop.
    pub duration_s: Option<f64>,
    /// Wall time between status lines (None: none).
    pub status_every: Option<Duration>,
    /// Receives each status line (the CLI prints it on stderr).
    pub on_status: &'a mut dyn FnMut(&StatusLine),
}

impl Control<'_> {
    fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    fn status_due(&mut self, pipe: &Pipeline, last: &mut Instant) {
        if let Some(every) = self.status_every
            && last.elapsed() >= every
        {
            *last = Instant::now();
            (self.on_status)(&pipe.status());
        }
    }
}

/// The camera mapping a recording's `/camera` attributes describe.
pub fn mapping_from_meta(cam: &CameraMeta) -> CameraMapping {
    CameraMapping {
        width: cam.width,
        height: cam.height,
        plate_corners_px: cam.plate_corners_px,
        points_px: Some(cam.points_px.to_vec()),
    }
}

/// The detector of `rig` seen through `mapping`, on an `nx` x `ny` shadow grid,
/// with the default tuning.
pub fn build_detector(
    rig: &RigParams,
    mapping: &CameraMapping,
    nx: usize,
    ny: usize,
) -> Result<Detector, LiveError> {
    build_detector_with(rig, mapping, nx, ny, DetectorConfig::default())
}

/// [`build_detector`] with a tuning of the caller's (a camera whose FFC
/// steps exceed the default bound, say).
pub fn build_detector_with(
    rig: &RigParams,
    mapping: &CameraMapping,
    nx: usize,
    ny: usize,
    config: DetectorConfig,
) -> Result<Detector, LiveError> {
    config.validate().map_err(|e| LiveError::Usage(e.to_string()))?;
    let shadow = ShadowModel::new(rig, mapping, nx, ny)?;
    Ok(Detector::new(shadow, config))
}

/// Recording metadata of a session: the rig's geometry, the mapping, `source`
/// and `created` as given, and `/params` naming the runner's mode and grid.
pub fn session_meta(
    rig: &RigParams,
    mapping: &CameraMapping,
    source: &str,
    created: &str,
    mode: &str,
    grid: (usize, usize),
) -> RecordingMeta {
    let mut meta = RecordingMeta::for_rig(rig, mapping, source, created);
    meta.params = vec![
        ("live.mode".into(), ParamValue::Str(mode.into())),
        ("live.grid.nx".into(), ParamValue::I64(grid.0 as i64)),
        ("live.grid.ny".into(), ParamValue::I64(grid.1 as i64)),
    ];
    meta
}
