//! The FFC schedule as frames see it, in time order.
//!
//! A run's FFCs are drawn up front (one every `ffc_interval_s`: 3,360 in
//! the Python `Twin`'s 7-day horizon), and every frame asks whether one is
//! under way, imminent, or finished (the offset so far). Scanning them all
//! per frame cost a tenth of a reduced twin's frame; frame times only move
//! forward, so two cursors keep each question to the few FFCs near now.

use super::FfcEvent;

/// The FFCs sorted for the two questions, with cursors at the frame time.
#[derive(Debug, Clone, Default)]
pub(super) struct FfcSchedule {
    /// By start time.
    by_start: Vec<FfcEvent>,
    /// `by_start[..live]` have all ended by the last time asked.
    live: usize,
    /// (end time, offset step), by end time.
    by_end: Vec<(f64, f64)>,
    /// `by_end[..ended]` have ended by the last time asked; their steps sum to `ended_offset_k`.
    ended: usize,
    ended_offset_k: f64,
    /// The last time asked, s (an earlier one starts the cursors over).
    t_last_s: f64,
}

/// What a frame at a given time sees of the FFCs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct FfcState {
    /// The shutter is closed: the image is frozen.
    pub frozen: bool,
    /// An FFC starts within the warning time.
    pub imminent: bool,
}

impl FfcSchedule {
    /// The schedule of `events` (in any order).
    pub(super) fn new(events: &[FfcEvent]) -> Self {
        let mut by_start = events.to_vec();
        by_start.sort_by(|a, b| a.t_start_s.total_cmp(&b.t_start_s));
        let mut by_end: Vec<(f64, f64)> = events.iter().map(|e| (e.t_end_s, e.offset_step_k)).collect();
        by_end.sort_by(|a, b| a.0.total_cmp(&b.0));
        Self { by_start, live: 0, by_end, ended: 0, ended_offset_k: 0.0, t_last_s: f64::NEG_INFINITY }
    }

    fn seek(&mut self, t_s: f64) {
        if t_s < self.t_last_s {
            (self.live, self.ended, self.ended_offset_k) = (0, 0, 0.0);
        }
        self.t_last_s = t_s;
        while self.by_start.get(self.live).is_some_and(|e| e.t_end_s <= t_s) {
            self.live += 1;
        }
        while let Some(&(_, step)) = self.by_end.get(self.ended).filter(|e| e.0 <= t_s) {
            self.ended_offset_k += step;
            self.ended += 1;
        }
    }

    /// Whether an FFC is under way at `t_s`, or starts within `imminent_s`.
    pub(super) fn state(&mut self, t_s: f64, imminent_s: f64) -> FfcState {
        self.seek(t_s);
        let mut s = FfcState { frozen: false, imminent: false };
        for e in &self.by_start[self.live..] {
            if e.t_start_s - imminent_s > t_s {
                break; // sorted by start: none later is near
            }
            s.frozen |= t_s >= e.t_start_s && t_s < e.t_end_s;
            s.imminent |= t_s >= e.t_start_s - imminent_s && t_s < e.t_start_s;
        }
        s
    }

    /// Offset from the FFCs finished by `t_s`, K.
    pub(super) fn offset_k(&mut self, t_s: f64) -> f64 {
        self.seek(t_s);
        self.ended_offset_k
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(t_start_s: f64, t_end_s: f64, offset_step_k: f64) -> FfcEvent {
        FfcEvent { t_start_s, t_end_s, offset_step_k }
    }

    /// The plain scan over every event, as the camera did before.
    fn scan(events: &[FfcEvent], t: f64, imminent_s: f64) -> (FfcState, f64) {
        let frozen = events.iter().any(|e| t >= e.t_start_s && t < e.t_end_s);
        let imminent = events.iter().any(|e| t >= e.t_start_s - imminent_s && t < e.t_start_s);
        let offset = events.iter().filter(|e| e.t_end_s <= t).map(|e| e.offset_step_k).sum();
        (FfcState { frozen, imminent }, offset)
    }

    /// Regular FFCs, overlapping ones of different lengths, an unsorted
    /// list, and times that go back once: the cursors agree with the scan
    /// at every time.
    #[test]
    fn cursors_agree_with_a_full_scan() {
        let mut events: Vec<FfcEvent> =
            (1..40).map(|k| ev(k as f64 * 10.0, k as f64 * 10.0 + 0.4, 0.1 * k as f64)).collect();
        events.push(ev(55.2, 70.0, -0.7)); // a long one over several others
        events.push(ev(3.0, 3.1, 0.25));
        events.reverse();
        let mut s = FfcSchedule::new(&events);
        let mut times: Vec<f64> = (0..4500).map(|k| k as f64 * 0.1149).collect();
        times.extend((0..300).map(|k| 100.0 + k as f64 * 0.05)); // back in time once
        for t in times {
            let (want, off) = scan(&events, t, 2.0);
            assert_eq!(s.state(t, 2.0), want, "t = {t}");
            assert!((s.offset_k(t) - off).abs() < 1e-12, "offset at t = {t}: {} vs {off}", s.offset_k(t));
        }
    }
}
