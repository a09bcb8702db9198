//! Physical parameters of the rig: material, losses, heat sink, Peltier
//! patches. These are the sections of a parameter file, the format that
//! calibration writes and scenarios read.

use crate::geometry::{PlateGeometry, Rect};
use crate::{N_PATCHES, PWM_FULL_COUNTS};
use serde::{Deserialize, Serialize};

/// A value given once for all 16 patches or once per patch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum PerPatch {
    /// The same value for every patch.
    All(f64),
    /// One value per patch, in patch order (must have 16 entries).
    Each(Vec<f64>),
}

impl PerPatch {
    /// The value of patch `p` (a short list repeats its last entry; validation rejects it first).
    pub fn get(&self, p: usize) -> f64 {
        match self {
            PerPatch::All(v) => *v,
            PerPatch::Each(v) => v.get(p).or(v.last()).copied().unwrap_or(f64::NAN),
        }
    }

    /// All 16 values.
    pub fn values(&self) -> [f64; N_PATCHES] {
        std::array::from_fn(|p| self.get(p))
    }

    /// Number of entries given (None for a scalar).
    pub fn len_given(&self) -> Option<usize> {
        match self {
            PerPatch::All(_) => None,
            PerPatch::Each(v) => Some(v.len()),
        }
    }
}

/// A rectangle of the plate with a conductivity of its own (a defect, a
/// crack, an insert). Cells it partly covers get the series (harmonic) mix
/// of both conductivities by covered fraction, so that a thin crack still
/// blocks heat on a coarse grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConductivityRegion {
    /// Lower x edge, m.
    pub x_min_m: f64,
    /// Upper x edge, m.
    pub x_max_m: f64,
    /// Lower y edge, m.
    pub y_min_m: f64,
    /// Upper y edge, m.
    pub y_max_m: f64,
    /// Conductivity inside, W/(m K).
    pub conductivity_w_per_m_k: f64,
}

impl ConductivityRegion {
    /// The region as a rectangle.
    pub fn rect(&self) -> Rect {
        Rect { x_min_m: self.x_min_m, x_max_m: self.x_max_m, y_min_m: self.y_min_m, y_max_m: self.y_max_m }
    }
}

/// Plate material. Defaults: aluminium 6061.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Material {
    /// Thermal conductivity, W/(m K).
    pub conductivity_w_per_m_k: f64,
    /// Density, kg/m^3.
    pub density_kg_per_m3: f64,
    /// Specific heat, J/(kg K).
    pub specific_heat_j_per_kg_k: f64,
    /// Regions with another conductivity; later regions win where they overlap.
    pub regions: Vec<ConductivityRegion>,
}

impl Default for Material {
    fn default() -> Self {
        Self {
            conductivity_w_per_m_k: 167.0,
            density_kg_per_m3: 2700.0,
            specific_heat_j_per_kg_k: 896.0,
            regions: Vec::new(),
        }
    }
}

/// Losses to ambient.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Losses {
    /// Combined convection and radiation loss of the faces (top and bottom
    /// together), per plate area, W/(m^2 K).
    pub loss_w_per_m2_k: f64,
    /// Robin loss through the four edges, per edge area (thickness x
    /// length), W/(m^2 K); 0 means insulated edges (the default).
    pub edge_loss_w_per_m2_k: f64,
    /// Ambient air temperature, deg C.
    pub ambient_c: f64,
}

impl Default for Losses {
    fn default() -> Self {
        Self { loss_w_per_m2_k: 10.0, edge_loss_w_per_m2_k: 0.0, ambient_c: 25.0 }
    }
}

/// The heat sink under the modules.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Sink {
    /// Held at a fixed temperature.
    Constant {
        /// Sink temperature, deg C.
        temperature_c: f64,
    },
    /// One lumped node: it receives what the modules conduct from the plate,
    /// minus what they pump into it, plus their Joule heat, and loses heat to
    /// ambient through `conductance_to_ambient_w_per_k`.
    Lumped {
        /// Heat capacity, J/K.
        capacity_j_per_k: f64,
        /// Conductance to ambient, W/K.
        conductance_to_ambient_w_per_k: f64,
        /// Initial temperature, deg C (default: ambient).
        #[serde(default)]
        initial_c: Option<f64>,
    },
}

impl Default for Sink {
    fn default() -> Self {
        Sink::Constant { temperature_c: 25.0 }
    }
}

/// The physical (thermoelectric) Peltier model, per module: heat into the
/// plate side Q = S I T_plate + I^2 R / 2 - K_m (T_plate - T_sink), with the
/// signed current I = I_max u / 4000 and T in kelvin. The sink side gets
/// -S I T_sink + I^2 R / 2 + K_m (T_plate - T_sink): the modules' electrical
/// power S I (T_plate - T_sink) + I^2 R ends up as heat.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PeltierParams {
    /// Seebeck coefficient of the module, V/K.
    pub seebeck_v_per_k: f64,
    /// Electrical resistance, ohm.
    pub resistance_ohm: f64,
    /// Thermal conductance of the module, W/K (replaces the patch's
    /// `sink_conductance_w_per_m2_k` x area).
    pub conductance_w_per_k: f64,
    /// Current at full duty, A.
    pub max_current_a: f64,
}

impl Default for PeltierParams {
    /// A small module that pumps about 1.5 W at full current and 25 deg C
    /// (S I T = 0.005 x 1 x 298 = 1.49 W) with 0.3 W of Joule heat per
    /// side, so that it heats the plate with 1.79 W and cools it with 1.19 W;
    /// K_m = 0.045 W/K is 200 W/(m^2 K) over a 15 x 15 mm patch.
    fn default() -> Self {
        Self { seebeck_v_per_k: 0.005, resistance_ohm: 0.6, conductance_w_per_k: 0.045, max_current_a: 1.0 }
    }
}

/// How a PWM command becomes heat.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ActuatorModel {
    /// P = G+ u / 4000 when heating, G- u / 4000 when cooling: linear in u
    /// on each side, so the plate is linear in the 16 inputs.
    #[default]
    Linear,
    /// The thermoelectric model of [`PeltierParams`] (nonlinear).
    Peltier(PeltierParams),
}

/// The 16 Peltier patches.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Patches {
    /// (x, y) of patch p = 4 row + col, m. Default: 12.5, 37.5, 62.5, 87.5 mm.
    pub centres_m: Option<Vec<[f64; 2]>>,
    /// Footprint width and height, m.
    pub size_m: [f64; 2],
    /// Heat pumped into the plate at +4000 counts, W.
    pub gain_w: PerPatch,
    /// Heat pumped out of the plate at -4000 counts, W (default: `gain_w`).
    pub gain_cooling_w: Option<PerPatch>,
    /// Conductance plate -> sink through the module, per footprint area, W/(m^2 K).
    pub sink_conductance_w_per_m2_k: PerPatch,
    /// Joule heat a module dumps into the sink at full duty, W (scales with duty^2).
    pub joule_w_at_full_duty: PerPatch,
    /// The actuator model.
    pub actuator: ActuatorModel,
}

impl Default for Patches {
    fn default() -> Self {
        Self {
            centres_m: None,
            size_m: [0.015, 0.015],
            gain_w: PerPatch::All(1.0),
            gain_cooling_w: None,
            sink_conductance_w_per_m2_k: PerPatch::All(200.0),
            joule_w_at_full_duty: PerPatch::All(0.0),
            actuator: ActuatorModel::Linear,
        }
    }
}

/// The PHELP layout: centres at 1/8, 3/8, 5/8, 7/8 of each side.
pub fn default_patch_centres(plate: &PlateGeometry) -> [[f64; 2]; N_PATCHES] {
    std::array::from_fn(|p| {
        let (row, col) = (p / 4, p % 4);
        [(col as f64 * 2.0 + 1.0) / 8.0 * plate.length_x_m, (row as f64 * 2.0 + 1.0) / 8.0 * plate.length_y_m]
    })
}

impl Patches {
    /// Centre of every patch, m.
    pub fn centres(&self, plate: &PlateGeometry) -> [[f64; 2]; N_PATCHES] {
        match &self.centres_m {
            Some(c) if c.len() == N_PATCHES => std::array::from_fn(|p| c[p]),
            _ => default_patch_centres(plate),
        }
    }

    /// Footprint of every patch.
    pub fn rects(&self, plate: &PlateGeometry) -> [Rect; N_PATCHES] {
        let c = self.centres(plate);
        std::array::from_fn(|p| Rect::centred(c[p], self.size_m))
    }

    /// Heating gains, W at +4000 counts.
    pub fn heating_gains_w(&self) -> [f64; N_PATCHES] {
        self.gain_w.values()
    }

    /// Cooling gains, W at -4000 counts.
    pub fn cooling_gains_w(&self) -> [f64; N_PATCHES] {
        self.gain_cooling_w.as_ref().unwrap_or(&self.gain_w).values()
    }

    /// Heat into the plate (W) of the linear model for command `u` on patch `p`.
    pub fn linear_power_w(&self, p: usize, u_counts: f64) -> f64 {
        let g = if u_counts >= 0.0 {
            self.gain_w.get(p)
        } else {
            self.gain_cooling_w.as_ref().unwrap_or(&self.gain_w).get(p)
        };
        g * u_counts / PWM_FULL_COUNTS as f64
    }
}

/// Everything physical about the rig: the parameter file's content.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RigParams {
    /// Plate geometry.
    pub plate: PlateGeometry,
    /// Plate material.
    pub material: Material,
    /// Losses to ambient.
    pub losses: Losses,
    /// Heat sink.
    pub sink: Sink,
    /// Peltier patches.
    pub patches: Patches,
}

impl RigParams {
    /// Heat capacity per unit plate area, J/(m^2 K).
    pub fn areal_capacity_j_per_m2_k(&self) -> f64 {
        self.material.density_kg_per_m3 * self.material.specific_heat_j_per_kg_k * self.plate.thickness_m
    }
}
