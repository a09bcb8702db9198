//! Active mode's side of the actuator link: one PWM in flight, resends,
//! PINGs, what the rig holds, the STOP now and the exit STOP until the rig
//! confirms it (see the module docs of [`crate::live`]).

use super::scenario_driver::ScenarioDriver;
use plate_model::N_PATCHES;
use rig_link::actuator_client::{ActuatorClient, LinkOptions, RigEvent, Transport};
use rig_link::actuator_wire::RigLine;
use std::time::{Duration, Instant};

/// Longest wall time the exit STOP is retried for before the runner gives
/// up and leaves the rig to its watchdog.
pub const STOP_DEADLINE: Duration = Duration::from_secs(3);
/// The actuator link is declared lost (and reopened) after this long without
/// a line: four of the runner's ping periods (at most 0.5 s, see [`ping_after`]).
pub const LINK_SILENCE: Duration = Duration::from_secs(2);
/// Wall time between two exit STOPs while none is confirmed.
pub const STOP_RESEND: Duration = Duration::from_millis(250);

/// Wall time after which an unanswered PWM is sent again, given the clock rate.
pub fn resend_after(rate: f64) -> Duration {
    Duration::from_secs_f64((0.5 / rate.max(1e-3)).clamp(0.02, 0.5))
}

/// Wall time of silence after which a PING is sent, given the clock rate:
/// a quarter of the 2 s watchdog in camera time, at most 0.5 s of wall time.
fn ping_after(rate: f64) -> Duration {
    Duration::from_secs_f64((0.5 / rate.max(1e-3)).clamp(0.01, 0.5))
}

/// Active mode's side of the actuator link.
pub(super) struct Driver {
    pub(super) client: ActuatorClient,
    pub(super) scenario: ScenarioDriver,
    pub(super) wanted: [i16; N_PATCHES],
    pub(super) acked: Option<[i16; N_PATCHES]>,
    in_flight: Option<(u32, [i16; N_PATCHES], Instant)>,
    retry_at: Option<Instant>,
    last_sent: Option<Instant>,
    /// Held at 0 because the camera was lost.
    pub(super) held: bool,
    /// The last `APPLIED` handed to the pipeline (what `/actuators` ends with).
    pub(super) recorded: Option<[i16; N_PATCHES]>,
    /// The exit STOP was done (confirmed or given up): `Drop` need not send it.
    exit_stop_done: bool,
    /// When the last line was handed to the link: the rig heard nothing
    /// later, so its watchdog has zeroed the modules one period after it.
    pub(super) last_written: Option<Instant>,
}

impl Driver {
    pub(super) fn new(transport: Transport, scenario: ScenarioDriver) -> Self {
        Self {
            client: ActuatorClient::spawn_with(
                transport,
                LinkOptions { silence_timeout: Some(LINK_SILENCE), ..LinkOptions::default() },
            ),
            scenario,
            wanted: [0; N_PATCHES],
            acked: None,
            in_flight: None,
            retry_at: None,
            last_sent: None,
            held: false,
            recorded: None,
            exit_stop_done: false,
            last_written: None,
        }
    }

    /// Handles a rig line addressed to the host (replies). Returns the
    /// commands an `OK` proves applied when they differ from the last ones
    /// recorded (after a reopened link, whose outage may have hidden an
    /// `APPLIED`: the spec's `OK` means applied).
    pub(super) fn reply(&mut self, line: &RigLine) -> Option<[i16; N_PATCHES]> {
        match line {
            RigLine::Ok { seq } => {
                if let Some((s, counts, _)) = self.in_flight
                    && s == *seq
                {
                    self.acked = Some(counts);
                    self.in_flight = None;
                    if self.recorded != Some(counts) {
                        self.recorded = Some(counts);
                        return Some(counts);
                    }
                }
            }
            RigLine::Err { seq, reason } => {
                if let Some((s, _, _)) = self.in_flight
                    && (s == *seq || *seq == 0)
                {
                    log::warn!("actuator link: PWM {s} refused: {reason}; retrying in 1 s");
                    self.in_flight = None;
                    self.retry_at = Some(Instant::now() + Duration::from_secs(1));
                } else {
                    log::warn!("actuator link: ERR {seq} {reason}");
                }
            }
            _ => {}
        }
        None
    }

    /// After an outage what the rig holds is unknown (its watchdog may have
    /// fired unheard): nothing is taken as acknowledged, and the next `OK`
    /// or `APPLIED` says what is applied.
    pub(super) fn link_reopened(&mut self) {
        self.acked = None;
        self.recorded = None;
        self.in_flight = None;
        self.retry_at = None;
    }

    /// Sends what is due: the newest PWM, a resend, or a PING.
    pub(super) fn pump(&mut self, rate: f64) {
        if !self.client.is_connected() {
            return;
        }
        let now = Instant::now();
        if let Some((seq, _, at)) = self.in_flight
            && now.duration_since(at) >= resend_after(rate)
        {
            log::warn!("actuator link: no reply to PWM {seq}; sending again");
            self.in_flight = None;
        }
        let retry_ok = self.retry_at.is_none_or(|t| now >= t);
        if self.in_flight.is_none() && retry_ok && self.acked != Some(self.wanted) {
            self.retry_at = None;
            match self.client.send_pwm(&self.wanted) {
                Ok(seq) => {
                    self.in_flight = Some((seq, self.wanted, now));
                    self.last_written = Some(now);
                }
                Err(e) => log::warn!("actuator link: PWM not sent: {e}"),
            }
            self.last_sent = Some(now);
            return;
        }
        let quiet = self.last_sent.is_none_or(|t| now.duration_since(t) >= ping_after(rate));
        if self.in_flight.is_none() && quiet {
            match self.client.send_ping() {
                Ok(_) => self.last_written = Some(now),
                Err(e) => log::debug!("actuator link: PING not sent: {e}"),
            }
            self.last_sent = Some(now);
        }
    }

    /// Sends STOP now (wanted commands become 0), even with a PWM in flight:
    /// stopping the rig comes before the board's buffer.
    pub(super) fn stop_now(&mut self, why: &str) {
        self.wanted = [0; N_PATCHES];
        match self.client.send_stop() {
            Ok(seq) => {
                log::warn!("actuator link: STOP {seq} sent ({why})");
                self.in_flight = Some((seq, [0; N_PATCHES], Instant::now()));
                self.last_sent = Some(Instant::now());
                self.last_written = self.last_sent;
            }
            Err(e) => log::error!("actuator link: STOP not sent ({why}): {e}"),
        }
    }

    /// Sends STOP until the rig confirms zeros or [`STOP_DEADLINE`] passes
    /// (see the module docs); `record` gets every `APPLIED` that comes
    /// meanwhile, and the zeros an `OK` confirms when no `APPLIED` said so.
    /// Returns whether the rig confirmed, and how many STOPs were sent.
    pub(super) fn stop_until_confirmed(
        &mut self,
        why: &str,
        record: &mut dyn FnMut(Instant, [i16; N_PATCHES]),
    ) -> (bool, u32) {
        self.exit_stop_done = true;
        self.wanted = [0; N_PATCHES];
        let started = Instant::now();
        let deadline = started + STOP_DEADLINE;
        let mut stops: Vec<u32> = Vec::new();
        let mut next_send = started;
        while Instant::now() < deadline {
            if Instant::now() >= next_send && self.client.is_connected() {
                match self.client.send_stop() {
                    Ok(seq) => {
                        stops.push(seq);
                        self.last_written = Some(Instant::now());
                    }
                    Err(e) => log::debug!("actuator link: STOP on exit not sent: {e}"),
                }
                next_send = Instant::now() + STOP_RESEND;
            }
            match self.client.recv_timeout(Duration::from_millis(10)) {
                Some(RigEvent::Line { line: RigLine::Applied { counts, .. }, received }) => {
                    if self.recorded != Some(counts) {
                        self.recorded = Some(counts);
                        record(received, counts);
                    }
                    if counts == [0; N_PATCHES] && !stops.is_empty() {
                        log::info!("actuator link: rig at 0 after STOP on exit ({why})");
                        return (true, stops.len() as u32);
                    }
                }
                Some(RigEvent::Line { line: RigLine::Ok { seq }, received }) if stops.contains(&seq) => {
                    if self.recorded != Some([0; N_PATCHES]) {
                        self.recorded = Some([0; N_PATCHES]);
                        record(received, [0; N_PATCHES]);
                    }
                    log::info!("actuator link: STOP {seq} acknowledged ({why})");
                    return (true, stops.len() as u32);
                }
                // A reopened link: send at once.
                Some(RigEvent::Connected) => next_send = Instant::now(),
                _ => {}
            }
        }
        log::error!(
            "actuator link: STOP on exit ({why}) not confirmed within {} s ({} sent); \
             the rig's watchdog will zero it",
            STOP_DEADLINE.as_secs_f64(),
            stops.len()
        );
        (false, stops.len() as u32)
    }
}

impl Drop for Driver {
    /// The exit STOP on a way out that skipped `run_loop::final_stop` (a panic
    /// unwinding through the loop): sent, retried, not recorded.
    fn drop(&mut self) {
        if !self.exit_stop_done {
            log::error!("live runner left its loop abnormally: stopping the rig");
            self.stop_until_confirmed("abnormal exit", &mut |_, _| {});
        }
    }
}
