//! The validating recording reader.

use std::io::{Read, Seek, SeekFrom};
use std::ops::Range;
use std::path::{Path, PathBuf};

use hdf5::types::{IntSize, TypeDescriptor};
use hdf5::{Dataset, Group};
use ndarray::{Array2, Array3, Ix3, s};
use plate_model::{Fault, FaultKind, N_PATCHES};

use super::error::RecordingError;
use super::h5util::{Ctx, fits_u16, int_in};
use super::meta::{CameraMeta, ParamValue, RecordingMeta, check_label, check_meta};
use super::schedule::CommandSchedule;
use super::{COMMAND_LIMIT_COUNTS, FORMAT_NAME, FORMAT_VERSION, counts_to_celsius};

/// Bytes of pixel data [`RecordingReader::read_pixel_series`] holds at once.
const PIXEL_BLOCK_BYTES: usize = 8 << 20;

/// The HDF5 signature, found at offset 0 or at 512 * 2^k (after a user block).
const HDF5_SIGNATURE: [u8; 8] = *b"\x89HDF\r\n\x1a\n";

/// The whole `/field`: times, s, and temperatures, deg C, `[K, ny, nx]`.
pub type FieldSeries = (Vec<f64>, Array3<f32>);

/// Times and values of a 1-D series.
type Series = (Vec<f64>, Vec<f64>);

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

fn pairs<const N: usize>(v: &[f64]) -> [[f64; 2]; N] {
    std::array::from_fn(|i| [v[2 * i], v[2 * i + 1]])
}

fn read_meta(ctx: Ctx, root: &Group) -> Result<RecordingMeta, RecordingError> {
    let rg = "the root group";
    let source = ctx.scalar_string(&ctx.attr(root, "source", rg)?, "root attribute `source`")?;
    let created = ctx.scalar_string(&ctx.attr(root, "created", rg)?, "root attribute `created`")?;
    let plate =
        ctx.fixed_array(&ctx.attr(root, "plate_size_m", rg)?, "root attribute `plate_size_m`", &[3])?;
    let centres = ctx.fixed_array(
        &ctx.attr(root, "patch_centres_m", rg)?,
        "root attribute `patch_centres_m`",
        &[16, 2],
    )?;
    let psize =
        ctx.fixed_array(&ctx.attr(root, "patch_size_m", rg)?, "root attribute `patch_size_m`", &[2])?;

    let camera = ctx.group(root, "camera", "/camera")?;
    let cg = "group /camera";
    let dim = |name: &str| -> Result<u32, RecordingError> {
        let obj = format!("attribute `{name}` of /camera");
        Ok(ctx.scalar_int(&ctx.attr(&camera, name, cg)?, &obj, 1, i64::from(u32::MAX))? as u32)
    };
    let width = dim("width")?;
    let height = dim("height")?;
    let corners = ctx.fixed_array(
        &ctx.attr(&camera, "plate_corners_px", cg)?,
        "attribute `plate_corners_px` of /camera",
        &[2, 2],
    )?;
    let points =
        ctx.fixed_array(&ctx.attr(&camera, "points_px", cg)?, "attribute `points_px` of /camera", &[16, 2])?;
    let noise_std_k = match ctx.opt_attr(&camera, "noise_std_k", cg)? {
        Some(a) => Some(ctx.scalar_number(&a, "attribute `noise_std_k` of /camera")?),
        None => None,
    };
    let params = match ctx.opt_group(root, "params", "/params")? {
        Some(g) => read_params(ctx, &g)?,
        None => Vec::new(),
    };
    Ok(RecordingMeta {
        source,
        created,
        plate_size_m: [plate[0], plate[1], plate[2]],
        patch_centres_m: pairs(&centres),
        patch_size_m: [psize[0], psize[1]],
        camera: CameraMeta {
            width,
            height,
            plate_corners_px: pairs(&corners),
            points_px: pairs(&points),
            noise_std_k,
        },
        params,
    })
}

/// `/params` attributes of the types [`ParamValue`] can hold; others
/// (compound, enum/bool, string arrays, ...) are skipped: they are the
/// producer's business and never an input.
fn read_params(ctx: Ctx, g: &Group) -> Result<Vec<(String, ParamValue)>, RecordingError> {
    let mut names = g.attr_names().map_err(ctx.h5("listing the attributes of /params"))?;
    names.sort();
    let mut out = Vec::with_capacity(names.len());
    for name in names {
        let attr = g.attr(&name).map_err(ctx.h5(format!("opening attribute `{name}` of /params")))?;
        let obj = format!("attribute `{name}` of /params");
        let Ok(desc) = attr.dtype().and_then(|t| t.to_descriptor()) else { continue };
        let scalar = attr.shape().is_empty();
        let value = match desc {
            TypeDescriptor::Integer(_) if scalar => {
                ParamValue::I64(attr.read_scalar::<i64>().map_err(ctx.h5(format!("reading {obj}")))?)
            }
            TypeDescriptor::Unsigned(size) if scalar => {
                let v = if size == IntSize::U8 {
                    let v = attr.read_scalar::<u64>().map_err(ctx.h5(format!("reading {obj}")))?;
                    match i64::try_from(v) {
                        Ok(v) => v,
                        Err(_) => continue,
                    }
                } else {
                    attr.read_scalar::<i64>().map_err(ctx.h5(format!("reading {obj}")))?
                };
                ParamValue::I64(v)
            }
            TypeDescriptor::Float(_) if scalar => ParamValue::F64(ctx.scalar_number(&attr, &obj)?),
            TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) | TypeDescriptor::Float(_) => {
                ParamValue::F64s(ctx.numbers(&attr, &obj)?.0)
            }
            TypeDescriptor::VarLenAscii
            | TypeDescriptor::VarLenUnicode
            | TypeDescriptor::FixedAscii(_)
            | TypeDescriptor::FixedUnicode(_)
                if scalar =>
            {
                match ctx.scalar_string(&attr, &obj) {
                    Ok(s) => ParamValue::Str(s),
                    Err(_) => continue,
                }
            }
            _ => continue,
        };
        out.push((name, value));
    }
    Ok(out)
}

/// A 1-D dataset of finite times; `len` if its length must match.
fn read_times(
    ctx: Ctx,
    g: &Group,
    name: &str,
    full: &str,
    len: Option<(usize, &str)>,
    ordered: bool,
) -> Result<Vec<f64>, RecordingError> {
    let ds = ctx.dataset(g, name, full)?;
    let obj = format!("dataset {full}");
    let n = ctx.len_1d(&ds, &obj)?;
    if let Some((want, of)) = len
        && n != want
    {
        return Err(ctx.invalid(&obj, format!("length {n}"), format!("length {want}, the length of {of}")));
    }
    let (t, _) = ctx.numbers(&ds, &obj)?;
    for (i, &x) in t.iter().enumerate() {
        if !x.is_finite() {
            return Err(ctx.invalid(format!("{obj}[{i}]"), x.to_string(), "a finite time (s)"));
        }
        if ordered && i > 0 && x < t[i - 1] {
            return Err(ctx.invalid(
                format!("{obj}[{i}]"),
                format!("{x} s, earlier than row {}'s {} s", i - 1, t[i - 1]),
                "rows in time order (non-decreasing times)",
            ));
        }
    }
    Ok(t)
}

/// A 1-D dataset of `n` integers within `min..=max`.
fn read_ints(
    ctx: Ctx,
    g: &Group,
    name: &str,
    full: &str,
    n: usize,
    of: &str,
    min: i64,
    max: i64,
) -> Result<Vec<i64>, RecordingError> {
    let ds = ctx.dataset(g, name, full)?;
    let obj = format!("dataset {full}");
    let len = ctx.len_1d(&ds, &obj)?;
    if len != n {
        return Err(ctx.invalid(&obj, format!("length {len}"), format!("length {n}, the length of {of}")));
    }
    let (v, _) = ctx.numbers(&ds, &obj)?;
    v.iter()
        .enumerate()
        .map(|(i, &x)| {
            int_in(x, min, max).ok_or_else(|| {
                ctx.invalid(format!("{obj}[{i}]"), x.to_string(), format!("an integer {min}..={max}"))
            })
        })
        .collect()
}

fn read_commands(ctx: Ctx, root: &Group) -> Result<CommandSchedule, RecordingError> {
    let g = ctx.group(root, "actuators", "/actuators")?;
    let ds = ctx.dataset(&g, "command", "/actuators/command")?;
    let obj = "dataset /actuators/command";
    let m = match ds.shape().as_slice() {
        [m, 16] => *m,
        s => return Err(ctx.invalid(obj, format!("shape {s:?}"), "shape [M, 16]")),
    };
    let time = read_times(ctx, &g, "time", "/actuators/time", Some((m, obj)), true)?;
    let (v, _) = ctx.numbers(&ds, obj)?;
    let limit = i64::from(COMMAND_LIMIT_COUNTS);
    let mut rows = Vec::with_capacity(m);
    for (i, chunk) in v.chunks_exact(N_PATCHES).enumerate() {
        let mut row = [0i16; N_PATCHES];
        for (ch, &x) in chunk.iter().enumerate() {
            row[ch] = int_in(x, -limit, limit).ok_or_else(|| {
                ctx.invalid(
                    format!("{obj} row {i} (t = {} s), channel {ch}", time[i]),
                    x.to_string(),
                    "an integer PWM command -4000..=4000",
                )
            })? as i16;
        }
        rows.push(row);
    }
    // Already checked above; `new` cannot fail here, but map its error anyway.
    CommandSchedule::new(time, rows).map_err(|e| ctx.invalid(obj, e.to_string(), "a valid schedule"))
}

fn read_ambient(ctx: Ctx, root: &Group) -> Result<Option<Series>, RecordingError> {
    let Some(g) = ctx.opt_group(root, "ambient", "/ambient")? else { return Ok(None) };
    let time = read_times(ctx, &g, "time", "/ambient/time", None, false)?;
    let ds = ctx.dataset(&g, "temperature_c", "/ambient/temperature_c")?;
    let obj = "dataset /ambient/temperature_c";
    let k = ctx.len_1d(&ds, obj)?;
    if k != time.len() {
        return Err(ctx.invalid(
            obj,
            format!("length {k}"),
            format!("length {}, the length of /ambient/time", time.len()),
        ));
    }
    Ok(Some((time, ctx.numbers(&ds, obj)?.0)))
}

fn read_labels(ctx: Ctx, root: &Group) -> Result<Option<Vec<Fault>>, RecordingError> {
    let Some(g) = ctx.opt_group(root, "labels", "/labels")? else { return Ok(None) };
    let kind_ds = ctx.dataset(&g, "kind", "/labels/kind")?;
    let k = ctx.len_1d(&kind_ds, "dataset /labels/kind")?;
    let (kinds, _) = ctx.strings(&kind_ds, "dataset /labels/kind")?;
    let of = "/labels/kind";
    let channel =
        read_ints(ctx, &g, "channel", "/labels/channel", k, of, i64::from(i32::MIN), i64::from(i32::MAX))?;
    let numbers = |name: &str| -> Result<Vec<f64>, RecordingError> {
        let full = format!("/labels/{name}");
        let ds = ctx.dataset(&g, name, &full)?;
        let obj = format!("dataset {full}");
        let n = ctx.len_1d(&ds, &obj)?;
        if n != k {
            return Err(ctx.invalid(&obj, format!("length {n}"), format!("length {k}, the length of {of}")));
        }
        Ok(ctx.numbers(&ds, &obj)?.0)
    };
    let t_start = numbers("t_start")?;
    let t_end = numbers("t_end")?;
    let magnitude = numbers("magnitude")?;
    let mut out = Vec::with_capacity(k);
    for (i, s) in kinds.iter().enumerate() {
        let kind: FaultKind = s.parse().map_err(|source| RecordingError::UnknownLabelKind {
            path: ctx.path.to_owned(),
            index: i,
            source,
        })?;
        let fault = Fault {
            kind,
            channel: channel[i] as i32,
            t_start_s: t_start[i],
            t_end_s: t_end[i],
            magnitude: magnitude[i],
        };
        check_label(i, &fault).map_err(|v| v.at(ctx.path))?;
        out.push(fault);
    }
    Ok(Some(out))
}

fn read_field_info(ctx: Ctx, root: &Group) -> Result<Option<Field>, RecordingError> {
    let Some(g) = ctx.opt_group(root, "field", "/field")? else { return Ok(None) };
    let dim = |name: &str| -> Result<usize, RecordingError> {
        let obj = format!("attribute `{name}` of /field");
        Ok(ctx.scalar_int(&ctx.attr(&g, name, "group /field")?, &obj, 1, i64::from(u32::MAX))? as usize)
    };
    let (nx, ny) = (dim("nx")?, dim("ny")?);
    let data = ctx.dataset(&g, "temperature_c", "/field/temperature_c")?;
    let obj = "dataset /field/temperature_c";
    let k = match data.shape().as_slice() {
        [k, y, x] if *y == ny && *x == nx => *k,
        s => {
            return Err(ctx.invalid(
                obj,
                format!("shape {s:?}"),
                format!("[K, ny, nx] = [K, {ny}, {nx}] (attributes of /field)"),
            ));
        }
    };
    match data.dtype().and_then(|t| t.to_descriptor()) {
        Ok(TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) | TypeDescriptor::Float(_)) => {}
        Ok(other) => return Err(ctx.invalid(obj, format!("type {other}"), "f32 (or another numeric type)")),
        Err(e) => return Err(ctx.invalid(obj, format!("an unsupported type ({e})"), "f32")),
    }
    let time = read_times(ctx, &g, "time", "/field/time", Some((k, obj)), false)?;
    Ok(Some(Field { data, time, nx, ny }))
}
