//! The results: one table row per comparison, notes per case, rendered as
//! markdown.

use crate::timing::fmt_s;
use std::fmt::Write;

/// One comparison: the twin's time against a peer's (or against real
/// time, or against another twin configuration).
pub struct Row {
    /// Case label, e.g. `1 plate16 80x80 CN`.
    pub case: String,
    /// What the twin ran.
    pub twin: String,
    /// The twin's time, s.
    pub twin_s: f64,
    /// What it is compared with.
    pub peer: String,
    /// The peer's time, s (the simulated time for real-time factors).
    pub peer_s: f64,
    /// Accuracy achieved (both sides where there are two).
    pub accuracy: String,
    /// The target, in words.
    pub target: String,
    /// Whether the target was met (None: informational row).
    pub met: Option<bool>,
}

/// A case: its rows and what else was measured.
pub struct Section {
    /// Case number and title.
    pub title: String,
    /// Table rows.
    pub rows: Vec<Row>,
    /// Details: setup times, screened candidates, commands.
    pub notes: Vec<String>,
}

/// Everything the report header says about the run.
pub struct Header {
    /// `nproc`.
    pub nproc: usize,
    /// CPU model.
    pub cpu: String,
    /// Date (UTC).
    pub date: String,
    /// The command line.
    pub command: String,
    /// Git revision of the tree measured.
    pub revision: String,
    /// Load average before and after the run.
    pub load: (String, String),
    /// Repetitions (in-process, subprocess).
    pub reps: (usize, usize),
    /// Wall time of the whole benchmark, s.
    pub total_s: f64,
}

/// Peer time over twin time, as `12.3x`.
pub fn ratio(peer_s: f64, twin_s: f64) -> String {
    let r = peer_s / twin_s;
    if !r.is_finite() {
        "-".into()
    } else if r >= 100.0 {
        format!("{r:.0}x")
    } else {
        format!("{r:.2}x")
    }
}

/// Renders the whole report as markdown.
pub fn render(h: &Header, sections: &[Section]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# plate twin benchmark results\n");
    let _ = writeln!(
        s,
        "Written by `plate-benches` (benches/README.md). Timings are wall-clock \
         (`std::time::Instant`), best of {} repetitions for the in-process loops and {} for \
         subprocesses (peers, `twin`) and case 4's full-FV loop, time loop only unless a row says \
         otherwise; setup is in the notes. \
         Ratio = peer time / twin time. Timings never gate CI.\n",
        h.reps.0, h.reps.1
    );
    let _ = writeln!(s, "- machine: {} cores (`nproc`), {}", h.nproc, h.cpu);
    let _ = writeln!(s, "- date: {}", h.date);
    let _ = writeln!(s, "- command: `{}`", h.command);
    let _ = writeln!(s, "- tree: {}", h.revision);
    let _ = writeln!(s, "- load average (1/5/15 min): before {}, after {}", h.load.0, h.load.1);
    let _ = writeln!(s, "- whole benchmark: {}\n", fmt_s(h.total_s));
    let _ = writeln!(s, "| case | twin | twin time | peer | peer time | ratio | accuracy | target | met |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    for row in sections.iter().flat_map(|sec| &sec.rows) {
        let met = match row.met {
            Some(true) => "yes",
            Some(false) => "**no**",
            None => "(info)",
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            row.case,
            row.twin,
            fmt_s(row.twin_s),
            row.peer,
            fmt_s(row.peer_s),
            ratio(row.peer_s, row.twin_s),
            row.accuracy,
            row.target,
            met
        );
    }
    for sec in sections {
        let _ = writeln!(s, "\n## {}\n", sec.title);
        for n in &sec.notes {
            let _ = writeln!(s, "- {n}");
        }
    }
    s
}
