//! The efference copy: the haltere reading of the fly's own steering, predicted from the
//! wings' motion and taken off the decoded rates.
//!
//! **Why.** When the wings beat asymmetrically (roll and yaw steering) the body rocks within
//! each wingbeat: the torque of an asymmetric stroke varies along the stroke, so the body's
//! angular acceleration and its rate oscillate at the beat frequency and its harmonics. On the
//! knob the angular acceleration is a force locked to the knob's position and the rate's
//! oscillation a Coriolis force the fit rectifies; both read as a steady rate that follows the
//! steering command, tens of rad/s for the commands a recovery uses
//! (`flight/examples/haltere_budget.rs` measures the terms; docs/guide/sensing.md). A decoder of
//! one normal force per haltere cannot tell that reading from a rotation at any demodulation
//! phase (a phase-locked kernel over 16 harmonics did not), so with a rate gain the loop feeds
//! its own command back as a rate and the fly tumbles.
//!
//! **What.** Reafference that follows the fly's own motor output is what an efference copy
//! cancels (von Holst & Mittelstaedt 1950). The decoder senses, with the knob's forces, the
//! wings' angles in the same window. Biology it rests on: the steering commands that reach the
//! wings also reach the halteres' own steering muscles, which change what the haltere
//! afferents report (Dickerson, de Souza, Huda & Dickinson 2019, Curr Biol, "Flies regulate
//! wing and gaze movements via active control of a dual-function gyroscope"; volume and pages
//! not checked here), so the haltere pathway receives the command. That the fly uses it to
//! take off the predicted reading of its own steering, as here, is an ASSUMPTION built on it,
//! not a finding of that paper. Over each decoding window the decoder reduces the wing angles
//! to three asymmetries
//! ([`WingAsymmetry`]): the stroke amplitude's (the stroke asymmetry's projection on the
//! symmetric stroke waveform, relative to it), the stroke offset's (the asymmetry's mean) and
//! the wing pitch's (its mean), the three ways the hand-made modes steer roll and yaw
//! (`amplitude_asymmetry`, `stroke_offset_right` against `stroke_offset_left`,
//! `wing_pitch_asymmetry`). The prediction is linear in them ([`EfferenceMap`]) and is
//! subtracted from that window's pitch, roll and yaw reading. Mirror-symmetric wings (any
//! pitch-only flight) give asymmetries of exactly zero, and the reading is left bit for bit.
//!
//! **Where the map comes from.** Learned, as an animal could learn the consequences of its own
//! commands by association, on the scenario's own body: [`calibrate`] flies short calibration
//! flights of the scenario's fly from unperturbed hover with one steering mode held at
//! `+-CALIBRATION_COMMAND_RAD`, decodes every whole wingbeat after the first
//! with the decoder alone and fits, by least squares, the reading less the rotation the body
//! really made over the window against the window's asymmetries. The rotation the body made
//! stands for what another sense (vision) tells the learning fly; it is used in the
//! calibration only, never in flight. The calibration is a deterministic function of the
//! scenario (fly, kinematics, aerodynamics, step, haltere file, sensilla filter): the sensor
//! process and the in-process twin compute the same bits.
//!
//! **Switching commands** (`sensors.efference_switching`, off by default). In closed loop the
//! fly's commands change every sensing interval, at the schedule's action times, mostly in the
//! middle of a decoding window, and a whole-window map of held commands misses much of what
//! they add (after a 10-degree roll start, `pd-time-delayed-3axis` left 17 rad/s RMS of its
//! 43 rad/s roll rate wrong, docs/guide/sensing.md). With the option, [`calibrate`] flies,
//! besides the held commands, [`SWITCHING_FLIGHTS`] switching flights per mode whose command
//! changes when the schedule's commands act ([`switching_flight`]), and fits, in each of
//! [`N_PHASE_BINS`] bins of the phase the window ends at, a map on [`EfferenceFeatures`]: the
//! asymmetries over the window's two halves and over the cycle before it (the decoder's drift
//! term compares the window's mean with that cycle's, so the steering there enters the
//! reading). On the switching flights it leaves 1.9 rad/s RMS of roll of 7.2 (the held map
//! 6.0) and 1.6 of yaw of 6.3 (5.9). Its parameters (command size, flights,
//! length, bins, the fit's ridge) are ASSUMPTIONS stated where they are defined.
//!
//! Assumptions (not from a source): the calibration command size
//! ([`CALIBRATION_COMMAND_RAD`]), its length ([`CALIBRATION_WINGBEATS`]), and that the
//! reafference is linear in the three asymmetries over the commands a recovery uses (measured:
//! the amplitude and offset modes within 2% from 0.025 to 0.2 rad, the wing pitch's within
//! 15% from 0.05 to 0.2 rad; the wing pitch's yaw reading falls off past 0.2: docs/guide/sensing.md,
//! "The lateral rates in free flight: what was wrong and the fix"). The sensilla phases the
//! decoder assumes are unchanged: the whole-cycle fit against the knob's velocity references
//! `u_e = theta' cos theta` and `u_z = theta' sin theta` ([`crate::decode`]); the efference copy
//! does not need a second phase or strain direction. The spiking sensilla
//! ([`crate::sensilla`]) read the raw strain, without the copy.

use crate::decode::HalteresSense;
use crate::haltere::HaltereParams;
use protocol::modes::{Mode, MAX_MODES};
use protocol::rng::Xoshiro256;
use protocol::schedule::Schedule;
use sim::{FlightSetup, FlightSim, SimError};

/// Size of the command each calibration flight holds, rad (both signs are flown).
/// ASSUMPTION: about a tenth of the commands' clamp in the shipped three-axis circuits
/// (0.75 rad), within the range where the reading is linear in the command (measured).
pub const CALIBRATION_COMMAND_RAD: f64 = 0.1;

/// Length of each calibration flight, wingbeats: the windows ending at wingbeats 2 to 4 are
/// fitted (the first holds the command's blend). ASSUMPTION: long enough for three windows,
/// short enough that the body has not turned far.
pub const CALIBRATION_WINGBEATS: u32 = 4;

/// Size of the command levels of a switching calibration flight, rad (each level is `+`, `0`
/// or `-` this). ASSUMPTION: of the size of the lateral commands `pd-time-delayed-3axis` gives
/// in its haltere flights (amplitude +-0.025 rad, wing pitch +-0.075 rad: docs/guide/sensing.md).
pub const SWITCHING_COMMAND_RAD: f64 = 0.05;

/// Length of each switching calibration flight, wingbeats (windows from the end of the second
/// wingbeat on are fitted). ASSUMPTION: long enough for some eighty windows per mode, short
/// enough that the unsteered pitch of the hover has not drifted far.
pub const SWITCHING_WINGBEATS: u32 = 12;

/// Switching calibration flights per steering mode (each its own stream of levels).
/// ASSUMPTION, with [`SWITCHING_WINGBEATS`]: enough windows per end-phase bin (about forty per
/// mode) for the nine features.
pub const SWITCHING_FLIGHTS: u64 = 3;

/// The `mode` of a switching flight's windows.
pub const SWITCHING_LABEL: &str = "switching";

/// Seed of the switching flights' command levels (one stream per steering mode).
const SWITCHING_SEED: u64 = 0xEFF_C0B1;

/// The wings' left-right asymmetry over one decoding window.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WingAsymmetry {
    /// Stroke-amplitude asymmetry relative to the stroke's own excursion: the regression
    /// coefficient of `(stroke_R - stroke_L) / 2` on `(stroke_R + stroke_L) / 2` over the
    /// window (an `amplitude_asymmetry` command `a` on a stroke of half-range `A` gives
    /// `a / A`).
    pub amplitude: f64,
    /// The stroke offsets' asymmetry: the window's mean of `(stroke_R - stroke_L) / 2`, rad.
    pub stroke_offset_rad: f64,
    /// The wing pitch's asymmetry: the window's mean of `(pitch_R - pitch_L) / 2`, rad.
    pub wing_pitch_rad: f64,
}

impl WingAsymmetry {
    /// The three asymmetries in order.
    pub fn to_array(self) -> [f64; 3] {
        [self.amplitude, self.stroke_offset_rad, self.wing_pitch_rad]
    }

    /// Mirror-symmetric wings over the window.
    pub fn is_zero(&self) -> bool {
        self.to_array().iter().all(|&x| x == 0.0)
    }
}

/// Number of features of [`EfferenceFeatures`]: three asymmetries over each of the window's
/// two halves and over the cycle before it.
pub const N_FEATURES: usize = 9;

/// Number of bins of the window's end phase the map is fitted in: a window ending at another
/// phase of the stroke weighs its halves' steering differently (the reading is a whole-cycle
/// fit against the knob's velocity, and what the steering adds to the signal depends on where
/// in the stroke it acts). ASSUMPTION: eight, as many as the stage refreshes its rate per cycle.
pub const N_PHASE_BINS: usize = 8;

/// What the efference copy predicts a window's reading from: the wings' asymmetry over the
/// newer and the older half of the window and over the cycle before it, and the phase of the
/// wingbeat the window ends at.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EfferenceFeatures {
    /// Newer half, then older half.
    pub halves: [WingAsymmetry; 2],
    /// The cycle before the window: the decoder's drift term compares the window's mean with
    /// that cycle's, so the steering there enters the reading too.
    pub before: WingAsymmetry,
    /// Phase of the wingbeat at the window's last sample, 0 to 1.
    pub end_phase: f64,
}

impl EfferenceFeatures {
    /// The features in order: newer half, older half, cycle before ([`WingAsymmetry::to_array`]
    /// each).
    pub fn to_array(&self) -> [f64; N_FEATURES] {
        let mut x = [0.0; N_FEATURES];
        for (k, a) in [self.halves[0], self.halves[1], self.before]
            .iter()
            .enumerate()
        {
            x[3 * k..3 * k + 3].copy_from_slice(&a.to_array());
        }
        x
    }

    /// Mirror-symmetric wings over the window and the cycle before it.
    pub fn is_zero(&self) -> bool {
        self.to_array().iter().all(|&x| x == 0.0)
    }

    /// The end-phase bin, `0..N_PHASE_BINS` (bin `k` centred on phase `k / N_PHASE_BINS`).
    pub fn phase_bin(&self) -> usize {
        let b = (self.end_phase * N_PHASE_BINS as f64).round() as usize;
        b % N_PHASE_BINS
    }
}

/// The predicted reading of the fly's own steering: pitch, roll and yaw rate (rad/s) per unit
/// of each asymmetry of [`WingAsymmetry`] over the whole window, or, when calibrated on
/// switching commands, per unit of each feature of [`EfferenceFeatures`] in each end-phase bin.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EfferenceMap {
    /// `[axis][asymmetry]`: axes pitch, roll, yaw; asymmetries in [`WingAsymmetry::to_array`]
    /// order.
    pub rate_per_asymmetry: [[f64; 3]; 3],
    /// The map on the window's features, used instead when present.
    pub phased: Option<PhasedMap>,
}

impl EfferenceMap {
    /// The predicted (pitch, roll, yaw) reading of the window with asymmetry `a`, rad/s.
    pub fn predict(&self, a: &WingAsymmetry) -> [f64; 3] {
        let x = a.to_array();
        self.rate_per_asymmetry
            .map(|row| row[0] * x[0] + row[1] * x[1] + row[2] * x[2])
    }
}

/// The efference map on [`EfferenceFeatures`], per end-phase bin.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PhasedMap {
    /// `[bin][axis][feature]`: axes pitch, roll, yaw; features in
    /// [`EfferenceFeatures::to_array`] order.
    pub rate_per_feature: [[[f64; N_FEATURES]; 3]; N_PHASE_BINS],
}

impl PhasedMap {
    /// The predicted (pitch, roll, yaw) reading of the window with features `a`, rad/s.
    pub fn predict(&self, a: &EfferenceFeatures) -> [f64; 3] {
        let x = a.to_array();
        self.rate_per_feature[a.phase_bin()].map(|row| row.iter().zip(&x).map(|(c, v)| c * v).sum())
    }
}

/// One fitted window of a calibration flight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationWindow {
    /// The steering mode held and its command, rad.
    pub mode: &'static str,
    pub command_rad: f64,
    /// The wingbeat the window ends at.
    pub wingbeat: u32,
    pub asymmetry: WingAsymmetry,
    pub features: EfferenceFeatures,
    /// The decoder's (pitch, roll, yaw) reading less the body's true rate over the window,
    /// rad/s.
    pub reading_error_rad_s: [f64; 3],
    /// The body's true rate over the window (the decoder's weights), rad/s.
    pub true_rate_rad_s: [f64; 3],
}

/// The calibrated map with the windows it was fitted on.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub map: EfferenceMap,
    /// The steady-flight reading: what the decoder (with the stage's lead) reads in the
    /// unperturbed hover, less the (vanishing) rotation the body makes over the window, as a
    /// body-frame rate, rad/s ([`hover_reading`]).
    pub hover_reading_rad_s: [f64; 3],
    pub windows: Vec<CalibrationWindow>,
}

impl Calibration {
    /// RMS of the reading error over the fitted windows, per axis, before and after the map
    /// is taken off, rad/s.
    pub fn rms_error(&self) -> ([f64; 3], [f64; 3]) {
        let n = self.windows.len().max(1) as f64;
        let mut before = [0.0; 3];
        let mut after = [0.0; 3];
        for w in &self.windows {
            let p = match &self.map.phased {
                Some(ph) => ph.predict(&w.features),
                None => self.map.predict(&w.asymmetry),
            };
            for i in 0..3 {
                before[i] += w.reading_error_rad_s[i].powi(2);
                after[i] += (w.reading_error_rad_s[i] - p[i]).powi(2);
            }
        }
        (
            before.map(|v| (v / n).sqrt()),
            after.map(|v| (v / n).sqrt()),
        )
    }
}

/// The steering modes a calibration holds: each as the command slots it sets, with the sign
/// of each slot (per-wing offsets: right forward, left back).
pub const STEERING: [(&str, &[(Mode, f64)]); 3] = [
    ("amplitude_asymmetry", &[(Mode::AmplitudeAsymmetry, 1.0)]),
    (
        "stroke_offset_difference",
        &[
            (Mode::StrokeOffsetRight, 1.0),
            (Mode::StrokeOffsetLeft, -1.0),
        ],
    ),
    ("wing_pitch_asymmetry", &[(Mode::WingPitchAsymmetry, 1.0)]),
];

/// Flies one calibration flight from `hover` holding `command_rad` on the slots of `mode`, and
/// returns its fitted windows (those ending at wingbeats 2 to `wingbeats`).
pub fn calibration_flight(
    hover: &FlightSim,
    params: &HaltereParams,
    lowpass_hz: Option<f64>,
    mode: (&'static str, &[(Mode, f64)]),
    command_rad: f64,
    wingbeats: u32,
    every_steps: u64,
) -> Vec<CalibrationWindow> {
    let mut sim = hover.clone();
    let mut amps = [0.0; MAX_MODES];
    for &(m, sign) in mode.1 {
        amps[m.slot()] = sign * command_rad;
    }
    sim.schedule_command(sim.step_index(), &amps);
    let spw = u64::from(sim.steps_per_wingbeat());
    let every = every_steps.max(1);
    windows(
        &mut sim,
        params,
        lowpass_hz,
        wingbeats,
        |k| k % every == 0 && k / spw >= 2,
        (mode.0, command_rad),
    )
}

/// Flies `sim` on for `wingbeats` wingbeats through a quiet copy of the halteres of `params`
/// (no sensilla noise: what is learned is the mean reading) and returns the fitted windows
/// ending at the steps `k` (counted from the start, 1 to the end) that `keep` takes, each
/// labelled `(mode, command_rad)`.
fn windows(
    sim: &mut FlightSim,
    params: &HaltereParams,
    lowpass_hz: Option<f64>,
    wingbeats: u32,
    keep: impl Fn(u64) -> bool,
    (mode, command_rad): (&'static str, f64),
) -> Vec<CalibrationWindow> {
    let mut quiet = params.clone();
    quiet.sensilla_force_noise_n = 0.0;
    let mut sense = HalteresSense::new(&quiet, lowpass_hz, 0);
    let (f_hz, dt) = (sim.wingbeat_frequency_hz(), sim.dt_s());
    let spw = u64::from(sim.steps_per_wingbeat());
    let start = sim.step_index();
    sense.push(&sim.sample(), f_hz, dt);
    let mut out = Vec::new();
    for k in 1..=u64::from(wingbeats) * spw {
        sim.step();
        sense.push(&sim.sample(), f_hz, dt);
        if !keep(k) {
            continue;
        }
        let (Some(d), Some(moved), Some(a), Some(features)) = (
            sense.decode(),
            sense.mean_body_rate(),
            sense.wing_asymmetry(),
            sense.efference_features(0),
        ) else {
            continue;
        };
        let (tp, tr, ty) = crate::attitude::rates_from_omega(moved);
        out.push(CalibrationWindow {
            mode,
            command_rad,
            wingbeat: (k / spw) as u32,
            asymmetry: a,
            features,
            reading_error_rad_s: [d.pitch_rad_s - tp, d.roll_rad_s - tr, d.yaw_rad_s - ty],
            true_rate_rad_s: [tp, tr, ty],
        });
    }
    debug_assert_eq!(sim.step_index(), start + u64::from(wingbeats) * spw);
    out
}

/// Flies one switching calibration flight from `hover` of `wingbeats` wingbeats: the command
/// on the slots of `mode` changes when the schedule's commands act (`schedule.action(m)`,
/// every sensing interval, the delay after each sample), each time to a level drawn from
/// `{-1, 0, +1} * command_rad`
/// (xoshiro256** stream `stream` of [`SWITCHING_SEED`]), as the fly's own commands change in
/// closed loop. Returns the windows ending at every eighth of a wingbeat (where the stage
/// refreshes its rate) from the end of the second wingbeat to `wingbeats`.
pub fn switching_flight(
    hover: &FlightSim,
    params: &HaltereParams,
    lowpass_hz: Option<f64>,
    mode: (&'static str, &[(Mode, f64)]),
    schedule: &Schedule,
    (command_rad, wingbeats, stream): (f64, u32, u64),
) -> Vec<CalibrationWindow> {
    let mut sim = hover.clone();
    let spw = u64::from(sim.steps_per_wingbeat());
    let start = sim.step_index();
    let end = start + u64::from(wingbeats) * spw;
    let mut rng = Xoshiro256::stream(SWITCHING_SEED, stream);
    for m in 0.. {
        let at = start + schedule.action(m).step;
        if at >= end {
            break;
        }
        let level = (rng.below(3) as f64 - 1.0) * command_rad;
        let mut amps = [0.0; MAX_MODES];
        for &(md, sign) in mode.1 {
            amps[md.slot()] = sign * level;
        }
        sim.schedule_command(at, &amps);
    }
    let stride = (spw / 8).max(1);
    windows(
        &mut sim,
        params,
        lowpass_hz,
        wingbeats,
        |k| k % stride == 0 && k >= 2 * spw,
        (SWITCHING_LABEL, command_rad),
    )
}

/// The calibration of the efference copy on the body of `setup` (its perturbation left out),
/// with the halteres of `params` read through the sensilla filter `lowpass_hz`: the module
/// docs. Modes the sim does not have are left out; with none, the map is zero.
pub fn calibrate(
    setup: &FlightSetup,
    params: &HaltereParams,
    lowpass_hz: Option<f64>,
    leads: (f64, f64),
    schedule: Option<&Schedule>,
) -> Result<Calibration, SimError> {
    let hover = FlightSim::new(&setup.unperturbed())?;
    let hover_reading_rad_s = hover_reading(&hover, params, lowpass_hz, leads);
    let mut windows = Vec::new();
    let spw = u64::from(hover.steps_per_wingbeat());
    // Held commands: windows at whole wingbeats on the whole window's asymmetry; with the
    // switching flights, at every refresh of the stage's rate (an eighth of a wingbeat).
    let every = match schedule {
        None => spw,
        Some(_) => (spw / 8).max(1),
    };
    for (i, mode) in STEERING.into_iter().enumerate() {
        if !mode.1.iter().all(|(m, _)| hover.modes().has_mode(m.slot())) {
            continue;
        }
        for sign in [1.0, -1.0] {
            windows.extend(calibration_flight(
                &hover,
                params,
                lowpass_hz,
                mode,
                sign * CALIBRATION_COMMAND_RAD,
                CALIBRATION_WINGBEATS,
                every,
            ));
        }
        let Some(schedule) = schedule else { continue };
        for rep in 0..SWITCHING_FLIGHTS {
            windows.extend(switching_flight(
                &hover,
                params,
                lowpass_hz,
                mode,
                schedule,
                (
                    SWITCHING_COMMAND_RAD,
                    SWITCHING_WINGBEATS,
                    i as u64 * 16 + rep,
                ),
            ));
        }
    }
    let map = match schedule {
        None => EfferenceMap {
            rate_per_asymmetry: least_squares(
                windows
                    .iter()
                    .map(|w| (w.asymmetry.to_array(), w.reading_error_rad_s)),
                0.0,
            ),
            phased: None,
        },
        Some(_) => EfferenceMap {
            rate_per_asymmetry: [[0.0; 3]; 3],
            phased: Some(fit_phased(&windows)),
        },
    };
    Ok(Calibration {
        map,
        hover_reading_rad_s,
        windows,
    })
}

/// The steady-flight reading of the unperturbed hover `hover`: the decoder's reading with
/// `leads` (pitch, then roll and yaw; body frame, rad/s) at the end of the third wingbeat, less the body's true rotation
/// over the window (zero on the hover orbit up to its closure). Whole-cycle fits of a periodic
/// flight read the same over any whole cycle, so the wingbeat it is taken at does not matter.
pub fn hover_reading(
    hover: &FlightSim,
    params: &HaltereParams,
    lowpass_hz: Option<f64>,
    leads: (f64, f64),
) -> [f64; 3] {
    let mut sim = hover.clone();
    let mut quiet = params.clone();
    quiet.sensilla_force_noise_n = 0.0;
    let mut sense = HalteresSense::new(&quiet, lowpass_hz, 0);
    let (f_hz, dt) = (sim.wingbeat_frequency_hz(), sim.dt_s());
    sense.push(&sim.sample(), f_hz, dt);
    for _ in 0..3 * u64::from(sim.steps_per_wingbeat()) {
        sim.step();
        sense.push(&sim.sample(), f_hz, dt);
    }
    match (
        sense.decode_with_leads(leads.0, leads.1),
        sense.mean_body_rate(),
    ) {
        (Some(d), Some(moved)) => {
            let raw = crate::attitude::omega_from_rates(d.pitch_rad_s, d.roll_rad_s, d.yaw_rad_s);
            (raw - moved).to_array()
        }
        _ => [0.0; 3],
    }
}

/// Ridge term of the fit, relative to the largest diagonal of its normal matrix.
/// ASSUMPTION: small enough to leave a well-excited fit alone, large enough to keep features
/// that move together (the halves of a window under a held command) from trading huge
/// opposite coefficients.
const RIDGE: f64 = 1e-4;

/// Least squares of each axis's reading error on the features, in each end-phase bin
/// ([`least_squares`] with [`RIDGE`]).
fn fit_phased(windows: &[CalibrationWindow]) -> PhasedMap {
    let mut map = PhasedMap::default();
    for (bin, out) in map.rate_per_feature.iter_mut().enumerate() {
        let rows = windows
            .iter()
            .filter(|w| w.features.phase_bin() == bin)
            .map(|w| (w.features.to_array(), w.reading_error_rad_s));
        *out = least_squares(rows, RIDGE);
    }
    map
}

/// Least squares of the three targets on `N` regressors with a ridge of `ridge` times the
/// largest diagonal (normal equations, solved by Gaussian elimination with partial pivoting; a
/// column no row excites gets a zero coefficient).
fn least_squares<const N: usize>(
    rows: impl Iterator<Item = ([f64; N], [f64; 3])>,
    ridge: f64,
) -> [[f64; N]; 3] {
    let mut g = [[0.0; N]; N];
    let mut b = [[0.0; 3]; N]; // [regressor][axis]
    for (x, e) in rows {
        for i in 0..N {
            for j in 0..N {
                g[i][j] += x[i] * x[j];
            }
            for (axis, e) in e.iter().enumerate() {
                b[i][axis] += x[i] * e;
            }
        }
    }
    // Columns no row excites (a mode the sim does not have) are dropped.
    let scale = (0..N).map(|i| g[i][i]).fold(0.0, f64::max);
    let live: Vec<usize> = (0..N).filter(|&i| g[i][i] > 1e-12 * scale).collect();
    let n = live.len();
    let mut a = vec![vec![0.0; n + 3]; n];
    for (r, &i) in live.iter().enumerate() {
        for (c, &j) in live.iter().enumerate() {
            a[r][c] = g[i][j];
        }
        if ridge > 0.0 {
            a[r][r] += ridge * scale;
        }
        a[r][n..].copy_from_slice(&b[i]);
    }
    for col in 0..n {
        let piv = (col..n)
            .max_by(|&p, &q| a[p][col].abs().total_cmp(&a[q][col].abs()))
            .unwrap_or(col);
        a.swap(col, piv);
        let pivot = a[col].clone();
        if pivot[col] == 0.0 {
            continue;
        }
        for (r, row) in a.iter_mut().enumerate() {
            if r != col {
                let k = row[col] / pivot[col];
                for (x, p) in row[col..].iter_mut().zip(&pivot[col..]) {
                    *x -= k * p;
                }
            }
        }
    }
    let mut out = [[0.0; N]; 3];
    for (r, &i) in live.iter().enumerate() {
        for (axis, row) in out.iter_mut().enumerate() {
            if a[r][r] != 0.0 {
                row[i] = a[r][n + axis] / a[r][r];
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn window(a: [f64; 3], e: [f64; 3]) -> CalibrationWindow {
        CalibrationWindow {
            mode: "test",
            command_rad: 0.0,
            wingbeat: 2,
            asymmetry: WingAsymmetry {
                amplitude: a[0],
                stroke_offset_rad: a[1],
                wing_pitch_rad: a[2],
            },
            features: EfferenceFeatures::default(),
            reading_error_rad_s: e,
            true_rate_rad_s: [0.0; 3],
        }
    }

    fn held_fit(ws: &[CalibrationWindow]) -> [[f64; 3]; 3] {
        least_squares(
            ws.iter()
                .map(|w| (w.asymmetry.to_array(), w.reading_error_rad_s)),
            0.0,
        )
    }

    #[test]
    fn the_fit_recovers_a_linear_map_and_drops_unexcited_columns() {
        let m = [[0.5, -1.0, 2.0], [3.0, 0.25, -4.0], [-2.0, 1.5, 0.75]];
        let pred = |a: [f64; 3]| m.map(|row| row[0] * a[0] + row[1] * a[1] + row[2] * a[2]);
        let xs = [
            [0.1, 0.01, 0.0],
            [-0.1, 0.0, 0.02],
            [0.0, 0.1, -0.01],
            [0.03, -0.1, 0.1],
            [0.0, 0.0, -0.1],
        ];
        let ws: Vec<_> = xs.iter().map(|&a| window(a, pred(a))).collect();
        let got = held_fit(&ws);
        for axis in 0..3 {
            for i in 0..3 {
                assert!((got[axis][i] - m[axis][i]).abs() < 1e-9, "{got:?}");
            }
        }
        // The offset column never excited: its coefficients are zero, the others still fit.
        let xs2 = [[0.1, 0.0, 0.0], [0.0, 0.0, 0.1], [0.05, 0.0, -0.1]];
        let ws: Vec<_> = xs2.iter().map(|&a| window(a, pred(a))).collect();
        let got = held_fit(&ws);
        for axis in 0..3 {
            assert_eq!(got[axis][1], 0.0);
            assert!((got[axis][0] - m[axis][0]).abs() < 1e-9);
            assert!((got[axis][2] - m[axis][2]).abs() < 1e-9);
        }
    }

    /// The map fitted per end phase on the halves and the cycle before (the switching
    /// calibration) predicts what the fly's own switching commands add to the reading far
    /// better than the whole-window map of held commands: on the switching flights of the
    /// default scenario's body (the default schedule), the RMS roll and yaw reading error left
    /// after each map. Measured: roll 7.2 rad/s before, 6.0 after the held map, 1.9 after the
    /// phased one; yaw 6.3, 5.9 and 1.6. The held map (the efference copy before the option)
    /// fails the comparison by a factor of three.
    #[test]
    fn the_phased_map_predicts_switching_commands_better_than_the_held_map() {
        let settings =
            sim::process::SimSettings::from_table(&toml::Table::new(), std::path::Path::new("."))
                .unwrap();
        let params = HaltereParams::dickinson_drosophila();
        let schedule = Schedule::new(&protocol::schedule::ScheduleConfig::default()).unwrap();
        let held = calibrate(&settings.setup, &params, None, (0.5, 0.0), None).unwrap();
        let switching =
            calibrate(&settings.setup, &params, None, (0.5, 0.0), Some(&schedule)).unwrap();
        assert!(held.map.phased.is_none() && switching.map.phased.is_some());
        let ph = switching.map.phased.unwrap();
        let windows: Vec<_> = switching
            .windows
            .iter()
            .filter(|w| w.mode.starts_with("switching"))
            .collect();
        assert!(windows.len() > 300, "{}", windows.len());
        let rms = |f: &dyn Fn(&CalibrationWindow) -> [f64; 3]| {
            let mut e = [0.0; 3];
            for w in &windows {
                let p = f(w);
                for i in 0..3 {
                    e[i] += (w.reading_error_rad_s[i] - p[i]).powi(2) / windows.len() as f64;
                }
            }
            e.map(f64::sqrt)
        };
        let before = rms(&|_| [0.0; 3]);
        let after_held = rms(&|w| held.map.predict(&w.asymmetry));
        let after_phased = rms(&|w| ph.predict(&w.features));
        println!("before {before:.2?}, held map {after_held:.2?}, phased map {after_phased:.2?}");
        // The switching commands move the reading: the test is not passed by a still reading.
        assert!(before[1] > 4.0 && before[2] > 3.0, "{before:?}");
        for axis in [1, 2] {
            assert!(
                after_phased[axis] < 0.4 * after_held[axis],
                "axis {axis}: phased {after_phased:?}, held {after_held:?}"
            );
        }
    }
}
