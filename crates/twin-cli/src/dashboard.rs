//! `--dashboard [ADDR]`: the live page of `twin live` (wiring only; the
//! server is `twin-dashboard`, the events come from `plate-live`).

use anyhow::Context;
use plate_fdi::{Detector, FramePredictor};
use plate_model::{CameraMapping, N_PATCHES, Scenario};
use std::time::{Duration, Instant};
use twin_dashboard::{Dashboard, DashboardSink, Geometry, SessionFacts};

/// Where the page is served when `--dashboard` names no address.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8080";

/// What the page's session panel says.
pub struct Facts<'a> {
    pub mode: &'a str,
    pub source: String,
    pub params: Option<String>,
    pub speed: Option<String>,
    pub grid: (usize, usize),
    pub scenario: Option<&'a Scenario>,
}

/// Starts the page for a session of `det` seen through `mapping`; says where on stderr.
pub fn start(
    addr: &str,
    det: &Detector,
    mapping: &CameraMapping,
    facts: Facts<'_>,
) -> anyhow::Result<(Dashboard, DashboardSink)> {
    let rig = det.shadow().rig();
    let points = mapping.points(&rig.plate, &rig.patches.centres(&rig.plate));
    let geometry = Geometry {
        width: mapping.width,
        height: mapping.height,
        plate_corners_px: mapping.plate_corners_px,
        points_px: points.to_vec(),
    };
    let setpoints_c = facts.scenario.and_then(setpoints);
    let session = SessionFacts {
        mode: facts.mode.into(),
        source: facts.source,
        params: facts.params,
        speed: facts.speed,
        grid: format!("{}x{}", facts.grid.0, facts.grid.1),
        geometry,
        setpoints_c,
    };
    let predictor = FramePredictor::new(det.shadow(), mapping, facts.grid.0, facts.grid.1)
        .map_err(|e| log::warn!("dashboard: no twin frame: {e}"))
        .ok();
    let (dash, sink) = Dashboard::start(addr, session, predictor).context("--dashboard")?;
    announce(dash.local_addr());
    Ok((dash, sink))
}

/// Says on stderr where the page is, and when it is reachable from other machines.
pub fn announce(local: std::net::SocketAddr) {
    if local.ip().is_loopback() {
        eprintln!("dashboard: http://{local}/ (read-only)");
    } else {
        eprintln!(
            "dashboard: http://{local}/ (read-only) -- listening on {}, not only this machine: \
             anyone who can reach it sees the session",
            local.ip()
        );
    }
}

/// The controller's setpoints at each of its breakpoints, deg C (NaN: uncontrolled).
pub fn setpoints(s: &Scenario) -> Option<Vec<(f64, [f64; N_PATCHES])>> {
    let pi = plate_model::PiController::new(s.controller.clone()?);
    let amb = s.losses.ambient_c;
    let mut times: Vec<f64> = s.controller.as_ref()?.setpoints.iter().map(|p| p.t_s).collect();
    times.sort_by(f64::total_cmp);
    times.dedup();
    Some(times.into_iter().map(|t| (t, pi.setpoints_c(t, amb).map(|v| v.unwrap_or(f64::NAN)))).collect())
}

/// Keeps the page up for `linger_s` after the session (or until `stop`).
pub fn linger(linger_s: f64, stop: &std::sync::atomic::AtomicBool) {
    if !(linger_s.is_finite() && linger_s > 0.0) {
        return;
    }
    eprintln!("dashboard: the page stays up for {linger_s} s (Ctrl-C ends it)");
    let until = Instant::now() + Duration::from_secs_f64(linger_s.min(1e7));
    while Instant::now() < until && !stop.load(std::sync::atomic::Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(50));
    }
}
