//! ARCHITECTURE.md's "Dependencies point one way" line against the Cargo
//! manifests: every workspace dependency edge of the members' manifests
//! (`crates/*/Cargo.toml`, `benches/Cargo.toml`)
//! (normal and dev) must be in the line, and every edge of the line in a
//! manifest. The line names crates without their `plate-`/`twin-` prefix
//! and lists, per crate, its direct workspace dependencies, `(tests)`
//! marking a dev-only one.

use plate_test_kit::root;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// One dependency edge: (dependent, dependency, dev-only), short names.
type Edge = (String, String, bool);

/// The name the line uses for a crate.
fn short(name: &str) -> &str {
    name.strip_prefix("plate-").or_else(|| name.strip_prefix("twin-")).unwrap_or(name)
}

/// The manifests of the workspace's members (`workspace.members` of the
/// root Cargo.toml: directories, or `dir/*` for each directory under one).
fn member_manifests(root: &Path) -> Vec<PathBuf> {
    let text = std::fs::read_to_string(root.join("Cargo.toml")).expect("the root Cargo.toml is readable");
    let table: toml::Table = toml::from_str(&text).expect("the root Cargo.toml parses");
    let members = table["workspace"]["members"].as_array().expect("workspace.members is a list");
    let mut out = Vec::new();
    for m in members.iter().map(|m| m.as_str().expect("a member is a string")) {
        match m.strip_suffix("/*") {
            Some(dir) => {
                for entry in std::fs::read_dir(root.join(dir)).unwrap_or_else(|e| panic!("{dir}/: {e}")) {
                    out.push(entry.expect("a directory entry").path().join("Cargo.toml"));
                }
            }
            None => out.push(root.join(m).join("Cargo.toml")),
        }
    }
    out
}

/// Workspace crates by package name, and their edges from the manifests.
fn manifest_edges(root: &Path) -> (BTreeSet<String>, BTreeSet<Edge>) {
    let mut manifests = BTreeMap::new();
    for path in member_manifests(root) {
        let Ok(text) = std::fs::read_to_string(&path) else { continue };
        let table: toml::Table = toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let name =
            table["package"]["name"].as_str().unwrap_or_else(|| panic!("{}: package.name", path.display()));
        manifests.insert(name.to_string(), table);
    }
    let crates: BTreeSet<String> = manifests.keys().map(|n| short(n).to_string()).collect();
    let mut edges = BTreeSet::new();
    for (name, table) in &manifests {
        for (section, dev) in [("dependencies", false), ("dev-dependencies", true)] {
            let Some(deps) = table.get(section).and_then(|d| d.as_table()) else { continue };
            for dep in deps.keys().filter(|d| manifests.contains_key(*d)) {
                edges.insert((short(name).to_string(), short(dep).to_string(), dev));
            }
        }
    }
    (crates, edges)
}

/// Parses the line: `Dependencies point one way ...: a → b, c (tests); ...;
/// x and y depend on no workspace crate.` Returns the crates it speaks of
/// and its edges.
fn parse_line(line: &str) -> Result<(BTreeSet<String>, BTreeSet<Edge>), String> {
    let body = line.split_once(':').ok_or("no ':' after the line's lead")?.1;
    let mut crates = BTreeSet::new();
    let mut edges = BTreeSet::new();
    for clause in body.trim().trim_end_matches('.').split(';').map(str::trim) {
        if let Some((from, deps)) = clause.split_once('→') {
            let from = from.trim().trim_matches('`').to_string();
            if !crates.insert(from.clone()) {
                return Err(format!("crate `{from}` has two clauses"));
            }
            for dep in deps.split(',').map(str::trim) {
                let (dep, dev) = match dep.strip_suffix("(tests)") {
                    Some(d) => (d.trim(), true),
                    None => (dep, false),
                };
                edges.insert((from.clone(), dep.trim_matches('`').to_string(), dev));
            }
        } else if let Some(names) = clause.strip_suffix("depend on no workspace crate") {
            for n in names.split(" and ").flat_map(|n| n.split(',')).map(|n| n.trim().trim_matches('`')) {
                if !n.is_empty() && !crates.insert(n.to_string()) {
                    return Err(format!("crate `{n}` has two clauses"));
                }
            }
        } else {
            return Err(format!(
                "clause `{clause}`: expected `crate → dep, dep (tests)` or `a and b depend on no workspace crate`"
            ));
        }
    }
    Ok((crates, edges))
}

/// Every disagreement between the line and the manifests, one message each.
fn differences(line: &str, root: &Path) -> Vec<String> {
    let (line_crates, line_edges) = match parse_line(line) {
        Ok(p) => p,
        Err(e) => return vec![format!("ARCHITECTURE.md's dependency line does not parse: {e}")],
    };
    let (crates, edges) = manifest_edges(root);
    let kind = |dev: bool| if dev { "dev-dependency" } else { "dependency" };
    let mut out = Vec::new();
    for c in crates.difference(&line_crates) {
        out.push(format!(
            "crate `{c}` (a workspace member) has no clause in ARCHITECTURE.md's dependency line"
        ));
    }
    for c in line_crates.difference(&crates) {
        out.push(format!("ARCHITECTURE.md's dependency line names `{c}`, which is no workspace member"));
    }
    for (a, b, dev) in edges.difference(&line_edges) {
        out.push(format!(
            "missing from ARCHITECTURE.md's line: `{a}` has `{b}` as a {} in its Cargo.toml",
            kind(*dev)
        ));
    }
    for (a, b, dev) in line_edges.difference(&edges) {
        out.push(format!(
            "extra in ARCHITECTURE.md's line: `{a}` has no {} on `{b}` in its Cargo.toml",
            kind(*dev)
        ));
    }
    out
}

fn architecture_line() -> String {
    let path = root().join("ARCHITECTURE.md");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let lines: Vec<&str> = text.lines().filter(|l| l.starts_with("Dependencies point one way")).collect();
    assert_eq!(lines.len(), 1, "ARCHITECTURE.md: expected one line starting `Dependencies point one way`");
    lines[0].to_string()
}

#[test]
fn the_dependency_line_of_architecture_md_is_the_manifests() {
    let diff = differences(&architecture_line(), &root());
    assert!(diff.is_empty(), "ARCHITECTURE.md and the manifests disagree:\n{}", diff.join("\n"));
}

#[test]
fn a_line_with_an_edge_too_many_or_too_few_is_reported_by_name() {
    let line = architecture_line();
    // An edge the manifests lack (sim on live) and one dropped (calib's dev edge on sim).
    let wrong = line.replacen("sim →", "sim → live,", 1).replacen(", sim (tests)", "", 1);
    assert_ne!(wrong, line, "the line has the clauses this test edits");
    let diff = differences(&wrong, &root());
    assert!(
        diff.iter().any(|d| d.starts_with("extra") && d.contains("`sim` has no dependency on `live`")),
        "{diff:?}"
    );
    assert!(
        diff.iter().any(|d| d.starts_with("missing") && d.contains("`sim` as a dev-dependency")),
        "{diff:?}"
    );
    assert_eq!(diff.len(), 2, "{diff:?}");
}

#[test]
fn a_clause_that_is_no_edge_list_does_not_parse() {
    assert!(parse_line("Dependencies point one way: model ← solver").is_err());
    assert!(parse_line("Dependencies point one way: sim → model; sim → solver").is_err());
}
