//! Case 1: plate16 on 80x80, Crank-Nicolson, dt = 0.1 s, 600 s: the
//! twin's full FV solver against scipy (splu) with the same scheme and step.

use crate::peers::Peer;
use crate::reference::{Points, load_check_times, max_diff};
use crate::report::{Row, Section};
use crate::timing::{best_of, fmt_k, fmt_s, since};
use crate::twin::{centre_probes, inputs_at, operator, probe, scenario};
use crate::{Ctx, Res};
use plate_solver::{CrankNicolson, Stepper, StepperParams};
use std::time::Instant;

const N: usize = 80;
const DT_S: f64 = 0.1;
const T_END_S: f64 = 600.0;
/// Both sides record the 16 patch centres every this many seconds (the
/// scipy peer's default `--output-every`).
const OUTPUT_EVERY_S: f64 = 1.0;

/// Runs case 1.
pub fn run(ctx: &Ctx) -> Res<Section> {
    let sc = scenario(&ctx.root.join("scenarios/plate16.toml"), &["grid.nx=80", "grid.ny=80"])?;
    let reference = load_check_times(&ctx.root.join("validation/plate16/reference.json"))?;
    let steps = (T_END_S / DT_S).round() as usize;
    let every = (OUTPUT_EVERY_S / DT_S).round() as usize;

    let (twin_s, (twin_setup_s, twin_err, twin_checks)) = best_of(ctx.reps, || {
        let t0 = Instant::now();
        let op = operator(&sc, N)?;
        let mut cn = CrankNicolson::new(&op, &StepperParams::default())?;
        cn.prepare(DT_S)?;
        let w = inputs_at(&sc, &op, 0.0);
        let mut src = vec![0.0; op.n_states()];
        op.source_into(&w, &mut src)?;
        let probes = centre_probes(&sc, &op);
        let mut state = op.initial_state();
        let mut rec: Vec<Points> = Vec::with_capacity(steps / every + 1);
        let setup_s = since(t0);

        let t1 = Instant::now();
        rec.push(probe(&probes, &state));
        for n in 1..=steps {
            cn.step(&mut state, DT_S, &src)?;
            if n % every == 0 {
                rec.push(probe(&probes, &state));
            }
        }
        let loop_s = since(t1);

        let mut err = 0.0f64;
        let mut checks = Vec::new();
        for (t, r) in reference.times_s.iter().zip(&reference.values) {
            let k = (t / OUTPUT_EVERY_S).round() as usize;
            let y = rec.get(k).ok_or("the run ended before a check time")?;
            err = err.max(max_diff(y, r));
            checks.push((*t, *y));
        }
        Ok((loop_s, (setup_s, err, checks)))
    })?;

    let refpath = ctx.root.join("validation/plate16/reference.json");
    let peer = Peer {
        script: "scipy_cn.py",
        args: [
            "--nx",
            "80",
            "--ny",
            "80",
            "--dt",
            "0.1",
            "--t-end",
            "600",
            "--output-every",
            "1",
            "--reference",
            &refpath.to_string_lossy(),
        ]
        .map(String::from)
        .to_vec(),
        series: false,
    };
    let (peer_s, pr) = best_of(ctx.sub_reps, || {
        let r = peer.run(ctx)?;
        Ok((r.loop_s, r))
    })?;
    let peer_err = pr.check_error_k.unwrap_or(f64::NAN);
    // Twin against scipy directly, at the check times both reached.
    let mut between = 0.0f64;
    for (t, y) in &twin_checks {
        match pr.check_values.iter().find(|(tp, _)| (tp - t).abs() < 1e-9) {
            Some((_, yp)) => between = between.max(max_diff(y, yp)),
            None => between = f64::NAN,
        }
    }

    let ratio = peer_s / twin_s;
    let ok_acc = twin_err < 1e-3 && peer_err < 1e-3 && between < 1e-4;
    Ok(Section {
        title: "1. plate16 80x80, Crank-Nicolson, dt 0.1 s, 600 s".into(),
        rows: vec![Row {
            case: "1 plate16 80x80 CN".into(),
            twin: "CN (faer sparse Cholesky), 6000 steps".into(),
            twin_s,
            peer: "scipy CN (splu), same scheme and step".into(),
            peer_s,
            accuracy: format!(
                "twin {}, scipy {} (vs reference.json at 60/300/600 s)",
                fmt_k(twin_err),
                fmt_k(peer_err)
            ),
            target: ">= 2x".into(),
            met: Some(ratio >= 2.0),
        }],
        notes: vec![
            format!(
                "Both sides step 6000 times and record the 16 patch centres every 1 s (601 records); \
                 per step: twin {:.0} us, scipy {:.0} us.",
                twin_s / steps as f64 * 1e6,
                peer_s / steps as f64 * 1e6
            ),
            format!(
                "Setup (not timed in the row): twin operator + symbolic and numeric Cholesky {}, \
                 scipy assembly + splu {}.",
                fmt_s(twin_setup_s),
                fmt_s(pr.setup_s)
            ),
            format!(
                "Both agree with the Fourier reference at the patch centres (max error twin {}, scipy {}; \
                 the two differ from each other by {}): {}.",
                fmt_k(twin_err),
                fmt_k(peer_err),
                fmt_k(between),
                if ok_acc { "yes" } else { "**no**" }
            ),
        ],
    })
}
