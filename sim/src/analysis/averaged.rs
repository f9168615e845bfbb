//! The wingbeat-averaged longitudinal model and its linearization about an equilibrium.
//!
//! Wang 2016 (section 2.1, eqs 1-4) writes the longitudinal dynamics of a fly whose wings flap
//! much faster than its body moves as Newton's law with the aerodynamic force and torque
//! averaged over a wingbeat, in axes moving with the body:
//!
//! ```text
//! m dU_x'/dt =  omega U_z' + <F_x'> + m g_x'        (1)
//! m dU_z'/dt = -omega U_x' + <F_z'> + m g_z'        (2)
//! I domega/dt = <M>                                   (3)
//! dtheta/dt  = omega                                  (4)
//! ```
//!
//! (the review writes the torque of eq 3 as `-<F_x'> h`, the horizontal force times the hinge
//! height; here `<M>` is the whole blade-element pitch torque about the centre of mass). This
//! module integrates nothing: it evaluates the same equations in world axes,
//!
//! ```text
//! m dU_x/dt = <F_x>(theta, U, omega)
//! m dU_z/dt = <F_z>(theta, U, omega) - m g
//! I domega/dt = <M>(theta, U, omega),   dtheta/dt = omega
//! ```
//!
//! which is eqs 1-4 rotated by the pitch (`U' = R(theta)^T U`; the `omega U` terms of eqs 1-2
//! are the rotation of the moving axes). The eigenvalues of the linearization do not depend on
//! which axes are used. `<.>` is the mean over one wingbeat of the quasi-steady blade-element
//! force and torque ([`crate::model::Dynamics::aero`]) with the body held at a constant
//! velocity `U` and pitch rate `omega` while the wings follow their prescribed stroke: the
//! tethered average of [`crate::tethered_average`] with the body moving. As in the review's
//! model the wings are massless here: `m` is the total mass (body and wings, so that the trimmed
//! weight balance holds), `I` the body's pitch inertia, and the inertial coupling between wings
//! and body within a wingbeat is left out. The linearization `A = df/dx` is taken by central
//! differences of these averages at perturbed velocities, rate and pitch (the stability
//! derivatives), and its eigenvalues and eigenvectors give the modes.

use super::{eigen_modes, Eigenmode};
use crate::aero::{strips, AeroOptions};
use crate::fly::Fly;
use crate::kinematics::{Kinematics, LEFT, RIGHT};
use crate::model::{wing_frame, Dynamics, WingFrame};
use crate::trim::{trim_hover, TrimOptions};
use crate::SimError;
use glam::{DQuat, DVec3};
use nalgebra::DMatrix;

/// Names of the longitudinal state components, with units.
pub const STATE_NAMES: [&str; 4] = crate::flight::LONGITUDINAL_STATE_NAMES;

/// Wingbeat means of the aerodynamic force and torque of a fly whose body moves at a constant
/// velocity and angular velocity while the wings flap (rectangle rule over the wingbeat,
/// spectrally accurate for periodic integrands).
#[derive(Debug, Clone)]
pub struct WingbeatAverager {
    dynamics: Dynamics,
    frames: Vec<[WingFrame; 2]>,
}

impl WingbeatAverager {
    pub fn new(
        fly: &Fly,
        kinematics: &Kinematics,
        aero: &AeroOptions,
        samples_per_wingbeat: u32,
        blades_per_wing: u32,
    ) -> Self {
        let dynamics = Dynamics::new(
            fly,
            *aero,
            strips(&fly.wing, blades_per_wing.max(1) as usize),
            false,
        );
        let n = samples_per_wingbeat.max(4);
        let f = kinematics.frequency_hz;
        let frames = (0..n)
            .map(|k| {
                let frac = k as f64 / n as f64;
                let a = [
                    kinematics.wings[RIGHT].eval(frac, f),
                    kinematics.wings[LEFT].eval(frac, f),
                ];
                [
                    wing_frame(fly, RIGHT, &a[RIGHT]),
                    wing_frame(fly, LEFT, &a[LEFT]),
                ]
            })
            .collect();
        Self { dynamics, frames }
    }

    /// Mean aerodynamic force and torque about the body's centre of mass, body frame, for the
    /// body velocity `v_body` and angular velocity `omega_body` (both body-frame components).
    pub fn mean_body(&self, v_body: DVec3, omega_body: DVec3) -> (DVec3, DVec3) {
        let (mut f, mut t) = (DVec3::ZERO, DVec3::ZERO);
        for w in &self.frames {
            let (fb, tb) = self.dynamics.aero(w, v_body, omega_body);
            f += fb;
            t += tb;
        }
        let n = self.frames.len() as f64;
        (f / n, t / n)
    }
}

/// Settings of the averaged model.
#[derive(Debug, Clone, PartialEq)]
pub struct AveragedOptions {
    pub samples_per_wingbeat: u32,
    pub blades_per_wing: u32,
    /// Central-difference steps for `[U_x, U_z, theta, omega]` (m/s, m/s, rad, rad/s). Keep
    /// them small: the quasi-steady rotational force changes sign with the chordwise flow
    /// (a jump wherever that flow reverses at a blade element, near the stroke reversals), and
    /// a step large enough to move a reversal across a sample instant adds that jump to the
    /// difference quotient. With small steps the derivatives are those of the smooth part, as
    /// in the finite-difference monodromy of the simulation; the step check reports it.
    pub steps: [f64; 4],
}

impl Default for AveragedOptions {
    fn default() -> Self {
        Self {
            samples_per_wingbeat: 200,
            blades_per_wing: 10,
            steps: [1e-4, 1e-4, 1e-5, 1e-2],
        }
    }
}

/// The averaged longitudinal model of one fly and wingstroke.
#[derive(Debug, Clone)]
pub struct LongitudinalModel {
    averager: WingbeatAverager,
    pub mass_kg: f64,
    /// Body pitch inertia, kg m^2.
    pub inertia_kg_m2: f64,
    pub gravity_m_s2: f64,
    pub frequency_hz: f64,
}

impl LongitudinalModel {
    pub fn new(
        fly: &Fly,
        kinematics: &Kinematics,
        aero: &AeroOptions,
        opts: &AveragedOptions,
    ) -> Self {
        Self {
            averager: WingbeatAverager::new(
                fly,
                kinematics,
                aero,
                opts.samples_per_wingbeat,
                opts.blades_per_wing,
            ),
            mass_kg: fly.total_mass_kg(),
            inertia_kg_m2: fly.body_inertia.y_axis.y,
            gravity_m_s2: fly.gravity_m_s2,
            frequency_hz: kinematics.frequency_hz,
        }
    }

    /// World-frame mean force (N) and nose-up mean pitch torque (N m) at state `x`.
    pub fn mean_loads(&self, x: &[f64; 4]) -> (DVec3, f64) {
        let q = DQuat::from_rotation_y(-x[2]);
        let v_b = q.inverse() * DVec3::new(x[0], 0.0, x[1]);
        let (f, t) = self.averager.mean_body(v_b, DVec3::new(0.0, -x[3], 0.0));
        (q * f, -t.y)
    }

    /// The right-hand side `dx/dt` of the averaged equations (world axes, see the module docs).
    pub fn rhs(&self, x: &[f64; 4]) -> [f64; 4] {
        let (f, m) = self.mean_loads(x);
        [
            f.x / self.mass_kg,
            f.z / self.mass_kg - self.gravity_m_s2,
            x[3],
            m / self.inertia_kg_m2,
        ]
    }

    /// `A = df/dx` at `x` by central differences with steps `h`.
    pub fn jacobian(&self, x: &[f64; 4], h: &[f64; 4]) -> [[f64; 4]; 4] {
        let mut a = [[0.0; 4]; 4];
        for j in 0..4 {
            let (mut xp, mut xm) = (*x, *x);
            xp[j] += h[j];
            xm[j] -= h[j];
            let (fp, fm) = (self.rhs(&xp), self.rhs(&xm));
            for i in 0..4 {
                a[i][j] = (fp[i] - fm[i]) / (2.0 * h[j]);
            }
        }
        a
    }
}

/// The linearized averaged model about an equilibrium.
#[derive(Debug, Clone)]
pub struct AveragedAnalysis {
    pub vertical_speed_m_s: f64,
    pub frequency_hz: f64,
    /// `[U_x, U_z, theta, omega]` of the equilibrium.
    pub equilibrium: [f64; 4],
    /// `dx/dt` at the equilibrium (zero for an exact trim).
    pub residual: [f64; 4],
    /// `A[i][j] = d(dx_i/dt)/dx_j`: the stability derivatives per unit mass or inertia.
    pub matrix: [[f64; 4]; 4],
    /// Eigenvalues (1/s) and eigenvectors, largest real part first.
    pub modes: Vec<Eigenmode>,
    /// E-folding time of the fastest-growing mode, wingbeats: `f / Re(lambda)`; `None` if
    /// every mode decays.
    pub growth_wingbeats: Option<f64>,
    /// Largest change of an eigenvalue, relative to the largest eigenvalue modulus, when the
    /// difference steps are divided by ten (the derivatives' convergence check; of the pairs
    /// `h, h/10` and `h/10, h/100` the one that agrees better, whose first member is used).
    pub step_check_relative: f64,
}

/// Eigenvalues sorted by real part, largest first.
fn sorted_modes(a: &[[f64; 4]; 4]) -> Vec<Eigenmode> {
    let m = DMatrix::from_fn(4, 4, |i, j| a[i][j]);
    let mut modes = eigen_modes(&m);
    modes.sort_by(|x, y| {
        y.value
            .re
            .total_cmp(&x.value.re)
            .then(y.value.im.total_cmp(&x.value.im))
    });
    modes
}

/// Linearizes the averaged model of `kinematics` about the equilibrium with body pitch
/// `body_pitch_rad` and vertical velocity `vertical_speed_m_s` (the trim of that flight, so
/// that the residual is small; it is reported, not assumed).
pub fn analyze_averaged(
    fly: &Fly,
    kinematics: &Kinematics,
    body_pitch_rad: f64,
    vertical_speed_m_s: f64,
    aero: &AeroOptions,
    opts: &AveragedOptions,
) -> AveragedAnalysis {
    let model = LongitudinalModel::new(fly, kinematics, aero, opts);
    let x0 = [0.0, vertical_speed_m_s, body_pitch_rad, 0.0];
    // Steps h, h/10, h/100: the adjacent pair that agrees best is used (a sample instant at a
    // reversal of the chordwise flow spoils one step size, see `AveragedOptions::steps`).
    let tries: Vec<([[f64; 4]; 4], Vec<Eigenmode>)> = [1.0, 0.1, 0.01]
        .iter()
        .map(|k| {
            let a = model.jacobian(&x0, &opts.steps.map(|h| h * k));
            let modes = sorted_modes(&a);
            (a, modes)
        })
        .collect();
    let change = |m: &[Eigenmode], n: &[Eigenmode]| {
        let scale = m.iter().map(Eigenmode::modulus).fold(0.0, f64::max);
        m.iter()
            .zip(n)
            .map(|(a, b)| (a.value - b.value).norm() / scale)
            .fold(0.0, f64::max)
    };
    let c0 = change(&tries[0].1, &tries[1].1);
    let c1 = change(&tries[1].1, &tries[2].1);
    let (pick, step_check_relative) = if c0 <= c1 { (0, c0) } else { (1, c1) };
    let (a, modes) = tries.into_iter().nth(pick).expect("three tries");
    let top = modes[0].value.re;
    AveragedAnalysis {
        vertical_speed_m_s,
        frequency_hz: model.frequency_hz,
        equilibrium: x0,
        residual: model.rhs(&x0),
        matrix: a,
        growth_wingbeats: (top > 0.0).then(|| model.frequency_hz / top),
        modes,
        step_check_relative,
    }
}

/// A wingstroke trimmed for steady vertical flight.
#[derive(Debug, Clone, PartialEq)]
pub struct VerticalTrim {
    pub vertical_speed_m_s: f64,
    /// The trimmed kinematics, `hover_body_pitch_rad` set to the trimmed pitch.
    pub kinematics: Kinematics,
    pub body_pitch_rad: f64,
    /// Scale of the stroke excursion and shift of the stroke offset relative to the fly's own
    /// kinematics (as [`crate::TrimResult`]).
    pub amplitude_scale: f64,
    pub stroke_shift_rad: f64,
    /// `[F_z / W - 1, F_x / W, pitch torque / (W R)]` at the trim.
    pub residuals: [f64; 3],
    pub iterations: usize,
}

/// Trims the fly's own kinematics for steady vertical flight at `vertical_speed_m_s` (positive
/// up): stroke amplitude scale, stroke offset shift and body pitch such that the wingbeat-mean
/// force of the body moving at `(0, 0, V)` balances the weight with no horizontal part and the
/// mean pitch torque vanishes. Newton's method with a central-difference Jacobian, from the
/// hover trim ([`crate::trim_hover`]); at `V = 0` it is the hover trim (the hover trim solves
/// the pitch in closed form and two unknowns by Newton, this one all three by Newton).
pub fn trim_vertical(
    fly: &Fly,
    aero: &AeroOptions,
    vertical_speed_m_s: f64,
    opts: &TrimOptions,
) -> Result<VerticalTrim, SimError> {
    let hover = trim_hover(fly, aero, opts)?;
    let base = &fly.kinematics;
    let avg = AveragedOptions {
        samples_per_wingbeat: opts.samples_per_wingbeat,
        blades_per_wing: opts.blades_per_wing,
        ..Default::default()
    };
    let w = fly.weight_n();
    let r_m = fly.wing.length_m;
    let eval = |x: &[f64; 3]| {
        let k = base.adjusted(x[1], x[0]);
        let model = LongitudinalModel::new(fly, &k, aero, &avg);
        let (f, m) = model.mean_loads(&[0.0, vertical_speed_m_s, x[2], 0.0]);
        [f.z / w - 1.0, f.x / w, m / (w * r_m)]
    };
    let norm = |r: &[f64; 3]| r.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let mut x = [
        hover.amplitude_scale,
        hover.stroke_shift_rad,
        hover.body_pitch_rad,
    ];
    let done = |x: [f64; 3], r: [f64; 3], iterations: usize| {
        let mut kinematics = base.adjusted(x[1], x[0]);
        kinematics.hover_body_pitch_rad = Some(x[2]);
        VerticalTrim {
            vertical_speed_m_s,
            kinematics,
            body_pitch_rad: x[2],
            amplitude_scale: x[0],
            stroke_shift_rad: x[1],
            residuals: r,
            iterations,
        }
    };
    let mut r = eval(&x);
    for it in 0..opts.max_iterations {
        if norm(&r) < opts.tolerance {
            return Ok(done(x, r, it));
        }
        let h = 1e-6;
        let mut jac = DMatrix::zeros(3, 3);
        for j in 0..3 {
            let (mut xp, mut xm) = (x, x);
            xp[j] += h;
            xm[j] -= h;
            let (rp, rm) = (eval(&xp), eval(&xm));
            for i in 0..3 {
                jac[(i, j)] = (rp[i] - rm[i]) / (2.0 * h);
            }
        }
        let Some(dx) = jac.lu().solve(&nalgebra::DVector::from_row_slice(&r)) else {
            break;
        };
        // Damped step: halve until the residual does not grow.
        let mut lambda = 1.0;
        loop {
            let xn = [
                x[0] - lambda * dx[0],
                x[1] - lambda * dx[1],
                x[2] - lambda * dx[2],
            ];
            let rn = eval(&xn);
            if norm(&rn) < norm(&r) || lambda < 1e-3 {
                x = xn;
                r = rn;
                break;
            }
            lambda *= 0.5;
        }
        if !(x[0] > 0.05 && x[0] < 5.0) {
            return Err(SimError::TrimFailed {
                iterations: it + 1,
                residuals: r,
            });
        }
    }
    // The averages jump slightly where a sample's chordwise flow reverses (the rotational
    // force's sign), which can stall Newton's method short of the tolerance: a trim within
    // 1e-6 (of the weight, of the weight times the wing length) is kept, its residuals
    // reported.
    if norm(&r) < STALLED_TRIM_ACCEPT {
        return Ok(done(x, r, opts.max_iterations));
    }
    Err(SimError::TrimFailed {
        iterations: opts.max_iterations,
        residuals: r,
    })
}

/// Residual below which a vertical trim whose Newton iteration stalled is kept.
pub const STALLED_TRIM_ACCEPT: f64 = 1e-6;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{tethered_average, FlySpec, TetheredOptions};

    #[test]
    fn the_averager_at_rest_is_the_tethered_average() {
        let fly = FlySpec::default().load().unwrap();
        let aero = AeroOptions::default();
        let avg = WingbeatAverager::new(&fly, &fly.kinematics, &aero, 200, 10);
        let (f, t) = avg.mean_body(DVec3::ZERO, DVec3::ZERO);
        let r = tethered_average(&fly, &fly.kinematics, &aero, &TetheredOptions::default());
        for i in 0..3 {
            assert!((f[i] - r.mean_force_body_n[i]).abs() < 1e-12 * fly.weight_n());
            assert!((t[i] - r.mean_torque_body_nm[i]).abs() < 1e-12 * fly.weight_n() * 1e-3);
        }
    }
}
