//! Energy balance: the heat content changes exactly by the heat that flows
//! in minus the losses, as the discrete schemes define it.
// Tests may unwrap: a failure is a test failure with its message.
#![allow(clippy::unwrap_used)]
mod common;

use common::*;
use plate_model::{ConductivityRegion, RigParams};
use plate_solver::{
    BackwardEuler, Bdf2, CrankNicolson, ExplicitEuler, INPUT_SINK, N_INPUTS, Operator, Stepper, StepperParams,
};

/// A rig with every term switched on: lumped sink with capacity and a path
/// to ambient, face and edge losses, sink conductance under the patches, a
/// low-conductivity insert.
fn full_rig() -> RigParams {
    let mut rig = lumped_rig();
    rig.material.regions.push(ConductivityRegion {
        x_min_m: 0.03,
        x_max_m: 0.0537,
        y_min_m: 0.041,
        y_max_m: 0.0433,
        conductivity_w_per_m_k: 20.0,
    });
    rig
}

/// Inputs that vary from step to step; the lumped sink receives
/// -sum P + Joule heat, as the driver supplies it.
fn inputs(step: usize) -> [f64; N_INPUTS] {
    let mut w = [0.0; N_INPUTS];
    for p in 0..16 {
        w[p] = ((p as f64 * 0.7 + step as f64 * 0.3).sin()) * 0.8;
    }
    w[16] = 25.0 + 0.5 * (step as f64 * 0.05).sin();
    let joule = 0.2;
    w[INPUT_SINK] = -w[..16].iter().sum::<f64>() + joule;
    w
}

fn rate(op: &Operator, s: &[f64], w: &[f64; N_INPUTS]) -> f64 {
    op.heat_flows(s, w).total_rate_w()
}

/// Physics: summing the rows of C dT/dt = -K T + B w gives
/// dE/dt = sum(B w - K T), and heat_flows names each term of it: patch
/// power in, face/edge loss, plate-sink conduction, sink loss, heat into
/// the sink node. Checked as an identity for random states, both sinks.
#[test]
fn heat_flows_account_for_every_term_of_the_operator() {
    for rig in [full_rig(), RigParams::default()] {
        let op = operator(&rig, 17, 11);
        let n = op.n_states();
        let state: Vec<f64> = (0..n).map(|i| 20.0 + ((i * 37) % 101) as f64 * 0.13).collect();
        let w = inputs(3);
        let mut kt = vec![0.0; n];
        op.apply_stiffness(&state, &mut kt).unwrap();
        let mut bw = vec![0.0; n];
        op.source_into(&w, &mut bw).unwrap();
        let lhs: f64 = bw.iter().zip(&kt).map(|(b, k)| b - k).sum();
        let f = op.heat_flows(&state, &w);
        let scale = f.patches_to_plate_w.abs() + f.plate_to_ambient_w.abs() + f.plate_to_sink_w.abs() + 1.0;
        assert!((lhs - f.total_rate_w()).abs() < 1e-12 * scale * n as f64, "{lhs} vs {}", f.total_rate_w());
        // The plate's own balance excludes the sink node.
        let plate: f64 = bw[..op.n_cells()].iter().zip(&kt[..op.n_cells()]).map(|(b, k)| b - k).sum();
        assert!((plate - f.plate_rate_w()).abs() < 1e-12 * scale * n as f64);
    }
}

/// Physics: each implicit scheme balances energy exactly in its own
/// quadrature of dE/dt = rate(T, w): backward Euler
/// (E1 - E0)/dt = rate(T1), Crank-Nicolson (E1 - E0)/dt = (rate(T0) +
/// rate(T1))/2, BDF2 (a0 E1 - a1 E0 + a2 E-1)/dt = rate(T1) (backward
/// Euler's relation on its restarts: first step, dt jumps, new inputs), explicit Euler
/// (one sub-step) (E1 - E0)/dt = rate(T0). Checked to 1e-9 of the flows
/// over 40 steps of varying dt and inputs, with a lumped sink that gets
/// -sum P + Joule heat, so that the sink warms and the total is not trivial.
#[test]
fn energy_balance_holds_to_solver_tolerance_with_a_lumped_sink() {
    let rig = full_rig();
    let op = operator(&rig, 24, 20);
    let params = StepperParams::default();
    let dts = |k: usize| {
        if k % 7 == 3 {
            0.013
        } else if k < 20 {
            0.25
        } else {
            0.4
        }
    };
    let check = |name: &str, lhs: f64, rhs: f64, flows: f64| {
        assert!((lhs - rhs).abs() <= 1e-9 * flows, "{name}: dE/dt {lhs} W vs flows {rhs} W");
    };

    for name in ["backward_euler", "crank_nicolson", "bdf2"] {
        let mut st: Box<dyn Stepper> = match name {
            "backward_euler" => Box::new(BackwardEuler::new(&op, &params).unwrap()),
            "crank_nicolson" => Box::new(CrankNicolson::new(&op, &params).unwrap()),
            _ => Box::new(Bdf2::new(&op, &params).unwrap()),
        };
        let mut s = op.initial_state();
        let mut src = vec![0.0; op.n_states()];
        let (mut e_prev, mut dt_prev) = (f64::NAN, f64::NAN);
        let mut w_prev = [f64::NAN; N_INPUTS];
        for k in 0..40 {
            // Inputs change every 4 steps here, so that BDF2 runs its
            // two-step formula between the restarts a new source causes.
            let w = inputs(k / 4);
            let dt = dts(k);
            op.source_into(&w, &mut src).unwrap();
            let (e0, r0) = (op.total_energy_j(&s), rate(&op, &s, &w));
            st.step(&mut s, dt, &src).unwrap();
            let (e1, r1) = (op.total_energy_j(&s), rate(&op, &s, &w));
            let f = op.heat_flows(&s, &w);
            let flows =
                f.patches_to_plate_w.abs() + f.plate_to_ambient_w.abs() + f.plate_to_sink_w.abs() + 1.0;
            match name {
                "backward_euler" => check(name, (e1 - e0) / dt, r1, flows),
                "crank_nicolson" => check(name, (e1 - e0) / dt, 0.5 * (r0 + r1), flows),
                _ => {
                    let om = dt / dt_prev;
                    if k == 0 || om > params.bdf2_max_ratio || w != w_prev {
                        check(name, (e1 - e0) / dt, r1, flows);
                    } else {
                        let (a0, a1, a2) = ((1.0 + 2.0 * om) / (1.0 + om), 1.0 + om, om * om / (1.0 + om));
                        check(name, (a0 * e1 - a1 * e0 + a2 * e_prev) / dt, r1, flows);
                    }
                }
            }
            e_prev = e0;
            dt_prev = dt;
            w_prev = w;
        }
        // The sink node warmed: Joule heat and conduction from the plate.
        let t_sink = s[op.sink_index().unwrap()];
        assert!((t_sink - 27.0).abs() > 1e-3, "{name}: the sink node did not move ({t_sink})");
    }

    // Explicit Euler with a step below its stability limit (one sub-step).
    let mut ex = ExplicitEuler::new(&op, &params).unwrap();
    let dt = 0.99 * ex.max_substep_s();
    assert_eq!(ex.substeps(dt), 1);
    let mut s = op.initial_state();
    let mut src = vec![0.0; op.n_states()];
    for k in 0..40 {
        let w = inputs(k);
        op.source_into(&w, &mut src).unwrap();
        let (e0, r0) = (op.total_energy_j(&s), rate(&op, &s, &w));
        ex.step(&mut s, dt, &src).unwrap();
        let f = op.heat_flows(&s, &w);
        let flows = f.patches_to_plate_w.abs() + f.plate_to_ambient_w.abs() + f.plate_to_sink_w.abs() + 1.0;
        check("explicit_euler", (op.total_energy_j(&s) - e0) / dt, r0, flows);
    }
}

/// Physics: over a long run the heat content equals the initial content
/// plus the time integral of (heat in - losses), here with a constant sink
/// (the sink is outside the system and takes what the modules conduct).
/// The trapezoidal integral of the flows is exact for Crank-Nicolson.
#[test]
fn energy_balance_over_a_run_with_a_constant_sink() {
    let rig = RigParams::default();
    let op = operator(&rig, 30, 30);
    let mut cn = CrankNicolson::new(&op, &StepperParams::default()).unwrap();
    let mut s = op.initial_state();
    let e_start = op.total_energy_j(&s);
    let mut src = vec![0.0; op.n_states()];
    let mut integral = 0.0;
    let mut w = op.rest_inputs();
    for k in 0..300 {
        w[k % 16] = if k % 3 == 0 { 1.0 } else { -0.6 };
        op.source_into(&w, &mut src).unwrap();
        let r0 = rate(&op, &s, &w);
        cn.step(&mut s, 0.5, &src).unwrap();
        integral += 0.25 * (r0 + rate(&op, &s, &w));
    }
    let de = op.total_energy_j(&s) - e_start;
    assert!(de.abs() > 1.0, "nothing happened: {de} J");
    assert!((de - integral).abs() < 1e-8 * de.abs().max(1.0), "{de} J vs {integral} J");
}
