//! Whole runs of the simulator: the physics the event loop must preserve
//! (energy in = energy stored + lost, the plate16 mean), the camera's
//! determinism, faults acting on the plate, and every shipped scenario.

#![allow(clippy::field_reassign_with_default)] // tests tweak defaults one field at a time

use plate_model::frame_flags as flags;
use plate_model::{Fault, FaultKind, InputSpec, Method, N_PATCHES, Scenario};
use plate_sim::Simulation;
use plate_sim::camera::Frame;
use plate_test_kit::{Collect, scenario};
use std::path::Path;

fn plate16_mean_c(t: f64) -> f64 {
    25.0 + 1.6 / (15.0 * 0.01) * (1.0 - (-15.0 * t / (2700.0 * 896.0 * 0.003)).exp())
}

#[test]
fn plate16_mean_follows_the_closed_form_through_the_event_loop() {
    // Coarse grid: the mean does not depend on resolution (patches inject
    // exactly their power on any grid), only on time stepping.
    let mut s = scenario("plate16.toml");
    s.grid.nx = 20;
    s.grid.ny = 20;
    for method in [Method::CrankNicolson, Method::Bdf2, Method::Reduced] {
        s.solver.method = method;
        let mut sim = Simulation::new(&s, None).expect("valid");
        let mut rec = Collect::default();
        sim.run(&mut rec).expect("runs");
        assert_eq!(rec.fields.len(), 3, "{method:?}");
        for (t, f) in &rec.fields {
            let mean = f.iter().sum::<f64>() / f.len() as f64;
            let err = (mean - plate16_mean_c(*t)).abs();
            assert!(err < 1e-3, "{method:?}: mean at {t} s is off by {err} K");
        }
    }
}

#[test]
fn same_seed_same_frames_other_seed_other_noise() {
    let mut s = scenario("plate16.toml");
    s.grid.nx = 16;
    s.grid.ny = 16;
    s.run.duration_s = 5.0;
    s.run.field_times_s.clear();
    let frames = |seed| {
        let mut rec = Collect::default();
        Simulation::new(&s, Some(seed)).expect("valid").run(&mut rec).expect("runs");
        rec.frames
    };
    let (a, b, c) = (frames(3), frames(3), frames(4));
    assert_eq!(a.len(), 44, "8.7 Hz for 5 s, first frame at 0");
    assert!(a.iter().zip(&b).all(|(x, y)| x.pixels == y.pixels && x.time_s == y.time_s));
    assert!(a.iter().zip(&c).any(|(x, y)| x.pixels != y.pixels));
}

#[test]
fn ffc_freezes_frames_flags_them_and_shifts_the_offset() {
    let mut s = Scenario::default();
    s.grid.nx = 10;
    s.grid.ny = 10;
    s.run.duration_s = 12.0;
    s.camera.noise_std_k = 0.0;
    s.camera.ffc_interval_s = 0.0;
    s.camera.ffc_times_s = vec![5.0];
    s.faults.push(Fault {
        kind: FaultKind::CameraFfc,
        channel: -1,
        t_start_s: 5.0,
        t_end_s: 5.5,
        magnitude: 0.2,
    });
    s.camera.ffc_times_s.clear();
    let mut sim = Simulation::new(&s, None).expect("valid");
    let mut rec = Collect::default();
    sim.run(&mut rec).expect("runs");
    let frozen: Vec<&Frame> = rec.frames.iter().filter(|f| f.flags & flags::FFC_IN_PROGRESS != 0).collect();
    let expected = (0..200).map(|k| k as f64 / 8.7).filter(|t| (5.0..5.5).contains(t)).count();
    assert_eq!((frozen.len(), expected), (4, 4), "frames at k/8.7 s within the 0.5 s shutter");
    let before = rec.frames.iter().rev().find(|f| f.time_s < 5.0).expect("frames before");
    assert!(before.flags & flags::FFC_IMMINENT != 0);
    assert!(frozen.iter().all(|f| f.pixels == before.pixels));
    let after = rec.frames.iter().find(|f| f.time_s >= 5.5).expect("frames after");
    assert!(after.flags & flags::FFC_FINISHED != 0);
    // A plate at rest: the image moves by exactly the offset step.
    let px = 30 * 80 + 40;
    assert_eq!(after.pixels[px] as i32 - before.pixels[px] as i32, 20);
    let labels = sim.labels();
    assert_eq!(labels.len(), 1);
    assert_eq!((labels[0].kind, labels[0].magnitude), (FaultKind::CameraFfc, 0.2));
}

/// A scenario shortened below its listed FFC and a fault (paper-step's FFC
/// at 1061 s in a 300-s run) labels neither: they never happen in it.
#[test]
fn labels_hold_only_what_starts_before_the_runs_end() {
    let mut s = Scenario::default();
    s.grid.nx = 10;
    s.grid.ny = 10;
    s.run.duration_s = 12.0;
    s.camera.ffc_interval_s = 0.0;
    s.camera.ffc_times_s = vec![5.0, 1061.0];
    for t_start_s in [2.0, 300.0] {
        s.faults.push(Fault {
            kind: FaultKind::PeltierOpen,
            channel: 3,
            t_start_s,
            t_end_s: t_start_s + 5.0,
            magnitude: f64::NAN,
        });
    }
    let sim = Simulation::new(&s, None).expect("valid");
    let got: Vec<(FaultKind, f64)> = sim.labels().iter().map(|f| (f.kind, f.t_start_s)).collect();
    assert_eq!(got, vec![(FaultKind::PeltierOpen, 2.0), (FaultKind::CameraFfc, 5.0)]);
}

#[test]
fn an_open_module_stops_heating_its_patch_while_commands_stay_as_sent() {
    let mut s = Scenario::default();
    s.grid.nx = 20;
    s.grid.ny = 20;
    s.camera.enabled = false;
    s.run.duration_s = 120.0;
    s.inputs.push(InputSpec::Constant { channels: None, counts: 3000.0, t_start_s: 0.0 });
    let run = |faults: Vec<Fault>| {
        let mut s = s.clone();
        s.faults = faults;
        let mut sim = Simulation::new(&s, None).expect("valid");
        let mut rec = Collect::default();
        let sum = sim.run(&mut rec).expect("runs");
        (sum, rec)
    };
    let (healthy, _) = run(vec![]);
    let open = Fault {
        kind: FaultKind::PeltierOpen,
        channel: 5,
        t_start_s: 30.0,
        t_end_s: f64::INFINITY,
        magnitude: f64::NAN,
    };
    let (faulty, rec) = run(vec![open]);
    assert!(rec.commands.iter().all(|(_, c)| c[5] == 3000), "the board still reports the command");
    let drop: Vec<f64> =
        (0..N_PATCHES).map(|p| healthy.final_points_c[p] - faulty.final_points_c[p]).collect();
    assert!(drop[5] > 1.0, "patch 5 cools by {} K", drop[5]);
    for p in (0..N_PATCHES).filter(|&p| p != 5) {
        assert!(drop[5] > 1.3 * drop[p], "point 5 drops most: {drop:?}");
    }
}

#[test]
fn paper_step_reaches_thirteen_kelvin_above_ambient_under_the_papers_pi() {
    let mut s = scenario("paper-step.toml");
    s.grid.nx = 20;
    s.grid.ny = 20;
    s.run.duration_s = 900.0;
    let mut sim = Simulation::new(&s, None).expect("valid");
    let sum = sim.run(&mut plate_sim::NullRecorder).expect("runs");
    for (p, t) in sum.final_points_c.iter().enumerate() {
        assert!((t - 38.0).abs() < 0.3, "point {p} at {t} deg C, setpoint 38");
    }
}

#[test]
fn every_shipped_scenario_runs_shortened_on_a_coarse_grid() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
    for e in std::fs::read_dir(&dir).expect("scenarios/") {
        let path = e.expect("entry").path();
        if path.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        let mut s =
            plate_io::load_scenario(&path, &["grid.nx=12".into(), "grid.ny=12".into()]).expect("loads");
        s.run.duration_s = s.run.duration_s.min(120.0);
        s.run.field_times_s.retain(|&t| t <= s.run.duration_s);
        let sum = Simulation::new(&s, None)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
            .run(&mut plate_sim::NullRecorder)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(sum.final_points_c.iter().all(|t| t.is_finite()), "{}", path.display());
    }
}

fn one_channel(counts: f64) -> InputSpec {
    InputSpec::Constant { channels: Some(vec![5]), counts, t_start_s: 0.0 }
}

fn final_point5(mut s: Scenario) -> f64 {
    s.grid.nx = 16;
    s.grid.ny = 16;
    s.camera.enabled = false;
    s.run.duration_s = 200.0;
    Simulation::new(&s, None).expect("valid").run(&mut plate_sim::NullRecorder).expect("runs").final_points_c
        [5]
}

#[test]
fn thermoelectric_modules_heat_better_than_they_cool() {
    // Joule heat adds to the plate side either way: +4000 gives S I T + I^2 R/2,
    // -4000 gives -(S I T - I^2 R/2).
    let mut s = Scenario::default();
    s.patches.actuator = plate_model::ActuatorModel::Peltier(plate_model::PeltierParams::default());
    let mut heat = s.clone();
    heat.inputs.push(one_channel(4000.0));
    let mut cool = s.clone();
    cool.inputs.push(one_channel(-4000.0));
    let (rise, fall) = (final_point5(heat) - 25.0, 25.0 - final_point5(cool));
    assert!(rise > 0.5 && fall > 0.3, "rise {rise} K, fall {fall} K");
    // 1.79 W vs 1.19 W of pumped heat at 25 deg C: the ratio is about 1.5.
    assert!((rise / fall - 1.79 / 1.19).abs() < 0.25, "rise/fall = {}", rise / fall);
}

#[test]
fn a_lumped_sink_warms_with_joule_heat_whichever_way_the_modules_pump() {
    let mut s = Scenario::default();
    s.sink = plate_model::Sink::Lumped {
        capacity_j_per_k: 200.0,
        conductance_to_ambient_w_per_k: 0.5,
        initial_c: None,
    };
    // A module's electrical power is several times what it pumps (COP ~ 0.3).
    s.patches.joule_w_at_full_duty = plate_model::PerPatch::All(3.0);
    s.grid.nx = 12;
    s.grid.ny = 12;
    s.camera.enabled = false;
    s.run.duration_s = 300.0;
    s.run.field_times_s = vec![300.0];
    for counts in [4000.0, -4000.0] {
        let mut s = s.clone();
        s.inputs.push(InputSpec::Constant { channels: None, counts, t_start_s: 0.0 });
        let mut sim = Simulation::new(&s, None).expect("valid");
        sim.run(&mut plate_sim::NullRecorder).expect("runs");
        let sink_c = sim.sink_temperature_c();
        assert!(sink_c > 25.5, "pumping {counts}: sink at {sink_c}");
    }
}
