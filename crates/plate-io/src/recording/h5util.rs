//! Reading helpers that accept every storage the spec allows and turn every
//! failure into a [`RecordingError`] naming the file and the object.

use std::path::Path;

use hdf5::types::{FixedAscii, FixedUnicode, TypeDescriptor, VarLenAscii, VarLenUnicode};
use std::ops::Deref;

use hdf5::{Attribute, Container, Dataset, Group, Location};

use super::error::RecordingError;

/// Longest fixed-length string the reader accepts, bytes.
const MAX_FIXED_STRING: usize = 1024;

/// The file being read, for error messages.
#[derive(Clone, Copy)]
pub(crate) struct Ctx<'a> {
    pub path: &'a Path,
}

impl<'a> Ctx<'a> {
    pub fn new(path: &'a Path) -> Self {
        Ctx { path }
    }

    pub fn h5(self, context: impl Into<String>) -> impl FnOnce(hdf5::Error) -> RecordingError + 'a {
        let context = context.into();
        move |source| RecordingError::Hdf5 { path: self.path.to_owned(), context, source }
    }

    pub fn missing(self, object: impl Into<String>) -> RecordingError {
        RecordingError::Missing { path: self.path.to_owned(), object: object.into() }
    }

    pub fn invalid(
        self,
        object: impl Into<String>,
        found: impl Into<String>,
        allowed: impl Into<String>,
    ) -> RecordingError {
        RecordingError::Invalid {
            path: self.path.to_owned(),
            object: object.into(),
            found: found.into(),
            allowed: allowed.into(),
        }
    }

    /// Opens the group `name` of `parent` (full path `full`, for messages).
    /// `Ok(None)` if there is no such link.
    pub fn opt_group(self, parent: &Group, name: &str, full: &str) -> Result<Option<Group>, RecordingError> {
        if !parent.link_exists(name) {
            return Ok(None);
        }
        parent
            .group(name)
            .map(Some)
            .map_err(|e| self.invalid(full, format!("an object that is not a group ({e})"), "a group"))
    }

    /// Opens a required group.
    pub fn group(self, parent: &Group, name: &str, full: &str) -> Result<Group, RecordingError> {
        self.opt_group(parent, name, full)?.ok_or_else(|| self.missing(format!("group {full}")))
    }

    /// Opens the dataset `name` of `parent`; `Ok(None)` if there is no such link.
    pub fn opt_dataset(
        self,
        parent: &Group,
        name: &str,
        full: &str,
    ) -> Result<Option<Dataset>, RecordingError> {
        if !parent.link_exists(name) {
            return Ok(None);
        }
        parent
            .dataset(name)
            .map(Some)
            .map_err(|e| self.invalid(full, format!("an object that is not a dataset ({e})"), "a dataset"))
    }

    /// Opens a required dataset.
    pub fn dataset(self, parent: &Group, name: &str, full: &str) -> Result<Dataset, RecordingError> {
        self.opt_dataset(parent, name, full)?.ok_or_else(|| self.missing(format!("dataset {full}")))
    }

    /// Opens the attribute `name` of `loc` (described as `owner`); `Ok(None)` if absent.
    pub fn opt_attr(
        self,
        loc: &Location,
        name: &str,
        owner: &str,
    ) -> Result<Option<Attribute>, RecordingError> {
        let names = loc.attr_names().map_err(self.h5(format!("listing the attributes of {owner}")))?;
        if !names.iter().any(|n| n == name) {
            return Ok(None);
        }
        loc.attr(name).map(Some).map_err(self.h5(format!("opening attribute `{name}` of {owner}")))
    }

    /// Opens a required attribute.
    pub fn attr(self, loc: &Location, name: &str, owner: &str) -> Result<Attribute, RecordingError> {
        self.opt_attr(loc, name, owner)?.ok_or_else(|| self.missing(format!("attribute `{name}` of {owner}")))
    }

    /// Reads any integer or float dataset/attribute as f64 (HDF5 converts),
    /// with its shape.
    pub fn numbers<C: Deref<Target = Container>>(
        self,
        c: &C,
        object: &str,
    ) -> Result<(Vec<f64>, Vec<usize>), RecordingError> {
        match descriptor(c) {
            Ok(TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) | TypeDescriptor::Float(_)) => {}
            Ok(other) => {
                return Err(self.invalid(object, format!("type {other}"), "an integer or float type"));
            }
            Err(e) => {
                return Err(self.invalid(
                    object,
                    format!("an unsupported type ({e})"),
                    "an integer or float type",
                ));
            }
        }
        let shape = c.shape();
        let v = c.read_raw::<f64>().map_err(self.h5(format!("reading {object}")))?;
        Ok((v, shape))
    }

    /// Reads a string dataset/attribute of any string storage (fixed or
    /// variable length, ASCII or UTF-8), with its shape.
    pub fn strings<C: Deref<Target = Container>>(
        self,
        c: &C,
        object: &str,
    ) -> Result<(Vec<String>, Vec<usize>), RecordingError> {
        let allowed = "a string type (fixed or variable length, ASCII or UTF-8)";
        let desc =
            descriptor(c).map_err(|e| self.invalid(object, format!("an unsupported type ({e})"), allowed))?;
        let ctx = format!("reading {object}");
        let bytes: Vec<Vec<u8>> = match desc {
            TypeDescriptor::VarLenUnicode => c
                .read_raw::<VarLenUnicode>()
                .map_err(self.h5(ctx))?
                .iter()
                .map(|s| s.as_bytes().to_vec())
                .collect(),
            TypeDescriptor::VarLenAscii => c
                .read_raw::<VarLenAscii>()
                .map_err(self.h5(ctx))?
                .iter()
                .map(|s| s.as_bytes().to_vec())
                .collect(),
            TypeDescriptor::FixedAscii(n) | TypeDescriptor::FixedUnicode(n) if n > MAX_FIXED_STRING => {
                return Err(self.invalid(
                    object,
                    format!("a fixed-length string of {n} bytes"),
                    format!("fixed-length strings up to {MAX_FIXED_STRING} bytes, or variable length"),
                ));
            }
            TypeDescriptor::FixedAscii(_) => c
                .read_raw::<FixedAscii<MAX_FIXED_STRING>>()
                .map_err(self.h5(ctx))?
                .iter()
                .map(|s| s.as_bytes().to_vec())
                .collect(),
            TypeDescriptor::FixedUnicode(_) => c
                .read_raw::<FixedUnicode<MAX_FIXED_STRING>>()
                .map_err(self.h5(ctx))?
                .iter()
                .map(|s| s.as_bytes().to_vec())
                .collect(),
            other => return Err(self.invalid(object, format!("type {other}"), allowed)),
        };
        let strings = bytes
            .into_iter()
            .enumerate()
            .map(|(i, b)| {
                String::from_utf8(b).map_err(|e| {
                    self.invalid(
                        format!("{object}[{i}]"),
                        format!("bytes that are not UTF-8 ({e})"),
                        "UTF-8 text",
                    )
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok((strings, c.shape()))
    }

    /// A scalar number: a scalar dataspace or a single element.
    pub fn scalar_number<C: Deref<Target = Container>>(
        self,
        c: &C,
        object: &str,
    ) -> Result<f64, RecordingError> {
        let (v, shape) = self.numbers(c, object)?;
        match v.as_slice() {
            [x] => Ok(*x),
            _ => Err(self.invalid(object, format!("shape {shape:?}"), "a scalar")),
        }
    }

    /// A scalar integer within `min..=max`, stored as any integer or float type.
    pub fn scalar_int<C: Deref<Target = Container>>(
        self,
        c: &C,
        object: &str,
        min: i64,
        max: i64,
    ) -> Result<i64, RecordingError> {
        let x = self.scalar_number(c, object)?;
        int_in(x, min, max)
            .ok_or_else(|| self.invalid(object, x.to_string(), format!("an integer {min}..={max}")))
    }

    /// A scalar string.
    pub fn scalar_string<C: Deref<Target = Container>>(
        self,
        c: &C,
        object: &str,
    ) -> Result<String, RecordingError> {
        let (mut v, shape) = self.strings(c, object)?;
        match v.len() {
            1 => Ok(v.remove(0)),
            _ => Err(self.invalid(object, format!("shape {shape:?}"), "a single string")),
        }
    }

    /// A numeric array of exactly the given shape, in C order.
    pub fn fixed_array<C: Deref<Target = Container>>(
        self,
        c: &C,
        object: &str,
        shape: &[usize],
    ) -> Result<Vec<f64>, RecordingError> {
        let (v, found) = self.numbers(c, object)?;
        if found != shape {
            return Err(self.invalid(object, format!("shape {found:?}"), format!("shape {shape:?}")));
        }
        Ok(v)
    }

    /// A 1-D dataset's length, checking it is 1-D.
    pub fn len_1d(self, ds: &Dataset, object: &str) -> Result<usize, RecordingError> {
        match ds.shape().as_slice() {
            [n] => Ok(*n),
            s => Err(self.invalid(object, format!("shape {s:?}"), "a 1-D dataset")),
        }
    }
}

fn descriptor(c: &Container) -> hdf5::Result<TypeDescriptor> {
    c.dtype()?.to_descriptor()
}

/// True if the container's storage type is an unsigned integer of at most
/// 16 bits, whose values always fit u16 (the direct, conversion-only path).
pub(crate) fn fits_u16(c: &Container) -> bool {
    use hdf5::types::IntSize;
    matches!(descriptor(c), Ok(TypeDescriptor::Unsigned(IntSize::U1 | IntSize::U2)))
}

/// `x` as an integer if it is one and lies in `min..=max`.
pub(crate) fn int_in(x: f64, min: i64, max: i64) -> Option<i64> {
    // Every i64 bound used here is exactly representable as f64 (|bound| < 2^53).
    (x.is_finite() && x.fract() == 0.0 && x >= min as f64 && x <= max as f64).then_some(x as i64)
}
