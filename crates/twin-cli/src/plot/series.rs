//! Pure helpers on series, times and ticks: what is drawn, computed
//! without drawing (unit-tested here).

use std::path::Path;

use anyhow::{Result, bail};
use plotters::coord::ranged1d::{BoldPoints, Ranged};
use plotters::coord::types::RangedCoordf64;

/// Points drawn per line at most; more add nothing at figure resolution.
pub(super) const MAX_POINTS_PER_LINE: usize = 4000;
/// Where the default heat-map times fall in the frames' time span.
pub(super) const DEFAULT_TIME_FRACTIONS: [f64; 4] = [0.25, 0.5, 0.75, 1.0];

/// The heat-map times: the requested ones (each finite, duplicates of one
/// file name dropped), or by default [`DEFAULT_TIME_FRACTIONS`] of the
/// frames' span, rounded to 0.1 s (1 s for spans over 100 s), the last one
/// exactly at the last frame.
pub(super) fn heatmap_times(frame_times: &[f64], requested: &[f64]) -> Result<Vec<f64>> {
    let mut out: Vec<f64> = Vec::new();
    if requested.is_empty() {
        let (lo, hi) = finite_range(frame_times.iter().copied()).unwrap_or((0.0, 0.0));
        let step = if hi - lo > 100.0 { 1.0 } else { 0.1 };
        for f in DEFAULT_TIME_FRACTIONS {
            let t = if f >= 1.0 { hi } else { ((lo + f * (hi - lo)) / step).round() * step };
            out.push(t);
        }
    } else {
        if let Some(t) = requested.iter().find(|t| !t.is_finite()) {
            bail!("heat-map time {t} s is not finite; allowed: finite times in seconds");
        }
        out.extend_from_slice(requested);
    }
    let mut seen = std::collections::HashSet::new();
    out.retain(|t| seen.insert(time_label(*t)));
    Ok(out)
}

/// A time as it appears in file names: up to 3 decimals, no trailing zeros.
pub(super) fn time_label(t_s: f64) -> String {
    let s = format!("{t_s:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".to_string() } else { s.to_string() }
}

/// Index of the time nearest `t`; the first of equally near ones.
pub(super) fn nearest_index(times: &[f64], t: f64) -> Option<usize> {
    times
        .iter()
        .enumerate()
        .filter(|(_, x)| x.is_finite())
        .min_by(|a, b| (a.1 - t).abs().total_cmp(&(b.1 - t).abs()))
        .map(|(i, _)| i)
}

pub(super) fn finite_range(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values.into_iter().filter(|v| v.is_finite()).fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// A range with room: never empty, `pad` of its width added on both sides.
pub(super) fn padded(range: Option<(f64, f64)>, pad: f64, min_width: f64) -> (f64, f64) {
    let (lo, hi) = range.unwrap_or((0.0, 1.0));
    let (lo, hi) = if hi - lo < min_width {
        let mid = 0.5 * (lo + hi);
        (mid - 0.5 * min_width, mid + 0.5 * min_width)
    } else {
        (lo, hi)
    };
    let d = (hi - lo) * pad;
    (lo - d, hi + d)
}

/// Keeps at most about `max_points` points of a series for drawing: the
/// first and the last, and in each of `max_points / 2` buckets of
/// consecutive points its minimum and maximum in their order, so that
/// spikes (an FFC step, a fault) survive while a 10-hour recording draws in
/// milliseconds.
pub(super) fn decimate(points: &[(f64, f64)], max_points: usize) -> Vec<(f64, f64)> {
    let n = points.len();
    if n <= max_points.max(4) {
        return points.to_vec();
    }
    let buckets = (max_points / 2).max(1);
    let mut out = Vec::with_capacity(2 * buckets + 2);
    out.push(points[0]);
    for b in 0..buckets {
        let bucket = &points[b * n / buckets..(b + 1) * n / buckets];
        let (mut lo, mut hi) = (0, 0);
        for (i, p) in bucket.iter().enumerate() {
            if p.1 < bucket[lo].1 {
                lo = i;
            }
            if p.1 > bucket[hi].1 {
                hi = i;
            }
        }
        let (first, second) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        out.push(bucket[first]);
        if second != first {
            out.push(bucket[second]);
        }
    }
    out.push(points[n - 1]);
    out.dedup();
    out
}

/// Runs of frames with `bit` set, as `[time of the first, time of the frame
/// after the run)`; a run at the end closes at the last frame.
pub(super) fn flag_intervals(times: &[f64], flags: &[u16], bit: u16) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut start = None;
    for (&t, &f) in times.iter().zip(flags) {
        if f & bit != 0 {
            start.get_or_insert(t);
        } else if let Some(s) = start.take() {
            out.push((s, t));
        }
    }
    if let (Some(s), Some(&last)) = (start, times.last()) {
        out.push((s, last));
    }
    out
}

/// One channel of a zero-order-hold schedule as a step line from `t_lo` to
/// `t_hi`: `initial` before the first row; of rows with one time the last
/// holds. Non-finite values break the line (the setpoint of an uncontrolled
/// channel), so the result is a list of segments.
pub(super) fn step_segments(
    times: &[f64],
    values: &[f64],
    initial: f64,
    t_lo: f64,
    t_hi: f64,
) -> Vec<Vec<(f64, f64)>> {
    let mut segments = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    let mut value = initial;
    let clamp = |t: f64| t.clamp(t_lo, t_hi);
    if value.is_finite() {
        cur.push((t_lo, value));
    }
    for (&t, &v) in times.iter().zip(values) {
        if v == value || (v.is_nan() && value.is_nan()) {
            continue;
        }
        let t = clamp(t);
        if value.is_finite() {
            cur.push((t, value));
        }
        if v.is_finite() {
            cur.push((t, v));
        } else if !cur.is_empty() {
            segments.push(std::mem::take(&mut cur));
        }
        value = v;
    }
    if value.is_finite() {
        cur.push((t_hi, value));
    }
    if !cur.is_empty() {
        segments.push(cur);
    }
    segments
}

/// Display unit of the time axis, chosen by the span.
pub(super) fn time_unit(span_s: f64) -> (f64, &'static str) {
    if span_s > 3.0 * 3600.0 {
        (3600.0, "h")
    } else if span_s > 20.0 * 60.0 {
        (60.0, "min")
    } else {
        (1.0, "s")
    }
}

/// Tick values of an axis, where plotters' mesh draws its bold lines.
pub(super) fn ticks(range: (f64, f64), n: usize) -> Vec<f64> {
    RangedCoordf64::from(range.0..range.1).key_points(BoldPoints(n))
}

/// A tick value with as few decimals as show every tick exactly.
pub(super) fn tick_text(v: f64, ticks: &[f64]) -> String {
    let exact = |d: i32| {
        let k = 10f64.powi(d);
        ticks.iter().all(|t| ((t * k).round() - t * k).abs() < 1e-6 * k.max(1.0))
    };
    let decimals = (0..=6).find(|&d| exact(d)).unwrap_or(6) as usize;
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

/// Merges intervals after widening each to at least `min_w` (so that a
/// half-second FFC shows on a 10-hour axis), sorted by start.
pub(super) fn merge_intervals(intervals: &[(f64, f64)], min_w: f64) -> Vec<(f64, f64)> {
    let mut v: Vec<(f64, f64)> = intervals
        .iter()
        .filter(|(a, b)| a.is_finite() && !b.is_nan())
        .map(|&(a, b)| (a, b.max(a + min_w)))
        .collect();
    v.sort_by(|p, q| p.0.total_cmp(&q.0));
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(v.len());
    for (a, b) in v {
        match out.last_mut() {
            Some(last) if a <= last.1 => last.1 = last.1.max(b),
            _ => out.push((a, b)),
        }
    }
    out
}

/// A file name for a figure's title.
pub(super) fn display_name(path: &Path) -> String {
    path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;
    use plate_io::recording::FLAG_FFC_IN_PROGRESS;

    #[test]
    fn decimation_keeps_ends_and_extremes_within_the_budget() {
        let mut pts: Vec<(f64, f64)> = (0..100_000).map(|i| (i as f64, (i as f64 * 0.01).sin())).collect();
        pts[54_321].1 = 10.0; // a one-sample spike must survive
        pts[77_777].1 = -10.0;
        let d = decimate(&pts, 1000);
        assert!(d.len() <= 1002, "{} points", d.len());
        assert_eq!(d.first(), pts.first());
        assert_eq!(d.last(), pts.last());
        assert!(d.contains(&(54_321.0, 10.0)));
        assert!(d.contains(&(77_777.0, -10.0)));
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0), "time order kept");
        let short = &pts[..500];
        assert_eq!(decimate(short, 1000), short.to_vec());
    }

    #[test]
    fn steps_hold_each_value_until_the_next_row() {
        // 0 before the first row; rows at 2 s (100) and 5 s (-50, then 30 at
        // the same time: the later holds).
        let segs = step_segments(&[2.0, 5.0, 5.0], &[100.0, -50.0, 30.0], 0.0, 0.0, 10.0);
        assert_eq!(
            segs,
            vec![vec![
                (0.0, 0.0),
                (2.0, 0.0),
                (2.0, 100.0),
                (5.0, 100.0),
                (5.0, -50.0),
                (5.0, -50.0),
                (5.0, 30.0),
                (10.0, 30.0)
            ]]
        );
        // NaN (an uncontrolled channel) breaks the line; times clamp to the axis.
        let segs = step_segments(&[-1.0, 3.0, 4.0], &[20.0, f64::NAN, 25.0], f64::NAN, 0.0, 6.0);
        assert_eq!(segs, vec![vec![(0.0, 20.0), (3.0, 20.0)], vec![(4.0, 25.0), (6.0, 25.0)]]);
    }

    #[test]
    fn short_intervals_widen_and_overlapping_ones_merge() {
        let m = merge_intervals(
            &[(5.0, 5.1), (0.0, 1.0), (0.5, 2.0), (5.5, f64::INFINITY), (f64::NAN, 1.0)],
            0.3,
        );
        assert_eq!(m, vec![(0.0, 2.0), (5.0, 5.3), (5.5, f64::INFINITY)]);
    }

    #[test]
    fn ffc_intervals_run_to_the_next_frame() {
        let t = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5];
        let f = [0, 2, 2 | 1, 4, 2, 2];
        assert_eq!(flag_intervals(&t, &f, FLAG_FFC_IN_PROGRESS), vec![(0.1, 0.3), (0.4, 0.5)]);
    }

    #[test]
    fn default_times_spread_over_the_frames_and_end_at_the_last() -> Result<()> {
        let t: Vec<f64> = (0..991).map(|k| k as f64 / 9.0).collect(); // 0 ..= 110 s
        let times = heatmap_times(&t, &[])?;
        assert_eq!(times, vec![28.0, 55.0, 83.0, 110.0]);
        assert_eq!(heatmap_times(&t, &[5.0, 5.0004, 7.5])?, vec![5.0, 7.5]);
        assert!(heatmap_times(&t, &[f64::NAN]).is_err());
        Ok(())
    }

    #[test]
    fn time_labels_and_nearest_frames() {
        assert_eq!(time_label(110.0), "110");
        assert_eq!(time_label(27.5), "27.5");
        assert_eq!(time_label(109.93), "109.93");
        assert_eq!(time_label(-0.0001), "0");
        assert_eq!(nearest_index(&[0.0, 1.0, 2.0], 1.4), Some(1));
        assert_eq!(nearest_index(&[0.0, 1.0, 2.0], 99.0), Some(2));
        assert_eq!(nearest_index(&[], 1.0), None);
    }

    #[test]
    fn tick_labels_have_the_decimals_the_ticks_need() {
        let t = [24.7, 24.8, 24.900000000000002, 25.0];
        assert_eq!(t.map(|v| tick_text(v, &t)), ["24.7", "24.8", "24.9", "25.0"]);
        let t = [0.0, 0.25, 0.5];
        assert_eq!(tick_text(0.25, &t), "0.25");
        let t = [-4000.0, -2000.0, 0.0, 2000.0];
        assert_eq!(t.map(|v| tick_text(v, &t)), ["-4000", "-2000", "0", "2000"]);
        assert_eq!(tick_text(-0.0001, &[-0.0001, 1.0]), "-0.0001");
        assert_eq!(tick_text(-0.0, &[-0.0, 1.0]), "0");
    }
}
