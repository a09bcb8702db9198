//! The command line, as clap declares it. Validation into typed options
//! happens in the subcommand modules.

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

/// The plate twin: a digital twin of a 4 x 4 Peltier thermal-uniformity rig.
#[derive(Debug, Parser)]
#[command(name = "twin", version, about, propagate_version = true)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run one or more scenarios and write a recording for each.
    Run(RunArgs),
    /// Run a base scenario over lists or grids of parameter values and seeds.
    Sweep(SweepArgs),
    /// Print what a recording holds; fails clearly on one that breaks the spec.
    Info(InfoArgs),
    /// Write PNG figures of a recording.
    Plot(PlotArgs),
}

/// `twin run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario files (TOML).
    #[arg(required = true)]
    pub scenarios: Vec<PathBuf>,
    /// Output recording (one scenario) or directory (several); default out/<name>.h5.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Override the grid, e.g. 80x80.
    #[arg(long, value_name = "NXxNY")]
    pub grid: Option<String>,
    /// Override a scenario value: key.path=value (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Runs in parallel (default: all cores).
    #[arg(short, long)]
    pub jobs: Option<usize>,
    /// Seed of every random draw (overrides run.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// No progress bars.
    #[arg(short, long)]
    pub quiet: bool,
    /// Also write the figures of each recording into this directory.
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
    /// Deflate-compress the camera frames (level 1: about 2x smaller, about 2x slower).
    #[arg(long)]
    pub compress: bool,
}

/// `twin sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// The sweep file (TOML).
    pub sweep: PathBuf,
    /// Output directory (default out/<sweep name>).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Runs in parallel (default: all cores).
    #[arg(short, long)]
    pub jobs: Option<usize>,
    /// Run only part I of N (1-based), e.g. 2/4, to spread a sweep over machines.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// No progress bars.
    #[arg(short, long)]
    pub quiet: bool,
}

/// `twin info`.
#[derive(Debug, Args)]
pub struct InfoArgs {
    /// The recording.
    pub recording: PathBuf,
}

/// `twin plot`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// The recording.
    pub recording: PathBuf,
    /// Output directory (default: beside the recording, <stem>-plots).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Times of the heat maps, s, comma separated (default: a few spread over the run).
    #[arg(long, value_delimiter = ',')]
    pub times: Vec<f64>,
}
