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
        let clock = SessionClock::new(&RecordingReader::open(session)?, &rec)
            .with_context(|| format!("aligning {} with {}", session.display(), a.recording.display()))?;
        let shifts: Vec<f64> = alarms.iter().map(|x| clock.shift_s(x.t)).collect();
        for (x, d) in alarms.iter_mut().zip(&shifts) {
            x.t += d;
        }
        let (lo, hi) =
            shifts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &d| (l.min(d), h.max(d)));
        if shifts.is_empty() {
            outln!("no alarms to move onto the clock of {}", a.recording.display());
        } else if hi - lo < 0.01 {
            outln!("alarms moved by {lo:+.3} s onto the clock of {}", a.recording.display());
        } else {
            outln!(
                "alarms moved by {lo:+.3} .. {hi:+.3} s onto the clock of {} (the session's clock was re-based {} times)",
                a.recording.display(),
                clock.rebases()
            );
        }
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

/// A live session's clock against the truth's. The session's clock starts
/// at its first frame and is re-based when the camera's clock jumps or the
/// link is cut (plate-live camera.rs), so one shift does not hold for a
/// long session: each time is moved by the shift of the session's last
/// frame at or before it, that frame found in the truth by its `frame_id`.
struct SessionClock {
    /// (session time, truth - session), for the session's frames found in
    /// the truth, in session order.
    shifts: Vec<(f64, f64)>,
}

impl SessionClock {
    fn new(session: &RecordingReader, truth: &RecordingReader) -> anyhow::Result<Self> {
        let truth_t: std::collections::HashMap<u32, f64> =
            truth.frame_ids().iter().copied().zip(truth.frame_times().iter().copied()).collect();
        let (ids, times) = (session.frame_ids(), session.frame_times());
        let Some(&first) = ids.first() else {
            bail!("the session has no frames");
        };
        let shifts: Vec<(f64, f64)> =
            ids.iter().zip(times).filter_map(|(id, &t)| truth_t.get(id).map(|&tt| (t, tt - t))).collect();
        if shifts.is_empty() {
            bail!(
                "none of the session's {} frame_ids (the first {first}) is in the truth recording: not the same camera?",
                ids.len()
            );
        }
        Ok(Self { shifts })
    }

    /// The shift for session time `t_s`: that of the last frame at or before it (the first frame's before it).
    fn shift_s(&self, t_s: f64) -> f64 {
        let k = self.shifts.partition_point(|&(t, _)| t <= t_s);
        self.shifts[k.saturating_sub(1)].1
    }

    /// How many times the shift changes along the session by more than a
    /// tenth of a frame period (more than a capture time's jitter).
    fn rebases(&self) -> usize {
        self.shifts.windows(2).filter(|w| (w[1].1 - w[0].1).abs() > 0.01).count()
    }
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
    let times: Vec<String> = m
        .false_alarm_times
        .iter()
        .zip(&m.false_alarm_kinds)
        .map(|(t, (k, c))| format!("{t:.1} s ({k} ch {c})"))
        .collect();
    let _ = writeln!(
        s,
        "false alarms: {} in {:.3} h ({} per hour){}{}",
        m.false_alarms,
        m.duration_h,
        m.false_alarms_per_hour.map_or("-".into(), |x| format!("{x:.2}")),
        if times.is_empty() { String::new() } else { format!(" at {}", times.join(", ")) },
        if m.false_alarms_during_ffc > 0 {
            format!(", {} during an FFC", m.false_alarms_during_ffc)
        } else {
            String::new()
        }
    );
    let _ = writeln!(s, "duration: {:.1} s, {duration_from}", r.duration_s);
    s
}
