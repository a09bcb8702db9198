//! What a live session is told: addresses, the image and its points, the
//! safety limits.

use plate_model::N_PATCHES;
use std::time::Duration;

/// Options of the live modes.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveOptions {
    /// Camera stream address, `host:port`.
    pub camera_addr: String,
    /// Image size the camera mapping expects; other frames are refused.
    pub image_size: (u32, u32),
    /// The 16 measurement pixels (col, row).
    pub point_pixels: [(usize, usize); N_PATCHES],
    /// Active mode: no frame for this long (wall) stops the rig.
    pub camera_timeout: Duration,
    /// Active mode: a point above this stops the rig and ends the session, deg C.
    pub max_temp_c: f64,
    /// End the session ([`Outcome::RigGone`](crate::Outcome::RigGone), with the exit STOP in active
    /// mode) when neither the camera nor the command link has delivered a
    /// frame or a line for this long of wall time (None: never). Unlike
    /// `duration_s` it needs no assumption about the camera clock, which
    /// falls behind the rig's when frames are lost.
    pub rig_gone_after: Option<Duration>,
}
