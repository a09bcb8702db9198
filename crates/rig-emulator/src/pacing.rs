//! Pacing: the affine map between wall time and simulated time, and the
//! clocks the rig's two computers would show.

use std::time::{Duration, Instant};

/// Simulated time = anchor + (wall time since the anchor) x speed.
///
/// The emulator keeps one anchor as long as it keeps up; only when it falls
/// far behind does it re-anchor (the simulated clock slips behind wall time
/// x speed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pacer {
    speed: f64,
    anchor_wall: Instant,
    anchor_sim_s: f64,
}

impl Pacer {
    /// A pacer whose simulated time is `sim_s` at wall time `wall`; `speed`
    /// must be finite and positive (the emulator checks it).
    pub fn new(wall: Instant, sim_s: f64, speed: f64) -> Self {
        Self { speed, anchor_wall: wall, anchor_sim_s: sim_s }
    }

    /// Simulated seconds per wall second.
    pub fn speed(&self) -> f64 {
        self.speed
    }

    /// Simulated time at wall time `wall`, s (the anchor's before it).
    pub fn sim_at(&self, wall: Instant) -> f64 {
        self.anchor_sim_s + wall.saturating_duration_since(self.anchor_wall).as_secs_f64() * self.speed
    }

    /// Wall time at which the simulated clock reads `sim_s` (the anchor's
    /// wall time for earlier times).
    pub fn wall_at(&self, sim_s: f64) -> Instant {
        let wall_s = ((sim_s - self.anchor_sim_s) / self.speed).max(0.0);
        // Saturates far beyond any run (Duration holds ~5e11 years).
        self.anchor_wall + Duration::try_from_secs_f64(wall_s).unwrap_or(Duration::MAX / 4)
    }

    /// How late, in wall seconds, an event due at simulated `sim_s` is at
    /// wall time `wall` (0 if early).
    pub fn lateness_s(&self, sim_s: f64, wall: Instant) -> f64 {
        wall.saturating_duration_since(self.wall_at(sim_s)).as_secs_f64()
    }

    /// Makes simulated `sim_s` fall at wall time `wall` from now on.
    pub fn re_anchor(&mut self, sim_s: f64, wall: Instant) {
        self.anchor_wall = wall;
        self.anchor_sim_s = sim_s;
    }
}

/// The clocks of the rig's two computers, counted in simulated time from
/// non-zero starts (a client must not assume that either starts at 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RigClocks {
    /// The camera host's monotonic clock at simulated t = 0, us.
    pub camera_start_us: u64,
    /// The actuator board's millisecond counter at simulated t = 0 (u32, wraps).
    pub rig_start_ms: u32,
}

impl Default for RigClocks {
    /// A camera host up for an hour and a board up for 45 minutes: unrelated
    /// offsets, as on the rig, where the two computers boot separately.
    fn default() -> Self {
        Self { camera_start_us: 3_600_000_000, rig_start_ms: 2_700_000 }
    }
}

impl RigClocks {
    /// `t_capture_us` of a frame captured at simulated `t_s` (rounded to 1 us).
    pub fn capture_us(&self, t_s: f64) -> u64 {
        self.camera_start_us.saturating_add((t_s.max(0.0) * 1e6).round() as u64)
    }

    /// `rig_ms` at simulated `t_s`: whole milliseconds elapsed, as a board's
    /// `millis()` counts, wrapping like a u32.
    pub fn rig_ms(&self, t_s: f64) -> u32 {
        // Truncation to u32 is the counter's wrap.
        self.rig_start_ms.wrapping_add((t_s.max(0.0) * 1e3).floor() as u64 as u32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simulated_time_runs_speed_times_faster_than_wall_time() {
        let t0 = Instant::now();
        let p = Pacer::new(t0, 10.0, 20.0);
        assert_eq!(p.sim_at(t0), 10.0);
        let later = t0 + Duration::from_millis(500);
        assert!((p.sim_at(later) - 20.0).abs() < 1e-9);
        let due = p.wall_at(21.0);
        assert!((due.duration_since(t0).as_secs_f64() - 0.55).abs() < 1e-9);
        assert_eq!(p.wall_at(5.0), t0, "a time before the anchor is due now");
    }

    #[test]
    fn lateness_is_wall_time_past_due_and_re_anchoring_moves_the_schedule() {
        let t0 = Instant::now();
        let mut p = Pacer::new(t0, 0.0, 2.0);
        // Due at 0.5 s wall (1 s simulated at 2x).
        assert_eq!(p.lateness_s(1.0, t0 + Duration::from_millis(400)), 0.0);
        assert!((p.lateness_s(1.0, t0 + Duration::from_millis(800)) - 0.3).abs() < 1e-9);
        let wall = t0 + Duration::from_millis(800);
        p.re_anchor(1.0, wall);
        assert_eq!(p.sim_at(wall), 1.0);
        assert!((p.wall_at(1.2).duration_since(wall).as_secs_f64() - 0.1).abs() < 1e-9);
    }

    #[test]
    fn rig_clocks_start_away_from_zero_and_the_board_counter_wraps() {
        let c = RigClocks::default();
        assert_eq!(c.capture_us(0.0), 3_600_000_000);
        assert_eq!(c.capture_us(1.5), 3_601_500_000);
        assert_eq!(c.rig_ms(0.0), 2_700_000);
        assert_eq!(c.rig_ms(0.0019), 2_700_001);
        let w = RigClocks { camera_start_us: 1, rig_start_ms: u32::MAX - 1 };
        assert_eq!((w.rig_ms(0.001), w.rig_ms(0.002), w.rig_ms(0.005)), (u32::MAX, 0, 3));
    }
}
