//! # flyloop-circuit
//!
//! The neural circuit of flyloop: a directed graph of nodes and weighted edges, read from a
//! TOML circuit file, updated once per measurement, whose output nodes set the amplitudes of
//! the command modes (docs/design.md §6).
//!
//! - [`spec`]: the circuit file format and its parsed, line-annotated form.
//! - [`build()`]: validation (every refusal names file, line and reason) and compilation into
//!   sparse arrays.
//! - [`Circuit`]: one update ([`Circuit::step`]); its module docs define the update order
//!   exactly: activities in a fixed topological order in which delay nodes break cycles, then
//!   delay lines, then Hebbian learning (`w += eta * x_pre * x_post`, Hopfield 1982).
//! - [`spiking`]: sensilla inputs, the wingbeat-phase clock, leaky integrate-and-fire neurons
//!   and spike-phase readouts, run at every integration step between measurements.
//! - [`Snapshot`]: the whole state, serializable, restorable by node and edge name.
//! - [`CircuitStage`]: what the circuit process drives, batch by batch.
//! - [`shipped`]: the circuits of `circuits/`, embedded: `pid-pitch`, `pd-time-delayed`,
//!   `pid-3axis`.
//! - [`draw`]: Graphviz dot and a self-made layered SVG.
//! - [`synth`] and [`mod@bench`]: random sparse circuits, and a plain timing of their update
//!   (`flyloop-circuit bench`).
//! - [`process`]: the circuit process's IPC loop (`flyloop-circuit serve`).
//!
//! ## Conventions
//! Units and signs are those of `protocol`: SI, body x forward, y left, z up; afferents and
//! modes are named by their `protocol` names (`pitch_rad`, `stroke_offset`, ...), and an
//! output's activity is the mode amplitude in the mode's unit. Gains in the shipped circuits
//! are per update: a circuit does not know the sensing interval.
//!
//! ## Example
//! ```
//! use circuit::{CircuitConfig, CircuitStage};
//! use protocol::{circuit_to_sim::CommandBatch, sensors_to_circuit::{Afferent, MeasurementBatch}};
//! use protocol::{modes::Mode, Header};
//!
//! let cfg = CircuitConfig { file: "pd-time-delayed".into(), ..Default::default() };
//! let mut stage = CircuitStage::new(&cfg, std::path::Path::new(".")).unwrap();
//! let mut batch = MeasurementBatch::empty(Header::default());
//! batch.n = 1;
//! batch.items[0].afferents[Afferent::Pitch.slot()] = 0.1; // nose 0.1 rad high
//! let mut out = CommandBatch::empty(Header::default());
//! stage.process(&batch, &mut out);
//! assert!(out.items[0].amplitudes[Mode::StrokeOffset.slot()] < 0.0); // strokes move back
//! ```

pub mod bench;
pub mod build;
pub mod draw;
pub mod engine;
pub mod error;
pub mod process;
pub mod shipped;
pub mod snapshot;
pub mod spec;
pub mod spiking;
pub mod stage;
pub mod synth;

pub use build::build;
pub use engine::{Activation, Circuit, NodeKind};
pub use error::{CircuitError, Problem};
pub use shipped::{load, load_reporting_all, load_spec, validate_file, CircuitProblems};
pub use snapshot::{RestoreReport, Snapshot};
pub use spec::{parse, Spec};
pub use stage::{AnswerError, CircuitConfig, CircuitStage, FramedCircuit};
