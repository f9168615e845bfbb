//! Quasi-steady blade-element aerodynamics.
//!
//! Each wing is cut into spanwise strips. At a strip the air velocity relative to the wing is
//! the velocity of the strip's point on the pitch axis, which sums body translation, body
//! rotation and wing rotation (still air). Its spanwise part is dropped. Three terms, each
//! switchable:
//! - translational lift and drag, `dF = 1/2 rho |U|^2 c dr (C_L(a) e_L + C_D(a) e_D)`, with
//!   Dickinson, Lehmann and Sane 1999 coefficients or the review's plate form (eqs 3-4);
//! - rotational force, normal to the wing, `dF = C_rot rho omega_s |U| c^2 dr`,
//!   `C_rot = pi (0.75 - x0)` (Sane and Dickinson 2002), with `omega_s` the wing's angular
//!   velocity about its span (body rotation included) and the sign of the chordwise flow;
//! - added mass of a plate strip, `m_a = rho pi/4 c^2 dr` (Sane and Dickinson 2001), as the
//!   rate of change of the impulse it carries along the wing normal `n`:
//!   `dF = -d/dt (m_a v_n n) = -m_a (dv_n/dt n + v_n dn/dt)`, with `v_n` the normal velocity of
//!   the strip's mid-chord. Being a time derivative of a periodic quantity, it averages to zero
//!   over a wingbeat (review §3.1) and acts only on the instantaneous forces. The body's own
//!   linear and angular acceleration is left out of `dv_n/dt`: the wings' added mass is below
//!   0.1 % of the body's mass, and keeping it out leaves the body's mass matrix exact and
//!   cheap.
//!
//! Strips are weighted with exact planform integrals, so that for a wing turning about its
//! hinge with the body held still (speed proportional to span) the sum over strips equals the
//! integral over the span for any number of strips.

mod lanes;

use crate::fly::{PlateCoefficients, WingGeometry};
use glam::DVec3;
use lanes::{P, P3};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Translational coefficient set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CoefficientSet {
    /// Dickinson, Lehmann and Sane 1999 (Science 284:1954), robotic fly wing at Re ~ 100:
    /// `C_L = 0.225 + 1.58 sin(2.13 a - 7.20)`, `C_D = 1.92 - 1.55 cos(2.04 a - 9.82)`, `a`
    /// and the arguments in degrees.
    #[default]
    Dickinson1999,
    /// The review's plate form `C_L = C_L* sin 2a`, `C_D = C_D0 + C_D* (1 - cos 2a)`, with the
    /// fly's [`PlateCoefficients`]: by default Wang, Birch and Dickinson 2004's fit to the
    /// same robotic wing, `C_L* = 1.2`, `C_D0 = 0.4`, `C_D* = 1.0` (their `C_D = 1.4 - cos 2a`);
    /// a preset may give its source's own (flySim: 1.8, 0.4, 1.5).
    Plate,
}

impl CoefficientSet {
    pub fn parse(s: &str) -> Option<CoefficientSet> {
        match s {
            "dickinson1999" => Some(CoefficientSet::Dickinson1999),
            "plate" => Some(CoefficientSet::Plate),
            _ => None,
        }
    }

    /// `(C_L, C_D)` at angle of attack `alpha_rad` in `[0, pi/2]`, the plate form with its
    /// default constants.
    #[inline]
    pub fn coefficients(self, alpha_rad: f64) -> (f64, f64) {
        self.coefficients_for(alpha_rad, &PlateCoefficients::default())
    }

    /// `(C_L, C_D)` at angle of attack `alpha_rad` in `[0, pi/2]`, the plate form with
    /// constants `plate`.
    #[inline]
    pub fn coefficients_for(self, alpha_rad: f64, plate: &PlateCoefficients) -> (f64, f64) {
        match self {
            CoefficientSet::Dickinson1999 => {
                let a = alpha_rad.to_degrees();
                let cl = 0.225 + 1.58 * (2.13 * a - 7.20).to_radians().sin();
                let cd = 1.92 - 1.55 * (2.04 * a - 9.82).to_radians().cos();
                (cl, cd)
            }
            CoefficientSet::Plate => {
                let (s2, c2) = (2.0 * alpha_rad).sin_cos();
                let (l, d0, ds) = plate_terms(plate);
                (l * s2, d0 + ds * (1.0 - c2))
            }
        }
    }
}

/// `(C_L*, C_D0, C_D*)` of the plate form.
#[inline(always)]
fn plate_terms(p: &PlateCoefficients) -> (f64, f64, f64) {
    (p.lift, p.drag_at_zero, p.drag_rise)
}

/// Which aerodynamic terms act, with which coefficients.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct AeroOptions {
    pub coefficients: CoefficientSet,
    pub translational: bool,
    pub rotational: bool,
    pub added_mass: bool,
}

impl Default for AeroOptions {
    fn default() -> Self {
        Self {
            coefficients: CoefficientSet::Dickinson1999,
            translational: true,
            rotational: true,
            added_mass: true,
        }
    }
}

impl AeroOptions {
    /// No aerodynamic force at all (vacuum).
    pub fn vacuum() -> Self {
        Self {
            translational: false,
            rotational: false,
            added_mass: false,
            ..Self::default()
        }
    }

    /// Terms from a comma-separated list of `translational`, `rotational`, `added-mass`.
    pub fn with_terms(mut self, list: &str) -> Result<Self, String> {
        self.translational = false;
        self.rotational = false;
        self.added_mass = false;
        for t in list.split(',').map(str::trim).filter(|t| !t.is_empty()) {
            match t {
                "translational" => self.translational = true,
                "rotational" => self.rotational = true,
                "added-mass" | "added_mass" => self.added_mass = true,
                other => {
                    return Err(format!(
                    "unknown aerodynamic term '{other}' (translational, rotational, added-mass)"
                ))
                }
            }
        }
        Ok(self)
    }

    pub fn any(&self) -> bool {
        self.translational || self.rotational || self.added_mass
    }
}

/// One spanwise strip of a wing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Strip {
    /// Span position where velocities are taken and forces act, m: the centre of the
    /// translational force, `integral c r^3 / integral c r^2` over the strip.
    pub r_m: f64,
    /// Chord there, m.
    pub chord_m: f64,
    /// `integral c r^2 dr / r^2`, m^2: translational weight.
    pub w_c_m2: f64,
    /// `integral c^2 r dr / r`, m^3: rotational and added-mass weight.
    pub w_c2_m3: f64,
}

/// Equal-width strips along the planform, with exact planform weights (the translational
/// ones times the wing's [`WingGeometry::translational_scale`]).
pub fn strips(wing: &WingGeometry, n: usize) -> Vec<Strip> {
    let o = &wing.outline;
    let (r0, l) = (o.root_offset_m, o.length_m);
    (0..n.max(1))
        .map(|j| {
            let (a, b) = (
                r0 + l * j as f64 / n as f64,
                r0 + l * (j + 1) as f64 / n as f64,
            );
            let i = |p, q| o.integral(a, b, p, q);
            let r = i(1, 3) / i(1, 2);
            Strip {
                r_m: r,
                chord_m: wing.chord_at(r),
                w_c_m2: i(1, 2) / (r * r) * wing.translational_scale,
                w_c2_m3: i(2, 1) / r,
            }
        })
        .collect()
}

/// Rotational force coefficient of Sane and Dickinson 2002, `C_rot = pi (0.75 - x0)`.
pub fn c_rot(x0: f64) -> f64 {
    PI * (0.75 - x0)
}

/// The wing's state that the aerodynamics needs, body frame.
#[derive(Debug, Clone, Copy)]
pub struct WingAeroInput {
    /// Span, leading-edge and normal unit vectors.
    pub e_s: DVec3,
    pub e_le: DVec3,
    pub e_n: DVec3,
    pub hinge: DVec3,
    /// Wing angular velocity relative to the body, and its body-frame derivative.
    pub omega_rel: DVec3,
    pub omega_rel_dot: DVec3,
}

/// [`wing_force`] written out plainly in vectors, with library trigonometry: the reference
/// the fast loop is tested against.
#[allow(clippy::too_many_arguments)]
pub fn wing_force_reference(
    opts: &AeroOptions,
    plate: &PlateCoefficients,
    strips: &[Strip],
    x0: f64,
    rho: f64,
    w: &WingAeroInput,
    v_b: DVec3,
    omega: DVec3,
) -> (DVec3, DVec3) {
    let mut force = DVec3::ZERO;
    let mut torque = DVec3::ZERO;
    let big_omega = omega + w.omega_rel;
    let v_hinge = v_b + omega.cross(w.hinge);
    let tip_rate = big_omega.cross(w.e_s);
    let omega_s = big_omega.dot(w.e_s);
    let crot = c_rot(x0);
    for s in strips {
        let p = w.hinge + s.r_m * w.e_s;
        let vel = v_hinge + s.r_m * tip_rate;
        let uc = vel.dot(w.e_le);
        let un = vel.dot(w.e_n);
        let speed2 = uc * uc + un * un;
        let mut f = DVec3::ZERO;
        if speed2 > 0.0 {
            let speed = speed2.sqrt();
            if opts.translational {
                let alpha = un.abs().atan2(uc.abs());
                let (cl, cd) = opts.coefficients.coefficients_for(alpha, plate);
                // Drag against the motion; lift perpendicular to it in the chord-normal plane,
                // on the side the plate deflects the air from.
                let sgn = if uc * un > 0.0 { -1.0 } else { 1.0 };
                let u_perp = uc * w.e_le + un * w.e_n;
                let lift_dir = sgn * (uc * w.e_n - un * w.e_le);
                f += (0.5 * rho * s.w_c_m2 * speed) * (cl * lift_dir - cd * u_perp);
            }
            if opts.rotational {
                let sgn = if uc >= 0.0 { 1.0 } else { -1.0 };
                f += (crot * rho * s.w_c2_m3 * omega_s * speed * sgn) * w.e_n;
            }
        }
        torque += p.cross(f);
        force += f;
        if opts.added_mass {
            // Mid-chord point, behind the pitch axis by (0.5 - x0) c.
            let arm = s.r_m * w.e_s - (0.5 - x0) * s.chord_m * w.e_le;
            let q = w.hinge + arm;
            let q1 = w.omega_rel.cross(arm);
            let q2 = w.omega_rel_dot.cross(arm) + w.omega_rel.cross(q1);
            let acc = omega.cross(omega.cross(q)) + 2.0 * omega.cross(q1) + q2;
            // d(v.n)/dt = a.n + v.(W x n), W the wing's angular velocity.
            let vel = v_b + omega.cross(q) + q1;
            let n_dot = big_omega.cross(w.e_n);
            let dvn = acc.dot(w.e_n) + vel.dot(n_dot);
            let fa = (-rho * PI / 4.0 * s.w_c2_m3) * (dvn * w.e_n + vel.dot(w.e_n) * n_dot);
            torque += q.cross(fa);
            force += fa;
        }
    }
    (force, torque)
}

// Polynomial fits that keep library calls out of the element loop (generated by Chebyshev
// fits in 40-digit arithmetic; errors measured in double-precision Horner evaluation).
/// `atan(u) / u` as a polynomial in `z = u^2` for `|u| <= tan(pi/8)`: Chebyshev fit in
/// 40-digit arithmetic, error below 4e-16 in double precision.
#[inline(always)]
fn atan_poly(x: f64) -> f64 {
    let x2 = x * x;
    let e = ((((0.05024762118940128) * x2 + 0.07673535428183285) * x2 + 0.11111048853751296) * x2
        + 0.19999999978392663)
        * x2
        + 0.999999999999999;
    let o = ((((-0.025316479573776477) * x2 + -0.0650598296717084) * x2 + -0.09089529956562307)
        * x2
        + -0.14285712661684793)
        * x2
        + -0.3333333333322143;
    e + x * o
}
/// Dickinson, Lehmann and Sane 1999 `C_L` as a polynomial in `y = alpha - pi/4` on
/// `[0, pi/2]`: Chebyshev fit, error below 2e-15 in double precision.
#[inline(always)]
fn dls_cl_poly(x: f64) -> f64 {
    let x2 = x * x;
    let e = ((((((((1.3034445476324897e-08) * x2 + -7.163187713136341e-07) * x2
        + 2.875742625142184e-05)
        * x2
        + -0.0008366994261787337)
        * x2
        + 0.016597887887679463)
        * x2
        + -0.20487154726132947)
        * x2
        + 1.3547017606505853)
        * x2
        + -3.5831561479882756)
        * x2
        + 1.804561439744441;
    let o = (((((((-2.296174381568923e-09) * x2 + 1.1093059009040834e-07) * x2
        + -3.818042876698475e-06)
        * x2
        + 9.257236095308211e-05)
        * x2
        + -0.001469111385846924)
        * x2
        + 0.01360018478761415)
        * x2
        + -0.0599536458285692)
        * x2
        + 0.0792880325710314;
    e + x * o
}
/// Dickinson, Lehmann and Sane 1999 `C_D` as a polynomial in `y = alpha - pi/4`: Chebyshev
/// fit, error below 2e-15 in double precision.
#[inline(always)]
fn dls_cd_poly(x: f64) -> f64 {
    let x2 = x * x;
    let e = ((((((((-8.972810996326029e-10) * x2 + 5.359136203081844e-08) * x2
        + -2.3452311439445578e-06)
        * x2
        + 7.438800526307721e-05)
        * x2
        + -0.0016087372776535539)
        * x2
        + 0.021647752695001965)
        * x2
        + -0.15605358055881854)
        * x2
        + 0.4499814895006451)
        * x2
        + 1.703745920078506;
    let o = (((((((-4.972486811640229e-08) * x2 + 2.6098248747529727e-06) * x2
        + -9.791150523746332e-05)
        * x2
        + 0.0025880433511073163)
        * x2
        + -0.04477584348299736)
        * x2
        + 0.45189000130039425)
        * x2
        + -2.1717128090527544)
        * x2
        + 3.1310738308147004;
    e + x * o
}
const TAN_PI_8: f64 = 0.41421356237309503;

/// `atan2(a, b)` for `a, b >= 0`, not both zero, in `[0, pi/2]`; error below 1e-15.
#[inline(always)]
pub fn atan_first_quadrant(a: f64, b: f64) -> f64 {
    let swap = a > b;
    let (lo, hi) = if swap { (b, a) } else { (a, b) };
    // atan(t) = pi/4 + atan((t - 1) / (t + 1)) brings t in (tan(pi/8), 1] to |u| <= tan(pi/8).
    let big = lo > TAN_PI_8 * hi;
    let (num, den, off) = if big {
        (lo - hi, lo + hi, PI / 4.0)
    } else {
        (lo, hi, 0.0)
    };
    // Both zero (no flow): angle zero rather than 0/0.
    let den = if hi > 0.0 { den } else { 1.0 };
    let u = num / den;
    let at = off + u * atan_poly(u * u);
    if swap {
        PI / 2.0 - at
    } else {
        at
    }
}

impl CoefficientSet {
    /// `(C_L, C_D)` from the chordwise and normal flow components' magnitudes and the speed,
    /// without library calls (the polynomial fits above; the plate form exactly, with the
    /// constants `plate` = `(C_L*, C_D0, C_D*)`).
    #[inline(always)]
    pub fn coefficients_fast(
        self,
        uc_abs: f64,
        un_abs: f64,
        speed: f64,
        plate: (f64, f64, f64),
    ) -> (f64, f64) {
        match self {
            CoefficientSet::Dickinson1999 => {
                let y = atan_first_quadrant(un_abs, uc_abs) - PI / 4.0;
                (dls_cl_poly(y), dls_cd_poly(y))
            }
            CoefficientSet::Plate => {
                let inv = if speed > 0.0 {
                    1.0 / (speed * speed)
                } else {
                    0.0
                };
                let s2 = 2.0 * uc_abs * un_abs * inv;
                let c2 = (uc_abs * uc_abs - un_abs * un_abs) * inv;
                let (l, d0, ds) = plate;
                (l * s2, d0 + ds * (1.0 - c2))
            }
        }
    }
}

/// Strips as structure of arrays, for the vectorized element loop.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StripArrays {
    pub r_m: Vec<f64>,
    pub chord_m: Vec<f64>,
    pub w_c_m2: Vec<f64>,
    pub w_c2_m3: Vec<f64>,
    /// Added-mass moments with `w = w_c2`, `e = (0.5 - x0) c`: sums of `w`, `w r`, `w e`,
    /// `w r^2`, `w r e`, `w e^2` (`x0` set by [`StripArrays::with_pitch_axis`]).
    pub added_mass_moments: [f64; 6],
}

impl StripArrays {
    /// The strips of a wing whose pitch axis is `x0` chords behind the leading edge.
    pub fn with_pitch_axis(strips: &[Strip], x0: f64) -> Self {
        let mut m = [0.0; 6];
        for s in strips {
            let (w, r, e) = (s.w_c2_m3, s.r_m, (0.5 - x0) * s.chord_m);
            for (mi, v) in m
                .iter_mut()
                .zip([w, w * r, w * e, w * r * r, w * r * e, w * e * e])
            {
                *mi += v;
            }
        }
        Self {
            r_m: strips.iter().map(|s| s.r_m).collect(),
            chord_m: strips.iter().map(|s| s.chord_m).collect(),
            w_c_m2: strips.iter().map(|s| s.w_c_m2).collect(),
            w_c2_m3: strips.iter().map(|s| s.w_c2_m3).collect(),
            added_mass_moments: m,
        }
    }
}

/// Elements per pass of the element loop (twice as many lanes: both wings).
const CHUNK: usize = 16;

/// Both wings' state for the aerodynamics, one lane per wing.
#[derive(Debug, Clone, Copy)]
struct WingLanes {
    e_s: P3,
    e_le: P3,
    e_n: P3,
    hinge: P3,
    omega_rel: P3,
    omega_rel_dot: P3,
}

impl WingLanes {
    #[inline(always)]
    fn new(w: [&WingAeroInput; 2]) -> Self {
        let p = |f: fn(&WingAeroInput) -> DVec3| P3::pair(f(w[0]), f(w[1]));
        WingLanes {
            e_s: p(|w| w.e_s),
            e_le: p(|w| w.e_le),
            e_n: p(|w| w.e_n),
            hinge: p(|w| w.hinge),
            omega_rel: p(|w| w.omega_rel),
            omega_rel_dot: p(|w| w.omega_rel_dot),
        }
    }
}

/// The per-element part of [`wing_pair_force`] at one instant: per wing, the flow's chordwise
/// and normal components `u = a + r b` and the rotational force's factor; for both, the
/// translational factor and the plate form's `C_L*`, `C_D0`, `C_D*`.
#[derive(Debug, Clone, Copy)]
struct Kernels {
    ac: P,
    bc: P,
    an: P,
    bn: P,
    k_rot: P,
    k_tr: f64,
    plate: (f64, f64, f64),
}

impl Kernels {
    #[inline(always)]
    fn new(
        w: &WingLanes,
        plate: &PlateCoefficients,
        x0: f64,
        rho: f64,
        v_b: DVec3,
        omega: DVec3,
    ) -> Self {
        let o = P3::splat(omega);
        let big_omega = o + w.omega_rel;
        let v_hinge = P3::splat(v_b) + o.cross(w.hinge);
        let tip_rate = big_omega.cross(w.e_s);
        Kernels {
            ac: v_hinge.dot(w.e_le),
            bc: tip_rate.dot(w.e_le),
            an: v_hinge.dot(w.e_n),
            bn: tip_rate.dot(w.e_n),
            k_rot: P::splat(c_rot(x0) * rho) * big_omega.dot(w.e_s),
            k_tr: 0.5 * rho,
            plate: plate_terms(plate),
        }
    }
}

/// The first half of an element's force (see [`element_force`]): the flow speed and, for the
/// Dickinson set, the angle of attack less `pi/4` (zero for the plate form, which needs none).
#[inline(always)]
fn element_angle<const DLS: bool>(uc: f64, un: f64) -> (f64, f64) {
    // No flow gives zero force through `speed`.
    let speed = (uc * uc + un * un).sqrt();
    let y = if DLS {
        atan_first_quadrant(un.abs(), uc.abs()) - PI / 4.0
    } else {
        0.0
    };
    (speed, y)
}

/// Chordwise and normal force of one element, from its flow components `uc`, `un`, its speed
/// and angle from [`element_angle`], its translational factor `kt` (`rho / 2` times the
/// weight) and its rotational one `kr`. Together the two halves are the operations of
/// [`CoefficientSet::coefficients_fast`] and the force in their order. Specialised at compile
/// time on the coefficient set and the terms, so that the loop body has no branches and
/// vectorizes.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn element_force<const DLS: bool, const TR: bool, const ROT: bool>(
    uc: f64,
    un: f64,
    speed: f64,
    y: f64,
    kt: f64,
    kr: f64,
    plate: (f64, f64, f64),
) -> (f64, f64) {
    let (mut c, mut nn) = (0.0, 0.0);
    if TR {
        let (cl, cd) = if DLS {
            (dls_cl_poly(y), dls_cd_poly(y))
        } else {
            CoefficientSet::Plate.coefficients_fast(uc.abs(), un.abs(), speed, plate)
        };
        let cls = if uc * un > 0.0 { -cl } else { cl };
        let k = kt * speed;
        c = k * (-cls * un - cd * uc);
        nn = k * (cls * uc - cd * un);
    }
    if ROT {
        let kr = kr * speed;
        nn += if uc >= 0.0 { kr } else { -kr };
    }
    (c, nn)
}

/// Sums of element forces of one wing: chordwise, normal, and their first span moments.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    fc: f64,
    fn_: f64,
    rfc: f64,
    rfn: f64,
}

/// Element forces of both wings in one branch-free loop whose lanes alternate between the
/// wings (lane `2 j + w` is element `j` of wing `w`: no lane idles whatever the strip count),
/// then each wing's sums in element order.
#[inline(always)]
fn element_sums<const DLS: bool, const TR: bool, const ROT: bool>(
    k: &Kernels,
    strips: &StripArrays,
) -> [Sums; 2] {
    let mut sums = [Sums::default(); 2];
    let n = strips.r_m.len();
    let mut start = 0;
    while start < n {
        let end = (start + CHUNK).min(n);
        let lanes = 2 * (end - start);
        let r = &strips.r_m[start..end];
        let mut uc = [0.0; 2 * CHUNK];
        let mut un = [0.0; 2 * CHUNK];
        let mut kt = [0.0; 2 * CHUNK];
        let mut kr = [0.0; 2 * CHUNK];
        for ((((((uc, un), kt), kr), &r), &wc), &wc2) in uc
            .chunks_exact_mut(2)
            .zip(un.chunks_exact_mut(2))
            .zip(kt.chunks_exact_mut(2))
            .zip(kr.chunks_exact_mut(2))
            .zip(r)
            .zip(&strips.w_c_m2[start..end])
            .zip(&strips.w_c2_m3[start..end])
        {
            for w in 0..2 {
                uc[w] = k.ac.0[w] + r * k.bc.0[w];
                un[w] = k.an.0[w] + r * k.bn.0[w];
                kt[w] = k.k_tr * wc;
                kr[w] = k.k_rot.0[w] * wc2;
            }
        }
        // Two passes over the lanes, each short: the processor overlaps many lanes' long
        // dependency chains (square root, division, polynomials) instead of waiting on one.
        let mut speed = [0.0; 2 * CHUNK];
        let mut y = [0.0; 2 * CHUNK];
        for (((os, oy), &uc), &un) in speed[..lanes]
            .iter_mut()
            .zip(&mut y[..lanes])
            .zip(&uc[..lanes])
            .zip(&un[..lanes])
        {
            (*os, *oy) = element_angle::<DLS>(uc, un);
        }
        let mut fc = [0.0; 2 * CHUNK];
        let mut fnn = [0.0; 2 * CHUNK];
        for (((((((oc, on), &uc), &un), &speed), &y), &kt), &kr) in fc[..lanes]
            .iter_mut()
            .zip(&mut fnn[..lanes])
            .zip(&uc[..lanes])
            .zip(&un[..lanes])
            .zip(&speed[..lanes])
            .zip(&y[..lanes])
            .zip(&kt[..lanes])
            .zip(&kr[..lanes])
        {
            (*oc, *on) = element_force::<DLS, TR, ROT>(uc, un, speed, y, kt, kr, k.plate);
        }
        for ((c, nn), &r) in fc.chunks_exact(2).zip(fnn.chunks_exact(2)).zip(r) {
            for (w, s) in sums.iter_mut().enumerate() {
                s.fc += c[w];
                s.fn_ += nn[w];
                s.rfc += r * c[w];
                s.rfn += r * nn[w];
            }
        }
        start = end;
    }
    sums
}

/// Force and torque of both wings from their element sums, plus their added mass.
#[inline(always)]
fn finish(
    opts: &AeroOptions,
    strips: &StripArrays,
    rho: f64,
    w: &WingLanes,
    v_b: DVec3,
    omega: DVec3,
    s: [Sums; 2],
) -> [(DVec3, DVec3); 2] {
    let of = |f: fn(&Sums) -> f64| P([f(&s[0]), f(&s[1])]);
    let (fc, fn_, rfc, rfn) = (of(|s| s.fc), of(|s| s.fn_), of(|s| s.rfc), of(|s| s.rfn));
    let mut force = w.e_le.scale(fc) + w.e_n.scale(fn_);
    let mut torque = w.hinge.cross(force) + w.e_n.scale(rfc) - w.e_le.scale(rfn);
    if opts.added_mass {
        // Rate of change of the normal velocity of a wing-fixed point h + arm (body
        // acceleration left out): d(v.n)/dt = a.n + v.(W x n) = A0 + L(arm), L linear;
        // arm = r e_s - e c e_le at the mid-chord.
        // In wing components (span s, leading edge l, normal n; e_s x e_le = n) with the
        // vector identities worked out: body rotation o, relative rotation r and its rate d,
        // wing rotation g = o + r. For v in the wing plane, (w x (w x v)).n = (w.v)(w.n).
        let (o, wr, wd) = (P3::splat(omega), w.omega_rel, w.omega_rel_dot);
        let (os, ol, on) = (o.dot(w.e_s), o.dot(w.e_le), o.dot(w.e_n));
        let (rs, rl, rn) = (wr.dot(w.e_s), wr.dot(w.e_le), wr.dot(w.e_n));
        let (ds, dl) = (wd.dot(w.e_s), wd.dot(w.e_le));
        let (gs, gl, gn) = (os + rs, ol + rl, on + rn);
        let v_hinge = P3::splat(v_b) + o.cross(w.hinge);
        // dn/dt = g x n.
        let n_dot = w.e_s.scale(gl) - w.e_le.scale(gs);
        let a0 = o.dot(w.hinge) * on - o.dot(o) * w.hinge.dot(w.e_n) + v_hinge.dot(n_dot);
        let two = P::splat(2.0);
        let a1 = os * on + two * rn * os - dl + rs * rn - gs * gn;
        let a2 = ol * on + two * rn * ol + ds + rl * rn - gl * gn;
        // Normal velocity v_n = B0 + arm.(n x g), also linear in arm.
        let (b0, b1, b2) = (v_hinge.dot(w.e_n), -gl, gs);
        // F = -d/dt(m_a v_n n) = -m_a (dv_n/dt n + v_n dn/dt), summed over the strips with
        // their added-mass moments (weights w, w r, w e, ...).
        let mm = &strips.added_mass_moments;
        let m = [0, 1, 2, 3, 4, 5].map(|i| P::splat(mm[i]));
        let k = P::splat(-rho * PI / 4.0);
        let sums = |c0: P, c1: P, c2: P| {
            (
                k * (c0 * m[0] + c1 * m[1] - c2 * m[2]),
                k * (c0 * m[1] + c1 * m[3] - c2 * m[4]),
                k * (c0 * m[2] + c1 * m[4] - c2 * m[5]),
            )
        };
        let (sf, sfr, sfc) = sums(a0, a1, a2);
        force = force + w.e_n.scale(sf);
        torque = torque + (w.hinge.cross(w.e_n).scale(sf) - w.e_le.scale(sfr) - w.e_s.scale(sfc));
        let (sv, svr, svc) = sums(b0, b1, b2);
        force = force + n_dot.scale(sv);
        torque = torque + (w.hinge.cross(n_dot).scale(sv) + w.e_n.scale(svc * gl - svr * gs));
    }
    [
        (force.lane(0), torque.lane(0)),
        (force.lane(1), torque.lane(1)),
    ]
}

/// Force and torque (about the body's centre of mass) on each of two wings, body frame, from
/// body velocity `v_b` and angular velocity `omega` (body frame).
///
/// The flow's chordwise and normal components are linear in span (`u = a + r b`), and every
/// force lies in the chord-normal plane, so the element loop works on scalars only and the
/// torque follows from four sums (see [`wing_force_reference`] for the same in vectors). The
/// element forces are computed branch-free into small arrays and summed afterwards in element
/// order: the loop vectorizes, and the sums keep a fixed order (reproducible bits). The
/// per-wing work around the loop runs with one lane per wing ([`lanes`]), each lane the
/// operations of one wing alone.
/// `plate` gives the plate form's constants (used when `opts` picks the plate set).
///
/// Compiled for AVX2 when the processor has it (4 lanes instead of SSE2's 2, three-operand
/// instructions). The arithmetic is the same IEEE operations in the same order either way
/// (Rust never fuses a multiply and an add on its own), so both paths give the same bits.
#[allow(clippy::too_many_arguments)]
pub fn wing_pair_force(
    opts: &AeroOptions,
    plate: &PlateCoefficients,
    strips: &StripArrays,
    x0: f64,
    rho: f64,
    wings: [&WingAeroInput; 2],
    v_b: DVec3,
    omega: DVec3,
) -> [(DVec3, DVec3); 2] {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the processor supports AVX2, checked just above.
            return unsafe {
                wing_pair_force_avx2(opts, plate, strips, x0, rho, wings, v_b, omega)
            };
        }
    }
    wing_pair_force_in(opts, plate, strips, x0, rho, wings, v_b, omega)
}

/// [`wing_pair_force`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn wing_pair_force_avx2(
    opts: &AeroOptions,
    plate: &PlateCoefficients,
    strips: &StripArrays,
    x0: f64,
    rho: f64,
    wings: [&WingAeroInput; 2],
    v_b: DVec3,
    omega: DVec3,
) -> [(DVec3, DVec3); 2] {
    wing_pair_force_in(opts, plate, strips, x0, rho, wings, v_b, omega)
}

/// [`wing_pair_force`] inlined into its caller, compiled for the caller's instruction set
/// (see [`crate::model::Dynamics::aero_in`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn wing_pair_force_in(
    opts: &AeroOptions,
    plate: &PlateCoefficients,
    strips: &StripArrays,
    x0: f64,
    rho: f64,
    wings: [&WingAeroInput; 2],
    v_b: DVec3,
    omega: DVec3,
) -> [(DVec3, DVec3); 2] {
    let w = WingLanes::new(wings);
    let k = Kernels::new(&w, plate, x0, rho, v_b, omega);
    let sums = match (opts.coefficients, opts.translational, opts.rotational) {
        (_, false, false) => [Sums::default(); 2],
        (CoefficientSet::Dickinson1999, true, true) => element_sums::<true, true, true>(&k, strips),
        (CoefficientSet::Dickinson1999, true, false) => {
            element_sums::<true, true, false>(&k, strips)
        }
        (CoefficientSet::Plate, true, true) => element_sums::<false, true, true>(&k, strips),
        (CoefficientSet::Plate, true, false) => element_sums::<false, true, false>(&k, strips),
        (_, false, true) => element_sums::<false, false, true>(&k, strips),
    };
    finish(opts, strips, rho, &w, v_b, omega, sums)
}

/// [`wing_pair_force`] for one wing.
#[allow(clippy::too_many_arguments)]
pub fn wing_force(
    opts: &AeroOptions,
    plate: &PlateCoefficients,
    strips: &StripArrays,
    x0: f64,
    rho: f64,
    w: &WingAeroInput,
    v_b: DVec3,
    omega: DVec3,
) -> (DVec3, DVec3) {
    wing_pair_force(opts, plate, strips, x0, rho, [w, w], v_b, omega)[0]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Dickinson, Lehmann and Sane 1999, their fit evaluated by hand (calculator values).
    #[test]
    fn dickinson_1999_curves_at_hand_values() {
        let hand = [
            (0.0, 0.026973490968, 0.392709942604),
            (10.0, 0.609911718622, 0.396350774381),
            (45.0, 1.804561439744, 1.703745920079),
            (60.0, 1.584972402666, 2.515158209046),
            (90.0, 0.101034628750, 3.460875467004),
        ];
        for (a, cl, cd) in hand {
            let (l, d) = CoefficientSet::Dickinson1999.coefficients(f64::to_radians(a));
            assert!((l - cl).abs() < 1e-9, "C_L({a}) = {l}, hand {cl}");
            assert!((d - cd).abs() < 1e-9, "C_D({a}) = {d}, hand {cd}");
        }
        // Peak lift near 45 deg, as the robotic wing showed.
        let (l40, _) = CoefficientSet::Dickinson1999.coefficients(40f64.to_radians());
        let (l70, _) = CoefficientSet::Dickinson1999.coefficients(70f64.to_radians());
        assert!(l40 > 1.7 && l70 < 1.5);
    }

    #[test]
    fn fast_coefficients_match_the_formulas() {
        for set in [CoefficientSet::Dickinson1999, CoefficientSet::Plate] {
            for k in 0..=2000 {
                let a = PI / 2.0 * k as f64 / 2000.0;
                let (s, c) = a.sin_cos();
                let (l0, d0) = set.coefficients(a);
                let (l1, d1) = set.coefficients_fast(
                    c.abs() * 3.0,
                    s.abs() * 3.0,
                    3.0,
                    plate_terms(&PlateCoefficients::default()),
                );
                assert!(
                    (l0 - l1).abs() < 1e-13 && (d0 - d1).abs() < 1e-13,
                    "{set:?} at {a}: {l0} {l1} {d0} {d1}"
                );
            }
        }
        for &(a, b) in &[(0.0, 1.0), (1.0, 0.0), (1.0, 1.0), (0.3, 0.7), (5.0, 0.01)] {
            assert!((atan_first_quadrant(a, b) - f64::atan2(a, b)).abs() < 1e-15);
        }
    }

    /// The scalar element loop equals the plain vector version.
    #[test]
    fn fast_wing_force_matches_the_reference() {
        let fly = crate::FlySpec::default().load().unwrap();
        let st = strips(&fly.wing, 7);
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for set in [CoefficientSet::Dickinson1999, CoefficientSet::Plate] {
            for _ in 0..200 {
                let mut v = || DVec3::new(rnd(), rnd(), rnd());
                let rot = glam::DMat3::from_quat(
                    glam::DQuat::from_xyzw(v().x, v().y, v().z, 0.7).normalize(),
                );
                let w = WingAeroInput {
                    e_s: rot.x_axis,
                    e_le: rot.y_axis,
                    e_n: rot.z_axis,
                    hinge: v() * 1e-3,
                    omega_rel: v() * 2000.0,
                    omega_rel_dot: v() * 3e6,
                };
                let opts = AeroOptions {
                    coefficients: set,
                    ..Default::default()
                };
                let (vb, om) = (v() * 0.5, v() * 50.0);
                let plate = PlateCoefficients {
                    lift: 1.8,
                    drag_at_zero: 0.4,
                    drag_rise: 1.5,
                };
                let (f0, t0) = wing_force_reference(&opts, &plate, &st, 0.25, 1.2, &w, vb, om);
                let (f1, t1) = wing_force(
                    &opts,
                    &plate,
                    &StripArrays::with_pitch_axis(&st, 0.25),
                    0.25,
                    1.2,
                    &w,
                    vb,
                    om,
                );
                assert!(
                    (f0 - f1).length() < 1e-11 * f0.length().max(1e-12),
                    "{f0} {f1}"
                );
                assert!(
                    (t0 - t1).length() < 1e-11 * t0.length().max(1e-15),
                    "{t0} {t1}"
                );
            }
        }
    }

    /// The AVX2 and the SSE2 builds of the whole pair force (set-up, element loop, finish)
    /// give the same bits: every coefficient set and combination of terms, strip counts
    /// below, at and above a chunk, odd and even, random wings and flows.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_and_baseline_loops_agree_bit_for_bit() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        let fly = crate::FlySpec::default().load().unwrap();
        let mut seed = 4242u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let bits = |r: [(DVec3, DVec3); 2]| {
            r.map(|(f, t)| [f.to_array(), t.to_array()].map(|v| v.map(f64::to_bits)))
        };
        let mut nonzero = 0;
        for n in [1, 7, 10, 16, 17, 33] {
            let st = StripArrays::with_pitch_axis(&strips(&fly.wing, n), fly.wing.x0);
            for set in [CoefficientSet::Dickinson1999, CoefficientSet::Plate] {
                for terms in 0..8 {
                    let opts = AeroOptions {
                        coefficients: set,
                        translational: terms & 1 != 0,
                        rotational: terms & 2 != 0,
                        added_mass: terms & 4 != 0,
                    };
                    let mut v = || DVec3::new(rnd(), rnd(), rnd());
                    let mut wing = || {
                        let rot = glam::DMat3::from_quat(
                            glam::DQuat::from_xyzw(v().x, v().y, v().z, 0.7).normalize(),
                        );
                        WingAeroInput {
                            e_s: rot.x_axis,
                            e_le: rot.y_axis,
                            e_n: rot.z_axis,
                            hinge: v() * 1e-3,
                            omega_rel: v() * 2000.0,
                            omega_rel_dot: v() * 3e6,
                        }
                    };
                    let w = [wing(), wing()];
                    let (vb, om) = (v() * 0.5, v() * 50.0);
                    let args = (&opts, &fly.plate, &st, fly.wing.x0, 1.2);
                    let a = wing_pair_force_in(
                        args.0,
                        args.1,
                        args.2,
                        args.3,
                        args.4,
                        [&w[0], &w[1]],
                        vb,
                        om,
                    );
                    // SAFETY: AVX2 checked above.
                    let b = unsafe {
                        wing_pair_force_avx2(
                            args.0,
                            args.1,
                            args.2,
                            args.3,
                            args.4,
                            [&w[0], &w[1]],
                            vb,
                            om,
                        )
                    };
                    assert_eq!(bits(a), bits(b), "{n} strips, {opts:?}");
                    nonzero += (a[0].0 != DVec3::ZERO) as usize;
                }
            }
        }
        // Every case but the vacuum ones has a force.
        assert_eq!(nonzero, 6 * 2 * 7);
    }

    /// The loop of the previous version, one wing at a time with its elements in 4-lane
    /// padded arrays, scalar per-wing set-up and finish: the fast path must keep its bits.
    mod previous {
        use super::super::*;

        pub struct Kernel {
            ac: f64,
            bc: f64,
            an: f64,
            bn: f64,
            k_tr: f64,
            k_rot: f64,
            plate: (f64, f64, f64),
        }

        impl Kernel {
            pub fn new(
                w: &WingAeroInput,
                plate: &PlateCoefficients,
                x0: f64,
                rho: f64,
                v_b: DVec3,
                omega: DVec3,
            ) -> Self {
                let big_omega = omega + w.omega_rel;
                let v_hinge = v_b + omega.cross(w.hinge);
                let tip_rate = big_omega.cross(w.e_s);
                Kernel {
                    ac: v_hinge.dot(w.e_le),
                    bc: tip_rate.dot(w.e_le),
                    an: v_hinge.dot(w.e_n),
                    bn: tip_rate.dot(w.e_n),
                    k_tr: 0.5 * rho,
                    k_rot: c_rot(x0) * rho * big_omega.dot(w.e_s),
                    plate: plate_terms(plate),
                }
            }

            fn element(&self, set: CoefficientSet, r: f64, wc: f64, wc2: f64) -> (f64, f64) {
                let uc = self.ac + r * self.bc;
                let un = self.an + r * self.bn;
                let speed = (uc * uc + un * un).sqrt();
                let (cl, cd) = set.coefficients_fast(uc.abs(), un.abs(), speed, self.plate);
                let cls = if uc * un > 0.0 { -cl } else { cl };
                let k = self.k_tr * wc * speed;
                let c = k * (-cls * un - cd * uc);
                let mut nn = k * (cls * uc - cd * un);
                let kr = self.k_rot * wc2 * speed;
                nn += if uc >= 0.0 { kr } else { -kr };
                (c, nn)
            }

            /// Translational and rotational terms on, strips padded to a multiple of 4 with
            /// weightless copies of the last.
            pub fn sums(&self, set: CoefficientSet, st: &[Strip]) -> Sums {
                let mut s = Sums::default();
                let n = st.len().div_ceil(4) * 4;
                for j in 0..n {
                    let p = st[j.min(st.len() - 1)];
                    let (wc, wc2) = if j < st.len() {
                        (p.w_c_m2, p.w_c2_m3)
                    } else {
                        (0.0, 0.0)
                    };
                    let (c, nn) = self.element(set, p.r_m, wc, wc2);
                    s.fc += c;
                    s.fn_ += nn;
                    s.rfc += p.r_m * c;
                    s.rfn += p.r_m * nn;
                }
                s
            }
        }

        pub fn finish(
            m: &[f64; 6],
            rho: f64,
            w: &WingAeroInput,
            v_b: DVec3,
            omega: DVec3,
            s: Sums,
        ) -> (DVec3, DVec3) {
            let mut force = s.fc * w.e_le + s.fn_ * w.e_n;
            let mut torque = w.hinge.cross(force) + s.rfc * w.e_n - s.rfn * w.e_le;
            let (o, wr, wd) = (omega, w.omega_rel, w.omega_rel_dot);
            let (os, ol, on) = (o.dot(w.e_s), o.dot(w.e_le), o.dot(w.e_n));
            let (rs, rl, rn) = (wr.dot(w.e_s), wr.dot(w.e_le), wr.dot(w.e_n));
            let (ds, dl) = (wd.dot(w.e_s), wd.dot(w.e_le));
            let (gs, gl, gn) = (os + rs, ol + rl, on + rn);
            let v_hinge = v_b + o.cross(w.hinge);
            let n_dot = gl * w.e_s - gs * w.e_le;
            let a0 = o.dot(w.hinge) * on - o.dot(o) * w.hinge.dot(w.e_n) + v_hinge.dot(n_dot);
            let a1 = os * on + 2.0 * rn * os - dl + rs * rn - gs * gn;
            let a2 = ol * on + 2.0 * rn * ol + ds + rl * rn - gl * gn;
            let (b0, b1, b2) = (v_hinge.dot(w.e_n), -gl, gs);
            let k = -rho * PI / 4.0;
            let sums = |c0: f64, c1: f64, c2: f64| {
                (
                    k * (c0 * m[0] + c1 * m[1] - c2 * m[2]),
                    k * (c0 * m[1] + c1 * m[3] - c2 * m[4]),
                    k * (c0 * m[2] + c1 * m[4] - c2 * m[5]),
                )
            };
            let (sf, sfr, sfc) = sums(a0, a1, a2);
            force += sf * w.e_n;
            torque += sf * w.hinge.cross(w.e_n) - sfr * w.e_le - sfc * w.e_s;
            let (sv, svr, svc) = sums(b0, b1, b2);
            force += sv * n_dot;
            torque += sv * w.hinge.cross(n_dot) + (svc * gl - svr * gs) * w.e_n;
            (force, torque)
        }
    }

    /// Both wings as lanes give, wing by wing, the bits of the previous one-wing-at-a-time
    /// loop (random wings, flows and strip counts; both coefficient sets, all terms).
    #[test]
    fn wing_pair_force_keeps_the_bits_of_one_wing_at_a_time() {
        let fly = crate::FlySpec::default().load().unwrap();
        let mut seed = 777u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let bits = |v: DVec3| v.to_array().map(f64::to_bits);
        for set in [CoefficientSet::Dickinson1999, CoefficientSet::Plate] {
            for case in 0..300 {
                let n = [10, 7, 1, 17, 33][case % 5];
                let st = strips(&fly.wing, n);
                let sa = StripArrays::with_pitch_axis(&st, fly.wing.x0);
                let mut v = || DVec3::new(rnd(), rnd(), rnd());
                let mut wing = || {
                    let rot = glam::DMat3::from_quat(
                        glam::DQuat::from_xyzw(v().x, v().y, v().z, 0.7).normalize(),
                    );
                    WingAeroInput {
                        e_s: rot.x_axis,
                        e_le: rot.y_axis,
                        e_n: rot.z_axis,
                        hinge: v() * 1e-3,
                        omega_rel: v() * 2000.0,
                        omega_rel_dot: v() * 3e6,
                    }
                };
                let w = [wing(), wing()];
                let (vb, om) = (v() * 0.5, v() * 50.0);
                let opts = AeroOptions {
                    coefficients: set,
                    ..Default::default()
                };
                let (x0, rho) = (fly.wing.x0, 1.2);
                let got = wing_pair_force(&opts, &fly.plate, &sa, x0, rho, [&w[0], &w[1]], vb, om);
                for (wi, g) in w.iter().zip(got) {
                    let k = previous::Kernel::new(wi, &fly.plate, x0, rho, vb, om);
                    let m = &sa.added_mass_moments;
                    let want = previous::finish(m, rho, wi, vb, om, k.sums(set, &st));
                    assert_eq!((bits(g.0), bits(g.1)), (bits(want.0), bits(want.1)));
                }
            }
        }
    }

    #[test]
    fn plate_form_limits() {
        let (l, d) = CoefficientSet::Plate.coefficients(0.0);
        assert_eq!((l, d), (0.0, 0.4));
        let (l, d) = CoefficientSet::Plate.coefficients(PI / 4.0);
        assert!((l - 1.2).abs() < 1e-12 && (d - 1.4).abs() < 1e-12);
        let (l, d) = CoefficientSet::Plate.coefficients(PI / 2.0);
        assert!(l.abs() < 1e-12 && (d - 2.4).abs() < 1e-12);
    }

    #[test]
    fn rotational_coefficient() {
        assert!((c_rot(0.25) - PI / 2.0).abs() < 1e-15);
    }

    #[test]
    fn terms_parse() {
        let o = AeroOptions::default()
            .with_terms("translational,added-mass")
            .unwrap();
        assert!(o.translational && !o.rotational && o.added_mass);
        assert!(AeroOptions::default().with_terms("magic").is_err());
    }

    /// A plate translating at 45 deg with the leading edge up: lift up, drag back.
    #[test]
    fn lift_and_drag_directions() {
        let s = [Strip {
            r_m: 1e-3,
            chord_m: 1e-3,
            w_c_m2: 1e-3,
            w_c2_m3: 1e-6,
        }];
        let a = 45f64.to_radians();
        // Wing moving along +x, chord tilted leading edge up by 45 deg.
        let e_s = DVec3::Y;
        let e_le = DVec3::new(a.cos(), 0.0, a.sin());
        let e_n = e_s.cross(e_le);
        let w = WingAeroInput {
            e_s,
            e_le,
            e_n,
            hinge: DVec3::ZERO,
            omega_rel: DVec3::ZERO,
            omega_rel_dot: DVec3::ZERO,
        };
        let opts = AeroOptions {
            translational: true,
            rotational: false,
            added_mass: false,
            coefficients: CoefficientSet::Plate,
        };
        let (f, _) = wing_force(
            &opts,
            &PlateCoefficients::default(),
            &StripArrays::with_pitch_axis(&s, 0.25),
            0.25,
            1.0,
            &w,
            DVec3::new(1.0, 0.0, 0.0),
            DVec3::ZERO,
        );
        assert!((f.z - 0.5 * 1e-3 * 1.2).abs() < 1e-12, "lift {f:?}");
        assert!((f.x + 0.5 * 1e-3 * 1.4).abs() < 1e-12, "drag {f:?}");
        // Moving backwards with the same tilt (trailing edge first, plate tilted the other way
        // relative to the flow): lift still opposes the normal flow.
        let (f, _) = wing_force(
            &opts,
            &PlateCoefficients::default(),
            &StripArrays::with_pitch_axis(&s, 0.25),
            0.25,
            1.0,
            &w,
            DVec3::new(-1.0, 0.0, 0.0),
            DVec3::ZERO,
        );
        assert!(f.z < 0.0 && f.x > 0.0, "{f:?}");
    }
}
