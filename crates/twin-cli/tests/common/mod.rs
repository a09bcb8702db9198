//! What several of the binary's test files share: the repository root and
//! the short faulty closed-loop scenario they replay.

#![allow(dead_code)] // each test file uses its own part

use std::path::{Path, PathBuf};

/// The repository root (scenarios/, benches/ are relative to it).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// 240 s on a 12 x 12 grid under the PI controller at ambient + 8 K:
/// Peltier 10 open over 120..200 s, no FFC, 0.05 K noise, and a camera
/// dropout over 210..220 s. `name` is the scenario's name.
pub fn faulty_pi_scenario(name: &str) -> String {
    FAULTY_PI.replace("NAME", name)
}

const FAULTY_PI: &str = r#"
name = "NAME"
[grid]
nx = 12
ny = 12
[solver]
method = "crank_nicolson"
dt_s = 0.25
[camera]
noise_std_k = 0.05
ffc_interval_s = 0.0
[run]
duration_s = 240.0
[controller]
setpoints = [{ t_s = 0.0, offset_k = 8.0 }]
[[faults]]
kind = "peltier_open"
channel = 10
t_start_s = 120.0
t_end_s = 200.0
[[faults]]
kind = "camera_dropout"
channel = -1
t_start_s = 210.0
t_end_s = 220.0
"#;
