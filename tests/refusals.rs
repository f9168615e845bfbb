//! Refusals that hung, crashed or named nothing (issue 32, items 12 to 18), and readings that
//! misled (items 20, 21, 24, 25), through the real `flyloop`. Each test failed on the build
//! before the fix.

use flyloop_tests::{flyloop, run_err, run_ok, scratch};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Runs `cmd`, killing it if it is still running after `limit` (a hang is a failure, not a
/// test that never ends).
fn output_within(mut cmd: Command, limit: Duration) -> Output {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start flyloop");
    let start = Instant::now();
    while child.try_wait().expect("wait for flyloop").is_none() {
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("still running after {limit:?}: {cmd:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().expect("collect flyloop's output")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn broken(name: &str) -> String {
    root()
        .join("tests/fixtures/broken")
        .join(name)
        .to_string_lossy()
        .into_owned()
}

/// The value-taking options a `--help` lists (`--name <VALUE>`), by name.
fn valued_options(help: &str) -> Vec<String> {
    help.lines()
        .filter_map(|l| {
            let l = l.trim_start();
            let rest = l.strip_prefix("--")?;
            let (name, after) = rest.split_once(' ')?;
            after.starts_with('<').then(|| name.to_string())
        })
        .collect()
}

/// Items 12 and 13: every number an `analyze` or `bench` command takes is checked where the
/// command line is read, by one helper: NaN and 1e300 (which no option allows: not finite,
/// or out of range, or not a whole number) are refused at once, naming the option, the value
/// and what is allowed. The options are read from each command's `--help`, so a numeric
/// option added later without a check fails here; the options that take text are listed.
#[test]
fn every_numeric_option_of_analyze_and_bench_is_refused_naming_it_and_its_range() {
    let text_options = [
        "set",
        "out",
        "plot",
        "sweep",
        "sweep-ts",
        "k-theta",
        "k-omega",
        "agreement-delays",
        "fly",
        "aero",
        "terms",
        "state",
        "baseline",
    ];
    let commands: [&[&str]; 7] = [
        &["analyze", "averaged"],
        &["analyze", "floquet"],
        &["analyze", "closed-loop"],
        &["bench", "physics"],
        &["bench", "cosim"],
        &["bench", "circuit"],
        &["bench", "sweep"],
    ];
    let mut checked = 0;
    for cmd in commands {
        let mut help_args = cmd.to_vec();
        help_args.push("--help");
        let help = run_ok(&help_args);
        for opt in valued_options(&help) {
            if text_options.contains(&opt.as_str()) {
                continue;
            }
            for bad in ["nan", "1e300"] {
                let mut c = flyloop();
                c.args(cmd).arg(format!("--{opt}")).arg(bad);
                let o = output_within(c, Duration::from_secs(60));
                let e = stderr(&o);
                assert_eq!(o.status.code(), Some(2), "{cmd:?} --{opt} {bad}: {e}");
                assert!(
                    e.contains(&format!("invalid value '{bad}' for '--{opt}"))
                        && e.contains("allowed: "),
                    "{cmd:?} --{opt} {bad}: {e}"
                );
            }
            checked += 1;
        }
    }
    assert!(checked >= 25, "{checked} options");
}

/// Item 12: a delay scan step or bisection tolerance of 0 ran at 100 % CPU forever; item 13:
/// a difference step of 0 failed inside the Newton shooting with a NaN message. Each is
/// refused at once with the option and its range.
#[test]
fn a_zero_scan_step_tolerance_or_difference_step_is_refused_at_once() {
    for (opt, allowed) in [
        ("--delay-scan-step", "allowed: 1e-4 to 30"),
        ("--delay-tolerance", "allowed: 1e-9 to 1"),
        ("--fd-eps", "allowed: more than 0, at most 0.1"),
    ] {
        let mut c = flyloop();
        c.args(["analyze", "closed-loop", "--critical-delay", opt, "0"]);
        let o = output_within(c, Duration::from_secs(30));
        let e = stderr(&o);
        assert!(!o.status.success(), "{opt}: {e}");
        assert!(
            e.contains(&format!("invalid value '0' for '{opt}")) && e.contains(allowed),
            "{opt}: {e}"
        );
    }
}

/// Item 15: `flyloop validate /dev/zero` and `flyloop run /dev/zero` read until memory ran
/// out. Both refuse it after reading the cap, naming the file and the cap, and run writes
/// nothing.
#[test]
fn an_endless_or_oversized_input_file_is_refused_naming_it_and_the_cap() {
    let d = scratch("input-cap");
    let big = d.join("big.toml");
    let mut text = String::from("[run]\nwingbeats = 5\n");
    text.push_str(&"# padding\n".repeat((16 << 20) / 10 + 1));
    std::fs::write(&big, text).unwrap();
    let big = big.to_string_lossy().into_owned();
    for file in ["/dev/zero", big.as_str()] {
        let out = d.join("run");
        for args in [
            vec!["validate", file],
            vec!["run", file, "--out", out.to_str().unwrap()],
        ] {
            let mut c = flyloop();
            c.args(&args);
            let o = output_within(c, Duration::from_secs(60));
            let e = stderr(&o);
            assert!(!o.status.success(), "{args:?}");
            assert!(
                e.contains(file)
                    && e.contains(
                        "larger than 16 MiB, the most a scenario, circuit or sweep file may be"
                    ),
                "{args:?}: {e}"
            );
        }
        assert!(!out.exists(), "{file}");
    }
    // A circuit file and a sweep's scenario are read the same way.
    let e = run_err(&[
        "validate",
        root().join("scenarios/default.toml").to_str().unwrap(),
        "--set",
        "circuit.file=\"/dev/zero\"",
    ]);
    assert!(e.contains("larger than 16 MiB"), "{e}");
}

/// Item 16: a `--set` path given twice silently took the last value. It is refused by
/// validate, run and sweep, naming the path and both overrides, before anything is written.
#[test]
fn a_set_path_given_twice_is_refused_naming_it() {
    let d = scratch("set-twice");
    let out = d.join("run");
    let sweep = root().join("scenarios/pitch-recovery.toml");
    let default = root().join("scenarios/default.toml");
    for args in [
        vec!["validate", default.to_str().unwrap()],
        vec!["run", "--out", out.to_str().unwrap()],
        vec!["validate", sweep.to_str().unwrap()],
        vec![
            "sweep",
            sweep.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    ] {
        let mut a = args.clone();
        a.extend([
            "--set",
            "run.wingbeats=5",
            "--set",
            "perturbation.pitch_deg=10",
            "--set",
            "run.wingbeats=6",
        ]);
        let e = run_err(&a);
        assert!(
            e.contains(
                "--set run.wingbeats is given twice (--set run.wingbeats=5 and --set run.wingbeats=6)"
            ),
            "{a:?}: {e}"
        );
        assert!(!out.exists(), "{a:?}");
    }
    // A command's own default is not a `--set`: `fly` takes one over.
    let fly = d.join("fly");
    run_ok(&[
        "fly",
        "--open-loop",
        "--wingbeats",
        "2",
        "--set",
        "perturbation.pitch_deg=1",
        "--out",
        fly.to_str().unwrap(),
    ]);
}

/// Item 17: the gusts' standard deviations had two ranges (the table of settings allowed
/// -1e-5 to 1e-5, the sim's check 0 to 1e-5). One range, 0 to the maximum, in `flyloop
/// settings` and in every refusal.
#[test]
fn the_gust_standard_deviations_have_one_range() {
    let rows: serde_json::Value = serde_json::from_str(&run_ok(&["settings", "--json"])).unwrap();
    for (path, max, shown, unit) in [
        ("gusts.torque_sd_body_nm", 1e-5, "1e-5", "N m"),
        ("gusts.force_sd_body_n", 1e-3, "0.001", "N"),
    ] {
        let row = rows
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["path"] == path)
            .unwrap();
        assert_eq!(row["range"]["min"], 0.0, "{row}");
        assert_eq!(row["range"]["max"], max, "{row}");
        let allowed = format!("3 numbers, each 0 to {shown}");
        assert_eq!(row["allowed"], allowed.as_str(), "{row}");
        for bad in [
            format!("[-{max:e}, 0.0, 0.0]"),
            format!("[0.0, {:e}, 0.0]", max * 2.0),
        ] {
            let e = run_err(&[
                "validate",
                "--set",
                "gusts.rate_per_wingbeat=1",
                "--set",
                &format!("{path}={bad}"),
                root().join("scenarios/default.toml").to_str().unwrap(),
            ]);
            assert!(e.contains(&format!("allowed: {allowed} ({unit})")), "{e}");
        }
    }
}

/// Item 18: a circuit with four problems needed four passes of validate, and a run of a
/// scenario naming it reported one. One pass reports all four, each with its line.
#[test]
fn validate_reports_every_problem_of_a_circuit_in_one_pass() {
    let f = broken("circuit-four-problems.circuit.toml");
    let e = run_err(&["validate", &f]);
    let wants: Vec<String> = std::fs::read_to_string(&f)
        .unwrap()
        .lines()
        .filter_map(|l| l.strip_prefix("# expect: ").map(str::to_string))
        .collect();
    assert_eq!(wants.len(), 5);
    for w in &wants {
        assert!(e.contains(w.as_str()), "{w}:\n{e}");
    }
    assert_eq!(
        e.matches("circuit-four-problems.circuit.toml:").count(),
        4,
        "{e}"
    );
}

/// Item 18: a sweep's `[plot]` was checked only after every flight (a heatmap over an axis of
/// words left an empty `plots/`). `flyloop sweep` refuses it before flying, writing nothing.
#[test]
fn a_sweep_whose_figures_cannot_be_drawn_is_refused_before_it_flies() {
    let d = scratch("sweep-plot-first");
    let out = d.join("sweep");
    let e = run_err(&[
        "sweep",
        &broken("sweep-plot-string-axis.sweep.toml"),
        "--out",
        out.to_str().unwrap(),
        "--in-process",
    ]);
    assert!(
        e.contains("plot.heatmap[0].x = \"kind\": axis kind (sensors.kind) has values that are not numbers"),
        "{e}"
    );
    assert!(!out.exists(), "{e}");
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Item 21: the open-loop flight was titled and recorded with the circuit, sensors and
/// schedule it did not use. Its scenario.toml and manifest say what was not used, and its
/// plot's title says open loop (the title is drawn from `run_title`, read back from the SVG).
#[test]
fn the_open_loop_flight_is_recorded_and_titled_as_open_loop() {
    let d = scratch("open-loop-record");
    let run = d.join("fly");
    run_ok(&[
        "fly",
        "--open-loop",
        "--wingbeats",
        "2",
        "--set",
        "output.level=\"full\"",
        "--out",
        run.to_str().unwrap(),
    ]);
    let scenario = read(&run.join("scenario.toml"));
    assert!(
        scenario.lines().nth(1).is_some_and(
            |l| l.starts_with("# open loop: the trimmed wingstroke, no sensors and no circuit")
        ),
        "{scenario}"
    );
    let manifest: serde_json::Value =
        serde_json::from_str(&read(&run.join("manifest.json"))).unwrap();
    assert!(
        manifest["open_loop"]
            .as_str()
            .is_some_and(|n| n.contains("[circuit]")),
        "{manifest}"
    );
    let svg = read(&run.join("plot.svg"));
    assert!(
        svg.contains("open loop (trimmed wingstroke, no sensors, no circuit)"),
        "title"
    );
    assert!(
        !svg.contains("pd-time-delayed") && !svg.contains("Td "),
        "title"
    );
}

/// Item 24: `flyloop b1-chain`'s table ended in a row of `-inf`: the flight's last sample (the
/// instant it ends) opened a row of its own, outside every sensilla field's window. Every
/// row is a flown wingbeat, and no peak is infinite.
#[test]
fn the_b1_chain_table_has_a_row_per_flown_wingbeat_and_no_infinite_peak() {
    let out = run_ok(&[
        "b1-chain",
        "--set",
        "circuit.file=\"b1-reflex\"",
        "--set",
        "sensors.kind=\"halteres\"",
        "--set",
        "run.wingbeats=20",
        "--every",
        "1",
    ]);
    let rows: Vec<&str> = out.lines().skip(1).collect();
    assert_eq!(rows.len(), 20, "{out}");
    assert!(rows[19].starts_with("19,"), "{out}");
    assert!(!out.contains("inf"), "{out}");
}

/// Item 25: run folders were named by a Unix timestamp (`default-1766581234-500`). The
/// default run folder is `runs/<name>-<UTC time>` in ISO 8601's basic form.
#[test]
fn a_default_run_folder_is_named_by_its_readable_utc_time() {
    let d = scratch("run-folder-name");
    let o = flyloop()
        .args(["run", "--in-process", "--set", "run.wingbeats=2"])
        .current_dir(&d)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let dir = PathBuf::from(String::from_utf8_lossy(&o.stdout).trim());
    let name = dir.file_name().unwrap().to_string_lossy().into_owned();
    let stamp = name.strip_prefix("default-").expect("the run's name first");
    // YYYYMMDDTHHMMSS.mmmZ
    let b = stamp.as_bytes();
    assert_eq!(b.len(), 20, "{name}");
    assert!(
        b[..8].iter().all(u8::is_ascii_digit)
            && b[8] == b'T'
            && b[9..15].iter().all(u8::is_ascii_digit)
            && b[15] == b'.'
            && b[16..19].iter().all(u8::is_ascii_digit)
            && b[19] == b'Z',
        "{name}"
    );
    assert!(
        d.join(&dir).join("summary.json").is_file(),
        "{}",
        dir.display()
    );
}
