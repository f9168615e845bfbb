//! What a run and a study write, read the way a researcher reads them: the unwrapped pitch
//! column, the raised-delay note, the sweep table's axis names and the stability diagram's
//! data, through the real executables.

use flyloop_tests::{flyloop, read_csv, run_ok, rundir, scratch, summary};
use std::path::Path;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn column(header: &[String], rows: &[Vec<String>], name: &str) -> Vec<f64> {
    let c = header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {header:?}"));
    rows.iter().map(|r| r[c].parse().unwrap()).collect()
}

/// `pitch_from_trim_deg` is the unwrapped pitch the summary measures: equal, bit for bit, to
/// the sim's unwrapping of the quaternions of the same rows, and to the summary's first and
/// largest pitch error; unlike the Euler pitch, it reads 90 at a 90-degree start.
#[test]
fn timeseries_has_the_summarys_unwrapped_pitch_from_trim() {
    let d = scratch("outputs-pitch");
    let run = d.join("pitch90");
    run_ok(&[
        "run",
        "--set",
        "perturbation.pitch_deg=90",
        "--set",
        "circuit.file=pid-pitch",
        "--set",
        "run.wingbeats=30",
        "--out",
        s(&run),
    ]);
    let (h, rows) = read_csv(&run.join("timeseries.csv"));
    let from_trim = column(&h, &rows, "pitch_from_trim_deg");
    let q: Vec<[f64; 4]> = {
        let c: Vec<Vec<f64>> = ["qw", "qx", "qy", "qz"]
            .iter()
            .map(|n| column(&h, &rows, n))
            .collect();
        (0..rows.len())
            .map(|i| [c[0][i], c[1][i], c[2][i], c[3][i]])
            .collect()
    };
    let info: serde_json::Value = rundir::read_json(&run.join(rundir::SIM_INFO)).unwrap();
    let reference = info["reference_pitch_deg"].as_f64().unwrap();
    let expected = sim::pitch::unwrapped_pitch_from_trim_deg(&q, reference);
    assert_eq!(
        from_trim, expected,
        "the column is not the sim's unwrapped pitch"
    );
    let sum = summary(&run);
    assert_eq!(sum["initial_pitch_error_deg"].as_f64(), Some(from_trim[0]));
    let largest = from_trim.iter().fold(0.0f64, |m, p| m.max(p.abs()));
    assert_eq!(sum["max_abs_pitch_error_deg"].as_f64(), Some(largest));
    assert!((from_trim[0] - 90.0).abs() < 2.0, "{}", from_trim[0]);
    // The Euler pitch has folded back below vertical: it is not the distance from trim.
    let euler = column(&h, &rows, "pitch_deg");
    assert!(
        (euler[0] - reference - from_trim[0]).abs() > 45.0,
        "{} {}",
        euler[0],
        from_trim[0]
    );
}

/// A delay shorter than the wait for the next exchange boundary is flown as asked (design
/// §2: the schedule adds an exchange where a command is due before the next boundary). Before
/// every delay was honoured, Td = 0.25 at the default half-wingbeat rhythm was raised to 0.5
/// and this run said so on stderr; now no command is marked raised, nothing is said, and the
/// summary's applied delays are the requested one to the step.
#[test]
fn a_delay_shorter_than_an_interval_is_flown_as_asked_and_the_summary_says_so() {
    let d = scratch("outputs-short-delay");
    let dir = d.join("short");
    let out = flyloop()
        .args([
            "run",
            "--set",
            "run.wingbeats=20",
            "--set",
            "schedule.delay_wingbeats=0.25",
        ])
        .args(["--out", s(&dir)])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{err}");
    assert!(
        !err.contains("is raised for") && !err.contains("later than asked"),
        "{err}"
    );
    let (h, rows) = read_csv(&dir.join("exchanges.csv"));
    assert!(!rows.is_empty());
    let marked = column(&h, &rows, "raised")
        .iter()
        .filter(|r| **r != 0.0)
        .count();
    assert_eq!(marked, 0, "no command acts later than asked in lockstep");
    let sum = summary(&dir);
    assert_eq!(
        sum["delay_raised"]["measurements"].as_u64(),
        Some(0),
        "{sum}"
    );
    assert_eq!(sum["delay_raised_measurements"].as_u64(), Some(0), "{sum}");
    for k in ["applied_delay_wingbeats_min", "applied_delay_wingbeats_max"] {
        let v = sum[k].as_f64().unwrap_or(f64::NAN);
        // 0.25 wingbeat is 25 steps of the default 100 per wingbeat.
        assert!((v - 0.25).abs() < 1e-9, "{k} = {v}: {sum}");
    }
}

/// `results.csv` heads its axis columns with the axis names that `flyloop plot --heatmap`
/// takes; the names and the dotted paths both work there, `results.columns.json` maps one to
/// the other, and a table headed by paths (older versions) still plots.
#[test]
fn results_columns_carry_the_axis_names_that_plot_takes() {
    let d = scratch("outputs-sweep");
    let f = d.join("names.toml");
    std::fs::write(
        &f,
        "[sweep]\nname = \"names\"\n[base]\nrun.wingbeats = 10\n\
         [[axis]]\npath = \"schedule.sensing_interval_wingbeats\"\nvalues = [0.5, 1.0]\n\
         [[axis]]\npath = \"schedule.delay_wingbeats\"\nname = \"delay\"\nvalues = [0.5, 1.0]\n",
    )
    .unwrap();
    let out = d.join("out");
    run_ok(&["sweep", s(&f), "--jobs", "2", "--out", s(&out)]);
    let (h, rows) = read_csv(&out.join("results.csv"));
    assert_eq!(&h[2..4], ["Ts", "delay"], "{h:?}");
    assert_eq!(rows.len(), 4);
    let cols: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.columns.json")).unwrap())
            .unwrap();
    let named = |n: &str| {
        cols["columns"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["column"] == n)
            .cloned()
            .unwrap_or_else(|| panic!("{n} not in {cols}"))
    };
    assert_eq!(named("Ts")["path"], "schedule.sensing_interval_wingbeats");
    assert_eq!(named("delay")["path"], "schedule.delay_wingbeats");
    assert_eq!(named("delay")["unit"], "wingbeats");
    assert_eq!(
        cols["columns"].as_array().unwrap().len(),
        h.len(),
        "one entry per column"
    );

    let plot = |spec: &str| {
        run_ok(&["plot", s(&out), "--heatmap", spec])
            .trim()
            .to_string()
    };
    let by_name = plot("Ts,delay,recovery_wingbeats");
    let by_path =
        plot("schedule.sensing_interval_wingbeats,schedule.delay_wingbeats,recovery_wingbeats");
    let mixed = plot("Ts,schedule.delay_wingbeats,recovery_wingbeats");
    assert!(
        by_name.ends_with("heatmap-recovery_wingbeats-Ts-delay.png"),
        "{by_name}"
    );
    assert_eq!(by_name, by_path);
    assert_eq!(by_name, mixed);
    assert!(Path::new(&by_name).is_file());
    run_ok(&["plot", s(&out), "--lines", "schedule.delay_wingbeats"]);

    // A table an older version wrote, headed by paths.
    let text = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let (head, body) = text.split_once('\n').unwrap();
    let old = head.replacen(
        "Ts,delay",
        "schedule.sensing_interval_wingbeats,schedule.delay_wingbeats",
        1,
    );
    std::fs::write(out.join("results.csv"), format!("{old}\n{body}")).unwrap();
    std::fs::remove_file(&by_name).unwrap();
    assert_eq!(plot("Ts,delay,recovery_wingbeats"), by_name);
    assert!(Path::new(&by_name).is_file());
}

/// The stability diagram plots the moduli of the multipliers (not their real parts): the CSV
/// written beside the figure, which holds what it draws, has |mu| of every multiplier the
/// command reports, and where the leading pair is complex its modulus exceeds its real part.
#[test]
fn the_stability_diagram_draws_the_moduli_of_the_multipliers() {
    let d = scratch("outputs-stability");
    let stem = d.join("stability-vertical");
    let text = run_ok(&[
        "analyze",
        "floquet",
        "--sweep",
        "-0.2:0.2:0.2",
        "--json",
        "--plot",
        s(&stem),
    ]);
    let j: serde_json::Value = serde_json::from_str(&text).unwrap();
    let points = j["points"].as_array().unwrap();
    assert_eq!(points.len(), 3, "{j}");
    for ext in ["png", "svg"] {
        assert!(stem.with_extension(ext).is_file(), "{ext}");
    }
    let (h, rows) = read_csv(&stem.with_extension("csv"));
    assert_eq!(rows.len(), 3);
    let mut complex_seen = false;
    for (p, row) in points.iter().zip(&rows) {
        let ms = p["multipliers"].as_array().unwrap();
        for (k, m) in ms.iter().enumerate() {
            let (re, im) = (m["re"].as_f64().unwrap(), m["im"].as_f64().unwrap());
            let c = h
                .iter()
                .position(|x| *x == format!("mu{}_abs", k + 1))
                .unwrap();
            let plotted: f64 = row[c].parse().unwrap();
            let modulus = re.hypot(im);
            assert!(
                (plotted - modulus).abs() <= 1e-12 * modulus,
                "mu{}: plotted {plotted}, |mu| {modulus}",
                k + 1
            );
            if k == 0 && im.abs() > 1e-6 {
                complex_seen = true;
                assert!(plotted > re.abs(), "{plotted} {re}");
            }
        }
    }
    assert!(
        complex_seen,
        "near hover the leading multipliers are a complex pair"
    );
}
