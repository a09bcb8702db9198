//! The rig's firmware as a state machine.
//!
//! [`Firmware`] owns the applied commands and the watchdog. It is clocked by its
//! caller in rig milliseconds (`now_ms`, a u32 that wraps): the emulator passes
//! simulated time, the Arduino sketch mirrors this logic with `millis()`. It does
//! no I/O: every call returns an [`Outcome`] saying what to send, and to whom.
//!
//! Rules (spec table plus the choices listed in the crate docs):
//! - `PWM` applies the 16 commands and answers `OK <seq>`, then `APPLIED` if the
//!   outputs changed; `STOP` likewise with zeros; `PING` answers `PONG <seq> <rig_ms>`.
//! - A malformed line gets `ERR 0 <reason>`, a refused one `ERR <seq> <reason>`;
//!   neither changes anything (not even the watchdog).
//! - The watchdog is armed by the first accepted `PWM`, `STOP` or `PING`. When
//!   `watchdog_ms` pass without another, it sends `WATCHDOG` once, zeroes the
//!   commands (with `APPLIED` if they were not zero already) and stays quiet
//!   until the next of those lines re-arms it.

use crate::actuator_wire::{COMMAND_LIMIT, HostLine, LineReadError, N_CHANNELS, RigLine, parse_host_line};

/// Settings of a [`Firmware`].
#[derive(Debug, Clone, PartialEq)]
pub struct FirmwareOptions {
    /// Host silence after which every command is set to 0; 0 disables the watchdog.
    pub watchdog_ms: u32,
    /// Name in the `HELLO` line (whitespace is replaced by `_` to keep it one word).
    pub firmware_name: String,
    /// Accept the emulator's `FAULT` lines (a real rig answers them `ERR 0 unknown_verb`).
    pub accept_fault_lines: bool,
}

impl Default for FirmwareOptions {
    /// 2000 ms watchdog, name `rig-link-<version>`, `FAULT` lines refused.
    fn default() -> Self {
        FirmwareOptions {
            watchdog_ms: 2000,
            firmware_name: format!("rig-link-{}", env!("CARGO_PKG_VERSION")),
            accept_fault_lines: false,
        }
    }
}

/// Something the firmware's owner must do besides sending lines.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Inject a fault (from an accepted `FAULT` line); the emulator interprets it.
    Fault {
        /// Fault kind, one word of `[a-z0-9_]`.
        kind: String,
        /// Channel 0..=15, or -1 for all.
        channel: i32,
        /// Kind-specific magnitude; NaN for the kind's default.
        magnitude: f64,
        /// Duration in seconds; infinite for a permanent fault.
        duration_s: f64,
    },
}

/// What a firmware call produced.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Outcome {
    /// Lines for the actuator link, in order. For [`Firmware::handle_line`] they go to the
    /// sender: `WATCHDOG` (and `APPLIED`) first if the watchdog fell due, then `OK`, `ERR` or
    /// `PONG`, then `APPLIED` if the outputs changed. For [`Firmware::tick`] and
    /// [`Firmware::set_local`] they are unsolicited lines for the host link.
    pub replies: Vec<RigLine>,
    /// Unsolicited lines for the tap (and for any other actuator connection):
    /// `WATCHDOG` and `APPLIED`, in order.
    pub broadcast: Vec<RigLine>,
    /// A fault to inject, from an accepted `FAULT` line.
    pub action: Option<Action>,
}

impl Outcome {
    /// True when there is nothing to send or do.
    pub fn is_empty(&self) -> bool {
        self.replies.is_empty() && self.broadcast.is_empty() && self.action.is_none()
    }
}

/// The rig firmware state machine; see the module docs.
#[derive(Debug, Clone)]
pub struct Firmware {
    opts: FirmwareOptions,
    applied: [i16; N_CHANNELS],
    /// Time of the last accepted PWM/STOP/PING; `None` while the watchdog is disarmed.
    last_host_ms: Option<u32>,
    watchdog_fired: bool,
    host_locked: bool,
}

impl Firmware {
    /// A freshly booted rig: every command 0, watchdog disarmed, host not locked out.
    pub fn new(opts: FirmwareOptions) -> Self {
        Firmware {
            opts,
            applied: [0; N_CHANNELS],
            last_host_ms: None,
            watchdog_fired: false,
            host_locked: false,
        }
    }

    /// The settings it was built with.
    pub fn options(&self) -> &FirmwareOptions {
        &self.opts
    }

    /// The `HELLO` line to send when a link opens.
    pub fn hello(&self) -> RigLine {
        let name: String =
            self.opts.firmware_name.chars().map(|c| if c.is_whitespace() { '_' } else { c }).collect();
        let firmware = if name.is_empty() { "unknown".to_string() } else { name };
        RigLine::Hello { firmware, n_channels: N_CHANNELS as u32 }
    }

    /// The commands applied now.
    pub fn applied(&self) -> [i16; N_CHANNELS] {
        self.applied
    }

    /// Whether another controller is in charge (host `PWM`/`STOP` refused).
    pub fn host_locked(&self) -> bool {
        self.host_locked
    }

    /// Parses and applies one line from the host (without its `'\n'`) at rig time
    /// `now_ms`. Runs the watchdog first, so the result does not depend on how often
    /// [`Firmware::tick`] is called.
    pub fn handle_line(&mut self, line: &str, now_ms: u32) -> Outcome {
        let mut out = self.tick(now_ms);
        let parsed = match parse_host_line(line) {
            Ok(HostLine::Fault { .. }) if !self.opts.accept_fault_lines => {
                Err(RigLine::Err { seq: 0, reason: "unknown_verb".into() })
            }
            Ok(l) => Ok(l),
            Err(e) => {
                log::debug!("firmware: refused line {:?}: {e}", line);
                Err(e.to_reply())
            }
        };
        let host_line = match parsed {
            Ok(l) => l,
            Err(reply) => {
                out.replies.push(reply);
                return out;
            }
        };
        match host_line {
            HostLine::Pwm { seq, .. } | HostLine::Stop { seq } if self.host_locked => {
                out.replies.push(RigLine::Err { seq, reason: "another_controller".into() });
            }
            HostLine::Pwm { seq, counts } => {
                self.feed_watchdog(now_ms);
                out.replies.push(RigLine::Ok { seq });
                self.apply(counts, now_ms, &mut out);
            }
            HostLine::Stop { seq } => {
                self.feed_watchdog(now_ms);
                out.replies.push(RigLine::Ok { seq });
                self.apply([0; N_CHANNELS], now_ms, &mut out);
            }
            HostLine::Ping { seq } => {
                self.feed_watchdog(now_ms);
                out.replies.push(RigLine::Pong { seq, rig_ms: now_ms });
            }
            HostLine::Fault { seq, kind, channel, magnitude, duration_s } => {
                out.replies.push(RigLine::Ok { seq });
                out.action = Some(Action::Fault { kind, channel, magnitude, duration_s });
            }
        }
        out
    }

    /// Answers a line the framing rejected (`ERR 0 too_long` / `ERR 0 not_utf8`); I/O
    /// errors produce nothing. Runs the watchdog first, like [`Firmware::handle_line`].
    pub fn handle_read_error(&mut self, err: &LineReadError, now_ms: u32) -> Outcome {
        let mut out = self.tick(now_ms);
        if let Some(reason) = err.reason() {
            out.replies.push(RigLine::Err { seq: 0, reason: reason.into() });
        }
        out
    }

    /// Advances the watchdog to `now_ms`: `WATCHDOG` and, if the outputs were not zero,
    /// `APPLIED` of zeros, once per silence. Elapsed time is computed with wrapping
    /// arithmetic, so `rig_ms` may wrap (calls must come less than 2^32 ms apart).
    pub fn tick(&mut self, now_ms: u32) -> Outcome {
        let mut out = Outcome::default();
        if self.opts.watchdog_ms == 0 || self.host_locked || self.watchdog_fired {
            return out;
        }
        let Some(last) = self.last_host_ms else {
            return out;
        };
        if now_ms.wrapping_sub(last) >= self.opts.watchdog_ms {
            self.watchdog_fired = true;
            log::info!("firmware: watchdog at rig_ms {now_ms} (host silent since {last})");
            let line = RigLine::Watchdog { rig_ms: now_ms };
            out.replies.push(line.clone());
            out.broadcast.push(line);
            self.apply([0; N_CHANNELS], now_ms, &mut out);
        }
        out
    }

    /// An internal controller set the outputs (values clamped to ±4000): `APPLIED` to the
    /// host link and the tap if they changed. Does not touch the watchdog.
    pub fn set_local(&mut self, counts: [i16; N_CHANNELS], now_ms: u32) -> Outcome {
        let limit = COMMAND_LIMIT as i16;
        let mut out = Outcome::default();
        self.apply(counts.map(|c| c.clamp(-limit, limit)), now_ms, &mut out);
        out
    }

    /// Puts another controller in charge (`true`): host `PWM` and `STOP` get
    /// `ERR <seq> another_controller`, `PING` still gets `PONG`, and the watchdog is
    /// disarmed (the other controller owns the outputs). Either way the watchdog stays
    /// disarmed until the next accepted host line.
    pub fn set_host_locked(&mut self, locked: bool) {
        self.host_locked = locked;
        self.last_host_ms = None;
        self.watchdog_fired = false;
    }

    fn feed_watchdog(&mut self, now_ms: u32) {
        self.last_host_ms = Some(now_ms);
        self.watchdog_fired = false;
    }

    fn apply(&mut self, counts: [i16; N_CHANNELS], now_ms: u32, out: &mut Outcome) {
        if counts != self.applied {
            self.applied = counts;
            let line = RigLine::Applied { rig_ms: now_ms, counts };
            out.replies.push(line.clone());
            out.broadcast.push(line);
        }
    }
}
