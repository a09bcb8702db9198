//! A simulated camera frame as the camera host sends it.

use crate::pacing::RigClocks;
use plate_sim::camera::Frame;
use rig_link::camera_wire::WireFrame;

/// A simulated camera frame as the camera host sends it: pixels in
/// centikelvin as recorded, flags as the frame has them, `t_capture_us` on
/// the camera host's clock.
pub fn wire_frame(frame: &Frame, size: (u16, u16), fpa_temp_ck: u16, clocks: &RigClocks) -> WireFrame {
    WireFrame {
        width: size.0,
        height: size.1,
        frame_id: frame.frame_id,
        t_capture_us: clocks.capture_us(frame.time_s),
        flags: frame.flags,
        fpa_temp_ck,
        pixels: frame.pixels.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plate_model::frame_flags as flags;

    /// rig-link keeps its own copy of the bits (it depends on no workspace
    /// crate): it must be plate-model's, which the simulator, the recording
    /// format and the detector use.
    #[test]
    fn the_models_flag_bits_are_the_protocols() {
        use rig_link::camera_wire::flags as wire;
        assert_eq!(
            [flags::FFC_IMMINENT, flags::FFC_IN_PROGRESS, flags::FFC_FINISHED, flags::TELEMETRY_VALID],
            [wire::FFC_IMMINENT, wire::FFC_IN_PROGRESS, wire::FFC_FINISHED, wire::TELEMETRY_VALID]
        );
    }

    #[test]
    fn a_frame_keeps_its_id_flags_and_pixels_and_moves_to_the_camera_clock() {
        let f = Frame { time_s: 2.5, frame_id: 21, flags: flags::FFC_FINISHED, pixels: vec![29815, 29816] };
        let clocks = RigClocks { camera_start_us: 1000, rig_start_ms: 0 };
        let w = wire_frame(&f, (2, 1), 0, &clocks);
        assert_eq!(
            (w.width, w.height, w.frame_id, w.t_capture_us, w.flags, w.pixels),
            (2, 1, 21, 2_501_000, flags::FFC_FINISHED, vec![29815, 29816])
        );
    }
}
