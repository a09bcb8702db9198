//! The plate twin's solver: the finite-volume operator, time steppers,
//! unit responses and a reduced exponential integrator.
//!
//! The model (design.md) is the semi-discrete linear system
//! `C dT/dt = -K T + B w` assembled by [`Operator`] from the rig's
//! parameters on a grid; the input vector `w` has [`N_INPUTS`] entries:
//! the 16 patch powers (W), the ambient temperature (deg C) and the sink
//! input (sink temperature, or heat into a lumped sink node); its layout
//! and builder are plate-model's (`plate_model::actuators`).
//!
//! - [`Stepper`]s ([`BackwardEuler`], [`CrankNicolson`], [`Bdf2`],
//!   [`ExplicitEuler`], or any of them through [`make_stepper`]) advance a
//!   full state with a zero-order-hold source.
//! - [`unit_responses`] gives the step response of every input at once.
//! - [`ReducedModel`] integrates a small Galerkin projection exactly, for
//!   fast runs of a few outputs, with an a-posteriori error bound.
//!
//! The crate does no I/O, never prints, and runs on the caller's threads:
//! parallelism is passed in ([`faer::Par`]), never chosen here.

// Modules in dependency order (each uses only those above it):
// error; operator; factor (shifted Cholesky); responses (the
// UnitResponses table); basis (reduced basis and its options); reduced
// (ReducedModel: modes and time loop); stepper (full-order steppers and
// the reduced one behind the Stepper trait); multi_rhs (unit_responses);
// error_bound (ReducedModel::error_bound, against the full model).
mod basis;
mod error;
mod error_bound;
mod factor;
mod multi_rhs;
mod operator;
mod reduced;
mod responses;
mod stepper;

pub use basis::ReducedParams;
pub use error::SolverError;
pub use error_bound::{ErrorBound, ErrorBoundParams};
pub use faer::Par;
pub use multi_rhs::{unit_responses, unit_responses_with};
pub use operator::{Functional, HeatFlows, INPUT_AMBIENT, INPUT_SINK, N_INPUTS, Operator, apply_functional};
pub use reduced::{ReducedInfo, ReducedModel, ReducedState};
pub use responses::UnitResponses;
pub use stepper::{
    BackwardEuler, Bdf2, CrankNicolson, ExplicitEuler, Method, ReducedStepper, Stepper, StepperParams,
    make_stepper, make_stepper_with,
};
