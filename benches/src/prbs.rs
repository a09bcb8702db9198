//! Case 4: point-only prediction. 16 patch centres, 30 minutes at 8.7 Hz,
//! open-loop PRBS inputs (benches/prbs30.toml: +/-4000 counts per channel,
//! 1 s bits, 1 W modules), the reduced fast path against the full FV
//! solution (Crank-Nicolson, a quarter frame per step) on 40x40: error and
//! speed. A second row re-draws every bit at every frame, so that the
//! reduced model recomputes its forcing at every step (its worst case).

use crate::reference::{Points, max_diff};
use crate::report::{Row, Section};
use crate::timing::{best_of, fmt_k, fmt_s, since};
use crate::twin::{centre_probes, inputs_at, operator, probe, scenario};
use crate::{Ctx, Res};
use plate_model::InputSpec;
use plate_solver::{CrankNicolson, N_INPUTS, Operator, ReducedModel, ReducedParams, Stepper, StepperParams};
use std::time::Instant;

/// CN sub-steps per frame of the timed full solution (dt = 1/8.7/4).
const SUB: usize = 4;
/// CN sub-steps per frame of the finer accuracy check.
const SUB_FINE: usize = 8;
const TOL_K: f64 = 5e-3;
/// 100,000x real time over 30 minutes.
const TARGET_S: f64 = 0.018;

/// Runs case 4.
pub fn run(ctx: &Ctx) -> Res<Section> {
    let sc = scenario(&ctx.root.join("benches/prbs30.toml"), &[])?;
    let frame_s = 1.0 / sc.camera.frame_rate_hz;
    let frames = (sc.run.duration_s / frame_s).round() as usize;
    let op = operator(&sc, sc.grid.nx)?;
    let probes = centre_probes(&sc, &op);
    let t0 = Instant::now();
    let (model, info) = ReducedModel::build(&op, &probes, &ReducedParams::default())?;
    let build_s = since(t0);

    // Row a: the scenario as written (1 s bits), commands sampled at each frame.
    let ws_a: Vec<_> = (0..frames).map(|k| inputs_at(&sc, &op, k as f64 * frame_s)).collect();
    // Row b: one bit per frame, sampled mid-frame (no rounding at the bit edges).
    let mut sc_b = sc.clone();
    for spec in &mut sc_b.inputs {
        if let InputSpec::Prbs { bit_period_s, .. } = spec {
            *bit_period_s = frame_s;
        }
    }
    let ws_b: Vec<_> = (0..frames).map(|k| inputs_at(&sc_b, &op, (k as f64 + 0.5) * frame_s)).collect();
    let changes = |ws: &[[f64; N_INPUTS]]| ws.windows(2).filter(|p| p[0] != p[1]).count();

    let mut rows = Vec::new();
    let mut notes = vec![format!(
        "Reduced model on {n}x{n}: dimension {}, build {} (setup, not timed); {frames} frames of 1/8.7 s, \
         the 16 outputs recorded at each. Full FV: CN with {SUB} steps per frame ({} steps), factorization \
         outside the timed loop.",
        info.dim,
        fmt_s(build_s),
        frames * SUB,
        n = sc.grid.nx
    )];
    for (label, ws) in [("1 s bits (benches/prbs30.toml)", &ws_a), ("bits redrawn every frame", &ws_b)] {
        let (red_s, red) = best_of(ctx.reps, || reduced_run(&model, &op, frame_s, ws))?;
        let (cn_s, cn) = best_of(ctx.sub_reps, || cn_run(&op, &probes, frame_s, SUB, ws))?;
        let (_, fine) = cn_run(&op, &probes, frame_s, SUB_FINE, ws)?;
        let err = series_diff(&red, &cn);
        let err_fine = series_diff(&red, &fine);
        let cn_self = series_diff(&cn, &fine);
        rows.push(Row {
            case: format!("4 PRBS, {label}"),
            twin: format!("reduced, dim {}, {frames} frames", info.dim),
            twin_s: red_s,
            peer: format!("full FV CN {n}x{n}, dt = frame/{SUB}", n = sc.grid.nx),
            peer_s: cn_s,
            accuracy: format!("max error vs CN {}", fmt_k(err)),
            target: "< 18 ms (100,000x real time), 5 mK".into(),
            met: Some(red_s < TARGET_S && err <= TOL_K && err_fine <= TOL_K),
        });
        notes.push(format!(
            "{label}: inputs change at {} of {} frames; reduced {} = {:.0}x real time ({:.0} ns per frame); \
             full CN {} = {:.0}x real time. Error against CN dt = frame/{SUB_FINE}: {} (CN frame/{SUB} vs \
             frame/{SUB_FINE}: {}).",
            changes(ws),
            frames - 1,
            fmt_s(red_s),
            sc.run.duration_s / red_s,
            red_s / frames as f64 * 1e9,
            fmt_s(cn_s),
            sc.run.duration_s / cn_s,
            fmt_k(err_fine),
            fmt_k(cn_self)
        ));
    }
    Ok(Section {
        title: "4. Point-only prediction, 16 points, 30 min at 8.7 Hz, PRBS inputs".into(),
        rows,
        notes,
    })
}

fn series_diff(a: &[Points], b: &[Points]) -> f64 {
    a.iter().zip(b).map(|(x, y)| max_diff(x, y)).fold(0.0, f64::max)
}

/// The reduced time loop: one exact step per frame, outputs after each.
fn reduced_run(
    model: &ReducedModel,
    op: &Operator,
    frame_s: f64,
    ws: &[[f64; N_INPUTS]],
) -> Res<(f64, Vec<Points>)> {
    let mut z = model.init(&op.initial_state())?;
    let mut rec: Vec<Points> = Vec::with_capacity(ws.len());
    let mut y = [0.0; 16];
    let t1 = Instant::now();
    for w in ws {
        model.step(&mut z, frame_s, w)?;
        model.outputs(&z, &mut y);
        rec.push(y);
    }
    Ok((since(t1), rec))
}

/// The full FV model: Crank-Nicolson with `sub` steps per frame, the
/// source rebuilt at each frame, the 16 centres probed after each.
fn cn_run(
    op: &Operator,
    probes: &[plate_solver::Functional],
    frame_s: f64,
    sub: usize,
    ws: &[[f64; N_INPUTS]],
) -> Res<(f64, Vec<Points>)> {
    let h = frame_s / sub as f64;
    let mut cn = CrankNicolson::new(op, &StepperParams::default())?;
    cn.prepare(h)?;
    let mut state = op.initial_state();
    let mut src = vec![0.0; op.n_states()];
    let mut rec: Vec<Points> = Vec::with_capacity(ws.len());
    let t1 = Instant::now();
    for w in ws {
        op.source_into(w, &mut src)?;
        for _ in 0..sub {
            cn.step(&mut state, h, &src)?;
        }
        rec.push(probe(probes, &state));
    }
    Ok((since(t1), rec))
}
