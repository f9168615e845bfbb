//! The sim as a stage of the closed loop, and the `flyloop-sim` process around it.
//!
//! [`SimStage`] owns the flight, the schedule and the run directory's time series. It is driven
//! the same way by the multi-process main ([`serve`]) and by the launcher's in-process twin, so
//! both write the same bytes: the stage integrates one exchange interval at a time, publishes
//! the interval's record, and accepts commands and measurements in index order.

use crate::config::{flight_setup, FlyConfig, GustsConfig, PerturbationConfig};
use crate::{FlightSetup, FlightSim};
use anyhow::{bail, Context};
use protocol::circuit_to_sim::{Command, CommandBatch};
use protocol::modes::{Mode, MAX_MODES};
use protocol::rundir;
use protocol::scenario::{section, ClockConfig, ClockMode, OutputConfig, RunConfig};
use protocol::schedule::{Action, Schedule, ScheduleConfig};
use protocol::sensors_to_circuit::{Afferent, Measurement, MeasurementBatch};
use protocol::sim_to_sensors::{AppliedCommand, IntervalRecord, MAX_APPLIED_PER_INTERVAL};
use protocol::stage::Take;
use protocol::Header;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};
use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

pub mod serve;
pub use serve::{serve, ServeOptions};

/// The resolved settings the sim stage needs.
#[derive(Debug, Clone)]
pub struct SimSettings {
    pub run: RunConfig,
    pub clock: ClockConfig,
    pub schedule: Schedule,
    pub output: OutputConfig,
    pub setup: FlightSetup,
}

impl SimSettings {
    /// Reads the sim's sections of a scenario; relative paths are taken from `base_dir`.
    pub fn from_table(table: &toml::Table, base_dir: &Path) -> anyhow::Result<Self> {
        let run: RunConfig = section(table, "run")?;
        let clock: ClockConfig = section(table, "clock")?;
        let sched_cfg: ScheduleConfig = section(table, "schedule")?;
        let schedule = Schedule::new(&sched_cfg)?;
        let output: OutputConfig = section(table, "output")?;
        let fly: FlyConfig = section(table, "fly")?;
        let pert: PerturbationConfig = section(table, "perturbation")?;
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
        let gusts: GustsConfig = section(table, "gusts")?;
        let mut setup = flight_setup(&fly, &pert, &schedule, base_dir)?;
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

/// The sim stage: the flight, the schedule, the exchange's state and the writers of
/// `timeseries.csv` and `exchanges.csv`. Its state is split so that a fork copies what decides
/// the flight ([`Exchange`]) and leaves the files ([`Files`]) with the original.
pub struct SimStage {
    flight: FlightSim,
    settings: SimSettings,
    run_id: u64,
    instance_id: u64,
    intervals: u64,
    used_modes: Vec<Mode>,
    run_dir: PathBuf,
    /// In wall mode: wall seconds per simulated second.
    wall_slowdown: Option<f64>,
    state: Exchange,
    files: Files,
}

/// What the sim knows of the exchange so far: intervals run, commands scheduled and taken,
/// what is waiting to be logged, where the commands come from. Everything here is copied by
/// [`SimStage::fork`].
#[derive(Debug, Clone)]
struct Exchange {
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
    sequence: u64,
    open_loop: bool,
    /// The unwrapped pitch from trim of the rows written so far (`pitch_from_trim_deg`).
    pitch_from_trim: crate::pitch::PitchFromTrim,
}

impl Exchange {
    /// At the start of a run whose trimmed pitch is `reference_pitch_deg`.
    fn start(reference_pitch_deg: f64) -> Self {
        Self {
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
            sequence: 0,
            open_loop: false,
            pitch_from_trim: crate::pitch::PitchFromTrim::new(reference_pitch_deg),
        }
    }
}

/// The stage's files and wall clock, none of which a fork shares. All `None` in a headless
/// stage: nothing is written. At `output.level = "summary"` the two CSV files are `None` and
/// `record` holds the rows instead.
#[derive(Default)]
struct Files {
    events: Option<File>,
    timeseries: Option<RowFile>,
    exchanges: Option<RowFile>,
    /// `summary-input.bin`: the rows the summary needs, in binary (`output.level = "summary"`).
    record: Option<crate::record::RecordFile>,
    /// Wall clock at the start of the first interval (timing only, never in the results).
    loop_started: Option<std::time::Instant>,
}

impl Take<MeasurementBatch> for SimStage {
    type Error = anyhow::Error;

    /// Takes the measurements of one interval (for `exchanges.csv`); repeats are dropped.
    fn take(&mut self, batch: &MeasurementBatch) -> anyhow::Result<()> {
        self.accept_measurements(batch)
    }
}

impl Take<CommandBatch> for SimStage {
    type Error = anyhow::Error;

    /// Takes one interval's commands, which act at the steps the schedule gives them; they may
    /// come ahead of their turn (a second circuit during a hand-over), and repeats of commands
    /// already taken are dropped.
    fn take(&mut self, batch: &CommandBatch) -> anyhow::Result<()> {
        self.accept_commands(batch)
    }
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
        let intervals = settings.schedule.exchanges_for(settings.run.wingbeats);
        let files = Self::create_files(&settings, run_dir, &Mode::ALL)?;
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
        let mut stage = Self::assemble(flight, settings, run_id, instance_id, intervals, files);
        stage.run_dir = run_dir.to_path_buf();
        stage.write_row()?;
        Ok(stage)
    }

    /// The files of the flight at its output level, headers on disk: the two CSV files
    /// (`series` and `full`), or `summary-input.bin` (`summary`).
    fn create_files(
        settings: &SimSettings,
        run_dir: &Path,
        used_modes: &[Mode],
    ) -> anyhow::Result<Files> {
        if !settings.output.level.writes_series() {
            let mut record =
                crate::record::RecordFile::create(&run_dir.join(rundir::SUMMARY_INPUT))?;
            record.flush()?;
            return Ok(Files {
                record: Some(record),
                ..Files::default()
            });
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
        Ok(Files {
            timeseries: Some(timeseries),
            exchanges: Some(exchanges),
            ..Files::default()
        })
    }

    pub fn schedule(&self) -> &Schedule {
        &self.settings.schedule
    }

    /// A stage at the start of the run that writes nothing and runs on past the run's end,
    /// around a flight already set up from `settings` (for shooting methods, which build
    /// many loops on one trimmed flight).
    pub fn headless(flight: FlightSim, settings: SimSettings, run_id: u64) -> SimStage {
        let files = Files::default();
        Self::assemble(flight, settings, run_id, 1, HEADLESS_INTERVALS, files)
    }

    /// A stage at the start of the run around `flight`, writing into `files`.
    fn assemble(
        flight: FlightSim,
        settings: SimSettings,
        run_id: u64,
        instance_id: u64,
        intervals: u64,
        files: Files,
    ) -> SimStage {
        let wall_slowdown =
            (settings.clock.mode == ClockMode::Wall).then_some(settings.clock.slowdown);
        let state = Exchange::start(flight.reference_pitch_rad().to_degrees());
        SimStage {
            flight,
            settings,
            run_id,
            instance_id,
            intervals,
            used_modes: Mode::ALL.to_vec(),
            run_dir: PathBuf::new(),
            wall_slowdown,
            state,
            files,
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
            used_modes: self.used_modes.clone(),
            run_dir: self.run_dir.clone(),
            wall_slowdown: self.wall_slowdown,
            state: self.state.clone(),
            files: Files::default(),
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
            self.state.last_amplitudes[slot] += h;
        }
    }

    pub fn intervals(&self) -> u64 {
        self.intervals
    }

    pub fn next_interval(&self) -> u64 {
        self.state.next_interval
    }

    pub fn finished(&self) -> bool {
        self.state.next_interval >= self.intervals
    }

    /// Flies with the trimmed wingstroke and takes no commands.
    pub fn set_open_loop(&mut self) {
        self.state.open_loop = true;
    }

    /// True in `wall` clock mode: the sim never waits and applies commands as they arrive.
    pub fn is_wall_clock(&self) -> bool {
        self.wall_slowdown.is_some()
    }

    /// The step at which the next exchange ends ([`Schedule::exchange_end`]).
    pub fn next_exchange_end(&self) -> u64 {
        self.settings
            .schedule
            .exchange_end(self.state.next_interval, self.flight.step_index())
    }

    /// Commands that must have arrived before the next interval can be integrated.
    pub fn commands_needed(&self) -> u64 {
        if self.finished() || self.state.open_loop || self.is_wall_clock() {
            return 0;
        }
        self.settings
            .schedule
            .commands_due_before(self.next_exchange_end())
    }

    pub fn commands_received(&self) -> u64 {
        self.state.commands_received
    }

    /// True when every command due in the next interval is held.
    pub fn ready(&self) -> bool {
        self.state.commands_received >= self.commands_needed()
    }

    /// Takes the measurements of one interval (for `exchanges.csv`); repeats are dropped.
    fn accept_measurements(&mut self, batch: &MeasurementBatch) -> anyhow::Result<()> {
        batch.header.check(self.run_id)?;
        for m in batch.items() {
            if m.index >= self.state.next_measurement {
                self.state.unlogged_measurements.insert(m.index, *m);
                self.state.next_measurement = m.index + 1;
            }
        }
        self.log_exchanges()
    }

    /// Measurements received but not answered yet, grouped by interval (for a replacement
    /// circuit, when the fallback policy is `wait`).
    pub fn unanswered_measurements(&self) -> BTreeMap<u64, Vec<Measurement>> {
        let mut by_interval: BTreeMap<u64, Vec<Measurement>> = BTreeMap::new();
        for (i, m) in self
            .state
            .unlogged_measurements
            .range(self.state.commands_received..)
        {
            by_interval
                .entry(self.settings.schedule.exchange_of(*i))
                .or_default()
                .push(*m);
        }
        by_interval
    }

    /// Appends an event to the run's `events.jsonl` (shared with the launcher, line by line).
    pub fn event(&mut self, event: &str, mut fields: serde_json::Value) {
        if self.files.timeseries.is_none() && self.files.record.is_none() {
            // A headless stage (a fork) has no run directory of its own.
            return;
        }
        if self.files.events.is_none() {
            self.files.events = std::fs::OpenOptions::new()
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
        if let Some(f) = self.files.events.as_mut() {
            // One write per line: lines from several processes never interleave.
            let _ = f.write_all(format!("{fields}\n").as_bytes());
        }
    }

    /// Takes one interval's commands. They may come ahead of their turn (a second circuit
    /// during a hand-over); repeats of commands already taken are dropped.
    fn accept_commands(&mut self, batch: &CommandBatch) -> anyhow::Result<()> {
        batch.header.check(self.run_id)?;
        let source = Source::Circuit(batch.header.sender_instance_id);
        for c in batch.items() {
            if c.measurement_index >= self.state.commands_received {
                self.state
                    .early_commands
                    .entry(c.measurement_index)
                    .or_insert((*c, source));
            }
        }
        if self.is_wall_clock() {
            // Paced by the wall clock nothing waits for a gap (commands lost with a process
            // that died): whatever arrives is taken, in order.
            if let Some((&first, _)) = self.state.early_commands.first_key_value() {
                self.state.commands_received = self.state.commands_received.max(first);
            }
        }
        while let Some((c, src)) = self
            .state
            .early_commands
            .remove(&self.state.commands_received)
        {
            self.take_command(c, src)?;
        }
        self.log_exchanges()
    }

    /// Where the last command taken came from.
    pub fn current_source(&self) -> Option<Source> {
        self.state.source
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
        // before the next exchange; in wall mode those due before the present step (whose
        // measurements have had an exchange to arrive), so a lost circuit leaves one row per
        // measurement in both clock modes.
        let due = if self.state.open_loop {
            0
        } else if self.is_wall_clock() {
            if self.state.next_interval == 0 {
                0
            } else {
                self.settings
                    .schedule
                    .commands_due_before(self.flight.step_index())
            }
        } else if self.finished() {
            0
        } else {
            self.commands_needed()
        };
        while self.state.commands_received < due {
            let m = self.state.commands_received;
            let c = self.fallback_command(m, source);
            self.take_command(c, source)?;
            n += 1;
        }
        // A restarted circuit may answer beyond the filled stretch.
        while let Some((c, src)) = self
            .state
            .early_commands
            .remove(&self.state.commands_received)
        {
            self.take_command(c, src)?;
        }
        let stale: Vec<u64> = self
            .state
            .early_commands
            .range(..self.state.commands_received)
            .map(|(k, _)| *k)
            .collect();
        for k in stale {
            self.state.early_commands.remove(&k);
        }
        self.log_exchanges()?;
        Ok(n)
    }

    /// Wall clock, circuit lost: before the step about to be integrated, answers from the
    /// fallback every measurement whose command is scheduled at or before that step, once its
    /// measurement has arrived, or once it was sampled two intervals back (its measurement had
    /// an interval to arrive), or on the run's last step (it had the last interval). So the
    /// last measurements get their row too, as in lockstep (the one-interval lag of
    /// [`SimStage::fill_from_fallback`] alone left the final interval's commands unanswered).
    pub fn fill_from_fallback_by_now(
        &mut self,
        policy: protocol::scenario::FallbackPolicy,
    ) -> anyhow::Result<u64> {
        if self.state.open_loop || !self.is_wall_clock() {
            return Ok(0);
        }
        let source = match policy {
            protocol::scenario::FallbackPolicy::OpenLoop => Source::OpenLoop,
            _ => Source::Hold,
        };
        let step = self.flight.step_index();
        let k = self.state.next_interval;
        let last_step = (self.settings.run.wingbeats
            * self.settings.schedule.steps_per_wingbeat() as u64)
            .saturating_sub(1);
        let mut n = 0;
        loop {
            let m = self.state.commands_received;
            let sched = &self.settings.schedule;
            if sched.action(m).step > step {
                break;
            }
            // `exchange_of` walks the exchanges from the start: asked only when the measurement
            // has not arrived (this runs before every step of a wall-clock run).
            let arrived = m < self.state.next_measurement;
            if !(arrived || step >= last_step || sched.exchange_of(m) + 1 < k) {
                break;
            }
            let c = self.fallback_command(m, source);
            self.take_command(c, source)?;
            n += 1;
        }
        if n > 0 {
            self.log_exchanges()?;
        }
        Ok(n)
    }

    /// The fallback's answer to measurement `m`: no command (open loop) or the last one held.
    fn fallback_command(&self, m: u64, source: Source) -> Command {
        let amplitudes = if source == Source::OpenLoop {
            [0.0; MAX_MODES]
        } else {
            self.state.last_amplitudes
        };
        Command {
            measurement_index: m,
            t_s: self.settings.schedule.request(m).t_wb / self.flight.wingbeat_frequency_hz(),
            amplitudes,
        }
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
                    .files
                    .loop_started
                    .map(|t| t.elapsed().as_secs_f64())
                    .unwrap_or(0.0);
                // A command that arrives after the step it asked for acts late: `raised`
                // in the exchange log, counted in the summary.
                (
                    Action {
                        step: current_step,
                        raised: current_step > scheduled.requested_step,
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
            if self.state.rejected == 0 {
                eprintln!(
                    "flyloop-sim: command for measurement {} rejected: {} = {v:?} (limit {}); the last accepted command stays (further rejections are counted at the end of the run; each is a command_rejected event)",
                    c.measurement_index,
                    m.name(),
                    m.limit()
                );
            }
            self.state.rejected += 1;
            c.amplitudes = self.state.last_amplitudes;
        }
        if self.state.source != Some(source) {
            if self.state.source.is_some() {
                self.state.segment += 1;
                self.state
                    .segment_changes
                    .push_back((action.step, self.state.segment));
                let seg = self.state.segment;
                self.event(
                    "segment",
                    serde_json::json!({"segment": seg, "source": source.label(), "from_step": action.step, "from_measurement": c.measurement_index}),
                );
            }
            self.state.source = Some(source);
        }
        self.flight.schedule_command(action.step, &c.amplitudes);
        self.state.last_amplitudes = c.amplitudes;
        self.state.scheduled.push_back((c, action));
        self.state.unlogged_commands.push_back(Taken {
            command: c,
            action,
            source,
            segment: self.state.segment,
            rejected,
            latency_wall_s: latency,
        });
        self.state.commands_received += 1;
        Ok(())
    }

    fn log_exchanges(&mut self) -> anyhow::Result<()> {
        while let Some(t) = self.state.unlogged_commands.front().copied() {
            let m = match self
                .state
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
            self.state.unlogged_commands.pop_front();
            self.state.next_logged += 1;
        }
        Ok(())
    }

    fn write_exchange(&mut self, m: &Measurement, t: &Taken) -> anyhow::Result<()> {
        let total_steps =
            self.settings.run.wingbeats * self.settings.schedule.steps_per_wingbeat() as u64;
        if t.action.step >= total_steps {
            return Ok(());
        }
        let spw = self.settings.schedule.steps_per_wingbeat() as f64;
        let f = self.flight.wingbeat_frequency_hz();
        let (a, c) = (&t.action, &t.command);
        let t_wb = m.t_s * f;
        if let Some(rec) = self.files.record.as_mut() {
            return rec.exchange(&crate::record::ExchangeFact {
                raised: a.raised,
                requested_delay_wb: a.requested_wb - t_wb,
                applied_delay_wb: a.step as f64 / spw - t_wb,
                latency_wall_s: t.latency_wall_s,
            });
        }
        let Some(file) = self.files.exchanges.as_mut() else {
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
        self.write_row_of(&s)
    }

    /// [`SimStage::write_row`] given the flight's sample of this step (the interval's record
    /// holds it already).
    fn write_row_of(&mut self, s: &protocol::sim_to_sensors::BodySample) -> anyhow::Result<()> {
        let e = self.flight.euler_deg();
        let spw = self.settings.schedule.steps_per_wingbeat() as f64;
        // A command that starts acting at step `from` shapes the flight after that step: the
        // row at `from` itself is the state it starts from, and keeps the old segment. This
        // also makes the row's segment independent of when the command arrived: a command due
        // at an exchange's last step may arrive after the sim wrote that step's row (it is
        // needed only before the next exchange), as in a pipelined multi-process run, while the
        // in-process twin always holds it earlier.
        while let Some(&(from, seg)) = self.state.segment_changes.front() {
            if s.step <= from {
                break;
            }
            self.state.row_segment = seg;
            self.state.segment_changes.pop_front();
        }
        if let Some(rec) = self.files.record.as_mut() {
            let from_trim = self.state.pitch_from_trim.next(s.quaternion_wxyz);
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
        let Some(file) = self.files.timeseries.as_mut() else {
            return Ok(());
        };
        let w = file.row();
        write!(
            w,
            "{},{:?},{:?},{}",
            s.step,
            s.t_s,
            s.step as f64 / spw,
            self.state.row_segment
        )?;
        let from_trim = self.state.pitch_from_trim.next(s.quaternion_wxyz);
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
                self.state.next_interval
            );
        }
        let k = self.state.next_interval;
        self.files
            .loop_started
            .get_or_insert_with(std::time::Instant::now);
        let end_step = self.next_exchange_end();
        let sched = &self.settings.schedule;
        let steps = (end_step - self.flight.step_index()) as usize;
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
                    .files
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
                self.write_row_of(&rec.samples[i])?;
            }
        }
        if let Some(slow) = self.wall_slowdown {
            // The record is published no earlier than the wall time of its last sample: a
            // measurement of the exchange's end (a sample on a boundary, or one the schedule
            // ends an exchange at) cannot reach the circuit before it was sensed.
            let due = end_step as f64 * self.flight.dt_s() * slow;
            if let Some(started) = self.files.loop_started {
                let ahead = due - started.elapsed().as_secs_f64();
                if ahead > 0.0 {
                    std::thread::sleep(std::time::Duration::from_secs_f64(ahead));
                }
            }
        }
        let mut n = 0;
        while let Some((c, a)) = self.state.scheduled.front() {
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
            self.state.scheduled.pop_front();
        }
        rec.n_applied = n as u32;
        // The CSV files' whole rows on disk at every exchange interval: a kill loses at most
        // this interval. `summary-input.bin` is left to its buffer (on disk when 64 KiB have
        // gathered, and at the end): one write per exchange was a system call per exchange
        // for a file only the launcher reads, once the flight has ended (docs/design.md §8).
        self.flush_series()?;
        let t_end_ns = (end_step as f64 * self.flight.dt_s() * 1e9).round() as i64;
        rec.header = Header::new(
            self.run_id,
            self.instance_id,
            k,
            t_end_ns,
            self.state.sequence,
        );
        self.state.sequence += 1;
        self.state.next_interval += 1;
        Ok(())
    }

    /// Flushes the files. Returns the number of exchange rows written.
    pub fn finish(mut self) -> anyhow::Result<u64> {
        self.log_exchanges()?;
        self.flush()?;
        if self.state.rejected > 1 {
            eprintln!(
                "flyloop-sim: {} commands rejected in this run (command_rejected events in {})",
                self.state.rejected,
                self.run_dir.join(rundir::EVENTS).display()
            );
        }
        let loop_wall_s = self
            .files
            .loop_started
            .map(|t| t.elapsed().as_secs_f64())
            .unwrap_or(0.0);
        let timing = serde_json::json!({
            "loop_wall_s": loop_wall_s,
            "intervals": self.state.next_interval,
            "wingbeats_per_wall_s": self.flight.step_index() as f64 / self.settings.schedule.steps_per_wingbeat() as f64 / loop_wall_s.max(1e-12),
        });
        let p = self.run_dir.join(rundir::TIMING);
        std::fs::write(&p, serde_json::to_string_pretty(&timing)?)
            .with_context(|| format!("cannot write {}", p.display()))?;
        Ok(self.state.next_logged)
    }

    /// Flushes the files without consuming the stage (after a peer failure: keep the data).
    pub fn flush(&mut self) -> anyhow::Result<()> {
        self.flush_series()?;
        if let Some(r) = self.files.record.as_mut() {
            r.flush()?;
        }
        Ok(())
    }

    /// Puts the CSV files' rows on disk (`series` and `full`; nothing at `summary`).
    fn flush_series(&mut self) -> anyhow::Result<()> {
        for w in [
            self.files.timeseries.as_mut(),
            self.files.exchanges.as_mut(),
        ]
        .into_iter()
        .flatten()
        {
            w.flush()?;
        }
        Ok(())
    }
}
