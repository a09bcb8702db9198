//! An actuator peer that keeps its socket open and answers `PING` with
//! `PONG`, but never answers (or applies) a `PWM` or `STOP`: the active
//! runner must declare the link lost after [`LINK_SILENCE`] without a line
//! (its unanswered PWMs are resent, no PING goes out meanwhile, so the peer
//! falls silent) and reconnect, over and over, never taking the commands as
//! applied.

#![allow(clippy::unwrap_used)]

mod common;

use common::{camera_options, scenario};
use plate_live::live::LINK_SILENCE;
use plate_live::{Control, Pipeline, StatusLine};
use rig_link::actuator_client::Transport;
use rig_link::server::CameraServer;
use std::io::{BufRead, BufReader, Write};
use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// When the peer's connections were opened.
type Opened = Arc<Mutex<Vec<Instant>>>;

/// The peer: greets, answers PINGs, ignores everything else. Returns its
/// address and the times its connections were opened and the PWMs it got.
fn pong_only_peer() -> (String, Opened, Arc<Mutex<u64>>) {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let opened = Arc::new(Mutex::new(Vec::new()));
    let pwms = Arc::new(Mutex::new(0u64));
    let (o, p) = (opened.clone(), pwms.clone());
    std::thread::spawn(move || {
        for s in listener.incoming() {
            let Ok(mut s) = s else { return };
            o.lock().unwrap().push(Instant::now());
            let p = p.clone();
            std::thread::spawn(move || {
                let _ = s.write_all(b"HELLO hung 16\n");
                let reader = BufReader::new(s.try_clone().unwrap());
                for line in reader.lines() {
                    let Ok(line) = line else { return };
                    let words: Vec<&str> = line.split_whitespace().collect();
                    match words.first() {
                        Some(&"PING") => {
                            let _ = writeln!(s, "PONG {} 0", words.get(1).unwrap_or(&"0"));
                        }
                        Some(&"PWM") => *p.lock().unwrap() += 1,
                        _ => {}
                    }
                }
            });
        }
    });
    (addr, opened, pwms)
}

#[test]
fn an_actuator_peer_that_only_answers_pings_is_declared_lost_and_reconnected() {
    let dir = tempfile::tempdir().unwrap();
    let (s, _) = scenario(dir.path(), 2000.0, "[[inputs]]\nkind = \"constant\"\ncounts = 1500.0\n");
    let (addr, opened, pwms) = pong_only_peer();
    // A camera that sends nothing: the driver talks to the rig regardless.
    let cam = CameraServer::bind("127.0.0.1:0").unwrap();
    let (rig, mapping) = (s.rig(), s.camera.mapping());
    let det = plate_live::build_detector(&rig, &mapping, 16, 16).unwrap();
    let opts = camera_options(&cam, (mapping.width, mapping.height), &det, Duration::from_secs(30));
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let runner = std::thread::spawn(move || {
        let mut pipe = Pipeline::new(det, Box::new(std::io::sink()), None);
        let mut quiet = |_: &StatusLine| {};
        let mut ctl = Control { stop: &flag, duration_s: None, status_every: None, on_status: &mut quiet };
        let outcome = plate_live::run_active(&opts, Transport::Tcp(addr), &s, &mut pipe, &mut ctl);
        (outcome.unwrap(), pipe.finish().unwrap())
    });
    // Three connections: two declared lost.
    let deadline = Instant::now() + Duration::from_secs(30);
    while opened.lock().unwrap().len() < 3 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    stop.store(true, Ordering::SeqCst);
    let (_, counters) = runner.join().unwrap();
    let opened = opened.lock().unwrap().clone();
    assert!(opened.len() >= 3, "the hung peer was not declared lost twice: {} connections", opened.len());
    assert!(*pwms.lock().unwrap() > 0, "no PWM was ever sent");
    for w in opened.windows(2) {
        let gap = w[1] - w[0];
        // Lost after LINK_SILENCE without a line (plus the 100 ms read poll and the reopen's backoff).
        assert!(gap >= LINK_SILENCE, "reconnected after {gap:?}, before the silence bound");
        assert!(gap < LINK_SILENCE + Duration::from_secs(3), "reconnected after {gap:?}");
    }
    assert!(counters.reconnects >= 2, "{counters:?}");
}
