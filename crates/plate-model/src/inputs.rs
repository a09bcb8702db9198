//! Input schedules: what the host commands each Peltier, in PWM counts,
//! as a function of time. The total command is the sum of all schedules
//! (plus the controller's output), rounded and clamped to -4000..4000.

use crate::{N_PATCHES, PWM_FULL_COUNTS};
use serde::{Deserialize, Serialize};

/// One row of a command table: time and the 16 commands from then on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TableRow {
    /// Time the row takes effect, s.
    pub t_s: f64,
    /// Commands, counts.
    pub counts: [f64; N_PATCHES],
}

/// One input schedule of a scenario (`[[inputs]]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum InputSpec {
    /// A constant command from `t_start_s` on.
    Constant {
        /// Channels it drives (0-based patch indices; default all 16).
        #[serde(default)]
        channels: Option<Vec<usize>>,
        /// Command, counts.
        counts: f64,
        /// When it starts, s.
        #[serde(default)]
        t_start_s: f64,
    },
    /// Piecewise-constant levels: `counts[k]` from `times_s[k]` on; 0 before the first.
    Steps {
        /// Channels it drives (default all).
        #[serde(default)]
        channels: Option<Vec<usize>>,
        /// Switching times, s, increasing.
        times_s: Vec<f64>,
        /// Level after each switching time, counts.
        counts: Vec<f64>,
    },
    /// A linear ramp from `from_counts` at `t_start_s` to `to_counts` at
    /// `t_end_s`, held after; 0 before.
    Ramp {
        /// Channels it drives (default all).
        #[serde(default)]
        channels: Option<Vec<usize>>,
        /// Start, s.
        t_start_s: f64,
        /// End, s.
        t_end_s: f64,
        /// Level at the start, counts.
        from_counts: f64,
        /// Level at the end and after, counts.
        to_counts: f64,
    },
    /// A pseudo-random binary sequence: `offset_counts +/- amplitude_counts`,
    /// one bit per `bit_period_s`, independent per channel, reproducible
    /// from `seed`; 0 outside [t_start_s, t_end_s).
    Prbs {
        /// Channels it drives (default all).
        #[serde(default)]
        channels: Option<Vec<usize>>,
        /// Half the peak-to-peak swing, counts.
        amplitude_counts: f64,
        /// Centre level, counts.
        #[serde(default)]
        offset_counts: f64,
        /// Duration of one bit, s.
        bit_period_s: f64,
        /// Start, s.
        #[serde(default)]
        t_start_s: f64,
        /// End, s (default: never).
        #[serde(default = "f64_infinity")]
        t_end_s: f64,
        /// Seed of the sequence.
        #[serde(default = "one")]
        seed: u64,
    },
    /// A table of commands read from a CSV file (columns `t_s,u0,...,u15`),
    /// held from each row's time to the next (zero-order hold).
    Table {
        /// The CSV file, relative to the scenario file.
        file: String,
        /// The rows, filled in by the scenario loader.
        #[serde(skip)]
        rows: Vec<TableRow>,
    },
    /// The PHELP identification protocol: each channel in turn is stepped
    /// to each amplitude, of both signs when `both_signs`, for `step_s`,
    /// then rests at 0 for `rest_s`.
    Identification {
        /// Channels, in the order they are stepped (default all).
        #[serde(default)]
        channels: Option<Vec<usize>>,
        /// Step amplitudes, counts.
        amplitudes_counts: Vec<f64>,
        /// Step each amplitude up and down.
        #[serde(default = "yes")]
        both_signs: bool,
        /// How long each step is held, s.
        step_s: f64,
        /// How long the channel rests at 0 after each step, s.
        rest_s: f64,
        /// When the first step starts, s.
        #[serde(default)]
        t_start_s: f64,
    },
}

fn f64_infinity() -> f64 {
    f64::INFINITY
}
fn one() -> u64 {
    1
}
fn yes() -> bool {
    true
}

/// SplitMix64: a tiny, well-mixed hash for reproducible PRBS bits.
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl InputSpec {
    /// The channels this schedule drives.
    pub fn channels(&self) -> Vec<usize> {
        let given = match self {
            InputSpec::Constant { channels, .. }
            | InputSpec::Steps { channels, .. }
            | InputSpec::Ramp { channels, .. }
            | InputSpec::Prbs { channels, .. }
            | InputSpec::Identification { channels, .. } => channels.clone(),
            InputSpec::Table { .. } => None,
        };
        given.unwrap_or_else(|| (0..N_PATCHES).collect())
    }

    /// Adds this schedule's commands at time `t_s` to `out` (counts).
    pub fn add_counts(&self, t_s: f64, out: &mut [f64; N_PATCHES]) {
        match self {
            InputSpec::Table { rows, .. } => {
                let k = rows.partition_point(|r| r.t_s <= t_s);
                if k > 0 {
                    for (o, v) in out.iter_mut().zip(rows[k - 1].counts) {
                        *o += v;
                    }
                }
            }
            InputSpec::Identification {
                channels,
                amplitudes_counts,
                both_signs,
                step_s,
                rest_s,
                t_start_s,
            } => {
                let chans = channels.clone().unwrap_or_else(|| (0..N_PATCHES).collect());
                let signs: &[f64] = if *both_signs { &[1.0, -1.0] } else { &[1.0] };
                let per_step = step_s + rest_s;
                let per_channel = per_step * (amplitudes_counts.len() * signs.len()) as f64;
                let rel = t_s - t_start_s;
                if rel < 0.0 || per_channel <= 0.0 {
                    return;
                }
                let ci = (rel / per_channel).floor() as usize;
                let Some(&ch) = chans.get(ci) else { return };
                let within = rel - ci as f64 * per_channel;
                let si =
                    ((within / per_step).floor() as usize).min(amplitudes_counts.len() * signs.len() - 1);
                if within - si as f64 * per_step < *step_s {
                    out[ch] += amplitudes_counts[si / signs.len()] * signs[si % signs.len()];
                }
            }
            _ => {
                let v = self.channel_value(t_s);
                if v != 0.0 || matches!(self, InputSpec::Prbs { .. }) {
                    for ch in self.channels() {
                        out[ch] += match self {
                            InputSpec::Prbs { .. } => self.prbs_value(ch, t_s),
                            _ => v,
                        };
                    }
                }
            }
        }
    }

    /// The common value of the channel-independent kinds at `t_s`.
    fn channel_value(&self, t_s: f64) -> f64 {
        match self {
            InputSpec::Constant { counts, t_start_s, .. } if t_s >= *t_start_s => *counts,
            InputSpec::Steps { times_s, counts, .. } => {
                let k = times_s.partition_point(|&t| t <= t_s);
                if k == 0 { 0.0 } else { counts[k - 1] }
            }
            InputSpec::Ramp { t_start_s, t_end_s, from_counts, to_counts, .. } => {
                if t_s < *t_start_s {
                    0.0
                } else if t_s >= *t_end_s {
                    *to_counts
                } else {
                    from_counts + (to_counts - from_counts) * (t_s - t_start_s) / (t_end_s - t_start_s)
                }
            }
            _ => 0.0,
        }
    }

    fn prbs_value(&self, ch: usize, t_s: f64) -> f64 {
        let InputSpec::Prbs {
            amplitude_counts, offset_counts, bit_period_s, t_start_s, t_end_s, seed, ..
        } = self
        else {
            return 0.0;
        };
        if t_s < *t_start_s || t_s >= *t_end_s {
            return 0.0;
        }
        let k = ((t_s - t_start_s) / bit_period_s).floor() as u64;
        let bit = splitmix64(seed.wrapping_mul(0x1000_0000_01B3) ^ ((ch as u64) << 48) ^ k) & 1;
        offset_counts + if bit == 1 { *amplitude_counts } else { -*amplitude_counts }
    }

    /// Times in [0, t_end_s] at which this schedule jumps. Between them it
    /// is constant, except for ramps (sampled at the command ticks).
    pub fn breakpoints(&self, t_end_s: f64) -> Vec<f64> {
        let mut t = match self {
            InputSpec::Constant { t_start_s, .. } => vec![*t_start_s],
            InputSpec::Steps { times_s, .. } => times_s.clone(),
            InputSpec::Ramp { t_start_s, t_end_s, .. } => vec![*t_start_s, *t_end_s],
            InputSpec::Prbs { bit_period_s, t_start_s, t_end_s: stop, .. } => {
                let stop = stop.min(t_end_s);
                let n = ((stop - t_start_s) / bit_period_s).ceil().max(0.0) as usize;
                let mut v: Vec<f64> = (0..n).map(|k| t_start_s + k as f64 * bit_period_s).collect();
                v.push(stop);
                v
            }
            InputSpec::Table { rows, .. } => rows.iter().map(|r| r.t_s).collect(),
            InputSpec::Identification { step_s, rest_s, t_start_s, .. } => (0..self.identification_steps())
                .flat_map(|k| {
                    let t0 = t_start_s + k as f64 * (step_s + rest_s);
                    [t0, t0 + step_s]
                })
                .collect(),
        };
        t.retain(|&x| x.is_finite() && (0.0..=t_end_s).contains(&x));
        t
    }

    /// The time by which this schedule has done everything it will do (None: never ends).
    pub fn natural_end_s(&self) -> Option<f64> {
        match self {
            InputSpec::Identification { step_s, rest_s, t_start_s, .. } => {
                Some(t_start_s + self.identification_steps() as f64 * (step_s + rest_s))
            }
            InputSpec::Table { rows, .. } => rows.last().map(|r| r.t_s),
            _ => None,
        }
    }

    /// Number of steps of the identification protocol (0 for other kinds):
    /// channels x amplitudes x signs.
    fn identification_steps(&self) -> usize {
        match self {
            InputSpec::Identification { channels, amplitudes_counts, both_signs, .. } => {
                let n_ch = channels.as_ref().map_or(N_PATCHES, Vec::len);
                n_ch * amplitudes_counts.len() * if *both_signs { 2 } else { 1 }
            }
            _ => 0,
        }
    }

    /// Whether the schedule varies continuously somewhere (a ramp).
    pub fn is_continuous(&self) -> bool {
        matches!(self, InputSpec::Ramp { .. })
    }
}

/// Rounds and clamps commands to the board's integer range.
pub fn to_pwm_counts(counts: &[f64; N_PATCHES]) -> [i16; N_PATCHES] {
    let lim = PWM_FULL_COUNTS as f64;
    std::array::from_fn(|p| counts[p].round().clamp(-lim, lim) as i16)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identification_steps_each_channel_in_turn_with_both_signs() {
        let s = InputSpec::Identification {
            channels: Some(vec![2, 5]),
            amplitudes_counts: vec![1000.0, 2000.0],
            both_signs: true,
            step_s: 10.0,
            rest_s: 5.0,
            t_start_s: 1.0,
        };
        let at = |t| {
            let mut u = [0.0; N_PATCHES];
            s.add_counts(t, &mut u);
            u
        };
        assert_eq!(at(0.5), [0.0; N_PATCHES]);
        assert_eq!(at(1.0)[2], 1000.0);
        assert_eq!(at(11.0)[2], 0.0);
        assert_eq!(at(16.0)[2], -1000.0);
        assert_eq!(at(31.0)[2], 2000.0);
        assert_eq!(at(46.0)[2], -2000.0);
        assert_eq!(at(61.0)[5], 1000.0);
        assert_eq!(at(61.0)[2], 0.0);
        assert_eq!(s.natural_end_s(), Some(121.0));
        assert_eq!(at(200.0), [0.0; N_PATCHES]);
        assert_eq!(s.breakpoints(1e9).len(), 16);
    }

    #[test]
    fn prbs_is_binary_reproducible_and_differs_between_channels() {
        let s = InputSpec::Prbs {
            channels: None,
            amplitude_counts: 500.0,
            offset_counts: 100.0,
            bit_period_s: 2.0,
            t_start_s: 0.0,
            t_end_s: 1000.0,
            seed: 7,
        };
        let mut highs = 0;
        let mut differ = 0;
        for k in 0..400 {
            let mut u = [0.0; N_PATCHES];
            s.add_counts(k as f64 * 2.0 + 0.5, &mut u);
            assert!(u.iter().all(|&v| v == 600.0 || v == -400.0));
            highs += (u[0] == 600.0) as usize;
            differ += (u[0] != u[1]) as usize;
        }
        assert!((150..250).contains(&highs), "{highs}");
        assert!(differ > 100);
    }

    #[test]
    fn pwm_counts_round_and_clamp() {
        let mut u = [0.0; N_PATCHES];
        u[0] = 4500.0;
        u[1] = -1234.6;
        let c = to_pwm_counts(&u);
        assert_eq!((c[0], c[1], c[2]), (4000, -1235, 0));
    }
}
