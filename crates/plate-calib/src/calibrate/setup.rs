//! What a calibration fits: the nonlinear parameters and their start, the
//! gain columns the commands excite, and the warnings about those they
//! never do.

use plate_model::{N_PATCHES, PerPatch, RigParams, Sink};
use plate_solver::INPUT_SINK;

use super::data::Data;
use super::engine::{self, Column, Layout, Nl};
use super::model::{Gains, Side};
use super::{CalibrateOptions, FitParam};

/// The fitted parameters' layout and start.
pub(crate) struct Setup {
    /// The base rig with the recording's geometry.
    pub base: RigParams,
    /// Start of the nonlinear parameters (logs, within their bounds).
    pub theta0: Vec<f64>,
    /// Nonlinear parameters, fitted gain columns, fixed gains.
    pub layout: Layout,
    /// Gain columns asked for that the fit window never drives.
    pub unexcited: Vec<Column>,
    /// One gain for heating and cooling.
    pub shared: bool,
    /// Warnings so far (the unexcited columns).
    pub warnings: Vec<String>,
    /// The base's Joule heat per module, W at full duty: what the
    /// parameter file keeps when `joule` is asked for but unidentified
    /// (the fitted base holds 0, the column carries it).
    pub joule_base: PerPatch,
}

/// The report's name of the Joule column.
pub(crate) const JOULE_NAME: &str = "joule_w_at_full_duty";

/// The report's name of a gain column.
pub(crate) fn col_name(&(p, side): &Column) -> String {
    match side {
        Side::Cooling => format!("gain_cooling_w[{p}]"),
        Side::Joule => JOULE_NAME.to_string(),
        _ => format!("gain_w[{p}]"),
    }
}

/// The nonlinear parameters in `o.fit`, in the layout's order.
fn nonlinear(o: &CalibrateOptions) -> Vec<Nl> {
    let fit = |p: FitParam| o.fit.contains(&p);
    let mut nl = Vec::new();
    if fit(FitParam::Conductivity) {
        nl.push(Nl::Conductivity);
    }
    if fit(FitParam::SinkConductance) {
        nl.extend((0..N_PATCHES).map(Nl::Sink));
    }
    if fit(FitParam::Loss) {
        nl.push(Nl::Loss);
    }
    if fit(FitParam::SinkDynamics) {
        nl.extend([Nl::SinkCapacity, Nl::SinkToAmbient]);
    }
    nl
}

/// The layout of a calibration of `data` from `base` with options `o`.
pub(crate) fn setup(o: &CalibrateOptions, data: &Data, mut base: RigParams) -> Setup {
    let fit = |p: FitParam| o.fit.contains(&p);
    let nl = nonlinear(o);
    let theta0: Vec<f64> = nl
        .iter()
        .map(|&p| {
            let [lo, hi] = engine::bounds(p);
            p.value(&base).clamp(lo, hi).ln()
        })
        .collect();

    // Gain columns: a fitted side's fixed gain is 0.
    let mut fixed =
        Gains { heating_w: base.patches.heating_gains_w(), cooling_w: base.patches.cooling_gains_w() };
    let shared = fit(FitParam::Gain) && !fit(FitParam::GainCooling) && base.patches.gain_cooling_w.is_none();
    let mut wanted: Vec<Column> = Vec::new();
    for p in 0..N_PATCHES {
        if shared {
            wanted.push((p, Side::Both));
            fixed.heating_w[p] = 0.0;
            fixed.cooling_w[p] = 0.0;
            continue;
        }
        if fit(FitParam::Gain) {
            wanted.push((p, Side::Heating));
            fixed.heating_w[p] = 0.0;
        }
        if fit(FitParam::GainCooling) {
            wanted.push((p, Side::Cooling));
            fixed.cooling_w[p] = 0.0;
        }
    }
    // The Joule heat: one value for every module, a column of its own
    // (it enters linearly), with the base's value 0 in the model.
    let joule_base = base.patches.joule_w_at_full_duty.clone();
    let mut warnings = Vec::new();
    if fit(FitParam::Joule) {
        if matches!(base.sink, Sink::Lumped { .. }) {
            wanted.push((INPUT_SINK, Side::Joule));
            base.patches.joule_w_at_full_duty = PerPatch::All(0.0);
        } else {
            warnings.push(format!(
                "{JOULE_NAME}: the model's sink is held at ambient, where Joule heat has no effect \
                 (fit sink_dynamics, or give a lumped sink in the base): unidentified"
            ));
        }
    }
    let (cols, unexcited) = engine::excited(data, &wanted);
    warnings.extend(unexcited
        .iter()
        .map(|c| {
            let what = match c.1 {
                Side::Both | Side::Joule => "never driven",
                Side::Heating => "never driven positive",
                Side::Cooling => "never driven negative",
            };
            format!(
                "{}: channel {} is {what} up to the end of the fit window: unidentified (the parameter file keeps the base value)",
                col_name(c),
                c.0
            )
        }));
    Setup { base, theta0, layout: Layout { nl, cols, fixed }, unexcited, shared, warnings, joule_base }
}
