//! Best-of-N wall-clock timing and time formatting.

use crate::Res;
use std::time::Instant;

/// Runs `f` `reps` times (at least once) and keeps the shortest time.
///
/// `f` measures what it wants timed itself (with [`Instant`], so that the
/// setup it does first is left out) and returns `(seconds, output)`; the
/// output of the fastest repetition is returned with its time.
pub fn best_of<T>(reps: usize, mut f: impl FnMut() -> Res<(f64, T)>) -> Res<(f64, T)> {
    let mut best: Option<(f64, T)> = None;
    for _ in 0..reps.max(1) {
        let (s, out) = f()?;
        if best.as_ref().is_none_or(|(b, _)| s < *b) {
            best = Some((s, out));
        }
    }
    best.ok_or_else(|| "no repetition ran".into())
}

/// Seconds since `t0`.
pub fn since(t0: Instant) -> f64 {
    t0.elapsed().as_secs_f64()
}

/// A duration for the table: `3.36 s`, `12.3 ms`, `850 us`.
pub fn fmt_s(s: f64) -> String {
    if !s.is_finite() {
        "-".into()
    } else if s >= 1.0 {
        format!("{s:.2} s")
    } else if s >= 1e-3 {
        let ms = s * 1e3;
        match ms {
            m if m >= 100.0 => format!("{m:.0} ms"),
            m if m >= 10.0 => format!("{m:.1} ms"),
            m => format!("{m:.2} ms"),
        }
    } else {
        format!("{:.0} us", s * 1e6)
    }
}

/// A temperature error for the table: `0.78 mK`, `2.1e-5 K`.
pub fn fmt_k(k: f64) -> String {
    if !k.is_finite() {
        "-".into()
    } else if k >= 1e-4 {
        format!("{:.2} mK", k * 1e3)
    } else {
        format!("{k:.1e} K")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats() {
        assert_eq!(fmt_s(3.361), "3.36 s");
        assert_eq!(fmt_s(0.0123), "12.3 ms");
        assert_eq!(fmt_s(0.00085), "850 us");
        assert_eq!(fmt_s(0.001), "1.00 ms");
        assert_eq!(fmt_k(0.00078), "0.78 mK");
        assert_eq!(fmt_k(2.1e-5), "2.1e-5 K");
    }
}
