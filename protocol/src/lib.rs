//! # flyloop-protocol
//!
//! The contract between flyloop's three processes (`flyloop-sim`, `flyloop-sensors`,
//! `flyloop-circuit`) and the launcher: the message types that travel over iceoryx2, the
//! service names, the schedule that decides when a measurement is taken and when its command
//! acts, the scenario file, the run directory's schema ([`rundir`]: every file and CSV column
//! a run writes, and their one reader), and the one place where the iceoryx2 `Config` is
//! built. No physics; the only I/O is [`rundir`]'s reading of run-directory files.
//!
//! ## Conventions
//! - SI units everywhere, and the unit stands in the field name: `_s`, `_ns`, `_m`, `_m_s`,
//!   `_m_s2`, `_rad`, `_rad_s`, `_rad_s2`, `_n` (newton), `_nm` (newton metre).
//! - World frame: z up, gravity along -z. Body frame: x forward (towards the head), y to the
//!   fly's left, z up (dorsal). Quaternions are stored `[w, x, y, z]` and rotate body-frame
//!   vectors into the world frame.
//! - Simulated time is measured in wingbeats in the schedule (`_wb`) and in seconds or
//!   nanoseconds in messages. Time zero is the start of the run, at a stroke reversal.
//! - Body pitch is the long body axis above the horizontal, nose up positive; roll is positive
//!   right wing down; yaw is positive nose to the left (counter-clockwise seen from above).
//!
//! ## Direction of travel
//! - [`sim_to_sensors`]: one [`sim_to_sensors::IntervalRecord`] per exchange interval.
//! - [`sensors_to_circuit`]: one [`sensors_to_circuit::MeasurementBatch`] per interval.
//! - [`circuit_to_sim`]: one [`circuit_to_sim::CommandBatch`] per interval.
//! - [`control`]: launcher to processes (stop, swap) and the circuit's state snapshot.

pub mod circuit_to_sim;
pub mod control;
pub mod fault;
pub mod header;
pub mod modes;
pub mod rng;
pub mod run_id;
pub mod rundir;
pub use run_id::RunId;
pub mod scenario;
pub mod schedule;
pub mod sensors_to_circuit;
pub mod services;
pub mod sim_to_sensors;
pub mod stage;
pub mod worker;

pub use header::{Header, PROTOCOL_VERSION};
