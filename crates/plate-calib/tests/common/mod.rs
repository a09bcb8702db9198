//! Shared by the identification tests: an independent generator of
//! recordings of the step protocol (exact Mittag-Leffler responses, camera
//! noise, quantization and FFC), written with `plate_io::RecordingWriter`;
//! and by the calibration tests, in [`calibration`].

#![allow(clippy::unwrap_used, dead_code)]

pub mod calibration;

use std::path::Path;

use plate_calib::special::MittagLeffler;
use plate_io::recording::{
    FLAG_FFC_FINISHED, FLAG_FFC_IMMINENT, FLAG_FFC_IN_PROGRESS, celsius_to_counts, rfc3339_utc,
};
use plate_io::{CameraMeta, RecordingMeta, RecordingWriter};
use rayon::prelude::*;

/// The Lepton's frame interval, s.
pub const FRAME_DT: f64 = 1.0 / 8.7;
/// Plate and background temperature before any step, deg C.
pub const AMBIENT_C: f64 = 25.0;
/// Camera noise, K (the Lepton's ~50 mK).
pub const NOISE_K: f64 = 0.05;
const W: usize = 80;
const H: usize = 60;

/// SplitMix64 with Box-Muller: reproducible Gaussian noise without a dependency.
pub struct Rng(pub u64);
impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    /// A standard normal sample.
    pub fn gauss(&mut self) -> f64 {
        let (u1, u2) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

fn meta() -> RecordingMeta {
    RecordingMeta {
        source: "plate-calib test".into(),
        created: rfc3339_utc(std::time::SystemTime::now()),
        plate_size_m: [0.1, 0.1, 0.003],
        patch_centres_m: std::array::from_fn(|p| {
            [0.0125 + 0.025 * (p % 4) as f64, 0.0125 + 0.025 * (p / 4) as f64]
        }),
        patch_size_m: [0.015, 0.015],
        camera: CameraMeta {
            width: W as u32,
            height: H as u32,
            plate_corners_px: [[14.0, 58.0], [66.0, 6.0]],
            points_px: std::array::from_fn(|p| [20.5 + 13.0 * (p % 4) as f64, 51.5 - 13.0 * (p / 4) as f64]),
            noise_std_k: Some(NOISE_K),
        },
        params: Vec::new(),
    }
}

/// One transfer function of the synthetic plant: input, output, K (deg C
/// per % duty), T, alpha.
#[derive(Debug, Clone, Copy)]
pub struct Path_ {
    pub input: usize,
    pub output: usize,
    pub k: f64,
    pub t: f64,
    pub alpha: f64,
}

/// The step protocol for `channels` in order: `+50, -50, +100, -100 %`, each
/// held `hold(channel)` s and followed by a rest as long, starting at
/// 20.37 s (between frames). Returns the command rows and the end time.
pub fn protocol(channels: &[usize], hold: impl Fn(usize) -> f64) -> (Vec<(f64, usize, i16)>, f64) {
    let mut rows = Vec::new();
    let mut t = 20.37;
    for &ch in channels {
        let h = hold(ch);
        for counts in [2000, -2000, 4000, -4000] {
            rows.push((t, ch, counts));
            rows.push((t + h, ch, 0));
            t += 2.0 * h;
        }
    }
    (rows, t)
}

/// Writes the recording of `plant` driven by `rows` up to `end` s: the
/// exact response by superposition of Mittag-Leffler step responses at the
/// command changes, plus noise, quantized to 0.01 K; an FFC every 180 s
/// (flag "imminent" 2 s before, 0.5 s of frames flagged "in progress",
/// "finished" after). Frozen frames repeat the last image, as the spec says,
/// or if `garbage_during_ffc` read 0 deg C, which a reader that uses them
/// would notice.
pub fn write_recording(
    path: &Path,
    plant: &[Path_],
    rows: &[(f64, usize, i16)],
    end: f64,
    garbage_during_ffc: bool,
) {
    write_recording_with(path, plant, rows, end, garbage_during_ffc, 0.0);
}

/// [`write_recording`] where every FFC also shifts every pixel by a
/// Gaussian offset step of `ffc_offset_std_k` (as the twin's camera does:
/// the offsets add up over the recording).
pub fn write_recording_with(
    path: &Path,
    plant: &[Path_],
    rows: &[(f64, usize, i16)],
    end: f64,
    garbage_during_ffc: bool,
    ffc_offset_std_k: f64,
) {
    let n = (end / FRAME_DT).ceil() as usize;
    let times: Vec<f64> = (0..n).map(|k| k as f64 * FRAME_DT).collect();
    let responses: Vec<Vec<f64>> = (0..16)
        .into_par_iter()
        .map(|out| {
            let mut y = vec![0.0; n];
            for p in plant.iter().filter(|p| p.output == out) {
                let ml = MittagLeffler::new(p.alpha);
                let mut jumps = Vec::new();
                let mut prev = 0.0;
                for &(t, c, counts) in rows {
                    if c == p.input {
                        let u = f64::from(counts) / 40.0;
                        jumps.push((t, u - prev));
                        prev = u;
                    }
                }
                for (yk, &t) in y.iter_mut().zip(&times) {
                    *yk +=
                        jumps.iter().map(|&(tk, du)| p.k * du * ml.step_response(p.t, t - tk)).sum::<f64>();
                }
            }
            y
        })
        .collect();

    let meta = meta();
    let pixels = meta.camera.point_pixels();
    let mut w = RecordingWriter::create(path, &meta).unwrap();
    for &(t, ch, counts) in rows {
        let mut cmd = [0i16; 16];
        cmd[ch] = counts;
        w.push_command(t, &cmd).unwrap();
    }
    let mut rng = Rng(20_260_613);
    let mut offset_rng = Rng(1_800_180);
    let (mut offset, mut was_frozen) = (0.0, false);
    let mut frame = vec![celsius_to_counts(AMBIENT_C); W * H];
    for (k, &t) in times.iter().enumerate() {
        let phase = (t - 90.0).rem_euclid(180.0);
        let frozen = t > 90.0 && phase < 0.5;
        if was_frozen && !frozen {
            offset += ffc_offset_std_k * offset_rng.gauss();
        }
        was_frozen = frozen;
        let mut flags = 0;
        if frozen {
            flags |= FLAG_FFC_IN_PROGRESS;
        } else if t > 90.0 && phase < 0.5 + FRAME_DT {
            flags |= FLAG_FFC_FINISHED;
        } else if phase > 178.0 {
            flags |= FLAG_FFC_IMMINENT;
        }
        if frozen && garbage_during_ffc {
            let mut bad = frame.clone();
            for &(c, r) in &pixels {
                bad[r * W + c] = celsius_to_counts(0.0);
            }
            w.push_frame(t, k as u32, flags, &bad).unwrap();
            continue;
        }
        if !frozen {
            for (ch, &(c, r)) in pixels.iter().enumerate() {
                let v = AMBIENT_C + offset + responses[ch][k] + NOISE_K * rng.gauss();
                frame[r * W + c] = celsius_to_counts(v);
            }
        }
        w.push_frame(t, k as u32, flags, &frame).unwrap();
        if k % 512 == 0 {
            w.flush().unwrap();
        }
    }
    w.finish().unwrap();
}
