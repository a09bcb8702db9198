//! The rig's wire protocols, version 1 (`spec/rig-protocol.md`): codecs, reconnecting
//! clients, servers, and the actuator firmware as a state machine.
//!
//! This crate is the bottom of the twin's networking stack and depends on no other
//! workspace crate. It uses std threads, `std::net` and channels (no async runtime),
//! never prints (diagnostics go to the [`log`] facade) and never panics on network input.
//!
//! - [`camera_wire`]: the camera message (24-byte header + u16 pixels) and its codec.
//! - [`camera_client`]: a reconnecting camera client with newest-frame semantics and
//!   frame-id gap accounting.
//! - [`actuator_wire`]: the actuator link's lines (`PWM`, `STOP`, `PING`, `OK`, `ERR`,
//!   `PONG`, `APPLIED`, `WATCHDOG`, `HELLO`, the emulator's `FAULT`) and line framing.
//! - [`firmware`]: the rig firmware (command handling, watchdog) as a state machine
//!   clocked by its caller; the emulator runs it, the Arduino sketch mirrors it.
//! - [`actuator_client`]: host-side clients of the actuator link (TCP or serial) and of
//!   the tap.
//! - [`server`]: the rig-side servers (camera stream, actuator lines, tap).
//!
//! # Choices where the spec is silent
//!
//! **Camera stream**
//! - [`camera_wire::read_frame`] checks the magic as soon as its 4 bytes arrive and the
//!   size when the header is complete, so garbage is rejected without reading an
//!   announced payload. A clean end of stream before a message is
//!   [`FrameError::Closed`](camera_wire::FrameError::Closed); an end inside one is
//!   `Truncated { offset, expected }` (bytes received, message length expected: 24 until
//!   the header is complete).
//! - [`camera_wire::encode`] always writes `W * H` pixels (missing ones as 0, extra ones
//!   dropped) so that the stream stays framed.
//! - The camera client: connect timeout 1 s, read timeout 3 s (a silent server counts as
//!   lost), backoff 100 ms doubling to 5 s, reset to 100 ms after a connection that
//!   delivered at least one valid frame (so a server sending garbage is retried ever more
//!   slowly). Every loss or rejection is one `log::warn!` line of the form
//!   `camera <addr>: <what> (connection <n>); reconnecting in <ms> ms`, e.g.
//!   `camera 127.0.0.1:5995: rejected message: bad magic at byte 0: found [47, 45, 54, 20]
//!   ("GET "), expected "PLT1" (connection 3); reconnecting in 400 ms`. Repeated failures
//!   to connect log the first at `warn` and the rest at `debug`.
//! - Frame-id gaps are counted per connection (wrap-aware: id `0` after `u32::MAX` is
//!   consecutive): the first frame of a connection has `ids_skipped = 0`, since a
//!   restarted camera host may restart its counter; the runner sees the new
//!   `connection` number. An id equal to or behind the previous one (more than 2^31
//!   ahead counts as behind) gives `ids_skipped = 0` and is counted in `ids_backwards`.
//! - Newest-frame semantics: the client's queue holds at most one frame; a new frame
//!   replaces an unread one (`superseded` += 1) and goes to the back of the queue, so
//!   `Connected`/`Lost` events keep their order relative to it.
//!
//! **Actuator lines**
//! - Tokens are separated by runs of spaces or tabs; leading and trailing blanks are
//!   ignored; verbs are case-sensitive upper case. Integers are decimal; only signed
//!   fields take a `-`, no field takes a `+`. One `'\r'` right before the `'\n'` is dropped.
//! - Reasons: `malformed` (unreadable seq, wrong number of values, not integers, extra
//!   tokens, empty line), `unknown_verb`, `out_of_range` (a value outside -4000..=4000, an
//!   integer too large for any type included), `too_long` (over 256 bytes), `not_utf8`,
//!   `another_controller`. As the spec says, every malformed line is answered with seq 0,
//!   even when its seq was readable (for instance a `PWM` with 15 or 17 values, which
//!   the firmware therefore never applies); only a well-formed line that is refused is
//!   answered with its own seq. Syntax is checked for all 16 values before range, so a
//!   line both malformed and out of range is `malformed`.
//! - Line framing ([`actuator_wire::LineReader`]): the 256-byte limit counts the `'\r'`
//!   and `'\n'`. An overlong line is reported once as soon as 256 bytes without a
//!   newline are buffered (the firmware answers `ERR 0 too_long`), then discarded up to
//!   the next `'\n'`. A line that is not UTF-8 is dropped whole (`ERR 0 not_utf8`). Bytes
//!   after the last newline when the stream ends are dropped.
//! - The host's seq ([`actuator_client::ActuatorClient`]) starts at 1, increases by one
//!   per line sent (also when the send fails), and wraps from `u32::MAX` to 1: seq 0 is
//!   never used, as the rig uses it for "unreadable". The client never clamps: a command
//!   outside ±4000 is an error and nothing is sent.
//! - `FAULT <seq> <kind> <channel> <magnitude|nan> <duration_s|inf>` (emulator only,
//!   accepted when [`firmware::FirmwareOptions::accept_fault_lines`] is set, else
//!   `ERR 0 unknown_verb` as on a real rig): `kind` is one word of `[a-z0-9_]` (the label
//!   vocabulary of `spec/recording.md`, checked by the emulator, not here), `channel` is
//!   0..=15 or -1 (all / whole plate), `magnitude` a finite number or `nan` (the kind's
//!   default), `duration_s` >= 0 or `inf` (permanent). Numbers are written as Rust's
//!   shortest round-trip decimal (`0.5`, `1e-7`), `nan` and `inf`; reading accepts
//!   anything Rust's `f64` parser does. Answered `OK <seq>`; it does not feed the watchdog.
//!
//! **Firmware**
//! - The watchdog is armed by the first accepted `PWM`, `STOP` or `PING` (not at boot:
//!   there is no silence to report before the host has spoken). It fires when
//!   `now_ms - last >= watchdog_ms` (u32 wrapping arithmetic): `WATCHDOG <now_ms>`, then
//!   `APPLIED` of zeros if the outputs were not zero. Refused lines and `FAULT` do not
//!   feed it. `watchdog_ms = 0` disables it. [`firmware::Firmware::handle_line`] runs the
//!   watchdog before the line, so results do not depend on how often `tick` is called.
//! - A `PWM` or `STOP` that leaves the outputs as they were gets `OK` only (no `APPLIED`).
//! - With another controller in charge (`set_host_locked(true)`), `PWM` and `STOP` get
//!   `ERR <seq> another_controller`, `PING` still gets `PONG`, and the watchdog is
//!   disarmed until the next accepted host line after unlocking.
//! - `set_local` clamps an internal controller's values to ±4000.
//! - `HELLO` names the firmware in one word (whitespace replaced by `_`) and 16 channels.
//!
//! **Clients and servers**
//! - Actuator and tap clients: connect timeout 1 s, backoff 100 ms doubling to 5 s (reset
//!   after a session that received a line), no read timeout on TCP (a rig may be silent;
//!   send `PING`s to check liveness), TCP writes time out after 1 s and close the link.
//!   Serial: 115200 8N1, no flow control, reopened with the same backoff. Malformed rig
//!   lines are reported as [`actuator_client::RigEvent::Malformed`] and do not close the link.
//! - Servers poll `accept` every 10 ms (so that drop can stop them), drop a client that
//!   accepts no bytes for 5 s, and a line client whose reply queue (1024 lines) is full.
//!   A camera client gets the frames published after it connected.

pub mod actuator_client;
pub mod actuator_wire;
mod backoff;
pub mod camera_client;
pub mod camera_wire;
pub mod firmware;
pub mod server;
pub mod tap_probe;
mod tcp;
pub use tcp::{KEEPALIVE_IDLE, KEEPALIVE_INTERVAL, KEEPALIVE_PROBES, USER_TIMEOUT};
