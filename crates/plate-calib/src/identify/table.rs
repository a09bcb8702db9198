//! The identified models as Markdown tables in the layout of the PHELP
//! paper's Table 2.

use std::fmt::Write as _;

use super::{ChannelModel, IdentifyReport};
use crate::fit::ModelKind;

/// Formats a report as Markdown tables in the layout of the PHELP paper's
/// Table 2: the diagonal pairs as one column per channel (numbered from 1)
/// with rows K, T, alpha, (L,) FIT %; off-diagonal pairs, if any, as one row
/// per pair `G_ji` (output j, input i). A fit that did not converge is
/// marked `*`, one on a bound of `T` or `alpha` `!`.
pub fn format_table(report: &IdentifyReport) -> String {
    let mut s = String::new();
    let delay = report.model != ModelKind::Fo;
    let diag: Vec<&ChannelModel> = report.channels.iter().filter(|c| c.input == c.output).collect();
    let star = |c: &ChannelModel| match (c.converged, c.at_bound) {
        (true, false) => "",
        (false, false) => "*",
        (true, true) => "!",
        (false, true) => "*!",
    };
    if !diag.is_empty() {
        let _ = write!(s, "| i |");
        for c in &diag {
            let _ = write!(s, " {}{} |", c.input + 1, star(c));
        }
        let _ = write!(s, "\n|---|");
        for _ in &diag {
            let _ = write!(s, "---|");
        }
        s.push('\n');
        let mut row = |name: &str, f: &dyn Fn(&ChannelModel) -> String| {
            let _ = write!(s, "| {name} |");
            for c in &diag {
                let _ = write!(s, " {} |", f(c));
            }
            s.push('\n');
        };
        row("K", &|c| format!("{:.2}", c.model.k));
        row("T", &|c| format!("{:.2}", c.model.t));
        row("alpha", &|c| format!("{:.2}", c.model.alpha));
        if delay {
            row("L", &|c| format!("{:.2}", c.model.l));
        }
        row("FIT %", &|c| format!("{:.2}", c.fit_percent));
    }
    let off: Vec<&ChannelModel> = report.channels.iter().filter(|c| c.input != c.output).collect();
    if !off.is_empty() {
        if !s.is_empty() {
            s.push('\n');
        }
        s.push_str(if delay {
            "| G (out, in) | K | T | alpha | L | FIT % |\n|---|---|---|---|---|---|\n"
        } else {
            "| G (out, in) | K | T | alpha | FIT % |\n|---|---|---|---|---|\n"
        });
        for c in off {
            let _ = write!(
                s,
                "| G_{},{}{} | {:.3} | {:.2} | {:.2} |",
                c.output + 1,
                c.input + 1,
                star(c),
                c.model.k,
                c.model.t,
                c.model.alpha
            );
            if delay {
                let _ = write!(s, " {:.2} |", c.model.l);
            }
            let _ = writeln!(s, " {:.2} |", c.fit_percent);
        }
    }
    let _ = write!(s, "\nK in deg C per {}", report.input_unit);
    if report.channels.iter().any(|c| !c.converged) {
        s.push_str("; * the fit did not converge");
    }
    if report.channels.iter().any(|c| c.at_bound) {
        s.push_str("; ! T or alpha at a bound: not determined by the data");
    }
    s.push('\n');
    s
}
