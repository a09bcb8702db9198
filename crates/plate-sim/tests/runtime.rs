//! Changes made while a run is under way, as a live link makes them:
//! external host commands and faults injected at run time.

#![allow(clippy::field_reassign_with_default)] // tests tweak defaults one field at a time

use plate_model::{Fault, FaultKind, InputSpec, Method, N_PATCHES, Scenario};
use plate_sim::camera::Frame;
use plate_sim::{SimError, Simulation};
use plate_test_kit::Collect;

/// A small plate heated by every module, without camera.
fn heated(counts: f64) -> Scenario {
    let mut s = Scenario::default();
    s.grid.nx = 16;
    s.grid.ny = 16;
    s.camera.enabled = false;
    s.run.duration_s = 120.0;
    s.inputs.push(InputSpec::Constant { channels: None, counts, t_start_s: 0.0 });
    s
}

fn open_module(channel: i32, t_start_s: f64) -> Fault {
    Fault { kind: FaultKind::PeltierOpen, channel, t_start_s, t_end_s: f64::INFINITY, magnitude: f64::NAN }
}

#[test]
fn an_injected_open_module_acts_exactly_as_the_same_fault_scheduled() {
    let mut scheduled = heated(3000.0);
    scheduled.faults.push(open_module(5, 30.0));
    let mut sim = Simulation::new(&scheduled, None).expect("valid");
    let want = sim.run(&mut Collect::default()).expect("runs");

    let mut sim = Simulation::new(&heated(3000.0), None).expect("valid");
    let mut rec = Collect::default();
    sim.advance_to(30.0, &mut rec).expect("runs");
    sim.inject_fault(open_module(5, 30.0)).expect("a fault starting now is taken");
    let got = sim.run(&mut rec).expect("runs");
    for p in 0..N_PATCHES {
        let d = (got.final_points_c[p] - want.final_points_c[p]).abs();
        assert!(d < 1e-9, "point {p}: injected and scheduled differ by {d} K");
    }
    // And it did something: point 5 cools most.
    let healthy = Simulation::new(&heated(3000.0), None).expect("valid").run(&mut Collect::default());
    let healthy = healthy.expect("runs").final_points_c;
    let drop: Vec<f64> = (0..N_PATCHES).map(|p| healthy[p] - got.final_points_c[p]).collect();
    assert!(drop[5] > 0.5, "point 5 cools by {} K once its module is open", drop[5]);
    assert!((0..N_PATCHES).filter(|&p| p != 5).all(|p| drop[5] > 1.3 * drop[p]), "{drop:?}");
    let labels: Vec<_> = sim.labels().iter().map(|l| (l.kind, l.channel, l.t_start_s, l.t_end_s)).collect();
    assert_eq!(labels, vec![(FaultKind::PeltierOpen, 5, 30.0, f64::INFINITY)]);
    assert!(rec.commands.iter().all(|(_, c)| c[5] == 3000), "the host commands stay as sent");
}

#[test]
fn external_commands_replace_the_inputs_and_are_recorded_when_they_change() {
    let mut s = heated(1000.0);
    s.camera.enabled = true;
    s.run.duration_s = 8.0;
    let mut sim = Simulation::new(&s, None).expect("valid");
    let mut rec = Collect::default();
    let x = [0; N_PATCHES];
    let y = [2000; N_PATCHES];
    let mut z = [0; N_PATCHES];
    z[3] = -1500;
    sim.set_external_commands(Some(x));
    sim.advance_to(2.0, &mut rec).expect("runs");
    let at_rest = sim.points_c();
    sim.set_external_commands(Some(y));
    // 3.3 s is between frames (k / 8.7 s): the change must still land there.
    sim.advance_to(3.3, &mut rec).expect("runs");
    let warmed = sim.points_c();
    sim.set_external_commands(Some(z));
    sim.advance_to(5.0, &mut rec).expect("runs");
    sim.set_external_commands(None);
    sim.run(&mut rec).expect("runs");
    let times: Vec<f64> = rec.commands.iter().map(|c| c.0).collect();
    assert_eq!(times, vec![0.0, 2.0, 3.3, 5.0]);
    let rows: Vec<[i16; N_PATCHES]> = rec.commands.iter().map(|c| c.1).collect();
    assert_eq!(rows, vec![x, y, z, [1000; N_PATCHES]], "the scenario's input returns at 5 s");
    assert!(
        (0..N_PATCHES).all(|p| warmed[p] > at_rest[p] + 0.01),
        "heating commands warm every point: {at_rest:?} -> {warmed:?}"
    );
}

#[test]
fn faults_act_downstream_of_external_commands() {
    let mut sim = Simulation::new(&heated(0.0), None).expect("valid");
    let mut rec = Collect::default();
    sim.set_external_commands(Some([3000; N_PATCHES]));
    sim.inject_fault(open_module(2, 0.0)).expect("valid");
    sim.run(&mut rec).expect("runs");
    let p = sim.points_c();
    let coolest = (0..N_PATCHES).min_by(|&a, &b| p[a].total_cmp(&p[b]));
    assert_eq!(coolest, Some(2), "the open module's point stays coolest: {p:?}");
    assert!(p[1] - p[2] > 0.3, "by a clear margin: {p:?}");
    assert_eq!(rec.commands, vec![(0.0, [3000; N_PATCHES])]);
}

#[test]
fn a_fault_in_the_past_an_invalid_one_and_a_reduced_disturbance_are_refused() {
    let mut s = heated(1000.0);
    s.solver.method = Method::Reduced;
    let mut sim = Simulation::new(&s, None).expect("valid");
    sim.advance_to(10.0, &mut Collect::default()).expect("runs");
    let past = sim.inject_fault(open_module(1, 5.0));
    assert!(matches!(past, Err(SimError::FaultInPast { now_s, .. }) if now_s == 10.0), "{past:?}");
    let bad = sim.inject_fault(open_module(16, 10.0));
    match bad {
        Err(SimError::Invalid(e)) => assert_eq!(e[0].key, "fault.channel"),
        other => panic!("channel 16 must be refused, got {other:?}"),
    }
    let dist =
        Fault { kind: FaultKind::Disturbance, channel: -1, t_start_s: 10.0, t_end_s: 20.0, magnitude: 5.0 };
    assert!(matches!(sim.inject_fault(dist), Err(SimError::NotLinear(_))));
    assert!(sim.labels().is_empty(), "refused faults leave no label");
    // Rounding below 1 ns is clamped to now.
    sim.inject_fault(open_module(1, 10.0 - 1e-12)).expect("clamped to now");
    assert_eq!(sim.labels()[0].t_start_s, 10.0);
}

#[test]
fn an_injected_disturbance_cools_the_plate_under_the_full_integrator() {
    let mut sim = Simulation::new(&heated(2000.0), None).expect("valid");
    let base = Simulation::new(&heated(2000.0), None).expect("valid").run(&mut Collect::default());
    sim.advance_to(20.0, &mut Collect::default()).expect("runs");
    let dist =
        Fault { kind: FaultKind::Disturbance, channel: -1, t_start_s: 20.0, t_end_s: 90.0, magnitude: 50.0 };
    sim.inject_fault(dist).expect("full integrator takes it");
    let got = sim.run(&mut Collect::default()).expect("runs");
    let drop = base.expect("runs").final_points_c[0] - got.final_points_c[0];
    assert!(drop > 0.5, "an extra 50 W/(m^2 K) loss cools point 0 by {drop} K");
}

#[test]
fn injected_camera_faults_reach_the_frames() {
    let mut s = Scenario::default();
    s.grid.nx = 10;
    s.grid.ny = 10;
    s.run.duration_s = 6.0;
    s.camera.noise_std_k = 0.0;
    s.camera.ffc_interval_s = 0.0;
    let mut sim = Simulation::new(&s, None).expect("valid");
    let mut rec = Collect::default();
    sim.advance_to(1.0, &mut rec).expect("runs");
    let bias =
        Fault { kind: FaultKind::CameraBias, channel: -1, t_start_s: 1.0, t_end_s: 2.0, magnitude: 0.5 };
    sim.inject_fault(bias).expect("valid");
    sim.advance_to(3.0, &mut rec).expect("runs");
    let dropout = Fault {
        kind: FaultKind::CameraDropout,
        channel: -1,
        t_start_s: 3.0,
        t_end_s: 4.0,
        magnitude: f64::NAN,
    };
    sim.inject_fault(dropout).expect("valid");
    sim.advance_to(4.5, &mut rec).expect("runs");
    let ffc = Fault { kind: FaultKind::CameraFfc, channel: -1, t_start_s: 4.5, t_end_s: 4.9, magnitude: 0.3 };
    sim.inject_fault(ffc).expect("valid");
    sim.run(&mut rec).expect("runs");
    // A plate at rest: every pixel reads the same until a fault moves it.
    let px = 30 * 80 + 40;
    let level = |f: &Frame| f.pixels[px] as i32 - rec.frames[0].pixels[px] as i32;
    for f in &rec.frames {
        let want = match f.time_s {
            t if (1.0..2.0).contains(&t) => 50,
            t if (3.0..4.0).contains(&t) => panic!("frame at {t} s during the dropout"),
            t if t >= 4.9 => 30,
            _ => 0,
        };
        assert_eq!(level(f), want, "frame at {} s", f.time_s);
    }
    let ids: Vec<u32> = rec.frames.iter().map(|f| f.frame_id).collect();
    assert!(ids.windows(2).any(|w| w[1] - w[0] > 8), "the dropout leaves a gap in frame ids: {ids:?}");
    let kinds: Vec<FaultKind> = sim.labels().iter().map(|l| l.kind).collect();
    assert_eq!(kinds, vec![FaultKind::CameraBias, FaultKind::CameraDropout, FaultKind::CameraFfc]);
}
