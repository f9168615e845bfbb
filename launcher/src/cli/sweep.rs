//! The `sweep`, `sweep sbatch`, `sweep merge` and `plot` commands.

use anyhow::{anyhow, bail, Context};
use clap::{Args, Subcommand};
use flight::run::Execution;
use std::path::{Path, PathBuf};
use studies::sweep::exec::{self, ExecOptions};
use studies::sweep::{redraw, slurm, Shard, Sweep};

/// Arguments of `flyloop sweep`.
#[derive(Debug, Clone, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct SweepArgs {
    #[command(subcommand)]
    pub sub: Option<SweepSub>,
    #[command(flatten)]
    pub run: SweepRunArgs,
}

#[derive(Debug, Clone, Subcommand)]
pub enum SweepSub {
    /// Print a Slurm job-array script that runs the sweep as shards, one per array task.
    Sbatch(SbatchArgs),
    /// Join the shard results of a sweep into one results.csv, as an unsharded run writes it.
    Merge(MergeArgs),
}

/// Running a sweep file.
#[derive(Debug, Clone, Args)]
pub struct SweepRunArgs {
    /// The sweep file.
    #[arg(required = true)]
    pub file: Option<PathBuf>,
    /// Points flown at once (each job through a trio of long-lived processes, or in-process);
    /// default: the machine's cores.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Output folder; default: runs/sweeps/<sweep name>. Rerunning into it resumes.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Fly each point in-process (the twin) instead of as three processes.
    #[arg(long)]
    pub in_process: bool,
    /// Start three new processes for every point (in a namespace of its own) instead of flying
    /// each job's points through one trio of long-lived processes. The results are the same
    /// bytes either way.
    #[arg(long, conflicts_with = "in_process")]
    pub fresh_processes: bool,
    /// Run one of N disjoint slices of the points, `I/N` (points with number I mod N). Inside a
    /// Slurm job array the slice is taken from SLURM_ARRAY_TASK_ID / SLURM_ARRAY_TASK_COUNT.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Extra overrides for every point, after the sweep's [base].
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub sets: Vec<String>,
    /// Skip the figures.
    #[arg(long)]
    pub no_plots: bool,
    /// Write whole run directories (output.level = "full": time series, exchanges, plots) for
    /// these points: labels as in sweep.json, separated by commas, or `all`. The other points
    /// write summary.json and the small provenance files only (unless the sweep file sets
    /// output.level).
    #[arg(long, value_name = "LABELS|all")]
    pub keep_runs: Option<String>,
}

/// Arguments of `flyloop sweep sbatch`.
#[derive(Debug, Clone, Args)]
pub struct SbatchArgs {
    /// The sweep file.
    pub file: PathBuf,
    /// Array tasks (shards); default: one per 32 points, at most 64.
    #[arg(long)]
    pub tasks: Option<usize>,
    /// CPUs per task (and points flown at once in each).
    #[arg(long, default_value_t = 2)]
    pub cpus_per_task: usize,
    /// Output folder shared by every task (on the cluster's shared file system).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub partition: Option<String>,
    /// Time limit per task, e.g. 01:00:00.
    #[arg(long)]
    pub time: Option<String>,
    #[arg(long)]
    pub in_process: bool,
    /// Each task starts three new processes for every point instead of using trios.
    #[arg(long, conflicts_with = "in_process")]
    pub fresh_processes: bool,
    /// Every task writes whole run directories for these points (as `flyloop sweep
    /// --keep-runs`): labels as in sweep.json, separated by commas, or `all`.
    #[arg(long, value_name = "LABELS|all")]
    pub keep_runs: Option<String>,
}

/// Arguments of `flyloop sweep merge`.
#[derive(Debug, Clone, Args)]
pub struct MergeArgs {
    /// Output folders of the shards (one folder shared by all shards is enough).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Where to write results.csv; default: the first folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Arguments of `flyloop plot`.
#[derive(Debug, Clone, Args)]
pub struct PlotArgs {
    /// A sweep's output folder (it has sweep.json and results.csv).
    pub dir: PathBuf,
    /// A heatmap of METRIC (default rms_pitch_error_deg) over axes X and Y (names or paths),
    /// the boundary drawn where the yes/no metric BOUNDARY changes (default stayed_upright). A
    /// heatmap the sweep file draws itself (same axes, metric and boundary) keeps its colour
    /// limits.
    #[arg(long, value_name = "X,Y[,METRIC[,BOUNDARY]]")]
    pub heatmap: Vec<String>,
    /// The metrics against axis X.
    #[arg(long, value_name = "X")]
    pub lines: Vec<String>,
    /// Pitch against wingbeats, one curve per point.
    #[arg(long)]
    pub pitch_curves: bool,
    /// Draw the linear critical delay against Ts over every heatmap: the CSV written by
    /// `flyloop analyze closed-loop --sweep-ts` (columns Ts_wingbeats, critical_delay_wingbeats).
    /// With --facet, give one per panel in the facet's order (or one for all).
    #[arg(long, value_name = "CSV")]
    pub critical_delay: Vec<PathBuf>,
    /// Draw these axes' curves of each --critical-delay CSV instead of its overall critical
    /// delay (a three-axis loop's per-axis columns): each axis' critical delay, or the edges of
    /// its window of stable delays when it is unstable at Td = 0 (the lower edge dashed).
    #[arg(long, value_name = "pitch,roll,yaw", value_delimiter = ',')]
    pub critical_delay_axes: Vec<String>,
    /// Draw each --heatmap as small multiples: one panel per value of this axis, on one colour
    /// scale.
    #[arg(long, value_name = "AXIS")]
    pub facet: Option<String>,
}

fn cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// `flyloop sweep FILE` (and `flyloop run FILE` with a sweep file).
pub fn run_sweep(a: &SweepRunArgs) -> anyhow::Result<()> {
    let file = a
        .file
        .as_deref()
        .ok_or_else(|| anyhow!("flyloop sweep: give a sweep file"))?;
    let mut sweep = Sweep::load(file)?;
    flight::scenario::refuse_repeated_sets(a.sets.iter().map(String::as_str))?;
    sweep.add_sets(&a.sets)?;
    let shard = match &a.shard {
        Some(s) => Some(Shard::parse(s)?),
        None => Shard::from_slurm_env()?,
    };
    if a.shard.is_none() {
        if let Some(s) = shard {
            eprintln!(
                "sweep: Slurm array task: running shard {} of {}",
                s.index, s.count
            );
        }
    }
    let out = a.out.clone().unwrap_or_else(|| sweep.default_out());
    let jobs = a.jobs.unwrap_or_else(cores);
    if jobs == 0 {
        bail!("--jobs 0: allowed 1 or more");
    }
    let mode = if a.in_process {
        Execution::InProcess
    } else {
        Execution::MultiProcess
    };
    eprintln!(
        "sweep {}: {} points{}, {jobs} at a time, {} -> {}",
        sweep.name,
        sweep.points.len(),
        shard
            .map(|s| format!(" (shard {} of {})", s.index, s.count))
            .unwrap_or_default(),
        if a.in_process {
            "in-process"
        } else if a.fresh_processes {
            "three fresh processes each"
        } else {
            "through one trio of processes per job"
        },
        out.display()
    );
    let r = exec::execute(
        &sweep,
        &out,
        ExecOptions {
            jobs,
            execution: mode,
            shard,
            plots: !a.no_plots,
            progress: true,
            keep_runs: a
                .keep_runs
                .as_deref()
                .map(studies::sweep::KeepRuns::parse)
                .unwrap_or_default(),
            fresh_processes: a.fresh_processes,
        },
    )?;
    eprintln!(
        "sweep {}: {} points in {:.1} s: {} flown, {} resumed, {} failed; results in {}",
        sweep.name,
        r.points,
        r.wall_s,
        r.ran,
        r.resumed,
        r.failed.len(),
        r.results.display()
    );
    println!("{}", r.results.display());
    if let Some(e) = r.failure() {
        return Err(e);
    }
    Ok(())
}

/// `flyloop run FILE` where FILE is a sweep file.
pub fn run_from_run_command(
    file: &Path,
    out: Option<PathBuf>,
    in_process: bool,
    sets: &[String],
) -> anyhow::Result<()> {
    run_sweep(&SweepRunArgs {
        file: Some(file.to_path_buf()),
        jobs: None,
        out,
        in_process,
        fresh_processes: false,
        shard: None,
        sets: sets.to_vec(),
        no_plots: false,
        keep_runs: None,
    })
}

fn absolute(p: &Path) -> anyhow::Result<PathBuf> {
    Ok(if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir()?.join(p)
    })
}

pub fn sbatch(a: &SbatchArgs) -> anyhow::Result<()> {
    let sweep = Sweep::load(&a.file)?;
    if let Some(k) = &a.keep_runs {
        // A label that is no point of the sweep is refused now, not in every task.
        sweep.with_keep_runs(&studies::sweep::KeepRuns::parse(k))?;
    }
    let n = sweep.points.len();
    let tasks = slurm::tasks_for(n, a.tasks)?;
    if a.cpus_per_task == 0 {
        bail!("--cpus-per-task 0: allowed 1 or more");
    }
    let out = absolute(&a.out.clone().unwrap_or_else(|| sweep.default_out()))?;
    // Slurm opens each task's log file itself: the folder must exist before submission.
    std::fs::create_dir_all(out.join("slurm"))
        .with_context(|| format!("cannot create {}", out.join("slurm").display()))?;
    let me = std::env::current_exe().context("cannot locate the flyloop executable")?;
    let file = absolute(&a.file)?;
    let wd = std::env::current_dir()?;
    print!(
        "{}",
        slurm::script(&slurm::ScriptSpec {
            name: &sweep.name,
            points: n,
            tasks,
            cpus_per_task: a.cpus_per_task,
            flyloop: &me,
            sweep_file: &file,
            out: &out,
            workdir: &wd,
            partition: a.partition.as_deref(),
            time_limit: a.time.as_deref(),
            in_process: a.in_process,
            fresh_processes: a.fresh_processes,
            keep_runs: a.keep_runs.as_deref(),
        })
    );
    Ok(())
}

pub fn merge(a: &MergeArgs) -> anyhow::Result<()> {
    let out = a.out.clone().unwrap_or_else(|| a.dirs[0].clone());
    let p = studies::sweep::merge::merge(&a.dirs, &out)?;
    eprintln!(
        "sweep merge: {} shard folder(s) joined into {}",
        a.dirs.len(),
        p.display()
    );
    println!("{}", p.display());
    Ok(())
}

pub fn plot(a: &PlotArgs) -> anyhow::Result<()> {
    let written = redraw::redraw(
        &a.dir,
        &redraw::Request {
            heatmaps: &a.heatmap,
            lines: &a.lines,
            pitch_curves: a.pitch_curves,
            facet: a.facet.as_deref(),
            critical_delay: &a.critical_delay,
            critical_delay_axes: &a.critical_delay_axes,
        },
    )?;
    for w in written {
        println!("{}.png", w.display());
    }
    Ok(())
}
