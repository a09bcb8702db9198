//! Colour maps and the figures' fixed colours.

use plate_model::FaultKind;
use plotters::prelude::*;

pub(super) const TEMPERATURE_COLOR: RGBColor = RGBColor(178, 24, 43);
pub(super) const COMMAND_COLOR: RGBColor = RGBColor(33, 102, 172);
pub(super) const SETPOINT_COLOR: RGBColor = RGBColor(0, 0, 0);
pub(super) const FFC_COLOR: RGBColor = RGBColor(110, 110, 110);
pub(super) const GRID_COLOR: RGBColor = RGBColor(225, 225, 225);
/// Background of heat-map cells without a value.
pub(super) const NO_VALUE_COLOR: RGBColor = RGBColor(200, 200, 200);
/// Opacity of the label shading.
pub(super) const SHADE_ALPHA: f64 = 0.28;
/// Opacity of the FFC shading: FFCs are short, so a little darker.
pub(super) const FFC_ALPHA: f64 = 0.45;

/// Colour map for temperatures, approximating matplotlib's "inferno"
/// (perceptually uniform, dark is cold): linear between 9 samples.
pub(super) fn inferno(f: f64) -> RGBColor {
    const SAMPLES: [(u8, u8, u8); 9] = [
        (0, 0, 4),
        (31, 12, 72),
        (85, 15, 109),
        (136, 34, 106),
        (186, 54, 85),
        (227, 89, 51),
        (249, 140, 10),
        (249, 201, 50),
        (252, 255, 164),
    ];
    sampled(&SAMPLES, f)
}

/// Diverging colour map for signed values (0.5 is zero): blue, white, red,
/// approximating ColorBrewer's RdBu reversed.
pub(super) fn diverging(f: f64) -> RGBColor {
    const SAMPLES: [(u8, u8, u8); 7] = [
        (33, 102, 172),
        (103, 169, 207),
        (209, 229, 240),
        (247, 247, 247),
        (253, 219, 199),
        (239, 138, 98),
        (178, 24, 43),
    ];
    sampled(&SAMPLES, f)
}

/// Linear interpolation between equally spaced colour samples; grey for NaN.
pub(super) fn sampled(samples: &[(u8, u8, u8)], f: f64) -> RGBColor {
    if !f.is_finite() {
        return RGBColor(128, 128, 128);
    }
    let x = f.clamp(0.0, 1.0) * (samples.len() - 1) as f64;
    let i = (x.floor() as usize).min(samples.len() - 2);
    let w = x - i as f64;
    let (a, b) = (samples[i], samples[i + 1]);
    let mix = |p: u8, q: u8| (f64::from(p) + w * (f64::from(q) - f64::from(p))).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

pub(super) fn label_color(kind: FaultKind) -> RGBColor {
    match kind {
        FaultKind::PeltierDegraded => RGBColor(253, 141, 60),
        FaultKind::PeltierOpen => RGBColor(227, 26, 28),
        FaultKind::PeltierStuck => RGBColor(152, 78, 163),
        FaultKind::PeltierReversed => RGBColor(231, 41, 138),
        FaultKind::SupplyInterruption => RGBColor(166, 86, 40),
        FaultKind::CameraFfc => RGBColor(66, 146, 198),
        FaultKind::CameraDropout => RGBColor(37, 37, 37),
        FaultKind::CameraBias => RGBColor(230, 171, 2),
        FaultKind::Disturbance => RGBColor(77, 175, 74),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_map_runs_dark_to_bright() {
        let lum = |c: RGBColor| 0.2126 * f64::from(c.0) + 0.7152 * f64::from(c.1) + 0.0722 * f64::from(c.2);
        let l: Vec<f64> = (0..=20).map(|k| lum(inferno(k as f64 / 20.0))).collect();
        assert!(l.windows(2).all(|w| w[1] > w[0]), "{l:?}");
        assert_eq!(inferno(-1.0), inferno(0.0));
        assert_eq!(inferno(2.0), RGBColor(252, 255, 164));
    }
}
