//! From plate-twin recordings to models: calibration of the plate model's
//! physical parameters, identification of fractional-order transfer
//! functions, and PI tuning on the identified models.
//!
//! - [`calibrate`]: the plate model's conductivity, module gains, sink
//!   conductances, face loss and lumped sink fitted to a recording's camera
//!   pixels, with uncertainties, and the parameter file `twin run` reads
//!   (the core of `twin calibrate`).
//! - [`special`]: the gamma and Mittag-Leffler functions; the exact step
//!   response of `K / (T s^alpha + 1)` is `K [1 - E_alpha(-t^alpha / T)]`.
//! - [`fractional`]: Grünwald-Letnikov simulation of `K e^(-L s) / (T s^alpha + 1)`
//!   and exact simulation of the first-order model with dead time, for
//!   sampled (zero-order-hold) inputs; the step-response tables the fitter
//!   uses.
//! - [`fit`]: separable least squares (K eliminated, Levenberg-Marquardt on
//!   `T`, `alpha`, `L`) on segments of step data, with FIT %.
//! - [`lm`]: the one Levenberg-Marquardt solver that [`fit`] and
//!   [`calibrate`] use, behind a residual-problem trait.
//! - [`identify`]: from a recording of the one-channel-at-a-time protocol to
//!   a report of `G_ij` (JSON via serde) and a table like the PHELP paper's
//!   Table 2.
//! - [`tune`]: phase and gain margins, closed-loop ITAE and a search for PI
//!   gains on an identified model.
//!
//! Library code: typed errors ([`CalibError`]), no printing, parallelism on
//! the caller's rayon pool.

pub mod calibrate;
pub mod error;
pub mod fit;
pub mod fractional;
pub mod identify;
pub mod lm;
pub mod special;
pub mod tune;

pub use error::CalibError;
pub use fit::{FitResult, FitSettings, ModelKind, SegmentData, fit_segments};
pub use fractional::{FoModel, simulate_fo, simulate_fopdt};
pub use identify::{
    ChannelModel, ChannelSelection, IdentifyOptions, IdentifyReport, InputUnit, WattGains, format_table,
    identify_recording,
};
pub use tune::{Margins, PiGains, TuneResult, TuneSpec, margins, tune_pi};
