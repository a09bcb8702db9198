//! `twin live`: the fault detector on a replayed recording, beside a rig
//! (passive: camera + tap), or driving one (active: camera + actuator link).
//! Wiring only: the sources, the clock sync and the pipeline are in
//! `plate-live`. Status lines and the library's warnings go to stderr.

use crate::cli::LiveArgs;
use crate::dashboard;
use crate::progress;
use crate::run::parse_grid;
use anyhow::{Context, bail};
use plate_io::recording::{RecordingReader, rfc3339_utc};
use plate_live::{Control, LiveOptions, Outcome, Pipeline, ReplaySource, SessionRecorder, Speed, StatusLine};
use plate_model::{CameraMapping, RigParams};
use std::io::Write;
use std::path::Path;
use std::time::{Duration, SystemTime};

/// The `twin live` command.
pub fn live(args: LiveArgs) -> anyhow::Result<()> {
    init_logger();
    let (nx, ny) = parse_grid(&args.grid)?;
    let (rig, params_mapping) = match &args.params {
        Some(p) => {
            let pf = plate_io::load_params(p)?;
            (pf.rig, pf.camera)
        }
        None => (RigParams::default(), None),
    };
    let file_mapping = args.camera_mapping.as_deref().map(load_mapping).transpose()?;
    let status_every = match args.status_every {
        Some(s) => Some(seconds(s, "--status-every")?),
        None => None,
    };
    if let Some(d) = args.duration_s
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration-s {d}: expected a positive number of seconds");
    }
    let alarms_out: Box<dyn Write + Send> = if args.alarms == "-" {
        Box::new(std::io::stdout())
    } else {
        let f = std::fs::File::create(&args.alarms).with_context(|| format!("creating {}", args.alarms))?;
        Box::new(std::io::BufWriter::new(f))
    };
    let stop = progress::install_ctrlc()?;
    if args.actuators.is_some() {
        // Active mode: a second Ctrl-C must not skip the rig's STOP.
        progress::hold_exit_for_stop();
    }
    let mut print_status = |s: &StatusLine| eprintln!("{s}");
    let mut ctl =
        Control { stop: &stop, duration_s: args.duration_s, status_every, on_status: &mut print_status };

    let params_name = args.params.as_ref().map(|p| p.display().to_string());
    // The page's server; the sink half goes to the pipeline.
    let mut dash: Option<(twin_dashboard::Dashboard, twin_dashboard::DashboardSink)>;
    let mut server: Option<twin_dashboard::Dashboard> = None;
    let (pipe, outcome) = if let Some(path) = &args.replay {
        let speed: Speed = args.speed.parse().map_err(anyhow::Error::msg)?;
        let rec = RecordingReader::open(path)?;
        // The recording's own mapping, then the parameter file's, then --camera-mapping.
        let mapping = file_mapping
            .or(params_mapping)
            .unwrap_or_else(|| plate_live::mapping_from_meta(&rec.meta().camera));
        let det = plate_live::build_detector_with(&rig, &mapping, nx, ny, detector_config(&args))?;
        let pixels = det.shadow().point_pixels();
        let dropout_s = det.config().dropout_after_s;
        let recorder = match &args.record {
            Some(out) => {
                let mut meta = plate_live::session_meta(&rig, &mapping, "", "", "replay", (nx, ny));
                meta.source = rec.meta().source.clone();
                meta.created = created(rec.meta().created.as_str());
                // The frames are the replayed file's: keep its image size.
                meta.camera.width = rec.meta().camera.width;
                meta.camera.height = rec.meta().camera.height;
                Some(create_recorder(out, &meta, false, args.force)?)
            }
            None => None,
        };
        dash = match &args.dashboard {
            Some(addr) => {
                let facts = dashboard::Facts {
                    mode: "replay",
                    source: path.display().to_string(),
                    params: params_name.clone(),
                    speed: Some(args.speed.clone()),
                    grid: (nx, ny),
                    scenario: None,
                };
                Some(dashboard::start(addr, &det, &mapping, facts)?)
            }
            None => None,
        };
        // The page shows whole frames: read them, as a recorded session does.
        let whole = recorder.is_some() || dash.is_some();
        let mut src = ReplaySource::new(rec, pixels, whole, dropout_s)?.with_air(!args.ignore_air);
        if src.air_samples() > 0 {
            eprintln!(
                "the twin follows the recording's measured air (/ambient, {} samples; --ignore-air keeps the parameters' {} deg C)",
                src.air_samples(),
                rig.losses.ambient_c
            );
        }
        let mut pipe = Pipeline::new(det, alarms_out, recorder);
        if let Some((d, sink)) = dash.take() {
            server = Some(d);
            pipe.set_observer(Box::new(sink));
        }
        eprintln!(
            "replaying {} ({} frames) at speed {}",
            path.display(),
            src.reader().n_frames(),
            args.speed
        );
        let outcome = plate_live::run_replay(&mut src, &mut pipe, speed, &mut ctl);
        (pipe, outcome)
    } else {
        let camera = args.camera.as_deref().context("--camera ADDR is needed without --replay")?;
        let mapping = match file_mapping.or(params_mapping) {
            Some(m) => m,
            None => {
                eprintln!(
                    "warning: no camera mapping given (--camera-mapping, or [camera] in --params): \
                     using the nominal one"
                );
                CameraMapping::default()
            }
        };
        let det = plate_live::build_detector_with(&rig, &mapping, nx, ny, detector_config(&args))?;
        let opts = LiveOptions {
            camera_addr: camera.to_string(),
            image_size: (mapping.width, mapping.height),
            point_pixels: det.shadow().point_pixels(),
            camera_timeout: seconds(args.camera_timeout_s, "--camera-timeout-s")?,
            max_temp_c: args.max_temp_c,
            rig_gone_after: match args.until_rig_gone {
                Some(s) => Some(seconds(s, "--until-rig-gone")?),
                None => None,
            },
        };
        let mode = if args.tap.is_some() { "passive" } else { "active" };
        let recorder = match &args.record {
            Some(out) => {
                let created = rfc3339_utc(SystemTime::now());
                let meta = plate_live::session_meta(&rig, &mapping, "rig", &created, mode, (nx, ny));
                Some(create_recorder(out, &meta, true, args.force)?)
            }
            None => None,
        };
        let scenario = match (&args.actuators, &args.scenario) {
            (Some(_), Some(sc)) => Some(plate_io::load_scenario(sc, &[])?),
            _ => None,
        };
        dash = match &args.dashboard {
            Some(addr) => {
                let facts = dashboard::Facts {
                    mode,
                    source: camera.to_string(),
                    params: params_name.clone(),
                    speed: None,
                    grid: (nx, ny),
                    scenario: scenario.as_ref(),
                };
                Some(dashboard::start(addr, &det, &mapping, facts)?)
            }
            None => None,
        };
        let mut pipe = Pipeline::new(det, alarms_out, recorder);
        if let Some((d, sink)) = dash.take() {
            server = Some(d);
            pipe.set_observer(Box::new(sink));
        }
        let outcome = match (&args.tap, &args.actuators, &scenario) {
            (Some(tap), None, None) => {
                eprintln!("passive shadow mode: camera {camera}, tap {tap} (no command is ever sent)");
                plate_live::run_passive(&opts, tap, &mut pipe, &mut ctl)
            }
            (None, Some(act), Some(scenario)) => {
                let transport = rig_link::actuator_client::parse_transport(act);
                eprintln!(
                    "active mode: camera {camera}, actuators {transport}, driving `{}` for {} s \
                     (STOP on exit, after {} s without frames, above {} deg C)",
                    scenario.name, scenario.run.duration_s, args.camera_timeout_s, args.max_temp_c
                );
                plate_live::run_active(&opts, transport, scenario, &mut pipe, &mut ctl)
            }
            _ => bail!(
                "give --replay RECORDING, or --camera with --tap (passive), or --camera with --actuators and --scenario (active)"
            ),
        };
        (pipe, outcome)
    };
    let status = pipe.status();
    let ft = pipe.frame_times().clone();
    // The run's own error first: closing a recording that a full disk
    // stopped fails too, and would hide why.
    let closed = pipe.finish();
    let outcome = match outcome {
        Ok(o) => o,
        Err(e) => {
            // A writer stopped by that error repeats it on close: not twice.
            let repeat = matches!(
                closed,
                Err(plate_live::LiveError::Recording(plate_io::RecordingError::Stopped { .. }))
            );
            if let (Err(c), false) = (closed, repeat) {
                eprintln!("error: {c}");
            }
            return Err(e.into());
        }
    };
    let counters = closed?;
    eprintln!(
        "{}: {} frames, {} commands, {} alarm lines, {} frames dropped, {} superseded, {} reconnects; last {status}",
        describe(&outcome),
        counters.frames,
        counters.commands,
        counters.alarms,
        counters.frames_dropped,
        counters.frames_superseded,
        counters.reconnects
    );
    eprintln!(
        "per-frame processing: p50 {:.0} us, p99 {:.0} us, max {:.1} ms over {} frames",
        ft.quantile_s(0.5) * 1e6,
        ft.quantile_s(0.99) * 1e6,
        ft.max_s() * 1e3,
        ft.count()
    );
    if let Some(p) = &args.record {
        eprintln!("session recorded in {}", p.display());
    }
    if let Some(server) = &server {
        // The hub polls its channel: let it take in the last frames (the
        // pipeline, and with it the sink, is gone) before saying so.
        if !server.wait_ended(std::time::Duration::from_secs(5)) {
            eprintln!("dashboard: the page had not caught up with the session's end after 5 s");
        }
        dashboard::linger(args.dashboard_linger_s, &stop);
    }
    if let Outcome::OverTemperature { .. } = outcome {
        bail!("{}", describe(&outcome));
    }
    Ok(())
}

/// A positive wall-time option as a Duration; too large to represent is an error.
fn seconds(x: f64, name: &str) -> anyhow::Result<Duration> {
    if !(x.is_finite() && x > 0.0) {
        bail!("{name} {x}: expected a positive number of seconds");
    }
    Duration::try_from_secs_f64(x)
        .map_err(|_| anyhow::anyhow!("{name} {x:?}: too large (at most about 1.8e19 s)"))
}

fn describe(o: &Outcome) -> String {
    match o {
        Outcome::Finished => "finished".into(),
        Outcome::DurationReached => "duration reached".into(),
        Outcome::Stopped => "stopped".into(),
        Outcome::RigGone { silent_s } => {
            format!("ended: no camera frame and no rig line for {silent_s:.1} s (the rig is gone)")
        }
        Outcome::OverTemperature { t_s, channel, temp_c } => {
            format!("over-temperature at t = {t_s:.2} s: point {channel} read {temp_c:.2} deg C; rig stopped")
        }
    }
}

/// A `created` stamp: the replayed file's when it is RFC 3339, else now.
fn created(original: &str) -> String {
    if plate_io::recording::is_rfc3339(original) {
        original.to_string()
    } else {
        rfc3339_utc(SystemTime::now())
    }
}

/// Creates the session recording; an existing file only with `force`
/// (a session cannot be recorded again: `twin run -o`, reproducible,
/// overwrites).
fn create_recorder(
    path: &Path,
    meta: &plate_io::RecordingMeta,
    receive_times: bool,
    force: bool,
) -> anyhow::Result<SessionRecorder> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    if !force {
        // create_new: refused atomically, even if the file appears meanwhile.
        match std::fs::OpenOptions::new().write(true).create_new(true).open(path) {
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => bail!(
                "--record {}: the file exists; a session recording is never overwritten: \
                 give a new name, or --force to replace it",
                path.display()
            ),
            Err(e) => return Err(e).with_context(|| format!("creating {}", path.display())),
        }
    }
    SessionRecorder::create(path, meta, receive_times).with_context(|| format!("creating {}", path.display()))
}

/// Reads `--camera-mapping`: a TOML file with the fields of a parameter
/// file's `[camera]` section, at the top level or under `[camera]`.
fn load_mapping(path: &Path) -> anyhow::Result<CameraMapping> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut table: toml::Table = toml::from_str(&text).with_context(|| format!("{}", path.display()))?;
    let value = match table.remove("camera") {
        Some(v) if table.is_empty() => v,
        Some(_) => bail!("{}: a [camera] section and other keys; give one or the other", path.display()),
        None => toml::Value::Table(table),
    };
    value.try_into().with_context(|| format!("{}: not a camera mapping", path.display()))
}

/// Warnings of the libraries (reconnects, rejected input) as one stderr line
/// each; `TWIN_LOG=debug|info|warn|error` sets the level (default warn).
fn init_logger() {
    struct Stderr;
    impl log::Log for Stderr {
        fn enabled(&self, m: &log::Metadata<'_>) -> bool {
            m.level() <= log::max_level()
        }
        fn log(&self, r: &log::Record<'_>) {
            if self.enabled(r.metadata()) {
                eprintln!("{}: {}", r.level().as_str().to_lowercase(), r.args());
            }
        }
        fn flush(&self) {}
    }
    static LOGGER: Stderr = Stderr;
    let level = match std::env::var("TWIN_LOG").as_deref() {
        Ok("debug") => log::LevelFilter::Debug,
        Ok("info") => log::LevelFilter::Info,
        Ok("error") => log::LevelFilter::Error,
        Ok("off") => log::LevelFilter::Off,
        _ => log::LevelFilter::Warn,
    };
    if log::set_logger(&LOGGER).is_ok() {
        log::set_max_level(level);
    }
}

/// The detector's tuning: the defaults with the command line's settings.
fn detector_config(args: &LiveArgs) -> plate_fdi::DetectorConfig {
    plate_fdi::DetectorConfig { max_ffc_step_k: args.max_ffc_step_k, ..Default::default() }
}
