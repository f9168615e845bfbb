//! The co-simulation through the real executables: it completes, it is deterministic
//! (multi-process equals in-process bit for bit), runs do not cross-talk, and the delay really
//! is the schedule's.

use flyloop_tests::{read_csv, run_err, run_ok, scratch, summary};
use protocol::schedule::{Schedule, ScheduleConfig};
use std::path::Path;

fn same_bytes(a: &Path, b: &Path, file: &str) {
    let x = std::fs::read(a.join(file)).unwrap();
    let y = std::fs::read(b.join(file)).unwrap();
    assert!(!x.is_empty());
    assert!(
        x == y,
        "{file} differs between {} and {}",
        a.display(),
        b.display()
    );
}

#[test]
fn default_scenario_multi_process_equals_in_process_and_itself() {
    let d = scratch("determinism");
    let (mp1, mp2, ip) = (d.join("mp1"), d.join("mp2"), d.join("ip"));
    let short = "run.wingbeats=60";
    run_ok(&["run", "--set", short, "--out", mp1.to_str().unwrap()]);
    run_ok(&["run", "--set", short, "--out", mp2.to_str().unwrap()]);
    run_ok(&[
        "run",
        "--set",
        short,
        "--in-process",
        "--out",
        ip.to_str().unwrap(),
    ]);
    for f in ["timeseries.csv", "exchanges.csv"] {
        same_bytes(&mp1, &ip, f);
        same_bytes(&mp1, &mp2, f);
    }
    for f in [
        "scenario.toml",
        "manifest.json",
        "events.jsonl",
        "summary.json",
        "plot.png",
        "plot.svg",
    ] {
        assert!(mp1.join(f).is_file(), "{f} missing");
    }
    let (_, rows) = read_csv(&mp1.join("exchanges.csv"));
    assert!(
        rows.len() >= 59,
        "one exchange row per measurement, got {}",
        rows.len()
    );
}

#[test]
fn concurrent_runs_with_different_settings_equal_each_run_alone() {
    let d = scratch("concurrent");
    let a = ["run.wingbeats=40", "schedule.delay_wingbeats=0.5"];
    let b = ["run.wingbeats=40", "schedule.delay_wingbeats=1.5"];
    let args = |sets: &[&str; 2], out: &Path| -> Vec<String> {
        let mut v = vec!["run".to_string()];
        for s in sets {
            v.push("--set".into());
            v.push(s.to_string());
        }
        v.push("--out".into());
        v.push(out.to_string_lossy().into_owned());
        v
    };
    // Both started before either is waited for: they run at the same time.
    let start = |sets: &[&str; 2], out: &Path| {
        std::process::Command::new(flyloop_tests::bin_dir().join("flyloop"))
            .args(args(sets, out))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap()
    };
    let mut ca = start(&a, &d.join("a_conc"));
    let mut cb = start(&b, &d.join("b_conc"));
    assert!(ca.wait().unwrap().success());
    assert!(cb.wait().unwrap().success());
    let _ = std::process::Command::new(flyloop_tests::bin_dir().join("flyloop"))
        .args(args(&a, &d.join("a_alone")))
        .output()
        .unwrap();
    let _ = std::process::Command::new(flyloop_tests::bin_dir().join("flyloop"))
        .args(args(&b, &d.join("b_alone")))
        .output()
        .unwrap();
    same_bytes(&d.join("a_conc"), &d.join("a_alone"), "timeseries.csv");
    same_bytes(&d.join("b_conc"), &d.join("b_alone"), "timeseries.csv");
    let ta = std::fs::read(d.join("a_alone/timeseries.csv")).unwrap();
    let tb = std::fs::read(d.join("b_alone/timeseries.csv")).unwrap();
    assert!(ta != tb, "different delays must give different flights");
}

/// Runs a quiet hover with and without a torque pulse; the wing angles (prescribed relative to
/// the body, changed only by commands) must agree up to the step at which the first command
/// that saw the pulse acts, and differ right after.
fn first_reaction_step(ts: f64, td: f64, name: &str) -> (u64, u64, bool) {
    let d = scratch(name);
    let common = [
        "run.wingbeats=14".to_string(),
        "perturbation.pitch_deg=0".to_string(),
        format!("schedule.sensing_interval_wingbeats={ts}"),
        format!("schedule.delay_wingbeats={td}"),
        "output.samples_per_wingbeat=100".to_string(),
    ];
    let pulse = "perturbation.pulse={start_wingbeats=6.0333, duration_wingbeats=0.5, torque_body_nm=[0.0, 2e-10, 0.0]}";
    let mut a: Vec<String> = vec!["run".into()];
    for s in &common {
        a.push("--set".into());
        a.push(s.clone());
    }
    let mut b = a.clone();
    b.push("--set".into());
    b.push(pulse.into());
    a.push("--out".into());
    a.push(d.join("quiet").to_string_lossy().into_owned());
    b.push("--out".into());
    b.push(d.join("pulsed").to_string_lossy().into_owned());
    run_ok(&a.iter().map(String::as_str).collect::<Vec<_>>());
    run_ok(&b.iter().map(String::as_str).collect::<Vec<_>>());
    let (h, qa) = read_csv(&d.join("quiet/timeseries.csv"));
    let (_, qb) = read_csv(&d.join("pulsed/timeseries.csv"));
    let c = h.iter().position(|x| x == "stroke_r_rad").unwrap();
    let first_diff = qa
        .iter()
        .zip(&qb)
        .find(|(x, y)| x[c..] != y[c..])
        .map(|(x, _)| x[0].parse::<u64>().unwrap())
        .expect("the pulse must change the wingstroke");
    // The schedule's answer: the first measurement whose sample is at or after the pulse start.
    let sched = Schedule::new(&ScheduleConfig {
        sensing_interval_wingbeats: ts,
        delay_wingbeats: td,
        ..Default::default()
    })
    .unwrap();
    // The pulse starts a third into step 603, so the state at step 603 is untouched and the
    // first sample that feels it is that of step 604.
    let pulse_step = 604;
    let m = (0..)
        .find(|&m| sched.request(m).sample_step >= pulse_step)
        .unwrap();
    let action = sched.action(m);
    // The exchange log says the same.
    let (eh, ex) = read_csv(&d.join("pulsed/exchanges.csv"));
    let col = |n: &str| eh.iter().position(|x| x == n).unwrap();
    let row = ex
        .iter()
        .find(|r| r[col("measurement")] == m.to_string())
        .unwrap();
    assert_eq!(row[col("applied_step")], action.step.to_string());
    assert_eq!(row[col("raised")], (action.raised as u8).to_string());
    (first_diff, action.step, action.raised)
}

#[test]
fn delay_inside_an_interval_acts_at_ts_plus_td() {
    let (first, step, raised) = first_reaction_step(0.7, 0.4, "delay-inside");
    assert!(!raised);
    // The blend starts at the action step with zero slope: the first changed sample is the next.
    assert_eq!(first, step + 1);
}

#[test]
fn delay_of_exactly_one_interval_acts_at_the_next_boundary_but_one() {
    let (first, step, raised) = first_reaction_step(0.5, 0.5, "delay-one");
    assert!(!raised);
    assert_eq!(step % 50, 0);
    assert_eq!(first, step + 1);
}

/// A delay shorter than the wait for the next regular boundary acts at `t_s + Td` too (it was
/// raised to the boundary, step 50 after the sample, before the schedule added boundaries).
#[test]
fn a_delay_shorter_than_an_interval_acts_at_ts_plus_td() {
    let (first, step, raised) = first_reaction_step(1.0, 0.1, "delay-short");
    assert!(!raised);
    assert_eq!(step % 100, 10);
    assert_eq!(first, step + 1);
}

#[test]
fn closed_loop_pd_holds_hover_after_a_30_degree_pitch_perturbation() {
    let d = scratch("pd-hover").join("run");
    run_ok(&["run", "--out", d.to_str().unwrap()]);
    let s = summary(&d);
    assert_eq!(s["recovered"], true, "{s}");
    assert_eq!(s["stayed_upright"], true, "{s}");
    assert!(s["wingbeats_simulated"].as_f64().unwrap() >= 200.0);
    assert!(s["rms_pitch_error_deg"].as_f64().unwrap() < 5.0, "{s}");
}

#[test]
fn bad_scenario_values_are_refused_naming_the_field() {
    let e = run_err(&[
        "run",
        "--set",
        "schedule.delay_wingbeats=-1",
        "--in-process",
    ]);
    assert!(e.contains("schedule.delay_wingbeats"), "{e}");
    let e = run_err(&[
        "run",
        "--set",
        "schedule.exchanges_per_wingbeat=3",
        "--in-process",
    ]);
    assert!(
        e.contains("exchanges_per_wingbeat") && e.contains("1, 2, 4 or 8"),
        "{e}"
    );
    let e = run_err(&["run", "--set", "schedule.sensing_intervall_wingbeats=1"]);
    assert!(e.contains("sensing_intervall_wingbeats"), "{e}");
    let e = run_err(&["validate", "/nonexistent/scenario.toml"]);
    assert!(e.contains("/nonexistent/scenario.toml"), "{e}");
    let e = run_err(&["run", "--set", "fly.hover_start=rest", "--in-process"]);
    assert!(
        e.contains("fly.hover_start")
            && e.contains("periodic-orbit")
            && e.contains("held-body-mean"),
        "{e}"
    );
}

#[test]
fn a_run_leaves_no_shared_memory_files() {
    let d = scratch("cleanup").join("run");
    run_ok(&[
        "run",
        "--set",
        "run.wingbeats=10",
        "--out",
        d.to_str().unwrap(),
    ]);
    let events = std::fs::read_to_string(d.join("events.jsonl")).unwrap();
    assert!(!events.contains("leftover_files"), "{events}");
    assert!(events.contains("run_finished"));
}

#[test]
fn wall_clock_mode_measures_latency_and_lockstep_keeps_the_configured_delay() {
    let d = scratch("wall");
    let sets = [
        "run.wingbeats=10",
        "schedule.delay_wingbeats=0.5",
        "clock.slowdown=20",
    ];
    let mut wall = vec!["run", "--set", "clock.mode=wall"];
    let mut lock = vec!["run"];
    for s in &sets {
        wall.extend(["--set", s]);
        lock.extend(["--set", s]);
    }
    let (wd, ld) = (d.join("wall"), d.join("lock"));
    wall.extend(["--out", wd.to_str().unwrap()]);
    lock.extend(["--out", ld.to_str().unwrap()]);
    run_ok(&wall);
    run_ok(&lock);
    let (h, rows) = read_csv(&wd.join("exchanges.csv"));
    let col = |n: &str| h.iter().position(|x| x == n).unwrap();
    assert!(rows.len() >= 9);
    let mut late = 0;
    for r in &rows {
        let latency: f64 = r[col("latency_wall_s")]
            .parse()
            .expect("every wall-mode command has a latency");
        let delay: f64 = r[col("applied_delay_wb")].parse().unwrap();
        // A command acts when it arrives: after its sample was published (the exchange that
        // publishes a sample on a boundary ends there), so never before its sensing time.
        assert!(delay >= 0.0, "{delay}");
        assert!(latency > 0.0, "{latency}");
        // Later than asked is `raised`; samples on whole steps here, so exactly when the
        // applied delay exceeds the requested one.
        let raised = r[col("raised")] == "1";
        assert_eq!(raised, delay > 0.5 + 1e-12, "{r:?}");
        late += raised as u64;
    }
    // The summary counts the commands that arrived later than asked.
    let s = summary(&wd);
    assert_eq!(
        s["delay_raised"]["measurements"].as_u64(),
        Some(late),
        "{s}"
    );
    assert_eq!(s["delay_raised_measurements"].as_u64(), Some(late), "{s}");
    assert!(
        s["latency"]["sensing_to_arrival_wall_ms"]["p50"]
            .as_f64()
            .unwrap()
            > 0.0,
        "{s}"
    );
    let (h, rows) = read_csv(&ld.join("exchanges.csv"));
    let col = |n: &str| h.iter().position(|x| x == n).unwrap();
    for r in &rows {
        assert_eq!(r[col("applied_delay_wb")].parse::<f64>().unwrap(), 0.5);
        assert_eq!(r[col("latency_wall_s")], "");
    }
    assert!(summary(&ld).get("latency").is_none());
}
