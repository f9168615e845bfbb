//! Flight stability analysis: the wingbeat-averaged longitudinal model linearized about an
//! equilibrium ([`averaged`]) and the Floquet analysis of the periodic orbit of the full,
//! time-periodic simulation ([`floquet`]), after section 2 of Wang, "Insect flight: from
//! Newton's law to neurons" (Annu. Rev. Condens. Matter Phys. 2016, eqs 1-4 and Figs 2-3).
//!
//! Both describe the same longitudinal state, in world axes:
//! `x = [U_x, U_z, theta, omega]`, the horizontal (forward) and vertical velocity of the body's
//! centre of mass (m/s), the body pitch (rad, nose up positive, as [`crate::euler_rad`]) and the
//! pitch rate (rad/s, nose up positive, `-omega_y` of the body frame). The averaged model gives
//! eigenvalues `lambda` of a constant matrix, the Floquet analysis multipliers `mu` of the map
//! over `q` wingbeats; a mode that grows as `exp(lambda t)` has `mu = exp(lambda q T)`, so the
//! two are compared through the e-folding time in wingbeats, `1 / (Re(lambda) T)` and
//! `q / ln|mu|`.

pub mod averaged;
pub mod closed_loop;
pub mod floquet;
pub mod floquet_checks;

use nalgebra::{Complex, DMatrix, DVector};

/// An eigenvalue with its (right) eigenvector.
#[derive(Debug, Clone, PartialEq)]
pub struct Eigenmode {
    pub value: Complex<f64>,
    /// Unit-length eigenvector (Euclidean norm in the units of the state), its largest
    /// component real and positive.
    pub vector: Vec<Complex<f64>>,
}

impl Eigenmode {
    pub fn modulus(&self) -> f64 {
        self.value.norm()
    }
}

/// Eigenvalues and eigenvectors of a real square matrix, in `O(n^3)` overall. The eigenvalues
/// are those of the real Schur form `A = Q T Q^T` (nalgebra, the same decomposition and the
/// same numbers as `complex_eigenvalues`); each eigenvector is found on the quasi-triangular
/// factor `T` by back-substitution (as LAPACK's `dtrevc` does): for the eigenvalue `lambda` of
/// the diagonal block ending at `k`, the block's own null vector, then the rows above it block
/// by block, `(T_ii - lambda) y_i = -sum_{l > i} T_il y_l` (a 2 x 2 system for a block of a
/// complex pair), then `v = Q y`. A divisor smaller than `eps max(|lambda|, max|T_ij|)` (a repeated eigenvalue
/// above, or a defective one) is raised to that size, which turns `y` towards the eigenvector
/// the repeated eigenvalue has (a defective eigenvalue has only one). Each `y` costs `O(k^2)`
/// and `Q y` `O(n k)`, so all of them together cost about as much as the decomposition.
///
/// (Until this version each eigenvector was the null vector of `A - lambda I` from a complex
/// SVD of the whole matrix, `O(n^3)` per eigenvalue and `O(n^4)` in all: hours for the ~600
/// coordinates of a loop through the halteres.)
pub fn eigen_modes(a: &DMatrix<f64>) -> Vec<Eigenmode> {
    let n = a.nrows();
    assert_eq!(n, a.ncols(), "eigen_modes needs a square matrix");
    if n == 0 {
        return Vec::new();
    }
    let schur = a.clone().schur();
    let values = schur.complex_eigenvalues();
    let (q, t) = schur.unpack();
    let tnorm = t.amax();
    // The diagonal blocks of `T`: the first index of each, and whether it is 2 x 2 (as
    // `complex_eigenvalues` reads them: a nonzero below the diagonal).
    let mut blocks: Vec<(usize, bool)> = Vec::new();
    let mut i = 0;
    while i < n {
        let pair = i + 1 < n && t[(i + 1, i)] != 0.0;
        blocks.push((i, pair));
        i += if pair { 2 } else { 1 };
    }
    let mut modes = Vec::with_capacity(n);
    for (b, &(start, pair)) in blocks.iter().enumerate() {
        for k in 0..1 + pair as usize {
            let lambda = values[start + k];
            let y = schur_eigenvector(&t, tnorm, &blocks[..b], start, pair, lambda);
            let mut v = DVector::from_element(n, Complex::new(0.0, 0.0));
            for (j, yj) in y.iter().enumerate() {
                for (vi, qij) in v.iter_mut().zip(q.column(j).iter()) {
                    *vi += yj * qij;
                }
            }
            let mut vector = normalize(v);
            if lambda.im == 0.0 {
                // A real eigenvalue's eigenvector is real once its largest component is: drop
                // the signed zeros the complex arithmetic leaves (a phase of -180 degrees
                // printed where +180 is meant).
                vector.iter_mut().for_each(|c| *c = Complex::new(c.re, 0.0));
            }
            modes.push(Eigenmode {
                value: lambda,
                vector,
            });
        }
    }
    modes
}

/// The eigenvector `y` (its first `start + 1` or `start + 2` entries; the rest are zero) of
/// the quasi-triangular `t` for the eigenvalue `lambda` of the diagonal block at `start` (2 x 2
/// when `pair`), the blocks above it being `above`; `tnorm` is `t`'s largest entry.
fn schur_eigenvector(
    t: &DMatrix<f64>,
    tnorm: f64,
    above: &[(usize, bool)],
    start: usize,
    pair: bool,
    lambda: Complex<f64>,
) -> Vec<Complex<f64>> {
    let c = |x: f64| Complex::new(x, 0.0);
    let end = start + 1 + pair as usize;
    // The smallest divisor: a rounding of the matrix' size (as the SVD's null vector had it).
    let small = (f64::EPSILON * lambda.norm().max(tnorm)).max(f64::MIN_POSITIVE);
    let raised = |d: Complex<f64>| if d.norm() < small { c(small) } else { d };
    let mut y = vec![Complex::new(0.0, 0.0); end];
    if pair {
        // (B - lambda) z = 0 for B = [[a, b], [s, d]], s != 0: z = (lambda - d, s).
        y[start] = lambda - c(t[(start + 1, start + 1)]);
        y[start + 1] = c(t[(start + 1, start)]);
    } else {
        y[start] = c(1.0);
    }
    // r = -(the rows above the block) * y, updated column by column as entries are found.
    let mut r = vec![Complex::new(0.0, 0.0); start];
    let subtract = |r: &mut [Complex<f64>], y: &[Complex<f64>], cols: std::ops::Range<usize>| {
        for j in cols {
            let yj = y[j];
            if yj == Complex::new(0.0, 0.0) {
                continue;
            }
            let col = t.column(j);
            for (ri, tij) in r.iter_mut().zip(col.iter()) {
                *ri -= yj * tij;
            }
        }
    };
    subtract(&mut r, &y, start..end);
    for &(i, two) in above.iter().rev() {
        if two {
            // [[a - l, b], [s, d - l]] (y_i, y_i+1) = (r_i, r_i+1), by Cramer's rule.
            let (a11, a12) = (c(t[(i, i)]) - lambda, c(t[(i, i + 1)]));
            let (a21, a22) = (c(t[(i + 1, i)]), c(t[(i + 1, i + 1)]) - lambda);
            let det = raised(a11 * a22 - a12 * a21);
            y[i] = (r[i] * a22 - a12 * r[i + 1]) / det;
            y[i + 1] = (a11 * r[i + 1] - a21 * r[i]) / det;
        } else {
            y[i] = r[i] / raised(c(t[(i, i)]) - lambda);
        }
        let top = i + 1 + two as usize;
        // Keep the numbers finite: a raised divisor can make an entry as large as 1 / eps
        // times the ones below it (and again for every repetition above).
        let big = y[i..top].iter().fold(0.0f64, |m, v| m.max(v.norm()));
        if big > 1e100 {
            let s = 1.0 / big;
            y.iter_mut().for_each(|v| *v *= s);
            r.iter_mut().for_each(|v| *v *= s);
        }
        subtract(&mut r[..i], &y, i..top);
    }
    y
}

/// Scales a vector to unit length with its largest component real and positive.
fn normalize(v: DVector<Complex<f64>>) -> Vec<Complex<f64>> {
    let big = v
        .iter()
        .copied()
        .max_by(|a, b| a.norm().total_cmp(&b.norm()))
        .unwrap_or(Complex::new(1.0, 0.0));
    let phase = if big.norm() > 0.0 {
        big.conj() / big.norm()
    } else {
        Complex::new(1.0, 0.0)
    };
    let norm = v.iter().map(|c| c.norm_sqr()).sum::<f64>().sqrt();
    v.iter()
        .map(|c| *c * phase / if norm > 0.0 { norm } else { 1.0 })
        .collect()
}

/// A mode shape expressed relative to one component: each component's magnitude and phase
/// (deg) per unit of component `reference`, or, when that component is small (below 1% of the largest as measured by `scales`), per
/// unit of the largest one. Returns the component used and the shape.
pub fn mode_shape(
    vector: &[Complex<f64>],
    reference: usize,
    scales: &[f64],
) -> (usize, Vec<(f64, f64)>) {
    let scaled: Vec<f64> = vector
        .iter()
        .zip(scales)
        .map(|(c, s)| c.norm() / s)
        .collect();
    let largest = scaled.iter().copied().fold(0.0, f64::max);
    let r = if scaled[reference] > 1e-2 * largest {
        reference
    } else {
        scaled
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, _)| i)
            .unwrap_or(0)
    };
    let base = vector[r];
    let shape = vector
        .iter()
        .map(|c| {
            let z = *c / base;
            (z.norm(), z.arg().to_degrees())
        })
        .collect();
    (r, shape)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cx(re: f64, im: f64) -> Complex<f64> {
        Complex::new(re, im)
    }

    /// `|<u, v>| / (|u| |v|)`: 1 when the two are parallel (whatever the complex phase).
    fn parallel(u: &[Complex<f64>], v: &[Complex<f64>]) -> f64 {
        let dot: Complex<f64> = u.iter().zip(v).map(|(a, b)| a.conj() * b).sum();
        let n = |w: &[Complex<f64>]| w.iter().map(|c| c.norm_sqr()).sum::<f64>().sqrt();
        dot.norm() / (n(u) * n(v))
    }

    fn times(a: &DMatrix<f64>, v: &[Complex<f64>]) -> Vec<Complex<f64>> {
        (0..a.nrows())
            .map(|i| (0..a.ncols()).map(|j| v[j] * a[(i, j)]).sum())
            .collect()
    }

    /// A well-conditioned basis `S` (a rotation-like mix, not orthogonal).
    fn basis(n: usize) -> DMatrix<f64> {
        DMatrix::from_fn(n, n, |i, j| {
            let d = if i == j { 2.0 } else { 0.0 };
            d + ((i * 7 + j * 3) as f64 * 0.37).sin() * 0.6
        })
    }

    /// `A = S J S^-1` with `J` a Jordan block of 2 (defective: one eigenvector, `S e0`), a
    /// complex pair `0.5 +- 0.8i` (block `[[0.5, -0.8], [0.8, 0.5]]`, eigenvectors
    /// `S (e2 -+ i e3)`) and a simple `-1.3` (`S e4`): every computed eigenvector is parallel to
    /// the known one of its eigenvalue, unit length, largest component real and positive.
    #[test]
    fn eigenvectors_of_a_matrix_with_known_ones() {
        let s = basis(5);
        let mut j = DMatrix::zeros(5, 5);
        j[(0, 0)] = 2.0;
        j[(0, 1)] = 1.0;
        j[(1, 1)] = 2.0;
        j[(2, 2)] = 0.5;
        j[(2, 3)] = -0.8;
        j[(3, 2)] = 0.8;
        j[(3, 3)] = 0.5;
        j[(4, 4)] = -1.3;
        let a = &s * j * s.clone().try_inverse().unwrap();
        let col = |k: usize, w: Complex<f64>, l: usize| -> Vec<Complex<f64>> {
            (0..5).map(|i| cx(s[(i, k)], 0.0) + w * s[(i, l)]).collect()
        };
        let known = [
            (cx(2.0, 0.0), col(0, cx(0.0, 0.0), 0), 1e-7),
            (cx(0.5, 0.8), col(2, cx(0.0, -1.0), 3), 1e-12),
            (cx(0.5, -0.8), col(2, cx(0.0, 1.0), 3), 1e-12),
            (cx(-1.3, 0.0), col(4, cx(0.0, 0.0), 4), 1e-12),
        ];
        let modes = eigen_modes(&a);
        assert_eq!(modes.len(), 5);
        let mut twos = 0;
        for m in &modes {
            let (value, vector, tol) = known
                .iter()
                .min_by(|x, y| (x.0 - m.value).norm().total_cmp(&(y.0 - m.value).norm()))
                .unwrap();
            // The defective eigenvalue is found only to about sqrt(eps), its vector likewise.
            let tol: f64 = *tol;
            assert!(
                (m.value - value).norm() < tol.sqrt(),
                "{} vs {value}",
                m.value
            );
            assert!(
                1.0 - parallel(&m.vector, vector) < tol,
                "lambda {}: {:?} not along {vector:?}",
                m.value,
                m.vector
            );
            let norm: f64 = m.vector.iter().map(|c| c.norm_sqr()).sum();
            assert!((norm - 1.0).abs() < 1e-12);
            let big = m
                .vector
                .iter()
                .max_by(|x, y| x.norm().total_cmp(&y.norm()))
                .unwrap();
            assert!(big.re > 0.0 && big.im.abs() < 1e-12 * big.re, "{big}");
            twos += (value.re == 2.0) as usize;
        }
        assert_eq!(twos, 2, "the double eigenvalue twice");
    }

    /// Repeated eigenvalues without a Schur coupling: the identity's eigenvectors are the unit
    /// vectors (every divisor above is raised), and a nilpotent shift (one Jordan block of 0,
    /// five raised divisors in a row) gives `e0` for every copy, finite.
    #[test]
    fn repeated_eigenvalues_give_finite_eigenvectors() {
        let modes = eigen_modes(&DMatrix::identity(3, 3));
        for m in &modes {
            assert_eq!(m.value, cx(1.0, 0.0));
            assert!(m
                .vector
                .iter()
                .all(|c| c.re.is_finite() && c.im.is_finite()));
            let ones = m.vector.iter().filter(|c| (c.norm() - 1.0).abs() < 1e-15);
            assert_eq!(ones.count(), 1, "{:?}", m.vector);
        }
        let shift = DMatrix::from_fn(6, 6, |i, j| if j == i + 1 { 1.0 } else { 0.0 });
        for m in eigen_modes(&shift) {
            assert_eq!(m.value, cx(0.0, 0.0));
            assert!(
                (m.vector[0] - 1.0).norm() < 1e-12,
                "{:?} is not e0",
                m.vector
            );
        }
        assert!(eigen_modes(&DMatrix::zeros(0, 0)).is_empty());
        let one = eigen_modes(&DMatrix::from_element(1, 1, -0.5));
        assert_eq!(one[0].value, cx(-0.5, 0.0));
        assert_eq!(one[0].vector, vec![cx(1.0, 0.0)]);
    }

    /// Against the route this version replaced (the null vector of `A - lambda I` from its
    /// complex SVD), on a dense 40 x 40 matrix with real and complex eigenvalues: the same
    /// eigenvalues to the bit (the same Schur form) and the same normalised eigenvectors to
    /// 1e-9, and `A v = lambda v` to 1e-12.
    #[test]
    fn eigenvectors_agree_with_the_svd_null_vectors() {
        let n = 40;
        let a = DMatrix::from_fn(n, n, |i, j| {
            ((i * 13 + j * 29 + i * j) as f64 * 0.711).sin() / (1.0 + (i as f64 - j as f64).abs())
        });
        let modes = eigen_modes(&a);
        let values = a.clone().complex_eigenvalues();
        assert!(modes.iter().any(|m| m.value.im.abs() > 0.1));
        assert!(modes.iter().any(|m| m.value.im == 0.0));
        for (m, v) in modes.iter().zip(values.iter()) {
            assert_eq!(m.value, *v);
            let shifted = DMatrix::from_fn(n, n, |i, j| {
                cx(a[(i, j)], 0.0) - if i == j { m.value } else { cx(0.0, 0.0) }
            });
            let vt = shifted.svd(false, true).v_t.unwrap();
            let svd = normalize(DVector::from_iterator(
                n,
                vt.row(n - 1).iter().map(|c| c.conj()),
            ));
            let diff = m
                .vector
                .iter()
                .zip(&svd)
                .fold(0.0f64, |d, (x, y)| d.max((x - y).norm()));
            assert!(diff < 1e-9, "lambda {}: {diff:e}", m.value);
            let av = times(&a, &m.vector);
            for (x, y) in av.iter().zip(&m.vector) {
                assert!((x - m.value * y).norm() < 1e-12, "lambda {}", m.value);
            }
        }
    }
}
