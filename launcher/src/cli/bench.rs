//! `flyloop bench sweep`: the table or JSON of [`studies::bench`]'s measurement.

use anyhow::bail;
use clap::Args;
use serde_json::json;
use studies::bench::{scaling_verdict, sweep_bench};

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
    let b = sweep_bench(a.every, a.wingbeats, &a.jobs)?;
    let (flights, wingbeats, cores, identical) = (b.flights, b.wingbeats, b.cores, b.identical);
    let out = json!({
        "flights": flights,
        "every": a.every,
        "wingbeats_per_flight": wingbeats,
        "cores": cores,
        "results_identical_across_jobs_and_modes": identical,
        "runs": b.runs,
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
        let (m, i) = (b.rate(jobs, "multi-process"), b.rate(jobs, "in-process"));
        println!("{jobs:>5}  {m:>22.0}  {i:>22.0}  {:>9.2}", m / i);
    }
    println!("{}", scaling_verdict(&a.jobs, &b.runs, cores));
    println!(
        "results.csv identical across job counts and modes: {}",
        if identical { "yes" } else { "NO" }
    );
    if !identical {
        bail!("the results differ between job counts or modes: determinism is broken");
    }
    Ok(())
}
