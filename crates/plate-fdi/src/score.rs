//! Scoring alarms against ground-truth labels (a recording's `/labels`).
//!
//! The rules:
//!
//! - **Faults** are all labels except `camera_ffc`: a flat-field correction
//!   is benign, never a fault (spec/recording.md).
//! - A fault's **window** is `[t_start, t_end + grace]`, both ends
//!   inclusive; `t_end` may be +inf and then so is the window's end. The
//!   grace period lets a detector confirm a short fault after it is over.
//! - A fault is **detected** if any raise (of any kind or channel) falls in
//!   its window; its **delay** is the first such raise's time minus
//!   `t_start`.
//! - A fault is **isolated** if some raise in its window has its kind and
//!   its channel: a Peltier fault must be named with its module, a fault
//!   labelled on channel -1 (the whole rig, the camera, a spread
//!   disturbance) must be raised on channel -1, a disturbance labelled on a
//!   patch must be raised on that patch. A detected fault that is not
//!   isolated is "only detected".
//! - A **false alarm** is a raise outside every fault's window. A raise
//!   during a `camera_ffc` label (its window extended by the same grace) is
//!   no excuse: it is a false alarm unless it also falls in a real fault's
//!   window. Such raises are also counted apart
//!   ([`ScoreSummary::false_alarms_during_ffc`]) because they point at one
//!   specific weakness of a detector.
//! - **Clears** are informative only: [`FaultScore::cleared_at`] is the
//!   first clear of the fault's kind and channel at or after `t_end`.
//!
//! Choices where the issue was silent: a raise inside two overlapping
//! fault windows counts for both; `matched_kind`/`matched_channel` are the
//! first isolating raise if there is one, else the first raise in the
//! window (what the detector took the fault for); the median of an even
//! number of delays is the mean of the two middle ones;
//! `isolated_fraction` is isolated / faults (not / detected); a negative or
//! NaN grace is taken as 0.

use plate_model::{Fault, FaultKind};
use serde::Serialize;

use crate::alarm::{Alarm, AlarmEvent};

/// How one labelled fault was handled by the alarms.
///
/// Serialized as JSON, non-finite numbers (an infinite `t_end`, a NaN
/// `magnitude`) become `null`, as serde_json writes them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultScore {
    /// The label's kind.
    pub kind: FaultKind,
    /// The label's channel: Peltier 0..15, or -1.
    pub channel: i32,
    /// Start of the fault, s.
    pub t_start: f64,
    /// End of the fault, s (may be +inf).
    pub t_end: f64,
    /// The label's magnitude (kind-specific; NaN if none).
    pub magnitude: f64,
    /// Some raise fell in `[t_start, t_end + grace]`.
    pub detected: bool,
    /// First raise in the window minus `t_start`, s; `None` if not detected.
    pub delay_s: Option<f64>,
    /// Some raise in the window had this fault's kind and channel.
    pub isolated: bool,
    /// Kind of the first isolating raise, else of the first raise in the window.
    pub matched_kind: Option<FaultKind>,
    /// Channel of the same raise as `matched_kind`.
    pub matched_channel: Option<i32>,
    /// Time of the first clear of this kind and channel at or after `t_end`, s
    /// (`None` if there is none or `t_end` is infinite). Informative only.
    pub cleared_at: Option<f64>,
}

/// The totals of a [`ScoreReport`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScoreSummary {
    /// Labels that are faults (all but `camera_ffc`).
    pub faults: usize,
    /// Faults detected.
    pub detected: usize,
    /// Faults isolated (kind and channel right).
    pub isolated: usize,
    /// `isolated / faults`; `None` when there are no faults.
    pub isolated_fraction: Option<f64>,
    /// Median detection delay over the detected faults, s.
    pub median_delay_s: Option<f64>,
    /// Largest detection delay over the detected faults, s.
    pub max_delay_s: Option<f64>,
    /// Raises outside every fault's window.
    pub false_alarms: usize,
    /// Their times, s, ascending.
    pub false_alarm_times: Vec<f64>,
    /// Their kinds and channels, in the same order.
    pub false_alarm_kinds: Vec<(FaultKind, i32)>,
    /// How many of the false alarms fell in a `camera_ffc` window (extended by the grace).
    pub false_alarms_during_ffc: usize,
    /// `false_alarms / duration_h`; `None` when the duration is not positive.
    pub false_alarms_per_hour: Option<f64>,
    /// Duration the rate is taken over, h.
    pub duration_h: f64,
}

/// The result of [`score`]: one row per fault, in label order, and the totals.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScoreReport {
    /// The grace period used, s.
    pub grace_s: f64,
    /// The duration given, s.
    pub duration_s: f64,
    /// One row per fault label.
    pub faults: Vec<FaultScore>,
    /// The totals.
    pub summary: ScoreSummary,
}

/// True if `t_s` lies in `label`'s window `[t_start, t_end + grace]`.
fn in_window(label: &Fault, grace_s: f64, t_s: f64) -> bool {
    t_s >= label.t_start_s && t_s <= label.t_end_s + grace_s
}

/// Scores `alarms` against `labels` over a recording of `duration_s`
/// seconds, with a grace period of `grace_s` seconds after each fault's
/// end. The rules are in the [module docs](self). Alarms need not be
/// sorted.
pub fn score(alarms: &[Alarm], labels: &[Fault], duration_s: f64, grace_s: f64) -> ScoreReport {
    // f64::max returns the other operand for NaN: NaN and negatives become 0.
    let grace_s = grace_s.max(0.0);
    let mut raises: Vec<&Alarm> = alarms.iter().filter(|a| a.event == AlarmEvent::Raise).collect();
    raises.sort_by(|a, b| a.t.total_cmp(&b.t));
    let mut clears: Vec<&Alarm> = alarms.iter().filter(|a| a.event == AlarmEvent::Clear).collect();
    clears.sort_by(|a, b| a.t.total_cmp(&b.t));

    let faults: Vec<&Fault> = labels.iter().filter(|f| f.kind != FaultKind::CameraFfc).collect();
    let ffcs: Vec<&Fault> = labels.iter().filter(|f| f.kind == FaultKind::CameraFfc).collect();

    let rows: Vec<FaultScore> = faults
        .iter()
        .map(|f| {
            let same = |a: &Alarm| a.kind == f.kind && a.channel == f.channel;
            let first = raises.iter().find(|a| in_window(f, grace_s, a.t));
            let isolating = raises.iter().find(|a| in_window(f, grace_s, a.t) && same(a));
            let matched = isolating.or(first);
            let cleared_at = if f.t_end_s.is_finite() {
                clears.iter().find(|a| a.t >= f.t_end_s && same(a)).map(|a| a.t)
            } else {
                None
            };
            FaultScore {
                kind: f.kind,
                channel: f.channel,
                t_start: f.t_start_s,
                t_end: f.t_end_s,
                magnitude: f.magnitude,
                detected: first.is_some(),
                delay_s: first.map(|a| a.t - f.t_start_s),
                isolated: isolating.is_some(),
                matched_kind: matched.map(|a| a.kind),
                matched_channel: matched.map(|a| a.channel),
                cleared_at,
            }
        })
        .collect();

    let false_raises: Vec<&Alarm> =
        raises.iter().copied().filter(|a| !faults.iter().any(|f| in_window(f, grace_s, a.t))).collect();
    let false_alarms_during_ffc =
        false_raises.iter().filter(|a| ffcs.iter().any(|f| in_window(f, grace_s, a.t))).count();

    let mut delays: Vec<f64> = rows.iter().filter_map(|r| r.delay_s).collect();
    delays.sort_by(f64::total_cmp);
    let n_faults = rows.len();
    let isolated = rows.iter().filter(|r| r.isolated).count();
    let duration_h = duration_s / 3600.0;
    let summary = ScoreSummary {
        faults: n_faults,
        detected: rows.iter().filter(|r| r.detected).count(),
        isolated,
        isolated_fraction: (n_faults > 0).then(|| isolated as f64 / n_faults as f64),
        median_delay_s: median_of_sorted(&delays),
        max_delay_s: delays.last().copied(),
        false_alarms: false_raises.len(),
        false_alarm_times: false_raises.iter().map(|a| a.t).collect(),
        false_alarm_kinds: false_raises.iter().map(|a| (a.kind, a.channel)).collect(),
        false_alarms_during_ffc,
        false_alarms_per_hour: (duration_h > 0.0 && duration_h.is_finite())
            .then(|| false_raises.len() as f64 / duration_h),
        duration_h,
    };
    ScoreReport { grace_s, duration_s, faults: rows, summary }
}

/// Median of an ascending slice; the mean of the two middle values for an even length.
fn median_of_sorted(v: &[f64]) -> Option<f64> {
    let n = v.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(v[n / 2]),
        _ => Some(0.5 * (v[n / 2 - 1] + v[n / 2])),
    }
}

/// The duration false alarms are counted over, s, and where it came from:
/// a recording's frames' span, else (no frames) the latest finite label time.
pub fn scoring_duration_s(frame_times: &[f64], labels: &[Fault]) -> (f64, String) {
    if let (Some(t0), Some(t1)) = (frame_times.first(), frame_times.last()) {
        return (t1 - t0, "from the first to the last frame".into());
    }
    let end = labels
        .iter()
        .map(|f| if f.t_end_s.is_finite() { f.t_end_s } else { f.t_start_s })
        .fold(0.0_f64, f64::max);
    (end, "the recording has no frames: taken as the latest label end".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn raise(t: f64, kind: FaultKind, channel: i32) -> Alarm {
        Alarm { t, event: AlarmEvent::Raise, kind, channel, score: 10.0, message: String::new() }
    }

    fn clear(t: f64, kind: FaultKind, channel: i32) -> Alarm {
        Alarm { event: AlarmEvent::Clear, ..raise(t, kind, channel) }
    }

    fn label(kind: FaultKind, channel: i32, t_start_s: f64, t_end_s: f64) -> Fault {
        Fault { kind, channel, t_start_s, t_end_s, magnitude: f64::NAN }
    }

    const OPEN: FaultKind = FaultKind::PeltierOpen;

    #[test]
    fn a_raise_in_the_window_detects_and_isolates_with_the_delay_from_t_start() {
        let labels = [label(OPEN, 3, 100.0, 200.0)];
        let r = score(&[raise(112.5, OPEN, 3)], &labels, 3600.0, 30.0);
        let row = &r.faults[0];
        assert!(row.detected && row.isolated);
        assert_eq!(row.delay_s, Some(12.5));
        assert_eq!((row.matched_kind, row.matched_channel), (Some(OPEN), Some(3)));
        assert_eq!(r.summary.false_alarms, 0);
        assert_eq!(r.summary.isolated_fraction, Some(1.0));
    }

    #[test]
    fn a_raise_exactly_at_t_end_plus_grace_counts_and_just_after_is_false() {
        let labels = [label(OPEN, 3, 100.0, 200.0)];
        let r = score(&[raise(230.0, OPEN, 3)], &labels, 3600.0, 30.0);
        assert!(r.faults[0].detected && r.faults[0].isolated);
        assert_eq!(r.faults[0].delay_s, Some(130.0));
        assert_eq!(r.summary.false_alarms, 0);
        let r = score(&[raise(230.001, OPEN, 3)], &labels, 3600.0, 30.0);
        assert!(!r.faults[0].detected);
        assert_eq!(r.summary.false_alarm_times, vec![230.001]);
    }

    #[test]
    fn a_raise_before_t_start_is_false_and_does_not_detect() {
        let labels = [label(OPEN, 3, 100.0, 200.0)];
        let r = score(&[raise(99.9, OPEN, 3)], &labels, 3600.0, 30.0);
        assert!(!r.faults[0].detected);
        assert_eq!(r.faults[0].delay_s, None);
        assert_eq!(r.summary.false_alarms, 1);
        assert_eq!(r.summary.false_alarms_per_hour, Some(1.0));
    }

    #[test]
    fn the_wrong_kind_or_channel_is_only_detected_and_names_what_was_raised() {
        let labels = [label(OPEN, 3, 100.0, 200.0)];
        for (kind, channel) in [(FaultKind::PeltierDegraded, 3), (OPEN, 4), (OPEN, -1)] {
            let r = score(&[raise(110.0, kind, channel)], &labels, 3600.0, 30.0);
            let row = &r.faults[0];
            assert!(row.detected && !row.isolated, "{kind} {channel}");
            assert_eq!((row.matched_kind, row.matched_channel), (Some(kind), Some(channel)));
            assert_eq!(r.summary.false_alarms, 0, "a wrong isolation is not a false alarm");
        }
    }

    #[test]
    fn a_later_right_raise_isolates_while_the_delay_stays_the_first_raise() {
        let labels = [label(OPEN, 3, 100.0, 200.0)];
        let alarms = [raise(150.0, OPEN, 3), raise(105.0, FaultKind::PeltierDegraded, 3)];
        let r = score(&alarms, &labels, 3600.0, 30.0);
        let row = &r.faults[0];
        assert!(row.isolated);
        assert_eq!(row.delay_s, Some(5.0));
        assert_eq!(row.matched_kind, Some(OPEN));
    }

    #[test]
    fn channel_minus_one_kinds_need_channel_minus_one_and_a_patch_disturbance_its_patch() {
        let supply = [label(FaultKind::SupplyInterruption, -1, 100.0, 200.0)];
        let r = score(&[raise(101.0, FaultKind::SupplyInterruption, 0)], &supply, 3600.0, 0.0);
        assert!(r.faults[0].detected && !r.faults[0].isolated);
        let r = score(&[raise(101.0, FaultKind::SupplyInterruption, -1)], &supply, 3600.0, 0.0);
        assert!(r.faults[0].isolated);

        let dist = [label(FaultKind::Disturbance, 6, 100.0, 200.0)];
        let r = score(&[raise(101.0, FaultKind::Disturbance, -1)], &dist, 3600.0, 0.0);
        assert!(!r.faults[0].isolated, "a spread disturbance alarm does not isolate a patch disturbance");
        let r = score(&[raise(101.0, FaultKind::Disturbance, 5)], &dist, 3600.0, 0.0);
        assert!(!r.faults[0].isolated);
        let r = score(&[raise(101.0, FaultKind::Disturbance, 6)], &dist, 3600.0, 0.0);
        assert!(r.faults[0].isolated);
    }

    #[test]
    fn camera_ffc_is_no_fault_and_a_raise_during_it_is_false() {
        let labels =
            [label(FaultKind::CameraFfc, -1, 180.0, 180.5), label(FaultKind::CameraBias, -1, 1000.0, 1100.0)];
        let alarms = [
            raise(180.2, FaultKind::CameraDropout, -1),
            raise(200.0, FaultKind::CameraDropout, -1), // inside the FFC's grace
            raise(500.0, FaultKind::CameraBias, -1),    // outside everything
            raise(1000.0, FaultKind::CameraBias, -1),
        ];
        let r = score(&alarms, &labels, 7200.0, 30.0);
        assert_eq!(r.faults.len(), 1, "only the bias is a fault");
        assert_eq!(r.faults[0].kind, FaultKind::CameraBias);
        assert_eq!(r.faults[0].delay_s, Some(0.0), "a raise exactly at t_start counts");
        assert_eq!(r.summary.faults, 1);
        assert_eq!(r.summary.false_alarm_times, vec![180.2, 200.0, 500.0]);
        assert_eq!(
            r.summary.false_alarm_kinds,
            vec![(FaultKind::CameraDropout, -1), (FaultKind::CameraDropout, -1), (FaultKind::CameraBias, -1)]
        );
        assert_eq!(r.summary.false_alarms_during_ffc, 2);
        assert_eq!(r.summary.false_alarms_per_hour, Some(1.5));
    }

    #[test]
    fn an_ffc_inside_a_real_faults_window_does_not_make_a_raise_false() {
        let labels = [label(OPEN, 1, 100.0, 300.0), label(FaultKind::CameraFfc, -1, 180.0, 180.5)];
        let r = score(&[raise(180.2, OPEN, 1)], &labels, 3600.0, 30.0);
        assert!(r.faults[0].isolated);
        assert_eq!(r.summary.false_alarms, 0);
        assert_eq!(r.summary.false_alarms_during_ffc, 0);
    }

    #[test]
    fn an_open_ended_fault_covers_every_later_raise_and_has_no_clear() {
        let labels = [label(FaultKind::CameraBias, -1, 100.0, f64::INFINITY)];
        let alarms = [
            raise(5000.0, FaultKind::CameraBias, -1),
            raise(9000.0, OPEN, 2),
            clear(9500.0, FaultKind::CameraBias, -1),
        ];
        let r = score(&alarms, &labels, 10_000.0, 30.0);
        let row = &r.faults[0];
        assert!(row.detected && row.isolated);
        assert_eq!(row.delay_s, Some(4900.0));
        assert_eq!(row.cleared_at, None, "a fault that never ends is never over");
        assert_eq!(r.summary.false_alarms, 0);
        let json = serde_json::to_value(&r).expect("serializes");
        assert!(json["faults"][0]["t_end"].is_null(), "+inf is written as null: {json}");
    }

    #[test]
    fn overlapping_faults_share_a_raise_and_each_is_isolated_on_its_own() {
        let labels = [label(OPEN, 3, 100.0, 200.0), label(FaultKind::PeltierStuck, 7, 150.0, 250.0)];
        let alarms = [raise(120.0, OPEN, 3), raise(160.0, OPEN, 3)];
        let r = score(&alarms, &labels, 3600.0, 30.0);
        assert!(r.faults[0].detected && r.faults[0].isolated);
        assert!(r.faults[1].detected && !r.faults[1].isolated);
        assert_eq!(r.faults[1].delay_s, Some(10.0));
        assert_eq!(r.summary.detected, 2);
        assert_eq!(r.summary.isolated, 1);
        assert_eq!(r.summary.isolated_fraction, Some(0.5));
        assert_eq!(r.summary.median_delay_s, Some(15.0), "mean of the two middle delays 10 and 20");
        assert_eq!(r.summary.max_delay_s, Some(20.0));
        assert_eq!(r.summary.false_alarms, 0);
    }

    #[test]
    fn no_alarms_at_all_detects_nothing_and_has_no_false_alarms() {
        let labels = [label(OPEN, 3, 100.0, 200.0), label(FaultKind::CameraDropout, -1, 300.0, 310.0)];
        let r = score(&[], &labels, 1800.0, 30.0);
        assert_eq!((r.summary.faults, r.summary.detected, r.summary.isolated), (2, 0, 0));
        assert_eq!(r.summary.isolated_fraction, Some(0.0));
        assert_eq!((r.summary.median_delay_s, r.summary.max_delay_s), (None, None));
        assert_eq!(r.summary.false_alarms_per_hour, Some(0.0));
        assert!(r.faults.iter().all(|f| f.matched_kind.is_none() && f.cleared_at.is_none()));
    }

    #[test]
    fn no_faults_gives_the_false_alarm_rate_only() {
        let labels = [label(FaultKind::CameraFfc, -1, 180.0, 180.5)];
        let alarms = [raise(10.0, OPEN, 0), clear(20.0, OPEN, 0), raise(3000.0, OPEN, 0)];
        let r = score(&alarms, &labels, 1800.0, 30.0);
        assert!(r.faults.is_empty());
        assert_eq!(r.summary.faults, 0);
        assert_eq!(r.summary.isolated_fraction, None);
        assert_eq!(r.summary.false_alarms, 2, "clears are never alarms");
        assert_eq!(r.summary.false_alarms_per_hour, Some(4.0));
        assert_eq!(r.summary.duration_h, 0.5);
        let r = score(&alarms, &[], 0.0, 30.0);
        assert_eq!(r.summary.false_alarms_per_hour, None, "no rate over no time");
    }

    #[test]
    fn cleared_at_is_the_first_matching_clear_after_the_end() {
        let labels = [label(OPEN, 3, 100.0, 200.0)];
        let alarms = [
            raise(110.0, OPEN, 3),
            clear(150.0, OPEN, 3), // before the end: the fault was still on
            clear(205.0, OPEN, 4), // another channel
            clear(260.0, OPEN, 3),
            clear(240.0, OPEN, 3),
        ];
        let r = score(&alarms, &labels, 3600.0, 30.0);
        assert_eq!(r.faults[0].cleared_at, Some(240.0));
    }

    #[test]
    fn a_nan_or_negative_grace_is_zero() {
        let labels = [label(OPEN, 3, 100.0, 200.0)];
        for g in [f64::NAN, -5.0] {
            let r = score(&[raise(200.0, OPEN, 3), raise(201.0, OPEN, 3)], &labels, 3600.0, g);
            assert_eq!(r.grace_s, 0.0);
            assert_eq!(r.summary.false_alarm_times, vec![201.0]);
        }
    }
}
