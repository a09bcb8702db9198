//! Every progress bar of the command line, made in one place, and the
//! Ctrl-C flag the runs watch.

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

/// A set of bars, hidden when stdout is not a terminal or with `--quiet`.
pub fn multi(quiet: bool) -> MultiProgress {
    let m = MultiProgress::new();
    if quiet || !std::io::stdout().is_terminal() {
        m.set_draw_target(ProgressDrawTarget::hidden());
    }
    m
}

/// One run's bar: simulated seconds out of the duration, and the speed.
pub fn run_bar(multi: &MultiProgress, name: &str, duration_s: f64) -> Option<ProgressBar> {
    if multi.is_hidden() {
        return None;
    }
    let bar = multi.add(ProgressBar::new(duration_s.ceil() as u64));
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix:>16} [{bar:30}] {pos}/{len} s simulated, {per_sec} sim-s/s, eta {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_prefix(name.to_owned());
    Some(bar)
}

/// A bar counting finished runs of a sweep.
pub fn count_bar(multi: &MultiProgress, n: usize) -> Option<ProgressBar> {
    if multi.is_hidden() {
        return None;
    }
    let bar = multi.add(ProgressBar::new(n as u64));
    bar.set_style(
        ProgressStyle::with_template("runs [{bar:30}] {pos}/{len}, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    Some(bar)
}

/// The flag Ctrl-C raises; runs stop at their next frame and close their
/// recordings. A second Ctrl-C exits at once.
pub fn install_ctrlc() -> anyhow::Result<Arc<AtomicBool>> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    if let Some(f) = FLAG.get() {
        return Ok(f.clone());
    }
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    ctrlc::set_handler(move || {
        if f.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!("\ninterrupted: closing recordings (Ctrl-C again to quit at once)");
    })?;
    let _ = FLAG.set(flag.clone());
    Ok(flag)
}
