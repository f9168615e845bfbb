//! Trim: the hover kinematics.
//!
//! Unknowns: the stroke amplitude (a scale of both strokes' excursion), the stroke offset
//! (a shift of both strokes) and the body pitch. Conditions, on tethered wingbeat means:
//! vertical force = weight, forward force = 0, pitch torque about the centre of mass = 0.
//! The body pitch only turns the held body's mean force, so it is solved exactly at every
//! iterate (`pitch = atan2(F_x, F_z)` in body components puts the force vertical); Newton's
//! method with a central-difference Jacobian solves the other two. The wings' inertial forces
//! average to zero over a periodic wingbeat and are not part of the balance.

use crate::aero::AeroOptions;
use crate::fly::Fly;
use crate::kinematics::Kinematics;
use crate::memo::{key_of, Memo};
use crate::tethered::{tethered_average, TetheredOptions, TetheredResult};
use crate::SimError;

/// Trim settings.
#[derive(Debug, Clone, PartialEq)]
pub struct TrimOptions {
    pub samples_per_wingbeat: u32,
    pub blades_per_wing: u32,
    /// Convergence: every residual below this.
    pub tolerance: f64,
    pub max_iterations: usize,
}

impl Default for TrimOptions {
    fn default() -> Self {
        Self {
            samples_per_wingbeat: 200,
            blades_per_wing: 10,
            tolerance: 1e-12,
            max_iterations: 40,
        }
    }
}

/// A trimmed hover.
#[derive(Debug, Clone, PartialEq)]
pub struct TrimResult {
    /// The trimmed kinematics, with `hover_body_pitch_rad` set.
    pub kinematics: Kinematics,
    pub body_pitch_rad: f64,
    /// `[F_z / W - 1, F_x / W, pitch torque / (W R)]`, `R` the wing length.
    pub residuals: [f64; 3],
    pub iterations: usize,
    /// Scale applied to the stroke excursion and shift of the stroke offset, rad.
    pub amplitude_scale: f64,
    pub stroke_shift_rad: f64,
    pub tethered: TetheredResult,
}

/// Body pitch that turns the held-body mean force of `kinematics` vertical.
pub fn hover_pitch_for(fly: &Fly, kinematics: &Kinematics, aero: &AeroOptions) -> f64 {
    let r = tethered_average(fly, kinematics, aero, &TetheredOptions::default());
    r.mean_force_body_n[0].atan2(r.mean_force_body_n[2])
}

fn evaluate(
    fly: &Fly,
    base: &Kinematics,
    aero: &AeroOptions,
    opts: &TrimOptions,
    x: [f64; 2],
) -> (f64, [f64; 3], TetheredResult, Kinematics) {
    let k = base.adjusted(x[1], x[0]);
    let topts = TetheredOptions {
        samples_per_wingbeat: opts.samples_per_wingbeat,
        blades_per_wing: opts.blades_per_wing,
        ..Default::default()
    };
    let held = tethered_average(fly, &k, aero, &topts);
    let fb = held.mean_force_body_n;
    let pitch = fb[0].atan2(fb[2]);
    let r = tethered_average(
        fly,
        &k,
        aero,
        &TetheredOptions {
            body_pitch_rad: pitch,
            ..topts
        },
    );
    let w = fly.weight_n();
    let res = [
        r.mean_force_world_n[2] / w - 1.0,
        r.mean_force_world_n[0] / w,
        -r.mean_torque_body_nm[1] / (w * fly.wing.length_m),
    ];
    (pitch, res, r, k)
}

/// Trims `fly`'s own kinematics to hover.
pub fn trim_hover(
    fly: &Fly,
    aero: &AeroOptions,
    opts: &TrimOptions,
) -> Result<TrimResult, SimError> {
    trim_kinematics(fly, &fly.kinematics, aero, opts)
}

/// Trims `base` to hover by scaling its stroke amplitude and shifting its stroke offset.
///
/// Kept per process ([`crate::memo`]): a repeated call with the same fly, kinematics, aerodynamics
/// and options (the same bits) returns what the first computed; [`trim_kinematics_fresh`]
/// computes afresh.
pub fn trim_kinematics(
    fly: &Fly,
    base: &Kinematics,
    aero: &AeroOptions,
    opts: &TrimOptions,
) -> Result<TrimResult, SimError> {
    // A few hundred bytes of kinematics and a wingbeat of tethered samples per trim.
    static KEPT: Memo<Result<TrimResult, [f64; 3]>> = Memo::new(256);
    KEPT.get_or_compute(key_of(&(fly, base, aero, opts)), || {
        newton(fly, base, aero, opts)
    })
    .map_err(|residuals| failed(opts, residuals))
}

/// [`trim_kinematics`] computed afresh (not kept, nothing looked up).
pub fn trim_kinematics_fresh(
    fly: &Fly,
    base: &Kinematics,
    aero: &AeroOptions,
    opts: &TrimOptions,
) -> Result<TrimResult, SimError> {
    newton(fly, base, aero, opts).map_err(|residuals| failed(opts, residuals))
}

fn failed(opts: &TrimOptions, residuals: [f64; 3]) -> SimError {
    SimError::TrimFailed {
        iterations: opts.max_iterations,
        residuals,
    }
}

/// The damped Newton iteration; on failure, the last residuals.
fn newton(
    fly: &Fly,
    base: &Kinematics,
    aero: &AeroOptions,
    opts: &TrimOptions,
) -> Result<TrimResult, [f64; 3]> {
    let mut x = [1.0, 0.0];
    let mut last = evaluate(fly, base, aero, opts, x);
    let norm = |r: &[f64; 3]| r[0].abs().max(r[2].abs());
    for it in 0..opts.max_iterations {
        if norm(&last.1) < opts.tolerance {
            let (pitch, res, tethered, mut k) = last;
            k.hover_body_pitch_rad = Some(pitch);
            return Ok(TrimResult {
                kinematics: k,
                body_pitch_rad: pitch,
                residuals: res,
                iterations: it,
                amplitude_scale: x[0],
                stroke_shift_rad: x[1],
                tethered,
            });
        }
        // Central-difference Jacobian of (vertical, pitch torque) residuals.
        let h = [1e-5, 1e-5];
        let mut jac = [[0.0; 2]; 2];
        for j in 0..2 {
            let mut xp = x;
            let mut xm = x;
            xp[j] += h[j];
            xm[j] -= h[j];
            let rp = evaluate(fly, base, aero, opts, xp).1;
            let rm = evaluate(fly, base, aero, opts, xm).1;
            jac[0][j] = (rp[0] - rm[0]) / (2.0 * h[j]);
            jac[1][j] = (rp[2] - rm[2]) / (2.0 * h[j]);
        }
        let det = jac[0][0] * jac[1][1] - jac[0][1] * jac[1][0];
        if !det.is_finite() || det.abs() < 1e-14 {
            break;
        }
        let (r0, r2) = (last.1[0], last.1[2]);
        let dx = [
            -(jac[1][1] * r0 - jac[0][1] * r2) / det,
            -(-jac[1][0] * r0 + jac[0][0] * r2) / det,
        ];
        // Damped step: halve until the residual norm does not grow.
        let mut lambda = 1.0;
        loop {
            let xn = [x[0] + lambda * dx[0], x[1] + lambda * dx[1]];
            let trial = evaluate(fly, base, aero, opts, xn);
            if norm(&trial.1) < norm(&last.1) || lambda < 1e-3 {
                x = xn;
                last = trial;
                break;
            }
            lambda *= 0.5;
        }
        if !(x[0] > 0.05 && x[0] < 5.0) {
            break;
        }
    }
    Err(last.1)
}
