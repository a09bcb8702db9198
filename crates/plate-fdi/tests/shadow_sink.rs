//! The shadow model carries a warming heat sink: on a rig whose sink is
//! one lumped node (capacity, conductance to ambient, the modules' Joule
//! heat into it), the shadow model driven by the run's commands follows the
//! camera's points on a truth twice as fine; the same model with the sink
//! held at ambient (what a constant-sink twin would predict) does not.

use plate_fdi::ShadowModel;
use plate_model::{N_PATCHES, Scenario, Sink};
use plate_sim::Simulation;
use plate_test_kit::{Collect, PI_AT_8K, small_plate_toml};

const TRUTH_N: usize = 48;
const SHADOW_N: usize = 24;

fn warming_sink_rig() -> Scenario {
    let extra = format!(
        "{PI_AT_8K}[sink]\nkind = \"lumped\"\ncapacity_j_per_k = 300.0\nconductance_to_ambient_w_per_k = 3.0\n\
         [patches]\nsink_conductance_w_per_m2_k = 200.0\njoule_w_at_full_duty = 0.8\n"
    );
    let text = small_plate_toml("warming-sink", TRUTH_N, 900.0, &extra);
    // Noise-free frames: the comparison is of the models, not of the noise.
    let overrides = ["camera.noise_std_k=0.0".to_string()];
    plate_io::load_scenario_text(std::path::Path::new("warming-sink.toml"), &text, &overrides)
        .expect("valid scenario")
}

/// Largest |points - shadow| over the run, K.
fn worst_error_k(shadow: &ShadowModel, run: &Collect, width: usize) -> f64 {
    let pixels = shadow.point_pixels();
    let mut z = shadow.uniform_state(shadow.ambient_c());
    let (mut t_s, mut next_cmd, mut w) = (0.0, 0, shadow.inputs(&[0; N_PATCHES]));
    let mut worst: f64 = 0.0;
    for f in &run.frames {
        while let Some(&(tc, counts)) = run.commands.get(next_cmd).filter(|(tc, _)| *tc <= f.time_s) {
            shadow.step(&mut z, tc - t_s, &w);
            (t_s, w) = (tc, shadow.inputs(&counts));
            next_cmd += 1;
        }
        shadow.step(&mut z, f.time_s - t_s, &w);
        t_s = f.time_s;
        let y = shadow.outputs_c(&z);
        for (p, &(c, r)) in pixels.iter().enumerate() {
            worst = worst.max((f.pixel_c(width, c, r) - y[p]).abs());
        }
    }
    worst
}

#[test]
fn the_shadow_model_follows_a_warming_sink_and_a_constant_sink_model_does_not() {
    let sc = warming_sink_rig();
    let mut run = Collect::default();
    Simulation::new(&sc, None).expect("simulation").run(&mut run).expect("runs");
    let rig = sc.rig();
    assert!(matches!(rig.sink, Sink::Lumped { .. }));
    let mapping = sc.camera.mapping();
    let width = mapping.width as usize;

    let lumped = ShadowModel::new(&rig, &mapping, SHADOW_N, SHADOW_N).expect("shadow model");
    let mut constant_rig = rig.clone();
    constant_rig.sink = Sink::Constant { temperature_c: rig.losses.ambient_c };
    let constant = ShadowModel::new(&constant_rig, &mapping, SHADOW_N, SHADOW_N).expect("shadow model");

    let (with_sink, without) = (worst_error_k(&lumped, &run, width), worst_error_k(&constant, &run, width));
    eprintln!(
        "worst |points - shadow|: {with_sink:.3} K with the lumped sink, {without:.3} K with a constant one"
    );
    // Measured: 0.013 K and 0.348 K. 0.05 K: the camera's 0.01 K
    // quantization plus the 24 x 24 model's discretization error against
    // the 48 x 48 truth, with margin; a constant sink is 7x that.
    assert!(with_sink < 0.05, "the shadow with the lumped sink is {with_sink:.3} K off");
    assert!(
        without > 0.2,
        "a constant sink should be far off on this rig ({without:.3} K): the test shows nothing"
    );
}
