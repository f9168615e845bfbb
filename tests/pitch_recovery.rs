//! Closed-loop recovery through the three processes (sim, sensors, circuit), from trimmed
//! hover after an initial attitude perturbation (issue 5).
//!
//! - `pid-pitch` brings the fly back from nose-up pitch perturbations of 0 to 180 degrees with
//!   one gain set (the one in `circuits/pid-pitch.toml`, where its grid search is written).
//! - `pid-3axis` brings it back from roll perturbations of 30 and 60 degrees, a yaw
//!   perturbation of 30 degrees, combined pitch-and-roll perturbations of 30 and 30, and 30
//!   and 60 degrees, and from beyond nose-vertical: pitch 90 and 180, and pitch 45 with roll
//!   30 and with roll 45.
//!
//! Every run uses the default schedule (sensing every wingbeat, acting half a wingbeat later)
//! and `gyro` sensors. The flights of one test run at the same time, as concurrent child
//! processes.
//!
//! "Recovered" is the summary's: pitch within 5 degrees of trim from some wingbeat to the end
//! of the run, for at least 5 wingbeats. The summary's pitch is unwrapped from the quaternion;
//! each test also checks the roll (and for pid-3axis the yaw) from the time series, whose
//! Euler angles fold at nose-vertical (a fly pitched past vertical has an Euler roll of 180
//! degrees there), so a fly that ends upside down cannot pass.
//!
//! The sensors' attitude afferents keep one Euler branch with hysteresis (`sensors` crate,
//! `attitude` module): pitch runs through nose-vertical without folding, roll reads as roll up
//! to 120 degrees. Where pid-3axis stops working (in-process, 150 wingbeats, same schedule;
//! the numbers are in `circuits/pid-3axis.toml`): rolls of 120 degrees and more do not
//! recover; a roll of 105 takes 17.6 wingbeats (142 with the former clamp of 0.75 rad and
//! the halteres' lateral gains, where it failed). These limits are documented here, not
//! asserted.

use flyloop_tests::{bin_dir, read_csv, scratch, summary};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// Wingbeats per flight: the slowest recovery of the tests takes about 32, and the summary
/// needs 5 more after it.
const WINGBEATS: u32 = 150;
/// The bound the tests hold the recoveries to, in wingbeats.
const MAX_RECOVERY_WINGBEATS: f64 = 80.0;
/// Half-width of the band around hover, degrees.
const BAND_DEG: f64 = 5.0;

/// One flight: an initial perturbation under a circuit.
struct Flight {
    label: String,
    dir: PathBuf,
    child: Child,
}

/// Starts `flyloop run` for one perturbation (pitch, roll, yaw in degrees), multi-process.
fn start(root: &Path, circuit: &str, (pitch, roll, yaw): (f64, f64, f64)) -> Flight {
    let label = format!("{circuit} pitch {pitch} roll {roll} yaw {yaw}");
    let dir = root.join(format!("{circuit}-p{pitch}-r{roll}-y{yaw}"));
    let stderr = std::fs::File::create(root.join(format!(
        "{}.stderr",
        dir.file_name().unwrap().to_string_lossy()
    )))
    .expect("stderr file");
    let child = Command::new(bin_dir().join("flyloop"))
        .arg("run")
        .args(["--set", &format!("circuit.file={circuit}")])
        .args(["--set", &format!("run.wingbeats={WINGBEATS}")])
        .args(["--set", &format!("perturbation.pitch_deg={pitch}")])
        .args(["--set", &format!("perturbation.roll_deg={roll}")])
        .args(["--set", &format!("perturbation.yaw_deg={yaw}")])
        .args(["--set", "sensors.kind=gyro"])
        .arg("--out")
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn()
        .expect("start flyloop");
    Flight { label, dir, child }
}

/// Waits for every flight; panics with the stderr of one that failed.
fn finish(root: &Path, flights: Vec<Flight>) -> Vec<(String, PathBuf)> {
    flights
        .into_iter()
        .map(|mut f| {
            let status = f.child.wait().expect("wait for flyloop");
            let log = root.join(format!(
                "{}.stderr",
                f.dir.file_name().unwrap().to_string_lossy()
            ));
            assert!(
                status.success(),
                "{}: flyloop failed ({status}):\n{}",
                f.label,
                std::fs::read_to_string(log).unwrap_or_default()
            );
            (f.label, f.dir)
        })
        .collect()
}

fn wrap_deg(a: f64) -> f64 {
    (a + 180.0).rem_euclid(360.0) - 180.0
}

/// Columns of `timeseries.csv`, as numbers.
fn columns(dir: &Path, names: &[&str]) -> Vec<Vec<f64>> {
    let (header, rows) = read_csv(&dir.join("timeseries.csv"));
    names
        .iter()
        .map(|name| {
            let c = header
                .iter()
                .position(|h| h == name)
                .unwrap_or_else(|| panic!("timeseries.csv has no column {name}"));
            rows.iter()
                .map(|r| r[c].parse::<f64>().expect("a number"))
                .collect()
        })
        .collect()
}

/// The largest |roll| (degrees) from wingbeat `from` to the end of the run.
fn largest_roll_after(dir: &Path, from: f64) -> f64 {
    let c = columns(dir, &["wingbeat", "roll_deg"]);
    c[0].iter()
        .zip(&c[1])
        .filter(|(w, _)| **w >= from)
        .fold(0.0, |m: f64, (_, r)| m.max(wrap_deg(*r).abs()))
}

/// The first wingbeat from which pitch (from trim), roll and yaw all stay within the band to
/// the end of the run, at least 5 wingbeats before the end; `None` if there is none.
fn attitude_recovery(dir: &Path, reference_pitch_deg: f64) -> Option<f64> {
    let c = columns(dir, &["wingbeat", "pitch_deg", "roll_deg", "yaw_deg"]);
    let n = c[0].len();
    let outside = |i: usize| {
        wrap_deg(c[1][i] - reference_pitch_deg).abs() >= BAND_DEG
            || wrap_deg(c[2][i]).abs() >= BAND_DEG
            || wrap_deg(c[3][i]).abs() >= BAND_DEG
    };
    let start = match (0..n).rev().find(|&i| outside(i)) {
        None => 0,
        Some(i) => i + 1,
    };
    (start < n && c[0][n - 1] - c[0][start] >= 5.0).then(|| c[0][start])
}

fn num(s: &serde_json::Value, key: &str) -> f64 {
    s[key]
        .as_f64()
        .unwrap_or_else(|| panic!("summary has no number {key}: {s}"))
}

/// pid-pitch, nose-up perturbations of 0 to 180 degrees: every one returns to hover (pitch
/// within 5 degrees of trim and staying there, the body upright) within
/// `MAX_RECOVERY_WINGBEATS`. Prints the table of recovery times and altitude lost.
#[test]
fn pid_pitch_recovers_from_pitch_perturbations_up_to_180_degrees() {
    let root = scratch("pitch-recovery");
    let angles = [0.0, 15.0, 30.0, 45.0, 60.0, 90.0, 120.0, 150.0, 180.0];
    let flights = angles
        .iter()
        .map(|&a| start(&root, "pid-pitch", (a, 0.0, 0.0)))
        .collect();
    let done = finish(&root, flights);
    let mut table = String::from(
        "perturbation (deg) | recovered | recovery (wingbeats) | altitude lost (m) | largest error (deg) | turns\n",
    );
    let mut failures = Vec::new();
    for (&angle, (label, dir)) in angles.iter().zip(&done) {
        let s = summary(dir);
        let recovered = s["recovered"].as_bool() == Some(true);
        let at = s["recovery_wingbeats"].as_f64();
        table.push_str(&format!(
            "{angle:>18} | {recovered:>9} | {:>20} | {:>17.3} | {:>19.1} | {:>5}\n",
            at.map_or("-".into(), |w| format!("{w:.1}")),
            num(&s, "altitude_lost_m"),
            num(&s, "max_abs_pitch_error_deg"),
            // Whole turns pitched through on the way back, where the summary counts them.
            s["pitch_turns"]
                .as_i64()
                .map_or("-".into(), |t| t.to_string()),
        ));
        assert_eq!(s["complete"], true, "{label}: {s}");
        match at {
            Some(w) if recovered && w <= MAX_RECOVERY_WINGBEATS => {
                // Upright, not the folded reading of an upside-down fly: roll stays near 0.
                let roll = largest_roll_after(dir, w);
                if roll >= BAND_DEG {
                    failures.push(format!(
                        "{label}: pitch reads as trim from wingbeat {w} but roll reaches {roll:.1} deg"
                    ));
                }
            }
            _ => failures.push(format!(
                "{label}: recovered {recovered}, at {at:?} (bound {MAX_RECOVERY_WINGBEATS})"
            )),
        }
    }
    println!("{table}");
    assert!(failures.is_empty(), "{}\n{table}", failures.join("\n"));
}

/// pid-3axis: roll perturbations of 30 and 60 degrees, a yaw perturbation of 30 degrees,
/// pitch-and-roll perturbations of 30 and 30, and 30 and 60 degrees, and four that take the
/// nose past vertical (pitch 90 and 180, pitch 45 with roll 30 and with roll 45), all return
/// to hover
/// (pitch, roll and yaw within 5 degrees and staying there) within `MAX_RECOVERY_WINGBEATS`.
/// Where it stops working is in the module docs.
#[test]
fn pid_3axis_recovers_from_roll_yaw_and_combined_perturbations() {
    let root = scratch("three-axis-recovery");
    let cases = [
        (0.0, 30.0, 0.0),
        (0.0, 60.0, 0.0),
        (0.0, 0.0, 30.0),
        (30.0, 30.0, 0.0),
        (30.0, 60.0, 0.0),
        // Past nose-vertical: these tumbled while the pitch afferent folded there.
        (90.0, 0.0, 0.0),
        (180.0, 0.0, 0.0),
        (45.0, 30.0, 0.0),
        (45.0, 45.0, 0.0),
    ];
    let flights = cases
        .iter()
        .map(|&c| start(&root, "pid-3axis", c))
        .collect();
    let done = finish(&root, flights);
    let mut failures = Vec::new();
    for (label, dir) in &done {
        let s = summary(dir);
        assert_eq!(s["complete"], true, "{label}: {s}");
        let reference = num(&s, "reference_pitch_deg");
        match attitude_recovery(dir, reference) {
            Some(w) if w <= MAX_RECOVERY_WINGBEATS => println!(
                "{label}: back within {BAND_DEG} deg at wingbeat {w:.1}, altitude lost {:.3} m",
                num(&s, "altitude_lost_m")
            ),
            other => failures.push(format!(
                "{label}: recovery at {other:?} (bound {MAX_RECOVERY_WINGBEATS})"
            )),
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
