//! `--twin-step`: the work behind one `plate_twin.Twin.advance(1/8.7)` call
//! with the reduced model (issue 14: under 50 us a call), in process and
//! without Python, so that it can be profiled (`perf record`) and compared
//! with the same loop rendering every frame.
//!
//! The twin is built as the Python package builds it (crates/twin-py
//! twin.rs `build_scenario`): the default rig, the reduced model, no
//! scenario inputs or controller, commands set from outside, points every
//! frame and the image only when asked for (`set_lazy_frames`).

use crate::Res;
use plate_model::{Method, N_PATCHES, Scenario};
use plate_sim::camera::Frame;
use plate_sim::{Recorder, RecorderError, Simulation};
use std::time::Instant;

/// The camera's frame period, s (a Lepton at 8.7 Hz).
const FRAME_S: f64 = 1.0 / 8.7;

/// Keeps the last frame's header, as the Python `Twin` does.
#[derive(Default)]
struct LastFrame {
    frames: u64,
    last_time_s: f64,
}

impl Recorder for LastFrame {
    fn frame(&mut self, f: &Frame) -> Result<(), RecorderError> {
        self.frames += 1;
        self.last_time_s = f.time_s;
        Ok(())
    }
}

/// Per-call wall time of `calls` advances of one frame period, us, and the
/// frames taken.
fn advance_loop(lazy: bool, calls: usize) -> Res<(f64, u64)> {
    let mut s = Scenario::default();
    s.solver.method = Method::Reduced;
    // As the Python `Twin` sets its scenario up (crates/twin-py twin.rs).
    s.drive_from_outside(7.0 * 86_400.0);
    let mut sim = Simulation::new(&s, Some(1))?;
    if lazy {
        sim.set_lazy_frames();
    }
    let mut rec = LastFrame::default();
    let mut points_sum = 0.0;
    let t0 = Instant::now();
    for k in 0..calls {
        // A command change every 10 calls, as a controller in a loop would.
        if k % 10 == 0 {
            let u = if (k / 10) % 2 == 0 { 2000 } else { 1000 };
            sim.set_external_commands(Some([u; N_PATCHES]));
        }
        let t_end = sim.time_s() + FRAME_S;
        sim.advance_to(t_end, &mut rec)?;
        let pts = sim.last_frame_points_c().unwrap_or_else(|| sim.points_c());
        points_sum += pts[0];
    }
    let per_call_us = t0.elapsed().as_secs_f64() / calls as f64 * 1e6;
    // Keeps the loop's reads from being optimized away.
    assert!(points_sum.is_finite() && rec.last_time_s >= 0.0, "the twin's points went non-finite");
    Ok((per_call_us, rec.frames))
}

/// Runs the bench and prints its table: lazy and eager frames, rounds
/// interleaved, the best of each.
pub fn run(quick: bool) -> Res<()> {
    let (calls, rounds) = if quick { (2_000, 2) } else { (15_660, 3) };
    let (mut lazy, mut eager) = (f64::INFINITY, f64::INFINITY);
    let mut frames = 0;
    for _ in 0..rounds {
        let (l, f) = advance_loop(true, calls)?;
        let (e, _) = advance_loop(false, calls)?;
        (lazy, eager, frames) = (lazy.min(l), eager.min(e), f);
    }
    println!("| one advance(1/8.7), reduced, {calls} calls ({frames} frames), best of {rounds} | us/call |");
    println!("| --- | --- |");
    println!("| points every frame, image when read (the Python Twin) | {lazy:.1} |");
    println!("| every frame rendered | {eager:.1} |");
    Ok(())
}
