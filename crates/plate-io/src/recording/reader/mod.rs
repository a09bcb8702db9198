//! The validating recording reader: the open file and its queries; the
//! groups' readers and their checks are in `groups.rs`.

use std::io::{Read, Seek, SeekFrom};
use std::ops::Range;
use std::path::{Path, PathBuf};

use hdf5::types::TypeDescriptor;
use hdf5::{Dataset, Group};
use ndarray::{Array2, Array3, Ix3, s};
use plate_model::{Fault, N_PATCHES};

mod groups;

use super::error::RecordingError;
use super::h5util::{Ctx, fits_u16, int_in};
use super::meta::{ParamValue, RecordingMeta, check_meta};
use super::schedule::CommandSchedule;
use super::{FORMAT_NAME, FORMAT_VERSION, counts_to_celsius};
use groups::{read_ambient, read_commands, read_field_info, read_ints, read_labels, read_meta, read_times};

/// Bytes of pixel data [`RecordingReader::read_pixel_series`] holds at once.
const PIXEL_BLOCK_BYTES: usize = 8 << 20;

/// The HDF5 signature, found at offset 0 or at 512 * 2^k (after a user block).
const HDF5_SIGNATURE: [u8; 8] = *b"\x89HDF\r\n\x1a\n";

/// The whole `/field`: times, s, and temperatures, deg C, `[K, ny, nx]`.
pub type FieldSeries = (Vec<f64>, Array3<f32>);

/// Times and values of a 1-D series.
pub(super) type Series = (Vec<f64>, Vec<f64>);

/// An open, validated recording.
///
/// [`RecordingReader::open`] checks everything the spec requires and reads
/// the small datasets (frame times, ids and flags, commands, ambient,
/// labels); frames and the field stay on disk and are read on demand in
/// blocks, so a 10-hour recording never needs all frames in memory.
///
/// Frames stored as u8/u16 are read as they are. Frames stored in another
/// type (the spec allows any type whose values fit) are range-checked when
/// they are read: a value that is not finite or lies outside 0..=65535 is an
/// error then, not at open (checking every frame would read the whole file).
///
/// ```no_run
/// # fn main() -> Result<(), plate_io::RecordingError> {
/// let rec = plate_io::RecordingReader::open("session.h5")?;
/// let first_second = rec.read_frames(0..9)?; // [9, H, W] counts
/// let labels = rec.labels().unwrap_or(&[]);
/// # let _ = (first_second, labels);
/// # Ok(())
/// # }
/// ```
#[derive(Debug)]
pub struct RecordingReader {
    path: PathBuf,
    meta: RecordingMeta,
    frames: Dataset,
    frames_fit_u16: bool,
    frame_time: Vec<f64>,
    frame_id: Vec<u32>,
    frame_flags: Vec<u16>,
    schedule: CommandSchedule,
    ambient: Option<Series>,
    labels: Option<Vec<Fault>>,
    field: Option<Field>,
    // Keeps the file open for the datasets above.
    _file: hdf5::File,
}

/// A numeric array of another producer's group: values (C order) and shape.
pub type ExtraArray = (Vec<f64>, Vec<usize>);

#[derive(Debug)]
struct Field {
    data: Dataset,
    time: Vec<f64>,
    nx: usize,
    ny: usize,
}

fn check_signature(path: &Path) -> Result<(), RecordingError> {
    let io = |source| RecordingError::Io { path: path.to_owned(), source };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let len = f.metadata().map_err(io)?.len();
    let mut offset = 0u64;
    while offset + 8 <= len {
        let mut buf = [0u8; 8];
        f.seek(SeekFrom::Start(offset)).map_err(io)?;
        f.read_exact(&mut buf).map_err(io)?;
        if buf == HDF5_SIGNATURE {
            return Ok(());
        }
        offset = if offset == 0 { 512 } else { offset * 2 };
    }
    Err(RecordingError::NotHdf5 { path: path.to_owned() })
}

fn innermost_message(e: &hdf5::Error) -> String {
    // The library's text is "outermost description: innermost description".
    e.to_string()
}

impl RecordingReader {
    /// Opens and validates a recording.
    ///
    /// Refuses, with an error naming the file and the object: a file that is
    /// not HDF5, or truncated or corrupt; a `format` other than
    /// `plate-twin-recording`; a `format_version` other than 1 (newer ones
    /// with [`RecordingError::UnsupportedVersion`]); a missing required
    /// attribute, group or dataset; shapes that disagree (`frames` not
    /// `[N, height, width]`, `time`, `frame_id` or `flags` not `[N]`,
    /// `command` not `[M, 16]`, ...); values that do not fit (commands
    /// outside -4000..=4000 or not integers, times not finite, command
    /// times going backwards, ids outside u32, points outside the image); an
    /// unknown label kind. Datasets and groups the spec does not name are
    /// ignored; the optional groups may be absent.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, RecordingError> {
        let path = path.as_ref();
        check_signature(path)?;
        let file = hdf5::File::open(path).map_err(|e| {
            let detail = innermost_message(&e);
            if detail.contains("unable to lock file") {
                RecordingError::Locked { path: path.to_owned(), detail }
            } else {
                let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
                RecordingError::Corrupt { path: path.to_owned(), size, detail }
            }
        })?;
        let _ = crate::recording::space::close_on_exec(path); // best effort, see there
        let ctx = Ctx::new(path);
        let root: &Group = &file;

        // Format first: a file of another format gets that message, not a
        // list of what it lacks.
        let format =
            ctx.scalar_string(&ctx.attr(root, "format", "the root group")?, "root attribute `format`")?;
        if format != FORMAT_NAME {
            return Err(RecordingError::WrongFormat { path: path.to_owned(), found: format });
        }
        let version_obj = "root attribute `format_version`";
        let version = ctx.scalar_number(&ctx.attr(root, "format_version", "the root group")?, version_obj)?;
        match int_in(version, i64::MIN / 2, i64::MAX / 2) {
            Some(v) if v == FORMAT_VERSION => {}
            Some(v) if v > FORMAT_VERSION => {
                return Err(RecordingError::UnsupportedVersion { path: path.to_owned(), found: v });
            }
            _ => return Err(ctx.invalid(version_obj, version.to_string(), "the integer 1")),
        }

        let meta = read_meta(ctx, root)?;
        check_meta(&meta).map_err(|v| v.at(path))?;
        let (w, h) = (meta.camera.width as usize, meta.camera.height as usize);

        // /camera datasets.
        let camera = ctx.group(root, "camera", "/camera")?;
        let frames = ctx.dataset(&camera, "frames", "/camera/frames")?;
        let shape = frames.shape();
        let n = match shape.as_slice() {
            [n, fh, fw] if *fh == h && *fw == w => *n,
            s => {
                return Err(ctx.invalid(
                    "dataset /camera/frames",
                    format!("shape {s:?}"),
                    format!("[N, height, width] = [N, {h}, {w}] (attributes `height`, `width` of /camera)"),
                ));
            }
        };
        match frames.dtype().and_then(|t| t.to_descriptor()) {
            Ok(TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) | TypeDescriptor::Float(_)) => {}
            Ok(other) => {
                return Err(ctx.invalid(
                    "dataset /camera/frames",
                    format!("type {other}"),
                    "u16 counts, or any integer or float type whose values fit 0..=65535",
                ));
            }
            Err(e) => {
                return Err(ctx.invalid(
                    "dataset /camera/frames",
                    format!("an unsupported type ({e})"),
                    "u16",
                ));
            }
        }
        let frames_fit_u16 = fits_u16(&frames);
        let frame_time =
            read_times(ctx, &camera, "time", "/camera/time", Some((n, "/camera/frames")), false)?;
        let frame_id = read_ints(
            ctx,
            &camera,
            "frame_id",
            "/camera/frame_id",
            n,
            "/camera/frames",
            0,
            i64::from(u32::MAX),
        )?
        .into_iter()
        .map(|v| v as u32)
        .collect();
        let frame_flags =
            read_ints(ctx, &camera, "flags", "/camera/flags", n, "/camera/frames", 0, i64::from(u16::MAX))?
                .into_iter()
                .map(|v| v as u16)
                .collect();

        let schedule = read_commands(ctx, root)?;
        let ambient = read_ambient(ctx, root)?;
        let labels = read_labels(ctx, root)?;
        let field = read_field_info(ctx, root)?;

        Ok(RecordingReader {
            path: path.to_owned(),
            meta,
            frames,
            frames_fit_u16,
            frame_time,
            frame_id,
            frame_flags,
            schedule,
            ambient,
            labels,
            field,
            _file: file,
        })
    }

    /// The file this reader reads.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Root and `/camera` attributes and `/params`.
    pub fn meta(&self) -> &RecordingMeta {
        &self.meta
    }

    /// The producer's `/params`, sorted by name. Information only: never a
    /// calibration input.
    pub fn params(&self) -> &[(String, ParamValue)] {
        &self.meta.params
    }

    /// Number of frames N.
    pub fn n_frames(&self) -> usize {
        self.frame_time.len()
    }

    /// `/camera/time`, s, one per frame.
    pub fn frame_times(&self) -> &[f64] {
        &self.frame_time
    }

    /// `/camera/frame_id`, the camera's frame counter (wraps at 2^32; gaps
    /// are dropped frames).
    pub fn frame_ids(&self) -> &[u32] {
        &self.frame_id
    }

    /// `/camera/flags`, see the `FLAG_*` constants of [`super`].
    pub fn frame_flags(&self) -> &[u16] {
        &self.frame_flags
    }

    fn check_range(&self, what: &str, range: &Range<usize>, len: usize) -> Result<(), RecordingError> {
        if range.start > range.end || range.end > len {
            return Err(RecordingError::Usage {
                path: self.path.clone(),
                what: format!("{what} range {range:?} is outside 0..{len}"),
            });
        }
        Ok(())
    }

    /// Frames `range` of `/camera/frames` as counts, shape `[len, H, W]`.
    ///
    /// Frames stored in a type other than u8/u16 are checked (finite, within
    /// 0..=65535) and rounded to the nearest count.
    pub fn read_frames(&self, range: Range<usize>) -> Result<Array3<u16>, RecordingError> {
        self.check_range("frame", &range, self.n_frames())?;
        let ctx = Ctx::new(&self.path);
        let what = format!("reading /camera/frames[{}..{}]", range.start, range.end);
        if self.frames_fit_u16 {
            return self.frames.read_slice::<u16, _, Ix3>(s![range, .., ..]).map_err(ctx.h5(what));
        }
        let start = range.start;
        let raw = self.frames.read_slice::<f64, _, Ix3>(s![range, .., ..]).map_err(ctx.h5(what))?;
        let mut out = Array3::<u16>::zeros(raw.raw_dim());
        for ((k, r, c), &v) in raw.indexed_iter() {
            out[[k, r, c]] = self.count_value(start + k, r, c, v)?;
        }
        Ok(out)
    }

    fn count_value(&self, frame: usize, row: usize, col: usize, v: f64) -> Result<u16, RecordingError> {
        if v.is_finite() && (0.0..=65535.0).contains(&v) {
            Ok(v.round() as u16)
        } else {
            Err(self.bad_count(frame, row, col, v))
        }
    }

    fn bad_count(&self, frame: usize, row: usize, col: usize, v: f64) -> RecordingError {
        Ctx::new(&self.path).invalid(
            format!("dataset /camera/frames frame {frame}, pixel (col {col}, row {row})"),
            v.to_string(),
            "a finite count 0..=65535 (centikelvin)",
        )
    }

    /// Temperatures, deg C, at the given pixels `(col, row)` for every frame:
    /// shape `[N, pixels.len()]`. Reads the frames in blocks of a few MB, so
    /// memory does not grow with the recording's length. This is what
    /// calibration and replay use, typically with
    /// [`CameraMeta::point_pixels`].
    pub fn read_pixel_series(&self, pixels: &[(usize, usize)]) -> Result<Array2<f64>, RecordingError> {
        self.read_pixel_series_range(pixels, 0..self.n_frames())
    }

    /// As [`RecordingReader::read_pixel_series`], for the frames `range` only:
    /// shape `[range.len(), pixels.len()]`. Values stored as floats keep their
    /// fractional counts.
    pub fn read_pixel_series_range(
        &self,
        pixels: &[(usize, usize)],
        range: Range<usize>,
    ) -> Result<Array2<f64>, RecordingError> {
        self.check_range("frame", &range, self.n_frames())?;
        let (w, h) = (self.meta.camera.width as usize, self.meta.camera.height as usize);
        if let Some(&(c, r)) = pixels.iter().find(|&&(c, r)| c >= w || r >= h) {
            return Err(RecordingError::Usage {
                path: self.path.clone(),
                what: format!("pixel (col {c}, row {r}) is outside the {w} x {h} image"),
            });
        }
        let mut out = Array2::<f64>::zeros((range.len(), pixels.len()));
        if pixels.is_empty() || range.is_empty() {
            return Ok(out);
        }
        let c0 = pixels.iter().map(|p| p.0).min().unwrap_or(0);
        let c1 = pixels.iter().map(|p| p.0).max().unwrap_or(0) + 1;
        let r0 = pixels.iter().map(|p| p.1).min().unwrap_or(0);
        let r1 = pixels.iter().map(|p| p.1).max().unwrap_or(0) + 1;
        let block = (PIXEL_BLOCK_BYTES / ((c1 - c0) * (r1 - r0) * 8)).clamp(1, 4096);
        let ctx = Ctx::new(&self.path);
        let mut b0 = range.start;
        while b0 < range.end {
            let b1 = (b0 + block).min(range.end);
            let what = format!("reading /camera/frames[{b0}..{b1}]");
            let sel = s![b0..b1, r0..r1, c0..c1];
            if self.frames_fit_u16 {
                let raw = self.frames.read_slice::<u16, _, Ix3>(sel).map_err(ctx.h5(what))?;
                for k in 0..b1 - b0 {
                    for (j, &(c, r)) in pixels.iter().enumerate() {
                        out[[b0 - range.start + k, j]] =
                            counts_to_celsius(f64::from(raw[[k, r - r0, c - c0]]));
                    }
                }
            } else {
                let raw = self.frames.read_slice::<f64, _, Ix3>(sel).map_err(ctx.h5(what))?;
                for k in 0..b1 - b0 {
                    for (j, &(c, r)) in pixels.iter().enumerate() {
                        let v = raw[[k, r - r0, c - c0]];
                        if !(v.is_finite() && (0.0..=65535.0).contains(&v)) {
                            return Err(self.bad_count(b0 + k, r, c, v));
                        }
                        out[[b0 - range.start + k, j]] = counts_to_celsius(v);
                    }
                }
            }
            b0 = b1;
        }
        Ok(out)
    }

    /// `/actuators`: row times, s, and commands, PWM counts per Peltier.
    pub fn commands(&self) -> (&[f64], &[[i16; N_PATCHES]]) {
        (self.schedule.times_s(), self.schedule.rows())
    }

    /// The commands as a zero-order-hold schedule.
    pub fn command_schedule(&self) -> &CommandSchedule {
        &self.schedule
    }

    /// The commands in effect at time `t_s` (zero-order hold; all 0 before
    /// the first row; of rows with the same time the last holds).
    pub fn command_at(&self, t_s: f64) -> [i16; N_PATCHES] {
        self.schedule.at(t_s)
    }

    /// A numeric dataset of a group the spec does not name (another
    /// producer's, e.g. the twin's `/controller/setpoint_c`), as f64 with
    /// its shape; None when the group or dataset is absent.
    pub fn read_extra_f64(&self, group_path: &str, name: &str) -> Result<Option<ExtraArray>, RecordingError> {
        let ctx = Ctx::new(&self.path);
        let full = format!("{}/{name}", group_path.trim_end_matches('/'));
        if !self._file.link_exists(group_path) {
            return Ok(None);
        }
        let group = self._file.group(group_path).map_err(ctx.h5(format!("opening {group_path}")))?;
        if !group.link_exists(name) {
            return Ok(None);
        }
        let ds = group.dataset(name).map_err(ctx.h5(format!("opening {full}")))?;
        ctx.numbers(&ds, &full).map(Some)
    }

    /// `/labels`, if the file has them.
    pub fn labels(&self) -> Option<&[Fault]> {
        self.labels.as_deref()
    }

    /// `/ambient`: times, s, and air temperatures, deg C, if present.
    pub fn ambient(&self) -> Option<(&[f64], &[f64])> {
        self.ambient.as_ref().map(|(t, v)| (t.as_slice(), v.as_slice()))
    }

    /// `(nx, ny, K)` of `/field`, if present.
    pub fn field_dims(&self) -> Option<(usize, usize, usize)> {
        self.field.as_ref().map(|f| (f.nx, f.ny, f.time.len()))
    }

    /// `/field/time`, s, if present.
    pub fn field_times(&self) -> Option<&[f64]> {
        self.field.as_ref().map(|f| f.time.as_slice())
    }

    /// The whole `/field`: times, s, and temperatures, deg C, shape
    /// `[K, ny, nx]`; `None` if absent. For long runs prefer
    /// [`RecordingReader::read_field`].
    pub fn field(&self) -> Result<Option<FieldSeries>, RecordingError> {
        match &self.field {
            None => Ok(None),
            Some(f) => Ok(Some((f.time.clone(), self.read_field(0..f.time.len())?))),
        }
    }

    /// Rows `range` of `/field/temperature_c`, shape `[len, ny, nx]`, deg C.
    pub fn read_field(&self, range: Range<usize>) -> Result<Array3<f32>, RecordingError> {
        let Some(f) = &self.field else {
            return Err(RecordingError::Usage {
                path: self.path.clone(),
                what: "the file has no /field".into(),
            });
        };
        self.check_range("field", &range, f.time.len())?;
        let what = format!("reading /field/temperature_c[{}..{}]", range.start, range.end);
        f.data.read_slice::<f32, _, Ix3>(s![range, .., ..]).map_err(Ctx::new(&self.path).h5(what))
    }
}
