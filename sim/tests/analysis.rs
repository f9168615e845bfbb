//! Tests of the stability analysis: first the shooting method and the eigen-analysis on
//! periodic systems whose multipliers are known in closed form, then the fly.

use nalgebra::{Complex, DMatrix};
use sim::analysis::averaged::{analyze_averaged, trim_vertical, AveragedOptions};
use sim::analysis::floquet::{
    analyze_floquet, find_periodic_orbit, floquet_modes, growth_wingbeats, monodromy,
    FloquetOptions, ReturnMap, ShootingOptions, StateSpace,
};
use sim::analysis::{eigen_modes, Eigenmode};
use sim::*;

/// The return map over one period `T` of `x' = rhs(t, x)`, by classical RK4 with `n` steps.
struct OdeMap<F: Fn(f64, &[f64]) -> Vec<f64>> {
    dim: usize,
    period: f64,
    steps: usize,
    rhs: F,
}

impl<F: Fn(f64, &[f64]) -> Vec<f64>> ReturnMap for OdeMap<F> {
    fn dim(&self) -> usize {
        self.dim
    }

    fn apply(&self, x: &[f64]) -> Vec<f64> {
        let h = self.period / self.steps as f64;
        let mut x = x.to_vec();
        let axpy = |x: &[f64], k: &[f64], a: f64| -> Vec<f64> {
            x.iter().zip(k).map(|(xi, ki)| xi + a * ki).collect()
        };
        for i in 0..self.steps {
            let t = i as f64 * h;
            let k1 = (self.rhs)(t, &x);
            let k2 = (self.rhs)(t + 0.5 * h, &axpy(&x, &k1, 0.5 * h));
            let k3 = (self.rhs)(t + 0.5 * h, &axpy(&x, &k2, 0.5 * h));
            let k4 = (self.rhs)(t + h, &axpy(&x, &k3, h));
            for j in 0..x.len() {
                x[j] += h / 6.0 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j]);
            }
        }
        x
    }
}

/// A 4x4 matrix with eigenvalues -0.1 +- 2i, 0.3 and -1 (a rotation-damping block and two
/// real modes, mixed by a fixed change of basis).
fn known_matrix() -> (DMatrix<f64>, Vec<Complex<f64>>) {
    let d = DMatrix::from_row_slice(
        4,
        4,
        &[
            -0.1, 2.0, 0.0, 0.0, //
            -2.0, -0.1, 0.0, 0.0, //
            0.0, 0.0, 0.3, 0.0, //
            0.0, 0.0, 0.0, -1.0,
        ],
    );
    let s = DMatrix::from_row_slice(
        4,
        4,
        &[
            1.0, 0.5, 0.0, 0.2, //
            0.0, 1.0, 0.3, 0.0, //
            0.4, 0.0, 1.0, 0.1, //
            0.0, 0.2, 0.0, 1.0,
        ],
    );
    let a = &s * d * s.clone().try_inverse().unwrap();
    let eig = vec![
        Complex::new(-0.1, 2.0),
        Complex::new(-0.1, -2.0),
        Complex::new(0.3, 0.0),
        Complex::new(-1.0, 0.0),
    ];
    (a, eig)
}

fn matvec(a: &DMatrix<f64>, x: &[f64]) -> Vec<f64> {
    (0..a.nrows())
        .map(|i| (0..a.ncols()).map(|j| a[(i, j)] * x[j]).sum())
        .collect()
}

/// Every expected value is matched by one computed value (and vice versa).
fn assert_same_set(got: &[Complex<f64>], want: &[Complex<f64>], tol: f64) {
    assert_eq!(got.len(), want.len());
    for w in want {
        let best = got
            .iter()
            .map(|g| (g - w).norm())
            .fold(f64::INFINITY, f64::min);
        assert!(best < tol, "expected {w}, got {got:?}");
    }
}

/// `A v = lambda v` for every mode.
fn assert_eigenpairs(a: &DMatrix<f64>, modes: &[Eigenmode], tol: f64) {
    for m in modes {
        let n = m.vector.len();
        let norm: f64 = m.vector.iter().map(|c| c.norm_sqr()).sum::<f64>().sqrt();
        assert!((norm - 1.0).abs() < 1e-12);
        for i in 0..n {
            let av: Complex<f64> = (0..n).map(|j| m.vector[j] * a[(i, j)]).sum();
            assert!(
                (av - m.value * m.vector[i]).norm() < tol,
                "A v != lambda v for {}",
                m.value
            );
        }
    }
}

/// The eigen-analysis returns the eigenvalues of a matrix built from known ones, and vectors
/// that satisfy `A v = lambda v`.
#[test]
fn eigen_modes_of_a_known_matrix() {
    let (a, eig) = known_matrix();
    let modes = eigen_modes(&a);
    let values: Vec<_> = modes.iter().map(|m| m.value).collect();
    assert_same_set(&values, &eig, 1e-12);
    assert_eigenpairs(&a, &modes, 1e-12);
}

/// For the constant-coefficient system `x' = A x` the monodromy matrix over `T` is
/// `exp(A T)` and the multipliers are `exp(lambda T)`; the finite-difference monodromy of the
/// RK4 map reproduces both.
#[test]
fn monodromy_of_a_constant_coefficient_system_is_exp_at() {
    let (a, eig) = known_matrix();
    let period = 1.3;
    let map = OdeMap {
        dim: 4,
        period,
        steps: 400,
        rhs: |_t: f64, x: &[f64]| matvec(&a, x),
    };
    let m = monodromy(&map, &[0.1, -0.2, 0.3, 0.05], 1e-4);
    let exact = (&a * period).exp();
    assert!((&m - &exact).amax() < 1e-9, "{m} vs {exact}");
    let modes = floquet_modes(&m);
    let values: Vec<_> = modes.iter().map(|m| m.value).collect();
    let want: Vec<_> = eig.iter().map(|l| (l * period).exp()).collect();
    assert_same_set(&values, &want, 1e-9);
    // Largest modulus first: the unstable real mode exp(0.3 T), growth T / (0.3 T) periods.
    assert!((modes[0].value.re - (0.3 * period).exp()).abs() < 1e-9);
    let g = growth_wingbeats(&modes, 1).unwrap();
    assert!((g - 1.0 / (0.3 * period)).abs() < 1e-8, "{g}");
}

/// A nonlinear periodically forced system with a known periodic orbit `x = p(t)`:
/// `x' = A (x - p) + p' + c (x - p)^2` (componentwise square). Newton shooting from a guess
/// far off finds `p(0)`, periodic to rounding, and the multipliers of the linearization
/// `delta' = A delta` are `exp(lambda T)`.
#[test]
fn shooting_finds_the_orbit_of_a_forced_nonlinear_system() {
    let (a, eig) = known_matrix();
    let period = 2.0;
    let w = 2.0 * std::f64::consts::PI / period;
    let p = move |t: f64| {
        [
            (w * t).sin(),
            0.5 * (w * t).cos(),
            0.2 * (2.0 * w * t).sin() + 0.1,
            -0.3,
        ]
    };
    let dp = move |t: f64| {
        [
            w * (w * t).cos(),
            -0.5 * w * (w * t).sin(),
            0.4 * w * (2.0 * w * t).cos(),
            0.0,
        ]
    };
    let rhs = |t: f64, x: &[f64]| {
        let pt = p(t);
        let d: Vec<f64> = (0..4).map(|i| x[i] - pt[i]).collect();
        let ad = matvec(&a, &d);
        let dpt = dp(t);
        (0..4)
            .map(|i| ad[i] + dpt[i] + 0.7 * d[i] * d[i])
            .collect::<Vec<f64>>()
    };
    let map = OdeMap {
        dim: 4,
        period,
        steps: 2000,
        rhs,
    };
    let orbit = find_periodic_orbit(
        &map,
        &[0.08, 0.45, 0.15, -0.25],
        &ShootingOptions {
            tolerance: 1e-12,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(
        orbit.iterations >= 2,
        "a nonlinear problem needs iterations"
    );
    let p0 = p(0.0);
    for i in 0..4 {
        // RK4 with 2000 steps: the discrete orbit differs from p by the truncation error.
        assert!((orbit.x[i] - p0[i]).abs() < 1e-9, "{:?} vs {p0:?}", orbit.x);
        assert!(orbit.residual[i].abs() < 1e-12);
    }
    let values: Vec<_> = floquet_modes(&orbit.monodromy)
        .iter()
        .map(|m| m.value)
        .collect();
    let want: Vec<_> = eig.iter().map(|l| (l * period).exp()).collect();
    assert_same_set(&values, &want, 1e-7);
}

/// The damped Mathieu equation `x'' + 2 z x' + (d + e cos t) x = 0` (period `2 pi`): by
/// Liouville's formula the multipliers multiply to `exp(-2 z T)`. Outside the resonance
/// tongues they are a complex pair of modulus `exp(-z T)`; inside the first tongue (`d` near
/// 1/4, `|d - 1/4| < e / 2` for small `e`) they are real and negative, one of modulus above 1
/// when the parametric growth `~ e / 4` beats the damping; without forcing they are
/// `exp((-z +- i sqrt(d - z^2)) T)`.
#[test]
fn damped_mathieu_multipliers() {
    let t = 2.0 * std::f64::consts::PI;
    let mathieu = |z: f64, d: f64, e: f64| {
        let map = OdeMap {
            dim: 2,
            period: t,
            steps: 2000,
            rhs: move |s: f64, x: &[f64]| vec![x[1], -2.0 * z * x[1] - (d + e * s.cos()) * x[0]],
        };
        let orbit = find_periodic_orbit(&map, &[0.1, -0.1], &ShootingOptions::default()).unwrap();
        // The only periodic orbit of a linear system without forcing is the origin.
        assert!(orbit.x.iter().all(|v| v.abs() < 1e-10), "{:?}", orbit.x);
        floquet_modes(&orbit.monodromy)
    };
    let z = 0.02;
    // Unforced: exactly the damped oscillator.
    let m = mathieu(z, 0.6, 0.0);
    let omega = (0.6 - z * z).sqrt();
    let want = [
        (Complex::new(-z, omega) * t).exp(),
        (Complex::new(-z, -omega) * t).exp(),
    ];
    assert_same_set(&[m[0].value, m[1].value], &want, 1e-8);
    // Forced, outside the tongue: a complex pair on the circle of radius exp(-z T).
    let m = mathieu(z, 0.6, 0.1);
    for mode in &m {
        assert!(mode.value.im.abs() > 1e-3);
        assert!((mode.modulus() - (-z * t).exp()).abs() < 1e-8);
    }
    // In the first tongue: real, negative, one unstable, product exp(-2 z T).
    let m = mathieu(z, 0.25, 0.3);
    assert!(m
        .iter()
        .all(|k| k.value.im.abs() < 1e-9 && k.value.re < 0.0));
    assert!(m[0].modulus() > 1.0 && m[1].modulus() < 1.0);
    let product = m[0].value * m[1].value;
    assert!((product.re - (-2.0 * z * t).exp()).abs() < 1e-8);
}

fn cornell() -> Fly {
    FlySpec::default().load().unwrap()
}

/// The vertical trim at zero speed is the hover trim; climbing takes a larger stroke and
/// descending a smaller one (the air through the stroke plane lowers or raises the angle of
/// attack), and each trim balances the weight.
#[test]
fn vertical_trim_reduces_to_hover_and_scales_the_stroke_with_speed() {
    let fly = cornell();
    let aero = AeroOptions::default();
    let opts = TrimOptions::default();
    let hover = trim_hover(&fly, &aero, &opts).unwrap();
    let v0 = trim_vertical(&fly, &aero, 0.0, &opts).unwrap();
    assert!((v0.amplitude_scale - hover.amplitude_scale).abs() < 1e-7);
    assert!((v0.stroke_shift_rad - hover.stroke_shift_rad).abs() < 1e-7);
    assert!((v0.body_pitch_rad - hover.body_pitch_rad).abs() < 1e-7);
    let up = trim_vertical(&fly, &aero, 0.3, &opts).unwrap();
    let down = trim_vertical(&fly, &aero, -0.3, &opts).unwrap();
    for t in [&up, &down] {
        assert!(
            t.residuals.iter().all(|r| r.abs() < 1e-9),
            "{:?}",
            t.residuals
        );
    }
    assert!(
        down.amplitude_scale < hover.amplitude_scale && hover.amplitude_scale < up.amplitude_scale,
        "amplitude scales: descent {}, hover {}, ascent {}",
        down.amplitude_scale,
        hover.amplitude_scale,
        up.amplitude_scale
    );
}

/// The averaged model of the trimmed hover has an unstable oscillatory mode coupling pitch and
/// forward velocity (the review's pitch instability, Fig. 2b), e-folding in tens of wingbeats;
/// its derivatives are converged in the difference step.
#[test]
fn averaged_hover_has_an_unstable_pitch_surge_oscillation() {
    let fly = cornell();
    let aero = AeroOptions::default();
    let trim = trim_hover(&fly, &aero, &TrimOptions::default()).unwrap();
    let a = analyze_averaged(
        &fly,
        &trim.kinematics,
        trim.body_pitch_rad,
        0.0,
        &aero,
        &AveragedOptions::default(),
    );
    // The trim is an equilibrium of the averaged model.
    assert!(a.residual[0].abs() < 1e-6 && a.residual[1].abs() < 1e-6);
    assert!(a.residual[3].abs() < 1e-3, "{:?}", a.residual);
    assert!(a.step_check_relative < 1e-4);
    let top = &a.modes[0];
    assert!(
        top.value.re > 0.0 && top.value.im.abs() > 0.0,
        "{:?}",
        top.value
    );
    let g = a.growth_wingbeats.unwrap();
    assert!(g > 5.0 && g < 60.0, "growth {g} wingbeats");
    // Exactly one unstable pair; the other modes decay.
    assert!(a.modes[2].value.re < 0.0 && a.modes[3].value.re < 0.0);
    // The mode moves the body forward and back with the pitch, hardly up and down.
    let v = &top.vector;
    let per_rad = |i: usize| (v[i] / v[2]).norm();
    assert!(
        per_rad(0) > 0.05,
        "forward velocity per rad pitch {}",
        per_rad(0)
    );
    assert!(per_rad(1) < 0.2 * per_rad(0));
}

fn hover_floquet(space: StateSpace) -> (sim::analysis::floquet::FloquetAnalysis, f64) {
    let fly = cornell();
    let aero = AeroOptions::default();
    let trim = trim_hover(&fly, &aero, &TrimOptions::default()).unwrap();
    let opts = FloquetOptions {
        space,
        steps_per_wingbeat: 50,
        ..Default::default()
    };
    let f = analyze_floquet(&fly, &trim.kinematics, trim.body_pitch_rad, &aero, &opts).unwrap();
    let avg = analyze_averaged(
        &fly,
        &trim.kinematics,
        trim.body_pitch_rad,
        0.0,
        &aero,
        &AveragedOptions::default(),
    );
    (f, avg.growth_wingbeats.unwrap())
}

/// The periodic orbit of the free hover (coarse step, q = 1) is periodic to 1e-8 in every
/// state, its unstable pair of multipliers grows as fast as the averaged model's unstable mode
/// (within 10%: the wings are light and beat fast), and the orbit hovers.
#[test]
fn floquet_hover_is_unstable_and_agrees_with_the_averaged_model() {
    let (f, g_avg) = hover_floquet(StateSpace::Longitudinal);
    assert!(
        f.orbit.residual.iter().all(|r| r.abs() < 1e-8),
        "{:?}",
        f.orbit.residual
    );
    assert_eq!(f.modes.len(), 4);
    assert!(f.modes[0].modulus() > 1.0 && f.modes[0].value.im.abs() > 0.0);
    assert!((f.modes[0].modulus() - f.modes[1].modulus()).abs() < 1e-9);
    assert!(f.modes[2].modulus() < 1.0 && f.modes[3].modulus() < 1.0);
    let g = f.growth_wingbeats.unwrap();
    assert!(
        (g - g_avg).abs() < 0.1 * g_avg,
        "Floquet {g}, averaged {g_avg}"
    );
    let v = f.mean_velocity_m_s;
    assert!(
        v[0].abs() < 0.05 && v[2].abs() < 0.05 && v[1].abs() < 1e-9,
        "{v:?}"
    );
}

/// The monodromy matrix predicts the simulation: started on the orbit plus a tiny push along
/// the unstable mode, the deviation at each wingbeat start follows `M^n e0` for 30 wingbeats.
#[test]
fn monodromy_predicts_the_simulated_deviation() {
    predicts(StateSpace::Longitudinal);
}

/// The same with the full state (roll, sideslip and yaw rate included) and the most unstable
/// lateral mode.
#[test]
fn full_monodromy_predicts_the_simulated_deviation() {
    predicts(StateSpace::Full);
}

fn predicts(space: StateSpace) {
    use sim::analysis::floquet::FlightReturnMap;
    let fly = cornell();
    let aero = AeroOptions::default();
    let trim = trim_hover(&fly, &aero, &TrimOptions::default()).unwrap();
    let setup = FlightSetup {
        steps_per_wingbeat: 50,
        ..Default::default()
    };
    let sim = FlightSim::with_kinematics(
        &setup,
        fly.clone(),
        trim.kinematics.clone(),
        trim.body_pitch_rad,
    )
    .unwrap();
    let map = FlightReturnMap::new(sim, 1, space);
    let (f, _) = hover_floquet(space);
    // The most unstable lateral mode (no pitch) for the full state, else the first.
    let k = (0..f.modes.len())
        .find(|&k| {
            let v = &f.modes[k].vector;
            space == StateSpace::Longitudinal || v[4].norm() < 1e-3 * v[3].norm()
        })
        .unwrap();
    assert!(f.modes[k].modulus() > 1.0);
    let e0: Vec<f64> = f.modes[k].vector.iter().map(|c| 1e-6 * c.re).collect();
    let x0: Vec<f64> = f.orbit.x.iter().zip(&e0).map(|(x, e)| x + e).collect();
    let mut fly_sim = map.start(&x0);
    let mut lin = nalgebra::DVector::from_vec(e0);
    for _ in 0..30 {
        fly_sim.run_wingbeats(1);
        lin = &f.orbit.monodromy * lin;
    }
    let got: Vec<f64> = map
        .encode(&fly_sim.state())
        .iter()
        .zip(&f.orbit.x)
        .map(|(x, o)| x - o)
        .collect();
    let scale = lin.amax();
    for i in 0..4 {
        assert!((got[i] - lin[i]).abs() < 1e-3 * scale, "{got:?} vs {lin}");
    }
}

/// The full 8-state map contains the longitudinal multipliers (the mirror symmetry decouples
/// the lateral states), and its lateral multipliers are the roll-yaw-sideslip modes.
#[test]
fn full_state_multipliers_contain_the_longitudinal_ones() {
    let (lon, _) = hover_floquet(StateSpace::Longitudinal);
    let (full, _) = hover_floquet(StateSpace::Full);
    assert_eq!(full.modes.len(), 8);
    assert!(full.orbit.residual.iter().all(|r| r.abs() < 1e-8));
    let values: Vec<_> = full.modes.iter().map(|m| m.value).collect();
    for m in &lon.modes {
        let best = values
            .iter()
            .map(|v| (v - m.value).norm())
            .fold(f64::INFINITY, f64::min);
        assert!(
            best < 1e-6,
            "longitudinal {} missing from {values:?}",
            m.value
        );
    }
}
