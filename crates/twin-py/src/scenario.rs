//! Scenarios from Python: a file path or a dict in the TOML's shape,
//! `set` overrides as `--set key=value`, `grid` as `(nx, ny)`, all read by
//! `plate_io::load_scenario` (so the errors name file, line and key).

use crate::errors;
use plate_model::Scenario;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use std::path::{Path, PathBuf};

/// A Python value as TOML, through JSON (None has no TOML form).
fn to_toml(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<toml::Value> {
    let json: String = obj.py().import("json")?.call_method1("dumps", (obj,))?.extract()?;
    let value: serde_json::Value = serde_json::from_str(&json)
        .map_err(|e| errors::value_error(format!("{what}: not a TOML value: {e}")))?;
    toml::Value::try_from(&value).map_err(|e| errors::value_error(format!("{what}: not a TOML value: {e}")))
}

/// `set={"grid.nx": 60}` and `grid=(nx, ny)` as `--set` arguments.
pub fn overrides(set: Option<&Bound<'_, PyDict>>, grid: Option<(usize, usize)>) -> PyResult<Vec<String>> {
    let mut out = Vec::new();
    if let Some(set) = set {
        for (k, v) in set.iter() {
            let key: String =
                k.extract().map_err(|_| errors::value_error(format!("set: key {k} is not a string")))?;
            let value = to_toml(&v, &format!("set[{key:?}]"))?;
            out.push(format!("{key}={value}"));
        }
    }
    if let Some((nx, ny)) = grid {
        out.push(format!("grid.nx={nx}"));
        out.push(format!("grid.ny={ny}"));
    }
    Ok(out)
}

/// Loads `scenario` (a path, or a dict) with `overrides` on top.
pub fn load(scenario: &Bound<'_, PyAny>, overrides: &[String]) -> PyResult<Scenario> {
    if let Ok(dict) = scenario.cast::<PyDict>() {
        let table = to_toml(dict.as_any(), "scenario dict")?;
        let text = toml::to_string(&table)
            .map_err(|e| errors::value_error(format!("scenario dict: cannot be written as TOML: {e}")))?;
        // Relative paths in the dict (params_file, tables) are the caller's: from the working directory.
        let label = Path::new("<scenario dict>");
        let mut s = plate_io::load_scenario_text(label, &text, overrides).map_err(errors::scenario)?;
        if s.name == "<scenario dict>" {
            s.name = "scenario".into();
        }
        return Ok(s);
    }
    let path = path_arg(scenario, "scenario")?;
    plate_io::load_scenario(&path, overrides).map_err(errors::scenario)
}

/// A `str` or `os.PathLike` argument as a path.
pub fn path_arg(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<PathBuf> {
    if obj.is_instance_of::<PyString>() {
        return Ok(PathBuf::from(obj.extract::<String>()?));
    }
    obj.extract::<PathBuf>().map_err(|_| {
        errors::value_error(format!(
            "{what}: expected a path (str or os.PathLike){}, found {}",
            if what == "scenario" { " or a dict" } else { "" },
            obj.get_type().name().map(|n| n.to_string()).unwrap_or_default()
        ))
    })
}
