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
    /// Fit conductivity, Peltier gains, sink conductances and losses to a recording.
    Calibrate(CalibrateArgs),
    /// Identify the paper's fractional-order transfer functions from step data.
    Identify(IdentifyArgs),
    /// PI gains per channel from identified models, or the margins of given gains.
    Tune(TuneArgs),
    /// Serve a scenario as a rig: camera stream, actuator link and tap over TCP.
    Emulate(EmulateArgs),
    /// Score fault alarms (JSON lines) against a recording's /labels.
    Score(ScoreArgs),
    /// Shadow a rig (passive or active) or replay a recording through the fault detector.
    Live(LiveArgs),
    /// Design a model-based controller from the twin, or compare controllers on a scenario.
    Control(crate::control::ControlArgs),
}

/// `twin calibrate`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// The recording (any writer's; /params and /labels are never read).
    pub recording: PathBuf,
    /// Starting and fixed values (a parameter file); default: nominal.
    #[arg(long, value_name = "PARAMS")]
    pub init: Option<PathBuf>,
    /// Parameters to fit, comma separated: conductivity, gain, gain_cooling,
    /// sink_conductance, loss, sink_dynamics, joule (the modules' Joule heat
    /// into a lumped sink, one value for all), camera_bias.
    #[arg(long, default_value = "conductivity,gain,sink_conductance,loss")]
    pub fit: String,
    /// Fit window, s: T0..T1 (default: all).
    #[arg(long, value_name = "T0..T1")]
    pub window: Option<String>,
    /// Validation window, s: T0..T1.
    #[arg(long, value_name = "T0..T1")]
    pub validate: Option<String>,
    /// Grid of the fitted model.
    #[arg(long, value_name = "NXxNY")]
    pub grid: Option<String>,
    /// Pixels to fit: all (the 16 measurement points and every pixel wholly on
    /// the plate, averaged in 4 x 4 blocks: h and the g_p separate) or points
    /// (the 16 alone: faster, but h and the g_p trade off).
    #[arg(long, value_name = "all|points", default_value = "all", value_parser = ["all", "points"])]
    pub pixels: String,
    /// The same as `--pixels all` (the flag's earlier spelling).
    #[arg(long, hide = true)]
    pub pixels_all: bool,
    /// The fitted parameter file.
    #[arg(short, long, default_value = "fitted.toml")]
    pub output: PathBuf,
    /// The JSON report.
    #[arg(long, default_value = "calibration.json")]
    pub report: PathBuf,
    /// Also write figures into this directory: measured vs fitted and the
    /// residuals at the 16 points, and maps of the residual over the plate.
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
}

/// `twin identify`.
#[derive(Debug, Args)]
pub struct IdentifyArgs {
    /// A recording with step data (one channel stepped at a time).
    #[arg(required_unless_present = "from_twin")]
    pub recording: Option<PathBuf>,
    /// Instead: run the identification protocol on the twin with these
    /// parameters (a parameter file) and identify from that.
    #[arg(long, value_name = "PARAMS", conflicts_with = "recording")]
    pub from_twin: Option<PathBuf>,
    /// Model family: fo = K/(T s^a + 1), fopdt = K e^-Ls/(T s + 1), fo-delay = K e^-Ls/(T s^a + 1).
    #[arg(long, default_value = "fo")]
    pub model: String,
    /// diag: the 16 diagonal channels; all: the 16 x 16 matrix.
    #[arg(long, default_value = "diag")]
    pub channels: String,
    /// Unit of the input: percent (counts / 40), counts, or watts (needs --params for the gains).
    #[arg(long, default_value = "percent")]
    pub input_unit: String,
    /// Parameter file giving the gains for --input-unit watts.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Grid of the twin for --from-twin.
    #[arg(long, default_value = "24x24", value_name = "NXxNY")]
    pub grid: String,
    /// Output JSON.
    #[arg(short, long, default_value = "models.json")]
    pub output: PathBuf,
}

/// `twin tune`.
#[derive(Debug, Args)]
pub struct TuneArgs {
    /// Identified models (the JSON of `twin identify`).
    pub models: PathBuf,
    /// Phase-margin band, degrees.
    #[arg(long, default_value = "60..65")]
    pub pm: String,
    /// Gain-margin band, dB.
    #[arg(long, default_value = "10..15")]
    pub gm: String,
    /// Report the margins and ITAE of the gains in this controller file instead of tuning.
    #[arg(long, value_name = "PI.toml")]
    pub check: Option<PathBuf>,
    /// Output controller section (TOML), when tuning.
    #[arg(short, long, default_value = "pi.toml")]
    pub output: PathBuf,
    /// Rig of the closed-loop check on the twin (a parameter file); default nominal.
    #[arg(long, value_name = "PARAMS")]
    pub params: Option<PathBuf>,
    /// Setpoint step of the closed-loop check, K above ambient.
    #[arg(long, default_value_t = 5.0)]
    pub step_k: f64,
    /// Length of the closed-loop check after the step, s.
    #[arg(long, default_value_t = 300.0)]
    pub horizon_s: f64,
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
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct SweepArgs {
    /// `twin sweep merge DIR`.
    #[command(subcommand)]
    pub command: Option<SweepCommand>,
    /// The sweep file (TOML).
    #[arg(required = true)]
    pub sweep: Option<PathBuf>,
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
    /// Keep the runs already complete in DIR (row in its summary CSV and
    /// recording readable), run only the others; implies `-o DIR`.
    #[arg(long, value_name = "DIR")]
    pub resume: Option<PathBuf>,
    /// Submitting the sweep to Slurm as a job array (`--slurm`).
    #[command(flatten)]
    pub slurm: SlurmArgs,
}

/// `twin sweep merge`.
#[derive(Debug, Subcommand)]
pub enum SweepCommand {
    /// Merge the shard summaries in DIR into DIR/summary.csv (refuses missing or duplicated runs).
    Merge {
        /// The sweep's output directory (holds sweep-manifest.toml and summary-shard-*.csv).
        dir: PathBuf,
    },
}

/// `twin sweep --slurm` options (README "Sweeps on Slurm").
#[derive(Debug, Args)]
pub struct SlurmArgs {
    /// Submit as one Slurm job array (scripts, job ids and logs in DIR/slurm/) plus a merge job.
    #[arg(long)]
    pub slurm: bool,
    /// Array tasks, one shard each (default: min(runs, 100)).
    #[arg(long, value_name = "N", requires = "slurm")]
    pub tasks: Option<usize>,
    /// At most K array tasks at once (`--array=0-(N-1)%K`).
    #[arg(long, value_name = "K", requires = "slurm")]
    pub max_parallel: Option<usize>,
    /// Slurm partition.
    #[arg(long, requires = "slurm")]
    pub partition: Option<String>,
    /// Time limit per task (Slurm's format, e.g. 30:00 or 1-00:00:00).
    #[arg(long, requires = "slurm")]
    pub time: Option<String>,
    /// CPUs per task, passed on as `--jobs` inside the task (default 1).
    #[arg(long, value_name = "C", requires = "slurm")]
    pub cpus_per_task: Option<usize>,
    /// Memory per task (Slurm's format, e.g. 2G).
    #[arg(long, requires = "slurm")]
    pub mem: Option<String>,
    /// Passed through to sbatch for both jobs (repeatable), e.g. --sbatch-arg=--account=lab.
    #[arg(long, value_name = "ARG", allow_hyphen_values = true, requires = "slurm")]
    pub sbatch_arg: Vec<String>,
    /// Block until the merge is done, showing finished runs; non-zero exit when a task fails.
    #[arg(long, requires = "slurm")]
    pub wait: bool,
    /// Write and print the batch scripts, submit nothing.
    #[arg(long, requires = "slurm")]
    pub dry_run: bool,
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

/// `twin score`.
#[derive(Debug, Args)]
pub struct ScoreArgs {
    /// Alarms, one JSON object per line (`-`: stdin).
    pub alarms: PathBuf,
    /// The recording whose /labels are the truth.
    pub recording: PathBuf,
    /// Also write the report (every fault and the summary) as JSON here.
    #[arg(long, value_name = "PATH")]
    pub json: Option<PathBuf>,
    /// Seconds after a fault's end in which a raise still counts for it.
    #[arg(long, default_value_t = 30.0, allow_negative_numbers = true)]
    pub grace_s: f64,
    /// The live session's own recording (`twin live --record`) when the
    /// alarms come from a live session: its clock starts at its first
    /// frame and re-bases at cuts, so each alarm is moved onto RECORDING's
    /// clock through the session's last frame before it, found in
    /// RECORDING by its `frame_id` (e.g. an emulator's `--record`).
    #[arg(long, value_name = "SESSION")]
    pub session: Option<PathBuf>,
}

/// `twin emulate`.
#[derive(Debug, Args)]
pub struct EmulateArgs {
    /// The scenario (TOML): truth parameters and fault schedule of the emulated rig.
    pub scenario: PathBuf,
    /// Camera stream address.
    #[arg(long, default_value = "127.0.0.1:5995", value_name = "ADDR")]
    pub camera_listen: String,
    /// Actuator link address.
    #[arg(long, default_value = "127.0.0.1:5996", value_name = "ADDR")]
    pub actuator_listen: String,
    /// Tap address (passive shadow mode).
    #[arg(long, default_value = "127.0.0.1:5997", value_name = "ADDR")]
    pub tap_listen: String,
    /// Simulated seconds per wall second.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Write the truth (field snapshots, frames, applied commands, labels) to this recording.
    #[arg(long, value_name = "PATH")]
    pub record: Option<PathBuf>,
    /// The scenario's own inputs and controller drive the rig; host PWM is refused.
    #[arg(long)]
    pub internal_control: bool,
    /// Host silence after which the emulated board zeroes every command,
    /// simulated ms; 0 disables the watchdog (tests that must see a STOP).
    #[arg(long, default_value_t = 2000, value_name = "MS")]
    pub watchdog_ms: u32,
    /// Seed of every random draw (overrides run.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override a scenario value: key.path=value (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Serve the emulated rig's own view (read-only: its camera, its noise-free truth,
    /// the commands it applied, its faults) at ADDR (default 127.0.0.1:8080; another
    /// address is said on stderr).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = crate::dashboard::DEFAULT_ADDR)]
    pub dashboard: Option<String>,
    /// Keep the page up this many wall seconds after the emulation ends (Ctrl-C ends it sooner).
    #[arg(long, value_name = "SECONDS", requires = "dashboard", default_value_t = 0.0)]
    pub dashboard_linger_s: f64,
}

/// `twin live`: one source of the three (replay, passive, active).
#[derive(Debug, Args)]
pub struct LiveArgs {
    /// Replay this recording through the pipeline.
    #[arg(long, value_name = "RECORDING", conflicts_with_all = ["camera", "tap", "actuators", "scenario"])]
    pub replay: Option<PathBuf>,
    /// Replay speed: camera seconds per wall second, or `max`.
    #[arg(long, default_value = "max", value_name = "X|max", requires = "replay")]
    pub speed: String,
    /// Keep the parameters' constant ambient even when the recording has a
    /// measured air (`/ambient`); by default the twin follows the measured air.
    #[arg(long, requires = "replay")]
    pub ignore_air: bool,
    /// Camera stream address (passive and active modes).
    #[arg(long, value_name = "ADDR", required_unless_present = "replay")]
    pub camera: Option<String>,
    /// The rig's tap (passive mode: the runner never sends a command).
    #[arg(long, value_name = "ADDR", conflicts_with_all = ["actuators", "scenario"])]
    pub tap: Option<String>,
    /// The actuator link (active mode): host:port, or a serial device (/dev/ttyACM0, serial:PATH).
    #[arg(long, value_name = "ADDR|SERIAL", requires = "scenario")]
    pub actuators: Option<String>,
    /// Scenario whose inputs or PI controller drive the rig (active mode).
    #[arg(long, value_name = "SCENARIO", requires = "actuators")]
    pub scenario: Option<PathBuf>,
    /// Parameter file of the rig (fitted); default nominal. Its camera mapping, if any, is used.
    #[arg(long, value_name = "FITTED")]
    pub params: Option<PathBuf>,
    /// Camera mapping (TOML with width, height, plate_corners_px, points_px); overrides the others.
    #[arg(long, value_name = "FILE")]
    pub camera_mapping: Option<PathBuf>,
    /// Shadow model grid.
    #[arg(long, default_value = "24x24", value_name = "NXxNY")]
    pub grid: String,
    /// Largest camera offset step a flat-field correction may make without an alarm, K
    /// (a Lepton's FFC moves it by a few tenths, at times most of a kelvin). The session
    /// widens it to 3x the RMS of its own FFC steps once five have passed.
    #[arg(long, default_value_t = plate_fdi::DetectorConfig::default().max_ffc_step_k, value_name = "K")]
    pub max_ffc_step_k: f64,
    /// Alarm lines (JSON), `-` for stdout.
    #[arg(long, default_value = "-", value_name = "PATH")]
    pub alarms: String,
    /// Record the session (frames, commands, the twin's prediction and residuals under /twin).
    /// An existing file is refused unless --force is given.
    #[arg(long, value_name = "PATH")]
    pub record: Option<PathBuf>,
    /// Replace an existing --record file (a session recording is never overwritten without it).
    #[arg(long, requires = "record")]
    pub force: bool,
    /// A status line on stderr every this many wall seconds.
    #[arg(long, value_name = "SECONDS")]
    pub status_every: Option<f64>,
    /// Stop after this much camera time, s.
    #[arg(long, value_name = "SECONDS")]
    pub duration_s: Option<f64>,
    /// End the session (with STOP in active mode) when neither the camera nor the
    /// tap/actuator link has delivered a frame or a line for this many wall seconds:
    /// the rig's session is over. Needs no assumption about the camera clock.
    #[arg(long, value_name = "SECONDS", conflicts_with = "replay")]
    pub until_rig_gone: Option<f64>,
    /// Active mode: no live camera image for this long (wall: no frame, or frames with the
    /// shutter closed or repeating the last image) stops the rig until a live one comes.
    #[arg(long, default_value_t = 3.0, value_name = "SECONDS")]
    pub camera_timeout_s: f64,
    /// Active mode: any point above this stops the rig and ends the session, deg C.
    #[arg(long, default_value_t = 60.0, value_name = "DEG_C")]
    pub max_temp_c: f64,
    /// Serve the live page (read-only) at ADDR (default 127.0.0.1:8080; another
    /// address is said on stderr).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = crate::dashboard::DEFAULT_ADDR)]
    pub dashboard: Option<String>,
    /// Keep the page up this many wall seconds after the session ends (Ctrl-C ends it sooner).
    #[arg(long, value_name = "SECONDS", requires = "dashboard", default_value_t = 0.0)]
    pub dashboard_linger_s: f64,
}
