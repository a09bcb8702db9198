//! Fault detection and isolation for the plate twin in shadow mode.
//!
//! The twin runs beside the rig on the same commands; what it predicts and
//! what the camera sees differ by noise, slow model error and, when
//! something breaks, a fault's signature. [`ShadowModel`] is that twin,
//! [`Detector`] turns the residual into alarms (design stated in
//! [`detector`]), the private `isolate` module names the fault, and `score` compares alarms
//! with ground-truth labels. No I/O: the runner feeds frames and commands.

pub mod alarm;
pub mod detector;
pub mod frame;
mod isolate;
pub mod score;
pub mod shadow;

pub use alarm::{Alarm, AlarmEvent, parse_alarm_lines};
pub use detector::{Detector, DetectorConfig, DetectorPhase, InvalidConfig, Status};
pub use frame::FramePredictor;
pub use score::{FaultScore, ScoreReport, ScoreSummary, score, scoring_duration_s};
pub use shadow::{ShadowError, ShadowModel};
