//! `twin control`: design a model-based controller from the twin
//! (`design`) and compare controllers on one scenario (`compare`).

mod compare;

pub(crate) use compare::Run;
pub(crate) use compare::{run_sampled, with_controller};

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use plate_control::{BandCellSet, DesignOptions, MpcOptions};
use plate_model::{ControllerKind, Scenario};

/// `twin control`.
#[derive(Debug, Args)]
pub struct ControlArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: ControlCommand,
}

/// The subcommands of `twin control`.
#[derive(Debug, Subcommand)]
pub enum ControlCommand {
    /// Design an LQI (Kalman filter + LQR with integral action) or an MPC from a rig's parameters.
    Design(DesignArgs),
    /// Run controllers on the same scenario: table, JSON and figures.
    Compare(compare::CompareArgs),
}

/// Controller kinds `design` makes.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum KindArg {
    /// LQR with integral action on the Kalman filter's estimate.
    Lqi,
    /// Constrained model predictive control (a QP per frame) on the Kalman filter's estimate.
    Mpc,
}

/// The band's cells (`mpc.options.band_cell_set`).
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum BandCellArg {
    /// A regular sub-grid, edges included.
    SubGrid,
    /// The local extremes of the plant's responses to its modules.
    Extremes,
}

/// `twin control design`.
#[derive(Debug, Args)]
pub struct DesignArgs {
    /// The rig: a (calibrated) parameter file; default the scenario's rig.
    #[arg(long, value_name = "PARAMS")]
    pub params: Option<PathBuf>,
    /// Scenario giving the grid and camera (and the rig without --params); default the defaults.
    #[arg(long, value_name = "SCENARIO")]
    pub scenario: Option<PathBuf>,
    /// Controller kind.
    #[arg(long, value_enum, default_value = "lqi")]
    pub kind: KindArg,
    /// Modes of the reduced model kept.
    #[arg(long, default_value_t = DesignOptions::default().n_modes)]
    pub modes: usize,
    /// Weight on the squared point errors, per K^2.
    #[arg(long, default_value_t = DesignOptions::default().q_points_per_k2)]
    pub q_points: f64,
    /// Weight on the plate's mean square non-uniformity, per K^2.
    #[arg(long, default_value_t = DesignOptions::default().q_uniformity_per_k2)]
    pub q_uniformity: f64,
    /// Weight on the squared integrated point errors, per (K s)^2.
    #[arg(long, default_value_t = DesignOptions::default().q_integral_per_k2_s2)]
    pub q_integral: f64,
    /// Weight on the squared patch powers, per W^2.
    #[arg(long, default_value_t = DesignOptions::default().r_per_w2)]
    pub r_power: f64,
    /// Measurement noise the filter assumes, K (default: the scenario camera's noise, at least 0.01).
    #[arg(long)]
    pub noise_k: Option<f64>,
    /// Drift rate of the per-patch input disturbance the filter assumes, W per sqrt(s):
    /// larger learns a module's gain error (or a local loss) faster, at more noise in the estimate.
    #[arg(long, default_value_t = DesignOptions::default().disturbance_w_per_sqrt_s)]
    pub disturbance: f64,
    /// The filter measures the means of the camera's plate pixels in blocks of about
    /// this many pixels on a side instead of the 16 points (the controller then reads
    /// every frame's whole image).
    #[arg(long)]
    pub filter_blocks: Option<usize>,
    /// With --filter-blocks: the part of a block's noise that does not average out over
    /// its pixels, K (fixed-pattern residue, grid error).
    #[arg(long)]
    pub filter_block_floor: Option<f64>,
    /// With --filter-blocks: the time constant, s, over which the points' mean residual
    /// from the blocks' estimate is kept and taken out of the MPC's targets, so that the
    /// measured points reach their setpoints (default 60; 0: not kept).
    #[arg(long)]
    pub filter_point_bias: Option<f64>,
    /// MPC horizon, blocks (default 30 for --kind mpc).
    #[arg(long)]
    pub horizon: Option<usize>,
    /// MPC: frames per block after the first (move blocking).
    #[arg(long, default_value_t = MpcOptions::default().block_frames)]
    pub block_frames: usize,
    /// MPC: independent moves over the horizon (the QP has 16 x this many variables).
    #[arg(long, default_value_t = MpcOptions::default().move_blocks)]
    pub move_blocks: usize,
    /// MPC: largest command change, counts per s (0: none).
    #[arg(long, default_value_t = MpcOptions::default().rate_limit_counts_per_s.unwrap_or(0.0))]
    pub rate_limit: f64,
    /// MPC: weight on squared moves between blocks, per W^2.
    #[arg(long, default_value_t = MpcOptions::default().r_rate_per_w2)]
    pub r_rate: f64,
    /// MPC: band on the plate's max - min, K (soft unless --band-hard).
    #[arg(long)]
    pub band: Option<f64>,
    /// MPC: the band as this fraction of the spread the filter's model predicts for a
    /// full-power rise to the setpoints, recomputed every frame as the filter learns the
    /// plant (--band is then the least band; soft bands only).
    #[arg(long)]
    pub band_fraction: Option<f64>,
    /// MPC: judge the band on a filter of its own with this input-disturbance drift,
    /// W per sqrt(s) (one that learns the modules' gain errors within the rise), while
    /// the control filter keeps --disturbance; default: the control filter for both.
    #[arg(long)]
    pub band_disturbance: Option<f64>,
    /// MPC: the band is hard (a frame that cannot meet it falls back to the LQR and is counted).
    #[arg(long)]
    pub band_hard: bool,
    /// MPC: band cells per side (a regular sub-grid, edges included).
    #[arg(long, default_value_t = MpcOptions::default().band_cells_per_side)]
    pub band_cells: usize,
    /// MPC: the band is imposed every this many prediction steps (and at the last).
    #[arg(long, default_value_t = MpcOptions::default().band_every_blocks)]
    pub band_every: usize,
    /// MPC: which cells the band watches: a sub-grid (--band-cells per side)
    /// or the cells the plant's own responses make hottest and coldest.
    #[arg(long, value_enum, default_value = "sub-grid")]
    pub band_cell_set: BandCellArg,
    /// MPC: the band only on prediction steps 1..=this (not the last); default the whole horizon.
    #[arg(long)]
    pub band_until_step: Option<usize>,
    /// MPC: linear penalty on the soft band's slack, per K.
    #[arg(long, default_value_t = MpcOptions::default().band_penalty_per_k)]
    pub band_penalty: f64,
    /// MPC: quadratic penalty on the soft band's slack, per K^2.
    #[arg(long, default_value_t = MpcOptions::default().band_penalty_per_k2)]
    pub band_penalty2: f64,
    /// Output controller file (TOML).
    #[arg(short, long, default_value = "controller.toml")]
    pub output: PathBuf,
}

/// Runs `twin control`.
pub fn control(args: ControlArgs) -> Result<()> {
    match args.command {
        ControlCommand::Design(a) => design(a),
        ControlCommand::Compare(a) => compare::compare(a),
    }
}

fn design(a: DesignArgs) -> Result<()> {
    let mut scenario = match &a.scenario {
        Some(p) => plate_io::load_scenario(p, &[])?,
        None => Scenario::default(),
    };
    if let Some(p) = &a.params {
        let pf = plate_io::load_params(p)?;
        scenario.set_rig(&pf.rig);
        if let Some(m) = &pf.camera {
            scenario.camera.set_mapping(m);
        }
    }
    let kind = match a.kind {
        KindArg::Lqi => ControllerKind::Lqi,
        KindArg::Mpc => ControllerKind::Mpc,
    };
    let opts = DesignOptions {
        n_modes: a.modes,
        q_points_per_k2: a.q_points,
        q_uniformity_per_k2: a.q_uniformity,
        q_integral_per_k2_s2: a.q_integral,
        r_per_w2: a.r_power,
        measurement_noise_k: a.noise_k.unwrap_or(scenario.camera.noise_std_k.max(0.01)),
        disturbance_w_per_sqrt_s: a.disturbance,
        horizon: a.horizon.unwrap_or(if kind == ControllerKind::Mpc { 30 } else { 0 }),
        filter_block_px: a.filter_blocks,
        filter_block_floor_k: a.filter_block_floor,
        filter_point_bias_s: a.filter_point_bias,
        ..DesignOptions::default()
    };
    let file = if kind == ControllerKind::Mpc {
        let mpc = MpcOptions {
            block_frames: a.block_frames,
            move_blocks: a.move_blocks,
            rate_limit_counts_per_s: (a.rate_limit != 0.0).then_some(a.rate_limit),
            r_rate_per_w2: a.r_rate,
            band_k: a.band,
            band_fraction: a.band_fraction,
            band_disturbance_w_per_sqrt_s: a.band_disturbance,
            band_hard: a.band_hard,
            band_cells_per_side: a.band_cells,
            band_every_blocks: a.band_every,
            band_cell_set: match a.band_cell_set {
                BandCellArg::SubGrid => BandCellSet::SubGrid,
                BandCellArg::Extremes => BandCellSet::Extremes,
            },
            band_until_step: a.band_until_step,
            band_penalty_per_k: a.band_penalty,
            band_penalty_per_k2: a.band_penalty2,
        };
        plate_control::design_mpc(&scenario, &opts, &mpc)?
    } else {
        plate_control::design(&scenario, kind, &opts)?
    };
    let header = format!(
        "# A {kind} controller designed by `twin control design` for a {} x {} grid at {} Hz\n\
         # ({} modes); run it with [controller] kind = \"{kind}\", file = \"<this file>\".\n",
        scenario.grid.nx, scenario.grid.ny, scenario.camera.frame_rate_hz, opts.n_modes
    );
    std::fs::write(&a.output, header + &file.to_toml()?)
        .with_context(|| format!("writing {}", a.output.display()))?;
    if let Some(b) = &file.kalman.blocks {
        let px: Vec<usize> = b.rects.iter().map(|r| r[2] * r[3]).collect();
        outln!(
            "filter: the means of {} pixel blocks ({}..{} pixels each) of the {} x {} image",
            b.rects.len(),
            px.iter().min().unwrap_or(&0),
            px.iter().max().unwrap_or(&0),
            b.width,
            b.height
        );
        let bias_s = opts.filter_point_bias_s.unwrap_or(plate_control::design::DEFAULT_POINT_BIAS_TIME_S);
        if kind == ControllerKind::Mpc && bias_s > 0.0 {
            outln!("targets: less the points' mean residual from the blocks' estimate, over {bias_s} s");
        }
    }
    if let Some(pi) = &scenario.controller {
        report_scaled_band(&file, &pi.setpoints, scenario.losses.ambient_c)?;
    }
    outln!("{}", a.output.display());
    Ok(())
}

/// What a plant-scaled band starts at on the design rig: the spread the
/// model predicts for a full-power rise to the scenario's last setpoint
/// (no disturbance learnt yet), and the band from it.
fn report_scaled_band(
    file: &plate_control::ControllerFile,
    setpoints: &[plate_model::Setpoint],
    ambient_c: f64,
) -> Result<()> {
    let (Some(band), Some(last)) =
        (plate_control::scaled_band(file)?, setpoints.iter().map(|s| s.t_s).reduce(f64::max))
    else {
        return Ok(());
    };
    let sp = plate_model::setpoints_at(setpoints, last, ambient_c);
    let Some(offset) = plate_control::mpc_band::mean_offset_k(&sp, &file.plant()?.y_rest_c) else {
        return Ok(());
    };
    let d = [0.0; plate_model::N_PATCHES];
    outln!(
        "band: {} x the predicted spread of a full-power rise of {offset:+.2} K ({:.3} K on this rig) = {:.3} K (at least {} K), recomputed every frame as the filter learns the plant",
        band.fraction,
        band.full_power_spread_k(&d, offset),
        band.band_k(&d, offset),
        band.floor_k
    );
    Ok(())
}
