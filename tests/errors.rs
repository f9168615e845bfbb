//! Clear errors from the real executables: a missing executable, a peer of another protocol
//! version, and nothing written so far is lost.

use flyloop_tests::{bin_dir, run_ok, scratch};
use std::process::{Command, Stdio};

#[test]
fn a_missing_executable_is_named() {
    let d = scratch("missing-exe");
    let lonely = d.join("flyloop");
    std::fs::copy(bin_dir().join("flyloop"), &lonely).unwrap();
    // While the copy's file was open for writing, another test's thread may have forked: its
    // child holds the descriptor until it execs, and exec of the copy then fails with "Text
    // file busy" (ETXTBSY). That is this test's own race, not the launcher's: try again.
    let mut tries = 0;
    let out = loop {
        match Command::new(&lonely)
            .args(["run", "--set", "run.wingbeats=5", "--out"])
            .arg(d.join("run"))
            .output()
        {
            Err(e) if e.raw_os_error() == Some(26) && tries < 100 => {
                tries += 1;
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            r => break r.unwrap(),
        }
    };
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("missing executable flyloop-sim"), "{e}");
    // The run directory keeps what it had: the resolved scenario and the failure.
    assert!(d.join("run/scenario.toml").is_file());
    let events = std::fs::read_to_string(d.join("run/events.jsonl")).unwrap();
    assert!(events.contains("run_failed"), "{events}");
}

#[test]
fn a_peer_of_another_protocol_version_is_refused() {
    let d = scratch("protocol-version");
    // Write a resolved scenario the way the launcher does, then start the three by hand.
    let probe = d.join("probe");
    run_ok(&[
        "run",
        "--in-process",
        "--set",
        "run.wingbeats=4",
        "--out",
        probe.to_str().unwrap(),
    ]);
    let scenario = probe.join("scenario.toml");
    let run_dir = d.join("run");
    std::fs::create_dir_all(&run_dir).unwrap();
    let id = format!(
        "{}",
        protocol::RunId(0x5eed_0000_0000_0000u64 | std::process::id() as u64)
    );
    let start = |exe: &str, extra: &[&str]| {
        let mut c = Command::new(bin_dir().join(exe));
        c.args([
            "serve",
            "--scenario",
            scenario.to_str().unwrap(),
            "--run-id",
            &id,
        ])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
        c.spawn().unwrap()
    };
    let sim = start("flyloop-sim", &["--run-dir", run_dir.to_str().unwrap()]);
    let mut sensors = start("flyloop-sensors", &[]);
    let mut circuit = start("flyloop-circuit", &["--pretend-protocol-version", "99"]);
    let out = sim.wait_with_output().unwrap();
    let _ = sensors.kill();
    let _ = circuit.kill();
    let _ = sensors.wait();
    let _ = circuit.wait();
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("protocol version 99")
            && e.contains(&format!("speaks {}", protocol::PROTOCOL_VERSION)),
        "{e}"
    );
    // What the sim wrote before refusing is kept.
    assert!(run_dir.join("timeseries.csv").is_file());
    protocol::services::RunNamespace::new(u64::from_str_radix(&id, 16).unwrap()).remove_files();
}

/// The broken-file corpus: every file says which texts its refusal must contain.
fn broken_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/broken")
}

fn expectations(text: &str) -> Vec<String> {
    text.lines()
        .filter_map(|l| l.strip_prefix("# expect: "))
        .map(str::to_string)
        .collect()
}

/// The refusal line(s) of a flyloop that failed, without the `flyloop: error: ` prefix.
fn refusal(out: &std::process::Output) -> String {
    let e = String::from_utf8_lossy(&out.stderr);
    e.trim_start_matches("flyloop: error: ").trim().to_string()
}

/// One case of the corpus: what validate and run are given.
struct Case {
    name: String,
    validate: Vec<String>,
    run: Vec<String>,
    expect: Vec<String>,
    sweep: bool,
}

fn corpus(out_root: &std::path::Path) -> Vec<Case> {
    let dir = broken_dir();
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    let mut cases = Vec::new();
    for (i, f) in files.iter().enumerate() {
        let text = std::fs::read_to_string(f).unwrap();
        let expect = expectations(&text);
        if expect.is_empty() {
            continue; // a file the cases use (a fly preset)
        }
        let shown = f.to_string_lossy().into_owned();
        let out = out_root
            .join(format!("run-{i}"))
            .to_string_lossy()
            .into_owned();
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        let mut expect = expect;
        let (validate, run) = if name.ends_with(".circuit.toml") {
            (
                vec!["validate".into(), shown.clone()],
                vec![
                    "run".into(),
                    "--set".into(),
                    format!("circuit.file={shown}"),
                    "--set".into(),
                    "run.wingbeats=5".into(),
                    "--out".into(),
                    out,
                ],
            )
        } else {
            expect.push(name.clone());
            (
                vec!["validate".into(), shown.clone()],
                vec!["run".into(), shown.clone(), "--out".into(), out],
            )
        };
        cases.push(Case {
            sweep: name.ends_with(".sweep.toml"),
            name,
            validate,
            run,
            expect,
        });
    }
    let sets = std::fs::read_to_string(dir.join("sets.txt")).unwrap();
    let default = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios/default.toml")
        .to_string_lossy()
        .into_owned();
    for (i, line) in sets.lines().filter(|l| !l.starts_with('#')).enumerate() {
        let (set, expect) = line.split_once('\t').unwrap();
        let out = out_root
            .join(format!("set-{i}"))
            .to_string_lossy()
            .into_owned();
        cases.push(Case {
            name: format!("--set {set}"),
            validate: vec![
                "validate".into(),
                default.clone(),
                "--set".into(),
                set.into(),
            ],
            // Five wingbeats if it were accepted (unless the case is about the wingbeats: a
            // path given twice is refused).
            run: [
                "run".into(),
                default.clone(),
                "--set".into(),
                "run.wingbeats=5".into(),
                "--set".into(),
                set.into(),
                "--out".into(),
                out,
            ]
            .into_iter()
            .enumerate()
            .filter(|(k, _)| !(set.starts_with("run.wingbeats=") && (*k == 2 || *k == 3)))
            .map(|(_, a)| a)
            .collect(),
            expect: vec![expect.to_string(), format!("--set {set}")],
            sweep: false,
        });
    }
    cases
}

/// `flyloop validate` refuses exactly what `flyloop run` refuses, over the corpus of broken
/// scenario, sweep and circuit files and `--set` overrides, and with the same message: naming
/// the file (or the override), the dotted field, what was given and what is allowed.
#[test]
fn validate_and_run_refuse_every_broken_file_alike() {
    let d = scratch("broken-corpus");
    let cases = corpus(&d);
    assert!(cases.len() >= 200, "{} cases", cases.len());
    let next = std::sync::atomic::AtomicUsize::new(0);
    let failures = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..3 {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(c) = cases.get(i) else { break };
                let v = flyloop_tests::flyloop().args(&c.validate).output().unwrap();
                let r = flyloop_tests::flyloop().args(&c.run).output().unwrap();
                let (ve, re) = (refusal(&v), refusal(&r));
                let mut why = Vec::new();
                if v.status.success() {
                    why.push("validate accepted it".to_string());
                }
                if r.status.success() {
                    why.push("run accepted it".to_string());
                }
                for e in &c.expect {
                    if !ve.contains(e.as_str()) {
                        why.push(format!("validate's refusal lacks {e:?}"));
                    }
                    if !re.contains(e.as_str()) {
                        why.push(format!("run's refusal lacks {e:?}"));
                    }
                }
                if ve.contains("panicked") || re.contains("panicked") {
                    why.push("a panic".into());
                }
                // A sweep's run flies the points it can and reports the failed ones; every
                // other refusal is the same text from both commands.
                if !c.sweep && !c.name.ends_with(".circuit.toml") && ve != re {
                    why.push("the two refusals differ".into());
                }
                if !why.is_empty() {
                    failures.lock().unwrap().push(format!(
                        "{}: {}\n    validate: {ve}\n    run: {re}",
                        c.name,
                        why.join("; ")
                    ));
                }
            });
        }
    });
    let f = failures.into_inner().unwrap();
    assert!(
        f.is_empty(),
        "{} of {} cases:\n{}",
        f.len(),
        cases.len(),
        f.join("\n")
    );
    // A refused run leaves no run directory behind (nothing was started).
    for c in &cases {
        if let Some(out) = c.run.last() {
            assert!(
                !std::path::Path::new(out).join("manifest.json").exists(),
                "{}",
                c.name
            );
        }
    }
}

/// Every problem of a file is reported at once, each with its line.
#[test]
fn validate_reports_every_problem_with_its_line() {
    let f = broken_dir().join("many-problems.toml");
    let e = flyloop_tests::run_err(&["validate", f.to_str().unwrap()]);
    for (line, path, allowed) in [
        (7, "run.wingbeats = \"abc\"", "1 to 100000"),
        (10, "schedule.delay_wingbeats = 1e19", "0 to 30"),
        (
            13,
            "sensors.kind = \"sonar\"",
            "\"halteres\", \"gyro\" or \"attitude\"",
        ),
        (16, "fallback.silent_after_s = nan", "at most 3600"),
    ] {
        let want = format!("many-problems.toml:{line}: {path}");
        let row = e.lines().find(|l| l.contains(&want));
        assert!(
            row.is_some_and(|r| r.contains(allowed)),
            "{want} / {allowed}:\n{e}"
        );
    }
}

/// `flyloop validate` validates sweeps: the shipped ones pass, every point resolved.
#[test]
fn validate_checks_every_point_of_the_shipped_sweeps() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    for (f, points) in [
        ("scenarios/pitch-recovery.toml", 9),
        ("scenarios/sensing-phase-diagram.toml", 31 * 33),
    ] {
        let out = run_ok(&["validate", root.join(f).to_str().unwrap()]);
        assert!(out.contains(&format!("sweep OK: {points} points")), "{out}");
    }
    // A value that run would fail is refused by validate before any point is resolved, naming
    // the axis, the value and the allowed range (every such value is listed, tests/sweep.rs).
    let d = scratch("validate-sweep-point");
    let s = d.join("s.toml");
    std::fs::write(
        &s,
        "[base]\nrun.wingbeats = 5\n[[axis]]\npath = \"schedule.delay_wingbeats\"\nname = \"Td\"\nvalues = [0.5, 1e19]\n",
    )
    .unwrap();
    let e = flyloop_tests::run_err(&["validate", s.to_str().unwrap()]);
    assert!(
        e.contains("1 problem")
            && e.contains("axis 1 (schedule.delay_wingbeats) = 1e19")
            && e.contains("0 to 30"),
        "{e}"
    );
}

/// `flyloop settings --json` lists every path of the shipped scenarios and sweeps, and every
/// listed path with its default (and every word of a list of choices) passes `validate`.
#[test]
fn settings_list_every_shipped_path_and_each_is_accepted() {
    let rows: serde_json::Value = serde_json::from_str(&run_ok(&["settings", "--json"])).unwrap();
    let rows = rows.as_array().unwrap();
    let paths: Vec<&str> = rows.iter().map(|r| r["path"].as_str().unwrap()).collect();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut shipped = Vec::new();
    fn leaves(prefix: &str, t: &toml::Table, out: &mut Vec<String>) {
        for (k, v) in t {
            let p = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                toml::Value::Table(inner) => leaves(&p, inner, out),
                _ => out.push(p),
            }
        }
    }
    // Every scenario file, in subfolders too (scenarios/experiments/).
    let mut files = Vec::new();
    let mut dirs = vec![root.join("scenarios")];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(d).unwrap() {
            let e = e.unwrap().path();
            if e.is_dir() {
                dirs.push(e);
            } else if e.extension().is_some_and(|x| x == "toml") {
                files.push(e);
            }
        }
    }
    files.sort();
    for f in files {
        let t: toml::Table = toml::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
        if t.contains_key("axis") {
            if let Some(toml::Value::Table(b)) = t.get("base") {
                leaves("", b, &mut shipped);
            }
            for a in t["axis"].as_array().unwrap() {
                let path = a["path"].as_str().unwrap();
                if path == "swap" {
                    // An axis on the scripted swaps: each value is a list of [[swap]] tables,
                    // whose fields must be listed (as swap[].FIELD).
                    let values = a["values"].as_array().unwrap();
                    for entry in values.iter().flat_map(|v| v.as_array().unwrap()) {
                        for k in entry.as_table().unwrap().keys() {
                            shipped.push(format!("swap[].{k}"));
                        }
                    }
                } else {
                    shipped.push(path.to_string());
                }
            }
        } else {
            leaves("", &t, &mut shipped);
        }
    }
    assert!(shipped.len() > 10, "{shipped:?}");
    for p in &shipped {
        let generic = if p.starts_with("circuit.params.") {
            "circuit.params.NAME"
        } else {
            p
        };
        assert!(
            paths.contains(&generic),
            "{p} is not listed by `flyloop settings`"
        );
    }
    let default = root.join("scenarios/default.toml");
    let mut checked = 0;
    for r in rows {
        let path = r["path"].as_str().unwrap();
        assert!(!r["type"].as_str().unwrap().is_empty(), "{r}");
        assert!(!r["allowed"].as_str().unwrap().is_empty(), "{r}");
        assert!(!r["meaning"].as_str().unwrap().is_empty(), "{r}");
        if !r["settable"].as_bool().unwrap() {
            continue;
        }
        // A value that every listed path takes: its default, or each allowed word.
        let default_v = r["default"].as_str().unwrap();
        let mut values: Vec<String> = Vec::new();
        let allowed = r["allowed"].as_str().unwrap();
        let _ = allowed;
        if r["type"] == "string (one of)" {
            let words = r["choices"].as_array().unwrap();
            values.extend(words.iter().map(|w| format!("\"{}\"", w.as_str().unwrap())));
        } else if path == "circuit.params.NAME" {
            values.push("-0.3".into());
        } else if path.starts_with("perturbation.pulse.") {
            continue; // the pulse is checked whole below
        } else if default_v != "none" && default_v != "none (required in its table)" {
            values.push(default_v.to_string());
        }
        for v in values {
            let p = path.replace("NAME", "K_THETA");
            let mut args = vec![
                "validate".to_string(),
                default.to_string_lossy().into_owned(),
            ];
            args.extend(["--set".into(), format!("{p}={v}")]);
            if p.starts_with("sensors.") && p != "sensors.kind" && p != "sensors.seed" {
                args.extend(["--set".into(), "sensors.kind=\"halteres\"".into()]);
            }
            let a: Vec<&str> = args.iter().map(String::as_str).collect();
            run_ok(&a);
            checked += 1;
        }
    }
    assert!(checked > 30, "{checked}");
    // Just past the listed maximum is refused, naming the path: the listed range is the one
    // enforced.
    let mut beyond = 0;
    for r in rows {
        let path = r["path"].as_str().unwrap();
        let (Some(range), true) = (r["range"].as_object(), r["settable"].as_bool().unwrap()) else {
            continue;
        };
        if path.starts_with("perturbation.pulse.") || path.ends_with(".seed") {
            continue;
        }
        let max = range["max"].as_f64().unwrap();
        let v = match (r["type"].as_str().unwrap(), path) {
            ("integer", _) => format!("{}", max as i64 + 1),
            ("[number, number, number]", _) => format!("[{:e}, 0.0, 0.0]", max * 1.5),
            _ => format!("{:e}", max + max.abs().max(1.0) * 0.5),
        };
        let mut args = vec![
            "validate".to_string(),
            default.to_string_lossy().into_owned(),
            "--set".into(),
            format!("{path}={v}"),
        ];
        if path.starts_with("sensors.") {
            args.extend(["--set".into(), "sensors.kind=\"halteres\"".into()]);
        }
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let e = flyloop_tests::run_err(&a);
        assert!(e.contains(&format!("{path} = ")), "{path}={v}: {e}");
        beyond += 1;
    }
    assert!(beyond > 20, "{beyond}");
    run_ok(&[
        "validate",
        default.to_str().unwrap(),
        "--set",
        "perturbation.pulse={start_wingbeats=1.0, duration_wingbeats=0.5, torque_body_nm=[0.0, 2e-10, 0.0]}",
    ]);
}

/// The guide's table of settings (`docs/guide/settings.md`) is the command's output, not a copy
/// that can drift.
#[test]
fn the_settings_table_is_generated() {
    let table = run_ok(&["settings", "--markdown"]);
    let page = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/guide/settings.md"),
    )
    .unwrap();
    let start = "<!-- settings table: generated by `flyloop settings --markdown` -->\n";
    let end = "<!-- end of settings table -->";
    let a = page
        .find(start)
        .expect("docs/guide/settings.md marks the settings table")
        + start.len();
    let b = page[a..].find(end).unwrap() + a;
    assert_eq!(
        &page[a..b],
        table,
        "docs/guide/settings.md's table differs from `flyloop settings --markdown`: regenerate it"
    );
}

/// `flyloop settings | head` ends quietly when the pipe closes.
#[test]
fn settings_into_a_closed_pipe_is_not_a_panic() {
    let mut child = flyloop_tests::flyloop()
        .arg("settings")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && !e.contains("panicked"), "{e}");
}
