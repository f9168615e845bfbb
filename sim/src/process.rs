//! The sim as a stage of the closed loop, and the `flyloop-sim` process around it.
//!
//! [`SimStage`] owns the flight, the schedule and the run directory's time series. It is driven
//! the same way by the multi-process main ([`serve`]) and by the launcher's in-process twin, so
//! both write the same bytes: the stage integrates one exchange interval at a time, publishes
//! the interval's record, and accepts commands and measurements in index order.

use crate::{FlightSetup, FlightSim};
use anyhow::{bail, Context};
use protocol::circuit_to_sim::{Command, CommandBatch};
use protocol::modes::{Mode, MAX_MODES};
use protocol::rundir;
use protocol::scenario::{section, ClockConfig, ClockMode, OutputConfig, RunConfig};
use protocol::schedule::{Action, Schedule, ScheduleConfig};
use protocol::sensors_to_circuit::{Afferent, Measurement, MeasurementBatch};
use protocol::sim_to_sensors::{AppliedCommand, IntervalRecord, MAX_APPLIED_PER_INTERVAL};
use protocol::Header;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};
use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

pub mod serve;
pub use serve::{serve, ServeArgs};

/// The `[fly]` section of a scenario: which fly, which kinematics, which aerodynamics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlySection {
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

impl Default for FlySection {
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
pub struct PulseSection {
    pub start_wingbeats: f64,
    pub duration_wingbeats: f64,
    pub torque_body_nm: [f64; 3],
}

/// The `[perturbation]` section: how the flight is disturbed.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerturbationSection {
    /// Initial pitch offset from trimmed hover, degrees (nose up positive).
    pub pitch_deg: f64,
    /// Initial roll, degrees (right wing down positive).
    pub roll_deg: f64,
    /// Initial yaw, degrees (nose left positive).
    pub yaw_deg: f64,
    /// Initial body angular velocity, deg/s, body frame.
    pub omega_body_deg_s: [f64; 3],
    /// A torque pulse.
    pub pulse: Option<PulseSection>,
}

/// The `[gusts]` section: seeded random torque and force pulses on the body. Start times are
/// a Poisson process of `rate_per_wingbeat` (exponential waiting times); each pulse lasts
/// `duration_wingbeats` and holds a constant body-frame torque and force whose components are
/// independent Gaussians of mean zero and the standard deviations given per axis; overlapping
/// pulses add; the force acts at the fly's centre of mass. Rate 0 (the default): no gusts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GustsSection {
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

impl Default for GustsSection {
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

impl GustsSection {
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

/// The resolved settings the sim stage needs.
#[derive(Debug, Clone)]
pub struct SimSettings {
    pub run: RunConfig,
    pub clock: ClockConfig,
    pub schedule: Schedule,
    pub output: OutputConfig,
    pub setup: FlightSetup,
}

fn resolve(base_dir: &Path, p: &str) -> PathBuf {
    let path = Path::new(p);
    if path.is_absolute() {
        path.to_path_buf()
    } else {
        base_dir.join(path)
    }
}

impl SimSettings {
    /// Reads the sim's sections of a scenario; relative paths are taken from `base_dir`.
    pub fn from_table(table: &toml::Table, base_dir: &Path) -> anyhow::Result<Self> {
        let run: RunConfig = section(table, "run")?;
        let clock: ClockConfig = section(table, "clock")?;
        let sched_cfg: ScheduleConfig = section(table, "schedule")?;
        let schedule = Schedule::new(&sched_cfg)?;
        let output: OutputConfig = section(table, "output")?;
        let fly: FlySection = section(table, "fly")?;
        let pert: PerturbationSection = section(table, "perturbation")?;
        if run.wingbeats == 0 || run.wingbeats > 100_000 {
            bail!("run.wingbeats = {}: allowed 1 to 100000", run.wingbeats);
        }
        let spw = schedule.steps_per_wingbeat();
        if output.samples_per_wingbeat == 0 || !spw.is_multiple_of(output.samples_per_wingbeat) {
            bail!(
                "output.samples_per_wingbeat = {}: must divide the {spw} integration steps per wingbeat",
                output.samples_per_wingbeat
            );
        }
        let gusts: GustsSection = section(table, "gusts")?;
        let mut setup = crate::process::flight_setup(&fly, &pert, &schedule, base_dir)?;
        setup.gusts = gusts.gusts(run.wingbeats as f64)?;
        Ok(Self {
            run,
            clock,
            schedule,
            output,
            setup,
        })
    }
}

/// Builds the flight setup from the scenario sections.
pub fn flight_setup(
    fly: &FlySection,
    pert: &PerturbationSection,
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

/// Whether every state value of a sample is a finite number.
fn sample_is_finite(s: &protocol::sim_to_sensors::BodySample) -> bool {
    s.position_m
        .iter()
        .chain(&s.velocity_m_s)
        .chain(&s.quaternion_wxyz)
        .chain(&s.omega_body_rad_s)
        .all(|x| x.is_finite())
}

/// What the sim writes next to the time series, for the launcher's summary.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SimInfo {
    pub reference_pitch_deg: f64,
    pub wingbeat_frequency_hz: f64,
    pub dt_s: f64,
    pub steps_per_wingbeat: u32,
    pub intervals: u64,
    pub wingbeats: u64,
    /// Where the unperturbed flight started: `periodic-orbit` or `held-body-mean`.
    #[serde(default)]
    pub hover_start: String,
    /// For `periodic-orbit`: the shooting residual `max |P(x) - x|` (SI); for
    /// `held-body-mean`: why the orbit was not used, if it was asked for.
    #[serde(default)]
    pub hover_start_note: String,
}

/// Intervals of a headless stage: more than any run, few enough that step counts stay far
/// from overflow.
const HEADLESS_INTERVALS: u64 = 1 << 40;

/// The sim stage: the flight, the schedule, and the writers of `timeseries.csv` and
/// `exchanges.csv`.
pub struct SimStage {
    flight: FlightSim,
    settings: SimSettings,
    run_id: u64,
    instance_id: u64,
    intervals: u64,
    next_interval: u64,
    commands_received: u64,
    /// Commands scheduled but not yet acting, with their action.
    scheduled: VecDeque<(Command, Action)>,
    /// Commands received ahead of their turn (from a second circuit during a hand-over), by
    /// measurement index, with their source.
    early_commands: BTreeMap<u64, (Command, Source)>,
    /// Commands taken, waiting for their measurement to be logged.
    unlogged_commands: VecDeque<Taken>,
    /// Measurements received, waiting for their command, by index.
    unlogged_measurements: BTreeMap<u64, Measurement>,
    /// Next measurement index expected from the sensors (repeats below it are dropped).
    next_measurement: u64,
    next_logged: u64,
    /// Where the commands come from now, and the segment number of the time series.
    source: Option<Source>,
    segment: u32,
    /// Segment changes ahead: (step from which, segment).
    segment_changes: VecDeque<(u64, u32)>,
    row_segment: u32,
    /// The last accepted amplitudes (what `hold` keeps).
    last_amplitudes: [f64; MAX_MODES],
    /// Commands rejected so far: stderr gets the first and, at the end, the count.
    rejected: u64,
    events: Option<File>,
    /// `None` in a headless stage ([`SimStage::fork`]): nothing is written. At
    /// `output.level = "summary"` these two are `None` and `record` holds the rows instead.
    timeseries: Option<RowFile>,
    exchanges: Option<RowFile>,
    /// `summary-input.bin`: the rows the summary needs, in binary (`output.level = "summary"`).
    record: Option<crate::record::RecordFile>,
    used_modes: Vec<Mode>,
    sequence: u64,
    open_loop: bool,
    run_dir: PathBuf,
    /// The unwrapped pitch from trim of the rows written so far (`pitch_from_trim_deg`).
    pitch_from_trim: crate::pitch::PitchFromTrim,
    /// Wall clock at the start of the first interval (timing only, never in the results).
    loop_started: Option<std::time::Instant>,
    /// In wall mode: wall seconds per simulated second.
    wall_slowdown: Option<f64>,
}

/// A CSV file of the run directory, written a whole row at a time: its buffer only ever
/// reaches the file in whole rows, and [`RowFile::flush`] (at the end of every exchange
/// interval) puts them on disk, so a process killed at any moment leaves whole rows up to its
/// last interval. Every failure names the file.
struct RowFile {
    path: PathBuf,
    out: BufWriter<File>,
    row: String,
}

impl RowFile {
    fn create(path: &Path) -> anyhow::Result<Self> {
        let file =
            File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        Ok(Self {
            path: path.to_path_buf(),
            out: BufWriter::with_capacity(1 << 16, file),
            row: String::with_capacity(1024),
        })
    }

    /// The row being built (empty at the start of a row).
    fn row(&mut self) -> &mut String {
        &mut self.row
    }

    /// Ends the row and hands it to the buffer in one piece.
    fn end_row(&mut self) -> anyhow::Result<()> {
        self.row.push('\n');
        let r = self.out.write_all(self.row.as_bytes());
        self.row.clear();
        r.with_context(|| format!("cannot write {}", self.path.display()))
    }

    fn flush(&mut self) -> anyhow::Result<()> {
        self.out
            .flush()
            .with_context(|| format!("cannot write {}", self.path.display()))
    }
}

/// Where a command came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// The circuit process with this instance id.
    Circuit(u64),
    /// The fallback, holding the last command.
    Hold,
    /// The fallback, back to the trimmed wingstroke.
    OpenLoop,
}

impl Source {
    fn label(self) -> String {
        let mut s = String::new();
        self.write_label(&mut s);
        s
    }

    /// Appends the label (as `exchanges.csv` and the events name the source) to `w`.
    fn write_label(self, w: &mut String) {
        match self {
            Source::Circuit(i) => {
                let _ = write!(w, "circuit-{i}");
            }
            Source::Hold => w.push_str("fallback-hold"),
            Source::OpenLoop => w.push_str("fallback-open-loop"),
        }
    }
}

/// A command taken by the sim, with its action and the facts for the exchange log.
#[derive(Debug, Clone, Copy)]
struct Taken {
    command: Command,
    action: Action,
    source: Source,
    segment: u32,
    rejected: bool,
    latency_wall_s: Option<f64>,
}

/// Columns of `timeseries.csv` (named in [`protocol::rundir::timeseries`]).
pub const TIMESERIES_COLUMNS: &[&str] = rundir::timeseries::ALL;

impl SimStage {
    /// Builds the stage and creates the run directory's time-series files.
    pub fn new(
        settings: SimSettings,
        run_dir: &Path,
        run_id: u64,
        instance_id: u64,
    ) -> anyhow::Result<Self> {
        let flight = FlightSim::new(&settings.setup).context("cannot set up the flight")?;
        if let crate::HoverStartUsed::HeldBodyMean {
            reason: Some(reason),
        } = flight.hover_start()
        {
            eprintln!(
                "flyloop-sim: no periodic orbit near hover ({reason}); the flight starts from \
                 the held-body mean instead (sim.json says so)"
            );
        }
        let intervals = settings.schedule.intervals_for(settings.run.wingbeats);
        let used_modes: Vec<Mode> = Mode::ALL.to_vec();
        let (timeseries, exchanges, record) = Self::create_files(&settings, run_dir, &used_modes)?;
        let info = SimInfo {
            reference_pitch_deg: flight.reference_pitch_rad().to_degrees(),
            wingbeat_frequency_hz: flight.wingbeat_frequency_hz(),
            dt_s: flight.dt_s(),
            steps_per_wingbeat: flight.steps_per_wingbeat(),
            intervals,
            wingbeats: settings.run.wingbeats,
            hover_start: flight.hover_start().name().to_string(),
            hover_start_note: match flight.hover_start() {
                crate::HoverStartUsed::PeriodicOrbit {
                    residual,
                    iterations,
                } => format!("residual {residual:.1e} after {iterations} Newton iterations"),
                crate::HoverStartUsed::HeldBodyMean { reason } => {
                    reason.clone().unwrap_or_default()
                }
            },
        };
        std::fs::write(
            run_dir.join(rundir::SIM_INFO),
            serde_json::to_string_pretty(&info)?,
        )
        .with_context(|| format!("cannot write {}", run_dir.join(rundir::SIM_INFO).display()))?;
        let mut stage = Self {
            flight,
            settings,
            run_id,
            instance_id,
            intervals,
            next_interval: 0,
            commands_received: 0,
            scheduled: VecDeque::new(),
            early_commands: BTreeMap::new(),
            unlogged_commands: VecDeque::new(),
            unlogged_measurements: BTreeMap::new(),
            next_measurement: 0,
            next_logged: 0,
            source: None,
            segment: 0,
            segment_changes: VecDeque::new(),
            row_segment: 0,
            last_amplitudes: [0.0; MAX_MODES],
            rejected: 0,
            events: None,
            timeseries,
            exchanges,
            record,
            used_modes,
            sequence: 0,
            open_loop: false,
            run_dir: run_dir.to_path_buf(),
            pitch_from_trim: crate::pitch::PitchFromTrim::new(info.reference_pitch_deg),
            loop_started: None,
            wall_slowdown: None,
        };
        if stage.settings.clock.mode == ClockMode::Wall {
            stage.wall_slowdown = Some(stage.settings.clock.slowdown);
        }
        stage.write_row()?;
        Ok(stage)
    }

    /// The files of the flight at its output level, headers on disk: the two CSV files
    /// (`series` and `full`), or `summary-input.bin` (`summary`).
    #[allow(clippy::type_complexity)]
    fn create_files(
        settings: &SimSettings,
        run_dir: &Path,
        used_modes: &[Mode],
    ) -> anyhow::Result<(
        Option<RowFile>,
        Option<RowFile>,
        Option<crate::record::RecordFile>,
    )> {
        if !settings.output.level.writes_series() {
            let mut record =
                crate::record::RecordFile::create(&run_dir.join(rundir::SUMMARY_INPUT))?;
            record.flush()?;
            return Ok((None, None, Some(record)));
        }
        let mut timeseries = RowFile::create(&run_dir.join(rundir::TIMESERIES))?;
        timeseries.row().push_str(&rundir::timeseries::header());
        timeseries.end_row()?;
        let mut exchanges = RowFile::create(&run_dir.join(rundir::EXCHANGES))?;
        exchanges
            .row()
            .push_str(&rundir::exchanges::header(used_modes));
        exchanges.end_row()?;
        // The headers are on disk before the flight starts.
        timeseries.flush()?;
        exchanges.flush()?;
        Ok((Some(timeseries), Some(exchanges), None))
    }

    pub fn schedule(&self) -> &Schedule {
        &self.settings.schedule
    }

    /// A stage at the start of the run that writes nothing and runs on past the run's end,
    /// around a flight already set up from `settings` (for shooting methods, which build
    /// many loops on one trimmed flight).
    pub fn headless(flight: FlightSim, settings: SimSettings, run_id: u64) -> SimStage {
        let used_modes: Vec<Mode> = Mode::ALL.to_vec();
        let wall_slowdown =
            (settings.clock.mode == ClockMode::Wall).then_some(settings.clock.slowdown);
        let reference_pitch_deg = flight.reference_pitch_rad().to_degrees();
        SimStage {
            flight,
            settings,
            run_id,
            instance_id: 1,
            intervals: HEADLESS_INTERVALS,
            next_interval: 0,
            commands_received: 0,
            scheduled: VecDeque::new(),
            early_commands: BTreeMap::new(),
            unlogged_commands: VecDeque::new(),
            unlogged_measurements: BTreeMap::new(),
            next_measurement: 0,
            next_logged: 0,
            source: None,
            segment: 0,
            segment_changes: VecDeque::new(),
            row_segment: 0,
            last_amplitudes: [0.0; MAX_MODES],
            rejected: 0,
            events: None,
            timeseries: None,
            exchanges: None,
            record: None,
            used_modes,
            sequence: 0,
            open_loop: false,
            run_dir: PathBuf::new(),
            pitch_from_trim: crate::pitch::PitchFromTrim::new(reference_pitch_deg),
            loop_started: None,
            wall_slowdown,
        }
    }

    /// A copy of the stage in its present state that writes nothing and runs on past the
    /// run's end (for shooting methods: the closed-loop Floquet analysis restarts copies of
    /// one state). Its events and files stay with the original.
    pub fn fork(&self) -> SimStage {
        SimStage {
            flight: self.flight.clone(),
            settings: self.settings.clone(),
            run_id: self.run_id,
            instance_id: self.instance_id,
            intervals: HEADLESS_INTERVALS,
            next_interval: self.next_interval,
            commands_received: self.commands_received,
            scheduled: self.scheduled.clone(),
            early_commands: self.early_commands.clone(),
            unlogged_commands: self.unlogged_commands.clone(),
            unlogged_measurements: self.unlogged_measurements.clone(),
            next_measurement: self.next_measurement,
            next_logged: self.next_logged,
            source: self.source,
            segment: self.segment,
            segment_changes: self.segment_changes.clone(),
            row_segment: self.row_segment,
            last_amplitudes: self.last_amplitudes,
            rejected: self.rejected,
            events: None,
            timeseries: None,
            exchanges: None,
            record: None,
            used_modes: self.used_modes.clone(),
            sequence: self.sequence,
            open_loop: self.open_loop,
            run_dir: self.run_dir.clone(),
            pitch_from_trim: self.pitch_from_trim,
            loop_started: None,
            wall_slowdown: self.wall_slowdown,
        }
    }

    /// The flight.
    pub fn flight(&self) -> &FlightSim {
        &self.flight
    }

    /// Replaces the body state (for shooting methods; [`FlightSim::set_state`]).
    pub fn set_body_state(&mut self, body: crate::BodyState) {
        self.flight.set_state(body);
    }

    /// Moves command level `j` of mode `slot` by `h` ([`FlightSim::shift_command_level`]);
    /// the command the `hold` fallback keeps follows the latest level.
    pub fn shift_command_level(&mut self, j: usize, slot: usize, h: f64) {
        self.flight.shift_command_level(j, slot, h);
        if j + 1 == self.flight.command_levels(slot).len() {
            self.last_amplitudes[slot] += h;
        }
    }

    pub fn intervals(&self) -> u64 {
        self.intervals
    }

    pub fn next_interval(&self) -> u64 {
        self.next_interval
    }

    pub fn finished(&self) -> bool {
        self.next_interval >= self.intervals
    }

    /// Flies with the trimmed wingstroke and takes no commands.
    pub fn set_open_loop(&mut self) {
        self.open_loop = true;
    }

    /// True in `wall` clock mode: the sim never waits and applies commands as they arrive.
    pub fn is_wall_clock(&self) -> bool {
        self.wall_slowdown.is_some()
    }

    /// Commands that must have arrived before the next interval can be integrated.
    pub fn commands_needed(&self) -> u64 {
        if self.finished() || self.open_loop || self.is_wall_clock() {
            return 0;
        }
        self.settings
            .schedule
            .commands_needed_before(self.next_interval)
    }

    pub fn commands_received(&self) -> u64 {
        self.commands_received
    }

    /// True when every command due in the next interval is held.
    pub fn ready(&self) -> bool {
        self.commands_received >= self.commands_needed()
    }

    /// Takes the measurements of one interval (for `exchanges.csv`); repeats are dropped.
    pub fn accept_measurements(&mut self, batch: &MeasurementBatch) -> anyhow::Result<()> {
        batch.header.check(self.run_id)?;
        for m in batch.items() {
            if m.index >= self.next_measurement {
                self.unlogged_measurements.insert(m.index, *m);
                self.next_measurement = m.index + 1;
            }
        }
        self.log_exchanges()
    }

    /// Measurements received but not answered yet, grouped by interval (for a replacement
    /// circuit, when the fallback policy is `wait`).
    pub fn unanswered_measurements(&self) -> BTreeMap<u64, Vec<Measurement>> {
        let mut by_interval: BTreeMap<u64, Vec<Measurement>> = BTreeMap::new();
        for (i, m) in self.unlogged_measurements.range(self.commands_received..) {
            by_interval
                .entry(self.settings.schedule.interval_of(*i))
                .or_default()
                .push(*m);
        }
        by_interval
    }

    /// Appends an event to the run's `events.jsonl` (shared with the launcher, line by line).
    pub fn event(&mut self, event: &str, mut fields: serde_json::Value) {
        if self.timeseries.is_none() && self.record.is_none() {
            // A headless stage (a fork) has no run directory of its own.
            return;
        }
        if self.events.is_none() {
            self.events = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(self.run_dir.join(rundir::EVENTS))
                .ok();
        }
        if let Some(o) = fields.as_object_mut() {
            o.insert("event".into(), serde_json::json!(event));
            o.insert("process".into(), serde_json::json!("flyloop-sim"));
            o.insert(
                "wingbeat".into(),
                serde_json::json!(
                    self.flight.step_index() as f64
                        / self.settings.schedule.steps_per_wingbeat() as f64
                ),
            );
        }
        if let Some(f) = self.events.as_mut() {
            // One write per line: lines from several processes never interleave.
            let _ = f.write_all(format!("{fields}\n").as_bytes());
        }
    }

    /// Takes one interval's commands. They may come ahead of their turn (a second circuit
    /// during a hand-over); repeats of commands already taken are dropped.
    pub fn accept_commands(&mut self, batch: &CommandBatch) -> anyhow::Result<()> {
        batch.header.check(self.run_id)?;
        let source = Source::Circuit(batch.header.sender_instance_id);
        for c in batch.items() {
            if c.measurement_index >= self.commands_received {
                self.early_commands
                    .entry(c.measurement_index)
                    .or_insert((*c, source));
            }
        }
        if self.is_wall_clock() {
            // Paced by the wall clock nothing waits for a gap (commands lost with a process
            // that died): whatever arrives is taken, in order.
            if let Some((&first, _)) = self.early_commands.first_key_value() {
                self.commands_received = self.commands_received.max(first);
            }
        }
        while let Some((c, src)) = self.early_commands.remove(&self.commands_received) {
            self.take_command(c, src)?;
        }
        self.log_exchanges()
    }

    /// Where the last command taken came from.
    pub fn current_source(&self) -> Option<Source> {
        self.source
    }

    /// Fills the commands the next interval needs from the fallback policy (the circuit is
    /// lost): `hold` repeats the last command, `open-loop` returns to the trimmed wingstroke.
    pub fn fill_from_fallback(
        &mut self,
        policy: protocol::scenario::FallbackPolicy,
    ) -> anyhow::Result<u64> {
        let source = match policy {
            protocol::scenario::FallbackPolicy::OpenLoop => Source::OpenLoop,
            _ => Source::Hold,
        };
        let mut n = 0;
        // The commands the schedule has due: in lockstep exactly what the sim waits for
        // before the next interval; in wall mode those due an interval earlier (whose
        // measurements have had an interval to arrive), so a lost circuit leaves one row per
        // measurement in both clock modes.
        let due = if self.open_loop {
            0
        } else if self.is_wall_clock() {
            let k = self.next_interval.min(self.intervals).saturating_sub(1);
            self.settings.schedule.commands_needed_before(k)
        } else if self.finished() {
            0
        } else {
            self.settings
                .schedule
                .commands_needed_before(self.next_interval)
        };
        while self.commands_received < due {
            let m = self.commands_received;
            let amplitudes = if source == Source::OpenLoop {
                [0.0; MAX_MODES]
            } else {
                self.last_amplitudes
            };
            let f = self.flight.wingbeat_frequency_hz();
            let c = Command {
                measurement_index: m,
                t_s: self.settings.schedule.request(m).t_wb / f,
                amplitudes,
            };
            self.take_command(c, source)?;
            n += 1;
        }
        // A restarted circuit may answer beyond the filled stretch.
        while let Some((c, src)) = self.early_commands.remove(&self.commands_received) {
            self.take_command(c, src)?;
        }
        let stale: Vec<u64> = self
            .early_commands
            .range(..self.commands_received)
            .map(|(k, _)| *k)
            .collect();
        for k in stale {
            self.early_commands.remove(&k);
        }
        self.log_exchanges()?;
        Ok(n)
    }

    fn take_command(&mut self, mut c: Command, source: Source) -> anyhow::Result<()> {
        let current_step = self.flight.step_index();
        let scheduled = self.settings.schedule.action(c.measurement_index);
        let from_circuit = matches!(source, Source::Circuit(_));
        let (action, latency) = match self.wall_slowdown {
            // Wall clock: the command acts at the step in which it arrived (a fallback's at
            // the step it is made; it travelled through no message, so it has no latency).
            Some(_) if !from_circuit => (
                Action {
                    step: current_step,
                    raised: false,
                    ..scheduled
                },
                None,
            ),
            Some(slow) => {
                let sensed_at = self.settings.schedule.request(c.measurement_index).t_wb
                    / self.flight.wingbeat_frequency_hz()
                    * slow;
                let now = self
                    .loop_started
                    .map(|t| t.elapsed().as_secs_f64())
                    .unwrap_or(0.0);
                (
                    Action {
                        step: current_step,
                        raised: false,
                        ..scheduled
                    },
                    Some(now - sensed_at),
                )
            }
            None => (scheduled, None),
        };
        if action.step < current_step {
            bail!(
                "command for measurement {} arrived after its action step {} (sim at step {}): lockstep broken",
                c.measurement_index,
                action.step,
                current_step
            );
        }
        // A command that is not finite or beyond a mode's limit is refused: the last good one
        // stays in force.
        let bad = Mode::ALL.iter().find(|m| {
            let a = c.amplitudes[m.slot()];
            !a.is_finite() || a.abs() > m.limit()
        });
        let rejected = bad.is_some();
        if let Some(m) = bad {
            let v = c.amplitudes[m.slot()];
            self.event(
                "command_rejected",
                serde_json::json!({"measurement": c.measurement_index, "source": source.label(), "mode": m.name(), "value": format!("{v:?}"), "limit": m.limit(), "replaced_by": "the last accepted command"}),
            );
            // Every rejection is an event; stderr gets the first and the count at the end (an
            // unstable point of a sweep rejects hundreds).
            if self.rejected == 0 {
                eprintln!(
                    "flyloop-sim: command for measurement {} rejected: {} = {v:?} (limit {}); the last accepted command stays (further rejections are counted at the end of the run; each is a command_rejected event)",
                    c.measurement_index,
                    m.name(),
                    m.limit()
                );
            }
            self.rejected += 1;
            c.amplitudes = self.last_amplitudes;
        }
        if self.source != Some(source) {
            if self.source.is_some() {
                self.segment += 1;
                self.segment_changes.push_back((action.step, self.segment));
                let seg = self.segment;
                self.event(
                    "segment",
                    serde_json::json!({"segment": seg, "source": source.label(), "from_step": action.step, "from_measurement": c.measurement_index}),
                );
            }
            self.source = Some(source);
        }
        self.flight.schedule_command(action.step, &c.amplitudes);
        self.last_amplitudes = c.amplitudes;
        self.scheduled.push_back((c, action));
        self.unlogged_commands.push_back(Taken {
            command: c,
            action,
            source,
            segment: self.segment,
            rejected,
            latency_wall_s: latency,
        });
        self.commands_received += 1;
        Ok(())
    }

    fn log_exchanges(&mut self) -> anyhow::Result<()> {
        while let Some(t) = self.unlogged_commands.front().copied() {
            let m = match self
                .unlogged_measurements
                .remove(&t.command.measurement_index)
            {
                Some(m) => m,
                // A circuit's command always follows its measurement: wait for it.
                None if matches!(t.source, Source::Circuit(_)) => break,
                // A fallback command may have no measurement (the sensors are lost).
                None => Measurement {
                    index: t.command.measurement_index,
                    sample_step: self
                        .settings
                        .schedule
                        .request(t.command.measurement_index)
                        .sample_step,
                    t_s: t.command.t_s,
                    afferents: [f64::NAN; protocol::sensors_to_circuit::N_AFFERENTS],
                },
            };
            self.write_exchange(&m, &t)?;
            self.unlogged_commands.pop_front();
            self.next_logged += 1;
        }
        Ok(())
    }

    fn write_exchange(&mut self, m: &Measurement, t: &Taken) -> anyhow::Result<()> {
        let total_steps = self.intervals * self.settings.schedule.steps_per_interval as u64;
        if t.action.step >= total_steps {
            return Ok(());
        }
        let spw = self.settings.schedule.steps_per_wingbeat() as f64;
        let f = self.flight.wingbeat_frequency_hz();
        let (a, c) = (&t.action, &t.command);
        let t_wb = m.t_s * f;
        if let Some(rec) = self.record.as_mut() {
            return rec.exchange(&crate::record::ExchangeFact {
                raised: a.raised,
                requested_delay_wb: a.requested_wb - t_wb,
                applied_delay_wb: a.step as f64 / spw - t_wb,
                latency_wall_s: t.latency_wall_s,
            });
        }
        let Some(file) = self.exchanges.as_mut() else {
            return Ok(());
        };
        let w = file.row();
        write!(w, "{},{},", m.index, t.segment)?;
        t.source.write_label(w);
        if t.rejected {
            w.push_str("-rejected");
        }
        write!(
            w,
            ",{:?},{},{:?},{:?},{},{},{:?}",
            m.t_s,
            m.sample_step,
            a.requested_wb - t_wb,
            a.step as f64 / spw - t_wb,
            a.raised as u8,
            a.step,
            a.step as f64 * self.flight.dt_s()
        )?;
        match t.latency_wall_s {
            Some(l) => write!(w, ",{l:?}")?,
            None => w.push(','),
        }
        for af in Afferent::ALL {
            write!(w, ",{:?}", m.afferents[af.slot()])?;
        }
        for mode in &self.used_modes {
            write!(w, ",{:?}", c.amplitudes[mode.slot()])?;
        }
        file.end_row()
    }

    fn write_row(&mut self) -> anyhow::Result<()> {
        let s = self.flight.sample();
        let e = self.flight.euler_deg();
        let spw = self.settings.schedule.steps_per_wingbeat() as f64;
        while let Some(&(from, seg)) = self.segment_changes.front() {
            if s.step < from {
                break;
            }
            self.row_segment = seg;
            self.segment_changes.pop_front();
        }
        if let Some(rec) = self.record.as_mut() {
            let from_trim = self.pitch_from_trim.next(s.quaternion_wxyz);
            let (p, v, q) = (s.position_m, s.velocity_m_s, s.quaternion_wxyz);
            // In the order of `record::RowValue`.
            return rec.row(&[
                s.step as f64 / spw,
                e[0],
                e[1],
                e[2],
                p[0],
                p[1],
                p[2],
                v[0],
                v[1],
                v[2],
                q[0],
                q[1],
                q[2],
                q[3],
                from_trim,
            ]);
        }
        let Some(file) = self.timeseries.as_mut() else {
            return Ok(());
        };
        let w = file.row();
        write!(
            w,
            "{},{:?},{:?},{}",
            s.step,
            s.t_s,
            s.step as f64 / spw,
            self.row_segment
        )?;
        let from_trim = self.pitch_from_trim.next(s.quaternion_wxyz);
        for v in s
            .position_m
            .iter()
            .chain(&s.velocity_m_s)
            .chain(&s.quaternion_wxyz)
            .chain(&e)
            .chain(std::iter::once(&from_trim))
            .chain(&s.omega_body_rad_s)
        {
            write!(w, ",{v:?}")?;
        }
        for v in &s.wing_angles_rad {
            write!(w, ",{v:?}")?;
        }
        file.end_row()
    }

    /// Integrates the next interval, writing its record into `rec` (in shared memory in the
    /// multi-process sim). Call only when [`SimStage::ready`].
    pub fn run_interval(&mut self, rec: &mut IntervalRecord) -> anyhow::Result<()> {
        self.run_interval_with(rec, &mut |_| Ok(()))
    }

    /// [`SimStage::run_interval`], calling `before_step` before every step in `wall` clock
    /// mode, after pacing to the wall clock: that is where arrived commands are taken.
    pub fn run_interval_with(
        &mut self,
        rec: &mut IntervalRecord,
        before_step: &mut dyn FnMut(&mut SimStage) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        if !self.ready() {
            bail!(
                "interval {} started without every command due in it",
                self.next_interval
            );
        }
        let k = self.next_interval;
        self.loop_started
            .get_or_insert_with(std::time::Instant::now);
        let sched = &self.settings.schedule;
        let steps = sched.steps_per_interval as usize;
        let end_step = sched.interval_start_step(k + 1);
        let every = (sched.steps_per_wingbeat() / self.settings.output.samples_per_wingbeat) as u64;
        rec.n_samples = (steps + 1) as u32;
        rec.wingbeat_frequency_hz = self.flight.wingbeat_frequency_hz();
        rec.dt_s = self.flight.dt_s();
        rec.reference_pitch_rad = self.flight.reference_pitch_rad();
        rec.samples[0] = self.flight.sample();
        for i in 1..=steps {
            if let Some(slow) = self.wall_slowdown {
                let due = self.flight.step_index() as f64 * self.flight.dt_s() * slow;
                let started = self
                    .loop_started
                    .get_or_insert_with(std::time::Instant::now);
                let ahead = due - started.elapsed().as_secs_f64();
                if ahead > 0.0 {
                    std::thread::sleep(std::time::Duration::from_secs_f64(ahead));
                }
                before_step(self)?;
            }
            self.flight.step();
            rec.samples[i] = self.flight.sample();
            if !sample_is_finite(&rec.samples[i]) {
                // Record the step where it happened, then stop: nothing after it is physics.
                self.write_row()?;
                let t = self.flight.step_index() as f64
                    / self.settings.schedule.steps_per_wingbeat() as f64;
                self.event(
                    "state_not_finite",
                    serde_json::json!({"step": self.flight.step_index(), "wingbeat": t}),
                );
                bail!(
                    "the flight's state is not finite at wingbeat {t:.3} (step {}): the flight is stopped there (a perturbation or command too large for the model?)",
                    self.flight.step_index()
                );
            }
            if self.flight.step_index().is_multiple_of(every) {
                self.write_row()?;
            }
        }
        let mut n = 0;
        while let Some((c, a)) = self.scheduled.front() {
            if a.step >= end_step {
                break;
            }
            if n < MAX_APPLIED_PER_INTERVAL {
                let dt = self.flight.dt_s();
                let f = self.flight.wingbeat_frequency_hz();
                rec.applied[n] = AppliedCommand {
                    measurement_index: c.measurement_index,
                    applied_step: a.step,
                    requested_t_s: a.requested_wb / f,
                    applied_t_s: a.step as f64 * dt,
                    raised: a.raised as u32,
                    reserved: 0,
                };
                n += 1;
            }
            self.scheduled.pop_front();
        }
        rec.n_applied = n as u32;
        // Whole rows on disk at every exchange interval: a kill loses at most this interval.
        self.flush()?;
        let t_end_ns = (end_step as f64 * self.flight.dt_s() * 1e9).round() as i64;
        rec.header = Header::new(self.run_id, self.instance_id, k, t_end_ns, self.sequence);
        self.sequence += 1;
        self.next_interval += 1;
        Ok(())
    }

    /// Flushes the files. Returns the number of exchange rows written.
    pub fn finish(mut self) -> anyhow::Result<u64> {
        self.log_exchanges()?;
        self.flush()?;
        if self.rejected > 1 {
            eprintln!(
                "flyloop-sim: {} commands rejected in this run (command_rejected events in {})",
                self.rejected,
                self.run_dir.join(rundir::EVENTS).display()
            );
        }
        let loop_wall_s = self
            .loop_started
            .map(|t| t.elapsed().as_secs_f64())
            .unwrap_or(0.0);
        let timing = serde_json::json!({
            "loop_wall_s": loop_wall_s,
            "intervals": self.next_interval,
            "wingbeats_per_wall_s": self.next_interval as f64 / self.settings.schedule.exchanges_per_wingbeat as f64 / loop_wall_s.max(1e-12),
        });
        let p = self.run_dir.join(rundir::TIMING);
        std::fs::write(&p, serde_json::to_string_pretty(&timing)?)
            .with_context(|| format!("cannot write {}", p.display()))?;
        Ok(self.next_logged)
    }

    /// Flushes the files without consuming the stage (after a peer failure: keep the data).
    pub fn flush(&mut self) -> anyhow::Result<()> {
        for w in [self.timeseries.as_mut(), self.exchanges.as_mut()]
            .into_iter()
            .flatten()
        {
            w.flush()?;
        }
        if let Some(r) = self.record.as_mut() {
            r.flush()?;
        }
        Ok(())
    }
}
