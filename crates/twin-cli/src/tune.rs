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
        out!("{table}");
        let pi = PiParams { kp_percent_per_k: PerPatch::Each(kp.to_vec()), ..f.controller };
        out!("{}", closed_loop_on_twin(&pi, &a)?);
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
        kind: plate_model::ControllerKind::Pi,
        file: None,
        file_text: None,
        allow_other_params: false,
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
    out!("{table}");
    outln!("-> {}", a.output.display());
    out!("{}", closed_loop_on_twin(&pi, &a)?);
    Ok(())
}

/// Per-channel step performance of a closed loop.
struct StepMetrics {
    overshoot_percent: f64,
    settling_s: Option<f64>,
    itae_k_s2: f64,
    final_error_k: f64,
}

/// The gains in closed loop on the twin itself (not on the identified
/// models): every channel stepped together by `--step-k` from ambient at
/// t = 10 s, on the rig of `--params` (else nominal), camera noise off so
/// the figures are the loop's own; the PI acts on each camera frame as on
/// the rig. Overshoot and settling (2 % band) per channel, ITAE over the
/// horizon.
fn closed_loop_on_twin(pi: &PiParams, a: &TuneArgs) -> anyhow::Result<String> {
    let mut scenario = plate_model::Scenario::default();
    if let Some(path) = &a.params {
        let params = plate_io::load_params(path)?;
        scenario.set_rig(&params.rig);
        if let Some(m) = &params.camera {
            scenario.camera.set_mapping(m);
        }
    }
    let t_step = 10.0;
    let horizon = a.horizon_s;
    let mut pi = pi.clone();
    pi.setpoints =
        vec![plate_model::Setpoint { t_s: t_step, value_c: None, offset_k: Some(a.step_k), channels: None }];
    scenario.controller = Some(pi);
    scenario.inputs.clear();
    scenario.faults.clear();
    scenario.camera.noise_std_k = 0.0;
    scenario.camera.ffc_interval_s = 0.0;
    scenario.camera.ffc_times_s.clear();
    scenario.run.duration_s = t_step + horizon;
    scenario.run.field_interval_s = 0.0;
    scenario.run.field_times_s.clear();
    let ambient = scenario.rig().losses.ambient_c;
    let mut sim = plate_sim::Simulation::new(&scenario, None).context("the closed-loop check's scenario")?;
    let dt = 1.0 / scenario.camera.frame_rate_hz;
    let mut series: Vec<(f64, [f64; N_PATCHES])> = Vec::new();
    let mut t = 0.0;
    while t < scenario.run.duration_s - 1e-9 {
        t = (t + dt).min(scenario.run.duration_s);
        sim.advance_to(t, &mut plate_sim::NullRecorder)?;
        series.push((t, sim.points_c()));
    }
    let metrics: Vec<StepMetrics> = (0..N_PATCHES)
        .map(|ch| {
            let sp = ambient + a.step_k;
            let after: Vec<(f64, f64)> =
                series.iter().filter(|(t, _)| *t >= t_step).map(|(t, y)| (t - t_step, y[ch])).collect();
            let peak = after.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
            let band = 0.02 * a.step_k.abs();
            let last_out = after.iter().rev().find(|(_, y)| (y - sp).abs() > band).map(|p| p.0);
            let settling_s = match last_out {
                None => Some(0.0),
                Some(t) if t < horizon - 1.0 => Some(t),
                Some(_) => None,
            };
            let itae = after.windows(2).map(|w| w[1].0 * (w[1].1 - sp).abs() * (w[1].0 - w[0].0)).sum();
            StepMetrics {
                overshoot_percent: (100.0 * (peak - sp) / a.step_k).max(0.0),
                settling_s,
                itae_k_s2: itae,
                final_error_k: after.last().map_or(f64::NAN, |p| sp - p.1),
            }
        })
        .collect();
    let mut out = String::new();
    let _ = writeln!(
        out,
        "\nclosed loop on the twin ({}): all 16 channels stepped by {} K at t = {t_step} s, camera at {} Hz, no noise, {} s",
        a.params.as_ref().map_or("nominal rig".to_string(), |p| p.display().to_string()),
        a.step_k,
        scenario.camera.frame_rate_hz,
        horizon
    );
    let _ = writeln!(out, "| ch | overshoot % | settling (2 %) s | ITAE K s^2 | final error K |");
    let _ = writeln!(out, "|---|---|---|---|---|");
    for (ch, m) in metrics.iter().enumerate() {
        let _ = writeln!(
            out,
            "| {} | {:.1} | {} | {:.3e} | {:+.3} |",
            ch + 1,
            m.overshoot_percent,
            m.settling_s.map_or(format!("> {horizon:.0}"), |t| format!("{t:.1}")),
            m.itae_k_s2,
            m.final_error_k
        );
    }
    Ok(out)
}
