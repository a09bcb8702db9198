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

mod error;
mod factor;
mod operator;
mod reduced;
mod responses;
mod stepper;

pub use error::SolverError;
pub use faer::Par;
pub use operator::{Functional, HeatFlows, INPUT_AMBIENT, INPUT_SINK, N_INPUTS, Operator, apply_functional};
pub use reduced::{
    ErrorBound, ErrorBoundParams, ReducedInfo, ReducedModel, ReducedParams, ReducedState, ReducedStepper,
};
pub use responses::{UnitResponses, unit_responses, unit_responses_with};
pub use stepper::{
    BackwardEuler, Bdf2, CrankNicolson, ExplicitEuler, Method, Stepper, StepperParams, make_stepper,
    make_stepper_with,
};
