//! What several of the binary's test files share: the repository root,
//! the short faulty closed-loop scenario they replay, and `twin emulate`
//! started on loopback for active mode.

#![allow(dead_code)] // each test file uses its own part

pub use plate_test_kit::root;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};

/// 240 s on a 12 x 12 grid under the PI controller at ambient + 8 K:
/// Peltier 10 open over 120..200 s, no FFC, 0.05 K noise, and a camera
/// dropout over 210..220 s. `name` is the scenario's name.
pub fn faulty_pi_scenario(name: &str) -> String {
    use plate_test_kit::{PI_AT_8K, fault_toml, small_plate_toml};
    let faults =
        fault_toml("peltier_open", 10, 120.0, 200.0) + &fault_toml("camera_dropout", -1, 210.0, 220.0);
    small_plate_toml(name, 12, 240.0, &format!("{PI_AT_8K}{faults}"))
}

/// A running `twin emulate` and the addresses it printed.
pub struct Emu {
    /// The emulator process (the test kills it).
    pub child: Child,
    /// Camera stream address.
    pub camera: String,
    /// Actuator link address.
    pub actuator: String,
    /// Tap address.
    pub tap: String,
}

/// `twin emulate SCENARIO ARGS` listening on loopback ports the OS picks.
pub fn emulate(scenario: &Path, args: &[&str]) -> Emu {
    let mut child = Command::new(env!("CARGO_BIN_EXE_twin"))
        .current_dir(root())
        .arg("emulate")
        .arg(scenario)
        .args(args)
        .args(["--camera-listen", "127.0.0.1:0", "--actuator-listen", "127.0.0.1:0"])
        .args(["--tap-listen", "127.0.0.1:0"])
        .stderr(Stdio::piped())
        .spawn()
        .expect("twin emulate starts");
    let mut stderr = BufReader::new(child.stderr.take().expect("piped stderr"));
    let (mut camera, mut actuator, mut tap) = (None, None, None);
    let mut seen = String::new();
    while camera.is_none() || actuator.is_none() || tap.is_none() {
        let mut line = String::new();
        let n = stderr.read_line(&mut line).expect("reading the emulator's stderr");
        assert!(n > 0, "twin emulate ended early:\n{seen}");
        seen.push_str(&line);
        let addr = |p: &str| line.strip_prefix(p).map(|a| a.trim().to_string());
        camera = camera.or(addr("  camera stream"));
        actuator = actuator.or(addr("  actuator link"));
        tap = tap.or(addr("  tap"));
    }
    // Keep draining stderr so the emulator never blocks on a full pipe.
    std::thread::spawn(move || std::io::copy(&mut stderr, &mut std::io::sink()));
    let (camera, actuator, tap) =
        (camera.unwrap_or_default(), actuator.unwrap_or_default(), tap.unwrap_or_default());
    Emu { child, camera, actuator, tap }
}

/// `twin live` in active mode: `session` (a scenario with its controller)
/// drives `twin emulate PLANT --speed 10` over loopback, recording into
/// `rec`, until the session's own end (at most 120 s of wall time: a
/// loaded machine). Asserts it exited successfully; returns its stderr.
pub fn active_session(plant: &Path, session: &Path, rec: &Path) -> String {
    use std::time::{Duration, Instant};
    let mut emu = emulate(plant, &["--speed", "10"]);
    let mut live = Command::new(env!("CARGO_BIN_EXE_twin"))
        .current_dir(root())
        .args(["live", "--grid", "8x8", "--alarms", "/dev/null", "--camera", &emu.camera])
        .args(["--actuators", &emu.actuator, "--scenario"])
        .arg(session)
        .arg("--record")
        .arg(rec)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    let status = loop {
        if let Some(st) = live.try_wait().unwrap() {
            break st;
        }
        if Instant::now() > deadline {
            let _ = live.kill();
            let _ = emu.child.kill();
            panic!("twin live did not end its session in 120 s of wall time");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut log = String::new();
    std::io::Read::read_to_string(&mut live.stderr.take().unwrap(), &mut log).unwrap();
    let _ = emu.child.kill();
    let _ = emu.child.wait();
    assert!(status.success(), "twin live: {status}\n{log}");
    log
}
