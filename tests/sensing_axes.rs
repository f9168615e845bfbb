//! The per-axis sensing diagrams (issue 26): the shipped roll, yaw and three-axis sweep files
//! validate, and the roll diagram's boundary lies where the linear roll curve shipped beside it
//! says, on both sides, through the in-process sweep.

use flyloop_tests::{read_csv, run_ok, scratch};
use std::path::Path;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Every per-axis diagram parses, validates point by point, and draws its own axis: the roll
/// diagram starts from a roll and draws roll with the roll recovery as its line, and so on.
#[test]
fn the_axis_diagrams_validate_and_each_draws_its_axis() {
    for (stem, start, metric, boundary) in [
        (
            "roll",
            &["roll_deg"][..],
            "rms_roll_error_deg",
            "roll_recovered",
        ),
        (
            "yaw",
            &["yaw_deg"][..],
            "rms_yaw_error_deg",
            "yaw_recovered",
        ),
        (
            "3axis",
            &["pitch_deg", "roll_deg", "yaw_deg"][..],
            "rms_tilt_from_upright_deg",
            "recovered_all_axes",
        ),
    ] {
        for (suffix, kind) in [("", "gyro"), ("-halteres", "halteres")] {
            let f = root().join(format!(
                "scenarios/sensing-phase-diagram-{stem}{suffix}.toml"
            ));
            let out = run_ok(&["validate", f.to_str().unwrap()]);
            assert!(
                out.contains("sweep OK: 1023 points"),
                "{}: {out}",
                f.display()
            );
            let t: toml::Table = toml::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
            let base = t["base"].as_table().unwrap();
            assert_eq!(
                base["sensors"]["kind"].as_str(),
                Some(kind),
                "{}",
                f.display()
            );
            assert_eq!(
                base["circuit"]["file"].as_str(),
                Some("pd-time-delayed-3axis"),
                "{}",
                f.display()
            );
            for s in start {
                let v = base["perturbation"][*s].as_float().unwrap();
                assert!(v > 5.0 && v <= 20.0, "{}: {s} = {v}", f.display());
            }
            let h = &t["plot"]["heatmap"][0];
            assert_eq!(h["metric"].as_str(), Some(metric), "{}", f.display());
            assert_eq!(h["boundary"].as_str(), Some(boundary), "{}", f.display());
        }
    }
}

/// The delays over which the linear roll loop at `ts` is stable, from the shipped three-axis
/// critical-delay table: from 0 to its critical delay when roll is stable at Td = 0, else its
/// window (first stable delay of the scan, critical delay from there).
fn linear_roll_window(ts: f64) -> (f64, f64) {
    let (h, rows) = read_csv(&root().join("docs/closed-loop-critical-delay-3axis.csv"));
    let col = |n: &str| h.iter().position(|c| c == n).unwrap();
    let r = rows
        .iter()
        .find(|r| r[col("Ts_wingbeats")].parse::<f64>().unwrap() == ts)
        .unwrap();
    if let Ok(c) = r[col("critical_delay_roll_wingbeats")].parse::<f64>() {
        return (0.0, c);
    }
    (
        r[col("stable_from_roll_wingbeats")].parse().unwrap(),
        r[col("window_critical_delay_roll_wingbeats")]
            .parse()
            .unwrap(),
    )
}

/// At Ts = 1 the linear roll loop of the shipped gains is stable from Td = 0 to 0.906 wingbeat
/// (`docs/closed-loop-critical-delay-3axis.csv`, the flight-rule gains of
/// `pd-time-delayed-3axis`; the linear rule's gains of the -linear variant were stable to 0.97).
/// Flown from the roll diagram's start through the in-process sweep (120 wingbeats, the
/// diagram's length), a delay inside that range recovers its roll and one a quarter wingbeat
/// beyond its upper edge does not. (An earlier set of gains was stable only in a window, 0.25 to
/// 0.72; below a window's lower edge the linearly unstable mode was a flip of the sampled roll
/// rate that saturates within a degree of roll, which the 5-degree recovery cannot see; the test
/// does not claim such an edge.)
#[test]
fn the_roll_diagram_boundary_lies_where_the_linear_roll_curve_says() {
    let (from, upper) = linear_roll_window(1.0);
    assert!(from < upper, "{from} {upper}");
    let inside = (from + upper) / 2.0;
    let beyond = upper + 0.25;
    let shipped = root().join("scenarios/sensing-phase-diagram-roll.toml");
    let t: toml::Table = toml::from_str(&std::fs::read_to_string(&shipped).unwrap()).unwrap();
    let mut base = t["base"].as_table().unwrap().clone();
    base.insert("run".into(), toml::toml! { wingbeats = 120 }.into());
    let mut sweep = toml::Table::new();
    sweep.insert(
        "sweep".into(),
        toml::toml! { name = "roll-boundary" description = "two cells of the roll diagram" }.into(),
    );
    sweep.insert("base".into(), base.into());
    let axes: toml::Value = toml::from_str::<toml::Table>(&format!(
        "[[axis]]\npath = \"schedule.sensing_interval_wingbeats\"\nname = \"Ts\"\nvalues = [1.0]\n\
         [[axis]]\npath = \"schedule.delay_wingbeats\"\nname = \"Td\"\nvalues = [{inside}, {beyond}]\n"
    ))
    .unwrap()["axis"]
        .clone();
    sweep.insert("axis".into(), axes);
    let d = scratch("sensing-axes-roll-boundary");
    let f = d.join("roll-boundary.toml");
    std::fs::write(&f, toml::to_string(&sweep).unwrap()).unwrap();
    let out = d.join("out");
    run_ok(&[
        "sweep",
        f.to_str().unwrap(),
        "--in-process",
        "--jobs",
        "2",
        "--no-plots",
        "--out",
        out.to_str().unwrap(),
    ]);
    let (h, rows) = read_csv(&out.join("results.csv"));
    let col = |n: &str| h.iter().position(|c| c == n).unwrap();
    let verdict = |td: f64| {
        let r = rows
            .iter()
            .find(|r| r[col("Td")].parse::<f64>().unwrap() == td)
            .unwrap();
        assert_eq!(r[col("status")], "ok", "{r:?}");
        (
            r[col("roll_recovered")] == "true",
            r[col("rms_roll_error_deg")].parse::<f64>().unwrap(),
        )
    };
    let (ok_in, rms_in) = verdict(inside);
    let (ok_out, rms_out) = verdict(beyond);
    assert!(
        ok_in,
        "Td {inside} (inside the linear window): roll RMS {rms_in}"
    );
    assert!(!ok_out, "Td {beyond} (beyond it): roll RMS {rms_out}");
    assert!(rms_out > 5.0 * rms_in, "{rms_in} {rms_out}");
}
