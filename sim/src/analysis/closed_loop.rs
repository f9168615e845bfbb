//! Floquet analysis of a closed, sampled-data loop with a delay: the machinery, generic over the
//! loop ([`PeriodicLoop`]); the fly's loop through the sim, sensor and circuit stages is one
//! implementation (in the launcher, which owns all three stages), a linear test system another.
//!
//! A loop that senses every `Ts` and acts `Td` later on a plant that is itself periodic with
//! period `T` (the wingbeat) is periodic over the least common multiple `P` of `T` and `Ts`:
//! with `Ts = p/q` wingbeats in lowest terms, `P = p` wingbeats and `q` measurements. Its state
//! at a period boundary is the plant's state plus the loop's memory: the commands computed and
//! not yet acting, the command in force (with any blend still in progress), the controller's
//! internal state. A steady controlled flight is a fixed point of the map over one period,
//!
//! ```text
//! X0 = F(X0),     dX_{n+1} = M dX_n,     M = dF/dX at X0,
//! ```
//!
//! found by Newton shooting and linearised by central differences with the same routines as
//! the open-loop analysis ([`crate::orbit::find_periodic_orbit`], [`crate::orbit::monodromy`]).
//! The loop is stable when every multiplier of `M` lies inside the unit circle; a multiplier
//! `mu` over `P` wingbeats grows (or decays) by `|mu|^(1/P)` per wingbeat.
//!
//! Only the state that changes continuously with a perturbation is a coordinate: the discrete
//! state (step counters, which commands are pending and when they act, the Euler branch the
//! sensors are on) is the same along every perturbed period, so it is copied from the base
//! state, never perturbed.

use super::floquet::floquet_modes;
use super::Mode;
use crate::orbit::{find_periodic_orbit, PeriodicOrbit, ReturnMap, ShootingOptions};

/// A periodic loop: its state at a period boundary, the coordinates of that state that the
/// linearisation perturbs, and one period of its evolution.
pub trait PeriodicLoop {
    /// The loop's whole state at a period boundary.
    type State: Clone;
    /// Names of the coordinates, with units.
    fn names(&self) -> Vec<String>;
    /// The typical size of each coordinate (difference steps and tolerances are relative).
    fn scales(&self) -> Vec<f64>;
    /// The coordinates of a state.
    fn encode(&self, state: &Self::State) -> anyhow::Result<Vec<f64>>;
    /// `base` with its coordinates set to `x`; everything else stays as in `base`.
    fn decode(&self, base: &Self::State, x: &[f64]) -> anyhow::Result<Self::State>;
    /// Advances the state by one period.
    fn run_period(&self, state: &mut Self::State) -> anyhow::Result<()>;
    /// The period, in the unit growth is reported per (wingbeats for the fly).
    fn period(&self) -> f64;
}

/// The return map of a loop over one period, restarted from `base` at every application.
pub struct LoopMap<'a, L: PeriodicLoop> {
    pub lp: &'a L,
    pub base: L::State,
}

impl<L: PeriodicLoop> LoopMap<'_, L> {
    /// One period from coordinates `x`.
    pub fn try_apply(&self, x: &[f64]) -> anyhow::Result<Vec<f64>> {
        let mut s = self.lp.decode(&self.base, x)?;
        self.lp.run_period(&mut s)?;
        self.lp.encode(&s)
    }
}

impl<L: PeriodicLoop> ReturnMap for LoopMap<'_, L> {
    fn dim(&self) -> usize {
        self.lp.names().len()
    }

    /// A period that fails (a state the stages refuse) gives NaN: Newton shooting stops there.
    fn apply(&self, x: &[f64]) -> Vec<f64> {
        self.try_apply(x)
            .unwrap_or_else(|_| vec![f64::NAN; self.dim()])
    }

    fn scales(&self) -> Vec<f64> {
        self.lp.scales()
    }
}

/// The controlled periodic orbit of a loop and its multipliers.
#[derive(Debug, Clone)]
pub struct ClosedLoopAnalysis {
    /// The period (wingbeats for the fly).
    pub period: f64,
    pub names: Vec<String>,
    pub scales: Vec<f64>,
    pub orbit: PeriodicOrbit,
    /// Multipliers over one period, largest modulus first.
    pub modes: Vec<Mode>,
    pub max_modulus: f64,
}

impl ClosedLoopAnalysis {
    /// Every multiplier strictly inside the unit circle.
    pub fn stable(&self) -> bool {
        self.max_modulus < 1.0
    }

    /// Growth (above 1) or decay (below 1) of the slowest-decaying mode per unit of time
    /// (per wingbeat for the fly): `max|mu|^(1/P)`.
    pub fn factor_per_unit(&self) -> f64 {
        self.max_modulus.powf(1.0 / self.period)
    }

    /// E-folding (positive, growth) or e-fold decay (negative) time of the slowest mode, in
    /// the period's unit: `P / ln max|mu|`.
    pub fn e_folding(&self) -> f64 {
        self.period / self.max_modulus.ln()
    }
}

/// Finds the loop's periodic orbit by Newton shooting from the coordinates of `base` and its
/// multipliers.
pub fn analyze_loop<L: PeriodicLoop>(
    lp: &L,
    base: L::State,
    opts: &ShootingOptions,
) -> anyhow::Result<ClosedLoopAnalysis> {
    let x0 = lp.encode(&base)?;
    let map = LoopMap { lp, base };
    // The base itself must run: a failure there is an error worth its own message.
    map.try_apply(&x0)?;
    let orbit = find_periodic_orbit(&map, &x0, opts)
        .map_err(|e| anyhow::anyhow!("closed-loop periodic orbit: {e}"))?;
    let modes = floquet_modes(&orbit.monodromy);
    let max_modulus = modes.iter().map(Mode::modulus).fold(0.0, f64::max);
    Ok(ClosedLoopAnalysis {
        period: lp.period(),
        names: lp.names(),
        scales: lp.scales(),
        orbit,
        modes,
        max_modulus,
    })
}

/// `(p, q)` with `x = p / q` in lowest terms and `q <= max_den`, if `x` is such a fraction
/// within `1e-9` (continued fractions).
pub fn rational(x: f64, max_den: u64) -> Option<(u64, u64)> {
    if !(x.is_finite() && x > 0.0) {
        return None;
    }
    let (mut h0, mut h1, mut k0, mut k1) = (0u64, 1u64, 1u64, 0u64);
    let mut r = x;
    for _ in 0..64 {
        let a = r.floor();
        if a > 1e12 {
            break;
        }
        let a = a as u64;
        let (h2, k2) = (a.checked_mul(h1)? + h0, a.checked_mul(k1)? + k0);
        if k2 > max_den {
            break;
        }
        (h0, h1, k0, k1) = (h1, h2, k1, k2);
        if ((h1 as f64) / (k1 as f64) - x).abs() < 1e-9 {
            return Some((h1, k1));
        }
        let frac = r - a as f64;
        if frac < 1e-15 {
            break;
        }
        r = 1.0 / frac;
    }
    None
}

/// The most points [`critical_value`]'s scan evaluates.
pub const MAX_SCAN_POINTS: usize = 100_000;

/// The most halvings of [`critical_value`]'s bisection: past about 60 a bracket of doubles
/// stops narrowing, so a tolerance finer than the numbers can hold ends here.
pub const MAX_BISECTIONS: usize = 64;

/// Largest stable parameter value by a scan and bisection: `modulus(d)` is the largest
/// multiplier's modulus at `d`. The scan walks `lo, lo + step, ...` up to `hi` and finds the
/// last grid point that is stable before the first unstable one following it (the first
/// stable-to-unstable crossing from `lo` up); bisection then narrows it to `tol`. Returns
/// `None` when `lo` itself is unstable, `Some(hi)` when every grid point is stable.
/// Values on the scan are returned in `trace` (parameter, modulus), in evaluation order.
///
/// A scan of more than [`MAX_SCAN_POINTS`] points or a tolerance that is not positive is
/// refused (a step of 0 used to scan forever, a tolerance of 0 to bisect forever), and the
/// bisection stops after [`MAX_BISECTIONS`] halvings whatever the tolerance.
pub fn critical_value(
    lo: f64,
    hi: f64,
    step: f64,
    tol: f64,
    modulus: &mut dyn FnMut(f64) -> anyhow::Result<f64>,
    trace: &mut Vec<(f64, f64)>,
) -> anyhow::Result<Option<f64>> {
    if !(lo.is_finite() && hi.is_finite() && hi > lo) {
        anyhow::bail!("the scan from {lo} to {hi}: allowed finite ends, the upper one larger");
    }
    if !(step.is_finite() && step > 0.0 && (hi - lo) / step <= MAX_SCAN_POINTS as f64) {
        anyhow::bail!(
            "scan step {step}: allowed a finite number of at least {} (the scan from {lo} to {hi} in at most {MAX_SCAN_POINTS} points)",
            (hi - lo) / MAX_SCAN_POINTS as f64
        );
    }
    if !(tol.is_finite() && tol > 0.0) {
        anyhow::bail!("tolerance {tol}: allowed a finite number more than 0");
    }
    let mut eval = |d: f64, trace: &mut Vec<(f64, f64)>| -> anyhow::Result<f64> {
        let m = modulus(d)?;
        trace.push((d, m));
        Ok(m)
    };
    if eval(lo, trace)? >= 1.0 {
        return Ok(None);
    }
    let n = ((hi - lo) / step).round().max(1.0) as usize;
    let (mut a, mut b) = (lo, None);
    for i in 1..=n {
        let d = lo + (hi - lo) * i as f64 / n as f64;
        if eval(d, trace)? >= 1.0 {
            b = Some(d);
            break;
        }
        a = d;
    }
    let Some(mut b) = b else {
        return Ok(Some(hi));
    };
    for _ in 0..MAX_BISECTIONS {
        if b - a <= tol {
            break;
        }
        let mid = 0.5 * (a + b);
        if eval(mid, trace)? >= 1.0 {
            b = mid;
        } else {
            a = mid;
        }
    }
    Ok(Some(a))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Complex;

    /// `dx/dt = a x + b u + c` under zero-order-hold feedback `u = -k x(t_m)` sampled every
    /// `ts` at `t_m = m ts` (the sample at a period's start), each command acting from
    /// `t_m + td` until the next one acts. Exact between events.
    struct DelayedScalar {
        a: f64,
        b: f64,
        c: f64,
        k: f64,
        ts: f64,
        td: f64,
    }

    /// At a boundary, before the sample: the plant, the command in force, and the commands
    /// computed and still waiting, with the time (from now) at which each acts.
    #[derive(Debug, Clone)]
    struct ScalarState {
        x: f64,
        held: f64,
        pending: Vec<(f64, f64)>,
    }

    impl DelayedScalar {
        fn flow(&self, x: f64, u: f64, tau: f64) -> f64 {
            let e = (self.a * tau).exp();
            e * x + (e - 1.0) / self.a * (self.b * u + self.c)
        }

        /// The state after enough periods that the pending queue has its steady length.
        fn start(&self) -> ScalarState {
            let mut s = ScalarState {
                x: 0.0,
                held: 0.0,
                pending: Vec::new(),
            };
            for _ in 0..(self.td / self.ts).ceil() as usize + 2 {
                self.run_period(&mut s).unwrap();
            }
            s
        }
    }

    impl PeriodicLoop for DelayedScalar {
        type State = ScalarState;
        fn names(&self) -> Vec<String> {
            let n = self.start().pending.len();
            let mut v = vec!["x".to_string(), "held u".to_string()];
            v.extend((0..n).map(|i| format!("pending u {i}")));
            v
        }
        fn scales(&self) -> Vec<f64> {
            vec![1.0; self.names().len()]
        }
        fn encode(&self, s: &ScalarState) -> anyhow::Result<Vec<f64>> {
            let mut v = vec![s.x, s.held];
            v.extend(s.pending.iter().map(|p| p.1));
            anyhow::ensure!(v.len() == self.names().len(), "queue length changed");
            Ok(v)
        }
        fn decode(&self, base: &ScalarState, x: &[f64]) -> anyhow::Result<ScalarState> {
            let mut s = base.clone();
            s.x = x[0];
            s.held = x[1];
            for (p, v) in s.pending.iter_mut().zip(&x[2..]) {
                p.1 = *v;
            }
            Ok(s)
        }
        fn run_period(&self, s: &mut ScalarState) -> anyhow::Result<()> {
            s.pending.push((self.td, -self.k * s.x));
            let mut t = 0.0;
            loop {
                // Commands due by now take over, in order.
                while let Some(&(at, u)) = s.pending.first() {
                    if at > t {
                        break;
                    }
                    s.held = u;
                    s.pending.remove(0);
                }
                let next = s
                    .pending
                    .first()
                    .map(|p| p.0)
                    .filter(|&at| at < self.ts)
                    .unwrap_or(self.ts);
                s.x = self.flow(s.x, s.held, next - t);
                t = next;
                if t >= self.ts {
                    break;
                }
            }
            for p in s.pending.iter_mut() {
                p.0 -= self.ts;
            }
            Ok(())
        }
        fn period(&self) -> f64 {
            self.ts
        }
    }

    fn multipliers(sys: &DelayedScalar) -> (ClosedLoopAnalysis, Vec<Complex<f64>>) {
        let a = analyze_loop(sys, sys.start(), &ShootingOptions::default()).unwrap();
        let mu = a.modes.iter().map(|m| m.value).collect();
        (a, mu)
    }

    /// `Gamma0` and `Gamma1` of the discrete system: with `Td = l Ts + d`, `0 < d <= Ts`,
    /// over a period the command of `l + 1` samples ago acts for `d`, then the one of `l`.
    fn gammas(sys: &DelayedScalar, d: f64) -> (f64, f64, f64) {
        let (a, b, h) = (sys.a, sys.b, sys.ts);
        let phi = (a * h).exp();
        let g0 = b * ((a * (h - d)).exp() - 1.0) / a;
        let g1 = b * (a * (h - d)).exp() * ((a * d).exp() - 1.0) / a;
        (phi, g0, g1)
    }

    fn close(z: Complex<f64>, w: Complex<f64>) -> bool {
        (z - w).norm() < 1e-6
    }

    /// Td < Ts: `x_{k+1} = Phi x_k + Gamma1 u_{k-1} + Gamma0 u_k`, `u = -k x`, so the
    /// multipliers are the roots of `z^2 - (Phi - k Gamma0) z + k Gamma1`.
    #[test]
    fn scalar_loop_with_delay_under_one_interval_has_the_quadratic_roots() {
        for (k, td) in [(1.2, 0.3), (2.5, 0.6), (0.9, 0.1)] {
            let sys = DelayedScalar {
                a: 0.8,
                b: 1.0,
                c: 0.3,
                k,
                ts: 1.0,
                td,
            };
            let (phi, g0, g1) = gammas(&sys, td);
            let beta = phi - k * g0;
            let gamma = k * g1;
            let disc = Complex::new(beta * beta - 4.0 * gamma, 0.0).sqrt();
            let roots = [
                (Complex::new(beta, 0.0) + disc) / 2.0,
                (Complex::new(beta, 0.0) - disc) / 2.0,
            ];
            let (an, mu) = multipliers(&sys);
            assert_eq!(mu.len(), 2, "state: x and the held command");
            for r in roots {
                assert!(
                    mu.iter().any(|&m| close(m, r)),
                    "k = {k}, Td = {td}: root {r} not among {mu:?}"
                );
            }
            let top = roots.iter().map(|r| r.norm()).fold(0.0, f64::max);
            assert_eq!(an.stable(), top < 1.0);
            assert!((an.max_modulus - top).abs() < 1e-6);
            // The orbit is the equilibrium x* = -c / (a - b k), held command -k x*.
            let xs = -sys.c / (sys.a - sys.b * k);
            assert!((an.orbit.x[0] - xs).abs() < 1e-9 && (an.orbit.x[1] + k * xs).abs() < 1e-9);
        }
    }

    /// Ts <= Td < 2 Ts: `x_{k+1} = Phi x_k + Gamma1 u_{k-2} + Gamma0 u_{k-1}`: the roots of
    /// `z^3 - Phi z^2 + k Gamma0 z + k Gamma1`, checked through Vieta's three relations.
    #[test]
    fn scalar_loop_with_delay_over_one_interval_has_the_cubic_roots() {
        for (k, ts, td) in [(0.6, 0.5, 0.7), (1.1, 0.4, 0.55), (0.3, 1.0, 1.5)] {
            let sys = DelayedScalar {
                a: 0.8,
                b: 1.0,
                c: -0.2,
                k,
                ts,
                td,
            };
            let (phi, g0, g1) = gammas(&sys, td - ts);
            let (_, mu) = multipliers(&sys);
            assert_eq!(mu.len(), 3, "x, the held command and one pending");
            let s1: Complex<f64> = mu.iter().sum();
            let s2 = mu[0] * mu[1] + mu[0] * mu[2] + mu[1] * mu[2];
            let s3 = mu[0] * mu[1] * mu[2];
            assert!(close(s1, Complex::new(phi, 0.0)), "{s1} vs {phi}");
            assert!(close(s2, Complex::new(k * g0, 0.0)), "{s2} vs {}", k * g0);
            assert!(close(s3, Complex::new(-k * g1, 0.0)), "{s3} vs {}", -k * g1);
        }
    }

    #[test]
    fn critical_value_finds_the_crossing() {
        // modulus = 0.5 + d: crossing at 0.5.
        let mut f = |d: f64| Ok(0.5 + d);
        let mut trace = Vec::new();
        let c = critical_value(0.0, 2.0, 0.25, 1e-6, &mut f, &mut trace)
            .unwrap()
            .unwrap();
        assert!((c - 0.5).abs() < 1e-6 && c < 0.5);
        let mut g = |_: f64| Ok(1.5);
        assert_eq!(
            critical_value(0.0, 2.0, 0.25, 1e-6, &mut g, &mut trace).unwrap(),
            None
        );
    }

    /// Issue 32, item 12: a scan step of 0 scanned forever and a tolerance of 0 bisected
    /// forever (at 100 % CPU); both are refused now, and a tolerance finer than a double can
    /// hold ends after the bisection's cap.
    #[test]
    fn a_zero_step_or_tolerance_is_refused_instead_of_looping() {
        let mut f = |d: f64| Ok(0.5 + d);
        let mut trace = Vec::new();
        for step in [0.0, -0.1, f64::NAN, 1e-9] {
            let e = critical_value(0.0, 2.0, step, 1e-6, &mut f, &mut trace).unwrap_err();
            assert!(e.to_string().starts_with("scan step"), "{e}");
        }
        for tol in [0.0, -1.0, f64::NAN] {
            let e = critical_value(0.0, 2.0, 0.25, tol, &mut f, &mut trace).unwrap_err();
            assert!(e.to_string().starts_with("tolerance"), "{e}");
        }
        trace.clear();
        let c = critical_value(0.0, 2.0, 0.25, 1e-300, &mut f, &mut trace)
            .unwrap()
            .unwrap();
        assert!((c - 0.5).abs() < 1e-12 && trace.len() <= 2 + 8 + MAX_BISECTIONS);
    }

    #[test]
    fn rationals() {
        assert_eq!(rational(1.0, 64), Some((1, 1)));
        assert_eq!(rational(0.3125, 64), Some((5, 16)));
        assert_eq!(rational(3.9375, 64), Some((63, 16)));
        assert_eq!(rational(1.0 / 3.0, 64), Some((1, 3)));
        assert_eq!(rational(0.5, 64), Some((1, 2)));
        assert_eq!(rational(std::f64::consts::PI, 64), None);
    }
}
