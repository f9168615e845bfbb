//! The circuit's whole state as one serializable value, and its restoration by name.
//!
//! A snapshot holds everything that carries over from one update to the next: the node
//! activities, the contents of every delay line and the weight of every plastic edge, plus the
//! update count. Fixed weights are not state: they come from the file and its parameters, so a
//! replacement circuit with other gains keeps its own. Restoring maps everything by node and
//! edge name, so a snapshot can be restored into a different circuit (a new version of the
//! file, another circuit sharing some names); what does not map is reported, never guessed.
//!
//! Snapshots are serde values. With JSON (`serde_json` with its exact float parsing, which
//! this crate turns on) a snapshot round-trips bit for bit as long as every number is finite;
//! JSON has no NaN or infinity, and `serde_json` writes them as `null`. A snapshot the circuit
//! wrote always restores: a `null` reads back as not finite, and restoring a value that is not
//! finite keeps the receiving circuit's own (fresh) value instead and reports it.

use crate::engine::Circuit;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;

/// Version of the snapshot layout.
pub const SNAPSHOT_FORMAT: u32 = 1;

/// The whole state of a circuit after some update.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Snapshot {
    /// [`SNAPSHOT_FORMAT`] of the writer.
    pub format: u32,
    /// Name of the circuit the snapshot was taken from.
    pub circuit: String,
    /// Updates done when the snapshot was taken.
    pub updates: u64,
    /// Activity of every node after the last update, by node name.
    #[serde(deserialize_with = "null_as_nan::map")]
    pub activities: BTreeMap<String, f64>,
    /// The stored input sums of every delay node, by node name, newest first: after update
    /// `n - 1`, `[s[n-1], s[n-2], ..., s[n-k]]`, so the next update emits the last entry.
    #[serde(deserialize_with = "null_as_nan::map_of_lines")]
    pub delay_lines: BTreeMap<String, Vec<f64>>,
    /// Weight of every plastic edge (the one the next update uses), by edge name.
    #[serde(deserialize_with = "null_as_nan::map")]
    pub weights: BTreeMap<String, f64>,
    /// State of the spiking nodes by node name ([`crate::spiking`]): for a lif node `[v,
    /// refractory steps left, cycle of the last spike, phase of the last spike, spikes since the
    /// last update, synaptic input due at the next step, at the one after, ...]`; for a sensilla
    /// node `[spikes since the last update]`; for a clock `[value]`. Absent for circuits
    /// without spiking nodes.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub spiking: BTreeMap<String, Vec<f64>>,
    /// The next integration step the spiking nodes run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spiking_next_step: Option<u64>,
    /// The wingbeat phase of the last step they ran.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spiking_phase: Option<f64>,
}

/// Reading `null` (how JSON writes a number that is not finite) back as NaN.
mod null_as_nan {
    use serde::{Deserialize, Deserializer};
    use std::collections::BTreeMap;

    pub fn map<'de, D: Deserializer<'de>>(d: D) -> Result<BTreeMap<String, f64>, D::Error> {
        let m = BTreeMap::<String, Option<f64>>::deserialize(d)?;
        Ok(m.into_iter()
            .map(|(k, v)| (k, v.unwrap_or(f64::NAN)))
            .collect())
    }

    pub fn map_of_lines<'de, D: Deserializer<'de>>(
        d: D,
    ) -> Result<BTreeMap<String, Vec<f64>>, D::Error> {
        let m = BTreeMap::<String, Vec<Option<f64>>>::deserialize(d)?;
        Ok(m.into_iter()
            .map(|(k, v)| (k, v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect()))
            .collect())
    }
}

impl Snapshot {
    /// The entries that are not finite (they cannot be written to JSON as numbers).
    pub fn non_finite(&self) -> Vec<String> {
        let mut v = Vec::new();
        for (k, x) in &self.activities {
            if !x.is_finite() {
                v.push(format!("activity {k}"));
            }
        }
        for (k, line) in &self.delay_lines {
            if line.iter().any(|x| !x.is_finite()) {
                v.push(format!("delay line {k}"));
            }
        }
        for (k, x) in &self.weights {
            if !x.is_finite() {
                v.push(format!("plastic weight {k}"));
            }
        }
        v
    }
}

/// What [`Circuit::restore`] did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RestoreReport {
    /// Values restored (activities, delay lines and weights).
    pub restored: usize,
    /// Entries of the snapshot that name nothing in this circuit (or a fixed edge), ignored.
    pub unmapped: Vec<String>,
    /// State of this circuit the snapshot did not have; it kept its value.
    pub missing: Vec<String>,
    /// Delay lines restored from a line of another length: the newest sums were kept, the
    /// rest of a longer line was filled with zeros.
    pub resized: Vec<String>,
    /// The snapshot came from another format version or another circuit name.
    pub notes: Vec<String>,
    /// Values that were not finite in the snapshot: this circuit kept its own (an activity or
    /// weight its fresh value, a delay line's entry zero).
    pub reset: Vec<String>,
}

impl RestoreReport {
    /// True when every entry mapped both ways and nothing was resized.
    pub fn is_exact(&self) -> bool {
        self.unmapped.is_empty()
            && self.missing.is_empty()
            && self.resized.is_empty()
            && self.reset.is_empty()
    }
}

impl fmt::Display for RestoreReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "restored {} values", self.restored)?;
        let list = |f: &mut fmt::Formatter<'_>, what: &str, v: &[String]| {
            if v.is_empty() {
                Ok(())
            } else {
                write!(f, "; {what}: {}", v.join(", "))
            }
        };
        list(f, "not in this circuit", &self.unmapped)?;
        list(f, "not in the snapshot", &self.missing)?;
        list(f, "resized", &self.resized)?;
        list(
            f,
            "not finite in the snapshot, kept this circuit's own value",
            &self.reset,
        )?;
        list(f, "notes", &self.notes)
    }
}

/// The longest JSON text a snapshot of this shape can have: every number written at its
/// longest (`-2.2250738585072014e-308`, 24 characters; counts at `u64::MAX`). What the circuit
/// process must fit in one snapshot message whatever values its state takes.
pub fn longest_text_bytes(s: &Snapshot) -> usize {
    const LONGEST: f64 = -2.2250738585072014e-308;
    let mut w = s.clone();
    w.updates = u64::MAX;
    for v in w.activities.values_mut().chain(w.weights.values_mut()) {
        *v = LONGEST;
    }
    for line in w.delay_lines.values_mut().chain(w.spiking.values_mut()) {
        line.iter_mut().for_each(|v| *v = LONGEST);
    }
    if let Some(n) = w.spiking_next_step.as_mut() {
        *n = u64::MAX;
    }
    if let Some(p) = w.spiking_phase.as_mut() {
        *p = LONGEST;
    }
    serde_json::to_string(&w)
        .map(|t| t.len())
        .unwrap_or(usize::MAX)
}

impl Circuit {
    /// The whole state after the last update.
    pub fn snapshot(&self) -> Snapshot {
        let activities = self
            .nodes
            .iter()
            .zip(&self.values)
            .map(|(n, &v)| (n.name.clone(), v))
            .collect();
        let delay_lines = self
            .delays
            .iter()
            .map(|d| {
                let k = d.steps as usize;
                let line = (0..k)
                    .map(|i| self.delay_buf[d.offset as usize + (d.head as usize + k - 1 - i) % k])
                    .collect();
                (self.nodes[d.node as usize].name.clone(), line)
            })
            .collect();
        let weights = self
            .plastic
            .iter()
            .map(|p| {
                let e = p.edge as usize;
                (self.edges[e].name.clone(), self.in_weight[e])
            })
            .collect();
        let (spiking, spiking_next_step, spiking_phase) = self.spiking_state();
        Snapshot {
            format: SNAPSHOT_FORMAT,
            circuit: self.name.clone(),
            updates: self.updates,
            activities,
            delay_lines,
            weights,
            spiking,
            spiking_next_step,
            spiking_phase,
        }
    }

    /// Restores a snapshot by node and edge names; see [`RestoreReport`] for what did not map.
    pub fn restore(&mut self, s: &Snapshot) -> RestoreReport {
        let mut report = RestoreReport::default();
        if s.format != SNAPSHOT_FORMAT {
            report.notes.push(format!(
                "snapshot format {} read by format {SNAPSHOT_FORMAT}",
                s.format
            ));
        }
        if s.circuit != self.name {
            report.notes.push(format!(
                "snapshot of circuit {:?} restored into {:?}",
                s.circuit, self.name
            ));
        }
        self.updates = s.updates;

        for (name, &v) in &s.activities {
            match self.node_index(name) {
                Some(_) if !v.is_finite() => report.reset.push(format!("activity {name}")),
                Some(i) => {
                    self.values[i] = v;
                    report.restored += 1;
                }
                None => report.unmapped.push(format!("activity {name}")),
            }
        }
        for n in &self.nodes {
            if !s.activities.contains_key(&n.name) {
                report.missing.push(format!("activity {}", n.name));
            }
        }

        for (name, line) in &s.delay_lines {
            let Some(d) = self
                .node_index(name)
                .and_then(|i| self.delays.iter().position(|d| d.node as usize == i))
            else {
                report.unmapped.push(format!("delay line {name}"));
                continue;
            };
            let d = &mut self.delays[d];
            let k = d.steps as usize;
            if line.len() != k {
                report
                    .resized
                    .push(format!("delay line {name} ({} -> {k})", line.len()));
            }
            if line.iter().any(|x| !x.is_finite()) {
                report.reset.push(format!("delay line {name}"));
            }
            // Oldest first from the head: slot j holds s[n-k+j], which is line[k-1-j].
            d.head = 0;
            for j in 0..k {
                self.delay_buf[d.offset as usize + j] = line
                    .get(k - 1 - j)
                    .copied()
                    .filter(|x| x.is_finite())
                    .unwrap_or(0.0);
            }
            report.restored += 1;
        }
        for d in &self.delays {
            let name = &self.nodes[d.node as usize].name;
            if !s.delay_lines.contains_key(name) {
                report.missing.push(format!("delay line {name}"));
            }
        }

        for (name, &w) in &s.weights {
            let plastic_edge = self
                .edge_index(name)
                .filter(|&e| self.edges[e].plastic.is_some());
            match plastic_edge {
                Some(_) if !w.is_finite() => report.reset.push(format!("plastic weight {name}")),
                Some(e) => {
                    self.in_weight[e] = w;
                    report.restored += 1;
                }
                None => report.unmapped.push(format!("plastic weight {name}")),
            }
        }
        for p in &self.plastic {
            let name = &self.edges[p.edge as usize].name;
            if !s.weights.contains_key(name) {
                report.missing.push(format!("plastic weight {name}"));
            }
        }

        if self.is_spiking() || !s.spiking.is_empty() {
            let (restored, unmapped, missing, resized) =
                self.restore_spiking(&s.spiking, s.spiking_next_step, s.spiking_phase);
            report.restored += restored;
            report.unmapped.extend(unmapped);
            report.missing.extend(missing);
            report.resized.extend(resized);
        }

        report
    }
}
