//! The circuits shipped in `circuits/`, embedded in the crate, and how a circuit name resolves.
//!
//! A bare name (no directory, no extension) such as `pid-pitch` names a shipped circuit and
//! needs no file on disk; anything else is a path, taken relative to the caller's base
//! directory (a scenario's directory) unless absolute.

use crate::build::build;
use crate::engine::Circuit;
use crate::error::{CircuitError, Problem};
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

/// Resolves, parses, validates and builds a circuit with parameter overrides. Beyond what
/// [`build`] checks, a file must have nodes, an output node (unless `[circuit] no_outputs =
/// true` says it means to drive none), and a snapshot the circuit process can publish.
pub fn load(
    file: &str,
    base_dir: &Path,
    overrides: &BTreeMap<String, f64>,
) -> Result<Circuit, CircuitError> {
    let spec = load_spec(file, base_dir)?;
    let whole = |problem: Problem| CircuitError::Invalid {
        file: spec.source.clone(),
        line: 1,
        problem: Box::new(problem),
    };
    if spec.nodes.is_empty() {
        return Err(whole(Problem::Empty));
    }
    let circuit = build(&spec, overrides)?;
    if circuit.output_modes().is_empty() && !spec.no_outputs {
        return Err(whole(Problem::NoOutputs));
    }
    let bytes = crate::snapshot::longest_text_bytes(&circuit.snapshot());
    let limit = protocol::control::MAX_SNAPSHOT_BYTES;
    if bytes > limit {
        let nodes = circuit.nodes().len();
        return Err(whole(Problem::SnapshotTooLarge {
            bytes,
            limit,
            nodes,
            max_nodes: nodes * limit / bytes,
        }));
    }
    Ok(circuit)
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

    fn load_text(name: &str, text: &str) -> Result<Circuit, CircuitError> {
        let dir = std::env::temp_dir().join(format!("flyloop-shipped-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(name), text).unwrap();
        load(name, &dir, &BTreeMap::new())
    }

    const READS_PITCH: &str =
        "[[node]]\nname = \"q\"\nkind = \"input\"\nafferent = \"pitch_rad\"\n";

    /// Issue 32, item 7: an empty circuit and one with no output node flew the fly uncontrolled.
    #[test]
    fn a_circuit_without_nodes_or_outputs_is_refused_unless_it_says_so() {
        let e = load_text("empty.toml", "[circuit]\nname = \"empty\"\n").unwrap_err();
        assert_eq!(e.problem(), Some(&Problem::Empty), "{e}");
        assert!(
            e.to_string().starts_with("empty.toml") || e.to_string().contains("empty.toml:1:"),
            "{e}"
        );
        let e = load_text("none.toml", READS_PITCH).unwrap_err();
        assert_eq!(e.problem(), Some(&Problem::NoOutputs), "{e}");
        assert!(e.to_string().contains("no_outputs = true"), "{e}");
        let meant = format!("[circuit]\nno_outputs = true\n{READS_PITCH}");
        let c = load_text("meant.toml", &meant).unwrap();
        assert!(c.output_modes().is_empty());
    }

    /// Issue 32, item 6: a circuit whose snapshot outgrows the snapshot message passed
    /// validation and died in the circuit process.
    #[test]
    fn a_circuit_whose_snapshot_cannot_fit_its_message_is_refused() {
        let text = |n: usize| {
            let mut t = String::new();
            for i in 0..n {
                t.push_str(&format!(
                    "[[node]]\nname = \"c{i}\"\nkind = \"constant\"\nvalue = 0.5\n"
                ));
            }
            t + "[[node]]\nname = \"u\"\nkind = \"output\"\nmode = \"stroke_offset\"\n[[edge]]\nfrom = \"c0\"\nto = \"u\"\nweight = 1.0\n"
        };
        let e = load_text("wide.toml", &text(3000)).unwrap_err();
        match e.problem() {
            Some(Problem::SnapshotTooLarge {
                bytes,
                limit,
                nodes,
                max_nodes,
            }) => {
                assert_eq!(*limit, protocol::control::MAX_SNAPSHOT_BYTES);
                assert!(
                    *bytes > *limit && *nodes == 3001 && *max_nodes < 3001,
                    "{e}"
                );
            }
            _ => panic!("{e}"),
        }
        // What is accepted fits whatever values its state takes.
        let c = load_text("narrow.toml", &text(300)).unwrap();
        let longest = crate::snapshot::longest_text_bytes(&c.snapshot());
        assert!(longest <= protocol::control::MAX_SNAPSHOT_BYTES);
        assert!(longest > serde_json::to_string(&c.snapshot()).unwrap().len());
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
