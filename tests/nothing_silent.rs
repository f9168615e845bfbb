//! Issue 32, items 1 to 11, through the real executables: what went wrong is said, on stderr
//! and in the exit code, and nothing a user made is lost or overwritten without a word. Each
//! test failed on the code before its fix (the broken-input fixtures of items 7 to 9 are in
//! `tests/fixtures/broken/`, refused alike by `validate` and `run` in `tests/errors.rs`).

use flyloop_tests::{events, flyloop, leftover_shm, rundir, scratch, summary};
use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};
use std::time::{Duration, Instant};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn run(args: &[&str]) -> Output {
    flyloop()
        .args(args)
        .env_remove("FLYLOOP_FAULT")
        .output()
        .expect("start flyloop")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A sweep over Ts x Td with `[base] run.wingbeats = wingbeats`.
fn sweep_file(dir: &Path, name: &str, wingbeats: u32, ts: &str, td: &str) -> PathBuf {
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(
        &p,
        format!(
            "[sweep]\nname = \"{name}\"\n[base]\nrun.wingbeats = {wingbeats}\n\
             [[axis]]\npath = \"schedule.sensing_interval_wingbeats\"\nvalues = {ts}\n\
             [[axis]]\npath = \"schedule.delay_wingbeats\"\nvalues = {td}\n"
        ),
    )
    .unwrap();
    p
}

/// Item 1: a second sweep into a folder a sweep is flying into is refused at once, naming the
/// folder and the holder, and the first sweep's results are whole. (Before: both flew into
/// `points/` and `results.csv` had failed rows.)
#[test]
fn a_second_sweep_into_the_same_folder_at_once_is_refused() {
    let d = scratch("silent-two-sweeps");
    let f = sweep_file(&d, "two", 150, "[0.5, 1.0, 2.0]", "[0.0, 0.5, 1.0, 1.5]");
    let out = d.join("out");
    let mut first = flyloop()
        .args(["sweep", s(&f), "--in-process", "--jobs", "1", "--no-plots"])
        .args(["--out", s(&out)])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !out.join("sweep.json").exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the first sweep never started"
        );
        assert!(
            first.try_wait().unwrap().is_none(),
            "the first sweep ended early"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let second = run(&["sweep", s(&f), "--in-process", "--out", s(&out)]);
    let still_flying = first.try_wait().unwrap().is_none();
    let e = stderr(&second);
    assert!(
        !second.status.success(),
        "the second sweep was accepted: {e}"
    );
    assert!(
        e.contains(s(&out))
            && e.contains("in use by another sweep")
            && e.contains(&format!("flyloop process {}", first.id())),
        "{e}"
    );
    assert!(
        still_flying,
        "the first sweep ended before the second was refused: no test"
    );
    assert!(first.wait().unwrap().success());
    let text = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let rows: Vec<&str> = text.lines().skip(1).collect();
    assert_eq!(rows.len(), 12);
    assert!(rows.iter().all(|r| r.contains(",ok,")), "{text}");
}

/// Item 2: rerunning a finished sweep with an invalid `--set` is refused before any file is
/// touched, naming the `--set` (not the `[base]` line it overrides); `validate` refuses it
/// alike. (Before: every point failed, results.csv was rewritten, the error named the sweep
/// file's `run.wingbeats = 3` line.)
#[test]
fn a_bad_set_on_a_finished_sweep_is_refused_before_anything_is_touched() {
    let d = scratch("silent-sweep-bad-set");
    let f = sweep_file(&d, "badset", 3, "[0.5, 1.0]", "[0.5]");
    let out = d.join("out");
    let ok = run(&[
        "sweep",
        s(&f),
        "--in-process",
        "--no-plots",
        "--out",
        s(&out),
    ]);
    assert!(ok.status.success(), "{}", stderr(&ok));
    let results = std::fs::read(out.join("results.csv")).unwrap();
    let timing = std::fs::read(out.join("timing.csv")).unwrap();
    for set in ["run.wingbeats=-5", "output.level=bogus"] {
        let o = run(&[
            "sweep",
            s(&f),
            "--in-process",
            "--set",
            set,
            "--out",
            s(&out),
        ]);
        let e = stderr(&o);
        assert!(!o.status.success(), "--set {set} accepted");
        assert!(e.contains(&format!("--set {set}")), "{set}: {e}");
        assert!(!e.contains("[base]"), "{set}: blames the sweep file: {e}");
        assert!(e.contains("nothing was flown or written"), "{e}");
        assert_eq!(std::fs::read(out.join("results.csv")).unwrap(), results);
        assert_eq!(std::fs::read(out.join("timing.csv")).unwrap(), timing);
        let v = run(&["validate", s(&f), "--set", set]);
        assert!(!v.status.success());
        assert!(
            stderr(&v).contains(&format!("--set {set}")),
            "{}",
            stderr(&v)
        );
    }
}

/// Item 4: `flyloop plot --critical-delay` writes a figure of its own name, which a resumed
/// sweep (redrawing its own figures) leaves alone. (Before: the overlay went under the sweep
/// figure's name and the resume replaced it.)
#[test]
fn an_overlay_figure_has_its_own_name_and_survives_a_resume() {
    let d = scratch("silent-overlay");
    let f = sweep_file(&d, "overlay", 3, "[0.5, 1.0]", "[0.5, 1.0]");
    let out = d.join("out");
    let ok = run(&["sweep", s(&f), "--in-process", "--out", s(&out)]);
    assert!(ok.status.success(), "{}", stderr(&ok));
    let own = out.join("plots/heatmap-rms_pitch_error_deg-Ts-Td.png");
    assert!(own.is_file());
    let csv = d.join("critical.csv");
    std::fs::write(
        &csv,
        "Ts_wingbeats,critical_delay_wingbeats\n0.5,1.2\n1.0,1.0\n",
    )
    .unwrap();
    let p = run(&[
        "plot",
        s(&out),
        "--heatmap",
        "Ts,Td",
        "--critical-delay",
        s(&csv),
    ]);
    assert!(p.status.success(), "{}", stderr(&p));
    let written = String::from_utf8_lossy(&p.stdout).trim().to_string();
    let overlay = PathBuf::from(&written);
    assert_ne!(overlay, own, "the overlay took the sweep figure's name");
    assert!(written.contains("critical-delay"), "{written}");
    let bytes = std::fs::read(&overlay).unwrap();
    let own_bytes = std::fs::read(&own).unwrap();
    assert_ne!(bytes, own_bytes, "the overlay is not drawn");
    // A resume redraws the sweep's figures; the overlay stays as it was.
    let again = run(&["sweep", s(&f), "--in-process", "--out", s(&out)]);
    assert!(again.status.success(), "{}", stderr(&again));
    assert_eq!(std::fs::read(&overlay).unwrap(), bytes);
}

fn lost_peer_run(d: &Path, program: &str, policy: &str, silent_after_s: &str) -> Output {
    run(&[
        "run",
        "--set",
        "run.wingbeats=20",
        "--set",
        &format!("processes.circuit={program}"),
        "--set",
        &format!("fallback.policy=\"{policy}\""),
        "--set",
        &format!("fallback.silent_after_s={silent_after_s}"),
        "--out",
        s(d),
    ])
}

/// Item 5: a circuit program that exits at once: the sim is told at once (the launcher's word,
/// not its own 60 s deadline), the flight flies on under the fallback, and the run exits
/// non-zero naming `processes.circuit`, the program and its status. (Before: exit 0,
/// `complete: true`, nothing on stderr, and the sim stalled `silent_after_s`.)
#[test]
fn a_circuit_program_that_exits_at_once_fails_the_run_naming_it() {
    for policy in ["hold", "open-loop"] {
        let d = scratch(&format!("silent-bin-false-{policy}")).join("run");
        let o = lost_peer_run(&d, "[\"/bin/false\"]", policy, "60");
        let e = stderr(&o);
        assert!(!o.status.success(), "{policy}: exit 0: {e}");
        let last = e.lines().last().unwrap_or_default();
        assert!(
            last.starts_with("flyloop: error: run failed: processes.circuit = [\"/bin/false\"]")
                && last.contains("exit status: 1")
                && last.contains(&format!("fallback.policy = \"{policy}\"")),
            "{policy}: {e}"
        );
        let ev = events(&d);
        assert!(
            ev.iter().any(|v| v["event"] == "peer_lost"
                && v["process"] == "flyloop-sim"
                && v["detected_by"] == "launcher"),
            "{policy}: the sim was not told: {ev:?}"
        );
        assert!(
            !ev.iter().any(|v| v["event"] == "peer_silent"),
            "{policy}: the sim waited out its deadline: {ev:?}"
        );
        // The flight went on to the end, and the files say the run did not succeed.
        let sum = summary(&d);
        assert_eq!(sum["wingbeats_simulated"], 20.0);
        assert_eq!(sum["complete"], false);
        let m = rundir::read_json(&d.join(rundir::MANIFEST)).unwrap();
        assert_eq!(m["complete"], false);
        let id = m["run_id"].as_str().unwrap().to_string();
        assert!(!leftover_shm().iter().any(|f| f.contains(&id)));
    }
}

/// Item 5: a circuit program that never answers is found hung after `silent_after_s`, and the
/// run fails saying it never answered.
#[test]
fn a_circuit_program_that_never_answers_fails_the_run_saying_so() {
    let d = scratch("silent-never-answers").join("run");
    let o = lost_peer_run(
        &d,
        "[\"/bin/sh\", \"-c\", \"exec sleep 60\"]",
        "hold",
        "1.0",
    );
    let e = stderr(&o);
    assert!(!o.status.success(), "exit 0: {e}");
    let last = e.lines().last().unwrap_or_default();
    assert!(
        last.contains("processes.circuit = [\"/bin/sh\",\"-c\",\"exec sleep 60\"]")
            && last.contains("never answered"),
        "{e}"
    );
    assert_eq!(summary(&d)["wingbeats_simulated"], 20.0);
}

/// A circuit file of `n` constant nodes driving one output.
fn wide_circuit(path: &Path, n: usize) {
    let mut t = String::from("[circuit]\nname = \"wide\"\n");
    for i in 0..n {
        t.push_str(&format!(
            "[[node]]\nname = \"c{i}\"\nkind = \"constant\"\nvalue = 0.0\n"
        ));
    }
    t.push_str("[[node]]\nname = \"out\"\nkind = \"output\"\nmode = \"stroke_offset\"\n");
    t.push_str("[[edge]]\nfrom = \"c0\"\nto = \"out\"\nweight = 1.0\n");
    std::fs::write(path, t).unwrap();
}

/// Item 6: a circuit whose snapshot cannot fit the snapshot message is refused by `validate`
/// and by `run` alike, naming the limit, before anything is written. (Before: it passed
/// validate, the circuit process died at wingbeat 1.5 and the run ended 0.)
#[test]
fn a_circuit_too_large_for_its_snapshot_message_is_refused_naming_the_limit() {
    let d = scratch("silent-wide-circuit");
    let c = d.join("wide.toml");
    wide_circuit(&c, 3000);
    let v = run(&["validate", s(&c)]);
    assert!(!v.status.success(), "validate accepted it");
    let ve = stderr(&v);
    assert!(
        ve.contains("wide.toml") && ve.contains("snapshot") && ve.contains("65472 bytes"),
        "{ve}"
    );
    let out = d.join("run");
    let r = run(&[
        "run",
        "--set",
        &format!("circuit.file={}", s(&c)),
        "--set",
        "run.wingbeats=3",
        "--out",
        s(&out),
    ]);
    assert!(!r.status.success(), "run accepted it");
    let re = stderr(&r);
    assert!(
        re.contains("circuit.file") && re.contains("65472 bytes"),
        "{re}"
    );
    assert!(!out.join(rundir::MANIFEST).exists());
    // One that fits is a circuit like any other.
    wide_circuit(&c, 200);
    let v = run(&["validate", s(&c)]);
    assert!(v.status.success(), "{}", stderr(&v));
}

/// Item 9: the rule that a falling fly is neither upright nor recovered is tested on series in
/// `flight`'s summary; `fly.terms = []` (free fall) is refused in the broken corpus. Here: the
/// rule does not misfire on a hovering flight, whose summary keeps its fields (no warnings).
#[test]
fn a_hovering_flight_is_upright_and_its_summary_keeps_its_fields() {
    let d = scratch("silent-hover").join("run");
    let o = run(&[
        "run",
        "--in-process",
        "--set",
        "run.wingbeats=10",
        "--out",
        s(&d),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let sum = summary(&d);
    assert_eq!(sum["stayed_upright"], true);
    // No warning for a flight that started where it was asked to.
    assert!(sum.get("warnings").is_none(), "{sum}");
    assert!(!stderr(&o).contains("warning"), "{}", stderr(&o));
}

/// Item 10: the flybody preset has no hover orbit near hover: `flyloop run` says so on stderr,
/// with that the shipped gains were chosen for the default fly, and so does the summary.
/// (Before: "recovered false" was all it said; the reason was only in the sim's log.)
#[test]
fn a_fly_without_a_hover_orbit_is_said_on_stderr_and_in_the_summary() {
    let d = scratch("silent-flybody").join("run");
    let o = run(&[
        "run",
        "--in-process",
        "--set",
        "fly.preset=flybody",
        "--set",
        "run.wingbeats=4",
        "--out",
        s(&d),
    ]);
    let e = stderr(&o);
    assert!(o.status.success(), "{e}");
    let warning = e
        .lines()
        .find(|l| l.starts_with("flyloop: warning: fly.preset = \"flybody\""))
        .unwrap_or_else(|| panic!("no warning: {e}"));
    assert!(
        warning.contains("no periodic orbit near hover")
            && warning.contains("held-body mean")
            && warning.contains("chosen for the default fly"),
        "{warning}"
    );
    let sum = summary(&d);
    let w = sum["warnings"][0].as_str().unwrap_or_default();
    assert_eq!(format!("flyloop: warning: {w}"), warning);
}

/// Item 11: `--inherit-state` between circuits with no names in common restores nothing, and
/// the swap says so (on stderr, in its `swap_done` detail, which is also a live swap's reply,
/// and as an event); between circuits that share names it says how many values it inherited.
/// (Before: the swap answered ok and only the circuit's log said "restored 0 values".)
#[test]
fn a_swap_that_inherits_nothing_says_so() {
    let d = scratch("silent-inherit-nothing");
    let c = d.join("disjoint.toml");
    std::fs::write(
        &c,
        "[circuit]\nname = \"disjoint\"\n\
         [[node]]\nname = \"zz_zero\"\nkind = \"constant\"\nvalue = 0.0\n\
         [[node]]\nname = \"zz_out\"\nkind = \"output\"\nmode = \"stroke_offset\"\n\
         [[edge]]\nfrom = \"zz_zero\"\nto = \"zz_out\"\nweight = 1.0\n",
    )
    .unwrap();
    for (circuit, nothing) in [(s(&c), true), ("pd-time-delayed", false)] {
        let out = d.join(if nothing { "disjoint" } else { "same" });
        let o = run(&[
            "run",
            "--set",
            "run.wingbeats=8",
            "--swap-at-wingbeat",
            "4",
            "--swap-circuit",
            circuit,
            "--inherit-state",
            "--out",
            s(&out),
        ]);
        let e = stderr(&o);
        assert!(o.status.success(), "{e}");
        let ev = events(&out);
        let done = ev
            .iter()
            .find(|v| v["event"] == "swap_done")
            .unwrap_or_else(|| panic!("no swap_done: {ev:?}"));
        let detail = done["detail"].as_str().unwrap();
        let flagged = ev.iter().any(|v| v["event"] == "inherit_restored_nothing");
        if nothing {
            assert!(detail.contains("restored nothing"), "{detail}");
            assert!(e.contains("restored nothing"), "{e}");
            assert!(flagged, "{ev:?}");
        } else {
            assert!(
                detail.contains("inheriting") && detail.contains("values"),
                "{detail}"
            );
            assert!(!flagged, "{ev:?}");
        }
    }
}
