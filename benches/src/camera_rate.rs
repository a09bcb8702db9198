//! Case 2: plate16's 16 patch centres at camera rate (every 0.115 s for
//! 600 s, the frames of validation/plate16/reference_points.csv) within
//! 0.01 K of the reference, each side on its best grid, method and step;
//! time loop only (setup apart).
//!
//! The twin runs its reduced model (exact exponential integrator, point
//! functionals at the patch centres). The peers are screened: each peer
//! runs once on grids from the coarsest up, the first grid within 0.01 K
//! is the fastest that meets the accuracy (cost grows with the grid), and
//! that one is repeated for its best time.

use crate::peers::Peer;
use crate::reference::{FrameSeries, Points, load_series, series_error};
use crate::report::{Row, Section};
use crate::stencil::Stencil;
use crate::timing::{fmt_k, fmt_s, since};
use crate::twin::{centre_probes, inputs_at, operator, probe, scenario};
use crate::{Ctx, Res};
use plate_model::Scenario;
use plate_solver::{ExplicitEuler, Operator, ReducedModel, ReducedParams, Stepper, StepperParams};
use std::time::Instant;

/// The accuracy every entry must reach, K.
const TOL_K: f64 = 0.01;
/// The twin's grid: the reduced loop costs the same on any grid (its
/// dimension is set by the inputs, not the grid), so the grid only sets
/// the setup time and the spatial error; 40x40 is well within 0.01 K.
const TWIN_GRID: usize = 40;
/// Numbers of shifts the twin's reduced model is screened with, fewest
/// first (log-spaced over the default range 0.003..40 1/s; 6 is the
/// default of [`ReducedParams`]).
const TWIN_SHIFTS: [usize; 5] = [2, 3, 4, 5, 6];
/// Grids the peers are screened on, coarsest first.
const PEER_GRIDS: [usize; 5] = [16, 20, 24, 32, 40];

/// One screened configuration.
struct Candidate {
    /// What was run (`24x24 dt 0.0383 s`, `4 shifts, dim 65`).
    desc: String,
    loop_s: f64,
    setup_s: f64,
    err_k: f64,
    /// Reduced models: modes still moving at the last frame.
    moving: Option<usize>,
}

/// The chosen configuration, with its screening log.
struct Best {
    cand: Candidate,
    passed: bool,
    log: Vec<String>,
}

/// Screens `grids` in order with `run` and repeats the first that passes.
fn screen(
    reps: usize,
    label: &str,
    options: &[usize],
    mut run: impl FnMut(usize) -> Res<Candidate>,
) -> Res<Best> {
    let mut log = Vec::new();
    let mut chosen: Option<(usize, Candidate, bool)> = None;
    for &g in options {
        let c = run(g)?;
        let pass = c.err_k <= TOL_K;
        log.push(format!(
            "{}: loop {}, error {}{}",
            c.desc,
            fmt_s(c.loop_s),
            if c.err_k.is_finite() { fmt_k(c.err_k) } else { "no output at every frame".into() },
            if pass { " (meets 0.01 K)" } else { "" }
        ));
        let last = g == options[options.len() - 1];
        if pass || last {
            chosen = Some((g, c, pass));
            break;
        }
    }
    let (option, mut cand, passed) = chosen.ok_or_else(|| format!("{label}: nothing to screen"))?;
    for _ in 1..reps {
        let c = run(option)?;
        if c.loop_s < cand.loop_s {
            cand = c;
        }
    }
    Ok(Best { cand, passed, log })
}

/// Runs case 2.
pub fn run(ctx: &Ctx) -> Res<Section> {
    let sc = scenario(&ctx.root.join("scenarios/plate16.toml"), &[])?;
    let reference = load_series(&ctx.root.join("validation/plate16/reference_points.csv"))?;
    let frame_s = reference.frame_s();
    let frames = reference.times_s.len();

    // The twin: reduced models on 40x40, screened from the fewest shifts
    // up (the loop costs in proportion to the dimension).
    let op = operator(&sc, TWIN_GRID)?;
    let twin = screen(ctx.reps, "twin", &TWIN_SHIFTS, |n| reduced_candidate(&sc, &op, n, &reference))?;
    let twin_s = twin.cand.loop_s;
    let twin_err = twin.cand.err_k;
    let default_shifts = ReducedParams::default().shifts_per_s.len();
    let default = reduced_candidate(&sc, &op, default_shifts, &reference)?;

    // Peers.
    let t_end = "600".to_string();
    let scipy = screen(ctx.sub_reps, "scipy", &PEER_GRIDS, |g| {
        let p = Peer {
            script: "scipy_cn.py",
            args: peer_args(g, &["--dt", &format!("{frame_s}"), "--t-end", &t_end]),
            series: true,
        };
        peer_candidate(ctx, &p, g, &reference)
    })?;
    let pypde = screen(ctx.sub_reps, "py-pde", &PEER_GRIDS, |g| {
        let p = Peer { script: "pypde_peer.py", args: peer_args(g, &["--t-end", &t_end]), series: true };
        peer_candidate(ctx, &p, g, &reference)
    })?;
    let explicit =
        screen(ctx.reps, "explicit", &PEER_GRIDS, |g| explicit_candidate(&sc, g, &reference, false))?;
    let stencil = screen(ctx.reps, "stencil", &PEER_GRIDS, |g| explicit_candidate(&sc, g, &reference, true))?;

    let peers = [
        ("scipy CN (splu)", &scipy, "dt = frame"),
        ("py-pde EulerSolver (numba)", &pypde, "explicit, 0.9 x stability limit"),
        ("twin ExplicitEuler (release)", &explicit, "sparse matrix-vector product, auto stable sub-steps"),
        (
            "dedicated 5-point stencil (Rust, release)",
            &stencil,
            "benches/src/stencil.rs: the C -O3 style compiled explicit peer, same sub-steps",
        ),
    ];
    let fastest = peers.iter().filter(|p| p.1.passed).map(|p| p.1.cand.loop_s).fold(f64::INFINITY, f64::min);
    let mut rows = Vec::new();
    let mut notes = vec![format!(
        "Twin: reduced model (exact exponential integrator, point functionals at the patch centres) on \
         {TWIN_GRID}x{TWIN_GRID}, {frames} frames of {frame_s} s with the 16 outputs recorded at each, \
         screened with fewer shifts than the default first: {}; chosen {}, {:.0} ns per frame, build \
         (setup, not timed in the rows) {}. The inputs are held all run: each mode whose exact update \
         leaves it unchanged in floating point is settled (its output contribution folded into a \
         constant, exactly), and {} of the {} modes are still moving at 600 s (`cargo run --release -p \
         plate-benches -- --micro` shows the count along the run and the cost without settling).",
        twin.log.join("; "),
        twin.cand.desc,
        twin_s / frames as f64 * 1e9,
        fmt_s(twin.cand.setup_s),
        twin.cand.moving.map_or("?".into(), |m| m.to_string()),
        twin.cand.desc.rsplit(' ').next().unwrap_or("?"),
    )];
    notes.push(format!(
        "For comparison, the default reduced model ({}): loop {} (one run), error {}, build {}.",
        default.desc,
        fmt_s(default.loop_s),
        fmt_k(default.err_k),
        fmt_s(default.setup_s)
    ));
    for (name, best, how) in peers {
        let is_fastest = best.passed && best.cand.loop_s == fastest;
        rows.push(Row {
            case: format!("2 camera rate{}", if is_fastest { " (fastest peer)" } else { "" }),
            twin: format!("reduced {TWIN_GRID}x{TWIN_GRID}, {}", twin.cand.desc),
            twin_s,
            peer: format!("{name} {}", best.cand.desc),
            peer_s: best.cand.loop_s,
            accuracy: format!(
                "twin {}, peer {}{}",
                fmt_k(twin_err),
                fmt_k(best.cand.err_k),
                if best.passed { "" } else { " (peer misses 0.01 K)" }
            ),
            target: if is_fastest { ">= 20x fastest peer, 0.01 K" } else { "(vs the fastest peer only)" }
                .into(),
            met: is_fastest.then(|| best.cand.loop_s / twin_s >= 20.0 && twin.passed),
        });
        notes.push(format!(
            "{name} ({how}), screened coarsest grid first: {}; chosen {}, setup {}.",
            best.log.join("; "),
            best.cand.desc,
            fmt_s(best.cand.setup_s)
        ));
    }
    notes.push(
        "Errors: max over the 16 centres and all 5218 frames against reference_points.csv, each frame \
         compared with the peer's output nearest in time (py-pde cannot land on the 0.115 s frames \
         and is charged with the offset)."
            .into(),
    );
    notes.push(
        "The issue quotes ~23 ms for an -O3 C explicit stencil on this task; the dedicated stencil row \
         stands in for it (same operator coefficients, contiguous vectorized passes)."
            .into(),
    );
    Ok(Section {
        title: "2. plate16 patch centres at camera rate (0.115 s), 600 s, 0.01 K".into(),
        rows,
        notes,
    })
}

fn peer_args(g: usize, extra: &[&str]) -> Vec<String> {
    let gs = g.to_string();
    let mut v: Vec<String> = ["--nx", &gs, "--ny", &gs, "--output-every", "0.115"].map(String::from).to_vec();
    v.extend(extra.iter().map(|s| s.to_string()));
    v
}

fn peer_candidate(ctx: &Ctx, p: &Peer, g: usize, reference: &FrameSeries) -> Res<Candidate> {
    let r = p.run(ctx)?;
    let series = r.series.ok_or("peer wrote no series")?;
    Ok(Candidate {
        desc: grid_desc(g, r.dt_s),
        loop_s: r.loop_s,
        setup_s: r.setup_s,
        err_k: series_error(&series, reference).0,
        moving: None,
    })
}

fn grid_desc(g: usize, dt_s: f64) -> String {
    format!("{g}x{g} dt {dt_s:.4} s")
}

/// The reduced model with `n_shifts` shifts on `op`: build (setup), then
/// one exact step per frame with the 16 outputs recorded.
fn reduced_candidate(
    sc: &Scenario,
    op: &Operator,
    n_shifts: usize,
    reference: &FrameSeries,
) -> Res<Candidate> {
    let frame_s = reference.frame_s();
    let frames = reference.times_s.len();
    let t0 = Instant::now();
    let probes = centre_probes(sc, op);
    let params = ReducedParams { shifts_per_s: log_shifts(n_shifts), ..ReducedParams::default() };
    let (model, info) = ReducedModel::build(op, &probes, &params)?;
    let w = inputs_at(sc, op, 0.0);
    let mut z = model.init(&op.initial_state())?;
    let mut rec: Vec<Points> = Vec::with_capacity(frames);
    let mut y = [0.0; 16];
    let setup_s = since(t0);
    let t1 = Instant::now();
    model.outputs(&z, &mut y);
    rec.push(y);
    for _ in 1..frames {
        model.step_outputs(&mut z, frame_s, &w, &mut y)?;
        rec.push(y);
    }
    let loop_s = since(t1);
    let err_k = series_error(&as_series(rec, frame_s), reference).0;
    Ok(Candidate {
        desc: format!("{n_shifts} shifts, dim {}", info.dim),
        loop_s,
        setup_s,
        err_k,
        moving: Some(model.moving_modes(&z)),
    })
}

/// `n` shifts log-spaced over [`ReducedParams`]' default range.
fn log_shifts(n: usize) -> Vec<f64> {
    let d = ReducedParams::default().shifts_per_s;
    let (lo, hi) = (d[0], d[d.len() - 1]);
    (0..n).map(|i| lo * (hi / lo).powf(i as f64 / (n.max(2) - 1) as f64)).collect()
}

fn as_series(values: Vec<Points>, frame_s: f64) -> FrameSeries {
    FrameSeries { times_s: (0..values.len()).map(|k| k as f64 * frame_s).collect(), values }
}

/// Explicit Euler on `g` x `g`, the 16 centres recorded every frame: the
/// twin's [`ExplicitEuler`] (one call per frame; it takes its stable
/// sub-steps itself) or, with `dedicated`, the [`Stencil`] peer with the
/// same sub-steps.
fn explicit_candidate(sc: &Scenario, g: usize, reference: &FrameSeries, dedicated: bool) -> Res<Candidate> {
    let frame_s = reference.frame_s();
    let frames = reference.times_s.len();
    let t0 = Instant::now();
    let op = operator(sc, g)?;
    let mut ex = ExplicitEuler::new(&op, &StepperParams::default())?;
    let m = ex.substeps(frame_s);
    let mut stencil = if dedicated { Some(Stencil::new(&op)?) } else { None };
    let probes = centre_probes(sc, &op);
    let mut src = vec![0.0; op.n_states()];
    op.source_into(&inputs_at(sc, &op, 0.0), &mut src)?;
    let mut state = op.initial_state();
    let mut rec: Vec<Points> = Vec::with_capacity(frames);
    let setup_s = since(t0);
    let t1 = Instant::now();
    rec.push(probe(&probes, &state));
    for _ in 1..frames {
        match &mut stencil {
            Some(st) => st.steps(&mut state, &src, frame_s / m as f64, m),
            None => ex.step(&mut state, frame_s, &src)?,
        }
        rec.push(probe(&probes, &state));
    }
    let loop_s = since(t1);
    let err_k = series_error(&as_series(rec, frame_s), reference).0;
    Ok(Candidate { desc: grid_desc(g, frame_s / m as f64), loop_s, setup_s, err_k, moving: None })
}

/// `--micro`: case 2's loops alone, without the Python peers and without
/// writing a report: the reduced model (split `step` + `outputs` and fused
/// `step_outputs`, with the number of modes still moving) and the
/// dedicated stencil, best of `reps`, printed per frame.
pub fn micro(ctx: &Ctx) -> Res<()> {
    let sc = scenario(&ctx.root.join("scenarios/plate16.toml"), &[])?;
    let reference = load_series(&ctx.root.join("validation/plate16/reference_points.csv"))?;
    let frame_s = reference.frame_s();
    let frames = reference.times_s.len();
    let op = operator(&sc, TWIN_GRID)?;
    for n in [2, 3, 4] {
        let c = reduced_candidate(&sc, &op, n, &reference)?;
        let best = (1..ctx.reps)
            .map(|_| reduced_candidate(&sc, &op, n, &reference).map(|c| c.loop_s))
            .try_fold(c.loop_s, |b, t| t.map(|t| b.min(t)))?;
        println!(
            "reduced {}: {:.0} ns/frame (best of {}), error {}",
            c.desc,
            best / frames as f64 * 1e9,
            ctx.reps,
            fmt_k(c.err_k)
        );
    }
    // Where the time goes, dim of the chosen 3 shifts: split calls, and
    // how many modes are still moving along the run.
    let probes = centre_probes(&sc, &op);
    let params = ReducedParams { shifts_per_s: log_shifts(3), ..ReducedParams::default() };
    let (model, _) = ReducedModel::build(&op, &probes, &params)?;
    let w = inputs_at(&sc, &op, 0.0);
    let mut best_split = f64::INFINITY;
    let mut moving = Vec::new();
    for _ in 0..ctx.reps {
        let mut z = model.init(&op.initial_state())?;
        let mut y = [0.0; 16];
        let mut rec: Vec<Points> = Vec::with_capacity(frames);
        moving.clear();
        let t1 = Instant::now();
        for k in 1..frames {
            model.step(&mut z, frame_s, &w)?;
            model.outputs(&z, &mut y);
            rec.push(y);
            if k % (frames / 10) == 0 {
                moving.push(model.moving_modes(&z));
            }
        }
        best_split = best_split.min(since(t1));
    }
    // The output product as the twin did it before (out-of-register
    // accumulation over every mode), from the public modal data.
    let mut best_plain = f64::INFINITY;
    for _ in 0..ctx.reps {
        let mut z = model.init(&op.initial_state())?;
        let mut y = [0.0; 16];
        let mut rec: Vec<Points> = Vec::with_capacity(frames);
        let t1 = Instant::now();
        for _ in 1..frames {
            model.step(&mut z, frame_s, &w)?;
            y.fill(0.0);
            for (i, &qi) in z.coords().iter().enumerate() {
                y.iter_mut().zip(model.mode_outputs(i)).for_each(|(y, c)| *y += c * qi);
            }
            rec.push(y);
        }
        best_plain = best_plain.min(since(t1));
    }
    // The register-blocked product alone over every mode (a state with
    // none settled), what each frame costs when the inputs keep changing.
    let mut best_all = f64::INFINITY;
    let z0 = model.init(&op.initial_state())?;
    for _ in 0..ctx.reps {
        let mut y = [0.0; 16];
        let mut rec: Vec<Points> = Vec::with_capacity(frames);
        let t1 = Instant::now();
        for _ in 1..frames {
            model.outputs(std::hint::black_box(&z0), &mut y);
            rec.push(y);
        }
        best_all = best_all.min(since(t1));
    }
    println!(
        "reduced dim {}: split step + outputs {:.0} ns/frame; plain product over all modes (as before) \
         {:.0} ns/frame; outputs alone over all modes {:.0} ns/call; modes still moving at each tenth of \
         the run: {moving:?}",
        model.dim(),
        best_split / frames as f64 * 1e9,
        best_plain / frames as f64 * 1e9,
        best_all / frames as f64 * 1e9
    );
    // The fastest peer's grid in results.md (24x24 meets 0.01 K).
    let g = 24;
    let c = explicit_candidate(&sc, g, &reference, true)?;
    let best = (1..ctx.reps)
        .map(|_| explicit_candidate(&sc, g, &reference, true).map(|c| c.loop_s))
        .try_fold(c.loop_s, |b, t| t.map(|t| b.min(t)))?;
    println!("stencil {}: {} for the run, error {}", c.desc, fmt_s(best), fmt_k(c.err_k));
    Ok(())
}
