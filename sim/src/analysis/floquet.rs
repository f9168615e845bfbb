//! Floquet analysis of periodic flight: the periodic orbit by Newton shooting on the
//! stroke-synchronous Poincaré map, the monodromy matrix by finite differences, and its
//! eigenvalues (the Floquet multipliers).
//!
//! Wang 2016, section 2.2 and Fig. 3: with the wings' motion periodic with period `T`, a
//! steady flight is a periodic orbit of the body dynamics, a fixed point of the return map
//! `f(t0 + qT; t0, x0)` that takes the state at the start of a wingbeat to the state `q`
//! wingbeats later:
//!
//! ```text
//! x0 = P(x0) = f(t0 + q T; t0, x0)                          (periodicity)
//! eps_{n+1} = M eps_n,   M = dP/dx at x0                     (the monodromy matrix)
//! ```
//!
//! and the orbit is stable if and only if every eigenvalue `mu` of `M` has `|mu| < 1`. A
//! multiplier `mu` is the growth of its mode over `q` wingbeats, so the mode e-folds in
//! `q / ln|mu|` wingbeats.
//!
//! - The fixed point: Newton's method on `G(x) = P(x) - x`, `x <- x - (M - I)^-1 G(x)`, with
//!   `M` from central differences at every iterate.
//! - `M` by central differences, column `j` = `(P(x + h_j e_j) - P(x - h_j e_j)) / (2 h_j)`,
//!   `h_j = eps s_j` with `s_j` the typical size of component `j`; its truncation error is
//!   `O(h^2)` and its rounding error `O(rounding / h)`, so the multipliers are to be checked
//!   over a range of `eps` (and of the integration step).
//! - The shooting and the monodromy matrix are generic over the map ([`crate::orbit`]).
//! - For the fly ([`FlightReturnMap`], in [`crate::flight`]) the map is the full simulation ([`crate::FlightSim`]:
//!   body and wings coupled at every instant, RK4) started at a stroke reversal, restricted to
//!   the states that the flight's symmetries leave meaningful: position (the air is uniform)
//!   and, for the full state, heading are left out.

use super::{eigen_modes, Eigenmode};
use crate::aero::AeroOptions;
use crate::flight::{euler_rad, FlightSetup, FlightSim};
use crate::fly::Fly;
use crate::kinematics::Kinematics;
use crate::SimError;
use glam::DVec3;
use nalgebra::DMatrix;

// The shooting and the fly's return map have their own homes (the flight's hover start uses
// them too); they are named here as well, where the analysis that uses them is described.
pub use crate::flight::{FlightReturnMap, StateSpace};
pub use crate::orbit::{find_periodic_orbit, monodromy, PeriodicOrbit, ReturnMap, ShootingOptions};

/// Multipliers and their eigenvectors, largest modulus first.
pub fn floquet_modes(monodromy: &DMatrix<f64>) -> Vec<Eigenmode> {
    let mut modes = eigen_modes(monodromy);
    modes.sort_by(|a, b| {
        b.modulus()
            .total_cmp(&a.modulus())
            .then(b.value.im.total_cmp(&a.value.im))
    });
    modes
}

/// E-folding time (wingbeats) of the most unstable mode, `q / ln|mu|`, for multipliers over
/// `q` wingbeats; `None` when no multiplier has modulus above 1.
pub fn growth_wingbeats(modes: &[Eigenmode], q: u32) -> Option<f64> {
    let top = modes.iter().map(Eigenmode::modulus).fold(0.0, f64::max);
    (top > 1.0).then(|| q as f64 / top.ln())
}

/// Settings of the fly's Floquet analysis.
#[derive(Debug, Clone, PartialEq)]
pub struct FloquetOptions {
    /// Vertical speed of the flight the orbit is sought near (positive up), m/s: the initial
    /// guess. The kinematics decide the orbit.
    pub vertical_speed_m_s: f64,
    /// `q`: wingbeats per application of the return map.
    pub wingbeats_per_period: u32,
    pub space: StateSpace,
    pub steps_per_wingbeat: u32,
    pub blades_per_wing: u32,
    pub shooting: ShootingOptions,
}

impl Default for FloquetOptions {
    fn default() -> Self {
        Self {
            vertical_speed_m_s: 0.0,
            wingbeats_per_period: 1,
            space: StateSpace::Longitudinal,
            steps_per_wingbeat: 100,
            blades_per_wing: 10,
            shooting: ShootingOptions::default(),
        }
    }
}

/// The periodic orbit of a flight and its multipliers.
#[derive(Debug, Clone)]
pub struct FloquetAnalysis {
    pub space: StateSpace,
    pub wingbeats_per_period: u32,
    pub frequency_hz: f64,
    pub orbit: PeriodicOrbit,
    /// Multipliers over `q` wingbeats with their eigenvectors, largest modulus first.
    pub modes: Vec<Eigenmode>,
    /// `q / ln|mu|` of the most unstable mode, wingbeats.
    pub growth_wingbeats: Option<f64>,
    /// Velocity of the body's centre of mass averaged over the orbit (every step), world, m/s.
    pub mean_velocity_m_s: [f64; 3],
    /// Body pitch averaged over the orbit, rad.
    pub mean_pitch_rad: f64,
    pub scales: Vec<f64>,
}

/// Finds the periodic orbit of the free flight with `kinematics` (reference pitch
/// `reference_pitch_rad`) near steady vertical flight at `opts.vertical_speed_m_s`, and its
/// Floquet multipliers.
pub fn analyze_floquet(
    fly: &Fly,
    kinematics: &Kinematics,
    reference_pitch_rad: f64,
    aero: &AeroOptions,
    opts: &FloquetOptions,
) -> Result<FloquetAnalysis, SimError> {
    let setup = FlightSetup {
        aero: *aero,
        steps_per_wingbeat: opts.steps_per_wingbeat,
        blades_per_wing: opts.blades_per_wing,
        // The shooting below starts from the held-body mean itself (shifted by the speed).
        hover_start: crate::flight::HoverStart::HeldBodyMean,
        ..Default::default()
    };
    let sim =
        FlightSim::with_kinematics(&setup, fly.clone(), kinematics.clone(), reference_pitch_rad)?;
    let map = FlightReturnMap::new(sim, opts.wingbeats_per_period, opts.space);
    // Initial guess: the hover start (momenta of the held body's mean) moving at the speed.
    let mut start = map.flight().state();
    start.velocity_m_s.z += opts.vertical_speed_m_s;
    let x0 = map.encode(&start);
    let orbit = find_periodic_orbit(&map, &x0, &opts.shooting)?;
    let modes = floquet_modes(&orbit.monodromy);
    let q = map.wingbeats();
    let mut sim = map.start(&orbit.x);
    let n = q as u64 * sim.steps_per_wingbeat() as u64;
    let (mut v, mut pitch) = (DVec3::ZERO, 0.0);
    for _ in 0..n {
        let b = sim.state();
        v += b.velocity_m_s;
        pitch += euler_rad(b.attitude)[0];
        sim.step();
    }
    Ok(FloquetAnalysis {
        space: opts.space,
        wingbeats_per_period: q,
        frequency_hz: kinematics.frequency_hz,
        growth_wingbeats: growth_wingbeats(&modes, q),
        modes,
        mean_velocity_m_s: (v / n as f64).to_array(),
        mean_pitch_rad: pitch / n as f64,
        scales: map.scales(),
        orbit,
    })
}
