//! Reading each group of a recording with the spec's checks: the root
//! and `/camera` attributes, `/params`, times, `/actuators`, `/ambient`,
//! `/labels` and `/field`'s shape.

use hdf5::Group;
use hdf5::types::{IntSize, TypeDescriptor};
use plate_model::{Fault, FaultKind, N_PATCHES};

use super::super::COMMAND_LIMIT_COUNTS;
use super::super::error::RecordingError;
use super::super::h5util::{Ctx, int_in};
use super::super::meta::{CameraMeta, ParamValue, RecordingMeta, check_label};
use super::super::schedule::CommandSchedule;
use super::{Field, Series};

fn pairs<const N: usize>(v: &[f64]) -> [[f64; 2]; N] {
    std::array::from_fn(|i| [v[2 * i], v[2 * i + 1]])
}

pub(super) fn read_meta(ctx: Ctx, root: &Group) -> Result<RecordingMeta, RecordingError> {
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
pub(super) fn read_params(ctx: Ctx, g: &Group) -> Result<Vec<(String, ParamValue)>, RecordingError> {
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
pub(super) fn read_times(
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
pub(super) fn read_ints(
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

pub(super) fn read_commands(ctx: Ctx, root: &Group) -> Result<CommandSchedule, RecordingError> {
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

pub(super) fn read_ambient(ctx: Ctx, root: &Group) -> Result<Option<Series>, RecordingError> {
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

pub(super) fn read_labels(ctx: Ctx, root: &Group) -> Result<Option<Vec<Fault>>, RecordingError> {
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

pub(super) fn read_field_info(ctx: Ctx, root: &Group) -> Result<Option<Field>, RecordingError> {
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
