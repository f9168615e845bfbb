//! The circuit file format and its parsed, line-annotated form ([`Spec`]).
//!
//! A circuit file is TOML:
//!
//! ```toml
//! [circuit]
//! name = "p-pitch"
//! description = "proportional pitch control"
//!
//! [params]
//! K_P = -0.3          # gains are named here; edges and constants refer to them by name
//!
//! [[node]]
//! name = "pitch"
//! kind = "input"
//! afferent = "pitch_rad"   # a name from protocol::sensors_to_circuit::Afferent
//!
//! [[node]]
//! name = "u"
//! kind = "output"
//! mode = "stroke_offset"   # a name from protocol::modes::Mode
//! unit = "rad"             # optional; checked against the mode's unit
//!
//! [[edge]]
//! from = "pitch"
//! to = "u"
//! weight = "K_P"           # a number, a parameter name, or "-NAME" for its negative
//! ```
//!
//! Node kinds and their fields:
//! - `input`: `afferent` (required), `unit` (optional, checked against the afferent's unit);
//!   takes no edges in.
//! - `constant`: `value` (number or parameter); takes no edges in.
//! - `neuron`: `activation` (optional, default `linear`; also `tanh`, `relu`, `sigmoid`
//!   (logistic), `clamp` with `min` and `max`).
//! - `delay`: `steps` (an integer >= 1, or a parameter holding one): its value is the weighted
//!   sum of its inputs `steps` updates ago. Delays are what make a cycle legal.
//! - `output`: `mode` (required), `unit` (optional), `activation` as for neurons.
//!
//! Spiking kinds (updated at every integration step of the sim, between measurements; see
//! [`crate::spiking`]):
//! - `sensilla`: the spikes of haltere sensilla, `haltere = "left"` or `"right"`, `field`
//!   (optional: one field of the sensilla file by index; default every field); takes no edges
//!   in. Its activity in an update is the number of its spikes since the last update.
//! - `clock`: the wingbeat-phase clock, `phase` (optional, default 0): at every step
//!   `frac(wingbeat_phase - phase)`, a ramp from 0 to 1 over each wingbeat; takes no edges in.
//! - `lif`: a leaky integrate-and-fire neuron, `tau_ms`, `threshold` (required), `rest` and
//!   `reset` (default 0), `refractory_steps` (default 0), `once_per_wingbeat` (default false:
//!   with true it fires at most once in each wingbeat cycle starting at wingbeat phase `phase`,
//!   default 0, and stays at `reset` from its spike to the cycle's end). Edges in from `sensilla` and `lif` nodes are synapses (a spike adds the weight
//!   to the membrane `delay_steps` steps later, default 1); edges in from `clock` and
//!   `constant` nodes are input currents. Its activity in an update is the number of its spikes
//!   since the last update.
//! - `spike_phase`: reads the `lif` node named in `neuron`: the wingbeat phase of its last spike
//!   minus `reference` (default 0), wrapped into [-0.5, 0.5) cycles, while that spike is less than
//!   one wingbeat old; 0 when the neuron has not fired for a wingbeat (a silent motor neuron
//!   leaves its muscle at the tonic baseline). Takes no edges in.
//!
//! Edges: `from`, `to`, `weight` (required for fixed edges; the initial weight of plastic
//! edges, default 0), `name` (optional; default `"from->to"`, needed to tell parallel edges
//! apart), and for plastic edges a `learn` table:
//! `learn = { rule = "hebbian", eta = 1.0, pre = "a", post = "b", w_min = -1.0, w_max = 1.0 }`:
//! after every update `w += eta * x_pre * x_post` (Hopfield 1982), then clamped to
//! `[w_min, w_max]` if given. `pre` and `post` default to the edge's own `from` and `to`; naming
//! other nodes lets the product of two other activities (for instance a tonic unit and an
//! error) drive the synapse, which is how a weight becomes the running integral of an error.

use crate::error::{CircuitError, Problem};
use serde::Deserialize;
use std::collections::{BTreeMap, HashMap};
use toml::Spanned;

/// A value with the 1-based line it was written on (0 for values made in memory).
#[derive(Debug, Clone, PartialEq)]
pub struct Located<T> {
    pub value: T,
    pub line: usize,
}

impl<T> Located<T> {
    pub fn new(value: T, line: usize) -> Self {
        Self { value, line }
    }
}

/// A number in a circuit file: a literal or a reference to a `[params]` entry.
#[derive(Debug, Clone, PartialEq)]
pub enum Quantity {
    Number(f64),
    /// `"NAME"`, or `"-NAME"` with `negate`.
    Param {
        name: String,
        negate: bool,
    },
}

/// How a neuron or output turns its summed input into its activity.
#[derive(Debug, Clone, PartialEq)]
pub enum ActivationSpec {
    Linear,
    Tanh,
    Relu,
    /// The logistic function `1 / (1 + exp(-x))`.
    Sigmoid,
    /// `x` limited to `[min, max]`.
    Clamp {
        min: Located<Quantity>,
        max: Located<Quantity>,
    },
}

/// A node kind with its fields.
#[derive(Debug, Clone, PartialEq)]
pub enum KindSpec {
    Input {
        afferent: Located<String>,
        unit: Option<Located<String>>,
    },
    Constant {
        value: Located<Quantity>,
    },
    Neuron {
        activation: ActivationSpec,
    },
    Delay {
        steps: Located<Quantity>,
    },
    Output {
        mode: Located<String>,
        unit: Option<Located<String>>,
        activation: ActivationSpec,
    },
    Sensilla {
        haltere: Located<String>,
        field: Option<Located<Quantity>>,
    },
    Clock {
        phase: Option<Located<Quantity>>,
    },
    Lif {
        tau_ms: Located<Quantity>,
        threshold: Located<Quantity>,
        rest: Option<Located<Quantity>>,
        reset: Option<Located<Quantity>>,
        refractory_steps: Option<Located<Quantity>>,
        once_per_wingbeat: bool,
        phase: Option<Located<Quantity>>,
    },
    SpikePhase {
        neuron: Located<String>,
        reference: Option<Located<Quantity>>,
    },
}

impl KindSpec {
    /// The kind's name as written in files.
    pub fn name(&self) -> &'static str {
        match self {
            KindSpec::Input { .. } => "input",
            KindSpec::Constant { .. } => "constant",
            KindSpec::Neuron { .. } => "neuron",
            KindSpec::Delay { .. } => "delay",
            KindSpec::Output { .. } => "output",
            KindSpec::Sensilla { .. } => "sensilla",
            KindSpec::Clock { .. } => "clock",
            KindSpec::Lif { .. } => "lif",
            KindSpec::SpikePhase { .. } => "spike_phase",
        }
    }
}

/// One node of a circuit.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeSpec {
    pub name: String,
    /// Line of the node's name.
    pub line: usize,
    pub kind: KindSpec,
}

/// The learning rule of a plastic edge (Hebbian, Hopfield 1982).
#[derive(Debug, Clone, PartialEq)]
pub struct LearnSpec {
    pub line: usize,
    /// Learning rate per update.
    pub eta: Located<Quantity>,
    /// First factor of the product; default: the edge's source.
    pub pre: Option<Located<String>>,
    /// Second factor of the product; default: the edge's target.
    pub post: Option<Located<String>>,
    pub w_min: Option<Located<Quantity>>,
    pub w_max: Option<Located<Quantity>>,
}

/// One weighted edge.
#[derive(Debug, Clone, PartialEq)]
pub struct EdgeSpec {
    /// Explicit name, or `"from->to"`.
    pub name: String,
    /// Line of the edge's `from`.
    pub line: usize,
    pub from: Located<String>,
    pub to: Located<String>,
    /// The (initial) weight; `None` only for plastic edges (initial weight 0).
    pub weight: Option<Located<Quantity>>,
    pub learn: Option<LearnSpec>,
    /// Synaptic delay in integration steps (synapses into `lif` nodes only).
    pub delay_steps: Option<Located<Quantity>>,
}

/// A named parameter of the `[params]` table.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamSpec {
    pub name: String,
    pub value: f64,
    pub line: usize,
}

/// A parsed circuit file. It is not yet checked for meaning (names, cycles, modes): building
/// it into a [`crate::Circuit`] does that.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Spec {
    /// The circuit's name (`[circuit] name`, or the file's stem).
    pub name: String,
    pub description: String,
    /// Where the circuit came from, as error messages name it.
    pub source: String,
    pub params: Vec<ParamSpec>,
    pub nodes: Vec<NodeSpec>,
    pub edges: Vec<EdgeSpec>,
    /// `[circuit] no_outputs = true`: the file means to drive no command mode (the fly then
    /// flies its trimmed wingstroke); without it a circuit with no output node is refused.
    pub no_outputs: bool,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawHeader {
    name: Option<String>,
    description: Option<String>,
    no_outputs: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    #[serde(default)]
    circuit: RawHeader,
    #[serde(default)]
    params: BTreeMap<String, Spanned<toml::Value>>,
    #[serde(default, rename = "node")]
    nodes: Vec<RawNode>,
    #[serde(default, rename = "edge")]
    edges: Vec<RawEdge>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNode {
    name: Spanned<String>,
    kind: Spanned<String>,
    afferent: Option<Spanned<String>>,
    mode: Option<Spanned<String>>,
    unit: Option<Spanned<String>>,
    value: Option<Spanned<toml::Value>>,
    steps: Option<Spanned<toml::Value>>,
    activation: Option<Spanned<String>>,
    min: Option<Spanned<toml::Value>>,
    max: Option<Spanned<toml::Value>>,
    haltere: Option<Spanned<String>>,
    field: Option<Spanned<toml::Value>>,
    phase: Option<Spanned<toml::Value>>,
    tau_ms: Option<Spanned<toml::Value>>,
    threshold: Option<Spanned<toml::Value>>,
    rest: Option<Spanned<toml::Value>>,
    reset: Option<Spanned<toml::Value>>,
    refractory_steps: Option<Spanned<toml::Value>>,
    once_per_wingbeat: Option<Spanned<bool>>,
    neuron: Option<Spanned<String>>,
    reference: Option<Spanned<toml::Value>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEdge {
    name: Option<Spanned<String>>,
    from: Spanned<String>,
    to: Spanned<String>,
    weight: Option<Spanned<toml::Value>>,
    learn: Option<Spanned<RawLearn>>,
    delay_steps: Option<Spanned<toml::Value>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLearn {
    rule: Spanned<String>,
    eta: Spanned<toml::Value>,
    pre: Option<Spanned<String>>,
    post: Option<Spanned<String>>,
    w_min: Option<Spanned<toml::Value>>,
    w_max: Option<Spanned<toml::Value>>,
}

/// Maps byte offsets of a text to 1-based lines and columns.
struct Lines {
    starts: Vec<usize>,
}

impl Lines {
    fn new(text: &str) -> Self {
        let mut starts = vec![0];
        starts.extend(text.match_indices('\n').map(|(i, _)| i + 1));
        Self { starts }
    }

    fn line_col(&self, offset: usize) -> (usize, usize) {
        let line = self.starts.partition_point(|&s| s <= offset);
        (line, offset - self.starts[line - 1] + 1)
    }

    fn line(&self, offset: usize) -> usize {
        self.line_col(offset).0
    }
}

struct Ctx<'a> {
    file: &'a str,
    lines: Lines,
}

impl Ctx<'_> {
    fn line<T>(&self, s: &Spanned<T>) -> usize {
        self.lines.line(s.span().start)
    }

    fn err(&self, line: usize, problem: Problem) -> CircuitError {
        CircuitError::Invalid {
            file: self.file.to_string(),
            line,
            problem: Box::new(problem),
        }
    }

    fn string(&self, s: &Spanned<String>) -> Located<String> {
        Located::new(s.get_ref().clone(), self.line(s))
    }

    fn quantity(
        &self,
        s: &Spanned<toml::Value>,
        what: &str,
    ) -> Result<Located<Quantity>, CircuitError> {
        let line = self.line(s);
        let q = match s.get_ref() {
            toml::Value::Integer(i) => Quantity::Number(*i as f64),
            toml::Value::Float(f) => Quantity::Number(*f),
            toml::Value::String(text) => {
                let (negate, name) = match text.strip_prefix('-') {
                    Some(rest) => (true, rest.trim()),
                    None => (false, text.trim()),
                };
                if name.is_empty() {
                    return Err(self.err(
                        line,
                        Problem::BadValue {
                            what: what.to_string(),
                            reason: "an empty parameter name".into(),
                        },
                    ));
                }
                Quantity::Param {
                    name: name.to_string(),
                    negate,
                }
            }
            other => {
                return Err(self.err(
                    line,
                    Problem::BadValue {
                        what: what.to_string(),
                        reason: format!(
                            "expected a number or a parameter name, found a {}",
                            other.type_str()
                        ),
                    },
                ))
            }
        };
        Ok(Located::new(q, line))
    }
}

/// Parses circuit-file text. `file` labels the text in error messages.
pub fn parse(text: &str, file: &str) -> Result<Spec, CircuitError> {
    let (spec, problems) = parse_reporting_all(text, file)?;
    match problems.into_iter().next() {
        None => Ok(spec),
        Some(first) => Err(first.error),
    }
}

/// A parameter, node or edge [`parse_reporting_all`] refused: the problem, and the name of the
/// parameter or node it left out (whose uses then name nothing), if it was one of those.
#[derive(Debug)]
pub struct Refused {
    pub error: CircuitError,
    pub name: Option<String>,
}

/// [`parse`], going on past a parameter, node or edge that is refused: the circuit of
/// everything else, and each refusal in file order within parameters, nodes and edges (the
/// first is what [`parse`] returns). A file that is not TOML, or not of the circuit file's
/// shape, is refused whole.
pub fn parse_reporting_all(text: &str, file: &str) -> Result<(Spec, Vec<Refused>), CircuitError> {
    let mut refused = Vec::new();
    let ctx = Ctx {
        file,
        lines: Lines::new(text),
    };
    let raw: RawFile = toml::from_str(text).map_err(|e| {
        let (line, column) = e
            .span()
            .map(|s| ctx.lines.line_col(s.start))
            .unwrap_or((0, 0));
        CircuitError::Syntax {
            file: file.to_string(),
            line,
            column,
            message: e.message().trim().to_string(),
        }
    })?;

    let mut params = Vec::with_capacity(raw.params.len());
    for (name, value) in &raw.params {
        let line = ctx.line(value);
        let v = match value.get_ref() {
            toml::Value::Integer(i) => *i as f64,
            toml::Value::Float(f) => *f,
            other => {
                refused.push(Refused {
                    error: ctx.err(
                        line,
                        Problem::BadValue {
                            what: format!("parameter {name:?}"),
                            reason: format!("expected a number, found a {}", other.type_str()),
                        },
                    ),
                    name: Some(name.clone()),
                });
                continue;
            }
        };
        params.push(ParamSpec {
            name: name.clone(),
            value: v,
            line,
        });
    }
    params.sort_by_key(|p| p.line);

    let mut nodes = Vec::with_capacity(raw.nodes.len());
    for n in &raw.nodes {
        match node(&ctx, n) {
            Ok(spec) => nodes.push(spec),
            Err(error) => refused.push(Refused {
                error,
                name: Some(n.name.get_ref().clone()),
            }),
        }
    }

    let mut edges = Vec::with_capacity(raw.edges.len());
    let mut edge_lines: HashMap<String, usize> = HashMap::new();
    for e in &raw.edges {
        let edge = match edge(&ctx, e) {
            Ok(edge) => edge,
            Err(error) => {
                refused.push(Refused { error, name: None });
                continue;
            }
        };
        if let Some(&first_line) = edge_lines.get(&edge.name) {
            let line = e.name.as_ref().map_or(edge.line, |n| ctx.line(n));
            refused.push(Refused {
                error: ctx.err(
                    line,
                    Problem::DuplicateEdge {
                        name: edge.name,
                        first_line,
                    },
                ),
                name: None,
            });
            continue;
        }
        edge_lines.insert(edge.name.clone(), edge.line);
        edges.push(edge);
    }

    let stem = std::path::Path::new(file)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or(file)
        .to_string();
    let spec = Spec {
        name: raw.circuit.name.unwrap_or(stem),
        description: raw.circuit.description.unwrap_or_default(),
        source: file.to_string(),
        params,
        nodes,
        edges,
        no_outputs: raw.circuit.no_outputs.unwrap_or(false),
    };
    Ok((spec, refused))
}

fn node(ctx: &Ctx, n: &RawNode) -> Result<NodeSpec, CircuitError> {
    let name = n.name.get_ref().clone();
    let line = ctx.line(&n.name);
    // The kind, and which optional fields it takes.
    let (kind_static, allowed): (&'static str, &[&str]) = match n.kind.get_ref().as_str() {
        "input" => ("input", &["afferent", "unit"]),
        "constant" => ("constant", &["value"]),
        "neuron" => ("neuron", &["activation", "min", "max"]),
        "delay" => ("delay", &["steps"]),
        "output" => ("output", &["mode", "unit", "activation", "min", "max"]),
        "sensilla" => ("sensilla", &["haltere", "field"]),
        "clock" => ("clock", &["phase"]),
        "lif" => (
            "lif",
            &[
                "tau_ms",
                "threshold",
                "rest",
                "reset",
                "refractory_steps",
                "once_per_wingbeat",
                "phase",
            ],
        ),
        "spike_phase" => ("spike_phase", &["neuron", "reference"]),
        other => {
            return Err(ctx.err(
                ctx.line(&n.kind),
                Problem::UnknownKind {
                    name,
                    kind: other.to_string(),
                },
            ))
        }
    };
    let present: [(&'static str, Option<usize>); 19] = [
        ("afferent", n.afferent.as_ref().map(|s| ctx.line(s))),
        ("mode", n.mode.as_ref().map(|s| ctx.line(s))),
        ("unit", n.unit.as_ref().map(|s| ctx.line(s))),
        ("value", n.value.as_ref().map(|s| ctx.line(s))),
        ("steps", n.steps.as_ref().map(|s| ctx.line(s))),
        ("activation", n.activation.as_ref().map(|s| ctx.line(s))),
        ("min", n.min.as_ref().map(|s| ctx.line(s))),
        ("max", n.max.as_ref().map(|s| ctx.line(s))),
        ("haltere", n.haltere.as_ref().map(|s| ctx.line(s))),
        ("field", n.field.as_ref().map(|s| ctx.line(s))),
        ("phase", n.phase.as_ref().map(|s| ctx.line(s))),
        ("tau_ms", n.tau_ms.as_ref().map(|s| ctx.line(s))),
        ("threshold", n.threshold.as_ref().map(|s| ctx.line(s))),
        ("rest", n.rest.as_ref().map(|s| ctx.line(s))),
        ("reset", n.reset.as_ref().map(|s| ctx.line(s))),
        (
            "refractory_steps",
            n.refractory_steps.as_ref().map(|s| ctx.line(s)),
        ),
        (
            "once_per_wingbeat",
            n.once_per_wingbeat.as_ref().map(|s| ctx.line(s)),
        ),
        ("neuron", n.neuron.as_ref().map(|s| ctx.line(s))),
        ("reference", n.reference.as_ref().map(|s| ctx.line(s))),
    ];
    for (field, at) in present {
        if let Some(field_line) = at {
            if !allowed.contains(&field) {
                return Err(ctx.err(
                    field_line,
                    Problem::FieldNotAllowed {
                        node: name,
                        kind: kind_static,
                        field,
                    },
                ));
            }
        }
    }
    let missing = |field: &'static str| {
        ctx.err(
            line,
            Problem::MissingField {
                node: name.clone(),
                kind: kind_static,
                field,
            },
        )
    };
    let kind = match kind_static {
        "input" => KindSpec::Input {
            afferent: ctx.string(n.afferent.as_ref().ok_or_else(|| missing("afferent"))?),
            unit: n.unit.as_ref().map(|u| ctx.string(u)),
        },
        "constant" => KindSpec::Constant {
            value: ctx.quantity(
                n.value.as_ref().ok_or_else(|| missing("value"))?,
                &format!("value of node {name:?}"),
            )?,
        },
        "neuron" => KindSpec::Neuron {
            activation: activation(ctx, n, &name)?,
        },
        "delay" => KindSpec::Delay {
            steps: ctx.quantity(
                n.steps.as_ref().ok_or_else(|| missing("steps"))?,
                &format!("steps of delay node {name:?}"),
            )?,
        },
        "output" => KindSpec::Output {
            mode: ctx.string(n.mode.as_ref().ok_or_else(|| missing("mode"))?),
            unit: n.unit.as_ref().map(|u| ctx.string(u)),
            activation: activation(ctx, n, &name)?,
        },
        "sensilla" => KindSpec::Sensilla {
            haltere: ctx.string(n.haltere.as_ref().ok_or_else(|| missing("haltere"))?),
            field: opt_quantity(ctx, &n.field, &format!("field of node {name:?}"))?,
        },
        "clock" => KindSpec::Clock {
            phase: opt_quantity(ctx, &n.phase, &format!("phase of node {name:?}"))?,
        },
        "lif" => KindSpec::Lif {
            tau_ms: ctx.quantity(
                n.tau_ms.as_ref().ok_or_else(|| missing("tau_ms"))?,
                &format!("tau_ms of node {name:?}"),
            )?,
            threshold: ctx.quantity(
                n.threshold.as_ref().ok_or_else(|| missing("threshold"))?,
                &format!("threshold of node {name:?}"),
            )?,
            rest: opt_quantity(ctx, &n.rest, &format!("rest of node {name:?}"))?,
            reset: opt_quantity(ctx, &n.reset, &format!("reset of node {name:?}"))?,
            refractory_steps: opt_quantity(
                ctx,
                &n.refractory_steps,
                &format!("refractory_steps of node {name:?}"),
            )?,
            once_per_wingbeat: n.once_per_wingbeat.as_ref().is_some_and(|b| *b.get_ref()),
            phase: opt_quantity(ctx, &n.phase, &format!("phase of node {name:?}"))?,
        },
        _ => KindSpec::SpikePhase {
            neuron: ctx.string(n.neuron.as_ref().ok_or_else(|| missing("neuron"))?),
            reference: opt_quantity(ctx, &n.reference, &format!("reference of node {name:?}"))?,
        },
    };
    Ok(NodeSpec { name, line, kind })
}

fn opt_quantity(
    ctx: &Ctx,
    v: &Option<Spanned<toml::Value>>,
    what: &str,
) -> Result<Option<Located<Quantity>>, CircuitError> {
    v.as_ref().map(|v| ctx.quantity(v, what)).transpose()
}

fn activation(ctx: &Ctx, n: &RawNode, name: &str) -> Result<ActivationSpec, CircuitError> {
    let act = n.activation.as_ref();
    let is_clamp = act.is_some_and(|a| a.get_ref() == "clamp");
    if let (false, Some(bound)) = (is_clamp, n.min.as_ref().or(n.max.as_ref())) {
        return Err(ctx.err(
            ctx.line(bound),
            Problem::BadValue {
                what: format!("node {name:?}"),
                reason: "`min` and `max` belong to `activation = \"clamp\"`".into(),
            },
        ));
    }
    let Some(act) = act else {
        return Ok(ActivationSpec::Linear);
    };
    Ok(match act.get_ref().as_str() {
        "linear" => ActivationSpec::Linear,
        "tanh" => ActivationSpec::Tanh,
        "relu" => ActivationSpec::Relu,
        "sigmoid" => ActivationSpec::Sigmoid,
        "clamp" => {
            let bound = |field: &'static str, v: &Option<Spanned<toml::Value>>| match v {
                Some(v) => ctx.quantity(v, &format!("`{field}` of node {name:?}")),
                None => Err(ctx.err(
                    ctx.line(act),
                    Problem::BadValue {
                        what: format!("node {name:?}"),
                        reason: format!("`activation = \"clamp\"` needs `{field}`"),
                    },
                )),
            };
            ActivationSpec::Clamp {
                min: bound("min", &n.min)?,
                max: bound("max", &n.max)?,
            }
        }
        other => {
            return Err(ctx.err(
                ctx.line(act),
                Problem::UnknownActivation {
                    name: other.to_string(),
                },
            ))
        }
    })
}

fn edge(ctx: &Ctx, e: &RawEdge) -> Result<EdgeSpec, CircuitError> {
    let from = ctx.string(&e.from);
    let to = ctx.string(&e.to);
    let name = match &e.name {
        Some(n) => n.get_ref().clone(),
        None => format!("{}->{}", from.value, to.value),
    };
    let weight = match &e.weight {
        Some(w) => Some(ctx.quantity(w, &format!("weight of edge {name:?}"))?),
        None => None,
    };
    let learn = match &e.learn {
        None => None,
        Some(l) => {
            let line = ctx.line(l);
            let l = l.get_ref();
            if l.rule.get_ref() != "hebbian" {
                return Err(ctx.err(
                    ctx.line(&l.rule),
                    Problem::UnknownRule {
                        rule: l.rule.get_ref().clone(),
                    },
                ));
            }
            let opt = |v: &Option<Spanned<toml::Value>>, what: &str| match v {
                Some(v) => ctx
                    .quantity(v, &format!("{what} of edge {name:?}"))
                    .map(Some),
                None => Ok(None),
            };
            Some(LearnSpec {
                line,
                eta: ctx.quantity(&l.eta, &format!("learning rate of edge {name:?}"))?,
                pre: l.pre.as_ref().map(|s| ctx.string(s)),
                post: l.post.as_ref().map(|s| ctx.string(s)),
                w_min: opt(&l.w_min, "w_min")?,
                w_max: opt(&l.w_max, "w_max")?,
            })
        }
    };
    if weight.is_none() && learn.is_none() {
        return Err(ctx.err(from.line, Problem::MissingWeight { edge: name }));
    }
    let delay_steps = opt_quantity(
        ctx,
        &e.delay_steps,
        &format!("delay_steps of edge {name:?}"),
    )?;
    Ok(EdgeSpec {
        name,
        line: from.line,
        from,
        to,
        weight,
        learn,
        delay_steps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_and_columns_count_from_one() {
        let l = Lines::new("ab\ncd\n\nef");
        assert_eq!(l.line_col(0), (1, 1));
        assert_eq!(l.line_col(1), (1, 2));
        assert_eq!(l.line_col(3), (2, 1));
        assert_eq!(l.line_col(6), (3, 1));
        assert_eq!(l.line_col(7), (4, 1));
    }

    #[test]
    fn quantities_parse_numbers_names_and_negated_names() {
        let text = r#"
[params]
K = 2
[[node]]
name = "c"
kind = "constant"
value = "-K"
[[node]]
name = "n"
kind = "neuron"
[[edge]]
from = "c"
to = "n"
weight = 3
"#;
        let s = parse(text, "t.toml").unwrap();
        assert_eq!(s.name, "t");
        assert_eq!(s.params[0].value, 2.0);
        assert_eq!(s.params[0].line, 3);
        match &s.nodes[0].kind {
            KindSpec::Constant { value } => {
                assert_eq!(
                    value.value,
                    Quantity::Param {
                        name: "K".into(),
                        negate: true
                    }
                );
                assert_eq!(value.line, 7);
            }
            k => panic!("wrong kind {k:?}"),
        }
        assert_eq!(s.edges[0].name, "c->n");
        assert_eq!(s.edges[0].line, 12);
        assert_eq!(
            s.edges[0].weight.as_ref().unwrap().value,
            Quantity::Number(3.0)
        );
    }
}
