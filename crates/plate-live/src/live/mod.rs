//! The live sources: the camera stream with the tap (passive) or with the
//! actuator link (active), on one loop.
//!
//! # The loop
//!
//! One thread polls the clients: the command link's events are drained
//! first, then the camera is waited on for up to [`POLL`]. Both clients stamp
//! what they receive with the runner's monotonic clock, so the order in
//! which they are polled does not matter: frames are placed on the camera
//! clock by their own `t_capture_us` ([`CameraSide`]), commands by the
//! [`ClockSync`](crate::ClockSync) map of their receive time, and a command waits in a queue
//! until the first frame that is not before it. After [`TICK_AFTER`] of wall
//! time without a frame, the detector gets a tick at the camera time of
//! [`TICK_AFTER`] ago, which raises `camera_dropout` when it is due. A tick
//! moves neither the session clock nor the command queue: frames delayed by
//! a stall of the camera host, arriving later in a burst, are still newer
//! than the last frame and are kept.
//!
//! In passive mode, frames are not used until the first `APPLIED` line:
//! the tap reports changes only, so before one the applied commands are
//! unknown (a twin fed zeros under a rig at full power would see faults).
//! The session, and its clock, start with the first frame after it. A rig
//! whose commands never change therefore never starts a passive session;
//! restart its controller with the runner already listening.
//!
//! # Active mode: what is sent, and when
//!
//! - **Commands** come from the scenario exactly as the simulator computes
//!   them ([`ScenarioDriver`]: its inputs at the frame's session time plus the
//!   PI controller's update on the frame's 16 points, rounded and clamped
//!   by [`to_pwm_counts`](plate_model::inputs::to_pwm_counts)), once per frame; a schedule breakpoint between two
//!   frames therefore takes effect at the next frame.
//! - **One PWM in flight.** A `PWM` is sent only when the last one was
//!   answered (`OK`, or `ERR` for it), because the Arduino reads lines into a
//!   64-byte buffer. Only the newest wanted commands are sent: values that
//!   changed twice while a PWM was in flight are sent once.
//! - **Resend.** A `PWM` not answered within [`resend_after`] (0.5 s of
//!   camera time, i.e. 25 ms of wall time at 20x, at least 20 ms and at most
//!   0.5 s of wall time) is taken as lost and the newest commands are sent
//!   again with a new seq. After an `ERR <seq>` (for instance
//!   `another_controller`) the runner waits 1 s of wall time before trying
//!   again. A reopened link resends at once.
//! - **Liveness.** A `PING` whenever nothing was sent for a quarter of the
//!   watchdog period (0.5 s of camera time, at most 0.5 s of wall time) and
//!   no PWM is in flight (its reply feeds the watchdog already).
//! - **What the rig holds** is the last `OK`ed PWM or `APPLIED` line,
//!   whichever came last; when it differs from the wanted commands (after
//!   a watchdog, another client's PWM, a rig reboot) they are sent again.
//! - **STOP** on exit (end of the scenario or `duration_s`, Ctrl-C, an error
//!   of the pipeline), when no live image came for `camera_timeout_s` of wall
//!   time (no frame, or frames with the shutter closed or repeating the one
//!   before: the over-temperature guard cannot see through them; the runner then holds the rig at 0 and resumes when a live image comes back,
//!   the controller restarting from rest, as the simulator does when it
//!   takes control back), and when a point reads above `max_temp_c` (the
//!   session then ends with [`Outcome::OverTemperature`](crate::Outcome::OverTemperature)). The `STOP` on exit
//!   is sent again every [`STOP_RESEND`] (and at once on a reopened link)
//!   until the rig confirms zeros (an `APPLIED` of zeros, or the `OK` of one
//!   of those STOPs: the spec's `OK` means applied), for at most
//!   [`STOP_DEADLINE`]; the confirmed zeros go to the pipeline, so the
//!   session recording's `/actuators` ends at 0. If the rig never answers,
//!   its own watchdog zeroes the outputs 2 s after the last line.
//! - **STOP on every way out.** The exit STOP lives in the driver's `Drop`
//!   as well: a panic unwinding through the loop, or any early return,
//!   still stops the rig (not recorded then: the pipeline may be what
//!   failed). The CLI turns INT, TERM, HUP and a panic in another thread
//!   into the stop flag, so they all end through the recorded STOP.
//! - The commands the detector and the recording get are the rig's
//!   `APPLIED` lines, not what was sent.
//!
//! # Its parts
//!
//! Modules depend one way: `options` ([`LiveOptions`]), `pending` (commands
//! waiting for their frame), `scenario_driver` ([`ScenarioDriver`]),
//! `driver` (active mode's side of the actuator link: what is sent, the
//! exit STOP), then `run_loop` (the loop, one frame's consequences, the
//! STOP on the way out).

mod driver;
mod options;
mod pending;
mod run_loop;
mod scenario_driver;

pub use crate::camera::{CLOCK_JUMP_S, CameraSide, FRAME_BACKLOG};
pub use driver::{LINK_SILENCE, STOP_DEADLINE, STOP_RESEND, resend_after};
pub use options::LiveOptions;
pub use run_loop::{POLL, TICK_AFTER, run_active, run_passive};
pub use scenario_driver::ScenarioDriver;
