//! The sweep benchmark (`flyloop bench sweep`): closed-loop flights per minute for a fixed
//! subset of the shipped sensing-rate phase diagram, at given job counts, through three
//! processes per flight and in-process, measured side by side (docs/design.md §8).

use crate::sweep::exec::{self, ExecOptions};
use crate::sweep::{Shard, Sweep};
use anyhow::bail;
use flight::run::Execution;
use serde_json::json;

/// The shipped phase diagram, embedded so the benchmark runs from any folder.
const PHASE_DIAGRAM: &str = include_str!("../../scenarios/sensing-phase-diagram.toml");

/// What the benchmark measured.
#[derive(Debug, Clone)]
pub struct SweepBench {
    pub flights: usize,
    pub wingbeats: u64,
    pub cores: usize,
    /// `results.csv` the same bytes for every job count and mode.
    pub identical: bool,
    /// One per (jobs, mode): `{"jobs", "mode", "wall_s", "flights_per_minute"}`.
    pub runs: Vec<serde_json::Value>,
}

impl SweepBench {
    /// Flights per minute at `jobs` in `mode` ("multi-process" or "in-process"); NaN if not
    /// measured.
    pub fn rate(&self, jobs: usize, mode: &str) -> f64 {
        self.runs
            .iter()
            .find(|r| r["jobs"] == jobs && r["mode"] == mode)
            .and_then(|r| r["flights_per_minute"].as_f64())
            .unwrap_or(f64::NAN)
    }
}

/// Flies every `every`-th point of the phase diagram (`wingbeats` each, default its own) at
/// each job count, three processes per flight and in-process, each into a fresh temporary
/// folder (removed at the end).
pub fn sweep_bench(
    every: usize,
    wingbeats: Option<u64>,
    jobs: &[usize],
) -> anyhow::Result<SweepBench> {
    if every == 0 || jobs.is_empty() || jobs.contains(&0) {
        bail!("--every and every --jobs value must be at least 1");
    }
    let mut sweep = Sweep::from_text(
        PHASE_DIAGRAM,
        "embedded scenarios/sensing-phase-diagram.toml",
        &std::env::current_dir()?,
    )?;
    if let Some(w) = wingbeats {
        sweep.base_sets.push(format!("run.wingbeats={w}"));
    }
    let shard = Shard {
        index: 0,
        count: every,
    };
    let flights = sweep
        .points
        .iter()
        .filter(|p| shard.contains(p.index))
        .count();
    let root = std::env::temp_dir().join(format!(
        "flyloop-bench-sweep-{:016x}",
        flight::procs::new_run_id()
    ));
    let mut rows = Vec::new();
    let mut reference: Option<Vec<u8>> = None;
    let mut identical = true;
    for &jobs in jobs {
        for mode in [Execution::MultiProcess, Execution::InProcess] {
            let tag = if mode == Execution::InProcess {
                "in-process"
            } else {
                "multi-process"
            };
            let out = root.join(format!("{tag}-{jobs}"));
            eprintln!("bench sweep: {flights} flights, {jobs} job(s), {tag} ...");
            let r = exec::execute(
                &sweep,
                &out,
                ExecOptions {
                    jobs,
                    mode,
                    shard: Some(shard),
                    plots: false,
                    progress: false,
                    fresh_processes: false,
                },
            )?;
            if !r.failed.is_empty() {
                bail!(
                    "bench sweep: {} flights failed, first: {}",
                    r.failed.len(),
                    r.failed[0].1
                );
            }
            let bytes = std::fs::read(&r.results)?;
            match &reference {
                None => reference = Some(bytes),
                Some(b) => identical &= *b == bytes,
            }
            let per_min = flights as f64 / r.wall_s * 60.0;
            eprintln!(
                "bench sweep:   {:.2} s, {per_min:.0} flights per minute",
                r.wall_s
            );
            rows.push(json!({"jobs": jobs, "mode": tag, "wall_s": r.wall_s, "flights_per_minute": per_min}));
        }
    }
    let _ = std::fs::remove_dir_all(&root);
    let wingbeats = match wingbeats {
        Some(w) => w,
        None => {
            flight::scenario::load(None, &sweep.base_sets)?
                .scenario
                .run
                .wingbeats
        }
    };
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    Ok(SweepBench {
        flights,
        wingbeats,
        cores,
        identical,
        runs: rows,
    })
}

/// How the flights per minute scale from the fewest to the most jobs, multi-process, against
/// the ideal (proportional to the jobs, up to the cores).
pub fn scaling_verdict(jobs: &[usize], rows: &[serde_json::Value], cores: usize) -> String {
    let rate = |j: usize| {
        rows.iter()
            .find(|r| r["jobs"] == j && r["mode"] == "multi-process")
            .and_then(|r| r["flights_per_minute"].as_f64())
    };
    let (Some(&lo), Some(&hi)) = (jobs.iter().min(), jobs.iter().max()) else {
        return String::new();
    };
    match (rate(lo), rate(hi)) {
        (Some(a), Some(b)) if hi > lo => {
            let ideal = hi.min(cores.max(lo)) as f64 / lo as f64;
            format!(
                "scaling, multi-process, {lo} -> {hi} jobs: {:.2}x the flights per minute, against an ideal of {ideal:.2}x on {cores} cores ({:.0} % of it)",
                b / a,
                100.0 * (b / a) / ideal
            )
        }
        _ => "scaling: only one job count measured (give --jobs 1,2 to compare)".into(),
    }
}
