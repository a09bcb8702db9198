//! `twin tune`: PI gains per channel from identified models (phase and
//! gain margin bands, least ITAE), or the margins and ITAE of given gains.

use crate::cli::TuneArgs;
use anyhow::{Context, bail};
use plate_calib::tune::{itae, margins};
use plate_calib::{IdentifyReport, PiGains, TuneSpec, tune_pi};
use plate_model::{N_PATCHES, PerPatch, PiParams};
use std::fmt::Write as _;

fn band(s: &str, name: &str) -> anyhow::Result<(f64, f64)> {
    s.split_once("..")
        .and_then(|(a, b)| Some((a.trim().parse().ok()?, b.trim().parse().ok()?)))
        .filter(|(a, b): &(f64, f64)| a <= b)
        .with_context(|| format!("{name} {s}: expected LO..HI, e.g. 60..65"))
}

fn fmt_gm(gm: Option<f64>) -> String {
    gm.map_or("inf".into(), |g| format!("{g:.1}"))
}

/// The `twin tune` command.
pub fn tune(a: TuneArgs) -> anyhow::Result<()> {
    let text =
        std::fs::read_to_string(&a.models).with_context(|| format!("reading {}", a.models.display()))?;
    let report: IdentifyReport = serde_json::from_str(&text)
        .with_context(|| format!("{}: not the JSON of `twin identify`", a.models.display()))?;
    let mut plants = [None; N_PATCHES];
    for c in report.channels.iter().filter(|c| c.input == c.output && c.input < N_PATCHES) {
        plants[c.input] = Some(c.plant());
    }
    if plants.iter().all(Option::is_none) {
        bail!("{}: no diagonal channel models to tune", a.models.display());
    }
    let spec = TuneSpec {
        phase_margin_deg: band(&a.pm, "--pm")?,
        gain_margin_db: band(&a.gm, "--gm")?,
        ..TuneSpec::default()
    };
    let delayed = |p: &plate_calib::FoModel| plate_calib::FoModel { l: p.l + spec.loop_delay_s, ..*p };
    let mut table = String::new();
    let _ = writeln!(
        table,
        "margins with the sampled loop's delay ({:.3} s) and, in brackets, of the continuous loop; input % duty, output deg C",
        spec.loop_delay_s
    );
    let _ = writeln!(
        table,
        "| ch | Kp %/K | Ki %/(K s) | PM deg | GM dB | w_c rad/s | ITAE K s^2 | [PM, GM] continuous |"
    );
    let _ = writeln!(table, "|---|---|---|---|---|---|---|---|");
    if let Some(check) = &a.check {
        let ctext = std::fs::read_to_string(check).with_context(|| format!("reading {}", check.display()))?;
        #[derive(serde::Deserialize)]
        struct File {
            controller: PiParams,
        }
        let f: File = toml::from_str(&ctext).map_err(|e| anyhow::anyhow!("{}: {e}", check.display()))?;
        let (kp, ki) = (f.controller.kp_percent_per_k.values(), f.controller.ki_percent_per_k_s.values());
        for (ch, plant) in plants.iter().enumerate() {
            let Some(p) = plant else { continue };
            let g = PiGains { kp: kp[ch], ki: ki[ch] };
            let m = margins(&delayed(p), g)?;
            let m0 = margins(p, g)?;
            let h = (spec.horizon_s / spec.max_steps as f64).max(1e-3);
            let stable = m.phase_margin_deg > 0.0 && m.gain_margin_db.is_none_or(|g| g > 0.0);
            let e = if stable {
                format!("{:.3e}", itae(&delayed(p), g, h, spec.max_steps)?)
            } else {
                "unstable".into()
            };
            let _ = writeln!(
                table,
                "| {} | {:.2} | {:.2} | {:.1} | {} | {:.3} | {} | [{:.1}, {}] |",
                ch + 1,
                g.kp,
                g.ki,
                m.phase_margin_deg,
                fmt_gm(m.gain_margin_db),
                m.gain_crossover_rad_s,
                e,
                m0.phase_margin_deg,
                fmt_gm(m0.gain_margin_db)
            );
        }
        print!("{table}");
        return Ok(());
    }
    let mut kp = [0.0; N_PATCHES];
    let mut ki = [0.0; N_PATCHES];
    for (ch, plant) in plants.iter().enumerate() {
        let Some(p) = plant else { continue };
        let r = tune_pi(p, &spec)?;
        let m0 = margins(p, r.gains)?;
        kp[ch] = r.gains.kp;
        ki[ch] = r.gains.ki;
        let _ = writeln!(
            table,
            "| {} | {:.2} | {:.3} | {:.1} | {} | {:.3} | {:.3e} | [{:.1}, {}] |{}",
            ch + 1,
            r.gains.kp,
            r.gains.ki,
            r.margins.phase_margin_deg,
            fmt_gm(r.margins.gain_margin_db),
            r.margins.gain_crossover_rad_s,
            r.itae,
            m0.phase_margin_deg,
            fmt_gm(m0.gain_margin_db),
            if r.feasible { "" } else { " bands not met" }
        );
    }
    let pi = PiParams {
        kp_percent_per_k: PerPatch::Each(kp.to_vec()),
        ki_percent_per_k_s: PerPatch::Each(ki.to_vec()),
        limit_percent: 100.0,
        setpoints: vec![plate_model::Setpoint {
            t_s: 10.0,
            value_c: None,
            offset_k: Some(13.0),
            channels: None,
        }],
    };
    #[derive(serde::Serialize)]
    struct File<'a> {
        controller: &'a PiParams,
    }
    let body = toml::to_string(&File { controller: &pi })?;
    let header = format!(
        "# PI gains from `twin tune {}` (PM {}..{} deg, GM {}..{} dB, least ITAE).\n# A [controller] section for a scenario; edit the setpoints.\n",
        a.models.display(),
        spec.phase_margin_deg.0,
        spec.phase_margin_deg.1,
        spec.gain_margin_db.0,
        spec.gain_margin_db.1
    );
    std::fs::write(&a.output, header + &body).with_context(|| format!("writing {}", a.output.display()))?;
    print!("{table}");
    println!("-> {}", a.output.display());
    Ok(())
}
