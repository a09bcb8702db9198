//! The HDF5 recorder of a run: streams frames, commands and field
//! snapshots into a recording, flushes about once a second of wall time so
//! that a crash leaves a readable file, drives the progress bar and stops
//! the run on Ctrl-C.

use indicatif::ProgressBar;
use plate_io::ParamsFile;
use plate_io::recording::{ParamValue, RecordingMeta, RecordingWriter, WriterOptions, rfc3339_utc};
use plate_model::{N_PATCHES, Scenario};
use plate_sim::camera::Frame;
use plate_sim::{Recorder, RecorderError, Simulation};
use std::ops::ControlFlow;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// How often the file is flushed, wall time.
const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// Streams a run into a recording.
pub struct H5Recorder {
    writer: Option<RecordingWriter>,
    last_flush: Instant,
    bar: Option<ProgressBar>,
    stop: Arc<AtomicBool>,
    field_buf: Vec<f32>,
}

impl H5Recorder {
    /// Creates the recording for `sim` at `path` and writes what is known
    /// before the run: metadata, `/params`, labels, setpoints.
    pub fn create(
        path: &Path,
        sim: &Simulation,
        options: &WriterOptions,
        bar: Option<ProgressBar>,
        stop: Arc<AtomicBool>,
    ) -> anyhow::Result<Self> {
        Self::create_inner(path, sim, options, bar, stop, true)
    }

    /// As [`Self::create`], but leaves `/labels` to [`Self::finish_with_labels`]:
    /// for runs whose faults are not all known at the start (the emulator's,
    /// injected at run time).
    pub fn create_labels_last(
        path: &Path,
        sim: &Simulation,
        options: &WriterOptions,
        stop: Arc<AtomicBool>,
    ) -> anyhow::Result<Self> {
        Self::create_inner(path, sim, options, None, stop, false)
    }

    fn create_inner(
        path: &Path,
        sim: &Simulation,
        options: &WriterOptions,
        bar: Option<ProgressBar>,
        stop: Arc<AtomicBool>,
        labels_now: bool,
    ) -> anyhow::Result<Self> {
        let scenario = sim.scenario();
        let mut writer = RecordingWriter::create_with(path, &recording_meta(scenario), options)?;
        let grid = *sim.grid();
        writer.enable_field(grid.nx, grid.ny)?;
        if labels_now {
            writer.write_labels(&sim.labels())?;
        }
        if let Some(pi) = &scenario.controller {
            let ctl = plate_model::PiController::new(pi.clone());
            let mut times: Vec<f64> = pi.setpoints.iter().map(|s| s.t_s).collect();
            times.sort_by(f64::total_cmp);
            times.dedup();
            let ambient = scenario.losses.ambient_c;
            let values: Vec<f64> = times
                .iter()
                .flat_map(|&t| ctl.setpoints_c(t, ambient).map(|v| v.unwrap_or(f64::NAN)))
                .collect();
            writer.write_extra_f64("controller", "time", &times, &[times.len()])?;
            writer.write_extra_f64("controller", "setpoint_c", &values, &[times.len(), N_PATCHES])?;
        }
        writer.flush()?;
        Ok(Self { writer: Some(writer), last_flush: Instant::now(), bar, stop, field_buf: Vec::new() })
    }

    /// Flushes and closes the recording.
    pub fn finish(mut self) -> anyhow::Result<()> {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
        if let Some(w) = self.writer.take() {
            w.finish()?;
        }
        Ok(())
    }

    /// Writes `/labels` (for a recorder made by [`Self::create_labels_last`]),
    /// then flushes and closes the recording.
    pub fn finish_with_labels(mut self, labels: &[plate_model::Fault]) -> anyhow::Result<()> {
        // Close the file even if the labels fail, so that the rest is kept.
        let written = self.writer().write_labels(labels);
        let closed = self.finish();
        written?;
        closed
    }

    fn writer(&mut self) -> &mut RecordingWriter {
        self.writer.as_mut().expect("the writer lives until finish()")
    }
}

impl Recorder for H5Recorder {
    fn frame(&mut self, f: &Frame) -> Result<(), RecorderError> {
        Ok(self.writer().push_frame(f.time_s, f.frame_id, f.flags, &f.pixels)?)
    }

    fn command(&mut self, t_s: f64, counts: &[i16; N_PATCHES]) -> Result<(), RecorderError> {
        Ok(self.writer().push_command(t_s, counts)?)
    }

    fn field(&mut self, t_s: f64, field_c: &[f64]) -> Result<(), RecorderError> {
        let mut buf = std::mem::take(&mut self.field_buf);
        buf.clear();
        buf.extend(field_c.iter().map(|&v| v as f32));
        let res = self.writer().push_field(t_s, &buf);
        self.field_buf = buf;
        Ok(res?)
    }

    fn progress(&mut self, t_s: f64) -> ControlFlow<()> {
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.last_flush = Instant::now();
            if let Some(bar) = &self.bar {
                bar.set_position(t_s as u64);
            }
            // A failed flush surfaces at the next push or at finish().
            let _ = self.writer().flush();
        }
        if self.stop.load(Ordering::Relaxed) { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    }
}

/// The recording metadata of a scenario.
pub fn recording_meta(s: &Scenario) -> RecordingMeta {
    let mut meta = RecordingMeta::for_rig(&s.rig(), &s.camera.mapping(), "twin", &created_stamp());
    meta.camera.noise_std_k = Some(s.camera.noise_std_k);
    meta.params = params_attrs(s);
    meta
}

/// `created`: now, or SOURCE_DATE_EPOCH when set, so that the same seed
/// gives the same file byte for byte where that matters.
fn created_stamp() -> String {
    let t = std::env::var("SOURCE_DATE_EPOCH")
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
        .map_or_else(SystemTime::now, |s| UNIX_EPOCH + Duration::from_secs(s));
    rfc3339_utc(t)
}

/// `/params`: the rig's parameter-file values under their dotted names
/// (`material.conductivity_w_per_m_k`), plus the scenario name and seed.
fn params_attrs(s: &Scenario) -> Vec<(String, ParamValue)> {
    let pf = ParamsFile { rig: s.rig(), camera: None, provenance: None };
    let mut out = vec![
        ("scenario.name".to_string(), ParamValue::Str(s.name.clone())),
        ("run.seed".to_string(), ParamValue::I64(s.run.seed as i64)),
        ("grid.nx".to_string(), ParamValue::I64(s.grid.nx as i64)),
        ("grid.ny".to_string(), ParamValue::I64(s.grid.ny as i64)),
    ];
    if let Ok(toml::Value::Table(t)) = toml::Value::try_from(&pf) {
        flatten("", &toml::Value::Table(t), &mut out);
    }
    out
}

fn flatten(prefix: &str, v: &toml::Value, out: &mut Vec<(String, ParamValue)>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                flatten(&key, v, out);
            }
        }
        toml::Value::Float(f) => out.push((prefix.into(), ParamValue::F64(*f))),
        toml::Value::Integer(i) => out.push((prefix.into(), ParamValue::F64(*i as f64))),
        toml::Value::String(s) => out.push((prefix.into(), ParamValue::Str(s.clone()))),
        toml::Value::Boolean(b) => out.push((prefix.into(), ParamValue::I64(*b as i64))),
        toml::Value::Array(a) => {
            let nums: Option<Vec<f64>> =
                a.iter().map(|x| x.as_float().or(x.as_integer().map(|i| i as f64))).collect();
            match nums {
                Some(n) => out.push((prefix.into(), ParamValue::F64s(n))),
                None => {
                    for (i, x) in a.iter().enumerate() {
                        flatten(&format!("{prefix}[{i}]"), x, out);
                    }
                }
            }
        }
        toml::Value::Datetime(d) => out.push((prefix.into(), ParamValue::Str(d.to_string()))),
    }
}
