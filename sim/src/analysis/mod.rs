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

/// Eigenvalues and eigenvectors of a real square matrix. The eigenvalues come from the real
/// Schur form (nalgebra); each eigenvector is the right singular vector of `A - lambda I` with
/// the smallest singular value (a null vector, exact up to the eigenvalue's error).
pub fn eigen_modes(a: &DMatrix<f64>) -> Vec<Eigenmode> {
    let n = a.nrows();
    assert_eq!(n, a.ncols(), "eigen_modes needs a square matrix");
    let values = a.clone().complex_eigenvalues();
    values
        .iter()
        .map(|&lambda| {
            let shifted = DMatrix::from_fn(n, n, |i, j| {
                let d = if i == j {
                    lambda
                } else {
                    Complex::new(0.0, 0.0)
                };
                Complex::new(a[(i, j)], 0.0) - d
            });
            let svd = shifted.svd(false, true);
            let vector = match svd.v_t {
                Some(vt) => {
                    let v: DVector<Complex<f64>> =
                        DVector::from_iterator(n, vt.row(n - 1).iter().map(|c| c.conj()));
                    normalize(v)
                }
                None => vec![Complex::new(f64::NAN, 0.0); n],
            };
            Eigenmode {
                value: lambda,
                vector,
            }
        })
        .collect()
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
