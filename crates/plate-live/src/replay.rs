//! Replay: a recording fed through the pipeline as if it were live.
//!
//! Frames, command rows and the air samples of `/ambient` (when the
//! recording has them) are merged in time order (a command or an air sample
//! at the same time as a frame goes first: it took effect at that instant). Only the 16
//! measurement pixels are read, in blocks of [`POINT_BLOCK_FRAMES`] frames,
//! unless the session is recorded, which needs whole frames (read in blocks
//! of [`FRAME_BLOCK_FRAMES`]). Where consecutive frames are further apart
//! than the detector's dropout time, a tick at the earlier frame's time plus
//! that time is inserted, so `camera_dropout` is raised when it became due.
//! Times are the recording's own (not shifted), so alarms line up with its
//! `/labels`.

use crate::pipeline::{Event, FrameInput};
use crate::{Control, LiveError, Outcome, Pipeline};
use plate_io::recording::{RecordingReader, counts_to_celsius};
use plate_model::N_PATCHES;
use std::time::{Duration, Instant};

/// Frames per block when only the points are read.
pub const POINT_BLOCK_FRAMES: usize = 4096;
/// Frames per block when whole frames are read (80 x 60: 2.5 MB).
pub const FRAME_BLOCK_FRAMES: usize = 256;

/// How fast a replay runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// As fast as possible.
    Max,
    /// Camera seconds per wall second (1 = as recorded).
    Factor(f64),
}

impl std::str::FromStr for Speed {
    type Err = String;
    /// `max`, or a positive finite number.
    fn from_str(s: &str) -> Result<Self, String> {
        if s.trim().eq_ignore_ascii_case("max") {
            return Ok(Speed::Max);
        }
        match s.trim().parse::<f64>() {
            Ok(x) if x.is_finite() && x > 0.0 => Ok(Speed::Factor(x)),
            _ => Err(format!("speed `{s}`; allowed: `max` or a positive number (1 = as recorded)")),
        }
    }
}

/// A recording as a stream of [`Event`]s.
pub struct ReplaySource {
    rec: RecordingReader,
    pixels: [(usize, usize); N_PATCHES],
    whole_frames: bool,
    dropout_after_s: f64,
    next_frame: usize,
    next_command: usize,
    next_air: usize,
    use_air: bool,
    pending_tick: Option<f64>,
    block_start: usize,
    block_points: Vec<[f64; N_PATCHES]>,
    block_pixels: Vec<u16>,
    frame_len: usize,
}

impl ReplaySource {
    /// A replay of `rec` reading the measurement pixels `pixels` (col, row),
    /// with whole frames if `whole_frames` (to record the session), and
    /// dropout ticks for gaps over `dropout_after_s`.
    pub fn new(
        rec: RecordingReader,
        pixels: [(usize, usize); N_PATCHES],
        whole_frames: bool,
        dropout_after_s: f64,
    ) -> Result<Self, LiveError> {
        let (w, h) = (rec.meta().camera.width as usize, rec.meta().camera.height as usize);
        if let Some(&(c, r)) = pixels.iter().find(|&&(c, r)| c >= w || r >= h) {
            return Err(LiveError::Usage(format!(
                "measurement pixel (col {c}, row {r}) is outside the recording's {w} x {h} image: check the camera mapping"
            )));
        }
        Ok(Self {
            rec,
            pixels,
            whole_frames,
            dropout_after_s,
            next_frame: 0,
            next_command: 0,
            next_air: 0,
            use_air: true,
            pending_tick: None,
            block_start: 0,
            block_points: Vec::new(),
            block_pixels: Vec::new(),
            frame_len: w * h,
        })
    }

    /// Whether the recording's `/ambient` (when it has one) is handed on as
    /// [`Event::Air`] (the default), or the parameters' constant ambient is
    /// kept.
    pub fn with_air(mut self, use_air: bool) -> Self {
        self.use_air = use_air;
        self
    }

    /// Samples of the recording's `/ambient` the replay hands on (0 without one or when off).
    pub fn air_samples(&self) -> usize {
        if self.use_air { self.rec.ambient().map_or(0, |(t, _)| t.len()) } else { 0 }
    }

    /// The recording.
    pub fn reader(&self) -> &RecordingReader {
        &self.rec
    }

    /// The next event in time order; None at the end.
    pub fn next_event(&mut self) -> Result<Option<Event>, LiveError> {
        let (ctimes, crows) = self.rec.commands();
        let t_cmd = ctimes.get(self.next_command).copied().unwrap_or(f64::INFINITY);
        let t_frame = self.rec.frame_times().get(self.next_frame).copied().unwrap_or(f64::INFINITY);
        let t_tick = self.pending_tick.unwrap_or(f64::INFINITY);
        let air = if self.use_air { self.rec.ambient() } else { None };
        let air_next = air.and_then(|(t, v)| Some((*t.get(self.next_air)?, *v.get(self.next_air)?)));
        let t_air = air_next.map_or(f64::INFINITY, |(t, _)| t);
        if t_cmd.is_infinite() && t_frame.is_infinite() && t_tick.is_infinite() && t_air.is_infinite() {
            return Ok(None);
        }
        if t_cmd <= t_tick && t_cmd <= t_frame && t_cmd <= t_air {
            let ev = Event::Command { t_s: t_cmd, counts: crows[self.next_command] };
            self.next_command += 1;
            return Ok(Some(ev));
        }
        if let Some((t_s, air_c)) = air_next.filter(|_| t_air <= t_tick && t_air <= t_frame) {
            self.next_air += 1;
            return Ok(Some(Event::Air { t_s, air_c }));
        }
        if t_tick <= t_frame {
            self.pending_tick = None;
            return Ok(Some(Event::Tick { t_s: t_tick }));
        }
        let k = self.next_frame;
        let frame = self.frame(k)?;
        self.next_frame += 1;
        if let Some(&t_next) = self.rec.frame_times().get(k + 1)
            && t_next - t_frame > self.dropout_after_s
        {
            self.pending_tick = Some(t_frame + self.dropout_after_s);
        }
        Ok(Some(Event::Frame(frame)))
    }

    fn frame(&mut self, k: usize) -> Result<FrameInput, LiveError> {
        let n_block = if self.whole_frames {
            self.block_pixels.len() / self.frame_len.max(1)
        } else {
            self.block_points.len()
        };
        if k < self.block_start || k >= self.block_start + n_block {
            self.load_block(k)?;
        }
        let i = k - self.block_start;
        let (points_c, pixels) = if self.whole_frames {
            let px = &self.block_pixels[i * self.frame_len..(i + 1) * self.frame_len];
            let w = self.rec.meta().camera.width as usize;
            let pts = self.pixels.map(|(c, r)| counts_to_celsius(f64::from(px[r * w + c])));
            (pts, Some(px.to_vec()))
        } else {
            (self.block_points[i], None)
        };
        Ok(FrameInput {
            t_s: self.rec.frame_times()[k],
            frame_id: self.rec.frame_ids()[k],
            flags: self.rec.frame_flags()[k],
            points_c,
            pixels,
            receive_s: None,
        })
    }

    fn load_block(&mut self, k: usize) -> Result<(), LiveError> {
        let n = self.rec.n_frames();
        self.block_start = k;
        if self.whole_frames {
            let end = (k + FRAME_BLOCK_FRAMES).min(n);
            let frames = self.rec.read_frames(k..end)?;
            self.block_pixels.clear();
            self.block_pixels.extend(frames.iter().copied());
        } else {
            let end = (k + POINT_BLOCK_FRAMES).min(n);
            let series = self.rec.read_pixel_series_range(&self.pixels, k..end)?;
            self.block_points.clear();
            self.block_points.extend(series.rows().into_iter().map(|row| std::array::from_fn(|j| row[j])));
        }
        Ok(())
    }
}

/// Runs a replay to its end (or `duration_s` of camera time after its first
/// event, or a stop), paced at `speed`.
pub fn run_replay(
    src: &mut ReplaySource,
    pipe: &mut Pipeline,
    speed: Speed,
    ctl: &mut Control<'_>,
) -> Result<Outcome, LiveError> {
    let wall0 = Instant::now();
    let mut t0: Option<f64> = None;
    let mut last_status = Instant::now();
    loop {
        if ctl.stopped() {
            return Ok(Outcome::Stopped);
        }
        let Some(ev) = src.next_event()? else { return Ok(Outcome::Finished) };
        let t = ev.t_s();
        let t_start = *t0.get_or_insert(t);
        if ctl.duration_s.is_some_and(|d| t - t_start > d) {
            return Ok(Outcome::DurationReached);
        }
        if let Speed::Factor(x) = speed {
            let due = paced_due(wall0, t, t_start, x)?;
            // Sleep in short slices so that a stop is seen promptly.
            while Instant::now() < due {
                if ctl.stopped() {
                    return Ok(Outcome::Stopped);
                }
                std::thread::sleep((due - Instant::now()).min(Duration::from_millis(50)));
                ctl.status_due(pipe, &mut last_status);
            }
        }
        pipe.handle(ev)?;
        ctl.status_due(pipe, &mut last_status);
    }
}

/// Longest wall time a paced replay waits for one event, s (115 days): a
/// longer one is a recording whose times cannot be paced.
pub const MAX_PACED_WAIT_S: f64 = 1e7;

/// When an event at `t_s` is due, replaying from `t_start_s` at `speed`
/// camera seconds per wall second from `wall0`. Times that are not finite,
/// or too far apart to wait for, are an error naming them (never a panic).
pub fn paced_due(wall0: Instant, t_s: f64, t_start_s: f64, speed: f64) -> Result<Instant, LiveError> {
    // NaN first: `max` would turn it into 0.
    let raw_s = (t_s - t_start_s) / speed;
    let wait_s = if raw_s.is_nan() { raw_s } else { raw_s.max(0.0) };
    let refuse = || {
        LiveError::Usage(format!(
            "replay at --speed {speed}: an event at t = {t_s} s comes {} s after the first one (t = {t_start_s} s): \
             cannot be paced (at most {MAX_PACED_WAIT_S} s of wall time); replay with --speed max",
            t_s - t_start_s
        ))
    };
    if !(wait_s.is_finite() && wait_s <= MAX_PACED_WAIT_S) {
        return Err(refuse());
    }
    wall0.checked_add(Duration::from_secs_f64(wait_s)).ok_or_else(refuse)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod pacing_tests {
    use super::*;

    #[test]
    fn huge_or_opposite_sign_times_are_an_error_not_a_panic() {
        let now = Instant::now();
        for (t, t0) in
            [(f64::MAX, -f64::MAX), (1e300, 0.0), (f64::INFINITY, 0.0), (f64::NAN, 0.0), (2e8, 0.0)]
        {
            match paced_due(now, t, t0, 2.0) {
                Err(LiveError::Usage(m)) => assert!(m.contains("cannot be paced"), "{m}"),
                other => panic!("t = {t}, t0 = {t0}: {other:?}"),
            }
        }
        // Ordinary times are paced: 10 s of camera time at 2x is 5 s of wall time.
        let due = paced_due(now, 12.0, 2.0, 2.0).unwrap();
        assert_eq!(due - now, Duration::from_secs(5));
        // An event before the first one is due at once.
        assert_eq!(paced_due(now, 1.0, 2.0, 2.0).unwrap(), now);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod air_tests {
    use super::*;
    use plate_io::recording::{RecordingMeta, RecordingWriter};
    use plate_model::{CameraMapping, RigParams};

    /// A recording of 3 frames (t = 0, 1, 2 s), a command at 1 s and air
    /// samples at 0, 1 and 1.5 s.
    fn recording(path: &std::path::Path) {
        let meta = RecordingMeta::for_rig(
            &RigParams::default(),
            &CameraMapping::default(),
            "test",
            "2026-12-17T00:00:00Z",
        );
        let mut w = RecordingWriter::create(path, &meta).unwrap();
        let px = vec![30_000u16; (meta.camera.width * meta.camera.height) as usize];
        for k in 0..3u32 {
            w.push_frame(f64::from(k), k, 0, &px).unwrap();
        }
        w.push_command(1.0, &[100; N_PATCHES]).unwrap();
        for (t, a) in [(0.0, 21.0), (1.0, 22.0), (1.5, 23.0)] {
            w.push_ambient(t, a).unwrap();
        }
        w.finish().unwrap();
    }

    fn kinds(src: &mut ReplaySource) -> Vec<String> {
        let mut out = Vec::new();
        while let Some(ev) = src.next_event().unwrap() {
            out.push(match ev {
                Event::Frame(f) => format!("frame {}", f.t_s),
                Event::Command { t_s, .. } => format!("command {t_s}"),
                Event::Air { t_s, air_c } => format!("air {t_s} {air_c}"),
                Event::Tick { t_s } => format!("tick {t_s}"),
            });
        }
        out
    }

    #[test]
    fn air_samples_are_merged_in_time_order_before_a_frame_of_the_same_time() {
        let path = std::env::temp_dir().join(format!("plate-live-air-{}.h5", std::process::id()));
        recording(&path);
        let pixels = [(40, 30); N_PATCHES];
        let mut src = ReplaySource::new(RecordingReader::open(&path).unwrap(), pixels, false, 10.0).unwrap();
        assert_eq!(src.air_samples(), 3);
        assert_eq!(
            kinds(&mut src),
            ["air 0 21", "frame 0", "command 1", "air 1 22", "frame 1", "air 1.5 23", "frame 2"]
        );
        // Off: the parameters' air is kept, nothing of /ambient is handed on.
        let mut off = ReplaySource::new(RecordingReader::open(&path).unwrap(), pixels, false, 10.0)
            .unwrap()
            .with_air(false);
        assert_eq!(off.air_samples(), 0);
        assert_eq!(kinds(&mut off), ["frame 0", "command 1", "frame 1", "frame 2"]);
        let _ = std::fs::remove_file(&path);
    }
}
