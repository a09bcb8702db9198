//! Pixel noise by position: the noise of pixel `i` in frame `k` is a pure
//! function of the run's seed, `k` and `i` (a counter-based generator).
//!
//! So one pixel's noise can be drawn without the others': the Python
//! `Twin` reads the 16 measurement points every frame and the whole image
//! only when asked (`Simulation::set_lazy_frames`), and both must be the
//! frame a run would have taken. With one sequential stream every frame
//! had to draw all 4,800 values to stay in step: more than half of a
//! reduced twin's time per frame.
//!
//! Each pixel of each frame gets its own SplitMix64 stream, started at a
//! hash of (seed key, frame, pixel); the normal variate is rand_distr's
//! ziggurat on that stream (one draw, rarely a few more). SplitMix64's
//! output function is a full-avalanche 64-bit mixer (the one
//! `java.util.SplittableRandom` uses), so neighbouring pixels and frames
//! get unrelated streams; the unit tests check the moments and that
//! neighbours do not correlate.

use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_xoshiro::SplitMix64;

/// SplitMix64's increment (2^64 / golden ratio).
const GAMMA: u64 = 0x9e37_79b9_7f4a_7c15;

/// SplitMix64's output mixer (Stafford's variant 13).
#[inline]
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The run's pixel noise: one key, drawn from the run's seed.
#[derive(Debug, Clone, Copy)]
pub(super) struct PixelNoise {
    key: u64,
}

impl PixelNoise {
    /// The noise of a run whose seed stream gave `key`.
    pub(super) fn new(key: u64) -> Self {
        Self { key }
    }

    /// The noise of frame number `k` (the camera's frame index, dropped and
    /// frozen frames counted).
    pub(super) fn frame(&self, k: u64) -> FrameNoise {
        FrameNoise { key: mix(self.key ^ mix(k.wrapping_mul(GAMMA).wrapping_add(GAMMA))) }
    }
}

/// One frame's pixel noise.
#[derive(Debug, Clone, Copy)]
pub(super) struct FrameNoise {
    key: u64,
}

impl FrameNoise {
    /// A standard normal draw for pixel `i` (row-major index), the same
    /// however often and in whatever order the pixels are asked for.
    #[inline]
    pub(super) fn normal(&self, i: usize) -> f64 {
        let start = mix(self.key.wrapping_add((i as u64).wrapping_mul(GAMMA)));
        SplitMix64::seed_from_u64(start).sample(StandardNormal)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: usize = 80;
    const N_PIXELS: usize = 80 * 60;
    const FRAMES: u64 = 100;

    fn draws(noise: &PixelNoise) -> Vec<Vec<f64>> {
        (0..FRAMES).map(|k| (0..N_PIXELS).map(|i| noise.frame(k).normal(i)).collect()).collect()
    }

    /// Pearson correlation of paired samples.
    fn corr(pairs: &[(f64, f64)]) -> f64 {
        let n = pairs.len() as f64;
        let (ma, mb) = pairs.iter().fold((0.0, 0.0), |(a, b), &(x, y)| (a + x / n, b + y / n));
        let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
        for &(x, y) in pairs {
            sab += (x - ma) * (y - mb);
            saa += (x - ma).powi(2);
            sbb += (y - mb).powi(2);
        }
        sab / (saa * sbb).sqrt()
    }

    /// 480,000 draws (100 frames of 80 x 60): mean 0, variance 1, the
    /// normal's kurtosis and tail, each within about 5 standard errors.
    #[test]
    fn draws_are_standard_normal() {
        let all: Vec<f64> = draws(&PixelNoise::new(7)).concat();
        let n = all.len() as f64;
        let mean = all.iter().sum::<f64>() / n;
        let var = all.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / n;
        let kurt = all.iter().map(|z| (z - mean).powi(4)).sum::<f64>() / n / var.powi(2);
        let tail = all.iter().filter(|z| z.abs() > 3.0).count() as f64 / n;
        assert!(mean.abs() < 5.0 / n.sqrt(), "mean {mean}");
        assert!((var - 1.0).abs() < 5.0 * (2.0 / n).sqrt(), "variance {var}");
        assert!((kurt - 3.0).abs() < 5.0 * (24.0 / n).sqrt(), "kurtosis {kurt}");
        // P(|z| > 3) = 0.0026998; binomial standard error ~7.5e-5.
        assert!((tail - 0.0026998).abs() < 4e-4, "tail fraction {tail}");
    }

    /// Neighbours in a row, in a column, the same pixel in consecutive
    /// frames, and the same pixel under two run keys do not correlate
    /// (|r| within 5 standard errors of 0).
    #[test]
    fn neighbours_frames_and_runs_are_independent() {
        let a = draws(&PixelNoise::new(7));
        let b = draws(&PixelNoise::new(8));
        let mut row = Vec::new();
        let mut col = Vec::new();
        let mut next_frame = Vec::new();
        let mut other_run = Vec::new();
        for k in 0..FRAMES as usize {
            for i in 0..N_PIXELS {
                if i % W + 1 < W {
                    row.push((a[k][i], a[k][i + 1]));
                }
                if i + W < N_PIXELS {
                    col.push((a[k][i], a[k][i + W]));
                }
                if k + 1 < FRAMES as usize {
                    next_frame.push((a[k][i], a[k + 1][i]));
                }
                other_run.push((a[k][i], b[k][i]));
            }
        }
        for (what, pairs) in
            [("row", row), ("column", col), ("next frame", next_frame), ("other run", other_run)]
        {
            let r = corr(&pairs);
            assert!(r.abs() < 5.0 / (pairs.len() as f64).sqrt(), "{what} neighbours correlate: r = {r}");
        }
    }

    /// A pixel's draw is the same whenever and however often it is asked.
    #[test]
    fn a_pixel_draws_the_same_in_any_order() {
        let f = PixelNoise::new(3).frame(41);
        let forward: Vec<f64> = (0..N_PIXELS).map(|i| f.normal(i)).collect();
        let backward: Vec<f64> = (0..N_PIXELS).rev().map(|i| f.normal(i)).collect();
        assert!(forward.iter().eq(backward.iter().rev()));
        assert_ne!(f.normal(5), PixelNoise::new(3).frame(42).normal(5));
    }
}
