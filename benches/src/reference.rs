//! The independent plate16 reference (validation/plate16, a cosine-series
//! solution of the continuous problem) and errors against it.

use crate::Res;
use std::path::Path;

/// 16 patch-centre temperatures, deg C.
pub type Points = [f64; 16];

/// reference.json: the patch centres at a few check times.
pub struct CheckTimes {
    /// Check times, s (60, 300, 600).
    pub times_s: Vec<f64>,
    /// Patch-centre temperatures at each check time.
    pub values: Vec<Points>,
}

/// reference_points.csv: the patch centres at every camera frame.
pub struct FrameSeries {
    /// Frame times, s (k x 0.115 s).
    pub times_s: Vec<f64>,
    /// Patch-centre temperatures at each frame.
    pub values: Vec<Points>,
}

impl FrameSeries {
    /// The (uniform) frame period, s.
    pub fn frame_s(&self) -> f64 {
        let n = self.times_s.len();
        if n < 2 { f64::NAN } else { (self.times_s[n - 1] - self.times_s[0]) / (n - 1) as f64 }
    }
}

fn points(v: &[f64]) -> Res<Points> {
    v.try_into().map_err(|_| format!("expected 16 patch values, found {}", v.len()).into())
}

/// Reads `reference.json`.
pub fn load_check_times(path: &Path) -> Res<CheckTimes> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let times_s: Vec<f64> = v["times_s"]
        .as_array()
        .ok_or_else(|| format!("{}: no times_s", path.display()))?
        .iter()
        .filter_map(serde_json::Value::as_f64)
        .collect();
    let values = times_s
        .iter()
        .map(|t| {
            let key = format!("{t}");
            let vals: Vec<f64> = v["patch_centres_C"][&key]
                .as_array()
                .ok_or_else(|| format!("{}: no patch_centres_C.{key}", path.display()))?
                .iter()
                .filter_map(serde_json::Value::as_f64)
                .collect();
            points(&vals)
        })
        .collect::<Res<Vec<_>>>()?;
    Ok(CheckTimes { times_s, values })
}

/// Reads a `t_s,p0..p15` CSV (the reference's, or a peer's `--series-csv`).
pub fn load_series(path: &Path) -> Res<FrameSeries> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut times_s = Vec::new();
    let mut values = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let nums: Vec<f64> = line
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| format!("{}:{}: {e}", path.display(), i + 1))?;
        if nums.len() != 17 {
            return Err(format!("{}:{}: expected 17 columns", path.display(), i + 1).into());
        }
        times_s.push(nums[0]);
        values.push(points(&nums[1..])?);
    }
    Ok(FrameSeries { times_s, values })
}

/// Largest |a - b| over the 16 points.
pub fn max_diff(a: &Points, b: &Points) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// Error of `series` against the reference at every reference frame:
/// `(max |error| K, max time offset s)`. Each frame is compared with the
/// series' row nearest in time (a peer that cannot land on the frame
/// times is charged with the difference); a series that stops early or
/// misses a frame by more than half a frame period gets an infinite error.
pub fn series_error(series: &FrameSeries, reference: &FrameSeries) -> (f64, f64) {
    let half = 0.5 * reference.frame_s();
    let (mut err, mut offset) = (0.0f64, 0.0f64);
    for (t, r) in reference.times_s.iter().zip(&reference.values) {
        let k = series.times_s.partition_point(|s| s < t);
        let best = [k.checked_sub(1), Some(k)]
            .into_iter()
            .flatten()
            .filter(|&i| i < series.times_s.len())
            .min_by(|&a, &b| (series.times_s[a] - t).abs().total_cmp(&(series.times_s[b] - t).abs()));
        match best {
            Some(i) if (series.times_s[i] - t).abs() <= half => {
                offset = offset.max((series.times_s[i] - t).abs());
                err = err.max(max_diff(&series.values[i], r));
            }
            _ => return (f64::INFINITY, f64::INFINITY),
        }
    }
    (err, offset)
}
