//! `twin`: the plate twin's one binary. Argument parsing (clap), progress
//! bars (indicatif) and error reporting (anyhow) live here and nowhere else.

mod calibrate;
mod cli;
mod emulate;
mod identify;
mod info;
mod live;
mod plot;
mod progress;
mod recorder;
mod run;
mod score;
mod sweep;
mod tune;

use clap::Parser;
use cli::{Cli, Command};

fn main() -> std::process::ExitCode {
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
        Command::Info(a) => info::describe(&a.recording).map(|s| print!("{s}")),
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
                    println!("{}", f.display());
                }
            })
        }
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
