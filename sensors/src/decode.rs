//! From the two sensilla signals to pitch, roll and yaw rates (the review, §5.1 and Fig. 7).
//!
//! **Sensilla.** Each haltere's signal is the normal force on its base (see [`crate::haltere`]),
//! plus optional white noise, through an optional first-order low-pass (the sensilla filter).
//!
//! **Step 1: per haltere, separate the lateral-axis and the yaw rate by frequency.** The
//! normal Coriolis force is `sigma 2 m L f (u_e Omega.e + u_z Omega_z)` with the haltere's own
//! kinematic signals `u_e = theta' cos theta` (at the beat frequency) and `u_z = theta' sin
//! theta` (at twice it), `theta' = d theta / d phase`, `sigma = +1` right and `-1` left. Over
//! the last whole haltere cycle the decoder fits the signal, by least squares, with
//! `c0 + a_e u_e + a_z u_z`, so `a_e` and `a_z` are phase-locked averages of the signal against
//! the two reference waveforms. Before the fit it removes the signal's drift (the knob's weight
//! turns with the body), measured as the change of the signal's whole-cycle mean from the
//! cycle before to the last one: a whole-cycle mean is blind to every harmonic of the beat, so
//! forces that repeat every wingbeat (the body's own intra-wingbeat accelerations) cannot
//! enter through the drift term. This is the continuous form of the review's quarter-stroke
//! rule: over the quarter-stroke from the lowest point to mid-stroke and the next one, the
//! Coriolis impulse is `2 m L (sin A Omega.e -+ (1 - cos A) Omega_z)`, so their sum holds only
//! `Omega.e` and their difference only `Omega_z`. The position-proportional terms
//! (centrifugal, angular acceleration) at a steady rate are orthogonal to `u_e`, `u_z` over a
//! whole cycle, and the primary force has no normal component at all. With the low-pass on,
//! the reference waveforms go through the same filter as the signal, so the fit stays exact.
//!
//! What the fit cannot tell from a steady rate (see the `intra_wingbeat_motion` test): a
//! body acceleration that has the stroke's own signature reads as a rate (in phase with the
//! stroke, with the body pitched up 45 deg: 1 m/s^2 horizontal-forward or vertical at the beat
//! frequency reads as about 31 deg/s of pitch, which is 44 deg/s per m/s^2 along the body's
//! long axis; sideways at the beat frequency as 44 deg/s of roll, sideways at twice it as
//! 31 deg/s of yaw), and a body rate that oscillates within the wingbeat is rectified into a steady
//! reading (a 0.5 deg pitch oscillation at twice the beat frequency, in phase, reads as a
//! steady -590 deg/s). These are properties of one normal force per haltere, shared by any
//! decoder of it, not of this fit; out of phase, the same motions read as nothing.
//!
//! Why the left-right combination does not cancel a fore-aft force: the two halteres are
//! mirror images, and a pitch rate is mirror-symmetric (an axial vector along the body's
//! lateral axis), so it loads both sensilla alike, exactly as a fore-aft or vertical
//! acceleration does. The sign `sigma` per haltere turns this common-mode force into the
//! difference `Omega_R - Omega_L` of the formula below; roll and yaw, mirror-antisymmetric,
//! are the differential forces. No sign or phase convention can separate a symmetric force
//! from a pitch rate; only its time course can, and at the beat frequency in phase with the
//! knob's velocity it has none to tell. Real halteres share this: vibrating a flying blowfly's
//! body in synchrony with its haltere beat elicits the same compensatory reactions as a real
//! rotation (Nalbach & Hengstenberg 1994, J Comp Physiol A 175:695). The stage deals with the
//! fly's own, wingbeat-locked share of it ([`crate::stage`], reafference cancellation).
//!
//! **Step 2: combine the two halteres.** With the stalks tilted back by `beta` from the
//! transverse plane, `Omega.e_R = -sin beta roll_rate + cos beta pitch_rate` and
//! `Omega.e_L = -sin beta roll_rate - cos beta pitch_rate`, hence
//!
//! ```text
//! pitch_rate = (Omega_R - Omega_L) / (2 cos beta),   roll_rate = -(Omega_R + Omega_L) / (2 sin beta),
//! yaw_rate   = (Omega_z,R + Omega_z,L) / 2.
//! ```
//!
//! The review writes `sin` and `cos` the other way round because its `beta` is the angle of
//! the stalk from the body's long axis, the complement of our tilt; the signs agree.
//!
//! Everything here comes from the sensilla signals, the wingbeat phase in each sample (the
//! halteres beat in antiphase with it) and the haltere's own parameters (mass, stalk,
//! amplitude, tilt, beat frequency); never from the body's true rates.
//!
//! **Lag.** The fit spans one haltere cycle ending at the measurement; for a rate that changes
//! linearly it reports the rate about half a wingbeat earlier (0.37 to 0.63 depending on the
//! stroke phase of the measurement; see the `decoder_lag` test). A step in the rate is read at
//! 90% within one wingbeat and within 2% after two (the drift estimate spans two cycles).
//! Until the first whole cycle has been sensed it reports no rate, and until the second it
//! assumes no drift. [`HalteresSense::decode_with_lead`] takes the lag back: the last reading
//! plus `lead` cycles of its change from the reading one cycle earlier; with a lead of half a
//! cycle a ramp is read with no lag on average, a step overshoots to 1.5 times for a cycle and
//! settles within 2% after three. Both readings are whole-cycle fits, so whatever repeats
//! every wingbeat reads the same in both and the lead does not touch it.

use crate::efference::{EfferenceFeatures, EfferenceMap, WingAsymmetry};
use crate::haltere::{
    normal_forces_at, BodyMotion, HaltereGeometry, HaltereParams, Side, StrokeWaveform,
};
use crate::noise::GaussianNoise;
use protocol::sim_to_sensors::{BodySample, MAX_STEPS_PER_INTERVAL};

/// Most steps in one wingbeat the decoder can hold: the schedule allows at most 8 exchanges per
/// wingbeat of at most `MAX_STEPS_PER_INTERVAL` steps.
pub const MAX_STEPS_PER_WINGBEAT: usize = 8 * MAX_STEPS_PER_INTERVAL;

/// Unknowns of the per-haltere fit: an offset and the two rates.
const K: usize = 3;

/// Rates decoded from the halteres, rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DecodedRates {
    /// Nose-up positive (`-omega_body_y`).
    pub pitch_rad_s: f64,
    /// Right wing down positive (`omega_body_x`).
    pub roll_rad_s: f64,
    /// Nose left positive (`omega_body_z`).
    pub yaw_rad_s: f64,
    /// Each haltere's lateral-axis rate `Omega . e`, left then right.
    pub lateral_rad_s: [f64; 2],
    /// Each haltere's yaw estimate, left then right.
    pub yaw_each_rad_s: [f64; 2],
}

#[derive(Debug, Clone, Copy, Default)]
struct Entry {
    t_s: f64,
    /// Sensilla signals over `2 m L f` (left, right), rad/s units of the references.
    signal: [f64; 2],
    /// Reference waveforms `u_e`, `u_z`, through the same filter as the signal.
    reference: [f64; 2],
    /// The body's true rate at the sample, body frame, rad/s: never read by the decoder, only
    /// by [`HalteresSense::mean_body_rate`] (the stage's steady-flight reading).
    omega_true: [f64; 3],
    /// The wings' sensed motion at the sample, rad: the stroke angle's left-right asymmetry
    /// `(stroke_R - stroke_L) / 2`, its symmetric part `(stroke_R + stroke_L) / 2`, and the
    /// wing pitch's asymmetry `(pitch_R - pitch_L) / 2` (the efference copy's input,
    /// [`crate::efference`]).
    wing: [f64; 3],
}

/// Both halteres: sensilla signals and the decoder.
#[derive(Debug, Clone)]
pub struct HalteresSense {
    geom: [HaltereGeometry; 2],
    wave: StrokeWaveform,
    tilt_rad: f64,
    /// `2 m L`, kg m: the force per unit rate and unit stalk angular velocity.
    two_m_l: f64,
    noise_n: f64,
    noise: GaussianNoise,
    lowpass_hz: Option<f64>,
    /// Filter state: signals then references; `None` until the first sample.
    filtered: Option<[f64; 4]>,
    ring: Vec<Entry>,
    head: usize,
    len: usize,
    last_step: Option<u64>,
    window_steps: usize,
    beat_period_s: f64,
    /// The normal force on each haltere's base (left, right, N, before noise) at the last
    /// sensed step: the strain the spiking sensilla read too ([`HalteresSense::normal_force_at`]).
    last_force_n: Option<(u64, [f64; 2])>,
    /// The efference copy: the reading the fly's own asymmetric wingbeat gives, predicted
    /// from the wings' motion over each window and taken off it ([`crate::efference`]).
    efference: Option<EfferenceMap>,
}

impl HalteresSense {
    /// `seed` drives the sensilla noise (the file's `sensilla_force_noise_n`).
    pub fn new(p: &HaltereParams, lowpass_hz: Option<f64>, seed: u64) -> HalteresSense {
        HalteresSense {
            geom: [
                HaltereGeometry::new(p, Side::Left),
                HaltereGeometry::new(p, Side::Right),
            ],
            wave: StrokeWaveform::from_params(p),
            tilt_rad: p.stroke_plane_tilt_rad,
            two_m_l: 2.0 * p.knob_mass_kg * p.stalk_length_m,
            noise_n: p.sensilla_force_noise_n,
            noise: GaussianNoise::new(seed, 0x5E45_111A),
            lowpass_hz,
            filtered: None,
            // Three cycles: the last one for the rates, the one before for the drift, and one
            // more for the reading one cycle earlier (the lead).
            ring: vec![Entry::default(); 3 * MAX_STEPS_PER_WINGBEAT + 1],
            head: 0,
            len: 0,
            last_step: None,
            window_steps: 0,
            beat_period_s: 0.0,
            last_force_n: None,
            efference: None,
        }
    }

    /// Sets (or, with `None`, removes) the efference copy taken off every reading.
    pub fn set_efference(&mut self, map: Option<EfferenceMap>) {
        self.efference = map;
    }

    /// The efference copy in use, if any.
    pub fn efference(&self) -> Option<&EfferenceMap> {
        self.efference.as_ref()
    }

    /// The normal force on each haltere's base (left, right, N, before the sensilla noise) that
    /// [`HalteresSense::push`] computed for step `step`, if its last sample was of that step:
    /// `knob_forces_at(..).total().dot(n)` of each haltere, the strain the spiking sensilla of the
    /// same haltere parameters read ([`crate::sensilla::Sensilla::strain_n`]), so they need not
    /// compute it again.
    pub fn normal_force_at(&self, step: u64) -> Option<[f64; 2]> {
        self.last_force_n
            .and_then(|(at, f)| (at == step).then_some(f))
    }

    pub fn geometry(&self, side: Side) -> &HaltereGeometry {
        match side {
            Side::Left => &self.geom[0],
            Side::Right => &self.geom[1],
        }
    }

    pub fn waveform(&self) -> &StrokeWaveform {
        &self.wave
    }

    /// Steps in the decoding window (one haltere cycle), once known.
    pub fn window_steps(&self) -> usize {
        self.window_steps
    }

    /// Senses one body sample (a beat at `f_hz`, steps of `dt_s`). Samples must come in step
    /// order; a gap in the steps restarts the window.
    pub fn push(&mut self, s: &BodySample, f_hz: f64, dt_s: f64) {
        if !(f_hz > 0.0 && f_hz.is_finite() && dt_s > 0.0 && dt_s.is_finite()) {
            // A record without a clock cannot be sensed; the window restarts after it.
            self.len = 0;
            self.last_force_n = None;
            return;
        }
        if let Some(last) = self.last_step {
            if s.step <= last {
                return;
            }
            if s.step != last + 1 {
                self.len = 0;
                self.filtered = None;
            }
        }
        self.last_step = Some(s.step);
        let per_wb = 1.0 / (f_hz * dt_s);
        self.window_steps = (per_wb.round() as usize).clamp(4, MAX_STEPS_PER_WINGBEAT);
        self.beat_period_s = 1.0 / f_hz;

        let motion = BodyMotion::from_sample(s);
        let h = s.wingbeat_phase;
        let scale = 1.0 / (self.two_m_l * f_hz);
        let stroke = self.wave.eval(h);
        let mut raw = [0.0; 4];
        let force_n = normal_forces_at(&self.geom, stroke, &motion, f_hz);
        for (i, &fn_n) in force_n.iter().enumerate() {
            let noisy = if self.noise_n > 0.0 {
                fn_n + self.noise_n * self.noise.next_normal()
            } else {
                fn_n
            };
            raw[i] = noisy * scale;
        }
        self.last_force_n = Some((s.step, force_n));
        let (th, d1, _) = stroke;
        let (sn, cs) = th.sin_cos();
        raw[2] = d1 * cs;
        raw[3] = d1 * sn;

        let out = match (self.lowpass_hz, self.filtered) {
            (Some(fc), Some(prev)) => {
                // First-order low-pass, exact for a signal held over the step.
                let alpha = 1.0 - (-std::f64::consts::TAU * fc * dt_s).exp();
                let mut y = prev;
                for (yi, xi) in y.iter_mut().zip(raw) {
                    *yi += alpha * (xi - *yi);
                }
                y
            }
            _ => raw,
        };
        self.filtered = Some(out);

        let cap = self.ring.len();
        self.head = (self.head + 1) % cap;
        self.ring[self.head] = Entry {
            t_s: s.t_s,
            signal: [out[0], out[1]],
            reference: [out[2], out[3]],
            omega_true: s.omega_body_rad_s,
            wing: {
                let [sr, _, pr, sl, _, pl] = s.wing_angles_rad;
                [0.5 * (sr - sl), 0.5 * (sr + sl), 0.5 * (pr - pl)]
            },
        };
        self.len = (self.len + 1).min(cap);
    }

    /// The body's true rate (body frame, rad/s) averaged over the window of [`HalteresSense::decode`]
    /// (trapezoid weights), or `None` before a whole cycle has been sensed: the rotation the
    /// body really made while that reading was taken. Not a sense: the stage uses it once, to
    /// take the rotation of a perturbed start out of its steady-flight reading
    /// ([`crate::stage`]).
    pub fn mean_body_rate(&self) -> Option<glam::DVec3> {
        let n = self.window_steps;
        if n == 0 || self.len < n + 1 {
            return None;
        }
        let mut m = glam::DVec3::ZERO;
        for (j, e) in self.window(0, n).enumerate() {
            let w = if j == 0 || j == n { 0.5 } else { 1.0 };
            m += glam::DVec3::from_array(e.omega_true) * w;
        }
        Some(m / n as f64)
    }

    /// The wings' asymmetric motion over the window of [`HalteresSense::decode`]
    /// ([`WingAsymmetry`]), or `None` before a whole cycle has been sensed.
    pub fn wing_asymmetry(&self) -> Option<WingAsymmetry> {
        let n = self.window_steps;
        if n == 0 || self.len < n + 1 {
            return None;
        }
        Some(self.wing_asymmetry_ending(0))
    }

    /// The efference copy's features of the window ending `back` steps before the last sample
    /// ([`EfferenceFeatures`]): the wings' asymmetry over its newer and older halves and over
    /// the cycle before it (zero where that cycle has not been sensed), and the window's end
    /// phase.
    pub fn efference_features(&self, back: usize) -> Option<EfferenceFeatures> {
        let n = self.window_steps;
        if n == 0 || self.len < back + n + 1 {
            return None;
        }
        let h = n / 2;
        let newer = self.wing_asymmetry_span(back, h);
        let older = self.wing_asymmetry_span(back + h, n - h);
        let before = if self.len > back + 2 * n {
            self.wing_asymmetry_span(back + n, n)
        } else {
            WingAsymmetry::default()
        };
        let t_end = self.window(back, 0).next().map_or(0.0, |e| e.t_s);
        let phase = (t_end / self.beat_period_s).rem_euclid(1.0);
        Some(EfferenceFeatures {
            halves: [newer, older],
            before,
            end_phase: phase,
        })
    }

    /// [`WingAsymmetry`] over the cycle ending `back` steps before the last sample (trapezoid
    /// weights, as the fit's).
    fn wing_asymmetry_ending(&self, back: usize) -> WingAsymmetry {
        self.wing_asymmetry_span(back, self.window_steps)
    }

    /// [`WingAsymmetry`] over the `n` steps ending `back` steps before the last sample
    /// (trapezoid weights, as the fit's).
    fn wing_asymmetry_span(&self, back: usize, n: usize) -> WingAsymmetry {
        let mut m = [0.0; 3];
        let (mut sa_ss, mut ss_ss) = (0.0, 0.0);
        for (j, e) in self.window(back, n).enumerate() {
            let w = if j == 0 || j == n { 0.5 } else { 1.0 };
            for (mi, wi) in m.iter_mut().zip(e.wing) {
                *mi += w * wi;
            }
            sa_ss += w * e.wing[0] * e.wing[1];
            ss_ss += w * e.wing[1] * e.wing[1];
        }
        let nf = n as f64;
        let [sa, ss, pa] = m.map(|v| v / nf);
        let cov = sa_ss / nf - sa * ss;
        let var = ss_ss / nf - ss * ss;
        WingAsymmetry {
            amplitude: if var > 0.0 { cov / var } else { 0.0 },
            stroke_offset_rad: sa,
            wing_pitch_rad: pa,
        }
    }

    /// The rates over the last whole haltere cycle, or `None` before one has been sensed.
    pub fn decode(&self) -> Option<DecodedRates> {
        self.decode_ending(0, &mut Means::default())
    }

    /// The rates read with a lead: the last cycle's reading plus `lead` times its change from
    /// the reading one cycle earlier (`lead` in cycles). Both readings are whole-cycle fits, so
    /// anything that repeats every wingbeat reads the same in both and the lead leaves it
    /// alone. Until two cycles have been read, the last reading alone.
    pub fn decode_with_lead(&self, lead: f64) -> Option<DecodedRates> {
        self.decode_with_leads(lead, lead)
    }

    /// [`HalteresSense::decode_with_lead`] with one lead for the pitch reading (and each
    /// haltere's own readings) and another for the roll and yaw readings.
    pub fn decode_with_leads(&self, lead: f64, lateral_lead: f64) -> Option<DecodedRates> {
        // The two fits share the mean over the cycle between them.
        let mut means = Means::default();
        let now = self.decode_ending(0, &mut means)?;
        if lead == 0.0 && lateral_lead == 0.0 {
            return Some(now);
        }
        let Some(before) = self.decode_ending(self.window_steps, &mut means) else {
            return Some(now);
        };
        let ext = |a: f64, b: f64| a + lead * (a - b);
        let ext_lateral = |a: f64, b: f64| match lateral_lead {
            0.0 => a,
            l => a + l * (a - b),
        };
        Some(DecodedRates {
            pitch_rad_s: ext(now.pitch_rad_s, before.pitch_rad_s),
            roll_rad_s: ext_lateral(now.roll_rad_s, before.roll_rad_s),
            yaw_rad_s: ext_lateral(now.yaw_rad_s, before.yaw_rad_s),
            lateral_rad_s: [0, 1].map(|i| ext(now.lateral_rad_s[i], before.lateral_rad_s[i])),
            yaw_each_rad_s: [0, 1].map(|i| ext(now.yaw_each_rad_s[i], before.yaw_each_rad_s[i])),
        })
    }

    /// The `n + 1` entries from `first` steps before the last sample backwards (newest first).
    fn window(&self, first: usize, n: usize) -> impl Iterator<Item = &Entry> {
        let cap = self.ring.len();
        let start = (self.head + cap - first % cap) % cap;
        let (older, newer) = self.ring.split_at(start + 1);
        older.iter().rev().chain(newer.iter().rev()).take(n + 1)
    }

    /// The trapezoid mean of each signal over the cycle from `first` steps before the last
    /// sample backwards.
    fn mean_over(&self, first: usize, means: &mut Means) -> [f64; 2] {
        if let Some(m) = means.get(first) {
            return m;
        }
        let n = self.window_steps;
        let mut m = [0.0; 2];
        for (j, e) in self.window(first, n).enumerate() {
            let w = if j == 0 || j == n { 0.5 } else { 1.0 };
            for (mi, si) in m.iter_mut().zip(e.signal) {
                *mi += w * si;
            }
        }
        let m = m.map(|v| v / n as f64);
        means.put(first, m);
        m
    }

    /// The rates over the whole haltere cycle ending `back` steps before the last sample.
    fn decode_ending(&self, back: usize, means: &mut Means) -> Option<DecodedRates> {
        let n = self.window_steps;
        if n == 0 || self.len < back + n + 1 {
            return None;
        }
        // Drift of each signal: the change of its mean over the last cycle against the cycle
        // before. A whole-cycle mean does not see any harmonic of the beat, so the drift (the
        // weight turning with the body) is measured without the beat's own signals.
        let slope_per_s = if self.len > back + 2 * n {
            let (now, before) = (self.mean_over(back, means), self.mean_over(back + n, means));
            [0, 1].map(|i| (now[i] - before[i]) / self.beat_period_s)
        } else {
            [0.0; 2]
        };
        let mut entries = self.window(back, n).enumerate().peekable();
        let t_mid = entries.peek().map_or(0.0, |(_, e)| e.t_s) - 0.5 * self.beat_period_s;
        let mut gram = [[0.0; K]; K];
        let mut rhs = [[0.0; K]; 2];
        for (j, e) in entries {
            // Trapezoid weights: exact orthogonality of periodic terms over a whole cycle.
            let w = if j == 0 || j == n { 0.5 } else { 1.0 };
            let phi = [1.0, e.reference[0], e.reference[1]];
            let dt_mid = e.t_s - t_mid;
            for a in 0..K {
                for b in 0..=a {
                    gram[a][b] += w * phi[a] * phi[b];
                }
                for (side, r) in rhs.iter_mut().enumerate() {
                    r[a] += w * phi[a] * (e.signal[side] - slope_per_s[side] * dt_mid);
                }
            }
        }
        let x = solve_spd(gram, rhs)?;
        let mut lateral = [0.0; 2];
        let mut yaw_each = [0.0; 2];
        for (i, g) in self.geom.iter().enumerate() {
            let sigma = g.coriolis_sign();
            lateral[i] = sigma * x[i][1];
            yaw_each[i] = sigma * x[i][2];
        }
        let (sb, cb) = self.tilt_rad.sin_cos();
        let [l, r] = lateral;
        let mut rates = DecodedRates {
            pitch_rad_s: (r - l) / (2.0 * cb),
            roll_rad_s: -(r + l) / (2.0 * sb),
            yaw_rad_s: 0.5 * (yaw_each[0] + yaw_each[1]),
            lateral_rad_s: lateral,
            yaw_each_rad_s: yaw_each,
        };
        if let Some(map) = &self.efference {
            // Mirror-symmetric wings (every pitch-only flight) give an asymmetry of exactly
            // zero and leave the reading's bits alone.
            let pred = match &map.phased {
                Some(ph) => {
                    let a = self.efference_features(back)?;
                    (!a.is_zero()).then(|| ph.predict(&a))
                }
                None => {
                    let a = self.wing_asymmetry_ending(back);
                    (!a.is_zero()).then(|| map.predict(&a))
                }
            };
            if let Some([p, ro, y]) = pred {
                rates.pitch_rad_s -= p;
                rates.roll_rad_s -= ro;
                rates.yaw_rad_s -= y;
            }
        }
        Some(rates)
    }
}

/// Whole-cycle means computed within one reading, by their offset from the last sample (a
/// reading with a lead needs the cycle between its two fits twice).
#[derive(Default)]
struct Means {
    kept: [Option<(usize, [f64; 2])>; 3],
}

impl Means {
    fn get(&self, first: usize) -> Option<[f64; 2]> {
        self.kept
            .iter()
            .flatten()
            .find(|(f, _)| *f == first)
            .map(|(_, m)| *m)
    }

    fn put(&mut self, first: usize, m: [f64; 2]) {
        if let Some(slot) = self.kept.iter_mut().find(|k| k.is_none()) {
            *slot = Some((first, m));
        }
    }
}

/// Solves `G x = b` for two right-hand sides by Cholesky; `g` holds the lower triangle.
/// `None` if `G` is not positive definite (a window too short to tell the terms apart).
fn solve_spd(mut g: [[f64; K]; K], rhs: [[f64; K]; 2]) -> Option<[[f64; K]; 2]> {
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).fold(0.0, |acc, (x, y)| acc + x * y);
    for j in 0..K {
        let d = g[j][j] - dot(&g[j][..j], &g[j][..j]);
        if d <= 1e-12 * g[j][j].abs().max(1e-300) {
            return None;
        }
        let d = d.sqrt();
        g[j][j] = d;
        for i in j + 1..K {
            let s = g[i][j] - dot(&g[i][..j], &g[j][..j]);
            g[i][j] = s / d;
        }
    }
    let mut out = rhs;
    for x in out.iter_mut() {
        // Forward substitution with the lower factor, then back substitution with its transpose.
        for i in 0..K {
            x[i] = (x[i] - dot(&g[i][..i], &x[..i])) / g[i][i];
        }
        for i in (0..K).rev() {
            let mut s = x[i];
            for (k, row) in g.iter().enumerate().skip(i + 1) {
                s -= row[i] * x[k];
            }
            x[i] = s / g[i][i];
        }
    }
    Some(out)
}

mod memory;

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{DQuat, DVec3};

    /// The decoder as it was written before the reading shared its means and walked the ring
    /// without a remainder per entry: the reference the faster one must match bit for bit.
    fn decode_ending_reference(h: &HalteresSense, back: usize) -> Option<DecodedRates> {
        let n = h.window_steps;
        if n == 0 || h.len < back + n + 1 {
            return None;
        }
        let cap = h.ring.len();
        let at = |j: usize| &h.ring[(h.head + cap - j - back) % cap];
        let weight = |j: usize| if j == 0 || j == n { 0.5 } else { 1.0 };
        let mean_over = |first: usize| {
            let mut m = [0.0; 2];
            for j in 0..=n {
                let e = at(first + j);
                for (mi, si) in m.iter_mut().zip(e.signal) {
                    *mi += weight(j) * si;
                }
            }
            m.map(|v| v / n as f64)
        };
        let slope_per_s = if h.len > back + 2 * n {
            let (now, before) = (mean_over(0), mean_over(n));
            [0, 1].map(|i| (now[i] - before[i]) / h.beat_period_s)
        } else {
            [0.0; 2]
        };
        let t_mid = at(0).t_s - 0.5 * h.beat_period_s;
        let mut gram = [[0.0; K]; K];
        let mut rhs = [[0.0; K]; 2];
        for j in 0..=n {
            let e = at(j);
            let w = weight(j);
            let phi = [1.0, e.reference[0], e.reference[1]];
            let dt_mid = e.t_s - t_mid;
            for a in 0..K {
                for b in 0..=a {
                    gram[a][b] += w * phi[a] * phi[b];
                }
                for (side, r) in rhs.iter_mut().enumerate() {
                    r[a] += w * phi[a] * (e.signal[side] - slope_per_s[side] * dt_mid);
                }
            }
        }
        let x = solve_spd(gram, rhs)?;
        let mut lateral = [0.0; 2];
        let mut yaw_each = [0.0; 2];
        for (i, g) in h.geom.iter().enumerate() {
            let sigma = g.coriolis_sign();
            lateral[i] = sigma * x[i][1];
            yaw_each[i] = sigma * x[i][2];
        }
        let (sb, cb) = h.tilt_rad.sin_cos();
        let [l, r] = lateral;
        Some(DecodedRates {
            pitch_rad_s: (r - l) / (2.0 * cb),
            roll_rad_s: -(r + l) / (2.0 * sb),
            yaw_rad_s: 0.5 * (yaw_each[0] + yaw_each[1]),
            lateral_rad_s: lateral,
            yaw_each_rad_s: yaw_each,
        })
    }

    fn decode_with_lead_reference(h: &HalteresSense, lead: f64) -> Option<DecodedRates> {
        let now = decode_ending_reference(h, 0)?;
        if lead == 0.0 {
            return Some(now);
        }
        let Some(before) = decode_ending_reference(h, h.window_steps) else {
            return Some(now);
        };
        let ext = |a: f64, b: f64| a + lead * (a - b);
        Some(DecodedRates {
            pitch_rad_s: ext(now.pitch_rad_s, before.pitch_rad_s),
            roll_rad_s: ext(now.roll_rad_s, before.roll_rad_s),
            yaw_rad_s: ext(now.yaw_rad_s, before.yaw_rad_s),
            lateral_rad_s: [0, 1].map(|i| ext(now.lateral_rad_s[i], before.lateral_rad_s[i])),
            yaw_each_rad_s: [0, 1].map(|i| ext(now.yaw_each_rad_s[i], before.yaw_each_rad_s[i])),
        })
    }

    /// A body that turns, shakes and accelerates unevenly: every term of the fit is in play.
    fn wobbling(step: u64, dt: f64, f: f64) -> BodySample {
        let t = step as f64 * dt;
        let w = DVec3::new(
            3.0 * (7.0 * t).sin(),
            -2.0 + 5.0 * (11.0 * t).cos(),
            1.5 * (2.0 * std::f64::consts::TAU * f * t).sin(),
        );
        let q = DQuat::from_scaled_axis(DVec3::new(0.3 * t, -1.1 * t, 0.2 * t)).normalize();
        BodySample {
            step,
            t_s: t,
            quaternion_wxyz: [q.w, q.x, q.y, q.z],
            omega_body_rad_s: w.to_array(),
            omega_dot_body_rad_s2: [40.0 * (13.0 * t).cos(), 0.0, -25.0 * (5.0 * t).sin()],
            accel_world_m_s2: [8.0 * (std::f64::consts::TAU * f * t).cos(), 0.5, -1.0],
            wingbeat_phase: t * f,
            ..BodySample::default()
        }
    }

    #[test]
    fn readings_have_the_bits_of_the_reference_decoder() {
        let p = HaltereParams::dickinson_drosophila();
        let f = 218.0;
        for (lowpass, spw, wrap) in [
            (None, 100, false),
            (Some(150.0), 64, false),
            (None, 90, true),
        ] {
            let dt = 1.0 / (f * spw as f64);
            let mut h = HalteresSense::new(&p, lowpass, 7);
            // Far into the ring, so that windows straddle its end.
            let steps = if wrap {
                h.ring.len() as u64 + 500
            } else {
                5 * spw
            };
            let mut checked = 0;
            for step in 0..steps {
                h.push(&wobbling(step, dt, f), f, dt);
                if wrap && step < h.ring.len() as u64 - 3 * spw {
                    continue;
                }
                for lead in [0.0, 0.5, 0.8] {
                    let got = h.decode_with_lead(lead);
                    let want = decode_with_lead_reference(&h, lead);
                    assert_eq!(format!("{got:?}"), format!("{want:?}"), "step {step}");
                    checked += got.is_some() as usize;
                }
                assert_eq!(
                    format!("{:?}", h.decode()),
                    format!("{:?}", decode_ending_reference(&h, 0))
                );
            }
            assert!(checked > 100, "{checked}");
        }
    }

    /// The efference copy leaves the reading's bits alone when the wings are mirror images
    /// (every pitch-only flight), and takes off exactly its prediction when they are not.
    #[test]
    fn efference_copy_is_exactly_zero_for_symmetric_wings() {
        let p = HaltereParams::dickinson_drosophila();
        let (f, spw) = (218.0, 100u64);
        let dt = 1.0 / (f * spw as f64);
        let map = EfferenceMap {
            rate_per_asymmetry: [
                [1.0, -2.0, 3.0],
                [-300.0, 60.0, -90.0],
                [140.0, -18.0, -127.0],
            ],
            phased: None,
        };
        for asymmetric in [false, true] {
            let mut plain = HalteresSense::new(&p, None, 7);
            let mut copied = HalteresSense::new(&p, None, 7);
            copied.set_efference(Some(map));
            for step in 0..4 * spw {
                let mut s = wobbling(step, dt, f);
                let ph = std::f64::consts::TAU * s.wingbeat_phase;
                let (stroke, pitch) = (1.2 * ph.cos(), 0.8 + 0.3 * ph.sin());
                let d = if asymmetric { 0.05 } else { 0.0 };
                s.wing_angles_rad = [
                    stroke * (1.0 + d),
                    0.0,
                    pitch + d,
                    stroke * (1.0 - d),
                    0.0,
                    pitch - d,
                ];
                plain.push(&s, f, dt);
                copied.push(&s, f, dt);
            }
            let (a, b) = (
                plain.decode_with_lead(0.5).unwrap(),
                copied.decode_with_lead(0.5).unwrap(),
            );
            let asym = copied.wing_asymmetry().unwrap();
            if asymmetric {
                // Amplitude asymmetry 0.05 of the stroke, pitch asymmetry 0.05 rad.
                assert!((asym.amplitude - 0.05).abs() < 1e-9, "{asym:?}");
                assert!((asym.wing_pitch_rad - 0.05).abs() < 1e-12, "{asym:?}");
                let pred = map.predict(&asym);
                assert!((a.roll_rad_s - b.roll_rad_s - pred[1]).abs() < 1e-9);
                assert!((a.yaw_rad_s - b.yaw_rad_s - pred[2]).abs() < 1e-9);
            } else {
                assert!(asym.is_zero(), "{asym:?}");
                assert_eq!(format!("{a:?}"), format!("{b:?}"));
            }
        }
    }

    #[test]
    fn cholesky_solves() {
        let a = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.1], [0.5, 0.1, 2.0]];
        let x_true = [[1.0, -2.0, 0.5], [0.1, 0.2, 0.3]];
        let mut b = [[0.0; K]; 2];
        for r in 0..2 {
            for i in 0..K {
                b[r][i] = (0..K).map(|j| a[i][j] * x_true[r][j]).sum();
            }
        }
        let x = solve_spd(a, b).unwrap();
        for r in 0..2 {
            for i in 0..K {
                assert!((x[r][i] - x_true[r][i]).abs() < 1e-12);
            }
        }
    }
}
