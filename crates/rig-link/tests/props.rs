//! Property tests: no input makes the framing, the parsers, the codec or the firmware
//! panic, the framing's invariants hold on random bytes, and random frames and lines
//! round-trip through their wire form.

#![allow(clippy::unwrap_used)]

use proptest::prelude::*;
use rig_link::actuator_wire::{
    COMMAND_LIMIT, HostLine, LineReadError, LineReader, MAX_LINE, RigLine, parse_host_line, parse_rig_line,
};
use rig_link::camera_wire::{WireFrame, encode, read_frame};
use rig_link::firmware::{Firmware, FirmwareOptions};
use std::io::Cursor;

fn counts() -> impl Strategy<Value = [i16; 16]> {
    let l = COMMAND_LIMIT as i16;
    proptest::array::uniform16(-l..=l)
}

fn frames() -> impl Strategy<Value = WireFrame> {
    (1u16..=40, 1u16..=40, any::<u32>(), any::<u64>(), any::<u16>(), any::<u16>()).prop_flat_map(
        |(w, h, id, t, fl, fpa)| {
            proptest::collection::vec(any::<u16>(), usize::from(w) * usize::from(h)).prop_map(move |pixels| {
                WireFrame {
                    width: w,
                    height: h,
                    frame_id: id,
                    t_capture_us: t,
                    flags: fl,
                    fpa_temp_ck: fpa,
                    pixels,
                }
            })
        },
    )
}

/// Bytes biased towards line syntax, so that the parsers see near-misses, not only noise.
fn line_bytes() -> impl Strategy<Value = Vec<u8>> {
    let tok = prop_oneof![
        Just(b"PWM ".to_vec()),
        Just(b"STOP ".to_vec()),
        Just(b"PING ".to_vec()),
        Just(b"FAULT ".to_vec()),
        Just(b"4000 ".to_vec()),
        Just(b"-4001 ".to_vec()),
        Just(b"nan ".to_vec()),
        Just(b"\r\n".to_vec()),
        Just(b"\n".to_vec()),
        proptest::collection::vec(any::<u8>(), 0..300),
    ];
    proptest::collection::vec(tok, 0..40).prop_map(|v| v.concat())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn line_reader_never_panics_and_keeps_its_limits(data in line_bytes(), chunk in 1usize..600) {
        struct Chunks(Vec<u8>, usize, usize);
        impl std::io::Read for Chunks {
            fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
                let n = self.1.min(buf.len()).min(self.0.len() - self.2);
                buf[..n].copy_from_slice(&self.0[self.2..self.2 + n]);
                self.2 += n;
                Ok(n)
            }
        }
        let n_newlines = data.iter().filter(|&&b| b == b'\n').count();
        let mut r = LineReader::new(Chunks(data, chunk, 0));
        let mut results = 0;
        loop {
            match r.next_line() {
                Ok(None) => break,
                Ok(Some(l)) => {
                    prop_assert!(l.len() < MAX_LINE);
                    prop_assert!(!l.contains('\n'));
                    results += 1;
                    let _ = parse_host_line(&l);
                    let _ = parse_rig_line(&l);
                }
                Err(LineReadError::Io(e)) => prop_assert!(false, "io error {e}"),
                Err(_) => results += 1,
            }
            prop_assert!(results <= n_newlines + 1);
        }
    }

    #[test]
    fn parsers_and_firmware_never_panic(s in "\\PC{0,300}", t in any::<u32>()) {
        let _ = parse_host_line(&s);
        let _ = parse_rig_line(&s);
        let mut fw = Firmware::new(FirmwareOptions { accept_fault_lines: true, ..FirmwareOptions::default() });
        let out = fw.handle_line(&s, t);
        prop_assert!(!out.replies.is_empty());
        prop_assert!(fw.applied().iter().all(|c| c.unsigned_abs() <= COMMAND_LIMIT as u16));
    }

    #[test]
    fn read_frame_never_panics_on_random_bytes(data in proptest::collection::vec(any::<u8>(), 0..200)) {
        let _ = read_frame(&mut Cursor::new(data));
    }

    #[test]
    fn random_frames_round_trip(f in frames()) {
        let mut buf = Vec::new();
        encode(&f, &mut buf);
        prop_assert_eq!(buf.len(), f.encoded_len());
        prop_assert_eq!(read_frame(&mut Cursor::new(buf)).unwrap(), f);
    }

    #[test]
    fn random_lines_round_trip(seq in any::<u32>(), c in counts(), rig_ms in any::<u32>(),
                               mag in -1e6f64..1e6, dur in 0f64..1e6, ch in -1i32..16) {
        for l in [HostLine::Pwm { seq, counts: c }, HostLine::Stop { seq }, HostLine::Ping { seq },
                  HostLine::Fault { seq, kind: "peltier_degraded".into(), channel: ch, magnitude: mag, duration_s: dur }] {
            prop_assert!(l.to_string().len() < MAX_LINE);
            prop_assert_eq!(parse_host_line(&l.to_string()).unwrap(), l);
        }
        for l in [RigLine::Ok { seq }, RigLine::Pong { seq, rig_ms }, RigLine::Applied { rig_ms, counts: c },
                  RigLine::Watchdog { rig_ms }, RigLine::Err { seq, reason: "out_of_range".into() }] {
            prop_assert_eq!(parse_rig_line(&l.to_string()).unwrap(), l);
        }
    }
}
