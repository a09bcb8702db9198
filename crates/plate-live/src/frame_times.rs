//! The distribution of the pipeline's per-frame processing time, in
//! log-spaced buckets fine enough to compare two p99s within a few per cent.
//!
//! Buckets are taken from the time in nanoseconds the way HDR histograms
//! do: below 64 ns one bucket per nanosecond; above, each power of two is
//! cut into 64 equal buckets, so a bucket is at most 1/64 (1.6 %) of its
//! lower edge wide. The index is a leading-zeros count, a shift and a mask:
//! no logarithm, no search, on the detector's thread.

/// Sub-buckets per power of two (2^SUB_BITS).
const SUB_BITS: u32 = 6;
const SUB: u64 = 1 << SUB_BITS;
/// Powers of two kept above the linear range: up to 2^(SUB_BITS + OCTAVES) ns,
/// 2^42 ns = 73 min; longer times land in the last bucket (and `max_s`).
const OCTAVES: u32 = 36;
const N_BUCKETS: usize = (SUB as usize) * (OCTAVES as usize + 1);

/// Distribution of the per-frame processing time (detector and recording,
/// from the pipeline receiving the frame to its alarm decision), with a
/// relative resolution of 1/64 (see the module's text), and the largest.
#[derive(Debug, Clone)]
pub struct FrameTimes {
    buckets: Vec<u64>,
    n: u64,
    max_s: f64,
}

impl Default for FrameTimes {
    fn default() -> Self {
        Self { buckets: vec![0; N_BUCKETS], n: 0, max_s: 0.0 }
    }
}

/// The bucket of a time of `ns` nanoseconds.
fn bucket_of(ns: u64) -> usize {
    if ns < SUB {
        return ns as usize;
    }
    let octave = 63 - ns.leading_zeros() - SUB_BITS; // >= 0: ns >= 2^SUB_BITS
    let i = (SUB * (u64::from(octave) + 1) + ((ns >> octave) & (SUB - 1))) as usize;
    i.min(N_BUCKETS - 1)
}

/// The upper edge of bucket `i`, ns (exclusive: the bucket holds times below it).
fn upper_edge_ns(i: usize) -> u64 {
    let i = i as u64;
    if i < SUB {
        return i + 1;
    }
    let octave = i / SUB - 1;
    let sub = i % SUB;
    (SUB + sub + 1) << octave
}

impl FrameTimes {
    pub(crate) fn add(&mut self, dt_s: f64) {
        // `as` saturates: a negative or NaN time counts as 0, a huge one as the last bucket.
        let ns = (dt_s * 1e9) as u64;
        self.buckets[bucket_of(ns)] += 1;
        self.n += 1;
        self.max_s = self.max_s.max(dt_s);
    }

    /// Frames timed.
    pub fn count(&self) -> u64 {
        self.n
    }

    /// The `q` quantile (0..=1), s, to its bucket's upper edge (at most
    /// 1.6 % above the true value, and never above the largest time); 0
    /// before any frame.
    pub fn quantile_s(&self, q: f64) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let target = (q.clamp(0.0, 1.0) * self.n as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (i, &c) in self.buckets.iter().enumerate() {
            seen += c;
            if seen >= target {
                if i + 1 == N_BUCKETS {
                    return self.max_s;
                }
                return (upper_edge_ns(i) as f64 * 1e-9).min(self.max_s);
            }
        }
        self.max_s
    }

    /// The longest, s.
    pub fn max_s(&self) -> f64 {
        self.max_s
    }

    /// Adds `other`'s times to these (as if every frame had been timed here):
    /// for pooling runs interleaved with others.
    pub fn merge(&mut self, other: &FrameTimes) {
        for (a, b) in self.buckets.iter_mut().zip(&other.buckets) {
            *a += b;
        }
        self.n += other.n;
        self.max_s = self.max_s.max(other.max_s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_time_lies_in_its_bucket_and_buckets_are_at_most_one_64th_wide() {
        let mut prev_upper = 0;
        for i in 0..N_BUCKETS - 1 {
            let (lo, hi) = (prev_upper, upper_edge_ns(i));
            assert!(hi > lo, "bucket {i}: [{lo}, {hi})");
            assert_eq!(bucket_of(lo), i, "lower edge {lo}");
            assert_eq!(bucket_of(hi - 1), i, "last ns {}", hi - 1);
            if lo >= SUB {
                assert!((hi - lo) as f64 <= lo as f64 / 64.0, "bucket {i}: [{lo}, {hi}) too wide");
            }
            prev_upper = hi;
        }
        assert_eq!(bucket_of(u64::MAX), N_BUCKETS - 1);
    }

    #[test]
    fn quantiles_are_within_two_percent_of_the_exact_ones() {
        // Times from 20 us to 60 us and a tail to 3 ms, in a scrambled order.
        let mut times: Vec<f64> = (0..10_000u64)
            .map(|k| {
                let u = ((k.wrapping_mul(2_654_435_761) % 10_000) as f64 + 0.5) / 10_000.0;
                if u < 0.98 { 20e-6 + 40e-6 * u } else { 60e-6 + 3e-3 * (u - 0.98) * 50.0 }
            })
            .collect();
        let mut ft = FrameTimes::default();
        for &t in &times {
            ft.add(t);
        }
        times.sort_by(f64::total_cmp);
        assert_eq!(ft.count(), 10_000);
        for q in [0.01, 0.5, 0.9, 0.99, 0.999] {
            let exact = times[(q * times.len() as f64).ceil() as usize - 1];
            let got = ft.quantile_s(q);
            assert!(got >= exact && got <= exact * 1.02, "q {q}: {got} s against {exact} s");
        }
        assert_eq!(ft.quantile_s(1.0), ft.max_s());
        assert_eq!(ft.max_s(), times[times.len() - 1]);
    }

    #[test]
    fn a_4_us_shift_of_a_40_us_p99_is_seen() {
        // The 10 % target: 40 us against 44 us must differ (10-us buckets could not tell).
        let (mut a, mut b) = (FrameTimes::default(), FrameTimes::default());
        for k in 0..1000 {
            a.add(40e-6 * (k as f64 / 1000.0));
            b.add(44e-6 * (k as f64 / 1000.0));
        }
        let r = b.quantile_s(0.99) / a.quantile_s(0.99);
        assert!((r - 1.1).abs() < 0.02, "ratio {r}");
    }

    #[test]
    fn merged_times_give_the_quantiles_of_the_pooled_times() {
        let (mut a, mut b, mut all) = (FrameTimes::default(), FrameTimes::default(), FrameTimes::default());
        for k in 0..3000u64 {
            let t = 1e-6 * (1.0 + (k.wrapping_mul(2_654_435_761) % 997) as f64);
            if k % 3 == 0 {
                a.add(t)
            } else {
                b.add(t)
            }
            all.add(t);
        }
        a.merge(&b);
        assert_eq!(a.count(), 3000);
        assert_eq!(a.max_s(), all.max_s());
        for q in [0.1, 0.5, 0.99] {
            assert_eq!(a.quantile_s(q), all.quantile_s(q), "q {q}");
        }
    }

    #[test]
    fn empty_and_out_of_range_times() {
        let mut ft = FrameTimes::default();
        assert_eq!(ft.quantile_s(0.99), 0.0);
        ft.add(-1.0);
        ft.add(f64::NAN);
        ft.add(1e9);
        assert_eq!(ft.count(), 3);
        assert_eq!(ft.quantile_s(0.1), 1e-9);
        assert_eq!(ft.quantile_s(1.0), 1e9);
    }
}
