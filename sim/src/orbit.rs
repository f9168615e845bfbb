//! Periodic orbits of a return map: the fixed point by Newton shooting and the monodromy
//! matrix by central differences, generic over the map ([`ReturnMap`]).
//!
//! Used by the flight's hover start ([`crate::flight::HoverStart::PeriodicOrbit`]), the
//! Floquet analysis of the free flight ([`crate::analysis::floquet`]) and that of the
//! controlled loop ([`crate::analysis::closed_loop`]). The method is described in
//! [`crate::analysis::floquet`]:
//!
//! - The fixed point: Newton's method on `G(x) = P(x) - x`, `x <- x - (M - I)^-1 G(x)`, with
//!   `M` from central differences at every iterate.
//! - `M` by central differences, column `j` = `(P(x + h_j e_j) - P(x - h_j e_j)) / (2 h_j)`,
//!   `h_j = eps s_j` with `s_j` the typical size of component `j`.

use crate::SimError;
use nalgebra::{DMatrix, DVector};

/// A return map `x -> P(x)` of a periodic system.
pub trait ReturnMap {
    fn dim(&self) -> usize;
    fn apply(&self, x: &[f64]) -> Vec<f64>;
    /// The typical size of each component: difference steps and the convergence test are
    /// relative to it. Default 1.
    fn scales(&self) -> Vec<f64> {
        vec![1.0; self.dim()]
    }
}

/// The monodromy matrix `dP/dx` at `x` by central differences with steps `eps * scale`.
pub fn monodromy<M: ReturnMap + ?Sized>(map: &M, x: &[f64], eps: f64) -> DMatrix<f64> {
    let n = map.dim();
    let s = map.scales();
    let mut m = DMatrix::zeros(n, n);
    for j in 0..n {
        let h = eps * s[j];
        let (mut xp, mut xm) = (x.to_vec(), x.to_vec());
        xp[j] += h;
        xm[j] -= h;
        let (pp, pm) = (map.apply(&xp), map.apply(&xm));
        for i in 0..n {
            m[(i, j)] = (pp[i] - pm[i]) / (2.0 * h);
        }
    }
    m
}

/// Newton shooting settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ShootingOptions {
    /// Target: every `|P(x)_i - x_i| / s_i` below this.
    pub tolerance: f64,
    /// Acceptance when the target is not reached (the iteration stalls at rounding, or at a
    /// discontinuity of the map): every `|P(x)_i - x_i|` below this, in the component's units.
    pub accept: f64,
    pub max_iterations: usize,
    /// Relative difference step of the monodromy matrix.
    pub fd_eps: f64,
}

impl Default for ShootingOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-12,
            accept: 1e-8,
            max_iterations: 30,
            fd_eps: 1e-5,
        }
    }
}

/// A periodic orbit (a fixed point of the return map).
#[derive(Debug, Clone)]
pub struct PeriodicOrbit {
    pub x: Vec<f64>,
    /// `P(x) - x` at the returned `x`, per component, in its units.
    pub residual: Vec<f64>,
    pub iterations: usize,
    /// Whether the target tolerance was reached (else only the acceptance).
    pub converged: bool,
    /// The monodromy matrix at `x`.
    pub monodromy: DMatrix<f64>,
}

/// Finds a fixed point of `map` near `x0` by Newton's method (see the module docs). Stops at
/// the target tolerance, or when four iterations in a row fail to halve the best residual; the
/// best iterate is returned if it meets the acceptance, an error otherwise. A Newton step that
/// would not shrink the residual is halved (up to ten times) until it does; when none does,
/// the iteration stops there. Taking such a step anyway can leave the start far behind: for
/// the flybody preset, whose map has no fixed point near its hover start (the residual stalls
/// at 4e-4 rad at 100 steps per wingbeat, 1e-5 at 400: the rotational force's sign switch),
/// the full steps ran onto another periodic orbit, a backward flight at 1 m/s.
pub fn find_periodic_orbit<M: ReturnMap + ?Sized>(
    map: &M,
    x0: &[f64],
    opts: &ShootingOptions,
) -> Result<PeriodicOrbit, SimError> {
    let n = map.dim();
    let s = map.scales();
    let mut x = x0.to_vec();
    let scaled = |r: &[f64]| {
        r.iter()
            .zip(&s)
            .fold(0.0f64, |a, (v, si)| a.max(v.abs() / si))
    };
    let mut best: Option<(f64, PeriodicOrbit)> = None;
    let mut stalled = 0;
    let mut px = map.apply(&x);
    for it in 0..=opts.max_iterations {
        let r: Vec<f64> = px.iter().zip(&x).map(|(p, xi)| p - xi).collect();
        let size = scaled(&r);
        if !size.is_finite() {
            break;
        }
        let m = monodromy(map, &x, opts.fd_eps);
        let improved = best.as_ref().is_none_or(|(b, _)| size < 0.5 * b);
        if best.as_ref().is_none_or(|(b, _)| size < *b) {
            best = Some((
                size,
                PeriodicOrbit {
                    x: x.clone(),
                    residual: r.clone(),
                    iterations: it,
                    converged: size < opts.tolerance,
                    monodromy: m.clone(),
                },
            ));
        }
        if size < opts.tolerance {
            break;
        }
        stalled = if improved { 0 } else { stalled + 1 };
        if stalled >= 4 {
            break;
        }
        let j = m - DMatrix::identity(n, n);
        let Some(dx) = j
            .lu()
            .solve(&DVector::from_iterator(n, r.iter().map(|v| -v)))
        else {
            break;
        };
        let mut lambda = 1.0;
        let mut chosen = None;
        for _ in 0..=10 {
            let xt: Vec<f64> = x
                .iter()
                .zip(dx.iter())
                .map(|(xi, d)| xi + lambda * d)
                .collect();
            let pt = map.apply(&xt);
            let rt: Vec<f64> = pt.iter().zip(&xt).map(|(p, xi)| p - xi).collect();
            if scaled(&rt) < size {
                chosen = Some((xt, pt));
                break;
            }
            lambda *= 0.5;
        }
        let Some((xn, pn)) = chosen else {
            break;
        };
        x = xn;
        px = pn;
    }
    match best {
        Some((_, orbit)) if orbit.residual.iter().all(|r| r.abs() < opts.accept) => Ok(orbit),
        Some((size, orbit)) => Err(SimError::invalid(
            "periodic orbit",
            format!(
                "Newton shooting stalled after {} iterations at scaled residual {size:.3e} \
                 (P(x) - x = {:?})",
                orbit.iterations, orbit.residual
            ),
        )),
        None => Err(SimError::invalid(
            "periodic orbit",
            "the return map gave a non-finite state",
        )),
    }
}
