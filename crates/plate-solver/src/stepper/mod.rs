//! Time steppers for C dT/dt = -K T + s with the source s held constant
//! over each step (zero-order hold).
//!
//! The implicit methods solve with (a C + K), factored by a sparse Cholesky
//! whose symbolic part the [`crate::Operator`] computed once; numeric
//! factors are cached per distinct `a` (so per distinct dt). Every
//! full-order stepper also works on a block of columns at once, which
//! [`crate::unit_responses`] uses for its multi-right-hand-side pass.
//!
//! Modules, in dependency order: `interface` (the [`Stepper`] trait and
//! its options), `full` (the full-order methods), `reduced` (the reduced
//! model as a stepper), `make` (the factory over all of them).

mod full;
mod interface;
mod make;
mod reduced;

pub(crate) use full::make_block_stepper;
pub use full::{BackwardEuler, Bdf2, CrankNicolson, ExplicitEuler};
pub use interface::{Method, Stepper, StepperParams};
pub use make::{make_stepper, make_stepper_with};
pub use reduced::ReducedStepper;
