//! The covariance of the fitted parameters at the optimum.

use faer::Mat;

use super::engine::{Derivs, Eval, Problem, output_classes};
use super::linalg::{Groups, spd_inverse};

/// Covariance of (theta, fitted gains) and what the offsets need.
pub(crate) struct Covariance {
    /// Residual variance s^2 = RSS / (n - p), K^2.
    pub s2: f64,
    /// Number of parameters p (nonlinear, gains, offsets).
    pub n_params: usize,
    /// Covariance of [theta (log units), gains (W, kept columns in
    /// layout order; dropped ones have infinite variance)], square.
    pub cov: Mat<f64>,
    /// Per-interval means of every column of [D, A] (unscaled), for the
    /// offsets' variances.
    pub means: Vec<Vec<f64>>,
    /// Rows per interval.
    pub counts: Vec<f64>,
}

/// The covariance at the optimum from the full Jacobian [D, A, offsets]
/// (the offsets eliminated by centring: a Schur complement).
///
/// Outputs that average different numbers of pixels (the single-pixel
/// points and the blocks of `pixels_all`) have different noise variances
/// but equal weights in the fit, so one pooled s^2 misstates the spread of
/// the estimates (on a recording of the fit's own model, the gains'
/// standard errors come out about 20 % larger with the sandwich: the
/// points carry part of their information, with bin^2 times the blocks'
/// noise variance). The covariance is then the sandwich
/// N^-1 (J^T S J) N^-1, N = J^T J, with S the residual variance of each
/// output's class (outputs of as many pixels), each estimated from its own
/// residuals with the same degrees-of-freedom factor n / (n - p). With one
/// class this is s^2 N^-1.
pub(crate) fn covariance(pb: &Problem<'_>, ev: &Eval, d: &Derivs) -> Covariance {
    let fs = &pb.data.fit;
    let g = Groups { interval: &fs.interval, n_int: fs.n_int, n_out: pb.data.n_out() };
    let m = ev.ls.resid.len();
    let n_th = d.dtd.nrows();
    let nk = ev.ls.ncols();
    let n_cols = pb.layout.cols.len();
    let kept: Vec<usize> = (0..n_cols).filter(|c| !ev.dropped.contains(c)).collect();
    let mut means = Vec::with_capacity(n_th + n_cols);
    means.extend(d.means.iter().cloned());
    // [D, A]^T [D, A] from the products already formed.
    let dim_j = n_th + nk;
    let nmat = Mat::<f64>::from_fn(dim_j, dim_j, |a, b| match (a < n_th, b < n_th) {
        (true, true) => d.dtd[(a, b)],
        (true, false) => d.dta[(a, b - n_th)],
        (false, true) => d.dta[(b, a - n_th)],
        (false, false) => ev.ls.gram[(a - n_th, b - n_th)],
    });
    let inv = if dim_j > 0 { spd_inverse(&nmat) } else { nmat.clone() };
    let n_params = n_th + nk + fs.n_int;
    let dof = (m.saturating_sub(n_params)).max(1) as f64;
    let s2 = ev.ls.rss / dof;
    // Residual variance per output class (outputs of as many pixels).
    let (inv, scaled) = if !d.class_grams.is_empty() && dim_j > 0 {
        let n_out = pb.data.n_out();
        let (classes, of) = output_classes(pb.data);
        let (mut rss, mut rows) = (vec![0.0f64; classes.len()], vec![0.0f64; classes.len()]);
        for (i, r) in ev.ls.resid.iter().enumerate() {
            rss[of[i % n_out]] += r * r;
            rows[of[i % n_out]] += 1.0;
        }
        let var: Vec<f64> = rss.iter().zip(&rows).map(|(s, n)| s / n.max(1.0) * m as f64 / dof).collect();
        let major = (0..classes.len()).find(|c| d.class_grams.iter().all(|g| g.0 != *c)).unwrap_or(0);
        // J^T S J = var_major N + sum over the minor classes (var_c - var_major) G_c.
        let mut meat = Mat::<f64>::from_fn(dim_j, dim_j, |a, b| var[major] * nmat[(a, b)]);
        for (c, gc) in &d.class_grams {
            let w = var[*c] - var[major];
            meat = Mat::<f64>::from_fn(dim_j, dim_j, |a, b| meat[(a, b)] + w * gc[(a, b)]);
        }
        let sandwich = &inv * &meat * &inv;
        (sandwich, true)
    } else {
        (inv, false)
    };
    // The sandwich carries the noise variances; s^2 N^-1 otherwise.
    let noise = if scaled { 1.0 } else { s2 };
    // Back to the gains' own units, on the full column list.
    let dim = n_th + n_cols;
    let mut cov = Mat::<f64>::zeros(dim, dim);
    let idx = |i: usize| -> Option<(usize, f64)> {
        if i < n_th {
            Some((i, 1.0))
        } else {
            let c = i - n_th;
            kept.iter().position(|&k| k == c).map(|pos| (n_th + pos, 1.0 / ev.ls.scale[c]))
        }
    };
    for a in 0..dim {
        for b in 0..dim {
            cov[(a, b)] = match (idx(a), idx(b)) {
                (Some((ia, sa)), Some((ib, sb))) => noise * inv[(ia, ib)] * sa * sb,
                _ if a == b => f64::INFINITY,
                _ => 0.0,
            };
        }
    }
    for c in 0..n_cols {
        means.push(ev.col_means[c].clone());
    }
    Covariance { s2, n_params, cov, means, counts: g.counts() }
}
