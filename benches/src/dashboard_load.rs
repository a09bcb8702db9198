//! `--dashboard`: what the live page costs the detector. A faulty 600-s
//! recording (`twin run`) is replayed in process at 40x through the
//! pipeline with whole frames, with no dashboard, and with the dashboard
//! and 0, 1 and 5 viewers (threads that upgrade to the WebSocket and read
//! everything), and with 5 reading viewers plus a stalled one (it upgrades
//! and never reads), rounds interleaved; the pipeline's own per-frame
//! times (detector + observer hand-off, `Pipeline::frame_times`) give p50
//! and p99. Each round's p99 is divided by the no-dashboard p99 of the
//! same round (the machine's load drifts between rounds); the table gives
//! the median ratio over the rounds and its range.

use crate::Res;
use plate_live::{Control, Pipeline, ReplaySource, Speed};
use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};
use twin_dashboard::{Dashboard, Geometry, SessionFacts};

const SCENARIO: &str = r#"
name = "dashboard-bench"
[grid]
nx = 12
ny = 12
[solver]
method = "crank_nicolson"
dt_s = 0.25
[camera]
noise_std_k = 0.05
[run]
duration_s = 600.0
[controller]
setpoints = [{ t_s = 0.0, offset_k = 8.0 }]
[[faults]]
kind = "peltier_open"
channel = 10
t_start_s = 200.0
t_end_s = 320.0
"#;

/// A viewer reading (and discarding) everything the server sends.
fn viewer(addr: String, stop: Arc<AtomicBool>, bytes: Arc<AtomicU64>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let Ok(mut s) = TcpStream::connect(&addr) else { return };
        let _ = s.set_read_timeout(Some(Duration::from_millis(200)));
        let _ = write!(
            s,
            "GET /ws HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
             Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
        );
        let mut buf = vec![0u8; 1 << 16];
        while !stop.load(Ordering::Relaxed) {
            match s.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => {
                    bytes.fetch_add(n as u64, Ordering::Relaxed);
                }
                Err(e)
                    if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
                Err(_) => break,
            }
        }
    })
}

/// A viewer that upgrades to the WebSocket and then never reads: the
/// server's socket buffers fill and its queue for this viewer overflows.
fn stalled_viewer(addr: &str) -> Res<TcpStream> {
    let mut s = TcpStream::connect(addr)?;
    write!(
        s,
        "GET /ws HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
    )?;
    Ok(s)
}

/// One replay; viewers None: no dashboard; `stalled`: one more viewer that
/// never reads. Returns (p50 s, p99 s, bytes the reading viewers read).
fn round(rec_path: &Path, viewers: Option<usize>, stalled: bool, speed: f64) -> Res<(f64, f64, u64)> {
    let rec = plate_io::RecordingReader::open(rec_path)?;
    let mapping = plate_live::mapping_from_meta(&rec.meta().camera);
    let rig = plate_model::RigParams::default();
    let det = plate_live::build_detector(&rig, &mapping, 12, 12)?;
    let (pixels, dropout_s) = (det.shadow().point_pixels(), det.config().dropout_after_s);
    let stop = Arc::new(AtomicBool::new(false));
    let bytes = Arc::new(AtomicU64::new(0));
    let mut threads = Vec::new();
    let mut sink = None;
    // The stalled viewer's socket lives (unread) until the replay ends.
    let mut keep: Option<TcpStream> = None;
    if let Some(n) = viewers {
        let points = mapping.points(&rig.plate, &rig.patches.centres(&rig.plate));
        let facts = SessionFacts {
            mode: "replay".into(),
            source: rec_path.display().to_string(),
            params: None,
            speed: Some(speed.to_string()),
            grid: "12x12".into(),
            geometry: Geometry {
                width: mapping.width,
                height: mapping.height,
                plate_corners_px: mapping.plate_corners_px,
                points_px: points.to_vec(),
            },
            setpoints_c: None,
        };
        let predictor = plate_fdi::FramePredictor::new(det.shadow(), &mapping, 12, 12)?;
        let (dash, s) = Dashboard::start("127.0.0.1:0", facts, Some(predictor))?;
        let addr = dash.local_addr().to_string();
        for _ in 0..n {
            threads.push(viewer(addr.clone(), Arc::clone(&stop), Arc::clone(&bytes)));
        }
        let stalled = if stalled { Some(stalled_viewer(&addr)?) } else { None };
        let want = n + usize::from(stalled.is_some());
        let t0 = Instant::now();
        while dash.viewers() < want {
            if t0.elapsed() > Duration::from_secs(10) {
                return Err("viewers did not connect".into());
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        sink = Some(s);
        keep = stalled;
    }
    let mut src = ReplaySource::new(rec, pixels, true, dropout_s)?;
    let mut pipe = Pipeline::new(det, Box::new(std::io::sink()), None);
    if let Some(s) = sink {
        pipe.set_observer(Box::new(s));
    }
    let flag = AtomicBool::new(false);
    let mut quiet = |_: &plate_live::StatusLine| {};
    let mut ctl = Control { stop: &flag, duration_s: None, status_every: None, on_status: &mut quiet };
    plate_live::run_replay(&mut src, &mut pipe, Speed::Factor(speed), &mut ctl)?;
    let ft = pipe.frame_times().clone();
    drop(pipe);
    drop(keep);
    stop.store(true, Ordering::Relaxed);
    for t in threads {
        let _ = t.join();
    }
    Ok((ft.quantile_s(0.5), ft.quantile_s(0.99), bytes.load(Ordering::Relaxed)))
}

/// Runs the comparison and prints a markdown table.
pub fn run(twin: &Path, quick: bool) -> Res<()> {
    if !twin.exists() {
        return Err(format!(
            "{} is missing: cargo build --release -p twin-cli (or set CARGO_TARGET_DIR to where it is)",
            twin.display()
        )
        .into());
    }
    let dir = std::env::temp_dir().join(format!("plate-bench-dashboard-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let sc = dir.join("s.toml");
    std::fs::write(&sc, SCENARIO)?;
    let rec = dir.join("s.h5");
    let ok = std::process::Command::new(twin).args(["run", "-q"]).arg(&sc).arg("-o").arg(&rec).status()?;
    if !ok.success() {
        return Err(format!("{} run failed", twin.display()).into());
    }
    let speed = 40.0;
    let configs: [(&str, Option<usize>, bool); 5] = [
        ("no dashboard", None, false),
        ("dashboard, 0 viewers", Some(0), false),
        ("1 viewer", Some(1), false),
        ("5 viewers", Some(5), false),
        ("5 viewers + 1 stalled", Some(5), true),
    ];
    let reps = std::env::var("PLATE_BENCH_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(if quick {
        1
    } else {
        5
    });
    let mut results: Vec<Vec<(f64, f64, u64)>> = vec![Vec::new(); configs.len()];
    for rep in 0..reps {
        for (i, (name, v, stalled)) in configs.iter().enumerate() {
            let r = round(&rec, *v, *stalled, speed)?;
            eprintln!(
                "round {rep} {name}: p50 {:.1} us, p99 {:.1} us, viewers read {} MB",
                r.0 * 1e6,
                r.1 * 1e6,
                r.2 / 1_000_000
            );
            results[i].push(r);
        }
    }
    // Median over rounds of each figure.
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    println!(
        "| configuration | per-frame p50, us | per-frame p99, us | p99 / no dashboard (same round): median [min, max] | MB read by viewers |"
    );
    println!("|---|---|---|---|---|");
    for (i, (name, _, _)) in configs.iter().enumerate() {
        let p50 = med(&mut results[i].iter().map(|r| r.0).collect());
        let p99 = med(&mut results[i].iter().map(|r| r.1).collect());
        let mut ratios: Vec<f64> = results[i].iter().zip(&results[0]).map(|(r, b)| r.1 / b.1).collect();
        let ratio = med(&mut ratios);
        let (lo, hi) = (ratios[0], ratios[ratios.len() - 1]);
        let mb = results[i].iter().map(|r| r.2).max().unwrap_or(0) as f64 / 1e6;
        println!(
            "| {name} | {:.1} | {:.1} | {ratio:.3} [{lo:.3}, {hi:.3}] | {mb:.0} |",
            p50 * 1e6,
            p99 * 1e6
        );
    }
    println!(
        "\n(600 s recording, 5220 frames, replayed at {speed}x, 12x12 shadow grid; median of {reps} interleaved rounds; times are the pipeline's frame times, buckets at most 1.6 % wide)"
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
