//! The full-order steppers: backward Euler, Crank-Nicolson, variable-step
//! BDF2 and explicit Euler, each on single states and on column blocks.

use std::sync::Arc;

use super::interface::{Method, Stepper, StepperParams};
use crate::error::{SolverError, check_dt, check_len};
use crate::factor::ShiftedCholesky;
use crate::operator::{Operator, Stiffness};

/// A stepper that advances a block of columns (column-major, n x ncols).
pub(crate) trait BlockStep: Send {
    fn step_block(
        &mut self,
        states: &mut [f64],
        ncols: usize,
        dt: f64,
        sources: &[f64],
    ) -> Result<(), SolverError>;
    fn reset_block(&mut self);
}

pub(crate) fn make_block_stepper(
    op: &Operator,
    method: Method,
    params: &StepperParams,
) -> Result<Box<dyn BlockStep>, SolverError> {
    Ok(match method {
        Method::BackwardEuler => Box::new(BackwardEuler::new(op, params)?),
        Method::CrankNicolson => Box::new(CrankNicolson::new(op, params)?),
        Method::Bdf2 => Box::new(Bdf2::new(op, params)?),
        Method::ExplicitEuler => Box::new(ExplicitEuler::new(op, params)?),
        Method::Reduced => return Err(SolverError::Reduced("no block stepper for the reduced method")),
    })
}

fn check_block(n: usize, states: &[f64], ncols: usize, sources: &[f64]) -> Result<(), SolverError> {
    check_len("state", n * ncols, states.len())?;
    check_len("source_w", n * ncols, sources.len())
}

macro_rules! impl_stepper {
    ($t:ty, $m:expr) => {
        impl Stepper for $t {
            fn step(&mut self, state: &mut [f64], dt_s: f64, source_w: &[f64]) -> Result<(), SolverError> {
                self.step_block(state, 1, dt_s, source_w)
            }
            fn reset(&mut self) {
                self.reset_block();
            }
            fn method(&self) -> Method {
                $m
            }
        }
    };
}

/// What the implicit steppers share: the shifted Cholesky of a C/dt + K,
/// the capacities C, the number of states.
#[derive(Debug)]
struct Implicit {
    chol: ShiftedCholesky,
    capacity: Arc<Vec<f64>>,
    n: usize,
}

impl Implicit {
    fn new(op: &Operator, params: &StepperParams) -> Result<Self, SolverError> {
        Ok(Self {
            chol: ShiftedCholesky::new(op, params.factor_cache_entries, params.par)?,
            capacity: op.capacity_arc(),
            n: op.n_states(),
        })
    }

    /// The checks every step makes: a usable dt and n x ncols states and sources.
    fn check(&self, states: &[f64], ncols: usize, dt: f64, sources: &[f64]) -> Result<(), SolverError> {
        check_dt(dt)?;
        check_block(self.n, states, ncols, sources)
    }

    /// Loads the backward Euler right-hand side C/dt T0 + s of each column
    /// and returns the shift 1/dt.
    fn load_backward_euler(&mut self, states: &[f64], ncols: usize, dt: f64, sources: &[f64]) -> f64 {
        let (a, n, cap) = (1.0 / dt, self.n, &self.capacity);
        self.chol.load(ncols, |i, c| a * cap[i] * states[c * n + i] + sources[c * n + i]);
        a
    }
}

/// Backward Euler: (C/dt + K) T1 = C/dt T0 + s. First order, L-stable.
#[derive(Debug)]
pub struct BackwardEuler(Implicit);

impl BackwardEuler {
    /// A backward Euler stepper on `op`.
    pub fn new(op: &Operator, params: &StepperParams) -> Result<Self, SolverError> {
        Implicit::new(op, params).map(Self)
    }

    /// Number of numeric factorizations done so far (one per distinct dt
    /// while it stays in the cache).
    pub fn factorizations(&self) -> u64 {
        self.0.chol.factorizations()
    }
}

impl BlockStep for BackwardEuler {
    fn step_block(
        &mut self,
        states: &mut [f64],
        ncols: usize,
        dt: f64,
        sources: &[f64],
    ) -> Result<(), SolverError> {
        let m = &mut self.0;
        m.check(states, ncols, dt, sources)?;
        let a = m.load_backward_euler(states, ncols, dt, sources);
        m.chol.solve_loaded(a)?;
        let n = m.n;
        m.chol.unload(|i, c, x| states[c * n + i] = x);
        Ok(())
    }

    fn reset_block(&mut self) {}
}
impl_stepper!(BackwardEuler, Method::BackwardEuler);

/// Crank-Nicolson: (2C/dt + K) T1 = (2C/dt - K) T0 + 2 s, second order.
///
/// Implemented as T1 = -T0 + M^-1 (4C/dt T0 + 2 s) with M = 2C/dt + K, so a
/// step is one diagonal scaling and one solve: no product with K.
#[derive(Debug)]
pub struct CrankNicolson(Implicit);

impl CrankNicolson {
    /// A Crank-Nicolson stepper on `op`.
    pub fn new(op: &Operator, params: &StepperParams) -> Result<Self, SolverError> {
        Implicit::new(op, params).map(Self)
    }

    /// Factors the matrix for `dt_s` ahead of time (so the first step is
    /// as fast as the others, e.g. before timing).
    pub fn prepare(&mut self, dt_s: f64) -> Result<(), SolverError> {
        self.0.chol.prepare(2.0 / check_dt(dt_s)?)
    }

    /// Number of numeric factorizations done so far.
    pub fn factorizations(&self) -> u64 {
        self.0.chol.factorizations()
    }

    /// Entries of the Cholesky factor and whether it is supernodal.
    pub fn factor_structure(&self) -> (usize, bool) {
        self.0.chol.structure()
    }
}

impl BlockStep for CrankNicolson {
    fn step_block(
        &mut self,
        states: &mut [f64],
        ncols: usize,
        dt: f64,
        sources: &[f64],
    ) -> Result<(), SolverError> {
        let m = &mut self.0;
        m.check(states, ncols, dt, sources)?;
        let n = m.n;
        let a = 2.0 / dt;
        let cap = &m.capacity;
        m.chol.load(ncols, |i, c| 2.0 * (a * cap[i] * states[c * n + i] + sources[c * n + i]));
        m.chol.solve_loaded(a)?;
        m.chol.unload(|i, c, x| {
            let t = &mut states[c * n + i];
            *t = x - *t;
        });
        Ok(())
    }

    fn reset_block(&mut self) {}
}
impl_stepper!(CrankNicolson, Method::CrankNicolson);

/// Variable-step BDF2, second order and L-stable.
///
/// With omega = dt_n / dt_{n-1}, the step solves
///   C [ (1+2w)/(1+w) T_{n+1} - (1+w) T_n + w^2/(1+w) T_{n-1} ] / dt_n
///     = -K T_{n+1} + s,
/// the exact second-order formula for unequal steps, so a change of dt
/// keeps second order.
///
/// One backward Euler step (L-stable, local error O(dt^2)) restarts the
/// method: on the first step; after [`Stepper::reset`]; when the state was
/// changed from outside between two calls (detected by comparing with the
/// last result); after a step jump omega > `bdf2_max_ratio`; and when the
/// source changes. The last is essential with a zero-order hold: a new
/// source puts a kink in T at the step boundary, and a two-step difference
/// across the kink is only first order (its error is half the jump in
/// dT/dt times dt, e.g. ~8 mK per frame for a 1 W patch switched at
/// 8.7 Hz with 8 steps per frame). Restarts at a fixed rate (events,
/// frames) keep the global error second order in dt.
#[derive(Debug)]
pub struct Bdf2 {
    m: Implicit,
    max_ratio: f64,
    /// T_{n-1} and T_n as returned by the last call, per column.
    prev: Vec<f64>,
    last: Vec<f64>,
    last_source: Vec<f64>,
    last_dt: Option<f64>,
    ncols: usize,
}

impl Bdf2 {
    /// A BDF2 stepper on `op`.
    pub fn new(op: &Operator, params: &StepperParams) -> Result<Self, SolverError> {
        let max_ratio = params.bdf2_max_ratio;
        if !(max_ratio > 0.0 && max_ratio < 1.0 + std::f64::consts::SQRT_2) {
            return Err(SolverError::InvalidParameter {
                name: "bdf2_max_ratio".into(),
                value: max_ratio,
                allowed: "0 < ratio < 1 + sqrt(2) (zero-stability of variable-step BDF2)",
            });
        }
        Ok(Self {
            m: Implicit::new(op, params)?,
            max_ratio,
            prev: Vec::new(),
            last: Vec::new(),
            last_source: Vec::new(),
            last_dt: None,
            ncols: 0,
        })
    }

    /// Number of numeric factorizations done so far.
    pub fn factorizations(&self) -> u64 {
        self.m.chol.factorizations()
    }
}

impl BlockStep for Bdf2 {
    fn step_block(
        &mut self,
        states: &mut [f64],
        ncols: usize,
        dt: f64,
        sources: &[f64],
    ) -> Result<(), SolverError> {
        self.m.check(states, ncols, dt, sources)?;
        let n = self.m.n;
        let history_ok =
            self.ncols == ncols && self.last.as_slice() == &*states && self.last_source == sources;
        let omega = match self.last_dt {
            Some(prev_dt) if history_ok => Some(dt / prev_dt).filter(|&w| w <= self.max_ratio),
            _ => None,
        };
        self.prev.resize(n * ncols, 0.0);
        let a = match omega {
            // Backward Euler start.
            None => self.m.load_backward_euler(states, ncols, dt, sources),
            Some(om) => {
                let a0 = (1.0 + 2.0 * om) / (1.0 + om);
                let a1 = 1.0 + om;
                let a2 = om * om / (1.0 + om);
                let inv = 1.0 / dt;
                let (prev, cap) = (&self.prev, &self.m.capacity);
                self.m.chol.load(ncols, |i, c| {
                    let j = c * n + i;
                    inv * cap[i] * (a1 * states[j] - a2 * prev[j]) + sources[j]
                });
                a0 * inv
            }
        };
        if let Err(e) = self.m.chol.solve_loaded(a) {
            self.reset_block();
            return Err(e);
        }
        self.prev.copy_from_slice(states);
        self.m.chol.unload(|i, c, x| states[c * n + i] = x);
        self.last.resize(n * ncols, 0.0);
        self.last.copy_from_slice(states);
        self.last_source.resize(n * ncols, 0.0);
        self.last_source.copy_from_slice(sources);
        self.last_dt = Some(dt);
        self.ncols = ncols;
        Ok(())
    }

    fn reset_block(&mut self) {
        self.last_dt = None;
        self.ncols = 0;
        self.last.clear();
    }
}
impl_stepper!(Bdf2, Method::Bdf2);

/// Explicit (forward) Euler, T += h C^-1 (s - K T), sub-cycled inside each
/// step with the largest equal sub-step h <= safety * 2 / rho, where rho is
/// Gershgorin's bound on the spectrum of C^-1 K. First order.
#[derive(Debug)]
pub struct ExplicitEuler {
    stiffness: Arc<Stiffness>,
    inv_capacity: Vec<f64>,
    max_substep_s: f64,
    n: usize,
    kt: Vec<f64>,
}

impl ExplicitEuler {
    /// An explicit Euler stepper on `op`, with sub-steps of at most
    /// `params.explicit_safety * 2 / op.spectral_bound_per_s()`.
    pub fn new(op: &Operator, params: &StepperParams) -> Result<Self, SolverError> {
        let safety = params.explicit_safety;
        if !(safety > 0.0 && safety <= 1.0) {
            return Err(SolverError::InvalidParameter {
                name: "explicit_safety".into(),
                value: safety,
                allowed: "0 < safety <= 1",
            });
        }
        let bound = op.spectral_bound_per_s();
        let max_substep_s = if bound > 0.0 { safety * 2.0 / bound } else { f64::INFINITY };
        Ok(Self {
            stiffness: op.stiffness_arc(),
            inv_capacity: op.capacity_j_per_k().iter().map(|c| 1.0 / c).collect(),
            max_substep_s,
            n: op.n_states(),
            kt: vec![0.0; op.n_states()],
        })
    }

    /// The largest sub-step used, s.
    pub fn max_substep_s(&self) -> f64 {
        self.max_substep_s
    }

    /// Number of sub-steps a step of `dt_s` takes.
    pub fn substeps(&self, dt_s: f64) -> usize {
        if self.max_substep_s.is_finite() { (dt_s / self.max_substep_s).ceil().max(1.0) as usize } else { 1 }
    }
}

impl BlockStep for ExplicitEuler {
    fn step_block(
        &mut self,
        states: &mut [f64],
        ncols: usize,
        dt: f64,
        sources: &[f64],
    ) -> Result<(), SolverError> {
        check_dt(dt)?;
        check_block(self.n, states, ncols, sources)?;
        let m = self.substeps(dt);
        let h = dt / m as f64;
        for (col, src) in states.chunks_exact_mut(self.n).zip(sources.chunks_exact(self.n)) {
            for _ in 0..m {
                self.stiffness.apply(col, &mut self.kt);
                for (((t, &kt), &s), &ic) in col.iter_mut().zip(&self.kt).zip(src).zip(&self.inv_capacity) {
                    *t += h * ic * (s - kt);
                }
            }
        }
        Ok(())
    }

    fn reset_block(&mut self) {}
}
impl_stepper!(ExplicitEuler, Method::ExplicitEuler);
