//! `flyloop run` and `flyloop fly`: one flight, through the three processes or in-process, and
//! the run directory it leaves (docs/design.md §7).
//!
//! A run directory holds `scenario.toml` (resolved), `manifest.json`, `timeseries.csv`,
//! `exchanges.csv`, `events.jsonl`, `sim.json`, `summary.json`, `plot.png`/`plot.svg` and, for
//! multi-process runs, `logs/` with each process's stderr; `output.level = "series"` leaves out
//! the plots, `"summary"` the two CSV files as well (the summary is the same bytes).

use crate::procs::{new_run_id, EventLog};
use crate::scenario::{self, Resolved};
use crate::summary;
use crate::twin::{Observer, Twin};
use anyhow::{bail, Context};
use serde_json::json;
use sim::process::{SimSettings, SimStage};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How a flight's stages are executed: as three processes, or in this one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Execution {
    /// Three processes over iceoryx2.
    MultiProcess,
    /// The same stages in one process, on the same schedule.
    InProcess,
    /// The sim alone, with the trimmed wingstroke and no feedback.
    OpenLoop,
}

impl Execution {
    pub fn name(self) -> &'static str {
        match self {
            Execution::MultiProcess => "multi-process",
            Execution::InProcess => "in-process",
            Execution::OpenLoop => "open-loop",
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

/// What an open-loop flight (`flyloop fly --open-loop`) did not use of its scenario: written
/// under the heading of its `scenario.toml` and in its manifest (`open_loop`), and what its
/// plot's title says instead of a circuit, sensors and schedule.
pub const OPEN_LOOP_NOTE: &str = "open loop: the trimmed wingstroke, no sensors and no circuit; \
the [sensors], [circuit], [fallback], [restart] and [[swap]] sections and the schedule's \
sensing and delay were not used";

/// Checks `run.name`, which names the run's folder under `runs/`: a plain file name, so a
/// run never writes outside `runs/`.
pub fn check_run_name(name: &str) -> anyhow::Result<()> {
    let bad = name.is_empty()
        || name == "."
        || name == ".."
        || name.chars().any(|c| c == '/' || c == '\\' || c == '\0')
        || name.len() > crate::settings::MAX_LABEL_BYTES;
    if bad {
        bail!(
            "run.name = {name:?}: allowed a plain name of at most {} bytes without path \
             separators (it names the run's folder under runs/; use --out to write elsewhere)",
            crate::settings::MAX_LABEL_BYTES
        );
    }
    Ok(())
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
pub fn run(resolved: &Resolved, run_dir: &Path, execution: Execution) -> anyhow::Result<Outcome> {
    run_with(resolved, run_dir, execution, Options::default())
}

/// [`run`] with launcher options.
pub fn run_with(
    resolved: &Resolved,
    run_dir: &Path,
    execution: Execution,
    opts: Options,
) -> anyhow::Result<Outcome> {
    if resolved.scenario.clock.mode == protocol::scenario::ClockMode::Wall
        && execution != Execution::MultiProcess
    {
        bail!("clock.mode = \"wall\" measures real message latencies: it runs only multi-process (drop --in-process)");
    }
    let fly = |scenario_path: &Path, run_id: u64, events: &mut EventLog| match execution {
        Execution::MultiProcess => crate::supervise::run_processes(
            resolved,
            scenario_path,
            run_dir,
            run_id,
            opts.pin_one_core,
            events,
            None,
        ),
        Execution::InProcess | Execution::OpenLoop => run_twin(
            &resolved.table,
            run_dir,
            run_id,
            execution == Execution::OpenLoop,
        ),
    };
    let own_namespace = execution == Execution::MultiProcess;
    let mut manifest_extra = json!({"pinned_to_one_core": opts.pin_one_core});
    if execution == Execution::OpenLoop {
        manifest_extra["open_loop"] = json!(OPEN_LOOP_NOTE);
    }
    run_in_dir(
        resolved,
        run_dir,
        execution.name(),
        own_namespace,
        manifest_extra,
        fly,
    )
}

/// The launcher's side of one flight into `run_dir`, whoever flies it (`fly`, given the
/// resolved scenario's path, the run id and the event log): the run directory's lock, the
/// resolved `scenario.toml`, the manifest, the events, and the summary at the end. With
/// `own_namespace` the run gets a namespace lock of its own (held to the end of the run) after
/// dead runs are cleaned; `manifest_extra`'s fields are added to the manifest.
pub fn run_in_dir(
    resolved: &Resolved,
    run_dir: &Path,
    execution_name: &str,
    own_namespace: bool,
    manifest_extra: serde_json::Value,
    fly: impl FnOnce(&Path, u64, &mut EventLog) -> anyhow::Result<()>,
) -> anyhow::Result<Outcome> {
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
    let _ns_lock = if own_namespace {
        crate::clean::clean_dead_runs();
        Some(crate::clean::lock_namespace(run_id, run_dir)?)
    } else {
        None
    };
    let scenario_path = run_dir.join("scenario.toml");
    let note = (execution_name == Execution::OpenLoop.name()).then_some(OPEN_LOOP_NOTE);
    scenario::write_resolved_noted(resolved, &scenario_path, note)?;
    let mut events = EventLog::create(run_dir)?;
    events.log(
        "run_started",
        json!({"execution": execution_name, "run_id": protocol::RunId(run_id).to_string(), "pid": std::process::id()}),
    );
    let mut manifest = json!({
        "flyloop_version": env!("CARGO_PKG_VERSION"),
        "git_hash": git_hash(),
        "protocol_version": protocol::PROTOCOL_VERSION,
        "execution": execution_name,
        "run_id": protocol::RunId(run_id).to_string(),
        "scenario_origin": resolved.origin,
        "wall_time_s": null,
        "complete": false,
        "finished": false,
    });
    if let (Some(m), Some(extra)) = (manifest.as_object_mut(), manifest_extra.as_object()) {
        for (k, v) in extra {
            m.insert(k.clone(), v.clone());
        }
    }
    // Until the run ends the manifest says it is not complete: a launcher killed outright
    // leaves a run directory that says so (a later flyloop finishes it).
    let manifest_path = run_dir.join("manifest.json");
    std::fs::write(&manifest_path, serde_json::to_string_pretty(&manifest)?)
        .with_context(|| format!("cannot write {}", manifest_path.display()))?;
    let start = Instant::now();
    let result = fly(&scenario_path, run_id, &mut events);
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
    let post = crate::finish::postprocess(run_dir, complete);
    result?;
    let summary = post?;
    Ok(Outcome {
        run_dir: run_dir.to_path_buf(),
        summary,
        wall_s,
    })
}

/// The in-process twin: the same stages and schedule as the three processes, in one loop
/// ([`crate::twin`]).
pub fn run_twin(
    table: &toml::Table,
    run_dir: &Path,
    run_id: u64,
    open_loop: bool,
) -> anyhow::Result<()> {
    let base = Path::new(".");
    let settings = SimSettings::from_table(table, base)?;
    let sim = SimStage::new(settings, run_dir, run_id, 1)?;
    if open_loop {
        return crate::twin::fly_open_loop(sim);
    }
    let twin = Twin::from_table(sim, table, base, run_id)?;
    let mut swaps = TwinSwaps::from_table(table)?;
    twin.fly(&mut swaps)
}

/// The scripted swaps (`[[swap]]`) as the in-process twin performs them: what the three
/// processes do at a scripted hand-over, in the same order. The old circuit answers every
/// exchange before the first of wingbeat `at_wingbeat`; from that exchange on, a new circuit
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
        let schedule = protocol::schedule::Schedule::new(&protocol::scenario::section::<
            protocol::schedule::ScheduleConfig,
        >(table, "schedule")?)?;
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
            pending.push((schedule.exchange_at_wingbeat(w.at_wingbeat), w));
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
    fn hand_over_at(
        &mut self,
        k: u64,
        circuit: &mut circuit::FramedCircuit,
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
            let mut next = circuit::FramedCircuit::new(stage, run_id, self.next_instance);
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

impl Observer for TwinSwaps {
    fn hand_over(&mut self, twin: &mut Twin) -> anyhow::Result<()> {
        let k = twin.measurements().header.interval;
        let run_id = twin.circuit.run_id;
        self.hand_over_at(k, &mut twin.circuit, run_id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_name_is_a_plain_folder_name() {
        for ok in ["default", "pitch-recovery", "a.b"] {
            assert!(check_run_name(ok).is_ok(), "{ok}");
        }
        let long = "n".repeat(300);
        for bad in ["", ".", "..", "a/b", "a\\b", "../x", long.as_str()] {
            let e = check_run_name(bad).unwrap_err().to_string();
            assert!(
                e.contains("allowed a plain name of at most 128 bytes without path separators"),
                "{bad}: {e}"
            );
        }
    }

    #[test]
    fn wall_clock_runs_are_refused_in_process_before_anything_is_written() {
        let r = scenario::load(None, &["clock.mode=\"wall\"".to_string()]).unwrap();
        let dir = std::env::temp_dir().join(format!(
            "flyloop-run-wall-{}",
            protocol::RunId(new_run_id())
        ));
        let e = run(&r, &dir, Execution::InProcess).unwrap_err().to_string();
        assert!(e.contains("runs only multi-process"), "{e}");
        assert!(!dir.exists());
        assert_eq!(Execution::OpenLoop.name(), "open-loop");
    }
}
