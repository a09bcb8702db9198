//! The actuator line protocol: exact wire text of every line, the parser's answers to
//! every kind of bad line (seq and one-word reason as the spec says), and the line
//! framing (256-byte limit, '\r\n', resynchronization, non-UTF-8, chunked input).

#![allow(clippy::unwrap_used)]

use rig_link::actuator_wire::{
    HostLine, LineReadError, LineReader, MAX_LINE, RigLine, parse_host_line, parse_rig_line,
};
use std::io::{self, Cursor, Read};

fn counts(f: impl Fn(usize) -> i16) -> [i16; 16] {
    std::array::from_fn(f)
}

fn pwm_text(seq: &str, vals: &[&str]) -> String {
    format!("PWM {seq} {}", vals.join(" "))
}

#[test]
fn host_lines_have_the_spec_wire_text_and_parse_back() {
    let c = counts(|i| (i as i16 - 8) * 500);
    let cases = [
        (
            HostLine::Pwm { seq: 42, counts: c },
            "PWM 42 -4000 -3500 -3000 -2500 -2000 -1500 -1000 -500 0 500 1000 1500 2000 2500 3000 3500",
        ),
        (HostLine::Stop { seq: 0 }, "STOP 0"),
        (HostLine::Ping { seq: u32::MAX }, "PING 4294967295"),
        (
            HostLine::Fault {
                seq: 7,
                kind: "peltier_stuck".into(),
                channel: 3,
                magnitude: 1200.0,
                duration_s: 2.5,
            },
            "FAULT 7 peltier_stuck 3 1200 2.5",
        ),
    ];
    for (line, text) in cases {
        assert_eq!(line.to_string(), text);
        assert_eq!(parse_host_line(text).unwrap(), line);
        assert_eq!(parse_host_line(&format!("{text}\r")).unwrap(), line, "trailing \\r is ignored");
    }
}

#[test]
fn fault_nan_and_inf_are_written_and_read_as_words() {
    let line = HostLine::Fault {
        seq: 1,
        kind: "disturbance".into(),
        channel: -1,
        magnitude: f64::NAN,
        duration_s: f64::INFINITY,
    };
    assert_eq!(line.to_string(), "FAULT 1 disturbance -1 nan inf");
    match parse_host_line("FAULT 1 disturbance -1 nan inf").unwrap() {
        HostLine::Fault { magnitude, duration_s, channel, .. } => {
            assert!(magnitude.is_nan());
            assert_eq!(duration_s, f64::INFINITY);
            assert_eq!(channel, -1);
        }
        other => panic!("{other:?}"),
    }
    // Tiny and huge values survive the round trip exactly.
    for x in [1e-7, 0.1, 123456.789, 1e300] {
        let l =
            HostLine::Fault { seq: 2, kind: "camera_bias".into(), channel: 0, magnitude: x, duration_s: x };
        assert_eq!(parse_host_line(&l.to_string()).unwrap(), l);
    }
}

#[test]
fn rig_lines_have_the_spec_wire_text_and_parse_back() {
    let cases = [
        (RigLine::Ok { seq: 5 }, "OK 5".to_string()),
        (RigLine::Err { seq: 0, reason: "malformed".into() }, "ERR 0 malformed".to_string()),
        (RigLine::Pong { seq: 9, rig_ms: 123_456 }, "PONG 9 123456".to_string()),
        (
            RigLine::Applied { rig_ms: 17, counts: counts(|i| i as i16) },
            format!("APPLIED 17 {}", (0..16).map(|i| i.to_string()).collect::<Vec<_>>().join(" ")),
        ),
        (RigLine::Watchdog { rig_ms: u32::MAX }, "WATCHDOG 4294967295".to_string()),
        (
            RigLine::Hello { firmware: "plate-rig-1.2".into(), n_channels: 16 },
            "HELLO plate-rig-1.2 16".to_string(),
        ),
    ];
    for (line, text) in cases {
        assert_eq!(line.to_string(), text);
        assert_eq!(parse_rig_line(&text).unwrap(), line);
    }
}

/// (line, seq expected in the ERR, reason expected)
fn bad_host_lines() -> Vec<(String, u32, &'static str)> {
    let ok16: Vec<&str> = vec!["0"; 16];
    let mut v: Vec<(String, u32, &'static str)> = vec![
        ("".into(), 0, "malformed"),
        ("   ".into(), 0, "malformed"),
        ("garbage".into(), 0, "unknown_verb"),
        ("pwm 1 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0".into(), 0, "unknown_verb"),
        ("HELLO x 16".into(), 0, "unknown_verb"),
        ("\u{1b}[A".into(), 0, "unknown_verb"),
        ("PWM".into(), 0, "malformed"),
        ("PING".into(), 0, "malformed"),
        ("STOP".into(), 0, "malformed"),
        ("PING x".into(), 0, "malformed"),
        ("PING -1".into(), 0, "malformed"),
        ("PING +1".into(), 0, "malformed"),
        ("PING 4294967296".into(), 0, "malformed"),
        ("PING 1.0".into(), 0, "malformed"),
        ("PING 1 2".into(), 0, "malformed"),
        ("STOP 3 now".into(), 0, "malformed"),
        (pwm_text("x", &ok16), 0, "malformed"),
    ];
    // Wrong number of values: answered with seq 0 although the seq is readable.
    for n in [0, 1, 15, 17, 32] {
        v.push((pwm_text("12", &vec!["1"; n]), 0, "malformed"));
    }
    // Not integers.
    for bad in ["1.5", "1e3", "+5", "--5", "0x10", "five", "-", "5-"] {
        let mut vals = ok16.clone();
        vals[7] = bad;
        v.push((pwm_text("13", &vals), 0, "malformed"));
    }
    // Out of range: well formed, so answered with the line's seq.
    for bad in ["4001", "-4001", "32768", "-99999999999999999999999"] {
        let mut vals = ok16.clone();
        vals[15] = bad;
        v.push((pwm_text("14", &vals), 14, "out_of_range"));
    }
    // Malformed wins over out of range.
    let mut vals = ok16.clone();
    vals[0] = "5000";
    vals[1] = "x";
    v.push((pwm_text("15", &vals), 0, "malformed"));
    // FAULT lines.
    v.extend([
        ("FAULT 3 peltier_open 0 nan".to_string(), 0, "malformed"),
        ("FAULT 3 Peltier_Open 0 nan inf".to_string(), 0, "malformed"),
        ("FAULT 3 peltier_open zero nan inf".to_string(), 0, "malformed"),
        ("FAULT 3 peltier_open 0 big inf".to_string(), 0, "malformed"),
        ("FAULT 3 peltier_open 16 nan inf".to_string(), 3, "out_of_range"),
        ("FAULT 3 peltier_open -2 nan inf".to_string(), 3, "out_of_range"),
        ("FAULT 3 peltier_open 0 inf inf".to_string(), 3, "out_of_range"),
        ("FAULT 3 peltier_open 0 1 -1".to_string(), 3, "out_of_range"),
        ("FAULT 3 peltier_open 0 1 nan".to_string(), 3, "out_of_range"),
    ]);
    v
}

#[test]
fn every_bad_host_line_gets_the_specified_seq_and_reason() {
    for (line, seq, reason) in bad_host_lines() {
        match parse_host_line(&line) {
            Err(e) => {
                assert_eq!((e.seq, e.reason), (seq, reason), "line {line:?}: {e}");
                assert_eq!(e.to_reply(), RigLine::Err { seq, reason: reason.into() });
                assert!(!e.detail.is_empty());
            }
            Ok(l) => panic!("line {line:?} parsed as {l:?}"),
        }
    }
}

#[test]
fn spacing_is_lenient_and_limits_are_inclusive() {
    let l = parse_host_line("  PWM\t8  4000 -4000 0 0 0 0 0 0 0 0 0 0 0 0 0 -0  ").unwrap();
    let mut c = [0; 16];
    c[0] = 4000;
    c[1] = -4000;
    assert_eq!(l, HostLine::Pwm { seq: 8, counts: c });
    assert_eq!(parse_host_line("PING 007").unwrap(), HostLine::Ping { seq: 7 });
}

#[test]
fn bad_rig_lines_are_rejected() {
    for line in [
        "",
        "OK",
        "OK x",
        "OK 1 2",
        "ERR 1",
        "ERR 1 two words",
        "PONG 1",
        "APPLIED 5 1 2 3",
        "APPLIED 5 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 4001",
        "WATCHDOG",
        "HELLO fw",
        "HELLO fw sixteen",
        "BANANA 1",
    ] {
        assert!(parse_rig_line(line).is_err(), "{line:?} parsed");
    }
}

// ------------------------------------------------------------------ framing

fn read_all<R: Read>(r: &mut LineReader<R>) -> Vec<Result<String, String>> {
    let mut out = Vec::new();
    loop {
        match r.next_line() {
            Ok(None) => return out,
            Ok(Some(l)) => out.push(Ok(l)),
            Err(LineReadError::Io(e)) => panic!("io error {e}"),
            Err(e) => out.push(Err(e.reason().unwrap().to_string())),
        }
    }
}

/// A reader that hands out at most `chunk` bytes per call, and a WouldBlock between chunks.
struct Trickle {
    data: Vec<u8>,
    pos: usize,
    chunk: usize,
    block_next: bool,
}

impl Read for Trickle {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if std::mem::replace(&mut self.block_next, false) {
            return Err(io::ErrorKind::WouldBlock.into());
        }
        self.block_next = true;
        let n = self.chunk.min(buf.len()).min(self.data.len() - self.pos);
        buf[..n].copy_from_slice(&self.data[self.pos..self.pos + n]);
        self.pos += n;
        Ok(n)
    }
}

fn sample_stream() -> (Vec<u8>, Vec<Result<String, String>>) {
    let mut data = Vec::new();
    data.extend_from_slice(b"PING 1\r\n");
    data.extend_from_slice(&[b'A'; 300]);
    data.extend_from_slice(b"\nPING 2\n");
    data.extend_from_slice(&[b'x'; 255]);
    data.extend_from_slice(b"\n");
    data.extend_from_slice(&[b'y'; 254]);
    data.extend_from_slice(b"\r\n");
    data.extend_from_slice(&[b'z'; 255]);
    data.extend_from_slice(b"\r\n");
    data.extend_from_slice(b"\xff\xfePING 3\n\nPING 4\nunterminated");
    let expected = vec![
        Ok("PING 1".to_string()),
        Err("too_long".to_string()),
        Ok("PING 2".to_string()),
        Ok("x".repeat(255)),
        Ok("y".repeat(254)),
        Err("too_long".to_string()),
        Err("not_utf8".to_string()),
        Ok(String::new()),
        Ok("PING 4".to_string()),
    ];
    (data, expected)
}

#[test]
fn framing_strips_cr_rejects_overlong_and_non_utf8_and_resyncs() {
    let (data, expected) = sample_stream();
    assert_eq!(read_all(&mut LineReader::new(Cursor::new(data))), expected);
}

#[test]
fn framing_is_the_same_whatever_the_chunking_and_survives_would_block() {
    let (data, expected) = sample_stream();
    for chunk in [1, 2, 7, 255, 256, 257, 1000] {
        let mut r = LineReader::new(Trickle { data: data.clone(), pos: 0, chunk, block_next: false });
        let mut out = Vec::new();
        loop {
            match r.next_line() {
                Ok(None) => break,
                Ok(Some(l)) => out.push(Ok(l)),
                Err(LineReadError::Io(e)) => assert_eq!(e.kind(), io::ErrorKind::WouldBlock),
                Err(e) => out.push(Err(e.reason().unwrap().to_string())),
            }
        }
        assert_eq!(out, expected, "chunk {chunk}");
    }
}

#[test]
fn an_overlong_line_is_reported_once_however_long() {
    let mut data = vec![b'9'; 100_000];
    data.extend_from_slice(b"\nOK 1\n");
    let mut r = LineReader::new(Cursor::new(data));
    match r.next_line() {
        Err(LineReadError::TooLong { len }) => assert!(len >= MAX_LINE, "len {len}"),
        other => panic!("{other:?}"),
    }
    assert_eq!(r.next_line().unwrap().as_deref(), Some("OK 1"));
    assert!(r.next_line().unwrap().is_none());
}

#[test]
fn the_limit_counts_cr_and_newline() {
    // 255 bytes + '\n' = 256: fits. 254 + "\r\n" = 256: fits. 255 + "\r\n" = 257: too long.
    let fits = [vec![b'a'; 255], b"\n".to_vec()].concat();
    let fits_cr = [vec![b'a'; 254], b"\r\n".to_vec()].concat();
    let over = [vec![b'a'; 255], b"\r\n".to_vec()].concat();
    assert!(LineReader::new(Cursor::new(fits)).next_line().unwrap().is_some());
    assert!(LineReader::new(Cursor::new(fits_cr)).next_line().unwrap().is_some());
    assert!(matches!(
        LineReader::new(Cursor::new(over)).next_line(),
        Err(LineReadError::TooLong { len: 257 })
    ));
}
