//! A dedicated explicit 5-point stencil: what a hand-written compiled
//! (C -O3 style) explicit solver of the plate does, as a peer.
//!
//! The coefficients are read off the twin's FV operator (so the scheme is
//! the same semi-discrete system, with no physics written twice), stored
//! as structured arrays (east and north couplings, diagonal, 1/C), and the
//! update is five contiguous, auto-vectorized passes per sub-step instead
//! of a general sparse matrix-vector product.

use crate::Res;
use plate_solver::Operator;

/// Explicit Euler on the plate's 5-point stencil.
pub struct Stencil {
    nx: usize,
    n: usize,
    /// Coupling of cell c to c + 1 (0 on the east edge), W/K.
    east: Vec<f64>,
    /// Coupling of cell c to c + nx (0 on the north edge), W/K.
    north: Vec<f64>,
    /// K_cc, W/K.
    diag: Vec<f64>,
    inv_cap: Vec<f64>,
    acc: Vec<f64>,
}

impl Stencil {
    /// Reads the stencil off `op` (a plate without a lumped sink node).
    pub fn new(op: &Operator) -> Res<Self> {
        let g = op.grid();
        let (nx, n) = (g.nx, op.n_cells());
        if op.n_states() != n {
            return Err("the stencil peer needs a plate without a lumped sink node".into());
        }
        let k = op.stiffness();
        let (mut east, mut north, mut diag) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        for j in 0..n {
            for (i, &v) in k.row_idx_of_col(j).zip(k.val_of_col(j)) {
                if i == j {
                    diag[j] = v;
                } else if i == j + 1 && j % nx != nx - 1 {
                    east[j] = -v;
                } else if i == j + nx {
                    north[j] = -v;
                } else if !(i + 1 == j || i + nx == j) {
                    return Err(format!("stiffness entry ({i}, {j}) is not on the 5-point stencil").into());
                }
            }
        }
        let inv_cap = op.capacity_j_per_k().iter().map(|c| 1.0 / c).collect();
        Ok(Self { nx, n, east, north, diag, inv_cap, acc: vec![0.0; n] })
    }

    /// `m` explicit Euler sub-steps of `h` s with the source `src` (W per cell).
    pub fn steps(&mut self, t: &mut [f64], src: &[f64], h: f64, m: usize) {
        let (n, nx) = (self.n, self.nx);
        for _ in 0..m {
            let acc = &mut self.acc;
            for (((a, &s), &d), &x) in acc.iter_mut().zip(src).zip(&self.diag).zip(t.iter()) {
                *a = s - d * x;
            }
            for ((a, &g), &x) in acc[..n - 1].iter_mut().zip(&self.east[..n - 1]).zip(&t[1..]) {
                *a += g * x;
            }
            for ((a, &g), &x) in acc[1..].iter_mut().zip(&self.east[..n - 1]).zip(&t[..n - 1]) {
                *a += g * x;
            }
            for ((a, &g), &x) in acc[..n - nx].iter_mut().zip(&self.north[..n - nx]).zip(&t[nx..]) {
                *a += g * x;
            }
            for ((a, &g), &x) in acc[nx..].iter_mut().zip(&self.north[..n - nx]).zip(&t[..n - nx]) {
                *a += g * x;
            }
            for ((x, &a), &ic) in t.iter_mut().zip(acc.iter()).zip(&self.inv_cap) {
                *x += h * ic * a;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use plate_model::{Grid, RigParams};
    use plate_solver::{ExplicitEuler, Stepper, StepperParams};

    /// The stencil is the twin's explicit Euler, reorganised: same states
    /// after the same sub-steps, on a non-square grid with sources.
    #[test]
    fn matches_explicit_euler() {
        let rig = RigParams::default();
        let op = Operator::new(&rig, &Grid::new(&rig.plate, 7, 5)).unwrap();
        let mut w = op.rest_inputs();
        w[3] = 0.8;
        w[10] = -0.5;
        let mut src = vec![0.0; op.n_states()];
        op.source_into(&w, &mut src).unwrap();
        let mut ex = ExplicitEuler::new(&op, &StepperParams::default()).unwrap();
        let dt = 1.0;
        let m = ex.substeps(dt);
        let mut st = Stencil::new(&op).unwrap();
        let (mut a, mut b) = (op.initial_state(), op.initial_state());
        for _ in 0..20 {
            ex.step(&mut a, dt, &src).unwrap();
            st.steps(&mut b, &src, dt / m as f64, m);
        }
        let diff = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        assert!(diff < 1e-9, "stencil differs from ExplicitEuler by {diff}");
        assert!(a.iter().any(|&x| (x - 25.0).abs() > 0.01));
    }
}
