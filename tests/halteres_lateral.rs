//! The halteres' roll and yaw readings in free flight (issue 25): after a 10-degree roll start,
//! with `pid-3axis` holding all three axes on the halteres, the decoded roll and yaw rates that
//! reach the circuit (`exchanges.csv`) follow the body's true rates (`timeseries.csv`), and
//! the three-axis controllers hold the fly through the three processes.

use flyloop_tests::{read_csv, run_ok, scratch, summary};
use std::collections::HashMap;
use std::path::Path;

/// Flies `sets` (in-process when `in_process`) into `dir`.
fn fly(dir: &Path, sets: &[&str], in_process: bool) {
    let mut args = vec!["run"];
    if in_process {
        args.push("--in-process");
    }
    for s in sets {
        args.extend(["--set", s]);
    }
    args.extend(["--out", dir.to_str().unwrap()]);
    run_ok(&args);
}

/// Flies `common` through the three processes into `dir/new`, then with the former values
/// `former` added into `dir/old`, and returns both summaries: the second flight checks that
/// the former values still fail, so a test shows the retune, not a change elsewhere.
fn new_and_former(
    dir: &Path,
    common: &[&str],
    former: &[&str],
) -> (serde_json::Value, serde_json::Value) {
    fly(&dir.join("new"), common, false);
    let mut old = common.to_vec();
    old.extend_from_slice(former);
    fly(&dir.join("old"), &old, false);
    (summary(&dir.join("new")), summary(&dir.join("old")))
}

fn column(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"))
}

/// RMS over wingbeats `from..=to` of the decoded roll and yaw rate less the body's true rate
/// averaged over the wingbeat before the measurement (the decoder's window, trapezoid weights
/// over `timeseries.csv`'s rows), and the RMS of that true rate; rad/s, (roll, yaw).
fn lateral_errors(dir: &Path, from: f64, to: f64) -> ([f64; 2], [f64; 2]) {
    let (th, rows) = read_csv(&dir.join("timeseries.csv"));
    let (step, wx, wz) = (
        column(&th, "step"),
        column(&th, "omega_x_rad_s"),
        column(&th, "omega_z_rad_s"),
    );
    let omega: HashMap<u64, [f64; 2]> = rows
        .iter()
        .map(|r| {
            (
                r[step].parse().unwrap(),
                [r[wx].parse().unwrap(), r[wz].parse().unwrap()],
            )
        })
        .collect();
    let stride: u64 = rows[1][step].parse::<u64>().unwrap() - rows[0][step].parse::<u64>().unwrap();
    let spw = 100; // the default scenario's steps per wingbeat
    let (eh, ex) = read_csv(&dir.join("exchanges.csv"));
    let (ss, rr, yr) = (
        column(&eh, "sample_step"),
        column(&eh, "roll_rate_rad_s"),
        column(&eh, "yaw_rate_rad_s"),
    );
    let (mut err, mut tru, mut n) = ([0.0; 2], [0.0; 2], 0.0);
    for r in &ex {
        let s: u64 = r[ss].parse().unwrap();
        let wb = s as f64 / spw as f64;
        if wb < from || wb > to {
            continue;
        }
        let k = spw / stride;
        let mut mean = [0.0; 2];
        for j in 0..=k {
            let w = if j == 0 || j == k { 0.5 } else { 1.0 };
            let o = omega[&(s - spw + j * stride)];
            mean[0] += w * o[0] / k as f64;
            mean[1] += w * o[1] / k as f64;
        }
        let decoded = [r[rr].parse::<f64>().unwrap(), r[yr].parse::<f64>().unwrap()];
        for i in 0..2 {
            err[i] += (decoded[i] - mean[i]).powi(2);
            tru[i] += mean[i].powi(2);
        }
        n += 1.0;
    }
    assert!(n >= 30.0, "{n} measurements");
    (err.map(|e| (e / n).sqrt()), tru.map(|t| (t / n).sqrt()))
}

/// After a 10-degree roll start, `pid-3axis` on the halteres, in-process, 60 wingbeats: over
/// wingbeats 2 to 40 the decoded roll and yaw rates follow the true wingbeat-mean rates within
/// 3 rad/s RMS each (measured: 0.89 roll, 1.67 yaw, against true rates of 5.6 and 2.4 RMS).
/// The decoder before the efference copy (and its steady-flight reading of the calibrated
/// hover) fails it: 11.2 rad/s roll and 10.4 yaw, and the fly tumbles (the same numbers come
/// back with `sensors.efference_copy=false`, `sensors.lateral_lead_wingbeats=0.5` and
/// `sensors.roll_leak_wingbeats=6`, the old decoder bit for bit, which the second half of this
/// test flies).
#[test]
fn decoded_roll_and_yaw_rates_follow_the_true_ones_after_a_roll_start() {
    let d = scratch("halteres-lateral");
    let common = [
        "sensors.kind=halteres",
        "circuit.file=pid-3axis",
        "perturbation.pitch_deg=0",
        "perturbation.roll_deg=10",
        "run.wingbeats=60",
    ];
    fly(&d.join("new"), &common, true);
    let (err, tru) = lateral_errors(&d.join("new"), 2.0, 40.0);
    println!(
        "efference copy: RMS error roll {:.2}, yaw {:.2} rad/s (true RMS {:.2}, {:.2})",
        err[0], err[1], tru[0], tru[1]
    );
    assert!(err[0] < 3.0 && err[1] < 3.0, "{err:?} rad/s");
    // The true rates are not small: the test is not passed by a fly that does not move.
    assert!(tru[0] > 2.0 && tru[1] > 1.0, "{tru:?}");

    let mut old = common.to_vec();
    old.extend([
        "sensors.efference_copy=false",
        "sensors.lateral_lead_wingbeats=0.5",
        "sensors.roll_leak_wingbeats=6",
    ]);
    fly(&d.join("old"), &old, true);
    let (err_old, _) = lateral_errors(&d.join("old"), 2.0, 40.0);
    println!(
        "old decoder: RMS error roll {:.2}, yaw {:.2} rad/s",
        err_old[0], err_old[1]
    );
    assert!(err_old[0] > 3.0 && err_old[1] > 3.0, "{err_old:?}");
    std::fs::remove_dir_all(&d).ok();
}

/// Through the three processes: `pid-3axis` on the halteres recovers from a 10-degree roll
/// start and a 30-degree yaw start (every axis within 5 degrees to the end), 150 wingbeats.
#[test]
fn pid_3axis_holds_roll_and_yaw_on_the_halteres_through_the_processes() {
    let d = scratch("halteres-lateral-processes");
    for (name, start) in [
        ("roll", "perturbation.roll_deg=10"),
        ("yaw", "perturbation.yaw_deg=30"),
    ] {
        let dir = d.join(name);
        fly(
            &dir,
            &[
                "sensors.kind=halteres",
                "circuit.file=pid-3axis",
                "perturbation.pitch_deg=0",
                start,
                "run.wingbeats=150",
            ],
            false,
        );
        let s = summary(&dir);
        assert_eq!(s["recovered_all_axes"], true, "{name}: {s}");
        assert_eq!(s["stayed_upright"], true, "{name}");
    }
    std::fs::remove_dir_all(&d).ok();
}

/// Through the three processes: `pid-3axis` on the halteres recovers on every axis from the
/// combined pitch/roll/yaw start of 20/20/20 degrees (100 wingbeats; every axis within 5
/// degrees from wingbeat 47.1 to the end, measured in-process). Before its lateral gains were
/// retuned on the halteres (`circuits/pid-3axis.toml`; the former K_P_ROLL 0.1, K_I_ROLL 0.001,
/// K_P_YAW 0.05, which the second flight gives) it did not: after that start the roll swung
/// slowly (RMS roll error 3.7 deg over the second half, back within 5 degrees only from
/// wingbeat 85.2) and the yaw never settled within 5 degrees; the same in 200 wingbeats, where
/// the roll does not settle either. The second flight checks that the former gains still fail,
/// so the test shows the retune, not a change elsewhere.
#[test]
fn pid_3axis_recovers_from_a_combined_start_on_the_halteres_through_the_processes() {
    let d = scratch("halteres-lateral-combined");
    let common = [
        "sensors.kind=halteres",
        "circuit.file=pid-3axis",
        "perturbation.pitch_deg=20",
        "perturbation.roll_deg=20",
        "perturbation.yaw_deg=20",
        "run.wingbeats=100",
    ];
    let former = [
        "circuit.params.K_I_ROLL=0.001",
        "circuit.params.K_P_ROLL=0.1",
        "circuit.params.K_P_YAW=0.05",
    ];
    let (s, old) = new_and_former(&d, &common, &former);
    assert_eq!(s["recovered_all_axes"], true, "{s}");
    assert_eq!(s["stayed_upright"], true, "{s}");
    let at = s["recovery_all_axes_wingbeats"].as_f64().unwrap();
    assert!(
        at < 60.0,
        "every axis within 5 degrees only from wingbeat {at}"
    );
    let s = old;
    assert_eq!(s["yaw_recovered"], false, "{s}");
    assert_eq!(s["recovered_all_axes"], false, "{s}");
    std::fs::remove_dir_all(&d).ok();
}

/// Through the three processes: `pid-3axis` on the halteres recovers on every axis from a
/// 60-degree roll start (200 wingbeats; every axis within 5 degrees from wingbeat 91.0). With
/// the former clamp U_MAX = 0.75 rad (the second flight) it did not: the first command (the
/// roll derivative term's kick on the whole start) swung the body to -74 degrees of roll at
/// rates where the decoded yaw rate is far from the true one, the integrated heading kept that
/// error (6 to 11 degrees), and the yaw loop held the fly on it (`circuits/pid-3axis.toml`).
/// The second flight checks that the former clamp still fails, so the test shows the retune.
#[test]
fn pid_3axis_recovers_from_a_60_degree_roll_on_the_halteres_through_the_processes() {
    let d = scratch("halteres-lateral-roll60");
    let common = [
        "sensors.kind=halteres",
        "circuit.file=pid-3axis",
        "perturbation.pitch_deg=0",
        "perturbation.roll_deg=60",
        "run.wingbeats=200",
    ];
    let (s, old) = new_and_former(&d, &common, &["circuit.params.U_MAX=0.75"]);
    assert_eq!(s["recovered_all_axes"], true, "{s}");
    assert_eq!(s["stayed_upright"], true, "{s}");
    assert!(s["rms_yaw_error_deg"].as_f64().unwrap() < 5.0, "{s}");
    let s = old;
    assert_eq!(s["yaw_recovered"], false, "{s}");
    assert!(s["rms_yaw_error_deg"].as_f64().unwrap() > 5.0, "{s}");
    std::fs::remove_dir_all(&d).ok();
}

/// Through the three processes: `pd-time-delayed-3axis` on the halteres recovers on every axis
/// from a 60-degree roll start (200 wingbeats). With the lateral gains it shipped with before
/// the rule in `circuits/pd-time-delayed-3axis.toml` changed (K_PHI 0.08, K_P 0.0002 s, K_PSI
/// 0.04, K_R 0.001 s: the second flight) it fell: the roll passed 115 degrees, the heading
/// turned by 300, and no axis settled (`docs/guide/three-axis-recoveries.md`). Their haltere
/// loop was linearly stable by a thin margin (0.9945 per 3-wingbeat period) that a large start
/// leaves at once. The second flight checks that the former gains still fail, so the test
/// shows the new gains, not a change elsewhere.
#[test]
fn pd_time_delayed_3axis_recovers_from_a_60_degree_roll_on_the_halteres_through_the_processes() {
    let d = scratch("halteres-lateral-pd-roll60");
    let common = [
        "sensors.kind=halteres",
        "circuit.file=pd-time-delayed-3axis",
        "perturbation.pitch_deg=0",
        "perturbation.roll_deg=60",
        "run.wingbeats=200",
    ];
    let former = [
        "circuit.params.K_PHI=0.08",
        "circuit.params.K_P=0.0002",
        "circuit.params.K_PSI=0.04",
        "circuit.params.K_R=0.001",
    ];
    let (s, old) = new_and_former(&d, &common, &former);
    assert_eq!(s["recovered_all_axes"], true, "{s}");
    assert_eq!(s["stayed_upright"], true, "{s}");
    let s = old;
    assert_eq!(s["stayed_upright"], false, "{s}");
    assert_eq!(s["recovered_all_axes"], false, "{s}");
    std::fs::remove_dir_all(&d).ok();
}
