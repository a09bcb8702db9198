//! What several of the binary's test files share: the repository root,
//! the short faulty closed-loop scenario they replay, `twin emulate`
//! started on loopback for active mode, and the session and checks of the
//! designed controllers (LQI, MPC) in active mode.

#![allow(dead_code)] // each test file uses its own part

use plate_io::RecordingReader;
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

/// The setpoint of [`designed_session`]: ambient + 5 K, deg C.
pub const SETPOINT_C: f64 = 25.0 + 5.0;

/// A session of the controller tests of active mode: designs a controller
/// with `twin control DESIGN` (run in the test's directory: `plant.toml`
/// is there, the design writes `KIND.toml`) for a `KIND-plant` (the default
/// rig on a 12 x 12 grid, 0.05 K camera noise, no FFC), then drives `twin
/// emulate` of that plant through [`active_session`] for 120 s of camera
/// time (12 s of wall time at 10x) to ambient + 5 K under the controller.
/// Returns the directory (it holds the recording), the session's recording
/// and its log.
pub fn designed_session(kind: &str, design: &[&str]) -> (tempfile::TempDir, RecordingReader, String) {
    designed_session_on(kind, design, "")
}

/// [`designed_session`] with `emulated` (TOML tables) added to the
/// emulator's plant only: the rig differs from what the controller was
/// designed for and is told.
pub fn designed_session_on(
    kind: &str,
    design: &[&str],
    emulated: &str,
) -> (tempfile::TempDir, RecordingReader, String) {
    let plant_toml =
        |duration_s: f64| plate_test_kit::small_plate_toml(&format!("{kind}-plant"), 12, duration_s, "");
    let dir = tempfile::tempdir().unwrap();
    let plant = dir.path().join("plant.toml");
    std::fs::write(&plant, plant_toml(100000.0)).unwrap();
    // The emulator's plant runs long enough never to end.
    let emulated_plant = dir.path().join("emulated.toml");
    let emulated_toml = plate_test_kit::small_plate_toml(&format!("{kind}-plant"), 12, 100000.0, emulated);
    std::fs::write(&emulated_plant, emulated_toml).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_twin")).current_dir(dir.path()).args(design).output().unwrap();
    assert!(out.status.success(), "design: {}", String::from_utf8_lossy(&out.stderr));
    // The session: the same rig (the controller file is checked against it).
    let session = dir.path().join("session.toml");
    let controller = format!(
        r#"
[controller]
kind = "{kind}"
file = "{kind}.toml"
setpoints = [{{ t_s = 0.0, offset_k = 5.0 }}]
"#
    );
    std::fs::write(&session, plant_toml(120.0) + &controller).unwrap();
    let rec = dir.path().join("session.h5");
    let log = active_session(&emulated_plant, &session, &rec);
    let r = RecordingReader::open(&rec).unwrap_or_else(|e| panic!("{e}\n{log}"));
    (dir, r, log)
}

/// What a designed controller's session must show in its commands: within
/// the limits (limit_percent 100: +-4000 counts), at full power in the rise
/// (the controller, `name`, really drives), and the STOP last.
pub fn assert_commands_within_limits(r: &RecordingReader, name: &str, log: &str) {
    let (times, rows) = r.commands();
    let peak = rows.iter().flatten().map(|c| c.unsigned_abs()).max().unwrap_or(0);
    assert!(peak <= 4000, "a command of {peak} counts\n{log}");
    assert!(peak >= 3000, "the {name} never drove hard: peak {peak} counts\n{log}");
    assert!(rows.last().is_some_and(|row| row.iter().all(|&c| c == 0)), "no STOP last\n{log}");
    assert!(times.len() > 100, "only {} command rows\n{log}", times.len());
}

/// Settled: the noise-free twin of the LQI's loop is within 2 % of the step
/// by ~26 s (`twin control compare`), so over the last 30 s of a designed
/// session every point's mean must sit on [`SETPOINT_C`]. Tolerance 0.05 K:
/// the camera's one-frame noise (0.05 K) averaged over ~260 frames leaves
/// 0.003 K, and the noise-free steady error is 0.003 K; 0.05 K is the
/// issue's "within the noise", and it is 1 % of the 5 K step.
pub fn assert_settled_on_the_setpoint(r: &RecordingReader, log: &str) {
    let ft = r.frame_times();
    let t_end = *ft.last().unwrap();
    assert!(t_end > 100.0, "the session ended at {t_end} s of camera time\n{log}");
    let series = r.read_pixel_series(&r.meta().camera.point_pixels()).unwrap();
    let last: Vec<usize> = (0..ft.len()).filter(|&k| ft[k] >= t_end - 30.0).collect();
    assert!(last.len() > 150, "{} frames in the last 30 s", last.len());
    for p in 0..16 {
        let mean = last.iter().map(|&k| series[[k, p]]).sum::<f64>() / last.len() as f64;
        assert!(
            (mean - SETPOINT_C).abs() < 0.05,
            "point {p}: mean {mean:.3} deg C over the last 30 s\n{log}"
        );
    }
}
