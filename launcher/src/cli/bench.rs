//! `flyloop bench sweep`: closed-loop flights per minute for a fixed subset of the shipped
//! sensing-rate phase diagram, at 1 and 2 jobs, through three processes per flight and
//! in-process, measured side by side in one invocation (docs/design.md §8).

use anyhow::bail;
use clap::Args;
use flight::run::Execution;
use serde_json::json;
use studies::sweep::exec::{self, ExecOptions};
use studies::sweep::{Shard, Sweep};

/// The shipped phase diagram, embedded so the benchmark runs from any folder.
const PHASE_DIAGRAM: &str = include_str!("../../../scenarios/sensing-phase-diagram.toml");

/// Arguments of `flyloop bench sweep`.
#[derive(Debug, Clone, Args)]
pub struct BenchSweepArgs {
    /// Fly every K-th point of the phase diagram (1: all of it).
    #[arg(long, default_value_t = 32)]
    pub every: usize,
    /// Wingbeats per flight (default: the phase diagram's own, 120).
    #[arg(long)]
    pub wingbeats: Option<u64>,
    /// Job counts to measure.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub jobs: Vec<usize>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: &BenchSweepArgs) -> anyhow::Result<()> {
    if a.every == 0 || a.jobs.is_empty() || a.jobs.contains(&0) {
        bail!("--every and every --jobs value must be at least 1");
    }
    let mut sweep = Sweep::from_text(
        PHASE_DIAGRAM,
        "embedded scenarios/sensing-phase-diagram.toml",
        &std::env::current_dir()?,
    )?;
    if let Some(w) = a.wingbeats {
        sweep.base_sets.push(format!("run.wingbeats={w}"));
    }
    let shard = Shard {
        index: 0,
        count: a.every,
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
    for &jobs in &a.jobs {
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
    let wingbeats = match a.wingbeats {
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
    let out = json!({
        "flights": flights,
        "every": a.every,
        "wingbeats_per_flight": wingbeats,
        "cores": cores,
        "results_identical_across_jobs_and_modes": identical,
        "runs": rows,
    });
    if a.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!(
        "phase diagram subset: {flights} closed-loop flights of {wingbeats} wingbeats (one point in {}), {cores} cores",
        a.every
    );
    println!(
        "{:>5}  {:>22}  {:>22}  {:>9}",
        "jobs", "multi-process (fl/min)", "in-process (fl/min)", "mp / ip"
    );
    for &jobs in &a.jobs {
        let get = |mode: &str| {
            rows.iter()
                .find(|r| r["jobs"] == jobs && r["mode"] == mode)
                .and_then(|r| r["flights_per_minute"].as_f64())
                .unwrap_or(f64::NAN)
        };
        let (m, i) = (get("multi-process"), get("in-process"));
        println!("{jobs:>5}  {m:>22.0}  {i:>22.0}  {:>9.2}", m / i);
    }
    println!("{}", scaling_verdict(&a.jobs, &rows, cores));
    println!(
        "results.csv identical across job counts and modes: {}",
        if identical { "yes" } else { "NO" }
    );
    if !identical {
        bail!("the results differ between job counts or modes: determinism is broken");
    }
    Ok(())
}

/// How the flights per minute scale from the fewest to the most jobs, multi-process, against
/// the ideal (proportional to the jobs, up to the cores).
fn scaling_verdict(jobs: &[usize], rows: &[serde_json::Value], cores: usize) -> String {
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
