//! Shared fixtures: a plausible rig description and a recording writer.

use plate_io::recording::rfc3339_utc;
use plate_io::{CameraMeta, ParamValue, RecordingMeta, RecordingWriter};
use std::path::Path;

/// Image size of the FLIR Lepton.
pub const W: usize = 80;
/// Image height of the FLIR Lepton.
pub const H: usize = 60;

/// A 100 mm x 100 mm x 3 mm plate with 16 patches on a 25 mm grid, seen by
/// an 80 x 60 camera mirrored in y, like the foreign sample.
pub fn sample_meta() -> RecordingMeta {
    let centres = std::array::from_fn(|p| [0.0125 + 0.025 * (p % 4) as f64, 0.0125 + 0.025 * (p / 4) as f64]);
    let points = std::array::from_fn(|p| [20.5 + 13.0 * (p % 4) as f64, 51.5 - 13.0 * (p / 4) as f64]);
    RecordingMeta {
        source: "twin".into(),
        // A fixed instant: two calls (the writer's and the test's expectation)
        // must agree even when a second boundary passes between them.
        created: rfc3339_utc(std::time::UNIX_EPOCH + std::time::Duration::from_secs(1_797_500_000)),
        plate_size_m: [0.1, 0.1, 0.003],
        patch_centres_m: centres,
        patch_size_m: [0.015, 0.015],
        camera: CameraMeta {
            width: W as u32,
            height: H as u32,
            plate_corners_px: [[14.0, 58.0], [66.0, 6.0]],
            points_px: points,
            noise_std_k: Some(0.05),
        },
        params: vec![
            ("k".into(), ParamValue::F64(167.0)),
            ("g".into(), ParamValue::F64s((0..16).map(|i| 0.1 * i as f64).collect())),
            ("sink_model".into(), ParamValue::Str("lumped µ-sink".into())),
            ("sink_dynamic".into(), ParamValue::I64(1)),
        ],
    }
}

/// Counts of pixel (row r, col c) in frame k: distinct everywhere, so a
/// swapped axis or an off-by-one frame shows.
pub fn pixel(k: usize, r: usize, c: usize) -> u16 {
    (29_000 + (k * 7 + r * 3 + c) % 3000) as u16
}

/// Frame k as the writer takes it (row-major).
pub fn frame(k: usize) -> Vec<u16> {
    let mut v = Vec::with_capacity(W * H);
    for r in 0..H {
        for c in 0..W {
            v.push(pixel(k, r, c));
        }
    }
    v
}

/// Writes a small valid recording: `n` frames at 9 Hz, commands at 1 Hz.
pub fn write_simple(path: &Path, n: usize) {
    let mut w = RecordingWriter::create(path, &sample_meta()).unwrap();
    for k in 0..n {
        w.push_frame(k as f64 / 9.0, k as u32, 0, &frame(k)).unwrap();
        if k % 9 == 0 {
            let mut u = [0i16; 16];
            u[(k / 9) % 16] = 2000;
            w.push_command(k as f64 / 9.0, &u).unwrap();
        }
    }
    w.finish().unwrap();
}
