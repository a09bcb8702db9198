//! A tap that keeps its socket open but no longer speaks: its kernel still
//! accepts and ACKs (keepalive probes are answered), so only the tap's own
//! greeting can tell (src/tap_probe.rs). A hung tap server, and a connection
//! that stopped passing the tap's broadcasts, must each be declared lost
//! within the probe's bound and reopened; a quiet live tap must not be.

#![allow(clippy::unwrap_used)]

use rig_link::actuator_client::{RigEvent, TapClient};
use rig_link::actuator_wire::RigLine;
use rig_link::server::TapServer;
use rig_link::tap_probe::{STALE_GRACE, TAP_PROBE_AFTER, TAP_PROBE_TIMEOUT};
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The probe's bound (quiet time + greeting timeout + stale grace) with slack for a loaded machine.
fn bound() -> Duration {
    TAP_PROBE_AFTER + TAP_PROBE_TIMEOUT + STALE_GRACE + Duration::from_secs(3)
}

/// The next event within `limit` that `pred` takes, with the time it took.
fn wait_for(
    tap: &TapClient,
    limit: Duration,
    pred: impl Fn(&RigEvent) -> bool,
) -> Option<(RigEvent, Duration)> {
    let started = Instant::now();
    while started.elapsed() < limit {
        if let Some(ev) = tap.recv_timeout(Duration::from_millis(20))
            && pred(&ev)
        {
            return Some((ev, started.elapsed()));
        }
    }
    None
}

fn applied(v: i16) -> RigLine {
    RigLine::Applied { rig_ms: 1, counts: [v; 16] }
}

#[test]
fn a_tap_that_accepts_but_never_greets_is_declared_lost_and_reopened() {
    // Never accept()ed: the kernel completes the handshakes (the backlog) and
    // ACKs, as for a tap process that was stopped or wedged.
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let tap = TapClient::spawn(listener.local_addr().unwrap().to_string());
    wait_for(&tap, Duration::from_secs(10), |e| matches!(e, RigEvent::Connected)).expect("connected");
    let (ev, took) = wait_for(&tap, bound(), |e| matches!(e, RigEvent::Lost { .. }))
        .expect("a tap that never speaks was never declared lost");
    let RigEvent::Lost { reason } = ev else { unreachable!() };
    assert!(reason.contains("no HELLO"), "{reason}");
    assert!(took >= TAP_PROBE_AFTER, "declared lost after {took:?}, before the quiet bound");
    wait_for(&tap, Duration::from_secs(10), |e| matches!(e, RigEvent::Connected)).expect("reopened");
    drop(listener);
}

#[test]
fn a_quiet_live_tap_is_not_declared_lost() {
    let server =
        TapServer::bind("127.0.0.1:0", RigLine::Hello { firmware: "t".into(), n_channels: 16 }).unwrap();
    server.broadcast(&applied(100));
    let tap = TapClient::spawn(server.local_addr().to_string());
    wait_for(&tap, Duration::from_secs(10), |e| matches!(e, RigEvent::Connected)).expect("connected");
    // Three probe periods of silence: each probe is greeted with the APPLIED this connection has.
    let lost =
        wait_for(&tap, TAP_PROBE_AFTER * 3 + Duration::from_secs(1), |e| matches!(e, RigEvent::Lost { .. }));
    assert!(lost.is_none(), "a quiet tap was declared lost: {lost:?}");
    assert!(tap.is_connected());
}

/// A relay to `upstream` whose first connection stops passing the tap's
/// lines once `freeze` is raised (a stuck forwarder, a half-dead NAT entry),
/// keeping its socket open; later connections pass everything.
fn freezing_relay(upstream: std::net::SocketAddr, freeze: Arc<AtomicBool>) -> String {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    std::thread::spawn(move || {
        for (n, client) in listener.incoming().enumerate() {
            let Ok(mut client) = client else { return };
            let mut up = TcpStream::connect(upstream).unwrap();
            let freeze = freeze.clone();
            std::thread::spawn(move || {
                let mut buf = [0u8; 4096];
                loop {
                    let k = match up.read(&mut buf) {
                        Ok(0) | Err(_) => return,
                        Ok(k) => k,
                    };
                    if n == 0 && freeze.load(Ordering::SeqCst) {
                        continue; // swallowed: the socket stays open, nothing passes
                    }
                    if client.write_all(&buf[..k]).is_err() {
                        return;
                    }
                }
            });
        }
    });
    addr
}

#[test]
fn a_connection_that_stopped_passing_broadcasts_is_found_stale_and_reopened() {
    let server =
        TapServer::bind("127.0.0.1:0", RigLine::Hello { firmware: "t".into(), n_channels: 16 }).unwrap();
    server.broadcast(&applied(100));
    let freeze = Arc::new(AtomicBool::new(false));
    let tap = TapClient::spawn(freezing_relay(server.local_addr(), freeze.clone()));
    let got = |v: i16| move |e: &RigEvent| matches!(e, RigEvent::Line { line: RigLine::Applied { counts, .. }, .. } if counts[0] == v);
    wait_for(&tap, Duration::from_secs(10), got(100)).expect("the greeting's APPLIED");
    freeze.store(true, Ordering::SeqCst);
    std::thread::sleep(Duration::from_millis(100));
    // A change the frozen connection never passes on.
    server.broadcast(&applied(200));
    let (ev, took) = wait_for(&tap, bound(), |e| matches!(e, RigEvent::Lost { .. }))
        .expect("a connection that missed a broadcast was never declared stale");
    let RigEvent::Lost { reason } = ev else { unreachable!() };
    assert!(reason.contains("stale"), "{reason}");
    assert!(took >= TAP_PROBE_AFTER - Duration::from_millis(200), "stale after {took:?}");
    // Reopened through the relay: the greeting brings the missed change.
    wait_for(&tap, Duration::from_secs(10), got(200)).expect("the missed APPLIED after reopening");
}
