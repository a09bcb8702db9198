//! Random plants in a sweep: with a `[perturb]` table, every run's rig
//! parameters are scaled by factors drawn uniformly in [1 - r, 1 + r] from
//! the run's seed, and part of the runs get a warming (lumped) sink:
//!
//! ```toml
//! seeds = [1, 2, 3]                  # one plant per seed
//! [perturb]
//! relative = 0.2                     # r
//! scale = ["material.conductivity_w_per_m_k", "losses.loss_w_per_m2_k"]
//! scale_per_patch = ["patches.gain_w", "patches.sink_conductance_w_per_m2_k"]
//! [perturb.lumped_sink]              # optional
//! fraction = 0.3                     # of the runs, drawn per run
//! capacity_j_per_k = [300.0, 1500.0] # uniform in this range
//! conductance_to_ambient_w_per_k = [1.0, 4.0]
//! ```
//!
//! A `scale` key gets one factor per run (on every element of a per-patch
//! list), a `scale_per_patch` key 16 (a single value becomes a list). The
//! drawn values are the run's overrides and summary columns (TOML literals;
//! the sink's columns empty where it stays constant). Draws are a
//! SplitMix64 hash of the seed, the key and the element, so a plant does
//! not change when another key is added, nor with the run's position.

use anyhow::{Context, bail};
use plate_model::{N_PATCHES, Scenario};
use serde::Deserialize;

/// The sweep file's `[perturb]` table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerturbSpec {
    /// Relative half-range of the factors.
    pub relative: f64,
    /// Keys scaled by one factor per run.
    #[serde(default)]
    pub scale: Vec<String>,
    /// Keys scaled by one factor per patch and run.
    #[serde(default)]
    pub scale_per_patch: Vec<String>,
    /// A lumped sink on part of the runs.
    #[serde(default)]
    pub lumped_sink: Option<LumpedSinkSpec>,
}

/// `[perturb.lumped_sink]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LumpedSinkSpec {
    /// Probability that a run gets the lumped sink.
    pub fraction: f64,
    /// Range of its heat capacity, J/K.
    pub capacity_j_per_k: [f64; 2],
    /// Range of its conductance to ambient, W/K.
    pub conductance_to_ambient_w_per_k: [f64; 2],
}

/// A run's drawn `(column, TOML literal)` cells and its `key=value` overrides.
pub type Draw = (Vec<(String, String)>, Vec<String>);

const SINK_KEYS: [&str; 2] = ["sink.capacity_j_per_k", "sink.conductance_to_ambient_w_per_k"];

impl PerturbSpec {
    /// Checks the ranges; `path` names the sweep file.
    pub fn check(&self, path: &std::path::Path) -> anyhow::Result<()> {
        let p = path.display();
        if !(self.relative.is_finite() && (0.0..1.0).contains(&self.relative)) {
            bail!("{p}: perturb.relative = {}: allowed 0 <= r < 1", self.relative);
        }
        if let Some(k) = self.scale.iter().find(|k| self.scale_per_patch.contains(k)) {
            bail!("{p}: perturb: `{k}` is in both scale and scale_per_patch; give it once");
        }
        if let Some(s) = &self.lumped_sink {
            if !(0.0..=1.0).contains(&s.fraction) {
                bail!("{p}: perturb.lumped_sink.fraction = {}: allowed 0..1", s.fraction);
            }
            for (k, [lo, hi]) in SINK_KEYS.iter().zip([s.capacity_j_per_k, s.conductance_to_ambient_w_per_k])
            {
                if !(lo.is_finite() && hi.is_finite() && 0.0 < lo && lo <= hi) {
                    bail!("{p}: perturb.lumped_{k} = [{lo}, {hi}]: allowed 0 < lo <= hi");
                }
            }
        }
        Ok(())
    }

    /// The summary columns the draws add, in order.
    pub fn columns(&self) -> Vec<String> {
        let mut c: Vec<String> = self.scale.iter().chain(&self.scale_per_patch).cloned().collect();
        if self.lumped_sink.is_some() {
            c.extend(SINK_KEYS.map(String::from));
        }
        c
    }

    /// The drawn `(column, TOML literal)` cells of a run with `seed` on
    /// `base` (the run's scenario before the draws), and its overrides.
    pub fn draw(&self, seed: u64, base: &Scenario) -> anyhow::Result<Draw> {
        let doc = toml::Value::try_from(base).context("reading the base scenario's values")?;
        let factor = |key: &str, elem: u64| 1.0 + self.relative * (2.0 * uniform(seed, key, elem) - 1.0);
        let mut cells = Vec::new();
        for key in &self.scale {
            let f = factor(key, 0);
            let v = match lookup(&doc, key)? {
                Base::One(v) => toml::Value::Float(v * f),
                Base::Each(v) => toml::Value::Array(v.iter().map(|x| toml::Value::Float(x * f)).collect()),
            };
            cells.push((key.clone(), v.to_string()));
        }
        for key in &self.scale_per_patch {
            let base = match lookup(&doc, key)? {
                Base::One(v) => vec![v; N_PATCHES],
                Base::Each(v) if v.len() == N_PATCHES => v,
                Base::Each(v) => bail!("perturb: `{key}` has {} values; a per-patch key has 16", v.len()),
            };
            let list = base.iter().enumerate().map(|(p, x)| toml::Value::Float(x * factor(key, p as u64)));
            cells.push((key.clone(), toml::Value::Array(list.collect()).to_string()));
        }
        let mut overrides: Vec<String> = cells.iter().map(|(k, v)| format!("{k}={v}")).collect();
        if let Some(s) = &self.lumped_sink {
            if uniform(seed, "sink.kind", 0) < s.fraction {
                overrides.push("sink.kind=\"lumped\"".into());
                for (k, [lo, hi]) in
                    SINK_KEYS.iter().zip([s.capacity_j_per_k, s.conductance_to_ambient_w_per_k])
                {
                    let v = toml::Value::Float(lo + (hi - lo) * uniform(seed, k, 0)).to_string();
                    overrides.push(format!("{k}={v}"));
                    cells.push(((*k).into(), v));
                }
            } else {
                cells.extend(SINK_KEYS.map(|k| (k.to_string(), String::new())));
            }
        }
        Ok((cells, overrides))
    }
}

enum Base {
    One(f64),
    Each(Vec<f64>),
}

/// The number (or list of numbers) at dotted `key` in a scenario.
fn lookup(doc: &toml::Value, key: &str) -> anyhow::Result<Base> {
    let v = key
        .split('.')
        .try_fold(doc, |v, part| v.get(part))
        .with_context(|| format!("perturb: `{key}` is not a key of the scenario"))?;
    let num = |v: &toml::Value| v.as_float().or_else(|| v.as_integer().map(|i| i as f64));
    match v {
        toml::Value::Array(a) => a
            .iter()
            .map(num)
            .collect::<Option<Vec<f64>>>()
            .map(Base::Each)
            .with_context(|| format!("perturb: `{key}` = {v}: allowed a number or a list of numbers")),
        _ => num(v)
            .map(Base::One)
            .with_context(|| format!("perturb: `{key}` = {v}: allowed a number or a list of numbers")),
    }
}

/// A uniform draw in [0, 1) from (seed, key, element): SplitMix64 over the three.
fn uniform(seed: u64, key: &str, elem: u64) -> f64 {
    // FNV-1a of the key: stable across runs and builds.
    let key_hash =
        key.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3));
    let mut x = seed;
    for part in [key_hash, elem] {
        x = splitmix(x ^ part);
    }
    (x >> 11) as f64 / (1u64 << 53) as f64
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(sink: bool) -> PerturbSpec {
        PerturbSpec {
            relative: 0.2,
            scale: vec!["material.conductivity_w_per_m_k".into()],
            scale_per_patch: vec!["patches.gain_w".into()],
            lumped_sink: sink.then_some(LumpedSinkSpec {
                fraction: 0.3,
                capacity_j_per_k: [300.0, 1500.0],
                conductance_to_ambient_w_per_k: [1.0, 4.0],
            }),
        }
    }

    #[test]
    fn draws_stay_in_range_spread_over_it_and_repeat_with_the_seed() {
        let base = Scenario::default();
        let k0 = base.material.conductivity_w_per_m_k;
        let s = spec(false);
        let mut factors = Vec::new();
        for seed in 1..=200 {
            let (cells, overrides) = s.draw(seed, &base).expect("draws");
            assert_eq!(cells.len(), 2);
            assert_eq!(overrides[0], format!("{}={}", cells[0].0, cells[0].1));
            let k: f64 = cells[0].1.parse().expect("a number");
            factors.push(k / k0);
            let gains: toml::Value = toml::from_str(&format!("g = {}", cells[1].1)).expect("a list");
            let gains = gains["g"].as_array().expect("array");
            assert_eq!(gains.len(), N_PATCHES);
            // Per patch: not all equal.
            assert!(gains.iter().any(|g| g != &gains[0]));
            assert_eq!(s.draw(seed, &base).expect("again").0, cells);
        }
        assert!(factors.iter().all(|f| (0.8..=1.2).contains(f)));
        let (lo, hi) = factors.iter().fold((2.0f64, 0.0f64), |(l, h), &f| (l.min(f), h.max(f)));
        assert!(lo < 0.82 && hi > 1.18, "{lo}..{hi}");
        let mean = factors.iter().sum::<f64>() / factors.len() as f64;
        assert!((mean - 1.0).abs() < 0.02, "{mean}");
    }

    #[test]
    fn the_lumped_sink_goes_to_about_its_fraction_of_runs_and_loads() {
        let s = spec(true);
        let base = Scenario::default();
        let mut lumped = 0;
        for seed in 1..=200 {
            let (cells, overrides) = s.draw(seed, &base).expect("draws");
            assert_eq!(cells.iter().map(|c| c.0.clone()).collect::<Vec<_>>(), s.columns());
            if overrides.iter().any(|o| o == "sink.kind=\"lumped\"") {
                lumped += 1;
                let c: f64 = cells[2].1.parse().expect("capacity");
                assert!((300.0..=1500.0).contains(&c));
            } else {
                assert!(cells[2].1.is_empty() && cells[3].1.is_empty());
            }
        }
        assert!((40..=80).contains(&lumped), "{lumped} of 200");
    }

    #[test]
    fn bad_keys_and_ranges_are_named() {
        let base = Scenario::default();
        let mut s = spec(false);
        s.scale = vec!["material.nope".into()];
        let e = s.draw(1, &base).expect_err("unknown key").to_string();
        assert!(e.contains("material.nope"), "{e}");
        s.scale = vec!["solver.method".into()];
        let e = s.draw(1, &base).expect_err("not a number").to_string();
        assert!(e.contains("solver.method") && e.contains("number"), "{e}");
        s.relative = 1.5;
        let e = s.check(std::path::Path::new("s.toml")).expect_err("range").to_string();
        assert!(e.contains("s.toml") && e.contains("1.5"), "{e}");
    }
}
