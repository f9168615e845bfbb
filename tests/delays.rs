//! Every delay a scenario names is the delay flown (docs/design.md §2): through the three
//! processes, from zero up, at sensing times on and off the exchange boundaries, and the
//! in-process twin the same bytes.
//!
//! Before the schedule added exchange boundaries, a command could not act before the next
//! regular boundary after its sample: at Ts = 1 the delays 0, 0.125, 0.25 and 0.375 were all
//! raised to 0.5 and flew one flight (these tests failed there: the five runs were two).

use flyloop_tests::{read_csv, run_ok, scratch, summary};
use protocol::schedule::{Schedule, ScheduleConfig};
use std::path::{Path, PathBuf};

const WINGBEATS: u64 = 16;

fn fly(dir: &Path, ts: f64, td: f64, phase: f64, in_process: bool) -> PathBuf {
    let out = dir.join(format!(
        "ts{ts}-td{td}-ph{phase}{}",
        if in_process { "-ip" } else { "" }
    ));
    let sets = [
        format!("run.wingbeats={WINGBEATS}"),
        format!("schedule.sensing_interval_wingbeats={ts}"),
        format!("schedule.delay_wingbeats={td}"),
        format!("schedule.sensing_phase_wingbeats={phase}"),
    ];
    let mut args = vec!["run".to_string()];
    for s in &sets {
        args.push("--set".into());
        args.push(s.clone());
    }
    if in_process {
        args.push("--in-process".into());
    }
    args.push("--out".into());
    args.push(out.to_string_lossy().into_owned());
    run_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    out
}

fn schedule(ts: f64, td: f64, phase: f64) -> Schedule {
    Schedule::new(&ScheduleConfig {
        sensing_interval_wingbeats: ts,
        delay_wingbeats: td,
        sensing_phase_wingbeats: phase,
        ..Default::default()
    })
    .unwrap()
}

/// Every row of `exchanges.csv` acts at the step `t_s + Td` asks for, not raised, and the
/// applied delay is the requested one to within the step it is rounded up to.
fn check_every_delay_is_flown(run: &Path, ts: f64, td: f64, phase: f64) -> usize {
    let sched = schedule(ts, td, phase);
    let (h, rows) = read_csv(&run.join("exchanges.csv"));
    let col = |n: &str| h.iter().position(|x| x == n).unwrap();
    let step_wb = 1.0 / sched.steps_per_wingbeat() as f64;
    assert!(!rows.is_empty(), "{}", run.display());
    for r in &rows {
        let m: u64 = r[col("measurement")].parse().unwrap();
        let requested: f64 = r[col("requested_delay_wb")].parse().unwrap();
        let applied: f64 = r[col("applied_delay_wb")].parse().unwrap();
        let step: u64 = r[col("applied_step")].parse().unwrap();
        let sample: u64 = r[col("sample_step")].parse().unwrap();
        let what = format!("{}: measurement {m}", run.display());
        assert_eq!(r[col("raised")], "0", "{what}");
        assert_eq!(step, sched.action(m).requested_step, "{what}");
        assert!(
            (requested - td).abs() < 1e-9,
            "{what}: requested {requested}"
        );
        assert!(
            applied >= requested - 1e-9 && applied < requested + step_wb,
            "{what}: applied {applied}, requested {requested}"
        );
        assert!(step >= sample, "{what}");
    }
    let s = summary(run);
    assert_eq!(s["delay_raised"]["measurements"], 0, "{s}");
    assert_eq!(s["delay_raised_measurements"], 0, "{s}");
    rows.len()
}

/// Five delays below and at one interval are five flights, each flying its own delay.
fn five_delays_are_five_flights(ts: f64, phase: f64, tag: &str) {
    let d = scratch(tag);
    let delays = [0.0, 0.125, 0.25, 0.375, 0.5];
    let runs: Vec<PathBuf> = delays
        .iter()
        .map(|&td| fly(&d, ts, td, phase, false))
        .collect();
    for (run, &td) in runs.iter().zip(&delays) {
        check_every_delay_is_flown(run, ts, td, phase);
    }
    let series: Vec<Vec<u8>> = runs
        .iter()
        .map(|r| std::fs::read(r.join("timeseries.csv")).unwrap())
        .collect();
    for i in 0..series.len() {
        for j in i + 1..series.len() {
            assert!(
                series[i] != series[j],
                "Ts {ts}, phase {phase}: Td {} and Td {} flew the same flight",
                delays[i],
                delays[j]
            );
        }
    }
}

#[test]
fn at_ts_1_five_delays_below_and_at_an_interval_are_five_flights() {
    five_delays_are_five_flights(1.0, 0.0, "delays-ts1");
}

#[test]
fn at_ts_1_0625_five_delays_are_five_flights() {
    five_delays_are_five_flights(1.0625, 0.0, "delays-ts10625");
}

#[test]
fn at_a_sensing_phase_of_0_3_five_delays_are_five_flights() {
    five_delays_are_five_flights(1.0, 0.3, "delays-phase03");
}

/// Td = 0: every command acts at its own sensing time (the step of its sample), in lockstep,
/// and the in-process twin writes the same bytes as the three processes.
#[test]
fn a_delay_of_zero_acts_at_the_sensing_time_and_the_twin_agrees() {
    let d = scratch("delay-zero");
    for (ts, phase) in [(1.0, 0.0), (0.5, 0.25), (0.75, 0.0)] {
        let mp = fly(&d, ts, 0.0, phase, false);
        let ip = fly(&d, ts, 0.0, phase, true);
        let n = check_every_delay_is_flown(&mp, ts, 0.0, phase);
        assert!(n as f64 >= (WINGBEATS as f64 - 1.0) / ts, "{n} rows");
        let (h, rows) = read_csv(&mp.join("exchanges.csv"));
        let col = |c: &str| h.iter().position(|x| x == c).unwrap();
        for r in &rows {
            // Samples on whole steps here: the command acts at the sample's own step.
            assert_eq!(r[col("applied_step")], r[col("sample_step")], "{r:?}");
            assert_eq!(r[col("applied_delay_wb")].parse::<f64>().unwrap(), 0.0);
        }
        for f in ["timeseries.csv", "exchanges.csv"] {
            assert!(
                std::fs::read(mp.join(f)).unwrap() == std::fs::read(ip.join(f)).unwrap(),
                "Ts {ts} phase {phase}: {f} differs between the processes and the twin"
            );
        }
    }
}
