//! Sweeps through the real executables: shards partition the grid and merge into the unsharded
//! table byte for byte; a killed sweep resumes without flying finished points again; a failing
//! point is recorded and the sweep goes on; concurrent points do not cross-talk; and, when a
//! Slurm cluster is running, a job array of shards merges into the same table.

use flyloop_tests::{bin_dir, flyloop, read_csv, run_err, run_ok, rundir, scratch};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Writes a small sweep file: Ts x Td, `wingbeats` each, plus extra TOML.
fn sweep_file(dir: &Path, name: &str, wingbeats: u32, ts: &str, td: &str, extra: &str) -> PathBuf {
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(
        &p,
        format!(
            "[sweep]\nname = \"{name}\"\n[base]\nrun.wingbeats = {wingbeats}\n\
             [[axis]]\npath = \"schedule.sensing_interval_wingbeats\"\nvalues = {ts}\n\
             [[axis]]\npath = \"schedule.delay_wingbeats\"\nvalues = {td}\n{extra}"
        ),
    )
    .unwrap();
    p
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn point_column(results: &Path) -> Vec<usize> {
    let (_, rows) = read_csv(results);
    rows.iter().map(|r| r[0].parse().unwrap()).collect()
}

fn run_id(run: &Path) -> String {
    let m: serde_json::Value = rundir::read_json(&run.join(rundir::MANIFEST)).unwrap();
    m["run_id"].as_str().unwrap().to_string()
}

fn complete(run: &Path) -> bool {
    std::fs::read_to_string(run.join("manifest.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .is_some_and(|m| m["complete"] == true)
        && run.join("summary.json").is_file()
}

fn point_dirs(out: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(out.join("points"))
        .map(|d| {
            d.flatten()
                .map(|e| e.path())
                .filter(|p| p.is_dir())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

#[test]
fn shards_partition_the_grid_and_merge_into_the_unsharded_table() {
    let d = scratch("sweep-shards");
    let f = sweep_file(&d, "shards", 20, "[0.5, 1.0]", "[0.0, 1.0, 2.5]", "");
    let whole = d.join("whole");
    run_ok(&["sweep", s(&f), "--jobs", "2", "--out", s(&whole)]);
    let (header, rows) = read_csv(&whole.join("results.csv"));
    assert_eq!(rows.len(), 6);
    assert_eq!(header[2], "Ts", "axis columns are headed by the axis names");
    assert!(rows.iter().all(|r| r[4] == "ok"), "{rows:?}");
    assert!(whole
        .join("plots/heatmap-rms_pitch_error_deg-Ts-Td.png")
        .is_file());
    assert!(whole
        .join("plots/heatmap-rms_pitch_error_deg-Ts-Td.svg")
        .is_file());

    // Three shards into three folders: every point exactly once.
    let mut seen = Vec::new();
    let mut dirs = Vec::new();
    for i in 0..3 {
        let o = d.join(format!("shard{i}"));
        run_ok(&[
            "sweep",
            s(&f),
            "--jobs",
            "1",
            "--shard",
            &format!("{i}/3"),
            "--out",
            s(&o),
        ]);
        let mine = point_column(&o.join(format!("results.shard-{i}-of-3.csv")));
        assert!(!mine.is_empty());
        assert_eq!(
            point_dirs(&o).len(),
            mine.len(),
            "shard {i} flew other points"
        );
        seen.extend(mine);
        dirs.push(o);
    }
    seen.sort();
    assert_eq!(
        seen,
        (0..6).collect::<Vec<_>>(),
        "the shards' union must be the grid, once each"
    );

    // Merging fewer shards than there are is refused, naming the missing one.
    let e = run_err(&[
        "sweep",
        "merge",
        s(&dirs[0]),
        s(&dirs[2]),
        "--out",
        s(&d.join("bad")),
    ]);
    assert!(e.contains("shards 1 of 3 are missing"), "{e}");

    let merged = d.join("merged");
    run_ok(&[
        "sweep",
        "merge",
        s(&dirs[0]),
        s(&dirs[1]),
        s(&dirs[2]),
        "--out",
        s(&merged),
    ]);
    let a = std::fs::read(whole.join("results.csv")).unwrap();
    let b = std::fs::read(merged.join("results.csv")).unwrap();
    assert!(a == b, "merged shards differ from the unsharded results");
    let a = std::fs::read(whole.join("results.parquet")).unwrap();
    let b = std::fs::read(merged.join("results.parquet")).unwrap();
    assert!(
        a.starts_with(b"PAR1") && a == b,
        "results.parquet differs after the merge"
    );
    // The merge draws the figures too.
    assert!(merged
        .join("plots/heatmap-rms_pitch_error_deg-Ts-Td.png")
        .is_file());
}

#[test]
fn a_killed_sweep_resumes_without_flying_finished_points_again() {
    let d = scratch("sweep-resume");
    let f = sweep_file(&d, "resume", 40, "[0.5, 1.0]", "[0.0, 0.5, 1.0, 1.5]", "");
    let out = d.join("out");
    let mut child = {
        use std::os::unix::process::CommandExt;
        flyloop()
            .args(["sweep", s(&f), "--jobs", "1", "--out", s(&out)])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .process_group(0)
            .spawn()
            .unwrap()
    };
    // Wait until two points have finished, then kill the whole process group (the sweep and
    // the three processes of the point in flight).
    let t0 = Instant::now();
    loop {
        let done = point_dirs(&out).iter().filter(|p| complete(p)).count();
        if done >= 2 {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "the sweep made no progress"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "the sweep ended before it was killed"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let pgid = child.id();
    let st = std::process::Command::new("kill")
        .args(["-KILL", "--", &format!("-{pgid}")])
        .status()
        .unwrap();
    assert!(st.success());
    let _ = child.wait();
    assert!(
        !out.join("results.csv").exists(),
        "killed before the table was written"
    );
    let finished: Vec<(PathBuf, String)> = point_dirs(&out)
        .into_iter()
        .filter(|p| complete(p))
        .map(|p| {
            let id = run_id(&p);
            (p, id)
        })
        .collect();
    assert!(
        finished.len() >= 2 && finished.len() < 8,
        "{}",
        finished.len()
    );
    // Runs cut short: their shared-memory files must be gone after the resume.
    let cut: Vec<String> = point_dirs(&out)
        .into_iter()
        .filter(|p| !complete(p))
        .filter_map(|p| std::fs::read_to_string(p.join("events.jsonl")).ok())
        .filter_map(|t| {
            let v: serde_json::Value = serde_json::from_str(t.lines().next()?).ok()?;
            Some(v["run_id"].as_str()?.to_string())
        })
        .collect();

    let err = flyloop()
        .args(["sweep", s(&f), "--jobs", "2", "--out", s(&out)])
        .output()
        .unwrap();
    assert!(
        err.status.success(),
        "{}",
        String::from_utf8_lossy(&err.stderr)
    );
    let (_, rows) = read_csv(&out.join("results.csv"));
    assert_eq!(rows.len(), 8);
    assert!(rows.iter().all(|r| r[4] == "ok"), "{rows:?}");
    for (p, id) in &finished {
        assert_eq!(&run_id(p), id, "{} was flown again", p.display());
    }
    let (_, timing) = read_csv(&out.join("timing.csv"));
    let resumed = timing.iter().filter(|r| r[2] == "resumed").count();
    assert_eq!(resumed, finished.len());
    for id in cut {
        let prefix = format!("flyloop_{id}_");
        let left: Vec<_> = std::fs::read_dir("/dev/shm")
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
            .collect();
        assert!(left.is_empty(), "the killed run {id} left shared memory");
    }
}

#[test]
fn a_failing_point_is_recorded_and_the_sweep_goes_on() {
    let d = scratch("sweep-failure");
    let p = d.join("fail.toml");
    std::fs::write(
        &p,
        "[sweep]\nname = \"fail\"\n[base]\nrun.wingbeats = 20\n\
         [[axis]]\npath = \"circuit.file\"\nvalues = [\"pd-time-delayed\", \"no-such-circuit.toml\", \"pid-pitch\"]\n",
    )
    .unwrap();
    let out = d.join("out");
    let o = flyloop()
        .args(["sweep", s(&p), "--jobs", "2", "--out", s(&out)])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success(),
        "a sweep with a failed point must say so in its exit status"
    );
    assert!(stderr.contains("1 of 3 points failed"), "{stderr}");
    assert!(stderr.contains("0001-circuitno-such-circuit"), "{stderr}");
    let (h, rows) = read_csv(&out.join("results.csv"));
    let c = |n: &str| h.iter().position(|x| x == n).unwrap();
    assert_eq!(rows.len(), 3);
    assert_eq!(rows[0][c("status")], "ok");
    assert_eq!(
        rows[2][c("status")],
        "ok",
        "the point after the failure must fly"
    );
    assert_eq!(rows[1][c("status")], "failed");
    assert!(
        rows[1][c("error")].contains("circuit.file"),
        "{:?}",
        rows[1]
    );
    assert!(rows[1][c("rms_pitch_error_deg")].is_empty());
    assert!(!rows[0][c("rms_pitch_error_deg")].is_empty());
    let e =
        std::fs::read_to_string(out.join("points/0001-circuitno-such-circuit/error.txt")).unwrap();
    assert!(e.contains("no-such-circuit.toml"), "{e}");
}

#[test]
fn concurrent_points_equal_each_scenario_flown_alone() {
    let d = scratch("sweep-crosstalk");
    let f = sweep_file(&d, "crosstalk", 30, "[0.5, 1.5]", "[0.0, 2.0]", "");
    let out = d.join("out");
    // Four points at once on however many cores: their processes interleave. Their whole run
    // directories are kept, to compare their time series.
    run_ok(&[
        "sweep",
        s(&f),
        "--jobs",
        "4",
        "--keep-runs",
        "all",
        "--out",
        s(&out),
    ]);
    let points = point_dirs(&out);
    assert_eq!(points.len(), 4);
    let mut seen = Vec::new();
    for p in &points {
        let alone = d.join("alone").join(p.file_name().unwrap());
        run_ok(&["run", s(&p.join("scenario.toml")), "--out", s(&alone)]);
        let a = std::fs::read(p.join("timeseries.csv")).unwrap();
        let b = std::fs::read(alone.join("timeseries.csv")).unwrap();
        assert!(
            a == b,
            "{} differs from its scenario flown alone",
            p.display()
        );
        seen.push(a);
    }
    seen.dedup();
    assert_eq!(
        seen.len(),
        4,
        "different points must give different flights"
    );
    // One job at a time in-process: the same table.
    let ip = d.join("in-process");
    run_ok(&[
        "sweep",
        s(&f),
        "--jobs",
        "1",
        "--in-process",
        "--out",
        s(&ip),
    ]);
    assert!(
        std::fs::read(out.join("results.csv")).unwrap()
            == std::fs::read(ip.join("results.csv")).unwrap(),
        "results.csv depends on --jobs or on the mode"
    );
}

#[test]
fn sweep_files_are_checked_naming_the_file_and_field_and_run_through_flyloop_run() {
    let d = scratch("sweep-check");
    let f = sweep_file(&d, "bad", 10, "[1.0]", "[0.0]", "");
    let text = std::fs::read_to_string(&f).unwrap();
    std::fs::write(
        &f,
        text.replace("schedule.delay_wingbeats", "schedule.delay_wingbeat"),
    )
    .unwrap();
    let e = run_err(&["sweep", s(&f), "--out", s(&d.join("o"))]);
    assert!(
        e.contains("bad.toml") && e.contains("axis 2") && e.contains("delay_wingbeat"),
        "{e}"
    );

    // A sweep file given to `flyloop run` runs as a sweep; `flyloop plot` redraws from the table.
    let g = d.join("one.toml");
    std::fs::write(
        &g,
        "[sweep]\nname = \"one\"\n[base]\nrun.wingbeats = 20\ncircuit.file = \"pid-pitch\"\n\
         [[axis]]\npath = \"perturbation.pitch_deg\"\nvalues = [0.0, 90.0]\n\
         [plot]\nlines = [\"pitch\"]\npitch_curves = true\n",
    )
    .unwrap();
    let e = run_err(&["sweep", s(&g), "--shard", "2/2"]);
    assert!(e.contains("0 <= I < N"), "{e}");
    let out = d.join("one-out");
    run_ok(&["run", s(&g), "--out", s(&out)]);
    let (_, rows) = read_csv(&out.join("results.csv"));
    assert_eq!(rows.len(), 2);
    for f in [
        "plots/pitch-curves.png",
        "plots/pitch-curves.svg",
        "plots/lines-pitch.png",
    ] {
        assert!(out.join(f).is_file(), "{f}");
        std::fs::remove_file(out.join(f)).unwrap();
    }
    run_ok(&["plot", s(&out)]);
    assert!(out.join("plots/pitch-curves.png").is_file());
    let svg = std::fs::read_to_string(out.join("plots/pitch-curves.svg")).unwrap();
    assert!(
        svg.contains("pitch = 90"),
        "the curves are labelled by perturbation"
    );
}

fn slurm_running() -> Result<(), String> {
    let ping = std::process::Command::new("scontrol").arg("ping").output();
    match ping {
        Err(e) => Err(format!("no scontrol ({e})")),
        Ok(o) if !o.status.success() || !String::from_utf8_lossy(&o.stdout).contains("UP") => {
            Err(format!(
                "scontrol ping: {}",
                String::from_utf8_lossy(&o.stdout).trim()
            ))
        }
        Ok(_) => Ok(()),
    }
}

/// A job array of shards on a real Slurm (started by `.ci/slurm-start.sh`), merged: the same
/// table as the unsharded sweep. Skips, saying why, when no Slurm controller answers.
#[test]
fn a_slurm_job_array_of_shards_merges_into_the_unsharded_table() {
    if let Err(why) = slurm_running() {
        eprintln!("SKIPPED a_slurm_job_array_of_shards_merges_into_the_unsharded_table: no Slurm here: {why}");
        return;
    }
    let _ = bin_dir();
    let d = scratch("sweep-slurm");
    let f = sweep_file(&d, "slurm", 20, "[0.5, 1.0, 2.0]", "[0.0, 1.0]", "");
    let whole = d.join("whole");
    run_ok(&[
        "sweep",
        s(&f),
        "--jobs",
        "2",
        "--out",
        s(&whole),
        "--no-plots",
    ]);
    let array = d.join("array");
    let script = run_ok(&[
        "sweep",
        "sbatch",
        s(&f),
        "--tasks",
        "3",
        "--cpus-per-task",
        "1",
        "--out",
        s(&array),
    ]);
    assert!(script.contains("#SBATCH --array=0-2"), "{script}");
    let sp = d.join("job.sh");
    std::fs::write(&sp, &script).unwrap();
    let sub = std::process::Command::new("sbatch")
        .args(["--parsable", s(&sp)])
        .output()
        .unwrap();
    assert!(
        sub.status.success(),
        "sbatch: {}",
        String::from_utf8_lossy(&sub.stderr)
    );
    let job = String::from_utf8_lossy(&sub.stdout)
        .trim()
        .split(';')
        .next()
        .unwrap()
        .to_string();
    let t0 = Instant::now();
    loop {
        let q = std::process::Command::new("squeue")
            .args(["-h", "-j", &job])
            .output()
            .unwrap();
        if q.status.success() && String::from_utf8_lossy(&q.stdout).trim().is_empty() {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(180),
            "the array did not finish: {}",
            String::from_utf8_lossy(&q.stdout)
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let logs: Vec<String> = std::fs::read_dir(array.join("slurm"))
        .unwrap()
        .flatten()
        .map(|e| std::fs::read_to_string(e.path()).unwrap_or_default())
        .collect();
    assert_eq!(logs.len(), 3, "one log per task");
    for i in 0..3 {
        assert!(
            array.join(format!("results.shard-{i}-of-3.csv")).is_file(),
            "task {i} wrote no results; logs:\n{}",
            logs.join("\n---\n")
        );
        assert!(
            logs.iter()
                .any(|l| l.contains(&format!("running shard {i} of 3"))),
            "{logs:?}"
        );
    }
    run_ok(&["sweep", "merge", s(&array)]);
    assert!(
        std::fs::read(whole.join("results.csv")).unwrap()
            == std::fs::read(array.join("results.csv")).unwrap(),
        "the merged array differs from the unsharded sweep"
    );
}

/// `sweep sbatch --keep-runs` reaches the tasks: the generated script, run as a task would
/// run it (here by bash, without Slurm: one task flies the whole sweep), writes the named
/// point's whole run directory and only that one. A label that is no point of the sweep is
/// refused before any script is printed. `--keep-runs` used to be dropped from the script.
#[test]
fn sbatch_passes_keep_runs_to_its_tasks() {
    let d = scratch("sweep-sbatch-keep");
    let f = sweep_file(&d, "keep", 4, "[0.5]", "[0.0, 0.5]", "");
    let out = d.join("array");
    let base = ["sweep", "sbatch", s(&f), "--in-process", "--out", s(&out)];
    let e = run_err(&[&base[..], &["--keep-runs", "no-such-point"]].concat());
    assert!(e.contains("--keep-runs \"no-such-point\""), "{e}");
    let script = run_ok(&[&base[..], &["--keep-runs", "0001-Ts0.5-Td0.5"]].concat());
    assert!(
        script.contains(" --in-process --keep-runs '0001-Ts0.5-Td0.5'\n"),
        "{script}"
    );
    let sp = d.join("job.sh");
    std::fs::write(&sp, &script).unwrap();
    let task = std::process::Command::new("bash")
        .arg(&sp)
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("SLURM_ARRAY_TASK_COUNT")
        .output()
        .unwrap();
    assert!(
        task.status.success(),
        "{}",
        String::from_utf8_lossy(&task.stderr)
    );
    let kept: Vec<bool> = point_dirs(&out)
        .iter()
        .map(|p| p.join(rundir::TIMESERIES).is_file())
        .collect();
    assert_eq!(kept, [false, true], "{:?}", point_dirs(&out));
}

/// Several values out of their fields' ranges, on two axes: `flyloop sweep` refuses the file
/// listing every one (file, axis, field, value, allowed range) before it flies or writes
/// anything. Before this check the sweep flew the good points and failed the bad ones one by
/// one (a value out of range was a failed point).
#[test]
fn a_sweep_with_several_values_out_of_range_lists_every_one_before_it_flies() {
    let d = scratch("sweep-bad-values");
    let p = sweep_file(&d, "bad", 4, "[1.0, 0.0, -2.0]", "[0.5, 31.0]", "");
    let out = d.join("out");
    let o = flyloop()
        .args(["sweep", s(&p), "--jobs", "1", "--out", s(&out)])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{stderr}");
    assert!(stderr.contains("3 problems"), "{stderr}");
    for (axis, field, value) in [
        (1, "schedule.sensing_interval_wingbeats", "0.0"),
        (1, "schedule.sensing_interval_wingbeats", "-2.0"),
        (2, "schedule.delay_wingbeats", "31.0"),
    ] {
        let said = format!("axis {axis} ({field}) = {value}");
        assert!(stderr.contains(&said), "{said} not in:\n{stderr}");
    }
    assert!(stderr.contains(s(&p)), "the file is named:\n{stderr}");
    assert!(
        stderr.contains("0 to 30"),
        "the allowed range is said:\n{stderr}"
    );
    assert!(
        stderr.contains("more than 0"),
        "the allowed range is said:\n{stderr}"
    );
    assert!(
        !out.exists(),
        "nothing is written before the sweep is refused"
    );
}
