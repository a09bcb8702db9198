//! `--dashboard`: what the live page costs the detector. A 1200-s
//! recording (`twin run`: a +8 K step, no fault) is replayed in process at
//! 40x through the pipeline with whole frames, with the dashboard and 0, 1
//! or 5 viewers (threads that upgrade to the WebSocket and read
//! everything), or 5 reading viewers plus a stalled one (it upgrades and
//! never reads), and with 1 viewer and every frame handed over whole (as
//! before the page took most frames as rows: `Observer::wants_snapshot`).
//!
//! Within each replay the frames go in blocks: in an "on"
//! block the pipeline hands every frame to the page, in an "off" block it
//! has no observer (the page's threads and the viewers then idle); the
//! order of the two blocks of each pair is drawn per pair, and every round
//! replays the recording twice with the same draw, the second time with
//! every block's arm swapped, so that each frame of the recording counts
//! once in each arm (some frames are slow in every replay, for what the
//! detector does at them: ~20 frames of the step's first 300 are above
//! the p99 in all of four replays, and a random draw that gave most of them
//! to one arm made the null read 1.07-1.21 in three runs), and the frames
//! of the first update period and poll of every block (while the page's
//! last update may still go out: [`settle_frames`]) are not counted, then
//! [`COUNTED`] are. The pipeline's own per-frame times (detector +
//! observer hand-off, `Pipeline::frame_times`) are pooled per arm. Why
//! pairs of blocks a third of a second long rather than whole replays with
//! and without the page: on this machine a replay's median frame time
//! moves by a factor of up to 4 from one replay to the next, seconds
//! apart, with nothing else running (the host's other guests), far more
//! than the 10 % to be judged; within a pair both arms see the same
//! host. The first configuration, "no dashboard", runs the same blocks
//! with no page at all in either arm: its ratio is what the method gives
//! when there is nothing to find. No fault in the recording: an alarm's
//! isolation makes a few dozen frames 10-100 times slower, all within a
//! block or two, and which arm draws those blocks would set its p99.

use crate::Res;
use plate_live::{Event, FrameTimes, Observer, Pipeline, ReplaySource};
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
duration_s = 1200.0
[controller]
setpoints = [{ t_s = 0.0, offset_k = 8.0 }]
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

/// Frames counted in each block (after its settling frames).
pub const COUNTED: usize = 72;

/// Frames at the start of each block not counted: those within the hub's
/// update period and poll (`hub::UPDATE_EVERY + hub::POLL`) of the block's
/// start, while the page's last update of an "on" block may still go out;
/// `frame_period_s` of camera time replayed at `speed`.
fn settle_frames(frame_period_s: f64, speed: f64) -> usize {
    let linger_s = (twin_dashboard::hub::UPDATE_EVERY + twin_dashboard::hub::POLL).as_secs_f64();
    (linger_s * speed / frame_period_s).ceil() as usize
}

/// Whether block `b` is an "on" block: the pair's order drawn from its
/// number (SplitMix64's finalizer); `swapped` gives the other arm.
fn block_on(b: usize, seed: u64, swapped: bool) -> bool {
    let mut z = (b as u64 / 2).wrapping_add(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    ((z & 1 == 0) == b.is_multiple_of(2)) != swapped
}

/// The dashboard's sink asked for every frame whole: the hand-off as it
/// was before rows.
struct EveryFrameWhole(twin_dashboard::DashboardSink);

impl Observer for EveryFrameWhole {
    fn wants_pixels(&self) -> bool {
        self.0.wants_pixels()
    }
    fn observe(&mut self, ev: plate_live::Observed) {
        self.0.observe(ev);
    }
    fn spare_snapshot(&mut self) -> Option<Box<plate_live::FrameSnapshot>> {
        self.0.spare_snapshot()
    }
}

/// One configuration: viewers (None: no dashboard), a stalled viewer too,
/// every frame whole.
struct Config {
    name: &'static str,
    viewers: Option<usize>,
    stalled: bool,
    whole: bool,
}

/// One replay with the page on in half the blocks (drawn by `seed`, the
/// other half if `swapped`); viewers None: no dashboard in either arm.
/// Returns the on and off frame times and the bytes the reading viewers
/// read.
fn paired(rec_path: &Path, c: &Config, speed: f64, seed: u64, swapped: bool) -> Res<([FrameTimes; 2], u64)> {
    let (viewers, stalled) = (c.viewers, c.stalled);
    let rec = plate_io::RecordingReader::open(rec_path)?;
    let mapping = plate_live::mapping_from_meta(&rec.meta().camera);
    let rig = plate_model::RigParams::default();
    let det = plate_live::build_detector(&rig, &mapping, 12, 12)?;
    let (pixels, dropout_s) = (det.shadow().point_pixels(), det.config().dropout_after_s);
    let stop = Arc::new(AtomicBool::new(false));
    let bytes = Arc::new(AtomicU64::new(0));
    let mut threads = Vec::new();
    let mut observer: Option<Box<dyn Observer>> = None;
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
        observer = Some(if c.whole { Box::new(EveryFrameWhole(s)) } else { Box::new(s) });
        keep = stalled;
    }
    let ft = rec.frame_times();
    let frame_period_s = (ft[ft.len() - 1] - ft[0]) / (ft.len() - 1) as f64;
    let settle = settle_frames(frame_period_s, speed);
    let block_len = settle + COUNTED;
    let mut src = ReplaySource::new(rec, pixels, true, dropout_s)?;
    let mut pipe = Pipeline::new(det, Box::new(std::io::sink()), None);
    let mut arms: [FrameTimes; 2] = Default::default(); // [on, off]
    let (mut block, mut in_block) = (0usize, 0usize);
    let mut on = block_on(0, seed, swapped);
    if on && let Some(o) = observer.take() {
        pipe.set_observer(o);
    }
    let (wall0, mut t0) = (Instant::now(), None);
    while let Some(ev) = src.next_event()? {
        let t = ev.t_s();
        let due = plate_live::replay::paced_due(wall0, t, *t0.get_or_insert(t), speed)?;
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
        let frame = matches!(ev, Event::Frame(_));
        pipe.handle(ev)?;
        if !frame {
            continue;
        }
        in_block += 1;
        if in_block == settle {
            drop(pipe.take_frame_times());
        } else if in_block == block_len {
            arms[usize::from(!on)].merge(&pipe.take_frame_times());
            (block, in_block) = (block + 1, 0);
            on = block_on(block, seed, swapped);
            if on {
                if let Some(o) = observer.take() {
                    pipe.set_observer(o);
                }
            } else if let Some(o) = pipe.take_observer() {
                observer = Some(o);
            }
        }
    }
    drop(pipe);
    drop(observer);
    drop(keep);
    stop.store(true, Ordering::Relaxed);
    for t in threads {
        let _ = t.join();
    }
    Ok((arms, bytes.load(Ordering::Relaxed)))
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
    let cfg = |name, viewers, stalled, whole| Config { name, viewers, stalled, whole };
    let configs = [
        cfg("no dashboard (both arms)", None, false, false),
        cfg("dashboard, 0 viewers", Some(0), false, false),
        cfg("1 viewer", Some(1), false, false),
        cfg("5 viewers", Some(5), false, false),
        cfg("5 viewers + 1 stalled", Some(5), true, false),
        cfg("1 viewer, every frame whole (before)", Some(1), false, true),
    ];
    // PLATE_BENCH_CONFIGS=0,2: only those configurations (their numbers in
    // the list above), for a quicker look at a few.
    let configs: Vec<Config> = match std::env::var("PLATE_BENCH_CONFIGS") {
        Ok(v) => {
            let pick: Vec<usize> = v.split(',').filter_map(|x| x.trim().parse().ok()).collect();
            configs.into_iter().enumerate().filter(|(i, _)| pick.contains(i)).map(|(_, c)| c).collect()
        }
        Err(_) => configs.into(),
    };
    if configs.is_empty() {
        return Err("PLATE_BENCH_CONFIGS picks no configuration: numbers 0..=5, comma-separated".into());
    }
    let rounds: usize = std::env::var("PLATE_BENCH_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(if quick { 1 } else { 4 });
    let n = configs.len();
    let mut pooled: Vec<[FrameTimes; 2]> = (0..n).map(|_| Default::default()).collect();
    let mut per_run: Vec<Vec<f64>> = vec![Vec::new(); n];
    let mut mb = vec![0u64; n];
    for round in 0..rounds {
        for j in 0..n {
            let i = (round + j) % n;
            let name = configs[i].name;
            let seed = (round * n + i) as u64;
            // The swapped replay first in every other round.
            let first = round % 2 == 1;
            let ([mut a_on, mut a_off], b1) = paired(&rec, &configs[i], speed, seed, first)?;
            let ([b_on, b_off], b2) = paired(&rec, &configs[i], speed, seed, !first)?;
            a_on.merge(&b_on);
            a_off.merge(&b_off);
            let bytes = b1.max(b2);
            let r = a_on.quantile_s(0.99) / a_off.quantile_s(0.99);
            eprintln!(
                "round {round} {name} (2 replays): on p50 {:.2} p99 {:.2} us, off p50 {:.2} p99 {:.2} us, p99 on/off {r:.3}, viewers read {} MB",
                a_on.quantile_s(0.5) * 1e6,
                a_on.quantile_s(0.99) * 1e6,
                a_off.quantile_s(0.5) * 1e6,
                a_off.quantile_s(0.99) * 1e6,
                bytes / 1_000_000
            );
            per_run[i].push(r);
            pooled[i][0].merge(&a_on);
            pooled[i][1].merge(&a_off);
            mb[i] = mb[i].max(bytes);
        }
    }
    println!(
        "| configuration | page on: p50, us | p99, us | page off: p50, us | p99, us | p99 on / off, pooled | per round (2 replays): min .. max | MB read by viewers |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (i, Config { name, .. }) in configs.iter().enumerate() {
        let [on, off] = &pooled[i];
        let mut per = per_run[i].clone();
        per.sort_by(f64::total_cmp);
        println!(
            "| {name} | {:.2} | {:.2} | {:.2} | {:.2} | {:.3} | {:.3} .. {:.3} | {:.0} |",
            on.quantile_s(0.5) * 1e6,
            on.quantile_s(0.99) * 1e6,
            off.quantile_s(0.5) * 1e6,
            off.quantile_s(0.99) * 1e6,
            on.quantile_s(0.99) / off.quantile_s(0.99),
            per[0],
            per[per.len() - 1],
            mb[i] as f64 / 1e6
        );
    }
    println!(
        "\n({} frames counted per arm and configuration from {rounds} rounds of two replays (the arms swapped in the second) of a 1200-s recording at {speed}x, 12x12 shadow grid, in blocks of {COUNTED} counted frames after the hub's update period and poll; times are the pipeline's frame times, buckets at most 1.6 % wide)",
        pooled[0][0].count()
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
