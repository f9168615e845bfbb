//! The sensor stage: records in, measurements out. Driven by the sensor process and by the
//! in-process twin alike.
//!
//! Every afferent kind fills every slot of [`Afferent`]:
//!
//! | slots                      | `halteres`                    | `gyro`              | `attitude`   |
//! |----------------------------|-------------------------------|---------------------|--------------|
//! | roll, pitch, yaw rate      | decoded from the halteres     | true rates          | true rates   |
//! | roll, pitch, yaw           | integrated from its own rates | integrated likewise | true angles  |
//! |                            | (pitch and roll leaky, below) |                     |              |
//! | altitude, velocities       | true                          | true                | true         |
//!
//! The integrated attitudes start from the true attitude at the first sample of the run: the
//! fly knows its attitude when the run starts, and from then on only its own rate sense updates
//! it, so its errors (the halteres' lag, bias and noise, the gyro's filter) accumulate as they
//! would. The halteres need one whole beat before they read a rate: during the first wingbeat
//! their rate slots are zero and their attitude holds its starting value. Their integral uses
//! the decoded rate refreshed eight times per beat (each a fit over the last whole beat); the
//! rate slots of a measurement are decoded at the measurement's own step.
//! Attitudes are the Euler angles of [`crate::attitude`], each sense keeping its branch with
//! hysteresis ([`crate::attitude::AttitudeBranch`]), so pitch runs through nose-vertical
//! without folding. Pitch is reported relative to the record's
//! `reference_pitch_rad` (the trimmed hover pitch), wrapped into (-pi, pi];
//! yaw is continuous (it does not wrap at +-pi). Velocities are split along the true heading.
//!
//! **The halteres in flight.** The decoder alone ([`crate::decode`]) reads constant rotations
//! within 2%, but it cannot fly the fly: in the sim's hover the body shakes at the wingbeat
//! frequency (about 8 m/s^2 fore and aft from the wings' drag, in phase with the knobs'
//! velocity, plus angular accelerations and rate oscillations within the beat), and the
//! decoder reads that shake as a steady nose-up pitch rate of about 9 rad/s (500 deg/s).
//! Integrated, it is an attitude drift of about 2.5 deg per wingbeat, and its half-wingbeat
//! lag adds to the schedule's delay. Three steps, each on by default for kind `halteres`
//! and each with a scenario option, make the haltere afferents usable in closed loop (a fourth
//! makes the roll and yaw readings usable):
//!
//! 1. *Reafference cancellation* (`cancel_reafference`, default on). The shake is the fly's
//!    own, locked to its wingbeat: reafference in the sense of von Holst & Mittelstaedt
//!    (1950), which a nervous system takes off what it senses. Real halteres cannot tell it
//!    from rotation (body vibrations synchronous with the haltere beat elicit the reactions
//!    to real rotations, Nalbach & Hengstenberg 1994). The stage takes the steady-flight
//!    reading and subtracts it from every later reading. The rule: the steady-flight reading
//!    is what the fly's own wingbeat gives in trimmed hover, which it would have sensed before
//!    the perturbation; the run starts already perturbed, so the stage takes the rates
//!    decoded over the first whole wingbeat less the rotation the body really made over that
//!    same window (its true rate, averaged with the decoder's weights:
//!    [`crate::decode::HalteresSense::mean_body_rate`]; the one use of the true rates after
//!    the start, as the integrated attitude starts from the true attitude). On the hover orbit
//!    that rotation averages to nothing and the reading is the first wingbeat's; after a rate
//!    start (issue 32 item 19) it no longer holds the start's own rotation, which used to give
//!    the decoded rate the wrong sign (`omega_body_deg_s = [0, -300, 0]`: -0.43 rad/s against
//!    +4.8, settling 15 degrees off trim; now 4.76 against 4.76, settling 0.3 degree off).
//!    By default the reading is
//!    held: haltere-mediated reactions to a steady rotation do not fade (a steady roll
//!    elicits a steady compensatory head roll for 8 minutes, Hengstenberg 1988, J Comp
//!    Physiol A 163:151), so the afferent path is not a high-pass on the scale of a
//!    manoeuvre. `adaptation_wingbeats` lets the held reading follow the decoded rates with a
//!    time constant (a first-order high-pass), for studies of adapting afferents. In the
//!    default closed loop a high-pass of 10 to 25 wingbeats takes out the fly's real
//!    recovery rotation with the bias and the fly does not recover (with 50 it recovers
//!    after 98 wingbeats, RMS pitch error 2.8 deg).
//! 2. *Lead* (`decoder_lead_wingbeats`, default 0.5): the whole-cycle fit reports the rate of
//!    half a wingbeat ago; the lead adds half a cycle of the reading's change, so the reading
//!    is no later than the gyro's on average. Campaniform sensilla respond to the rate of
//!    change of strain as well as to strain (phasic-tonic; Pringle 1938, J Exp Biol 15), and
//!    haltere afferents encode the time course of the force with sub-wingbeat precision (Fox,
//!    Fairhall & Daniel 2010, PNAS 107:3840); a rate-plus-change reading is what such
//!    afferents offer. The schedule's delay (half a wingbeat) plus the fit's half wingbeat
//!    is the delay at which the shipped PD stops working on the gyro too (with a delay of
//!    one wingbeat the gyro flight does not recover). With the leak below, the lead is not
//!    needed to recover, but it makes the recovery faster (38 against 54 wingbeats) and the
//!    loop tolerant of the leak's value (with a leak of 20 wingbeats the fly recovers with the
//!    lead and does not without it).
//! 3. *Leaky integral* (`attitude_leak_wingbeats`, default 6): the halteres sense rotation,
//!    not attitude, so the pitch and roll the fly integrates from them relax towards the hover
//!    attitude (the trimmed pitch, no roll) with this time constant; the heading is left
//!    alone. A neural integrator leaks (e.g. Seung 1996, PNAS 93:13339); the long-term
//!    attitude reference of a real fly is visual (the `attitude` kind stands for it). The
//!    leak bounds the attitude error from what remains of the bias (the bias changes a little
//!    with the flight state) to that remainder times the time constant.
//!
//! 4. *Efference copy* (`efference_copy`, default on; [`crate::efference`]). Roll and yaw
//!    steering rocks the body within each wingbeat, which the decoder reads as a rate that
//!    follows the fly's own command (tens of rad/s): the decoder takes off the reading the
//!    wings' left-right asymmetry predicts, with a map calibrated on the scenario's own body
//!    when [`ScheduledSensors::from_table`] builds the stage. The calibration's unperturbed
//!    hover also gives the roll and yaw components of the steady-flight reading of step 1
//!    (the first wingbeat after a roll start read -45 rad/s of roll against -19 true, a bias
//!    held for the whole flight); the pitch component keeps step 1's rule. Roll and yaw get
//!    their own lead (`lateral_lead_wingbeats`, default 0: a lead amplifies what is left of
//!    the steering transients) and the integrated roll its own leak (`roll_leak_wingbeats`,
//!    default 60 wingbeats: with 6 the fly forgets a real roll and settles off level). All
//!    four leave a mirror-symmetric (pitch-only) flight as it was. The numbers:
//!    docs/guide/sensing.md.
//!
//! In closed loop (the default scenario: 30 deg nose-up, the review's time-delayed PD, 200
//! wingbeats; the test `halteres_closed_loop`), RMS pitch error over the second half:
//!
//! | kind                            | RMS pitch error | recovered | recovery       |
//! |---------------------------------|-----------------|-----------|----------------|
//! | `gyro`                          | 0.82 deg        | yes       | 60.0 wingbeats |
//! | `halteres`                      | 0.59 deg        | yes       | 11.8 wingbeats |
//! | `halteres`, the decoder alone   | diverges        | no        | -              |
//!
//! (In-process, measured after the steady-flight reading's rule above; with the reading of the
//! first wingbeat as it was, the halteres gave 0.70 deg and 32.5 wingbeats.)
//!
//! The leak's time constant was chosen in that loop: 4 wingbeats gave 1.06 deg, 6 gave 0.90,
//! 8 gave 0.90, 10 gave 0.93, 20 gave 1.12, none 2.35 (with the other two steps on, and the
//! steady-flight reading of the first wingbeat as it then was). A 30 deg nose-down start,
//! whose rotation over the first wingbeat the old reading cancelled as if it were the fly's
//! own (RMS 1.40 deg), now gives 0.44 deg. Weak point: the leak gives up the absolute pitch
//! the gyro integrates.
//! The leak suits the PD, not the circuits with an integral term: `pid-pitch` on halteres
//! does not recover with the default leak (RMS 12.6 deg), and does with a leak of 20
//! wingbeats (0.98 deg, the gyro 0.28 deg); `pid-3axis` on halteres recovers with none of
//! 0, 6 or 20 wingbeats (RMS 4.5 to 8 deg, the gyro 0.30 deg).
//!
//! Noise: `rate_noise_rad_s` and `angle_noise_rad` add independent white Gaussian noise to the
//! rate and angle slots of each measurement (all kinds alike, so studies compare like with
//! like); the integrated attitudes integrate the noiseless rates. The haltere file's
//! `sensilla_force_noise_n` adds noise at the sensilla instead, before the filter and the
//! decoder. `lowpass_hz` is a first-order filter on the raw transducer signal: the sensilla
//! forces for `halteres`, the rates for `gyro`.
//!
//! Measurement `m` with `sample_step = s` uses only samples with step `<= s`: the stage ingests
//! samples in step order and takes each measurement as soon as its step has been ingested.

use crate::attitude::{
    from_euler_angles, integrate_body_rate, rates_from_omega, wrap_pi, TrackedHeading,
};
use crate::decode::HalteresSense;
use crate::efference::EfferenceMap;
use crate::haltere::{HaltereFileError, HaltereParams};
use crate::noise::GaussianNoise;
use crate::sensilla::{Sensilla, SensillaParams};
use glam::{DQuat, DVec3};
use protocol::scenario::section;
use protocol::schedule::{MeasurementRequest, Schedule, ScheduleConfig};
use protocol::sensors_to_circuit::{
    Afferent, Measurement, MeasurementBatch, MAX_MEASUREMENTS_PER_INTERVAL, MAX_STEPS_PER_BATCH,
    N_AFFERENTS,
};
use protocol::sim_to_sensors::{BodySample, IntervalRecord};
use protocol::stage::Answer;
use protocol::Header;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which afferents feed the circuit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorKind {
    /// Rates decoded from the two halteres' sensilla signals.
    Halteres,
    /// The true body rates (an ideal gyroscope).
    #[default]
    Gyro,
    /// The true attitude (and the true rates), as the multi-level model assumes.
    Attitude,
}

impl SensorKind {
    pub fn name(self) -> &'static str {
        match self {
            SensorKind::Halteres => "halteres",
            SensorKind::Gyro => "gyro",
            SensorKind::Attitude => "attitude",
        }
    }
}

/// The `[sensors]` section of a scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorsConfig {
    /// `halteres`, `gyro` (default) or `attitude`.
    pub kind: SensorKind,
    /// Haltere parameter file (kind `halteres` only), relative to the scenario's folder;
    /// default: the embedded Dickinson-lab Drosophila set.
    pub haltere_file: Option<String>,
    /// White noise on each rate slot, rad/s (0 to 100; default 0).
    pub rate_noise_rad_s: f64,
    /// White noise on each angle slot, rad (0 to pi; default 0).
    pub angle_noise_rad: f64,
    /// Seed of every noise stream (default 0).
    pub seed: u64,
    /// First-order low-pass on the raw signal, Hz (halteres: sensilla forces; gyro: rates).
    /// Not available for `attitude`. Default: none.
    pub lowpass_hz: Option<f64>,
    /// Reafference cancellation (kind `halteres` only): subtract from the decoded rates the
    /// reading of steady flight, taken over the first whole wingbeat of the run less the
    /// rotation the body made over it (the module docs, step 1). Not given: on.
    pub cancel_reafference: Option<bool>,
    /// Adaptation of that steady-flight reading (kind `halteres` only): it follows the decoded
    /// rates with this time constant, wingbeats (1 to 1000000), a first-order high-pass on the
    /// rates. Not given: held as taken (no adaptation).
    pub adaptation_wingbeats: Option<f64>,
    /// Leak of the haltere-integrated pitch and roll towards the hover attitude (kind
    /// `halteres` only): time constant, wingbeats. Not given: [`DEFAULT_LEAK_WINGBEATS`]; 0
    /// turns it off.
    pub attitude_leak_wingbeats: Option<f64>,
    /// Lead of the haltere reading (kind `halteres` only), wingbeats: the last whole-cycle
    /// reading plus this many cycles of its change over the last cycle. Not given:
    /// [`DEFAULT_LEAD_WINGBEATS`]; 0 turns it off.
    pub decoder_lead_wingbeats: Option<f64>,
    /// Campaniform sensilla file (kind `halteres` only), relative to the scenario's folder:
    /// the spiking afferents of [`crate::sensilla`]. Default: the embedded
    /// `halteres/sensilla-drosophila.toml`.
    pub sensilla_file: Option<String>,
    /// Efference copy (kind `halteres` only): subtract from every reading the reading the
    /// fly's own asymmetric wingbeat gives, predicted from the wings' motion over the window
    /// with a map calibrated at the start on the scenario's own body ([`crate::efference`]).
    /// Not given: on.
    pub efference_copy: Option<bool>,
    /// Lead of the roll and yaw readings (kind `halteres` only), wingbeats, as
    /// `decoder_lead_wingbeats` is the pitch reading's. Not given:
    /// [`DEFAULT_LATERAL_LEAD_WINGBEATS`].
    pub lateral_lead_wingbeats: Option<f64>,
    /// Leak of the haltere-integrated roll towards level (kind `halteres` only): time
    /// constant, wingbeats; 0 turns it off. Not given: [`DEFAULT_ROLL_LEAK_WINGBEATS`].
    /// (`attitude_leak_wingbeats` is then the pitch's alone.)
    pub roll_leak_wingbeats: Option<f64>,
}

/// Default time constant of the leak of the haltere-integrated attitude, wingbeats.
pub const DEFAULT_LEAK_WINGBEATS: f64 = 6.0;
/// Default lead of the haltere reading, wingbeats: the whole-cycle fit's own mean lag.
pub const DEFAULT_LEAD_WINGBEATS: f64 = 0.5;
/// Default time constant of the leak of the haltere-integrated roll, wingbeats (see the
/// module docs: chosen in closed loop on the three-axis circuits).
pub const DEFAULT_ROLL_LEAK_WINGBEATS: f64 = 60.0;
/// Default lead of the haltere roll and yaw readings, wingbeats: none (see the module docs).
pub const DEFAULT_LATERAL_LEAD_WINGBEATS: f64 = 0.0;

impl Default for SensorsConfig {
    fn default() -> Self {
        SensorsConfig {
            kind: SensorKind::Gyro,
            haltere_file: None,
            rate_noise_rad_s: 0.0,
            angle_noise_rad: 0.0,
            seed: 0,
            lowpass_hz: None,
            cancel_reafference: None,
            adaptation_wingbeats: None,
            attitude_leak_wingbeats: None,
            decoder_lead_wingbeats: None,
            sensilla_file: None,
            efference_copy: None,
            lateral_lead_wingbeats: None,
            roll_leak_wingbeats: None,
        }
    }
}

/// A sensor configuration or haltere file that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensorError {
    #[error("sensors.{field} = {value}: {reason}")]
    Config {
        field: &'static str,
        value: String,
        reason: String,
    },
    /// The inner error is part of the message (and deliberately not a `source`, so a cause
    /// chain does not print it twice).
    #[error("sensors.haltere_file: {0}")]
    HaltereFile(HaltereFileError),
    #[error("sensors.sensilla_file: {0}")]
    SensillaFile(HaltereFileError),
}

impl From<HaltereFileError> for SensorError {
    fn from(e: HaltereFileError) -> Self {
        SensorError::HaltereFile(e)
    }
}

fn config_err(field: &'static str, value: impl ToString, reason: impl Into<String>) -> SensorError {
    SensorError::Config {
        field,
        value: value.to_string(),
        reason: reason.into(),
    }
}

impl SensorsConfig {
    /// Kind `halteres` with the decoder alone: no adaptation, no attitude leak, no lead (the
    /// probe and the decoder's own tests).
    pub fn raw_halteres() -> SensorsConfig {
        SensorsConfig {
            kind: SensorKind::Halteres,
            cancel_reafference: Some(false),
            attitude_leak_wingbeats: Some(0.0),
            decoder_lead_wingbeats: Some(0.0),
            efference_copy: Some(false),
            lateral_lead_wingbeats: Some(0.0),
            roll_leak_wingbeats: Some(0.0),
            ..SensorsConfig::default()
        }
    }

    /// Checks every field, naming the field and the allowed range.
    pub fn validate(&self) -> Result<(), SensorError> {
        let r = self.rate_noise_rad_s;
        if !(r.is_finite() && (0.0..=100.0).contains(&r)) {
            return Err(config_err("rate_noise_rad_s", r, "allowed: 0 to 100 rad/s"));
        }
        let a = self.angle_noise_rad;
        if !(a.is_finite() && (0.0..=std::f64::consts::PI).contains(&a)) {
            return Err(config_err("angle_noise_rad", a, "allowed: 0 to pi rad"));
        }
        if let Some(fc) = self.lowpass_hz {
            if self.kind == SensorKind::Attitude {
                return Err(config_err(
                    "lowpass_hz",
                    fc,
                    "only kind = \"halteres\" (sensilla filter) and \"gyro\" (rate filter) have a low-pass; remove it for kind = \"attitude\"",
                ));
            }
            if !(fc.is_finite() && fc > 0.0 && fc <= 1e5) {
                return Err(config_err(
                    "lowpass_hz",
                    fc,
                    "allowed: more than 0, at most 100000 Hz",
                ));
            }
        }
        let haltere_only: [(&'static str, Option<f64>, f64, f64, &str); 5] = [
            (
                "adaptation_wingbeats",
                self.adaptation_wingbeats,
                1.0,
                1e6,
                "1 to 1000000 wingbeats (leave it out to hold the steady-flight reading)",
            ),
            (
                "attitude_leak_wingbeats",
                self.attitude_leak_wingbeats,
                1.0,
                1e6,
                "0 (off) or 1 to 1000000 wingbeats",
            ),
            (
                "decoder_lead_wingbeats",
                self.decoder_lead_wingbeats,
                0.0,
                1.0,
                "0 to 1 wingbeat",
            ),
            (
                "lateral_lead_wingbeats",
                self.lateral_lead_wingbeats,
                0.0,
                1.0,
                "0 to 1 wingbeat",
            ),
            (
                "roll_leak_wingbeats",
                self.roll_leak_wingbeats,
                1.0,
                1e6,
                "0 (off) or 1 to 1000000 wingbeats",
            ),
        ];
        for (field, value, lo, hi, range) in haltere_only {
            let Some(v) = value else { continue };
            if self.kind != SensorKind::Halteres {
                return Err(config_err(
                    field,
                    v,
                    format!(
                        "only kind = \"halteres\" has it (kind is \"{}\")",
                        self.kind.name()
                    ),
                ));
            }
            let zero_is_off = field != "adaptation_wingbeats";
            if !(v.is_finite() && ((zero_is_off && v == 0.0) || (lo..=hi).contains(&v))) {
                return Err(config_err(field, v, format!("allowed: {range}")));
            }
        }
        for (field, value) in [
            ("cancel_reafference", self.cancel_reafference),
            ("efference_copy", self.efference_copy),
        ] {
            if let (Some(c), true) = (value, self.kind != SensorKind::Halteres) {
                return Err(config_err(
                    field,
                    c,
                    format!(
                        "only kind = \"halteres\" has it (kind is \"{}\")",
                        self.kind.name()
                    ),
                ));
            }
        }
        for (field, file, what) in [
            ("sensilla_file", &self.sensilla_file, "sensilla"),
            ("haltere_file", &self.haltere_file, "haltere"),
        ] {
            let Some(f) = file else { continue };
            if self.kind != SensorKind::Halteres {
                return Err(config_err(
                    field,
                    f,
                    format!(
                        "only kind = \"halteres\" reads a {what} file (kind is \"{}\")",
                        self.kind.name()
                    ),
                ));
            }
            if f.trim().is_empty() {
                return Err(config_err(
                    field,
                    "\"\"",
                    format!(
                        "a path to a {what} TOML file, or leave it out for the embedded default"
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The sensilla parameters this configuration uses (the default set unless a file is given).
    pub fn sensilla_params(&self, base_dir: &Path) -> Result<SensillaParams, SensorError> {
        match &self.sensilla_file {
            None => Ok(SensillaParams::drosophila()),
            Some(f) => {
                let p = Path::new(f);
                let path = if p.is_absolute() {
                    p.to_path_buf()
                } else {
                    base_dir.join(p)
                };
                SensillaParams::from_file(&path).map_err(SensorError::SensillaFile)
            }
        }
    }

    /// The haltere parameters this configuration uses (the default set unless a file is given).
    pub fn haltere_params(&self, base_dir: &Path) -> Result<HaltereParams, SensorError> {
        match &self.haltere_file {
            None => Ok(HaltereParams::dickinson_drosophila()),
            Some(f) => {
                let p = Path::new(f);
                let path = if p.is_absolute() {
                    p.to_path_buf()
                } else {
                    base_dir.join(p)
                };
                Ok(HaltereParams::from_file(&path)?)
            }
        }
    }
}

/// Turns interval records into measurements.
#[derive(Debug, Clone)]
pub struct SensorStage {
    cfg: SensorsConfig,
    halteres: Option<HalteresSense>,
    /// The spiking campaniform sensilla (kind `halteres`).
    sensilla: Option<Sensilla>,
    noise: GaussianNoise,
    /// The last ingested sample.
    last: Option<BodySample>,
    /// Attitude integrated from the kind's own rates.
    q_own: DQuat,
    /// The kind's own body rate at the last sample (filtered gyro or decoded halteres).
    omega_own: DVec3,
    /// The Euler branch and the continuous heading of the true and of the own attitude,
    /// updated at every sample (the heading's arctangents only where they are needed).
    heading_true: TrackedHeading,
    heading_own: TrackedHeading,
    z0_m: f64,
    /// Reafference cancellation on (kind `halteres`).
    cancel: bool,
    /// Adaptation time constant of the steady-flight reading, wingbeats (0: held).
    adapt_wb: f64,
    /// Attitude leak time constant, wingbeats (0: none).
    leak_wb: f64,
    /// Roll leak time constant, wingbeats (0: none).
    roll_leak_wb: f64,
    /// Lead of the roll and yaw readings, cycles.
    lateral_lead: f64,
    /// The adapted-to decoded rate (body frame) and when it was last updated; `None` until the
    /// halteres have read a first rate.
    baseline: Option<(DVec3, f64)>,
    /// The steady-flight reading of the unperturbed hover, when calibrated
    /// ([`SensorStage::set_efference`]): taken as the baseline instead of the first wingbeat's.
    hover_reading: Option<DVec3>,
    /// Lead of the haltere reading, cycles.
    lead: f64,
}

impl SensorStage {
    /// `base_dir` resolves relative file paths (the scenario file's folder).
    pub fn new(cfg: &SensorsConfig, base_dir: &Path) -> Result<SensorStage, SensorError> {
        cfg.validate()?;
        let halteres = match cfg.kind {
            SensorKind::Halteres => Some(cfg.haltere_params(base_dir)?),
            _ => None,
        };
        let mut stage = SensorStage::build(cfg, halteres.as_ref());
        if let Some(h) = &halteres {
            stage.sensilla = Some(Sensilla::new(&cfg.sensilla_params(base_dir)?, h));
        }
        Ok(stage)
    }

    /// A stage with haltere parameters already loaded (the probe uses it).
    pub fn with_haltere_params(
        cfg: &SensorsConfig,
        params: &HaltereParams,
    ) -> Result<SensorStage, SensorError> {
        let mut c = cfg.clone();
        c.haltere_file = None;
        c.validate()?;
        let mut stage = SensorStage::build(&c, Some(params));
        if c.kind == SensorKind::Halteres {
            stage.sensilla = Some(Sensilla::new(&SensillaParams::drosophila(), params));
        }
        Ok(stage)
    }

    fn build(cfg: &SensorsConfig, params: Option<&HaltereParams>) -> SensorStage {
        let halteres = match (cfg.kind, params) {
            (SensorKind::Halteres, Some(p)) => {
                Some(HalteresSense::new(p, cfg.lowpass_hz, cfg.seed))
            }
            _ => None,
        };
        SensorStage {
            cfg: cfg.clone(),
            halteres,
            sensilla: None,
            noise: GaussianNoise::new(cfg.seed, 0xAFFE_0001),
            last: None,
            q_own: DQuat::IDENTITY,
            omega_own: DVec3::ZERO,
            heading_true: TrackedHeading::default(),
            heading_own: TrackedHeading::default(),
            z0_m: 0.0,
            cancel: cfg.kind == SensorKind::Halteres && cfg.cancel_reafference.unwrap_or(true),
            adapt_wb: cfg.adaptation_wingbeats.unwrap_or(0.0),
            leak_wb: match cfg.kind {
                SensorKind::Halteres => cfg
                    .attitude_leak_wingbeats
                    .unwrap_or(DEFAULT_LEAK_WINGBEATS),
                _ => 0.0,
            },
            baseline: None,
            hover_reading: None,
            roll_leak_wb: match cfg.kind {
                SensorKind::Halteres => cfg
                    .roll_leak_wingbeats
                    .unwrap_or(DEFAULT_ROLL_LEAK_WINGBEATS),
                _ => 0.0,
            },
            lateral_lead: match cfg.kind {
                SensorKind::Halteres => cfg
                    .lateral_lead_wingbeats
                    .unwrap_or(DEFAULT_LATERAL_LEAD_WINGBEATS),
                _ => 0.0,
            },
            lead: match cfg.kind {
                SensorKind::Halteres => {
                    cfg.decoder_lead_wingbeats.unwrap_or(DEFAULT_LEAD_WINGBEATS)
                }
                _ => 0.0,
            },
        }
    }

    pub fn config(&self) -> &SensorsConfig {
        &self.cfg
    }

    /// The spiking sensilla (kind `halteres` only).
    pub fn sensilla(&self) -> Option<&Sensilla> {
        self.sensilla.as_ref()
    }

    /// The sensilla, to probe them (kind `halteres` only).
    pub fn sensilla_mut(&mut self) -> Option<&mut Sensilla> {
        self.sensilla.as_mut()
    }

    /// The haltere signals and decoder (kind `halteres` only).
    pub fn halteres(&self) -> Option<&HalteresSense> {
        self.halteres.as_ref()
    }

    /// Whether this stage's configuration asks for the efference copy (kind `halteres`,
    /// `efference_copy` not false).
    pub fn wants_efference(&self) -> bool {
        self.cfg.kind == SensorKind::Halteres && self.cfg.efference_copy.unwrap_or(true)
    }

    /// Sets the efference copy the haltere decoder takes off every reading (kind `halteres`
    /// only; ignored for the other kinds).
    pub fn set_efference(&mut self, map: Option<EfferenceMap>, hover_reading: Option<DVec3>) {
        if let Some(h) = self.halteres.as_mut() {
            h.set_efference(map);
            self.hover_reading = hover_reading;
        }
    }

    /// The lead of the haltere reading, cycles.
    pub fn lead_wingbeats(&self) -> f64 {
        self.lead
    }

    /// Feed one interval's record (sample 0 repeats the previous record's last sample: steps
    /// already seen are skipped) and take the requested measurements, in order, appending to
    /// `out` (`out.n` grows). A measurement with `sample_step = s` uses only samples with step
    /// `<= s`. Requests must come in step order; a request whose step lies beyond the record
    /// uses the record's last sample, and its `sample_step` says so.
    ///
    /// Every new step also goes into `out`'s step clock (its wingbeat phase), and the sensilla
    /// (kind `halteres`) add the spikes they fire in it.
    pub fn process(
        &mut self,
        record: &IntervalRecord,
        requests: &[MeasurementRequest],
        out: &mut MeasurementBatch,
    ) {
        let mut next = 0;
        out.dt_s = record.dt_s;
        for s in record.samples() {
            if matches!(self.last, Some(l) if s.step <= l.step) {
                continue;
            }
            // Take every measurement due before this sample, from the state so far.
            while next < requests.len() && requests[next].sample_step < s.step {
                self.emit(record, &requests[next], out);
                next += 1;
            }
            self.ingest(s, record);
            let k = out.n_steps as usize;
            if k < MAX_STEPS_PER_BATCH {
                if k == 0 {
                    out.first_step = s.step;
                }
                out.wingbeat_phase[k] = s.wingbeat_phase;
                out.n_steps += 1;
            }
            if let Some(sn) = self.sensilla.as_mut() {
                // The sensilla and the decoder are built from the same haltere parameters
                // (`new`, `with_haltere_params`): the decoder's force is the sensilla's strain.
                let known = self
                    .halteres
                    .as_ref()
                    .and_then(|h| h.normal_force_at(s.step));
                sn.step_with_strain(s, record.wingbeat_frequency_hz, known, out);
            }
        }
        for r in &requests[next..] {
            self.emit(record, r, out);
        }
    }

    /// Replaces the last sample ingested by `s` (of the same step), as if the body had been
    /// in that state: the true attitude and rates are read from it, the kind's own attitude
    /// turns with the true one (its error, the memory of the integral, is kept) and the own
    /// rate is the true rate. For shooting methods, which perturb the body state at a record
    /// boundary. Kind `halteres`: the own rate is left as it was (it is the decoder's, part of
    /// the memory [`SensorStage::memory`] exports and [`SensorStage::set_memory`] imports).
    /// Refused for a low-passed gyro (its filter state is not exported) or a stage that draws
    /// noise.
    pub fn rebase_last_sample(&mut self, s: &BodySample) -> Result<(), String> {
        let halteres = self.cfg.kind == SensorKind::Halteres;
        if self.cfg.lowpass_hz.is_some() && !halteres {
            return Err("a low-passed gyro remembers its filter state".into());
        }
        if self.cfg.rate_noise_rad_s != 0.0 || self.cfg.angle_noise_rad != 0.0 {
            return Err("noisy sensors make the loop aperiodic".into());
        }
        let Some(last) = self.last else {
            return Err("no sample ingested yet".into());
        };
        if last.step != s.step {
            return Err(format!(
                "the last sample is of step {}, not {}",
                last.step, s.step
            ));
        }
        let q_old = sample_attitude(&last);
        let q_new = sample_attitude(s);
        self.q_own = (q_new * (q_old.inverse() * self.q_own)).normalize();
        if !halteres {
            self.omega_own = DVec3::from_array(s.omega_body_rad_s);
        }
        self.last = Some(*s);
        Ok(())
    }

    fn ingest(&mut self, s: &BodySample, record: &IntervalRecord) {
        let f_hz = record.wingbeat_frequency_hz;
        let dt = record.dt_s;
        let q_true = sample_attitude(s);
        let omega_true = DVec3::from_array(s.omega_body_rad_s);
        let new_own = match self.cfg.kind {
            SensorKind::Gyro => match (self.cfg.lowpass_hz, self.last) {
                (Some(fc), Some(_)) => {
                    let alpha = 1.0 - (-std::f64::consts::TAU * fc * dt).exp();
                    self.omega_own + (omega_true - self.omega_own) * alpha
                }
                _ => omega_true,
            },
            SensorKind::Halteres => {
                let h = self.halteres.as_mut();
                match h {
                    Some(h) => {
                        h.push(s, f_hz, dt);
                        // Refresh the rate that drives the attitude integral eight times per
                        // haltere cycle (each refresh fits a whole cycle).
                        let stride = (h.window_steps() / 8).max(1) as u64;
                        if s.step.is_multiple_of(stride) {
                            match h.decode_with_leads(self.lead, self.lateral_lead) {
                                Some(d) => {
                                    let raw = crate::attitude::omega_from_rates(
                                        d.pitch_rad_s,
                                        d.roll_rad_s,
                                        d.yaw_rad_s,
                                    );
                                    let moved = h.mean_body_rate().unwrap_or(DVec3::ZERO);
                                    self.adapt(raw, moved, s.t_s, f_hz)
                                }
                                None => self.omega_own,
                            }
                        } else {
                            self.omega_own
                        }
                    }
                    None => DVec3::ZERO,
                }
            }
            SensorKind::Attitude => omega_true,
        };
        match self.last {
            None => {
                self.q_own = q_true;
                self.z0_m = s.position_m[2];
            }
            Some(prev) => {
                let step_dt = s.t_s - prev.t_s;
                if self.cfg.kind != SensorKind::Attitude {
                    // Trapezoid rule on the kind's own rate (both ends are at or before `s`).
                    let om = (self.omega_own + new_own) * 0.5;
                    self.q_own = integrate_body_rate(self.q_own, om, step_dt);
                    if self.leak_wb > 0.0 || self.roll_leak_wb > 0.0 {
                        // Pitch and roll relax towards hover; the heading is left alone.
                        let relax = |tau: f64| match tau > 0.0 {
                            true => 1.0 - (-step_dt * f_hz / tau).exp(),
                            false => 0.0,
                        };
                        let k = relax(self.leak_wb);
                        let kr = match self.roll_leak_wb == self.leak_wb {
                            true => k,
                            false => relax(self.roll_leak_wb),
                        };
                        let (p, r, y) = self.heading_own.angles(self.q_own);
                        let p = p + wrap_pi(record.reference_pitch_rad - p) * k;
                        self.q_own = from_euler_angles(p, r - r * kr, y);
                    }
                }
            }
        }
        self.omega_own = new_own;
        self.heading_true.update(q_true);
        self.heading_own.update(self.q_own);
        self.last = Some(*s);
    }

    /// The decoded rate `raw` at `t_s` with the steady-flight reading taken off: the first
    /// rate read less `moved`, the rotation the body made over that reading's window (see the
    /// module docs, step 1), held, or followed by a first-order low-pass when adaptation is on.
    fn adapt(&mut self, raw: DVec3, moved: DVec3, t_s: f64, f_hz: f64) -> DVec3 {
        if !self.cancel {
            return raw;
        }
        let b = match self.baseline {
            // Roll and yaw from the calibrated hover, when there is one; pitch by the
            // first-wingbeat rule (the module docs, step 1).
            None => match self.hover_reading {
                Some(h) => DVec3::new(h.x, (raw - moved).y, h.z),
                None => raw - moved,
            },
            Some((b, t0)) if self.adapt_wb > 0.0 => {
                let k = 1.0 - (-(t_s - t0) * f_hz / self.adapt_wb).exp();
                b + (raw - b) * k
            }
            Some((b, _)) => b,
        };
        self.baseline = Some((b, t_s));
        raw - b
    }

    fn emit(
        &mut self,
        record: &IntervalRecord,
        r: &MeasurementRequest,
        out: &mut MeasurementBatch,
    ) {
        let n = out.n as usize;
        if n >= MAX_MEASUREMENTS_PER_INTERVAL {
            debug_assert!(false, "more measurements than a batch holds");
            return;
        }
        let mut a = [0.0; N_AFFERENTS];
        let sample_step = match self.last {
            None => r.sample_step,
            Some(s) => {
                self.fill(&s, record, &mut a);
                s.step
            }
        };
        // Always draw the six numbers, so the noise of measurement m does not depend on the
        // kind or on which noise levels are zero.
        let mut z = [0.0; 6];
        for zi in z.iter_mut() {
            *zi = self.noise.next_normal();
        }
        if self.last.is_some() {
            let rn = self.cfg.rate_noise_rad_s;
            let an = self.cfg.angle_noise_rad;
            a[Afferent::RollRate.slot()] += rn * z[0];
            a[Afferent::PitchRate.slot()] += rn * z[1];
            a[Afferent::YawRate.slot()] += rn * z[2];
            a[Afferent::Roll.slot()] += an * z[3];
            a[Afferent::Pitch.slot()] += an * z[4];
            a[Afferent::Yaw.slot()] += an * z[5];
        }
        out.items[n] = Measurement {
            index: r.index,
            sample_step,
            t_s: r.t_wb / record.wingbeat_frequency_hz,
            afferents: a,
        };
        out.n += 1;
    }

    fn fill(&self, s: &BodySample, record: &IntervalRecord, a: &mut [f64; N_AFFERENTS]) {
        let q_true = sample_attitude(s);
        let omega_true = DVec3::from_array(s.omega_body_rad_s);
        let (rates, angles) = match self.cfg.kind {
            SensorKind::Attitude => {
                let (p, r, _) = self.heading_true.branch().angles(q_true);
                (
                    rates_from_omega(omega_true),
                    (p, r, self.heading_true.get()),
                )
            }
            SensorKind::Gyro | SensorKind::Halteres => {
                let omega = match self
                    .halteres
                    .as_ref()
                    .and_then(|h| h.decode_with_leads(self.lead, self.lateral_lead))
                {
                    Some(d) => {
                        let raw = crate::attitude::omega_from_rates(
                            d.pitch_rad_s,
                            d.roll_rad_s,
                            d.yaw_rad_s,
                        );
                        match (self.cancel, self.baseline) {
                            (false, _) => raw,
                            (true, Some((b, _))) => raw - b,
                            // The steady-flight reading is taken at the next refresh; until
                            // then the rate slots stay as they were (zero).
                            (true, None) => self.omega_own,
                        }
                    }
                    None => self.omega_own,
                };
                let (p, r, _) = self.heading_own.branch().angles(self.q_own);
                (rates_from_omega(omega), (p, r, self.heading_own.get()))
            }
        };
        a[Afferent::PitchRate.slot()] = rates.0;
        a[Afferent::RollRate.slot()] = rates.1;
        a[Afferent::YawRate.slot()] = rates.2;
        a[Afferent::Pitch.slot()] = wrap_pi(angles.0 - record.reference_pitch_rad);
        a[Afferent::Roll.slot()] = angles.1;
        a[Afferent::Yaw.slot()] = angles.2;
        let heading = self.heading_true.branch().yaw(q_true);
        let (sh, ch) = heading.sin_cos();
        let [vx, vy, vz] = s.velocity_m_s;
        a[Afferent::Altitude.slot()] = s.position_m[2] - self.z0_m;
        a[Afferent::VerticalVelocity.slot()] = vz;
        a[Afferent::ForwardVelocity.slot()] = ch * vx + sh * vy;
        a[Afferent::LateralVelocity.slot()] = -sh * vx + ch * vy;
    }
}

mod memory;

fn sample_attitude(s: &BodySample) -> DQuat {
    let [w, x, y, z] = s.quaternion_wxyz;
    DQuat::from_xyzw(x, y, z, w).normalize()
}

/// The sensor stage with the schedule and its messages' framing: what both the process and the
/// twin loop drive.
#[derive(Debug, Clone)]
pub struct ScheduledSensors {
    pub stage: SensorStage,
    pub schedule: Schedule,
    pub run_id: u64,
    pub instance_id: u64,
    requests: Vec<MeasurementRequest>,
    sequence: u64,
}

impl ScheduledSensors {
    pub fn from_table(
        table: &toml::Table,
        base_dir: &std::path::Path,
        run_id: u64,
        instance_id: u64,
    ) -> anyhow::Result<Self> {
        let cfg: SensorsConfig = section(table, "sensors")?;
        let schedule = Schedule::new(&section::<ScheduleConfig>(table, "schedule")?)?;
        let mut stage = SensorStage::new(&cfg, base_dir)?;
        if stage.wants_efference() {
            // Calibrated on the scenario's own body: the same bits in the sensor process and
            // in the in-process twin (a deterministic function of the scenario).
            let setup = sim::process::SimSettings::from_table(table, base_dir)?.setup;
            let params = cfg.haltere_params(base_dir)?;
            let cal = crate::efference::calibrate(
                &setup,
                &params,
                cfg.lowpass_hz,
                (stage.lead, stage.lateral_lead),
            )
            .map_err(|e| anyhow::anyhow!("sensors.efference_copy: calibration flight: {e}"))?;
            stage.set_efference(
                Some(cal.map),
                Some(DVec3::from_array(cal.hover_reading_rad_s)),
            );
        }
        Ok(Self {
            stage,
            schedule,
            run_id,
            instance_id,
            requests: Vec::with_capacity(64),
            sequence: 0,
        })
    }
}

impl Answer<IntervalRecord> for ScheduledSensors {
    type Output = MeasurementBatch;
    type Error = protocol::header::HeaderError;

    /// Answers one record with its interval's measurements.
    fn answer(
        &mut self,
        rec: &IntervalRecord,
        out: &mut MeasurementBatch,
    ) -> Result<(), protocol::header::HeaderError> {
        rec.header.check(self.run_id)?;
        let k = rec.header.interval;
        // The exchange starts at the record's first sample; where it ends, and so which
        // measurements it publishes, the schedule says.
        let start = if rec.n_samples > 0 {
            rec.samples[0].step
        } else {
            0
        };
        let exchange = protocol::schedule::Exchange {
            index: k,
            start_step: start,
            end_step: self.schedule.exchange_end(k, start),
        };
        self.requests.clear();
        self.requests.extend(self.schedule.requests_in(&exchange));
        out.header = Header::new(
            self.run_id,
            self.instance_id,
            k,
            rec.header.sim_time_ns,
            self.sequence,
        );
        self.sequence += 1;
        out.n = 0;
        out.n_steps = 0;
        out.n_spikes = 0;
        out.dropped_spikes = 0;
        self.stage.process(rec, &self.requests, out);
        Ok(())
    }
}
