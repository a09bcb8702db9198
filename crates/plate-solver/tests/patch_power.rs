//! Every patch injects exactly its power, on any grid.
// Tests may unwrap: a failure is a test failure with its message.
#![allow(clippy::unwrap_used)]
mod common;

use common::*;
use plate_model::{Grid, RigParams};
use plate_solver::{N_INPUTS, Operator};

/// Physics: B's patch columns distribute P_p by area(cell ∩ patch) / A_p, so
/// the heat entering the plate is exactly P_p whatever the grid, including
/// odd grids where the patch edges cut cells (7x13, 13x7, 31x29), and a
/// patch that hangs over the plate's edge (A_p is its on-plate area).
#[test]
fn a_patch_injects_exactly_its_power_on_odd_grids() {
    let mut rig = RigParams::default();
    for (nx, ny) in [(7, 13), (13, 7), (31, 29), (1, 1), (80, 80)] {
        let op = operator(&rig, nx, ny);
        for p in 0..16 {
            let mut w = [0.0; N_INPUTS];
            w[p] = 0.731;
            let mut src = vec![0.0; op.n_states()];
            op.source_into(&w, &mut src).unwrap();
            let total: f64 = src.iter().sum();
            assert!((total - 0.731).abs() < 1e-14, "{nx}x{ny} patch {p}: {total} W");
            // And it lands only under the patch.
            let cells = op.patch_cells(p).unwrap();
            let outside: f64 = src
                .iter()
                .enumerate()
                .filter(|(i, _)| !cells.iter().any(|c| c.0 == *i))
                .map(|(_, v)| v.abs())
                .sum();
            assert_eq!(outside, 0.0);
        }
    }
    // A patch half off the plate still injects exactly its power.
    let mut centres = plate_model::rig::default_patch_centres(&rig.plate).to_vec();
    centres[0] = [0.0, 0.003];
    rig.patches.centres_m = Some(centres);
    let op = Operator::new(&rig, &Grid::new(&rig.plate, 7, 13)).unwrap();
    let mut w = [0.0; N_INPUTS];
    w[0] = 2.0;
    let mut src = vec![0.0; op.n_states()];
    op.source_into(&w, &mut src).unwrap();
    assert!((src.iter().sum::<f64>() - 2.0).abs() < 1e-14);
}
