//! The cells a band on max - min watches when the plant picks them
//! (`band_cell_set = "extremes"`). A band row costs the QP one dense row
//! per cell and side, so the band should watch few cells, and the right
//! ones: where the field is hottest and coldest. With the patches heating,
//! those are the patch centres and the points farthest from any patch
//! (between patches, the plate's edges and corners), a regular sub-grid
//! misses most of them (on 40 x 40 the 5 x 5 one has no cell over a patch
//! centre). So the field is predicted by the kept modes themselves, for
//! every module at full heating and for each module alone, at the band's
//! prediction steps, and the cells kept are: the uniform heating's local
//! maxima and minima (one per plateau, within the top or bottom fifth
//! of its range: modal truncation leaves small ripples that are not
//! extremes), and each single-module response's hottest and coldest cell.
//! Cooling is the same field with the sign flipped (the model is linear),
//! so it adds no cell.

use faer::Mat;
use plate_model::N_PATCHES;

use crate::plant::DiscretePlant;

/// The cells of an `nx x ny` grid (indices j nx + i) that are extreme in
/// the plant's responses at the given frames after a step from rest.
/// `rows` are the cells' temperatures per unit of each kept mode
/// (nx ny x r).
pub fn extreme_cells(
    plant: &DiscretePlant,
    rows: &Mat<f64>,
    nx: usize,
    ny: usize,
    frames: &[usize],
) -> Vec<usize> {
    let r = plant.n_states();
    let n_cells = nx * ny;
    if rows.nrows() != n_cells || rows.ncols() != r || frames.is_empty() {
        return Vec::new();
    }
    let last = frames.iter().copied().max().unwrap_or(0);
    let uniform: [f64; N_PATCHES] = plant.gain_heat_w;
    let mut picked = Vec::new();
    let mut patterns: Vec<([f64; N_PATCHES], bool)> = vec![(uniform, true)];
    patterns.extend((0..N_PATCHES).map(|p| {
        let mut u = [0.0; N_PATCHES];
        u[p] = plant.gain_heat_w[p];
        (u, false)
    }));
    for (u, local) in patterns {
        let mut x = vec![0.0; r];
        let bu: Vec<f64> = (0..r).map(|i| (0..N_PATCHES).map(|p| plant.b_u[(i, p)] * u[p]).sum()).collect();
        for k in 1..=last {
            for i in 0..r {
                x[i] = plant.decay[i] * x[i] + bu[i];
            }
            if !frames.contains(&k) {
                continue;
            }
            let field: Vec<f64> = (0..n_cells).map(|c| (0..r).map(|l| rows[(c, l)] * x[l]).sum()).collect();
            if local {
                picked.extend(local_extremes(&field, nx, ny));
            } else {
                let (hot, cold) = argmax_argmin(&field);
                picked.extend([hot, cold]);
            }
        }
    }
    picked.sort_unstable();
    picked.dedup();
    picked
}

fn argmax_argmin(f: &[f64]) -> (usize, usize) {
    let mut best = (0, 0);
    for (c, v) in f.iter().enumerate() {
        if *v > f[best.0] {
            best.0 = c;
        }
        if *v < f[best.1] {
            best.1 = c;
        }
    }
    best
}

/// Local maxima and minima over the 8 neighbours, one per plateau (a tie
/// goes to the lowest index), within the top or bottom fifth of the
/// field's range.
fn local_extremes(f: &[f64], nx: usize, ny: usize) -> Vec<usize> {
    let (hi, lo) = f.iter().fold((f64::NEG_INFINITY, f64::INFINITY), |(a, b), v| (a.max(*v), b.min(*v)));
    let tol = 1e-9 * (hi - lo).abs().max(f64::MIN_POSITIVE);
    let mut out = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let c = j * nx + i;
            let v = f[c];
            let (mut is_max, mut is_min) = (v >= hi - 0.2 * (hi - lo), v <= lo + 0.2 * (hi - lo));
            for (dj, di) in [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)] {
                let (jj, ii) = (j as i64 + dj, i as i64 + di);
                if jj < 0 || ii < 0 || jj >= ny as i64 || ii >= nx as i64 {
                    continue;
                }
                let o = jj as usize * nx + ii as usize;
                let w = f[o];
                let tie = (w - v).abs() <= tol;
                // A tie with an earlier cell: that cell stands for the plateau.
                is_max &= w < v - tol || (tie && o > c);
                is_min &= w > v + tol || (tie && o > c);
            }
            if is_max || is_min {
                out.push(c);
            }
        }
    }
    out
}
