//! `twin emulate --dashboard [ADDR]`: the emulated rig's own view on the
//! live page (wiring only: the page is twin-dashboard's, the truth comes
//! from plate-sim's `Recorder::truth`). Each frame's "measured" points are
//! the camera's reading, its "predicted" ones the noise-free truth (so the
//! residual is the camera's own error: noise, quantization, FFC offset,
//! bias), and the truth's image takes the twin's canvas. The rig's faults
//! are alarm entries from their start to their end: the scenario's, those
//! injected over the actuator link (`FAULT` lines), and the camera's
//! flat-field corrections as its frames flag them. Same safety as `twin
//! live --dashboard`: read-only, 127.0.0.1 unless another address is named.

use crate::dashboard;
use anyhow::Context;
use plate_fdi::{Alarm, AlarmEvent, DetectorPhase};
use plate_live::{Counters, FrameSnapshot, Observed, Observer};
use plate_model::frame_flags::FFC_IN_PROGRESS;
use plate_model::{Fault, FaultKind, N_PATCHES, Scenario};
use plate_sim::camera::Frame;
use plate_sim::{Recorder, RecorderError, Simulation};
use std::ops::ControlFlow;
use std::sync::mpsc::Receiver;
use twin_dashboard::{Dashboard, DashboardSink, Geometry, SessionFacts};

/// Starts the page for the emulation of `s` (run by `sim`); says where on stderr.
pub fn start(
    addr: &str,
    s: &Scenario,
    source: &std::path::Path,
    sim: &Simulation,
    speed: f64,
    internal_control: bool,
) -> anyhow::Result<(Dashboard, DashboardSink)> {
    let rig = sim.rig();
    let mapping = s.camera.mapping();
    let points = mapping.points(&rig.plate, &rig.patches.centres(&rig.plate));
    let facts = SessionFacts {
        mode: "emulate".into(),
        source: source.display().to_string(),
        params: None,
        speed: Some(speed.to_string()),
        grid: format!("{}x{}", sim.grid().nx, sim.grid().ny),
        geometry: Geometry {
            width: mapping.width,
            height: mapping.height,
            plate_corners_px: mapping.plate_corners_px,
            points_px: points.to_vec(),
        },
        // Host control: the host's setpoints are not known here.
        setpoints_c: if internal_control { dashboard::setpoints(s) } else { None },
    };
    let (dash, sink) = Dashboard::start(addr, facts, None).context("--dashboard")?;
    dashboard::announce(dash.local_addr());
    Ok((dash, sink))
}

/// Where a fault stands on the page.
#[derive(Clone, Copy, PartialEq)]
enum Shown {
    Pending,
    Raised,
    Cleared,
}

/// A recorder that passes everything on to `inner` and shows the run on the page.
pub struct EmulatorView<'a> {
    inner: &'a mut dyn Recorder,
    sink: DashboardSink,
    point_pixels: [(usize, usize); N_PATCHES],
    width: usize,
    noise_k: f64,
    /// The truth of the frame that follows: (time, points).
    truth: Option<(f64, [f64; N_PATCHES])>,
    faults: Vec<(Fault, Shown)>,
    injected: Receiver<Fault>,
    /// Start of the flat-field correction the frames are in, s.
    ffc_since_s: Option<f64>,
    counters: Counters,
}

impl<'a> EmulatorView<'a> {
    /// A view of the emulation of `s`; `injected` brings the faults injected over the link.
    pub fn new(
        inner: &'a mut dyn Recorder,
        sink: DashboardSink,
        s: &Scenario,
        injected: Receiver<Fault>,
    ) -> Self {
        let mapping = s.camera.mapping();
        // FFCs are shown from the frames' flags, scheduled or not.
        let faults = s.faults.iter().filter(|f| f.kind != FaultKind::CameraFfc).map(|f| (*f, Shown::Pending));
        Self {
            inner,
            sink,
            point_pixels: s.point_pixels(),
            width: mapping.width as usize,
            noise_k: s.camera.noise_std_k,
            truth: None,
            faults: faults.collect(),
            injected,
            ffc_since_s: None,
            counters: Counters::default(),
        }
    }

    fn alarm(&mut self, t: f64, event: AlarmEvent, kind: FaultKind, channel: i32, message: String) {
        self.counters.alarms += 1;
        // No detector decided it: score 0 (a NaN would be JSON null, which
        // readers of alarm objects refuse).
        let a = Alarm { t, event, kind, channel, score: 0.0, message };
        self.sink.observe(Observed::Alarm(a));
    }

    /// Raises and clears the faults due by `t_s`.
    fn faults_due(&mut self, t_s: f64) {
        while let Ok(f) = self.injected.try_recv() {
            if f.kind != FaultKind::CameraFfc {
                self.faults.push((f, Shown::Pending));
            }
        }
        for i in 0..self.faults.len() {
            let (f, shown) = self.faults[i];
            if shown == Shown::Pending && t_s >= f.t_start_s {
                self.faults[i].1 = Shown::Raised;
                let until =
                    if f.t_end_s.is_finite() { format!("until {} s", f.t_end_s) } else { "for good".into() };
                let magnitude = if f.magnitude.is_finite() {
                    format!("magnitude {} ", f.magnitude)
                } else {
                    String::new()
                };
                let msg = format!("the emulated rig's fault: {magnitude}{until}");
                self.alarm(f.t_start_s, AlarmEvent::Raise, f.kind, f.channel, msg);
            }
            if self.faults[i].1 == Shown::Raised && t_s >= f.t_end_s {
                self.faults[i].1 = Shown::Cleared;
                self.alarm(f.t_end_s, AlarmEvent::Clear, f.kind, f.channel, "the fault ended".into());
            }
        }
    }
}

impl Recorder for EmulatorView<'_> {
    fn wants_truth(&self) -> bool {
        true
    }

    fn truth(&mut self, t_s: f64, points_c: &[f64; N_PATCHES], image_c: &[f64]) -> Result<(), RecorderError> {
        self.inner.truth(t_s, points_c, image_c)?;
        self.truth = Some((t_s, *points_c));
        self.sink.truth_image(t_s, image_c);
        Ok(())
    }

    fn frame(&mut self, frame: &Frame) -> Result<(), RecorderError> {
        self.inner.frame(frame)?;
        let t = frame.time_s;
        match (frame.flags & FFC_IN_PROGRESS != 0, self.ffc_since_s) {
            (true, None) => {
                self.ffc_since_s = Some(t);
                self.alarm(t, AlarmEvent::Raise, FaultKind::CameraFfc, -1, "flat-field correction".into());
            }
            (false, Some(_)) => {
                self.ffc_since_s = None;
                self.alarm(t, AlarmEvent::Clear, FaultKind::CameraFfc, -1, "the shutter opened".into());
            }
            _ => {}
        }
        self.counters.frames += 1;
        let measured: [f64; N_PATCHES] = std::array::from_fn(|p| {
            frame.pixel_c(self.width, self.point_pixels[p].0, self.point_pixels[p].1)
        });
        let truth = match self.truth {
            Some((tt, pts)) if tt == t => pts,
            _ => [f64::NAN; N_PATCHES],
        };
        let snap = FrameSnapshot {
            t_s: t,
            frame_id: frame.frame_id,
            flags: frame.flags,
            points_c: measured,
            predicted_c: truth,
            residual_k: std::array::from_fn(|p| measured[p] - truth[p]),
            cusum: [0.0; N_PATCHES],
            cusum_threshold: f64::NAN,
            twin_coords: None,
            pixels: Some(frame.pixels.clone()),
            // Not shown: the page says "emulating".
            phase: DetectorPhase::Monitor,
            noise_k: self.noise_k,
            counters: self.counters.clone(),
            link: None,
        };
        self.sink.observe(Observed::Frame(Box::new(snap)));
        Ok(())
    }

    fn command(&mut self, t_s: f64, counts: &[i16; N_PATCHES]) -> Result<(), RecorderError> {
        self.inner.command(t_s, counts)?;
        self.counters.commands += 1;
        self.sink.observe(Observed::Command { t_s, counts: *counts });
        Ok(())
    }

    fn field(&mut self, t_s: f64, field_c: &[f64]) -> Result<(), RecorderError> {
        self.inner.field(t_s, field_c)
    }

    fn ambient(&mut self, t_s: f64, temp_c: f64) -> Result<(), RecorderError> {
        self.inner.ambient(t_s, temp_c)
    }

    fn progress(&mut self, t_s: f64) -> ControlFlow<()> {
        self.faults_due(t_s);
        self.inner.progress(t_s)
    }
}
