//! The actuator link's line protocol (`spec/rig-protocol.md`, "Actuator link"):
//! typed lines in both directions, their exact wire text, strict parsers, and
//! [`LineReader`], the framing of a byte stream into lines.
//!
//! Parsing is strict where it matters for safety and lenient only about spacing:
//! tokens are separated by any run of ASCII spaces or tabs; verbs are upper case;
//! integers are decimal, with an optional `-` on signed values only (no `+`).
//! Errors follow the spec's split: a line that is malformed in any way (unknown
//! verb, unreadable seq, wrong number of values, not integers) is answered with
//! seq 0; a well-formed line with a value out of range is answered with its seq.

use std::fmt;
use std::io::{self, Read};

/// Longest line in bytes, including the `'\n'` (and a `'\r'` before it).
pub const MAX_LINE: usize = 256;
/// Number of actuator channels (Peltier modules).
pub const N_CHANNELS: usize = 16;
/// Largest magnitude of a command (12-bit PWM, signed by direction).
pub const COMMAND_LIMIT: i32 = 4000;
/// The emulator's default TCP port for the actuator link.
pub const DEFAULT_PORT: u16 = 5996;
/// The emulator's default TCP port for the tap.
pub const TAP_DEFAULT_PORT: u16 = 5997;

/// A line from the host to the rig.
#[derive(Debug, Clone, PartialEq)]
pub enum HostLine {
    /// `PWM <seq> <u0> ... <u15>`: set all 16 commands (-4000..=4000).
    Pwm {
        /// Sequence number chosen by the host.
        seq: u32,
        /// The 16 commands, in counts.
        counts: [i16; N_CHANNELS],
    },
    /// `STOP <seq>`: all commands to 0.
    Stop {
        /// Sequence number chosen by the host.
        seq: u32,
    },
    /// `PING <seq>`: liveness; answered with `PONG`.
    Ping {
        /// Sequence number chosen by the host.
        seq: u32,
    },
    /// Emulator extension, `FAULT <seq> <kind> <channel> <magnitude|nan> <duration_s|inf>`:
    /// inject a fault (see the crate docs). A real rig answers it `ERR 0 unknown_verb`.
    Fault {
        /// Sequence number chosen by the host.
        seq: u32,
        /// Fault kind, one word of `[a-z0-9_]` (the label vocabulary of `spec/recording.md`).
        kind: String,
        /// Channel 0..=15, or -1 for all / the whole plate.
        channel: i32,
        /// Kind-specific magnitude; NaN (`nan`) means the kind's default.
        magnitude: f64,
        /// Duration in seconds, >= 0; infinite (`inf`) for a permanent fault.
        duration_s: f64,
    },
}

/// A line from the rig to the host.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RigLine {
    /// `OK <seq>`: the line with this seq was applied.
    Ok {
        /// The seq of the line acknowledged.
        seq: u32,
    },
    /// `ERR <seq> <reason>`: refused (seq 0 if the line was malformed).
    Err {
        /// The seq of the line refused, 0 if it could not be read or the line was malformed.
        seq: u32,
        /// One word: `malformed`, `unknown_verb`, `out_of_range`, `too_long`, `not_utf8`,
        /// `another_controller`.
        reason: String,
    },
    /// `PONG <seq> <rig_ms>`: answer to `PING`.
    Pong {
        /// The seq of the `PING`.
        seq: u32,
        /// The rig's millisecond clock (wraps).
        rig_ms: u32,
    },
    /// `APPLIED <rig_ms> <u0> ... <u15>`: the commands now applied, sent on every change.
    Applied {
        /// The rig's millisecond clock (wraps).
        rig_ms: u32,
        /// The 16 commands now applied.
        counts: [i16; N_CHANNELS],
    },
    /// `WATCHDOG <rig_ms>`: host silent for the watchdog period; every command set to 0.
    Watchdog {
        /// The rig's millisecond clock (wraps).
        rig_ms: u32,
    },
    /// `HELLO <firmware> <n_channels>`: sent once when the link opens.
    Hello {
        /// Firmware name and version, one word.
        firmware: String,
        /// Number of channels the rig drives.
        n_channels: u32,
    },
}

/// Writes an f64 so that [`parse_host_line`] reads back the same value: `nan`, `inf`,
/// `-inf`, or Rust's shortest round-trip decimal.
fn write_f64(f: &mut fmt::Formatter<'_>, x: f64) -> fmt::Result {
    if x.is_nan() {
        f.write_str("nan")
    } else if x.is_infinite() {
        f.write_str(if x > 0.0 { "inf" } else { "-inf" })
    } else {
        write!(f, "{x}")
    }
}

fn write_counts(f: &mut fmt::Formatter<'_>, counts: &[i16; N_CHANNELS]) -> fmt::Result {
    for c in counts {
        write!(f, " {c}")?;
    }
    Ok(())
}

impl fmt::Display for HostLine {
    /// The wire text, without the trailing `'\n'`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            HostLine::Pwm { seq, counts } => {
                write!(f, "PWM {seq}")?;
                write_counts(f, counts)
            }
            HostLine::Stop { seq } => write!(f, "STOP {seq}"),
            HostLine::Ping { seq } => write!(f, "PING {seq}"),
            HostLine::Fault { seq, kind, channel, magnitude, duration_s } => {
                write!(f, "FAULT {seq} {kind} {channel} ")?;
                write_f64(f, *magnitude)?;
                f.write_str(" ")?;
                write_f64(f, *duration_s)
            }
        }
    }
}

impl fmt::Display for RigLine {
    /// The wire text, without the trailing `'\n'`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RigLine::Ok { seq } => write!(f, "OK {seq}"),
            RigLine::Err { seq, reason } => write!(f, "ERR {seq} {reason}"),
            RigLine::Pong { seq, rig_ms } => write!(f, "PONG {seq} {rig_ms}"),
            RigLine::Applied { rig_ms, counts } => {
                write!(f, "APPLIED {rig_ms}")?;
                write_counts(f, counts)
            }
            RigLine::Watchdog { rig_ms } => write!(f, "WATCHDOG {rig_ms}"),
            RigLine::Hello { firmware, n_channels } => write!(f, "HELLO {firmware} {n_channels}"),
        }
    }
}

impl HostLine {
    /// The host's sequence number of this line.
    pub fn seq(&self) -> u32 {
        match self {
            HostLine::Pwm { seq, .. }
            | HostLine::Stop { seq }
            | HostLine::Ping { seq }
            | HostLine::Fault { seq, .. } => *seq,
        }
    }
}

/// Why a line was refused: the seq to answer with, a one-word reason and a detail for logs.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{reason} (answer seq {seq}): {detail}")]
pub struct LineError {
    /// The seq to answer with: the line's own for a value out of range, 0 when the seq
    /// could not be read or the line is malformed (as the spec says).
    pub seq: u32,
    /// One word: `malformed`, `unknown_verb`, `out_of_range`, `too_long`, `not_utf8`, ...
    pub reason: &'static str,
    /// What was wrong, for humans.
    pub detail: String,
}

impl LineError {
    fn malformed(detail: impl Into<String>) -> Self {
        LineError { seq: 0, reason: "malformed", detail: detail.into() }
    }

    /// The `ERR` line that answers this error.
    pub fn to_reply(&self) -> RigLine {
        RigLine::Err { seq: self.seq, reason: self.reason.to_string() }
    }
}

fn is_digits(s: &str) -> bool {
    !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit())
}

fn parse_u32(tok: &str, what: &str) -> Result<u32, LineError> {
    if !is_digits(tok) {
        return Err(LineError::malformed(format!("{what} {tok:?} is not an unsigned integer")));
    }
    tok.parse().map_err(|_| LineError::malformed(format!("{what} {tok:?} does not fit in a u32")))
}

/// A signed decimal integer; `Ok(None)` if it is an integer too large for an i64
/// (which is out of range, not malformed).
fn parse_int(tok: &str, what: &str) -> Result<Option<i64>, LineError> {
    let digits = tok.strip_prefix('-').unwrap_or(tok);
    if !is_digits(digits) {
        return Err(LineError::malformed(format!("{what} {tok:?} is not an integer")));
    }
    Ok(tok.parse().ok())
}

/// Reads 16 command tokens, all checked for syntax before any for range (so that a
/// malformed line is always answered with seq 0). `seq` is the line's seq for the
/// out-of-range answer.
fn parse_counts(toks: &[&str], seq: u32, verb: &str) -> Result<[i16; N_CHANNELS], LineError> {
    if toks.len() != N_CHANNELS {
        return Err(LineError::malformed(format!(
            "{verb} {seq}: {} values, expected {N_CHANNELS}",
            toks.len()
        )));
    }
    let mut vals = [None; N_CHANNELS];
    for (i, t) in toks.iter().enumerate() {
        vals[i] = parse_int(t, &format!("value {i}"))?;
    }
    let mut counts = [0i16; N_CHANNELS];
    for (i, v) in vals.iter().enumerate() {
        match v {
            Some(v) if (-i64::from(COMMAND_LIMIT)..=i64::from(COMMAND_LIMIT)).contains(v) => {
                counts[i] = *v as i16;
            }
            _ => {
                return Err(LineError {
                    seq,
                    reason: "out_of_range",
                    detail: format!("{verb} {seq}: value {i} = {} outside -4000..=4000", toks[i]),
                });
            }
        }
    }
    Ok(counts)
}

fn tokens(line: &str) -> Vec<&str> {
    line.split([' ', '\t']).filter(|t| !t.is_empty()).collect()
}

fn expect_len(toks: &[&str], n: usize, form: &str) -> Result<(), LineError> {
    if toks.len() == n {
        Ok(())
    } else {
        Err(LineError::malformed(format!("{} tokens, expected `{form}`", toks.len())))
    }
}

fn parse_f64(tok: &str, what: &str) -> Result<f64, LineError> {
    // Rust's parser also takes "infinity", "NaN" and exponents; all are unambiguous numbers.
    tok.parse().map_err(|_| LineError::malformed(format!("{what} {tok:?} is not a number")))
}

/// Parses a host-to-rig line (without its `'\n'`; a trailing `'\r'` is ignored).
///
/// Range checks done here: PWM values within ±[`COMMAND_LIMIT`] and, for `FAULT`,
/// channel in -1..=15, duration >= 0 (or `inf`) and magnitude finite or `nan`
/// (`out_of_range` with the line's seq otherwise). Whether a `FAULT` line is accepted
/// at all is the firmware's business.
pub fn parse_host_line(line: &str) -> Result<HostLine, LineError> {
    let line = line.strip_suffix('\r').unwrap_or(line);
    let toks = tokens(line);
    let Some(&verb) = toks.first() else {
        return Err(LineError::malformed("empty line"));
    };
    let seq_of = |form: &str| -> Result<u32, LineError> {
        let tok = toks.get(1).ok_or_else(|| LineError::malformed(format!("no seq, expected `{form}`")))?;
        parse_u32(tok, "seq")
    };
    match verb {
        "PWM" => {
            let seq = seq_of("PWM <seq> <u0> ... <u15>")?;
            Ok(HostLine::Pwm { seq, counts: parse_counts(&toks[2..], seq, "PWM")? })
        }
        "STOP" => {
            let seq = seq_of("STOP <seq>")?;
            expect_len(&toks, 2, "STOP <seq>")?;
            Ok(HostLine::Stop { seq })
        }
        "PING" => {
            let seq = seq_of("PING <seq>")?;
            expect_len(&toks, 2, "PING <seq>")?;
            Ok(HostLine::Ping { seq })
        }
        "FAULT" => {
            const FORM: &str = "FAULT <seq> <kind> <channel> <magnitude|nan> <duration_s|inf>";
            let seq = seq_of(FORM)?;
            expect_len(&toks, 6, FORM)?;
            let kind = toks[2];
            if !kind.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_') {
                return Err(LineError::malformed(format!("fault kind {kind:?} is not a word of [a-z0-9_]")));
            }
            let channel = parse_int(toks[3], "channel")?;
            let magnitude = parse_f64(toks[4], "magnitude")?;
            let duration_s = parse_f64(toks[5], "duration_s")?;
            let out = |detail: String| LineError { seq, reason: "out_of_range", detail };
            let channel = match channel {
                Some(c) if (-1..N_CHANNELS as i64).contains(&c) => c as i32,
                _ => return Err(out(format!("FAULT {seq}: channel {} outside -1..=15", toks[3]))),
            };
            if magnitude.is_infinite() {
                return Err(out(format!("FAULT {seq}: magnitude {} is not finite", toks[4])));
            }
            if duration_s.is_nan() || duration_s < 0.0 {
                return Err(out(format!("FAULT {seq}: duration_s {} is not >= 0", toks[5])));
            }
            Ok(HostLine::Fault { seq, kind: kind.to_string(), channel, magnitude, duration_s })
        }
        v => Err(LineError {
            seq: 0,
            reason: "unknown_verb",
            detail: format!("unknown verb {:?}", v.escape_debug().to_string()),
        }),
    }
}

/// Parses a rig-to-host line (without its `'\n'`; a trailing `'\r'` is ignored).
///
/// `APPLIED` values must be within ±[`COMMAND_LIMIT`] (a rig reporting more is broken);
/// `ERR` reasons and `HELLO` firmware names must be one word.
pub fn parse_rig_line(line: &str) -> Result<RigLine, LineError> {
    let line = line.strip_suffix('\r').unwrap_or(line);
    let toks = tokens(line);
    let Some(&verb) = toks.first() else {
        return Err(LineError::malformed("empty line"));
    };
    let u32_at = |i: usize, what: &str| -> Result<u32, LineError> {
        let tok = toks.get(i).ok_or_else(|| LineError::malformed(format!("{verb}: no {what}")))?;
        parse_u32(tok, what)
    };
    match verb {
        "OK" => {
            let seq = u32_at(1, "seq")?;
            expect_len(&toks, 2, "OK <seq>")?;
            Ok(RigLine::Ok { seq })
        }
        "ERR" => {
            let seq = u32_at(1, "seq")?;
            expect_len(&toks, 3, "ERR <seq> <reason>")?;
            Ok(RigLine::Err { seq, reason: toks[2].to_string() })
        }
        "PONG" => {
            let seq = u32_at(1, "seq")?;
            let rig_ms = u32_at(2, "rig_ms")?;
            expect_len(&toks, 3, "PONG <seq> <rig_ms>")?;
            Ok(RigLine::Pong { seq, rig_ms })
        }
        "APPLIED" => {
            let rig_ms = u32_at(1, "rig_ms")?;
            // The seq of an out-of-range error is meaningless here; rig_ms says which line.
            Ok(RigLine::Applied { rig_ms, counts: parse_counts(&toks[2..], rig_ms, "APPLIED")? })
        }
        "WATCHDOG" => {
            let rig_ms = u32_at(1, "rig_ms")?;
            expect_len(&toks, 2, "WATCHDOG <rig_ms>")?;
            Ok(RigLine::Watchdog { rig_ms })
        }
        "HELLO" => {
            let n_channels = u32_at(2, "n_channels")?;
            expect_len(&toks, 3, "HELLO <firmware> <n_channels>")?;
            Ok(RigLine::Hello { firmware: toks[1].to_string(), n_channels })
        }
        v => Err(LineError {
            seq: 0,
            reason: "unknown_verb",
            detail: format!("unknown verb {:?}", v.escape_debug().to_string()),
        }),
    }
}

/// Why [`LineReader::next_line`] could not return a line.
#[derive(Debug, thiserror::Error)]
pub enum LineReadError {
    /// The line had more than [`MAX_LINE`] bytes; reported once, the rest of it up to
    /// the next `'\n'` is discarded.
    #[error("line too long: {len} bytes without a newline (limit {MAX_LINE} including it)")]
    TooLong {
        /// Bytes of the line seen when it was rejected: with its `'\n'` if that had already
        /// arrived (then more than [`MAX_LINE`]), else at least [`MAX_LINE`].
        len: usize,
    },
    /// The line was not valid UTF-8 (it is dropped whole).
    #[error("line of {len} bytes is not valid UTF-8")]
    NotUtf8 {
        /// Length of the line in bytes, without its `'\n'`.
        len: usize,
    },
    /// The stream failed; for a read timeout, calling again continues where it stopped.
    #[error("read failed: {0}")]
    Io(#[from] io::Error),
}

impl LineReadError {
    /// The one-word `ERR` reason for a line rejected by the framing (`None` for I/O errors).
    pub fn reason(&self) -> Option<&'static str> {
        match self {
            LineReadError::TooLong { .. } => Some("too_long"),
            LineReadError::NotUtf8 { .. } => Some("not_utf8"),
            LineReadError::Io(_) => None,
        }
    }
}

/// Incremental line framing over a byte stream.
///
/// Returns each line without its `'\n'` and without one `'\r'` right before it.
/// A line longer than [`MAX_LINE`] bytes (counting `'\r'` and `'\n'`) is reported as
/// [`LineReadError::TooLong`] once, as soon as 256 bytes of it are buffered without a
/// newline; its rest is discarded up to the next `'\n'`, after which reading resumes. Bytes
/// after the last `'\n'` when the stream ends are not a line and are dropped.
/// State survives errors, so a read timeout loses nothing.
pub struct LineReader<R: Read> {
    inner: R,
    buf: Box<[u8]>,
    start: usize,
    end: usize,
    line: Vec<u8>,
    discarding: bool,
}

impl<R: Read> LineReader<R> {
    /// Frames lines read from `r` (which need not be buffered).
    pub fn new(r: R) -> Self {
        LineReader {
            inner: r,
            buf: vec![0u8; 1024].into_boxed_slice(),
            start: 0,
            end: 0,
            line: Vec::with_capacity(MAX_LINE),
            discarding: false,
        }
    }

    /// The underlying reader (to set timeouts, say).
    pub fn get_ref(&self) -> &R {
        &self.inner
    }

    /// The next line; `Ok(None)` at the end of the stream.
    pub fn next_line(&mut self) -> Result<Option<String>, LineReadError> {
        loop {
            while self.start < self.end {
                let avail = &self.buf[self.start..self.end];
                let nl = avail.iter().position(|&b| b == b'\n');
                let take = nl.unwrap_or(avail.len());
                if self.discarding {
                    self.start += take;
                    if nl.is_some() {
                        self.start += 1;
                        self.discarding = false;
                    }
                    continue;
                }
                // Content before '\n' may hold at most MAX_LINE - 1 bytes.
                let room = MAX_LINE - 1 - self.line.len();
                if take > room {
                    let len = if nl.is_some() {
                        self.start += take + 1;
                        self.line.len() + take + 1
                    } else {
                        self.start += take;
                        self.discarding = true;
                        self.line.len() + take
                    };
                    self.line.clear();
                    return Err(LineReadError::TooLong { len });
                }
                self.line.extend_from_slice(&avail[..take]);
                self.start += take;
                if nl.is_some() {
                    self.start += 1;
                    let mut bytes = std::mem::take(&mut self.line);
                    self.line = Vec::with_capacity(MAX_LINE);
                    if bytes.last() == Some(&b'\r') {
                        bytes.pop();
                    }
                    return match String::from_utf8(bytes) {
                        Ok(s) => Ok(Some(s)),
                        Err(e) => Err(LineReadError::NotUtf8 { len: e.as_bytes().len() }),
                    };
                }
            }
            self.start = 0;
            self.end = 0;
            match self.inner.read(&mut self.buf) {
                Ok(0) => {
                    if !self.line.is_empty() {
                        log::debug!("line stream ended inside a line; {} bytes dropped", self.line.len());
                        self.line.clear();
                    }
                    self.discarding = false;
                    return Ok(None);
                }
                Ok(n) => self.end = n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e.into()),
            }
        }
    }
}
