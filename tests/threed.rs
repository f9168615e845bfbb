//! The fly in three dimensions: the halteres' steady-flight reading after a rate start, and the
//! summary's roll, yaw and tilt fields on flights whose answer is known.

use flyloop_tests::{read_csv, run_ok, scratch, summary};
use std::path::Path;

fn fly(dir: &Path, sets: &[&str]) -> serde_json::Value {
    let mut args = vec!["run", "--in-process"];
    for s in sets {
        args.extend(["--set", s]);
    }
    args.extend(["--out", dir.to_str().unwrap()]);
    run_ok(&args);
    summary(dir)
}

fn column(header: &[String], rows: &[Vec<String>], name: &str) -> Vec<f64> {
    let i = header.iter().position(|h| h == name).unwrap();
    rows.iter().map(|r| r[i].parse().unwrap()).collect()
}

/// `(decoded, true)` body rates (pitch, roll, yaw; rad/s, the protocol's signs) at measurement
/// `m` (one per wingbeat): the rate slots of `exchanges.csv` against the wingbeat mean of the
/// true rate centred on the measurement (the halteres' reading is a whole-cycle fit with half
/// a cycle of lead).
fn decoded_and_true(dir: &Path, m: usize) -> ([f64; 3], [f64; 3]) {
    let (h, rows) = read_csv(&dir.join("exchanges.csv"));
    let decoded = [
        column(&h, &rows, "pitch_rate_rad_s")[m],
        column(&h, &rows, "roll_rate_rad_s")[m],
        column(&h, &rows, "yaw_rate_rad_s")[m],
    ];
    let (h, rows) = read_csv(&dir.join("timeseries.csv"));
    let wb = column(&h, &rows, "wingbeat");
    let (wx, wy, wz) = (
        column(&h, &rows, "omega_x_rad_s"),
        column(&h, &rows, "omega_y_rad_s"),
        column(&h, &rows, "omega_z_rad_s"),
    );
    let m = m as f64;
    let idx: Vec<usize> = (0..wb.len())
        .filter(|&i| wb[i] >= m - 0.5 && wb[i] < m + 0.5)
        .collect();
    let mean = |v: &[f64]| idx.iter().map(|&i| v[i]).sum::<f64>() / idx.len() as f64;
    (decoded, [-mean(&wy), mean(&wx), mean(&wz)])
}

/// Issue 32 item 19: the halteres' steady-flight reading (the reafference taken off every
/// later reading) used to be the reading of the first wingbeat, which after a rate start holds
/// the start's own rotation: the decoded pitch rate after `omega_body_deg_s = [0, -300, 0]`
/// read -0.43 rad/s against a true +4.8 at the second wingbeat, and the fly settled 15 degrees
/// off trim; after a yaw-rate start the yaw rate read -1.3 against +3.6. The reading now takes
/// the rotation the body made over that wingbeat out of it (docs in `sensors::stage`). Each
/// rate start is read with its sign and, on its own axis, within 25% at the second and third
/// wingbeat (pitch and yaw; the roll start with its sign); the pitch-rate start, flown by the
/// review's PD, settles within 1 degree of trim. Fails on the reading of the first wingbeat.
#[test]
fn a_rate_start_does_not_poison_the_steady_flight_reading() {
    let root = scratch("threed-rate-starts");
    for (k, omega) in [(0usize, "[0,-300,0]"), (2, "[0,0,300]"), (1, "[300,0,0]")] {
        let dir = root.join(format!("axis{k}"));
        let s = fly(
            &dir,
            &[
                "sensors.kind=halteres",
                "perturbation.pitch_deg=0",
                &format!("perturbation.omega_body_deg_s={omega}"),
                "run.wingbeats=60",
                "output.samples_per_wingbeat=100",
            ],
        );
        for m in [2, 3] {
            let (d, t) = decoded_and_true(&dir, m);
            assert!(
                d[k].signum() == t[k].signum() && t[k].abs() > 0.5,
                "start {omega}, measurement {m}: decoded {d:?}, true {t:?}"
            );
            if k != 1 {
                assert!(
                    (d[k] - t[k]).abs() < 0.25 * t[k].abs(),
                    "start {omega}, measurement {m}: decoded {d:?}, true {t:?}"
                );
            }
        }
        if k == 0 {
            let last = s["final_pitch_error_deg"].as_f64().unwrap();
            assert!(last.abs() < 1.0, "pitch-rate start settles {last} deg off");
        }
    }
    std::fs::remove_dir_all(&root).ok();
}

/// The summary's lateral fields on flights whose answer is known (gyro, `pid-3axis`): a pure
/// roll start of 20 degrees and a yaw start of 30 degrees. (With the pitch loop off the fly
/// pitches over, pitch being its unstable axis, so the roll start keeps the pitch loop on; the
/// summary's unit tests cover a pure roll with nothing else moving.) The roll
/// start's largest roll error is the start's 20 degrees (give or take the first wingbeat's
/// overshoot), its first tilt from upright the analytic tilt of a roll `phi` about the long
/// axis of a body pitched `p0`, `acos(1 - cos^2 p0 (1 - cos phi))`, and the roll recovers;
/// the yaw start turns the heading back by its 30 degrees and the yaw recovers.
#[test]
fn lateral_summary_fields_on_known_starts() {
    let root = scratch("threed-summary");
    let roll = fly(
        &root.join("roll"),
        &[
            "circuit.file=pid-3axis",
            "perturbation.pitch_deg=0",
            "perturbation.roll_deg=20",
            "run.wingbeats=150",
        ],
    );
    let f = |v: &serde_json::Value, k: &str| {
        v[k].as_f64()
            .unwrap_or_else(|| panic!("{k} missing in {v}"))
    };
    let max_roll = f(&roll, "max_abs_roll_error_deg");
    assert!((20.0..23.0).contains(&max_roll), "{max_roll}");
    assert_eq!(roll["roll_recovered"], true, "{roll}");
    let p0 = f(&roll, "reference_pitch_deg").to_radians();
    let tilt0 = (1.0 - p0.cos().powi(2) * (1.0 - 20f64.to_radians().cos()))
        .acos()
        .to_degrees();
    let max_tilt = f(&roll, "max_tilt_from_upright_deg");
    assert!(
        max_tilt >= tilt0 - 0.5 && max_tilt < tilt0 + 3.0,
        "{max_tilt} against {tilt0}"
    );
    assert_eq!(roll["stayed_upright"], true);

    let yaw = fly(
        &root.join("yaw"),
        &[
            "circuit.file=pid-3axis",
            "perturbation.pitch_deg=0",
            "perturbation.yaw_deg=30",
            "run.wingbeats=150",
        ],
    );
    let turn = f(&yaw, "heading_change_deg");
    assert!((turn + 30.0).abs() < 2.0, "{turn}");
    assert_eq!(yaw["yaw_recovered"], true, "{yaw}");
    assert!((f(&yaw, "max_abs_yaw_error_deg") - 30.0).abs() < 2.0);
    assert_eq!(yaw["recovered_all_axes"], true, "{yaw}");
    std::fs::remove_dir_all(&root).ok();
}
