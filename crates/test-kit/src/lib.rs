//! What the workspace's tests share (a dev-dependency only): the
//! repository root and its shipped scenarios, a recorder that keeps what a
//! run produced, the small (closed-loop) scenario several tests run, the
//! PRBS recordings the calibration tests fit, and the small file system
//! the full-disk tests fill.
//!
//! Tests panic on a broken fixture; so does this crate, with the path.

#![allow(clippy::unwrap_used)]

use plate_io::RecordingMeta;
use plate_model::{InputSpec, Method, N_PATCHES, RigParams, Scenario};
use plate_sim::camera::Frame;
use plate_sim::{Recorder, RecorderError, Simulation};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The repository root (scenarios/, validation/, benches/ are under it).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `scenarios/<name>` under the root.
pub fn scenario_path(name: &str) -> PathBuf {
    root().join("scenarios").join(name)
}

/// A shipped scenario, loaded as `twin run` loads it.
pub fn scenario(name: &str) -> Scenario {
    let path = scenario_path(name);
    plate_io::load_scenario(&path, &[]).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A recorder that writes a run's frames and commands into a recording
/// (what the calibration tests fit).
pub struct WriteFrames(pub plate_io::RecordingWriter);

impl Recorder for WriteFrames {
    fn frame(&mut self, f: &Frame) -> Result<(), RecorderError> {
        Ok(self.0.push_frame(f.time_s, f.frame_id, f.flags, &f.pixels)?)
    }
    fn command(&mut self, t_s: f64, counts: &[i16; N_PATCHES]) -> Result<(), RecorderError> {
        Ok(self.0.push_command(t_s, counts)?)
    }
}

/// A recorder that keeps everything a run hands it.
#[derive(Debug, Default)]
pub struct Collect {
    /// Every camera frame.
    pub frames: Vec<Frame>,
    /// Every command change: (t, s; counts).
    pub commands: Vec<(f64, [i16; N_PATCHES])>,
    /// Every field snapshot: (t, s; cells, deg C).
    pub fields: Vec<(f64, Vec<f64>)>,
    /// Every `/ambient` sample: (t, s; deg C).
    pub ambient: Vec<(f64, f64)>,
}

impl Recorder for Collect {
    fn frame(&mut self, f: &Frame) -> Result<(), RecorderError> {
        self.frames.push(f.clone());
        Ok(())
    }
    fn command(&mut self, t_s: f64, counts: &[i16; N_PATCHES]) -> Result<(), RecorderError> {
        self.commands.push((t_s, *counts));
        Ok(())
    }
    fn field(&mut self, t_s: f64, field_c: &[f64]) -> Result<(), RecorderError> {
        self.fields.push((t_s, field_c.to_vec()));
        Ok(())
    }
    fn ambient(&mut self, t_s: f64, temp_c: f64) -> Result<(), RecorderError> {
        self.ambient.push((t_s, temp_c));
        Ok(())
    }
}

/// The text of a small scenario: an `n x n` grid, Crank-Nicolson at 0.25 s,
/// 0.05 K camera noise, no automatic FFC, `duration_s` long, no input,
/// then `extra` (more TOML: [`PI_AT_8K`], inputs, faults).
pub fn small_plate_toml(name: &str, n: usize, duration_s: f64, extra: &str) -> String {
    format!(
        r#"name = "{name}"
[grid]
nx = {n}
ny = {n}
[solver]
method = "crank_nicolson"
dt_s = 0.25
[camera]
noise_std_k = 0.05
ffc_interval_s = 0.0
[run]
duration_s = {duration_s:?}
{extra}"#
    )
}

/// The PI controller (the paper's gains, its defaults) holding every point
/// at ambient + 8 K from t = 0, as a `[controller]` table.
pub const PI_AT_8K: &str = "[controller]\nsetpoints = [{ t_s = 0.0, offset_k = 8.0 }]\n";

/// A fault as a `[[faults]]` table, for [`small_plate_toml`]'s `extra`.
pub fn fault_toml(kind: &str, channel: i32, t_start_s: f64, t_end_s: f64) -> String {
    format!(
        "[[faults]]\nkind = \"{kind}\"\nchannel = {channel}\nt_start_s = {t_start_s:?}\nt_end_s = {t_end_s:?}\n"
    )
}

/// A PRBS on every channel, `amplitude_counts` about `offset_counts`, 3 s
/// bits from t = 2 s, seeded `seed`: what the calibration tests drive.
pub fn prbs(amplitude_counts: f64, offset_counts: f64, seed: u64) -> InputSpec {
    InputSpec::Prbs {
        channels: None,
        amplitude_counts,
        offset_counts,
        bit_period_s: 3.0,
        t_start_s: 2.0,
        t_end_s: f64::INFINITY,
        seed,
    }
}

/// `rig` as the calibration tests record it: an `n` x `n` grid integrated
/// exactly in time (the reduced method), 0.05 K camera noise, FFC every
/// 180 s, `duration_s` long from `seed`, driven by
/// [`prbs`]`(amplitude_counts, offset_counts, seed + 100)`.
pub fn prbs_scenario(
    name: &str,
    rig: &RigParams,
    n: usize,
    duration_s: f64,
    seed: u64,
    amplitude_counts: f64,
    offset_counts: f64,
) -> Scenario {
    let mut s = Scenario {
        name: name.into(),
        plate: rig.plate,
        material: rig.material.clone(),
        losses: rig.losses,
        sink: rig.sink,
        patches: rig.patches.clone(),
        ..Scenario::default()
    };
    s.grid.nx = n;
    s.grid.ny = n;
    s.solver.method = Method::Reduced;
    s.camera.noise_std_k = 0.05;
    s.camera.ffc_interval_s = 180.0;
    s.run.duration_s = duration_s;
    s.run.seed = seed;
    s.inputs = vec![prbs(amplitude_counts, offset_counts, seed + 100)];
    s
}

/// A recording's metadata for a run of `s`: its rig and camera mapping.
pub fn rig_meta(s: &Scenario, source: &str, created: &str) -> RecordingMeta {
    RecordingMeta::for_rig(&s.rig(), &s.camera.mapping(), source, created)
}

/// Runs `s` into a recording at `path` ([`rig_meta`], [`WriteFrames`]): the
/// recording a calibration test fits.
pub fn record_frames(s: &Scenario, path: &Path, source: &str, created: &str) {
    let w = plate_io::RecordingWriter::create(path, &rig_meta(s, source, created))
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut rec = WriteFrames(w);
    Simulation::new(s, None).unwrap().run(&mut rec).unwrap();
    rec.0.finish().unwrap();
}

/// A tmpfs of a given size, unmounted on drop: the small file system the
/// full-disk tests fill. Mounting needs root (CI runs as root).
pub struct Tmpfs {
    dir: tempfile::TempDir,
}

impl Tmpfs {
    /// Mounts a tmpfs of `size` (e.g. "3m"), or says why not and gives None.
    pub fn mount(size: &str) -> Option<Tmpfs> {
        let uid = Command::new("id")
            .arg("-u")
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
        if uid.as_deref().ok() != Some("0") {
            eprintln!("skipped: mounting a tmpfs needs root (uid {uid:?})");
            return None;
        }
        let dir = tempfile::tempdir().unwrap();
        let status = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir.path())
            .status()
            .unwrap();
        assert!(status.success(), "mount -t tmpfs failed as root: {status}");
        Some(Tmpfs { dir })
    }

    /// Where it is mounted.
    pub fn path(&self) -> &Path {
        self.dir.path()
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(self.dir.path()).status();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_closed_loop_scenario_loads_with_its_faults() {
        let dir = std::env::temp_dir().join(format!("test-kit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("s.toml");
        let extra = format!("{PI_AT_8K}{}", fault_toml("peltier_open", 10, 120.0, 200.0));
        std::fs::write(&path, small_plate_toml("kit", 12, 240.0, &extra)).unwrap();
        let s = plate_io::load_scenario(&path, &[]).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!((s.name.as_str(), s.grid.nx, s.run.duration_s), ("kit", 12, 240.0));
        assert_eq!(s.faults.len(), 1);
        assert_eq!((s.faults[0].channel, s.faults[0].t_start_s), (10, 120.0));
        assert!(s.controller.is_some());
    }

    #[test]
    fn every_shipped_scenario_is_found() {
        for name in ["plate16.toml", "paper-step.toml", "faults.toml", "identification.toml"] {
            scenario(name);
        }
    }
}
