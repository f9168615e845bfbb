//! The circuits shipped in `circuits/`, embedded in the crate, and how a circuit name resolves.
//!
//! A bare name (no directory, no extension) such as `pid-pitch` names a shipped circuit and
//! needs no file on disk; anything else is a path, taken relative to the caller's base
//! directory (a scenario's directory) unless absolute.

use crate::build::build;
use crate::engine::Circuit;
use crate::error::CircuitError;
use crate::spec::{parse, Spec};
use std::collections::BTreeMap;
use std::path::Path;

/// The shipped circuits: name and file text.
pub const SHIPPED: &[(&str, &str)] = &[
    ("pid-pitch", include_str!("../../circuits/pid-pitch.toml")),
    (
        "pd-time-delayed",
        include_str!("../../circuits/pd-time-delayed.toml"),
    ),
    ("pid-3axis", include_str!("../../circuits/pid-3axis.toml")),
    (
        "pd-time-delayed-3axis",
        include_str!("../../circuits/pd-time-delayed-3axis.toml"),
    ),
    ("b1-reflex", include_str!("../../circuits/b1-reflex.toml")),
    (
        "b1-reflex-silenced",
        include_str!("../../circuits/b1-reflex-silenced.toml"),
    ),
    (
        "b1-reflex-unilateral",
        include_str!("../../circuits/b1-reflex-unilateral.toml"),
    ),
];

/// The text of a shipped circuit.
pub fn shipped(name: &str) -> Option<&'static str> {
    SHIPPED.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// Names of the shipped circuits.
pub fn shipped_names() -> Vec<&'static str> {
    SHIPPED.iter().map(|(n, _)| *n).collect()
}

fn is_bare_name(file: &str) -> bool {
    let p = Path::new(file);
    p.components().count() == 1 && p.extension().is_none() && !file.is_empty()
}

/// Resolves `file` (a shipped name or a path relative to `base_dir`) and parses it.
pub fn load_spec(file: &str, base_dir: &Path) -> Result<Spec, CircuitError> {
    if is_bare_name(file) {
        if let Some(text) = shipped(file) {
            return parse(text, &format!("circuits/{file}.toml"));
        }
    }
    let path = base_dir.join(file);
    match std::fs::read_to_string(&path) {
        Ok(text) => parse(&text, &path.display().to_string()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound && is_bare_name(file) => {
            Err(CircuitError::NotFound {
                name: file.to_string(),
                shipped: shipped_names().join(", "),
                tried: path,
            })
        }
        Err(source) => Err(CircuitError::Io { path, source }),
    }
}

/// Resolves, parses, validates and builds a circuit with parameter overrides.
pub fn load(
    file: &str,
    base_dir: &Path,
    overrides: &BTreeMap<String, f64>,
) -> Result<Circuit, CircuitError> {
    build(&load_spec(file, base_dir)?, overrides)
}

/// Validates a circuit file on disk (or a shipped name) and returns its one-line summary.
pub fn validate_file(path: &Path) -> Result<String, CircuitError> {
    let file = path.to_string_lossy();
    // An empty base leaves a relative path relative to the working directory, as given.
    let circuit = load(&file, Path::new(""), &BTreeMap::new())?;
    Ok(format!("{} OK: {}", circuit.source(), circuit.summary()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_circuit_builds() {
        for name in shipped_names() {
            let c = load(name, Path::new("/nonexistent"), &BTreeMap::new())
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(c.name(), name);
            assert!(!c.output_modes().is_empty());
        }
    }

    #[test]
    fn an_unknown_bare_name_lists_the_shipped_ones() {
        let e = load_spec("pid-warp", Path::new("/nonexistent"))
            .expect_err("no such circuit")
            .to_string();
        assert!(e.contains("pid-pitch"), "{e}");
        assert!(e.contains("pid-warp"), "{e}");
    }

    #[test]
    fn a_path_resolves_against_the_base_dir() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
        let spec = load_spec("good.toml", &dir).expect("fixture parses");
        assert_eq!(spec.name, "good");
        assert!(spec.source.ends_with("good.toml"));
    }
}
