//! The server over raw TCP: malformed, oversized and unexpected requests get
//! HTTP errors and the server goes on; a viewer that never reads neither
//! blocks the sink nor grows its queue past the bound.

#![allow(clippy::unwrap_used)]

use plate_fdi::DetectorPhase;
use plate_live::{Counters, FrameRow, FrameSnapshot, Observed, Observer};
use plate_model::N_PATCHES;
use serde_json::Value;
use std::io::{Read, Write};
use std::net::TcpStream;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use twin_dashboard::hub::{Hub, Shared};
use twin_dashboard::viewer::{Out, ViewerQueue};
use twin_dashboard::{Dashboard, Geometry, SessionFacts};

fn facts() -> SessionFacts {
    SessionFacts {
        mode: "replay".into(),
        source: "test".into(),
        params: None,
        speed: Some("max".into()),
        grid: "8x8".into(),
        geometry: Geometry {
            width: 80,
            height: 60,
            plate_corners_px: [[14.0, 58.0], [66.0, 6.0]],
            points_px: vec![[20.5, 51.5]; 16],
        },
        setpoints_c: None,
    }
}

/// Sends `raw` and returns the status code of the reply (0: none, connection closed).
fn exchange(addr: &str, raw: &[u8]) -> u16 {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    // The server may answer and close before all of an oversized request is written.
    let _ = s.write_all(raw);
    let mut buf = Vec::new();
    let _ = s.read_to_end(&mut buf);
    let text = String::from_utf8_lossy(&buf);
    text.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0)
}

fn get(addr: &str, path: &str) -> u16 {
    exchange(addr, format!("GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").as_bytes())
}

fn frame(t_s: f64) -> Observed {
    Observed::Frame(Box::new(FrameSnapshot {
        t_s,
        frame_id: 0,
        flags: 0,
        points_c: [30.0; 16],
        predicted_c: [30.0; 16],
        residual_k: [0.0; 16],
        cusum: [0.0; 16],
        cusum_threshold: 10.0,
        twin_coords: None,
        pixels: Some(vec![30_315; 4800]),
        phase: DetectorPhase::Monitor,
        noise_k: 0.05,
        counters: Counters::default(),
        link: None,
    }))
}

#[test]
fn bad_requests_get_http_errors_and_the_server_survives() {
    let (dash, _sink) = Dashboard::start("127.0.0.1:0", facts(), None).unwrap();
    let addr = dash.local_addr().to_string();
    assert_eq!(get(&addr, "/api/status"), 200);
    assert_eq!(get(&addr, "/"), 200);
    assert_eq!(get(&addr, "/no/such/page"), 404);
    let post = "POST /api/status HTTP/1.1\r\nHost: x\r\nContent-Length: 3\r\nConnection: close\r\n\r\nabc";
    assert_eq!(exchange(&addr, post.as_bytes()), 405);
    // /ws without the upgrade headers.
    let code = get(&addr, "/ws");
    assert!((400..500).contains(&code), "/ws without upgrade: {code}");
    // Not HTTP at all.
    let code = exchange(&addr, b"\x00\xff\x13garbage\r\n\r\n");
    assert!(code == 400 || code == 0, "garbage: {code}");
    // A 1 MiB header.
    let huge = format!("GET / HTTP/1.1\r\nHost: x\r\nX-Big: {}\r\n\r\n", "a".repeat(1 << 20));
    let code = exchange(&addr, huge.as_bytes());
    assert!(code == 431 || code == 400 || code == 0, "oversized header: {code}");
    // A request line that never ends.
    let code = exchange(&addr, format!("GET /{} HTTP/1.1", "b".repeat(1 << 20)).as_bytes());
    assert!(code >= 400 || code == 0, "oversized request line: {code}");
    // Still serving.
    assert_eq!(get(&addr, "/api/status"), 200);
    assert_eq!(get(&addr, "/api/alarms"), 200);
}

#[test]
fn a_viewer_that_never_reads_does_not_block_the_sink() {
    let (dash, mut sink) = Dashboard::start("127.0.0.1:0", facts(), None).unwrap();
    let addr = dash.local_addr().to_string();
    let mut stalled = TcpStream::connect(&addr).unwrap();
    write!(
        stalled,
        "GET /ws HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
    )
    .unwrap();
    let t0 = Instant::now();
    while dash.viewers() == 0 {
        assert!(t0.elapsed() < Duration::from_secs(5), "the viewer never registered");
        std::thread::sleep(Duration::from_millis(10));
    }
    // 20000 frames with whole images (~400 MB of messages if all were kept):
    // the stalled socket's buffers fill after a few, the rest are dropped.
    let started = Instant::now();
    let mut slowest = Duration::ZERO;
    for k in 0..20_000 {
        let t = Instant::now();
        sink.observe(frame(f64::from(k) * 0.115));
        slowest = slowest.max(t.elapsed());
    }
    let total = started.elapsed();
    assert!(slowest < Duration::from_millis(50), "one observe took {slowest:?}");
    assert!(total < Duration::from_secs(10), "20000 observes took {total:?}");
    // Every frame was either taken by the hub or dropped (and counted) at
    // the sink; the hub gets through what it took, and the server answers.
    let t0 = Instant::now();
    while dash.frames() + sink.dropped() < 20_000 {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "hub stuck at {} frames ({} dropped)",
            dash.frames(),
            sink.dropped()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(get(&addr, "/api/status"), 200);
    assert_eq!(dash.viewers(), 1);
    drop(stalled);
}

/// The hub hands the snapshots it is done with back to the sink (without
/// their pixels), so the runner's thread reuses them instead of allocating
/// one per frame: 50 frames taken in, the 4 the return channel holds come back.
#[test]
fn the_hub_hands_spent_snapshots_back_to_the_sink() {
    let (dash, mut sink) = Dashboard::start("127.0.0.1:0", facts(), None).unwrap();
    assert!(sink.spare_snapshot().is_none(), "a spare before any frame");
    for k in 0..50 {
        sink.observe(frame(f64::from(k) * 0.115));
    }
    let t0 = Instant::now();
    while dash.frames() < 50 {
        assert!(t0.elapsed() < Duration::from_secs(10), "hub stuck at {} frames", dash.frames());
        std::thread::sleep(Duration::from_millis(10));
    }
    // Superseded frames come back at once, the last after its update.
    let mut spares = Vec::new();
    let t0 = Instant::now();
    while spares.len() < 4 && t0.elapsed() < Duration::from_secs(5) {
        match sink.spare_snapshot() {
            Some(s) => spares.push(s),
            None => std::thread::sleep(Duration::from_millis(10)),
        }
    }
    assert_eq!(spares.len(), 4, "snapshots that came back");
    assert!(spares.iter().all(|s| s.pixels.is_none()), "a spare still holds its image");
}

/// Rows (frames in brief) fill the history like whole frames; an
/// update with only rows since the last sends them with the last
/// figures, so the page's charts miss no frame; every image goes back to
/// the runner's thread to be freed there.
#[test]
fn rows_fill_the_history_and_go_out_with_the_last_figures() {
    let shared = Arc::new(Mutex::new(Shared::default()));
    let viewer = Arc::new(ViewerQueue::default());
    shared.lock().unwrap_or_else(|e| e.into_inner()).viewers.push(Arc::clone(&viewer));
    let (spare_tx, _spares) = std::sync::mpsc::sync_channel(4);
    let (image_tx, images_back) = std::sync::mpsc::sync_channel(64);
    let spares = twin_dashboard::hub::Spares { snapshots: spare_tx, pixels: image_tx };
    let mut hub = Hub::new(Arc::clone(&shared), Arc::new(facts()), Arc::default(), None, spares);
    let whole = FrameSnapshot { t_s: 0.0, pixels: Some(vec![30_315; 4800]), ..FrameSnapshot::blank() };
    hub.handle(Observed::Frame(Box::new(whole)));
    for k in 1..=10 {
        hub.handle(Observed::Row(FrameRow {
            t_s: f64::from(k) * 0.115,
            frames: 1 + k as u64,
            points_c: [31.0; N_PATCHES],
            predicted_c: [30.5; N_PATCHES],
            pixels: Some(vec![30_415; 4800]),
        }));
    }
    hub.update();
    {
        let s = shared.lock().unwrap_or_else(|e| e.into_inner());
        assert_eq!((s.frames, s.history.len()), (11, 11));
        assert_eq!((s.history[10].m, s.history[10].p), ([31.0; N_PATCHES], [30.5; N_PATCHES]));
        assert!(s.history[10].rg.abs() < 1e-6, "a uniform image: {}", s.history[10].rg);
    }
    let (mut rows, mut texts, mut last) = (0, 0, Value::Null);
    while let Some(m) = viewer.pop() {
        if let Out::Text { json, .. } = m {
            let v: Value = serde_json::from_str(&json).unwrap_or_default();
            assert_eq!(v["type"], "frames", "{v}");
            rows += v["rows"].as_array().map_or(0, Vec::len);
            // The figures are the last whole frame's (its phase), with the
            // latest row's time and frame count.
            assert_eq!(v["f"]["phase"], "warmup", "{v}");
            last = v;
            texts += 1;
        }
    }
    assert_eq!(
        (last["f"]["t"].as_f64(), last["f"]["frames"].as_u64()),
        (Some(10.0 * 0.115), Some(11)),
        "{last}"
    );
    assert_eq!(rows, 11, "every frame's row went out ({texts} updates)");
    assert!(texts >= 2, "the rows after the whole frame went in an update of their own");
    // Every image came back to be freed on the runner's thread: the ten
    // rows' and the whole frame's, once sent.
    let back: Vec<Vec<u16>> = images_back.try_iter().collect();
    assert_eq!(back.len(), 11, "images handed back");
    assert_eq!(back.iter().filter(|px| px[0] == 30_415).count(), 10, "the rows' images");
}
