//! `twin emulate`: a scenario served as a rig (camera stream, actuator link,
//! tap; `spec/rig-protocol.md`), paced to wall time, with an optional
//! recording of the truth. One line per event of interest goes to stderr.

use crate::cli::EmulateArgs;
use crate::progress;
use anyhow::Context;
use plate_io::recording::WriterOptions;
use plate_sim::file_recorder::FileRecorder;
use plate_sim::{NullRecorder, Recorder, Simulation};
use rig_emulator::{Emulator, EmulatorEvent, EmulatorOptions};

/// The `twin emulate` command.
pub fn emulate(args: EmulateArgs) -> anyhow::Result<()> {
    let mut s = plate_io::load_scenario(&args.scenario, &args.set)?;
    if let Some(seed) = args.seed {
        s.run.seed = seed;
    }
    let sim = Simulation::new(&s, None).with_context(|| format!("scenario `{}`", s.name))?;
    let stop = progress::install_ctrlc()?;
    let mut rec = match &args.record {
        Some(path) => {
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            }
            // Faults can arrive over the link: /labels is written at the end.
            Some(FileRecorder::create(path, &sim, &WriterOptions::default(), stop.clone(), false)?)
        }
        None => None,
    };
    let opts = EmulatorOptions {
        camera_listen: args.camera_listen.clone(),
        actuator_listen: args.actuator_listen.clone(),
        tap_listen: args.tap_listen.clone(),
        speed: args.speed,
        internal_control: args.internal_control,
        watchdog_ms: args.watchdog_ms,
        ..EmulatorOptions::default()
    };
    let mut emu = Emulator::new(sim, opts)?;
    eprintln!(
        "emulating `{}` for {} s at {}x real time{}",
        s.name,
        s.run.duration_s,
        args.speed,
        if args.internal_control { ", under the scenario's own control" } else { "" }
    );
    eprintln!("  camera stream  {}", emu.camera_addr());
    eprintln!("  actuator link  {}", emu.actuator_addr());
    eprintln!("  tap            {}", emu.tap_addr());
    let page = match &args.dashboard {
        Some(addr) => {
            let sim = emu.simulation();
            Some(crate::emulate_view::start(
                addr,
                &s,
                &args.scenario,
                sim,
                args.speed,
                args.internal_control,
            )?)
        }
        None => None,
    };
    // Faults injected over the link reach the page through this channel.
    let (injected_tx, injected_rx) = std::sync::mpsc::channel();
    let mut print = |e: &EmulatorEvent| {
        if let EmulatorEvent::FaultInjected { fault } = e {
            let _ = injected_tx.send(*fault);
        }
        eprintln!("{e}");
    };
    let mut null = NullRecorder;
    let inner: &mut dyn Recorder = match rec.as_mut() {
        Some(r) => r,
        None => &mut null,
    };
    let (result, server) = match page {
        Some((server, sink)) => {
            let mut view = crate::emulate_view::EmulatorView::new(inner, sink, &s, injected_rx);
            (emu.run(&mut view, &stop, &mut print), Some(server))
        }
        None => (emu.run(inner, &stop, &mut print), None),
    };
    let closed = rec.map(|r| r.finish_with_labels(&emu.labels())).transpose();
    let summary = result?;
    closed?;
    eprintln!(
        "done: {:.1} s simulated, {} frames sent ({} too late to send), {} watchdog(s), {} fault(s) injected{}{}",
        summary.simulated_s,
        summary.frames,
        summary.frames_late,
        summary.watchdogs,
        summary.faults_injected,
        if summary.slips > 0 { format!(", fell behind {} time(s)", summary.slips) } else { String::new() },
        match &args.record {
            Some(p) => format!(" -> {}", p.display()),
            None => String::new(),
        }
    );
    if let Some(server) = server {
        if !server.wait_ended(std::time::Duration::from_secs(5)) {
            eprintln!("dashboard: the page had not caught up with the emulation's end after 5 s");
        }
        crate::dashboard::linger(args.dashboard_linger_s, &stop);
    }
    Ok(())
}
