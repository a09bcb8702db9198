//! The plate16 validation problem (100 x 100 x 3 mm aluminium, h = 15
//! W/(m^2 K), insulated edges, no sink conductance, T_amb = T_init = 25
//! deg C, patches 0-7 at +0.5 W and 8-15 at -0.3 W, 600 s).
// Tests may unwrap: a failure is a test failure with its message.
#![allow(clippy::unwrap_used)]
mod common;

use common::*;
use plate_solver::{Method, Operator, make_stepper};

fn run(op: &Operator, method: Method, dt: f64, t_end: f64, mut at: impl FnMut(f64, &[f64])) {
    let mut stepper = make_stepper(op, method).unwrap();
    let mut src = vec![0.0; op.n_states()];
    op.source_into(&plate16_inputs(), &mut src).unwrap();
    let mut state = op.initial_state();
    let steps = (t_end / dt).round() as usize;
    for k in 1..=steps {
        stepper.step(&mut state, dt, &src).unwrap();
        at(k as f64 * dt, &state);
    }
}

fn mean(s: &[f64]) -> f64 {
    s.iter().sum::<f64>() / s.len() as f64
}

/// Physics: with uniform h, insulated edges and no sink path the plate mean
/// obeys rho c d A dTbar/dt = sum P - h A (Tbar - 25) exactly (every
/// conduction flux cancels in the sum), so it follows the closed form
/// 25 + 1.6/(15 * 0.01) (1 - exp(-15 t / (rho c d))). Checked within 1 mK
/// every 60 s for Crank-Nicolson and BDF2 at dt = 0.1 s on 80x80, and for
/// backward Euler (first order: dt = 0.02 s) and explicit Euler on 20x20.
#[test]
fn plate16_mean_follows_closed_form() {
    let rig = plate16_rig();
    let op80 = operator(&rig, 80, 80);
    let op20 = operator(&rig, 20, 20);
    for (op, method, dt) in [
        (&op80, Method::CrankNicolson, 0.1),
        (&op80, Method::Bdf2, 0.1),
        (&op20, Method::BackwardEuler, 0.02),
        (&op20, Method::ExplicitEuler, 0.5),
    ] {
        let mut worst = 0.0f64;
        let mut checks = 0;
        run(op, method, dt, 600.0, |t, s| {
            let k = (t / 60.0).round();
            if (t - 60.0 * k).abs() < 1e-9 && k > 0.0 {
                worst = worst.max((mean(s) - plate16_mean(t)).abs());
                checks += 1;
            }
        });
        assert_eq!(checks, 10);
        assert!(worst < 1e-3, "{method:?}: mean off the closed form by {worst} K");
    }
}

/// The two independent references agree: validation/plate16/reference.json
/// (Python, 800 modes per axis) and the Rust series in tests/common (400
/// modes), within 1e-5 K at the patch centres. A guard against an error in
/// either before they are used to judge the solver.
#[test]
fn the_two_fourier_references_agree() {
    let rig = plate16_rig();
    let (times, json) = plate16_reference_centres();
    assert_eq!(times, [60.0, 300.0, 600.0]);
    let ours = plate16_fourier(&rig.patches.centres(&rig.plate), &times, 400);
    for (ti, row) in json.iter().enumerate() {
        for p in 0..16 {
            assert!(
                (ours[p][ti] - row[p]).abs() < 1e-5,
                "t {} patch {p}: {} vs {}",
                times[ti],
                ours[p][ti],
                row[p]
            );
        }
    }
}

/// Physics: the finite-volume solution at the 16 patch centres (bilinear
/// interpolation of cell values) matches the Fourier-series reference of
/// validation/plate16/reference.json within 0.02 K at t = 60, 300 and
/// 600 s on 80x80 with Crank-Nicolson and BDF2 at dt = 0.1 s; and the cell
/// values match the reference cell averages (reference_field_80x80.csv)
/// within 0.02 K everywhere, patch edges included. Both the spatial
/// discretization (O(dx^2)) and the time stepping enter the difference.
#[test]
fn plate16_patch_centres_and_field_match_the_reference() {
    let rig = plate16_rig();
    let op = operator(&rig, 80, 80);
    let centres = rig.patches.centres(&rig.plate);
    let (times, reference) = plate16_reference_centres();
    let field = plate16_reference_field();
    for method in [Method::CrankNicolson, Method::Bdf2] {
        let (mut worst, mut worst_field) = (0.0f64, 0.0f64);
        let mut checked = 0;
        run(&op, method, 0.1, 600.0, |t, s| {
            if let Some(ti) = times.iter().position(|&x| (x - t).abs() < 1e-9) {
                for (p, c) in centres.iter().enumerate() {
                    let v = op.grid().interpolate(&s[..op.n_cells()], c[0], c[1]);
                    worst = worst.max((v - reference[ti][p]).abs());
                }
                for &(tf, cell, v) in &field {
                    if (tf - t).abs() < 1e-9 {
                        worst_field = worst_field.max((s[cell] - v).abs());
                        checked += 1;
                    }
                }
            }
        });
        assert_eq!(checked, 3 * 6400);
        assert!(worst < 0.02, "{method:?}: patch centres off the Fourier reference by {worst} K");
        assert!(worst_field < 0.02, "{method:?}: cells off the reference cell averages by {worst_field} K");
        eprintln!(
            "plate16 80x80 {method:?} dt 0.1: max error at patch centres {worst:.2e} K, over all cells {worst_field:.2e} K"
        );
    }
}
