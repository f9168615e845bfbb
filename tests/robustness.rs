//! A careless week in a lab, through the real processes: the sim killed in either clock mode
//! keeps whole rows, a dead circuit leaves one row per measurement in both clock modes, `wait`
//! is refused where it cannot wait, a SIGKILLed launcher takes its processes with it and its
//! shared memory is removed by the next flyloop, two runs into one folder cannot both run, a
//! sweep rerun with another configuration touches nothing, a circuit whose state became
//! infinite restarts, a full disk is named, and a run name cannot escape `runs/`.
//!
//! Every test that kills something removes what the killed processes leave (their processes
//! by pid, their shared-memory files by run id) even when it fails.

use flyloop_tests::{bin_dir, events, leftover_shm, read_csv, rundir, scratch};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn flyloop_cmd(args: &[&str], fault: Option<&str>) -> Command {
    let mut c = Command::new(bin_dir().join("flyloop"));
    c.args(args);
    match fault {
        Some(f) => c.env("FLYLOOP_FAULT", f),
        None => c.env_remove("FLYLOOP_FAULT"),
    };
    c
}

fn flyloop(args: &[&str], fault: Option<&str>) -> Output {
    flyloop_cmd(args, fault).output().expect("start flyloop")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn json(p: &Path) -> serde_json::Value {
    rundir::read_json(p).unwrap_or_else(|e| panic!("{e}"))
}

fn run_id_of(dir: &Path) -> Option<String> {
    events(dir)
        .iter()
        .find(|e| e["event"] == "run_started")
        .and_then(|e| e["run_id"].as_str().map(str::to_string))
}

/// Shared-memory files of the run with this id still in `/dev/shm`.
fn shm_of(run_id: &str) -> Vec<String> {
    let prefix = format!("flyloop_{run_id}_");
    leftover_shm()
        .into_iter()
        .filter(|f| f.starts_with(&prefix))
        .collect()
}

fn column(path: &Path, name: &str) -> Vec<String> {
    let (h, rows) = read_csv(path);
    let c = h
        .iter()
        .position(|x| x == name)
        .unwrap_or_else(|| panic!("{}: no column {name}", path.display()));
    rows.iter().map(|r| r[c].clone()).collect()
}

/// Whether a process is gone (exited, or a zombie nobody reaped yet).
fn gone(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|state| state == "Z" || state == "X"),
    }
}

/// Whatever a test leaves running or lying around: killed by pid and removed by run id when
/// the test ends, passed or failed.
#[derive(Default)]
struct Leftovers {
    pids: Vec<u32>,
    run_dirs: Vec<PathBuf>,
}

impl Leftovers {
    fn watch_children_of(&mut self, run_dir: &Path) {
        for e in events(run_dir) {
            if e["event"] == "process_started" || e["event"] == "process_restarted" {
                if let Some(p) = e["pid"].as_u64() {
                    self.pids.push(p as u32);
                }
            }
        }
        self.run_dirs.push(run_dir.to_path_buf());
    }
}

impl Drop for Leftovers {
    fn drop(&mut self) {
        for &p in &self.pids {
            if !gone(p) {
                let _ = Command::new("kill")
                    .args(["-KILL", &p.to_string()])
                    .status();
            }
        }
        for d in &self.run_dirs {
            if let Some(id) = run_id_of(d) {
                for f in shm_of(&id) {
                    let _ = std::fs::remove_file(Path::new("/dev/shm").join(f));
                }
                let root = std::env::temp_dir().join("flyloop-iox2");
                let _ = std::fs::remove_dir_all(root.join(&id));
                let _ = std::fs::remove_file(root.join(format!("{id}.lock")));
            }
        }
    }
}

/// Waits until `ok()` holds, for at most `limit`; panics naming `what`.
fn wait_for(what: &str, limit: Duration, mut ok: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ok() {
        assert!(t0.elapsed() < limit, "waited {limit:?} for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

const SHORT: [&str; 6] = [
    "--set",
    "run.wingbeats=80",
    "--set",
    "circuit.file=pid-pitch",
    "--set",
    "fallback.silent_after_s=0.5",
];

/// Paced ten times slower than life: 80 wingbeats take about 4 s of wall time.
const WALL: [&str; 4] = ["--set", "clock.mode=wall", "--set", "clock.slowdown=10"];

/// `flyloop run` with the short flight's settings, `extra` and `--out`. A setting of the short
/// flight that `extra` sets too is left out (a `--set` path given twice is refused).
fn args<'a>(extra: &[&'a str], out: &'a Path) -> Vec<&'a str> {
    let path = |s: &str| s.split_once('=').map(|(k, _)| k.trim().to_string());
    let given: Vec<String> = extra
        .windows(2)
        .filter(|w| w[0] == "--set")
        .filter_map(|w| path(w[1]))
        .collect();
    let mut v = vec!["run"];
    for pair in SHORT.chunks(2) {
        if !(pair[0] == "--set" && path(pair[1]).is_some_and(|p| given.contains(&p))) {
            v.extend(pair);
        }
    }
    v.extend(extra);
    v.push("--out");
    v.push(s(out));
    v
}

/// The lines of a file, checking that every one is whole (the file ends with a line end).
fn whole_lines(p: &Path) -> Vec<String> {
    let t = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    assert!(
        t.ends_with('\n'),
        "{} ends in a cut-off line: {:?}",
        p.display(),
        &t[t.len().saturating_sub(80)..]
    );
    t.lines().map(str::to_string).collect()
}

/// The sim is SIGKILLed when it reaches interval 60 (wingbeat 30): both CSV files hold whole
/// rows up to the end of interval 59, exactly, whatever the clock mode.
fn sim_killed(wall: bool) {
    let d = scratch(&format!("robust-kill-sim-{wall}")).join("run");
    let mut extra = Vec::new();
    if wall {
        extra.extend(WALL);
    }
    let mut left = Leftovers::default();
    let out = flyloop(&args(&extra, &d), Some("sim-1:crash-at:60"));
    left.watch_children_of(&d);
    assert!(!out.status.success());
    assert_eq!(json(&d.join("manifest.json"))["complete"], false);
    let ts = whole_lines(&d.join("timeseries.csv"));
    let header_fields = ts[0].split(',').count();
    assert!(ts.iter().all(|l| l.split(',').count() == header_fields));
    // The header, the initial row, and 20 rows for each of the 30 wingbeats integrated.
    assert_eq!(ts.len(), 1 + 1 + 30 * 20, "timeseries.csv rows");
    let ex = whole_lines(&d.join("exchanges.csv"));
    assert!(ex[0].starts_with("measurement,"), "{:?}", ex.first());
    let n = ex[0].split(',').count();
    assert!(ex.iter().all(|l| l.split(',').count() == n));
    // One measurement a wingbeat, each answered within about a wingbeat.
    let rows = ex.len() - 1;
    assert!(rows >= 27, "{rows} exchange rows");
    // The summary was drawn from the rows there are.
    assert_eq!(json(&d.join("summary.json"))["complete"], false);
    let id = run_id_of(&d).unwrap();
    assert!(shm_of(&id).is_empty(), "{:?}", shm_of(&id));
}

#[test]
fn a_sim_killed_in_wall_mode_leaves_whole_rows_up_to_its_last_interval() {
    sim_killed(true);
}

#[test]
fn a_sim_killed_in_lockstep_leaves_whole_rows_up_to_its_last_interval() {
    sim_killed(false);
}

/// The circuit dies at interval 60 of a wall-clock run under `policy` with no restart: the
/// fallback answers every later measurement, one row each, as in lockstep.
fn wall_fallback(policy: &str) {
    let d = scratch(&format!("robust-wall-fallback-{policy}")).join("run");
    let p = format!("fallback.policy=\"{policy}\"");
    let mut extra = WALL.to_vec();
    extra.extend(["--set", &p, "--set", "restart.circuit=false"]);
    let mut left = Leftovers::default();
    let out = flyloop(&args(&extra, &d), Some("circuit-3:crash-at:60"));
    left.watch_children_of(&d);
    // Lost for good: the flight flies on under the fallback, and the run fails naming the
    // circuit (issue 32, item 6).
    let e = stderr(&out);
    assert!(!out.status.success(), "{e}");
    assert!(
        e.lines()
            .last()
            .is_some_and(|l| l.contains("run failed: the circuit process flyloop-circuit")),
        "{e}"
    );
    let ex = d.join("exchanges.csv");
    let sources = column(&ex, "source");
    let label = format!("fallback-{policy}");
    assert!(sources.contains(&label), "{label} expected: {sources:?}");
    let m: Vec<u64> = column(&ex, "measurement")
        .iter()
        .map(|m| m.parse().unwrap())
        .collect();
    // One row per measurement: 0, 1, 2, ... with none missing, to the end of the run (80
    // wingbeats sensed once each, the last command acting at wingbeat 79.5). Accepting 76 of
    // 80 hid that the last measurement never had its row (issue 32, item 3).
    assert!(
        m.iter().enumerate().all(|(i, &k)| k == i as u64),
        "measurements {m:?}"
    );
    assert_eq!(m.len(), 80, "{} rows of 80 measurements", m.len());
    // The circuit's rows before the kill, the fallback's after it.
    let first_fb = sources.iter().position(|s| *s == label).unwrap();
    assert!(
        (25..=32).contains(&first_fb),
        "first fallback row {first_fb}"
    );
    assert!(sources[first_fb..].iter().all(|s| *s == label));
    let id = run_id_of(&d).unwrap();
    assert!(shm_of(&id).is_empty());
}

#[test]
fn a_dead_circuit_in_wall_mode_leaves_one_row_per_measurement_under_hold() {
    wall_fallback("hold");
}

#[test]
fn a_dead_circuit_in_wall_mode_leaves_one_row_per_measurement_under_open_loop() {
    wall_fallback("open-loop");
}

#[test]
fn wait_in_wall_mode_is_refused_before_anything_starts() {
    let d = scratch("robust-wall-wait").join("run");
    let mut extra = WALL.to_vec();
    extra.extend([
        "--set",
        "fallback.policy=\"wait\"",
        "--set",
        "run.wingbeats=4",
    ]);
    let out = flyloop(&args(&extra, &d), None);
    let e = stderr(&out);
    assert!(!out.status.success(), "accepted: {e}");
    assert!(
        e.contains("fallback.policy") && e.contains("clock.mode") && e.contains("lockstep"),
        "{e}"
    );
    assert!(!d.join("manifest.json").exists(), "the run started");
}

/// Starts a long wall-clock run and waits until its sim flies.
fn start_long_run(d: &Path) -> Child {
    let mut child = flyloop_cmd(
        &[
            "run",
            "--set",
            "run.wingbeats=400",
            "--set",
            "clock.mode=wall",
            "--set",
            "clock.slowdown=20",
            "--out",
            s(d),
        ],
        None,
    )
    .stdout(Stdio::null())
    .stderr(Stdio::null())
    .spawn()
    .expect("start flyloop");
    wait_for("the sim to fly", Duration::from_secs(50), || {
        let flying = std::fs::read_to_string(d.join("timeseries.csv"))
            .map(|t| t.lines().count() > 3)
            .unwrap_or(false);
        if !flying {
            assert!(child.try_wait().unwrap().is_none(), "the run ended early");
        }
        flying
    });
    child
}

fn kill_launcher_and_check(d: &Path, left: &mut Leftovers, child: &mut Child) -> String {
    let id = run_id_of(d).expect("run id");
    left.watch_children_of(d);
    let pids: Vec<u32> = left.pids.clone();
    assert_eq!(pids.len(), 3, "three processes started: {pids:?}");
    child.kill().unwrap(); // SIGKILL
    let _ = child.wait();
    // Every process of the run dies with its launcher.
    wait_for(
        "the run's processes to die with their launcher",
        Duration::from_secs(10),
        || pids.iter().all(|&p| gone(p)),
    );
    // Until someone cleans up, the dead run's files are there and say it did not finish.
    // Other tests of this file start multi-process runs, each of which first cleans dead runs:
    // one of them may already have begun to (it writes the manifest first, then the events
    // and the summary: the callers check those once their own clean has waited for it).
    let m = json(&d.join("manifest.json"));
    assert_eq!(m["complete"], false);
    if m["finished"] == true {
        assert!(m["ended"].as_str().unwrap().contains("launcher"), "{m}");
    } else {
        assert_eq!(m["finished"], false, "{m}");
    }
    id
}

fn check_finished_as_incomplete(d: &Path) {
    let m = json(&d.join("manifest.json"));
    assert_eq!(m["complete"], false);
    assert_eq!(m["finished"], true);
    assert!(m["ended"].as_str().unwrap().contains("launcher"), "{m}");
    assert!(events(d).iter().any(|e| e["event"] == "run_abandoned"));
    assert_eq!(json(&d.join("summary.json"))["complete"], false);
}

#[test]
fn a_killed_launcher_takes_its_processes_along_and_flyloop_clean_removes_its_files() {
    let d = scratch("robust-kill-launcher-clean").join("run");
    let mut left = Leftovers::default();
    let mut child = start_long_run(&d);
    let id = kill_launcher_and_check(&d, &mut left, &mut child);
    let out = flyloop(&["clean"], None);
    assert!(out.status.success(), "{}", stderr(&out));
    // Other tests of this file start multi-process runs, and every such run first cleans dead
    // runs: one of them may hold this dead run's lock while it removes the files. This
    // `flyloop clean` waits for it, so when it returns the files are gone.
    assert!(shm_of(&id).is_empty(), "left: {:?}", shm_of(&id));
    assert!(!namespace_lock(&id).exists(), "the namespace lock was left");
    check_finished_as_incomplete(&d);
}

fn namespace_lock(run_id: &str) -> PathBuf {
    std::env::temp_dir()
        .join("flyloop-iox2")
        .join(format!("{run_id}.lock"))
}

/// Four `flyloop clean` started at once on one dead run: one of them removes it, and every one
/// that returns has found the files gone, not left them to another. A cleaner that found the
/// dead run's lock held by another cleaner used to count the run as alive and return at once,
/// with the files still there.
#[test]
fn of_four_cleaners_at_once_each_returns_with_the_dead_runs_files_gone() {
    let d = scratch("robust-four-cleaners").join("run");
    let mut left = Leftovers::default();
    let mut child = start_long_run(&d);
    let id = kill_launcher_and_check(&d, &mut left, &mut child);
    let mut cleaners: Vec<Child> = (0..4)
        .map(|_| {
            flyloop_cmd(&["clean"], None)
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let t0 = Instant::now();
    while !cleaners.is_empty() {
        assert!(t0.elapsed() < Duration::from_secs(60), "the cleaners hang");
        let mut i = 0;
        while i < cleaners.len() {
            if cleaners[i].try_wait().unwrap().is_some() {
                // Looked at the moment it returned, before the others can finish.
                let (shm, lock) = (shm_of(&id), namespace_lock(&id).exists());
                let out = cleaners.swap_remove(i).wait_with_output().unwrap();
                assert!(out.status.success(), "{}", stderr(&out));
                assert!(
                    shm.is_empty() && !lock,
                    "a cleaner returned with the dead run's files there (shared memory {shm:?}, lock {lock}): {}",
                    stderr(&out)
                );
            } else {
                i += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    check_finished_as_incomplete(&d);
}

#[test]
fn a_killed_launchers_files_are_removed_by_the_next_run() {
    let dd = scratch("robust-kill-launcher-next");
    let d = dd.join("run");
    let mut left = Leftovers::default();
    let mut child = start_long_run(&d);
    let id = kill_launcher_and_check(&d, &mut left, &mut child);
    let next = dd.join("next");
    let out = flyloop(
        &["run", "--set", "run.wingbeats=4", "--out", s(&next)],
        None,
    );
    left.watch_children_of(&next);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(shm_of(&id).is_empty(), "left: {:?}", shm_of(&id));
    check_finished_as_incomplete(&d);
}

#[test]
fn a_second_run_into_a_busy_folder_is_refused_naming_it_and_its_holder() {
    let d = scratch("robust-same-out").join("run");
    let mut left = Leftovers::default();
    let mut first = start_long_run(&d);
    left.watch_children_of(&d);
    let out = flyloop(&["run", "--set", "run.wingbeats=4", "--out", s(&d)], None);
    let e = stderr(&out);
    assert!(!out.status.success(), "the second run was accepted: {e}");
    assert!(e.contains(s(&d)), "{e}");
    assert!(
        e.contains(&format!("flyloop process {}", first.id())),
        "names the holder: {e}"
    );
    // The first run goes on, alone.
    assert!(first.try_wait().unwrap().is_none());
    let _ = first.kill();
    let _ = first.wait();
    let started = events(&d)
        .iter()
        .filter(|e| e["event"] == "run_started")
        .count();
    assert_eq!(started, 1);
}

#[test]
fn of_four_runs_started_at_once_into_one_folder_exactly_one_runs() {
    let d = scratch("robust-four-at-once").join("run");
    let mut left = Leftovers::default();
    let children: Vec<Child> = (0..4)
        .map(|_| {
            flyloop_cmd(&["run", "--set", "run.wingbeats=10", "--out", s(&d)], None)
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let outs: Vec<Output> = children
        .into_iter()
        .map(|c| c.wait_with_output().unwrap())
        .collect();
    left.watch_children_of(&d);
    let ok = outs.iter().filter(|o| o.status.success()).count();
    assert_eq!(ok, 1, "{:?}", outs.iter().map(stderr).collect::<Vec<_>>());
    for o in outs.iter().filter(|o| !o.status.success()) {
        let e = stderr(o);
        assert!(
            e.contains(s(&d)) && (e.contains("in use") || e.contains("already holds a run")),
            "{e}"
        );
    }
    let m = json(&d.join("manifest.json"));
    assert_eq!(m["complete"], true);
    let ids: Vec<String> = events(&d)
        .iter()
        .filter(|e| e["event"] == "run_started")
        .map(|e| e["run_id"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(ids, vec![m["run_id"].as_str().unwrap().to_string()]);
}

#[test]
fn a_sweep_rerun_with_another_configuration_touches_nothing() {
    let d = scratch("robust-sweep-rerun");
    let f = d.join("two.toml");
    std::fs::write(
        &f,
        "[sweep]\nname = \"two\"\n[base]\nrun.wingbeats = 10\n\
         [[axis]]\npath = \"perturbation.pitch_deg\"\nvalues = [0.0, 10.0]\n",
    )
    .unwrap();
    let out = d.join("out");
    let first = flyloop(&["sweep", s(&f), "--jobs", "1", "--out", s(&out)], None);
    assert!(first.status.success(), "{}", stderr(&first));
    let results = std::fs::read(out.join("results.csv")).unwrap();
    let listing = |dir: &Path| -> Vec<(PathBuf, Vec<u8>)> {
        let mut v = Vec::new();
        let mut stack = vec![dir.to_path_buf()];
        while let Some(p) = stack.pop() {
            for e in std::fs::read_dir(&p).unwrap().flatten() {
                let q = e.path();
                if q.is_dir() {
                    stack.push(q);
                } else {
                    v.push((q.clone(), std::fs::read(&q).unwrap()));
                }
            }
        }
        v.sort();
        v
    };
    let before = listing(&out);
    let again = flyloop(
        &[
            "sweep",
            s(&f),
            "--jobs",
            "1",
            "--out",
            s(&out),
            "--set",
            "run.wingbeats=12",
        ],
        None,
    );
    let e = stderr(&again);
    assert!(!again.status.success(), "the rerun was accepted: {e}");
    assert!(e.contains(s(&out)), "names the folder: {e}");
    assert!(
        e.contains("run.wingbeats: 10 there, 12 now"),
        "says what differs: {e}"
    );
    assert_eq!(listing(&out), before, "a file was touched");
    assert_eq!(std::fs::read(out.join("results.csv")).unwrap(), results);
    // The same configuration still resumes.
    let same = flyloop(&["sweep", s(&f), "--jobs", "1", "--out", s(&out)], None);
    assert!(same.status.success(), "{}", stderr(&same));
    assert_eq!(std::fs::read(out.join("results.csv")).unwrap(), results);
}

/// pid-pitch with a learning rate so large that its Hebbian integral overflows to infinity
/// within a few updates: its snapshots hold a weight that is not finite.
fn overflowing_circuit(dir: &Path) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("circuits/pid-pitch.toml");
    let text = std::fs::read_to_string(src).unwrap();
    let old = "learn = { rule = \"hebbian\", eta = 1.0,";
    assert!(text.contains(old));
    let p = dir.join("pid-pitch-overflowing.toml");
    std::fs::write(
        &p,
        text.replace(old, "learn = { rule = \"hebbian\", eta = 1e308,"),
    )
    .unwrap();
    p
}

#[test]
fn a_circuit_restarts_from_a_snapshot_whose_state_is_not_finite() {
    let d = scratch("robust-nonfinite-snapshot");
    let c = overflowing_circuit(&d);
    let run = d.join("run");
    let cf = format!("circuit.file=\"{}\"", s(&c));
    let mut left = Leftovers::default();
    let out = flyloop(
        &args(
            &[
                "--set",
                &cf,
                "--set",
                "fallback.policy=\"wait\"",
                "--set",
                "restart.circuit=true",
                "--set",
                "restart.backoff_s=0.1",
                // A restarted circuit has time to start on a loaded machine before it would
                // count as hung.
                "--set",
                "fallback.silent_after_s=5",
            ],
            &run,
        ),
        Some("circuit-3:crash-at:60"),
    );
    left.watch_children_of(&run);
    assert!(out.status.success(), "{}", stderr(&out));
    // The circuit wrote a state that is not finite ...
    let snap = run.join("snapshots/circuit-3-interval-59.json");
    assert!(std::fs::read_to_string(&snap).unwrap().contains("null"));
    // ... and its replacement restored it, said what it reset, and flew on.
    let log = std::fs::read_to_string(run.join("logs/flyloop-circuit-4.log")).unwrap();
    assert!(
        log.contains("not finite in the snapshot") && log.contains("plastic weight integral"),
        "{log}"
    );
    assert!(!log.contains("invalid type"), "{log}");
    let restarted_answered = column(&run.join("exchanges.csv"), "source")
        .iter()
        .any(|s| {
            s.strip_prefix("circuit-")
                .is_some_and(|i| !i.starts_with('3'))
        });
    assert!(restarted_answered, "no restarted circuit answered");
    assert_eq!(json(&run.join("manifest.json"))["complete"], true);
}

#[test]
fn a_full_disk_is_named_and_the_run_directory_is_finished() {
    // `/dev/full` fails every write with "No space left on device" (as a full file system
    // does): the sim's last file, `timing.json`, goes there, so the flight itself is written
    // and the write that fails comes at the end. (Mounting a small file system would need
    // privileges CI may not have.)
    if !Path::new("/dev/full").exists() {
        eprintln!("no /dev/full on this machine: skipped");
        return;
    }
    let d = scratch("robust-full-disk").join("run");
    std::fs::create_dir_all(&d).unwrap();
    std::os::unix::fs::symlink("/dev/full", d.join("timing.json")).unwrap();
    let mut left = Leftovers::default();
    let out = flyloop(&["run", "--set", "run.wingbeats=10", "--out", s(&d)], None);
    left.watch_children_of(&d);
    let e = stderr(&out);
    assert!(!out.status.success());
    assert!(
        e.contains("timing.json") && e.contains("No space left on device"),
        "names the file: {e}"
    );
    // What could be finished was: the manifest says the run is incomplete, the summary is
    // drawn from the whole flight.
    let m = json(&d.join("manifest.json"));
    assert_eq!(m["complete"], false);
    assert_eq!(m["finished"], true);
    assert!(events(&d).iter().any(|e| e["event"] == "run_failed"));
    let sum = json(&d.join("summary.json"));
    assert_eq!(sum["complete"], false);
    assert_eq!(sum["wingbeats_simulated"].as_f64(), Some(10.0), "{sum}");
    let id = run_id_of(&d).unwrap();
    assert!(shm_of(&id).is_empty());
}

/// A small file system mounted for the test (root only), unmounted when dropped.
struct SmallDisk(PathBuf);

impl SmallDisk {
    fn mount(at: &Path, size: &str) -> Option<Self> {
        std::fs::create_dir_all(at).ok()?;
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs", s(at)])
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|st| st.success());
        ok.then(|| SmallDisk(at.to_path_buf()))
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_run_on_a_file_system_that_fills_up_names_the_file_and_ends_cleanly() {
    let d = scratch("robust-small-disk");
    let Some(disk) = SmallDisk::mount(&d.join("disk"), "256k") else {
        eprintln!("cannot mount a tmpfs here (not root?): skipped; the /dev/full test covers it");
        return;
    };
    let run = disk.0.join("run");
    let mut left = Leftovers::default();
    let out = flyloop(
        &["run", "--set", "run.wingbeats=200", "--out", s(&run)],
        None,
    );
    left.watch_children_of(&run);
    let e = stderr(&out);
    assert!(!out.status.success());
    assert!(
        e.contains(s(&run)) && e.contains("No space left on device"),
        "names the file: {e}"
    );
    // No process panicked on the full disk (its stderr goes through the launcher).
    assert!(!e.contains("exit status: 101"), "{e}");
    let m = json(&run.join("manifest.json"));
    assert_eq!(m["complete"], false);
    assert!(left.pids.iter().all(|&p| gone(p)));
    let id = run_id_of(&run).unwrap();
    assert!(shm_of(&id).is_empty());
    drop(left);
    drop(disk);
}

#[test]
fn a_run_name_with_a_path_separator_is_refused() {
    let d = scratch("robust-run-name");
    let cwd = d.join("a").join("b");
    std::fs::create_dir_all(&cwd).unwrap();
    let out = flyloop_cmd(
        &[
            "run",
            "--set",
            "run.wingbeats=2",
            "--set",
            "run.name=\"../../elsewhere\"",
        ],
        None,
    )
    .current_dir(&cwd)
    .output()
    .unwrap();
    let e = stderr(&out);
    assert!(!out.status.success(), "accepted: {e}");
    assert!(
        e.contains("run.name") && e.contains("path separator"),
        "{e}"
    );
    // From a/b, `runs/../../elsewhere-...` is a/elsewhere-...
    let escaped: Vec<_> = std::fs::read_dir(d.join("a"))
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("elsewhere"))
        .collect();
    assert!(escaped.is_empty(), "wrote outside runs/: {escaped:?}");
}

/// A run that rejects many commands (out of a mode's limit) says so on stderr once, and once
/// more at the end with the count; every rejection is still a `command_rejected` event. The
/// in-process twin used to print one line per rejected command on the terminal (hundreds in
/// an unstable point of `flyloop bench sweep`).
#[test]
fn rejected_commands_are_one_line_and_a_count_on_stderr_and_every_one_an_event() {
    let d = scratch("robust-rejections").join("run");
    let out = flyloop(
        &[
            "run",
            "--in-process",
            "--set",
            "schedule.delay_wingbeats=4",
            "--out",
            s(&d),
        ],
        None,
    );
    let e = stderr(&out);
    assert!(out.status.success(), "{e}");
    let n = events(&d)
        .iter()
        .filter(|e| e["event"] == "command_rejected")
        .count();
    assert!(n > 5, "{n} rejections: this flight no longer tests it");
    let lines: Vec<&str> = e.lines().filter(|l| l.contains("rejected")).collect();
    assert_eq!(lines.len(), 2, "{e}");
    assert!(lines[0].contains("command for measurement"), "{e}");
    assert!(lines[1].contains(&format!("{n} commands rejected")), "{e}");
}
