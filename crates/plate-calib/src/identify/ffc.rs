//! Step 3 of the identification: the camera's FFC offset steps, from the
//! jumps of the outputs' residuals across each FFC gap.

use rayon::prelude::*;

#[cfg(doc)]
use super::IdentifyOptions;
use super::joint::{Context, OutputModel};

/// The FFC gaps: for each run of frames flagged "FFC in progress", the
/// last valid frame before it and the first valid frame after it.
pub(super) fn ffc_gaps(valid: &[bool]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut last_valid = None;
    let mut in_gap = false;
    for (k, &v) in valid.iter().enumerate() {
        if !v {
            in_gap = true;
        } else {
            if in_gap && let Some(a) = last_valid {
                out.push((a, k));
            }
            in_gap = false;
            last_valid = Some(k);
        }
    }
    out
}

/// Value at `t_at` of the least-squares line through `(t, r)`, or None with
/// fewer than 3 points.
fn line_at(t: &[f64], r: &[f64], t_at: f64) -> Option<f64> {
    let n = t.len();
    if n < 3 {
        return None;
    }
    let tm = t.iter().sum::<f64>() / n as f64;
    let rm = r.iter().sum::<f64>() / n as f64;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (x, y) in t.iter().zip(r) {
        sxy += (x - tm) * (y - rm);
        sxx += (x - tm) * (x - tm);
    }
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    Some(rm + slope * (t_at - tm))
}

fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) })
}

/// The offset step of every FFC gap, from the residuals of the outputs'
/// models (data minus current offsets, baseline and predicted responses):
/// for each output, the jump between lines fitted over [`IdentifyOptions::ffc_window_s`] of
/// valid frames on either side, extrapolated to the middle of the gap; the
/// step is the median over the outputs (the camera's offset step is common
/// to all pixels, the outputs' model errors are not).
pub(super) fn ffc_steps(
    ctx: &Context,
    gaps: &[(usize, usize)],
    times: &[f64],
    valid: &[bool],
    temps: &[Vec<f64>],
    offset: &[f64],
    models: &[OutputModel],
) -> Vec<f64> {
    let window_s = ctx.opts.ffc_window_s;
    // Frames on either side of every gap.
    let sides: Vec<(Vec<usize>, Vec<usize>)> = gaps
        .iter()
        .map(|&(a, b)| {
            let mut before: Vec<usize> =
                (0..=a).rev().take_while(|&k| valid[k] && times[k] >= times[a] - window_s).collect();
            before.reverse();
            let after: Vec<usize> =
                (b..times.len()).take_while(|&k| valid[k] && times[k] <= times[b] + window_s).collect();
            (before, after)
        })
        .collect();
    let frames: Vec<usize> = sides.iter().flat_map(|(x, y)| x.iter().chain(y).copied()).collect();
    let ft: Vec<f64> = frames.iter().map(|&k| times[k]).collect();
    // Residual at those frames, per output.
    let residuals: Vec<Vec<f64>> = models
        .par_iter()
        .enumerate()
        .map(|(o, m)| {
            let mut r: Vec<f64> = frames.iter().map(|&k| temps[o][k] - offset[k] - m.c).collect();
            for &i in &ctx.inputs {
                if let Some(g) = &m.g[i] {
                    for (rk, p) in r.iter_mut().zip(ctx.predict(i, g, &ft, 0.5 * ctx.opts.sweep_bin_s)) {
                        *rk -= p;
                    }
                }
            }
            r
        })
        .collect();
    let mut pos = 0;
    let mut steps = Vec::with_capacity(gaps.len());
    for (&(a, b), (before, after)) in gaps.iter().zip(&sides) {
        let t_mid = 0.5 * (times[a] + times[b]);
        let (nb, na) = (before.len(), after.len());
        let tb = &ft[pos..pos + nb];
        let ta = &ft[pos + nb..pos + nb + na];
        let mut jumps: Vec<f64> = residuals
            .iter()
            .filter_map(|r| {
                let yb = line_at(tb, &r[pos..pos + nb], t_mid)?;
                let ya = line_at(ta, &r[pos + nb..pos + nb + na], t_mid)?;
                Some(ya - yb)
            })
            .collect();
        steps.push(median(&mut jumps).unwrap_or(0.0));
        pos += nb + na;
    }
    steps
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use plate_model::N_PATCHES;

    use super::*;
    use crate::fit::{FitSettings, ModelKind};
    use crate::identify::IdentifyOptions;

    #[test]
    fn ffc_steps_are_the_median_jump_over_the_outputs() {
        // 16 outputs on different ramps, a common offset step of 0.3 K after
        // the flagged frames at 30..30.5 s; output 5 also jumps by itself.
        let times: Vec<f64> = (0..600).map(|k| k as f64 * 0.1).collect();
        let valid: Vec<bool> = times.iter().map(|&t| !(30.0..30.5).contains(&t)).collect();
        let temps: Vec<Vec<f64>> = (0..N_PATCHES)
            .map(|o| {
                times
                    .iter()
                    .map(|&t| {
                        let own = if o == 5 && t > 30.0 { 2.0 } else { 0.0 };
                        25.0 + 0.01 * o as f64 * t + if t > 30.0 { 0.3 } else { 0.0 } + own
                    })
                    .collect()
            })
            .collect();
        let gaps = ffc_gaps(&valid);
        assert_eq!(gaps, vec![(299, 305)]);
        let opts = IdentifyOptions::default();
        let ctx = Context {
            kind: ModelKind::Fo,
            opts: &opts,
            coarse: FitSettings::default(),
            inputs: Vec::new(),
            jumps: vec![Vec::new(); N_PATCHES],
            windows: vec![Vec::new(); N_PATCHES],
            horizon_s: 60.0,
        };
        let models = vec![OutputModel { c: 25.0, g: vec![None; N_PATCHES] }; N_PATCHES];
        let steps = ffc_steps(&ctx, &gaps, &times, &valid, &temps, &vec![0.0; times.len()], &models);
        assert_eq!(steps.len(), 1);
        assert!((steps[0] - 0.3).abs() < 1e-9, "{steps:?}");
    }
}
