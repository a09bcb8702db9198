//! Alarms as the runner emits them: one JSON object per line,
//! `{"t": s, "event": "raise"|"clear", "kind": K, "channel": C, "score": x, "message": "..."}`.

use plate_model::FaultKind;
use serde::{Deserialize, Serialize};

/// Whether an alarm starts or ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AlarmEvent {
    /// A fault is declared.
    Raise,
    /// A declared fault has gone away.
    Clear,
}

/// One alarm line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Alarm {
    /// Time on the recording's clock (first frame at 0), s.
    pub t: f64,
    /// Raise or clear.
    pub event: AlarmEvent,
    /// One of the label kinds of spec/recording.md.
    pub kind: FaultKind,
    /// Peltier index 0..15, or -1 for the whole rig / the camera.
    pub channel: i32,
    /// The detector's statistic at the decision (dimensionless; larger is surer).
    pub score: f64,
    /// For a human reader.
    pub message: String,
}

impl Alarm {
    /// The alarm as one JSON line (no trailing newline).
    pub fn to_json_line(&self) -> String {
        // Serializing this struct cannot fail: no maps with non-string keys.
        // Non-finite scores are written as null by serde_json.
        serde_json::to_string(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }
}

/// Reads alarms from JSON lines; blank lines are skipped. Errors name the
/// line number and what was wrong.
pub fn parse_alarm_lines(text: &str) -> Result<Vec<Alarm>, AlarmParseError> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let a: Alarm = serde_json::from_str(line)
            .map_err(|e| AlarmParseError { line: i + 1, message: e.to_string() })?;
        out.push(a);
    }
    Ok(out)
}

/// A line of an alarm file that is not an alarm.
#[derive(Debug, thiserror::Error)]
#[error(
    "line {line}: {message} (expected {{\"t\": s, \"event\": \"raise\"|\"clear\", \"kind\": K, \"channel\": C, \"score\": x, \"message\": \"...\"}})"
)]
pub struct AlarmParseError {
    /// 1-based line number.
    pub line: usize,
    /// What serde found.
    pub message: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_line_has_the_spec_keys_and_round_trips() {
        let a = Alarm {
            t: 12.5,
            event: AlarmEvent::Raise,
            kind: FaultKind::PeltierDegraded,
            channel: 5,
            score: 31.0,
            message: "gain 0.52 of nominal".into(),
        };
        let line = a.to_json_line();
        assert!(line.contains("\"event\":\"raise\""), "{line}");
        assert!(line.contains("\"kind\":\"peltier_degraded\""), "{line}");
        assert_eq!(
            parse_alarm_lines(&format!("{line}\n\n{line}\n")).expect("two valid lines"),
            vec![a.clone(), a]
        );
    }

    #[test]
    fn a_bad_line_is_named() {
        let e = parse_alarm_lines("\n{\"t\": 1}\n").expect_err("line 2 lacks keys");
        assert_eq!(e.line, 2);
    }
}
