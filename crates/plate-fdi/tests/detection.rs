//! End to end on simulated rigs: the shipped fault scenario (every label
//! kind, PI control at ambient + 8 K, noise, FFC every 180 s) is run by
//! the simulator on a 32 x 32 grid, and a detector on a 24 x 24 shadow
//! model watches its frames and commands. Checks the numbers on
//! this one dataset (the 20-dataset study with calibrated parameters is
//! in validation/shadow/).

use plate_fdi::score::score;
use plate_fdi::{Alarm, AlarmEvent, Detector, DetectorConfig, ShadowModel};
use plate_model::{FaultKind, N_PATCHES, Scenario};
use plate_sim::camera::Frame;
use plate_sim::{Recorder, RecorderError, Simulation};
use std::path::Path;

struct Feed {
    det: Detector,
    pixels: [(usize, usize); N_PATCHES],
    width: usize,
    alarms: Vec<Alarm>,
}

impl Recorder for Feed {
    fn frame(&mut self, f: &Frame) -> Result<(), RecorderError> {
        let pts = std::array::from_fn(|p| f.pixel_c(self.width, self.pixels[p].0, self.pixels[p].1));
        self.alarms.extend(self.det.frame(f.time_s, &pts, f.flags));
        Ok(())
    }
    fn command(&mut self, t_s: f64, counts: &[i16; N_PATCHES]) -> Result<(), RecorderError> {
        self.det.command(t_s, counts);
        Ok(())
    }
}

fn faults_scenario() -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/faults.toml");
    plate_io::load_scenario(&path, &[]).expect("shipped scenario loads")
}

fn watch(sc: &Scenario) -> (Vec<Alarm>, Vec<plate_model::Fault>) {
    let mut sim = Simulation::new(sc, None).expect("valid scenario");
    let mapping = sc.camera.mapping();
    let shadow = ShadowModel::new(&sc.rig(), &mapping, 24, 24).expect("shadow model");
    let pixels = shadow.point_pixels();
    let mut feed = Feed {
        det: Detector::new(shadow, DetectorConfig::default()),
        pixels,
        width: mapping.width as usize,
        alarms: vec![],
    };
    sim.run(&mut feed).expect("runs");
    (feed.alarms, sim.labels())
}

#[test]
fn every_fault_kind_is_detected_and_isolated_without_false_alarms() {
    let sc = faults_scenario();
    let (alarms, labels) = watch(&sc);
    let report = score(&alarms, &labels, sc.run.duration_s, 30.0);
    let s = &report.summary;
    let table: Vec<String> = report
        .faults
        .iter()
        .map(|f| format!("{:?} ch {} delay {:?} isolated {}", f.kind, f.channel, f.delay_s, f.isolated))
        .collect();
    assert_eq!(s.faults, 8, "{table:#?}");
    assert_eq!(s.detected, s.faults, "every fault detected: {table:#?}");
    assert!(s.isolated_fraction.unwrap_or(0.0) >= 0.9, "isolated >= 90 %: {table:#?}");
    assert!(s.median_delay_s.unwrap_or(f64::INFINITY) < 20.0, "median delay < 20 s: {s:?}");
    assert!(s.max_delay_s.unwrap_or(f64::INFINITY) < 60.0, "worst delay < 60 s: {s:?}");
    assert_eq!(s.false_alarms, 0, "no false alarm (FFC every 180 s included): {:?}", s.false_alarm_times);
    // Each raise is eventually cleared after its fault ends.
    for f in report.faults.iter().filter(|f| f.kind != FaultKind::CameraFfc) {
        assert!(f.cleared_at.is_some(), "{:?} ch {} never cleared: {alarms:#?}", f.kind, f.channel);
    }
}

#[test]
fn a_fault_free_hour_with_ffc_raises_nothing() {
    let mut sc = faults_scenario();
    sc.faults.clear();
    sc.run.duration_s = 3600.0;
    sc.run.seed = 77;
    let (alarms, _) = watch(&sc);
    let raises: Vec<&Alarm> = alarms.iter().filter(|a| a.event == AlarmEvent::Raise).collect();
    assert!(raises.is_empty(), "{raises:#?}");
}
