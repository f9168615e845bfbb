//! Sweeps on a Slurm cluster: a job-array script whose every task runs one shard.
//!
//! Inside an array task `flyloop sweep FILE` takes its shard from `SLURM_ARRAY_TASK_ID` (counted
//! from `SLURM_ARRAY_TASK_MIN`) and `SLURM_ARRAY_TASK_COUNT`, so the script needs no shard
//! arithmetic; all tasks write into one output folder on the shared file system, each its own
//! `results.shard-I-of-N.csv`, and `flyloop sweep merge DIR` joins them afterwards.
//! Through processes a task flies its shard as any sweep does: with `--jobs` =
//! `SLURM_CPUS_PER_TASK` worker trios (three long-lived processes each), or, with
//! `--fresh-processes`, three new processes for every point. `sweep sbatch --in-process`,
//! `--fresh-processes` and `--keep-runs` are passed to every task's `flyloop sweep`.

use std::path::Path;

/// What the job-array script needs.
pub struct ScriptSpec<'a> {
    pub name: &'a str,
    pub points: usize,
    pub tasks: usize,
    pub cpus_per_task: usize,
    /// Absolute paths.
    pub flyloop: &'a Path,
    pub sweep_file: &'a Path,
    pub out: &'a Path,
    pub workdir: &'a Path,
    pub partition: Option<&'a str>,
    pub time_limit: Option<&'a str>,
    pub in_process: bool,
    /// Three new processes for every point instead of trios.
    pub fresh_processes: bool,
    /// `--keep-runs` for every task: the points (labels, or `all`) that write whole run
    /// directories.
    pub keep_runs: Option<&'a str>,
}

/// The array's task count: `asked`, or one task per 32 points (at most 64); refused unless
/// 1 to `points`.
pub fn tasks_for(points: usize, asked: Option<usize>) -> anyhow::Result<usize> {
    let tasks = asked.unwrap_or_else(|| points.div_ceil(32).clamp(1, 64));
    if tasks == 0 || tasks > points {
        anyhow::bail!("--tasks {tasks}: allowed 1 to {points} (the number of points)");
    }
    Ok(tasks)
}

/// Quotes a word for a POSIX shell.
pub fn sh_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', "'\\''"))
}

/// The job-array script.
pub fn script(s: &ScriptSpec) -> String {
    let q = |p: &Path| sh_quote(&p.to_string_lossy());
    let mut t = String::new();
    t.push_str("#!/bin/bash\n");
    t.push_str(&format!(
        "# flyloop sweep {:?}: {} points in {} shards, one per array task.\n",
        s.name, s.points, s.tasks
    ));
    t.push_str(&format!(
        "# Submit with `sbatch <this file>`; when every task has ended, join the shards with\n#   {} sweep merge {}\n",
        q(s.flyloop),
        q(s.out)
    ));
    t.push_str(&format!("#SBATCH --job-name=flyloop-{}\n", s.name));
    t.push_str(&format!("#SBATCH --array=0-{}\n", s.tasks - 1));
    t.push_str("#SBATCH --ntasks=1\n");
    t.push_str(&format!("#SBATCH --cpus-per-task={}\n", s.cpus_per_task));
    t.push_str(&format!(
        "#SBATCH --output={}/slurm/%A_%a.out\n",
        s.out.to_string_lossy()
    ));
    t.push_str(&format!(
        "#SBATCH --chdir={}\n",
        s.workdir.to_string_lossy()
    ));
    if let Some(p) = s.partition {
        t.push_str(&format!("#SBATCH --partition={p}\n"));
    }
    if let Some(tl) = s.time_limit {
        t.push_str(&format!("#SBATCH --time={tl}\n"));
    }
    t.push_str("set -euo pipefail\n");
    t.push_str(
        "# The shard (SLURM_ARRAY_TASK_ID of SLURM_ARRAY_TASK_COUNT) is read by flyloop itself.\n",
    );
    t.push_str(&format!(
        "exec {} sweep {} --out {} --jobs \"${{SLURM_CPUS_PER_TASK:-1}}\"{}{}\n",
        q(s.flyloop),
        q(s.sweep_file),
        q(s.out),
        if s.in_process {
            " --in-process"
        } else if s.fresh_processes {
            " --fresh-processes"
        } else {
            ""
        },
        s.keep_runs
            .map(|k| format!(" --keep-runs {}", sh_quote(k)))
            .unwrap_or_default()
    ));
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_task_count_defaults_to_one_per_32_points_and_is_refused_outside_1_to_points() {
        assert_eq!(tasks_for(1, None).unwrap(), 1);
        assert_eq!(tasks_for(33, None).unwrap(), 2);
        assert_eq!(tasks_for(100_000, None).unwrap(), 64);
        assert_eq!(tasks_for(10, Some(10)).unwrap(), 10);
        let e = tasks_for(10, Some(11)).unwrap_err().to_string();
        assert!(e.contains("--tasks 11: allowed 1 to 10"), "{e}");
        assert!(tasks_for(10, Some(0)).is_err());
    }

    #[test]
    fn the_script_is_an_array_of_the_shards() {
        let t = script(&ScriptSpec {
            name: "pd",
            points: 10,
            tasks: 4,
            cpus_per_task: 2,
            flyloop: Path::new("/opt/fly loop/flyloop"),
            sweep_file: Path::new("/s/it's.toml"),
            out: Path::new("/o"),
            workdir: Path::new("/w"),
            partition: None,
            time_limit: Some("01:00:00"),
            in_process: false,
            fresh_processes: false,
            keep_runs: None,
        });
        assert!(t.contains("#SBATCH --array=0-3\n"));
        assert!(!t.contains("--fresh-processes"), "trios are the default");
        assert!(t.contains("#SBATCH --time=01:00:00\n"));
        assert!(t.contains("exec '/opt/fly loop/flyloop' sweep '/s/it'\\''s.toml' --out '/o'"));
        assert!(!t.contains("--keep-runs"));
    }

    /// `sweep sbatch --keep-runs` reaches every task's command line (it used to be dropped).
    #[test]
    fn keep_runs_is_passed_to_every_task() {
        let t = script(&ScriptSpec {
            name: "pd",
            points: 10,
            tasks: 4,
            cpus_per_task: 2,
            flyloop: Path::new("/f"),
            sweep_file: Path::new("/s.toml"),
            out: Path::new("/o"),
            workdir: Path::new("/w"),
            partition: None,
            time_limit: None,
            in_process: false,
            fresh_processes: true,
            keep_runs: Some("0001-Td0.5,0007-Td3"),
        });
        assert!(
            t.contains(" --fresh-processes --keep-runs '0001-Td0.5,0007-Td3'\n"),
            "{t}"
        );
    }
}
