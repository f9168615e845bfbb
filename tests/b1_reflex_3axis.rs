//! The b1 reflex in three axes (issue 27), through the three real processes: sensilla spikes
//! of both halteres in the sensor process, MNb1, Mb1 and the yaw pathway's MNy in the circuit
//! process, per-wing stroke offsets, the amplitude and the wing-pitch asymmetry in the sim.

use flyloop_tests::{read_csv, run_ok, scratch, summary};
use std::path::Path;

fn fly(dir: &Path, sets: &[&str]) -> serde_json::Value {
    let mut args = vec!["run", "--set", "sensors.kind=halteres"];
    for s in sets {
        args.extend(["--set", s]);
    }
    args.extend(["--out", dir.to_str().unwrap()]);
    run_ok(&args);
    summary(dir)
}

fn report(name: &str, s: &serde_json::Value) {
    println!(
        "{name}: upright {}, recovered pitch {} roll {} yaw {}, RMS pitch {:.2} roll {:.2} yaw {:.2} deg, largest tilt {:.1} deg, 30 deg crossed (pitch, roll, yaw) at {:?} {:?} {:?}",
        s["stayed_upright"], s["recovered"], s["roll_recovered"], s["yaw_recovered"],
        s["rms_pitch_error_deg"].as_f64().unwrap(), s["rms_roll_error_deg"].as_f64().unwrap(),
        s["rms_yaw_error_deg"].as_f64().unwrap(), s["max_tilt_from_upright_deg"].as_f64().unwrap(),
        s["pitch_error_crossed_30deg_at_wingbeat"].as_f64(),
        s["roll_error_crossed_30deg_at_wingbeat"].as_f64(),
        s["yaw_error_crossed_30deg_at_wingbeat"].as_f64(),
    );
}

/// The three-axis gusts of `scenarios/three-axis-gusts.toml` (seed 25), from steady hover.
const GUSTS: [&str; 6] = [
    "perturbation.pitch_deg=0",
    "gusts.seed=25",
    "gusts.rate_per_wingbeat=1.0",
    "gusts.duration_wingbeats=0.5",
    "gusts.torque_sd_body_nm=[2e-10, 2e-10, 2e-10]",
    "gusts.force_sd_body_n=[1e-6, 1e-6, 1e-6]",
];

/// Issue 27: started 10 or 30 degrees rolled, or 30 degrees yawed, from trimmed hover, the
/// three-axis `b1-reflex` keeps the fly upright for 500 wingbeats, where the pitch-only reflex
/// `b1-reflex-pitch` turns over in every one of these starts, and so do both axes' silencings:
/// `b1-reflex-silenced` (MNb1 silent) and `b1-reflex-yaw-silenced` (MNy silent).
///
/// What the reflex recovers (the summary's sense: every axis within 5 degrees from some
/// wingbeat to the end, `recovery_all_axes_wingbeats`; for yaw the heading back to the one
/// before the start), measured: from the 10-degree roll start from wingbeat 50.65, from the
/// 30-degree roll start from 170.75, from the 30-degree yaw start from 41.85 (the heading comes
/// back through the heading input: the test below). On the set before the angle inputs (df308b2)
/// these assertions failed for the 30-degree roll start (the heading ended 118 degrees off) and
/// the yaw start (the heading held at 28 degrees off); the 10-degree start recovered only from
/// wingbeat 471.8.
#[test]
fn b1_reflex_holds_roll_and_yaw_starts_and_its_silencings_do_not() {
    let d = scratch("b1-reflex-3axis-starts");
    let starts: [(&str, &[&str]); 3] = [
        (
            "roll10",
            &["perturbation.pitch_deg=0", "perturbation.roll_deg=10"],
        ),
        (
            "roll30",
            &["perturbation.pitch_deg=0", "perturbation.roll_deg=30"],
        ),
        (
            "yaw30",
            &["perturbation.pitch_deg=0", "perturbation.yaw_deg=30"],
        ),
    ];
    for (start, sets) in starts {
        for circuit in [
            "b1-reflex",
            "b1-reflex-pitch",
            "b1-reflex-silenced",
            "b1-reflex-yaw-silenced",
        ] {
            let file = format!("circuit.file={circuit}");
            let mut all = vec!["run.wingbeats=500", file.as_str()];
            all.extend_from_slice(sets);
            let s = fly(&d.join(format!("{start}-{circuit}")), &all);
            report(&format!("{start} {circuit}"), &s);
            if circuit != "b1-reflex" {
                assert_eq!(
                    s["stayed_upright"], false,
                    "{start}: {circuit} stayed upright"
                );
                continue;
            }
            assert_eq!(s["stayed_upright"], true, "{start}: {circuit} turned over");
            assert!(s["rms_tilt_from_upright_deg"].as_f64().unwrap() < 8.0);
            // Largest tilt measured: 6.8, 20.1 and 5.0 degrees.
            assert!(s["max_tilt_from_upright_deg"].as_f64().unwrap() < 30.0);
            let all = s["recovery_all_axes_wingbeats"].as_f64();
            assert!(
                all.is_some_and(|w| w < 250.0),
                "{start}: every axis recovered from wingbeat {all:?}"
            );
        }
    }
    std::fs::remove_dir_all(&d).ok();
}

/// Why `b1-reflex` has a heading input (the `yaw_rad` afferent, weight `K_VIS`; it stands for
/// the fly's visual heading reference, and on `sensors.kind = "halteres"` it reads the haltere
/// stage's integrated heading, started from the true attitude). A 30-degree yaw start is the
/// hover turned about the vertical, which no rate sense can tell from the unturned hover: with
/// the heading input's weight at 0 the haltere pathways alone hold the heading near where it
/// started (measured: 28.4 degrees off at the end; the summary's `yaw_recovered` false), and
/// with it the heading comes back and every axis recovers (`recovery_all_axes_wingbeats` not
/// null). On the circuit before the heading input (df308b2) the second half failed: the
/// heading was held at 28 degrees off.
#[test]
fn the_heading_input_brings_a_yaw_start_back_and_the_haltere_pathways_alone_do_not() {
    let d = scratch("b1-reflex-3axis-heading");
    let start = [
        "run.wingbeats=500",
        "circuit.file=b1-reflex",
        "perturbation.pitch_deg=0",
        "perturbation.yaw_deg=30",
    ];
    let mut blind = start.to_vec();
    blind.push("circuit.params.K_VIS=0");
    let s = fly(&d.join("no-heading-input"), &blind);
    report("yaw30 b1-reflex, K_VIS = 0", &s);
    assert_eq!(s["stayed_upright"], true);
    assert_eq!(
        s["yaw_recovered"], false,
        "the heading came back without its input"
    );
    let off = s["final_yaw_error_deg"].as_f64().unwrap();
    assert!(off.abs() > 5.0, "heading {off} degrees off at the end");
    let s = fly(&d.join("heading-input"), &start);
    report("yaw30 b1-reflex", &s);
    assert_eq!(s["yaw_recovered"], true, "the heading did not come back");
    assert!(
        s["recovery_all_axes_wingbeats"].as_f64().is_some(),
        "not every axis recovered"
    );
    std::fs::remove_dir_all(&d).ok();
}

/// A yaw perturbation the halteres can feel (Ristroph et al. 2010's experiment, on the
/// halteres with the default schedule): a yaw torque pulse of 1.3e-9 N m for 1.75 wingbeats
/// from wingbeat 5, which turns the fly by about 30 degrees. `b1-reflex` stops the turn, keeps
/// the fly upright (measured: the heading at most 38.9 degrees from its start) and brings the
/// heading back (within 5 degrees from wingbeat 248.6; 2.4 degrees off at the end) through its
/// heading input. Before the angle inputs (df308b2) the heading stayed where the pulse left it
/// (32.4 degrees off), so the recovery assertion failed; before the integrators (0913bf5) the
/// same pulse set the fly turning to 159.9 degrees.
#[test]
fn b1_reflex_stops_the_turn_of_a_yaw_torque_pulse_and_brings_the_heading_back() {
    let d = scratch("b1-reflex-3axis-yaw-pulse");
    let s = fly(
        &d,
        &[
            "run.wingbeats=500",
            "circuit.file=b1-reflex",
            "perturbation.pitch_deg=0",
            "perturbation.pulse.start_wingbeats=5.0",
            "perturbation.pulse.duration_wingbeats=1.75",
            "perturbation.pulse.torque_body_nm=[0.0, 0.0, 1.3e-9]",
        ],
    );
    report("yaw pulse b1-reflex", &s);
    assert_eq!(s["stayed_upright"], true);
    let h = s["max_abs_yaw_error_deg"].as_f64().unwrap();
    assert!(h > 20.0 && h < 45.0, "heading at most {h} degrees off");
    assert_eq!(s["yaw_recovered"], true, "the heading did not come back");
    std::fs::remove_dir_all(&d).ok();
}

/// The three-axis reflex still holds pitch as the pitch-only one does: from the default 30
/// degrees nose-up it recovers (measured: within 5 degrees from wingbeat 62.5 on, RMS pitch
/// error 0.3 degrees over the flight) and stays upright, roll and yaw untouched.
#[test]
fn b1_reflex_recovers_from_the_default_pitch_start() {
    let d = scratch("b1-reflex-3axis-pitch");
    let s = fly(&d, &["run.wingbeats=500", "circuit.file=b1-reflex"]);
    report("pitch30 b1-reflex", &s);
    assert_eq!(s["stayed_upright"], true);
    assert_eq!(s["recovered"], true);
    assert!(s["recovery_wingbeats"].as_f64().unwrap() < 100.0);
    assert!(s["rms_pitch_error_deg"].as_f64().unwrap() < 2.0);
    std::fs::remove_dir_all(&d).ok();
}

/// Under the three-axis gusts of `scenarios/three-axis-gusts.toml` (seed 25) for 500 wingbeats
/// from steady hover, `b1-reflex` keeps the fly upright; with MNb1 silenced, with the yaw
/// pathway silenced, or with the pitch-only reflex, the fly turns over and falls.
#[test]
fn under_three_axis_gusts_b1_reflex_stays_upright_and_the_silenced_circuits_fall() {
    let d = scratch("b1-reflex-3axis-gusts");
    let mut alt = Vec::new();
    for circuit in [
        "b1-reflex",
        "b1-reflex-silenced",
        "b1-reflex-yaw-silenced",
        "b1-reflex-pitch",
    ] {
        let file = format!("circuit.file={circuit}");
        let mut all = vec!["run.wingbeats=500", file.as_str()];
        all.extend_from_slice(&GUSTS);
        let s = fly(&d.join(circuit), &all);
        report(&format!("gusts {circuit}"), &s);
        assert_eq!(
            s["stayed_upright"],
            circuit == "b1-reflex",
            "{circuit}: stayed upright {}",
            s["stayed_upright"]
        );
        alt.push(s["altitude_lost_m"].as_f64().unwrap());
    }
    for (k, a) in alt.iter().enumerate().skip(1) {
        assert!(
            *a > 10.0 * alt[0],
            "circuit {k} lost {a} m, b1-reflex {}",
            alt[0]
        );
    }
    std::fs::remove_dir_all(&d).ok();
}

/// The three fields added to the shipped sensilla file for the three-axis reflex leave the
/// pitch-only reflex's flights unchanged to the bit: `b1-reflex-pitch` reads field 1 only, and
/// the added fields' spikes neither move it nor crowd it out of the measurement messages. The
/// same flight with a sensilla file of the first two fields alone writes the same
/// `timeseries.csv` and `exchanges.csv`.
#[test]
fn the_added_sensilla_fields_leave_the_pitch_only_reflex_unchanged() {
    let d = scratch("b1-reflex-3axis-fields");
    let shipped = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("halteres/sensilla-drosophila.toml"),
    )
    .unwrap();
    let cut = shipped
        .find("# Fields 2 to 4")
        .expect("the shipped file marks its added fields");
    let sources = shipped.find("\n[sources]").unwrap();
    let two = format!("{}{}", &shipped[..cut], &shipped[sources + 1..]);
    std::fs::create_dir_all(&d).unwrap();
    let two_file = d.join("two-fields.toml");
    std::fs::write(&two_file, two).unwrap();
    let two_set = format!("sensors.sensilla_file={}", two_file.display());
    let base = ["run.wingbeats=150", "circuit.file=b1-reflex-pitch"];
    fly(&d.join("shipped"), &base);
    let mut with_two = base.to_vec();
    with_two.push(two_set.as_str());
    fly(&d.join("two"), &with_two);
    for f in ["timeseries.csv", "exchanges.csv"] {
        let (a, b) = (
            read_csv(&d.join("shipped").join(f)),
            read_csv(&d.join("two").join(f)),
        );
        assert_eq!(a, b, "{f} differs");
    }
    std::fs::remove_dir_all(&d).ok();
}
