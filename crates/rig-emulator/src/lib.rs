//! The rig emulator: the plate twin behind the rig's three protocols
//! (`spec/rig-protocol.md`), so that a live runner, a shadow-mode monitor or
//! the firmware's own host software can be tested without hardware.
//!
//! An [`Emulator`] owns a [`Simulation`](plate_sim::Simulation) of a scenario (its truth
//! parameters and fault schedule), a [`Firmware`](rig_link::firmware::Firmware) state machine and three
//! servers:
//!
//! - the camera stream (default port 5995): every frame the simulated camera
//!   takes becomes a [`WireFrame`](rig_link::camera_wire::WireFrame), published when it is due;
//! - the actuator link (5996): each line goes through
//!   [`Firmware::handle_line`](rig_link::firmware::Firmware::handle_line), clocked in simulated milliseconds; replies go
//!   to the sender, `APPLIED`/`WATCHDOG` also to the other connections and to
//!   the tap; the applied commands drive the plate through
//!   [`Simulation::set_external_commands`](plate_sim::Simulation::set_external_commands) from the simulated instant the
//!   line was handled;
//! - the tap (5997): `HELLO`, then every `APPLIED` and `WATCHDOG`.
//!
//! # Pacing
//!
//! Simulated time = wall time x `speed`. The emulator sleeps until each
//! frame is due, handling actuator lines and the 2 s watchdog meanwhile.
//! It never sends late frames in a burst. A frame that is ready more than
//! one frame period (wall) after it was due is not sent, as a camera host
//! drops frames it could not forward in time: the client sees the gap in
//! `frame_id`, and the clock map stays affine. Only when the twin is more
//! than [`MAX_LATENESS_S`] behind (a large grid at a high speed) does the
//! simulated clock slip: it is re-anchored to the late frame, which is sent
//! ([`EmulatorEvent::FellBehind`]), and the stream goes on at its spacing,
//! slower relative to wall time. The recorder gets every frame the camera
//! took, sent or not.
//!
//! # Clocks
//!
//! `t_capture_us` and `rig_ms` count simulated time from the non-zero starts
//! of [`RigClocks`] (two unrelated offsets, as two computers that booted
//! separately), so that clients cannot assume either starts at 0; `rig_ms`
//! wraps like the board's u32 counter. A line is handled at the simulated
//! time its event is taken off the server's queue.
//!
//! # Modes
//!
//! - Host control (default): the scenario's inputs and controller are
//!   replaced, from t = 0, by the commands the host sends (0 until the first
//!   `PWM`). The faults of the scenario still act downstream of them.
//! - [`EmulatorOptions::internal_control`]: the scenario's own inputs and
//!   controller drive the rig, as the original Simulink model would; host
//!   `PWM`/`STOP` get `ERR <seq> another_controller`, and every command
//!   change is announced as `APPLIED` on the tap and the actuator link, so
//!   passive shadow mode sees real traffic.
//!
//! # Faults at run time
//!
//! `FAULT <seq> <kind> <channel> <magnitude|nan> <duration_s|inf>` (an
//! emulator extension of the actuator link) injects a fault of the label
//! vocabulary at the current simulated time, for `duration_s`. It is answered
//! `OK <seq>` once injected, or `ERR <seq> <reason>` when the twin refuses
//! it: `unknown_kind`, `invalid_fault` (a channel or magnitude the kind does
//! not take, a zero duration), `unsupported` (a `disturbance` under the
//! reduced solver). Injected faults are part of
//! [`Simulation::labels`](plate_sim::Simulation::labels), so a recording's `/labels` must be written after
//! the run (see [`Emulator::labels`]).
//!
//! # Choices where the spec is silent
//!
//! - `fpa_temp_ck`: the twin has no model of the camera's own temperature;
//!   with telemetry on, frames carry the ambient air temperature (the camera
//!   sits in it), otherwise 0 (unknown).
//! - The end of the scenario ends the emulation; nothing special is sent
//!   (the connections close when the emulator is dropped).
//! - The watchdog is checked at least every [`EmulatorOptions::poll`] of wall
//!   time, so at a speed-up it fires up to `poll x speed` of simulated time
//!   after its 2 s; its `WATCHDOG`/`APPLIED` carry the simulated time at
//!   which it did fire, and the plate sees the zeros from that time.

//! # Its parts
//!
//! Modules depend one way: `pacing`, `options`, `error`, `events`, `wire`
//! (a frame as the camera host sends it), `tee` (the recorder that keeps
//! what must be served), then `emulator` (the struct, its loop and pacing
//! in mod.rs, what it does with actuator lines in lines.rs).

mod emulator;
mod error;
mod events;
mod options;
mod pacing;
mod tee;
mod wire;

pub use emulator::{Emulator, LINES_PER_TURN, MAX_LATENESS_S};
pub use error::EmulatorError;
pub use events::{EmulatorEvent, EmulatorSummary};
pub use options::{EmulatorOptions, Link};
pub use pacing::{Pacer, RigClocks};
pub use wire::wire_frame;
