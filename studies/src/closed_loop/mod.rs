//! The fly's closed loop as a [`PeriodicLoop`]: the sim, sensor and circuit stages of the
//! in-process twin ([`flight::twin::Twin`]), driven interval by interval in the twin's order, restarted from copies of
//! one state at a period boundary (see [`sim::analysis::closed_loop`] for the method).
//!
//! The period is the least common multiple of the wingbeat and `Ts` (`Ts = p/q` wingbeats in
//! lowest terms: `p` wingbeats, `q` measurements), and of the sensors' own clock
//! ([`sensors::SensorStage::clock_steps`]: the haltere decoder refreshes the integral's rate
//! every 12 of 100 steps, so through the halteres the period is a multiple of 3 wingbeats). The
//! coordinates of the loop's state at a period boundary:
//!
//! - the body's longitudinal state `[U_x, U_z, theta, omega]` (world forward and vertical
//!   velocity, pitch, pitch rate) when the circuit drives only symmetric modes and reads no
//!   lateral afferent (the lateral states then stay zero by the wings' mirror symmetry), the
//!   full rigid-body state `[U_x, U_y, U_z, roll, pitch, yaw, roll, pitch and yaw rates]`
//!   otherwise ([`BodyCoordinates`]); position does not enter the dynamics (circuits that
//!   read the altitude are refused);
//! - the command memory of every mode the circuit drives: the amplitude held, then the level of
//!   every blend running or pending (commands computed and not yet acting);
//! - the circuit's delay lines and plastic weights (its node activities are overwritten at
//!   every update before they are read, so they carry nothing over).
//!
//! - the sensors stage's memory, exported and imported by the stage
//!   ([`sensors::SensorStage::memory`]): for the halteres, the decoder's window of sensilla
//!   signals (every entry its next readings fit or take the drift from), the integrated pitch
//!   and roll's error, the integral's rate, and over the full state the wings' motion the
//!   efference copy reads; nothing for the ideal senses.
//!
//! Not a coordinate: the sensors' integrated attitude is perturbed with the body (its error
//! against the true attitude, the integral's memory, is kept). That error is a neutral
//! direction of the gyro loop: an offset of the sensed pitch moves the whole controlled flight
//! to another steady state, a multiplier of exactly 1 that says nothing about stability.
//!
//! The module's parts: `periodic` (the loop as a [`PeriodicLoop`] and the analysis of one
//! schedule), `delay` (the critical-delay search), `sweep` (the sweep over Ts), `gains` (gain
//! tuning), `report` (the command's text and JSON) and `pool` (its thread pool).

use anyhow::{bail, Context};
use flight::scenario::set_dotted;
use flight::twin::{Observer, Twin, Unobserved};
use glam::{DQuat, DVec3};
use protocol::modes::Mode;
use protocol::sensors_to_circuit::Afferent;
use sim::analysis::closed_loop::{
    analyze_loop, rational, ClosedLoopAnalysis, NoOrbit, PeriodicLoop,
};
use sim::analysis::floquet::ShootingOptions;
use sim::process::{SimSettings, SimStage};
use sim::{euler_rad, BodyState, FlightSim};
use std::io::Write;
use std::path::{Path, PathBuf};

mod delay;
mod gains;
mod periodic;
mod pool;
mod report;
mod sweep;

use delay::*;
pub use delay::{axis_critical_delays, axis_moduli_with, AxisSearch};
pub use gains::*;
pub use periodic::*;
use pool::*;
pub use report::*;
use sweep::*;

// ---------------------------------------------------------------------------------------------
// `flyloop analyze closed-loop`

/// Options of `flyloop analyze closed-loop` (the launcher parses them; see its `ClosedLoopArgs`).
#[derive(Debug, Clone)]
pub struct ClosedLoopOptions {
    /// Scenario file; default: the embedded default scenario (its perturbation is ignored).
    pub scenario: Option<PathBuf>,
    /// Override a scenario field by its dotted path, e.g.
    /// `--set schedule.delay_wingbeats=0.25`.
    pub sets: Vec<String>,
    /// Print JSON instead of text.
    pub json: bool,
    /// Refuse a Ts whose period with the wingbeat (the least common multiple: p wingbeats for
    /// Ts = p/q) is longer than this, wingbeats.
    pub max_period_wingbeats: u64,
    /// Also find the largest stable delay Td for the scenario's Ts (scan, then bisection on
    /// the largest multiplier's modulus).
    pub critical_delay: bool,
    /// The critical delay against Ts over FROM:TO:STEP wingbeats (CSV and PNG/SVG in --out).
    pub sweep_ts: Option<String>,
    /// Largest delay searched, wingbeats.
    pub max_delay_wingbeats: f64,
    /// Step of the delay scan before bisection, wingbeats.
    pub delay_scan_step: f64,
    /// Bisection stops when the bracket is this narrow, wingbeats.
    pub delay_tolerance: f64,
    /// Choose the gains: the (K_THETA, K_OMEGA) of the grid (--k-theta, --k-omega) whose pitch
    /// modes (every multiplier but the heave mode's) have the smallest largest modulus at the
    /// scenario's Ts and Td among those whose controlled orbit's steady pitch offset is at most
    /// --max-offset-deg, refined on a grid ten times finer around the best.
    pub tune_gains: bool,
    /// The gain rule's bound on the controlled orbit's steady pitch offset (its mean pitch
    /// minus the uncontrolled hover orbit's), degrees.
    pub max_offset_deg: f64,
    /// Grid of K_THETA for --tune-gains, FROM:TO:STEP (rad per rad).
    pub k_theta: String,
    /// Grid of K_OMEGA for --tune-gains, FROM:TO:STEP (rad per rad/s).
    pub k_omega: String,
    /// Where the sweep's CSV and figures go.
    pub out: PathBuf,
    /// Threads (default: every core); results do not depend on it.
    pub jobs: Option<usize>,
    /// Relative finite-difference step of the monodromy matrix.
    pub fd_eps: f64,
    /// With --sweep-ts: at every Ts and every delay of FROM:TO:STEP, compare the linear
    /// verdict with a nonlinear flight from a 5-degree pitch-up start (agreement.csv).
    pub agreement_delays: Option<String>,
    /// Length of those flights, wingbeats.
    pub flight_wingbeats: u64,
    /// The body coordinates of the loop's state: `auto` (full for a circuit that drives a
    /// lateral mode or reads a lateral afferent, longitudinal otherwise), `longitudinal` or
    /// `full`.
    pub state: String,
}

/// `FROM:TO:STEP` to the grid values, rounded to 1e-9.
pub fn grid(s: &str, what: &str) -> anyhow::Result<Vec<f64>> {
    let p: Vec<f64> = s
        .split(':')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("{what} {s}: want FROM:TO:STEP"))?;
    if p.len() != 3 || p.iter().any(|v| !v.is_finite()) || p[2] <= 0.0 || p[1] < p[0] {
        bail!("{what} {s}: want FROM:TO:STEP with STEP > 0 and TO >= FROM");
    }
    let n = ((p[1] - p[0]) / p[2] + 1e-9).floor() as usize;
    if n > 100_000 {
        bail!("{what} {s}: more than 100000 points");
    }
    Ok((0..=n)
        .map(|i| ((p[0] + i as f64 * p[2]) * 1e9).round() / 1e9)
        .collect())
}

fn sets_of(args: &ClosedLoopOptions) -> anyhow::Result<LoopSetup> {
    let r = flight::scenario::load(args.scenario.as_deref(), &args.sets)?;
    let base = std::env::current_dir()?;
    let mut setup = LoopSetup::new(&r.table, &base)?;
    setup.coordinates = BodyCoordinates::parse(&args.state)
        .with_context(|| format!("--state {}: allowed auto, longitudinal or full", args.state))?;
    Ok(setup)
}
