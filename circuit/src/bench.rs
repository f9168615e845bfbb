//! A plain timing of the circuit update (no statistics framework): a random sparse circuit
//! from [`crate::synth::random_sparse`], stepped with random afferents.

use crate::build::build;
use crate::error::CircuitError;
use crate::synth::random_sparse;
use protocol::modes::MAX_MODES;
use protocol::rng::Xoshiro256;
use protocol::sensors_to_circuit::{Afferent, N_AFFERENTS};
use std::fmt;
use std::time::Instant;

/// Half a wingbeat at the default 250 Hz, s: the exchange interval an update must fit into.
pub const HALF_WINGBEAT_S: f64 = 0.002;

/// What [`time_updates`] measured.
#[derive(Debug, Clone)]
pub struct BenchReport {
    /// The circuit's one-line summary.
    pub summary: String,
    pub neurons: usize,
    pub edges: usize,
    pub updates: usize,
    /// Mean wall time of one update, s.
    pub seconds_per_update: f64,
    /// Sum of the final outputs, printed so the work cannot be optimized away.
    pub checksum: f64,
}

impl fmt::Display for BenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} neurons, {} edges: {:.2} us per update over {} updates, {:.0} updates per half-wingbeat at 250 Hz (checksum {:e})",
            self.neurons,
            self.edges,
            self.seconds_per_update * 1e6,
            self.updates,
            HALF_WINGBEAT_S / self.seconds_per_update,
            self.checksum
        )
    }
}

/// Times `updates` updates of a random circuit of `neurons` neurons with `fan_in` inputs each,
/// after a warm-up of a tenth as many.
pub fn time_updates(
    neurons: usize,
    fan_in: usize,
    updates: usize,
) -> Result<BenchReport, CircuitError> {
    let mut c = build(&random_sparse(neurons, fan_in, 1), &Default::default())?;
    let mut afferents = [0.0; N_AFFERENTS];
    let mut rng = Xoshiro256::seed(2);
    let mut step = |c: &mut crate::Circuit| {
        afferents[Afferent::Pitch.slot()] = rng.next_f64() - 0.5;
        afferents[Afferent::PitchRate.slot()] = 10.0 * (rng.next_f64() - 0.5);
        c.step(&afferents);
    };
    for _ in 0..(updates / 10).max(1) {
        step(&mut c);
    }
    let updates = updates.max(1);
    let t0 = Instant::now();
    for _ in 0..updates {
        step(&mut c);
    }
    let seconds_per_update = t0.elapsed().as_secs_f64() / updates as f64;
    let mut out = [0.0; MAX_MODES];
    c.write_outputs(&mut out);
    Ok(BenchReport {
        summary: c.summary(),
        neurons,
        edges: c.edges().len(),
        updates,
        seconds_per_update,
        checksum: out.iter().sum(),
    })
}
