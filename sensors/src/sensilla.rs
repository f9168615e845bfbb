//! Campaniform sensilla as spiking afferents: fields of sensilla at the base of each haltere,
//! each field tuned to a stroke phase, each sensillum firing when the normal strain on the
//! haltere's base passes its threshold.
//!
//! **The strain.** Each haltere's sensilla read the normal force `F_n = F . n` on its base, the
//! same force the rate decoder reads ([`crate::haltere`], [`crate::decode`]): the Coriolis
//! force of a body rotation, with the body's own wingbeat shake, the knob's weight and the
//! other inertial forces, all in one signal (a sensillum cannot tell them apart).
//!
//! **A field** has a preferred stroke phase `c` (in cycles of the wingbeat phase, the sim's
//! `wingbeat_phase`), a window of width `w` centred on it, a polarity `p` (+1: strained by a
//! positive normal force, -1: by a negative one) and `units` sensilla whose thresholds are
//! spread evenly from `threshold_min_nn` to `threshold_max_nn` (nN). In every pass of the window
//! each sensillum fires at most once: at the first integration step inside the window at which
//! `p F_n` is at or above its threshold. A larger strain therefore recruits more sensilla and
//! makes each recruited one fire earlier in the window: the population codes the strain in the
//! number and the timing of its spikes, exact to one integration step. A step is inside the
//! window when `frac(phase - (c - w/2)) < w`; a pass is counted by `floor(phase - (c - w/2))`.
//!
//! The halteres beat in antiphase with the wings (the knob rises through mid-stroke at wingbeat
//! phase 1/4 and falls through it at 3/4), so the Coriolis force of a pitch rate strains the
//! sensilla of both halteres alike, with the sign of the knob's velocity, and that of a roll
//! rate the two halteres in opposite senses (module docs of [`crate::decode`]). The shipped
//! file has a field for each half-stroke on each haltere (the two halteres mirror each other).
//!
//! Everything here is deterministic: no noise, no jitter. Spikes go to the circuit in the
//! measurement batch of the interval in which they were emitted
//! ([`protocol::sensors_to_circuit::MeasurementBatch::push_spike`]).

use crate::haltere::{normal_forces_at, BodyMotion, HaltereGeometry, HaltereParams, Side};
use crate::haltere::{HaltereFileError, StrokeWaveform};
use protocol::sensors_to_circuit::{MeasurementBatch, Spike, HALTERE_LEFT, HALTERE_RIGHT};
use protocol::sim_to_sensors::BodySample;
use serde::Deserialize;
use std::collections::BTreeMap;

/// The embedded default sensilla file.
pub const DEFAULT_SENSILLA_TOML: &str = include_str!("../../halteres/sensilla-drosophila.toml");
/// The name under which the embedded default is reported in errors.
pub const DEFAULT_SENSILLA_NAME: &str = "halteres/sensilla-drosophila.toml (embedded)";

/// Most fields on one haltere.
pub const MAX_FIELDS: usize = 16;
/// Most sensilla in one field.
pub const MAX_UNITS: usize = 256;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SensillaFile {
    name: String,
    citation: String,
    #[serde(rename = "field")]
    fields: Vec<FieldFile>,
    sources: BTreeMap<String, String>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct FieldFile {
    name: String,
    preferred_phase: f64,
    window: f64,
    polarity: f64,
    units: u32,
    threshold_min_nn: f64,
    threshold_max_nn: f64,
}

/// One field of sensilla, validated (thresholds in N).
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    pub name: String,
    /// Centre of the window, wingbeat cycles in [0, 1).
    pub preferred_phase: f64,
    /// Width of the window, cycles in (0, 1].
    pub window: f64,
    /// +1 or -1.
    pub polarity: f64,
    /// Threshold of each sensillum, N, ascending.
    pub thresholds_n: Vec<f64>,
}

/// A sensilla parameter set: the fields, the same on both halteres.
#[derive(Debug, Clone, PartialEq)]
pub struct SensillaParams {
    pub name: String,
    pub citation: String,
    pub fields: Vec<Field>,
    pub sources: BTreeMap<String, String>,
}

/// The keys whose value must carry a source (or say it is an assumption) in `[sources]`.
const SOURCED: [&str; 5] = [
    "preferred_phase",
    "window",
    "polarity",
    "units",
    "threshold_nn",
];

impl SensillaParams {
    /// The embedded default set.
    pub fn drosophila() -> SensillaParams {
        match SensillaParams::from_toml_str(DEFAULT_SENSILLA_TOML, DEFAULT_SENSILLA_NAME) {
            Ok(p) => p,
            Err(e) => panic!("the embedded sensilla file is invalid: {e}"),
        }
    }

    pub fn from_file(path: &std::path::Path) -> Result<SensillaParams, HaltereFileError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| HaltereFileError::Read {
            file: file.clone(),
            message: e.to_string(),
        })?;
        SensillaParams::from_toml_str(&text, &file)
    }

    /// Parses and checks a sensilla file, naming the file, the field and the allowed range.
    pub fn from_toml_str(text: &str, file: &str) -> Result<SensillaParams, HaltereFileError> {
        let raw: SensillaFile = toml::from_str(text).map_err(|e| HaltereFileError::Parse {
            file: file.to_string(),
            message: e.to_string(),
        })?;
        let bad = |field: String, value: String, reason: &str| HaltereFileError::Field {
            file: file.to_string(),
            field,
            value,
            reason: reason.to_string(),
        };
        if raw.fields.is_empty() || raw.fields.len() > MAX_FIELDS {
            return Err(bad(
                "field".into(),
                raw.fields.len().to_string(),
                "allowed: 1 to 16 [[field]] tables",
            ));
        }
        for key in SOURCED {
            if !raw.sources.contains_key(key) {
                return Err(bad(
                    format!("sources.{key}"),
                    "missing".into(),
                    "every parameter needs its source, or the words 'assumption:' and why",
                ));
            }
        }
        let mut fields = Vec::with_capacity(raw.fields.len());
        for (i, f) in raw.fields.iter().enumerate() {
            let at = |k: &str| format!("field[{i}] ({}).{k}", f.name);
            if !(f.preferred_phase.is_finite() && (0.0..1.0).contains(&f.preferred_phase)) {
                return Err(bad(
                    at("preferred_phase"),
                    f.preferred_phase.to_string(),
                    "allowed: 0 to 1 (cycles), 1 excluded",
                ));
            }
            if !(f.window.is_finite() && f.window > 0.0 && f.window <= 1.0) {
                return Err(bad(
                    at("window"),
                    f.window.to_string(),
                    "allowed: more than 0, at most 1 cycle",
                ));
            }
            if f.polarity != 1.0 && f.polarity != -1.0 {
                return Err(bad(
                    at("polarity"),
                    f.polarity.to_string(),
                    "allowed: 1 or -1",
                ));
            }
            if f.units == 0 || f.units as usize > MAX_UNITS {
                return Err(bad(at("units"), f.units.to_string(), "allowed: 1 to 256"));
            }
            let (lo, hi) = (f.threshold_min_nn, f.threshold_max_nn);
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi >= lo && hi <= 1e4) {
                return Err(bad(
                    at("threshold_min_nn"),
                    format!("{lo} .. {hi}"),
                    "allowed: 0 < threshold_min_nn <= threshold_max_nn <= 10000 nN",
                ));
            }
            let n = f.units as usize;
            let thresholds_n = (0..n)
                .map(|k| {
                    let x = if n == 1 {
                        0.5
                    } else {
                        k as f64 / (n - 1) as f64
                    };
                    (lo + (hi - lo) * x) * 1e-9
                })
                .collect();
            fields.push(Field {
                name: f.name.clone(),
                preferred_phase: f.preferred_phase,
                window: f.window,
                polarity: f.polarity,
                thresholds_n,
            });
        }
        Ok(SensillaParams {
            name: raw.name,
            citation: raw.citation,
            fields,
            sources: raw.sources,
        })
    }

    /// Sensilla on one haltere.
    pub fn units(&self) -> usize {
        self.fields.iter().map(|f| f.thresholds_n.len()).sum()
    }
}

/// The most spikes the two halteres' sensilla can emit in one exchange. An exchange covers the
/// new steps of one interval record, a subset of the steps `k S + 1 ..= (k + 1) S` of one
/// regular exchange interval of `S = steps_per_interval` steps (the first one step 0 as well;
/// a measurement may end an exchange early, never late), and in it each sensillum fires at
/// most once per pass of its field's window that those steps touch. The step pattern repeats
/// every wingbeat (`steps_per_wingbeat` a multiple of `S`; the phase of step `j` is
/// `j / steps_per_wingbeat`, the sim's to rounding), so the intervals of one wingbeat and the
/// first one are all there is to count.
impl SensillaParams {
    pub fn max_spikes_per_exchange(
        &self,
        steps_per_wingbeat: u32,
        steps_per_interval: u32,
    ) -> usize {
        let spw = steps_per_wingbeat.max(1) as u64;
        let s = steps_per_interval.max(1) as u64;
        let count = |steps: std::ops::RangeInclusive<u64>| -> usize {
            let mut n = 0;
            for f in &self.fields {
                let mut passes: Vec<i64> = Vec::with_capacity(2);
                for j in steps.clone() {
                    let rel = j as f64 / spw as f64 - (f.preferred_phase - 0.5 * f.window);
                    let pass = rel.floor();
                    if rel - pass < f.window && !passes.contains(&(pass as i64)) {
                        passes.push(pass as i64);
                    }
                }
                n += passes.len() * f.thresholds_n.len();
            }
            2 * n
        };
        let mut most = count(0..=s);
        let mut k = 0;
        while k * s < spw {
            most = most.max(count(k * s + 1..=(k + 1) * s));
            k += 1;
        }
        most
    }
}

/// The sensilla of both halteres and their state.
#[derive(Debug, Clone)]
pub struct Sensilla {
    params: SensillaParams,
    geom: [HaltereGeometry; 2],
    wave: StrokeWaveform,
    /// Per haltere, field and sensillum: the last window pass in which it fired.
    last_pass: Vec<i64>,
    /// Start of each field's per-haltere block in `last_pass`.
    offsets: Vec<usize>,
    /// Normal force on each haltere's base at the last step, N (left, right).
    last_strain_n: [f64; 2],
    /// A probe's extra normal force by step (left, right), N: added to the strain the
    /// sensilla feel (and nothing else), so a probe can drive the spiking afferents with a
    /// chosen strain signal (`flyloop b1-chain --stage-gains`). Empty in every flight.
    added_strain_n: BTreeMap<u64, [f64; 2]>,
}

impl Sensilla {
    pub fn new(params: &SensillaParams, haltere: &HaltereParams) -> Sensilla {
        let mut offsets = Vec::with_capacity(params.fields.len());
        let mut n = 0;
        for f in &params.fields {
            offsets.push(n);
            n += f.thresholds_n.len();
        }
        Sensilla {
            params: params.clone(),
            geom: [
                HaltereGeometry::new(haltere, Side::Left),
                HaltereGeometry::new(haltere, Side::Right),
            ],
            wave: StrokeWaveform::from_params(haltere),
            last_pass: vec![i64::MIN; 2 * n],
            offsets,
            last_strain_n: [0.0; 2],
            added_strain_n: BTreeMap::new(),
        }
    }

    /// Adds `n` (left, right, N) to the strain the sensilla feel at each given step (a probe:
    /// module docs of `added_strain_n`).
    pub fn add_strain(&mut self, n: BTreeMap<u64, [f64; 2]>) {
        self.added_strain_n = n;
    }

    pub fn params(&self) -> &SensillaParams {
        &self.params
    }

    /// The normal force on each haltere's base at the last step, N (left, right).
    pub fn last_strain_n(&self) -> [f64; 2] {
        self.last_strain_n
    }

    /// The normal force on each haltere's base in sample `s` (left, right), N.
    pub fn strain_n(&self, s: &BodySample, f_hz: f64) -> [f64; 2] {
        let motion = BodyMotion::from_sample(s);
        let stroke = self.wave.eval(s.wingbeat_phase);
        normal_forces_at(&self.geom, stroke, &motion, f_hz)
    }

    /// Senses one step: every sensillum whose window holds the step and whose threshold the
    /// strain reaches, and which has not fired in this pass of its window, fires; its spike goes
    /// into `out` (or is counted as dropped when the batch is full).
    pub fn step(&mut self, s: &BodySample, f_hz: f64, out: &mut MeasurementBatch) {
        self.step_with_strain(s, f_hz, None, out);
    }

    /// [`Sensilla::step`] with the strain of `s` already computed (`known`, left and right, N:
    /// [`Sensilla::strain_n`] of the same sample, which the rate decoder of the same haltere
    /// parameters computes as well, [`crate::decode::HalteresSense::normal_force_at`]);
    /// `None`: computed here.
    pub fn step_with_strain(
        &mut self,
        s: &BodySample,
        f_hz: f64,
        known: Option<[f64; 2]>,
        out: &mut MeasurementBatch,
    ) {
        let mut strain = known.unwrap_or_else(|| self.strain_n(s, f_hz));
        if let Some(a) = self.added_strain_n.get(&s.step) {
            strain = [strain[0] + a[0], strain[1] + a[1]];
        }
        self.last_strain_n = strain;
        let per_side = self.last_pass.len() / 2;
        for (side, &f_n) in strain.iter().enumerate() {
            for (fi, field) in self.params.fields.iter().enumerate() {
                let rel = s.wingbeat_phase - (field.preferred_phase - 0.5 * field.window);
                let pass = rel.floor();
                if rel - pass >= field.window {
                    continue;
                }
                let pass = pass as i64;
                let load = field.polarity * f_n;
                let base = side * per_side + self.offsets[fi];
                // Thresholds ascend: the recruited sensilla are a prefix.
                for (u, &thr) in field.thresholds_n.iter().enumerate() {
                    if load < thr {
                        break;
                    }
                    let last = &mut self.last_pass[base + u];
                    if *last == pass {
                        continue;
                    }
                    *last = pass;
                    out.push_spike(Spike {
                        step: s.step,
                        haltere: if side == 0 {
                            HALTERE_LEFT
                        } else {
                            HALTERE_RIGHT
                        },
                        field: fi as u16,
                        unit: u as u32,
                    });
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::Header;

    /// The rate decoder's normal force is the strain the sensilla compute, bit for bit (the
    /// stage hands it over instead of computing it twice), with and without the sensilla
    /// noise, which the decoder adds after it.
    #[test]
    fn the_decoders_force_is_the_sensillas_strain() {
        for noise in [0.0, 2e-9] {
            let mut p = HaltereParams::dickinson_drosophila();
            p.sensilla_force_noise_n = noise;
            let sn = Sensilla::new(&SensillaParams::drosophila(), &p);
            let mut h = crate::decode::HalteresSense::new(&p, Some(300.0), 3);
            let (f, dt) = (218.0, 1.0 / (218.0 * 100.0));
            for step in 0..250u64 {
                let t = step as f64 * dt;
                let q = glam::DQuat::from_rotation_y(-0.4 - 2.0 * t).normalize();
                let s = BodySample {
                    step,
                    t_s: t,
                    quaternion_wxyz: [q.w, q.x, q.y, q.z],
                    omega_body_rad_s: [0.5, -2.0 + (90.0 * t).sin(), 1.0],
                    omega_dot_body_rad_s2: [10.0 * (50.0 * t).cos(), 3.0, 0.0],
                    accel_world_m_s2: [5.0 * (1370.0 * t).cos(), 0.0, 1.0],
                    wingbeat_phase: t * f,
                    ..BodySample::default()
                };
                h.push(&s, f, dt);
                let want = sn.strain_n(&s, f);
                let got = h.normal_force_at(step).expect("pushed");
                assert_eq!(got.map(f64::to_bits), want.map(f64::to_bits), "step {step}");
                assert_eq!(h.normal_force_at(step + 1), None);
            }
        }
    }

    #[test]
    fn the_embedded_file_loads_and_every_value_has_a_source() {
        let p = SensillaParams::drosophila();
        assert!(!p.fields.is_empty());
        for k in SOURCED {
            assert!(p.sources.contains_key(k), "{k}");
        }
    }

    #[test]
    fn bad_files_are_refused_naming_the_field_and_range() {
        let good = DEFAULT_SENSILLA_TOML;
        for (from, to, field) in [
            ("polarity = 1", "polarity = 0.5", "polarity"),
            ("window = 0.4", "window = 1.5", "window"),
            ("units = 32", "units = 0", "units"),
        ] {
            assert!(good.contains(from), "{from}");
            let text = good.replacen(from, to, 1);
            let e = SensillaParams::from_toml_str(&text, "s.toml").unwrap_err();
            let msg = e.to_string();
            assert!(
                msg.contains("s.toml") && msg.contains(field) && msg.contains("allowed"),
                "{msg}"
            );
        }
    }

    /// A strain above a sensillum's threshold fires it once per pass of its window, at the
    /// first step of the window where the threshold is reached, and never outside the window.
    #[test]
    fn a_sensillum_fires_once_per_window_pass_at_the_first_step_over_threshold() {
        let params = SensillaParams::drosophila();
        let h = HaltereParams::dickinson_drosophila();
        let mut s = Sensilla::new(&params, &h);
        let f_hz = 250.0;
        let per_wb = 100u64;
        let mut sample = BodySample {
            quaternion_wxyz: [1.0, 0.0, 0.0, 0.0],
            omega_body_rad_s: [0.0, -3.0, 0.0],
            ..BodySample::default()
        };
        // One batch per half wingbeat, as the flight exchanges them (with the shipped file's
        // five fields, three wingbeats of spikes do not fit one batch).
        let mut spikes = Vec::new();
        for half in 0..6 {
            let mut out = MeasurementBatch::empty(Header::default());
            for step in half * per_wb / 2..(half + 1) * per_wb / 2 {
                sample.step = step;
                sample.wingbeat_phase = step as f64 / per_wb as f64;
                s.step(&sample, f_hz, &mut out);
            }
            assert_eq!(out.dropped_spikes, 0);
            spikes.extend(out.spikes().iter().copied());
        }
        assert!(!spikes.is_empty());
        let mut seen = std::collections::BTreeMap::new();
        for sp in &spikes {
            let field = &params.fields[sp.field as usize];
            let ph = sp.step as f64 / per_wb as f64;
            let rel = ph - (field.preferred_phase - 0.5 * field.window);
            assert!(rel - rel.floor() < field.window, "spike outside its window");
            let key = (sp.haltere, sp.field, sp.unit, rel.floor() as i64);
            assert!(
                seen.insert(key, sp.step).is_none(),
                "two spikes in one pass"
            );
        }
    }

    /// The shipped file fits the measurement message at every exchange rate the schedule
    /// allows (the bound of `protocol::sensors_to_circuit`'s module docs: 448 spikes at one
    /// exchange per wingbeat, 320 at two), and the bound is reached: a strain above every
    /// threshold in every window fires every sensillum once per pass.
    #[test]
    fn the_shipped_file_fits_one_message_at_every_exchange_rate() {
        use protocol::sensors_to_circuit::MAX_SPIKES_PER_INTERVAL;
        let p = SensillaParams::drosophila();
        assert_eq!(p.units(), 224);
        for spw in [100u32, 104, 200, 1024] {
            for n in [1u32, 2, 4, 8] {
                if spw % n != 0 || spw / n < 4 || spw / n > 512 {
                    continue;
                }
                let most = p.max_spikes_per_exchange(spw, spw / n);
                assert!(most <= MAX_SPIKES_PER_INTERVAL, "spw {spw}, n {n}: {most}");
                if n == 1 {
                    assert_eq!(most, 448, "spw {spw}");
                }
                if n == 2 {
                    assert_eq!(most, 320, "spw {spw}");
                }
            }
        }
        // Reached: a field of either polarity fires all its units in every pass when the
        // strain alternates in sign from step to step with a magnitude above every threshold.
        let h = HaltereParams::dickinson_drosophila();
        let mut s = Sensilla::new(&p, &h);
        let per_wb = 100u64;
        let mut most = 0;
        for half in 0..8 {
            let mut out = MeasurementBatch::empty(Header::default());
            for step in half * per_wb / 2 + 1..=(half + 1) * per_wb / 2 {
                let sample = BodySample {
                    step,
                    quaternion_wxyz: [1.0, 0.0, 0.0, 0.0],
                    wingbeat_phase: step as f64 / per_wb as f64,
                    ..BodySample::default()
                };
                let sign = if step % 2 == 0 { 1.0 } else { -1.0 };
                s.add_strain(BTreeMap::from([(step, [sign * 1e-6, sign * 1e-6])]));
                s.step(&sample, 250.0, &mut out);
            }
            assert_eq!(out.dropped_spikes, 0);
            most = most.max(out.spikes().len());
        }
        assert_eq!(most, 320);
    }

    /// Spikes beyond the message's capacity are counted, never carried, so the circuit can
    /// refuse the batch (`circuit::stage`): a field of 256 sensilla with a window of a whole
    /// wingbeat and a threshold every strain reaches emits 512 spikes per wingbeat per field.
    #[test]
    fn spikes_beyond_the_message_are_counted_as_dropped() {
        use protocol::sensors_to_circuit::MAX_SPIKES_PER_INTERVAL;
        let text = DEFAULT_SENSILLA_TOML.replace("units = 32", "units = 256");
        let text = text.replace("window = 0.4", "window = 1.0");
        let p = SensillaParams::from_toml_str(&text, "wide.toml").unwrap();
        let bound = p.max_spikes_per_exchange(100, 100);
        assert!(bound > MAX_SPIKES_PER_INTERVAL, "{bound}");
        let h = HaltereParams::dickinson_drosophila();
        let mut s = Sensilla::new(&p, &h);
        let mut out = MeasurementBatch::empty(Header::default());
        for step in 1..=100u64 {
            let sample = BodySample {
                step,
                quaternion_wxyz: [1.0, 0.0, 0.0, 0.0],
                wingbeat_phase: step as f64 / 100.0,
                ..BodySample::default()
            };
            let sign = if step % 2 == 0 { 1.0 } else { -1.0 };
            s.add_strain(BTreeMap::from([(step, [sign * 1e-6, sign * 1e-6])]));
            s.step(&sample, 250.0, &mut out);
        }
        assert_eq!(out.spikes().len(), MAX_SPIKES_PER_INTERVAL);
        assert!(out.dropped_spikes > 0);
        assert!(out.spikes_emitted() as usize <= bound);
    }
}
