//! Shadow studies in a sweep: with `[shadow] params = "fitted.toml"` in the
//! sweep file, each run's recording is replayed through the fault detector
//! (plate-live's replay, the shadow model built from that parameter file)
//! and its alarms are scored against the run's own `/labels`
//! (`plate_fdi::score`), as `twin live --replay` then `twin score` would.
//! The alarms stay beside the recording (`<run>-alarms.jsonl`).

use anyhow::Context;
use plate_fdi::{ScoreSummary, parse_alarm_lines, score};
use plate_io::recording::RecordingReader;
use plate_live::{Control, Pipeline, ReplaySource, Speed};
use plate_model::{CameraMapping, RigParams};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// The summary columns a shadowed sweep adds.
pub const COLUMNS: [&str; 8] = [
    "faults",
    "detected",
    "isolated",
    "median_delay_s",
    "max_delay_s",
    "false_alarms",
    "false_alarms_per_hour",
    "scored_h",
];

/// The sweep file's `[shadow]` table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShadowSpec {
    /// The detector's parameter file (relative to the sweep file).
    pub params: PathBuf,
    /// The shadow model's grid, `NXxNY` (default 24x24, as `twin live`).
    #[serde(default)]
    pub grid: Option<String>,
    /// Seconds after a fault's end in which a raise still counts for it (default 30, as `twin score`).
    #[serde(default)]
    pub grace_s: Option<f64>,
    /// Keep each run's recording after it is scored (default true). A long
    /// study sets false: an hour of frames is ~300 MB, its alarms and its
    /// summary row are what the study needs.
    #[serde(default)]
    pub keep_recordings: Option<bool>,
}

/// The loaded detector setup, shared by every run.
#[derive(Debug, Clone)]
pub struct Shadow {
    rig: RigParams,
    mapping: Option<CameraMapping>,
    grid: (usize, usize),
    grace_s: f64,
    /// See [`ShadowSpec::keep_recordings`].
    pub keep_recordings: bool,
}

impl Shadow {
    /// Loads the parameter file (`sweep_dir`-relative) and checks the grid.
    pub fn load(spec: &ShadowSpec, sweep_dir: &Path) -> anyhow::Result<Shadow> {
        let path = sweep_dir.join(&spec.params);
        let pf =
            plate_io::load_params(&path).with_context(|| format!("[shadow] params = {:?}", spec.params))?;
        let grid =
            crate::run::parse_grid(spec.grid.as_deref().unwrap_or("24x24")).context("[shadow] grid")?;
        let grace_s = spec.grace_s.unwrap_or(30.0);
        if !(grace_s.is_finite() && grace_s >= 0.0) {
            anyhow::bail!("[shadow] grace_s = {grace_s}: allowed: a finite number of seconds >= 0");
        }
        Ok(Shadow {
            rig: pf.rig,
            mapping: pf.camera,
            grid,
            grace_s,
            keep_recordings: spec.keep_recordings.unwrap_or(true),
        })
    }

    /// Replays `recording` through the detector, writes the alarms beside it,
    /// scores them against its labels; returns the [`COLUMNS`] cells.
    pub fn run(&self, recording: &Path, stop: &Arc<AtomicBool>) -> anyhow::Result<Vec<String>> {
        let rec = RecordingReader::open(recording)?;
        let mapping =
            self.mapping.clone().unwrap_or_else(|| plate_live::mapping_from_meta(&rec.meta().camera));
        let labels = rec.labels().map(<[_]>::to_vec).unwrap_or_default();
        let times = rec.frame_times();
        let duration_s = match (times.first(), times.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        };
        let det = plate_live::build_detector(&self.rig, &mapping, self.grid.0, self.grid.1)?;
        let pixels = det.shadow().point_pixels();
        let dropout_s = det.config().dropout_after_s;
        let alarms_path = alarms_path(recording);
        let file = std::fs::File::create(&alarms_path)
            .with_context(|| format!("creating {}", alarms_path.display()))?;
        let mut src = ReplaySource::new(rec, pixels, false, dropout_s)?;
        let mut pipe = Pipeline::new(det, Box::new(std::io::BufWriter::new(file)), None);
        let mut quiet = |_: &plate_live::StatusLine| {};
        let mut ctl = Control { stop, duration_s: None, status_every: None, on_status: &mut quiet };
        plate_live::run_replay(&mut src, &mut pipe, Speed::Max, &mut ctl)
            .with_context(|| format!("replaying {} through the detector", recording.display()))?;
        pipe.finish().with_context(|| format!("writing {}", alarms_path.display()))?;
        drop(src); // closes the recording before it may be deleted
        let text = std::fs::read_to_string(&alarms_path)
            .with_context(|| format!("reading {}", alarms_path.display()))?;
        let alarms =
            parse_alarm_lines(&text).with_context(|| format!("alarms in {}", alarms_path.display()))?;
        let scored = cells(&score(&alarms, &labels, duration_s, self.grace_s).summary);
        if !self.keep_recordings {
            std::fs::remove_file(recording).with_context(|| {
                format!("deleting {} once scored (keep_recordings = false)", recording.display())
            })?;
        }
        Ok(scored)
    }
}

/// `<run>.h5` -> `<run>-alarms.jsonl`.
pub fn alarms_path(recording: &Path) -> PathBuf {
    let stem = recording.file_stem().map_or("run".into(), |s| s.to_string_lossy().into_owned());
    recording.with_file_name(format!("{stem}-alarms.jsonl"))
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or(String::new(), |x| format!("{x:.digits$}"))
}

/// The score's totals as summary cells, in [`COLUMNS`] order.
pub fn cells(s: &ScoreSummary) -> Vec<String> {
    vec![
        s.faults.to_string(),
        s.detected.to_string(),
        s.isolated.to_string(),
        opt(s.median_delay_s, 2),
        opt(s.max_delay_s, 2),
        s.false_alarms.to_string(),
        opt(s.false_alarms_per_hour, 4),
        format!("{:.6}", s.duration_h),
    ]
}
