//! Basis wingstrokes by regression (docs/design.md §4; the multi-level fly model's "basis set of
//! wingstrokes that produce forces and torques in the principal directions").
//!
//! A basis mode is a wingstroke change per unit of one principal component — pitch, roll or yaw
//! torque (N m) or vertical or forward force (N) — written as Legendre series per wing and
//! angle, so the sim drives it like any other mode: wingstroke = trimmed baseline +
//! sum of amplitude x mode.
//!
//! ## How the fit works
//! 1. The baseline is the trimmed hover ([`crate::trim_hover`] with its default options: the
//!    same baseline the free flight starts from), held at its hover pitch.
//! 2. Random perturbations: for each wing and angle (stroke, deviation, wing pitch), Legendre
//!    coefficients `c_n` drawn uniformly in `[-s_n, s_n]` with `s_n` decaying as `2^(-n/2)`
//!    and summing to the angle's bound (so the change stays within the bound before the
//!    projection), then projected onto the C2-periodic subspace
//!    ([`LegendreSeries::periodic`]). Each draw is evaluated four times: `x`, `-x`, its mirror
//!    image (wings swapped) and `-mirror`. The antithetic pair cancels every even-order
//!    term of the response exactly, so the regression sees the linear part plus third-order
//!    terms only; the mirror pair keeps the fit as left-right symmetric as the fly.
//! 3. Each perturbation's wingbeat-mean force and torque, body held fixed
//!    ([`tethered_average`]), as six components: pitch torque `-T_y`, roll torque `T_x`,
//!    yaw torque `T_z` (body frame, about the centre of mass), vertical force `F_z`, forward
//!    force `F_x`, lateral force `F_y` (world frame, heading along body x).
//! 4. Ridge regression of the (odd part of the) response on the perturbation's coordinates in
//!    the C2 subspace, coordinates scaled to unit variance and responses to the weight `W`
//!    (forces) or `W R` (torques, `R` the wing length); the ridge `lambda` is chosen by 5-fold
//!    cross-validation over a fixed grid and reported with the cross-validated error of every
//!    grid point.
//! 5. The mode for component `i` is the smallest change (in the scaled coordinates, i.e.
//!    weighted by how widely each direction was sampled) whose fitted response is one unit of
//!    `i` and zero of the other five, lateral force included: `b_i = G^T (G G^T)^-1 e_i`.
//! 6. The fitted modes are then checked with the physics ([`check_basis`]): each applied alone
//!    at a small amplitude, and swept in amplitude for the linearity limit.
//!
//! Determinism: the generator is xoshiro256** seeded by splitmix64 ([`protocol::rng`]),
//! the linear algebra is sequential, and the JSON writer prints shortest round-trip floats, so
//! one seed gives the same file, bit for bit, within one build.

use crate::aero::AeroOptions;
use crate::fly::Fly;
use crate::kinematics::{Kinematics, ModeSet, ModeShape, LEFT, RIGHT};
use crate::legendre::LegendreSeries;
use crate::tethered::{tethered_average, TetheredOptions, TetheredResult};
use crate::trim::{trim_hover, TrimOptions};
use crate::SimError;
use nalgebra::{DMatrix, DVector};
use protocol::modes::{Mode, MAX_MODES};
use protocol::rng::Xoshiro256;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The `format` field of a basis file.
pub const FORMAT: &str = "flyloop-basis";
/// The current format version.
pub const VERSION: u32 = 1;

/// The five principal components a basis drives, in mode-slot order.
pub const TARGETS: [Mode; 5] = [
    Mode::BasisPitchTorque,
    Mode::BasisRollTorque,
    Mode::BasisYawTorque,
    Mode::BasisVerticalForce,
    Mode::BasisForwardForce,
];

/// Names of the six measured components: the five targets and the lateral force.
pub const COMPONENTS: [&str; 6] = [
    "pitch_torque",
    "roll_torque",
    "yaw_torque",
    "vertical_force",
    "forward_force",
    "lateral_force",
];

/// Angle names of a wing, in [`ModeShape::curves`] order.
pub const ANGLES: [&str; 3] = ["stroke", "deviation", "pitch"];

/// The six components of a tethered mean: pitch torque (`-T_y`), roll torque (`T_x`), yaw
/// torque (`T_z`), body frame, N m; vertical (`F_z`), forward (`F_x`) and lateral (`F_y`)
/// force, world frame, N.
pub fn components(r: &TetheredResult) -> [f64; 6] {
    let t = r.mean_torque_body_nm;
    let f = r.mean_force_world_n;
    [-t[1], t[0], t[2], f[2], f[0], f[1]]
}

/// Reference scales of the six components: `W R` for torques, `W` for forces.
pub fn reference_scales(fly: &Fly) -> [f64; 6] {
    let w = fly.weight_n();
    let wr = w * fly.wing.length_m;
    [wr, wr, wr, w, w, w]
}

// ---------------------------------------------------------------------------------------------
// The file.

/// One wing's curves of a mode: Legendre coefficients (`c[n]` multiplies `P_n` over one
/// wingbeat, `x = -1` at the dorsal reversal), radians per unit amplitude; absent: no change.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WingCurves {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stroke: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deviation: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pitch: Option<Vec<f64>>,
}

impl WingCurves {
    fn get(&self, k: usize) -> &Option<Vec<f64>> {
        match k {
            0 => &self.stroke,
            1 => &self.deviation,
            _ => &self.pitch,
        }
    }

    fn set(&mut self, k: usize, v: Option<Vec<f64>>) {
        match k {
            0 => self.stroke = v,
            1 => self.deviation = v,
            _ => self.pitch = v,
        }
    }
}

/// What a mode was measured to produce (written by the fit; informative when reading).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModeCheck {
    /// Mode name.
    pub mode: String,
    /// Amplitude of the check, in the mode's unit.
    pub amplitude: f64,
    /// The six components per unit amplitude (see [`COMPONENTS`]); N m or N per unit.
    pub per_unit: [f64; 6],
    /// `|produced / intended - 1|` of the intended component (basis targets only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain_error: Option<f64>,
    /// Largest unintended component among the other four targets relative to the intended
    /// one, both scaled by their reference (`W R` or `W`).
    pub max_cross_talk: f64,
    /// The component it is in [`COMPONENTS`].
    pub max_cross_talk_into: String,
    /// Lateral force relative to the intended component (scaled as above); not a target.
    pub lateral_cross_talk: f64,
    /// Largest amplitude of the sweep (both signs) up to which the intended component stays
    /// within 5% of linear, in the mode's unit and as a fraction of `W R` or `W`.
    pub linear_up_to: f64,
    pub linear_up_to_reference: f64,
    /// The sweep: `[amplitude / reference, relative deviation from linear]`, both signs.
    pub linearity: Vec<[f64; 2]>,
}

/// How a basis was fitted and what it does, as written by the fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitReport {
    pub seed: u64,
    /// Tethered evaluations (a multiple of 4: each draw, its negative and both mirrors).
    pub samples: usize,
    /// Legendre degree of each perturbation.
    pub degree: usize,
    /// Peak bound of each angle's perturbation (stroke, deviation, pitch) before the C2
    /// projection, deg.
    pub bounds_deg: [f64; 3],
    pub tethered_samples_per_wingbeat: u32,
    pub blades_per_wing: u32,
    /// Regression unknowns per component (coordinates of the C2 subspace, both wings).
    pub unknowns: usize,
    /// The chosen ridge parameter (on unit-variance coordinates) and the cross-validated
    /// mean squared error (responses in units of `W R` or `W`) of every grid point.
    pub ridge_lambda: f64,
    pub ridge_cv: Vec<[f64; 2]>,
    /// Coefficient of determination per component ([`COMPONENTS`]): the linear model (baseline
    /// plus fitted slope) against every tethered sample, even-order terms included.
    pub r2: [f64; 6],
    /// The same for the odd part only (`(y(x) - y(-x)) / 2`), what the regression fits.
    pub r2_odd: [f64; 6],
    /// Measured with the physics after the fit: rows the five modes, columns the six
    /// components, each per unit amplitude and scaled by references so that the intended
    /// entry is the gain (1 is perfect) and the rest are cross-talk fractions.
    pub cross_talk: Vec<[f64; 6]>,
    pub checks: Vec<ModeCheck>,
}

/// One mode of a basis file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BasisMode {
    /// A mode name of the protocol (`basis_pitch_torque`, ...; any mode name is accepted).
    pub name: String,
    /// Unit of one unit of amplitude; checked against the protocol's if given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unit: Option<String>,
    #[serde(default)]
    pub right: WingCurves,
    #[serde(default)]
    pub left: WingCurves,
}

/// A basis file: modes as Legendre coefficients per wing and angle (JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BasisFile {
    /// Always [`FORMAT`].
    pub format: String,
    /// [`VERSION`].
    pub version: u32,
    /// Free text: what this basis is and how to regenerate it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub header: Vec<String>,
    /// The fly it was fitted for (preset name or file), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fly: Option<String>,
    /// Baseline wingbeat frequency and hover body pitch of the fit, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frequency_hz: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub body_pitch_deg: Option<f64>,
    pub modes: Vec<BasisMode>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit: Option<FitReport>,
}

/// Largest C2 correction (coefficient norm, rad per unit, relative to the curve's norm) a
/// hand-written mode may need before it is refused as not periodic.
pub const MAX_RELATIVE_C2_CORRECTION: f64 = 1e-3;

impl BasisFile {
    pub fn from_json_str(text: &str, what: &str) -> Result<Self, SimError> {
        let f: BasisFile = serde_json::from_str(text).map_err(|e| SimError::Parse {
            what: what.to_string(),
            message: e.to_string(),
        })?;
        if f.format != FORMAT {
            return Err(SimError::invalid(
                what,
                format!("format is {:?}, expected {FORMAT:?}", f.format),
            ));
        }
        if f.version != VERSION {
            return Err(SimError::invalid(
                what,
                format!(
                    "version {} is not supported (this build reads {VERSION})",
                    f.version
                ),
            ));
        }
        f.mode_shapes(what)?;
        Ok(f)
    }

    pub fn load(path: &Path) -> Result<Self, SimError> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_json_str(&text, &path.display().to_string())
    }

    /// Pretty JSON with a trailing newline.
    pub fn to_json_string(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).unwrap_or_default();
        s.push('\n');
        s
    }

    pub fn write(&self, path: &Path) -> Result<(), SimError> {
        std::fs::write(path, self.to_json_string()).map_err(|source| SimError::Write {
            path: path.to_path_buf(),
            source,
        })
    }

    /// The modes as the sim drives them. Each curve is projected onto the C2-periodic
    /// subspace; one that needs more than [`MAX_RELATIVE_C2_CORRECTION`] of its size to get
    /// there is refused (a hand-written mode whose ends do not meet would jerk the wings at
    /// every wingbeat boundary).
    pub fn mode_shapes(&self, what: &str) -> Result<Vec<ModeShape>, SimError> {
        let mut out: Vec<ModeShape> = Vec::new();
        for m in &self.modes {
            let mode = Mode::from_name(&m.name).ok_or_else(|| {
                SimError::invalid(
                    what,
                    format!(
                        "unknown mode {:?} (known: {})",
                        m.name,
                        Mode::names().join(", ")
                    ),
                )
            })?;
            if let Some(u) = &m.unit {
                if u != mode.unit() {
                    return Err(SimError::invalid(
                        what,
                        format!(
                            "mode {} has unit {u:?}, the protocol's is {:?}",
                            m.name,
                            mode.unit()
                        ),
                    ));
                }
            }
            if out.iter().any(|s| s.slot == mode.slot()) {
                return Err(SimError::invalid(
                    what,
                    format!("mode {} is given twice", m.name),
                ));
            }
            let mut curves: [[Option<LegendreSeries>; 3]; 2] = Default::default();
            for (w, wing) in [&m.right, &m.left].into_iter().enumerate() {
                for (k, slot) in curves[w].iter_mut().enumerate() {
                    let Some(c) = wing.get(k) else { continue };
                    let label = format!(
                        "mode {} {} wing {}",
                        m.name,
                        ["right", "left"][w],
                        ANGLES[k]
                    );
                    if c.is_empty() || !c.iter().all(|v| v.is_finite()) {
                        return Err(SimError::invalid(
                            what,
                            format!("{label}: needs at least one finite coefficient"),
                        ));
                    }
                    let norm = c.iter().map(|v| v * v).sum::<f64>().sqrt();
                    let (series, change) = LegendreSeries::periodic(c.clone());
                    if change > MAX_RELATIVE_C2_CORRECTION * norm {
                        return Err(SimError::invalid(
                            what,
                            format!(
                                "{label}: value, rate and acceleration do not match across the \
                                 wingbeat boundary (the nearest C2-periodic series differs by \
                                 {:.2e} of the coefficients' norm)",
                                change / norm.max(f64::MIN_POSITIVE)
                            ),
                        ));
                    }
                    *slot = Some(series);
                }
            }
            out.push(ModeShape {
                slot: mode.slot(),
                curves,
            });
        }
        Ok(out)
    }
}

// ---------------------------------------------------------------------------------------------
// The fit.

/// Settings of a fit.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    pub seed: u64,
    /// Tethered evaluations; rounded down to a multiple of 4 (at least 8 draws' worth).
    pub samples: usize,
    /// Legendre degree of each perturbation curve (at least 3; the C2 conditions take 3 of the
    /// `degree + 1` coefficients).
    pub degree: usize,
    /// Peak bound of the stroke, deviation and wing-pitch perturbations, deg; 0 leaves that
    /// angle out. A few degrees: the corrective changes of flies are of this size (a few
    /// degrees of stroke-amplitude asymmetry for roll, Beatus, Guckenheimer and Cohen 2015; of
    /// stroke offset for pitch, Ristroph et al. 2013). The default perturbs the stroke only:
    /// with this crate's quasi-steady forces the wingbeat-mean force is not a smooth function
    /// of deviation and wing pitch near the baseline (the lift of the Dickinson, Lehmann and
    /// Sane fit does not vanish at 0 and 90 deg, and the rotational force follows the sign of
    /// the chordwise flow, so both jump where the chordwise flow reverses near stroke
    /// reversal, and a change of wing pitch moves those instants). A fit through them sees the
    /// jumps as noise (R^2 about 0.95 instead of 0.99999) and its modes miss their gains by
    /// 10-20% at small amplitude; the stroke alone gives five independent directions.
    pub bounds_deg: [f64; 3],
    pub samples_per_wingbeat: u32,
    pub blades_per_wing: u32,
    /// Run [`check_basis`] after the fit and store it in the report.
    pub check: bool,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            seed: 1,
            samples: 400,
            degree: 7,
            bounds_deg: [3.0, 0.0, 0.0],
            samples_per_wingbeat: 200,
            blades_per_wing: 10,
            check: true,
        }
    }
}

/// A hover baseline: the trimmed kinematics and the body pitch it is held at.
#[derive(Debug, Clone, PartialEq)]
pub struct Baseline {
    pub kinematics: Kinematics,
    pub body_pitch_rad: f64,
}

impl Baseline {
    /// The trimmed hover of `fly`, exactly as [`crate::FlightSim::new`] computes it.
    pub fn trimmed(fly: &Fly, aero: &AeroOptions) -> Result<Self, SimError> {
        let t = trim_hover(fly, aero, &TrimOptions::default())?;
        Ok(Self {
            kinematics: t.kinematics,
            body_pitch_rad: t.body_pitch_rad,
        })
    }
}

/// Orthonormal basis (columns) of the C2-periodic coefficient subspace of a degree-`degree`
/// series: the periodic projection of each unit vector, Gram-Schmidt in order of degree.
fn c2_subspace(degree: usize) -> DMatrix<f64> {
    let n = degree + 1;
    let mut cols: Vec<DVector<f64>> = Vec::new();
    for j in 0..n {
        let mut e = vec![0.0; n];
        e[j] = 1.0;
        let (p, _) = LegendreSeries::periodic(e);
        let mut v = DVector::from_vec(p.coefficients().to_vec());
        for _ in 0..2 {
            for c in &cols {
                let d = c.dot(&v);
                v -= c * d;
            }
        }
        let norm = v.norm();
        if norm > 1e-8 {
            cols.push(v / norm);
        }
    }
    DMatrix::from_columns(&cols)
}

/// A perturbation: coefficients `[wing][angle]`, each of `degree + 1`.
type Perturbation = [[Vec<f64>; 3]; 2];

fn mode_set_of(p: &Perturbation, slot: usize) -> ModeSet {
    let mut set = ModeSet::empty();
    let curves = [0, 1].map(|w| {
        [0, 1, 2].map(|k| {
            if p[w][k].iter().all(|c| *c == 0.0) {
                None
            } else {
                Some(LegendreSeries::raw(p[w][k].clone()))
            }
        })
    });
    set.insert(ModeShape { slot, curves });
    set
}

/// Tethered components of `baseline` plus `amplitude` times the modes in `set` at `slot`.
fn respond(
    fly: &Fly,
    baseline: &Baseline,
    aero: &AeroOptions,
    spw: u32,
    blades: u32,
    set: Option<(&ModeSet, usize, f64)>,
) -> [f64; 6] {
    let modes = set.map(|(s, slot, a)| {
        let mut amps = [0.0; MAX_MODES];
        amps[slot] = a;
        (s.clone(), amps)
    });
    let opts = TetheredOptions {
        body_pitch_rad: baseline.body_pitch_rad,
        samples_per_wingbeat: spw,
        blades_per_wing: blades,
        keep_series: false,
        modes,
    };
    components(&tethered_average(fly, &baseline.kinematics, aero, &opts))
}

/// Ridge solution `(A^T A + lambda n I)^-1 A^T Y`.
fn ridge(a: &DMatrix<f64>, y: &DMatrix<f64>, lambda: f64) -> Option<DMatrix<f64>> {
    let n = a.nrows() as f64;
    let mut ata = a.transpose() * a;
    for i in 0..ata.nrows() {
        ata[(i, i)] += lambda * n;
    }
    let aty = a.transpose() * y;
    ata.cholesky().map(|c| c.solve(&aty))
}

/// The ridge grid (on unit-variance coordinates).
const LAMBDAS: [f64; 9] = [0.0, 1e-6, 1e-5, 1e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1];
const FOLDS: usize = 5;

/// Fits a basis for `fly` about `baseline` (see the module docs). `fly_label` is written into
/// the file.
pub fn fit_basis(
    fly: &Fly,
    fly_label: &str,
    baseline: &Baseline,
    aero: &AeroOptions,
    opts: &FitOptions,
) -> Result<BasisFile, SimError> {
    check_fit_options(opts)?;
    let q = c2_subspace(opts.degree);
    // Active angles: those with a non-zero bound.
    let active: Vec<usize> = (0..3).filter(|k| opts.bounds_deg[*k] > 0.0).collect();
    let unknowns = 2 * active.len() * q.ncols();
    let draws = opts.samples / 4;
    check_sample_count(opts.samples, draws, unknowns)?;
    let (spw, blades) = (
        opts.samples_per_wingbeat.max(4),
        opts.blades_per_wing.max(1),
    );
    let scales = reference_scales(fly);
    let y0 = respond(fly, baseline, aero, spw, blades, None);
    let tethered = Tethered {
        fly,
        baseline,
        aero,
        spw,
        blades,
    };
    let rows = draw_rows(&tethered, opts, &q, &active, &scales);
    let regression = Regression::new(&rows, unknowns);
    let (lambda, cv) = choose_ridge(&regression.a, &regression.y);
    let g_t = ridge(&regression.a, &regression.y, lambda).ok_or_else(|| {
        SimError::invalid("basis regression", "the normal equations are singular")
    })?; // unknowns x 6, scaled responses per unit-variance coordinate
    let g = g_t.transpose(); // 6 x unknowns
    let (r2, r2_odd) = goodness_of_fit(&regression, &rows, &g_t, &g, &y0, &scales);
    let modes = modes_of_fit(&g, &regression.sigma, &q, &active, &scales)?;
    let samples = 4 * draws;
    let mut file = BasisFile {
        format: FORMAT.to_string(),
        version: VERSION,
        header: vec![
            format!(
                "Basis wingstrokes of fly '{fly_label}', fitted by regression on {samples} \
                 tethered wingstrokes about its trimmed hover (seed {}).",
                opts.seed
            ),
            "Each mode: Legendre coefficients (P_0 first, x = -1 at the dorsal stroke \
             reversal) per wing and angle, rad per unit amplitude (N m for torques, N for \
             forces)."
                .to_string(),
        ],
        fly: Some(fly_label.to_string()),
        frequency_hz: Some(baseline.kinematics.frequency_hz),
        body_pitch_deg: Some(baseline.body_pitch_rad.to_degrees()),
        modes,
        fit: Some(FitReport {
            seed: opts.seed,
            samples,
            degree: opts.degree,
            bounds_deg: opts.bounds_deg,
            tethered_samples_per_wingbeat: spw,
            blades_per_wing: blades,
            unknowns,
            ridge_lambda: lambda,
            ridge_cv: cv,
            r2,
            r2_odd,
            cross_talk: Vec::new(),
            checks: Vec::new(),
        }),
    };
    if opts.check {
        attach_checks(&tethered, &mut file, &scales)?;
    }
    Ok(file)
}

/// The fly, hover and aerodynamics the tethered wingstrokes of a fit are flown with.
struct Tethered<'a> {
    fly: &'a Fly,
    baseline: &'a Baseline,
    aero: &'a AeroOptions,
    /// Samples per wingbeat of each tethered average.
    spw: u32,
    blades: u32,
}

/// Refuses a degree or perturbation bounds a fit cannot use.
fn check_fit_options(opts: &FitOptions) -> Result<(), SimError> {
    if opts.degree < 3 || opts.degree > 40 {
        return Err(SimError::invalid(
            "basis degree",
            format!("must be 3..=40, got {}", opts.degree),
        ));
    }
    if !opts.bounds_deg.iter().all(|b| b.is_finite() && *b >= 0.0)
        || opts.bounds_deg.iter().all(|b| *b == 0.0)
    {
        return Err(SimError::invalid(
            "perturbation bounds",
            format!(
                "must be finite, non-negative and not all zero: {:?}",
                opts.bounds_deg
            ),
        ));
    }
    Ok(())
}

/// Refuses too few samples for the unknowns of the cross-validated regression.
fn check_sample_count(samples: usize, draws: usize, unknowns: usize) -> Result<(), SimError> {
    if 2 * draws * (FOLDS - 1) / FOLDS <= unknowns {
        return Err(SimError::invalid(
            "basis samples",
            format!(
                "{} samples give {} regression rows per fold for {} unknowns; give at least {}",
                samples,
                2 * draws * (FOLDS - 1) / FOLDS,
                unknowns,
                4 * (unknowns * FOLDS / (2 * (FOLDS - 1)) + 2)
            ),
        ));
    }
    Ok(())
}

/// The regression rows of the tethered wingstrokes.
struct Rows {
    /// Subspace coordinates (the unknowns) of each draw and of its mirror image.
    z: Vec<Vec<f64>>,
    /// Odd responses of each row of `z`, per reference unit.
    odd: Vec<[f64; 6]>,
    /// Every sample (each row and its negative) with its response.
    all: Vec<(Vec<f64>, [f64; 6])>,
}

/// Draws `opts.samples / 4` random perturbations and flies each, its negative and both mirror
/// images tethered.
fn draw_rows(
    t: &Tethered,
    opts: &FitOptions,
    q: &DMatrix<f64>,
    active: &[usize],
    scales: &[f64; 6],
) -> Rows {
    let draws = opts.samples / 4;
    let unknowns = 2 * active.len() * q.ncols();
    // Coefficient scales: s_n ~ 2^(-n/2), summing to the bound.
    let weights: Vec<f64> = (0..=opts.degree)
        .map(|n| 0.5f64.powf(n as f64 / 2.0))
        .collect();
    let wsum: f64 = weights.iter().sum();

    let mut rng = Xoshiro256::seed(opts.seed);
    let mut rows = Rows {
        z: Vec::with_capacity(2 * draws),
        odd: Vec::with_capacity(2 * draws),
        all: Vec::with_capacity(4 * draws),
    };
    for _ in 0..draws {
        let mut p: Perturbation = Default::default();
        for wing in p.iter_mut() {
            for (k, curve) in wing.iter_mut().enumerate() {
                let bound = opts.bounds_deg[k].to_radians();
                let raw: Vec<f64> = weights
                    .iter()
                    .map(|w| rng.symmetric() * bound * w / wsum)
                    .collect();
                *curve = if bound > 0.0 {
                    LegendreSeries::periodic(raw).0.coefficients().to_vec()
                } else {
                    vec![0.0; opts.degree + 1]
                };
            }
        }
        let mirror: Perturbation = [p[LEFT].clone(), p[RIGHT].clone()];
        for x in [p, mirror] {
            let set = mode_set_of(&x, 0);
            let (fly, baseline, aero, spw, blades) = (t.fly, t.baseline, t.aero, t.spw, t.blades);
            let yp = respond(fly, baseline, aero, spw, blades, Some((&set, 0, 1.0)));
            let ym = respond(fly, baseline, aero, spw, blades, Some((&set, 0, -1.0)));
            let mut z = Vec::with_capacity(unknowns);
            for wing in &x {
                for &k in active {
                    let c = DVector::from_column_slice(&wing[k]);
                    z.extend((q.transpose() * c).iter());
                }
            }
            let mut odd = [0.0; 6];
            for i in 0..6 {
                odd[i] = 0.5 * (yp[i] - ym[i]) / scales[i];
            }
            let zm: Vec<f64> = z.iter().map(|v| -v).collect();
            rows.all.push((z.clone(), yp));
            rows.all.push((zm, ym));
            rows.z.push(z);
            rows.odd.push(odd);
        }
    }
    rows
}

/// The regression in unit-variance coordinates.
struct Regression {
    /// Standard deviation of each unknown over the rows.
    sigma: Vec<f64>,
    /// Rows x unknowns, in unit-variance coordinates.
    a: DMatrix<f64>,
    /// Rows x 6 odd responses.
    y: DMatrix<f64>,
}

impl Regression {
    fn new(r: &Rows, unknowns: usize) -> Regression {
        let rows = r.z.len();
        // Unit-variance coordinates (the draws are symmetric about zero).
        let sigma: Vec<f64> = (0..unknowns)
            .map(|j| {
                let v = r.z.iter().map(|z| z[j] * z[j]).sum::<f64>() / rows as f64;
                v.sqrt().max(1e-300)
            })
            .collect();
        let a = DMatrix::from_fn(rows, unknowns, |i, j| r.z[i][j] / sigma[j]);
        let y = DMatrix::from_fn(rows, 6, |i, j| r.odd[i][j]);
        Regression { sigma, a, y }
    }
}

/// The ridge parameter of [`LAMBDAS`] with the least cross-validated error, and the error of
/// each, by 5-fold cross-validation; rows of a draw (and its mirror) share a fold.
fn choose_ridge(a: &DMatrix<f64>, y: &DMatrix<f64>) -> (f64, Vec<[f64; 2]>) {
    let rows = a.nrows();
    let mut cv = Vec::new();
    let mut best = (f64::INFINITY, 0.0);
    for &lambda in &LAMBDAS {
        let mut sse = 0.0;
        let mut ok = true;
        for fold in 0..FOLDS {
            let test = |i: usize| (i / 2) % FOLDS == fold;
            let train: Vec<usize> = (0..rows).filter(|i| !test(*i)).collect();
            let held: Vec<usize> = (0..rows).filter(|i| test(*i)).collect();
            let at = a.select_rows(&train);
            let yt = y.select_rows(&train);
            let Some(g) = ridge(&at, &yt, lambda) else {
                ok = false;
                break;
            };
            let pred = a.select_rows(&held) * g;
            sse += (pred - y.select_rows(&held)).norm_squared();
        }
        let mse = if ok {
            sse / (rows * 6) as f64
        } else {
            f64::INFINITY
        };
        cv.push([lambda, mse]);
        if mse < best.0 {
            best = (mse, lambda);
        }
    }
    (best.1, cv)
}

/// R^2 of the fit: (the full linear model against every sample, the odd part).
fn goodness_of_fit(
    reg: &Regression,
    rows: &Rows,
    g_t: &DMatrix<f64>,
    g: &DMatrix<f64>,
    y0: &[f64; 6],
    scales: &[f64; 6],
) -> ([f64; 6], [f64; 6]) {
    let (a, y, sigma) = (&reg.a, &reg.y, &reg.sigma);
    let n_rows = a.nrows();
    let unknowns = a.ncols();
    let all_rows = &rows.all;
    let pred_odd = a * g_t;
    let mut r2_odd = [0.0; 6];
    let mut r2 = [0.0; 6];
    for i in 0..6 {
        let mean = (0..n_rows).map(|r| y[(r, i)]).sum::<f64>() / n_rows as f64;
        let tot: f64 = (0..n_rows).map(|r| (y[(r, i)] - mean).powi(2)).sum();
        let res: f64 = (0..n_rows)
            .map(|r| (y[(r, i)] - pred_odd[(r, i)]).powi(2))
            .sum();
        r2_odd[i] = 1.0 - res / tot.max(f64::MIN_POSITIVE);
        let n_all = all_rows.len() as f64;
        let ys: Vec<f64> = all_rows.iter().map(|(_, yy)| yy[i] / scales[i]).collect();
        let mean_all = ys.iter().sum::<f64>() / n_all;
        let mut tot_all = 0.0;
        let mut res_all = 0.0;
        for ((z, _), yv) in all_rows.iter().zip(&ys) {
            let lin: f64 = (0..unknowns).map(|j| g[(i, j)] * z[j] / sigma[j]).sum();
            let model = y0[i] / scales[i] + lin;
            tot_all += (yv - mean_all).powi(2);
            res_all += (yv - model).powi(2);
        }
        r2[i] = 1.0 - res_all / f64::max(tot_all, f64::MIN_POSITIVE);
    }
    (r2, r2_odd)
}

/// The modes: b_i = G^T (G G^T)^-1 e_i, in unit-variance coordinates and per reference unit,
/// back in Legendre coefficients per wing and active angle.
fn modes_of_fit(
    g: &DMatrix<f64>,
    sigma: &[f64],
    q: &DMatrix<f64>,
    active: &[usize],
    scales: &[f64; 6],
) -> Result<Vec<BasisMode>, SimError> {
    let m = q.ncols();
    let ggt = g * g.transpose();
    let inv = ggt.clone().try_inverse().ok_or_else(|| {
        SimError::invalid(
            "basis regression",
            "the fitted response matrix has rank below 6 (is an angle's bound zero?)",
        )
    })?;
    let mut modes = Vec::new();
    for (i, mode) in TARGETS.iter().enumerate() {
        let mut e = DVector::zeros(6);
        e[i] = 1.0 / scales[i];
        let b = g.transpose() * (&inv * e);
        let mut right = WingCurves::default();
        let mut left = WingCurves::default();
        let mut col = 0;
        for w in 0..2 {
            for &k in active {
                let z = DVector::from_fn(m, |j, _| b[col + j] * sigma[col + j]);
                col += m;
                let c = q * z;
                let coeffs = c.as_slice().to_vec();
                if w == 0 {
                    right.set(k, Some(coeffs));
                } else {
                    left.set(k, Some(coeffs));
                }
            }
        }
        modes.push(BasisMode {
            name: mode.name().to_string(),
            unit: Some(mode.unit().to_string()),
            right,
            left,
        });
    }
    Ok(modes)
}

/// Checks the fitted `file` and writes the checks and the cross-talk matrix into its report.
fn attach_checks(t: &Tethered, file: &mut BasisFile, scales: &[f64; 6]) -> Result<(), SimError> {
    let checks = check_basis(
        t.fly,
        t.baseline,
        t.aero,
        file,
        &CheckOptions {
            samples_per_wingbeat: t.spw,
            blades_per_wing: t.blades,
            ..Default::default()
        },
    )?;
    if let Some(fit) = &mut file.fit {
        fit.cross_talk = checks
            .iter()
            .filter(|c| TARGETS.iter().any(|t| t.name() == c.mode))
            .map(|c| {
                let i = target_index(&c.mode).unwrap_or(0);
                let mut row = [0.0; 6];
                for j in 0..6 {
                    row[j] = c.per_unit[j] * scales[i] / scales[j];
                }
                row
            })
            .collect();
        fit.checks = checks;
    }
    Ok(())
}

fn target_index(name: &str) -> Option<usize> {
    TARGETS.iter().position(|t| t.name() == name)
}

// ---------------------------------------------------------------------------------------------
// The check.

/// How a basis is checked.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckOptions {
    /// Amplitude of the gain and cross-talk check, as a fraction of `W R` (torques) or `W`
    /// (forces).
    pub amplitude_reference: f64,
    /// Linearity sweep amplitudes (fractions of `W R` or `W`), both signs.
    pub sweep_reference: Vec<f64>,
    /// Relative deviation from linear that ends the linear range.
    pub linear_tolerance: f64,
    pub samples_per_wingbeat: u32,
    pub blades_per_wing: u32,
}

impl Default for CheckOptions {
    fn default() -> Self {
        Self {
            amplitude_reference: 0.01,
            sweep_reference: vec![0.025, 0.05, 0.08, 0.1, 0.15, 0.2, 0.3, 0.5, 0.75, 1.0],
            linear_tolerance: 0.05,
            samples_per_wingbeat: 200,
            blades_per_wing: 10,
        }
    }
}

/// What each mode of `basis` produces on `fly` about `baseline`, with the physics: the six
/// components per unit amplitude from `(y(a) - y(0)) / a` at the check amplitude, the gain
/// error and cross-talk, and the linearity sweep. Modes that are not basis targets (a
/// hand-written file may carry any mode) are reported with `gain_error` and cross-talk
/// against their largest component.
pub fn check_basis(
    fly: &Fly,
    baseline: &Baseline,
    aero: &AeroOptions,
    basis: &BasisFile,
    opts: &CheckOptions,
) -> Result<Vec<ModeCheck>, SimError> {
    let shapes = basis.mode_shapes("basis")?;
    let scales = reference_scales(fly);
    let (spw, blades) = (
        opts.samples_per_wingbeat.max(4),
        opts.blades_per_wing.max(1),
    );
    let y0 = respond(fly, baseline, aero, spw, blades, None);
    let mut out = Vec::new();
    for (shape, m) in shapes.iter().zip(&basis.modes) {
        let mut set = ModeSet::empty();
        set.insert(shape.clone());
        let slot = shape.slot;
        let target = target_index(&m.name);
        // Reference of the mode's unit: a target's own; otherwise rad (1).
        let unit_scale = target.map(|i| scales[i]).unwrap_or(1.0);
        let response = |a: f64| {
            let y = respond(fly, baseline, aero, spw, blades, Some((&set, slot, a)));
            let mut d = [0.0; 6];
            for j in 0..6 {
                d[j] = (y[j] - y0[j]) / a;
            }
            d
        };
        let a = opts.amplitude_reference * unit_scale;
        let per_unit = response(a);
        let normalized: Vec<f64> = (0..6).map(|j| per_unit[j] / scales[j]).collect();
        let i = target.unwrap_or_else(|| {
            (0..5)
                .max_by(|x, y| normalized[*x].abs().total_cmp(&normalized[*y].abs()))
                .unwrap_or(0)
        });
        let intended = normalized[i] * unit_scale;
        let gain_error = target.map(|_| (intended - 1.0).abs());
        let (mut ct, mut into) = (0.0, i);
        for j in (0..5).filter(|j| *j != i) {
            let r = (normalized[j] / normalized[i]).abs();
            if r > ct {
                ct = r;
                into = j;
            }
        }
        let lateral = (normalized[5] / normalized[i]).abs();
        // Linearity against the slope at zero (central difference at the check amplitude).
        let slope = {
            let yp = respond(fly, baseline, aero, spw, blades, Some((&set, slot, a)));
            let ym = respond(fly, baseline, aero, spw, blades, Some((&set, slot, -a)));
            (yp[i] - ym[i]) / (2.0 * a)
        };
        let mut sweep = Vec::new();
        let mut linear_up_to = 0.0;
        let mut still = true;
        for &s in &opts.sweep_reference {
            let mut worst: f64 = 0.0;
            for sign in [1.0, -1.0] {
                let amp = sign * s * unit_scale;
                let d = response(amp)[i];
                let dev = (d / slope - 1.0).abs();
                sweep.push([sign * s, dev]);
                worst = worst.max(dev);
            }
            if still && worst <= opts.linear_tolerance {
                linear_up_to = s;
            } else {
                still = false;
            }
        }
        out.push(ModeCheck {
            mode: m.name.clone(),
            amplitude: a,
            per_unit,
            gain_error,
            max_cross_talk: ct,
            max_cross_talk_into: COMPONENTS[into].to_string(),
            lateral_cross_talk: lateral,
            linear_up_to: linear_up_to * unit_scale,
            linear_up_to_reference: linear_up_to,
            linearity: sweep,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subspace_is_c2_and_orthonormal() {
        for degree in [3, 5, 7, 12] {
            let q = c2_subspace(degree);
            assert_eq!(q.ncols(), degree + 1 - 3, "degree {degree}");
            let qtq = q.transpose() * &q;
            assert!((qtq - DMatrix::identity(q.ncols(), q.ncols())).norm() < 1e-12);
            for j in 0..q.ncols() {
                let s = LegendreSeries::raw(q.column(j).as_slice().to_vec());
                let (a, b) = (s.eval_x(-1.0), s.eval_x(1.0));
                for k in 0..3 {
                    assert!((a[k] - b[k]).abs() < 1e-10 * (1.0 + a[k].abs()));
                }
            }
        }
    }

    #[test]
    fn file_round_trips_and_refuses_bad_modes() {
        let f = BasisFile {
            format: FORMAT.into(),
            version: VERSION,
            header: vec!["hand-written".into()],
            fly: None,
            frequency_hz: None,
            body_pitch_deg: None,
            modes: vec![BasisMode {
                name: "basis_pitch_torque".into(),
                unit: Some("N m".into()),
                right: WingCurves {
                    stroke: Some(vec![1e7]),
                    ..Default::default()
                },
                left: WingCurves {
                    stroke: Some(vec![1e7]),
                    ..Default::default()
                },
            }],
            fit: None,
        };
        let text = f.to_json_string();
        let back = BasisFile::from_json_str(&text, "test").unwrap();
        assert_eq!(back, f);
        let shapes = back.mode_shapes("test").unwrap();
        assert_eq!(shapes[0].slot, Mode::BasisPitchTorque.slot());
        // A ramp (P_1 alone) does not meet itself across the boundary.
        let bad = text.replace("10000000.0", "0.0, 1.0");
        assert!(BasisFile::from_json_str(&bad, "test").is_err());
        let bad_unit = text.replace("\"N m\"", "\"N\"");
        assert!(BasisFile::from_json_str(&bad_unit, "test").is_err());
        let bad_name = text.replace("basis_pitch_torque", "warp");
        assert!(BasisFile::from_json_str(&bad_name, "test").is_err());
    }
}
