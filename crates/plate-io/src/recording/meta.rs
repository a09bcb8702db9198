//! The metadata of a recording: root attributes, `/camera` attributes and
//! `/params`, and the rules both the writer and the reader check.

use plate_model::{CameraMapping, Fault, N_PATCHES, RigParams};

use super::error::Violation;
use super::points_pixel;

/// What a recording says about the rig: the root attributes, the camera's
/// attributes and the producer's parameters (spec, "Root attributes",
/// "`/camera` group", "`/params` group").
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingMeta {
    /// Producer: `rig`, `twin`, `emulator` or another program's name.
    pub source: String,
    /// RFC 3339 time stamp of the recording's start (see [`super::rfc3339_utc`]).
    /// The writer checks the syntax; the reader takes any string.
    pub created: String,
    /// Plate length x, length y and thickness, m.
    pub plate_size_m: [f64; 3],
    /// (x, y) of the centre of Peltier patch p = 4*row + col, m, row-major
    /// from the origin corner.
    pub patch_centres_m: [[f64; 2]; N_PATCHES],
    /// Patch footprint width, height, m.
    pub patch_size_m: [f64; 2],
    /// The camera's geometry and noise.
    pub camera: CameraMeta,
    /// The attributes of `/params`: the model parameters that produced a
    /// synthetic file, named as its producer chose. Read back for
    /// information only: a calibration must never use them as input.
    /// The reader returns them sorted by name.
    pub params: Vec<(String, ParamValue)>,
}

impl RecordingMeta {
    /// The metadata of a recording of `rig` seen through `mapping`: plate
    /// and patch geometry, the camera's attributes (the 16 points from the
    /// mapping), no noise figure and no `/params` (set those after).
    pub fn for_rig(rig: &RigParams, mapping: &CameraMapping, source: &str, created: &str) -> Self {
        let centres = rig.patches.centres(&rig.plate);
        RecordingMeta {
            source: source.into(),
            created: created.into(),
            plate_size_m: [rig.plate.length_x_m, rig.plate.length_y_m, rig.plate.thickness_m],
            patch_centres_m: centres,
            patch_size_m: rig.patches.size_m,
            camera: CameraMeta {
                width: mapping.width,
                height: mapping.height,
                plate_corners_px: mapping.plate_corners_px,
                points_px: mapping.points(&rig.plate, &centres),
                noise_std_k: None,
            },
            params: Vec::new(),
        }
    }
}

/// The attributes of `/camera`.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraMeta {
    /// Image width W, pixels (80 for the FLIR Lepton).
    pub width: u32,
    /// Image height H, pixels (60 for the FLIR Lepton).
    pub height: u32,
    /// Continuous pixel coordinates (col, row) of plate point (0, 0) and of
    /// (Lx, Ly); the mapping is affine per axis and may be mirrored.
    pub plate_corners_px: [[f64; 2]; 2],
    /// Continuous pixel coordinates (col, row) of the 16 measurement points,
    /// in patch order; see [`CameraMeta::point_pixels`].
    pub points_px: [[f64; 2]; N_PATCHES],
    /// Sensor noise standard deviation, K, if known.
    pub noise_std_k: Option<f64>,
}

impl CameraMeta {
    /// The pixel (col, row) of each measurement point by the spec's floor()
    /// rule ([`super::points_pixel`]), ready for
    /// [`super::RecordingReader::read_pixel_series`].
    pub fn point_pixels(&self) -> [(usize, usize); N_PATCHES] {
        self.points_px.map(points_pixel)
    }
}

/// The value of one `/params` attribute.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamValue {
    /// A scalar float (written as f64).
    F64(f64),
    /// An array of numbers (written as a 1-D f64 attribute; on read, any
    /// numeric array, flattened in C order and converted to f64).
    F64s(Vec<f64>),
    /// A string (written as variable-length UTF-8).
    Str(String),
    /// A scalar integer (written as i64).
    I64(i64),
}

fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn fmt_vec(v: &[f64]) -> String {
    format!("{v:?}")
}

/// Checks the rules of the spec (and physical sense) on the metadata; the
/// writer refuses to write and the reader refuses to return what fails here.
pub(crate) fn check_meta(meta: &RecordingMeta) -> Result<(), Violation> {
    if meta.source.is_empty() {
        return Err(Violation::new("root attribute `source`", "an empty string", "a producer name"));
    }
    if !(all_finite(&meta.plate_size_m) && meta.plate_size_m.iter().all(|&x| x > 0.0)) {
        return Err(Violation::new(
            "root attribute `plate_size_m`",
            fmt_vec(&meta.plate_size_m),
            "three finite lengths > 0 (m)",
        ));
    }
    for (p, c) in meta.patch_centres_m.iter().enumerate() {
        if !all_finite(c) {
            return Err(Violation::new(
                format!("root attribute `patch_centres_m` row {p}"),
                fmt_vec(c),
                "finite coordinates (m)",
            ));
        }
    }
    if !(all_finite(&meta.patch_size_m) && meta.patch_size_m.iter().all(|&x| x > 0.0)) {
        return Err(Violation::new(
            "root attribute `patch_size_m`",
            fmt_vec(&meta.patch_size_m),
            "two finite lengths > 0 (m)",
        ));
    }
    let cam = &meta.camera;
    if cam.width == 0 || cam.height == 0 {
        return Err(Violation::new(
            "attributes `width`, `height` of /camera",
            format!("{} x {}", cam.width, cam.height),
            "integers >= 1",
        ));
    }
    let [c0, c1] = cam.plate_corners_px;
    if !(all_finite(&c0) && all_finite(&c1)) || c0[0] == c1[0] || c0[1] == c1[1] {
        return Err(Violation::new(
            "attribute `plate_corners_px` of /camera",
            format!("{c0:?}, {c1:?}"),
            "two finite corners (col, row) differing in both col and row",
        ));
    }
    for (p, pt) in cam.points_px.iter().enumerate() {
        let inside = all_finite(pt)
            && pt[0] >= 0.0
            && pt[0] < f64::from(cam.width)
            && pt[1] >= 0.0
            && pt[1] < f64::from(cam.height);
        if !inside {
            return Err(Violation::new(
                format!("attribute `points_px` of /camera, point {p}"),
                format!("(col, row) = {pt:?}"),
                format!(
                    "a point inside the {} x {} image: 0 <= col < {}, 0 <= row < {}",
                    cam.width, cam.height, cam.width, cam.height
                ),
            ));
        }
    }
    if let Some(s) = cam.noise_std_k
        && !(s.is_finite() && s >= 0.0)
    {
        return Err(Violation::new(
            "attribute `noise_std_k` of /camera",
            s.to_string(),
            "a finite value >= 0 (K)",
        ));
    }
    Ok(())
}

/// Checks one label (spec, "`/labels` group").
pub(crate) fn check_label(index: usize, f: &Fault) -> Result<(), Violation> {
    let obj = |name: &str| format!("dataset /labels/{name}[{index}] ({})", f.kind);
    if f.kind.needs_channel() {
        if !(0..N_PATCHES as i32).contains(&f.channel) {
            return Err(Violation::new(
                obj("channel"),
                f.channel.to_string(),
                "a Peltier index 0..15 for this kind",
            ));
        }
    } else if !(-1..N_PATCHES as i32).contains(&f.channel) {
        return Err(Violation::new(
            obj("channel"),
            f.channel.to_string(),
            "a Peltier index 0..15, or -1 for the whole rig / the camera",
        ));
    }
    if !f.t_start_s.is_finite() {
        return Err(Violation::new(obj("t_start"), f.t_start_s.to_string(), "a finite time (s)"));
    }
    if f.t_end_s.is_nan() || f.t_end_s < f.t_start_s {
        return Err(Violation::new(
            obj("t_end"),
            format!("{} (t_start {})", f.t_end_s, f.t_start_s),
            "a time >= t_start, or +inf",
        ));
    }
    Ok(())
}
