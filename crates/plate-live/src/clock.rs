//! The map from the runner's receive clock to the camera's clock.
//!
//! Every frame gives one pair `(r, c)`: the runner's monotonic receive time
//! and the frame's `t_capture_us`. Receiving happens after capturing, by a
//! latency that is never negative and varies (network, scheduling), so
//! `c <= f(r)` for the true map `f(r) = a + b r` with `b` the rate (1 for a
//! real rig up to clock drift, the speed-up for an emulator).
//!
//! # Design
//!
//! - **Rate** `b`: least-squares slope of `c` on `r` over a sliding window of
//!   the last [`ClockSync::window`] frames (128 by default: 15 s of a real
//!   camera, under 1 s of wall time at 20x). Latency jitter is zero-mean
//!   noise on `r` about its mean, so the slope is unbiased (up to the
//!   regression dilution of a jitter that is tiny against the window's span:
//!   1 ms against 15 s). It follows drift and a changed speed-up within one
//!   window. Only the faster half of the window (by the latency the current
//!   map gives each pair) enters the slope: frames a stalled camera host
//!   held and then sent in a burst are late, and through them the slope
//!   bent the map by up to the stall (1 s off after a 2.5 s stall at 1x);
//!   once the window is full, a slope more than doubling or halving the
//!   rate at one frame is refused.
//! - **Offset** `a`: the upper envelope of the window, `a = max (c_i - b r_i)`,
//!   i.e. a min-filter on the latency: the map is anchored on the frame that
//!   came through fastest, so latency spikes never pull it, and the camera
//!   time it gives for "now" is never behind a frame already received.
//! - Until two frames with distinct receive times are in, the rate is the
//!   previous estimate, or 1.
//!
//! A least-squares fit of both `a` and `b` would put the map through the
//! middle of the latencies (biased late by the mean latency); a pure
//! min-filter on the offset with a fixed rate of 1 cannot follow an
//! emulator at 20x. The combination keeps the best of each at O(window)
//! per frame (microseconds).

use std::collections::VecDeque;

/// Online estimate of camera time as an affine function of receive time.
#[derive(Debug, Clone)]
pub struct ClockSync {
    pairs: VecDeque<(f64, f64)>,
    window: usize,
    rate: f64,
    offset: f64,
}

impl Default for ClockSync {
    /// A window of 128 frames.
    fn default() -> Self {
        Self::new(128)
    }
}

impl ClockSync {
    /// An empty estimate over a window of `window` frames (at least 2).
    pub fn new(window: usize) -> Self {
        Self { pairs: VecDeque::new(), window: window.max(2), rate: 1.0, offset: 0.0 }
    }

    /// The window length, frames.
    pub fn window(&self) -> usize {
        self.window
    }

    /// Adds a frame received at `receive_s` and captured at `camera_s`
    /// (both in seconds on their own clocks). Non-finite values are ignored.
    pub fn add(&mut self, receive_s: f64, camera_s: f64) {
        if !receive_s.is_finite() || !camera_s.is_finite() {
            return;
        }
        if self.pairs.len() == self.window {
            self.pairs.pop_front();
        }
        self.pairs.push_back((receive_s, camera_s));
        if self.pairs.len() >= 2 {
            // The slope through the faster half of the window only (by the
            // latency the current map gives each pair): after a stall the
            // camera host sends its held frames in a burst, all received at
            // once, and a slope through them bent the map by up to the
            // stall's length (1 s off after a 2.5 s stall at 1x).
            let b0 = self.rate;
            let mut lag: Vec<f64> = self.pairs.iter().map(|&(r, c)| c - b0 * r).collect();
            lag.sort_unstable_by(f64::total_cmp);
            let cut = lag[lag.len() / 2];
            let fast: Vec<(f64, f64)> =
                self.pairs.iter().copied().filter(|&(r, c)| c - b0 * r >= cut).collect();
            let n = fast.len() as f64;
            let (mr, mc) = fast.iter().fold((0.0, 0.0), |(a, b), &(r, c)| (a + r / n, b + c / n));
            let (mut srr, mut src) = (0.0, 0.0);
            for &(r, c) in &fast {
                srr += (r - mr) * (r - mr);
                src += (r - mr) * (c - mc);
            }
            // A degenerate window (all received at once) keeps the last rate;
            // so, once the window is full, does a slope that more than
            // doubles or halves it (what a burst longer than half the window
            // leaves). Until then any slope goes: the prior (1) must reach an
            // emulator's 40x.
            let settled = self.pairs.len() == self.window;
            if srr > 1e-12 && src > 0.0 {
                let b = src / srr;
                if !settled || (0.5 * b0..=2.0 * b0).contains(&b) {
                    self.rate = b;
                }
            }
        }
        let b = self.rate;
        self.offset = self.pairs.iter().map(|&(r, c)| c - b * r).fold(f64::NEG_INFINITY, f64::max);
    }

    /// Forgets the pairs (a camera host whose clock restarted) but keeps the
    /// rate as the starting estimate.
    pub fn reset(&mut self) {
        self.pairs.clear();
    }

    /// Whether at least one frame is in.
    pub fn is_ready(&self) -> bool {
        !self.pairs.is_empty()
    }

    /// Camera seconds per receive second.
    pub fn rate(&self) -> f64 {
        self.rate
    }

    /// Camera time at receive time `receive_s`; None before the first frame.
    pub fn to_camera(&self, receive_s: f64) -> Option<f64> {
        self.is_ready().then_some(self.offset + self.rate * receive_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic "jitter" in [0, 1): a low-discrepancy sequence.
    fn jitter(k: usize) -> f64 {
        (k as f64 * 0.618_033_988_749_895).fract()
    }

    #[test]
    fn follows_an_emulator_at_20x_through_latency_jitter() {
        // Camera at 20x: frame k captured at c = 1000 + k * 0.115 s; received
        // (wall) at (c - 1000) / 20 + 3 ms + up to 5 ms of jitter.
        let mut cs = ClockSync::default();
        for k in 0..500 {
            let c = 1000.0 + k as f64 * 0.115;
            let r = 50.0 + (c - 1000.0) / 20.0 + 0.003 + 0.005 * jitter(k);
            cs.add(r, c);
        }
        assert!((cs.rate() - 20.0).abs() < 0.05, "rate {}", cs.rate());
        // At a receive time with no latency the map gives the capture clock
        // less the smallest latency seen (3 ms wall = 60 ms of camera time).
        let r = 50.0 + 499.0 * 0.115 / 20.0;
        let truth = 1000.0 + 499.0 * 0.115;
        let est = cs.to_camera(r).expect("frames are in");
        assert!(est - truth > -0.07 && est - truth < 0.01, "est - truth = {}", est - truth);
    }

    #[test]
    fn a_latency_spike_does_not_move_the_map() {
        let mut cs = ClockSync::new(64);
        for k in 0..64 {
            let c = k as f64 * 0.115;
            cs.add(c + 0.002, c);
        }
        let before = cs.to_camera(10.0).expect("frames are in");
        cs.add(64.0 * 0.115 + 0.5, 64.0 * 0.115); // 500 ms late
        let after = cs.to_camera(10.0).expect("frames are in");
        assert!((after - before).abs() < 0.02, "moved by {}", after - before);
    }

    /// A camera host that stalls (a Wi-Fi pause) holds its frames and then
    /// sends them in a burst: `stall_s` of frames received within a few ms.
    /// Returns the largest error of "now" on the camera clock, s, over the
    /// 30 s after the stall, at `speed` (20x: receive = capture / 20).
    fn worst_error_after_a_burst(speed: f64, stall_s: f64) -> f64 {
        let mut cs = ClockSync::default();
        let period = 0.115;
        let wall = |c: f64| c / speed;
        let mut worst = 0.0f64;
        let stall_from = 60.0;
        for k in 0..2000 {
            let c = k as f64 * period;
            let latency = 0.002 + 0.003 * jitter(k);
            let r = if c >= stall_from && c < stall_from + stall_s {
                // Held, then all sent at the stall's end.
                wall(stall_from + stall_s) + latency + 1e-4 * (c - stall_from)
            } else {
                wall(c) + latency
            };
            cs.add(r, c);
            if c >= stall_from + stall_s && c < stall_from + stall_s + 30.0 {
                // What a command received now (no latency) would be placed at.
                let now = cs.to_camera(wall(c) + latency).expect("frames are in");
                worst = worst.max((now - c).abs());
            }
        }
        worst
    }

    /// Stalls of 2.5 s at 1x (22 held frames) and at 10x (217: more than
    /// the window). Before the faster-half slope: 1.0 s off at 1x. Not yet
    /// held: a burst several windows long (a 2.5 s stall at 40x, 870 frames)
    /// still leaves the map 3.2 s off for a while.
    #[test]
    fn a_burst_after_a_stall_does_not_bend_the_map() {
        for (speed, stall_s) in [(1.0, 2.5), (10.0, 25.0)] {
            let worst = worst_error_after_a_burst(speed, stall_s);
            // Within the latency's own spread (5 ms of wall time), in camera time.
            assert!(worst < 0.006 * speed, "at {speed}x after a {stall_s} s stall: {worst} s off");
        }
    }

    #[test]
    fn first_frame_gives_the_map_with_the_prior_rate() {
        let mut cs = ClockSync::default();
        assert_eq!(cs.to_camera(1.0), None);
        cs.add(2.0, 7.0);
        assert_eq!(cs.to_camera(3.0), Some(8.0));
        cs.reset();
        assert_eq!(cs.to_camera(3.0), None);
    }
}
