//! The Python circuit process (`circuits/python/`): its ctypes messages have the Rust layouts,
//! its PID passes its own unit tests, and a closed-loop flight with it equals the same flight
//! with the Rust circuit.
//!
//! The tests need `circuits/python/.venv` (made by `circuits/python/setup.sh`, which installs
//! `iceoryx2==0.10.0` from PyPI). They make it when it is missing, and are skipped, with a
//! message saying why, when it cannot be made.

use flyloop_tests::{read_csv, run_ok, scratch, summary};
use protocol::circuit_to_sim::{Command, CommandBatch};
use protocol::control::{
    Control, ControlKind, SnapshotMsg, Status, StatusKind, AT_NEXT_INTERVAL, MAX_SNAPSHOT_BYTES,
};
use protocol::modes::{Mode, MAX_MODES};
use protocol::sensors_to_circuit::{
    Afferent, Measurement, MeasurementBatch, Spike, MAX_MEASUREMENTS_PER_INTERVAL,
    MAX_SPIKES_PER_INTERVAL, MAX_STEPS_PER_BATCH, N_AFFERENTS,
};
use protocol::services::{MAX_NODES, MAX_PORTS, QUEUE_DEPTH};
use protocol::{Header, PROTOCOL_VERSION};
use serde_json::Value;
use std::mem::{align_of, offset_of, size_of};
use std::path::{Path, PathBuf};
use std::process::Command as Process;
use std::sync::OnceLock;

fn python_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("circuits/python")
}

fn imports_iceoryx2(python: &Path) -> bool {
    Process::new(python)
        .args(["-c", "import iceoryx2"])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// The Python of `circuits/python/.venv`, made with `setup.sh` when missing; `None` (after
/// saying why) when it cannot be made.
fn venv_python() -> Option<&'static Path> {
    static PYTHON: OnceLock<Option<PathBuf>> = OnceLock::new();
    PYTHON
        .get_or_init(|| {
            let dir = python_dir();
            let python = dir.join(".venv/bin/python");
            if imports_iceoryx2(&python) {
                return Some(python);
            }
            let setup = dir.join("setup.sh");
            match Process::new("bash").arg(&setup).output() {
                Ok(o) if o.status.success() && imports_iceoryx2(&python) => Some(python),
                Ok(o) => {
                    eprintln!(
                        "SKIPPED: circuits/python/.venv is missing and {} failed ({}):\n{}",
                        setup.display(),
                        o.status,
                        String::from_utf8_lossy(&o.stderr)
                    );
                    None
                }
                Err(e) => {
                    eprintln!(
                        "SKIPPED: circuits/python/.venv is missing and bash could not run {}: {e}",
                        setup.display()
                    );
                    None
                }
            }
        })
        .as_deref()
}

/// Runs `script` of circuits/python with the venv's Python; its stdout.
fn run_python(python: &Path, args: &[&str]) -> String {
    let out = Process::new(python)
        .args(args)
        .current_dir(python_dir())
        .output()
        .expect("start python");
    assert!(
        out.status.success(),
        "python {} failed ({}):\n{}{}",
        args.join(" "),
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A Rust message layout: type name, size, alignment, fields and their offsets.
struct Layout {
    name: &'static str,
    type_name: &'static str,
    size: usize,
    align: usize,
    fields: Vec<(&'static str, usize)>,
}

macro_rules! layout {
    ($t:ident, $type_name:literal, [$($f:ident),+ $(,)?]) => {
        Layout {
            name: stringify!($t),
            type_name: $type_name,
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            fields: vec![$((stringify!($f), offset_of!($t, $f))),+],
        }
    };
}

/// Every message the circuit process sends or receives, and the types inside them. The type
/// names are those of the `#[type_name]` attributes in `protocol` (the protocol crate's own
/// tests check those against the trait; a mismatch here would also make iceoryx2 refuse the
/// Python process in the flight below).
fn rust_layouts() -> Vec<Layout> {
    vec![
        layout!(
            Header,
            "flyloop::Header",
            [
                protocol_version,
                reserved,
                run_id,
                sender_instance_id,
                interval,
                sim_time_ns,
                sequence
            ]
        ),
        layout!(
            Measurement,
            "flyloop::Measurement",
            [index, sample_step, t_s, afferents]
        ),
        layout!(Spike, "flyloop::Spike", [step, haltere, field, unit]),
        layout!(
            MeasurementBatch,
            "flyloop::MeasurementBatch",
            [
                header,
                n,
                reserved,
                items,
                first_step,
                n_steps,
                n_spikes,
                dropped_spikes,
                reserved2,
                dt_s,
                wingbeat_phase,
                spikes
            ]
        ),
        layout!(
            Command,
            "flyloop::Command",
            [measurement_index, t_s, amplitudes]
        ),
        layout!(
            CommandBatch,
            "flyloop::CommandBatch",
            [header, n, reserved, items]
        ),
        layout!(
            Control,
            "flyloop::Control",
            [
                header,
                kind,
                reserved,
                target_instance,
                successor_instance,
                at_interval
            ]
        ),
        layout!(
            Status,
            "flyloop::Status",
            [header, kind, detail, instance, interval]
        ),
        layout!(
            SnapshotMsg,
            "flyloop::SnapshotMsg",
            [header, len, reserved, json]
        ),
    ]
}

#[test]
fn python_messages_have_the_rust_layouts_and_constants() {
    let Some(python) = venv_python() else { return };
    let report: Value = serde_json::from_str(&run_python(python, &["messages.py"]))
        .expect("messages.py prints JSON");
    let types = report["types"].as_object().expect("types");
    let layouts = rust_layouts();
    assert_eq!(
        types.len(),
        layouts.len(),
        "Python has other message types than checked here: {:?}",
        types.keys().collect::<Vec<_>>()
    );
    for l in &layouts {
        let p = &types
            .get(l.name)
            .unwrap_or_else(|| panic!("messages.py has no {}", l.name));
        assert_eq!(p["type_name"], l.type_name, "type name of {}", l.name);
        assert_eq!(p["size"], l.size, "size of {}", l.name);
        assert_eq!(p["align"], l.align, "alignment of {}", l.name);
        let fields = p["fields"].as_object().expect("fields");
        assert_eq!(
            fields.len(),
            l.fields.len(),
            "fields of {}: Python {:?}",
            l.name,
            fields.keys().collect::<Vec<_>>()
        );
        for (f, off) in &l.fields {
            assert_eq!(fields.get(*f), Some(&Value::from(*off)), "{}.{f}", l.name);
        }
    }
    let c = &report["constants"];
    for (name, v) in [
        ("PROTOCOL_VERSION", PROTOCOL_VERSION as u64),
        (
            "MAX_MEASUREMENTS_PER_INTERVAL",
            MAX_MEASUREMENTS_PER_INTERVAL as u64,
        ),
        ("N_AFFERENTS", N_AFFERENTS as u64),
        ("MAX_SPIKES_PER_INTERVAL", MAX_SPIKES_PER_INTERVAL as u64),
        ("MAX_STEPS_PER_BATCH", MAX_STEPS_PER_BATCH as u64),
        ("MAX_MODES", MAX_MODES as u64),
        ("MAX_SNAPSHOT_BYTES", MAX_SNAPSHOT_BYTES as u64),
        ("AT_NEXT_INTERVAL", AT_NEXT_INTERVAL),
        ("QUEUE_DEPTH", QUEUE_DEPTH as u64),
        ("MAX_PORTS", MAX_PORTS as u64),
        ("MAX_NODES", MAX_NODES as u64),
    ] {
        assert_eq!(c[name].as_u64(), Some(v), "constant {name}");
    }
    let afferents: Vec<&str> = Afferent::ALL.iter().map(|a| a.name()).collect();
    assert_eq!(
        report["afferents"],
        serde_json::json!(afferents),
        "afferent slots"
    );
    let modes: Vec<&str> = Mode::ALL.iter().map(|m| m.name()).collect();
    assert_eq!(report["modes"], serde_json::json!(modes), "mode slots");
    for (name, k) in [
        ("HandOver", ControlKind::HandOver),
        ("Stop", ControlKind::Stop),
        ("PeerLost", ControlKind::PeerLost),
        ("SuccessorFailed", ControlKind::SuccessorFailed),
    ] {
        assert_eq!(
            report["control_kinds"][name], k as u32,
            "ControlKind::{name}"
        );
    }
    for (name, k) in [
        ("Ready", StatusKind::Ready),
        ("HandedOver", StatusKind::HandedOver),
        ("TookOver", StatusKind::TookOver),
        ("Refused", StatusKind::Refused),
        ("Failed", StatusKind::Failed),
        ("PointDone", StatusKind::PointDone),
        ("Progress", StatusKind::Progress),
    ] {
        assert_eq!(report["status_kinds"][name], k as u32, "StatusKind::{name}");
    }
    assert_eq!(report["control_kinds"].as_object().unwrap().len(), 4);
    assert_eq!(report["status_kinds"].as_object().unwrap().len(), 7);
}

#[test]
fn python_pid_passes_its_unit_tests() {
    let Some(python) = venv_python() else { return };
    run_python(python, &["-m", "unittest", "-q", "test_pid_pitch"]);
}

/// The largest relative difference between two columns of numbers (0 where both are 0).
fn largest_relative_difference(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| {
            if x == y {
                0.0
            } else {
                (x - y).abs() / x.abs().max(y.abs())
            }
        })
        .fold(0.0, f64::max)
}

fn column(header: &[String], rows: &[Vec<String>], name: &str) -> Vec<f64> {
    let i = header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"));
    rows.iter()
        .map(|r| {
            r[i].parse()
                .unwrap_or_else(|e| panic!("{name} = {:?}: {e}", r[i]))
        })
        .collect()
}

#[test]
fn python_circuit_flies_the_loop_like_the_rust_circuit() {
    if venv_python().is_none() {
        return;
    }
    let d = scratch("python-circuit");
    let (py, rs) = (d.join("python"), d.join("rust"));
    let wrapper = python_dir().join("flyloop-circuit-py");
    let quoted = wrapper
        .to_string_lossy()
        .replace('\\', "\\\\")
        .replace('"', "\\\"");
    let program = format!("processes.circuit=[\"{quoted}\"]");
    let common = [
        "--set",
        "circuit.file=pid-pitch",
        "--set",
        "run.wingbeats=60",
    ];
    let mut args = vec!["run"];
    args.extend(common);
    args.extend(["--set", &program, "--out", py.to_str().unwrap()]);
    run_ok(&args);
    let mut args = vec!["run"];
    args.extend(common);
    args.extend(["--out", rs.to_str().unwrap()]);
    run_ok(&args);

    // The Python process really was the circuit.
    let log = std::fs::read_to_string(py.join("logs/flyloop-circuit.log")).expect("circuit log");
    assert!(
        log.contains("flyloop-circuit-py 3: circuit pid-pitch")
            && log.contains("answered the run's last interval 119"),
        "the Python circuit did not serve the run:\n{log}"
    );
    let s = summary(&py);
    assert_eq!(s["complete"], true, "{s}");
    assert_eq!(s["stayed_upright"], true, "{s}");
    assert!(s["wingbeats_simulated"].as_f64().unwrap() >= 60.0, "{s}");

    let (hp, rp) = read_csv(&py.join("exchanges.csv"));
    let (hr, rr) = read_csv(&rs.join("exchanges.csv"));
    assert_eq!(hp, hr, "exchanges.csv columns");
    assert_eq!(rp.len(), rr.len(), "exchanges.csv rows");
    assert!(rp.len() >= 59, "one row per measurement, got {}", rp.len());
    let (mut worst_cmd, mut worst_aff) = (0.0f64, 0.0f64);
    for m in Mode::ALL {
        let name = format!("cmd_{}", m.name());
        let d = largest_relative_difference(&column(&hp, &rp, &name), &column(&hr, &rr, &name));
        assert!(
            d <= 1e-9,
            "{name}: Python and Rust differ by {d:e} (relative)"
        );
        worst_cmd = worst_cmd.max(d);
    }
    for a in Afferent::ALL {
        let (x, y) = (column(&hp, &rp, a.name()), column(&hr, &rr, a.name()));
        worst_aff = worst_aff.max(largest_relative_difference(&x, &y));
    }
    let moved = column(&hp, &rp, "cmd_stroke_offset")
        .iter()
        .filter(|u| **u != 0.0)
        .count();
    assert!(
        moved > rp.len() / 2,
        "the PID hardly acted: {moved} commands"
    );
    println!(
        "Python vs Rust circuit over {} exchanges: largest relative difference {worst_cmd:e} in the commands, {worst_aff:e} in the afferents",
        rp.len()
    );
}

/// Rust `pid-pitch` hands over to the Python PID at wingbeat 40 of 100, with its state: the fly
/// stays upright and the flight equals the unswapped Rust flight to rounding over the 50
/// wingbeats after the swap (segment and source columns aside).
#[test]
fn a_hot_swap_from_the_rust_to_the_python_circuit_keeps_the_flight() {
    if venv_python().is_none() {
        return;
    }
    let d = scratch("python-swap");
    let (sw, rs) = (d.join("swapped"), d.join("rust"));
    let wrapper = python_dir().join("flyloop-circuit-py");
    let common = [
        "--set",
        "circuit.file=pid-pitch",
        "--set",
        "run.wingbeats=100",
    ];
    let mut args = vec!["run"];
    args.extend(common);
    args.extend([
        "--swap-at-wingbeat",
        "40",
        "--swap-circuit",
        "pid-pitch",
        "--inherit-state",
    ]);
    args.extend([
        "--swap-binary",
        wrapper.to_str().unwrap(),
        "--out",
        sw.to_str().unwrap(),
    ]);
    run_ok(&args);
    let mut args = vec!["run"];
    args.extend(common);
    args.extend(["--out", rs.to_str().unwrap()]);
    run_ok(&args);
    let s = summary(&sw);
    assert_eq!(s["stayed_upright"], true, "{s}");
    let (h, rows_sw) = read_csv(&sw.join("exchanges.csv"));
    let (_, rows_rs) = read_csv(&rs.join("exchanges.csv"));
    let src = h.iter().position(|c| c == "source").unwrap();
    let first_py = rows_sw
        .iter()
        .position(|r| r[src] == "circuit-4")
        .expect("the Python circuit took over");
    assert_eq!(
        first_py, 40,
        "the Python circuit answers from wingbeat 40 on"
    );
    for name in ["cmd_stroke_offset", "pitch_rad"] {
        let a = column(&h, &rows_sw, name);
        let b = column(&h, &rows_rs, name);
        let d = largest_relative_difference(&a[40..90], &b[40..90]);
        assert!(
            d <= 1e-9,
            "{name} after the swap differs from the Rust flight by {d:e} (relative)"
        );
    }
}
