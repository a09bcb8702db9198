//! What a viewer of the session (the browser dashboard) is told, and the
//! trait it implements. The pipeline calls [`Observer::observe`] on its own
//! thread once per event, so an observer must hand the event off without
//! waiting (a bounded queue's `try_send`, dropping when full): the detector
//! is never slowed by whoever watches it.

use crate::pipeline::Counters;
use plate_fdi::{Alarm, DetectorPhase};
use plate_model::N_PATCHES;

/// The link as the live loop sees it, updated before each frame (replay: none).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LinkState {
    /// Camera seconds per receive second (the clock map's rate, 1 before it is ready).
    pub clock_rate: f64,
    /// Whether the clock map has enough frames to be trusted.
    pub clock_ready: bool,
    /// The frame's arrival on the camera clock minus its capture time, s
    /// (transit delay relative to the clock map's fit: 0 for an average frame).
    pub lag_s: f64,
}

/// One frame as the detector saw it.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameSnapshot {
    /// Camera time, s.
    pub t_s: f64,
    /// The camera's frame counter.
    pub frame_id: u32,
    /// Frame flags (FFC bits).
    pub flags: u16,
    /// Measured at the 16 points, deg C.
    pub points_c: [f64; N_PATCHES],
    /// The twin's prediction at the points (offsets, adopted faults), deg C.
    pub predicted_c: [f64; N_PATCHES],
    /// Measured minus predicted, K (NaN for a frame the detector skipped).
    pub residual_k: [f64; N_PATCHES],
    /// Each point's CUSUM statistic, standard deviations.
    pub cusum: [f64; N_PATCHES],
    /// The CUSUM threshold, standard deviations.
    pub cusum_threshold: f64,
    /// The twin's healthy modal state (for its whole frame; None before the first frame).
    pub twin_coords: Option<Vec<f64>>,
    /// The whole image, row-major counts (when the observer asked for pixels).
    pub pixels: Option<Vec<u16>>,
    /// The detector's phase.
    pub phase: DetectorPhase,
    /// Camera noise estimate, K.
    pub noise_k: f64,
    /// The pipeline's counters after this frame.
    pub counters: Counters,
    /// The link (live modes).
    pub link: Option<LinkState>,
}

/// An event for observers.
#[derive(Debug, Clone, PartialEq)]
pub enum Observed {
    /// A frame the detector processed.
    Frame(Box<FrameSnapshot>),
    /// The applied commands changed.
    Command {
        /// Camera time, s.
        t_s: f64,
        /// PWM counts per Peltier.
        counts: [i16; N_PATCHES],
    },
    /// An alarm line (the same object as the JSON line).
    Alarm(Alarm),
    /// A frame the observer did not want whole ([`Observer::wants_snapshot`]).
    Row(FrameRow),
}

/// A frame in brief: what a history row needs (the points, the prediction
/// and the image for the plate's uniformity), a third of a snapshot's
/// bytes and nothing copied on the heap.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRow {
    /// Camera time, s.
    pub t_s: f64,
    /// Frames handed to the detector so far, this one included (`Counters::frames`).
    pub frames: u64,
    /// Measured at the 16 points, deg C.
    pub points_c: [f32; N_PATCHES],
    /// The twin's prediction at the points, deg C.
    pub predicted_c: [f32; N_PATCHES],
    /// The whole image, row-major counts (when the observer asked for pixels).
    pub pixels: Option<Vec<u16>>,
}

impl FrameSnapshot {
    /// A snapshot with nothing in it yet, to be filled.
    pub fn blank() -> Self {
        Self {
            t_s: 0.0,
            frame_id: 0,
            flags: 0,
            points_c: [0.0; N_PATCHES],
            predicted_c: [0.0; N_PATCHES],
            residual_k: [0.0; N_PATCHES],
            cusum: [0.0; N_PATCHES],
            cusum_threshold: 0.0,
            twin_coords: None,
            pixels: None,
            phase: DetectorPhase::Warmup,
            noise_k: 0.0,
            counters: Counters::default(),
            link: None,
        }
    }
}

/// A viewer of the session. Called on the pipeline's thread: never block.
pub trait Observer: Send {
    /// Whether frames should carry their whole image (the sources then read it).
    fn wants_pixels(&self) -> bool;
    /// One event; must return at once.
    fn observe(&mut self, ev: Observed);
    /// A snapshot the observer is done with, handed back to be filled
    /// again: the pipeline's thread then allocates nothing per frame for
    /// the observer. None (the default): the pipeline allocates one.
    fn spare_snapshot(&mut self) -> Option<Box<FrameSnapshot>> {
        None
    }
    /// Whether the frame being handed over should come whole
    /// ([`Observed::Frame`]) rather than as an [`Observed::Row`]. Every
    /// snapshot is written on the pipeline's thread and read on the
    /// observer's, so its cache lines cross between cores: an observer
    /// that shows the latest frame only now and then (the dashboard, 10
    /// times a second) asks for few. Default: every frame.
    fn wants_snapshot(&mut self) -> bool {
        true
    }
}
