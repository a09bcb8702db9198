//! A bank of two one-sided CUSUMs per point on the whitened residual, each
//! remembering where its current excursion started (the onset estimate).

use plate_model::N_PATCHES;

/// Two one-sided CUSUMs per point (upward and downward shifts).
#[derive(Debug, Clone, Default)]
pub(crate) struct CusumBank {
    pos: [f64; N_PATCHES],
    neg: [f64; N_PATCHES],
    start_pos: [f64; N_PATCHES],
    start_neg: [f64; N_PATCHES],
}

/// The statistic that crossed the threshold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Fired {
    /// When its excursion started (the last time it was 0), s.
    pub(crate) onset_s: f64,
    /// Its value, standard deviations.
    pub(crate) score: f64,
}

impl CusumBank {
    /// Adds one frame of whitened residuals `e` at `t_s` with reference
    /// `k`; returns the largest statistic above `h`, if any.
    pub(crate) fn update(&mut self, t_s: f64, e: &[f64; N_PATCHES], k: f64, h: f64) -> Option<Fired> {
        let mut fired: Option<Fired> = None;
        for i in 0..N_PATCHES {
            if self.pos[i] == 0.0 {
                self.start_pos[i] = t_s;
            }
            if self.neg[i] == 0.0 {
                self.start_neg[i] = t_s;
            }
            self.pos[i] = (self.pos[i] + e[i] - k).max(0.0);
            self.neg[i] = (self.neg[i] - e[i] - k).max(0.0);
            for (s, start) in [(self.pos[i], self.start_pos[i]), (self.neg[i], self.start_neg[i])] {
                if s > h && fired.is_none_or(|f| s > f.score) {
                    fired = Some(Fired { onset_s: start, score: s });
                }
            }
        }
        fired
    }

    /// Restarts every statistic from 0.
    pub(crate) fn reset(&mut self) {
        self.pos = [0.0; N_PATCHES];
        self.neg = [0.0; N_PATCHES];
    }

    /// Each point's larger statistic (upward or downward) now, standard deviations.
    pub(crate) fn by_point(&self) -> [f64; N_PATCHES] {
        std::array::from_fn(|i| self.pos[i].max(self.neg[i]))
    }

    /// The largest statistic now, standard deviations.
    pub(crate) fn max(&self) -> f64 {
        self.pos.iter().chain(&self.neg).fold(0.0_f64, |m, v| m.max(*v))
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::detector::config::siegmund_arl0;

    /// A seeded standard normal generator (splitmix64 + Box-Muller), so
    /// the tests need no random-number crate.
    pub(crate) struct Normal(u64);

    impl Normal {
        pub(crate) fn new(seed: u64) -> Self {
            Self(seed)
        }

        fn uniform(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }

        pub(crate) fn sample(&mut self) -> f64 {
            let (u, v) = (self.uniform(), self.uniform());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        }
    }

    /// The mean run length of the bank's upward CUSUM on white unit noise
    /// is what Siegmund's formula (which sets the threshold) predicts.
    #[test]
    fn run_length_on_white_noise_matches_siegmund() {
        let (k, h) = (0.5, 4.0);
        let mut rng = Normal::new(7);
        let runs = 3000;
        let mut total = 0u64;
        for _ in 0..runs {
            let mut bank = CusumBank::default();
            let mut n = 0u64;
            loop {
                n += 1;
                // Only point 0's upward statistic is watched: the others see 0 - k.
                let mut e = [0.0; N_PATCHES];
                e[0] = rng.sample();
                bank.update(n as f64, &e, k, f64::INFINITY);
                if bank.pos[0] > h {
                    break;
                }
            }
            total += n;
        }
        let mean = total as f64 / runs as f64;
        let predicted = siegmund_arl0(h, k);
        // Standard error of the mean run length is about ARL / sqrt(runs), 1.8 %.
        assert!((mean / predicted - 1.0).abs() < 0.08, "Monte Carlo ARL0 {mean:.1}, Siegmund {predicted:.1}");
    }

    #[test]
    fn a_shift_fires_with_the_onset_where_the_excursion_started() {
        let mut bank = CusumBank::default();
        let mut e = [0.0; N_PATCHES];
        for t in 0..10 {
            assert_eq!(bank.update(t as f64, &e, 0.5, 5.0), None);
        }
        // Point 3 shifts down by 2 standard deviations from t = 10 on:
        // the downward statistic grows 1.5 a frame and crosses 5 on the 4th.
        e[3] = -2.0;
        let fired: Vec<_> = (10..14).map(|t| bank.update(t as f64, &e, 0.5, 5.0)).collect();
        assert_eq!(fired[..3], [None, None, None]);
        assert_eq!(fired[3], Some(Fired { onset_s: 10.0, score: 6.0 }));
        assert_eq!(bank.max(), 6.0);
        bank.reset();
        assert_eq!(bank.max(), 0.0);
    }
}
