//! Validation of a [`Spec`] and its compilation into a [`Circuit`].

use crate::engine::{Activation, Circuit, DelayLine, EdgeInfo, NodeInfo, NodeKind, Plastic};
use crate::error::{CircuitError, Problem};
use crate::spec::{
    ActivationSpec, EdgeSpec, KindSpec, LearnSpec, Located, NodeSpec, Quantity, Spec,
};
use crate::spiking::{ClockNode, Lif, PhaseReadout, SensillaNode, Spiking, Synapse};
use protocol::modes::Mode;
use protocol::sensors_to_circuit::Afferent;
use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap, HashMap};

/// Longest delay line accepted, in updates (a guard against a typo allocating gigabytes).
pub const MAX_DELAY_STEPS: u32 = 1 << 20;
/// Longest synaptic delay accepted, in integration steps.
pub const MAX_SYNAPTIC_DELAY_STEPS: u32 = 1 << 16;

/// Parameters of a lif node, read at build time.
struct LifSpec {
    tau_s: f64,
    threshold: f64,
    rest: f64,
    reset: f64,
    refractory_steps: u32,
    once_per_wingbeat: bool,
    phase: f64,
}

/// The unit an afferent is measured in, read from the unit suffix of its name.
pub fn afferent_unit(a: Afferent) -> &'static str {
    let name = a.name();
    if name.ends_with("_rad_s") {
        "rad/s"
    } else if name.ends_with("_rad") {
        "rad"
    } else if name.ends_with("_m_s") {
        "m/s"
    } else if name.ends_with("_m") {
        "m"
    } else {
        "1"
    }
}

struct Params<'a> {
    file: &'a str,
    values: HashMap<&'a str, f64>,
    known: String,
}

impl Params<'_> {
    fn err(&self, line: usize, problem: Problem) -> CircuitError {
        CircuitError::Invalid {
            file: self.file.to_string(),
            line,
            problem: Box::new(problem),
        }
    }

    fn get(&self, q: &Located<Quantity>) -> Result<f64, CircuitError> {
        match &q.value {
            Quantity::Number(v) => Ok(*v),
            Quantity::Param { name, negate } => match self.values.get(name.as_str()) {
                Some(&v) => Ok(if *negate { -v } else { v }),
                None => Err(self.err(
                    q.line,
                    Problem::UnknownParam {
                        name: name.clone(),
                        known: self.known.clone(),
                    },
                )),
            },
        }
    }

    fn finite(
        &self,
        q: &Located<Quantity>,
        what: impl Fn() -> String,
    ) -> Result<f64, CircuitError> {
        let v = self.get(q)?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(
                q.line,
                Problem::BadValue {
                    what: what(),
                    reason: format!("{v} is not a finite number"),
                },
            ))
        }
    }
}

fn label(q: &Located<Quantity>) -> String {
    match &q.value {
        Quantity::Number(v) => format!("{v}"),
        Quantity::Param { name, negate: true } => format!("-{name}"),
        Quantity::Param { name, .. } => name.clone(),
    }
}

/// Validates `spec` with the parameter `overrides` applied and compiles it.
///
/// Refused, with the file, line and reason: unknown node kinds, duplicate node names,
/// dangling edges, unknown nodes in learning rules, edges into inputs or constants, cycles
/// without a delay, unknown modes and afferents, two outputs on one mode, unknown parameters,
/// declared units that do not match, bad delay lengths and non-finite numbers. An override
/// naming no parameter of the file is refused too.
pub fn build(spec: &Spec, overrides: &BTreeMap<String, f64>) -> Result<Circuit, CircuitError> {
    let params = params_with_overrides(spec, overrides)?;
    let err = |line: usize, problem: Problem| params.err(line, problem);

    let Nodes {
        index,
        nodes,
        mut lif_specs,
    } = build_nodes(spec, &params)?;

    let (edges, synapse_specs) = build_edges(spec, &params, &index, &nodes)?;

    check_delays_heard(spec, &params, &nodes, &edges)?;
    let eval = evaluation_order(&params, &nodes, &edges)?;
    let n = nodes.len();

    let rows = SparseRows::new(spec, &edges, n);
    let (in_offsets, in_src, in_weight, edges_info, plastic) = (
        rows.in_offsets,
        rows.in_src,
        rows.in_weight,
        rows.edges,
        rows.plastic,
    );

    let mut inputs = Vec::new();
    let mut constants = Vec::new();
    let mut outputs = Vec::new();
    let mut delays = Vec::new();
    let mut delay_len = 0u32;
    for (i, node) in nodes.iter().enumerate() {
        match node.kind {
            NodeKind::Input(a) => inputs.push((i as u32, a.slot() as u32)),
            NodeKind::Constant(v) => constants.push((i as u32, v)),
            NodeKind::Output(m) => outputs.push((i as u32, m)),
            NodeKind::Delay(k) => {
                if delay_len.checked_add(k).is_none() {
                    return Err(err(
                        spec.nodes[i].line,
                        Problem::BadValue {
                            what: format!("delay node {:?}", node.name),
                            reason: "the delay lines together are too long".into(),
                        },
                    ));
                }
                delays.push(DelayLine {
                    node: i as u32,
                    steps: k,
                    offset: delay_len,
                    head: 0,
                });
                delay_len += k;
            }
            NodeKind::Neuron
            | NodeKind::Sensilla { .. }
            | NodeKind::Clock(_)
            | NodeKind::Lif
            | NodeKind::SpikePhase { .. } => {}
        }
    }
    let spiking = build_spiking(&nodes, &mut lif_specs, &synapse_specs);
    let mut values = vec![0.0; n];
    for &(i, v) in &constants {
        values[i as usize] = v;
    }

    let eval = eval
        .iter()
        .map(|&i| {
            let i = i as usize;
            (
                i as u32,
                in_offsets[i],
                in_offsets[i + 1],
                nodes[i].activation,
            )
        })
        .collect();
    let node_by_name = nodes
        .iter()
        .enumerate()
        .map(|(i, n)| (n.name.clone(), i as u32))
        .collect();
    let edge_by_name = edges_info
        .iter()
        .enumerate()
        .map(|(i, e)| (e.name.clone(), i as u32))
        .collect();
    Ok(Circuit {
        name: spec.name.clone(),
        description: spec.description.clone(),
        source: spec.source.clone(),
        nodes,
        edges: edges_info,
        node_by_name,
        edge_by_name,
        values,
        in_offsets,
        in_src,
        in_weight,
        eval,
        inputs,
        constants,
        outputs,
        delays,
        delay_buf: vec![0.0; delay_len as usize],
        plastic,
        updates: 0,
        spiking,
    })
}

/// The nodes of the file, checked kind by kind, with the lif parameters and the index by name.
struct Nodes<'a> {
    index: HashMap<&'a str, usize>,
    nodes: Vec<NodeInfo>,
    lif_specs: HashMap<usize, LifSpec>,
}

/// Checks and builds every node in file order, then the lif nodes the spike-phase readouts name.
fn build_nodes<'a>(spec: &'a Spec, params: &Params) -> Result<Nodes<'a>, CircuitError> {
    let mut index: HashMap<&str, usize> = HashMap::with_capacity(spec.nodes.len());
    let mut nodes = Vec::with_capacity(spec.nodes.len());
    let mut mode_owner: HashMap<Mode, usize> = HashMap::new();
    let mut lif_specs: HashMap<usize, LifSpec> = HashMap::new();
    let mut readout_specs: Vec<(usize, Located<String>)> = Vec::new();
    for (i, n) in spec.nodes.iter().enumerate() {
        if let Some(&first) = index.get(n.name.as_str()) {
            return Err(params.err(
                n.line,
                Problem::DuplicateNode {
                    name: n.name.clone(),
                    first_line: spec.nodes[first].line,
                },
            ));
        }
        index.insert(n.name.as_str(), i);
        let (kind, act) = match &n.kind {
            KindSpec::Input { afferent, unit } => {
                (input_node(params, n, afferent, unit)?, Activation::Linear)
            }
            KindSpec::Constant { value } => {
                let v = params.finite(value, || format!("value of node {:?}", n.name))?;
                (NodeKind::Constant(v), Activation::Linear)
            }
            KindSpec::Neuron { activation: a } => (NodeKind::Neuron, activation(params, n, a)?),
            KindSpec::Delay { steps } => (delay_node(params, n, steps)?, Activation::Linear),
            KindSpec::Output {
                mode,
                unit,
                activation: a,
            } => {
                let m = output_mode(params, n, mode, unit)?;
                if let Some(&other) = mode_owner.get(&m) {
                    return Err(params.err(
                        mode.line,
                        Problem::DuplicateOutput {
                            node: n.name.clone(),
                            other: spec.nodes[other].name.clone(),
                            mode: m.name().to_string(),
                        },
                    ));
                }
                mode_owner.insert(m, i);
                (NodeKind::Output(m), activation(params, n, a)?)
            }
            KindSpec::Sensilla { haltere, field } => (
                sensilla_node(params, n, haltere, field)?,
                Activation::Linear,
            ),
            KindSpec::Clock { phase } => (
                NodeKind::Clock(optional_phase(params, phase, &n.name)?),
                Activation::Linear,
            ),
            KindSpec::Lif {
                tau_ms,
                threshold,
                rest,
                reset,
                refractory_steps,
                once_per_wingbeat,
                phase,
            } => {
                let (tau_s, threshold, rest, reset) =
                    lif_membrane(params, n, tau_ms, threshold, rest, reset)?;
                let refractory_steps = lif_refractory(params, n, refractory_steps)?;
                let phase = optional_phase(params, phase, &n.name)?;
                lif_specs.insert(
                    i,
                    LifSpec {
                        tau_s,
                        threshold,
                        rest,
                        reset,
                        refractory_steps,
                        once_per_wingbeat: *once_per_wingbeat,
                        phase,
                    },
                );
                (NodeKind::Lif, Activation::Linear)
            }
            KindSpec::SpikePhase { neuron, reference } => {
                let r = optional_phase(params, reference, &n.name)?;
                readout_specs.push((i, neuron.clone()));
                (
                    NodeKind::SpikePhase {
                        neuron: u32::MAX,
                        reference: r,
                    },
                    Activation::Linear,
                )
            }
        };
        nodes.push(NodeInfo {
            name: n.name.clone(),
            kind,
            activation: act,
        });
    }
    resolve_readouts(params, &index, &mut nodes, &readout_specs)?;
    Ok(Nodes {
        index,
        nodes,
        lif_specs,
    })
}

/// The activation of a neuron or output node (a clamp's min must be at most its max).
fn activation(
    params: &Params,
    n: &NodeSpec,
    a: &ActivationSpec,
) -> Result<Activation, CircuitError> {
    Ok(match a {
        ActivationSpec::Linear => Activation::Linear,
        ActivationSpec::Tanh => Activation::Tanh,
        ActivationSpec::Relu => Activation::Relu,
        ActivationSpec::Sigmoid => Activation::Sigmoid,
        ActivationSpec::Clamp { min, max } => {
            let lo = params.get(min)?;
            let hi = params.get(max)?;
            if lo.is_nan() || hi.is_nan() || lo > hi {
                return Err(params.err(
                    min.line,
                    Problem::BadValue {
                        what: format!("clamp of node {:?}", n.name),
                        reason: format!("min {lo} is not at most max {hi}"),
                    },
                ));
            }
            Activation::Clamp { min: lo, max: hi }
        }
    })
}

/// An input node: a known afferent, and the afferent's unit if the file declares one.
fn input_node(
    params: &Params,
    n: &NodeSpec,
    afferent: &Located<String>,
    unit: &Option<Located<String>>,
) -> Result<NodeKind, CircuitError> {
    let a = Afferent::from_name(&afferent.value).ok_or_else(|| {
        params.err(
            afferent.line,
            Problem::UnknownAfferent {
                node: n.name.clone(),
                afferent: afferent.value.clone(),
                known: Afferent::names().join(", "),
            },
        )
    })?;
    if let Some(u) = unit {
        if u.value != afferent_unit(a) {
            return Err(params.err(
                u.line,
                Problem::UnitMismatch {
                    node: n.name.clone(),
                    declared: u.value.clone(),
                    what: format!("afferent {}", a.name()),
                    actual: afferent_unit(a).to_string(),
                },
            ));
        }
    }
    Ok(NodeKind::Input(a))
}

/// A delay node: a whole number of updates from 1 to [`MAX_DELAY_STEPS`].
fn delay_node(
    params: &Params,
    n: &NodeSpec,
    steps: &Located<Quantity>,
) -> Result<NodeKind, CircuitError> {
    let k = params.get(steps)?;
    if !(1.0..=MAX_DELAY_STEPS as f64).contains(&k) || k.fract() != 0.0 {
        return Err(params.err(
            steps.line,
            Problem::BadValue {
                what: format!("steps of delay node {:?}", n.name),
                reason: format!("{k} is not a whole number of updates from 1 to {MAX_DELAY_STEPS}"),
            },
        ));
    }
    Ok(NodeKind::Delay(k as u32))
}

/// The mode of an output node: a known mode, and the mode's unit if the file declares one.
/// (That no other output drives the same mode is the caller's check.)
fn output_mode(
    params: &Params,
    n: &NodeSpec,
    mode: &Located<String>,
    unit: &Option<Located<String>>,
) -> Result<Mode, CircuitError> {
    let m = Mode::from_name(&mode.value).ok_or_else(|| {
        params.err(
            mode.line,
            Problem::UnknownMode {
                node: n.name.clone(),
                mode: mode.value.clone(),
                known: Mode::names().join(", "),
            },
        )
    })?;
    if let Some(u) = unit {
        if u.value != m.unit() {
            return Err(params.err(
                u.line,
                Problem::UnitMismatch {
                    node: n.name.clone(),
                    declared: u.value.clone(),
                    what: format!("mode {}", m.name()),
                    actual: m.unit().to_string(),
                },
            ));
        }
    }
    Ok(m)
}

/// A sensilla node: the left or right haltere, and optionally one field (0 to 255).
fn sensilla_node(
    params: &Params,
    n: &NodeSpec,
    haltere: &Located<String>,
    field: &Option<Located<Quantity>>,
) -> Result<NodeKind, CircuitError> {
    let h = match haltere.value.as_str() {
        "left" => 0u16,
        "right" => 1u16,
        other => {
            return Err(params.err(
                haltere.line,
                Problem::UnknownHaltere {
                    node: n.name.clone(),
                    haltere: other.to_string(),
                },
            ))
        }
    };
    let f = match field {
        None => None,
        Some(q) => {
            let v = params.get(q)?;
            if !(0.0..=255.0).contains(&v) || v.fract() != 0.0 {
                return Err(params.err(
                    q.line,
                    Problem::BadValue {
                        what: format!("field of node {:?}", n.name),
                        reason: format!("{v} is not a field index (a whole number from 0 to 255)"),
                    },
                ));
            }
            Some(v as u16)
        }
    };
    Ok(NodeKind::Sensilla {
        haltere: h,
        field: f,
    })
}

/// A phase the file may leave out (0 then).
fn optional_phase(
    params: &Params,
    q: &Option<Located<Quantity>>,
    node: &str,
) -> Result<f64, CircuitError> {
    match q {
        None => Ok(0.0),
        Some(q) => phase_value(params, q, node),
    }
}

/// (tau in s, threshold, rest, reset) of a lif node: tau in (0, 1e6] ms, reset below the
/// threshold; rest and reset default to 0.
fn lif_membrane(
    params: &Params,
    n: &NodeSpec,
    tau_ms: &Located<Quantity>,
    threshold: &Located<Quantity>,
    rest: &Option<Located<Quantity>>,
    reset: &Option<Located<Quantity>>,
) -> Result<(f64, f64, f64, f64), CircuitError> {
    let tau = params.finite(tau_ms, || format!("tau_ms of node {:?}", n.name))?;
    if !(tau > 0.0 && tau <= 1e6) {
        return Err(params.err(
            tau_ms.line,
            Problem::BadValue {
                what: format!("tau_ms of node {:?}", n.name),
                reason: format!("{tau} is not in (0, 1000000] ms"),
            },
        ));
    }
    let thr = params.finite(threshold, || format!("threshold of node {:?}", n.name))?;
    let rest_v = optional_finite(params, n, rest, "rest")?;
    let reset_v = optional_finite(params, n, reset, "reset")?;
    if reset_v >= thr {
        return Err(params.err(
            reset.as_ref().map_or(threshold.line, |q| q.line),
            Problem::BadValue {
                what: format!("reset of node {:?}", n.name),
                reason: format!(
                    "reset {reset_v} must be below the threshold {thr}, or the neuron fires at every step"
                ),
            },
        ));
    }
    Ok((tau * 1e-3, thr, rest_v, reset_v))
}

/// The refractory steps of a lif node: a whole number from 0 (the default) to
/// [`MAX_SYNAPTIC_DELAY_STEPS`].
fn lif_refractory(
    params: &Params,
    n: &NodeSpec,
    refractory_steps: &Option<Located<Quantity>>,
) -> Result<u32, CircuitError> {
    let refr = optional_finite(params, n, refractory_steps, "refractory_steps")?;
    if !(0.0..=MAX_SYNAPTIC_DELAY_STEPS as f64).contains(&refr) || refr.fract() != 0.0 {
        return Err(params.err(
            refractory_steps.as_ref().map_or(n.line, |q| q.line),
            Problem::BadValue {
                what: format!("refractory_steps of node {:?}", n.name),
                reason: format!(
                    "{refr} is not a whole number of steps from 0 to {MAX_SYNAPTIC_DELAY_STEPS}"
                ),
            },
        ));
    }
    Ok(refr as u32)
}

/// A finite field of node `n` the file may leave out (0 then).
fn optional_finite(
    params: &Params,
    n: &NodeSpec,
    q: &Option<Located<Quantity>>,
    what: &str,
) -> Result<f64, CircuitError> {
    match q {
        None => Ok(0.0),
        Some(q) => params.finite(q, || format!("{what} of node {:?}", n.name)),
    }
}

/// Points each spike-phase readout at the lif node it names (any other node is refused).
fn resolve_readouts(
    params: &Params,
    index: &HashMap<&str, usize>,
    nodes: &mut [NodeInfo],
    readout_specs: &[(usize, Located<String>)],
) -> Result<(), CircuitError> {
    for (i, neuron) in readout_specs {
        let what = match index.get(neuron.value.as_str()) {
            Some(&j) if matches!(nodes[j].kind, NodeKind::Lif) => {
                if let NodeKind::SpikePhase { reference, .. } = nodes[*i].kind {
                    nodes[*i].kind = NodeKind::SpikePhase {
                        neuron: j as u32,
                        reference,
                    };
                }
                continue;
            }
            Some(&j) => format!("a {} node", nodes[j].kind.name()),
            None => "no node".to_string(),
        };
        return Err(params.err(
            neuron.line,
            Problem::NotALif {
                node: nodes[*i].name.clone(),
                neuron: neuron.value.clone(),
                what,
            },
        ));
    }
    Ok(())
}

/// (from, to, weight, delay, spike source) of an edge into a lif node.
type SynapseSpec = (usize, usize, f64, u32, bool);

/// Checks and builds every edge in file order: its ends, weight, learning rule and, into a
/// lif node, its synapse.
fn build_edges(
    spec: &Spec,
    params: &Params,
    index: &HashMap<&str, usize>,
    nodes: &[NodeInfo],
) -> Result<(Vec<Edge>, Vec<SynapseSpec>), CircuitError> {
    let mut edges = Vec::with_capacity(spec.edges.len());
    // (from, to, weight, delay, spike source) of every edge into a lif node, in file order.
    let mut synapse_specs: Vec<SynapseSpec> = Vec::new();
    for e in &spec.edges {
        let (from, to) = edge_ends(params, index, nodes, e)?;
        let weight = match &e.weight {
            Some(w) => params.finite(w, || format!("weight of edge {:?}", e.name))?,
            None => 0.0,
        };
        check_spiking_edge(params, nodes, e, from, to)?;
        let delay = synaptic_delay(params, e)?;
        if matches!(nodes[to].kind, NodeKind::Lif) {
            let spike_source =
                matches!(nodes[from].kind, NodeKind::Lif | NodeKind::Sensilla { .. });
            synapse_specs.push((from, to, weight, delay, spike_source));
        }
        let plastic = match &e.learn {
            None => None,
            Some(l) => Some(learning_rule(params, index, e, l, from, to)?),
        };
        edges.push(Edge {
            from,
            to,
            weight,
            line: e.line,
            plastic,
        });
    }
    Ok((edges, synapse_specs))
}

/// (from, to) of an edge: both ends name a node, and the target is not a source node.
fn edge_ends(
    params: &Params,
    index: &HashMap<&str, usize>,
    nodes: &[NodeInfo],
    e: &EdgeSpec,
) -> Result<(usize, usize), CircuitError> {
    let end = |which: &'static str, at: &Located<String>| {
        index.get(at.value.as_str()).copied().ok_or_else(|| {
            params.err(
                at.line,
                Problem::DanglingEdge {
                    edge: e.name.clone(),
                    end: which,
                    name: at.value.clone(),
                },
            )
        })
    };
    let from = end("from", &e.from)?;
    let to = end("to", &e.to)?;
    if let NodeKind::Input(_)
    | NodeKind::Constant(_)
    | NodeKind::Sensilla { .. }
    | NodeKind::Clock(_)
    | NodeKind::SpikePhase { .. } = nodes[to].kind
    {
        return Err(params.err(
            e.to.line,
            Problem::EdgeIntoSource {
                edge: e.name.clone(),
                kind: nodes[to].kind.name(),
                node: nodes[to].name.clone(),
            },
        ));
    }
    Ok((from, to))
}

/// An edge into a lif node carries spikes (from sensilla and lif nodes) or a current (from
/// clock and constant nodes), does not learn, and has `delay_steps` only as a synapse; no
/// other edge has `delay_steps`.
fn check_spiking_edge(
    params: &Params,
    nodes: &[NodeInfo],
    e: &EdgeSpec,
    from: usize,
    to: usize,
) -> Result<(), CircuitError> {
    let spiking_err = |reason: String| {
        params.err(
            e.line,
            Problem::BadSpikingEdge {
                edge: e.name.clone(),
                reason,
            },
        )
    };
    if matches!(nodes[to].kind, NodeKind::Lif) {
        let spike_source = matches!(nodes[from].kind, NodeKind::Lif | NodeKind::Sensilla { .. });
        let current_source = matches!(nodes[from].kind, NodeKind::Clock(_) | NodeKind::Constant(_));
        if !spike_source && !current_source {
            return Err(spiking_err(format!(
                "a lif node hears spikes (from sensilla and lif nodes) and currents (from clock and constant nodes), not a {} node",
                nodes[from].kind.name()
            )));
        }
        if e.learn.is_some() {
            return Err(spiking_err(
                "edges into lif nodes do not learn (remove `learn`)".into(),
            ));
        }
        if current_source && e.delay_steps.is_some() {
            return Err(spiking_err(
                "`delay_steps` belongs to synapses (edges from sensilla and lif nodes)".into(),
            ));
        }
    } else if let Some(d) = &e.delay_steps {
        return Err(params.err(
            d.line,
            Problem::BadSpikingEdge {
                edge: e.name.clone(),
                reason: "`delay_steps` belongs to synapses into lif nodes".into(),
            },
        ));
    }
    Ok(())
}

/// The synaptic delay of an edge: a whole number of steps from 1 (the default) to
/// [`MAX_SYNAPTIC_DELAY_STEPS`].
fn synaptic_delay(params: &Params, e: &EdgeSpec) -> Result<u32, CircuitError> {
    match &e.delay_steps {
        None => Ok(1),
        Some(q) => {
            let d = params.get(q)?;
            if !(1.0..=MAX_SYNAPTIC_DELAY_STEPS as f64).contains(&d) || d.fract() != 0.0 {
                return Err(params.err(
                    q.line,
                    Problem::BadValue {
                        what: format!("delay_steps of edge {:?}", e.name),
                        reason: format!(
                            "{d} is not a whole number of steps from 1 to {MAX_SYNAPTIC_DELAY_STEPS}"
                        ),
                    },
                ));
            }
            Ok(d as u32)
        }
    }
}

/// (pre, post, eta, w_min, w_max) of a plastic edge: its factors name nodes (default: the
/// edge's ends), eta is finite, w_min is at most w_max (default: unbounded).
fn learning_rule(
    params: &Params,
    index: &HashMap<&str, usize>,
    e: &EdgeSpec,
    l: &LearnSpec,
    from: usize,
    to: usize,
) -> Result<(usize, usize, f64, f64, f64), CircuitError> {
    let factor = |role: &'static str, at: &Option<Located<String>>, default: usize| match at {
        None => Ok(default),
        Some(at) => index.get(at.value.as_str()).copied().ok_or_else(|| {
            params.err(
                at.line,
                Problem::UnknownNode {
                    edge: e.name.clone(),
                    role,
                    name: at.value.clone(),
                },
            )
        }),
    };
    let pre = factor("pre", &l.pre, from)?;
    let post = factor("post", &l.post, to)?;
    let eta = params.finite(&l.eta, || format!("learning rate of edge {:?}", e.name))?;
    let bound = |q: &Option<Located<Quantity>>, default: f64| match q {
        None => Ok(default),
        Some(q) => params.get(q),
    };
    let w_min = bound(&l.w_min, f64::NEG_INFINITY)?;
    let w_max = bound(&l.w_max, f64::INFINITY)?;
    if w_min.is_nan() || w_max.is_nan() || w_min > w_max {
        return Err(params.err(
            l.line,
            Problem::BadValue {
                what: format!("weight bounds of edge {:?}", e.name),
                reason: format!("w_min {w_min} is not at most w_max {w_max}"),
            },
        ));
    }
    Ok((pre, post, eta, w_min, w_max))
}

/// The file's parameters with `overrides` applied (each must name one of them).
fn params_with_overrides<'a>(
    spec: &'a Spec,
    overrides: &BTreeMap<String, f64>,
) -> Result<Params<'a>, CircuitError> {
    let file = spec.source.as_str();
    let mut values: HashMap<&str, f64> = spec
        .params
        .iter()
        .map(|p| (p.name.as_str(), p.value))
        .collect();
    let known = if spec.params.is_empty() {
        "none".to_string()
    } else {
        spec.params
            .iter()
            .map(|p| p.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    for (name, &v) in overrides {
        match values.get_mut(name.as_str()) {
            Some(slot) => *slot = v,
            None => {
                return Err(CircuitError::UnknownOverride {
                    file: file.to_string(),
                    name: name.clone(),
                    known,
                })
            }
        }
    }
    Ok(Params {
        file,
        values,
        known,
    })
}

/// A checked edge, in file order.
struct Edge {
    from: usize,
    to: usize,
    weight: f64,
    line: usize,
    plastic: Option<(usize, usize, f64, f64, f64)>,
}

/// Delays must hear something.
fn check_delays_heard(
    spec: &Spec,
    params: &Params,
    nodes: &[NodeInfo],
    edges: &[Edge],
) -> Result<(), CircuitError> {
    let mut heard = vec![false; nodes.len()];
    for e in edges {
        heard[e.to] = true;
    }
    for (i, n) in nodes.iter().enumerate() {
        if matches!(n.kind, NodeKind::Delay(_)) && !heard[i] {
            return Err(params.err(
                spec.nodes[i].line,
                Problem::DelayWithoutInput {
                    node: n.name.clone(),
                },
            ));
        }
    }
    Ok(())
}

/// The order neurons and outputs are computed in; refuses a cycle without a delay.
fn evaluation_order(
    params: &Params,
    nodes: &[NodeInfo],
    edges: &[Edge],
) -> Result<Vec<u32>, CircuitError> {
    // Evaluation order: Kahn's algorithm over neurons and outputs, smallest file index first
    // among the ready ones. Inputs, constants and delays have their values at the start of an
    // update, so edges from them are no dependency; edges into delays are read after phase 1.
    let computed = |i: usize| matches!(nodes[i].kind, NodeKind::Neuron | NodeKind::Output(_));
    let n = nodes.len();
    let mut indegree = vec![0usize; n];
    let mut succ: Vec<Vec<usize>> = vec![Vec::new(); n];
    for e in edges {
        if computed(e.from) && computed(e.to) {
            indegree[e.to] += 1;
            succ[e.from].push(e.to);
        }
    }
    let mut ready: BinaryHeap<Reverse<usize>> = (0..n)
        .filter(|&i| computed(i) && indegree[i] == 0)
        .map(Reverse)
        .collect();
    let mut eval = Vec::with_capacity(n);
    while let Some(Reverse(i)) = ready.pop() {
        eval.push(i as u32);
        for &j in &succ[i] {
            indegree[j] -= 1;
            if indegree[j] == 0 {
                ready.push(Reverse(j));
            }
        }
    }
    let n_computed = (0..n).filter(|&i| computed(i)).count();
    if eval.len() < n_computed {
        // Every node left has a predecessor that is also left: walk predecessors until a
        // node repeats; the repeated stretch is a cycle.
        let left = |i: usize| computed(i) && indegree[i] > 0;
        let start = (0..n).find(|&i| left(i)).expect("a node is left");
        let mut walk = vec![start];
        let mut seen = HashMap::from([(start, 0usize)]);
        let cycle_start = loop {
            let cur = *walk.last().expect("walk is not empty");
            let pred = edges
                .iter()
                .find(|e| e.to == cur && left(e.from))
                .expect("a left node has a left predecessor")
                .from;
            if let Some(&at) = seen.get(&pred) {
                break at;
            }
            seen.insert(pred, walk.len());
            walk.push(pred);
        };
        // `walk` runs backwards along edges; turn the cycle to run forwards.
        let mut cycle: Vec<usize> = walk[cycle_start..].to_vec();
        cycle.reverse();
        // Point at the edge of the cycle written last in the file: it is the one that closes it.
        let line = cycle
            .iter()
            .enumerate()
            .filter_map(|(k, &a)| {
                let b = cycle[(k + 1) % cycle.len()];
                edges
                    .iter()
                    .filter(|e| e.from == a && e.to == b)
                    .map(|e| e.line)
                    .max()
            })
            .max()
            .unwrap_or(0);
        let mut path: Vec<String> = cycle.iter().map(|&i| nodes[i].name.clone()).collect();
        path.push(nodes[cycle[0]].name.clone());
        return Err(params.err(line, Problem::Cycle { path }));
    }
    Ok(eval)
}

/// Compressed sparse rows by target; within a target, edges keep their file order.
struct SparseRows {
    in_offsets: Vec<u32>,
    in_src: Vec<u32>,
    in_weight: Vec<f64>,
    edges: Vec<EdgeInfo>,
    plastic: Vec<Plastic>,
}

impl SparseRows {
    fn new(spec: &Spec, edges: &[Edge], nodes_len: usize) -> SparseRows {
        let n = nodes_len;
        let mut in_offsets = vec![0u32; n + 1];
        for e in edges {
            in_offsets[e.to + 1] += 1;
        }
        for i in 0..n {
            in_offsets[i + 1] += in_offsets[i];
        }
        let mut fill: Vec<u32> = in_offsets[..n].to_vec();
        let n_edges = edges.len();
        let mut in_src = vec![0u32; n_edges];
        let mut in_weight = vec![0.0; n_edges];
        let mut infos: Vec<Option<EdgeInfo>> = vec![None; n_edges];
        let mut plastic = Vec::new();
        for (e, es) in edges.iter().zip(&spec.edges) {
            let at = fill[e.to] as usize;
            fill[e.to] += 1;
            in_src[at] = e.from as u32;
            in_weight[at] = e.weight;
            let plastic_index = e.plastic.map(|(pre, post, eta, w_min, w_max)| {
                plastic.push(Plastic {
                    edge: at as u32,
                    pre: pre as u32,
                    post: post as u32,
                    eta,
                    w_min,
                    w_max,
                });
                plastic.len() - 1
            });
            infos[at] = Some(EdgeInfo {
                name: es.name.clone(),
                from: e.from as u32,
                to: e.to as u32,
                label: es.weight.as_ref().map_or_else(|| "0".to_string(), label),
                plastic: plastic_index,
            });
        }
        let edges_info: Vec<EdgeInfo> = infos
            .into_iter()
            .map(|e| e.expect("every slot filled"))
            .collect();
        SparseRows {
            in_offsets,
            in_src,
            in_weight,
            edges: edges_info,
            plastic,
        }
    }
}

/// A phase in cycles, in [0, 1).
fn phase_value(params: &Params, q: &Located<Quantity>, node: &str) -> Result<f64, CircuitError> {
    let v = params.finite(q, || format!("phase of node {node:?}"))?;
    if !(0.0..1.0).contains(&v) {
        return Err(params.err(
            q.line,
            Problem::BadValue {
                what: format!("phase of node {node:?}"),
                reason: format!("{v} is not a phase in cycles from 0 to 1 (1 excluded)"),
            },
        ));
    }
    Ok(v)
}

/// The spiking part, if the circuit has spiking nodes.
fn build_spiking(
    nodes: &[NodeInfo],
    lif_specs: &mut HashMap<usize, LifSpec>,
    synapses: &[(usize, usize, f64, u32, bool)],
) -> Option<Box<Spiking>> {
    if !nodes.iter().any(|n| n.kind.is_spiking()) {
        return None;
    }
    let mut sp = Spiking {
        sensilla: Vec::new(),
        clocks: Vec::new(),
        lifs: Vec::new(),
        readouts: Vec::new(),
        next_step: None,
        phase_now: f64::NAN,
    };
    let mut lif_index: HashMap<usize, u32> = HashMap::new();
    let mut sensilla_index: HashMap<usize, usize> = HashMap::new();
    for (i, n) in nodes.iter().enumerate() {
        match n.kind {
            NodeKind::Sensilla { haltere, field } => {
                sensilla_index.insert(i, sp.sensilla.len());
                sp.sensilla.push(SensillaNode {
                    node: i as u32,
                    haltere,
                    field,
                    out: Vec::new(),
                    count: 0,
                });
            }
            NodeKind::Clock(phase) => sp.clocks.push(ClockNode {
                node: i as u32,
                phase,
                value: 0.0,
            }),
            NodeKind::Lif => {
                let l = lif_specs
                    .remove(&i)
                    .expect("every lif node has its parameters");
                lif_index.insert(i, sp.lifs.len() as u32);
                sp.lifs.push(Lif {
                    node: i as u32,
                    tau_s: l.tau_s,
                    threshold: l.threshold,
                    rest: l.rest,
                    reset: l.reset,
                    refractory_steps: l.refractory_steps,
                    once_per_wingbeat: l.once_per_wingbeat,
                    phase: l.phase,
                    currents: Vec::new(),
                    out: Vec::new(),
                    v: l.rest,
                    refractory: 0,
                    last_cycle: i64::MIN,
                    ring: Vec::new(),
                    last_spike_phase: crate::spiking::NO_SPIKE,
                    count: 0,
                });
            }
            _ => {}
        }
    }
    for (i, n) in nodes.iter().enumerate() {
        if let NodeKind::SpikePhase { neuron, reference } = n.kind {
            sp.readouts.push(PhaseReadout {
                node: i as u32,
                lif: lif_index[&(neuron as usize)],
                reference,
            });
        }
    }
    let mut longest = vec![1u32; sp.lifs.len()];
    for &(from, to, weight, delay, spike) in synapses {
        let target = lif_index[&to];
        if !spike {
            sp.lifs[target as usize]
                .currents
                .push((from as u32, weight));
            continue;
        }
        let syn = Synapse {
            target,
            weight,
            delay,
        };
        longest[target as usize] = longest[target as usize].max(delay);
        match lif_index.get(&from) {
            Some(&l) => sp.lifs[l as usize].out.push(syn),
            None => sp.sensilla[sensilla_index[&from]].out.push(syn),
        }
    }
    for (l, &d) in sp.lifs.iter_mut().zip(&longest) {
        l.ring = vec![0.0; d as usize + 1];
    }
    Some(Box::new(sp))
}
