//! The LQI of plate-control run by the simulator, as `twin run` does: a
//! controller file designed for the scenario, named in its `[controller]`,
//! closes the loop on the noisy camera frames (FFC included).

mod common;

use plate_model::{ControllerKind, N_PATCHES, PerPatch, PiParams, Scenario, Setpoint};
use plate_sim::{Recorder, RecorderError, Simulation};

struct Commands(Vec<[i16; N_PATCHES]>);
impl Recorder for Commands {
    fn command(&mut self, _t_s: f64, counts: &[i16; N_PATCHES]) -> Result<(), RecorderError> {
        self.0.push(*counts);
        Ok(())
    }
}

/// A plate16-like rig on a 20 x 20 grid, 0.05 K camera noise, one FFC at 300 s, 900 s.
fn rig_with_an_ffc() -> Scenario {
    let mut s = common::plate16_20x20(900.0);
    s.camera.ffc_interval_s = 0.0;
    s.camera.ffc_times_s = vec![300.0];
    s.camera.ffc_offset_step_std_k = 0.3;
    s
}

/// `[controller]` running the LQI `file` to ambient + `offset_k` from 10 s.
fn lqi_from(file: &plate_control::ControllerFile, allow_other_params: bool, offset_k: f64) -> PiParams {
    PiParams {
        kind: ControllerKind::Lqi,
        file: Some("lqi.toml".into()),
        file_text: Some(file.to_toml().expect("toml")),
        allow_other_params,
        kp_percent_per_k: PerPatch::All(0.0),
        ki_percent_per_k_s: PerPatch::All(0.0),
        limit_percent: 100.0,
        setpoints: vec![Setpoint { t_s: 10.0, value_c: None, offset_k: Some(offset_k), channels: None }],
    }
}

#[test]
fn the_simulator_runs_a_designed_lqi_to_its_setpoint_through_an_ffc() {
    let mut s = rig_with_an_ffc();
    let file = plate_control::design(&s, ControllerKind::Lqi, &plate_control::DesignOptions::default())
        .expect("designs");
    s.controller = Some(lqi_from(&file, false, 8.0));
    let mut sim = Simulation::new(&s, Some(5)).expect("builds");
    let mut rec = Commands(Vec::new());
    let summary = sim.run(&mut rec).expect("runs");
    let target = s.losses.ambient_c + 8.0;
    for (p, y) in summary.final_points_c.iter().enumerate() {
        assert!((y - target).abs() < 0.1, "point {p}: {y} vs {target}");
    }
    // It used the actuators' range (saturating in the rise) and ends well inside it.
    assert!(rec.0.iter().any(|c| c.contains(&4000)), "never at full duty in the rise");
    let last = rec.0.last().expect("commands");
    assert!(last.iter().all(|c| c.abs() < 3000), "{last:?}");
}

/// The simulator hands a filter on pixel blocks every frame's image
/// (`Controller::reads_image`): a block-fed LQI designed for 1 W modules
/// tracks a plate whose modules give 0.8 W, through an FFC. Were the
/// images not handed over, the filter would never take a frame in, the
/// integrators never run (they count only frames the filter used), and
/// the points would stay ~20 % short of the step.
#[test]
fn the_simulator_feeds_a_block_filter_the_camera_image() {
    let mut s = rig_with_an_ffc();
    let opts = plate_control::DesignOptions { filter_block_px: Some(8), ..Default::default() };
    let file = plate_control::design(&s, ControllerKind::Lqi, &opts).expect("designs");
    assert!(file.kalman.blocks.is_some());
    s.patches.gain_w = PerPatch::All(0.8);
    s.controller = Some(lqi_from(&file, true, 5.0));
    let mut sim = Simulation::new(&s, Some(5)).expect("builds");
    let summary = sim.run(&mut Commands(Vec::new())).expect("runs");
    let target = s.losses.ambient_c + 5.0;
    for (p, y) in summary.final_points_c.iter().enumerate() {
        assert!((y - target).abs() < 0.1, "point {p}: {y} vs {target}");
    }
}
