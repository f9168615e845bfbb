//! Hot swaps and faults through the real processes: a swap to an identical circuit with its
//! state changes nothing but the segment, a swap to another circuit changes the flight from the
//! boundary on and not before, a failed swap leaves the old circuit in charge, and a killed,
//! hung or misbehaving process never takes the run's data with it.

use flyloop_tests::{bin_dir, events, leftover_shm, read_csv, rundir, scratch, summary};

use std::path::Path;
use std::process::Command;

fn flyloop(args: &[&str], fault: Option<&str>) -> std::process::Output {
    let mut c = Command::new(bin_dir().join("flyloop"));
    c.args(args);
    match fault {
        Some(f) => c.env("FLYLOOP_FAULT", f),
        None => c.env_remove("FLYLOOP_FAULT"),
    };
    c.output().expect("start flyloop")
}

fn ok(args: &[&str], fault: Option<&str>) {
    let out = flyloop(args, fault);
    assert!(
        out.status.success(),
        "flyloop {} failed:\n{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Shared-memory files this run left behind.
fn leftovers(run_dir: &Path) -> Vec<String> {
    let m = rundir::read_json(&run_dir.join(rundir::MANIFEST)).unwrap();
    let prefix = format!("flyloop_{}_", m["run_id"].as_str().unwrap());
    leftover_shm()
        .into_iter()
        .filter(|f| f.starts_with(&prefix))
        .collect()
}

fn has_event(ev: &[serde_json::Value], name: &str) -> bool {
    ev.iter().any(|e| e["event"] == name)
}

/// The columns of a CSV without the named ones, as text lines.
fn without(path: &Path, drop: &[&str]) -> Vec<String> {
    let (h, rows) = read_csv(path);
    let keep: Vec<usize> = (0..h.len())
        .filter(|i| !drop.contains(&h[*i].as_str()))
        .collect();
    rows.iter()
        .map(|r| {
            keep.iter()
                .map(|i| r[*i].as_str())
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect()
}

fn column(path: &Path, name: &str) -> Vec<String> {
    let (h, rows) = read_csv(path);
    let c = h
        .iter()
        .position(|x| x == name)
        .unwrap_or_else(|| panic!("no column {name}"));
    rows.iter().map(|r| r[c].clone()).collect()
}

const SHORT: [&str; 6] = [
    "--set",
    "run.wingbeats=80",
    "--set",
    "circuit.file=pid-pitch",
    "--set",
    "fallback.silent_after_s=0.5",
];

fn args<'a>(extra: &[&'a str], out: &'a Path) -> Vec<&'a str> {
    let mut v = vec!["run"];
    v.extend(SHORT);
    v.extend(extra);
    v.push("--out");
    v.push(out.to_str().unwrap());
    v
}

#[test]
fn identical_swap_with_inherited_state_changes_nothing_but_the_segment() {
    let d = scratch("swap-identical");
    let (a, b) = (d.join("plain"), d.join("swapped"));
    ok(&args(&[], &a), None);
    ok(
        &args(
            &[
                "--swap-at-wingbeat",
                "40",
                "--swap-circuit",
                "pid-pitch",
                "--inherit-state",
            ],
            &b,
        ),
        None,
    );
    assert_eq!(
        without(&a.join("timeseries.csv"), &["segment"]),
        without(&b.join("timeseries.csv"), &["segment"])
    );
    assert_eq!(
        without(&a.join("exchanges.csv"), &["segment", "source"]),
        without(&b.join("exchanges.csv"), &["segment", "source"])
    );
    let seg = column(&b.join("timeseries.csv"), "segment");
    assert_eq!(seg.first().map(String::as_str), Some("0"));
    assert_eq!(
        seg.last().map(String::as_str),
        Some("1"),
        "the swap starts segment 1"
    );
    let ev = events(&b);
    assert!(
        has_event(&ev, "handed_over") && has_event(&ev, "took_over") && has_event(&ev, "swap_done"),
        "{ev:?}"
    );
    assert!(leftovers(&b).is_empty());
}

#[test]
fn a_swap_to_another_circuit_changes_the_flight_from_the_boundary_on_and_not_before() {
    let d = scratch("swap-other");
    let (a, b) = (d.join("plain"), d.join("swapped"));
    let fine = ["--set", "output.samples_per_wingbeat=100"];
    ok(&args(&fine, &a), None);
    let mut sw = fine.to_vec();
    sw.extend([
        "--swap-at-wingbeat",
        "30",
        "--swap-circuit",
        "pd-time-delayed",
    ]);
    ok(&args(&sw, &b), None);
    // The first command of the new circuit answers the first measurement of wingbeat 30 and
    // acts half a wingbeat later (the default delay): step 3050.
    let sources = column(&b.join("exchanges.csv"), "source");
    let steps = column(&b.join("exchanges.csv"), "applied_step");
    let first_new = sources
        .iter()
        .position(|s| s != "circuit-3")
        .expect("the new circuit answered");
    let boundary: u64 = steps[first_new].parse().unwrap();
    assert_eq!(boundary, 3050);
    let (ta, tb) = (
        without(&a.join("timeseries.csv"), &["segment"]),
        without(&b.join("timeseries.csv"), &["segment"]),
    );
    let first_diff = ta
        .iter()
        .zip(&tb)
        .position(|(x, y)| x != y)
        .expect("another circuit flies differently");
    let step_of = |line: &str| line.split(',').next().unwrap().parse::<u64>().unwrap();
    // The blend starts at the boundary with zero slope: the state first differs one step later.
    assert_eq!(step_of(&ta[first_diff]), boundary + 1);
}

#[test]
fn a_successor_that_dies_leaves_the_old_circuit_in_charge_and_says_so() {
    let d = scratch("swap-fails").join("run");
    ok(
        &args(
            &[
                "--swap-at-wingbeat",
                "30",
                "--swap-circuit",
                "pid-pitch",
                "--swap-binary",
                "/bin/false",
            ],
            &d,
        ),
        None,
    );
    let ev = events(&d);
    assert!(has_event(&ev, "swap_failed"), "{ev:?}");
    assert!(!has_event(&ev, "took_over"));
    assert!(column(&d.join("exchanges.csv"), "source")
        .iter()
        .all(|s| s == "circuit-3"));
    assert_eq!(summary(&d)["recovered"], true);
}

/// Kills the circuit at wingbeat 30 (interval 60) of 80 under `policy`, with or without a
/// restart, and checks what the run kept.
fn circuit_killed(policy: &str, restart: bool) {
    let d = scratch(&format!("kill-circuit-{policy}-{restart}")).join("run");
    let p = format!("fallback.policy=\"{policy}\"");
    let r = format!("restart.circuit={restart}");
    let out = flyloop(
        &args(&["--set", &p, "--set", &r], &d),
        Some("circuit-3:crash-at:60"),
    );
    let ev = events(&d);
    assert!(
        ev.iter()
            .any(|e| e["event"] == "process_failed" && e["instance"] == 3),
        "{ev:?}"
    );
    let manifest: serde_json::Value = rundir::read_json(&d.join(rundir::MANIFEST)).unwrap();
    let sources = column(&d.join("exchanges.csv"), "source");
    if policy == "wait" && !restart {
        // Nothing can answer: the run stops, says why, and keeps what it wrote.
        assert!(!out.status.success());
        assert_eq!(manifest["complete"], false);
        assert!(String::from_utf8_lossy(&out.stderr).contains("no restart is allowed"));
        // One measurement a wingbeat: the 30 before the crash are logged.
        assert!(sources.len() >= 29, "{}", sources.len());
    } else if !restart {
        // Lost for good, the flight flies on under the fallback to its end, and the run fails
        // naming the circuit and what happened (issue 32, item 6: it ended 0, `complete: true`
        // and silent).
        let e = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{e}");
        let last = e.lines().last().unwrap_or_default();
        assert!(
            last.starts_with("flyloop: error: run failed: the circuit process flyloop-circuit")
                && last.contains("ended with")
                && last.contains(&format!("fallback.policy = \"{policy}\"")),
            "{e}"
        );
        assert_eq!(manifest["complete"], false);
        let steps = column(&d.join("timeseries.csv"), "step");
        assert_eq!(
            steps.last().map(String::as_str),
            Some("8000"),
            "the flight went on to the end"
        );
        let label = format!("fallback-{policy}");
        assert!(
            sources.contains(&label),
            "{label} expected in {:?}",
            &sources[55..]
        );
    } else {
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(manifest["complete"], true);
        let steps = column(&d.join("timeseries.csv"), "step");
        assert_eq!(
            steps.last().map(String::as_str),
            Some("8000"),
            "the flight went on to the end"
        );
        if restart {
            assert!(has_event(&ev, "restart_scheduled"), "{ev:?}");
            if policy == "wait" {
                // The sim waited for the replacement, which took over with the old state.
                assert!(has_event(&ev, "process_restarted"), "{ev:?}");
                assert!(
                    sources.iter().any(|s| s.starts_with("circuit-4")),
                    "the restarted circuit answered"
                );
                assert!(!sources.iter().any(|s| s.starts_with("fallback")));
                assert_eq!(summary(&d)["stayed_upright"], true);
            }
            // Under hold and open-loop the sim does not wait: in lockstep it may reach the end
            // of the run before the replacement has even started (simulated time runs far
            // faster than a process starts), so whether the replacement answered depends on the
            // machine; the fallback covers the gap either way.
        }
    }
    assert!(leftovers(&d).is_empty(), "{:?}", leftovers(&d));
}

#[test]
fn circuit_killed_mid_flight_under_hold_with_and_without_restart() {
    circuit_killed("hold", false);
    circuit_killed("hold", true);
}

#[test]
fn circuit_killed_mid_flight_under_open_loop_with_and_without_restart() {
    circuit_killed("open-loop", false);
    circuit_killed("open-loop", true);
}

#[test]
fn circuit_killed_mid_flight_under_wait_with_and_without_restart() {
    circuit_killed("wait", false);
    circuit_killed("wait", true);
}

/// The sensors die at wingbeat 30 of a wall-clock run (paced 10x slower than life, so the
/// restart happens mid-flight): the launcher restarts them, they measure again, the circuit
/// answers again, and the flight goes on to the end.
#[test]
fn sensors_killed_mid_flight_are_restarted_and_the_flight_goes_on() {
    let d = scratch("kill-sensors").join("run");
    ok(
        &args(
            &[
                "--set",
                "restart.sensors=true",
                "--set",
                "clock.mode=wall",
                "--set",
                "clock.slowdown=10",
            ],
            &d,
        ),
        Some("sensors-2:crash-at:60"),
    );
    let ev = events(&d);
    assert!(
        ev.iter()
            .any(|e| e["event"] == "process_failed" && e["instance"] == 2),
        "{ev:?}"
    );
    assert!(has_event(&ev, "process_restarted"), "{ev:?}");
    let measured: Vec<u64> = column(&d.join("exchanges.csv"), "measurement")
        .iter()
        .map(|m| m.parse().unwrap())
        .collect();
    assert!(
        measured.iter().any(|m| *m > 40),
        "the restarted sensors measured again: {measured:?}"
    );
    assert_eq!(
        column(&d.join("timeseries.csv"), "step")
            .last()
            .map(String::as_str),
        Some("8000")
    );
    assert!(leftovers(&d).is_empty());
}

#[test]
fn a_killed_sim_leaves_a_clearly_incomplete_run_directory() {
    let d = scratch("kill-sim").join("run");
    let out = flyloop(&args(&[], &d), Some("sim-1:crash-at:60"));
    assert!(!out.status.success());
    let manifest: serde_json::Value = rundir::read_json(&d.join(rundir::MANIFEST)).unwrap();
    assert_eq!(manifest["complete"], false);
    let s = summary(&d);
    assert_eq!(s["complete"], false);
    // Everything up to the crash is there: 30 wingbeats at 20 rows each.
    let rows = column(&d.join("timeseries.csv"), "step").len();
    assert!(rows >= 20 * 29, "{rows} rows");
    assert!(leftovers(&d).is_empty(), "{:?}", leftovers(&d));
}

#[test]
fn a_hung_circuit_is_found_and_replaced_by_the_fallback() {
    let d = scratch("hang").join("run");
    // The fallback flies the flight to its end, and the run fails saying the circuit stopped
    // answering (issue 32, items 5 and 6: it ended 0 and silent).
    let out = flyloop(&args(&[], &d), Some("circuit-3:hang-at:60"));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{e}");
    let last = e.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("flyloop: error: run failed: the circuit process flyloop-circuit")
            && last.contains("stopped answering")
            && last.contains("fallback.policy = \"hold\""),
        "{e}"
    );
    let ev = events(&d);
    let sources = column(&d.join("exchanges.csv"), "source");
    // Found where it happened: the first command the hung circuit owed (measurement 30, at
    // wingbeat 30) is the first held one, after about the silence limit of 0.5 s wall time,
    // not at the end of the run.
    let first_hold = sources
        .iter()
        .position(|s| s == "fallback-hold")
        .expect("the hold took over");
    assert_eq!(first_hold, 30);
    let silent = ev
        .iter()
        .find(|e| e["event"] == "peer_silent" || e["event"] == "process_hung")
        .expect("the hang is logged");
    assert!(silent["silent_s"].as_f64().unwrap() < 5.0, "{silent}");
    assert!(leftovers(&d).is_empty());
}

#[test]
fn a_command_that_is_not_finite_is_rejected_and_logged() {
    let d = scratch("nan").join("run");
    ok(&args(&[], &d), Some("circuit-3:nan-at:60"));
    let ev = events(&d);
    assert!(has_event(&ev, "command_rejected"), "{ev:?}");
    let sources = column(&d.join("exchanges.csv"), "source");
    assert!(sources.iter().any(|s| s == "circuit-3-rejected"));
    let cmd = column(&d.join("exchanges.csv"), "cmd_stroke_offset");
    assert!(cmd.iter().all(|c| c.parse::<f64>().unwrap().is_finite()));
    assert_eq!(summary(&d)["stayed_upright"], true);
}

#[test]
fn a_live_swap_from_another_command_during_a_wall_clock_run() {
    let d = scratch("live-swap").join("run");
    // 60 wingbeats at 20x slower than life: about 5 s of wall time.
    let mut run = Command::new(bin_dir().join("flyloop"));
    run.args([
        "run",
        "--set",
        "run.wingbeats=60",
        "--set",
        "circuit.file=pid-pitch",
        "--set",
        "clock.mode=wall",
        "--set",
        "clock.slowdown=20",
        "--out",
    ])
    .arg(&d)
    .env_remove("FLYLOOP_FAULT")
    .stdout(std::process::Stdio::null())
    .stderr(std::process::Stdio::null());
    let mut child = run.spawn().unwrap();
    let t0 = std::time::Instant::now();
    while !d.join("requests").is_dir() {
        assert!(t0.elapsed().as_secs() < 60, "the run never started");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(500));
    let out = Command::new(bin_dir().join("flyloop"))
        .args(["swap"])
        .arg(&d)
        .args(["--circuit", "pid-pitch", "--inherit-state"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "flyloop swap: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(child.wait().unwrap().success());
    let ev = events(&d);
    assert!(
        has_event(&ev, "swap_done") && has_event(&ev, "took_over"),
        "{ev:?}"
    );
    let seg = column(&d.join("timeseries.csv"), "segment");
    assert_eq!(seg.last().map(String::as_str), Some("1"));
    assert!(column(&d.join("exchanges.csv"), "source")
        .iter()
        .any(|s| s == "circuit-4"));
    assert_eq!(summary(&d)["stayed_upright"], true);
    assert!(leftovers(&d).is_empty());
}
