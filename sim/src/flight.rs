//! Free flight: the body and two wings integrated with RK4, wing commands blended in.
//!
//! - State: the system's centre of mass, the total linear momentum, the body's attitude and
//!   the total angular momentum about the system's centre of mass (world frame). The body's
//!   velocities follow from them and the wings' prescribed relative motion
//!   ([`crate::model::Dynamics::velocities`]); this is the reduced 6-DOF form of the review's
//!   Newton-Euler equations, and it conserves momentum in vacuum to rounding at any step.
//! - Integration: classical RK4 with a whole number of steps per half-wingbeat; the wings'
//!   poses at the half steps are tabulated once per flight. Time is `step * dt`, never summed.
//! - Hover start ([`HoverStart`]): the trimmed kinematics (or a given file) and, by default,
//!   the body state at a stroke reversal of the flight's periodic orbit (Newton shooting on
//!   the one-wingbeat return map [`FlightReturnMap`], [`crate::orbit`]), so that an unperturbed fly
//!   repeats its wingbeat and only the perturbation grows. Fallback, and the alternative:
//!   the body at the trimmed pitch with the momenta chosen so that the held body's momentum
//!   history over one wingbeat has zero mean (a body released at rest at a stroke reversal
//!   would inherit a mean drift from its starting phase). That start is off the orbit by
//!   about 1 cm/s and 0.3 degrees for the default fly, more than a 1-degree nudge excites.
//!   Perturbations (pitch, roll, yaw; added velocity and rates) are applied on top of the
//!   start: the attitude turns, the world velocity and body rates stay.
//! - Commands: mode amplitudes blended with a quintic C2 smoothstep, superposed per command.

use crate::aero::{strips, AeroOptions};
use crate::fly::{Fly, FlySpec};
use crate::kinematics::{
    live_slots, AmplitudeSchedule, AngleState, Kinematics, KinematicsFile, ModeSet, ModeShape,
    LEFT, RIGHT,
};
use crate::memo::{key_of, Memo};
use crate::model::{wing_frame, wing_frames_into, AngleTrig, Dynamics, Rates, WingPair};
use crate::orbit::{find_periodic_orbit, ReturnMap, ShootingOptions};
use crate::trim::{hover_pitch_for, trim_hover, trim_kinematics_fresh, TrimOptions};
use crate::SimError;
use glam::{DMat3, DQuat, DVec3};
use protocol::modes::MAX_MODES;
use protocol::rng::Xoshiro256;
use protocol::sim_to_sensors::BodySample;
use std::path::PathBuf;
use std::sync::Arc;

/// An external torque applied for a while (a perturbation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorquePulse {
    /// Start, wingbeats after time zero.
    pub start_wingbeats: f64,
    /// Duration, wingbeats.
    pub duration_wingbeats: f64,
    /// Torque, body frame, N m.
    pub torque_body_nm: [f64; 3],
}

/// Seeded random gusts: torque and force pulses on the body.
///
/// The statistics, exactly: pulse start times form a Poisson process of `rate_per_wingbeat`
/// pulses per wingbeat (exponential waiting times, drawn from time zero up to
/// `horizon_wingbeats`); every pulse lasts `duration_wingbeats` and holds a constant torque and
/// force, body frame, whose six components are independent Gaussians of mean zero and the
/// given standard deviations; overlapping pulses add. The force acts at the centre of mass of
/// the whole fly (it turns nothing about it). The generator is xoshiro256** seeded by
/// splitmix64 from `seed` ([`protocol::rng`]); per pulse the draws are, in order: the waiting time, the torque x,
/// y, z, the force x, y, z (Box-Muller), so the same seed gives the same gusts, bit for bit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gusts {
    pub seed: u64,
    /// Mean pulses per wingbeat; more than 0.
    pub rate_per_wingbeat: f64,
    /// Duration of each pulse, wingbeats.
    pub duration_wingbeats: f64,
    /// Standard deviation of each torque component, N m, body frame.
    pub torque_sd_nm: [f64; 3],
    /// Standard deviation of each force component, N, body frame.
    pub force_sd_n: [f64; 3],
    /// Pulses start before this time, wingbeats (the run's length).
    pub horizon_wingbeats: f64,
}

/// One drawn gust pulse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GustPulse {
    pub start_wingbeats: f64,
    pub torque_body_nm: [f64; 3],
    pub force_body_n: [f64; 3],
}

impl Gusts {
    /// The pulses, in order of their start.
    pub fn pulses(&self) -> Vec<GustPulse> {
        let mut rng = Xoshiro256::seed(self.seed);
        let mut out = Vec::new();
        if self.rate_per_wingbeat.is_nan() || self.rate_per_wingbeat <= 0.0 {
            return out;
        }
        let mut t = 0.0;
        loop {
            // Uniform in (0, 1]: the logarithm stays finite.
            t += -rng.next_f64_nonzero().ln() / self.rate_per_wingbeat;
            if t >= self.horizon_wingbeats {
                return out;
            }
            let mut z = [0.0; 6];
            for pair in z.chunks_mut(2) {
                (pair[0], pair[1]) = rng.normal_pair();
            }
            out.push(GustPulse {
                start_wingbeats: t,
                torque_body_nm: [0, 1, 2].map(|i| z[i] * self.torque_sd_nm[i]),
                force_body_n: [0, 1, 2].map(|i| z[3 + i] * self.force_sd_n[i]),
            });
        }
    }
}

/// Everything that defines a free flight. The same setup gives the same trajectory, bit for
/// bit, within one build.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightSetup {
    /// The fly (default `cornell`).
    pub fly: FlySpec,
    /// A kinematics file; `None`: the fly's kinematics trimmed to hover (in vacuum: untrimmed,
    /// stroke plane level).
    pub kinematics: Option<PathBuf>,
    pub aero: AeroOptions,
    /// RK4 steps per wingbeat; must be even (a whole number per half-wingbeat). Default 100.
    pub steps_per_wingbeat: u32,
    /// Blade elements per wing. Default 10.
    pub blades_per_wing: u32,
    /// Duration of a command's blend, wingbeats. Default 0.1.
    pub blend_wingbeats: f64,
    /// Initial body pitch relative to the hover start's, deg (on the periodic orbit the
    /// start's pitch differs a little from the trimmed pitch: 0.31 degrees higher for the
    /// default fly, the body's within-wingbeat oscillation at a stroke reversal).
    pub initial_pitch_offset_deg: f64,
    pub initial_roll_deg: f64,
    pub initial_yaw_deg: f64,
    /// Added to the body angular velocity of the hover start, body frame, rad/s.
    pub initial_omega_body_rad_s: [f64; 3],
    /// Added to the body velocity of the hover start, world, m/s.
    pub initial_velocity_world_m_s: [f64; 3],
    pub torque_pulse: Option<TorquePulse>,
    /// Seeded random gusts on top of the pulse.
    pub gusts: Option<Gusts>,
    pub gravity: bool,
    /// Extra modes (fitted basis wingstrokes), inserted over the hand-made ones by slot.
    pub extra_modes: Vec<ModeShape>,
    /// Where the unperturbed flight starts. Default: on the periodic orbit.
    pub hover_start: HoverStart,
}

/// Where an unperturbed free flight starts (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum HoverStart {
    /// On the periodic orbit of the longitudinal return map, found by Newton shooting from
    /// the held-body mean; the held-body mean if shooting fails (say no orbit near hover).
    #[default]
    PeriodicOrbit,
    /// The held-body mean: trimmed pitch, momenta with zero wingbeat mean when held.
    HeldBodyMean,
}

/// Which hover start a flight got, with the shooting residual when on the orbit.
#[derive(Debug, Clone, PartialEq)]
pub enum HoverStartUsed {
    PeriodicOrbit {
        /// `max |P(x) - x|` over the longitudinal coordinates (SI).
        residual: f64,
        iterations: usize,
    },
    HeldBodyMean {
        /// Why the orbit was not used (`None`: not asked for, or no aerodynamics/gravity).
        reason: Option<String>,
    },
}

impl HoverStartUsed {
    pub fn name(&self) -> &'static str {
        match self {
            HoverStartUsed::PeriodicOrbit { .. } => "periodic-orbit",
            HoverStartUsed::HeldBodyMean { .. } => "held-body-mean",
        }
    }
}

impl FlightSetup {
    /// The same fly, kinematics and schedule with every perturbation removed (no start offsets
    /// or rates, no torque pulse, no gusts): the unperturbed hover. The one place that knows
    /// which fields are perturbations.
    pub fn unperturbed(&self) -> FlightSetup {
        FlightSetup {
            initial_pitch_offset_deg: 0.0,
            initial_roll_deg: 0.0,
            initial_yaw_deg: 0.0,
            initial_omega_body_rad_s: [0.0; 3],
            initial_velocity_world_m_s: [0.0; 3],
            torque_pulse: None,
            gusts: None,
            ..self.clone()
        }
    }
}

impl Default for FlightSetup {
    fn default() -> Self {
        Self {
            fly: FlySpec::default(),
            kinematics: None,
            aero: AeroOptions::default(),
            steps_per_wingbeat: 100,
            blades_per_wing: 10,
            blend_wingbeats: 0.1,
            initial_pitch_offset_deg: 0.0,
            initial_roll_deg: 0.0,
            initial_yaw_deg: 0.0,
            initial_omega_body_rad_s: [0.0; 3],
            initial_velocity_world_m_s: [0.0; 3],
            torque_pulse: None,
            gusts: None,
            gravity: true,
            extra_modes: Vec::new(),
            hover_start: HoverStart::default(),
        }
    }
}

/// Body state: position and velocity of the body's centre of mass (world), orientation
/// (body to world), angular velocity (body frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    pub position_m: DVec3,
    pub velocity_m_s: DVec3,
    pub attitude: DQuat,
    pub omega_body_rad_s: DVec3,
}

/// The integrated state: the system's centre of mass, total linear momentum, attitude and
/// total angular momentum about the system's centre of mass (world frame). With momenta as
/// state, momentum conservation in vacuum holds to rounding whatever the step.
#[derive(Debug, Clone, Copy, PartialEq)]
struct MomentumState {
    com_m: DVec3,
    p: DVec3,
    q: DQuat,
    l: DVec3,
}

#[derive(Debug, Clone, Copy)]
struct Deriv {
    dr: DVec3,
    dp: DVec3,
    dq: DQuat,
    dl: DVec3,
}

/// The parts shared by clones.
#[derive(Debug, Clone)]
struct Shared {
    fly: Fly,
    kinematics: Kinematics,
    modes: ModeSet,
    dynamics: Dynamics,
    steps_per_wingbeat: u32,
    dt_s: f64,
    reference_pitch_rad: f64,
    /// Baseline wing poses at every half step of one wingbeat (index `2 j + h`).
    table: Vec<WingPair>,
    /// Baseline wing angles at the same instants.
    angles: Vec<[[AngleState; 3]; 2]>,
    /// The sines and cosines of their rotations (a commanded pose keeps them for the angles
    /// the commands leave alone).
    trig: Vec<[AngleTrig; 2]>,
    /// Every mode curve at the same instants: (slot, wing, angle, values).
    mode_curves: Vec<(usize, usize, usize, Vec<AngleState>)>,
    torque_pulse: Option<TorquePulse>,
    /// Gust pulses in order of start, and their common duration (wingbeats).
    gusts: Vec<GustPulse>,
    gust_duration_wingbeats: f64,
}

/// What is known at the current step, from one evaluation.
#[derive(Debug, Clone, Copy, Default)]
struct Current {
    /// The wing pose: the baseline table's entry, or `None` for the current one of
    /// [`FlightSim::poses`].
    pose: Option<usize>,
    v_b: DVec3,
    omega: DVec3,
    rates: Rates,
    deriv: Option<Deriv>,
}

/// A free flight. Cloning is cheap (the fly, kinematics and tables are shared).
#[derive(Debug, Clone)]
pub struct FlightSim {
    shared: Arc<Shared>,
    state: MomentumState,
    step: u64,
    schedule: AmplitudeSchedule,
    cur: Current,
    /// The current wing pose when commands move it off the baseline table (`poses[cur_pose]`),
    /// and the next one (the end of the step being taken), written in place.
    poses: [WingPair; 2],
    cur_pose: usize,
    /// The pose at the middle of the step being taken, when commands move it.
    half: WingPair,
    hover_start: HoverStartUsed,
}

/// Resolves the kinematics and hover pitch of a setup.
pub(crate) fn resolve_kinematics(
    fly: &Fly,
    kinematics: &Option<PathBuf>,
    aero: &AeroOptions,
) -> Result<(Kinematics, f64), SimError> {
    resolve_kinematics_with(fly, kinematics, aero, false)
}

/// [`resolve_kinematics`], with the trim computed afresh when `fresh` (else kept per process).
fn resolve_kinematics_with(
    fly: &Fly,
    kinematics: &Option<PathBuf>,
    aero: &AeroOptions,
    fresh: bool,
) -> Result<(Kinematics, f64), SimError> {
    match kinematics {
        Some(path) => {
            let file = KinematicsFile::load(path)?;
            let k = Kinematics::from_file(&file)?;
            let pitch = match k.hover_body_pitch_rad {
                Some(p) => p,
                None => hover_pitch_for(fly, &k, aero),
            };
            Ok((k, pitch))
        }
        // Without air there is nothing to trim: the fly's own kinematics, stroke plane level.
        None if !aero.any() => Ok((
            fly.kinematics.clone(),
            fly.file.body.stroke_plane_to_body_axis_deg.to_radians(),
        )),
        None => {
            let opts = TrimOptions::default();
            let t = if fresh {
                trim_kinematics_fresh(fly, &fly.kinematics, aero, &opts)?
            } else {
                trim_hover(fly, aero, &opts)?
            };
            Ok((t.kinematics, t.body_pitch_rad))
        }
    }
}

/// The unperturbed start of a flight (what [`FlightSim::with_kinematics`] keeps): the control
/// modes, the body state at step 0 before the perturbation, and which start it is.
#[derive(Debug, Clone)]
struct Start {
    modes: ModeSet,
    body: BodyState,
    hover_start: HoverStartUsed,
}

/// Everything [`FlightSim::find_start`] reads, for its key: the perturbations, the pulse and
/// the gusts are applied after the start and are not part of it.
fn start_inputs<'a>(
    setup: &'a FlightSetup,
    fly: &'a Fly,
    kinematics: &'a Kinematics,
    reference_pitch_rad: f64,
) -> impl std::fmt::Debug + 'a {
    (
        fly,
        kinematics,
        reference_pitch_rad,
        (
            setup.aero,
            setup.steps_per_wingbeat,
            setup.blades_per_wing,
            setup.blend_wingbeats,
            setup.gravity,
            &setup.extra_modes,
            setup.hover_start,
        ),
    )
}

/// The setup's step count, blade count and blend duration, or the refusal naming the one out
/// of range.
fn check_steps_and_blades(setup: &FlightSetup) -> Result<(), SimError> {
    let spw = setup.steps_per_wingbeat;
    if spw < 2
        || !spw.is_multiple_of(2)
        || spw as usize > 2 * protocol::sim_to_sensors::MAX_STEPS_PER_INTERVAL
    {
        return Err(SimError::invalid(
            "steps per wingbeat",
            format!("must be even, 2..=1024 (a whole number per half-wingbeat), got {spw}"),
        ));
    }
    if setup.blades_per_wing == 0 || setup.blades_per_wing > 200 {
        return Err(SimError::invalid(
            "blade elements per wing",
            format!("must be 1..=200, got {}", setup.blades_per_wing),
        ));
    }
    if !(setup.blend_wingbeats.is_finite() && setup.blend_wingbeats > 0.0) {
        return Err(SimError::invalid(
            "blend duration",
            format!("must be positive, got {} wingbeats", setup.blend_wingbeats),
        ));
    }
    Ok(())
}

/// Every curve of every mode in `modes` at the `2 spw` half steps of a wingbeat of frequency
/// `f`: (slot, wing, angle, values).
fn tabulate_mode_curves(
    modes: &ModeSet,
    spw: u32,
    f: f64,
) -> Vec<(usize, usize, usize, Vec<AngleState>)> {
    let mut mode_curves = Vec::new();
    for slot in 0..MAX_MODES {
        let Some(shape) = modes.get(slot) else {
            continue;
        };
        for (w, wing) in shape.curves.iter().enumerate() {
            for (k, curve) in wing.iter().enumerate() {
                if let Some(c) = curve {
                    let v = (0..2 * spw)
                        .map(|i| c.eval_phase(i as f64 / (2.0 * spw as f64), f))
                        .collect();
                    mode_curves.push((slot, w, k, v));
                }
            }
        }
    }
    mode_curves
}

impl FlightSim {
    /// Free flight starting from trimmed hover of `setup.fly` (the trim is computed here
    /// unless `setup.kinematics` is given).
    pub fn new(setup: &FlightSetup) -> Result<FlightSim, SimError> {
        let fly = setup.fly.load()?;
        let (kinematics, pitch) = resolve_kinematics(&fly, &setup.kinematics, &setup.aero)?;
        FlightSim::with_kinematics(setup, fly, kinematics, pitch)
    }

    /// Free flight with given fly, kinematics and reference (hover) pitch; the setup's `fly`
    /// and `kinematics` fields are not used.
    ///
    /// The unperturbed start (the control modes and the hover start on the periodic orbit, found
    /// by Newton shooting) is kept per process ([`crate::memo`]), keyed by every input it reads:
    /// a repeated set-up gets the bits the first computed. [`FlightSim::with_kinematics_fresh`]
    /// finds it afresh.
    pub fn with_kinematics(
        setup: &FlightSetup,
        fly: Fly,
        kinematics: Kinematics,
        reference_pitch_rad: f64,
    ) -> Result<FlightSim, SimError> {
        // A start is a few kilobytes (the modes' Legendre series).
        static KEPT: Memo<Start> = Memo::new(256);
        // The tables a start's flight is built on are some hundreds of kilobytes (the wing
        // poses at every half step): fewer of them are kept. Their inputs are the start's
        // (`assemble` reads nothing else), so they share its key.
        static TABLES: Memo<Arc<Shared>> = Memo::new(16);
        check_steps_and_blades(setup)?;
        let key = key_of(&start_inputs(setup, &fly, &kinematics, reference_pitch_rad));
        let start = KEPT.get_or_compute(key.clone(), || {
            Self::find_start(setup, &fly, &kinematics, reference_pitch_rad)
        });
        let tables = TABLES.get_or_compute(key, || {
            Arc::new(Self::tables(
                setup,
                fly,
                kinematics,
                reference_pitch_rad,
                start.modes.clone(),
            ))
        });
        Ok(Self::perturbed(setup, tables, start))
    }

    /// [`FlightSim::new`] with nothing kept or looked up: the trim and the start computed
    /// afresh (the reference the kept set-up is tested against).
    pub fn new_fresh(setup: &FlightSetup) -> Result<FlightSim, SimError> {
        let fly = setup.fly.load()?;
        let (kinematics, pitch) =
            resolve_kinematics_with(&fly, &setup.kinematics, &setup.aero, true)?;
        FlightSim::with_kinematics_fresh(setup, fly, kinematics, pitch)
    }

    /// [`FlightSim::with_kinematics`] with the start found afresh (not kept, nothing looked up).
    pub fn with_kinematics_fresh(
        setup: &FlightSetup,
        fly: Fly,
        kinematics: Kinematics,
        reference_pitch_rad: f64,
    ) -> Result<FlightSim, SimError> {
        check_steps_and_blades(setup)?;
        let start = Self::find_start(setup, &fly, &kinematics, reference_pitch_rad);
        let tables = Self::tables(
            setup,
            fly,
            kinematics,
            reference_pitch_rad,
            start.modes.clone(),
        );
        Ok(Self::perturbed(setup, Arc::new(tables), start))
    }

    /// The flight's tables and the unperturbed body at step 0 in state `body` (no pulse, no
    /// gusts yet).
    fn assemble(
        setup: &FlightSetup,
        fly: Fly,
        kinematics: Kinematics,
        reference_pitch_rad: f64,
        modes: ModeSet,
    ) -> FlightSim {
        let tables = Self::tables(setup, fly, kinematics, reference_pitch_rad, modes);
        Self::on_tables(setup, Arc::new(tables))
    }

    /// The tables a flight of `setup` reads (no pulse, no gusts yet): they depend on the
    /// inputs of its start ([`start_inputs`]) and on nothing else.
    fn tables(
        setup: &FlightSetup,
        fly: Fly,
        kinematics: Kinematics,
        reference_pitch_rad: f64,
        modes: ModeSet,
    ) -> Shared {
        let spw = setup.steps_per_wingbeat;
        let f = kinematics.frequency_hz;
        let dt = 1.0 / (f * spw as f64);
        let dynamics = Dynamics::new(
            &fly,
            setup.aero,
            strips(&fly.wing, setup.blades_per_wing as usize),
            setup.gravity,
        );
        let angles: Vec<[[AngleState; 3]; 2]> = (0..2 * spw)
            .map(|i| {
                let frac = i as f64 / (2.0 * spw as f64);
                [
                    kinematics.wings[RIGHT].eval(frac, f),
                    kinematics.wings[LEFT].eval(frac, f),
                ]
            })
            .collect();
        let mode_curves = tabulate_mode_curves(&modes, spw, f);
        let trig = angles
            .iter()
            .map(|a| [AngleTrig::of(&a[RIGHT]), AngleTrig::of(&a[LEFT])])
            .collect();
        let table = (0..2 * spw)
            .map(|i| {
                let frac = i as f64 / (2.0 * spw as f64);
                let a = [
                    kinematics.wings[RIGHT].eval(frac, f),
                    kinematics.wings[LEFT].eval(frac, f),
                ];
                dynamics.pair([
                    wing_frame(&fly, RIGHT, &a[RIGHT]),
                    wing_frame(&fly, LEFT, &a[LEFT]),
                ])
            })
            .collect();
        Shared {
            fly,
            kinematics,
            modes,
            dynamics,
            steps_per_wingbeat: spw,
            dt_s: dt,
            reference_pitch_rad,
            table,
            angles,
            trig,
            mode_curves,
            // Set by `perturbed`, after the hover start is found: the orbit is the unperturbed
            // one.
            torque_pulse: None,
            gusts: Vec::new(),
            gust_duration_wingbeats: 0.0,
        }
    }

    /// A flight on `shared`'s tables, its body level at step 0 and at rest (the caller sets
    /// the state).
    fn on_tables(setup: &FlightSetup, shared: Arc<Shared>) -> FlightSim {
        let (spw, dt) = (shared.steps_per_wingbeat, shared.dt_s);
        let level = DQuat::from_rotation_y(-shared.reference_pitch_rad);
        let schedule = AmplitudeSchedule::new(setup.blend_wingbeats * dt * spw as f64, dt);
        FlightSim {
            shared,
            state: MomentumState {
                com_m: DVec3::ZERO,
                p: DVec3::ZERO,
                q: level,
                l: DVec3::ZERO,
            },
            step: 0,
            schedule,
            cur: Current::default(),
            poses: [WingPair::default(); 2],
            cur_pose: 0,
            half: WingPair::default(),
            hover_start: HoverStartUsed::HeldBodyMean { reason: None },
        }
    }

    /// The unperturbed start of a setup: its modes, the held-body mean and, when asked for
    /// and found, the periodic orbit.
    fn find_start(
        setup: &FlightSetup,
        fly: &Fly,
        kinematics: &Kinematics,
        reference_pitch_rad: f64,
    ) -> Start {
        let mut modes = ModeSet::hand_made(kinematics);
        for m in &setup.extra_modes {
            modes.insert(m.clone());
        }
        let mut sim = Self::assemble(
            setup,
            fly.clone(),
            kinematics.clone(),
            reference_pitch_rad,
            modes.clone(),
        );
        let level = DQuat::from_rotation_y(-reference_pitch_rad);
        let pair0 = sim.shared.table[0];
        // Held-body mean start: total linear and angular momentum zero, then shifted so the
        // held body's momentum history has zero wingbeat mean.
        let (v_b, w_b) = sim.shared.dynamics.zero_momentum_velocities(&pair0);
        sim.set_state(BodyState {
            position_m: DVec3::ZERO,
            velocity_m_s: level * v_b,
            attitude: level,
            omega_body_rad_s: w_b,
        });
        let flies = setup.aero.any() && setup.gravity;
        if setup.aero.any() {
            let (p0, l0) = sim.hover_momentum_offset(level);
            sim.state.p += p0;
            sim.state.l += l0;
            sim.refresh();
        }
        if flies && setup.hover_start == HoverStart::PeriodicOrbit {
            sim.start_on_periodic_orbit();
        }
        Start {
            modes,
            body: sim.state(),
            hover_start: sim.hover_start,
        }
    }

    /// The flight of `setup` from its unperturbed `start`: the pulse and the gusts, and the
    /// perturbation on top of the start.
    /// `tables` are the unperturbed start's ([`FlightSim::tables`]); they are shared as they
    /// are, or copied when the flight adds a torque pulse or gusts to them.
    fn perturbed(setup: &FlightSetup, mut tables: Arc<Shared>, start: Start) -> FlightSim {
        if setup.torque_pulse.is_some() || setup.gusts.is_some() {
            let sh = Arc::make_mut(&mut tables);
            sh.torque_pulse = setup.torque_pulse;
            if let Some(g) = &setup.gusts {
                sh.gusts = g.pulses();
                sh.gust_duration_wingbeats = g.duration_wingbeats;
            }
        }
        let mut sim = Self::on_tables(setup, tables);
        sim.hover_start = start.hover_start;
        // The perturbation on top: turn the attitude, keep the world velocity and body rates.
        let start = start.body;
        let pitch = euler_rad(start.attitude)[0] + setup.initial_pitch_offset_deg.to_radians();
        let attitude = DQuat::from_rotation_z(setup.initial_yaw_deg.to_radians())
            * DQuat::from_rotation_y(-pitch)
            * DQuat::from_rotation_x(setup.initial_roll_deg.to_radians());
        sim.set_state(BodyState {
            position_m: DVec3::ZERO,
            velocity_m_s: start.velocity_m_s + DVec3::from_array(setup.initial_velocity_world_m_s),
            attitude,
            omega_body_rad_s: start.omega_body_rad_s
                + DVec3::from_array(setup.initial_omega_body_rad_s),
        });
        sim
    }

    /// Moves the start onto the periodic orbit of the one-wingbeat longitudinal return map
    /// found from the current (held-body mean) start; when the shooting fails the start stays
    /// and the reason is kept.
    fn start_on_periodic_orbit(&mut self) {
        let map = FlightReturnMap::new(self.clone(), 1, StateSpace::Longitudinal);
        let x0 = map.encode(&self.state());
        match find_periodic_orbit(&map, &x0, &ShootingOptions::default()) {
            Ok(orbit) => {
                self.set_state(map.decode(&orbit.x));
                self.hover_start = HoverStartUsed::PeriodicOrbit {
                    residual: orbit.residual.iter().fold(0.0f64, |a, r| a.max(r.abs())),
                    iterations: orbit.iterations,
                };
            }
            Err(e) => {
                self.hover_start = HoverStartUsed::HeldBodyMean {
                    reason: Some(e.to_string()),
                }
            }
        }
    }

    /// `-mean_t integral_0^t (F - W, T) dt'` over one wingbeat of the held body at attitude
    /// `q` (world frame; torque about the system's centre of mass).
    fn hover_momentum_offset(&self, q: DQuat) -> (DVec3, DVec3) {
        let sh = &*self.shared;
        let dy = &sh.dynamics;
        let n = sh.table.len();
        let h = 0.5 * sh.dt_s;
        let weight = DVec3::new(0.0, 0.0, -dy.gravity_m_s2 * dy.total_mass_kg);
        let load = |pair: &WingPair| {
            let (fa, ta) = dy.aero(&pair.wings, DVec3::ZERO, DVec3::ZERO);
            (q * fa + weight, q * (ta - pair.com.cross(fa)))
        };
        let (mut cum_f, mut cum_t) = (DVec3::ZERO, DVec3::ZERO);
        let (mut sum_f, mut sum_t) = (DVec3::ZERO, DVec3::ZERO);
        let mut prev = load(&sh.table[0]);
        for i in 0..n {
            sum_f += cum_f;
            sum_t += cum_t;
            let next = load(&sh.table[(i + 1) % n]);
            cum_f += (prev.0 + next.0) * (0.5 * h);
            cum_t += (prev.1 + next.1) * (0.5 * h);
            prev = next;
        }
        (-sum_f / n as f64, -sum_t / n as f64)
    }

    /// Which hover start this flight got.
    pub fn hover_start(&self) -> &HoverStartUsed {
        &self.hover_start
    }

    pub fn dt_s(&self) -> f64 {
        self.shared.dt_s
    }

    pub fn steps_per_wingbeat(&self) -> u32 {
        self.shared.steps_per_wingbeat
    }

    pub fn wingbeat_frequency_hz(&self) -> f64 {
        self.shared.kinematics.frequency_hz
    }

    /// Body pitch of the trimmed hover, rad.
    pub fn reference_pitch_rad(&self) -> f64 {
        self.shared.reference_pitch_rad
    }

    pub fn step_index(&self) -> u64 {
        self.step
    }

    /// Simulated time, `step * dt`, s.
    pub fn time_s(&self) -> f64 {
        self.step as f64 * self.shared.dt_s
    }

    pub fn fly(&self) -> &Fly {
        &self.shared.fly
    }

    /// The baseline (hover) kinematics.
    pub fn kinematics(&self) -> &Kinematics {
        &self.shared.kinematics
    }

    pub fn modes(&self) -> &ModeSet {
        &self.shared.modes
    }

    /// The body's state now.
    pub fn state(&self) -> BodyState {
        let s = &self.state;
        BodyState {
            position_m: s.com_m - s.q * self.pair().com,
            velocity_m_s: s.q * self.cur.v_b,
            attitude: s.q,
            omega_body_rad_s: self.cur.omega,
        }
    }

    /// Replaces the body state (for shooting methods); the step index stays.
    pub fn set_state(&mut self, body: BodyState) {
        self.cur.pose = self.take_pose(self.step);
        let pair = self.pair();
        let q = body.attitude.normalize();
        let v_b = q.inverse() * body.velocity_m_s;
        let (p, l) = self
            .shared
            .dynamics
            .momenta_of(pair, q, v_b, body.omega_body_rad_s);
        self.state = MomentumState {
            com_m: body.position_m + q * pair.com,
            p,
            q,
            l,
        };
        self.refresh();
    }

    /// Aerodynamic force on both wings at the current state, world frame, N.
    pub fn aero_force_world_n(&self) -> [f64; 3] {
        (self.state.q * self.cur.rates.aero_force_body).to_array()
    }

    /// Aerodynamic torque about the body's centre of mass at the current state, body frame.
    pub fn aero_torque_body_nm(&self) -> [f64; 3] {
        self.cur.rates.aero_torque_body.to_array()
    }

    /// Total linear momentum and angular momentum about the world origin, world frame,
    /// recomputed from the body's and the wings' velocities (not read from the state).
    pub fn momentum_world(&self) -> ([f64; 3], [f64; 3]) {
        let b = self.state();
        let (p, l) = self.shared.dynamics.momentum(
            &self.pair().wings,
            b.position_m,
            b.velocity_m_s,
            b.attitude,
            b.omega_body_rad_s,
        );
        (p.to_array(), l.to_array())
    }

    /// Current state with accelerations, wing angles and wingbeat phase.
    pub fn sample(&self) -> BodySample {
        let b = self.state();
        let q = b.attitude;
        let w = &self.pair().wings;
        let spw = self.shared.steps_per_wingbeat as u64;
        BodySample {
            step: self.step,
            t_s: self.time_s(),
            position_m: b.position_m.to_array(),
            velocity_m_s: b.velocity_m_s.to_array(),
            quaternion_wxyz: [q.w, q.x, q.y, q.z],
            omega_body_rad_s: b.omega_body_rad_s.to_array(),
            omega_dot_body_rad_s2: self.cur.rates.omega_dot.to_array(),
            accel_world_m_s2: (q * self.cur.rates.accel_body).to_array(),
            wingbeat_phase: (self.step / spw) as f64 + (self.step % spw) as f64 / spw as f64,
            wing_angles_rad: [
                w[0].angles[0],
                w[0].angles[1],
                w[0].angles[2],
                w[1].angles[0],
                w[1].angles[1],
                w[1].angles[2],
            ],
        }
    }

    /// From global step `step` on, the mode amplitudes (by [`protocol::modes`] slot) move to
    /// `amplitudes` through a quintic C2 blend over the setup's blend duration. Blends
    /// superpose, so overlapping commands stay C2. Slots without a mode are ignored.
    pub fn schedule_command(&mut self, step: u64, amplitudes: &[f64; MAX_MODES]) {
        self.schedule.schedule(step, amplitudes);
        if step < self.step {
            // A blend that began in the past changes the wings now.
            self.refresh();
        }
    }

    /// The command levels of mode `slot` in the wings' memory: the amplitude the finished
    /// blends hold, then the level each pending or running blend moves to
    /// ([`AmplitudeSchedule::levels`]).
    pub fn command_levels(&self, slot: usize) -> Vec<f64> {
        self.schedule.levels(slot)
    }

    /// Moves command level `j` of mode `slot` by `h` (for shooting methods).
    pub fn shift_command_level(&mut self, j: usize, slot: usize, h: f64) {
        self.schedule.shift_level(j, slot, h);
        self.refresh();
    }

    /// Pitch, roll and yaw in degrees: pitch is the long axis above the horizontal (nose up
    /// positive), roll positive right wing down, yaw positive nose left; the attitude is
    /// `Rz(yaw) Ry(-pitch) Rx(roll)`.
    pub fn euler_deg(&self) -> [f64; 3] {
        let e = euler_rad(self.state.q);
        [e[0].to_degrees(), e[1].to_degrees(), e[2].to_degrees()]
    }

    /// The current wing pose.
    fn pair(&self) -> &WingPair {
        match self.cur.pose {
            Some(i) => &self.shared.table[i],
            None => &self.poses[self.cur_pose],
        }
    }

    /// Index in the baseline table of step `step` plus `half` half-steps (0, 1 or 2).
    fn table_index(&self, step: u64, half: u32) -> usize {
        let spw = self.shared.steps_per_wingbeat as u64;
        ((2 * (step % spw) + half as u64) % (2 * spw)) as usize
    }

    /// The wing pose at step `step` plus `half` half-steps when the commands move it off the
    /// baseline table; `None` when it is the table's.
    #[cfg(test)]
    fn blended_at(&self, step: u64, half: u32) -> Option<WingPair> {
        let mut p = WingPair::default();
        blend_pose(&self.shared, &self.schedule, step, half, &mut p).then_some(p)
    }

    /// Makes the pose at step `step` (half step 0) current: its table index, or `None` with
    /// the pose written into the buffer that was not current, which becomes current.
    fn take_pose(&mut self, step: u64) -> Option<usize> {
        let next = 1 - self.cur_pose;
        if blend_pose(&self.shared, &self.schedule, step, 0, &mut self.poses[next]) {
            self.cur_pose = next;
            None
        } else {
            Some(self.table_index(step, 0))
        }
    }

    /// The external torque and force (body frame) at half step `half` of step `step`: the
    /// scenario's pulse plus every gust pulse then acting.
    fn external(&self, step: u64, half: u32) -> (DVec3, DVec3) {
        let sh = &self.shared;
        if sh.torque_pulse.is_none() && sh.gusts.is_empty() {
            return (DVec3::ZERO, DVec3::ZERO);
        }
        let wb = (step as f64 + 0.5 * half as f64) / sh.steps_per_wingbeat as f64;
        let mut torque = DVec3::ZERO;
        let mut force = DVec3::ZERO;
        if let Some(p) = sh.torque_pulse {
            if wb >= p.start_wingbeats && wb < p.start_wingbeats + p.duration_wingbeats {
                torque = DVec3::from_array(p.torque_body_nm);
            }
        }
        // Pulses that started at or before `wb`, walked back while still acting.
        let end = sh.gusts.partition_point(|g| g.start_wingbeats <= wb);
        for g in sh.gusts[..end].iter().rev() {
            if wb >= g.start_wingbeats + sh.gust_duration_wingbeats {
                break;
            }
            torque += DVec3::from_array(g.torque_body_nm);
            force += DVec3::from_array(g.force_body_n);
        }
        (torque, force)
    }

    /// Time derivative of the momentum state. Returns also the body velocities and the
    /// aerodynamic force and torque (body frame, about the body's centre of mass).
    ///
    /// Compiled for AVX2 when the processor has it, the aerodynamics included: the same IEEE
    /// operations in the same order either way (no fused multiply-add), so the same bits.
    fn deriv(
        &self,
        pair: &WingPair,
        s: &MomentumState,
        ext: (DVec3, DVec3),
    ) -> (Deriv, DVec3, DVec3, DVec3, DVec3) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the processor supports AVX2, checked just above.
                return unsafe { self.deriv_avx2(pair, s, ext) };
            }
        }
        self.deriv_in(pair, s, ext)
    }

    /// [`FlightSim::deriv`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn deriv_avx2(
        &self,
        pair: &WingPair,
        s: &MomentumState,
        ext: (DVec3, DVec3),
    ) -> (Deriv, DVec3, DVec3, DVec3, DVec3) {
        self.deriv_in(pair, s, ext)
    }

    /// [`FlightSim::deriv`] inlined into its caller, for the caller's instruction set.
    #[inline(always)]
    fn deriv_in(
        &self,
        pair: &WingPair,
        s: &MomentumState,
        (torque, force): (DVec3, DVec3),
    ) -> (Deriv, DVec3, DVec3, DVec3, DVec3) {
        let dy = &self.shared.dynamics;
        let (v_b, omega) = dy.velocities(pair, s.q, s.p, s.l);
        let (fa, ta) = dy.aero_in(&pair.wings, v_b, omega);
        // Gravity acts at every centre of mass: no torque about the system's centre of mass.
        let dp = s.q * (fa + force) + DVec3::new(0.0, 0.0, -dy.gravity_m_s2 * dy.total_mass_kg);
        let dl = s.q * (ta - pair.com.cross(fa) + torque);
        let dq = s.q * DQuat::from_xyzw(omega.x, omega.y, omega.z, 0.0) * 0.5;
        (
            Deriv {
                dr: s.p * (1.0 / dy.total_mass_kg),
                dp,
                dq,
                dl,
            },
            v_b,
            omega,
            fa,
            ta,
        )
    }

    /// Re-evaluates everything at the current step and state.
    fn refresh(&mut self) {
        let pose = self.take_pose(self.step);
        let ext = self.external(self.step, 0);
        self.set_current(pose, ext);
    }

    /// Evaluates everything at the current state with wing pose `pose` (see
    /// [`Current::pose`]).
    fn set_current(&mut self, pose: Option<usize>, ext: (DVec3, DVec3)) {
        self.cur.pose = pose;
        let pair = self.pair();
        let (d, v_b, omega, fa, ta) = self.deriv(pair, &self.state, ext);
        let (torque, force) = ext;
        // A force at the whole fly's centre of mass turns the body about its own centre by
        // com x force; the rates' aerodynamic fields stay aerodynamic.
        let mut rates = self.shared.dynamics.rates_with_aero(
            pair,
            self.state.q,
            omega,
            torque + pair.com.cross(force),
            fa + force,
            ta,
        );
        rates.aero_force_body = fa;
        self.cur = Current {
            pose,
            v_b,
            omega,
            rates,
            deriv: Some(d),
        };
    }

    /// One RK4 step.
    pub fn step(&mut self) {
        let dt = self.shared.dt_s;
        let j = self.step;
        let s0 = self.state;
        let add = |s: &MomentumState, k: &Deriv, h: f64| MomentumState {
            com_m: s.com_m + k.dr * h,
            p: s.p + k.dp * h,
            q: s.q + k.dq * h,
            l: s.l + k.dl * h,
        };
        // The first stage is the derivative at the current state, kept from the last step.
        let k1 = match self.cur.deriv {
            Some(d) => d,
            None => self.deriv(self.pair(), &s0, self.external(j, 0)).0,
        };
        // Poses are borrowed from the table unless commands move them; then they are written
        // in place, the end's into the buffer that is not the current pose's.
        let next = 1 - self.cur_pose;
        let sh = &*self.shared;
        let half_moved = blend_pose(sh, &self.schedule, j, 1, &mut self.half);
        let end_moved = blend_pose(sh, &self.schedule, j, 2, &mut self.poses[next]);
        let w_half = match half_moved {
            true => &self.half,
            false => &sh.table[self.table_index(j, 1)],
        };
        let t_half = self.external(j, 1);
        let (k2, ..) = self.deriv(w_half, &add(&s0, &k1, 0.5 * dt), t_half);
        let (k3, ..) = self.deriv(w_half, &add(&s0, &k2, 0.5 * dt), t_half);
        let w_end = match end_moved {
            true => &self.poses[next],
            false => &sh.table[self.table_index(j, 2)],
        };
        let (k4, ..) = self.deriv(w_end, &add(&s0, &k3, dt), self.external(j, 2));
        let h6 = dt / 6.0;
        let comb = |a: DVec3, b: DVec3, c: DVec3, d: DVec3| (a + (b + c) * 2.0 + d) * h6;
        let dq = (k1.dq + (k2.dq + k3.dq) * 2.0 + k4.dq) * h6;
        self.state = MomentumState {
            com_m: s0.com_m + comb(k1.dr, k2.dr, k3.dr, k4.dr),
            p: s0.p + comb(k1.dp, k2.dp, k3.dp, k4.dp),
            q: (s0.q + dq).normalize(),
            l: s0.l + comb(k1.dl, k2.dl, k3.dl, k4.dl),
        };
        self.step = j + 1;
        let retired = self.schedule.retire(self.step);
        // Half step 2 of step j is the table's half step 0 of step j + 1, and the schedule
        // gives the same amplitudes at both (its time is `(step - start) + frac`, exact
        // integers either way) unless a finished blend was just folded into its base.
        let pose = if self.schedule.is_idle() || !retired {
            if end_moved {
                self.cur_pose = next;
                None
            } else {
                Some(self.table_index(self.step, 0))
            }
        } else {
            self.take_pose(self.step)
        };
        let ext = self.external(self.step, 0);
        self.set_current(pose, ext);
    }

    /// Runs `n` steps.
    pub fn run_steps(&mut self, n: u64) {
        for _ in 0..n {
            self.step();
        }
    }

    /// Runs whole wingbeats.
    pub fn run_wingbeats(&mut self, n: u32) {
        self.run_steps(n as u64 * self.shared.steps_per_wingbeat as u64);
    }
}

/// The wing pose at step `step` plus `half` half-steps when `schedule`'s commands move it off
/// the baseline table, written into `out` (returns `true`); `false`, with `out` untouched,
/// when it is the table's.
///
/// Baseline plus `sum_m a_m(t) g_m(t)`, with the product rule for the derivatives; the curves
/// are tabulated at the half steps. An angle no command moves keeps the baseline's bits, and
/// with them the baseline's tabulated sine and cosine ([`wing_frames_into`]).
fn blend_pose(
    sh: &Shared,
    schedule: &AmplitudeSchedule,
    step: u64,
    half: u32,
    out: &mut WingPair,
) -> bool {
    let mut amps = [[0.0; 3]; MAX_MODES];
    let live = schedule.at_live(step, half as f64 * 0.5, &mut amps);
    if live_slots(live).all(|i| amps[i] == [0.0; 3]) {
        return false;
    }
    let spw = sh.steps_per_wingbeat as u64;
    let idx = ((2 * (step % spw) + half as u64) % (2 * spw)) as usize;
    let mut angles = sh.angles[idx];
    for (slot, w, k, values) in &sh.mode_curves {
        if live & (1 << *slot) == 0 {
            continue;
        }
        let [a, a1, a2] = amps[*slot];
        if a == 0.0 && a1 == 0.0 && a2 == 0.0 {
            continue;
        }
        let [g, g1, g2] = values[idx];
        let out = &mut angles[*w][*k];
        out[0] += a * g;
        out[1] += a1 * g + a * g1;
        out[2] += a2 * g + 2.0 * a1 * g1 + a * g2;
    }
    wing_frames_into(&sh.fly, &angles, Some(&sh.trig[idx]), &mut out.wings);
    sh.dynamics.pair_in(out);
    true
}

/// `[pitch, roll, yaw]`, rad, of a body-to-world attitude.
pub fn euler_rad(q: DQuat) -> [f64; 3] {
    let r = DMat3::from_quat(q);
    let pitch = r.x_axis.z.clamp(-1.0, 1.0).asin();
    let roll = r.y_axis.z.atan2(r.z_axis.z);
    let yaw = r.x_axis.y.atan2(r.x_axis.x);
    [pitch, roll, yaw]
}

// ---------------------------------------------------------------------------------------------
// The return map over whole wingbeats (the hover start and the Floquet analysis shoot on it).

/// Names of the longitudinal state components, with units (the averaged model's state too).
pub const LONGITUDINAL_STATE_NAMES: [&str; 4] = [
    "U_x (forward) m/s",
    "U_z (vertical) m/s",
    "theta (pitch) rad",
    "omega (pitch rate) rad/s",
];

/// Which part of the body state the fly's return map acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateSpace {
    /// `[U_x, U_z, theta, omega]`: world horizontal and vertical velocity (m/s), pitch (rad)
    /// and pitch rate (rad/s, nose up). The lateral states stay zero by the mirror symmetry of
    /// the wings.
    Longitudinal,
    /// `[U_x, U_y, U_z, roll, pitch, w_x, w_y, w_z]`: the velocity in the heading frame (world
    /// turned by the yaw), roll and pitch (rad), body angular velocity (rad/s). Position and
    /// heading are left out (the dynamics do not depend on them). The lateral multipliers of
    /// the default fly do not yet converge as the integration step shrinks (the rotational
    /// force's sign switch, see [`crate::analysis::averaged::AveragedOptions::steps`]); check
    /// them with the convergence table before trusting them.
    Full,
}

impl StateSpace {
    pub fn parse(s: &str) -> Option<StateSpace> {
        match s {
            "longitudinal" => Some(StateSpace::Longitudinal),
            "full" => Some(StateSpace::Full),
            _ => None,
        }
    }

    pub fn names(self) -> &'static [&'static str] {
        match self {
            StateSpace::Longitudinal => &LONGITUDINAL_STATE_NAMES,
            StateSpace::Full => &[
                "U_x (forward) m/s",
                "U_y (left) m/s",
                "U_z (vertical) m/s",
                "roll rad",
                "pitch rad",
                "omega_x (roll rate) rad/s",
                "omega_y rad/s",
                "omega_z (yaw rate) rad/s",
            ],
        }
    }
}

/// The stroke-synchronous return map of the full simulation: the body state at a stroke
/// reversal to the body state `wingbeats` wingbeats later.
#[derive(Debug, Clone)]
pub struct FlightReturnMap {
    base: FlightSim,
    wingbeats: u32,
    space: StateSpace,
}

impl FlightReturnMap {
    /// `base` is the flight the map restarts from (at a stroke reversal, no command blending):
    /// every application clones it and replaces its body state.
    pub fn new(base: FlightSim, wingbeats: u32, space: StateSpace) -> Self {
        Self {
            base,
            wingbeats: wingbeats.max(1),
            space,
        }
    }

    pub fn space(&self) -> StateSpace {
        self.space
    }

    /// Wingbeats per application of the map.
    pub fn wingbeats(&self) -> u32 {
        self.wingbeats
    }

    pub fn flight(&self) -> &FlightSim {
        &self.base
    }

    /// The map's coordinates of a body state.
    pub fn encode(&self, b: &BodyState) -> Vec<f64> {
        let v = b.velocity_m_s;
        let w = b.omega_body_rad_s;
        let [pitch, roll, yaw] = euler_rad(b.attitude);
        match self.space {
            StateSpace::Longitudinal => vec![v.x, v.z, pitch, -w.y],
            StateSpace::Full => {
                let vh = DQuat::from_rotation_z(-yaw) * v;
                vec![vh.x, vh.y, vh.z, roll, pitch, w.x, w.y, w.z]
            }
        }
    }

    /// The body state (at the origin, heading zero) of map coordinates.
    pub fn decode(&self, x: &[f64]) -> BodyState {
        match self.space {
            StateSpace::Longitudinal => BodyState {
                position_m: DVec3::ZERO,
                velocity_m_s: DVec3::new(x[0], 0.0, x[1]),
                attitude: DQuat::from_rotation_y(-x[2]),
                omega_body_rad_s: DVec3::new(0.0, -x[3], 0.0),
            },
            StateSpace::Full => BodyState {
                position_m: DVec3::ZERO,
                velocity_m_s: DVec3::new(x[0], x[1], x[2]),
                attitude: DQuat::from_rotation_y(-x[4]) * DQuat::from_rotation_x(x[3]),
                omega_body_rad_s: DVec3::new(x[5], x[6], x[7]),
            },
        }
    }

    /// The flight started from map coordinates `x`.
    pub fn start(&self, x: &[f64]) -> FlightSim {
        let mut sim = self.base.clone();
        sim.set_state(self.decode(x));
        sim
    }
}

impl ReturnMap for FlightReturnMap {
    fn dim(&self) -> usize {
        self.space.names().len()
    }

    fn apply(&self, x: &[f64]) -> Vec<f64> {
        let mut sim = self.start(x);
        sim.run_wingbeats(self.wingbeats);
        self.encode(&sim.state())
    }

    /// 1 m/s, 1 rad, and `f` x 1 rad for rates (a radian per wingbeat period over 2 pi).
    fn scales(&self) -> Vec<f64> {
        let f = self.base.wingbeat_frequency_hz();
        match self.space {
            StateSpace::Longitudinal => vec![1.0, 1.0, 1.0, f],
            StateSpace::Full => vec![1.0, 1.0, 1.0, 1.0, 1.0, f, f, f],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2 builds of the derivative (velocities, both wings' aerodynamics, momentum
    /// rates) and of the accelerations give the bits of the baseline builds: table poses and a commanded one, states
    /// scattered around hover, with and without an external load.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_and_baseline_derivatives_agree_bit_for_bit() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        let setup = FlightSetup {
            hover_start: HoverStart::HeldBodyMean,
            ..FlightSetup::default()
        };
        let mut sim = FlightSim::new(&setup).unwrap();
        let mut amps = [0.0; MAX_MODES];
        amps[0] = 0.3;
        sim.schedule_command(0, &amps);
        let blended = sim.blended_at(3, 1).expect("a command moves the wings");
        let mut seed = 31u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let bits = |(d, a, b, c, e): (Deriv, DVec3, DVec3, DVec3, DVec3)| {
            let q = d.dq.to_array();
            [d.dr, d.dp, d.dl, a, b, c, e, DVec3::new(q[0], q[1], q[2])]
                .map(|v| v.to_array().map(f64::to_bits))
                .into_iter()
                .chain(std::iter::once([q[3].to_bits(); 3]))
                .collect::<Vec<_>>()
        };
        let base = sim.state;
        for i in 0..400 {
            let mut v = || DVec3::new(rnd(), rnd(), rnd());
            let s = MomentumState {
                com_m: base.com_m + v() * 1e-3,
                p: base.p + v() * 1e-6,
                q: (base.q * DQuat::from_scaled_axis(v() * 0.3)).normalize(),
                l: base.l + v() * 1e-9,
            };
            let ext = if i % 2 == 0 {
                (DVec3::ZERO, DVec3::ZERO)
            } else {
                (v() * 1e-8, v() * 1e-5)
            };
            let pair = if i % 5 == 0 {
                &blended
            } else {
                &sim.shared.table[i % sim.shared.table.len()]
            };
            let a = sim.deriv_in(pair, &s, ext);
            // SAFETY: AVX2 checked above.
            let b = unsafe { sim.deriv_avx2(pair, &s, ext) };
            assert_eq!(bits(a), bits(b), "case {i}");
            assert!(a.0.dp != DVec3::ZERO);
            let dy = &sim.shared.dynamics;
            let (omega, fa, ta) = (a.2, a.3, a.4);
            let ra = dy.rates_with_aero_in(pair, s.q, omega, ext.0, fa + ext.1, ta);
            // SAFETY: AVX2 checked above.
            let rb = unsafe { dy.rates_with_aero_avx2(pair, s.q, omega, ext.0, fa + ext.1, ta) };
            let rbits = |r: Rates| {
                [
                    r.accel_body,
                    r.omega_dot,
                    r.aero_force_body,
                    r.aero_torque_body,
                ]
                .map(|v| v.to_array().map(f64::to_bits))
            };
            assert_eq!(rbits(ra), rbits(rb), "rates, case {i}");
        }
    }

    /// The commanded pose as computed before the shortcuts (the whole amplitude table, every
    /// rotation from its angle, each wing on its own, by value): the reference.
    fn blended_general(sim: &FlightSim, step: u64, half: u32) -> Option<WingPair> {
        if sim.schedule.is_idle() {
            return None;
        }
        let amps = sim.schedule.at(step, half as f64 * 0.5);
        if amps
            .iter()
            .all(|a| a[0] == 0.0 && a[1] == 0.0 && a[2] == 0.0)
        {
            return None;
        }
        let sh = &*sim.shared;
        let idx = sim.table_index(step, half);
        let mut angles = sh.angles[idx];
        for (slot, w, k, values) in &sh.mode_curves {
            let [a, a1, a2] = amps[*slot];
            if a == 0.0 && a1 == 0.0 && a2 == 0.0 {
                continue;
            }
            let [g, g1, g2] = values[idx];
            let out = &mut angles[*w][*k];
            out[0] += a * g;
            out[1] += a1 * g + a * g1;
            out[2] += a2 * g + 2.0 * a1 * g1 + a * g2;
        }
        Some(sh.dynamics.pair([
            wing_frame(&sh.fly, RIGHT, &angles[RIGHT]),
            wing_frame(&sh.fly, LEFT, &angles[LEFT]),
        ]))
    }

    fn pair_bits(p: &WingPair) -> Vec<u64> {
        let mut v: Vec<f64> = Vec::new();
        for f in &p.wings {
            v.extend(f.rot.to_cols_array());
            for x in [f.omega_rel, f.omega_rel_dot, f.hinge, f.d, f.d1, f.d2] {
                v.extend(x.to_array());
            }
            v.extend(f.inertia.to_cols_array());
            v.extend(f.angles);
        }
        for x in [p.s, p.com, p.p_rel, p.h_rel] {
            v.extend(x.to_array());
        }
        v.extend(p.k_inv.to_cols_array());
        v.into_iter().map(f64::to_bits).collect()
    }

    /// The commanded poses the flight flies (tabulated sines and cosines of the untouched
    /// angles, one pre-mirror computation for a symmetric pose, the live slots only, written
    /// in place) have the bits of the general path, for symmetric and asymmetric commands that
    /// touch the stroke, the deviation or the pitch; and so does the current pose after each
    /// step.
    #[test]
    fn commanded_poses_match_the_general_path_bit_for_bit() {
        use protocol::modes::Mode;
        let setup = FlightSetup {
            hover_start: HoverStart::HeldBodyMean,
            ..FlightSetup::default()
        };
        let base = FlightSim::new(&setup).unwrap();
        let commands: [&[(Mode, f64)]; 5] = [
            &[(Mode::StrokeOffset, 0.05)],
            &[(Mode::StrokeOffsetRight, -0.04)],
            &[(Mode::WingPitchAsymmetry, 0.03)],
            &[
                (Mode::AmplitudeAsymmetry, 0.02),
                (Mode::StrokeOffset, -0.03),
            ],
            &[
                (Mode::AmplitudeSymmetric, 0.1),
                (Mode::StrokeOffsetLeft, 0.02),
            ],
        ];
        let (mut moved, mut symmetric) = (0, 0);
        for (c, cmd) in commands.iter().enumerate() {
            let mut sim = base.clone();
            for round in 0..3u64 {
                let mut amps = [0.0; MAX_MODES];
                for &(m, a) in *cmd {
                    // The last round takes the command back: the blend returns to the table.
                    amps[m.slot()] = if round == 2 {
                        0.0
                    } else {
                        a * (1 + round) as f64
                    };
                }
                let at = sim.step_index() + 3;
                sim.schedule_command(at, &amps);
                for _ in 0..40 {
                    let j = sim.step_index();
                    for half in 0..3 {
                        let got = sim.blended_at(j, half);
                        let want = blended_general(&sim, j, half);
                        assert_eq!(
                            got.as_ref().map(pair_bits),
                            want.as_ref().map(pair_bits),
                            "command {c}, round {round}, step {j}, half {half}"
                        );
                        if let Some(p) = want {
                            moved += 1;
                            symmetric += usize::from(p.wings[0].angles == p.wings[1].angles);
                        }
                    }
                    sim.step();
                    let want = blended_general(&sim, sim.step_index(), 0)
                        .unwrap_or(sim.shared.table[sim.table_index(sim.step_index(), 0)]);
                    assert_eq!(
                        pair_bits(sim.pair()),
                        pair_bits(&want),
                        "command {c}, after step"
                    );
                }
            }
        }
        assert!(moved > 1000 && symmetric > 100, "{moved} {symmetric}");
    }
}
