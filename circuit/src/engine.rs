//! The compiled circuit and its update.
//!
//! ## One update
//! [`Circuit::step`] is one synchronous update `n`, in three phases:
//!
//! 1. **Activities.** Inputs take the afferent values of the measurement, constants their
//!    value, and every delay node of `steps = k` emits `s[n-k]`, the weighted sum of its inputs
//!    stored `k` updates ago (zero before the first `k` updates). Then every neuron and output
//!    is computed once, in a fixed topological order of the graph in which edges *into* delay
//!    nodes are left out (so only a delay can close a cycle; a cycle without one is refused when
//!    the circuit is built): `x_i = f_i(sum_j w_ij x_j)`, every `x_j` being the value of the
//!    *current* update. The sum is `w_1 x_1 + w_2 x_2 + ...` evaluated left to right over the
//!    node's incoming edges in the order the file lists them (an empty sum is 0), each product
//!    and each addition rounded once (no fused multiply-add), so the same expression written
//!    by hand gives the same bits. Among nodes
//!    ready at the same time the one listed first goes first; since each node reads only
//!    finished values, the choice does not change any value.
//! 2. **Delay lines.** Each delay node stores `s[n] = sum_j w_ij x_j` over its incoming edges,
//!    from the activities of phase 1.
//! 3. **Learning.** Every plastic edge changes its weight by the Hebbian rule of Hopfield
//!    (1982), `w[n+1] = w[n] + eta * x_pre[n] * x_post[n]`, then is clamped to its bounds.
//!
//! Every edge in update `n`, in phases 1 and 2, uses the weight `w[n]`; a plastic weight first
//! acts with its new value in update `n + 1`. So a plastic edge whose product is a tonic unit
//! (activity 1) times an error `e` carries `w[n] = w[0] + eta * sum_{i<n} e[i]`: the running
//! integral of the error over the updates before this one.
//!
//! ## Memory
//! Edges are stored in compressed sparse rows by target (offsets, sources, weights), node
//! values in one array, and all delay lines in one ring-buffer array. [`Circuit::step`] does no
//! allocation and reads each edge once per update (edges into neurons and outputs in phase 1,
//! edges into delays in phase 2).

use crate::spiking::{NO_CYCLE, NO_SPIKE};
use protocol::modes::{Mode, MAX_MODES};
use protocol::sensors_to_circuit::{Afferent, MeasurementBatch, N_AFFERENTS};
use std::collections::{BTreeMap, HashMap};

/// How a neuron turns its summed input into its activity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Activation {
    Linear,
    Tanh,
    Relu,
    /// The logistic function `1 / (1 + exp(-x))`.
    Sigmoid,
    /// `x` limited to `[min, max]`.
    Clamp {
        min: f64,
        max: f64,
    },
}

impl Activation {
    #[inline]
    pub fn apply(self, x: f64) -> f64 {
        match self {
            Activation::Linear => x,
            Activation::Tanh => x.tanh(),
            Activation::Relu => x.max(0.0),
            Activation::Sigmoid => 1.0 / (1.0 + (-x).exp()),
            Activation::Clamp { min, max } => x.clamp(min, max),
        }
    }

    /// Name as written in circuit files (bounds not included).
    pub fn name(self) -> &'static str {
        match self {
            Activation::Linear => "linear",
            Activation::Tanh => "tanh",
            Activation::Relu => "relu",
            Activation::Sigmoid => "sigmoid",
            Activation::Clamp { .. } => "clamp",
        }
    }
}

/// The kind of a compiled node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NodeKind {
    Input(Afferent),
    Constant(f64),
    Neuron,
    /// A delay of this many updates (at least 1).
    Delay(u32),
    Output(Mode),
    /// Spikes of the sensilla of one haltere (0 left, 1 right), of one field or all.
    Sensilla {
        haltere: u16,
        field: Option<u16>,
    },
    /// The wingbeat-phase clock, starting its ramp at this phase.
    Clock(f64),
    /// A leaky integrate-and-fire neuron ([`crate::spiking`]).
    Lif,
    /// The phase of the last spike of a lif node (its node index), minus a reference.
    SpikePhase {
        neuron: u32,
        reference: f64,
    },
}

impl NodeKind {
    pub fn name(&self) -> &'static str {
        match self {
            NodeKind::Input(_) => "input",
            NodeKind::Constant(_) => "constant",
            NodeKind::Neuron => "neuron",
            NodeKind::Delay(_) => "delay",
            NodeKind::Output(_) => "output",
            NodeKind::Sensilla { .. } => "sensilla",
            NodeKind::Clock(_) => "clock",
            NodeKind::Lif => "lif",
            NodeKind::SpikePhase { .. } => "spike_phase",
        }
    }

    /// Whether the node is one of the spiking kinds (run step by step, [`crate::spiking`]).
    pub fn is_spiking(&self) -> bool {
        matches!(
            self,
            NodeKind::Sensilla { .. }
                | NodeKind::Clock(_)
                | NodeKind::Lif
                | NodeKind::SpikePhase { .. }
        )
    }
}

/// What a compiled node is, outside the hot loop.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeInfo {
    pub name: String,
    pub kind: NodeKind,
    pub activation: Activation,
}

/// What a compiled edge is, outside the hot loop.
#[derive(Debug, Clone, PartialEq)]
pub struct EdgeInfo {
    pub name: String,
    pub from: u32,
    pub to: u32,
    /// The weight as written (`"K_P"`, `"-1"`, ...), for drawings.
    pub label: String,
    /// Index into the plastic edges, if the edge learns.
    pub plastic: Option<usize>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct DelayLine {
    pub node: u32,
    pub steps: u32,
    /// Start of this line in `delay_buf`.
    pub offset: u32,
    /// Position (relative to `offset`) of the oldest stored sum, `s[n-k]` at the start of
    /// update `n`.
    pub head: u32,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Plastic {
    /// Position of the edge in the CSR arrays.
    pub edge: u32,
    pub pre: u32,
    pub post: u32,
    pub eta: f64,
    pub w_min: f64,
    pub w_max: f64,
}

/// A compiled circuit: the graph in sparse arrays and its whole state. Build one with
/// [`crate::build()`] or [`crate::load()`].
#[derive(Debug, Clone)]
pub struct Circuit {
    pub(crate) name: String,
    pub(crate) description: String,
    pub(crate) source: String,
    pub(crate) nodes: Vec<NodeInfo>,
    /// Edge descriptions in CSR order.
    pub(crate) edges: Vec<EdgeInfo>,
    /// Node and edge (CSR position) indices by name, for lookups and restores.
    pub(crate) node_by_name: HashMap<String, u32>,
    pub(crate) edge_by_name: HashMap<String, u32>,
    /// Node activities of the last update.
    pub(crate) values: Vec<f64>,
    /// CSR by target: incoming edges of node `i` are `in_offsets[i]..in_offsets[i+1]`.
    pub(crate) in_offsets: Vec<u32>,
    pub(crate) in_src: Vec<u32>,
    pub(crate) in_weight: Vec<f64>,
    /// Neurons and outputs in evaluation order, each with its incoming-edge range in the CSR
    /// arrays and its activation: (node, start, end, activation).
    pub(crate) eval: Vec<(u32, u32, u32, Activation)>,
    pub(crate) inputs: Vec<(u32, u32)>,
    pub(crate) constants: Vec<(u32, f64)>,
    pub(crate) outputs: Vec<(u32, Mode)>,
    pub(crate) delays: Vec<DelayLine>,
    pub(crate) delay_buf: Vec<f64>,
    pub(crate) plastic: Vec<Plastic>,
    pub(crate) updates: u64,
    /// The spiking nodes, if any ([`crate::spiking`]).
    pub(crate) spiking: Option<Box<crate::spiking::Spiking>>,
}

impl Circuit {
    /// One synchronous update from one measurement's afferents (module docs: the three phases).
    pub fn step(&mut self, afferents: &[f64; N_AFFERENTS]) {
        let values = &mut self.values[..];
        for &(node, slot) in &self.inputs {
            values[node as usize] = afferents[slot as usize];
        }
        for &(node, value) in &self.constants {
            values[node as usize] = value;
        }
        for d in &self.delays {
            values[d.node as usize] = self.delay_buf[(d.offset + d.head) as usize];
        }
        if let Some(sp) = &self.spiking {
            sp.publish(values);
        }
        for &(i, start, end, act) in &self.eval {
            let sum = weighted_sum(
                values,
                &self.in_src,
                &self.in_weight,
                start as usize,
                end as usize,
            );
            values[i as usize] = act.apply(sum);
        }
        for d in &mut self.delays {
            let i = d.node as usize;
            let sum = weighted_sum(
                values,
                &self.in_src,
                &self.in_weight,
                self.in_offsets[i] as usize,
                self.in_offsets[i + 1] as usize,
            );
            self.delay_buf[(d.offset + d.head) as usize] = sum;
            d.head += 1;
            if d.head == d.steps {
                d.head = 0;
            }
        }
        for p in &self.plastic {
            let w = &mut self.in_weight[p.edge as usize];
            let grown = *w + p.eta * values[p.pre as usize] * values[p.post as usize];
            *w = grown.clamp(p.w_min, p.w_max);
        }
        if let Some(sp) = &mut self.spiking {
            sp.reset_counts();
        }
        self.updates += 1;
    }

    /// Writes the output nodes' activities into their mode slots; other slots are untouched.
    pub fn write_outputs(&self, amplitudes: &mut [f64; MAX_MODES]) {
        for &(node, mode) in &self.outputs {
            amplitudes[mode.slot()] = self.values[node as usize];
        }
    }

    /// The circuit's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn description(&self) -> &str {
        &self.description
    }

    /// Where the circuit was loaded from.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// Updates done so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    pub fn nodes(&self) -> &[NodeInfo] {
        &self.nodes
    }

    /// Edges in storage order (grouped by target).
    pub fn edges(&self) -> &[EdgeInfo] {
        &self.edges
    }

    pub fn node_index(&self, name: &str) -> Option<usize> {
        self.node_by_name.get(name).map(|&i| i as usize)
    }

    /// Position of an edge in [`Circuit::edges`].
    pub fn edge_index(&self, name: &str) -> Option<usize> {
        self.edge_by_name.get(name).map(|&i| i as usize)
    }

    /// The activity of a node after the last update.
    pub fn value(&self, node: &str) -> Option<f64> {
        self.node_index(node).map(|i| self.values[i])
    }

    /// The current weight of an edge (for a plastic edge, the one the next update uses).
    pub fn weight(&self, edge: &str) -> Option<f64> {
        self.edge_index(edge).map(|i| self.in_weight[i])
    }

    /// All node activities, by node index.
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// The modes driven by output nodes, in file order.
    pub fn output_modes(&self) -> Vec<Mode> {
        self.outputs.iter().map(|&(_, m)| m).collect()
    }

    /// The sensilla nodes, in file order: (name, haltere: 0 left, 1 right; field, or `None`
    /// for every field).
    pub fn sensilla_nodes(&self) -> Vec<(&str, u16, Option<u16>)> {
        self.nodes
            .iter()
            .filter_map(|n| match n.kind {
                NodeKind::Sensilla { haltere, field } => Some((n.name.as_str(), haltere, field)),
                _ => None,
            })
            .collect()
    }

    /// The afferents read by input nodes, in file order.
    pub fn input_afferents(&self) -> Vec<Afferent> {
        self.inputs
            .iter()
            .map(|&(node, _)| match self.nodes[node as usize].kind {
                NodeKind::Input(a) => a,
                _ => unreachable!("input list holds only input nodes"),
            })
            .collect()
    }

    /// Number of plastic edges.
    pub fn plastic_edges(&self) -> usize {
        self.plastic.len()
    }

    /// A one-line description: nodes by kind, edges, inputs, outputs.
    pub fn summary(&self) -> String {
        let count = |k: &str| self.nodes.iter().filter(|n| n.kind.name() == k).count();
        let names = |v: Vec<&str>| {
            if v.is_empty() {
                "none".to_string()
            } else {
                v.join(", ")
            }
        };
        let spiking = ["sensilla", "clock", "lif", "spike_phase"]
            .iter()
            .map(|k| (k, count(k)))
            .filter(|(_, n)| *n > 0)
            .map(|(k, n)| format!(", {k} {n}"))
            .collect::<String>();
        format!(
            "{}: nodes {} (input {}, constant {}, neuron {}, delay {}, output {}{spiking}), edges {} (plastic {}); inputs: {}; outputs: {}",
            self.name,
            self.nodes.len(),
            count("input"),
            count("constant"),
            count("neuron"),
            count("delay"),
            count("output"),
            self.edges.len(),
            self.plastic.len(),
            names(self.input_afferents().iter().map(|a| a.name()).collect()),
            names(self.output_modes().iter().map(|m| m.name()).collect()),
        )
    }
}

#[inline]
fn weighted_sum(values: &[f64], src: &[u32], weight: &[f64], start: usize, end: usize) -> f64 {
    // A plain left-to-right sum in file order (no fused multiply-add, no reassociation), so
    // the result is reproducible and equals the same sum written out by hand.
    let mut terms = src[start..end]
        .iter()
        .zip(&weight[start..end])
        .map(|(&j, &w)| w * values[j as usize]);
    let Some(first) = terms.next() else {
        return 0.0;
    };
    terms.fold(first, |sum, t| sum + t)
}

/// The spiking part of the circuit's interface ([`crate::spiking`]: its types and steps).
impl Circuit {
    /// Whether the circuit has spiking nodes.
    pub fn is_spiking(&self) -> bool {
        self.spiking.is_some()
    }

    /// The next integration step the spiking nodes will run (`None` before the first, or for a
    /// circuit without spiking nodes).
    pub fn next_spiking_step(&self) -> Option<u64> {
        self.spiking.as_ref().and_then(|s| s.next_step)
    }

    /// Runs the spiking nodes through every step of `batch` up to and including `through`
    /// that they have not run yet (module docs). Does not allocate.
    pub fn advance_spiking(&mut self, batch: &MeasurementBatch, through: u64) {
        let Some(sp) = self.spiking.as_deref_mut() else {
            return;
        };
        let phases = batch.phases();
        if phases.is_empty() || batch.dt_s.is_nan() || batch.dt_s <= 0.0 {
            return;
        }
        let first = batch.first_step;
        let start = match sp.next_step {
            Some(n) if n > first => n,
            _ => first,
        };
        let end = through.min(first + phases.len() as u64 - 1);
        if start > end {
            return;
        }
        let spikes = batch.spikes();
        let mut k = spikes.partition_point(|s| s.step < start);
        for step in start..=end {
            let from = k;
            while k < spikes.len() && spikes[k].step == step {
                k += 1;
            }
            sp.run_step(
                step,
                phases[(step - first) as usize],
                batch.dt_s,
                &spikes[from..k],
                &mut self.values,
            );
        }
    }

    /// The wingbeat phase of the last spike of lif node `node` (cycles since time zero), if it
    /// has fired.
    pub fn last_spike_phase(&self, node: &str) -> Option<f64> {
        let i = self.node_index(node)? as u32;
        let l = self.spiking.as_ref()?.lifs.iter().find(|l| l.node == i)?;
        (l.last_spike_phase > NO_SPIKE).then_some(l.last_spike_phase)
    }

    /// The membrane potential of lif node `node`.
    pub fn membrane(&self, node: &str) -> Option<f64> {
        let i = self.node_index(node)? as u32;
        let l = self.spiking.as_ref()?.lifs.iter().find(|l| l.node == i)?;
        Some(l.v)
    }

    /// (state by node name, next step, phase of the last step run).
    pub(crate) fn spiking_state(&self) -> (BTreeMap<String, Vec<f64>>, Option<u64>, Option<f64>) {
        match &self.spiking {
            None => (BTreeMap::new(), None, None),
            Some(s) => {
                let names: Vec<String> = self.nodes.iter().map(|n| n.name.clone()).collect();
                let phase = s.phase_now.is_finite().then_some(s.phase_now);
                (s.state(&names), s.next_step, phase)
            }
        }
    }

    /// Restores the spiking state by node name; returns (restored, unmapped, missing, resized).
    pub(crate) fn restore_spiking(
        &mut self,
        state: &BTreeMap<String, Vec<f64>>,
        next_step: Option<u64>,
        phase_now: Option<f64>,
    ) -> (usize, Vec<String>, Vec<String>, Vec<String>) {
        let mut restored = 0;
        let mut unmapped = Vec::new();
        let mut missing = Vec::new();
        let mut resized = Vec::new();
        let Some(sp) = self.spiking.as_deref_mut() else {
            unmapped.extend(state.keys().map(|k| format!("spiking state {k}")));
            return (0, unmapped, missing, resized);
        };
        if next_step.is_some() {
            sp.next_step = next_step;
        }
        if let Some(p) = phase_now {
            sp.phase_now = p;
        }
        let next = sp.next_step.unwrap_or(0);
        let name_of = |i: u32| self.nodes[i as usize].name.clone();
        for (name, v) in state {
            let Some(&idx) = self.node_by_name.get(name) else {
                unmapped.push(format!("spiking state {name}"));
                continue;
            };
            if let Some(l) = sp.lifs.iter_mut().find(|l| l.node == idx) {
                if v.len() < 5 {
                    unmapped.push(format!("spiking state {name} (too short)"));
                    continue;
                }
                l.v = v[0];
                l.refractory = v[1] as u32;
                l.last_cycle = if v[2] <= NO_CYCLE as f64 {
                    NO_CYCLE
                } else {
                    v[2] as i64
                };
                l.last_spike_phase = v[3];
                l.count = v[4] as u32;
                let len = l.ring.len();
                let given = &v[5..];
                if given.len() != len {
                    resized.push(format!("synaptic ring {name} ({} -> {len})", given.len()));
                }
                for k in 0..len {
                    l.ring[((next + k as u64) % len as u64) as usize] =
                        given.get(k).copied().unwrap_or(0.0);
                }
                restored += 1;
            } else if let Some(s) = sp.sensilla.iter_mut().find(|s| s.node == idx) {
                s.count = v.first().copied().unwrap_or(0.0) as u32;
                restored += 1;
            } else if let Some(c) = sp.clocks.iter_mut().find(|c| c.node == idx) {
                c.value = v.first().copied().unwrap_or(0.0);
                restored += 1;
            } else {
                unmapped.push(format!("spiking state {name}"));
            }
        }
        for l in &sp.lifs {
            let n = name_of(l.node);
            if !state.contains_key(&n) {
                missing.push(format!("spiking state {n}"));
            }
        }
        for s in &sp.sensilla {
            let n = name_of(s.node);
            if !state.contains_key(&n) {
                missing.push(format!("spiking state {n}"));
            }
        }
        (restored, unmapped, missing, resized)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn activations_do_what_they_say() {
        assert_eq!(Activation::Linear.apply(-2.5), -2.5);
        assert_eq!(Activation::Relu.apply(-2.5), 0.0);
        assert_eq!(Activation::Relu.apply(2.5), 2.5);
        assert_eq!(Activation::Tanh.apply(0.3), 0.3f64.tanh());
        assert_eq!(Activation::Sigmoid.apply(0.0), 0.5);
        let c = Activation::Clamp {
            min: -1.0,
            max: 0.5,
        };
        assert_eq!(c.apply(-3.0), -1.0);
        assert_eq!(c.apply(3.0), 0.5);
        assert_eq!(c.apply(0.25), 0.25);
    }
}
