//! `twin score ALARMS RECORDING`: alarms (JSON lines) against the
//! recording's `/labels`, by the rules of `plate_fdi::score`.

use anyhow::{Context, bail};
use plate_fdi::{FaultScore, ScoreReport, parse_alarm_lines, score, scoring_duration_s};
use plate_io::RecordingReader;
use std::fmt::Write as _;
use std::io::Read;

use crate::cli::ScoreArgs;

/// Runs `twin score`: prints the table and the summary, writes the JSON report with `--json`.
pub fn run(a: ScoreArgs) -> anyhow::Result<()> {
    if !(a.grace_s.is_finite() && a.grace_s >= 0.0) {
        bail!("--grace-s {}: allowed: a finite number of seconds >= 0", a.grace_s);
    }
    let (name, text) = if a.alarms.as_os_str() == "-" {
        let mut s = String::new();
        std::io::stdin().read_to_string(&mut s).context("reading alarms from stdin")?;
        ("stdin".to_owned(), s)
    } else {
        let s = std::fs::read_to_string(&a.alarms)
            .with_context(|| format!("cannot read the alarms file `{}`", a.alarms.display()))?;
        (format!("`{}`", a.alarms.display()), s)
    };
    let mut alarms = parse_alarm_lines(&text).with_context(|| format!("alarms from {name}"))?;

    let rec = RecordingReader::open(&a.recording)?;
    if let Some(session) = &a.session {
        let shift_s = session_shift_s(&RecordingReader::open(session)?, &rec)
            .with_context(|| format!("aligning {} with {}", session.display(), a.recording.display()))?;
        outln!("alarms moved by {shift_s:+.3} s onto the clock of {}", a.recording.display());
        alarms.iter_mut().for_each(|x| x.t += shift_s);
    }
    let Some(labels) = rec.labels() else {
        bail!("{} has no /labels: nothing to score against", a.recording.display());
    };
    let (duration_s, from) = scoring_duration_s(rec.frame_times(), labels);
    let report = score(&alarms, labels, duration_s, a.grace_s);
    out!("{}", render(&report, &from));
    if let Some(path) = &a.json {
        let json = serde_json::to_string_pretty(&report).context("serializing the report")?;
        std::fs::write(path, json + "\n")
            .with_context(|| format!("cannot write the JSON report `{}`", path.display()))?;
    }
    Ok(())
}

/// The time to add to a live session's clock to land on the truth's: the
/// truth time of the session's first frame, found by its `frame_id`, minus
/// the session time of that frame.
fn session_shift_s(session: &RecordingReader, truth: &RecordingReader) -> anyhow::Result<f64> {
    let (Some(&id), Some(&t_session)) = (session.frame_ids().first(), session.frame_times().first()) else {
        bail!("the session has no frames");
    };
    let Some(k) = truth.frame_ids().iter().position(|&i| i == id) else {
        bail!(
            "frame_id {id} (the session's first frame) is not in the truth recording: not the same camera?"
        );
    };
    Ok(truth.frame_times()[k] - t_session)
}

/// What a fault was isolated as: the matched raise, marked right or wrong.
fn isolated_as(r: &FaultScore) -> String {
    match (r.matched_kind, r.matched_channel) {
        (Some(k), Some(c)) if r.isolated => format!("{k} ch {c}"),
        (Some(k), Some(c)) => format!("only detected (raised {k} ch {c})"),
        _ => "-".into(),
    }
}

fn opt_s(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{x:.1} s"))
}

/// The table (one row per fault) and the summary lines.
fn render(r: &ScoreReport, duration_from: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<20} {:>3} {:>10} {:>8} {:>9}  isolated as",
        "fault", "ch", "t_start_s", "detected", "delay_s"
    );
    for f in &r.faults {
        let delay = f.delay_s.map_or("-".into(), |d| format!("{d:.1}"));
        let _ = writeln!(
            s,
            "{:<20} {:>3} {:>10.1} {:>8} {:>9}  {}",
            f.kind.as_str(),
            f.channel,
            f.t_start,
            if f.detected { "yes" } else { "no" },
            delay,
            isolated_as(f)
        );
    }
    let m = &r.summary;
    let pct = |n: usize| if m.faults > 0 { 100.0 * n as f64 / m.faults as f64 } else { 0.0 };
    let _ = writeln!(
        s,
        "faults: {}, detected {} ({:.0} %), isolated {} ({:.0} %), grace {} s",
        m.faults,
        m.detected,
        pct(m.detected),
        m.isolated,
        pct(m.isolated),
        r.grace_s
    );
    let _ = writeln!(s, "delay: median {}, max {}", opt_s(m.median_delay_s), opt_s(m.max_delay_s));
    let times: Vec<String> = m.false_alarm_times.iter().map(|t| format!("{t:.1}")).collect();
    let _ = writeln!(
        s,
        "false alarms: {} in {:.3} h ({} per hour){}{}",
        m.false_alarms,
        m.duration_h,
        m.false_alarms_per_hour.map_or("-".into(), |x| format!("{x:.2}")),
        if times.is_empty() { String::new() } else { format!(" at {} s", times.join(", ")) },
        if m.false_alarms_during_ffc > 0 {
            format!(", {} during an FFC", m.false_alarms_during_ffc)
        } else {
            String::new()
        }
    );
    let _ = writeln!(s, "duration: {:.1} s, {duration_from}", r.duration_s);
    s
}
