//! The HDF5 recording format, version 1 (`spec/recording.md`).
//!
//! One file holds one session of the rig, real or simulated: camera frames
//! (`/camera`), actuator commands (`/actuators`) and, optionally, ambient
//! temperature, ground-truth labels, the twin's own field and the producer's
//! parameters. Other programs write and read the same files, so the writer
//! sticks to the types the spec lists and the reader accepts every storage
//! the spec allows (any integer or float type whose values fit, chunked or
//! contiguous, deflated or not, fixed or variable length strings).
//!
//! - [`RecordingWriter`] streams a session to disk with bounded memory and
//!   leaves a readable file after every [`RecordingWriter::flush`].
//! - [`RecordingReader`] validates a file on open and reads frames in blocks.
//! - [`CommandSchedule`] is the zero-order hold of `/actuators`.
//!
//! ```no_run
//! use plate_io::recording::{RecordingReader, RecordingError};
//!
//! # fn main() -> Result<(), RecordingError> {
//! let rec = RecordingReader::open("session.h5")?;
//! let points = rec.meta().camera.point_pixels();
//! let series_c = rec.read_pixel_series(&points)?; // [n_frames, 16], deg C
//! let schedule = rec.command_schedule();
//! let u = schedule.at(rec.frame_times()[0]);
//! # let _ = (series_c, u);
//! # Ok(())
//! # }
//! ```

mod error;
mod h5util;
mod meta;
mod reader;
pub mod run;
mod schedule;
mod space;
mod tables;
mod writer;

pub use error::RecordingError;
pub use meta::{CameraMeta, ParamValue, RecordingMeta};
pub use reader::{ExtraArray, FieldSeries, RecordingReader};
pub use run::{run_meta, write_run_preamble};
pub use schedule::{CommandSchedule, ScheduleError};
pub use writer::{RecordingWriter, WriterOptions};

use plate_model::{KELVIN_OFFSET, frame_flags};

/// Value of the root attribute `format`.
pub const FORMAT_NAME: &str = "plate-twin-recording";
/// The format version this crate writes and the highest it reads.
pub const FORMAT_VERSION: i64 = 1;
/// Largest magnitude of a PWM command, counts (100 % duty).
pub const COMMAND_LIMIT_COUNTS: i16 = 4000;

// The bits are defined once, in plate-model (the simulator and the
// detector use them too); these are the names this crate's users know.
/// `/camera/flags` bit 0: a flat-field correction is imminent (~2 s before).
pub const FLAG_FFC_IMMINENT: u16 = frame_flags::FFC_IMMINENT;
/// `/camera/flags` bit 1: FFC in progress; the pixels repeat the last image.
pub const FLAG_FFC_IN_PROGRESS: u16 = frame_flags::FFC_IN_PROGRESS;
/// `/camera/flags` bit 2: an FFC finished since the previous frame.
pub const FLAG_FFC_FINISHED: u16 = frame_flags::FFC_FINISHED;
/// `/camera/flags` bit 3: the FFC bits come from the camera's telemetry.
/// Readers must not require it.
pub const FLAG_TELEMETRY_VALID: u16 = frame_flags::TELEMETRY_VALID;

/// Converts camera counts (TLinear centikelvin) to degrees Celsius:
/// `deg C = v / 100 - 273.15` (spec, `/camera/frames`).
pub fn counts_to_celsius(counts: f64) -> f64 {
    counts / 100.0 - KELVIN_OFFSET
}

/// Converts degrees Celsius to camera counts, the inverse of
/// [`counts_to_celsius`], rounded to the nearest count and saturated to the
/// `u16` range (a real camera saturates too). NaN gives 0.
pub fn celsius_to_counts(temp_c: f64) -> u16 {
    // `as` saturates and maps NaN to 0, which is the behaviour documented above.
    ((temp_c + KELVIN_OFFSET) * 100.0).round() as u16
}

/// The pixel `(col, row)` of a measurement point given in continuous pixel
/// coordinates `[col, row]`: pixel `(c, r)` covers `[c, c+1) x [r, r+1)`, so
/// the point's pixel is `(floor(col), floor(row))` (spec, `points_px`). A point
/// exactly on a half pixel, such as 20.5, lies in pixel 20.
///
/// The coordinates must be finite and non-negative, which
/// [`RecordingReader::open`] and [`RecordingWriter::create`] check for every
/// point of a recording; other input saturates (negative or NaN gives 0).
pub fn points_pixel(point_px: [f64; 2]) -> (usize, usize) {
    (point_px[0].floor() as usize, point_px[1].floor() as usize)
}

/// Formats a time as an RFC 3339 time stamp in UTC with whole seconds,
/// e.g. `2026-12-13T08:51:14Z`, for [`RecordingMeta::created`].
pub fn rfc3339_utc(time: std::time::SystemTime) -> String {
    let secs = match time.duration_since(std::time::UNIX_EPOCH) {
        Ok(d) => d.as_secs() as i64,
        Err(e) => -(e.duration().as_secs_f64().ceil() as i64),
    };
    let days = secs.div_euclid(86_400);
    let sod = secs.rem_euclid(86_400);
    let (y, m, d) = civil_from_days(days);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", sod / 3600, (sod / 60) % 60, sod % 60)
}

/// Gregorian date of a day count since 1970-01-01 (H. Hinnant,
/// "chrono-Compatible Low-Level Date Algorithms", `civil_from_days`).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

/// True if `s` is an RFC 3339 `date-time` (`YYYY-MM-DDThh:mm:ss[.frac](Z|+hh:mm|-hh:mm)`;
/// `t`, `z` and a space for `T` are accepted as RFC 3339 allows).
pub fn is_rfc3339(s: &str) -> bool {
    let b = s.as_bytes();
    let num = |r: std::ops::Range<usize>, max: u32| -> bool {
        b.get(r.clone()).is_some_and(|d| d.iter().all(u8::is_ascii_digit))
            && s[r].parse::<u32>().is_ok_and(|v| v <= max)
    };
    let at = |i: usize, c: &[u8]| b.get(i).is_some_and(|x| c.contains(x));
    let date_time_ok = b.len() >= 20
        && num(0..4, 9999)
        && at(4, b"-")
        && num(5..7, 12)
        && at(7, b"-")
        && num(8..10, 31)
        && at(10, b"Tt ")
        && num(11..13, 23)
        && at(13, b":")
        && num(14..16, 59)
        && at(16, b":")
        && num(17..19, 60)
        && s[5..7] != *"00"
        && s[8..10] != *"00";
    if !date_time_ok {
        return false;
    }
    let mut i = 19;
    if at(i, b".") {
        i += 1;
        let start = i;
        while at(i, b"0123456789") {
            i += 1;
        }
        if i == start {
            return false;
        }
    }
    match b.get(i) {
        Some(b'Z' | b'z') => i + 1 == b.len(),
        Some(b'+' | b'-') => {
            i + 6 == b.len() && num(i + 1..i + 3, 23) && at(i + 3, b":") && num(i + 4..i + 6, 59)
        }
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_pixel_points_fall_in_the_lower_pixel() {
        assert_eq!(points_pixel([20.5, 51.5]), (20, 51));
        assert_eq!(points_pixel([20.999, 0.0]), (20, 0));
        assert_eq!(points_pixel([21.0, 59.9]), (21, 59));
    }

    #[test]
    fn counts_and_celsius_are_inverse() {
        assert!((counts_to_celsius(29315.0) - 20.0).abs() < 1e-9);
        assert_eq!(celsius_to_counts(20.0), 29315);
        assert_eq!(celsius_to_counts(counts_to_celsius(31234.0)), 31234);
        assert_eq!(celsius_to_counts(f64::NAN), 0);
        assert_eq!(celsius_to_counts(1e9), u16::MAX);
    }

    #[test]
    fn rfc3339_formatting_and_checking() {
        let t = std::time::UNIX_EPOCH + std::time::Duration::from_secs(1_797_151_874);
        let s = rfc3339_utc(t);
        assert_eq!(s, "2026-12-13T08:51:14Z");
        assert!(is_rfc3339(&s));
        assert!(is_rfc3339("2026-12-13T08:51:14+00:00"));
        assert!(is_rfc3339("2026-12-13 08:51:14.123-05:30"));
        assert_eq!(rfc3339_utc(std::time::UNIX_EPOCH), "1970-01-01T00:00:00Z");
        for bad in [
            "",
            "2026-12-13",
            "2026-13-13T08:51:14Z",
            "2026-12-13T08:51:14",
            "2026-12-13T08:51:14.Z",
            "2026-12-13T08:51:14+0000",
            "2026-12-13T24:00:00Z",
        ] {
            assert!(!is_rfc3339(bad), "{bad}");
        }
    }
}
