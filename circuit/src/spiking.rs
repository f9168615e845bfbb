//! Spiking nodes: haltere sensilla inputs, the wingbeat-phase clock, leaky integrate-and-fire
//! neurons and spike-phase readouts, run step by step at the sim's integration step.
//!
//! ## When they run
//! A measurement batch carries the wingbeat phase of each integration step it covers and the
//! sensilla spikes of those steps ([`protocol::sensors_to_circuit`]). Before the circuit's
//! update for a measurement with `sample_step = s`, [`crate::Circuit::advance_spiking`] runs every
//! step not yet run up to and including `s`, so the update sees exactly what the spiking nodes
//! did up to its own sample and nothing later; after the batch's last measurement the rest of
//! the batch's steps are run. Every step of a run is run exactly once, in step order, whatever
//! the measurements, so spike times are exact to a step and do not depend on the sensing
//! interval or on the exchange period.
//!
//! ## One step `j` (time step `dt` of the batch)
//! 1. Clocks take `frac(phase_j - phase)`.
//! 2. Sensilla spikes emitted in step `j` go to their nodes: each `sensilla` node counts those of
//!    its haltere (and field), and each of its synapses adds its weight to the target's input
//!    for step `j + delay_steps`.
//! 3. Every `lif` node, in file order: `v += dt / tau * (rest - v + I) + S_j`, where `I` is the
//!    weighted sum of its current inputs (clocks at step `j`, constants) in file order and `S_j`
//!    the synaptic input due at step `j`. During a refractory period `v` stays at `reset`.
//!    With `once_per_wingbeat`, a neuron that has fired in the current wingbeat cycle
//!    (`floor(phase_j - phase)`) stays at `reset` until the next cycle begins.
//!    When `v >= threshold`, it fires: `v = reset`, its spike goes to its
//!    synapses (for step `j + delay_steps`, at least one step later, so the order among lif
//!    nodes does not matter) and the phase of the spike is stored for `spike_phase` readouts.
//!
//! Sums are plain left-to-right sums, as in the rest of the engine: same input, same bits.
//!
//! ## State
//! Membrane potentials, refractory counters, the cycle of the last spike, the synaptic input
//! rings, the phase of the last spike, and the next step to run: all in
//! [`crate::Snapshot::spiking`], so a snapshot restores the spiking circuit exactly.

use std::collections::BTreeMap;

/// A synapse onto a lif node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Synapse {
    /// Index of the target in [`Spiking::lifs`].
    pub target: u32,
    pub weight: f64,
    /// Steps from the spike to its arrival, at least 1.
    pub delay: u32,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct SensillaNode {
    pub node: u32,
    pub haltere: u16,
    pub field: Option<u16>,
    pub out: Vec<Synapse>,
    /// Spikes since the last update.
    pub count: u32,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ClockNode {
    pub node: u32,
    pub phase: f64,
    pub value: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Lif {
    pub node: u32,
    pub tau_s: f64,
    pub threshold: f64,
    pub rest: f64,
    pub reset: f64,
    pub refractory_steps: u32,
    pub once_per_wingbeat: bool,
    pub phase: f64,
    /// Current inputs: (source node, weight), in file order.
    pub currents: Vec<(u32, f64)>,
    pub out: Vec<Synapse>,
    pub v: f64,
    pub refractory: u32,
    /// Wingbeat cycle of the last spike ([`NO_CYCLE`]: none).
    pub last_cycle: i64,
    /// Synaptic input due at step `j` in `ring[j % ring.len()]`.
    pub ring: Vec<f64>,
    /// Wingbeat phase (cycles since time zero) of the last spike; [`NO_SPIKE`] before the first.
    pub last_spike_phase: f64,
    /// Spikes since the last update.
    pub count: u32,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PhaseReadout {
    pub node: u32,
    /// Index of the read neuron in [`Spiking::lifs`].
    pub lif: u32,
    pub reference: f64,
}

/// The spiking part of a circuit.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Spiking {
    pub sensilla: Vec<SensillaNode>,
    pub clocks: Vec<ClockNode>,
    pub lifs: Vec<Lif>,
    pub readouts: Vec<PhaseReadout>,
    /// The next step to run; `None` before the first.
    pub next_step: Option<u64>,
    /// Wingbeat phase of the last step run.
    pub phase_now: f64,
}

/// The last-spike phase of a neuron that has not fired (finite, so snapshots stay JSON).
pub(crate) const NO_SPIKE: f64 = -1e300;
/// The last cycle of a neuron that has not fired.
pub(crate) const NO_CYCLE: i64 = i64::MIN;

/// `x` wrapped into [-0.5, 0.5).
#[inline]
fn wrap_half(x: f64) -> f64 {
    x - (x + 0.5).floor()
}

impl Spiking {
    /// The readout value of `r` at the current phase.
    fn readout(&self, r: &PhaseReadout) -> f64 {
        let l = &self.lifs[r.lif as usize];
        let age = self.phase_now - l.last_spike_phase;
        if age.is_finite() && (0.0..1.0).contains(&age) {
            let p = l.last_spike_phase;
            wrap_half((p - p.floor()) - r.reference)
        } else {
            0.0
        }
    }

    /// Runs one step `step` at wingbeat phase `phase`, time step `dt`, with `spikes` the
    /// sensilla spikes emitted in it; `values` holds every node's activity (constants read).
    pub(crate) fn run_step(
        &mut self,
        step: u64,
        phase: f64,
        dt: f64,
        spikes: &[protocol::sensors_to_circuit::Spike],
        values: &mut [f64],
    ) {
        for c in &mut self.clocks {
            let x = phase - c.phase;
            c.value = x - x.floor();
            values[c.node as usize] = c.value;
        }
        for sp in spikes {
            for s in &mut self.sensilla {
                if s.haltere != sp.haltere || s.field.is_some_and(|f| f != sp.field) {
                    continue;
                }
                s.count += 1;
                for syn in &s.out {
                    let ring = &mut self.lifs[syn.target as usize].ring;
                    let len = ring.len() as u64;
                    ring[((step + syn.delay as u64) % len) as usize] += syn.weight;
                }
            }
        }
        for i in 0..self.lifs.len() {
            let fired = {
                let l = &mut self.lifs[i];
                let len = l.ring.len() as u64;
                let slot = (step % len) as usize;
                let syn = l.ring[slot];
                l.ring[slot] = 0.0;
                let mut terms = l.currents.iter().map(|&(n, w)| w * values[n as usize]);
                let current = match terms.next() {
                    Some(first) => terms.fold(first, |a, t| a + t),
                    None => 0.0,
                };
                let cycle = (phase - l.phase).floor() as i64;
                if l.refractory > 0 {
                    l.refractory -= 1;
                    l.v = l.reset;
                    false
                } else if l.once_per_wingbeat && cycle == l.last_cycle {
                    // Fired in this cycle already: held at reset until the next one.
                    l.v = l.reset;
                    false
                } else {
                    l.v = l.v + dt / l.tau_s * (l.rest - l.v + current) + syn;
                    if l.v >= l.threshold {
                        l.v = l.reset;
                        l.refractory = l.refractory_steps;
                        l.last_cycle = cycle;
                        l.last_spike_phase = phase;
                        l.count += 1;
                        true
                    } else {
                        false
                    }
                }
            };
            if fired {
                for k in 0..self.lifs[i].out.len() {
                    let syn = self.lifs[i].out[k];
                    let ring = &mut self.lifs[syn.target as usize].ring;
                    let len = ring.len() as u64;
                    ring[((step + syn.delay as u64) % len) as usize] += syn.weight;
                }
            }
        }
        self.phase_now = phase;
        self.next_step = Some(step + 1);
    }

    /// Writes the spiking nodes' activities for an update (counts since the last update, clock
    /// values, phase readouts).
    pub fn publish(&self, values: &mut [f64]) {
        for s in &self.sensilla {
            values[s.node as usize] = s.count as f64;
        }
        for l in &self.lifs {
            values[l.node as usize] = l.count as f64;
        }
        for c in &self.clocks {
            values[c.node as usize] = c.value;
        }
        for r in &self.readouts {
            values[r.node as usize] = self.readout(r);
        }
    }

    /// Starts counting spikes for the next update.
    pub fn reset_counts(&mut self) {
        for s in &mut self.sensilla {
            s.count = 0;
        }
        for l in &mut self.lifs {
            l.count = 0;
        }
    }

    /// The state, by node name, for snapshots.
    pub fn state(&self, names: &[String]) -> BTreeMap<String, Vec<f64>> {
        let mut m = BTreeMap::new();
        for l in &self.lifs {
            let next = self.next_step.unwrap_or(0);
            let len = l.ring.len() as u64;
            // [v, refractory, last cycle, last spike phase, count, then the synaptic input due
            // at the next step, the one after, ...].
            let mut v = vec![
                l.v,
                l.refractory as f64,
                l.last_cycle as f64,
                l.last_spike_phase,
                l.count as f64,
            ];
            v.extend((0..len).map(|k| l.ring[((next + k) % len) as usize]));
            m.insert(names[l.node as usize].clone(), v);
        }
        for s in &self.sensilla {
            m.insert(names[s.node as usize].clone(), vec![s.count as f64]);
        }
        for c in &self.clocks {
            m.insert(names[c.node as usize].clone(), vec![c.value]);
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::wrap_half;

    #[test]
    fn wrap_half_maps_into_the_half_open_interval() {
        assert_eq!(wrap_half(0.0), 0.0);
        assert_eq!(wrap_half(0.5), -0.5);
        assert_eq!(wrap_half(-0.5), -0.5);
        assert_eq!(wrap_half(0.75), -0.25);
        assert_eq!(wrap_half(-0.25), -0.25);
    }
}
