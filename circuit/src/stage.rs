//! The circuit stage: what the circuit process (and the in-process twin) drives once per
//! exchange interval.

use crate::engine::Circuit;
use crate::error::CircuitError;
use crate::shipped::load;
use crate::snapshot::{RestoreReport, Snapshot};
use protocol::circuit_to_sim::CommandBatch;
use protocol::modes::{Mode, MAX_MODES};
use protocol::scenario::section;
use protocol::sensors_to_circuit::{
    MeasurementBatch, MAX_MEASUREMENTS_PER_INTERVAL, MAX_SPIKES_PER_INTERVAL,
};
use protocol::stage::Answer;
use protocol::Header;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// The `[circuit]` table of a scenario.
///
/// ```toml
/// [circuit]
/// file = "pid-pitch"        # a shipped circuit, or a path relative to the scenario's directory
/// params.K_P = 0.7          # overrides of the file's [params]
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CircuitConfig {
    /// A shipped circuit name or a circuit file path. Default: `pd-time-delayed`.
    pub file: String,
    /// Values that replace the file's `[params]` of the same name; a name the file does not
    /// have is refused.
    pub params: BTreeMap<String, f64>,
}

impl Default for CircuitConfig {
    fn default() -> Self {
        Self {
            file: "pd-time-delayed".to_string(),
            params: BTreeMap::new(),
        }
    }
}

/// A built circuit ready to answer measurement batches.
#[derive(Debug, Clone)]
pub struct CircuitStage {
    circuit: Circuit,
}

impl CircuitStage {
    /// Loads, validates and builds the configured circuit; `base_dir` resolves relative paths.
    pub fn new(cfg: &CircuitConfig, base_dir: &Path) -> Result<CircuitStage, CircuitError> {
        Ok(Self::from_circuit(load(&cfg.file, base_dir, &cfg.params)?))
    }

    /// Wraps an already built circuit.
    pub fn from_circuit(circuit: Circuit) -> CircuitStage {
        CircuitStage { circuit }
    }

    /// One synchronous update per measurement, in order; writes `out.items[..batch.n]`
    /// (measurement index, sensing time, amplitudes by mode slot; modes with no output node
    /// stay 0) and sets `out.n`. The header of `out` is left to the caller. Does not allocate.
    ///
    /// A batch claiming more than [`MAX_MEASUREMENTS_PER_INTERVAL`] measurements is read up to
    /// that many (the batch cannot hold more).
    pub fn process(&mut self, batch: &MeasurementBatch, out: &mut CommandBatch) {
        let n = (batch.n as usize).min(MAX_MEASUREMENTS_PER_INTERVAL);
        for (m, c) in batch.items[..n].iter().zip(&mut out.items[..n]) {
            // Spiking nodes first run every step up to the measurement's own sample.
            self.circuit.advance_spiking(batch, m.sample_step);
            self.circuit.step(&m.afferents);
            c.measurement_index = m.index;
            c.t_s = m.t_s;
            c.amplitudes = [0.0; MAX_MODES];
            self.circuit.write_outputs(&mut c.amplitudes);
        }
        // Then the rest of the interval's steps.
        self.circuit.advance_spiking(batch, u64::MAX);
        out.n = n as u32;
    }

    /// The circuit's whole state (activities, delay lines, plastic weights).
    pub fn snapshot(&self) -> Snapshot {
        self.circuit.snapshot()
    }

    /// Restores a snapshot by node and edge name.
    pub fn restore(&mut self, s: &Snapshot) -> RestoreReport {
        self.circuit.restore(s)
    }

    /// The modes this circuit drives, in file order.
    pub fn output_modes(&self) -> Vec<Mode> {
        self.circuit.output_modes()
    }

    /// The circuit itself, for inspection.
    pub fn circuit(&self) -> &Circuit {
        &self.circuit
    }
}

/// The circuit stage with its messages' framing: what both the process and the twin loop drive.
#[derive(Debug, Clone)]
pub struct FramedCircuit {
    pub stage: CircuitStage,
    pub run_id: u64,
    pub instance_id: u64,
    sequence: u64,
    /// Protocol version written into headers (ours unless pretending, in tests).
    pub protocol_version: u32,
}

impl FramedCircuit {
    pub fn from_table(
        table: &toml::Table,
        base_dir: &std::path::Path,
        run_id: u64,
        instance_id: u64,
    ) -> anyhow::Result<Self> {
        let cfg: CircuitConfig = section(table, "circuit")?;
        Ok(Self::new(
            CircuitStage::new(&cfg, base_dir)?,
            run_id,
            instance_id,
        ))
    }

    pub fn new(stage: CircuitStage, run_id: u64, instance_id: u64) -> Self {
        Self {
            stage,
            run_id,
            instance_id,
            sequence: 0,
            protocol_version: protocol::PROTOCOL_VERSION,
        }
    }
}

/// Why the circuit stage refused a measurement batch.
#[derive(Debug, thiserror::Error)]
pub enum AnswerError {
    #[error(transparent)]
    Header(#[from] protocol::header::HeaderError),
    /// The sensilla emitted more spikes in one exchange than its message carries: a spiking
    /// circuit would run on a truncated spike train, so the run stops instead.
    #[error(
        "exchange interval {interval} (integration steps {first_step} to {last_step}): the haltere sensilla \
         emitted {emitted} spikes, more than the {limit} one measurement message carries, and the \
         spiking circuit reads every spike; the run stops rather than fly on {dropped} lost spikes. \
         Use fewer sensilla (the fields' `units` in the file of sensors.sensilla_file), narrower \
         windows, or more exchanges per wingbeat (schedule.exchanges_per_wingbeat: an exchange \
         covers 1/exchanges_per_wingbeat of a wingbeat, whatever the sensing interval)"
    )]
    SpikeOverflow {
        interval: u64,
        first_step: u64,
        last_step: u64,
        emitted: u64,
        dropped: u64,
        limit: usize,
    },
}

impl FramedCircuit {
    /// Whether the circuit can answer `batch`: it is of this run and protocol, and all its
    /// spikes are there (or the circuit does not read spikes). [`Answer::answer`] checks it
    /// first, and so does the circuit process before an answer hook takes the circuit's place;
    /// a refused batch's command is never sent (`Outbox::try_send_reused`).
    pub fn check(&self, batch: &MeasurementBatch) -> Result<(), AnswerError> {
        batch.header.check(self.run_id)?;
        if batch.dropped_spikes == 0 || !self.stage.circuit().is_spiking() {
            return Ok(());
        }
        Err(AnswerError::SpikeOverflow {
            interval: batch.header.interval,
            first_step: batch.first_step,
            last_step: (batch.first_step + batch.n_steps as u64).saturating_sub(1),
            emitted: batch.spikes_emitted(),
            dropped: batch.dropped_spikes as u64,
            limit: MAX_SPIKES_PER_INTERVAL,
        })
    }
}

impl Answer<MeasurementBatch> for FramedCircuit {
    type Output = CommandBatch;
    type Error = AnswerError;

    /// Answers one interval's measurements; refuses a batch from another run or protocol, and
    /// one whose spikes overflowed the message when the circuit reads spikes
    /// ([`AnswerError::SpikeOverflow`]).
    fn answer(
        &mut self,
        batch: &MeasurementBatch,
        out: &mut CommandBatch,
    ) -> Result<(), AnswerError> {
        self.check(batch)?;
        out.header = Header::new(
            self.run_id,
            self.instance_id,
            batch.header.interval,
            batch.header.sim_time_ns,
            self.sequence,
        );
        out.header.protocol_version = self.protocol_version;
        self.sequence += 1;
        self.stage.process(batch, out);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::sensors_to_circuit::Afferent;
    use protocol::Header;

    #[test]
    fn config_defaults_and_refuses_unknown_fields() {
        let c: CircuitConfig = toml::from_str("").unwrap();
        assert_eq!(c, CircuitConfig::default());
        let c: CircuitConfig =
            toml::from_str("file = \"pid-pitch\"\nparams.K_P = 0.7\nparams.DERIV_STEPS = 2")
                .unwrap();
        assert_eq!(c.params["K_P"], 0.7);
        // Integers are numbers too (sweeps write them).
        assert_eq!(c.params["DERIV_STEPS"], 2.0);
        assert!(toml::from_str::<CircuitConfig>("fil = \"x\"").is_err());
    }

    #[test]
    fn process_answers_every_measurement_in_order() {
        let cfg = CircuitConfig {
            file: "pd-time-delayed".into(),
            params: BTreeMap::from([("K_THETA".into(), -2.0), ("K_OMEGA".into(), -0.5)]),
        };
        let mut stage = CircuitStage::new(&cfg, Path::new(".")).unwrap();
        assert_eq!(stage.output_modes(), vec![Mode::StrokeOffset]);
        let mut batch = MeasurementBatch::empty(Header::default());
        batch.n = 3;
        for (i, m) in batch.items[..3].iter_mut().enumerate() {
            m.index = 10 + i as u64;
            m.t_s = 0.002 * i as f64;
            m.afferents[Afferent::Pitch.slot()] = 0.1 * (i as f64 + 1.0);
            m.afferents[Afferent::PitchRate.slot()] = 1.0;
        }
        let mut out = CommandBatch::empty(Header::default());
        out.items[3].amplitudes[0] = 99.0; // beyond n: must stay untouched
        out.items[0].amplitudes[5] = 99.0; // a mode with no output: must be zeroed
        stage.process(&batch, &mut out);
        assert_eq!(out.n, 3);
        for (i, c) in out.items().iter().enumerate() {
            assert_eq!(c.measurement_index, 10 + i as u64);
            assert_eq!(c.t_s, 0.002 * i as f64);
            let theta = 0.1 * (i as f64 + 1.0);
            assert_eq!(
                c.amplitudes[Mode::StrokeOffset.slot()],
                -2.0 * theta + -0.5 * 1.0
            );
            assert!(c.amplitudes[1..].iter().all(|&a| a == 0.0));
        }
        assert_eq!(out.items[3].amplitudes[0], 99.0);
    }
}
