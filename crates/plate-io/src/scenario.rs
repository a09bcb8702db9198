//! Scenario and parameter files (TOML).
//!
//! A scenario is read in four steps, each with its own error: the TOML
//! syntax, an optional parameter file merged under it (`params_file`), the
//! command line's `--set key.path=value` overrides, and the schema (unknown
//! keys, wrong types), then every value is checked against what is allowed
//! ([`Scenario::validate`]). Errors name the file, the line and the key.

use plate_model::{CameraMapping, InputSpec, N_PATCHES, RigParams, Scenario, TableRow, ValidationError};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use toml_edit::{DocumentMut, ImDocument, Item, Table, Value};

/// Where a value came from, for error messages.
#[derive(Debug, Clone, PartialEq)]
pub enum Origin {
    /// A line of a file.
    File {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
    },
    /// A `--set` argument on the command line.
    Override(String),
    /// A default value (the key was not given).
    Default,
}

impl fmt::Display for Origin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Origin::File { path, line } => write!(f, "{}:{line}", path.display()),
            Origin::Override(arg) => write!(f, "--set {arg}"),
            Origin::Default => f.write_str("(default)"),
        }
    }
}

/// Why a scenario or parameter file could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// TOML syntax, an unknown key or a wrong type; the message holds the line.
    #[error("{}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message, with line, column and the offending text.
        message: String,
    },
    /// A `--set` argument that is not `key.path=value` or that does not fit.
    #[error("--set {arg}: {message}")]
    Override {
        /// The argument.
        arg: String,
        /// What is wrong.
        message: String,
    },
    /// A CSV table of commands that cannot be used.
    #[error("{}:{line}: {message}", path.display())]
    Table {
        /// The CSV file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// Values outside what is allowed, each with where it came from.
    #[error("{}", format_invalid(errors))]
    Invalid {
        /// Each bad value.
        errors: Vec<(Origin, ValidationError)>,
    },
}

fn format_invalid(errors: &[(Origin, ValidationError)]) -> String {
    errors.iter().map(|(o, e)| format!("{o}: {e}")).collect::<Vec<_>>().join("\n")
}

/// A parameter file: the physical sections of a scenario, plus how the
/// camera sees the plate. Calibration writes it; scenarios (`params_file`)
/// and the live runner read it.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParamsFile {
    /// The physical parameters.
    #[serde(flatten)]
    pub rig: RigParams,
    /// The camera mapping, when known (calibration copies the recording's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraMapping>,
    /// Free-form provenance (what produced the file), ignored on read.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<toml::Table>,
}

impl ParamsFile {
    /// Puts this file's rig (plate, material, losses, sink, patches) and
    /// camera mapping, when it has one, into `s`; the caller validates `s`.
    pub fn apply_to(&self, s: &mut Scenario) {
        let rig = self.rig.clone();
        s.plate = rig.plate;
        s.material = rig.material;
        s.losses = rig.losses;
        s.sink = rig.sink;
        s.patches = rig.patches;
        if let Some(m) = &self.camera {
            s.camera.set_mapping(m);
        }
    }
}

/// Reads a parameter file.
pub fn load_params(path: &Path) -> Result<ParamsFile, ScenarioError> {
    let text = read(path)?;
    // Check the sections against the scenario schema first: `flatten` would
    // otherwise accept unknown keys silently.
    let doc = parse_doc(path, &text)?;
    for (key, _) in doc.iter() {
        const ALLOWED: [&str; 8] =
            ["plate", "material", "losses", "sink", "patches", "camera", "provenance", "name"];
        if !ALLOWED.contains(&key) {
            let line = span_line(&text, doc.get(key).and_then(Item::span));
            return Err(ScenarioError::Parse {
                path: path.to_owned(),
                message: format!("line {line}: unknown section `{key}`; allowed: {}", ALLOWED.join(", ")),
            });
        }
    }
    let mut t: toml::Table = toml::from_str(&text).map_err(|e| parse_error(path, &e))?;
    t.remove("name");
    let camera_table = t.remove("camera");
    let mut pf: ParamsFile = t.try_into().map_err(|e: toml::de::Error| parse_error(path, &e))?;
    if let Some(c) = camera_table {
        pf.camera = Some(c.try_into().map_err(|e: toml::de::Error| parse_error(path, &e))?);
    }
    Ok(pf)
}

/// Writes a parameter file.
pub fn write_params(path: &Path, params: &ParamsFile) -> Result<(), ScenarioError> {
    let text = toml::to_string_pretty(params).map_err(|e| ScenarioError::Parse {
        path: path.to_owned(),
        message: format!("cannot serialize: {e}"),
    })?;
    std::fs::write(path, text).map_err(|source| ScenarioError::Read { path: path.to_owned(), source })
}

/// Reads, merges, overrides, deserializes and validates a scenario.
///
/// `overrides` are `key.path=value` strings (`--set`); the value is read as
/// a TOML value (`0.5`, `[1, 2]`, `"crank_nicolson"`), or as a string when
/// it is not one (`solver.method=bdf2`).
pub fn load_scenario(path: &Path, overrides: &[String]) -> Result<Scenario, ScenarioError> {
    let text = read(path)?;
    load_scenario_text(path, &text, overrides)
}

/// As [`load_scenario`], for a scenario's TOML text already in memory (one
/// built from a Python dict): `path` names it in error messages, and
/// relative paths in it (`params_file`, tables) resolve against its parent.
pub fn load_scenario_text(path: &Path, text: &str, overrides: &[String]) -> Result<Scenario, ScenarioError> {
    let text = text.to_owned();
    let own = parse_doc(path, &text)?;
    // The file alone must fit the schema: its errors then carry its own lines.
    let _: Scenario = toml::from_str(&text).map_err(|e| parse_error(path, &e))?;
    let dir = path.parent().unwrap_or(Path::new("."));

    let mut merged: DocumentMut =
        text.parse().map_err(|e: toml_edit::TomlError| parse_error_edit(path, &e))?;
    let mut params_src: Option<(PathBuf, String)> = None;
    if let Some(pf) = own.get("params_file").and_then(Item::as_str) {
        let ppath = dir.join(pf);
        load_params(&ppath)?; // reports the parameter file's own errors
        let ptext = read(&ppath)?;
        let mut base: DocumentMut =
            ptext.parse().map_err(|e: toml_edit::TomlError| parse_error_edit(&ppath, &e))?;
        base.remove("provenance");
        base.remove("name");
        merge_tables(base.as_table_mut(), merged.as_table());
        merged = base;
        params_src = Some((ppath, ptext));
    }
    for arg in overrides {
        apply_override(&mut merged, arg)?;
    }
    let mut scenario: Scenario =
        toml::from_str(&merged.to_string()).map_err(|e| ScenarioError::Override {
            arg: overrides.join(" "),
            message: format!("the overridden scenario does not fit the schema: {}", e.message()),
        })?;
    if scenario.name.is_empty() {
        scenario.name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    }
    for inp in &mut scenario.inputs {
        if let InputSpec::Table { file, rows } = inp {
            *rows = load_table(&dir.join(&*file))?;
        }
    }
    // A designed controller's file, relative to the scenario (parsed by plate-control).
    if let Some(ctl) = &mut scenario.controller
        && let Some(f) = &ctl.file
    {
        ctl.file_text = Some(read(&dir.join(f))?);
    }
    let errors = scenario.validate();
    if errors.is_empty() {
        return Ok(scenario);
    }
    let own_im = ImDocument::parse(text.clone()).ok();
    let params_im = params_src.as_ref().and_then(|(_, t)| ImDocument::parse(t.clone()).ok());
    let located = errors
        .into_iter()
        .map(|e| {
            let origin = locate(
                &e.key,
                overrides,
                path,
                &text,
                own_im.as_ref(),
                params_src.as_ref(),
                params_im.as_ref(),
            );
            (origin, e)
        })
        .collect();
    Err(ScenarioError::Invalid { errors: located })
}

fn locate(
    key: &str,
    overrides: &[String],
    path: &Path,
    text: &str,
    own: Option<&ImDocument<String>>,
    params: Option<&(PathBuf, String)>,
    params_doc: Option<&ImDocument<String>>,
) -> Origin {
    let root = key_root(key);
    if let Some(arg) = overrides.iter().rev().find(|a| {
        let k = a.split('=').next().unwrap_or("").trim();
        k == root || root.starts_with(&format!("{k}.")) || k.starts_with(&format!("{root}."))
    }) {
        return Origin::Override(arg.clone());
    }
    if let Some(span) = own.and_then(|d| find_span(d.as_item(), key)) {
        return Origin::File { path: path.to_owned(), line: span_line(text, Some(span)) };
    }
    if let (Some((ppath, ptext)), Some(d)) = (params, params_doc)
        && let Some(span) = find_span(d.as_item(), key)
    {
        return Origin::File { path: ppath.clone(), line: span_line(ptext, Some(span)) };
    }
    Origin::Default
}

/// `faults[2].channel` -> `faults`; `patches.gain_w[3]` -> `patches.gain_w`.
fn key_root(key: &str) -> &str {
    key.split('[').next().unwrap_or(key)
}

/// The span of the deepest item along a `a.b[3].c` key path.
fn find_span(root: &Item, key: &str) -> Option<Range<usize>> {
    let mut best = None;
    let mut cur = root;
    for part in key.split('.') {
        let part = part.split_whitespace().next().unwrap_or(part);
        let (name, idx) = match part.find('[') {
            Some(i) => (&part[..i], part[i + 1..].trim_end_matches(']').parse::<usize>().ok()),
            None => (part, None),
        };
        let Some(next) = cur.get(name) else { return best };
        cur = next;
        best = cur.span().or(best);
        if let Some(i) = idx {
            let Some(next) = cur.get(i) else { return best };
            cur = next;
            best = cur.span().or(best);
        }
    }
    best
}

fn span_line(text: &str, span: Option<Range<usize>>) -> usize {
    span.map_or(0, |s| text[..s.start.min(text.len())].matches('\n').count() + 1)
}

fn read(path: &Path) -> Result<String, ScenarioError> {
    std::fs::read_to_string(path).map_err(|source| ScenarioError::Read { path: path.to_owned(), source })
}

fn parse_doc(path: &Path, text: &str) -> Result<ImDocument<String>, ScenarioError> {
    ImDocument::parse(text.to_owned()).map_err(|e| parse_error_edit(path, &e))
}

fn parse_error(path: &Path, e: &toml::de::Error) -> ScenarioError {
    ScenarioError::Parse { path: path.to_owned(), message: e.to_string().trim_end().to_owned() }
}

fn parse_error_edit(path: &Path, e: &toml_edit::TomlError) -> ScenarioError {
    ScenarioError::Parse { path: path.to_owned(), message: e.to_string().trim_end().to_owned() }
}

/// Deep merge: tables merge key by key, everything else is replaced.
fn merge_tables(base: &mut Table, over: &Table) {
    for (k, v) in over.iter() {
        match (base.get_mut(k), v) {
            (Some(Item::Table(b)), Item::Table(o)) => merge_tables(b, o),
            (Some(Item::Value(Value::InlineTable(b))), Item::Value(Value::InlineTable(o))) => {
                let mut bt = b.clone().into_table();
                merge_tables(&mut bt, &o.clone().into_table());
                *base.get_mut(k).expect("present") = Item::Value(Value::InlineTable(bt.into_inline_table()));
            }
            _ => {
                base.insert(k, v.clone());
            }
        }
    }
}

fn apply_override(doc: &mut DocumentMut, arg: &str) -> Result<(), ScenarioError> {
    let err = |message: String| ScenarioError::Override { arg: arg.to_owned(), message };
    let (key, raw) = arg.split_once('=').ok_or_else(|| err("expected key.path=value".into()))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(str::is_empty) {
        return Err(err(format!("`{key}` is not a dotted key path like material.conductivity_w_per_m_k")));
    }
    let value: Value = raw.trim().parse().unwrap_or_else(|_| Value::from(raw.trim()));
    let parts: Vec<&str> = key.split('.').collect();
    let mut table = doc.as_table_mut();
    for part in &parts[..parts.len() - 1] {
        let entry = table.entry(part).or_insert_with(|| Item::Table(Table::new()));
        if let Item::Value(Value::InlineTable(t)) = entry {
            *entry = Item::Table(t.clone().into_table());
        }
        table =
            entry.as_table_mut().ok_or_else(|| err(format!("`{part}` is not a table in the scenario")))?;
    }
    table.insert(parts[parts.len() - 1], Item::Value(value));
    Ok(())
}

/// Reads a CSV table of commands: a header `t_s,u0,...,u15`, then rows.
pub fn load_table(path: &Path) -> Result<Vec<TableRow>, ScenarioError> {
    let text = read(path)?;
    let tab = |line: usize, message: String| ScenarioError::Table { path: path.to_owned(), line, message };
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#'));
    let (hline, header) =
        lines.next().ok_or_else(|| tab(1, "empty file; expected a header t_s,u0,...,u15".into()))?;
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let expected: Vec<String> =
        std::iter::once("t_s".to_string()).chain((0..N_PATCHES).map(|p| format!("u{p}"))).collect();
    if names != expected {
        return Err(tab(hline + 1, format!("header is `{header}`; expected `{}`", expected.join(","))));
    }
    let mut rows = Vec::new();
    for (k, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != N_PATCHES + 1 {
            return Err(tab(k + 1, format!("{} columns; expected 17 (t_s and u0..u15)", cells.len())));
        }
        let mut v = [0.0; N_PATCHES + 1];
        for (c, cell) in cells.iter().enumerate() {
            v[c] = cell
                .parse()
                .map_err(|_| tab(k + 1, format!("column {} is `{cell}`, not a number", names[c])))?;
        }
        if let Some(prev) = rows.last().map(|r: &TableRow| r.t_s)
            && v[0] < prev
        {
            return Err(tab(k + 1, format!("time {} s comes before the previous row's {prev} s", v[0])));
        }
        rows.push(TableRow { t_s: v[0], counts: std::array::from_fn(|p| v[p + 1]) });
    }
    Ok(rows)
}
