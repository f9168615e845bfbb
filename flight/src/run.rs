//! `flyloop run` and `flyloop fly`: one flight, through the three processes or in-process, and
//! the run directory it leaves (docs/design.md §7).
//!
//! A run directory holds `scenario.toml` (resolved), `manifest.json`, `timeseries.csv`,
//! `exchanges.csv`, `events.jsonl`, `sim.json`, `summary.json`, `plot.png`/`plot.svg` and, for
//! multi-process runs, `logs/` with each process's stderr.

use crate::scenario::{self, Resolved};
use crate::summary;
use anyhow::{anyhow, bail, Context};
use protocol::circuit_to_sim::CommandBatch;
use protocol::sensors_to_circuit::MeasurementBatch;
use protocol::sim_to_sensors::IntervalRecord;
use serde_json::json;
use sim::process::{SimInfo, SimSettings, SimStage};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::Instant;

/// How the stages are driven.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Three processes over iceoryx2.
    MultiProcess,
    /// The same stages in one process, on the same schedule.
    InProcess,
    /// The sim alone, with the trimmed wingstroke and no feedback.
    OpenLoop,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::MultiProcess => "multi-process",
            Mode::InProcess => "in-process",
            Mode::OpenLoop => "open-loop",
        }
    }
}

/// The result of a run.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub run_dir: PathBuf,
    pub summary: summary::Summary,
    pub wall_s: f64,
}

/// Appends events to `events.jsonl`, one JSON object a line.
pub struct EventLog {
    file: std::fs::File,
    start: Instant,
}

impl EventLog {
    pub fn create(run_dir: &Path) -> anyhow::Result<Self> {
        let p = run_dir.join("events.jsonl");
        // Append mode: the sim appends its own events to the same file, line by line.
        std::fs::File::create(&p).with_context(|| format!("cannot create {}", p.display()))?;
        let file = std::fs::OpenOptions::new().append(true).open(&p)?;
        Ok(Self {
            file,
            start: Instant::now(),
        })
    }

    pub fn log(&mut self, event: &str, mut fields: serde_json::Value) {
        if let Some(o) = fields.as_object_mut() {
            o.insert("event".into(), json!(event));
            o.insert("wall_s".into(), json!(self.start.elapsed().as_secs_f64()));
        }
        // The event log is diagnostic: a failed write must not end the run.
        let _ = writeln!(self.file, "{fields}");
        let _ = self.file.flush();
    }
}

/// Checks `run.name`, which names the run's folder under `runs/`: a plain file name, so a
/// run never writes outside `runs/`.
pub fn check_run_name(name: &str) -> anyhow::Result<()> {
    let bad = name.is_empty()
        || name == "."
        || name == ".."
        || name.chars().any(|c| c == '/' || c == '\\' || c == '\0');
    if bad {
        bail!(
            "run.name = {name:?}: allowed a plain name without path separators (it names the \
             run's folder under runs/; use --out to write elsewhere)"
        );
    }
    Ok(())
}

/// A fresh run id: distinct for runs started at the same moment (time, process id, counter).
pub fn new_run_id() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default()
        .as_nanos() as u64;
    let c = COUNTER.fetch_add(1, Ordering::Relaxed);
    let mut x = t ^ ((std::process::id() as u64) << 40) ^ c.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    // splitmix64 finaliser: spread the bits.
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// Where the three process executables are: next to the running `flyloop`.
pub fn executable(name: &str) -> anyhow::Result<PathBuf> {
    let me = std::env::current_exe().context("cannot locate the flyloop executable")?;
    let dir = me
        .parent()
        .ok_or_else(|| anyhow!("flyloop has no parent folder"))?;
    let p = dir.join(name);
    if !p.is_file() {
        bail!(
            "missing executable {} (flyloop looks for it next to itself, in {}): build all four with `cargo build --release --workspace`, or install all four side by side (`cargo install --path` each of launcher, sim, sensors and circuit)",
            name,
            dir.display()
        );
    }
    Ok(p)
}

fn git_hash() -> &'static str {
    option_env!("FLYLOOP_GIT_HASH").unwrap_or("unknown")
}

/// Runs one flight and writes its run directory.
/// Launcher settings that do not change results.
#[derive(Debug, Clone, Copy, Default)]
pub struct Options {
    /// Put the three processes on one CPU: a strictly sequential loop (delay shorter than an
    /// exchange interval) then wakes its peers without waking an idle CPU.
    pub pin_one_core: bool,
}

/// Runs one flight and writes its run directory.
pub fn run(resolved: &Resolved, run_dir: &Path, mode: Mode) -> anyhow::Result<Outcome> {
    run_with(resolved, run_dir, mode, Options::default())
}

/// [`run`] with launcher options.
pub fn run_with(
    resolved: &Resolved,
    run_dir: &Path,
    mode: Mode,
    opts: Options,
) -> anyhow::Result<Outcome> {
    if resolved.scenario.clock.mode == protocol::scenario::ClockMode::Wall
        && mode != Mode::MultiProcess
    {
        bail!("clock.mode = \"wall\" measures real message latencies: it runs only multi-process (drop --in-process)");
    }
    std::fs::create_dir_all(run_dir)
        .with_context(|| format!("cannot create run directory {}", run_dir.display()))?;
    // Held to the end of the run: a second run into this directory is refused.
    let _dir_lock = crate::clean::lock_run_dir(run_dir)?;
    if run_dir.join("manifest.json").exists() {
        bail!(
            "{} already holds a run: choose another --out",
            run_dir.display()
        );
    }
    let run_id = new_run_id();
    // Multi-process: clear what dead runs left, and mark this run's namespace as alive (held
    // until its run directory is finished).
    let _ns_lock = if mode == Mode::MultiProcess {
        crate::clean::clean_dead_runs();
        Some(crate::clean::lock_namespace(run_id, run_dir)?)
    } else {
        None
    };
    let scenario_path = run_dir.join("scenario.toml");
    scenario::write_resolved(resolved, &scenario_path)?;
    let mut events = EventLog::create(run_dir)?;
    events.log(
        "run_started",
        json!({"mode": mode.name(), "run_id": format!("{run_id:016x}"), "pid": std::process::id()}),
    );
    let mut manifest = json!({
        "flyloop_version": env!("CARGO_PKG_VERSION"),
        "git_hash": git_hash(),
        "protocol_version": protocol::PROTOCOL_VERSION,
        "mode": mode.name(),
        "run_id": format!("{run_id:016x}"),
        "scenario_origin": resolved.origin,
        "wall_time_s": null,
        "complete": false,
        "finished": false,
        "pinned_to_one_core": opts.pin_one_core,
    });
    // Until the run ends the manifest says it is not complete: a launcher killed outright
    // leaves a run directory that says so (a later flyloop finishes it).
    let manifest_path = run_dir.join("manifest.json");
    std::fs::write(&manifest_path, serde_json::to_string_pretty(&manifest)?)
        .with_context(|| format!("cannot write {}", manifest_path.display()))?;
    let start = Instant::now();
    let result = match mode {
        Mode::MultiProcess => crate::supervise::run_processes(
            resolved,
            &scenario_path,
            run_dir,
            run_id,
            opts.pin_one_core,
            &mut events,
        ),
        Mode::InProcess | Mode::OpenLoop => {
            run_twin(&resolved.table, run_dir, run_id, mode == Mode::OpenLoop)
        }
    };
    let wall_s = start.elapsed().as_secs_f64();
    let complete = result.is_ok();
    match &result {
        Ok(()) => events.log("run_finished", json!({"wall_s_total": wall_s})),
        Err(e) => events.log("run_failed", json!({"error": format!("{e:#}")})),
    }
    manifest["wall_time_s"] = json!(wall_s);
    manifest["complete"] = json!(complete);
    manifest["finished"] = json!(true);
    std::fs::write(&manifest_path, serde_json::to_string_pretty(&manifest)?)
        .with_context(|| format!("cannot write {}", manifest_path.display()))?;
    // Whatever happened, summarise what was written.
    let post = postprocess(run_dir, complete);
    result?;
    let summary = post?;
    Ok(Outcome {
        run_dir: run_dir.to_path_buf(),
        summary,
        wall_s,
    })
}

/// Writes `summary.json` and the plot from the files of the run.
pub fn postprocess(run_dir: &Path, complete: bool) -> anyhow::Result<summary::Summary> {
    let info: SimInfo = serde_json::from_str(
        &std::fs::read_to_string(run_dir.join("sim.json"))
            .with_context(|| format!("no sim.json in {}", run_dir.display()))?,
    )?;
    let series = summary::read_series(&run_dir.join("timeseries.csv"))?;
    let s = summary::summarize(&series, info.reference_pitch_deg);
    let mut v = serde_json::to_value(&s)?;
    v["complete"] = json!(complete);
    if let Some(lat) = summary::latency_distribution(&run_dir.join("exchanges.csv"))? {
        v["latency"] = lat;
    }
    v["delay_raised"] = json!(summary::raised_in_exchanges(
        &run_dir.join("exchanges.csv")
    )?);
    let sp = run_dir.join("summary.json");
    std::fs::write(&sp, serde_json::to_string_pretty(&v)?)
        .with_context(|| format!("cannot write {}", sp.display()))?;
    crate::plot::run_figure(run_dir, &series, info.reference_pitch_deg)?;
    Ok(s)
}

/// The in-process twin: the same stages and schedule as the three processes, in one loop.
pub fn run_twin(
    table: &toml::Table,
    run_dir: &Path,
    run_id: u64,
    open_loop: bool,
) -> anyhow::Result<()> {
    let base = Path::new(".");
    let settings = SimSettings::from_table(table, base)?;
    let mut sim = SimStage::new(settings, run_dir, run_id, 1)?;
    let mut rec = IntervalRecord::boxed_zeroed();
    if open_loop {
        sim.set_open_loop();
        while !sim.finished() {
            sim.run_interval(&mut rec)?;
        }
        sim.finish()?;
        return Ok(());
    }
    let mut sensors = sensors::process::ScheduledSensors::from_table(table, base, run_id, 2)?;
    let mut circuit = circuit::process::FramedCircuit::from_table(table, base, run_id, 3)?;
    let mut swaps = TwinSwaps::from_table(table)?;
    let mut meas = Box::new(MeasurementBatch::empty(protocol::Header::default()));
    let mut cmds = Box::new(CommandBatch::empty(protocol::Header::default()));
    while !sim.finished() {
        // The same zeroed buffers the shared-memory loans are.
        rec.clear();
        sim.run_interval(&mut rec)?;
        *meas = MeasurementBatch::empty(protocol::Header::default());
        sensors.answer(&rec, &mut meas)?;
        sim.accept_measurements(&meas)?;
        swaps.hand_over(meas.header.interval, &mut circuit, run_id)?;
        *cmds = CommandBatch::empty(protocol::Header::default());
        circuit.answer(&meas, &mut cmds)?;
        sim.accept_commands(&cmds)?;
    }
    sim.finish()?;
    Ok(())
}

/// The scripted swaps (`[[swap]]`) as the in-process twin performs them: what the three
/// processes do at a scripted hand-over, in the same order. The old circuit answers every
/// interval before `at_wingbeat x exchanges_per_wingbeat`; from that interval on, a new circuit
/// (instance 4, then 5, ...: the ids the launcher gives the successors) answers, built from the
/// swap's circuit file alone (the scenario's `circuit.params` do not carry over) and, with
/// `inherit_state`, restored from the old circuit's snapshot of the interval before, passed
/// through its JSON text as the snapshot message carries it.
pub struct TwinSwaps {
    /// (first interval the successor answers, the swap), latest first.
    pending: Vec<(u64, crate::scenario::SwapConfig)>,
    next_instance: u64,
}

impl TwinSwaps {
    /// The swaps of a resolved scenario table, checked as the launcher checks them.
    pub fn from_table(table: &toml::Table) -> anyhow::Result<Self> {
        let swaps: Vec<crate::scenario::SwapConfig> = match table.get("swap") {
            Some(v) => v
                .clone()
                .try_into()
                .context("the scenario's [[swap]] entries")?,
            None => Vec::new(),
        };
        let per_wingbeat = table
            .get("schedule")
            .and_then(|s| s.get("exchanges_per_wingbeat"))
            .and_then(|v| v.as_integer())
            .unwrap_or(2) as u64;
        let wingbeats = table
            .get("run")
            .and_then(|s| s.get("wingbeats"))
            .and_then(|v| v.as_integer())
            .unwrap_or(0) as u64;
        let mut pending = Vec::new();
        for w in swaps {
            if w.at_wingbeat == 0 || w.at_wingbeat >= wingbeats {
                bail!(
                    "swap.at_wingbeat = {}: allowed 1 to {} (inside the run)",
                    w.at_wingbeat,
                    wingbeats.saturating_sub(1)
                );
            }
            if let Some(b) = &w.binary {
                bail!(
                    "swap.binary = {b:?}: another circuit program runs only multi-process (drop --in-process)"
                );
            }
            pending.push((w.at_wingbeat * per_wingbeat, w));
        }
        // The launcher sorts the scripted swaps by wingbeat (a stable sort): so does the twin.
        pending.sort_by_key(|(k, _)| *k);
        pending.reverse();
        Ok(Self {
            pending,
            next_instance: 4,
        })
    }

    /// Before the circuit answers interval `k`: hands over to every successor due by then.
    pub fn hand_over(
        &mut self,
        k: u64,
        circuit: &mut circuit::process::FramedCircuit,
        run_id: u64,
    ) -> anyhow::Result<()> {
        while self.pending.last().is_some_and(|(at, _)| *at <= k) {
            let (_, w) = self.pending.pop().expect("checked above");
            let cfg = circuit::CircuitConfig {
                file: w.circuit.clone(),
                params: Default::default(),
            };
            let stage = circuit::CircuitStage::new(&cfg, Path::new("."))
                .with_context(|| format!("swap circuit {:?}", w.circuit))?;
            let mut next = circuit::process::FramedCircuit::new(stage, run_id, self.next_instance);
            self.next_instance += 1;
            if w.inherit_state {
                let text = serde_json::to_string(&circuit.stage.snapshot())?;
                let snap: circuit::snapshot::Snapshot =
                    serde_json::from_str(&text).context("the old circuit's snapshot")?;
                next.stage.restore(&snap);
            }
            *circuit = next;
        }
        Ok(())
    }
}

/// Asks a child to stop (SIGTERM).
pub fn terminate_child(child: &mut Child) {
    // SAFETY: kill(2) on a pid we started; at worst the process is already gone.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
    }
}

fn cpu_set(pin: bool) -> libc::cpu_set_t {
    // SAFETY: cpu_set_t is a plain bit set; CPU_ZERO/CPU_SET only write inside it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_ZERO(&mut set);
        let n = if pin {
            1
        } else {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        };
        for cpu in 0..n {
            libc::CPU_SET(cpu, &mut set);
        }
        set
    }
}

/// Makes a process to be started die with the launcher: the kernel kills it (SIGKILL) when
/// the launcher's thread that started it ends, however the launcher ends (even by SIGKILL).
/// Its rows are on disk up to its last exchange interval, and the next flyloop run (or
/// `flyloop clean`) removes the shared memory it leaves.
pub fn die_with_launcher(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    let parent = std::process::id() as libc::pid_t;
    // SAFETY: prctl and getppid are async-signal-safe, as pre_exec requires.
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(
                libc::PR_SET_PDEATHSIG,
                libc::SIGKILL as libc::c_ulong,
                0,
                0,
                0,
            ) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            // The launcher died before the line above: do not outlive it.
            if libc::getppid() != parent {
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            Ok(())
        });
    }
}

/// Puts a process to be started on CPU 0 alone (`pin`), or leaves it free.
pub fn pin_command(cmd: &mut Command, pin: bool) {
    if !pin {
        return;
    }
    use std::os::unix::process::CommandExt;
    let set = cpu_set(true);
    // SAFETY: sched_setaffinity is async-signal-safe, as pre_exec requires.
    unsafe {
        cmd.pre_exec(move || {
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

/// Pins the calling thread to CPU 0 (`pin`) or frees it to every CPU.
pub fn pin_self(pin: bool) {
    let set = cpu_set(pin);
    // SAFETY: a valid cpu_set_t for the calling thread; failure leaves the affinity unchanged.
    unsafe {
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}
