//! The calibration tests' fixtures: the truths, the PRBS recordings of
//! them (as `twin run` writes them), the draws of a random rig and the
//! validation window's score against the true parameters'.

use std::path::Path;

use plate_calib::calibrate::{CalibrationReport, Evaluation};
use plate_io::recording::rfc3339_utc;
use plate_io::{RecordingMeta, RecordingWriter};
use plate_model::{Fault, FaultKind, N_PATCHES, PerPatch, RigParams, Scenario};
use plate_sim::camera::Frame;
use plate_sim::{Recorder, RecorderError, Simulation};

/// Streams a run into a recording, as `twin run` does.
struct H5 {
    w: RecordingWriter,
    ambient_c: Option<f64>,
}

impl Recorder for H5 {
    fn frame(&mut self, f: &Frame) -> Result<(), RecorderError> {
        if let Some(a) = self.ambient_c
            && f.frame_id.is_multiple_of(87)
        {
            self.w.push_ambient(f.time_s, a)?;
        }
        Ok(self.w.push_frame(f.time_s, f.frame_id, f.flags, &f.pixels)?)
    }
    fn command(&mut self, t_s: f64, counts: &[i16; N_PATCHES]) -> Result<(), RecorderError> {
        Ok(self.w.push_command(t_s, counts)?)
    }
}

/// The metadata of a run of `s`, with the camera's noise.
fn meta(s: &Scenario) -> RecordingMeta {
    let created = rfc3339_utc(std::time::SystemTime::now());
    let mut meta = plate_test_kit::rig_meta(s, "plate-calib test", &created);
    meta.camera.noise_std_k = Some(s.camera.noise_std_k);
    meta
}

/// Runs `s` into a recording at `path`; with `ambient_c`, also writes `/ambient`.
pub fn record(s: &Scenario, path: &Path, ambient_c: Option<f64>) {
    let mut sim = Simulation::new(s, None).unwrap();
    let w = RecordingWriter::create(path, &meta(s)).unwrap();
    let mut rec = H5 { w, ambient_c };
    sim.run(&mut rec).unwrap();
    rec.w.finish().unwrap();
}

/// True parameters away from the defaults: k 152, h 13.5, gains 0.5..1.5 W,
/// g_p 100..400 W/(m^2 K), each patch its own.
pub fn truth() -> RigParams {
    let mut rig = RigParams::default();
    rig.material.conductivity_w_per_m_k = 152.0;
    rig.losses.loss_w_per_m2_k = 13.5;
    rig.patches.gain_w = PerPatch::Each((0..N_PATCHES).map(|p| 0.5 + ((p * 7) % 16) as f64 / 15.0).collect());
    rig.patches.sink_conductance_w_per_m2_k =
        PerPatch::Each((0..N_PATCHES).map(|p| 100.0 + 300.0 * ((p * 5 + 3) % 16) as f64 / 15.0).collect());
    rig
}

/// Parameters drawn as the issue asks (k 120..200, gains 0.5..1.5 W, g_p
/// 100..400 W/(m^2 K), h 5..20 W/(m^2 K)) from `seed` ([`uniform_draws`]).
pub fn drawn_truth(seed: u64) -> RigParams {
    let mut u = uniform_draws(seed);
    let mut rig = RigParams::default();
    rig.material.conductivity_w_per_m_k = u(120.0, 200.0);
    rig.losses.loss_w_per_m2_k = u(5.0, 20.0);
    rig.patches.gain_w = PerPatch::Each((0..N_PATCHES).map(|_| u(0.5, 1.5)).collect());
    rig.patches.sink_conductance_w_per_m2_k =
        PerPatch::Each((0..N_PATCHES).map(|_| u(100.0, 400.0)).collect());
    rig
}

/// The truth on an `n` x `n` grid, integrated exactly in time (the
/// simulator's reduced method), driven by an independent PRBS of 0..4000
/// counts on every channel with 3 s bits (the mean heating makes the
/// losses' spread visible), 0.05 K noise, FFC every 180 s, 4 ms frame
/// jitter, and 5 s without frames at t = 400 s.
pub fn scenario(rig: &RigParams, n: usize, duration_s: f64, seed: u64) -> Scenario {
    let mut s = plate_test_kit::prbs_scenario("calibration-test", rig, n, duration_s, seed, 2000.0, 2000.0);
    s.camera.frame_jitter_s = 0.004;
    if duration_s > 405.0 {
        s.faults.push(Fault {
            kind: FaultKind::CameraDropout,
            channel: -1,
            t_start_s: 400.0,
            t_end_s: 405.0,
            magnitude: f64::NAN,
        });
    }
    s
}

/// Uniform draws in [lo, hi) from `seed`: a xorshift (no dependency for a
/// handful of numbers), what the tests' random rigs are drawn with.
pub fn uniform_draws(seed: u64) -> impl FnMut(f64, f64) -> f64 {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    move |lo: f64, hi: f64| {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        lo + (hi - lo) * (x >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The worst validation FIT % of a point minus the ceiling's (what the
/// true parameters score).
pub fn validation_gap(r: &CalibrationReport, ceiling: &Evaluation) -> f64 {
    let (v, c) = (r.validation.as_ref().unwrap(), ceiling.validation.as_ref().unwrap());
    (0..N_PATCHES).map(|i| v.fit_percent[i] - c.fit_percent[i]).fold(f64::INFINITY, f64::min)
}
