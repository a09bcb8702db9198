//! Lazy frames (`Simulation::set_lazy_frames`, what `plate_twin.Twin`
//! uses): the points each frame, the commands a controller makes of them
//! and, when asked for, the whole images are those of a run that
//! synthesizes every frame, bit for bit, through a flat-field correction
//! and a camera bias fault; reading the images or not changes nothing.

#![allow(clippy::unwrap_used)]

use plate_model::N_PATCHES;
use plate_sim::Simulation;
use plate_test_kit::{Collect, PI_AT_8K, fault_toml, small_plate_toml};

fn scenario(method: &str) -> plate_model::Scenario {
    let dir = std::env::temp_dir().join(format!("plate-sim-lazy-{}-{method}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("s.toml");
    let faults = fault_toml("camera_ffc", -1, 20.0, 20.5) + &fault_toml("camera_bias", -1, 30.0, 40.0);
    let faults = faults.replace("t_end_s = 40.0\n", "t_end_s = 40.0\nmagnitude = 0.3\n");
    std::fs::write(&path, small_plate_toml("lazy", 12, 60.0, &format!("{PI_AT_8K}{faults}"))).unwrap();
    let set = [format!("solver.method={method}")];
    let s = plate_io::load_scenario(&path, &set).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    s
}

/// A lazy run advanced frame by frame: (points, image if `images`) per frame, and its commands.
#[allow(clippy::type_complexity)]
fn lazy_run(
    s: &plate_model::Scenario,
    images: bool,
) -> (Vec<([f64; N_PATCHES], Option<Vec<u16>>)>, Vec<(f64, [i16; N_PATCHES])>) {
    let mut sim = Simulation::new(s, None).unwrap();
    sim.set_lazy_frames();
    let mut rec = Collect::default();
    let mut out = Vec::new();
    while let Some(t) = sim.next_frame_time_s().filter(|&t| t <= s.run.duration_s + 1e-6) {
        let before = rec.frames.len();
        sim.advance_to(t, &mut rec).unwrap();
        if rec.frames.len() > before {
            assert!(rec.frames.last().unwrap().pixels.is_empty(), "a lazy frame carries no image");
            let img = if images { sim.last_frame_pixels() } else { None };
            out.push((sim.last_frame_points_c().unwrap(), img));
        }
        if sim.time_s() >= s.run.duration_s {
            break;
        }
    }
    (out, rec.commands)
}

fn check(method: &str) {
    let s = scenario(method);
    let mut eager = Collect::default();
    Simulation::new(&s, None).unwrap().run(&mut eager).unwrap();
    let (with_images, cmds_a) = lazy_run(&s, true);
    let (without, cmds_b) = lazy_run(&s, false);
    assert_eq!(with_images.len(), eager.frames.len(), "{method}: frame counts");
    assert!(eager.frames.iter().any(|f| f.flags & plate_model::frame_flags::FFC_IN_PROGRESS != 0));
    let width = s.camera.width as usize;
    let rig = s.rig();
    let px = s.camera.mapping().point_pixels(&rig.plate, &rig.patches.centres(&rig.plate));
    for (k, (f, (pts, img))) in eager.frames.iter().zip(&with_images).enumerate() {
        let want: [f64; N_PATCHES] = std::array::from_fn(|p| f.pixel_c(width, px[p].0, px[p].1));
        assert_eq!(pts.map(f64::to_bits), want.map(f64::to_bits), "{method}: frame {k}'s points");
        assert!(
            img.as_deref() == Some(&f.pixels[..]),
            "{method}: frame {k}'s image differs from the eager run's"
        );
        assert_eq!(
            without[k].0.map(f64::to_bits),
            pts.map(f64::to_bits),
            "{method}: frame {k}: reading images changed the points"
        );
    }
    assert_eq!(cmds_a, eager.commands, "{method}: the controller's commands");
    assert_eq!(cmds_b, eager.commands, "{method}: the controller's commands without images");
}

#[test]
fn lazy_frames_are_the_eager_runs_frames_under_the_reduced_model() {
    check("reduced");
}

#[test]
fn lazy_frames_are_the_eager_runs_frames_under_crank_nicolson() {
    check("crank_nicolson");
}
