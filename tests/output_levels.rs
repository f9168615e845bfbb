//! Output levels through the real executables: `summary.json` is the same bytes at every
//! `output.level`, multi-process and in-process, for the default scenario, the halteres and a
//! gusty flight with a delay shorter than an exchange interval; each level writes its files and no others; a single run
//! without a level writes today's whole run directory; and in a sweep the points resolve to
//! `summary` unless the sweep file or `--keep-runs` says otherwise, resume at any level, and
//! give the same `results.csv` bytes whatever the levels.

use flyloop_tests::{read_csv, run_err, run_ok, rundir, scratch, summary};
use std::path::{Path, PathBuf};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The files and folders of a run directory, sorted (the lock file left out).
fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != rundir::LOCK)
        .collect();
    v.sort();
    v
}

/// Flies `sets` (plus `output.level = level` when given) into `dir`.
fn fly(dir: &Path, sets: &[&str], level: Option<&str>, in_process: bool) {
    let mut args = vec!["run".to_string(), "--out".into(), s(dir).into()];
    if in_process {
        args.push("--in-process".into());
    }
    let lv = level.map(|l| format!("output.level=\"{l}\""));
    for x in sets.iter().copied().chain(lv.as_deref()) {
        args.push("--set".into());
        args.push(x.into());
    }
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    run_ok(&a);
}

/// Files beside `summary.json` at every level; the CSV files (each with its column dictionary,
/// `*.columns.json`) from `series` on, the plots
/// only at `full`; multi-process runs also have `logs/` and `requests/`.
fn expected_files(level: &str, multi: bool) -> Vec<String> {
    let mut v = vec![
        rundir::EVENTS,
        rundir::MANIFEST,
        rundir::SCENARIO,
        rundir::SIM_INFO,
        rundir::SUMMARY,
        rundir::TIMING,
    ];
    if level != "summary" {
        v.extend([
            rundir::TIMESERIES,
            rundir::EXCHANGES,
            rundir::TIMESERIES_COLUMNS,
            rundir::EXCHANGES_COLUMNS,
        ]);
    }
    if level == "full" {
        v.extend(["plot.png", "plot.svg"]);
    }
    if multi {
        // The processes' stderr, and the folder live swaps are requested through.
        v.extend([rundir::LOGS, "requests"]);
    }
    let mut v: Vec<String> = v.into_iter().map(String::from).collect();
    v.sort();
    v
}

/// The files of a sweep point flown through a worker trio: a run's, less the live-swap
/// request folder (a trio point takes no live swaps).
fn trio_point_files(level: &str) -> Vec<String> {
    let mut v = expected_files(level, true);
    v.retain(|f| f != "requests");
    v
}

#[test]
fn every_level_gives_the_same_summary_bytes_multi_process_and_in_process() {
    let d = scratch("output-levels");
    let scenarios: [(&str, &[&str]); 3] = [
        ("default", &["run.wingbeats=16"]),
        ("halteres", &["run.wingbeats=16", "sensors.kind=halteres"]),
        (
            "gusty",
            &[
                "run.wingbeats=16",
                "perturbation.pitch_deg=10",
                "perturbation.roll_deg=5",
                "gusts.seed=3",
                "gusts.rate_per_wingbeat=0.5",
                "gusts.torque_sd_body_nm=[1e-9, 2e-9, 1e-9]",
                "gusts.force_sd_body_n=[1e-6, 0.0, 1e-6]",
                // Shorter than the wait for the next exchange: exchanges added by the schedule,
                // and the applied delays (read from the exchange log) in the summary.
                "schedule.delay_wingbeats=0.1",
            ],
        ),
    ];
    for (name, sets) in scenarios {
        let mut reference: Option<Vec<u8>> = None;
        for in_process in [false, true] {
            for level in ["full", "series", "summary"] {
                let mode = if in_process { "ip" } else { "mp" };
                let dir = d.join(format!("{name}-{mode}-{level}"));
                fly(&dir, sets, Some(level), in_process);
                let bytes = std::fs::read(dir.join(rundir::SUMMARY)).unwrap();
                match &reference {
                    None => reference = Some(bytes),
                    Some(r) => assert!(
                        *r == bytes,
                        "{name}: summary.json at {level} ({mode}) differs from full (multi-process):\n{}\n---\n{}",
                        String::from_utf8_lossy(r),
                        String::from_utf8_lossy(&bytes)
                    ),
                }
                assert_eq!(
                    files(&dir),
                    expected_files(level, !in_process),
                    "{name}: the files at {level} ({mode})"
                );
            }
        }
        let sum: serde_json::Value = serde_json::from_slice(&reference.unwrap()).unwrap();
        assert_eq!(sum["complete"], true, "{name}: {sum}");
        if name == "gusty" {
            // The summary compared read the exchange log: the applied delays are the 0.1
            // wingbeat asked for (10 steps), none raised.
            let applied = sum["applied_delay_wingbeats_max"].as_f64().unwrap();
            assert!((applied - 0.1).abs() < 1e-9, "{sum}");
            assert_eq!(sum["delay_raised_measurements"].as_u64(), Some(0), "{sum}");
        }
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// A run that does not set `output.level` writes the whole run directory it wrote before
/// levels existed (with the same time-series columns), and `summary.json` does not depend
/// on whether the level is left out or set to `full`.
#[test]
fn a_run_without_a_level_writes_the_whole_run_directory() {
    let d = scratch("output-levels-default");
    let plain = d.join("plain");
    fly(&plain, &["run.wingbeats=8"], None, true);
    assert_eq!(files(&plain), expected_files("full", false));
    let (h, rows) = read_csv(&plain.join(rundir::TIMESERIES));
    assert_eq!(h, rundir::timeseries::ALL);
    assert_eq!(rows.len(), 8 * 20 + 1);
    let full = d.join("full");
    fly(&full, &["run.wingbeats=8"], Some("full"), true);
    assert_eq!(
        std::fs::read(plain.join(rundir::SUMMARY)).unwrap(),
        std::fs::read(full.join(rundir::SUMMARY)).unwrap()
    );
    assert_eq!(
        std::fs::read(plain.join(rundir::TIMESERIES)).unwrap(),
        std::fs::read(full.join(rundir::TIMESERIES)).unwrap()
    );
    let e = run_err(&[
        "run",
        "--in-process",
        "--set",
        "output.level=\"everything\"",
        "--out",
        s(&d.join("bad")),
    ]);
    assert!(
        e.contains("output.level") && e.contains("summary") && e.contains("full"),
        "{e}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

fn sweep_file(dir: &Path, extra: &str) -> PathBuf {
    let p = dir.join("levels.toml");
    std::fs::write(
        &p,
        format!(
            "[sweep]\nname = \"levels\"\n[base]\nrun.wingbeats = 10\n{extra}\
             [[axis]]\npath = \"schedule.delay_wingbeats\"\nname = \"Td\"\nvalues = [0.0, 0.5, 1.0]\n"
        ),
    )
    .unwrap();
    p
}

fn point(out: &Path, label: &str) -> PathBuf {
    out.join("points").join(label)
}

#[test]
fn sweep_points_resolve_to_summary_unless_kept_and_resume_at_every_level() {
    let d = scratch("output-levels-sweep");
    let f = sweep_file(&d, "");
    let out = d.join("out");
    run_ok(&[
        "sweep",
        s(&f),
        "--jobs",
        "2",
        "--keep-runs",
        "0001-Td0.5",
        "--out",
        s(&out),
    ]);
    let results = std::fs::read(out.join("results.csv")).unwrap();
    assert_eq!(files(&point(&out, "0000-Td0")), trio_point_files("summary"));
    assert_eq!(files(&point(&out, "0001-Td0.5")), trio_point_files("full"));
    // Every point at full: the same results.
    let all = d.join("all");
    run_ok(&[
        "sweep",
        s(&f),
        "--jobs",
        "2",
        "--in-process",
        "--keep-runs",
        "all",
        "--no-plots",
        "--out",
        s(&all),
    ]);
    assert_eq!(std::fs::read(all.join("results.csv")).unwrap(), results);
    assert_eq!(
        files(&point(&all, "0002-Td1")),
        expected_files("full", false)
    );
    for p in ["0000-Td0", "0001-Td0.5", "0002-Td1"] {
        assert_eq!(
            summary(&point(&all, p)),
            summary(&point(&out, p)),
            "point {p}"
        );
    }

    // Resume: a summary point taken away is flown again, the others are kept, and a point
    // now named by --keep-runs is flown again at full; the table stays the same bytes.
    std::fs::remove_dir_all(point(&out, "0000-Td0")).unwrap();
    std::fs::remove_file(out.join("results.csv")).unwrap();
    let id = |p: &Path| rundir::read_json(&p.join(rundir::MANIFEST)).unwrap()["run_id"].clone();
    let kept = id(&point(&out, "0001-Td0.5"));
    let relevel = id(&point(&out, "0002-Td1"));
    run_ok(&[
        "sweep",
        s(&f),
        "--jobs",
        "2",
        "--keep-runs",
        "0002-Td1",
        "--out",
        s(&out),
    ]);
    assert_eq!(std::fs::read(out.join("results.csv")).unwrap(), results);
    assert_eq!(
        id(&point(&out, "0001-Td0.5")),
        kept,
        "a finished point was flown again"
    );
    assert_ne!(id(&point(&out, "0002-Td1")), relevel);
    assert_eq!(files(&point(&out, "0002-Td1")), trio_point_files("full"));
    assert_eq!(files(&point(&out, "0000-Td0")), trio_point_files("summary"));
    let (_, timing) = read_csv(&out.join("timing.csv"));
    let status: Vec<&str> = timing.iter().map(|r| r[2].as_str()).collect();
    assert_eq!(status, ["ran", "resumed", "ran"]);

    // A label that is no point: refused, naming some that are.
    let e = run_err(&[
        "sweep",
        s(&f),
        "--keep-runs",
        "0001-Td0.5,7-nope",
        "--out",
        s(&d.join("bad")),
    ]);
    assert!(
        e.contains("\"7-nope\"") && e.contains("0000-Td0") && e.contains("sweep.json"),
        "{e}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

/// The sweep file's own level wins over the sweep's default, and a sweep that draws pitch
/// curves keeps its points' time series (`series`) to draw them from.
#[test]
fn a_sweep_files_level_and_pitch_curves_keep_the_time_series() {
    let d = scratch("output-levels-sweep-file");
    let f = sweep_file(&d, "output.level = \"series\"\n");
    let out = d.join("out");
    run_ok(&[
        "sweep",
        s(&f),
        "--in-process",
        "--no-plots",
        "--out",
        s(&out),
    ]);
    assert_eq!(
        files(&point(&out, "0001-Td0.5")),
        expected_files("series", false)
    );
    let curves = d.join("curves.toml");
    std::fs::write(
        &curves,
        "[sweep]\nname = \"curves\"\n[base]\nrun.wingbeats = 6\n\
         [[axis]]\npath = \"perturbation.pitch_deg\"\nname = \"pitch\"\nvalues = [0.0, 20.0]\n\
         [plot]\npitch_curves = true\n",
    )
    .unwrap();
    let out = d.join("curves");
    run_ok(&["sweep", s(&curves), "--in-process", "--out", s(&out)]);
    assert_eq!(
        files(&point(&out, "0001-pitch20")),
        expected_files("series", false)
    );
    assert!(out.join("plots/pitch-curves.png").is_file());
    std::fs::remove_dir_all(&d).unwrap();
}
