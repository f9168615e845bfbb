//! Errors of the circuit library.
//!
//! Every problem found in a circuit file carries the file's label and the 1-based line of the
//! offending text, so a user can jump straight to it; the [`Problem`] says what is wrong in a
//! form a caller can match.

use std::path::PathBuf;

/// What went wrong while loading, building or driving a circuit.
#[derive(Debug, thiserror::Error)]
pub enum CircuitError {
    /// The circuit file could not be read.
    #[error("cannot read circuit file {}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A bare circuit name is not one of the shipped circuits and no such file exists.
    #[error("no circuit named {name:?}: it is not a shipped circuit ({shipped}) and there is no file {}", tried.display())]
    NotFound {
        name: String,
        shipped: String,
        tried: PathBuf,
    },
    /// The file is not valid TOML or does not have the circuit file's shape.
    #[error("{file}:{line}:{column}: {message}")]
    Syntax {
        file: String,
        line: usize,
        column: usize,
        message: String,
    },
    /// The file parses but describes a circuit that cannot be built.
    #[error("{file}:{line}: {problem}")]
    Invalid {
        file: String,
        /// 1-based line of the offending text (0 for circuits made in memory).
        line: usize,
        problem: Box<Problem>,
    },
    /// A parameter override (from a scenario or a sweep) names a parameter the file lacks.
    #[error("{file}: the override of parameter {name:?} names no parameter of the circuit (it has: {known})")]
    UnknownOverride {
        file: String,
        name: String,
        known: String,
    },
}

impl CircuitError {
    /// The line the error points at, when it points at one.
    pub fn line(&self) -> Option<usize> {
        match self {
            CircuitError::Syntax { line, .. } | CircuitError::Invalid { line, .. } => Some(*line),
            _ => None,
        }
    }

    /// The problem, when the error is an invalid circuit.
    pub fn problem(&self) -> Option<&Problem> {
        match self {
            CircuitError::Invalid { problem, .. } => Some(problem),
            _ => None,
        }
    }
}

/// Why a parsed circuit file cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Problem {
    #[error(
        "node {name:?} has unknown kind {kind:?} (kinds: input, constant, neuron, delay, output, sensilla, clock, lif, spike_phase)"
    )]
    UnknownKind { name: String, kind: String },
    #[error("node name {name:?} is used twice (first at line {first_line})")]
    DuplicateNode { name: String, first_line: usize },
    #[error("edge name {name:?} is used twice (first at line {first_line}); give parallel edges distinct `name`s")]
    DuplicateEdge { name: String, first_line: usize },
    #[error("edge {edge:?} is dangling: its `{end}` end names no node ({name:?})")]
    DanglingEdge {
        edge: String,
        end: &'static str,
        name: String,
    },
    #[error(
        "the learning rule of edge {edge:?} names an unknown node {name:?} as its `{role}` factor"
    )]
    UnknownNode {
        edge: String,
        role: &'static str,
        name: String,
    },
    #[error("edge {edge:?} points into {kind} node {node:?}, which takes no inputs")]
    EdgeIntoSource {
        edge: String,
        kind: &'static str,
        node: String,
    },
    #[error("cycle without a delay: {}; put a delay node on it", path.join(" -> "))]
    Cycle { path: Vec<String> },
    #[error(
        "output node {node:?} names mode {mode:?}, which is not a command mode (modes: {known})"
    )]
    UnknownMode {
        node: String,
        mode: String,
        known: String,
    },
    #[error("output nodes {node:?} and {other:?} both drive mode {mode:?}")]
    DuplicateOutput {
        node: String,
        other: String,
        mode: String,
    },
    #[error("input node {node:?} names afferent {afferent:?}, which is not an afferent (afferents: {known})")]
    UnknownAfferent {
        node: String,
        afferent: String,
        known: String,
    },
    #[error("unknown parameter {name:?} (parameters: {known})")]
    UnknownParam { name: String, known: String },
    #[error("node {node:?} declares unit {declared:?} but {what} is in {actual:?}")]
    UnitMismatch {
        node: String,
        declared: String,
        what: String,
        actual: String,
    },
    #[error("node {node:?}: {kind} nodes need the field `{field}`")]
    MissingField {
        node: String,
        kind: &'static str,
        field: &'static str,
    },
    #[error("node {node:?}: the field `{field}` does not belong to {kind} nodes")]
    FieldNotAllowed {
        node: String,
        kind: &'static str,
        field: &'static str,
    },
    #[error("delay node {node:?} has no incoming edge")]
    DelayWithoutInput { node: String },
    #[error("{what}: {reason}")]
    BadValue { what: String, reason: String },
    #[error("edge {edge:?} is fixed and needs a `weight` (only plastic edges default to 0)")]
    MissingWeight { edge: String },
    #[error("unknown activation {name:?} (activations: linear, tanh, relu, sigmoid, clamp)")]
    UnknownActivation { name: String },
    #[error("unknown learning rule {rule:?} (rules: hebbian)")]
    UnknownRule { rule: String },
    #[error("sensilla node {node:?} names haltere {haltere:?} (halteres: left, right)")]
    UnknownHaltere { node: String, haltere: String },
    #[error("edge {edge:?}: {reason}")]
    BadSpikingEdge { edge: String, reason: String },
    #[error("the circuit has no nodes: a circuit file needs [[node]] tables, at least one of them an output node")]
    Empty,
    #[error("the circuit has no output node, so it would drive no command mode and the fly would fly uncontrolled; add an output node, or write `no_outputs = true` under [circuit] if that is meant")]
    NoOutputs,
    #[error("its snapshot can reach {bytes} bytes ({nodes} nodes, every number at its longest), more than the snapshot message holds ({limit} bytes), which the circuit process publishes for swaps and restarts: at most about {max_nodes} nodes of this kind")]
    SnapshotTooLarge {
        bytes: usize,
        limit: usize,
        nodes: usize,
        max_nodes: usize,
    },
    #[error(
        "spike_phase node {node:?} reads {neuron:?}, which is {what}; it must name a lif node"
    )]
    NotALif {
        node: String,
        neuron: String,
        what: String,
    },
}
