//! The sim's scenario tables (`[fly]`, `[perturbation]`, `[gusts]`), as every crate names its
//! sections (`*Config`), and the flight setup they make.

use crate::FlightSetup;
use anyhow::{bail, Context};
use protocol::schedule::Schedule;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The `[fly]` section of a scenario: which fly, which kinematics, which aerodynamics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlyConfig {
    /// Preset name (`cornell`, `flybody`, `beatus-flysim`) or a preset file.
    pub preset: String,
    /// A kinematics file (as written by `flyloop trim`); default: trim the preset at start.
    pub kinematics: Option<String>,
    /// Translational coefficients: `dickinson1999` or `plate`.
    pub aero: String,
    /// Aerodynamic terms in use: any of `translational`, `rotational`, `added-mass`.
    pub terms: Vec<String>,
    /// Gravity on (default) or off.
    pub gravity: bool,
    /// A basis file (`flyloop basis fit`, or written by hand) whose modes are added to the
    /// hand-made ones by slot; default: none.
    pub basis: Option<String>,
    /// Where the unperturbed flight starts: `periodic-orbit` (default: the flight's periodic
    /// orbit, found by Newton shooting) or `held-body-mean` (the trimmed pitch with the held
    /// body's mean momenta, slightly off the orbit).
    pub hover_start: String,
}

impl Default for FlyConfig {
    fn default() -> Self {
        Self {
            preset: "cornell".into(),
            kinematics: None,
            aero: "dickinson1999".into(),
            terms: vec![
                "translational".into(),
                "rotational".into(),
                "added-mass".into(),
            ],
            gravity: true,
            basis: None,
            hover_start: "periodic-orbit".into(),
        }
    }
}

/// A torque pulse in the body frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PulseConfig {
    pub start_wingbeats: f64,
    pub duration_wingbeats: f64,
    pub torque_body_nm: [f64; 3],
}

/// The `[perturbation]` section: how the flight is disturbed.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerturbationConfig {
    /// Initial pitch offset from trimmed hover, degrees (nose up positive).
    pub pitch_deg: f64,
    /// Initial roll, degrees (right wing down positive).
    pub roll_deg: f64,
    /// Initial yaw, degrees (nose left positive).
    pub yaw_deg: f64,
    /// Initial body angular velocity, deg/s, body frame.
    pub omega_body_deg_s: [f64; 3],
    /// A torque pulse.
    pub pulse: Option<PulseConfig>,
}

/// The `[gusts]` section: seeded random torque and force pulses on the body. Start times are
/// a Poisson process of `rate_per_wingbeat` (exponential waiting times); each pulse lasts
/// `duration_wingbeats` and holds a constant body-frame torque and force whose components are
/// independent Gaussians of mean zero and the standard deviations given per axis; overlapping
/// pulses add; the force acts at the fly's centre of mass. Rate 0 (the default): no gusts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GustsConfig {
    /// Seed of the gusts' generator (independent of the sensors' noise seed).
    pub seed: u64,
    /// Mean pulses per wingbeat; 0: no gusts.
    pub rate_per_wingbeat: f64,
    /// Duration of every pulse, wingbeats.
    pub duration_wingbeats: f64,
    /// Standard deviation of each torque component [x, y, z], body frame, N m.
    pub torque_sd_body_nm: [f64; 3],
    /// Standard deviation of each force component [x, y, z], body frame, N.
    pub force_sd_body_n: [f64; 3],
}

impl Default for GustsConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            rate_per_wingbeat: 0.0,
            duration_wingbeats: 0.5,
            torque_sd_body_nm: [0.0; 3],
            force_sd_body_n: [0.0; 3],
        }
    }
}

/// The largest standard deviation of a gust pulse's torque component, N m.
pub const GUST_TORQUE_SD_MAX_NM: f64 = 1e-5;
/// The largest standard deviation of a gust pulse's force component, N.
pub const GUST_FORCE_SD_MAX_N: f64 = 1e-3;

impl GustsConfig {
    /// The gusts up to `horizon_wingbeats`, or `None` at rate 0; a bad value is refused with
    /// its field.
    pub fn gusts(&self, horizon_wingbeats: f64) -> anyhow::Result<Option<crate::Gusts>> {
        let r = self.rate_per_wingbeat;
        if !r.is_finite() || !(0.0..=4.0).contains(&r) {
            bail!("gusts.rate_per_wingbeat = {r}: allowed 0 to 4 pulses per wingbeat");
        }
        let d = self.duration_wingbeats;
        if !d.is_finite() || d <= 0.0 || d > 100.0 {
            bail!("gusts.duration_wingbeats = {d}: allowed more than 0, at most 100 wingbeats");
        }
        // The same range, in the same words, as the table of settings gives.
        for (name, v, max, shown, unit) in [
            (
                "torque_sd_body_nm",
                self.torque_sd_body_nm,
                GUST_TORQUE_SD_MAX_NM,
                "1e-5",
                "N m",
            ),
            (
                "force_sd_body_n",
                self.force_sd_body_n,
                GUST_FORCE_SD_MAX_N,
                "0.001",
                "N",
            ),
        ] {
            if v.iter().any(|x| !x.is_finite() || *x < 0.0 || *x > max) {
                bail!("gusts.{name} = {v:?}: out of range; allowed: 3 numbers, each 0 to {shown} ({unit})");
            }
        }
        if r == 0.0 {
            return Ok(None);
        }
        Ok(Some(crate::Gusts {
            seed: self.seed,
            rate_per_wingbeat: r,
            duration_wingbeats: d,
            torque_sd_nm: self.torque_sd_body_nm,
            force_sd_n: self.force_sd_body_n,
            horizon_wingbeats,
        }))
    }
}

fn resolve(base_dir: &Path, p: &str) -> PathBuf {
    let path = Path::new(p);
    if path.is_absolute() {
        path.to_path_buf()
    } else {
        base_dir.join(path)
    }
}

/// Builds the flight setup from the scenario sections.
pub fn flight_setup(
    fly: &FlyConfig,
    pert: &PerturbationConfig,
    schedule: &Schedule,
    base_dir: &Path,
) -> anyhow::Result<FlightSetup> {
    let coefficients = crate::CoefficientSet::parse(&fly.aero).ok_or_else(|| {
        anyhow::anyhow!(
            "fly.aero = {:?}: allowed \"dickinson1999\" or \"plate\"",
            fly.aero
        )
    })?;
    let aero = crate::AeroOptions {
        coefficients,
        ..Default::default()
    }
    .with_terms(&fly.terms.join(","))
    .map_err(|e| anyhow::anyhow!("fly.terms: {e}"))?;
    let hover_start = match fly.hover_start.as_str() {
        "periodic-orbit" => crate::HoverStart::PeriodicOrbit,
        "held-body-mean" => crate::HoverStart::HeldBodyMean,
        other => {
            bail!("fly.hover_start = {other:?}: allowed \"periodic-orbit\" or \"held-body-mean\"")
        }
    };
    let setup = FlightSetup {
        hover_start,
        fly: match crate::FlySpec::parse(&fly.preset) {
            crate::FlySpec::Path(p) => {
                crate::FlySpec::Path(resolve(base_dir, &p.to_string_lossy()))
            }
            named => named,
        },
        kinematics: fly.kinematics.as_deref().map(|k| resolve(base_dir, k)),
        aero,
        gravity: fly.gravity,
        steps_per_wingbeat: schedule.steps_per_wingbeat(),
        blend_wingbeats: schedule.blend_wb,
        initial_pitch_offset_deg: pert.pitch_deg,
        initial_roll_deg: pert.roll_deg,
        initial_yaw_deg: pert.yaw_deg,
        initial_omega_body_rad_s: pert.omega_body_deg_s.map(f64::to_radians),
        torque_pulse: pert.pulse.as_ref().map(|p| crate::TorquePulse {
            start_wingbeats: p.start_wingbeats,
            duration_wingbeats: p.duration_wingbeats,
            torque_body_nm: p.torque_body_nm,
        }),
        extra_modes: match &fly.basis {
            Some(b) => {
                let path = resolve(base_dir, b);
                let what = path.display().to_string();
                crate::basis::BasisFile::load(&path)
                    .and_then(|f| f.mode_shapes(&what))
                    .with_context(|| format!("fly.basis = {b:?}"))?
            }
            None => Vec::new(),
        },
        ..FlightSetup::default()
    };
    for (name, v) in [
        ("pitch_deg", pert.pitch_deg),
        ("roll_deg", pert.roll_deg),
        ("yaw_deg", pert.yaw_deg),
    ] {
        if !v.is_finite() || v.abs() > 180.0 {
            bail!("perturbation.{name} = {v}: allowed -180 to 180 degrees");
        }
    }
    Ok(setup)
}
