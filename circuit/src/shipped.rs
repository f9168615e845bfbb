//! The circuits shipped in `circuits/`, embedded in the crate, and how a circuit name resolves.
//!
//! A bare name (no directory, no extension) such as `pid-pitch` names a shipped circuit and
//! needs no file on disk; anything else is a path, taken relative to the caller's base
//! directory (a scenario's directory) unless absolute.

use crate::build::build;
use crate::engine::Circuit;
use crate::error::{CircuitError, Problem};
use crate::spec::{parse_reporting_all, Refused, Spec};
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
    (
        "pd-time-delayed-3axis-linear",
        include_str!("../../circuits/pd-time-delayed-3axis-linear.toml"),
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
    (
        "b1-reflex-yaw-silenced",
        include_str!("../../circuits/b1-reflex-yaw-silenced.toml"),
    ),
    (
        "b1-reflex-pitch",
        include_str!("../../circuits/b1-reflex-pitch.toml"),
    ),
    (
        "b1-reflex-pitch-silenced",
        include_str!("../../circuits/b1-reflex-pitch-silenced.toml"),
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
    let (spec, refused) = load_spec_reporting_all(file, base_dir)?;
    match refused.into_iter().next() {
        None => Ok(spec),
        Some(first) => Err(first.error),
    }
}

/// [`load_spec`], going on past a parameter, node or edge that is refused
/// ([`crate::spec::parse_reporting_all`]).
fn load_spec_reporting_all(
    file: &str,
    base_dir: &Path,
) -> Result<(Spec, Vec<Refused>), CircuitError> {
    if is_bare_name(file) {
        if let Some(text) = shipped(file) {
            return parse_reporting_all(text, &format!("circuits/{file}.toml"));
        }
    }
    let path = base_dir.join(file);
    match protocol::scenario::read_input_file(&path) {
        Ok(text) => parse_reporting_all(&text, &path.display().to_string()),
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
    if spec.nodes.is_empty() {
        return Err(whole(&spec, Problem::Empty));
    }
    let circuit = build(&spec, overrides)?;
    check_whole(&spec, &circuit)?;
    Ok(circuit)
}

/// A problem of the whole circuit, pointed at the file's first line.
fn whole(spec: &Spec, problem: Problem) -> CircuitError {
    CircuitError::Invalid {
        file: spec.source.clone(),
        line: 1,
        problem: Box::new(problem),
    }
}

/// What a built circuit must also be to fly: it drives a command mode (unless its file says
/// `no_outputs = true`), and its snapshot fits the snapshot message whatever values its state
/// takes (issue 32, items 6 and 7).
fn check_whole(spec: &Spec, circuit: &Circuit) -> Result<(), CircuitError> {
    if circuit.output_modes().is_empty() && !spec.no_outputs {
        return Err(whole(spec, Problem::NoOutputs));
    }
    let bytes = crate::snapshot::longest_text_bytes(&circuit.snapshot());
    let limit = protocol::control::MAX_SNAPSHOT_BYTES;
    if bytes > limit {
        let nodes = circuit.nodes().len();
        return Err(whole(
            spec,
            Problem::SnapshotTooLarge {
                bytes,
                limit,
                nodes,
                max_nodes: nodes * limit / bytes,
            },
        ));
    }
    Ok(())
}

/// Validates a circuit file on disk (or a shipped name) and returns its one-line summary, or
/// every problem it has, each with its file and line.
///
/// The circuit is built; at a problem, the node or edge it points at is set aside (a node with
/// the edges that name it) and the rest built again, so that one pass reports the problems of
/// every node and edge. A problem that only follows from what was set aside (it names a node
/// taken out) is not reported; a problem of the `[params]` table, of the file's syntax or of
/// its shape ends the search.
pub fn validate_file(path: &Path) -> Result<String, CircuitProblems> {
    // An empty base leaves a relative path relative to the working directory, as given.
    let circuit = load_reporting_all(&path.to_string_lossy(), Path::new(""), &BTreeMap::new())?;
    Ok(format!("{} OK: {}", circuit.source(), circuit.summary()))
}

/// [`load`], reporting every problem as [`validate_file`] does.
pub fn load_reporting_all(
    file: &str,
    base_dir: &Path,
    overrides: &BTreeMap<String, f64>,
) -> Result<Circuit, CircuitProblems> {
    let (mut spec, refused) =
        load_spec_reporting_all(file, base_dir).map_err(|e| CircuitProblems(vec![e]))?;
    if spec.nodes.is_empty() && refused.is_empty() {
        return Err(CircuitProblems(vec![whole(&spec, Problem::Empty)]));
    }
    let mut all = Vec::new();
    // Quoted, as messages name them: a later problem that names one only follows from it.
    let mut set_aside: Vec<String> = Vec::new();
    for r in refused {
        if let Some(n) = r.name {
            spec.edges.retain(|e| e.from.value != n && e.to.value != n);
            set_aside.push(format!("{n:?}"));
        }
        all.push(r.error);
    }
    while all.len() < MAX_REPORTED {
        let e = match build(&spec, overrides) {
            Ok(circuit) if all.is_empty() => {
                return match check_whole(&spec, &circuit) {
                    Ok(()) => Ok(circuit),
                    Err(e) => Err(CircuitProblems(vec![e])),
                }
            }
            Ok(_) => break,
            Err(e @ CircuitError::Invalid { .. }) => e,
            Err(e) => {
                all.push(e);
                break;
            }
        };
        let line = e.line();
        let text = e.to_string();
        if !set_aside.iter().any(|n| text.contains(n.as_str())) {
            all.push(e);
        }
        match line.and_then(|l| set_aside_item_at(&mut spec, l)) {
            Some(name) => set_aside.push(format!("{name:?}")),
            None => break,
        }
    }
    Err(CircuitProblems(all))
}

/// The most problems [`validate_file`] reports.
const MAX_REPORTED: usize = 100;

/// Takes out of `spec` the node or edge whose table holds `line` (a node with every edge that
/// names it) and returns its name; `None` when the line is not in a node's or an edge's table.
fn set_aside_item_at(spec: &mut Spec, line: usize) -> Option<String> {
    let node = spec
        .nodes
        .iter()
        .enumerate()
        .filter(|(_, n)| n.line <= line)
        .max_by_key(|(_, n)| n.line);
    let edge = spec
        .edges
        .iter()
        .enumerate()
        .filter(|(_, e)| e.line <= line)
        .max_by_key(|(_, e)| e.line);
    let param_after = |start: usize| spec.params.iter().any(|p| p.line > start && p.line <= line);
    match (node, edge) {
        (Some((i, n)), e) if e.is_none_or(|(_, e)| e.line < n.line) => {
            if param_after(n.line) {
                return None;
            }
            let name = spec.nodes.remove(i).name;
            spec.edges
                .retain(|e| e.from.value != name && e.to.value != name);
            Some(name)
        }
        (_, Some((i, e))) => {
            if param_after(e.line) {
                return None;
            }
            Some(spec.edges.remove(i).name)
        }
        _ => None,
    }
}

/// Every problem [`validate_file`] found, in the order found.
#[derive(Debug)]
pub struct CircuitProblems(pub Vec<CircuitError>);

impl std::fmt::Display for CircuitProblems {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0.as_slice() {
            [one] => write!(f, "{one}"),
            all => {
                write!(f, "{} problems:", all.len())?;
                for e in all {
                    write!(f, "\n  {e}")?;
                }
                Ok(())
            }
        }
    }
}

impl std::error::Error for CircuitProblems {}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each silenced variant of the three-axis `b1-reflex` differs from it only in the weights
    /// that drive the pair it silences (and its name and description), so a swap to it
    /// silences that pair and nothing else. This failed before `b1-reflex-yaw-silenced` had
    /// `W_CLK` restored: it zeroed MNb1's clock as well, so MNb1 fell silent with MNy.
    #[test]
    fn the_three_axis_silencings_silence_only_their_own_pair() {
        let params = |name: &str| -> BTreeMap<String, f64> {
            load_spec(name, Path::new("/nonexistent"))
                .unwrap()
                .params
                .into_iter()
                .map(|p| (p.name, p.value))
                .collect()
        };
        let full = params("b1-reflex");
        for (variant, drive) in [
            ("b1-reflex-silenced", ["W_CLK", "W_IPSI", "W_CONTRA"]),
            (
                "b1-reflex-yaw-silenced",
                ["W_YCLK", "W_YAW_IPSI", "W_YAW_CONTRA"],
            ),
        ] {
            let v = params(variant);
            assert_eq!(
                v.keys().collect::<Vec<_>>(),
                full.keys().collect::<Vec<_>>(),
                "{variant}"
            );
            for (k, x) in &v {
                if drive.contains(&k.as_str()) {
                    assert_eq!(*x, 0.0, "{variant}: {k} must be 0 to silence its pair");
                    assert_ne!(full[k], 0.0, "b1-reflex: {k}");
                } else {
                    assert_eq!(*x, full[k], "{variant}: {k} differs from b1-reflex's");
                }
            }
        }
    }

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
