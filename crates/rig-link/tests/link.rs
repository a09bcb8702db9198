//! The actuator link end to end over TCP loopback: Firmware + LineServer +
//! ActuatorClient (replies in order, bad lines answered, watchdog, reconnection), the
//! tap (broadcast to two clients, client input ignored, TapClient never writes), and
//! the client's handling of a misbehaving rig.

#![allow(clippy::unwrap_used)]

use rig_link::actuator_client::{
    ActuatorClient, LinkError, LinkOptions, RigEvent, TapClient, Transport, parse_transport,
};
use rig_link::actuator_wire::{HostLine, LineReader, RigLine};
use rig_link::firmware::{Firmware, FirmwareOptions};
use rig_link::server::{LineEvent, LineServer, ServerEvent, TapServer};
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(10);

fn fast() -> LinkOptions {
    LinkOptions {
        connect_timeout: Duration::from_secs(2),
        backoff_min: Duration::from_millis(10),
        backoff_max: Duration::from_millis(50),
        silence_timeout: None,
        probe_after: None,
    }
}

fn ramp() -> [i16; 16] {
    std::array::from_fn(|i| 250 * i as i16 - 2000)
}

/// An emulated rig: the firmware clocked by wall time, on a line server and a tap.
struct Rig {
    line_addr: SocketAddr,
    tap_addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Rig {
    fn start(line_addr: &str, opts: FirmwareOptions) -> Rig {
        let mut fw = Firmware::new(opts);
        let server = LineServer::bind_with_hello(line_addr, fw.hello()).unwrap();
        let tap = TapServer::bind("127.0.0.1:0", fw.hello()).unwrap();
        let (line_addr, tap_addr) = (server.local_addr(), tap.local_addr());
        let stop = Arc::new(AtomicBool::new(false));
        let st = Arc::clone(&stop);
        let thread = thread::spawn(move || {
            let t0 = Instant::now();
            while !st.load(Ordering::SeqCst) {
                let ev = server.recv_timeout(Duration::from_millis(5));
                let now_ms = t0.elapsed().as_millis() as u32;
                if let Some(ServerEvent::Line(LineEvent { conn, line })) = ev {
                    let out = match line {
                        Ok(l) => fw.handle_line(&l, now_ms),
                        Err(e) => fw.handle_read_error(&e, now_ms),
                    };
                    for l in &out.replies {
                        let _ = server.send(conn, l);
                    }
                    out.broadcast.iter().for_each(|l| tap.broadcast(l));
                }
                let out = fw.tick(now_ms);
                out.replies.iter().for_each(|l| server.broadcast(l));
                out.broadcast.iter().for_each(|l| tap.broadcast(l));
            }
        });
        Rig { line_addr, tap_addr, stop, thread: Some(thread) }
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            t.join().unwrap();
        }
    }
}

/// The next event that is not `Connected`, as a line (panics on anything else).
fn next_line(ev: impl Fn(Duration) -> Option<RigEvent>, what: &str) -> RigLine {
    let deadline = Instant::now() + WAIT;
    while Instant::now() < deadline {
        match ev(Duration::from_millis(50)) {
            Some(RigEvent::Line { line, .. }) => return line,
            Some(RigEvent::Connected) | None => {}
            Some(other) => panic!("waiting for {what}: got {other:?}"),
        }
    }
    panic!("timed out waiting for {what}");
}

fn expect_event(ev: impl Fn(Duration) -> Option<RigEvent>, what: &str, want: impl Fn(&RigEvent) -> bool) {
    let deadline = Instant::now() + WAIT;
    while Instant::now() < deadline {
        if let Some(e) = ev(Duration::from_millis(50))
            && want(&e)
        {
            return;
        }
    }
    panic!("timed out waiting for {what}");
}

fn is_hello(l: &RigLine) -> bool {
    matches!(l, RigLine::Hello { n_channels: 16, .. })
}

#[test]
fn firmware_line_server_and_client_end_to_end() {
    let rig = Rig::start("127.0.0.1:0", FirmwareOptions::default());
    let c = ActuatorClient::spawn_with(Transport::Tcp(rig.line_addr.to_string()), fast());
    let tap = TapClient::spawn_with(rig.tap_addr.to_string(), fast());
    let cr = |d| c.recv_timeout(d);
    let tr = |d| tap.recv_timeout(d);
    assert!(is_hello(&next_line(cr, "HELLO")));
    assert!(is_hello(&next_line(tr, "tap HELLO")));
    assert!(c.is_connected());

    let seq = c.send_pwm(&ramp()).unwrap();
    assert_eq!(seq, 1);
    assert_eq!(next_line(cr, "OK"), RigLine::Ok { seq: 1 });
    match next_line(cr, "APPLIED") {
        RigLine::Applied { counts, .. } => assert_eq!(counts, ramp()),
        other => panic!("{other:?}"),
    }
    let seq = c.send_ping().unwrap();
    assert!(matches!(next_line(cr, "PONG"), RigLine::Pong { seq: s, .. } if s == seq));

    // Out of range: an error, nothing sent, no seq used.
    let mut bad = ramp();
    bad[9] = 4001;
    assert!(matches!(c.send_pwm(&bad), Err(LinkError::OutOfRange { channel: 9, value: 4001 })));
    let bad_fault =
        HostLine::Fault { seq: 99, kind: "two words".into(), channel: 0, magnitude: 1.0, duration_s: 1.0 };
    assert!(matches!(c.send_line(&bad_fault), Err(LinkError::Invalid(_))));

    let seq = c.send_stop().unwrap();
    assert_eq!(seq, 3);
    assert_eq!(next_line(cr, "OK"), RigLine::Ok { seq: 3 });
    assert!(matches!(next_line(cr, "APPLIED"), RigLine::Applied { counts, .. } if counts == [0; 16]));

    // The tap saw both changes, and nothing else.
    assert!(matches!(next_line(tr, "tap APPLIED"), RigLine::Applied { counts, .. } if counts == ramp()));
    assert!(matches!(next_line(tr, "tap APPLIED"), RigLine::Applied { counts, .. } if counts == [0; 16]));
    assert_eq!(tap.recv_timeout(Duration::from_millis(100)), None);
}

fn read_rig_line<R: Read>(r: &mut LineReader<R>) -> RigLine {
    let text = r.next_line().unwrap().unwrap();
    rig_link::actuator_wire::parse_rig_line(&text).unwrap()
}

#[test]
fn bad_lines_over_tcp_get_the_specified_err_and_change_nothing() {
    let rig = Rig::start("127.0.0.1:0", FirmwareOptions::default());
    // A client that leaves mid-line does not take the server down.
    let mut quitter = TcpStream::connect(rig.line_addr).unwrap();
    quitter.write_all(b"PWM 1 100 1").unwrap();
    drop(quitter);

    let mut s = TcpStream::connect(rig.line_addr).unwrap();
    s.set_read_timeout(Some(WAIT)).unwrap();
    let zeros15 = vec!["0"; 15].join(" ");
    let mut input = Vec::new();
    input.extend_from_slice(b"garbage\n");
    input.extend_from_slice(&[b'7'; 300]);
    input.extend_from_slice(b"\n");
    input.extend_from_slice(format!("PWM 2 {zeros15}\r\n").as_bytes());
    input.extend_from_slice(format!("PWM 3 {zeros15} x\n").as_bytes());
    input.extend_from_slice(format!("PWM 4 {zeros15} -4001\n").as_bytes());
    input.extend_from_slice(b"\xc3\x28\n");
    input.extend_from_slice(b"REBOOT 5\n");
    input.extend_from_slice(b"PING 6\r\n");
    s.write_all(&input).unwrap();
    let mut r = LineReader::new(s.try_clone().unwrap());
    assert!(is_hello(&read_rig_line(&mut r)));
    let err = |seq, reason: &str| RigLine::Err { seq, reason: reason.into() };
    for want in [
        err(0, "unknown_verb"),
        err(0, "too_long"),
        err(0, "malformed"),
        err(0, "malformed"),
        err(4, "out_of_range"),
        err(0, "not_utf8"),
        err(0, "unknown_verb"),
    ] {
        assert_eq!(read_rig_line(&mut r), want);
    }
    // PONG next: no APPLIED came in between, nothing changed.
    assert!(matches!(read_rig_line(&mut r), RigLine::Pong { seq: 6, .. }));
}

#[test]
fn watchdog_over_the_link_fires_once_and_rearms() {
    let rig = Rig::start("127.0.0.1:0", FirmwareOptions { watchdog_ms: 300, ..FirmwareOptions::default() });
    let c = ActuatorClient::spawn_with(Transport::Tcp(rig.line_addr.to_string()), fast());
    let cr = |d| c.recv_timeout(d);
    assert!(is_hello(&next_line(cr, "HELLO")));
    c.send_pwm(&ramp()).unwrap();
    assert_eq!(next_line(cr, "OK"), RigLine::Ok { seq: 1 });
    assert!(matches!(next_line(cr, "APPLIED"), RigLine::Applied { .. }));
    assert!(matches!(next_line(cr, "WATCHDOG"), RigLine::Watchdog { .. }));
    assert!(matches!(next_line(cr, "APPLIED zeros"), RigLine::Applied { counts, .. } if counts == [0; 16]));
    // Once per silence: nothing more during three more periods.
    assert_eq!(c.recv_timeout(Duration::from_millis(900)), None);
    let seq = c.send_ping().unwrap();
    assert!(matches!(next_line(cr, "PONG"), RigLine::Pong { seq: s, .. } if s == seq));
    // Re-armed; outputs already zero, so WATCHDOG alone.
    assert!(matches!(next_line(cr, "WATCHDOG"), RigLine::Watchdog { .. }));
    assert_eq!(c.recv_timeout(Duration::from_millis(400)), None);
}

#[test]
fn client_reconnects_when_the_rig_comes_back() {
    let rig = Rig::start("127.0.0.1:0", FirmwareOptions::default());
    let addr = rig.line_addr;
    let c = ActuatorClient::spawn_with(Transport::Tcp(addr.to_string()), fast());
    let cr = |d| c.recv_timeout(d);
    assert!(is_hello(&next_line(cr, "HELLO")));
    drop(rig);
    expect_event(cr, "Lost", |e| matches!(e, RigEvent::Lost { .. }));
    let deadline = Instant::now() + WAIT;
    while c.is_connected() {
        assert!(Instant::now() < deadline);
        thread::sleep(Duration::from_millis(5));
    }
    assert!(matches!(c.send_ping(), Err(LinkError::NotConnected)));
    // Same port again (std sets SO_REUSEADDR on Unix listeners).
    let _rig = Rig::start(&addr.to_string(), FirmwareOptions::default());
    expect_event(cr, "Connected", |e| *e == RigEvent::Connected);
    assert!(is_hello(&next_line(cr, "HELLO again")));
    let seq = c.send_ping().unwrap();
    assert!(matches!(next_line(cr, "PONG"), RigLine::Pong { seq: s, .. } if s == seq));
}

#[test]
fn client_reports_malformed_rig_lines_and_keeps_the_link() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let c = ActuatorClient::spawn_with(Transport::Tcp(listener.local_addr().unwrap().to_string()), fast());
    let (mut s, _) = listener.accept().unwrap();
    let mut junk = b"BANANA 1\nAPPLIED 5 1 2\n".to_vec();
    junk.extend_from_slice(&[b'q'; 400]);
    junk.extend_from_slice(b"\nOK 1\r\n");
    s.write_all(&junk).unwrap();
    let mut got = Vec::new();
    let deadline = Instant::now() + WAIT;
    while got.len() < 4 && Instant::now() < deadline {
        match c.recv_timeout(Duration::from_millis(50)) {
            Some(RigEvent::Connected) | None => {}
            Some(e) => got.push(e),
        }
    }
    assert!(matches!(&got[0], RigEvent::Malformed { text, .. } if text == "BANANA 1"));
    assert!(
        matches!(&got[1], RigEvent::Malformed { text, reason } if text == "APPLIED 5 1 2" && reason.contains("malformed"))
    );
    assert!(matches!(&got[2], RigEvent::Malformed { reason, .. } if reason.contains("too long")));
    assert!(matches!(&got[3], RigEvent::Line { line: RigLine::Ok { seq: 1 }, .. }));
    assert!(c.is_connected());
}

#[test]
fn tap_broadcasts_to_every_client_and_ignores_their_input() {
    let hello = RigLine::Hello { firmware: "tap-test".into(), n_channels: 16 };
    let tap = TapServer::bind("127.0.0.1:0", hello.clone()).unwrap();
    let a = TapClient::spawn_with(tap.local_addr().to_string(), fast());
    let b = TapClient::spawn_with(tap.local_addr().to_string(), fast());
    let mut raw = TcpStream::connect(tap.local_addr()).unwrap();
    raw.set_read_timeout(Some(WAIT)).unwrap();
    let mut raw_r = LineReader::new(raw.try_clone().unwrap());
    for (name, c) in [("a", &a), ("b", &b)] {
        assert_eq!(next_line(|d| c.recv_timeout(d), name), hello);
    }
    assert_eq!(read_rig_line(&mut raw_r), hello);
    let deadline = Instant::now() + WAIT;
    while tap.n_clients() < 3 {
        assert!(Instant::now() < deadline, "tap has {} clients", tap.n_clients());
        thread::sleep(Duration::from_millis(5));
    }
    // Input is ignored: no ERR comes back, and the tap keeps serving.
    raw.write_all(b"PWM 1 0 0 0\nSTOP 2\ngarbage\n").unwrap();
    let lines = [RigLine::Applied { rig_ms: 10, counts: ramp() }, RigLine::Watchdog { rig_ms: 2010 }];
    for l in &lines {
        tap.broadcast(l);
    }
    for (name, c) in [("a", &a), ("b", &b)] {
        for l in &lines {
            assert_eq!(&next_line(|d| c.recv_timeout(d), name), l);
        }
    }
    for l in &lines {
        assert_eq!(&read_rig_line(&mut raw_r), l);
    }
}

/// A client that joins late learns the commands in force: after HELLO it
/// gets the last APPLIED broadcast (the tap reports changes only, and a rig
/// whose commands hold still would otherwise never tell it).
#[test]
fn tap_sends_the_last_applied_line_to_a_late_client() {
    let hello = RigLine::Hello { firmware: "tap-test".into(), n_channels: 16 };
    let tap = TapServer::bind("127.0.0.1:0", hello.clone()).unwrap();
    let first = RigLine::Applied { rig_ms: 10, counts: ramp() };
    let last = RigLine::Applied { rig_ms: 20, counts: [7; 16] };
    tap.broadcast(&first);
    tap.broadcast(&RigLine::Watchdog { rig_ms: 15 });
    tap.broadcast(&last);
    let late = TapClient::spawn_with(tap.local_addr().to_string(), fast());
    assert_eq!(next_line(|d| late.recv_timeout(d), "late"), hello);
    assert_eq!(next_line(|d| late.recv_timeout(d), "late"), last);
}

#[test]
fn tap_client_never_writes_a_byte() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let tap = TapClient::spawn_with(listener.local_addr().unwrap().to_string(), fast());
    let (mut s, _) = listener.accept().unwrap();
    s.write_all(b"HELLO fake 16\nAPPLIED 1 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0\n").unwrap();
    assert!(is_hello(&next_line(|d| tap.recv_timeout(d), "HELLO")));
    assert!(matches!(next_line(|d| tap.recv_timeout(d), "APPLIED"), RigLine::Applied { .. }));
    tap.shutdown();
    // After the client is gone, everything it ever sent is readable: nothing.
    s.set_read_timeout(Some(WAIT)).unwrap();
    let mut sent = Vec::new();
    s.read_to_end(&mut sent).unwrap();
    assert!(sent.is_empty(), "the tap client wrote {sent:?}");
}

#[test]
fn sending_without_a_link_is_an_error() {
    let dead = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap();
    let c = ActuatorClient::spawn_with(Transport::Tcp(dead.to_string()), fast());
    assert!(matches!(c.send_ping(), Err(LinkError::NotConnected)));
    assert!(matches!(c.send_pwm(&[0; 16]), Err(LinkError::NotConnected)));
}

#[test]
fn transports_parse_from_strings() {
    let serial = |p: &str| Transport::Serial { path: p.into(), baud: 115_200 };
    assert_eq!(parse_transport("serial:/dev/ttyACM0"), serial("/dev/ttyACM0"));
    assert_eq!(parse_transport("/dev/ttyUSB1"), serial("/dev/ttyUSB1"));
    assert_eq!(parse_transport("serial:COM3"), serial("COM3"));
    assert_eq!(parse_transport("127.0.0.1:5996"), Transport::Tcp("127.0.0.1:5996".into()));
    assert_eq!(parse_transport("tcp:rig.local:5996"), Transport::Tcp("rig.local:5996".into()));
}

#[test]
fn a_missing_serial_device_is_retried_not_fatal() {
    let c = ActuatorClient::spawn_with(parse_transport("/dev/rig-link-test-no-such-device"), fast());
    assert_eq!(c.recv_timeout(Duration::from_millis(100)), None);
    assert!(!c.is_connected());
    assert!(matches!(c.send_stop(), Err(LinkError::NotConnected)));
}
