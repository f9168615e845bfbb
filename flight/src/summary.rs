//! The summary of a run, computed from its `timeseries.csv` and `exchanges.csv` (so
//! multi-process and in-process runs are summarised by the same code from the same bytes), or,
//! at `output.level = "summary"`, from the same numbers recorded in binary
//! (`summary-input.bin`, see [`sim::record`]): [`read_input`] reads either into one [`Input`],
//! and one computation makes the summary of it, so `summary.json` is the same bytes at every
//! level.

use anyhow::anyhow;
use protocol::rundir::{Csv, Schema};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The columns of a time series needed for the summary and the plots.
#[derive(Debug, Clone, Default)]
pub struct Series {
    pub wingbeat: Vec<f64>,
    pub pitch_deg: Vec<f64>,
    pub roll_deg: Vec<f64>,
    pub yaw_deg: Vec<f64>,
    pub x_m: Vec<f64>,
    pub y_m: Vec<f64>,
    pub z_m: Vec<f64>,
    pub vx_m_s: Vec<f64>,
    pub vy_m_s: Vec<f64>,
    pub vz_m_s: Vec<f64>,
    /// Attitude quaternions `[w, x, y, z]`.
    pub q: Vec<[f64; 4]>,
    /// `pitch_from_trim_deg` (unwrapped) when the file has it (runs written before it was
    /// added do not: the summary then unwraps the quaternions the same way).
    pub pitch_from_trim_deg: Vec<f64>,
}

/// Reads the columns of `timeseries.csv` the summary needs (through the run directory's one
/// reader: a cut-off last line is left out, any other short line refused).
pub fn read_series(path: &Path) -> anyhow::Result<Series> {
    use protocol::rundir::timeseries as ts;
    let c = Csv::open(path, Schema::Timeseries)?;
    let n = |name: &str| c.numbers(name);
    let (qw, qx, qy, qz) = (n(ts::QW)?, n(ts::QX)?, n(ts::QY)?, n(ts::QZ)?);
    Ok(Series {
        wingbeat: n(ts::WINGBEAT)?,
        pitch_deg: n(ts::PITCH_DEG)?,
        roll_deg: n(ts::ROLL_DEG)?,
        yaw_deg: n(ts::YAW_DEG)?,
        x_m: n(ts::X_M)?,
        y_m: n(ts::Y_M)?,
        z_m: n(ts::Z_M)?,
        vx_m_s: n(ts::VX_M_S)?,
        vy_m_s: n(ts::VY_M_S)?,
        vz_m_s: n(ts::VZ_M_S)?,
        q: (0..qw.len())
            .map(|i| [qw[i], qx[i], qy[i], qz[i]])
            .collect(),
        pitch_from_trim_deg: if c.has(ts::PITCH_FROM_TRIM_DEG) {
            n(ts::PITCH_FROM_TRIM_DEG)?
        } else {
            Vec::new()
        },
    })
}

impl Series {
    /// The series as `summary-input.bin` recorded it (the same `f64`s as the CSV's text).
    pub fn from_recorded(r: &sim::record::Recorded) -> Series {
        use sim::record::RowValue as V;
        let c = |v: V| r.column(v);
        Series {
            wingbeat: c(V::Wingbeat),
            pitch_deg: c(V::PitchDeg),
            roll_deg: c(V::RollDeg),
            yaw_deg: c(V::YawDeg),
            x_m: c(V::XM),
            y_m: c(V::YM),
            z_m: c(V::ZM),
            vx_m_s: c(V::VxMS),
            vy_m_s: c(V::VyMS),
            vz_m_s: c(V::VzMS),
            q: r.rows
                .iter()
                .map(|x| {
                    [
                        x[V::Qw as usize],
                        x[V::Qx as usize],
                        x[V::Qy as usize],
                        x[V::Qz as usize],
                    ]
                })
                .collect(),
            pitch_from_trim_deg: c(V::PitchFromTrimDeg),
        }
    }
}

/// The columns of the exchange log the summary reads; `None` where the run has no such
/// columns (no `exchanges.csv`, or one written before they were added).
#[derive(Debug, Clone, Default)]
pub struct ExchangeLog {
    /// What the rows were read from (for messages).
    pub source: String,
    /// Per row: `raised`, `requested_delay_wb`, `applied_delay_wb`.
    pub delays: Option<Vec<(bool, f64, f64)>>,
    /// Per row: `latency_wall_s` and `applied_delay_wb` (each empty when not given).
    pub latencies: Option<Vec<(Option<f64>, Option<f64>)>>,
}

impl ExchangeLog {
    /// Reads `exchanges.csv` (a missing file gives a log without columns).
    pub fn read_csv(exchanges: &Path) -> anyhow::Result<ExchangeLog> {
        use protocol::rundir::exchanges as ex;
        let mut log = ExchangeLog {
            source: exchanges.display().to_string(),
            ..Default::default()
        };
        if !exchanges.is_file() {
            return Ok(log);
        }
        let c = Csv::open(exchanges, Schema::Exchanges)?;
        if c.has(ex::LATENCY_WALL_S) && c.has(ex::APPLIED_DELAY_WB) {
            let applied = c.numbers_or_empty(ex::APPLIED_DELAY_WB)?;
            let lat = c.numbers_or_empty(ex::LATENCY_WALL_S)?;
            log.latencies = Some(lat.into_iter().zip(applied).collect());
        }
        if c.has(ex::RAISED) && c.has(ex::REQUESTED_DELAY_WB) && c.has(ex::APPLIED_DELAY_WB) {
            let (raised, requested) = (c.text(ex::RAISED)?, c.numbers(ex::REQUESTED_DELAY_WB)?);
            let applied = c.numbers(ex::APPLIED_DELAY_WB)?;
            log.delays = Some(
                raised
                    .iter()
                    .zip(requested)
                    .zip(applied)
                    .map(|((r, q), a)| (*r == "1" || *r == "true", q, a))
                    .collect(),
            );
        }
        Ok(log)
    }

    /// The log as `summary-input.bin` recorded it.
    pub fn from_recorded(r: &sim::record::Recorded, source: &Path) -> ExchangeLog {
        ExchangeLog {
            source: source.display().to_string(),
            delays: Some(
                r.exchanges
                    .iter()
                    .map(|x| (x.raised, x.requested_delay_wb, x.applied_delay_wb))
                    .collect(),
            ),
            latencies: Some(
                r.exchanges
                    .iter()
                    .map(|x| (x.latency_wall_s, Some(x.applied_delay_wb)))
                    .collect(),
            ),
        }
    }
}

/// What a run's summary is computed from.
#[derive(Debug, Clone, Default)]
pub struct Input {
    pub series: Series,
    pub exchanges: ExchangeLog,
    /// Read from `summary-input.bin` (else from the CSV files).
    pub recorded: bool,
}

/// Reads what the summary of the run in `run_dir` needs: `summary-input.bin` when the run
/// recorded one (`output.level = "summary"`), else `timeseries.csv` and `exchanges.csv`.
pub fn read_input(run_dir: &Path) -> anyhow::Result<Input> {
    use protocol::rundir;
    let bin = run_dir.join(rundir::SUMMARY_INPUT);
    if bin.is_file() {
        let r = sim::record::read(&bin)?;
        return Ok(Input {
            series: Series::from_recorded(&r),
            exchanges: ExchangeLog::from_recorded(&r, &bin),
            recorded: true,
        });
    }
    Ok(Input {
        series: read_series(&run_dir.join(rundir::TIMESERIES))?,
        exchanges: ExchangeLog::read_csv(&run_dir.join(rundir::EXCHANGES))?,
        recorded: false,
    })
}

/// How one body angle departed from its trimmed value through a flight, degrees: one entry of
/// the summary per axis (pitch, roll, yaw; [`Summary`] says what each axis's error is).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisError {
    /// At the first sample, unwrapped.
    pub initial_deg: f64,
    /// At the last sample, wrapped into [-180, 180).
    pub final_deg: f64,
    /// The largest size over the whole flight, unwrapped through full turns (may exceed 180).
    pub max_abs_deg: f64,
    /// RMS of the wrapped error over the second half of the run ("after the transient").
    pub rms_deg: f64,
    /// First wingbeat at which the wrapped error exceeded 30 degrees after having been within
    /// 25 (how long an unstable flight holds on). A flight that starts 30 degrees or more off
    /// counts only a later departure, after it came back within 25; `None`: none.
    pub crossed_30deg_at_wingbeat: Option<f64>,
    /// Net whole turns the body turned through about the axis by the end (0: it came back the
    /// way it left).
    pub turns: i64,
    /// Within 5 degrees from some sample to the end of the run, for at least 5 wingbeats (or
    /// the whole run within 5 degrees).
    pub recovered: bool,
    /// The first wingbeat from which the error stays within 5 degrees (`None`: not recovered).
    pub recovery_wingbeats: Option<f64>,
}

impl Summary {
    /// The summary of a fly that fell (`fell`): recovered on no axis.
    fn fallen(mut self, fell: bool) -> Summary {
        if fell {
            for a in [&mut self.pitch, &mut self.roll, &mut self.yaw] {
                a.recovered = false;
                a.recovery_wingbeats = None;
            }
            self.recovered_all_axes = false;
            self.recovery_all_axes_wingbeats = None;
        }
        self
    }
}

impl AxisError {
    /// The entry of an axis from its error through the flight: `unwrapped` (through whole
    /// turns) for the start, the extreme and the turns, `err` (as the axis judges it: wrapped
    /// for pitch) for the end, the RMS over the second half (from row `half`), the 30-degree
    /// crossing and the recovery.
    fn of(wb: &[f64], unwrapped: &[f64], err: &[f64], half: usize) -> AxisError {
        let (recovered, recovery_wingbeats) = recovery_of(wb, |i| err[i], 5.0);
        AxisError {
            initial_deg: unwrapped.first().copied().unwrap_or(0.0),
            final_deg: err.last().copied().unwrap_or(0.0),
            max_abs_deg: unwrapped.iter().fold(0.0, |m: f64, e| m.max(e.abs())),
            rms_deg: rms_from(err, half),
            crossed_30deg_at_wingbeat: first_crossing(err, 30.0, 5.0).map(|i| wb[i]),
            turns: unwrapped
                .last()
                .map(|e| (e / 360.0).round() as i64)
                .unwrap_or(0),
            recovered,
            recovery_wingbeats,
        }
    }
}

/// The tilt from upright through a flight, degrees: the angle between the body's vertical axis
/// and where it points in the trimmed hover, heading aside (the angle between the world's
/// vertical seen from the body, `R^T (0, 0, 1)`, and its trimmed value `(sin p0, 0, cos p0)`,
/// `p0` the trim pitch). It is the pitch error for a pure pitch; a fly rolled upside down
/// about its long axis is `180 - 2 p0` from upright (85 degrees at the default fly's trim).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tilt {
    /// RMS over the second half of the run.
    pub rms_deg: f64,
    /// The largest over the run.
    pub max_deg: f64,
    /// At the last sample.
    pub final_deg: f64,
}

/// What `summary.json` reports (written through [`SummaryFile`], its keys unchanged).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(into = "SummaryFile", from = "SummaryFile")]
pub struct Summary {
    pub wingbeats_simulated: f64,
    pub reference_pitch_deg: f64,
    /// The pitch error from trim (`pitch_from_trim_deg`, wrapped into [-180, 180) where the
    /// axis judges it); its recovery is the run's `recovered`.
    pub pitch: AxisError,
    /// The roll error: the roll (the hover has none), by flyloop's one definition of roll and
    /// yaw ([`attitude_series`]).
    pub roll: AxisError,
    /// The yaw error: the yaw, continuous through whole turns and not wrapped (the hover's
    /// heading before any perturbation is zero; a fly that spun round has not held its
    /// heading).
    pub yaw: AxisError,
    /// The tilt of the body's vertical axis from its trimmed direction.
    pub tilt: Tilt,
    /// The tilt from upright within 45 degrees over the whole second half (a fly rolled upside
    /// down is not upright whatever its pitch), and the fly not falling ([`falling`]).
    pub stayed_upright: bool,
    /// Pitch (wrapped), roll and yaw all within 5 degrees from some wingbeat to the end, for
    /// at least 5 wingbeats, and the fly not falling (a falling fly has recovered on no axis).
    pub recovered_all_axes: bool,
    /// The first wingbeat from which all three stay within 5 degrees.
    pub recovery_all_axes_wingbeats: Option<f64>,
    /// Yaw at the end minus yaw at the start (continuous), deg.
    pub heading_change_deg: f64,
    /// Start height minus the lowest height reached, m.
    pub altitude_lost_m: f64,
    pub final_horizontal_drift_m: f64,
    pub final_horizontal_speed_m_s: f64,
    /// e-folding time of the pitch error's growth, wingbeats, fitted while its envelope grows
    /// from 2 to 30 degrees (open-loop runs).
    pub growth_efold_wingbeats: Option<f64>,
    /// The delays the commands acted with, from the exchange log (see
    /// [`raised_in_exchanges`]): none in a summary computed from the time series alone; the
    /// run's post-processing writes them beside the rest.
    pub delay_flown: Option<DelayFlown>,
}

/// The delays the commands of a run acted with, as `summary.json` writes them flat.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayFlown {
    /// Shortest delay a command acted with, wingbeats.
    pub applied_min_wingbeats: Option<f64>,
    /// Longest delay a command acted with, wingbeats.
    pub applied_max_wingbeats: Option<f64>,
    /// Commands that acted later than asked.
    pub raised_measurements: u64,
}

/// `summary.json`'s keys as the file has them, in their order: one key per axis and quantity
/// (`rms_pitch_error_deg`). Reading a file that lacks a key gives that key's default (zero,
/// `false` or none) and a number written as `null` (not finite) reads as NaN: callers that
/// must tell a missing metric check the file's keys ([`missing_keys`]).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct SummaryFile {
    #[serde(deserialize_with = "nan_if_null")]
    pub wingbeats_simulated: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub reference_pitch_deg: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub initial_pitch_error_deg: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub final_pitch_error_deg: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub max_abs_pitch_error_deg: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub rms_pitch_error_deg: f64,
    pub stayed_upright: bool,
    pub recovered: bool,
    pub recovery_wingbeats: Option<f64>,
    #[serde(deserialize_with = "nan_if_null")]
    pub altitude_lost_m: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub final_horizontal_drift_m: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub final_horizontal_speed_m_s: f64,
    pub growth_efold_wingbeats: Option<f64>,
    pub pitch_error_crossed_30deg_at_wingbeat: Option<f64>,
    pub pitch_turns: i64,
    #[serde(deserialize_with = "nan_if_null")]
    pub initial_roll_error_deg: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub final_roll_error_deg: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub max_abs_roll_error_deg: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub rms_roll_error_deg: f64,
    pub roll_error_crossed_30deg_at_wingbeat: Option<f64>,
    pub roll_turns: i64,
    pub roll_recovered: bool,
    pub roll_recovery_wingbeats: Option<f64>,
    #[serde(deserialize_with = "nan_if_null")]
    pub initial_yaw_error_deg: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub final_yaw_error_deg: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub max_abs_yaw_error_deg: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub rms_yaw_error_deg: f64,
    pub yaw_error_crossed_30deg_at_wingbeat: Option<f64>,
    pub yaw_turns: i64,
    pub yaw_recovered: bool,
    pub yaw_recovery_wingbeats: Option<f64>,
    #[serde(deserialize_with = "nan_if_null")]
    pub rms_tilt_from_upright_deg: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub max_tilt_from_upright_deg: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub final_tilt_from_upright_deg: f64,
    pub recovered_all_axes: bool,
    pub recovery_all_axes_wingbeats: Option<f64>,
    #[serde(deserialize_with = "nan_if_null")]
    pub heading_change_deg: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub applied_delay_wingbeats_min: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub applied_delay_wingbeats_max: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub delay_raised_measurements: Option<u64>,
}

/// A number of `summary.json`; `null` (how JSON writes a number that is not finite) is NaN.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

impl From<Summary> for SummaryFile {
    fn from(s: Summary) -> Self {
        SummaryFile {
            wingbeats_simulated: s.wingbeats_simulated,
            reference_pitch_deg: s.reference_pitch_deg,
            initial_pitch_error_deg: s.pitch.initial_deg,
            final_pitch_error_deg: s.pitch.final_deg,
            max_abs_pitch_error_deg: s.pitch.max_abs_deg,
            rms_pitch_error_deg: s.pitch.rms_deg,
            stayed_upright: s.stayed_upright,
            recovered: s.pitch.recovered,
            recovery_wingbeats: s.pitch.recovery_wingbeats,
            altitude_lost_m: s.altitude_lost_m,
            final_horizontal_drift_m: s.final_horizontal_drift_m,
            final_horizontal_speed_m_s: s.final_horizontal_speed_m_s,
            growth_efold_wingbeats: s.growth_efold_wingbeats,
            pitch_error_crossed_30deg_at_wingbeat: s.pitch.crossed_30deg_at_wingbeat,
            pitch_turns: s.pitch.turns,
            initial_roll_error_deg: s.roll.initial_deg,
            final_roll_error_deg: s.roll.final_deg,
            max_abs_roll_error_deg: s.roll.max_abs_deg,
            rms_roll_error_deg: s.roll.rms_deg,
            roll_error_crossed_30deg_at_wingbeat: s.roll.crossed_30deg_at_wingbeat,
            roll_turns: s.roll.turns,
            roll_recovered: s.roll.recovered,
            roll_recovery_wingbeats: s.roll.recovery_wingbeats,
            initial_yaw_error_deg: s.yaw.initial_deg,
            final_yaw_error_deg: s.yaw.final_deg,
            max_abs_yaw_error_deg: s.yaw.max_abs_deg,
            rms_yaw_error_deg: s.yaw.rms_deg,
            yaw_error_crossed_30deg_at_wingbeat: s.yaw.crossed_30deg_at_wingbeat,
            yaw_turns: s.yaw.turns,
            yaw_recovered: s.yaw.recovered,
            yaw_recovery_wingbeats: s.yaw.recovery_wingbeats,
            rms_tilt_from_upright_deg: s.tilt.rms_deg,
            max_tilt_from_upright_deg: s.tilt.max_deg,
            final_tilt_from_upright_deg: s.tilt.final_deg,
            recovered_all_axes: s.recovered_all_axes,
            recovery_all_axes_wingbeats: s.recovery_all_axes_wingbeats,
            heading_change_deg: s.heading_change_deg,
            applied_delay_wingbeats_min: s.delay_flown.and_then(|d| d.applied_min_wingbeats),
            applied_delay_wingbeats_max: s.delay_flown.and_then(|d| d.applied_max_wingbeats),
            delay_raised_measurements: s.delay_flown.map(|d| d.raised_measurements),
        }
    }
}

impl From<SummaryFile> for Summary {
    fn from(f: SummaryFile) -> Self {
        Summary {
            wingbeats_simulated: f.wingbeats_simulated,
            reference_pitch_deg: f.reference_pitch_deg,
            pitch: AxisError {
                initial_deg: f.initial_pitch_error_deg,
                final_deg: f.final_pitch_error_deg,
                max_abs_deg: f.max_abs_pitch_error_deg,
                rms_deg: f.rms_pitch_error_deg,
                crossed_30deg_at_wingbeat: f.pitch_error_crossed_30deg_at_wingbeat,
                turns: f.pitch_turns,
                recovered: f.recovered,
                recovery_wingbeats: f.recovery_wingbeats,
            },
            roll: AxisError {
                initial_deg: f.initial_roll_error_deg,
                final_deg: f.final_roll_error_deg,
                max_abs_deg: f.max_abs_roll_error_deg,
                rms_deg: f.rms_roll_error_deg,
                crossed_30deg_at_wingbeat: f.roll_error_crossed_30deg_at_wingbeat,
                turns: f.roll_turns,
                recovered: f.roll_recovered,
                recovery_wingbeats: f.roll_recovery_wingbeats,
            },
            yaw: AxisError {
                initial_deg: f.initial_yaw_error_deg,
                final_deg: f.final_yaw_error_deg,
                max_abs_deg: f.max_abs_yaw_error_deg,
                rms_deg: f.rms_yaw_error_deg,
                crossed_30deg_at_wingbeat: f.yaw_error_crossed_30deg_at_wingbeat,
                turns: f.yaw_turns,
                recovered: f.yaw_recovered,
                recovery_wingbeats: f.yaw_recovery_wingbeats,
            },
            tilt: Tilt {
                rms_deg: f.rms_tilt_from_upright_deg,
                max_deg: f.max_tilt_from_upright_deg,
                final_deg: f.final_tilt_from_upright_deg,
            },
            stayed_upright: f.stayed_upright,
            recovered_all_axes: f.recovered_all_axes,
            recovery_all_axes_wingbeats: f.recovery_all_axes_wingbeats,
            heading_change_deg: f.heading_change_deg,
            altitude_lost_m: f.altitude_lost_m,
            final_horizontal_drift_m: f.final_horizontal_drift_m,
            final_horizontal_speed_m_s: f.final_horizontal_speed_m_s,
            growth_efold_wingbeats: f.growth_efold_wingbeats,
            delay_flown: f.delay_raised_measurements.map(|n| DelayFlown {
                applied_min_wingbeats: f.applied_delay_wingbeats_min,
                applied_max_wingbeats: f.applied_delay_wingbeats_max,
                raised_measurements: n,
            }),
        }
    }
}

/// The keys of `names` that the summary JSON `v` lacks.
pub fn missing_keys<'a>(
    v: &serde_json::Value,
    names: impl IntoIterator<Item = &'a str>,
) -> Vec<&'a str> {
    names.into_iter().filter(|n| v.get(*n).is_none()).collect()
}

/// Pitch error from trim through the whole flight, unwrapped through full turns (see
/// [`sim::pitch`]: the definition `timeseries.csv`'s `pitch_from_trim_deg` is written with).
pub fn unwrapped_pitch_error_deg(q: &[[f64; 4]], reference_pitch_deg: f64) -> Vec<f64> {
    sim::pitch::unwrapped_pitch_from_trim_deg(q, reference_pitch_deg)
}

/// The series' unwrapped pitch from trim: its `pitch_from_trim_deg` column, or for older runs
/// the same computed from its quaternions (or, without those, the Euler pitch less trim).
pub fn pitch_from_trim_deg(s: &Series, reference_pitch_deg: f64) -> Vec<f64> {
    let n = s.wingbeat.len();
    if s.pitch_from_trim_deg.len() == n {
        s.pitch_from_trim_deg.clone()
    } else if s.q.len() == n {
        unwrapped_pitch_error_deg(&s.q, reference_pitch_deg)
    } else {
        s.pitch_deg
            .iter()
            .map(|p| p - reference_pitch_deg)
            .collect()
    }
}

/// First sample at which `|err|` exceeds `limit` after having been within `limit - margin`
/// (the margin keeps the within-wingbeat wobble of a flight that starts at `limit` from
/// counting as a crossing; a start beyond `limit` is not one).
fn first_crossing(err: &[f64], limit: f64, margin: f64) -> Option<usize> {
    let mut armed = false;
    for (i, e) in err.iter().enumerate() {
        if e.abs() <= limit - margin {
            armed = true;
        } else if armed && e.abs() > limit {
            return Some(i);
        }
    }
    None
}

/// `(roll, yaw)` of every attitude `[w, x, y, z]`, deg, by flyloop's one definition of them
/// (the summary's, the plots' and the viewer's): the z-y-x Euler angles of the attitude,
/// `R = Rz(yaw) Ry(-pitch) Rx(roll)`, roll positive right wing down, yaw positive nose left,
/// on the branch kept through nose-vertical with hysteresis (as the sensors' attitude
/// afferents report them; [`sensors::attitude::AttitudeBranch`]), yaw continuous (unwrapped
/// through full turns).
pub fn attitude_series(q: &[[f64; 4]]) -> Vec<(f64, f64)> {
    sensors::attitude::roll_yaw_series_deg(q)
}

/// The tilt from upright ([`Tilt`]) of every attitude `[w, x, y, z]`, deg.
pub fn tilt_series(q: &[[f64; 4]], reference_pitch_deg: f64) -> Vec<f64> {
    let (sp, cp) = reference_pitch_deg.to_radians().sin_cos();
    let trim = glam::DVec3::new(sp, 0.0, cp);
    q.iter()
        .map(|&[w, x, y, z]| {
            let q = glam::DQuat::from_xyzw(x, y, z, w).normalize();
            let up_in_body = q.conjugate().mul_vec3(glam::DVec3::Z);
            up_in_body.dot(trim).clamp(-1.0, 1.0).acos().to_degrees()
        })
        .collect()
}

/// `(recovered, recovery wingbeat)` of an error series: within `band` from some sample to the
/// end, for at least 5 wingbeats before the end (the rule of `recovered`): the last sample
/// outside the band, then the next one starts the recovered stretch.
fn recovery_of(wb: &[f64], err: impl Fn(usize) -> f64, band: f64) -> (bool, Option<f64>) {
    let n = wb.len();
    let outside = (0..n).rev().find(|&i| err(i).abs() >= band);
    match outside {
        None => (true, Some(0.0)),
        Some(i) if i + 1 < n && wb[n - 1] - wb[i + 1] >= 5.0 => (true, Some(wb[i + 1])),
        _ => (false, None),
    }
}

/// RMS of `v` from row `from` to the end (0 for no rows).
fn rms_from(v: &[f64], from: usize) -> f64 {
    let tail = &v[from.min(v.len())..];
    if tail.is_empty() {
        0.0
    } else {
        (tail.iter().map(|e| e * e).sum::<f64>() / tail.len() as f64).sqrt()
    }
}

/// Standard gravity, m/s^2: the scale of [`falling`].
const G_M_S2: f64 = 9.80665;

/// Whether the fly is falling: over the second half of the run its vertical velocity (the
/// least-squares slope of `vz_m_s` against time) grows downward faster than half of gravity,
/// so its wings carry less than half its weight. A fly with no aerodynamic force falls at g; a
/// hovering or recovering fly's mean vertical acceleration is near zero. A falling fly is
/// neither upright nor recovered, whatever its attitude (issue 32, item 9).
pub fn falling(s: &Series, wingbeat_frequency_hz: f64) -> bool {
    let n = s.wingbeat.len().min(s.vz_m_s.len());
    let last = s.wingbeat.get(n.wrapping_sub(1)).copied().unwrap_or(0.0);
    let pts: Vec<(f64, f64)> = (0..n)
        .filter(|&i| s.wingbeat[i] >= last / 2.0)
        .map(|i| (s.wingbeat[i] / wingbeat_frequency_hz, s.vz_m_s[i]))
        .filter(|(t, v)| t.is_finite() && v.is_finite())
        .collect();
    if pts.len() < 3 {
        return false;
    }
    let m = pts.len() as f64;
    let (tm, vm) = pts
        .iter()
        .fold((0.0, 0.0), |(a, b), (t, v)| (a + t / m, b + v / m));
    let (stt, stv) = pts.iter().fold((0.0, 0.0), |(a, b), (t, v)| {
        (a + (t - tm) * (t - tm), b + (t - tm) * (v - vm))
    });
    stt > 0.0 && stv / stt < -0.5 * G_M_S2
}

/// Computes the summary of a series, pitch taken relative to `reference_pitch_deg`; with the
/// wingbeat frequency, a falling fly ([`falling`]) is neither upright nor recovered on any
/// axis.
pub fn summarize(s: &Series, reference_pitch_deg: f64, wingbeat_frequency_hz: f64) -> Summary {
    let fell = falling(s, wingbeat_frequency_hz);
    let n = s.wingbeat.len();
    // Distance from upright (wrapped), from the unwrapped pitch; the unwrapped one for extremes.
    let unwrapped = pitch_from_trim_deg(s, reference_pitch_deg);
    let err: Vec<f64> = unwrapped.iter().map(|e| wrap_deg(*e)).collect();
    let last_wb = s.wingbeat.last().copied().unwrap_or(0.0);
    let half = s
        .wingbeat
        .iter()
        .position(|w| *w >= last_wb / 2.0)
        .unwrap_or(0);
    let with_q = s.q.len() == n;
    let (roll, yaw): (Vec<f64>, Vec<f64>) = if with_q {
        attitude_series(&s.q).into_iter().unzip()
    } else {
        // A series without quaternions: its Euler columns as written.
        (s.roll_deg.clone(), s.yaw_deg.clone())
    };
    let tilt = if with_q {
        tilt_series(&s.q, reference_pitch_deg)
    } else {
        (0..n).map(|i| err[i].abs().max(roll[i].abs())).collect()
    };
    let max_tilt = tilt.iter().fold(0.0f64, |m, e| m.max(e.abs()));
    // Upright: the body's vertical axis within 45 degrees of its trimmed direction over the
    // whole second half.
    let upright = !fell && (half..n).all(|i| tilt[i] < 45.0);
    let (all, all_at) = recovery_of(
        &s.wingbeat,
        |i| err[i].abs().max(roll[i].abs()).max(yaw[i].abs()),
        5.0,
    );
    let z0 = s.z_m.first().copied().unwrap_or(0.0);
    let zmin = s.z_m.iter().copied().fold(f64::INFINITY, f64::min);
    let drift = match (s.x_m.first(), s.y_m.first(), s.x_m.last(), s.y_m.last()) {
        (Some(x0), Some(y0), Some(x1), Some(y1)) => ((x1 - x0).powi(2) + (y1 - y0).powi(2)).sqrt(),
        _ => 0.0,
    };
    let speed = match (s.vx_m_s.last(), s.vy_m_s.last()) {
        (Some(vx), Some(vy)) => (vx * vx + vy * vy).sqrt(),
        _ => 0.0,
    };
    Summary {
        wingbeats_simulated: last_wb,
        reference_pitch_deg,
        pitch: AxisError::of(&s.wingbeat, &unwrapped, &err, half),
        roll: AxisError::of(&s.wingbeat, &roll, &roll, half),
        yaw: AxisError::of(&s.wingbeat, &yaw, &yaw, half),
        tilt: Tilt {
            rms_deg: rms_from(&tilt, half),
            max_deg: max_tilt,
            final_deg: tilt.last().copied().unwrap_or(0.0),
        },
        stayed_upright: upright,
        recovered_all_axes: all,
        recovery_all_axes_wingbeats: all_at,
        heading_change_deg: match (yaw.first(), yaw.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        },
        altitude_lost_m: if zmin.is_finite() { z0 - zmin } else { 0.0 },
        final_horizontal_drift_m: drift,
        final_horizontal_speed_m_s: speed,
        growth_efold_wingbeats: efold(&s.wingbeat, &err),
        delay_flown: None,
    }
    .fallen(fell)
}

/// In `wall` clock mode: the distribution of the measured sensing-to-arrival latency
/// (`latency_wall_s`) and of the delay it gave in simulated wingbeats (`applied_delay_wb`).
/// `None` for lockstep runs, whose delays are the configured ones.
pub fn latency_distribution(log: &ExchangeLog) -> anyhow::Result<Option<serde_json::Value>> {
    let Some(rows) = &log.latencies else {
        return Ok(None);
    };
    let mut wall = Vec::new();
    let mut wb = Vec::new();
    for &(l, d) in rows {
        if let Some(l) = l {
            wall.push(l);
            wb.push(d.ok_or_else(|| {
                anyhow!(
                    "{}: a row with latency_wall_s has no applied_delay_wb",
                    log.source
                )
            })?);
        }
    }
    if wall.is_empty() {
        return Ok(None);
    }
    let pct = |v: &mut Vec<f64>, p: f64| {
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * p).round() as usize]
    };
    let stats = |v: &mut Vec<f64>, scale: f64| {
        serde_json::json!({
            "p50": pct(v, 0.5) * scale, "p90": pct(v, 0.9) * scale, "p99": pct(v, 0.99) * scale,
            "max": pct(v, 1.0) * scale, "min": pct(v, 0.0) * scale,
        })
    };
    Ok(Some(serde_json::json!({
        "commands": wall.len(),
        "sensing_to_arrival_wall_ms": stats(&mut wall, 1e3),
        "applied_delay_wingbeats": stats(&mut wb, 1.0),
    })))
}

/// Measurements whose command acted later than `schedule.delay_wingbeats` asks
/// (`exchanges.csv`'s `raised` column), and the delays every command acted with. In lockstep
/// the schedule serves every delay, so none is raised; in `wall` clock mode a command acts when
/// it arrives, and one that arrives after the step it asked for counts here.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RaisedDelays {
    /// Measurements whose delay was raised.
    pub measurements: u64,
    /// Measurements in the run.
    pub of: u64,
    /// The delay asked for, wingbeats.
    pub requested_delay_wingbeats: f64,
    /// The shortest and longest delay the raised ones acted with, wingbeats (`None` when none
    /// was raised).
    pub applied_delay_wingbeats_min: Option<f64>,
    pub applied_delay_wingbeats_max: Option<f64>,
    /// The shortest and longest delay any command acted with, wingbeats (`None` without
    /// measurements): `Td` rounded up to the next integration step when nothing is raised.
    pub every_applied_delay_wingbeats_min: Option<f64>,
    pub every_applied_delay_wingbeats_max: Option<f64>,
}

impl RaisedDelays {
    fn new(requested: f64) -> Self {
        RaisedDelays {
            measurements: 0,
            of: 0,
            requested_delay_wingbeats: requested,
            applied_delay_wingbeats_min: None,
            applied_delay_wingbeats_max: None,
            every_applied_delay_wingbeats_min: None,
            every_applied_delay_wingbeats_max: None,
        }
    }

    fn add(&mut self, raised: bool, applied: f64) {
        self.of += 1;
        let lo = self
            .every_applied_delay_wingbeats_min
            .get_or_insert(applied);
        *lo = lo.min(applied);
        let hi = self
            .every_applied_delay_wingbeats_max
            .get_or_insert(applied);
        *hi = hi.max(applied);
        if raised {
            self.measurements += 1;
            let lo = self.applied_delay_wingbeats_min.get_or_insert(applied);
            *lo = lo.min(applied);
            let hi = self.applied_delay_wingbeats_max.get_or_insert(applied);
            *hi = hi.max(applied);
        }
    }

    /// The stderr line of a run whose delays are raised (`None` when none is).
    pub fn warning(&self) -> Option<String> {
        let (lo, hi) = (
            self.applied_delay_wingbeats_min?,
            self.applied_delay_wingbeats_max?,
        );
        let applied = if (hi - lo).abs() < 1e-9 {
            format!("{}", round6(lo))
        } else {
            format!("{} to {}", round6(lo), round6(hi))
        };
        Some(format!(
            "flyloop: note: schedule.delay_wingbeats = {}: {} of {} commands acted later than \
             asked, {applied} wingbeats after sensing (summary.json delay_raised; \
             exchanges.csv column raised)",
            round6(self.requested_delay_wingbeats),
            self.measurements,
            self.of
        ))
    }
}

fn round6(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

/// What the schedule will do to the delays of a run of `wingbeats`, before it flies: every
/// measurement the sensors will take, and whether its delay is raised.
pub fn raised_by_schedule(schedule: &protocol::schedule::Schedule, wingbeats: u64) -> RaisedDelays {
    let mut r = RaisedDelays::new(schedule.delay_wb);
    let spw = schedule.steps_per_wingbeat() as f64;
    // As `exchanges.csv` logs them: the commands that act before the run ends.
    let end = wingbeats * schedule.steps_per_wingbeat() as u64;
    for e in schedule.exchanges().take_while(|e| e.end_step <= end) {
        for req in schedule.requests_in(&e) {
            let a = schedule.action(req.index);
            if a.step < end {
                r.add(a.raised, a.step as f64 / spw - req.t_wb);
            }
        }
    }
    r
}

/// The raised delays as flown, from the exchange log (`None` without its columns or rows).
pub fn raised_in_exchanges(log: &ExchangeLog) -> Option<RaisedDelays> {
    let mut r: Option<RaisedDelays> = None;
    for &(raised, req, app) in log.delays.as_deref().unwrap_or_default() {
        r.get_or_insert(RaisedDelays::new(req)).add(raised, app);
    }
    r
}

/// Wraps an angle difference into [-180, 180).
pub fn wrap_deg(a: f64) -> f64 {
    (a + 180.0).rem_euclid(360.0) - 180.0
}

/// The e-folding time (wingbeats) of the fastest-growing mode seen in the pitch error, by
/// Prony's method on the stroke-synchronous samples (one per wingbeat, at whole wingbeats): the
/// deviation of a linearized periodic flight obeys `x[n+1] = M x[n]`, so its pitch obeys a
/// linear recurrence whose order is the state's dimension. We fit
/// `e[n] = a1 e[n-1] + ... + a4 e[n-4] + c` by least squares over the stretch where the error
/// stays below 25 degrees (the linear range; `c` absorbs the offset of the periodic orbit from
/// the trim pitch), and the largest root modulus |mu| of `z^4 - a1 z^3 - ... - a4` gives
/// `1 / ln |mu|`. Unlike a fit to the running maximum of |e|, this is exact for an oscillating
/// mode whose period is longer than its growth time. `None` when the error does not grow or
/// the stretch is too short (fewer than 16 wingbeats).
pub fn efold(wb: &[f64], err: &[f64]) -> Option<f64> {
    const ORDER: usize = 4;
    let mut e: Vec<f64> = Vec::new();
    for (w, x) in wb.iter().zip(err) {
        if (w - w.round()).abs() < 1e-9 {
            // A non-finite error ends the fit's data (the sim stops such a flight; no fit
            // runs on what follows it).
            if !x.is_finite() || x.abs() >= 25.0 {
                break;
            }
            e.push(*x);
        }
    }
    if e.len() < 16 {
        return None;
    }
    let rows = e.len() - ORDER;
    let a = nalgebra::DMatrix::from_fn(rows, ORDER + 1, |r, c| {
        if c < ORDER {
            e[r + ORDER - 1 - c]
        } else {
            1.0
        }
    });
    let b = nalgebra::DVector::from_fn(rows, |r, _| e[r + ORDER]);
    let coef = a.svd(true, true).solve(&b, 1e-12).ok()?;
    let mut companion = nalgebra::DMatrix::<f64>::zeros(ORDER, ORDER);
    for c in 0..ORDER {
        companion[(0, c)] = coef[c];
    }
    for r in 1..ORDER {
        companion[(r, r - 1)] = 1.0;
    }
    let largest = companion
        .complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max);
    (largest > 1.0 && largest.is_finite()).then(|| 1.0 / largest.ln())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cut_off_last_line_is_left_out_and_any_other_cut_line_is_refused() {
        let d = std::env::temp_dir().join(format!("flyloop-summary-cut-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join(protocol::rundir::TIMESERIES);
        let header = protocol::rundir::timeseries::header();
        let row = |w: f64| {
            let mut f = vec!["0".to_string(); protocol::rundir::timeseries::ALL.len()];
            f[2] = format!("{w:?}");
            f[10] = "1.0".into();
            f.join(",")
        };
        let whole = format!("{header}\n{}\n{}\n", row(0.0), row(0.05));
        // Cut inside the last field: as many fields as the header, but no line end.
        let cut = format!("{whole}{}", &row(0.1)[..row(0.1).len() - 1]);
        std::fs::write(&p, &cut).unwrap();
        assert_eq!(read_series(&p).unwrap().wingbeat, vec![0.0, 0.05]);
        let cut_inside = format!("{header}\n{}\n{}\n", &row(0.0)[..9], row(0.05));
        std::fs::write(&p, &cut_inside).unwrap();
        let e = read_series(&p).unwrap_err().to_string();
        assert!(e.contains("line 2"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn efold_of_an_oscillating_mode_beside_slow_stable_ones_is_its_growth_time() {
        // A growing oscillation (e-folding 19 wingbeats, period 52: longer than its growth)
        // plus two slowly decaying modes and an offset, sampled 20 times a wingbeat.
        let wb: Vec<f64> = (0..1400).map(|i| i as f64 * 0.05).collect();
        let err: Vec<f64> = wb
            .iter()
            .map(|w| {
                let grow = (w / 19.0).exp() * (std::f64::consts::TAU * w / 52.0 + 0.3).cos();
                0.8 * grow + 0.5 * 0.98f64.powf(*w) - 0.3 * 0.86f64.powf(*w) + 0.2
            })
            .collect();
        let t = efold(&wb, &err).unwrap();
        assert!((t - 19.0).abs() < 0.05, "{t}");
        // A decaying error has no growth time.
        let calm: Vec<f64> = wb.iter().map(|w| (-w / 5.0).exp()).collect();
        assert_eq!(efold(&wb, &calm), None);
    }

    #[test]
    fn efold_fits_only_the_finite_data_before_a_non_finite_value() {
        let wb: Vec<f64> = (0..1400).map(|i| i as f64 * 0.05).collect();
        let grow = |w: f64| 0.5 * (w / 19.0).exp() * (std::f64::consts::TAU * w / 52.0).cos();
        let mut err: Vec<f64> = wb.iter().map(|w| grow(*w)).collect();
        for x in err.iter_mut().skip(600) {
            *x = f64::NAN;
        }
        let finite = efold(&wb[..600], &err[..600]);
        assert!(finite.is_some_and(f64::is_finite));
        assert_eq!(efold(&wb, &err), finite);
    }

    #[test]
    fn recovery_is_the_start_of_the_last_stretch_inside_5_degrees() {
        let wb: Vec<f64> = (0..400).map(|i| i as f64 * 0.5).collect();
        let pitch: Vec<f64> = wb.iter().map(|w| 45.0 + 30.0 * (-w / 3.0).exp()).collect();
        let s = Series {
            wingbeat: wb.clone(),
            pitch_deg: pitch,
            roll_deg: vec![0.0; 400],
            yaw_deg: vec![0.0; 400],
            x_m: vec![0.0; 400],
            y_m: vec![0.0; 400],
            z_m: vec![0.0; 400],
            vx_m_s: vec![0.0; 400],
            vy_m_s: vec![0.0; 400],
            vz_m_s: vec![0.0; 400],
            q: vec![],
            pitch_from_trim_deg: vec![],
        };
        let sum = summarize(&s, 45.0, 200.0);
        assert!(sum.pitch.recovered);
        // 30 exp(-w/3) = 5 at w = 3 ln 6 = 5.375: the first sample after that is 5.5.
        assert_eq!(sum.pitch.recovery_wingbeats, Some(5.5));
        assert!(sum.stayed_upright);
        assert_eq!(wrap_deg(190.0), -170.0);
    }

    /// A body rolled about its long axis at the trim pitch, the roll decaying from 60 degrees,
    /// and then turned upside down: the roll, tilt and recovery fields against their analytic
    /// values; a fly rolled upside down has not stayed upright although its pitch is trim.
    #[test]
    fn lateral_fields_of_a_pure_roll_and_a_pure_turn() {
        use sensors::attitude::from_euler_angles;
        let p0 = 47.5f64;
        let series = |roll: &dyn Fn(f64) -> f64, yaw: &dyn Fn(f64) -> f64| {
            let wb: Vec<f64> = (0..400).map(|i| i as f64 * 0.5).collect();
            let q: Vec<[f64; 4]> = wb
                .iter()
                .map(|&w| {
                    let q = from_euler_angles(
                        p0.to_radians(),
                        roll(w).to_radians(),
                        yaw(w).to_radians(),
                    );
                    [q.w, q.x, q.y, q.z]
                })
                .collect();
            let n = wb.len();
            Series {
                wingbeat: wb,
                pitch_deg: vec![p0; n],
                roll_deg: vec![0.0; n],
                yaw_deg: vec![0.0; n],
                x_m: vec![0.0; n],
                y_m: vec![0.0; n],
                z_m: vec![0.0; n],
                vx_m_s: vec![0.0; n],
                vy_m_s: vec![0.0; n],
                vz_m_s: vec![0.0; n],
                q,
                pitch_from_trim_deg: vec![0.0; n],
            }
        };
        let s = series(&|w| 60.0 * (-w / 4.0).exp(), &|_| 0.0);
        let sum = summarize(&s, p0, 200.0);
        assert!((sum.roll.max_abs_deg - 60.0).abs() < 1e-9);
        // Tilt of a roll phi about the long axis pitched p0: acos(1 - cos^2 p0 (1 - cos phi)).
        let tilt = |phi: f64| {
            (1.0 - p0.to_radians().cos().powi(2) * (1.0 - phi.to_radians().cos()))
                .acos()
                .to_degrees()
        };
        assert!((sum.tilt.max_deg - tilt(60.0)).abs() < 1e-9);
        // 60 exp(-w/4) = 5 at w = 4 ln 12 = 9.94: recovered from the sample at 10.
        assert!(sum.roll.recovered && sum.roll.recovery_wingbeats == Some(10.0));
        assert!(sum.yaw.recovered && sum.heading_change_deg.abs() < 1e-9);
        assert!(sum.recovered_all_axes && sum.recovery_all_axes_wingbeats == Some(10.0));
        assert!(sum.stayed_upright && sum.pitch.recovered);

        // Upside down in roll from the start, pitch at trim; and a steady turn of 2 turns.
        let s = series(&|_| 179.0, &|w| 3.6 * w);
        let sum = summarize(&s, p0, 200.0);
        assert!(!sum.stayed_upright, "upside down is not upright");
        assert!(sum.pitch.recovered, "the pitch alone is at trim");
        assert!((sum.tilt.max_deg - tilt(179.0)).abs() < 1e-9);
        assert!(tilt(180.0) > 84.99 && tilt(180.0) < 85.01, "180 - 2 p0");
        assert!((sum.heading_change_deg - 3.6 * 199.5).abs() < 1e-6);
    }

    /// A `pid-3axis` flight on halteres (yaw start 90) was summarised `stayed_upright` beside
    /// an RMS pitch error of 97 degrees. The tilt rule does see a pitch that large: a body held
    /// 97 degrees nose-up from trim at its hover heading is 97 degrees from upright and has
    /// not stayed upright. What that flight did was turn its heading round: the pitch from trim
    /// (`sim::pitch`, the nose's angle in the world's vertical x-z plane, a pitch-only
    /// definition) reads `180 - 2 p0` for a fly at its trim pitch facing the other way, while
    /// its vertical axis is where the hover has it.
    #[test]
    fn the_tilt_sees_a_97_degree_pitch_and_not_a_heading_reversal() {
        use sensors::attitude::from_euler_angles;
        let p0 = 47.5f64;
        let series = |pitch: f64, yaw: f64| {
            let wb: Vec<f64> = (0..100).map(|i| i as f64 * 0.5).collect();
            let q = from_euler_angles((p0 + pitch).to_radians(), 0.0, yaw.to_radians());
            let n = wb.len();
            Series {
                wingbeat: wb,
                pitch_deg: vec![0.0; n],
                roll_deg: vec![0.0; n],
                yaw_deg: vec![0.0; n],
                x_m: vec![0.0; n],
                y_m: vec![0.0; n],
                z_m: vec![0.0; n],
                vx_m_s: vec![0.0; n],
                vy_m_s: vec![0.0; n],
                vz_m_s: vec![0.0; n],
                q: vec![[q.w, q.x, q.y, q.z]; n],
                pitch_from_trim_deg: vec![],
            }
        };
        let pitched = summarize(&series(97.0, 0.0), p0, 200.0);
        assert!((pitched.pitch.rms_deg - 97.0).abs() < 1e-6, "{pitched:?}");
        assert!((pitched.tilt.rms_deg - 97.0).abs() < 1e-6, "{pitched:?}");
        assert!(!pitched.stayed_upright);
        let turned = summarize(&series(0.0, 180.0), p0, 200.0);
        assert!(turned.tilt.max_deg < 1e-6, "{turned:?}");
        assert!(turned.stayed_upright);
        assert!(
            (turned.pitch.rms_deg - (180.0 - 2.0 * p0)).abs() < 1e-6,
            "{turned:?}"
        );
    }

    /// Issue 32, item 9: a fly in free fall at trim attitude (no aerodynamic force) was
    /// summarised as upright and recovered. The same series hovering is both.
    #[test]
    fn a_falling_fly_is_neither_upright_nor_recovered() {
        let f = 200.0;
        let wb: Vec<f64> = (0..200).map(|i| i as f64 * 0.1).collect();
        let series = |vz: &dyn Fn(f64) -> f64| Series {
            wingbeat: wb.clone(),
            pitch_deg: vec![45.0; 200],
            roll_deg: vec![0.0; 200],
            yaw_deg: vec![0.0; 200],
            x_m: vec![0.0; 200],
            y_m: vec![0.0; 200],
            z_m: wb.iter().map(|w| -0.5 * G_M_S2 * (w / f).powi(2)).collect(),
            vx_m_s: vec![0.0; 200],
            vy_m_s: vec![0.0; 200],
            vz_m_s: wb.iter().map(|w| vz(*w)).collect(),
            q: vec![],
            pitch_from_trim_deg: vec![],
        };
        let free_fall = series(&|w| -G_M_S2 * w / f);
        assert!(falling(&free_fall, f));
        let sum = summarize(&free_fall, 45.0, f);
        assert!(!sum.stayed_upright && !sum.pitch.recovered, "{sum:?}");
        assert_eq!(sum.pitch.recovery_wingbeats, None);
        assert!(!sum.roll.recovered && !sum.yaw.recovered && !sum.recovered_all_axes);
        // Hovering: vertical velocity oscillating within the wingbeat around zero.
        let hover = series(&|w| 0.02 * (std::f64::consts::TAU * w).sin());
        assert!(!falling(&hover, f));
        let sum = summarize(&hover, 45.0, f);
        assert!(sum.stayed_upright && sum.pitch.recovered, "{sum:?}");
    }

    #[test]
    fn the_30_degree_crossing_ignores_a_start_beyond_it() {
        // Starts at 30.3 (the default perturbation, from the orbit) and wobbles across 30
        // within the first wingbeat: no crossing; it comes back, then diverges past 30.
        let err = [30.3, 29.9, 30.1, 20.0, 5.0, 29.0, 31.0, 40.0];
        assert_eq!(first_crossing(&err, 30.0, 5.0), Some(6));
        assert_eq!(first_crossing(&err[..6], 30.0, 5.0), None);
        // Starts beyond and never comes back within: no crossing.
        assert_eq!(first_crossing(&[45.0, 60.0, 90.0], 30.0, 5.0), None);
        // A 1-degree nudge that grows.
        assert_eq!(first_crossing(&[1.0, -10.0, -30.5], 30.0, 5.0), Some(2));
    }
}
