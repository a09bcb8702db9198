//! What the emulator does with the actuator link: connections, each line
//! through the firmware, the firmware's decisions (a fault injected, the
//! plate driven with the applied commands, lines sent), the client counts.

use super::Emulator;
use crate::error::EmulatorError;
use crate::events::EmulatorEvent;
use crate::options::Link;
use crate::tee::Tee;
use plate_model::{Fault, FaultKind};
use plate_sim::SimError;
use rig_link::actuator_wire::RigLine;
use rig_link::firmware::{Action, Outcome};
use rig_link::server::ServerEvent;

impl Emulator {
    pub(super) fn server_event(
        &mut self,
        ev: ServerEvent,
        t_s: f64,
        tee: &mut Tee<'_>,
        on_event: &mut dyn FnMut(&EmulatorEvent),
    ) -> Result<(), EmulatorError> {
        let now_ms = self.opts.clocks.rig_ms(t_s);
        match ev {
            ServerEvent::Connected { conn, peer } => {
                self.conns.insert(conn);
                on_event(&EmulatorEvent::ActuatorConnected { conn, peer });
            }
            ServerEvent::Disconnected { conn, reason } => {
                self.conns.remove(&conn);
                on_event(&EmulatorEvent::ActuatorDisconnected { conn, reason });
            }
            ServerEvent::Line(l) => {
                let out = match &l.line {
                    Ok(text) => self.firmware.handle_line(text, now_ms),
                    Err(e) => self.firmware.handle_read_error(e, now_ms),
                };
                self.outcome(out, Some(l.conn), t_s, tee, on_event)?;
            }
        }
        Ok(())
    }

    /// Acts on what the firmware decided at `t_s`: injects a fault, drives
    /// the plate with the applied commands, sends the lines.
    pub(super) fn outcome(
        &mut self,
        mut out: Outcome,
        sender: Option<u64>,
        t_s: f64,
        tee: &mut Tee<'_>,
        on_event: &mut dyn FnMut(&EmulatorEvent),
    ) -> Result<(), EmulatorError> {
        for l in &out.broadcast {
            if let RigLine::Watchdog { rig_ms } = l {
                self.summary.watchdogs += 1;
                on_event(&EmulatorEvent::Watchdog { t_s, rig_ms: *rig_ms });
            }
        }
        let applied = self.firmware.applied();
        let drives = !self.opts.internal_control && self.sim.external_commands() != Some(applied);
        if drives || out.action.is_some() {
            self.advance(t_s, tee, on_event)?;
        }
        if drives {
            self.sim.set_external_commands(Some(applied));
        }
        if let Some(Action::Fault { kind, channel, magnitude, duration_s }) = out.action.take() {
            let refused = match self.inject(&kind, channel, magnitude, duration_s) {
                Ok(fault) => {
                    self.summary.faults_injected += 1;
                    on_event(&EmulatorEvent::FaultInjected { fault });
                    None
                }
                Err((word, why)) => {
                    log::info!("emulator: FAULT {kind} refused: {why}");
                    on_event(&EmulatorEvent::FaultRefused { t_s, reason: why });
                    Some(word)
                }
            };
            // The firmware acknowledged the line before the twin saw it: the twin's
            // refusal replaces that OK.
            if let Some(word) = refused {
                for r in &mut out.replies {
                    if let RigLine::Ok { seq } = *r {
                        *r = RigLine::Err { seq, reason: word.into() };
                    }
                }
            }
        }
        self.send(&out, sender);
        Ok(())
    }

    /// A fault from a `FAULT` line, from now for `duration_s`.
    fn inject(
        &mut self,
        kind: &str,
        channel: i32,
        magnitude: f64,
        duration_s: f64,
    ) -> Result<Fault, (&'static str, String)> {
        let kind: FaultKind =
            kind.parse().map_err(|e: plate_model::UnknownFaultKind| ("unknown_kind", e.to_string()))?;
        let t_start_s = self.sim.time_s();
        let fault = Fault { kind, channel, t_start_s, t_end_s: t_start_s + duration_s, magnitude };
        match self.sim.inject_fault(fault) {
            Ok(()) => Ok(fault),
            Err(e @ SimError::NotLinear(_)) => Err(("unsupported", e.to_string())),
            Err(e) => Err(("invalid_fault", e.to_string())),
        }
    }

    /// Replies to the sender (to every actuator connection when the firmware
    /// spoke on its own); the broadcast lines to the tap and to the other
    /// actuator connections.
    pub(super) fn send(&self, out: &Outcome, sender: Option<u64>) {
        match sender {
            Some(conn) => {
                for l in &out.replies {
                    self.actuator.send(conn, l);
                }
                for l in &out.broadcast {
                    for &c in self.conns.iter().filter(|&&c| c != conn) {
                        self.actuator.send(c, l);
                    }
                }
            }
            None => {
                for l in &out.replies {
                    self.actuator.broadcast(l);
                }
            }
        }
        for l in &out.broadcast {
            self.tap.broadcast(l);
        }
    }

    pub(super) fn poll_clients(&mut self, on_event: &mut dyn FnMut(&EmulatorEvent)) {
        let n = self.camera.n_clients();
        if n != self.n_camera {
            self.n_camera = n;
            on_event(&EmulatorEvent::Clients { link: Link::Camera, n });
        }
        let n = self.tap.n_clients();
        if n != self.n_tap {
            self.n_tap = n;
            on_event(&EmulatorEvent::Clients { link: Link::Tap, n });
        }
    }
}
