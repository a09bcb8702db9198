//! What the detector reports for status lines.

use std::fmt;

/// What the detector is doing, for status lines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DetectorPhase {
    /// The offsets converge; no alarm is raised.
    Warmup,
    /// Watching, no fault adopted.
    Monitor,
    /// A test fired; waiting to isolate the change.
    Confirm,
    /// Watching with at least one fault raised and adopted.
    Alarm,
}

impl DetectorPhase {
    /// The word status lines print: "warmup", "monitor", "confirm" or "alarm".
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Warmup => "warmup",
            Self::Monitor => "monitor",
            Self::Confirm => "confirm",
            Self::Alarm => "alarm",
        }
    }
}

impl fmt::Display for DetectorPhase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What the detector is doing, for status lines.
#[derive(Debug, Clone, PartialEq)]
pub struct Status {
    /// Warm-up, monitoring, confirming a change, or alarm (a fault adopted).
    pub phase: DetectorPhase,
    /// Time of the last frame, s.
    pub t_s: f64,
    /// Frames processed (usable ones).
    pub frames: u64,
    /// Largest whitened |running mean residual| now.
    pub max_whitened: f64,
    /// Largest CUSUM statistic now, standard deviations.
    pub max_cusum: f64,
    /// Camera noise estimate, mean over the points, K.
    pub noise_k: f64,
    /// Whether a camera dropout is active.
    pub camera_dropout: bool,
}
