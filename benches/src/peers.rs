//! The Python peers (benches/peers/*.py), run as subprocesses of the
//! peers' venv; each prints one JSON line with its own `setup_s` and
//! `loop_s` (time loop only).

use crate::reference::{FrameSeries, Points, load_series};
use crate::{Ctx, Res};
use std::path::PathBuf;
use std::process::Command;

/// What one peer run reported.
pub struct PeerRun {
    /// Assembly, factorization, compilation, s (the peer's own clock).
    pub setup_s: f64,
    /// The time loop including its output recording, s.
    pub loop_s: f64,
    /// Time step actually used, s.
    pub dt_s: f64,
    /// `max_abs_diff_vs_reference_K` (with `--reference`): the check times.
    pub check_error_k: Option<f64>,
    /// `patch_centres_C`: the patch centres at the check times it reached,
    /// `(check time s, values)`.
    pub check_values: Vec<(f64, Points)>,
    /// The recorded series (with a series file).
    pub series: Option<FrameSeries>,
}

/// A peer script and its arguments.
pub struct Peer<'a> {
    /// Script name in benches/peers/.
    pub script: &'a str,
    /// Its arguments.
    pub args: Vec<String>,
    /// Ask for the series (`--series-csv`) and read it back.
    pub series: bool,
}

impl Peer<'_> {
    /// Runs the peer once.
    pub fn run(&self, ctx: &Ctx) -> Res<PeerRun> {
        let script = ctx.root.join("benches/peers").join(self.script);
        let mut cmd = Command::new(&ctx.python);
        cmd.arg(&script).args(&self.args);
        let csv: Option<PathBuf> = self.series.then(|| {
            std::env::temp_dir().join(format!("plate-benches-{}-{}.csv", std::process::id(), self.script))
        });
        if let Some(p) = &csv {
            cmd.arg("--series-csv").arg(p);
        }
        let out = cmd.output().map_err(|e| format!("{}: {e}", ctx.python.display()))?;
        if !out.status.success() {
            return Err(format!(
                "{} {} failed ({}): {}",
                self.script,
                self.args.join(" "),
                out.status,
                String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("")
            )
            .into());
        }
        let stdout = String::from_utf8_lossy(&out.stdout);
        let line = stdout
            .lines()
            .rev()
            .find(|l| l.trim_start().starts_with('{'))
            .ok_or_else(|| format!("{}: no JSON line in its output", self.script))?;
        let v: serde_json::Value = serde_json::from_str(line).map_err(|e| format!("{}: {e}", self.script))?;
        let num = |k: &str| v[k].as_f64().ok_or_else(|| format!("{}: no `{k}` in its JSON", self.script));
        let series = match &csv {
            Some(p) => {
                let s = load_series(p)?;
                std::fs::remove_file(p).ok();
                Some(s)
            }
            None => None,
        };
        let mut check_values = Vec::new();
        if let Some(obj) = v["patch_centres_C"].as_object() {
            for (k, vals) in obj {
                let t: f64 = k.parse().map_err(|_| format!("{}: check time `{k}`", self.script))?;
                let vals: Vec<f64> =
                    vals.as_array().into_iter().flatten().filter_map(|x| x.as_f64()).collect();
                let p: Points = vals
                    .try_into()
                    .map_err(|_| format!("{}: patch_centres_C.{k} is not 16 values", self.script))?;
                check_values.push((t, p));
            }
        }
        Ok(PeerRun {
            setup_s: num("setup_s")?,
            loop_s: num("loop_s")?,
            dt_s: num("dt")?,
            check_error_k: v["max_abs_diff_vs_reference_K"].as_f64(),
            check_values,
            series,
        })
    }
}
