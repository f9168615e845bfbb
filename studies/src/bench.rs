//! The sweep benchmark (`flyloop bench sweep`): how close a sweep comes to the physics. In one
//! invocation, side by side, it measures the physics' single-core rate (`bench physics`,
//! [`sim::bench`]) before and after, and the aggregate closed-loop wingbeats per second of the
//! same sweep flown through processes (the sweep's default execution) and in-process, with the
//! same jobs; then each mode's fraction of the physics per core used, against its target
//! (docs/design.md §8).
//!
//! The sweep is every K-th point of the shipped sensing-rate phase diagram
//! (`scenarios/sensing-phase-diagram.toml`: 31 x 33 points over Ts and Td, 120-wingbeat
//! closed-loop flights). The numerator counts only flying wingbeats (each point's
//! `wingbeats_simulated`, not the trim or the hover start); the denominator is the wall time of
//! the whole sweep, start-up and the results table included (no figures are drawn).

use crate::sweep::exec::{self, ExecOptions};
use crate::sweep::results::Table;
use crate::sweep::Sweep;
use anyhow::{bail, Context};
use flight::run::Execution;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// The shipped phase diagram, embedded so the benchmark runs from any folder.
const PHASE_DIAGRAM: &str = include_str!("../../scenarios/sensing-phase-diagram.toml");

/// Targets: the fraction of the physics per core used a sweep should reach through processes
/// and in-process (issue 16).
pub const TARGET_PROCESSES: f64 = 0.6;
pub const TARGET_IN_PROCESS: f64 = 0.8;

/// What to fly.
#[derive(Debug, Clone)]
pub struct SweepBenchOptions {
    /// Every `every`-th point of the phase diagram (1: all of it).
    pub every: usize,
    /// Wingbeats per flight (default: the diagram's own, 120).
    pub wingbeats: Option<u64>,
    /// Points flown at once, in each mode.
    pub jobs: usize,
    /// Wingbeats of each physics measurement.
    pub physics_wingbeats: u32,
}

/// The physics' single-core rate, measured before and after the sweeps.
#[derive(Debug, Clone, Serialize)]
pub struct PhysicsRate {
    /// The better of the two (each is `bench physics`' fastest-segment rate).
    pub wingbeats_per_s: f64,
    pub before: f64,
    pub after: f64,
    pub wingbeats: u32,
}

/// One mode's measurement.
#[derive(Debug, Clone, Serialize)]
pub struct ModeResult {
    /// "processes" or "in-process".
    pub mode: String,
    pub jobs: usize,
    /// The cores the sweep could use: the fewest of the jobs, the cores and the points.
    pub cores_used: usize,
    /// Flying wingbeats: the sum of the points' `wingbeats_simulated`.
    pub wingbeats: f64,
    /// The whole sweep's wall time.
    pub wall_s: f64,
    pub wingbeats_per_s: f64,
    pub flights_per_minute: f64,
    /// `wingbeats_per_s / (cores_used * physics wingbeats_per_s)`.
    pub fraction_of_physics: f64,
    pub target: f64,
    /// "met" or "NOT met".
    pub verdict: String,
}

/// What the benchmark measured.
#[derive(Debug, Clone, Serialize)]
pub struct SweepBench {
    pub sweep: String,
    pub every: usize,
    pub points: usize,
    pub wingbeats_per_flight: u64,
    pub jobs: usize,
    pub cores: usize,
    /// 1-minute load average before the benchmark started.
    pub load_before: f64,
    pub physics: PhysicsRate,
    pub modes: Vec<ModeResult>,
    /// `results.csv` the same bytes in both modes.
    pub results_identical: bool,
}

/// A mode's rates, fraction and verdict from what was measured.
pub fn judge_mode(
    mode: &str,
    jobs: usize,
    cores_used: usize,
    wingbeats: f64,
    wall_s: f64,
    flights: usize,
    physics_wingbeats_per_s: f64,
) -> ModeResult {
    let target = if mode == "in-process" {
        TARGET_IN_PROCESS
    } else {
        TARGET_PROCESSES
    };
    let rate = wingbeats / wall_s;
    let fraction = rate / (cores_used as f64 * physics_wingbeats_per_s);
    ModeResult {
        mode: mode.to_string(),
        jobs,
        cores_used,
        wingbeats,
        wall_s,
        wingbeats_per_s: rate,
        flights_per_minute: flights as f64 / wall_s * 60.0,
        fraction_of_physics: fraction,
        target,
        verdict: if fraction >= target { "met" } else { "NOT met" }.to_string(),
    }
}

/// The sum of `wingbeats_simulated` over a results table's rows.
fn flying_wingbeats(results: &Path) -> anyhow::Result<f64> {
    let t = Table::read(results)?;
    let (status, wb) = (t.col("status")?, t.col("wingbeats_simulated")?);
    let mut sum = 0.0;
    for r in &t.rows {
        if r[status] == "ok" {
            sum += r[wb].parse::<f64>().with_context(|| {
                format!(
                    "{}: wingbeats_simulated {:?} is not a number",
                    results.display(),
                    r[wb]
                )
            })?;
        }
    }
    Ok(sum)
}

/// The phase diagram, thinned to every `every`-th point, with `wingbeats` per flight.
fn bench_sweep_file(every: usize, wingbeats: Option<u64>) -> anyhow::Result<Sweep> {
    let mut sweep = Sweep::from_text(
        PHASE_DIAGRAM,
        "embedded scenarios/sensing-phase-diagram.toml",
        &std::env::current_dir()?,
    )?;
    if let Some(w) = wingbeats {
        sweep.base_sets.push(format!("run.wingbeats={w}"));
    }
    sweep.points.retain(|p| p.index % every == 0);
    Ok(sweep)
}

/// Flies the sweep once in `mode` into `out` and times the whole of it.
fn fly(sweep: &Sweep, out: &Path, jobs: usize, mode: Execution) -> anyhow::Result<(f64, Vec<u8>)> {
    let t0 = Instant::now();
    let r = exec::execute(
        sweep,
        out,
        // The sweep's default execution: only the job count, the mode and no figures are set.
        ExecOptions {
            jobs,
            mode,
            shard: None,
            plots: false,
            progress: false,
            ..Default::default()
        },
    )?;
    let wall_s = t0.elapsed().as_secs_f64();
    if !r.failed.is_empty() {
        bail!(
            "bench sweep: {} of {} flights failed, first: {}",
            r.failed.len(),
            r.points,
            r.failed[0].1
        );
    }
    Ok((wall_s, std::fs::read(&r.results)?))
}

/// Runs the benchmark, each sweep into a fresh temporary folder (removed at the end); progress
/// on stderr.
pub fn sweep_bench(o: &SweepBenchOptions) -> anyhow::Result<SweepBench> {
    if o.every == 0 || o.jobs == 0 || o.physics_wingbeats == 0 {
        bail!("--every, --jobs and --physics-wingbeats must be at least 1");
    }
    let load_before = flight::cosim_bench::load_average();
    let sweep = bench_sweep_file(o.every, o.wingbeats)?;
    let points = sweep.points.len();
    let wingbeats_per_flight = match o.wingbeats {
        Some(w) => w,
        None => {
            flight::scenario::load(None, &sweep.base_sets)?
                .scenario
                .run
                .wingbeats
        }
    };
    let cores = flight::cosim_bench::cores();
    let cores_used = o.jobs.min(cores).min(points.max(1));
    let physics = |when: &str| -> anyhow::Result<f64> {
        let r = sim::bench::bench_physics(o.physics_wingbeats, 10)?;
        eprintln!(
            "bench sweep: physics {when}: {:.0} wingbeats/s on one core",
            r.wingbeats_per_s
        );
        Ok(r.wingbeats_per_s)
    };
    let before = physics("before")?;
    let root = std::env::temp_dir().join(format!(
        "flyloop-bench-sweep-{:016x}",
        flight::procs::new_run_id()
    ));
    let mut flown = Vec::new();
    for (tag, mode) in [
        ("processes", Execution::MultiProcess),
        ("in-process", Execution::InProcess),
    ] {
        eprintln!(
            "bench sweep: {points} flights of {wingbeats_per_flight} wingbeats, {} job(s), {tag} ...",
            o.jobs
        );
        let out = root.join(tag);
        let r = fly(&sweep, &out, o.jobs, mode);
        let r = r.and_then(|(wall_s, bytes)| {
            Ok((wall_s, flying_wingbeats(&out.join("results.csv"))?, bytes))
        });
        let _ = std::fs::remove_dir_all(&out);
        let (wall_s, wingbeats, bytes) = match r {
            Ok(v) => v,
            Err(e) => {
                let _ = std::fs::remove_dir_all(&root);
                return Err(e);
            }
        };
        eprintln!(
            "bench sweep:   {wall_s:.2} s, {:.0} wingbeats/s",
            wingbeats / wall_s
        );
        flown.push((tag, wall_s, wingbeats, bytes));
    }
    let _ = std::fs::remove_dir_all(&root);
    let after = physics("after")?;
    let rate = before.max(after);
    let modes = flown
        .iter()
        .map(|(tag, wall_s, wb, _)| judge_mode(tag, o.jobs, cores_used, *wb, *wall_s, points, rate))
        .collect();
    Ok(SweepBench {
        sweep: format!(
            "{} of the shipped phase diagram (scenarios/sensing-phase-diagram.toml: 1023 points over Ts 0.25-4 x Td 0-4 wingbeats; gyro afferents, the pd-time-delayed circuit, a 30 deg nose-up start)",
            if o.every == 1 {
                "all points".to_string()
            } else {
                format!("one point in {}", o.every)
            }
        ),
        every: o.every,
        points,
        wingbeats_per_flight,
        jobs: o.jobs,
        cores,
        load_before,
        physics: PhysicsRate {
            wingbeats_per_s: rate,
            before,
            after,
            wingbeats: o.physics_wingbeats,
        },
        results_identical: flown.windows(2).all(|w| w[0].3 == w[1].3),
        modes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fraction_is_the_rate_over_the_cores_used_times_the_physics() {
        // 9600 wingbeats in 2 s on 2 cores, physics 6000/s: 4800/s = 0.4 of 12000.
        let m = judge_mode("processes", 2, 2, 9600.0, 2.0, 80, 6000.0);
        assert_eq!(m.wingbeats_per_s, 4800.0);
        assert!((m.fraction_of_physics - 0.4).abs() < 1e-12);
        assert_eq!(
            (m.target, m.verdict.as_str()),
            (TARGET_PROCESSES, "NOT met")
        );
        assert_eq!(m.flights_per_minute, 2400.0);
        let i = judge_mode("in-process", 2, 2, 9600.0, 1.0, 80, 6000.0);
        assert_eq!((i.target, i.verdict.as_str()), (TARGET_IN_PROCESS, "met"));
    }

    #[test]
    fn the_subset_is_every_kth_point_of_the_diagram() {
        let s = bench_sweep_file(100, Some(3)).unwrap();
        let idx: Vec<usize> = s.points.iter().map(|p| p.index).collect();
        assert_eq!(idx, (0..1023).step_by(100).collect::<Vec<_>>());
        assert!(s.base_sets.contains(&"run.wingbeats=3".to_string()));
    }

    #[test]
    fn zero_jobs_are_refused() {
        let o = SweepBenchOptions {
            every: 1,
            wingbeats: None,
            jobs: 0,
            physics_wingbeats: 10,
        };
        assert!(sweep_bench(&o).is_err());
    }
}
