//! The camera stream: codec round trip and every rejection; the reconnecting client
//! against servers that misbehave (close at any byte, send garbage), its backoff,
//! frame-id gap accounting across the u32 wrap, and newest-frame semantics; the
//! camera server's one-frame slot per client.

#![allow(clippy::unwrap_used)]

use rig_link::camera_client::{CameraClient, CameraClientOptions, CameraEvent, CameraStats};
use rig_link::camera_wire::{FrameError, HEADER_LEN, MAGIC, WireFrame, encode, flags, read_frame};
use rig_link::server::CameraServer;
use std::io::{Cursor, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::{Mutex, Once};
use std::thread;
use std::time::{Duration, Instant};

// ------------------------------------------------------------------ test logger

static LOG: Mutex<Vec<String>> = Mutex::new(Vec::new());

struct Capture;
impl log::Log for Capture {
    fn enabled(&self, _: &log::Metadata) -> bool {
        true
    }
    fn log(&self, r: &log::Record) {
        LOG.lock().unwrap().push(format!("{} {}", r.level(), r.args()));
    }
    fn flush(&self) {}
}

fn capture_logs() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        log::set_logger(&Capture).unwrap();
        log::set_max_level(log::LevelFilter::Debug);
    });
}

fn logged(needle_a: &str, needle_b: &str) -> bool {
    LOG.lock().unwrap().iter().any(|l| l.starts_with("WARN") && l.contains(needle_a) && l.contains(needle_b))
}

// ------------------------------------------------------------------ helpers

fn frame(id: u32, w: u16, h: u16) -> WireFrame {
    let n = usize::from(w) * usize::from(h);
    WireFrame {
        width: w,
        height: h,
        frame_id: id,
        t_capture_us: 1_000_000 + u64::from(id) * 111_111,
        flags: flags::TELEMETRY_VALID | flags::FFC_FINISHED,
        fpa_temp_ck: 30_415,
        pixels: (0..n)
            .map(|i| (i as u16).wrapping_mul(7).wrapping_add(id as u16).wrapping_add(29_315))
            .collect(),
    }
}

fn bytes_of(f: &WireFrame) -> Vec<u8> {
    let mut v = Vec::new();
    encode(f, &mut v);
    v
}

fn fast_opts() -> CameraClientOptions {
    CameraClientOptions {
        connect_timeout: Duration::from_secs(2),
        read_timeout: Duration::from_secs(5),
        backoff_min: Duration::from_millis(10),
        backoff_max: Duration::from_millis(40),
    }
}

/// Polls `cond` on the client's stats until it holds or 10 s pass.
fn wait_stats(c: &CameraClient, what: &str, cond: impl Fn(&CameraStats) -> bool) -> CameraStats {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let s = c.stats();
        if cond(&s) {
            return s;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}; stats {s:?}");
        thread::sleep(Duration::from_millis(5));
    }
}

// ------------------------------------------------------------------ codec

#[test]
fn header_layout_matches_the_spec_table() {
    let f = frame(0x0403_0201, 2, 1);
    let b = bytes_of(&f);
    assert_eq!(b.len(), HEADER_LEN + 4);
    assert_eq!(&b[0..4], b"PLT1");
    assert_eq!(&b[4..6], &[2, 0]);
    assert_eq!(&b[6..8], &[1, 0]);
    assert_eq!(&b[8..12], &[1, 2, 3, 4]);
    assert_eq!(&b[12..20], &f.t_capture_us.to_le_bytes());
    assert_eq!(&b[20..22], &(flags::TELEMETRY_VALID | flags::FFC_FINISHED).to_le_bytes());
    assert_eq!(&b[22..24], &30_415u16.to_le_bytes());
    assert_eq!(&b[24..26], &f.pixels[0].to_le_bytes());
}

#[test]
fn frames_round_trip_back_to_back() {
    let frames = [frame(7, 80, 60), frame(8, 1, 1), frame(u32::MAX, 1024, 3)];
    let mut buf = Vec::new();
    for f in &frames {
        encode(f, &mut buf);
    }
    let mut r = Cursor::new(buf);
    for f in &frames {
        assert_eq!(&read_frame(&mut r).unwrap(), f);
    }
    assert!(matches!(read_frame(&mut r), Err(FrameError::Closed)));
}

#[test]
fn encode_always_writes_w_times_h_pixels() {
    let mut short = frame(1, 3, 2);
    short.pixels.truncate(4);
    let mut long = frame(2, 3, 2);
    long.pixels.push(9);
    for f in [short, long] {
        let got = read_frame(&mut Cursor::new(bytes_of(&f))).unwrap();
        assert_eq!(got.pixels.len(), 6);
        assert_eq!(got.pixels[..4], f.pixels[..4]);
    }
}

#[test]
fn wrong_magic_is_rejected_with_the_bytes_found() {
    let mut b = bytes_of(&frame(1, 2, 2));
    b[0..4].copy_from_slice(b"PLT2");
    match read_frame(&mut Cursor::new(b)) {
        Err(e @ FrameError::BadMagic { found }) => {
            assert_eq!(&found, b"PLT2");
            assert!(e.is_rejection());
            let msg = e.to_string();
            assert!(msg.contains("byte 0") && msg.contains("PLT2"), "{msg}");
        }
        other => panic!("expected BadMagic, got {other:?}"),
    }
}

#[test]
fn zero_and_oversized_dimensions_are_rejected() {
    for (w, h) in [(0, 60), (80, 0), (0, 0), (1025, 60), (80, 1025), (u16::MAX, u16::MAX)] {
        let mut b = bytes_of(&frame(1, 1, 1));
        b[4..6].copy_from_slice(&u16::to_le_bytes(w));
        b[6..8].copy_from_slice(&u16::to_le_bytes(h));
        match read_frame(&mut Cursor::new(b)) {
            Err(FrameError::BadSize { width, height }) => assert_eq!((width, height), (w, h)),
            other => panic!("{w}x{h}: expected BadSize, got {other:?}"),
        }
    }
    // The limits themselves are accepted.
    for (w, h) in [(1, 1), (1024, 1), (1, 1024)] {
        assert!(read_frame(&mut Cursor::new(bytes_of(&frame(1, w, h)))).is_ok(), "{w}x{h}");
    }
}

#[test]
fn truncation_at_any_offset_says_where() {
    let f = frame(3, 4, 3);
    let b = bytes_of(&f);
    let total = b.len();
    for cut in [1, 2, 3, 4, 5, 8, 12, 20, 23, 24, 25, 26, total - 1] {
        match read_frame(&mut Cursor::new(&b[..cut])) {
            Err(FrameError::Truncated { offset, expected }) => {
                assert_eq!(offset, cut, "cut at {cut}");
                assert_eq!(expected, if cut < HEADER_LEN { HEADER_LEN } else { total }, "cut at {cut}");
            }
            other => panic!("cut at {cut}: expected Truncated, got {other:?}"),
        }
    }
    assert!(matches!(read_frame(&mut Cursor::new(&b[..0])), Err(FrameError::Closed)));
}

#[test]
fn io_errors_are_passed_on() {
    struct Broken;
    impl Read for Broken {
        fn read(&mut self, _: &mut [u8]) -> std::io::Result<usize> {
            Err(std::io::Error::new(std::io::ErrorKind::ConnectionReset, "reset"))
        }
    }
    assert!(matches!(read_frame(&mut Broken), Err(FrameError::Io(_))));
}

// ------------------------------------------------------------------ client

#[test]
fn client_survives_a_server_that_closes_at_any_byte() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let f_len = frame(0, 8, 6).encoded_len();
    let cuts = [0, 1, 3, 4, 7, 23, 24, 25, f_len / 2, f_len - 1];
    let server = thread::spawn(move || {
        for (k, &cut) in cuts.iter().enumerate() {
            let (mut s, _) = listener.accept().unwrap();
            // One whole frame, then the next one cut short, then close.
            let _ = s.write_all(&bytes_of(&frame(100 * k as u32, 8, 6)));
            let _ = s.write_all(&bytes_of(&frame(100 * k as u32 + 1, 8, 6))[..cut]);
        }
        // Finally a well-behaved connection.
        let (mut s, _) = listener.accept().unwrap();
        let _ = s.write_all(&bytes_of(&frame(5000, 8, 6)));
        thread::sleep(Duration::from_secs(30));
    });
    let c = CameraClient::spawn(addr, fast_opts());
    let n = cuts.len() as u64;
    let s = wait_stats(&c, "all connections", |s| s.frames == n + 1 && s.connected);
    assert_eq!(s.connects, n + 1);
    assert_eq!(s.lost, n, "each cut connection counts as lost");
    assert_eq!(s.rejected, 0, "a truncation is a loss, not a protocol violation");
    // The events keep connection numbers increasing and end with the last good frame.
    let mut last_conn = 0;
    let mut last_frame = None;
    while let Some(ev) = c.recv_timeout(Duration::from_millis(50)) {
        match ev {
            CameraEvent::Connected { connection } => {
                assert_eq!(connection, last_conn + 1);
                last_conn = connection;
            }
            CameraEvent::Frame(rf) => {
                assert_eq!(rf.connection, last_conn);
                last_frame = Some(rf.frame.frame_id);
            }
            CameraEvent::Lost { .. } => {}
        }
    }
    assert_eq!(last_conn, n + 1);
    assert_eq!(last_frame, Some(5000));
    c.shutdown();
    drop(server);
}

#[test]
fn client_rejects_garbage_logs_it_and_backs_off() {
    capture_logs();
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let mut bad_size = bytes_of(&frame(1, 2, 2));
    bad_size[4..6].copy_from_slice(&0u16.to_le_bytes());
    let mut too_big = bytes_of(&frame(1, 2, 2));
    too_big[6..8].copy_from_slice(&2000u16.to_le_bytes());
    let garbage: Vec<Vec<u8>> =
        vec![b"GET / HTTP/1.0\r\n\r\n".to_vec(), bad_size, too_big, vec![0xff; 64], vec![0; 24]];
    let n = garbage.len();
    let server = thread::spawn(move || {
        let mut accepted = Vec::new();
        let mut open = Vec::new();
        for g in &garbage {
            let (mut s, _) = listener.accept().unwrap();
            accepted.push(Instant::now());
            let _ = s.write_all(g);
            // Keep it open: the client must close on its own, not wait for EOF.
            open.push(s);
        }
        accepted
    });
    let opts = CameraClientOptions {
        backoff_min: Duration::from_millis(20),
        backoff_max: Duration::from_millis(160),
        ..fast_opts()
    };
    let c = CameraClient::spawn(addr.clone(), opts);
    let accepted = server.join().unwrap();
    let s = wait_stats(&c, "all rejections", |s| s.rejected == n as u64);
    assert_eq!(s.frames, 0);
    assert!(s.connects >= n as u64);
    // Backoff doubles after each failure (20, 40, 80, 160 ms): gaps are at least that.
    for (i, min_ms) in [20u64, 40, 80, 160].iter().enumerate() {
        let gap = accepted[i + 1] - accepted[i];
        assert!(gap >= Duration::from_millis(*min_ms), "gap {i} is {gap:?}, backoff {min_ms} ms");
    }
    assert!(logged(&addr, "bad magic at byte 0"), "no warn line naming {addr} and the bad magic");
    assert!(logged(&addr, "bad size"), "no warn line naming {addr} and the bad size");
    let mut lost = 0;
    while let Some(ev) = c.recv_timeout(Duration::from_millis(20)) {
        if let CameraEvent::Lost { reason } = ev {
            assert!(reason.contains("rejected"), "{reason}");
            lost += 1;
        }
    }
    assert!(lost >= n);
}

#[test]
fn client_counts_frame_id_gaps_across_the_wrap() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let m = u32::MAX;
    // (id, gap expected before it)
    let plan: Vec<(u32, u32)> =
        vec![(m - 2, 0), (m - 1, 0), (m, 0), (0, 0), (1, 0), (5, 3), (m - 1, 0), (2, 3), (2, 0), (3, 0)];
    let ids: Vec<u32> = plan.iter().map(|p| p.0).collect();
    let server = thread::spawn(move || {
        let (mut s, _) = listener.accept().unwrap();
        for id in ids {
            s.write_all(&bytes_of(&frame(id, 4, 4))).unwrap();
        }
        thread::sleep(Duration::from_secs(30));
    });
    let c = CameraClient::spawn(addr, fast_opts());
    let s = wait_stats(&c, "all frames", |s| s.frames == plan.len() as u64);
    // m-1 after 5 is behind (more than 2^31 ahead); 2 after 2 is a repeat.
    assert_eq!(s.ids_skipped, 3 + 3);
    assert_eq!(s.ids_backwards, 2);
    // Whatever frames the consumer gets, together they carry every gap on the
    // wire: a frame replaced unread passes its gap on to the newer one.
    let (mut seen, mut skipped) = (0, 0);
    while let Some(ev) = c.recv_timeout(Duration::from_millis(20)) {
        if let CameraEvent::Frame(rf) = ev {
            skipped += u64::from(rf.ids_skipped);
            seen += 1;
        }
    }
    assert!(seen >= 1);
    assert_eq!(skipped, s.ids_skipped, "gaps lost with superseded frames");
    drop(server);
}

#[test]
fn slow_consumer_gets_the_newest_frame_not_a_backlog() {
    let server = CameraServer::bind("127.0.0.1:0").unwrap();
    let c = CameraClient::spawn(server.local_addr().to_string(), fast_opts());
    match c.recv_timeout(Duration::from_secs(10)) {
        Some(CameraEvent::Connected { connection: 1 }) => {}
        other => panic!("expected Connected, got {other:?}"),
    }
    let deadline = Instant::now() + Duration::from_secs(10);
    while server.n_clients() < 1 {
        assert!(Instant::now() < deadline, "server never saw the client");
        thread::sleep(Duration::from_millis(5));
    }
    // Each frame reaches the client thread before the next is published (so the server
    // skips none), while the consumer reads nothing.
    // Every other id is missing on the wire (a camera host that dropped them).
    let n = 50u64;
    for k in 0..n {
        server.publish(&frame(2 * k as u32, 80, 60));
        wait_stats(&c, "the frame just published", |s| s.frames == k + 1);
    }
    assert_eq!(server.frames_skipped(), 0);
    assert_eq!(c.stats().superseded, n - 1, "all but the newest were replaced unread");
    match c.recv_timeout(Duration::from_secs(1)) {
        Some(CameraEvent::Frame(rf)) => {
            assert_eq!(rf.frame.frame_id, 2 * (n as u32 - 1));
            assert_eq!(rf.connection, 1);
            // Lost ids: the n - 1 superseded frames and the n - 1 never sent.
            assert_eq!(u64::from(rf.ids_skipped), n - 1, "the gaps before the superseded frames");
        }
        other => panic!("expected the newest frame, got {other:?}"),
    }
    assert_eq!(c.recv_timeout(Duration::from_millis(100)), None, "no backlog behind the newest frame");
}

#[test]
fn server_skips_frames_for_a_client_that_does_not_read() {
    let server = CameraServer::bind("127.0.0.1:0").unwrap();
    let mut s = TcpStream::connect(server.local_addr()).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while server.n_clients() < 1 {
        assert!(Instant::now() < deadline, "server never saw the client");
        thread::sleep(Duration::from_millis(5));
    }
    // 20 frames of 2 MiB: far more than the socket buffers hold.
    let n = 20u32;
    for id in 0..n {
        server.publish(&frame(id, 1024, 1024));
    }
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut ids = Vec::new();
    while ids.last() != Some(&(n - 1)) {
        ids.push(read_frame(&mut s).unwrap().frame_id);
    }
    assert!(ids.len() < n as usize, "the slow client got every frame: {ids:?}");
    assert!(ids.windows(2).all(|w| w[0] < w[1]), "frames out of order: {ids:?}");
    assert!(server.frames_skipped() > 0);
}

#[test]
fn server_survives_clients_that_leave_mid_frame() {
    let server = CameraServer::bind("127.0.0.1:0").unwrap();
    let mut quitter = TcpStream::connect(server.local_addr()).unwrap();
    let c = CameraClient::spawn(server.local_addr().to_string(), fast_opts());
    let deadline = Instant::now() + Duration::from_secs(10);
    while server.n_clients() < 2 {
        assert!(Instant::now() < deadline, "server never saw both clients");
        thread::sleep(Duration::from_millis(5));
    }
    server.publish(&frame(1, 256, 256));
    let mut part = [0u8; 10];
    quitter.read_exact(&mut part).unwrap();
    assert_eq!(part[..4], MAGIC);
    drop(quitter);
    while server.n_clients() > 1 {
        assert!(Instant::now() < deadline, "server never noticed the quitter");
        thread::sleep(Duration::from_millis(5));
    }
    server.publish(&frame(2, 256, 256));
    wait_stats(&c, "frame 2", |s| s.frames >= 1);
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut last = None;
    while last != Some(2) {
        assert!(Instant::now() < deadline, "frame 2 never arrived");
        if let Some(CameraEvent::Frame(rf)) = c.recv_timeout(Duration::from_millis(50)) {
            last = Some(rf.frame.frame_id);
        }
    }
    assert_eq!(c.stats().lost, 0);
}

#[test]
fn client_shutdown_is_prompt_even_while_connected_to_a_silent_server() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let opts = CameraClientOptions { read_timeout: Duration::from_secs(60), ..fast_opts() };
    let c = CameraClient::spawn(addr, opts);
    let (_s, _) = listener.accept().unwrap();
    wait_stats(&c, "connection", |s| s.connected);
    let t0 = Instant::now();
    c.shutdown();
    assert!(t0.elapsed() < Duration::from_secs(5), "shutdown waited for the read timeout");
}

#[test]
fn client_keeps_retrying_an_address_nobody_listens_on() {
    // Bind then drop to get a port that (almost surely) refuses connections.
    let addr = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().to_string();
    let c = CameraClient::spawn(addr.clone(), fast_opts());
    thread::sleep(Duration::from_millis(100));
    assert_eq!(c.stats().connects, 0);
    let listener = TcpListener::bind(&addr).unwrap();
    let (mut s, _) = listener.accept().unwrap();
    s.write_all(&bytes_of(&frame(9, 2, 2))).unwrap();
    wait_stats(&c, "a frame after the server appeared", |s| s.frames == 1);
}
