//! The rows the crash and full-disk tests push, and the check that a file
//! holds only such rows. Frame k: id k, time k / 9 s, flags k % 16, the
//! pixels of `recording/common.rs`'s `frame(k)` (its `mod common`); a
//! command every 9 frames, the i-th driving channel i % 16 at 4000 counts.

use crate::common::{frame, pixel};
use plate_io::{RecordingError, RecordingReader, RecordingWriter};

/// The i-th command row.
pub fn command_row(i: usize) -> [i16; 16] {
    std::array::from_fn(|ch| if ch == i % 16 { 4000 } else { 0 })
}

/// Pushes frame `k`, and its command when `k` is a multiple of 9.
pub fn push_row(w: &mut RecordingWriter, k: usize) -> Result<(), RecordingError> {
    w.push_frame(k as f64 / 9.0, k as u32, (k % 16) as u16, &frame(k))?;
    if k.is_multiple_of(9) { w.push_command(k as f64 / 9.0, &command_row(k / 9)) } else { Ok(()) }
}

/// Checks that every frame and command row of `rec` is the one pushed;
/// returns (frames, command rows).
pub fn assert_rows_pushed(rec: &RecordingReader) -> (usize, usize) {
    let n = rec.n_frames();
    let frames = rec.read_frames(0..n).unwrap();
    for k in 0..n {
        assert_eq!(rec.frame_ids()[k], k as u32);
        assert_eq!(rec.frame_times()[k], k as f64 / 9.0);
        assert_eq!(rec.frame_flags()[k], (k % 16) as u16);
        for (r, c) in [(0, 0), (33, 47), (59, 79)] {
            assert_eq!(frames[[k, r, c]], pixel(k, r, c), "frame {k} ({r}, {c})");
        }
    }
    let (t, rows) = rec.commands();
    for (i, row) in rows.iter().enumerate() {
        assert_eq!(*row, command_row(i));
        assert_eq!(t[i], (9 * i) as f64 / 9.0);
    }
    (n, rows.len())
}
