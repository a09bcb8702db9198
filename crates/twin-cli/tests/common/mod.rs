//! What several of the binary's test files share: the repository root and
//! the short faulty closed-loop scenario they replay.

#![allow(dead_code)] // each test file uses its own part

pub use plate_test_kit::root;

/// 240 s on a 12 x 12 grid under the PI controller at ambient + 8 K:
/// Peltier 10 open over 120..200 s, no FFC, 0.05 K noise, and a camera
/// dropout over 210..220 s. `name` is the scenario's name.
pub fn faulty_pi_scenario(name: &str) -> String {
    use plate_test_kit::{PI_AT_8K, fault_toml, small_plate_toml};
    let faults =
        fault_toml("peltier_open", 10, 120.0, 200.0) + &fault_toml("camera_dropout", -1, 210.0, 220.0);
    small_plate_toml(name, 12, 240.0, &format!("{PI_AT_8K}{faults}"))
}
