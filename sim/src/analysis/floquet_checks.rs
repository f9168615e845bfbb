//! What `flyloop analyze floquet` does around one Floquet analysis: the retry over step
//! counts when Newton's method stalls at a jump of the map ([`analyze_floquet_with_retry`]),
//! the convergence study over the difference step and the integration step
//! ([`convergence_study`]), and the open-loop check ([`open_loop_check`]): the perturbed
//! hover flown in full next to the linear prediction `M^n e0` of the monodromy matrix.
//!
//! The numbers are computed here; the command prints them.

use super::floquet::{analyze_floquet, FlightReturnMap, FloquetAnalysis, FloquetOptions};
use crate::aero::AeroOptions;
use crate::flight::{FlightSetup, FlightSim};
use crate::fly::Fly;
use crate::kinematics::Kinematics;
use crate::SimError;
use nalgebra::{Complex, DVector};

/// The step-count changes tried in turn, per wingbeat: the requested count, 2 more, 2 fewer,
/// 4 more.
pub const RETRY_STEP_CHANGES: [i64; 4] = [0, 2, -2, 4];

/// Runs `attempt` with `steps_per_wingbeat`, then (while it fails) with the counts of
/// [`RETRY_STEP_CHANGES`], skipping counts below 2. Returns the first success and, when it was
/// not the requested count, the count that succeeded; else the first error.
pub fn retry_step_counts<T, E>(
    steps_per_wingbeat: u32,
    mut attempt: impl FnMut(u32) -> Result<T, E>,
) -> Result<(T, Option<u32>), E> {
    let mut first = None;
    for delta in RETRY_STEP_CHANGES {
        let spw = steps_per_wingbeat as i64 + delta;
        if spw < 2 {
            continue;
        }
        match attempt(spw as u32) {
            Ok(a) => return Ok((a, (delta != 0).then_some(spw as u32))),
            Err(e) => {
                first.get_or_insert(e);
            }
        }
    }
    Err(first.expect("at least one attempt"))
}

/// The Floquet analysis at one speed. The quasi-steady rotational force jumps where the
/// chordwise flow at a blade element reverses, so the return map of the discretized flight
/// has small jumps; when one of them sits at the orbit, Newton's method cannot reach 1e-8
/// and the orbit is sought again with 2 steps per wingbeat more, then 2 fewer, then 4 more
/// (the multipliers change by about 1e-5 between such step counts). Returns the analysis and,
/// when another count than `opts.steps_per_wingbeat` gave it, that count.
pub fn analyze_floquet_with_retry(
    fly: &Fly,
    kinematics: &Kinematics,
    reference_pitch_rad: f64,
    aero: &AeroOptions,
    opts: &FloquetOptions,
) -> Result<(FloquetAnalysis, Option<u32>), SimError> {
    retry_step_counts(opts.steps_per_wingbeat, |spw| {
        let mut o = opts.clone();
        o.steps_per_wingbeat = spw;
        analyze_floquet(fly, kinematics, reference_pitch_rad, aero, &o)
    })
}

/// The cases of the convergence study, in order: the difference steps 1e-3 to 1e-7 at the
/// given step count, then 50, 100, 200 and 400 steps per wingbeat (except the given count) at
/// the given difference step.
pub fn convergence_cases(steps_per_wingbeat: u32, fd_eps: f64) -> Vec<(u32, f64)> {
    let mut cases: Vec<(u32, f64)> = [1e-3, 1e-4, 1e-5, 1e-6, 1e-7]
        .iter()
        .map(|e| (steps_per_wingbeat, *e))
        .collect();
    for spw in [50, 100, 200, 400] {
        if spw != steps_per_wingbeat {
            cases.push((spw, fd_eps));
        }
    }
    cases
}

/// One case of the convergence study that found its orbit.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvergencePoint {
    /// Moduli of the multipliers, largest first.
    pub moduli: Vec<f64>,
    pub multipliers: Vec<Complex<f64>>,
    pub growth_wingbeats: Option<f64>,
    /// The largest `|P(x) - x|` of the orbit, in its component's units.
    pub max_periodicity_residual: f64,
}

/// One case of the convergence study.
#[derive(Debug)]
pub struct ConvergenceRow {
    pub steps_per_wingbeat: u32,
    pub fd_eps: f64,
    pub result: Result<ConvergencePoint, SimError>,
}

impl ConvergencePoint {
    pub fn of(a: &FloquetAnalysis) -> Self {
        Self {
            moduli: a.modes.iter().map(|m| m.modulus()).collect(),
            multipliers: a.modes.iter().map(|m| m.value).collect(),
            growth_wingbeats: a.growth_wingbeats,
            max_periodicity_residual: a.orbit.residual.iter().fold(0.0f64, |m, r| m.max(r.abs())),
        }
    }
}

/// The multipliers as the difference step, then the integration step, shrink
/// ([`convergence_cases`]; the orbit is found again in each case, without retry).
pub fn convergence_study(
    fly: &Fly,
    kinematics: &Kinematics,
    reference_pitch_rad: f64,
    aero: &AeroOptions,
    opts: &FloquetOptions,
) -> Vec<ConvergenceRow> {
    convergence_cases(opts.steps_per_wingbeat, opts.shooting.fd_eps)
        .into_iter()
        .map(|(spw, eps)| {
            let mut o = opts.clone();
            o.steps_per_wingbeat = spw;
            o.shooting.fd_eps = eps;
            ConvergenceRow {
                steps_per_wingbeat: spw,
                fd_eps: eps,
                result: analyze_floquet(fly, kinematics, reference_pitch_rad, aero, &o)
                    .map(|a| ConvergencePoint::of(&a)),
            }
        })
        .collect()
}

/// One Poincaré section (every `q` wingbeats) of the open-loop check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SectionPoint {
    pub wingbeat: u32,
    /// The flight's pitch minus the orbit's at this section, deg.
    pub pitch_deviation_deg: f64,
    /// The same by the linear prediction `M^n e0`, deg.
    pub linear_prediction_deg: f64,
}

/// The open-loop flight next to its linear prediction.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenLoopCheck {
    pub wingbeats: u32,
    /// Times of the pitch samples (every twentieth of a wingbeat, or every step when a
    /// wingbeat has fewer than 20), wingbeats.
    pub sample_wingbeats: Vec<f64>,
    /// Body pitch minus the reference (hover) pitch at those times, deg.
    pub pitch_error_deg: Vec<f64>,
    /// Every section from the start to the last whole period.
    pub section: Vec<SectionPoint>,
}

impl OpenLoopCheck {
    /// The sections' wingbeats and linear predictions, as two series.
    pub fn linear_prediction(&self) -> (Vec<f64>, Vec<f64>) {
        (
            self.section.iter().map(|p| p.wingbeat as f64).collect(),
            self.section
                .iter()
                .map(|p| p.linear_prediction_deg)
                .collect(),
        )
    }
}

/// The open-loop flight of `flyloop fly --open-loop --set perturbation.pitch_deg=1` (hover
/// start, body pitched up 1 degree, the kinematics and steps of `analysis`) flown for
/// `wingbeats`, sampled for the run summary's e-folding estimate, and its deviation from the
/// periodic orbit of `analysis` at each section next to the linear prediction
/// `e_n = M^n e_0` of the monodromy matrix.
#[allow(clippy::too_many_arguments)]
pub fn open_loop_check(
    fly: &Fly,
    kinematics: &Kinematics,
    reference_pitch_rad: f64,
    aero: &AeroOptions,
    analysis: &FloquetAnalysis,
    steps_per_wingbeat: u32,
    blades_per_wing: u32,
    wingbeats: u32,
) -> Result<OpenLoopCheck, SimError> {
    let a = analysis;
    let q = a.wingbeats_per_period;
    let setup = FlightSetup {
        aero: *aero,
        steps_per_wingbeat,
        blades_per_wing,
        initial_pitch_offset_deg: 1.0,
        ..Default::default()
    };
    let mut sim =
        FlightSim::with_kinematics(&setup, fly.clone(), kinematics.clone(), reference_pitch_rad)?;
    let map = FlightReturnMap::new(sim.clone(), q, a.space);
    let pitch_index = a
        .space
        .names()
        .iter()
        .position(|n| n.starts_with("theta") || n.starts_with("pitch"))
        .unwrap_or(0);
    let spw = sim.steps_per_wingbeat() as u64;
    let every = (spw / 20).max(1);
    let reference_deg = reference_pitch_rad.to_degrees();
    let (mut wb, mut err) = (Vec::new(), Vec::new());
    let mut section = Vec::new();
    for step in 0..=(wingbeats as u64 * spw) {
        if step.is_multiple_of(every) {
            wb.push(step as f64 / spw as f64);
            err.push(sim.euler_deg()[0] - reference_deg);
        }
        if step.is_multiple_of(q as u64 * spw) {
            let x = map.encode(&sim.state());
            section.push(
                x.iter()
                    .zip(&a.orbit.x)
                    .map(|(v, o)| v - o)
                    .collect::<Vec<f64>>(),
            );
        }
        sim.step();
    }
    let m = &a.orbit.monodromy;
    let mut lin = vec![DVector::from_vec(section[0].clone())];
    for _ in 1..section.len() {
        let next = m * lin.last().expect("non-empty");
        lin.push(next);
    }
    let section = section
        .iter()
        .zip(&lin)
        .enumerate()
        .map(|(n, (e, l))| SectionPoint {
            wingbeat: n as u32 * q,
            pitch_deviation_deg: e[pitch_index].to_degrees(),
            linear_prediction_deg: l[pitch_index].to_degrees(),
        })
        .collect();
    Ok(OpenLoopCheck {
        wingbeats,
        sample_wingbeats: wb,
        pitch_error_deg: err,
        section,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{trim_hover, FlySpec, TrimOptions};

    #[test]
    fn retry_tries_the_requested_count_then_more_then_fewer() {
        let mut tried = Vec::new();
        let r: Result<(u32, Option<u32>), String> = retry_step_counts(100, |spw| {
            tried.push(spw);
            if spw == 98 {
                Ok(spw * 10)
            } else {
                Err(format!("no orbit at {spw}"))
            }
        });
        assert_eq!(tried, [100, 102, 98]);
        assert_eq!(r, Ok((980, Some(98))));
    }

    #[test]
    fn retry_reports_no_count_when_the_first_succeeds_and_the_first_error_when_all_fail() {
        assert_eq!(retry_step_counts(40, Ok::<_, ()>), Ok((40, None)));
        let mut tried = Vec::new();
        let r: Result<((), Option<u32>), u32> = retry_step_counts(2, |spw| {
            tried.push(spw);
            Err(spw)
        });
        // 2 - 2 = 0 steps per wingbeat is skipped.
        assert_eq!(tried, [2, 4, 6]);
        assert_eq!(r, Err(2));
    }

    #[test]
    fn convergence_cases_shrink_the_difference_step_then_vary_the_integration_step() {
        let c = convergence_cases(100, 1e-5);
        assert_eq!(
            c,
            [
                (100, 1e-3),
                (100, 1e-4),
                (100, 1e-5),
                (100, 1e-6),
                (100, 1e-7),
                (50, 1e-5),
                (200, 1e-5),
                (400, 1e-5)
            ]
        );
        let c = convergence_cases(60, 1e-6);
        assert_eq!(c.len(), 9);
        assert_eq!(&c[5..], [(50, 1e-6), (100, 1e-6), (200, 1e-6), (400, 1e-6)]);
    }

    /// The 1-degree pitch-up start flown in full departs from the orbit as the monodromy
    /// matrix predicts while the deviation is small: the first section is the start itself
    /// (about 1 degree above the orbit; the pitch error from the reference adds the orbit's own
    /// offset), and
    /// over the first wingbeats the flight and `M^n e0` agree to a few percent of the
    /// deviation.
    #[test]
    fn open_loop_check_follows_the_linear_prediction_at_first() {
        let fly = FlySpec::parse("cornell").load().unwrap();
        let aero = AeroOptions::default();
        let trim = trim_hover(&fly, &aero, &TrimOptions::default()).unwrap();
        let opts = FloquetOptions {
            steps_per_wingbeat: 40,
            ..Default::default()
        };
        let a = analyze_floquet(&fly, &trim.kinematics, trim.body_pitch_rad, &aero, &opts).unwrap();
        let c = open_loop_check(
            &fly,
            &trim.kinematics,
            trim.body_pitch_rad,
            &aero,
            &a,
            40,
            opts.blades_per_wing,
            6,
        )
        .unwrap();
        assert_eq!(c.section.len(), 7);
        assert_eq!(c.sample_wingbeats.len(), 6 * 20 + 1);
        assert_eq!(c.sample_wingbeats[20], 1.0);
        let s0 = c.section[0];
        assert_eq!(s0.pitch_deviation_deg, s0.linear_prediction_deg);
        assert!((s0.pitch_deviation_deg - 1.0).abs() < 0.2, "{s0:?}");
        // Pitch error from the reference = deviation from the orbit + the orbit's own offset.
        let orbit_offset_deg = a.orbit.x[2].to_degrees() - trim.body_pitch_rad.to_degrees();
        assert!(
            (c.pitch_error_deg[0] - s0.pitch_deviation_deg - orbit_offset_deg).abs() < 1e-9,
            "{} vs {s0:?} and orbit offset {orbit_offset_deg}",
            c.pitch_error_deg[0]
        );
        for p in &c.section[1..4] {
            let err = (p.pitch_deviation_deg - p.linear_prediction_deg).abs();
            assert!(err < 0.05 * p.linear_prediction_deg.abs().max(0.1), "{p:?}");
        }
        let (w, l) = c.linear_prediction();
        assert_eq!(w, [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(l[3], c.section[3].linear_prediction_deg);
    }
}
