//! Links that fail the way hardware does: a serial device (a pty) that stops
//! draining, and a half-open TCP peer that stops reading and answering. Each
//! must be declared lost and reopened, without ever blocking the caller.

#![allow(clippy::unwrap_used)]

use rig_link::actuator_client::{ActuatorClient, LinkOptions, RigEvent, Transport};
use std::io::{Read, Write};
use std::net::TcpListener;
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(10);

fn fast(silence: Option<Duration>) -> LinkOptions {
    LinkOptions {
        connect_timeout: Duration::from_secs(2),
        backoff_min: Duration::from_millis(10),
        backoff_max: Duration::from_millis(50),
        silence_timeout: silence,
        probe_after: None,
    }
}

/// Waits for an event matching `pred`, returning it; panics after [`WAIT`].
fn wait_for(c: &ActuatorClient, what: &str, pred: impl Fn(&RigEvent) -> bool) -> RigEvent {
    let deadline = Instant::now() + WAIT;
    while Instant::now() < deadline {
        if let Some(ev) = c.recv_timeout(Duration::from_millis(20))
            && pred(&ev)
        {
            return ev;
        }
    }
    panic!("no {what} within {WAIT:?}");
}

#[cfg(all(unix, feature = "serial"))]
#[test]
fn a_serial_device_that_stops_draining_is_reopened_and_never_blocks_the_sender() {
    use serialport::{SerialPort, TTYPort};
    let (mut master, slave) = TTYPort::pair().unwrap();
    let path = slave.name().unwrap();
    let client = ActuatorClient::spawn_with(Transport::Serial { path, baud: 115_200 }, fast(None));
    wait_for(&client, "Connected", |e| matches!(e, RigEvent::Connected));
    // Nobody reads the master: the pty's buffer fills and writes stop. The
    // sends run on a thread of their own so that a blocking send shows as a
    // missed deadline here instead of a hung test.
    let sender = std::thread::spawn(move || {
        let counts = [4000i16; 16];
        let mut errors = 0u32;
        for _ in 0..3000 {
            if client.send_pwm(&counts).is_err() {
                errors += 1;
            }
        }
        (client, errors)
    });
    let deadline = Instant::now() + WAIT;
    while !sender.is_finished() {
        assert!(Instant::now() < deadline, "send_pwm blocked on a device that does not drain");
        std::thread::sleep(Duration::from_millis(20));
    }
    let (client, errors) = sender.join().unwrap();
    assert!(errors > 0, "3000 PWM lines (270 kB) all went into a pty nobody reads");
    match wait_for(&client, "Lost", |e| matches!(e, RigEvent::Lost { .. })) {
        RigEvent::Lost { reason } => {
            assert!(reason.contains("draining") || reason.contains("write"), "{reason}")
        }
        _ => unreachable!(),
    }
    // The link is reopened; once the device drains again, lines get through.
    wait_for(&client, "Connected again", |e| matches!(e, RigEvent::Connected));
    master.set_timeout(Duration::from_millis(50)).unwrap();
    let mut sink = [0u8; 4096];
    while master.read(&mut sink).is_ok_and(|n| n > 0) {}
    let seq = client.send_ping().unwrap();
    let want = format!("PING {seq}\n");
    let mut got = Vec::new();
    let deadline = Instant::now() + WAIT;
    while !String::from_utf8_lossy(&got).contains(&want) {
        assert!(Instant::now() < deadline, "PING {seq} never reached the device after the reopen");
        if let Ok(n) = master.read(&mut sink) {
            got.extend_from_slice(&sink[..n]);
        }
    }
    // The rig side can still answer.
    master.write_all(format!("PONG {seq} 5\n").as_bytes()).unwrap();
    wait_for(&client, "PONG", |e| matches!(e, RigEvent::Line { .. }));
    drop(slave);
}

#[test]
fn a_half_open_tcp_peer_is_declared_lost_after_the_silence_timeout_and_reconnected() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    // The peer greets, then neither reads nor answers (a rig that hung, a
    // link cut without a FIN); it keeps the socket open.
    let peer = std::thread::spawn(move || {
        let mut held = Vec::new();
        for _ in 0..2 {
            let (mut s, _) = listener.accept().unwrap();
            s.write_all(b"HELLO hung 16\n").unwrap();
            held.push(s);
        }
        std::thread::sleep(Duration::from_secs(2));
        held.len()
    });
    let client = ActuatorClient::spawn_with(Transport::Tcp(addr), fast(Some(Duration::from_millis(600))));
    wait_for(&client, "Connected", |e| matches!(e, RigEvent::Connected));
    let started = Instant::now();
    // The host pings as the live runner does; nothing comes back.
    let mut lost = None;
    while lost.is_none() && started.elapsed() < WAIT {
        let _ = client.send_ping();
        if let Some(RigEvent::Lost { reason }) = client.recv_timeout(Duration::from_millis(100)) {
            lost = Some(reason);
        }
    }
    let reason = lost.expect("a silent peer was never declared lost");
    assert!(reason.contains("no line"), "{reason}");
    assert!(started.elapsed() >= Duration::from_millis(600), "lost before the silence timeout: {reason}");
    wait_for(&client, "Connected again", |e| matches!(e, RigEvent::Connected));
    assert_eq!(peer.join().unwrap(), 2);
}
