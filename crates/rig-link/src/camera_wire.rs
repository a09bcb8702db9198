//! The camera stream's message codec (`spec/rig-protocol.md`, "Camera stream").
//!
//! One message is a 24-byte little-endian header followed by `W * H` u16
//! pixels. [`read_frame`] reads exactly one message and says what was wrong,
//! and where, when it cannot.

use std::io::{self, Read};

/// The four bytes every message starts with.
pub const MAGIC: [u8; 4] = *b"PLT1";
/// Length of the header in bytes; the pixels follow it.
pub const HEADER_LEN: usize = 24;
/// Largest accepted width and height (pixels).
pub const MAX_DIM: u16 = 1024;
/// The camera host's default TCP port.
pub const DEFAULT_PORT: u16 = 5995;

/// Bits of [`WireFrame::flags`].
pub mod flags {
    /// Bit 0: a flat-field correction (shutter) is about to start.
    pub const FFC_IMMINENT: u16 = 1;
    /// Bit 1: an FFC is in progress (the image is frozen).
    pub const FFC_IN_PROGRESS: u16 = 2;
    /// Bit 2: an FFC finished since the previous frame.
    pub const FFC_FINISHED: u16 = 4;
    /// Bit 3: the telemetry fields (FFC bits, FPA temperature) are valid.
    pub const TELEMETRY_VALID: u16 = 8;
}

/// One camera message, decoded.
#[derive(Debug, Clone, PartialEq)]
pub struct WireFrame {
    /// Width W in pixels, 1..=[`MAX_DIM`].
    pub width: u16,
    /// Height H in pixels, 1..=[`MAX_DIM`].
    pub height: u16,
    /// +1 per new sensor frame (wraps); a gap means frames were dropped.
    pub frame_id: u32,
    /// Capture time on the camera host's monotonic clock, microseconds.
    pub t_capture_us: u64,
    /// FFC and telemetry bits, see [`flags`].
    pub flags: u16,
    /// Focal-plane temperature in centikelvin, 0 if unknown.
    pub fpa_temp_ck: u16,
    /// `W * H` pixels, row-major, TLinear centikelvin (deg C = v / 100 - 273.15).
    pub pixels: Vec<u16>,
}

impl WireFrame {
    /// Number of pixels the header announces (`W * H`).
    pub fn n_pixels(&self) -> usize {
        usize::from(self.width) * usize::from(self.height)
    }

    /// Length in bytes of the encoded message.
    pub fn encoded_len(&self) -> usize {
        HEADER_LEN + 2 * self.n_pixels()
    }
}

/// Appends the message for `frame` (header, then pixels, little-endian) to `out`.
///
/// The message always carries exactly `W * H` pixels so that the stream stays
/// framed: if `frame.pixels` is shorter the missing pixels are sent as 0, extra
/// pixels are not sent. (Frames built by the twin are always consistent; this
/// only keeps a bad caller from corrupting every later message.)
pub fn encode(frame: &WireFrame, out: &mut Vec<u8>) {
    out.reserve(frame.encoded_len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&frame.width.to_le_bytes());
    out.extend_from_slice(&frame.height.to_le_bytes());
    out.extend_from_slice(&frame.frame_id.to_le_bytes());
    out.extend_from_slice(&frame.t_capture_us.to_le_bytes());
    out.extend_from_slice(&frame.flags.to_le_bytes());
    out.extend_from_slice(&frame.fpa_temp_ck.to_le_bytes());
    let n = frame.n_pixels();
    for &p in frame.pixels.iter().take(n) {
        out.extend_from_slice(&p.to_le_bytes());
    }
    for _ in frame.pixels.len()..n {
        out.extend_from_slice(&[0, 0]);
    }
}

/// Why a message could not be read. Offsets count bytes from the start of the message.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// The stream ended cleanly before the first byte of a message.
    #[error("connection closed (between messages)")]
    Closed,
    /// The stream ended inside a message: `offset` bytes of an expected `expected` arrived.
    #[error("connection closed inside a message: got {offset} of {expected} bytes")]
    Truncated {
        /// Bytes of the message received before the end of the stream.
        offset: usize,
        /// Length the message should have had (the header's 24 until the header is complete).
        expected: usize,
    },
    /// Bytes 0..4 were not `PLT1`.
    #[error("bad magic at byte 0: found {found:02x?} ({}), expected \"PLT1\"", String::from_utf8_lossy(found).escape_debug())]
    BadMagic {
        /// The four bytes found instead.
        found: [u8; 4],
    },
    /// The width (byte 4) or height (byte 6) is 0 or over [`MAX_DIM`].
    #[error("bad size at bytes 4..8: {width} x {height} (each must be 1..=1024)")]
    BadSize {
        /// Width found at byte 4.
        width: u16,
        /// Height found at byte 6.
        height: u16,
    },
    /// The underlying stream failed (including a read timeout).
    #[error("read failed: {0}")]
    Io(#[from] io::Error),
}

impl FrameError {
    /// True for a message that breaks the protocol (wrong magic or size), as opposed to
    /// the connection ending or failing.
    pub fn is_rejection(&self) -> bool {
        matches!(self, FrameError::BadMagic { .. } | FrameError::BadSize { .. })
    }
}

/// Fills `buf` from `r`. Returns how many bytes arrived before the end of the
/// stream (`buf.len()` if all did); read errors other than `Interrupted` are passed on.
fn fill<R: Read>(r: &mut R, buf: &mut [u8]) -> Result<usize, io::Error> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// Reads exactly one message from `r`.
///
/// The magic is checked as soon as its 4 bytes arrive and the size as soon as
/// the header is complete, so a garbage stream is rejected without waiting for
/// a (possibly huge) announced payload.
pub fn read_frame<R: Read>(r: &mut R) -> Result<WireFrame, FrameError> {
    let mut header = [0u8; HEADER_LEN];
    let got = fill(r, &mut header[..4])?;
    if got == 0 {
        return Err(FrameError::Closed);
    }
    if got < 4 {
        return Err(FrameError::Truncated { offset: got, expected: HEADER_LEN });
    }
    if header[..4] != MAGIC {
        let mut found = [0u8; 4];
        found.copy_from_slice(&header[..4]);
        return Err(FrameError::BadMagic { found });
    }
    let got = fill(r, &mut header[4..])?;
    if got < HEADER_LEN - 4 {
        return Err(FrameError::Truncated { offset: 4 + got, expected: HEADER_LEN });
    }
    let u16_at = |i: usize| u16::from_le_bytes([header[i], header[i + 1]]);
    let width = u16_at(4);
    let height = u16_at(6);
    if width == 0 || height == 0 || width > MAX_DIM || height > MAX_DIM {
        return Err(FrameError::BadSize { width, height });
    }
    let frame_id = u32::from_le_bytes([header[8], header[9], header[10], header[11]]);
    let mut t = [0u8; 8];
    t.copy_from_slice(&header[12..20]);
    let t_capture_us = u64::from_le_bytes(t);
    let flags = u16_at(20);
    let fpa_temp_ck = u16_at(22);

    let n = usize::from(width) * usize::from(height);
    let mut raw = vec![0u8; 2 * n];
    let got = fill(r, &mut raw)?;
    if got < raw.len() {
        return Err(FrameError::Truncated { offset: HEADER_LEN + got, expected: HEADER_LEN + 2 * n });
    }
    let pixels = raw.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])).collect();
    Ok(WireFrame { width, height, frame_id, t_capture_us, flags, fpa_temp_ck, pixels })
}
