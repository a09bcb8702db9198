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

/// Set while a run drives actuators: a second signal must not exit before
/// the runner's STOP (the runner bounds its own exit, see `plate_live`).
static HOLD_EXIT: AtomicBool = AtomicBool::new(false);

/// From now on a second Ctrl-C (or TERM, HUP) does not exit at once: the
/// run is stopping a rig and its STOP must go out first.
pub fn hold_exit_for_stop() {
    HOLD_EXIT.store(true, Ordering::SeqCst);
}

/// The flag Ctrl-C, SIGTERM and SIGHUP raise (ctrlc's `termination`
/// feature: a service manager stopping the twin, an SSH session dropping),
/// and a panic in any thread raises too; runs stop at their next frame and
/// close their recordings. A second signal exits at once, unless
/// [`hold_exit_for_stop`] was called.
pub fn install_ctrlc() -> anyhow::Result<Arc<AtomicBool>> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    if let Some(f) = FLAG.get() {
        return Ok(f.clone());
    }
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    ctrlc::set_handler(move || on_signal(&f))?;
    raise_on_panic(flag.clone());
    let _ = FLAG.set(flag.clone());
    Ok(flag)
}

fn on_signal(flag: &AtomicBool) {
    if !flag.swap(true, Ordering::SeqCst) {
        eprintln!("\ninterrupted: closing recordings (again to quit at once)");
    } else if HOLD_EXIT.load(Ordering::SeqCst) {
        eprintln!("\nalready stopping: the rig's STOP goes out first (bounded wait), then the twin exits");
    } else {
        std::process::exit(130);
    }
}

/// A panic in any thread (a client's, the pipeline's) raises `flag`, so
/// that the main loop ends through its STOP; the default report is kept.
fn raise_on_panic(flag: Arc<AtomicBool>) {
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        flag.store(true, Ordering::SeqCst);
        previous(info);
    }));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_in_another_thread_raises_the_stop_flag() {
        let flag = Arc::new(AtomicBool::new(false));
        raise_on_panic(flag.clone());
        let joined = std::thread::spawn(|| panic!("test panic in a worker")).join();
        assert!(joined.is_err());
        assert!(flag.load(Ordering::SeqCst), "the panic did not raise the flag");
    }

    #[test]
    fn a_second_signal_while_stopping_a_rig_does_not_exit() {
        // Without the hold this would exit the test process with 130.
        hold_exit_for_stop();
        let flag = AtomicBool::new(false);
        on_signal(&flag);
        on_signal(&flag);
        assert!(flag.load(Ordering::SeqCst));
    }
}
