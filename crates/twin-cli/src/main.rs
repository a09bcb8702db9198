//! `twin`: the plate twin's one binary. Argument parsing (clap), progress
//! bars (indicatif) and error reporting (anyhow) live here and nowhere else.

#[macro_use]
mod stdout;

mod calibrate;
mod cli;
mod control;
mod dashboard;
mod emulate;
mod emulate_view;
mod identify;
mod info;
mod live;
mod plot;
mod progress;
mod run;
mod score;
mod sweep;
mod tune;

use clap::Parser;
use cli::{Cli, Command};

fn main() -> std::process::ExitCode {
    ignore_file_size_signal();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(a) => run::run(a),
        Command::Sweep(a) => sweep::sweep(a),
        Command::Calibrate(a) => calibrate::calibrate(a),
        Command::Identify(a) => identify::identify(a),
        Command::Tune(a) => tune::tune(a),
        Command::Emulate(a) => emulate::emulate(a),
        Command::Score(a) => score::run(a),
        Command::Live(a) => live::live(a),
        Command::Control(a) => control::control(a),
        Command::Info(a) => info::describe(&a.recording).map(|s| out!("{s}")),
        Command::Plot(a) => {
            let out = a.output.unwrap_or_else(|| {
                let stem =
                    a.recording.file_stem().map_or("recording".into(), |s| s.to_string_lossy().into_owned());
                a.recording.with_file_name(format!("{stem}-plots"))
            });
            let mut opts = plot::PlotOptions::new(out);
            opts.times_s = a.times;
            plot::plot_recording(&a.recording, &opts).map(|files| {
                for f in files {
                    outln!("{}", f.display());
                }
            })
        }
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// A write past the file-size limit (`ulimit -f`) then fails with EFBIG,
/// which the recording writer handles (the file closed with every row so
/// far, an error naming it), instead of SIGXFSZ killing the process
/// mid-write. Python does the same at start-up.
#[allow(unsafe_code)] // the workspace's one: nix has no safe way to set SIG_IGN
fn ignore_file_size_signal() {
    use nix::sys::signal::{SigHandler, Signal, signal};
    // SAFETY: SIG_IGN installs no handler code; nothing else sets SIGXFSZ.
    if let Err(e) = unsafe { signal(Signal::SIGXFSZ, SigHandler::SigIgn) } {
        log::debug!("SIGXFSZ not ignored: {e}");
    }
}

/// The error and its causes, "a: b: c", leaving out a cause whose text the
/// message already holds (the library errors name their source in their
/// own message, as one sentence, and also return it as `source()`).
pub(crate) fn error_chain(e: &anyhow::Error) -> String {
    let mut msg = String::new();
    for cause in e.chain() {
        let c = cause.to_string();
        if !msg.contains(&c) {
            if !msg.is_empty() {
                msg.push_str(": ");
            }
            msg.push_str(&c);
        }
    }
    msg
}

#[cfg(test)]
mod tests {
    use super::error_chain;

    #[test]
    fn a_cause_already_in_the_message_is_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        let e = anyhow::Error::new(io).context("cannot read `x.h5`: No such file").context("while plotting");
        assert_eq!(error_chain(&e), "while plotting: cannot read `x.h5`: No such file");
        let e = anyhow::anyhow!("inner").context("outer");
        assert_eq!(error_chain(&e), "outer: inner");
    }
}
