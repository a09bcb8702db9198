//! What the detector's end-to-end tests share: a simulated rig watched by a
//! detector, as `twin live` would watch it.

use plate_fdi::{Alarm, Detector, DetectorConfig, ShadowModel};
use plate_model::{Fault, N_PATCHES, Scenario};
use plate_sim::camera::Frame;
use plate_sim::{Recorder, RecorderError, Simulation};

/// Hands each frame's point pixels and each command change to a detector.
struct Feed {
    det: Detector,
    pixels: [(usize, usize); N_PATCHES],
    width: usize,
    follow_air: bool,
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
    fn ambient(&mut self, t_s: f64, temp_c: f64) -> Result<(), RecorderError> {
        if self.follow_air {
            self.det.air(t_s, temp_c);
        }
        Ok(())
    }
}

/// Runs `sc` with a default detector on an `n x n` shadow model of the
/// scenario's own rig watching it; returns its alarms and the run's labels.
/// The detector keeps the rig's constant ambient (no air sensor).
pub fn watch(sc: &Scenario, n: usize) -> (Vec<Alarm>, Vec<Fault>) {
    watch_air(sc, n, false)
}

/// As [`watch`]; with `follow_air` the detector is also handed the run's
/// air samples (`/ambient`), as a replay of its recording does.
pub fn watch_air(sc: &Scenario, n: usize, follow_air: bool) -> (Vec<Alarm>, Vec<Fault>) {
    let mut sim = Simulation::new(sc, None).expect("valid scenario");
    let mapping = sc.camera.mapping();
    let shadow = ShadowModel::new(&sc.rig(), &mapping, n, n).expect("shadow model");
    let pixels = shadow.point_pixels();
    let mut feed = Feed {
        det: Detector::new(shadow, DetectorConfig::default()),
        pixels,
        width: mapping.width as usize,
        follow_air,
        alarms: vec![],
    };
    sim.run(&mut feed).expect("runs");
    (feed.alarms, sim.labels())
}
