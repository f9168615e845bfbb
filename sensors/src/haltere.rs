//! Haltere mechanics: the parameter file, the stroke, the geometry and the forces on the knob.
//!
//! Each haltere is a point mass `m` (the end knob) on a massless stalk of length `L` pivoting
//! at a base fixed in the body. The stalk swings through `theta(t)` in its stroke plane; the
//! plane holds the body's vertical axis `z` and the stalk's mid-stroke direction `e`, which
//! points sideways and backwards by the tilt `beta`:
//!
//! ```text
//! left:  e_L = (-sin beta, +cos beta, 0)     normal n_L = (cos beta, +sin beta, 0)
//! right: e_R = (-sin beta, -cos beta, 0)     normal n_R = (cos beta, -sin beta, 0)
//! knob:  r = L (cos theta e + sin theta z)   (theta > 0: knob above the horizontal)
//! ```
//!
//! Both normals point forward (anterior), so the two sensilla signals are mirror images.
//!
//! The force the knob exerts on its base, in the body frame (Pringle 1948; the review's
//! section 5.1), is the knob's weight minus its mass times its absolute acceleration:
//!
//! ```text
//! F = m g_body - m a_com,body - m Omega_dot x p - m Omega x (Omega x p) - 2 m Omega x v - m a_rel
//!     gravity    linear acc.    angular acc.     centrifugal            Coriolis      primary
//! ```
//!
//! with `p` the knob's position from the centre of mass, `v` and `a_rel` its velocity and
//! acceleration relative to the body. The Coriolis term is `2 m v x Omega`. The campaniform
//! sensilla read `F . n`. The primary force lies in the stroke plane, so its normal component
//! vanishes; the Coriolis force's normal component is
//!
//! ```text
//! F_n,R = +2 m L theta_dot (cos theta Omega.e_R + sin theta Omega_z)
//! F_n,L = -2 m L theta_dot (cos theta Omega.e_L + sin theta Omega_z)
//! ```
//!
//! `theta_dot cos theta = d(sin theta)/dt` beats at the stroke frequency, `theta_dot sin theta =
//! -d(cos theta)/dt` at twice it: the lateral-axis rate `Omega.e` appears at the wingbeat
//! frequency and the yaw rate at twice it (the review, Fig. 7c).

use glam::{DQuat, DVec3};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::f64::consts::{PI, TAU};

/// Standard gravity, m/s^2 (docs/design.md §4: g = 9.8).
pub const GRAVITY_M_S2: f64 = 9.8;

/// The embedded default haltere file (the Dickinson-lab Drosophila set).
pub const DEFAULT_HALTERE_TOML: &str = include_str!("../../halteres/drosophila-dickinson.toml");
/// The name under which the embedded default is reported in errors.
pub const DEFAULT_HALTERE_NAME: &str = "halteres/drosophila-dickinson.toml (embedded)";

/// Odd harmonics kept in the filtered triangle (1, 3, ..., 2*N_HARMONICS - 1). With the
/// default cutoff at twice the beat frequency the last kept term is below 1e-8 of the first.
const N_HARMONICS: usize = 16;

/// A haltere file that cannot be used, naming the file, the field and the allowed range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HaltereFileError {
    #[error("{file}: cannot read: {message}")]
    Read { file: String, message: String },
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: {field} = {value}: {reason}")]
    Field {
        file: String,
        field: String,
        value: String,
        reason: String,
    },
}

/// The haltere file as written (mm, ug, deg). See `halteres/drosophila-dickinson.toml`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct HaltereFile {
    name: String,
    citation: String,
    knob_mass_ug: f64,
    stalk_length_mm: f64,
    stroke_amplitude_deg: f64,
    stroke_plane_tilt_deg: f64,
    beat_frequency_hz: f64,
    waveform_cutoff_harmonic: f64,
    waveform_filter_order: u32,
    left_base_position_mm: [f64; 3],
    #[serde(default)]
    sensilla_force_noise_n: f64,
    sources: BTreeMap<String, String>,
}

/// The parameter keys that must each carry a source.
const SOURCED_FIELDS: [&str; 9] = [
    "knob_mass_ug",
    "stalk_length_mm",
    "stroke_amplitude_deg",
    "stroke_plane_tilt_deg",
    "beat_frequency_hz",
    "waveform_cutoff_harmonic",
    "waveform_filter_order",
    "left_base_position_mm",
    "sensilla_force_noise_n",
];

/// Haltere parameters in SI units, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct HaltereParams {
    /// Name of the set.
    pub name: String,
    /// Where the set comes from.
    pub citation: String,
    /// End-knob mass, kg.
    pub knob_mass_kg: f64,
    /// Pivot to knob centre of mass, m.
    pub stalk_length_m: f64,
    /// Stroke amplitude about the horizontal (the stalk swings through +-this), rad.
    pub stroke_amplitude_rad: f64,
    /// Backward tilt `beta` of each stroke plane from the body's transverse plane, rad.
    pub stroke_plane_tilt_rad: f64,
    /// Beat frequency when the haltere is probed alone, Hz (in a run it follows the wings).
    pub beat_frequency_hz: f64,
    /// Low-pass cutoff of the filtered triangle, in multiples of the beat frequency.
    pub waveform_cutoff_harmonic: f64,
    /// Order of the zero-phase Butterworth magnitude applied to the triangle.
    pub waveform_filter_order: u32,
    /// Base (pivot) of the left haltere from the body's centre of mass, body frame, m. The
    /// right base is its mirror image (y negated).
    pub left_base_position_m: [f64; 3],
    /// Standard deviation of white noise added to each sensilla force sample, N.
    pub sensilla_force_noise_n: f64,
    /// The source of each value, by file key.
    pub sources: BTreeMap<String, String>,
}

impl HaltereParams {
    /// The embedded Dickinson-lab Drosophila set.
    pub fn dickinson_drosophila() -> HaltereParams {
        // The embedded file is part of the build and is checked by a unit test; failing here
        // would be a bug in the shipped file, not a user error.
        match HaltereParams::from_toml_str(DEFAULT_HALTERE_TOML, DEFAULT_HALTERE_NAME) {
            Ok(p) => p,
            Err(e) => panic!("the embedded haltere file is invalid: {e}"),
        }
    }

    /// Reads and validates a haltere file.
    pub fn from_file(path: &std::path::Path) -> Result<HaltereParams, HaltereFileError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| HaltereFileError::Read {
            file: file.clone(),
            message: e.to_string(),
        })?;
        HaltereParams::from_toml_str(&text, &file)
    }

    /// Parses and validates haltere-file text; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<HaltereParams, HaltereFileError> {
        let raw: HaltereFile = toml::from_str(text).map_err(|e| HaltereFileError::Parse {
            file: file.to_string(),
            message: e.to_string(),
        })?;
        let bad = |field: &str, value: String, reason: &str| HaltereFileError::Field {
            file: file.to_string(),
            field: field.to_string(),
            value,
            reason: reason.to_string(),
        };
        let range = |field: &str, v: f64, lo: f64, hi: f64, what: &str| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(bad(field, v.to_string(), &format!("allowed: {what}")))
            }
        };
        range(
            "knob_mass_ug",
            raw.knob_mass_ug,
            1e-3,
            1e3,
            "0.001 to 1000 ug",
        )?;
        range(
            "stalk_length_mm",
            raw.stalk_length_mm,
            1e-3,
            10.0,
            "0.001 to 10 mm",
        )?;
        range(
            "stroke_amplitude_deg",
            raw.stroke_amplitude_deg,
            5.0,
            90.0,
            "5 to 90 deg (the stalk swings through +-amplitude about the horizontal)",
        )?;
        range(
            "stroke_plane_tilt_deg",
            raw.stroke_plane_tilt_deg,
            5.0,
            85.0,
            "5 to 85 deg (at 0 the roll axis is unobservable, at 90 the pitch axis)",
        )?;
        range(
            "beat_frequency_hz",
            raw.beat_frequency_hz,
            1.0,
            2000.0,
            "1 to 2000 Hz",
        )?;
        range(
            "waveform_cutoff_harmonic",
            raw.waveform_cutoff_harmonic,
            0.5,
            100.0,
            "0.5 to 100 (multiples of the beat frequency)",
        )?;
        if !(1..=8).contains(&raw.waveform_filter_order) {
            return Err(bad(
                "waveform_filter_order",
                raw.waveform_filter_order.to_string(),
                "allowed: 1 to 8",
            ));
        }
        for (i, &c) in raw.left_base_position_mm.iter().enumerate() {
            range(
                &format!("left_base_position_mm[{i}]"),
                c,
                -10.0,
                10.0,
                "-10 to 10 mm",
            )?;
        }
        if raw.left_base_position_mm[1] < 0.0 {
            return Err(bad(
                "left_base_position_mm[1]",
                raw.left_base_position_mm[1].to_string(),
                "the left haltere sits on the left (y >= 0; body y points to the fly's left)",
            ));
        }
        range(
            "sensilla_force_noise_n",
            raw.sensilla_force_noise_n,
            0.0,
            1e-3,
            "0 to 1e-3 N",
        )?;
        for key in SOURCED_FIELDS {
            match raw.sources.get(key) {
                Some(s) if !s.trim().is_empty() => {}
                _ => {
                    return Err(bad(
                        &format!("sources.{key}"),
                        "(missing)".into(),
                        "every parameter needs its source: add it to [sources]",
                    ))
                }
            }
        }
        if let Some(k) = raw
            .sources
            .keys()
            .find(|k| !SOURCED_FIELDS.contains(&k.as_str()))
        {
            return Err(bad(
                &format!("sources.{k}"),
                "(unknown key)".into(),
                &format!("allowed keys: {}", SOURCED_FIELDS.join(", ")),
            ));
        }
        Ok(HaltereParams {
            name: raw.name,
            citation: raw.citation,
            knob_mass_kg: raw.knob_mass_ug * 1e-9,
            stalk_length_m: raw.stalk_length_mm * 1e-3,
            stroke_amplitude_rad: raw.stroke_amplitude_deg.to_radians(),
            stroke_plane_tilt_rad: raw.stroke_plane_tilt_deg.to_radians(),
            beat_frequency_hz: raw.beat_frequency_hz,
            waveform_cutoff_harmonic: raw.waveform_cutoff_harmonic,
            waveform_filter_order: raw.waveform_filter_order,
            left_base_position_m: raw.left_base_position_mm.map(|c| c * 1e-3),
            sensilla_force_noise_n: raw.sensilla_force_noise_n,
            sources: raw.sources,
        })
    }
}

/// Which haltere.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

impl Side {
    pub const BOTH: [Side; 2] = [Side::Left, Side::Right];

    /// +1 on the left (body y points left), -1 on the right.
    pub fn y_sign(self) -> f64 {
        match self {
            Side::Left => 1.0,
            Side::Right => -1.0,
        }
    }
}

/// The filtered-triangle stroke: a triangle wave of unit amplitude, Fourier series low-passed
/// by the squared magnitude of an order-`n` Butterworth filter at `c` times the beat frequency
/// (zero phase, as a forward-backward filter), then rescaled so its extremes are again
/// +-amplitude.
///
/// The argument is the wingbeat phase `h` in cycles. The halteres beat in antiphase with the
/// wings: at `h = 0` (the wings' dorsal reversal) the knob is at its lowest point, `-amplitude`,
/// it passes the horizontal going up at `h = 1/4`, reaches `+amplitude` at `h = 1/2` (the wings'
/// ventral reversal) and passes the horizontal going down at `h = 3/4`.
#[derive(Debug, Clone, PartialEq)]
pub struct StrokeWaveform {
    amplitude_rad: f64,
    /// Cosine coefficient of harmonic `2i+1`, rad (`theta = -sum c_i cos(2 pi k h)`).
    coeff_rad: [f64; N_HARMONICS],
    /// `c_i w_i` and `c_i w_i w_i`, `w_i = 2 pi (2i+1)`: the derivatives' coefficients, in the
    /// order of operations `eval` always used (so the same bits).
    d1_coeff: [f64; N_HARMONICS],
    d2_coeff: [f64; N_HARMONICS],
}

impl StrokeWaveform {
    pub fn new(amplitude_rad: f64, cutoff_harmonic: f64, filter_order: u32) -> StrokeWaveform {
        let mut c = [0.0; N_HARMONICS];
        let mut peak = 0.0;
        for (i, ci) in c.iter_mut().enumerate() {
            let k = (2 * i + 1) as f64;
            let gain = 1.0 / (1.0 + (k / cutoff_harmonic).powi(2 * filter_order as i32));
            // Triangle: (8 / pi^2) sum over odd k of cos(2 pi k h) / k^2.
            *ci = 8.0 / (PI * PI) * gain / (k * k);
            peak += *ci;
        }
        for ci in c.iter_mut() {
            *ci *= amplitude_rad / peak;
        }
        let w = |i: usize| TAU * (2 * i + 1) as f64;
        StrokeWaveform {
            amplitude_rad,
            coeff_rad: c,
            d1_coeff: std::array::from_fn(|i| c[i] * w(i)),
            d2_coeff: std::array::from_fn(|i| c[i] * w(i) * w(i)),
        }
    }

    pub fn from_params(p: &HaltereParams) -> StrokeWaveform {
        StrokeWaveform::new(
            p.stroke_amplitude_rad,
            p.waveform_cutoff_harmonic,
            p.waveform_filter_order,
        )
    }

    pub fn amplitude_rad(&self) -> f64 {
        self.amplitude_rad
    }

    /// Stroke angle and its first two derivatives with respect to the phase `h` (cycles):
    /// `(theta, d theta / dh, d^2 theta / dh^2)` in rad, rad/cycle, rad/cycle^2.
    pub fn eval(&self, h: f64) -> (f64, f64, f64) {
        let frac = h - h.floor();
        // Odd harmonics by rotation: (sin, cos) of (k + 2) x from those of k x and 2 x. Two
        // trigonometric calls instead of sixteen; the recurrence's rounding stays near 1e-15.
        let (s1, c1) = (TAU * frac).sin_cos();
        let (s2, c2) = (2.0 * s1 * c1, c1 * c1 - s1 * s1);
        let (mut s, mut co) = (s1, c1);
        let (mut th, mut d1, mut d2) = (0.0, 0.0, 0.0);
        for i in 0..N_HARMONICS {
            th -= self.coeff_rad[i] * co;
            d1 += self.d1_coeff[i] * s;
            d2 += self.d2_coeff[i] * co;
            (s, co) = (s * c2 + co * s2, co * c2 - s * s2);
        }
        (th, d1, d2)
    }
}

/// The geometry of one haltere, body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HaltereGeometry {
    pub side: Side,
    /// Stalk direction at mid-stroke (sideways and backwards).
    pub e: DVec3,
    /// Body vertical axis (the other in-plane direction).
    pub z: DVec3,
    /// Stroke-plane normal, pointing forward: the direction the sensilla read.
    pub n: DVec3,
    /// Pivot position from the centre of mass, m.
    pub base_m: DVec3,
    /// Stalk length, m.
    pub length_m: f64,
    /// Knob mass, kg.
    pub mass_kg: f64,
}

impl HaltereGeometry {
    pub fn new(p: &HaltereParams, side: Side) -> HaltereGeometry {
        let (sb, cb) = p.stroke_plane_tilt_rad.sin_cos();
        let s = side.y_sign();
        let b = p.left_base_position_m;
        HaltereGeometry {
            side,
            e: DVec3::new(-sb, s * cb, 0.0),
            z: DVec3::Z,
            n: DVec3::new(cb, s * sb, 0.0),
            base_m: DVec3::new(b[0], s * b[1], b[2]),
            length_m: p.stalk_length_m,
            mass_kg: p.knob_mass_kg,
        }
    }

    /// +1 for the right haltere and -1 for the left: the sign with which `Omega.e` and
    /// `Omega_z` enter the normal Coriolis force (module docs).
    pub fn coriolis_sign(&self) -> f64 {
        -self.side.y_sign()
    }
}

/// The body motion the haltere forces need, at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyMotion {
    /// Body to world rotation.
    pub attitude: DQuat,
    /// Angular velocity, body frame, rad/s.
    pub omega_rad_s: DVec3,
    /// Angular acceleration, body frame, rad/s^2.
    pub omega_dot_rad_s2: DVec3,
    /// Centre-of-mass acceleration, world frame, without gravity, m/s^2.
    pub accel_world_m_s2: DVec3,
}

impl BodyMotion {
    /// The motion stored in a sim sample.
    pub fn from_sample(s: &protocol::sim_to_sensors::BodySample) -> BodyMotion {
        let [w, x, y, z] = s.quaternion_wxyz;
        BodyMotion {
            attitude: DQuat::from_xyzw(x, y, z, w).normalize(),
            omega_rad_s: DVec3::from_array(s.omega_body_rad_s),
            omega_dot_rad_s2: DVec3::from_array(s.omega_dot_body_rad_s2),
            accel_world_m_s2: DVec3::from_array(s.accel_world_m_s2),
        }
    }
}

/// The force the knob exerts on its base, by origin, body frame, N.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct KnobForces {
    pub gravity: DVec3,
    pub primary: DVec3,
    pub linear_acc: DVec3,
    pub angular_acc: DVec3,
    pub centrifugal: DVec3,
    pub coriolis: DVec3,
}

impl KnobForces {
    pub fn total(&self) -> DVec3 {
        self.gravity
            + self.primary
            + self.linear_acc
            + self.angular_acc
            + self.centrifugal
            + self.coriolis
    }
}

/// Knob position, velocity and acceleration relative to the body, body frame (m, m/s, m/s^2),
/// at phase `h` (cycles) of a beat at `f_hz`.
pub fn knob_kinematics(
    g: &HaltereGeometry,
    w: &StrokeWaveform,
    h: f64,
    f_hz: f64,
) -> (DVec3, DVec3, DVec3) {
    knob_kinematics_at(g, w.eval(h), f_hz)
}

/// [`knob_kinematics`] from the stroke `(theta, d theta/dh, d^2 theta/dh^2)` already evaluated
/// (both halteres share it).
pub fn knob_kinematics_at(
    g: &HaltereGeometry,
    stroke: (f64, f64, f64),
    f_hz: f64,
) -> (DVec3, DVec3, DVec3) {
    knob_kinematics_of(g, &StrokeState::new(stroke, f_hz))
}

/// The stroke at one instant as both halteres' kinematics use it: the angle's sine and cosine
/// and its time derivatives.
struct StrokeState {
    s: f64,
    c: f64,
    th_dot: f64,
    th_ddot: f64,
}

impl StrokeState {
    fn new(stroke: (f64, f64, f64), f_hz: f64) -> StrokeState {
        let (th, d1, d2) = stroke;
        let th_dot = d1 * f_hz;
        let th_ddot = d2 * f_hz * f_hz;
        let (s, c) = th.sin_cos();
        StrokeState {
            s,
            c,
            th_dot,
            th_ddot,
        }
    }
}

fn knob_kinematics_of(g: &HaltereGeometry, st: &StrokeState) -> (DVec3, DVec3, DVec3) {
    let StrokeState {
        s,
        c,
        th_dot,
        th_ddot,
    } = *st;
    let l = g.length_m;
    let r = g.e * (l * c) + g.z * (l * s);
    let v = (g.e * (-s) + g.z * c) * (l * th_dot);
    let a = g.e * (l * (-th_ddot * s - th_dot * th_dot * c))
        + g.z * (l * (th_ddot * c - th_dot * th_dot * s));
    (g.base_m + r, v, a)
}

/// The force on the base of haltere `g` (module docs), at phase `h` of a beat at `f_hz`.
pub fn knob_forces(
    g: &HaltereGeometry,
    w: &StrokeWaveform,
    motion: &BodyMotion,
    h: f64,
    f_hz: f64,
) -> KnobForces {
    knob_forces_at(g, w.eval(h), motion, f_hz)
}

/// [`knob_forces`] from the stroke already evaluated at the phase.
pub fn knob_forces_at(
    g: &HaltereGeometry,
    stroke: (f64, f64, f64),
    motion: &BodyMotion,
    f_hz: f64,
) -> KnobForces {
    knob_forces_of(
        g,
        &StrokeState::new(stroke, f_hz),
        motion,
        &BodyTerms::new(motion),
    )
}

/// The gravity and the acceleration in the body frame: the same for both halteres.
struct BodyTerms {
    gravity_b: DVec3,
    accel_b: DVec3,
}

impl BodyTerms {
    fn new(motion: &BodyMotion) -> BodyTerms {
        let to_body = motion.attitude.conjugate();
        BodyTerms {
            gravity_b: to_body.mul_vec3(DVec3::new(0.0, 0.0, -GRAVITY_M_S2)),
            accel_b: to_body.mul_vec3(motion.accel_world_m_s2),
        }
    }
}

fn knob_forces_of(
    g: &HaltereGeometry,
    st: &StrokeState,
    motion: &BodyMotion,
    body: &BodyTerms,
) -> KnobForces {
    let (p, v, a_rel) = knob_kinematics_of(g, st);
    let m = g.mass_kg;
    let om = motion.omega_rad_s;
    KnobForces {
        gravity: body.gravity_b * m,
        primary: -a_rel * m,
        linear_acc: -body.accel_b * m,
        angular_acc: -motion.omega_dot_rad_s2.cross(p) * m,
        centrifugal: -om.cross(om.cross(p)) * m,
        coriolis: v.cross(om) * (2.0 * m),
    }
}

/// The normal force on the base of each haltere, `knob_forces_at(g, ..).total().dot(g.n)` for
/// each of `geoms` (the same bits), with what the halteres share computed once: the stroke's
/// sine and cosine and the body-frame gravity and acceleration.
pub fn normal_forces_at(
    geoms: &[HaltereGeometry; 2],
    stroke: (f64, f64, f64),
    motion: &BodyMotion,
    f_hz: f64,
) -> [f64; 2] {
    let st = StrokeState::new(stroke, f_hz);
    let body = BodyTerms::new(motion);
    geoms.map(|g| knob_forces_of(&g, &st, motion, &body).total().dot(g.n))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The waveform with its derivative coefficients kept has the bits of the per-call form.
    #[test]
    fn kept_derivative_coefficients_give_the_same_bits() {
        let wave = StrokeWaveform::from_params(&HaltereParams::dickinson_drosophila());
        for i in 0..1000 {
            let h = i as f64 * 0.0137 - 3.0;
            let frac = h - h.floor();
            let (s1, c1) = (TAU * frac).sin_cos();
            let (s2, c2) = (2.0 * s1 * c1, c1 * c1 - s1 * s1);
            let (mut s, mut co) = (s1, c1);
            let (mut th, mut d1, mut d2) = (0.0, 0.0, 0.0);
            for (i, &c) in wave.coeff_rad.iter().enumerate() {
                let w = TAU * (2 * i + 1) as f64;
                th -= c * co;
                d1 += c * w * s;
                d2 += c * w * w * co;
                (s, co) = (s * c2 + co * s2, co * c2 - s * s2);
            }
            let got = wave.eval(h);
            assert_eq!(
                [got.0, got.1, got.2].map(f64::to_bits),
                [th, d1, d2].map(f64::to_bits)
            );
        }
    }

    /// Both halteres' normal forces at once have the bits of each computed alone.
    #[test]
    fn normal_forces_of_the_pair_have_the_bits_of_each_alone() {
        let p = HaltereParams::dickinson_drosophila();
        let geoms = [
            HaltereGeometry::new(&p, Side::Left),
            HaltereGeometry::new(&p, Side::Right),
        ];
        let wave = StrokeWaveform::from_params(&p);
        for i in 0..500 {
            let t = i as f64 * 2.3e-5;
            let motion = BodyMotion {
                attitude: DQuat::from_scaled_axis(DVec3::new(0.3, -1.0 - t, 0.1 * t)),
                omega_rad_s: DVec3::new(1.0 + (900.0 * t).sin(), -3.0, 0.5),
                omega_dot_rad_s2: DVec3::new(20.0, (400.0 * t).cos(), -7.0),
                accel_world_m_s2: DVec3::new(8.0 * (1370.0 * t).cos(), 0.2, -0.4),
            };
            let stroke = wave.eval(t * 218.0);
            let pair = normal_forces_at(&geoms, stroke, &motion, 218.0);
            for (k, g) in geoms.iter().enumerate() {
                let alone = knob_forces_at(g, stroke, &motion, 218.0).total().dot(g.n);
                assert_eq!(pair[k].to_bits(), alone.to_bits(), "{i} {k}");
                // The force as it was written before the halteres shared their terms.
                let f_hz = 218.0;
                let (th, d1, d2) = stroke;
                let th_dot = d1 * f_hz;
                let th_ddot = d2 * f_hz * f_hz;
                let (s, c) = th.sin_cos();
                let l = g.length_m;
                let r = g.e * (l * c) + g.z * (l * s);
                let v = (g.e * (-s) + g.z * c) * (l * th_dot);
                let a_rel = g.e * (l * (-th_ddot * s - th_dot * th_dot * c))
                    + g.z * (l * (th_ddot * c - th_dot * th_dot * s));
                let pos = g.base_m + r;
                let m = g.mass_kg;
                let to_body = motion.attitude.conjugate();
                let om = motion.omega_rad_s;
                let old = KnobForces {
                    gravity: to_body.mul_vec3(DVec3::new(0.0, 0.0, -GRAVITY_M_S2)) * m,
                    primary: -a_rel * m,
                    linear_acc: -to_body.mul_vec3(motion.accel_world_m_s2) * m,
                    angular_acc: -motion.omega_dot_rad_s2.cross(pos) * m,
                    centrifugal: -om.cross(om.cross(pos)) * m,
                    coriolis: v.cross(om) * (2.0 * m),
                };
                assert_eq!(old.total().dot(g.n).to_bits(), alone.to_bits(), "{i} {k}");
            }
        }
    }

    #[test]
    fn embedded_default_is_the_dickinson_set() {
        let p = HaltereParams::dickinson_drosophila();
        assert!((p.knob_mass_kg - 1.87e-9).abs() < 1e-20);
        assert!((p.stalk_length_m - 0.34e-3).abs() < 1e-15);
        assert!((p.stroke_amplitude_rad - 90f64.to_radians()).abs() < 1e-15);
        assert!((p.stroke_plane_tilt_rad - 35f64.to_radians()).abs() < 1e-15);
        assert_eq!(p.beat_frequency_hz, 200.0);
        assert!(p.citation.contains("Dickinson"));
        assert_eq!(p.sources.len(), SOURCED_FIELDS.len());
    }

    #[test]
    fn bad_files_name_the_file_field_and_range() {
        let bad = DEFAULT_HALTERE_TOML.replace(
            "stroke_plane_tilt_deg = 35.0",
            "stroke_plane_tilt_deg = 0.0",
        );
        let e = HaltereParams::from_toml_str(&bad, "my.toml").unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.starts_with("my.toml: stroke_plane_tilt_deg = 0:"),
            "{msg}"
        );
        assert!(msg.contains("5 to 85 deg"), "{msg}");

        let unsourced = DEFAULT_HALTERE_TOML.replace("knob_mass_ug = \"", "knob_mass = \"");
        let msg = HaltereParams::from_toml_str(&unsourced, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("sources.knob_mass_ug"), "{msg}");

        let unknown = format!("{DEFAULT_HALTERE_TOML}\n");
        let unknown = unknown.replace("knob_mass_ug = 1.87", "knob_mass_ug = 1.87\nwing = 3");
        let msg = HaltereParams::from_toml_str(&unknown, "y.toml")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("y.toml") && msg.contains("wing"), "{msg}");

        let e = HaltereParams::from_file(std::path::Path::new("/nonexistent/h.toml")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/h.toml"));
    }

    /// The halteres beat in antiphase with the wings (review §5.1): lowest at the wings'
    /// dorsal reversal (phase 0), highest at their ventral reversal (phase 1/2), through the
    /// full +-90 deg, horizontal at the quarter-strokes.
    #[test]
    fn stroke_is_a_filtered_triangle_in_antiphase() {
        let p = HaltereParams::dickinson_drosophila();
        let w = StrokeWaveform::from_params(&p);
        let a = p.stroke_amplitude_rad;
        assert!((w.eval(0.0).0 + a).abs() < 1e-12);
        assert!((w.eval(0.5).0 - a).abs() < 1e-12);
        assert!(w.eval(0.25).0.abs() < 1e-12 && w.eval(0.75).0.abs() < 1e-12);
        assert!(w.eval(0.25).1 > 0.0 && w.eval(0.75).1 < 0.0);
        let mut max = f64::MIN;
        for i in 0..1000 {
            let h = i as f64 / 1000.0;
            let (th, d1, d2) = w.eval(h);
            max = max.max(th.abs());
            // Derivatives against central differences.
            let e = 1e-6;
            let fd1 = (w.eval(h + e).0 - w.eval(h - e).0) / (2.0 * e);
            let fd2 = (w.eval(h + e).1 - w.eval(h - e).1) / (2.0 * e);
            assert!((fd1 - d1).abs() < 1e-6 * (1.0 + d1.abs()));
            assert!((fd2 - d2).abs() < 1e-5 * (1.0 + d2.abs()));
        }
        assert!((max - a).abs() < 1e-12);
        // Low-passed: the stroke is smoother than a triangle (finite acceleration at reversal),
        // and it is no sine either: the third harmonic is present.
        let sine_like = w.eval(0.125).0 / (-a * (TAU * 0.125).cos());
        assert!((sine_like - 1.0).abs() > 1e-3);
    }

    #[test]
    fn geometry_is_orthonormal_and_mirrored() {
        let p = HaltereParams::dickinson_drosophila();
        let l = HaltereGeometry::new(&p, Side::Left);
        let r = HaltereGeometry::new(&p, Side::Right);
        for g in [l, r] {
            assert!(g.e.dot(g.n).abs() < 1e-15 && g.z.dot(g.n).abs() < 1e-15);
            assert!((g.n.length() - 1.0).abs() < 1e-15 && (g.e.length() - 1.0).abs() < 1e-15);
            assert!(g.n.x > 0.0 && g.e.x < 0.0, "normal forward, stalk backward");
        }
        assert!(l.e.y > 0.0 && r.e.y < 0.0);
        assert_eq!(l.base_m.y, -r.base_m.y);
    }

    /// Independent check of every force term and sign: differentiate the knob's world-frame
    /// position twice numerically, for a body that translates with acceleration and turns with
    /// angular acceleration about a skew axis, and compare `m g - m a_world` (rotated into the
    /// body) with the sum of the body-frame terms.
    #[test]
    fn forces_equal_newton_in_the_world_frame() {
        let p = HaltereParams::dickinson_drosophila();
        let w = StrokeWaveform::from_params(&p);
        let f = 220.0;
        let axis = DVec3::new(0.3, -0.5, 0.8).normalize();
        let q0 = DQuat::from_rotation_y(-0.7);
        // Rotation angle a(t) = 40 t + 3000 t^2 rad (t in s): rate and angular acceleration.
        let angle = |t: f64| 40.0 * t + 3000.0 * t * t;
        let rate = |t: f64| 40.0 + 6000.0 * t;
        let att = |t: f64| q0 * DQuat::from_scaled_axis(axis * angle(t));
        let com = |t: f64| DVec3::new(0.1 * t * t, -(300.0 * t).sin() * 1e-3, 0.5 * t * t * t);
        let com_acc = |t: f64| DVec3::new(0.2, 90.0 * (300.0 * t).sin(), 3.0 * t);
        for g in [Side::Left, Side::Right].map(|s| HaltereGeometry::new(&p, s)) {
            for i in 0..40 {
                let t = 1e-3 + i as f64 * 1.3e-4;
                let knob_world = |t: f64| {
                    let (pos, _, _) = knob_kinematics(&g, &w, f * t, f);
                    com(t) + att(t).mul_vec3(pos)
                };
                let hs = 2e-7;
                let acc_world =
                    (knob_world(t + hs) - 2.0 * knob_world(t) + knob_world(t - hs)) / (hs * hs);
                let newton = att(t)
                    .conjugate()
                    .mul_vec3((DVec3::new(0.0, 0.0, -GRAVITY_M_S2) - acc_world) * g.mass_kg);
                let motion = BodyMotion {
                    attitude: att(t),
                    omega_rad_s: axis * rate(t),
                    omega_dot_rad_s2: axis * 6000.0,
                    accel_world_m_s2: com_acc(t),
                };
                let model = knob_forces(&g, &w, &motion, f * t, f).total();
                let scale = knob_forces(&g, &w, &motion, f * t, f).primary.length() + 1e-9;
                assert!(
                    (model - newton).length() < 1e-6 * scale,
                    "{:?} t={t}: model {model} newton {newton}",
                    g.side
                );
            }
        }
    }

    #[test]
    fn primary_force_lies_in_the_stroke_plane() {
        let p = HaltereParams::dickinson_drosophila();
        let w = StrokeWaveform::from_params(&p);
        for g in Side::BOTH.map(|s| HaltereGeometry::new(&p, s)) {
            for i in 0..200 {
                let (_, _, a) = knob_kinematics(&g, &w, i as f64 / 200.0, 250.0);
                assert!(a.dot(g.n).abs() < 1e-12 * a.length());
            }
        }
    }
}
