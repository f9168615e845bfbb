//! # flyloop's Python module (`flyloop._native`)
//!
//! PyO3 bindings of the `flight` and `studies` libraries: the Python package (`python/flyloop`)
//! is a thin layer over these functions, with no second implementation of anything. A flight
//! is [`flight::run`] (through the three processes, as `flyloop run`) or the in-process twin
//! ([`flight::twin`]); a sweep is [`studies::sweep::exec::execute`]; the environment's
//! episode ([`Episode`]) drives a [`Twin`] with the agent answering in the circuit's place
//! ([`Twin::sense`], [`Twin::answer_with`]).
//!
//! Conventions at the boundary:
//! - every error is a Python exception whose message is the text `flyloop` prints after
//!   `flyloop: error: ` (the whole cause chain, `{:#}`); a panic is caught here and becomes an
//!   exception too, never a crash of the interpreter;
//! - Ctrl-C: a run through the processes releases the interpreter and lets the flight's own
//!   SIGINT handler stop the processes and keep the files (as `flyloop run` does), then puts
//!   the interpreter's handlers back and raises `KeyboardInterrupt`; an in-process flight keeps
//!   the interpreter and asks it for pending signals at the end of every exchange interval
//!   (PyO3's `check_signals`), ending the run directory as an interrupted one.

use anyhow::{anyhow, bail, Context};
use flight::run::{Execution, TwinSwaps};
use flight::scenario::{self, Resolved};
use flight::twin::{Observer, Twin};
use protocol::circuit_to_sim::CommandBatch;
use protocol::modes::{Mode, MAX_MODES};
use protocol::scenario::ClockMode;
use protocol::sensors_to_circuit::{Afferent, Measurement, MeasurementBatch};
use protocol::sim_to_sensors::IntervalRecord;
use protocol::stage::Answer;
use pyo3::exceptions::{PyException, PyKeyboardInterrupt};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sim::process::{SimSettings, SimStage};
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::mpsc;

pyo3::create_exception!(
    _native,
    FlyloopError,
    PyException,
    "A flyloop error: the message is the one `flyloop` prints after `flyloop: error: `."
);

/// What the flight says when a signal stopped it (`flight::supervise`, `flight::trio`).
const INTERRUPTED: &str = "interrupted by a signal";

fn to_py(e: anyhow::Error) -> PyErr {
    let text = format!("{e:#}");
    if text.contains(INTERRUPTED) {
        PyKeyboardInterrupt::new_err(text)
    } else {
        FlyloopError::new_err(text)
    }
}

fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

/// `f`, with its error and any panic turned into a Python exception.
fn guarded<T>(f: impl FnOnce() -> anyhow::Result<T>) -> PyResult<T> {
    match std::panic::catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r.map_err(to_py),
        Err(p) => Err(FlyloopError::new_err(format!(
            "internal error: flyloop panicked: {} (please report it with the scenario)",
            panic_text(&*p)
        ))),
    }
}

/// The signal handlers of SIGINT and SIGTERM as they were, put back when dropped: the flight's
/// supervisor installs its own for the length of a run.
struct SavedHandlers([(libc::c_int, libc::sigaction); 2]);

impl SavedHandlers {
    fn save() -> Self {
        let mut out = [
            (libc::SIGINT, unsafe { std::mem::zeroed() }),
            (libc::SIGTERM, unsafe { std::mem::zeroed() }),
        ];
        for (sig, act) in &mut out {
            // SAFETY: reads the current action into a zeroed sigaction; no handler changes.
            unsafe {
                libc::sigaction(*sig, std::ptr::null(), act);
            }
        }
        Self(out)
    }
}

impl SavedHandlers {
    /// Puts the saved handlers back.
    fn apply(&self) {
        for (sig, act) in &self.0 {
            // SAFETY: restores an action read by `save` from this process.
            unsafe {
                libc::sigaction(*sig, act, std::ptr::null_mut());
            }
        }
    }
}

impl Drop for SavedHandlers {
    fn drop(&mut self) {
        self.apply();
        flight::supervise::clear_interrupted();
    }
}

/// The package's version: the workspace's.
#[pyfunction]
fn version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}

/// Where the flight looks for flyloop-sim, flyloop-sensors and flyloop-circuit (None: beside
/// the running program, as `flyloop` does).
#[pyfunction]
#[pyo3(signature = (folder=None))]
fn set_executable_dir(folder: Option<PathBuf>) {
    flight::procs::set_executable_dir(folder);
}

/// The folder of the workspace this module was built in (its `target/` holds the executables
/// of the same build).
#[pyfunction]
fn build_tree() -> &'static str {
    concat!(env!("CARGO_MANIFEST_DIR"), "/..")
}

fn load(scenario: Option<PathBuf>, sets: &[String]) -> anyhow::Result<Resolved> {
    if let Some(f) = scenario
        .as_deref()
        .filter(|f| studies::sweep::is_sweep_file(f))
    {
        bail!(
            "{} is a sweep file (it has [[axis]]): run it with flyloop.sweep",
            f.display()
        );
    }
    scenario::load(scenario.as_deref(), sets)
}

/// Ends an in-process flight at the end of the interval in which a signal arrived (Ctrl-C),
/// and performs the scenario's scripted swaps.
struct Interruptible<'py> {
    py: Python<'py>,
    swaps: TwinSwaps,
    caught: Option<PyErr>,
}

impl Observer for Interruptible<'_> {
    fn hand_over(&mut self, twin: &mut Twin) -> anyhow::Result<()> {
        self.swaps.hand_over(twin)
    }

    fn interval_end(&mut self, _twin: &Twin) -> anyhow::Result<()> {
        if let Err(e) = self.py.check_signals() {
            self.caught = Some(e);
            bail!("{INTERRUPTED}; the files written so far are kept");
        }
        Ok(())
    }
}

/// One flight into `out` (default: `runs/<name>-<UTC time>`, as `flyloop run`); returns the
/// run directory and the wall time. `execution`: "multi-process", "in-process" or
/// "open-loop".
#[pyfunction]
#[pyo3(signature = (scenario, sets, out, execution))]
fn run(
    py: Python<'_>,
    scenario: Option<PathBuf>,
    sets: Vec<String>,
    out: Option<PathBuf>,
    execution: &str,
) -> PyResult<(PathBuf, f64)> {
    let execution = match execution {
        "multi-process" => Execution::MultiProcess,
        "in-process" => Execution::InProcess,
        "open-loop" => Execution::OpenLoop,
        other => {
            return Err(FlyloopError::new_err(format!(
                "execution = {other:?}: allowed \"multi-process\", \"in-process\" or \"open-loop\""
            )))
        }
    };
    let resolved = guarded(|| {
        let r = load(scenario, &sets)?;
        flight::run::check_run_name(&r.scenario.run.name)?;
        Ok(r)
    })?;
    let dir = out.unwrap_or_else(|| scenario::default_run_dir(&resolved.scenario.run.name));
    match execution {
        Execution::MultiProcess => {
            let _handlers = SavedHandlers::save();
            let o = py.detach(|| guarded(|| flight::run::run(&resolved, &dir, execution)))?;
            Ok((o.run_dir, o.wall_s))
        }
        // Wall-clock runs are refused in-process by the flight itself, with its message.
        Execution::OpenLoop => {
            guarded(|| flight::run::run(&resolved, &dir, execution)).map(|o| (o.run_dir, o.wall_s))
        }
        Execution::InProcess if resolved.scenario.clock.mode == ClockMode::Wall => {
            guarded(|| flight::run::run(&resolved, &dir, execution)).map(|o| (o.run_dir, o.wall_s))
        }
        Execution::InProcess => {
            let mut caught = None;
            let r = guarded(|| {
                flight::run::run_in_dir(
                    &resolved,
                    &dir,
                    Execution::InProcess.name(),
                    false,
                    serde_json::json!({"pinned_to_one_core": false}),
                    |_, run_id, _| {
                        // What `flight::run::run_twin` composes, with the signal check.
                        let (table, base) = (&resolved.table, Path::new("."));
                        let settings = SimSettings::from_table(table, base)?;
                        let sim = SimStage::new(settings, &dir, run_id, 1)?;
                        let twin = Twin::from_table(sim, table, base, run_id)?;
                        let mut obs = Interruptible {
                            py,
                            swaps: TwinSwaps::from_table(table)?,
                            caught: None,
                        };
                        let r = twin.fly(&mut obs);
                        caught = obs.caught.take();
                        r
                    },
                )
            });
            if let Some(e) = caught {
                return Err(e);
            }
            r.map(|o| (o.run_dir, o.wall_s))
        }
    }
}

/// Runs a sweep file into `out` (default: runs/sweeps/<name>, as `flyloop sweep`); returns
/// the results file. Points that failed raise, after the results are written, with the CLI's
/// message.
#[pyfunction]
#[pyo3(signature = (file, jobs, out, in_process, sets, plots, keep_runs, fresh_processes))]
#[allow(clippy::too_many_arguments)]
fn sweep(
    py: Python<'_>,
    file: PathBuf,
    jobs: Option<usize>,
    out: Option<PathBuf>,
    in_process: bool,
    sets: Vec<String>,
    plots: bool,
    keep_runs: Option<String>,
    fresh_processes: bool,
) -> PyResult<PathBuf> {
    let _handlers = SavedHandlers::save();
    py.detach(|| {
        guarded(|| {
            let mut sw = studies::sweep::Sweep::load(&file)?;
            scenario::refuse_repeated_sets(sets.iter().map(String::as_str))?;
            sw.add_sets(&sets)?;
            let out = out.unwrap_or_else(|| sw.default_out());
            let jobs = jobs.unwrap_or_else(|| {
                std::thread::available_parallelism()
                    .map(|n| n.get())
                    .unwrap_or(1)
            });
            if jobs == 0 {
                bail!("--jobs 0: allowed 1 or more");
            }
            let r = studies::sweep::exec::execute(
                &sw,
                &out,
                studies::sweep::exec::ExecOptions {
                    jobs,
                    execution: if in_process {
                        Execution::InProcess
                    } else {
                        Execution::MultiProcess
                    },
                    shard: None,
                    plots,
                    progress: false,
                    keep_runs: keep_runs
                        .as_deref()
                        .map(studies::sweep::KeepRuns::parse)
                        .unwrap_or_default(),
                    fresh_processes,
                },
            )?;
            if let Some(e) = r.failure() {
                return Err(e);
            }
            Ok(r.results)
        })
    })
}

/// The settings table (`flyloop settings --json`) as JSON text.
#[pyfunction]
fn settings_json() -> PyResult<String> {
    guarded(|| Ok(serde_json::to_string(&flight::settings_list::rows())?))
}

/// Checks a scenario (with overrides) as `flyloop run` and `flyloop validate` read it, and
/// returns what `flyloop validate` says of it.
#[pyfunction]
#[pyo3(signature = (scenario, sets))]
fn validate_scenario(scenario: Option<PathBuf>, sets: Vec<String>) -> PyResult<String> {
    guarded(|| {
        let r = load(scenario, &sets)?;
        flight::run::check_run_name(&r.scenario.run.name)?;
        Ok(format!(
            "scenario OK: {} wingbeats, Ts {} wb, Td {} wb, sensors {:?}, circuit {}",
            r.scenario.run.wingbeats,
            r.scenario.schedule.sensing_interval_wingbeats,
            r.scenario.schedule.delay_wingbeats,
            r.scenario.sensors.kind,
            r.scenario.circuit.file
        ))
    })
}

/// Checks a circuit file as `flyloop validate` does.
#[pyfunction]
fn validate_circuit(file: PathBuf) -> PyResult<String> {
    guarded(|| {
        Ok(format!(
            "circuit OK: {}",
            studies::circuit_tools::validate_circuit_file(&file)?
        ))
    })
}

/// Checks a sweep file, its overrides, every point's resolved scenario and its figures as
/// `flyloop validate` does; every problem found raises, in one message.
#[pyfunction]
#[pyo3(signature = (file, sets))]
fn validate_sweep(file: PathBuf, sets: Vec<String>) -> PyResult<String> {
    guarded(|| studies::sweep::validate(&file, &sets))
}

/// What the column types of a run directory's CSV are: (column, "int", "float" or "str").
/// Every name comes from the schema's constants (`protocol::rundir`); a column not listed
/// here is a float.
#[pyfunction]
fn column_types(schema: &str) -> PyResult<Vec<(String, &'static str)>> {
    use protocol::rundir::{exchanges as x, timeseries as t};
    let (all, ints, strs): (Vec<String>, &[&str], &[&str]) = match schema {
        "timeseries" => (
            t::ALL.iter().map(|c| c.to_string()).collect(),
            &[t::STEP, t::SEGMENT],
            &[],
        ),
        "exchanges" => (
            x::columns(&Mode::ALL),
            &[
                x::MEASUREMENT,
                x::SEGMENT,
                x::SAMPLE_STEP,
                x::RAISED,
                x::APPLIED_STEP,
            ],
            &[x::SOURCE],
        ),
        other => {
            return Err(FlyloopError::new_err(format!(
                "schema {other:?}: allowed \"timeseries\" or \"exchanges\""
            )))
        }
    };
    Ok(all
        .into_iter()
        .map(|c| {
            let ty = if ints.contains(&c.as_str()) {
                "int"
            } else if strs.contains(&c.as_str()) {
                "str"
            } else {
                "float"
            };
            (c, ty)
        })
        .collect())
}

/// The afferent channels an observation holds, in slot order (the names of `exchanges.csv`).
#[pyfunction]
fn afferent_names() -> Vec<&'static str> {
    Afferent::names()
}

// ---------------------------------------------------------------------------------------
// The environment's episode.

/// What the flight thread tells the agent: a measurement to answer, or the end.
enum ToAgent {
    Measurement(Sensed),
    End(Result<Option<PathBuf>, String>),
}

/// One measurement as the circuit would receive it, with the true state at its sample (for
/// the reward; the agent's observation is `afferents` only).
struct Sensed {
    m: Measurement,
    pitch_from_trim_rad: f64,
    roll_rad: f64,
    omega_body_rad_s: [f64; 3],
}

/// The scenario facts the environment needs to build its spaces.
struct Facts {
    modes: Vec<Mode>,
    sensors: String,
    steps_per_wingbeat: u32,
    ts_wb: f64,
    td_wb: f64,
    wingbeats: u64,
}

/// One episode of the environment: a flight on its own thread, driven by the twin loop,
/// whose circuit's place the agent takes: at every measurement the flight waits for the
/// agent's command. With `out`, the episode writes a run directory as `flyloop run
/// --in-process` does (same files, same bytes for the same commands); without, it writes
/// nothing.
#[pyclass(module = "flyloop._native")]
struct Episode {
    // In mutexes because a Python object may be touched from any thread (PyO3 asks for Sync).
    from_flight: std::sync::Mutex<mpsc::Receiver<ToAgent>>,
    to_flight: std::sync::Mutex<mpsc::Sender<Option<Vec<f64>>>>,
    thread: Option<std::thread::JoinHandle<()>>,
    facts: Facts,
    ended: bool,
    /// Through the processes: the interpreter's signal handlers, put back.
    handlers: Option<SavedHandlers>,
    handlers_back: bool,
}

/// The flight thread's loop: the interval order is the twin's ([`Twin::sense`], then
/// [`Twin::answer_with`]); this only carries each measurement out and each command in.
fn drive(
    twin: &mut Twin,
    intervals: u64,
    obs: &mut dyn Observer,
    modes: &[Mode],
    reference_pitch_deg: f64,
    to_agent: &mpsc::Sender<ToAgent>,
    from_agent: &mpsc::Receiver<Option<Vec<f64>>>,
) -> anyhow::Result<()> {
    let mut pitch = sim::pitch::PitchFromTrim::new(reference_pitch_deg);
    while twin.sim.next_interval() < intervals {
        twin.sense(obs)?;
        let items: Vec<Measurement> = twin.measurements().items().to_vec();
        let mut answers = Vec::with_capacity(items.len());
        for m in items {
            let sensed = sensed(twin.record(), m, &mut pitch)?;
            answers.push(ask(to_agent, from_agent, sensed)?);
        }
        twin.answer_with(obs, |circuit, meas, cmds| {
            frame_answers(circuit, meas, cmds, modes, &answers)
        })?;
    }
    Ok(())
}

/// What the agent is told of measurement `m`: the measurement, and the true state at its
/// sample in `record` (the record of its interval).
fn sensed(
    record: &IntervalRecord,
    m: Measurement,
    pitch: &mut sim::pitch::PitchFromTrim,
) -> anyhow::Result<Sensed> {
    let s = record
        .samples()
        .iter()
        .find(|s| s.step == m.sample_step)
        .copied()
        .ok_or_else(|| anyhow!("measurement {} has no sample in its record", m.index))?;
    let [w, x, y, z] = s.quaternion_wxyz;
    let (_, _, roll) = glam::DQuat::from_xyzw(x, y, z, w).to_euler(glam::EulerRot::ZYX);
    Ok(Sensed {
        m,
        pitch_from_trim_rad: pitch.next(s.quaternion_wxyz).to_radians(),
        roll_rad: roll,
        omega_body_rad_s: s.omega_body_rad_s,
    })
}

/// Hands one measurement to the agent and waits for its command.
fn ask(
    to_agent: &mpsc::Sender<ToAgent>,
    from_agent: &mpsc::Receiver<Option<Vec<f64>>>,
    sensed: Sensed,
) -> anyhow::Result<Vec<f64>> {
    if to_agent.send(ToAgent::Measurement(sensed)).is_err() {
        bail!("the episode was closed");
    }
    match from_agent.recv() {
        Ok(Some(a)) => Ok(a),
        _ => bail!("the episode was closed"),
    }
}

/// The commands of `meas`: the circuit frames the batch (header, measurement indices, sensing
/// times) as it does in a flight; the agent's amplitudes replace its own.
fn frame_answers(
    circuit: &mut circuit::FramedCircuit,
    meas: &MeasurementBatch,
    cmds: &mut CommandBatch,
    modes: &[Mode],
    answers: &[Vec<f64>],
) -> anyhow::Result<()> {
    circuit.answer(meas, cmds)?;
    for (c, a) in cmds.items[..cmds.n as usize].iter_mut().zip(answers) {
        c.amplitudes = [0.0; MAX_MODES];
        for (m, v) in modes.iter().zip(a) {
            c.amplitudes[m.slot()] = *v;
        }
    }
    Ok(())
}

/// The answerer of an episode through the processes ([`flight::peer`]): the agent answers
/// each measurement of a batch, told the true state from the sim's record of the interval.
/// An agent slower than `fallback.silent_after_s` is refused: the sim would fly on without it.
fn agent_answerer(
    ns: protocol::services::RunNamespace,
    modes: Vec<Mode>,
    silent_after_s: f64,
    to_agent: mpsc::Sender<ToAgent>,
    from_agent: mpsc::Receiver<Option<Vec<f64>>>,
) -> anyhow::Result<flight::peer::Answerer> {
    let tap = flight::peer::RecordTap::open(&ns, std::time::Duration::from_secs(60))?;
    let mut pitch: Option<sim::pitch::PitchFromTrim> = None;
    Ok(Box::new(move |circuit, meas, cmds| {
        let k = meas.header.interval;
        let items = &meas.items[..(meas.n as usize).min(meas.items.len())];
        let all = tap.with_record(k, |rec| -> anyhow::Result<Vec<Sensed>> {
            let p = pitch.get_or_insert_with(|| {
                sim::pitch::PitchFromTrim::new(rec.reference_pitch_rad.to_degrees())
            });
            items.iter().map(|m| sensed(rec, *m, p)).collect()
        })??;
        let t0 = std::time::Instant::now();
        let mut answers = Vec::with_capacity(all.len());
        for s in all {
            let index = s.m.index;
            answers.push(ask(&to_agent, &from_agent, s)?);
            let took = t0.elapsed().as_secs_f64();
            if took >= silent_after_s {
                bail!(
                    "the agent took {took:.1} s to answer measurement {index}, longer than \
                     fallback.silent_after_s = {silent_after_s} s, after which the sim flies on \
                     without its circuit (set fallback.silent_after_s larger to step slowly)"
                );
            }
        }
        frame_answers(circuit, meas, cmds, &modes, &answers)
    }))
}

#[pymethods]
impl Episode {
    /// Starts an episode of `scenario` with `sets`; with `out`, it writes a run directory.
    /// With `processes`, the flight runs through the sim and sensors processes, the agent in
    /// the circuit process's place ([`flight::peer`]); it always writes a run directory:
    /// without `out`, into a temporary folder removed at the end, and then only its summary
    /// level (`output.level = "summary"`: no time series or plots that nobody would read).
    #[new]
    #[pyo3(signature = (scenario, sets, out=None, processes=false))]
    fn new(
        py: Python<'_>,
        scenario: Option<PathBuf>,
        sets: Vec<String>,
        out: Option<PathBuf>,
        processes: bool,
    ) -> PyResult<Self> {
        let (resolved, settings, modes) = guarded(|| {
            let mut sets = sets;
            if processes && out.is_none() {
                // The run directory is scratch (removed at the end): write no more of it
                // than the flight needs.
                sets.push("output.level=\"summary\"".to_string());
            }
            let r = load(scenario, &sets)?;
            if r.scenario.clock.mode == ClockMode::Wall {
                bail!("clock.mode = \"wall\": the environment flies in lockstep");
            }
            if processes {
                flight::run::check_run_name(&r.scenario.run.name)?;
                flight::peer::refuse_unservable(&r)?;
            }
            let settings = SimSettings::from_table(&r.table, Path::new("."))?;
            let cfg: circuit::CircuitConfig = protocol::scenario::section(&r.table, "circuit")?;
            let modes = circuit::CircuitStage::new(&cfg, Path::new("."))?.output_modes();
            if modes.is_empty() {
                bail!(
                    "circuit.file = {:?} drives no command mode: the agent would have nothing to command",
                    cfg.file
                );
            }
            Ok((r, settings, modes))
        })?;
        let facts = Facts {
            modes: modes.clone(),
            sensors: resolved.scenario.sensors.kind.name().to_string(),
            steps_per_wingbeat: settings.schedule.steps_per_wingbeat(),
            ts_wb: resolved.scenario.schedule.sensing_interval_wingbeats,
            td_wb: resolved.scenario.schedule.delay_wingbeats,
            wingbeats: resolved.scenario.run.wingbeats,
        };
        let (to_agent, from_flight) = mpsc::channel();
        let (to_flight, from_agent) = mpsc::channel();
        // Through the processes the flight's supervisor (and iceoryx2) install their signal
        // handlers in this program: the interpreter's are put back once the episode is under
        // way (reset has its first measurement), and again when it ends.
        let handlers = processes.then(SavedHandlers::save);
        let thread = std::thread::Builder::new()
            .name("flyloop-episode".into())
            .spawn(move || {
                let r = std::panic::catch_unwind(AssertUnwindSafe(|| {
                    if processes {
                        episode_through_processes(
                            resolved,
                            out,
                            modes,
                            to_agent.clone(),
                            from_agent,
                        )
                    } else {
                        episode_thread(resolved, settings, out, &modes, &to_agent, &from_agent)
                    }
                }));
                let end = match r {
                    Ok(Ok(dir)) => Ok(dir),
                    Ok(Err(e)) => Err(format!("{e:#}")),
                    Err(p) => Err(format!(
                        "internal error: flyloop panicked: {} (please report it with the scenario)",
                        panic_text(&*p)
                    )),
                };
                let _ = to_agent.send(ToAgent::End(end));
            })
            .map_err(|e| {
                FlyloopError::new_err(format!("cannot start the episode's thread: {e}"))
            })?;
        let _ = py;
        Ok(Self {
            from_flight: std::sync::Mutex::new(from_flight),
            to_flight: std::sync::Mutex::new(to_flight),
            thread: Some(thread),
            facts,
            ended: false,
            handlers,
            handlers_back: false,
        })
    }

    /// The scenario's facts: modes, their units and the largest amplitude the sim accepts, sensors kind, steps per wingbeat, Ts, Td,
    /// wingbeats.
    fn facts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let f = &self.facts;
        d.set_item(
            "modes",
            f.modes.iter().map(|m| m.name()).collect::<Vec<_>>(),
        )?;
        d.set_item(
            "mode_units",
            f.modes.iter().map(|m| m.unit()).collect::<Vec<_>>(),
        )?;
        d.set_item(
            "mode_limits",
            f.modes.iter().map(|m| m.limit()).collect::<Vec<_>>(),
        )?;
        d.set_item("sensors", &f.sensors)?;
        d.set_item("steps_per_wingbeat", f.steps_per_wingbeat)?;
        d.set_item("sensing_interval_wingbeats", f.ts_wb)?;
        d.set_item("delay_wingbeats", f.td_wb)?;
        d.set_item("wingbeats", f.wingbeats)?;
        Ok(d)
    }

    /// The next measurement, after answering the previous one with `action` (None for the
    /// first): a dict (index, t_s, sample_step, afferents, and the true pitch_from_trim_rad,
    /// roll_rad, omega_body_rad_s for the reward), or None when the flight has ended; then
    /// [`Episode::finish`] tells how.
    #[pyo3(signature = (action=None))]
    fn next<'py>(
        &mut self,
        py: Python<'py>,
        action: Option<Vec<f64>>,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        if self.ended {
            return Ok(None);
        }
        if let Some(a) = action {
            if a.len() != self.facts.modes.len() {
                return Err(FlyloopError::new_err(format!(
                    "action of {} values: the scenario's circuit drives {} modes ({})",
                    a.len(),
                    self.facts.modes.len(),
                    self.facts
                        .modes
                        .iter()
                        .map(|m| m.name())
                        .collect::<Vec<_>>()
                        .join(", ")
                )));
            }
            if let Some(v) = a.iter().find(|v| !v.is_finite()) {
                return Err(FlyloopError::new_err(format!(
                    "action value {v}: allowed finite numbers"
                )));
            }
            if self.send(Some(a)).is_err() {
                self.ended = true;
                return Ok(None);
            }
        }
        let msg = py.detach(|| self.recv());
        if let Some(h) = self.handlers.as_ref().filter(|_| !self.handlers_back) {
            h.apply();
            self.handlers_back = true;
        }
        match msg {
            Ok(ToAgent::Measurement(s)) => {
                let d = PyDict::new(py);
                d.set_item("index", s.m.index)?;
                d.set_item("t_s", s.m.t_s)?;
                d.set_item("sample_step", s.m.sample_step)?;
                d.set_item("afferents", s.m.afferents[..Afferent::ALL.len()].to_vec())?;
                d.set_item("pitch_from_trim_rad", s.pitch_from_trim_rad)?;
                d.set_item("roll_rad", s.roll_rad)?;
                d.set_item("omega_body_rad_s", s.omega_body_rad_s.to_vec())?;
                Ok(Some(d))
            }
            Ok(ToAgent::End(r)) => {
                self.ended = true;
                self.join();
                match r {
                    Ok(_) => Ok(None),
                    Err(e) if e.contains(INTERRUPTED) => Err(PyKeyboardInterrupt::new_err(e)),
                    Err(e) => Err(FlyloopError::new_err(e)),
                }
            }
            Err(_) => {
                self.ended = true;
                Ok(None)
            }
        }
    }

    /// Ends the episode now (the flight stops at the next measurement; a recorded episode's
    /// run directory is finished as incomplete).
    fn close(&mut self, py: Python<'_>) {
        py.detach(|| self.stop());
    }
}

impl Episode {
    fn send(&self, a: Option<Vec<f64>>) -> Result<(), ()> {
        let tx = self.to_flight.lock().unwrap_or_else(|e| e.into_inner());
        tx.send(a).map_err(|_| ())
    }

    fn recv(&self) -> Result<ToAgent, mpsc::RecvError> {
        let rx = self.from_flight.lock().unwrap_or_else(|e| e.into_inner());
        rx.recv()
    }

    /// Tells the flight to stop, drains what it still sends, and waits for its thread.
    fn stop(&mut self) {
        if self.thread.is_some() {
            let _ = self.send(None);
            if !self.ended {
                while let Ok(m) = self.recv() {
                    if matches!(m, ToAgent::End(_)) {
                        break;
                    }
                    let _ = self.send(None);
                }
            }
        }
        self.ended = true;
        self.join();
    }

    fn join(&mut self) {
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        // The interpreter's signal handlers, back for good.
        self.handlers.take();
    }
}

impl Drop for Episode {
    fn drop(&mut self) {
        // No flight outlives its episode.
        self.stop();
    }
}

/// The episode's flight: headless (no files), or a run directory written as `flyloop run
/// --in-process` writes it.
fn episode_thread(
    resolved: Resolved,
    settings: SimSettings,
    out: Option<PathBuf>,
    modes: &[Mode],
    to_agent: &mpsc::Sender<ToAgent>,
    from_agent: &mpsc::Receiver<Option<Vec<f64>>>,
) -> anyhow::Result<Option<PathBuf>> {
    let intervals = settings.schedule.exchanges_for(settings.run.wingbeats);
    let base = Path::new(".");
    let table = &resolved.table;
    match out {
        None => {
            let run_id = flight::procs::new_run_id();
            let flight =
                sim::FlightSim::new(&settings.setup).context("cannot set up the flight")?;
            let reference = flight.reference_pitch_rad().to_degrees();
            let sim = SimStage::headless(flight, settings, run_id);
            let mut twin = Twin::from_table(sim, table, base, run_id)?;
            let mut swaps = TwinSwaps::from_table(table)?;
            drive(
                &mut twin, intervals, &mut swaps, modes, reference, to_agent, from_agent,
            )?;
            Ok(None)
        }
        Some(dir) => {
            let o = flight::run::run_in_dir(
                &resolved,
                &dir,
                Execution::InProcess.name(),
                false,
                serde_json::json!({"pinned_to_one_core": false, "agent": "flyloop.gym"}),
                |_, run_id, _| {
                    let sim = SimStage::new(settings, &dir, run_id, 1)?;
                    let reference = sim.flight().reference_pitch_rad().to_degrees();
                    let mut twin = Twin::from_table(sim, table, base, run_id)?;
                    let mut swaps = TwinSwaps::from_table(table)?;
                    drive(
                        &mut twin, intervals, &mut swaps, modes, reference, to_agent, from_agent,
                    )?;
                    twin.sim.finish()?;
                    Ok(())
                },
            )?;
            Ok(Some(o.run_dir))
        }
    }
}

/// The episode's flight through the sim and sensors processes, the agent in the circuit
/// process's place: the run directory `flyloop run` writes (into `out`, or a temporary folder
/// removed at the end).
fn episode_through_processes(
    resolved: Resolved,
    out: Option<PathBuf>,
    modes: Vec<Mode>,
    to_agent: mpsc::Sender<ToAgent>,
    from_agent: mpsc::Receiver<Option<Vec<f64>>>,
) -> anyhow::Result<Option<PathBuf>> {
    let scratch = match &out {
        Some(_) => None,
        None => {
            Some(tempfile_dir().context("cannot make a temporary folder for the episode's run")?)
        }
    };
    let dir = out
        .clone()
        .unwrap_or_else(|| scratch.clone().expect("made above").join("episode"));
    let silent_after_s = resolved.scenario.fallback.silent_after_s;
    let r = flight::run::run_in_dir(
        &resolved,
        &dir,
        Execution::MultiProcess.name(),
        true,
        serde_json::json!({"pinned_to_one_core": false, "agent": "flyloop.gym"}),
        |scenario_path, run_id, events| {
            let make: Box<
                dyn FnOnce(
                        protocol::services::RunNamespace,
                    ) -> anyhow::Result<flight::peer::Answerer>
                    + Send,
            > = Box::new(move |ns| agent_answerer(ns, modes, silent_after_s, to_agent, from_agent));
            let mut peer = flight::peer::Peer::start(scenario_path, run_id, make)?;
            flight::supervise::run_processes(
                &resolved,
                scenario_path,
                &dir,
                run_id,
                false,
                events,
                Some(&mut peer),
            )
        },
    );
    if let Some(s) = scratch {
        let _ = std::fs::remove_dir_all(s);
    }
    r?;
    Ok(out)
}

/// A fresh folder under the system's temporary folder.
fn tempfile_dir() -> std::io::Result<PathBuf> {
    let base = std::env::temp_dir();
    for i in 0..1000u32 {
        let d = base.join(format!(
            "flyloop-episode-{}-{:x}-{i}",
            std::process::id(),
            flight::procs::new_run_id()
        ));
        match std::fs::create_dir(&d) {
            Ok(()) => return Ok(d),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    Err(std::io::Error::other("no free name"))
}

/// Refuses what an episode through the processes cannot fly (the checks of [`Episode::new`]
/// with `processes`), without flying.
#[pyfunction]
#[pyo3(signature = (scenario, sets))]
fn check_episode_through_processes(scenario: Option<PathBuf>, sets: Vec<String>) -> PyResult<()> {
    guarded(|| {
        let r = load(scenario, &sets)?;
        flight::run::check_run_name(&r.scenario.run.name)?;
        flight::peer::refuse_unservable(&r)
    })
}

/// Panics inside the guard every entry point uses: for the tests, which check that a panic
/// becomes a `FlyloopError` and the interpreter goes on.
#[pyfunction]
fn panic_for_test() -> PyResult<()> {
    guarded(|| -> anyhow::Result<()> { panic!("a panic the tests asked for") })
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("FlyloopError", m.py().get_type::<FlyloopError>())?;
    m.add_function(wrap_pyfunction!(version, m)?)?;
    m.add_function(wrap_pyfunction!(set_executable_dir, m)?)?;
    m.add_function(wrap_pyfunction!(build_tree, m)?)?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(sweep, m)?)?;
    m.add_function(wrap_pyfunction!(settings_json, m)?)?;
    m.add_function(wrap_pyfunction!(validate_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(validate_circuit, m)?)?;
    m.add_function(wrap_pyfunction!(validate_sweep, m)?)?;
    m.add_function(wrap_pyfunction!(column_types, m)?)?;
    m.add_function(wrap_pyfunction!(afferent_names, m)?)?;
    m.add_function(wrap_pyfunction!(panic_for_test, m)?)?;
    m.add_function(wrap_pyfunction!(check_episode_through_processes, m)?)?;
    m.add_class::<Episode>()?;
    Ok(())
}
