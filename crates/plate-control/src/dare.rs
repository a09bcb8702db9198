//! The discrete algebraic Riccati equation
//! X = A'XA - A'XB (R + B'XB)^-1 B'XA + Q, solved by the structured
//! doubling algorithm (Chu, Fan, Lin 2005): quadratic convergence, only
//! products and n x n inverses, no eigenvectors. It needs (A, B)
//! stabilizable and (A, Q) detectable; both designs here (LQI, Kalman) are.

use faer::Mat;
use faer::linalg::solvers::DenseSolveCore;
use faer::prelude::*;

use crate::ControlError;

/// Largest number of doubling steps (each squares the convergence factor).
const MAX_DOUBLINGS: usize = 100;

/// The stabilizing solution X of the DARE, and the gain
/// K = (R + B'XB)^-1 B'XA (u = -K x is the LQR law).
#[derive(Debug, Clone)]
pub struct DareSolution {
    /// The Riccati solution, n x n, symmetric positive semi-definite.
    pub x: Mat<f64>,
    /// The optimal gain, m x n.
    pub k: Mat<f64>,
}

/// Solves the DARE for A (n x n), B (n x m), Q (n x n, symmetric PSD),
/// R (m x m, symmetric PD).
pub fn solve_dare(
    a: &Mat<f64>,
    b: &Mat<f64>,
    q: &Mat<f64>,
    r: &Mat<f64>,
) -> Result<DareSolution, ControlError> {
    let n = a.nrows();
    let m = b.ncols();
    let dims_ok = a.ncols() == n
        && b.nrows() == n
        && q.nrows() == n
        && q.ncols() == n
        && r.nrows() == m
        && r.ncols() == m;
    if !dims_ok {
        return Err(ControlError::Riccati(format!(
            "inconsistent sizes: A {}x{}, B {}x{}, Q {}x{}, R {}x{}",
            a.nrows(),
            a.ncols(),
            b.nrows(),
            b.ncols(),
            q.nrows(),
            q.ncols(),
            r.nrows(),
            r.ncols()
        )));
    }
    let r_inv = r.partial_piv_lu().inverse();
    let eye = Mat::<f64>::identity(n, n);
    let mut ak = a.clone();
    let mut gk = symmetric(&(b * &r_inv * b.transpose()));
    let mut hk = q.clone();
    for _ in 0..MAX_DOUBLINGS {
        let w = &eye + &gk * &hk;
        let lu = w.partial_piv_lu();
        let w_inv_a = lu.solve(&ak);
        let w_inv_g = lu.solve(&gk);
        let a_next = &ak * &w_inv_a;
        let g_next = symmetric(&(&gk + &ak * &w_inv_g * ak.transpose()));
        let h_next = symmetric(&(&hk + ak.transpose() * &hk * &w_inv_a));
        let change = (&h_next - &hk).norm_max();
        let scale = h_next.norm_max().max(f64::MIN_POSITIVE);
        if !change.is_finite() {
            return Err(ControlError::Riccati(
                "the doubling iteration diverged (not stabilizable or not detectable)".into(),
            ));
        }
        ak = a_next;
        gk = g_next;
        hk = h_next;
        if change <= 1e-13 * scale {
            let x = hk;
            let k = gain(a, b, r, &x);
            return Ok(DareSolution { x, k });
        }
    }
    Err(ControlError::Riccati(format!("no convergence in {MAX_DOUBLINGS} doubling steps")))
}

/// K = (R + B'XB)^-1 B'XA.
fn gain(a: &Mat<f64>, b: &Mat<f64>, r: &Mat<f64>, x: &Mat<f64>) -> Mat<f64> {
    let bx = b.transpose() * x;
    let s = r + &bx * b;
    s.partial_piv_lu().solve(&bx * a)
}

/// The residual A'XA - X - A'XB (R + B'XB)^-1 B'XA + Q, for checks.
pub fn dare_residual(a: &Mat<f64>, b: &Mat<f64>, q: &Mat<f64>, r: &Mat<f64>, x: &Mat<f64>) -> Mat<f64> {
    let k = gain(a, b, r, x);
    let axb = a.transpose() * x * b;
    a.transpose() * x * a - x - &axb * &k + q
}

/// (M + M') / 2: keeps the iterates exactly symmetric.
fn symmetric(m: &Mat<f64>) -> Mat<f64> {
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| 0.5 * (m[(i, j)] + m[(j, i)]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalar_dare_matches_the_closed_form_root() {
        // X = a^2 X - a^2 b^2 X^2 / (r + b^2 X) + q  <=>
        // b^2 X^2 + (r (1 - a^2) - q b^2) X - q r = 0, the positive root.
        for &(a, b, q, r) in
            &[(0.9, 0.5, 1.0, 2.0), (1.0, 1.0, 1.0, 1.0), (1.3, 0.2, 0.5, 0.1), (0.2, 3.0, 4.0, 0.5)]
        {
            let s = solve_dare(&mat1(a), &mat1(b), &mat1(q), &mat1(r)).expect("solves");
            let (qa, qb, qc) = (b * b, r * (1.0 - a * a) - q * b * b, -q * r);
            let root = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
            assert!((s.x[(0, 0)] - root).abs() <= 1e-10 * root, "a={a}: {} vs {root}", s.x[(0, 0)]);
            let k = a * b * root / (r + b * b * root);
            assert!((s.k[(0, 0)] - k).abs() < 1e-10);
            // The closed loop is stable.
            assert!((a - b * s.k[(0, 0)]).abs() < 1.0);
        }
    }

    #[test]
    fn matrix_dare_has_a_small_residual_and_a_stable_closed_loop() {
        // A double integrator with a lightly damped mode: unstable and
        // marginal eigenvalues, two inputs.
        let a = Mat::from_fn(4, 4, |i, j| match (i, j) {
            (0, 0) | (0, 1) | (1, 1) => 1.0,
            (2, 2) => 0.95,
            (2, 3) => 0.3,
            (3, 2) => -0.3,
            (3, 3) => 0.95,
            _ => 0.0,
        });
        let b = Mat::from_fn(4, 2, |i, j| [[0.0, 0.1], [1.0, 0.0], [0.0, 1.0], [0.5, 0.2]][i][j]);
        let q = Mat::from_fn(4, 4, |i, j| if i == j { 1.0 + i as f64 } else { 0.0 });
        let r = Mat::from_fn(2, 2, |i, j| if i == j { 0.5 } else { 0.1 });
        let s = solve_dare(&a, &b, &q, &r).expect("solves");
        let res = dare_residual(&a, &b, &q, &r, &s.x);
        assert!(res.norm_max() < 1e-9 * s.x.norm_max(), "residual {}", res.norm_max());
        let closed = &a - &b * &s.k;
        // Spectral radius < 1: powers of the closed loop die out.
        let mut p = closed.clone();
        for _ in 0..8 {
            p = &p * &p;
        }
        assert!(p.norm_max() < 1e-6, "closed loop not stable: |A_cl^256| = {}", p.norm_max());
    }

    #[test]
    fn an_uncontrollable_unstable_mode_is_an_error_not_a_panic() {
        let a = Mat::from_fn(2, 2, |i, j| if i == j { [1.5, 0.5][i] } else { 0.0 });
        let b = Mat::from_fn(2, 1, |i, _| [0.0, 1.0][i]);
        let q = Mat::<f64>::identity(2, 2);
        let r = Mat::<f64>::identity(1, 1);
        assert!(solve_dare(&a, &b, &q, &r).is_err());
    }

    fn mat1(v: f64) -> Mat<f64> {
        Mat::from_fn(1, 1, |_, _| v)
    }
}
