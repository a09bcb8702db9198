//! The report's assembly from the optimum: goodness of fit, estimates,
//! warnings, derived losses, correlations and the parameter file.

use std::path::Path;

use plate_io::ParamsFile;
use plate_model::{N_PATCHES, PerPatch, Sink};
use plate_solver::INPUT_SINK;

use super::covariance::Covariance;
use super::data::Data;
use super::engine::{self, Nl, Problem, gains_with, predict_with_offsets};
use super::grid_error::GridError;
use super::model::{Gains, Side};
use super::report::{CalibrationReport, Correlation, Derived, Estimate, FitStats, Parameters};
use super::setup::{JOULE_NAME, Setup, col_name};
use super::solve::LmResult;
use super::{CalibrateOptions, FitParam, stats};

/// Standard error of ln v above which a fitted value is reported as
/// poorly determined (its 95 % interval spans more than a factor 2 either way);
/// for a linear value (the Joule heat), the same bound on std / |value|.
const POORLY_DETERMINED_STD_LOG: f64 = 0.35;

/// Correlation (in magnitude) beyond which the sink's capacity, its
/// conductance to ambient and the Joule heat are reported as not told
/// apart by the recording: their intervals then hold only along the
/// valley the data determine, not one by one.
const SINK_CORRELATION_LIMIT: f64 = 0.95;

/// The fit at its optimum: the outer iteration, the covariance and the
/// grid's discretization error.
pub(crate) struct Solution {
    pub lm: LmResult,
    pub cov: Covariance,
    pub ge: Option<GridError>,
    /// The starts of the staged fit (with the sink node fitted).
    pub starts: Vec<super::report::StartOutcome>,
}

/// What the assembly reads.
struct Ctx<'a> {
    o: &'a CalibrateOptions,
    data: &'a Data,
    setup: &'a Setup,
    sol: &'a Solution,
}

impl Ctx<'_> {
    fn fit(&self, p: FitParam) -> bool {
        self.o.fit.contains(&p)
    }
    fn nl(&self) -> &[Nl] {
        &self.setup.layout.nl
    }
    fn theta(&self) -> &[f64] {
        &self.sol.lm.eval.theta
    }
    fn var(&self, i: usize) -> f64 {
        self.sol.cov.cov[(i, i)]
    }
    fn position(&self, p: Nl) -> Option<usize> {
        self.nl().iter().position(|&q| q == p)
    }

    /// A nonlinear parameter's estimate, when it is fitted.
    fn nl_est(&self, p: Nl) -> Option<Estimate> {
        self.position(p).map(|i| {
            Estimate::log(self.theta()[i].exp(), self.var(i), self.sol.ge.as_ref().map(|g| g.theta[i]))
        })
    }

    /// Fitted values at a bound of their box.
    fn bound_hits(&self) -> Vec<(Nl, f64)> {
        self.nl()
            .iter()
            .zip(self.theta())
            .filter_map(|(&p, &t)| {
                let [lo, hi] = engine::bounds(p);
                let v = t.exp();
                ((v - lo).abs() <= 1e-6 * lo || (v - hi).abs() <= 1e-6 * hi).then_some((p, v))
            })
            .collect()
    }

    /// A gain's estimate: fitted, unidentified, or None when not fitted.
    fn col_est(&self, p: usize, side: Side) -> Option<Estimate> {
        let ev = &self.sol.lm.eval;
        let matches = |s: Side| match side {
            Side::Cooling => s == Side::Cooling,
            Side::Joule => s == Side::Joule,
            Side::Both | Side::Heating => s == Side::Both || s == Side::Heating,
        };
        let cols = &self.setup.layout.cols;
        if let Some(c) = cols.iter().position(|&(q, s)| q == p && matches(s)) {
            if ev.dropped.contains(&c) {
                return Some(Estimate::unidentified());
            }
            let bias = self.sol.ge.as_ref().and_then(|g| g.coef[c]);
            return Some(Estimate::linear(ev.ls.coef[c], self.var(self.nl().len() + c), bias));
        }
        self.setup.unexcited.iter().any(|&(q, s)| q == p && matches(s)).then(Estimate::unidentified)
    }

    /// The variance of offset `j` (an FFC interval's):
    /// s^2 / N + xbar^T Cov xbar (the centred regressors make the interval
    /// mean and the slopes uncorrelated).
    fn offset_var(&self, j: usize) -> f64 {
        let cov = &self.sol.cov;
        let dim = cov.cov.nrows();
        let xbar: Vec<f64> = (0..dim).map(|i| cov.means[i][j]).collect();
        let mut q = 0.0;
        for a in 0..dim {
            for b in 0..dim {
                let c = cov.cov[(a, b)];
                if xbar[a] != 0.0 && xbar[b] != 0.0 {
                    q += xbar[a] * c * xbar[b];
                }
            }
        }
        cov.s2 / cov.counts[j] + q
    }

    /// The estimates; `gains` (the fitted ones) get the base values where
    /// a gain is unidentified.
    fn parameters(&self, offsets: &[f64], gains: &mut Gains, warnings: &mut Vec<String>) -> Parameters {
        let base = &self.setup.base;
        let k_est = self
            .nl_est(Nl::Conductivity)
            .unwrap_or_else(|| Estimate::fixed(base.material.conductivity_w_per_m_k));
        let h_est = self.nl_est(Nl::Loss).unwrap_or_else(|| Estimate::fixed(base.losses.loss_w_per_m2_k));
        let lumped = matches!(base.sink, Sink::Lumped { .. });
        let sink_est =
            |p: Nl| lumped.then(|| self.nl_est(p).unwrap_or_else(|| Estimate::fixed(p.value(base))));
        let g_est: Vec<Estimate> = (0..N_PATCHES)
            .map(|p| {
                self.nl_est(Nl::Sink(p))
                    .unwrap_or_else(|| Estimate::fixed(base.patches.sink_conductance_w_per_m2_k.get(p)))
            })
            .collect();
        let base_gains = Gains::of(base);
        let gain_est: Vec<Estimate> = (0..N_PATCHES)
            .map(|p| {
                self.col_est(p, Side::Heating).unwrap_or_else(|| Estimate::fixed(base_gains.heating_w[p]))
            })
            .collect();
        let gain_cool_est: Option<Vec<Estimate>> = self.fit(FitParam::GainCooling).then(|| {
            (0..N_PATCHES)
                .map(|p| {
                    self.col_est(p, Side::Cooling).unwrap_or_else(|| Estimate::fixed(base_gains.cooling_w[p]))
                })
                .collect()
        });
        // Unidentified gains keep the base value in the parameter file.
        for p in 0..N_PATCHES {
            if gain_est[p].value.is_none() {
                gains.heating_w[p] = base_gains.heating_w[p];
                if self.setup.shared {
                    gains.cooling_w[p] = base_gains.cooling_w[p];
                }
            }
            if let Some(gc) = &gain_cool_est
                && gc[p].value.is_none()
            {
                gains.cooling_w[p] = base_gains.cooling_w[p];
            }
        }
        let ambient_est = match self.data.ambient_ref_c {
            Some(t) => Estimate::fixed(t),
            None => Estimate::linear(offsets[0], self.offset_var(0), None),
        };
        let bias_est = self.fit(FitParam::CameraBias).then(|| self.camera_bias(offsets, warnings));
        let joule_est = self
            .fit(FitParam::Joule)
            .then(|| self.col_est(INPUT_SINK, Side::Joule).unwrap_or_else(Estimate::unidentified));
        Parameters {
            conductivity_w_per_m_k: k_est,
            loss_w_per_m2_k: h_est,
            gain_w: gain_est,
            gain_cooling_w: gain_cool_est,
            sink_conductance_w_per_m2_k: g_est,
            camera_bias_k: bias_est,
            ambient_c: ambient_est,
            sink_capacity_j_per_k: sink_est(Nl::SinkCapacity),
            sink_conductance_to_ambient_w_per_k: sink_est(Nl::SinkToAmbient),
            joule_w_at_full_duty: joule_est,
        }
    }

    /// The camera bias: the first interval's offset against `/ambient`.
    fn camera_bias(&self, offsets: &[f64], warnings: &mut Vec<String>) -> Estimate {
        match self.data.ambient_ref_c {
            None => {
                warnings.push(
                    "camera_bias: without /ambient the camera bias and the ambient level are the same constant: \
                     unidentified (ambient_c holds their sum)"
                        .into(),
                );
                Estimate::unidentified()
            }
            Some(t_ref) => match self.data.fit.global_interval.first() {
                Some(0) => Estimate::linear(offsets[0] - t_ref, self.offset_var(0), None),
                _ => {
                    warnings.push(
                        "camera_bias: the fit window does not include the frames before the first FFC: unidentified"
                            .into(),
                    );
                    Estimate::unidentified()
                }
            },
        }
    }

    /// Warnings about values at a bound and values the data pin down only
    /// to a factor of 2 or worse (reported, but not to be read as measured);
    /// returns their names.
    fn value_warnings(&self, params: &Parameters, warnings: &mut Vec<String>) -> Vec<String> {
        let mut poor = Vec::new();
        let bound_hits = self.bound_hits();
        for &(p, v) in &bound_hits {
            warnings.push(format!("{} = {v} is at its bound: its interval is not meaningful", p.name()));
            poor.push(p.name());
        }
        let ge = self.sol.ge.as_ref();
        for (i, &p) in self.nl().iter().enumerate() {
            // As in the reported interval: the grid error included.
            let s_log = (self.var(i) + ge.map_or(0.0, |g| g.theta[i] * g.theta[i])).sqrt();
            // A value at its bound has its own warning.
            if s_log.is_finite() && s_log > POORLY_DETERMINED_STD_LOG && !bound_hits.iter().any(|b| b.0 == p)
            {
                let v = self.theta()[i].exp();
                let hint = match p {
                    Nl::Loss | Nl::Sink(_) if !self.o.pixels_all => {
                        " (with the 16 points the face loss and the sink conductances trade off: try --pixels all)"
                    }
                    _ => "",
                };
                warnings.push(format!(
                    "{} = {v:.4}: poorly determined by this recording, 95 % interval {:.3} .. {:.3} (a factor {:.1} either way){hint}",
                    p.name(),
                    v * (-1.96 * s_log).exp(),
                    v * (1.96 * s_log).exp(),
                    (1.96 * s_log).exp()
                ));
                poor.push(p.name());
            }
        }
        if let Some(Estimate { value: Some(v), std: Some(s), ci95: Some([lo, hi]), .. }) =
            &params.joule_w_at_full_duty
            && *s > POORLY_DETERMINED_STD_LOG * v.abs()
        {
            warnings.push(format!(
                "{JOULE_NAME} = {v:.4}: poorly determined by this recording, 95 % interval {lo:.3} .. {hi:.3}"
            ));
            poor.push(JOULE_NAME.to_string());
        }
        self.sink_separation(warnings, &mut poor);
        poor
    }

    /// The sink's capacity, conductance to ambient and Joule heat, when
    /// fitted together: any pair correlated beyond
    /// [`SINK_CORRELATION_LIMIT`] is named (the recording does not separate them).
    fn sink_separation(&self, warnings: &mut Vec<String>, poor: &mut Vec<String>) {
        let n_th = self.nl().len();
        let joule = self.setup.layout.cols.iter().position(|c| c.1 == Side::Joule).map(|c| n_th + c);
        let members: Vec<(String, usize)> = [
            self.position(Nl::SinkCapacity).map(|i| (Nl::SinkCapacity.name(), i)),
            self.position(Nl::SinkToAmbient).map(|i| (Nl::SinkToAmbient.name(), i)),
            joule.filter(|&i| self.var(i).is_finite()).map(|i| (JOULE_NAME.to_string(), i)),
        ]
        .into_iter()
        .flatten()
        .collect();
        let cov = &self.sol.cov.cov;
        for (a, (na, ia)) in members.iter().enumerate() {
            for (nb, ib) in &members[a + 1..] {
                let r = cov[(*ia, *ib)] / (cov[(*ia, *ia)] * cov[(*ib, *ib)]).sqrt();
                if r.abs() > SINK_CORRELATION_LIMIT {
                    warnings.push(format!(
                        "{na} and {nb}: correlated {r:.3} on this recording, which does not separate them: \
                         each one's interval holds only with the other at its value"
                    ));
                    for n in [na, nb] {
                        if !poor.contains(n) {
                            poor.push(n.clone());
                        }
                    }
                }
            }
        }
    }

    /// Derived losses: linear combinations of g_p and h, with the
    /// covariance of ln g_p, ln h taken to their own units.
    fn derived(&self, params: &Parameters) -> Derived {
        let base = &self.setup.base;
        let theta = self.theta();
        let cov = &self.sol.cov;
        let area = base.plate.area_m2();
        let patch_area = self.data.patch_size_m[0] * self.data.patch_size_m[1];
        let idx_h = self.position(Nl::Loss);
        let h_val = params.loss_w_per_m2_k.value.unwrap_or(base.losses.loss_w_per_m2_k);
        let combo = |weights: &[(Option<usize>, f64)], value: f64| -> Estimate {
            if weights.iter().all(|w| w.0.is_none()) {
                return Estimate::fixed(value);
            }
            let mut v = 0.0;
            for &(a, wa) in weights {
                for &(b, wb) in weights {
                    if let (Some(a), Some(b)) = (a, b) {
                        v += wa * wb * theta[a].exp() * theta[b].exp() * cov.cov[(a, b)];
                    }
                }
            }
            // The grid error of the combination: that of each term, in its own units.
            let bias = self.sol.ge.as_ref().map(|g| {
                weights.iter().filter_map(|&(a, w)| a.map(|a| w * theta[a].exp() * g.theta[a])).sum::<f64>()
            });
            Estimate::linear(value, v, bias)
        };
        let g_vals: Vec<f64> =
            params.sink_conductance_w_per_m2_k.iter().map(|e| e.value.unwrap_or(0.0)).collect();
        let patch_loss: Vec<Estimate> = (0..N_PATCHES)
            .map(|p| {
                let ig = self.position(Nl::Sink(p));
                combo(
                    &[(ig, patch_area), (idx_h, area / N_PATCHES as f64)],
                    g_vals[p] * patch_area + h_val * area / N_PATCHES as f64,
                )
            })
            .collect();
        let mut tot_w: Vec<(Option<usize>, f64)> =
            (0..N_PATCHES).map(|p| (self.position(Nl::Sink(p)), patch_area)).collect();
        tot_w.push((idx_h, area));
        let total_loss = combo(&tot_w, g_vals.iter().sum::<f64>() * patch_area + h_val * area);
        Derived { patch_loss_w_per_k: patch_loss, total_loss_w_per_k: total_loss }
    }

    /// Correlations of the fitted parameters.
    fn correlation(&self) -> Correlation {
        let cov = &self.sol.cov.cov;
        let mut names: Vec<String> = self.nl().iter().map(|p| p.name()).collect();
        names.extend(self.setup.layout.cols.iter().map(col_name));
        let dim = names.len();
        let matrix: Vec<Vec<f64>> = (0..dim)
            .map(|a| {
                (0..dim)
                    .map(|b| {
                        let c = cov[(a, b)] / (cov[(a, a)] * cov[(b, b)]).sqrt();
                        if c.is_finite() { c } else { f64::NAN }
                    })
                    .collect()
            })
            .collect();
        Correlation { names, matrix }
    }

    /// The parameter file: the base with every fitted value, the camera
    /// mapping and the provenance.
    fn params_file(
        &self,
        path: &Path,
        ambient_c: f64,
        gains: &Gains,
        joule: Option<f64>,
        rmse_k: f64,
    ) -> ParamsFile {
        let base = &self.setup.base;
        let mut rig = engine::rig_for(base, self.nl(), self.theta());
        // The fitted Joule heat, or the base's when it is not fitted.
        rig.patches.joule_w_at_full_duty = joule.map_or_else(|| self.setup.joule_base.clone(), PerPatch::All);
        rig.losses.ambient_c = ambient_c;
        if let Sink::Constant { temperature_c } = &mut rig.sink {
            *temperature_c = ambient_c;
        }
        rig.patches.gain_w = PerPatch::Each(gains.heating_w.to_vec());
        rig.patches.gain_cooling_w = (self.fit(FitParam::GainCooling)
            || base.patches.gain_cooling_w.is_some())
        .then(|| PerPatch::Each(gains.cooling_w.to_vec()));
        let mut prov = toml::Table::new();
        prov.insert("producer".into(), "plate-calib calibrate".into());
        prov.insert("recording".into(), path.display().to_string().into());
        prov.insert(
            "grid".into(),
            toml::Value::Array(vec![(self.o.grid[0] as i64).into(), (self.o.grid[1] as i64).into()]),
        );
        prov.insert("converged".into(), self.sol.lm.stop.converged().into());
        prov.insert("rmse_k".into(), rmse_k.into());
        ParamsFile { rig, camera: Some(self.data.mapping.clone()), provenance: Some(prov) }
    }
}

/// FIT % and RMSE on the fit window and, when given, the validation
/// window (physics fixed, offsets fitted per FFC interval of each).
///
/// A fitted Joule heat (`joule`) replaces the model's (0 in the fit, the
/// column carries it).
fn windows(
    pb: &Problem<'_>,
    data: &Data,
    sol: &Solution,
    gains: &Gains,
    joule: Option<f64>,
) -> (FitStats, Option<FitStats>) {
    let ev = &sol.lm.eval;
    let mut modal = ev.modal.clone();
    if let (Some(j), Some(_)) = (joule, &modal.joule_w) {
        modal.joule_w = Some([j; N_PATCHES]);
    }
    let (yhat, offsets) = predict_with_offsets(pb, &modal, &ev.prop, &data.fit, gains);
    let fit = stats(data, &data.fit, &yhat, offsets);
    let validation = data.validate.as_ref().map(|fs| {
        let (yh, off) = predict_with_offsets(pb, &modal, &ev.prop, fs, gains);
        stats(data, fs, &yh, off)
    });
    (fit, validation)
}

/// The report of a calibration of `path` from its solution.
pub(crate) fn report(
    path: &Path,
    o: &CalibrateOptions,
    data: &Data,
    pb: &Problem<'_>,
    setup: Setup,
    sol: &Solution,
    wall_s: impl FnOnce() -> f64,
) -> CalibrationReport {
    let ev = &sol.lm.eval;
    let mut warnings = setup.warnings.clone();
    for &c in &ev.dropped {
        warnings.push(format!(
            "{}: its response is a combination of the others' on this recording: unidentified (the parameter file keeps the base value)",
            col_name(&setup.layout.cols[c])
        ));
    }
    let ctx = Ctx { o, data, setup: &setup, sol };
    let mut gains = gains_with(&pb.layout, &ev.ls.coef);
    // The fitted Joule heat (None when not fitted or unidentified).
    let joule = setup
        .layout
        .cols
        .iter()
        .position(|c| c.1 == Side::Joule)
        .filter(|c| !ev.dropped.contains(c))
        .map(|c| ev.ls.coef[c]);
    let (fit_stats, validation) = windows(pb, data, sol, &gains, joule);
    let parameters = ctx.parameters(&fit_stats.interval_offsets_c, &mut gains, &mut warnings);
    let poorly_determined = ctx.value_warnings(&parameters, &mut warnings);
    let derived = ctx.derived(&parameters);
    let correlation = ctx.correlation();
    let ambient_c = parameters.ambient_c.value.unwrap_or(setup.base.losses.ambient_c);
    let params_file = ctx.params_file(path, ambient_c, &gains, joule, fit_stats.rmse_k);
    let lm = &sol.lm;
    CalibrationReport {
        recording: path.display().to_string(),
        parameters,
        derived,
        correlation,
        fit: fit_stats,
        validation,
        converged: lm.stop.converged(),
        stop_reason: lm.stop,
        iterations: lm.iterations,
        starts: sol.starts.clone(),
        evaluations: lm.evaluations,
        wall_s: wall_s(),
        noise_std_k: sol.cov.s2.sqrt(),
        n_residuals: ev.ls.resid.len(),
        n_parameters: sol.cov.n_params,
        grid: o.grid,
        reduced_dim: ev.modal.r,
        outputs: data.n_out(),
        ffc_intervals: data.fit.n_int,
        ffc_frames_excluded: data.ffc_frames_excluded,
        warnings,
        poorly_determined,
        params_file,
    }
}
