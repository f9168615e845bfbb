//! Wing kinematics: the review's parametric family (eqs 11-13), Legendre series, and control
//! modes as Legendre-series changes per unit amplitude.
//!
//! Angles are this crate's (see the crate docs): stroke `phi` in the stroke plane from the
//! body's rear, deviation `theta` out of the stroke plane (towards the stroke-plane normal
//! positive), wing pitch `psi` from the forward stroke direction towards the stroke-plane
//! normal (90 deg: chord perpendicular to the stroke plane).
//!
//! Time zero of every wingbeat is the dorsal stroke reversal (the schedule's boundary). The
//! review writes eqs 11-13 with time zero at mid-downstroke; we evaluate them at
//! `tau = t - T/4`, so a file's phases mean exactly what they mean in the review.

use crate::legendre::LegendreSeries;
use crate::SimError;
use protocol::modes::{Mode, MAX_MODES};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::path::Path;

/// One angle's time course over a wingbeat: value, first and second time derivative.
pub type AngleState = [f64; 3];

/// How one angle is written in a kinematics file. Angles in degrees (the files follow the
/// published tables); Legendre coefficients in radians.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "form", rename_all = "snake_case", deny_unknown_fields)]
pub enum AngleSpec {
    /// Review eq 11: `offset + amplitude * asin(K sin(2 pi f tau + phase)) / asin K`.
    /// `K -> 0` is a sinusoid, `K -> 1` a triangle wave.
    Arcsin {
        offset_deg: f64,
        amplitude_deg: f64,
        k: f64,
        #[serde(default)]
        phase_deg: f64,
    },
    /// Review eq 12: `offset + amplitude * cos(N 2 pi f tau + phase)`.
    Cosine {
        offset_deg: f64,
        amplitude_deg: f64,
        #[serde(default = "one")]
        n: f64,
        #[serde(default)]
        phase_deg: f64,
    },
    /// Review eq 13: `offset + amplitude * tanh(C sin(2 pi f tau + phase)) / tanh C`.
    /// `C -> 0` is a sinusoid, large `C` a square wave.
    Tanh {
        offset_deg: f64,
        amplitude_deg: f64,
        c: f64,
        #[serde(default)]
        phase_deg: f64,
    },
    /// A Legendre series over one wingbeat (x = -1 at the dorsal reversal), coefficients in
    /// radians; projected onto the C2-periodic subspace on load.
    Legendre { coefficients_rad: Vec<f64> },
}

fn one() -> f64 {
    1.0
}

/// The three angles of one wing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WingSpec {
    pub stroke: AngleSpec,
    pub deviation: AngleSpec,
    pub pitch: AngleSpec,
}

/// A kinematics file: what `--kinematics FILE` loads and what `flyloop trim` writes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KinematicsFile {
    /// Wingbeat frequency, Hz.
    pub frequency_hz: f64,
    /// Body pitch of hover with these kinematics, deg (written by the trim).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hover_body_pitch_deg: Option<f64>,
    /// The right wing.
    pub right: WingSpec,
    /// The left wing; absent means the mirror image of the right wing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub left: Option<WingSpec>,
}

impl KinematicsFile {
    pub fn from_toml_str(text: &str, what: &str) -> Result<Self, SimError> {
        toml::from_str(text).map_err(|e| SimError::Parse {
            what: what.to_string(),
            message: e.to_string(),
        })
    }

    pub fn load(path: &Path) -> Result<Self, SimError> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }
}

/// One angle, resolved to radians.
#[derive(Debug, Clone, PartialEq)]
pub enum AngleFn {
    Arcsin {
        offset_rad: f64,
        amplitude_rad: f64,
        k: f64,
        phase_rad: f64,
    },
    Cosine {
        offset_rad: f64,
        amplitude_rad: f64,
        n: f64,
        phase_rad: f64,
    },
    Tanh {
        offset_rad: f64,
        amplitude_rad: f64,
        c: f64,
        phase_rad: f64,
    },
    Legendre(LegendreSeries),
}

impl AngleFn {
    pub fn from_spec(spec: &AngleSpec, what: &str) -> Result<Self, SimError> {
        let r = f64::to_radians;
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        Ok(match spec {
            AngleSpec::Arcsin {
                offset_deg,
                amplitude_deg,
                k,
                phase_deg,
            } => {
                if !finite(&[*offset_deg, *amplitude_deg, *k, *phase_deg])
                    || !(0.0..1.0).contains(k)
                {
                    return Err(SimError::invalid(
                        what,
                        format!("arcsin form needs 0 <= K < 1 and finite values (K = {k})"),
                    ));
                }
                AngleFn::Arcsin {
                    offset_rad: r(*offset_deg),
                    amplitude_rad: r(*amplitude_deg),
                    k: *k,
                    phase_rad: r(*phase_deg),
                }
            }
            AngleSpec::Cosine {
                offset_deg,
                amplitude_deg,
                n,
                phase_deg,
            } => {
                if !finite(&[*offset_deg, *amplitude_deg, *n, *phase_deg])
                    || *n < 1.0
                    || n.fract() != 0.0
                {
                    return Err(SimError::invalid(
                        what,
                        format!("cosine form needs a whole N >= 1 (N = {n})"),
                    ));
                }
                AngleFn::Cosine {
                    offset_rad: r(*offset_deg),
                    amplitude_rad: r(*amplitude_deg),
                    n: *n,
                    phase_rad: r(*phase_deg),
                }
            }
            AngleSpec::Tanh {
                offset_deg,
                amplitude_deg,
                c,
                phase_deg,
            } => {
                if !finite(&[*offset_deg, *amplitude_deg, *c, *phase_deg]) || *c < 0.0 {
                    return Err(SimError::invalid(
                        what,
                        format!("tanh form needs C >= 0 (C = {c})"),
                    ));
                }
                AngleFn::Tanh {
                    offset_rad: r(*offset_deg),
                    amplitude_rad: r(*amplitude_deg),
                    c: *c,
                    phase_rad: r(*phase_deg),
                }
            }
            AngleSpec::Legendre { coefficients_rad } => {
                if coefficients_rad.is_empty() || !finite(coefficients_rad) {
                    return Err(SimError::invalid(
                        what,
                        "a Legendre series needs at least one finite coefficient",
                    ));
                }
                AngleFn::Legendre(LegendreSeries::periodic(coefficients_rad.clone()).0)
            }
        })
    }

    pub fn to_spec(&self) -> AngleSpec {
        let d = f64::to_degrees;
        match self {
            AngleFn::Arcsin {
                offset_rad,
                amplitude_rad,
                k,
                phase_rad,
            } => AngleSpec::Arcsin {
                offset_deg: d(*offset_rad),
                amplitude_deg: d(*amplitude_rad),
                k: *k,
                phase_deg: d(*phase_rad),
            },
            AngleFn::Cosine {
                offset_rad,
                amplitude_rad,
                n,
                phase_rad,
            } => AngleSpec::Cosine {
                offset_deg: d(*offset_rad),
                amplitude_deg: d(*amplitude_rad),
                n: *n,
                phase_deg: d(*phase_rad),
            },
            AngleFn::Tanh {
                offset_rad,
                amplitude_rad,
                c,
                phase_rad,
            } => AngleSpec::Tanh {
                offset_deg: d(*offset_rad),
                amplitude_deg: d(*amplitude_rad),
                c: *c,
                phase_deg: d(*phase_rad),
            },
            AngleFn::Legendre(s) => AngleSpec::Legendre {
                coefficients_rad: s.coefficients().to_vec(),
            },
        }
    }

    /// Value and time derivatives at time `t_s` for frequency `f_hz`, with `frac` the
    /// wingbeat phase fraction of `t_s` (in `[0, 1)`).
    #[inline]
    pub fn eval(&self, frac: f64, f_hz: f64) -> AngleState {
        let w = 2.0 * PI * f_hz;
        // tau = t - T/4: the review's time origin is mid-downstroke.
        let u0 = 2.0 * PI * (frac - 0.25);
        match *self {
            AngleFn::Arcsin {
                offset_rad,
                amplitude_rad,
                k,
                phase_rad,
            } => {
                let u = u0 + phase_rad;
                let (s, c) = u.sin_cos();
                if k < 1e-9 {
                    return [
                        offset_rad + amplitude_rad * s,
                        amplitude_rad * w * c,
                        -amplitude_rad * w * w * s,
                    ];
                }
                let ak = k.asin();
                let dd = 1.0 - k * k * s * s;
                let sq = dd.sqrt();
                let g = (k * s).asin() / ak;
                let g1 = k * w * c / (ak * sq);
                let g2 = k * w * w * s * (k * k - 1.0) / (ak * dd * sq);
                [
                    offset_rad + amplitude_rad * g,
                    amplitude_rad * g1,
                    amplitude_rad * g2,
                ]
            }
            AngleFn::Cosine {
                offset_rad,
                amplitude_rad,
                n,
                phase_rad,
            } => {
                let u = n * u0 + phase_rad;
                let (s, c) = u.sin_cos();
                [
                    offset_rad + amplitude_rad * c,
                    -amplitude_rad * n * w * s,
                    -amplitude_rad * n * n * w * w * c,
                ]
            }
            AngleFn::Tanh {
                offset_rad,
                amplitude_rad,
                c: cc,
                phase_rad,
            } => {
                let u = u0 + phase_rad;
                let (s, c) = u.sin_cos();
                if cc < 1e-9 {
                    return [
                        offset_rad + amplitude_rad * s,
                        amplitude_rad * w * c,
                        -amplitude_rad * w * w * s,
                    ];
                }
                let tc = cc.tanh();
                let th = (cc * s).tanh();
                let sech2 = 1.0 - th * th;
                let h = th / tc;
                let h1 = cc * w * c * sech2 / tc;
                let h2 = cc * w * w * sech2 / tc * (-s - 2.0 * cc * th * c * c);
                [
                    offset_rad + amplitude_rad * h,
                    amplitude_rad * h1,
                    amplitude_rad * h2,
                ]
            }
            AngleFn::Legendre(ref series) => series.eval_phase(frac, f_hz),
        }
    }

    /// The wingbeat mean offset: the constant of the parametric forms, `c_0` of a series.
    pub fn offset_rad(&self) -> f64 {
        match *self {
            AngleFn::Arcsin { offset_rad, .. }
            | AngleFn::Cosine { offset_rad, .. }
            | AngleFn::Tanh { offset_rad, .. } => offset_rad,
            AngleFn::Legendre(ref s) => s.mean(),
        }
    }

    /// `offset + shift + scale * (angle - offset)`: shifts the offset and scales the excursion
    /// about it (for a parametric form, `scale` multiplies the amplitude).
    pub fn adjusted(&self, shift_rad: f64, scale: f64) -> AngleFn {
        match self.clone() {
            AngleFn::Arcsin {
                offset_rad,
                amplitude_rad,
                k,
                phase_rad,
            } => AngleFn::Arcsin {
                offset_rad: offset_rad + shift_rad,
                amplitude_rad: amplitude_rad * scale,
                k,
                phase_rad,
            },
            AngleFn::Cosine {
                offset_rad,
                amplitude_rad,
                n,
                phase_rad,
            } => AngleFn::Cosine {
                offset_rad: offset_rad + shift_rad,
                amplitude_rad: amplitude_rad * scale,
                n,
                phase_rad,
            },
            AngleFn::Tanh {
                offset_rad,
                amplitude_rad,
                c,
                phase_rad,
            } => AngleFn::Tanh {
                offset_rad: offset_rad + shift_rad,
                amplitude_rad: amplitude_rad * scale,
                c,
                phase_rad,
            },
            AngleFn::Legendre(s) => {
                let mut c = s.coefficients().to_vec();
                for (i, v) in c.iter_mut().enumerate() {
                    *v = if i == 0 { *v + shift_rad } else { *v * scale };
                }
                AngleFn::Legendre(LegendreSeries::raw(c))
            }
        }
    }

    /// Half the peak-to-peak excursion over a wingbeat (sampled for series).
    pub fn half_range_rad(&self) -> f64 {
        match *self {
            AngleFn::Arcsin { amplitude_rad, .. }
            | AngleFn::Cosine { amplitude_rad, .. }
            | AngleFn::Tanh { amplitude_rad, .. } => amplitude_rad.abs(),
            AngleFn::Legendre(_) => {
                let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
                for k in 0..2000 {
                    let v = self.eval(k as f64 / 2000.0, 1.0)[0];
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
                0.5 * (hi - lo)
            }
        }
    }
}

/// One wing's three angles.
#[derive(Debug, Clone, PartialEq)]
pub struct WingStroke {
    pub stroke: AngleFn,
    pub deviation: AngleFn,
    pub pitch: AngleFn,
}

impl WingStroke {
    pub fn from_spec(spec: &WingSpec, wing: &str) -> Result<Self, SimError> {
        Ok(Self {
            stroke: AngleFn::from_spec(&spec.stroke, &format!("{wing} wing stroke"))?,
            deviation: AngleFn::from_spec(&spec.deviation, &format!("{wing} wing deviation"))?,
            pitch: AngleFn::from_spec(&spec.pitch, &format!("{wing} wing pitch"))?,
        })
    }

    pub fn to_spec(&self) -> WingSpec {
        WingSpec {
            stroke: self.stroke.to_spec(),
            deviation: self.deviation.to_spec(),
            pitch: self.pitch.to_spec(),
        }
    }

    /// `[stroke, deviation, pitch]`, each `[value, d/dt, d2/dt2]`.
    #[inline]
    pub fn eval(&self, frac: f64, f_hz: f64) -> [AngleState; 3] {
        [
            self.stroke.eval(frac, f_hz),
            self.deviation.eval(frac, f_hz),
            self.pitch.eval(frac, f_hz),
        ]
    }
}

/// The baseline wingstroke of both wings: right (index 0) and left (index 1).
#[derive(Debug, Clone, PartialEq)]
pub struct Kinematics {
    pub frequency_hz: f64,
    pub wings: [WingStroke; 2],
    /// Body pitch of hover with these kinematics, if known, rad.
    pub hover_body_pitch_rad: Option<f64>,
}

/// Index of the right wing.
pub const RIGHT: usize = 0;
/// Index of the left wing.
pub const LEFT: usize = 1;

impl Kinematics {
    pub fn from_file(file: &KinematicsFile) -> Result<Self, SimError> {
        if !(file.frequency_hz.is_finite() && file.frequency_hz > 0.0) {
            return Err(SimError::invalid(
                "wingbeat frequency",
                format!("must be positive, got {} Hz", file.frequency_hz),
            ));
        }
        let right = WingStroke::from_spec(&file.right, "right")?;
        let left = match &file.left {
            Some(l) => WingStroke::from_spec(l, "left")?,
            None => right.clone(),
        };
        Ok(Self {
            frequency_hz: file.frequency_hz,
            wings: [right, left],
            hover_body_pitch_rad: file.hover_body_pitch_deg.map(f64::to_radians),
        })
    }

    pub fn to_file(&self) -> KinematicsFile {
        let right = self.wings[RIGHT].to_spec();
        let left = self.wings[LEFT].to_spec();
        KinematicsFile {
            frequency_hz: self.frequency_hz,
            hover_body_pitch_deg: self.hover_body_pitch_rad.map(f64::to_degrees),
            left: if left == right { None } else { Some(left) },
            right,
        }
    }

    pub fn period_s(&self) -> f64 {
        1.0 / self.frequency_hz
    }

    /// Both wings' stroke shifted by `stroke_shift_rad` and its excursion scaled by
    /// `amplitude_scale` (the trim's two kinematic unknowns).
    pub fn adjusted(&self, stroke_shift_rad: f64, amplitude_scale: f64) -> Kinematics {
        let mut k = self.clone();
        for w in &mut k.wings {
            w.stroke = w.stroke.adjusted(stroke_shift_rad, amplitude_scale);
        }
        k
    }
}

/// A control mode: the change of each wing's angles per unit amplitude, as Legendre series
/// over one wingbeat (`None`: no change of that angle).
#[derive(Debug, Clone, PartialEq)]
pub struct ModeShape {
    /// The command slot it answers ([`protocol::modes::Mode::slot`]).
    pub slot: usize,
    /// `[wing][angle]`, wings right then left, angles stroke, deviation, pitch; rad per unit.
    pub curves: [[Option<LegendreSeries>; 3]; 2],
}

/// The modes the sim can drive, by command slot. The four hand-made modes of the review are
/// built from the baseline; fitted basis modes are inserted later from a file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ModeSet {
    slots: Vec<Option<ModeShape>>,
}

/// Legendre degree of the stroke-waveform fit used by the amplitude modes.
const WAVEFORM_DEGREE: usize = 40;

impl ModeSet {
    pub fn empty() -> Self {
        Self {
            slots: vec![None; MAX_MODES],
        }
    }

    /// The review's four hand-made modes (Fig 6a), built on `baseline`.
    /// - stroke offset: +1 rad on both wings' stroke (a `P_0` term);
    /// - per-wing stroke offsets: +1 rad on the right (or the left) wing's stroke alone;
    /// - amplitude asymmetry: the right stroke's excursion grows by 1 rad per unit, the left's
    ///   shrinks, following the baseline waveform (fitted as a C2-periodic Legendre series);
    /// - wing-pitch asymmetry: +1 rad on the right wing's pitch, -1 rad on the left's;
    /// - symmetric amplitude: both strokes' excursion grows by 1 rad per unit.
    pub fn hand_made(baseline: &Kinematics) -> Self {
        let mut set = Self::empty();
        let waveform = |w: usize| -> LegendreSeries {
            let a = &baseline.wings[w].stroke;
            let mean = a.offset_rad();
            let half = a.half_range_rad().max(1e-12);
            LegendreSeries::fit_periodic(
                |x| (a.eval((x + 1.0) / 2.0, 1.0)[0] - mean) / half,
                WAVEFORM_DEGREE,
            )
        };
        let neg =
            |s: &LegendreSeries| LegendreSeries::raw(s.coefficients().iter().map(|c| -c).collect());
        let (wr, wl) = (waveform(RIGHT), waveform(LEFT));
        let one = LegendreSeries::constant(1.0);
        let minus = LegendreSeries::constant(-1.0);
        set.insert(ModeShape {
            slot: Mode::StrokeOffset.slot(),
            curves: [
                [Some(one.clone()), None, None],
                [Some(one.clone()), None, None],
            ],
        });
        set.insert(ModeShape {
            slot: Mode::StrokeOffsetRight.slot(),
            curves: [[Some(one.clone()), None, None], [None, None, None]],
        });
        set.insert(ModeShape {
            slot: Mode::StrokeOffsetLeft.slot(),
            curves: [[None, None, None], [Some(one.clone()), None, None]],
        });
        set.insert(ModeShape {
            slot: Mode::AmplitudeAsymmetry.slot(),
            curves: [[Some(wr.clone()), None, None], [Some(neg(&wl)), None, None]],
        });
        set.insert(ModeShape {
            slot: Mode::WingPitchAsymmetry.slot(),
            curves: [[None, None, Some(one)], [None, None, Some(minus)]],
        });
        set.insert(ModeShape {
            slot: Mode::AmplitudeSymmetric.slot(),
            curves: [[Some(wr), None, None], [Some(wl), None, None]],
        });
        set
    }

    /// Adds or replaces the mode of `shape.slot` (slots past [`MAX_MODES`] are ignored).
    /// Every curve is projected onto the C2-periodic series ([`LegendreSeries::periodic`]), so
    /// that a mode held over many wingbeats keeps the wing angles, velocities and
    /// accelerations continuous across the wingbeat boundaries.
    pub fn insert(&mut self, mut shape: ModeShape) {
        if self.slots.len() < MAX_MODES {
            self.slots.resize(MAX_MODES, None);
        }
        for curve in shape.curves.iter_mut().flatten().flatten() {
            *curve = LegendreSeries::periodic(curve.coefficients().to_vec()).0;
        }
        if shape.slot < MAX_MODES {
            let slot = shape.slot;
            self.slots[slot] = Some(shape);
        }
    }

    pub fn get(&self, slot: usize) -> Option<&ModeShape> {
        self.slots.get(slot).and_then(|s| s.as_ref())
    }

    pub fn has_mode(&self, slot: usize) -> bool {
        self.get(slot).is_some()
    }

    /// Adds `sum_m a_m(t) * mode_m(t)` to `angles` (`[wing][angle][derivative]`), where each
    /// amplitude is `[a, da/dt, d2a/dt2]`.
    pub fn add_to(
        &self,
        amplitudes: &[[f64; 3]; MAX_MODES],
        frac: f64,
        f_hz: f64,
        angles: &mut [[AngleState; 3]; 2],
    ) {
        for (slot, shape) in self.slots.iter().enumerate() {
            let Some(shape) = shape else { continue };
            let [a, a1, a2] = amplitudes[slot];
            if a == 0.0 && a1 == 0.0 && a2 == 0.0 {
                continue;
            }
            for (w, wing) in shape.curves.iter().enumerate() {
                for (k, curve) in wing.iter().enumerate() {
                    let Some(curve) = curve else { continue };
                    let [g, g1, g2] = curve.eval_phase(frac, f_hz);
                    let out = &mut angles[w][k];
                    out[0] += a * g;
                    out[1] += a1 * g + a * g1;
                    out[2] += a2 * g + 2.0 * a1 * g1 + a * g2;
                }
            }
        }
    }
}

/// Quintic smoothstep `6x^5 - 15x^4 + 10x^3` with its first two derivatives (C2 at both ends).
#[inline]
pub fn smoothstep5(x: f64) -> [f64; 3] {
    if x <= 0.0 {
        [0.0, 0.0, 0.0]
    } else if x >= 1.0 {
        [1.0, 0.0, 0.0]
    } else {
        let y = 1.0 - x;
        [
            x * x * x * (10.0 - 15.0 * x + 6.0 * x * x),
            30.0 * x * x * y * y,
            60.0 * x * y * (1.0 - 2.0 * x),
        ]
    }
}

/// One scheduled command: from `step` on, the amplitudes move by `delta`.
#[derive(Debug, Clone, PartialEq)]
struct Blend {
    step: u64,
    delta: [f64; MAX_MODES],
}

/// Mode amplitudes over time as a superposition of C2 blends:
/// `a(t) = a0 + sum_m (a_m - a_{m-1}) s((t - t_m) / tau)`, so overlapping blends stay C2.
#[derive(Debug, Clone, PartialEq)]
pub struct AmplitudeSchedule {
    base: [f64; MAX_MODES],
    last_target: [f64; MAX_MODES],
    blends: Vec<Blend>,
    /// Blend duration, s.
    tau_s: f64,
    dt_s: f64,
    /// The chain-rule factors `1 / tau` and `1 / tau^2`, and the steps a blend lasts, computed
    /// once (the same operations on the same values as per call).
    k1: f64,
    k2: f64,
    steps_per_blend: u64,
    /// Bit `i` set: slot `i`'s base amplitude is not zero or a blend moves it (the other slots
    /// are `[0, 0, 0]` at every time).
    live: u16,
}

// The live slots fit the mask.
const _: () = assert!(MAX_MODES <= 16);

/// The slots of a [`AmplitudeSchedule::at_live`] mask, in increasing order.
pub fn live_slots(mask: u16) -> impl Iterator<Item = usize> {
    let mut m = mask;
    std::iter::from_fn(move || {
        if m == 0 {
            return None;
        }
        let i = m.trailing_zeros() as usize;
        m &= m - 1;
        Some(i)
    })
}

impl AmplitudeSchedule {
    pub fn new(tau_s: f64, dt_s: f64) -> Self {
        Self {
            base: [0.0; MAX_MODES],
            last_target: [0.0; MAX_MODES],
            blends: Vec::new(),
            tau_s,
            dt_s,
            k1: 1.0 / tau_s,
            k2: 1.0 / (tau_s * tau_s),
            steps_per_blend: (tau_s / dt_s).ceil() as u64 + 1,
            live: 0,
        }
    }

    /// Recomputes [`AmplitudeSchedule::live`] after a change.
    fn update_live(&mut self) {
        let mut mask = 0u16;
        for i in 0..MAX_MODES {
            if self.base[i] != 0.0 || self.blends.iter().any(|b| b.delta[i] != 0.0) {
                mask |= 1 << i;
            }
        }
        self.live = mask;
    }

    pub fn schedule(&mut self, step: u64, target: &[f64; MAX_MODES]) {
        let mut delta = [0.0; MAX_MODES];
        for i in 0..MAX_MODES {
            delta[i] = target[i] - self.last_target[i];
        }
        self.last_target = *target;
        self.blends.push(Blend { step, delta });
        self.update_live();
    }

    /// Folds the blends that have finished by global step `step` into the base amplitudes.
    /// Returns whether there were any (otherwise the schedule is unchanged).
    pub fn retire(&mut self, step: u64) -> bool {
        let steps_per_blend = self.steps_per_blend;
        let done = |b: &Blend| b.step + steps_per_blend <= step;
        if !self.blends.iter().any(done) {
            return false;
        }
        for b in self.blends.iter().filter(|b| done(b)) {
            for (base, d) in self.base.iter_mut().zip(&b.delta) {
                *base += d;
            }
        }
        self.blends.retain(|b| !done(b));
        self.update_live();
        true
    }

    pub fn is_idle(&self) -> bool {
        self.blends.is_empty() && self.base.iter().all(|a| *a == 0.0)
    }

    /// `[a, da/dt, d2a/dt2]` per slot at time `(step + frac) * dt`.
    pub fn at(&self, step: u64, frac: f64) -> [[f64; 3]; MAX_MODES] {
        let mut out = [[0.0; 3]; MAX_MODES];
        for (o, b) in out.iter_mut().zip(&self.base) {
            o[0] = *b;
        }
        if self.blends.is_empty() {
            return out;
        }
        // The chain-rule factors are the same for every blend: computed once.
        let (k1, k2) = (1.0 / self.tau_s, 1.0 / (self.tau_s * self.tau_s));
        for b in &self.blends {
            let x = ((step as f64 - b.step as f64) + frac) * self.dt_s / self.tau_s;
            let [s, s1, s2] = smoothstep5(x);
            for (o, &d) in out.iter_mut().zip(&b.delta) {
                if d != 0.0 {
                    o[0] += d * s;
                    o[1] += d * s1 * k1;
                    o[2] += d * s2 * k2;
                }
            }
        }
        out
    }

    /// [`AmplitudeSchedule::at`] for the slots that can be non-zero only, the same bits: they
    /// are written into `out` and returned as a mask (bit `i` for slot `i`). Every other slot
    /// is `[0, 0, 0]` in [`AmplitudeSchedule::at`] and is left as it was in `out`.
    pub fn at_live(&self, step: u64, frac: f64, out: &mut [[f64; 3]; MAX_MODES]) -> u16 {
        let live = self.live;
        if live == 0 {
            return 0;
        }
        for i in live_slots(live) {
            out[i] = [self.base[i], 0.0, 0.0];
        }
        if self.blends.is_empty() {
            return live;
        }
        let (k1, k2) = (self.k1, self.k2);
        for b in &self.blends {
            let x = ((step as f64 - b.step as f64) + frac) * self.dt_s / self.tau_s;
            let [s, s1, s2] = smoothstep5(x);
            for i in live_slots(live) {
                let (o, d) = (&mut out[i], b.delta[i]);
                if d != 0.0 {
                    o[0] += d * s;
                    o[1] += d * s1 * k1;
                    o[2] += d * s2 * k2;
                }
            }
        }
        live
    }

    /// The amplitude of `slot` held by the finished blends, then the level each blend still
    /// in progress or to come moves it to, in order (the last is the latest target).
    pub fn levels(&self, slot: usize) -> Vec<f64> {
        let mut v = vec![self.base[slot]];
        for b in &self.blends {
            v.push(v[v.len() - 1] + b.delta[slot]);
        }
        v
    }

    /// Moves level `j` of [`AmplitudeSchedule::levels`] by `h` and leaves the others (for
    /// shooting methods: a perturbation of one command in the loop's memory).
    pub fn shift_level(&mut self, j: usize, slot: usize, h: f64) {
        if j == 0 {
            self.base[slot] += h;
        } else {
            self.blends[j - 1].delta[slot] += h;
        }
        match self.blends.get_mut(j) {
            Some(b) => b.delta[slot] -= h,
            None => self.last_target[slot] += h,
        }
        self.update_live();
    }

    /// Whether any amplitude can be non-zero or changing.
    pub fn target(&self) -> [f64; MAX_MODES] {
        self.last_target
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fd_check(a: &AngleFn) {
        let f = 250.0;
        let h = 1e-4;
        for k in 0..17 {
            let frac = 0.03 + k as f64 / 17.0 * 0.9;
            let [_, d1, d2] = a.eval(frac, f);
            let p = a.eval(frac + h, f);
            let m = a.eval(frac - h, f);
            let dt = h / f;
            let fd1 = (p[0] - m[0]) / (2.0 * dt);
            let fd2 = (p[1] - m[1]) / (2.0 * dt);
            assert!(
                (fd1 - d1).abs() < 1e-5 * (1.0 + d1.abs()),
                "{a:?} d1 at {frac}: {fd1} vs {d1}"
            );
            assert!(
                (fd2 - d2).abs() < 1e-5 * (1.0 + d2.abs()),
                "{a:?} d2 at {frac}: {fd2} vs {d2}"
            );
        }
    }

    #[test]
    fn analytic_derivatives_match_finite_differences() {
        fd_check(&AngleFn::Arcsin {
            offset_rad: 1.6,
            amplitude_rad: 1.3,
            k: 0.7,
            phase_rad: 0.2,
        });
        fd_check(&AngleFn::Cosine {
            offset_rad: 0.1,
            amplitude_rad: 0.2,
            n: 2.0,
            phase_rad: 0.4,
        });
        fd_check(&AngleFn::Tanh {
            offset_rad: 1.57,
            amplitude_rad: 0.92,
            c: 2.4,
            phase_rad: -1.26,
        });
    }

    /// Eq 11 reaches `offset +- amplitude` exactly at the stroke reversals (t = 0 dorsal,
    /// t = T/2 ventral), whatever K.
    #[test]
    fn stroke_hits_its_amplitudes_exactly() {
        for &k in &[0.0, 0.3, 0.7, 0.99] {
            let a = AngleFn::Arcsin {
                offset_rad: 95f64.to_radians(),
                amplitude_rad: 75f64.to_radians(),
                k,
                phase_rad: 0.0,
            };
            let lo = a.eval(0.0, 250.0);
            let hi = a.eval(0.5, 250.0);
            assert!(
                (lo[0] - 20f64.to_radians()).abs() < 1e-14,
                "K={k}: {}",
                lo[0].to_degrees()
            );
            assert!(
                (hi[0] - 170f64.to_radians()).abs() < 1e-14,
                "K={k}: {}",
                hi[0].to_degrees()
            );
            assert!(
                lo[1].abs() < 1e-9 && hi[1].abs() < 1e-9,
                "reversal velocity must vanish"
            );
            // Nothing overshoots in between.
            for j in 0..1000 {
                let v = a.eval(j as f64 / 1000.0, 250.0)[0];
                assert!(v >= lo[0] - 1e-14 && v <= hi[0] + 1e-14);
            }
        }
    }

    /// As K -> 0 eq 11 becomes a sinusoid (and as C -> 0 eq 13 does).
    #[test]
    fn small_k_and_c_give_a_sinusoid() {
        let amp = 1.0;
        let sine = |frac: f64| -(2.0 * PI * frac).cos();
        for &k in &[1e-3, 1e-5] {
            let a = AngleFn::Arcsin {
                offset_rad: 0.0,
                amplitude_rad: amp,
                k,
                phase_rad: 0.0,
            };
            let t = AngleFn::Tanh {
                offset_rad: 0.0,
                amplitude_rad: amp,
                c: k,
                phase_rad: 0.0,
            };
            for j in 0..100 {
                let frac = j as f64 / 100.0;
                assert!(
                    (a.eval(frac, 1.0)[0] - sine(frac)).abs() < 2.0 * k * k,
                    "K={k}"
                );
                assert!(
                    (t.eval(frac, 1.0)[0] - sine(frac)).abs() < 2.0 * k * k,
                    "C={k}"
                );
            }
        }
        // And a larger K is measurably not a sinusoid (the test can fail).
        let a = AngleFn::Arcsin {
            offset_rad: 0.0,
            amplitude_rad: amp,
            k: 0.7,
            phase_rad: 0.0,
        };
        assert!((a.eval(0.125, 1.0)[0] - sine(0.125)).abs() > 0.02);
    }

    /// A mode given with a series that is not C2 across the wingbeat boundary is made so.
    #[test]
    fn inserted_modes_are_made_c2_periodic() {
        let mut set = ModeSet::empty();
        let raw = LegendreSeries::raw(vec![0.0, 1.0, 0.3, -0.2]);
        set.insert(ModeShape {
            slot: 5,
            curves: [[Some(raw), None, None], [None, None, None]],
        });
        let c = set.get(5).unwrap().curves[0][0].as_ref().unwrap();
        let (a, b) = (c.eval_x(-1.0), c.eval_x(1.0));
        for k in 0..3 {
            assert!(
                (a[k] - b[k]).abs() < 1e-12,
                "derivative {k}: {} vs {}",
                a[k],
                b[k]
            );
        }
    }

    #[test]
    fn smoothstep_is_c2() {
        let [s, s1, s2] = smoothstep5(0.0);
        assert_eq!([s, s1, s2], [0.0, 0.0, 0.0]);
        let e = smoothstep5(1.0 - 1e-9);
        assert!((e[0] - 1.0).abs() < 1e-12 && e[1].abs() < 1e-12 && e[2].abs() < 1e-6);
        assert_eq!(smoothstep5(0.5)[0], 0.5);
    }

    /// The end of step j and the start of step j + 1 are the same instant to the schedule,
    /// bit for bit, while no blend is retired (the flight reuses the end pose).
    #[test]
    fn a_step_end_and_the_next_start_get_the_same_bits() {
        let dt = 1.0 / 25_000.0;
        let mut s = AmplitudeSchedule::new(0.1 * 100.0 * dt, dt);
        let mut a = [0.0; MAX_MODES];
        a[0] = 0.37;
        a[2] = -1.3;
        s.schedule(3, &a);
        a[0] = -2.1;
        s.schedule(7, &a);
        for j in 0..40 {
            let bits = |v: [[f64; 3]; MAX_MODES]| v.map(|x| x.map(f64::to_bits));
            assert_eq!(bits(s.at(j, 1.0)), bits(s.at(j + 1, 0.0)), "step {j}");
        }
        assert!(s.at(10, 0.5)[0][0] != 0.0);
    }

    /// The live slots of the schedule get [`AmplitudeSchedule::at`]'s bits from
    /// [`AmplitudeSchedule::at_live`], and every other slot is zero in `at`: through
    /// overlapping blends, their retirement, a level shift and a command that moves nothing.
    #[test]
    fn live_amplitudes_have_the_bits_of_all_amplitudes() {
        let dt = 1.0 / 25_000.0;
        let mut s = AmplitudeSchedule::new(0.1 * 100.0 * dt, dt);
        let mut a = [0.0; MAX_MODES];
        let mut seen = 0u16;
        for j in 0..80u64 {
            match j {
                3 => a[0] = 0.37,
                7 => a[4] = -1.3,
                12 => a[0] = 0.0,
                30 => s.shift_level(0, 9, 0.25),
                _ => {}
            }
            if [3, 7, 12, 20].contains(&j) {
                s.schedule(j, &a);
            }
            s.retire(j);
            for frac in [0.0, 0.5, 1.0] {
                let all = s.at(j, frac);
                let mut out = [[f64::NAN; 3]; MAX_MODES];
                let live = s.at_live(j, frac, &mut out);
                seen |= live;
                for i in 0..MAX_MODES {
                    if live & (1 << i) != 0 {
                        assert_eq!(out[i].map(f64::to_bits), all[i].map(f64::to_bits));
                    } else {
                        assert_eq!(all[i], [0.0; 3], "slot {i} at step {j}");
                        assert!(out[i][0].is_nan(), "slot {i} untouched");
                    }
                }
            }
        }
        assert_eq!(seen, 1 | (1 << 4) | (1 << 9));
        // Slot 0 went back to zero once its blends were retired.
        assert_eq!(s.at_live(79, 0.0, &mut [[0.0; 3]; MAX_MODES]) & 1, 0);
    }

    #[test]
    fn overlapping_blends_superpose() {
        let dt = 1e-5;
        let mut s = AmplitudeSchedule::new(10.0 * dt, dt);
        let mut a = [0.0; MAX_MODES];
        a[0] = 1.0;
        s.schedule(0, &a);
        a[0] = 3.0;
        s.schedule(5, &a);
        assert_eq!(s.at(0, 0.0)[0][0], 0.0);
        assert!((s.at(100, 0.0)[0][0] - 3.0).abs() < 1e-15);
        assert!(s.retire(100));
        assert!(!s.retire(100));
        assert!(s.blends.is_empty());
        assert_eq!(s.at(200, 0.0)[0], [3.0, 0.0, 0.0]);
    }
}
