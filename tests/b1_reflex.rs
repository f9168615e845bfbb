//! The haltere-to-wing-hinge reflex built of spiking parts, through the three real processes:
//! sensilla spikes in the sensor process, MNb1 and Mb1 in the circuit process, per-wing stroke
//! offsets in the sim. These flights are the pitch-only reflex, `b1-reflex-pitch` (the
//! `b1-reflex` of before issue 27, unchanged; its shipped results are pinned here), and its
//! silenced twin `b1-reflex-pitch-silenced`; the three-axis reflex is in `b1_reflex_3axis.rs`.

use flyloop_tests::{read_csv, run_ok, scratch, summary};
use std::path::Path;

fn fly(dir: &Path, sets: &[&str], extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["run", "--set", "sensors.kind=halteres"];
    for s in sets {
        args.extend(["--set", s]);
    }
    args.extend(extra);
    args.extend(["--out", dir.to_str().unwrap()]);
    run_ok(&args);
    summary(dir)
}

/// `flyloop b1-chain --stage-gains --json` with `extra`: its JSON, printed for the test's log.
fn stage_gains_json(extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["b1-chain", "--stage-gains", "--json"];
    args.extend_from_slice(extra);
    let g: serde_json::Value = serde_json::from_str(&run_ok(&args)).unwrap();
    println!("{}", serde_json::to_string_pretty(&g).unwrap());
    g
}

fn column(path: &Path, name: &str) -> Vec<String> {
    let (h, rows) = read_csv(path);
    let c = h
        .iter()
        .position(|x| x == name)
        .unwrap_or_else(|| panic!("no column {name}"));
    rows.iter().map(|r| r[c].clone()).collect()
}

fn without(path: &Path, drop: &[&str]) -> Vec<String> {
    let (h, rows) = read_csv(path);
    let keep: Vec<usize> = (0..h.len())
        .filter(|i| !drop.contains(&h[*i].as_str()))
        .collect();
    rows.iter()
        .map(|r| {
            keep.iter()
                .map(|i| r[*i].as_str())
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect()
}

/// The default scenario (30 deg nose-up, sensing once per wingbeat, acting half a wingbeat
/// later) for 500 wingbeats on the halteres: b1-reflex brings the fly back and keeps it
/// upright; with MNb1 silenced (Mb1 at its tonic baseline) it does not stay upright.
#[test]
fn b1_reflex_keeps_the_fly_upright_and_the_silenced_fly_falls() {
    let d = scratch("b1-reflex");
    let long = "run.wingbeats=500";
    let control = fly(
        &d.join("control"),
        &[long, "circuit.file=b1-reflex-pitch"],
        &[],
    );
    let silenced = fly(
        &d.join("silenced"),
        &[long, "circuit.file=b1-reflex-pitch-silenced"],
        &[],
    );
    for (name, s) in [
        ("b1-reflex-pitch", &control),
        ("b1-reflex-pitch-silenced", &silenced),
    ] {
        println!(
            "{name}: stayed upright {}, recovered {} after {:?} wingbeats, RMS pitch error {:.2} deg, altitude lost {:.3} m, pitch left 30 deg at {:?}",
            s["stayed_upright"], s["recovered"], s["recovery_wingbeats"].as_f64(),
            s["rms_pitch_error_deg"].as_f64().unwrap(), s["altitude_lost_m"].as_f64().unwrap(),
            s["pitch_left_30deg_at_wingbeat"].as_f64()
        );
    }
    assert_eq!(control["stayed_upright"], true);
    assert_eq!(control["recovered"], true);
    assert!(control["rms_pitch_error_deg"].as_f64().unwrap() < 3.0);
    assert_eq!(silenced["stayed_upright"], false);
    assert!(
        silenced["altitude_lost_m"].as_f64().unwrap()
            > 10.0 * control["altitude_lost_m"].as_f64().unwrap()
    );
    std::fs::remove_dir_all(&d).ok();
}

/// With the slow part of Mb1 off and a twitch gain of 0.5 rad per cycle, each command is half
/// the phase of the last MNb1 spike (wrapped, minus the tonic phase): so `exchanges.csv` holds
/// the spike phases. Every one of them is a whole number of integration steps into the
/// wingbeat (exact to a step), they change as the fly turns (the sensilla move them), and the
/// multi-process run and the in-process twin write the same bytes.
#[test]
fn mnb1_spike_times_are_exact_to_a_step_and_identical_multi_process_and_in_process() {
    let d = scratch("b1-spike-times");
    let sets = [
        "run.wingbeats=60",
        "circuit.file=b1-reflex-pitch",
        "circuit.params.K_TETANIC=0",
        "circuit.params.K_TWITCH=0.5",
        "circuit.params.LIMIT=0.8",
    ];
    let (mp, ip) = (d.join("mp"), d.join("ip"));
    fly(&mp, &sets, &[]);
    fly(&ip, &sets, &["--in-process"]);
    for f in ["timeseries.csv", "exchanges.csv"] {
        let a = std::fs::read(mp.join(f)).unwrap();
        let b = std::fs::read(ip.join(f)).unwrap();
        assert!(!a.is_empty() && a == b, "{f} differs");
    }
    let tonic = 0.11;
    let steps_per_wingbeat = 100.0;
    let mut phases = Vec::new();
    for side in ["cmd_stroke_offset_left", "cmd_stroke_offset_right"] {
        for v in column(&mp.join("exchanges.csv"), side) {
            let cmd: f64 = v.parse().unwrap();
            if cmd == 0.0 {
                continue; // MNb1 had not fired yet, or fired at its tonic phase
            }
            let phase = 2.0 * cmd + tonic;
            let steps = phase * steps_per_wingbeat;
            assert!(
                (steps - steps.round()).abs() < 1e-6,
                "{side}: spike phase {phase} is not on a step"
            );
            phases.push((steps.round() as i64).rem_euclid(100));
        }
    }
    phases.sort();
    phases.dedup();
    println!("MNb1 spike steps into the wingbeat: {phases:?}");
    assert!(phases.len() >= 5, "the sensilla move the spike: {phases:?}");
    std::fs::remove_dir_all(&d).ok();
}

/// A scripted swap of b1-reflex for itself with its state (membrane potentials, synaptic input
/// in flight, spike phases, Mb1's slow tension) changes no bit of the flight; a swap to
/// b1-reflex-silenced with its state silences MNb1 in mid-flight: the flight is the control's
/// up to the swap and departs from it after.
#[test]
fn swapping_the_spiking_circuit_keeps_its_state_and_silencing_swaps_take_effect() {
    let d = scratch("b1-swap");
    let sets = ["run.wingbeats=120", "circuit.file=b1-reflex-pitch"];
    let (plain, same, silenced) = (d.join("plain"), d.join("same"), d.join("silenced"));
    fly(&plain, &sets, &[]);
    let swap = |c: &'static str| {
        [
            "--swap-at-wingbeat",
            "40",
            "--swap-circuit",
            c,
            "--inherit-state",
        ]
    };
    fly(&same, &sets, &swap("b1-reflex-pitch"));
    fly(&silenced, &sets, &swap("b1-reflex-pitch-silenced"));
    assert_eq!(
        without(&plain.join("timeseries.csv"), &["segment"]),
        without(&same.join("timeseries.csv"), &["segment"])
    );
    assert_eq!(
        without(&plain.join("exchanges.csv"), &["segment", "source"]),
        without(&same.join("exchanges.csv"), &["segment", "source"])
    );
    let a = without(&plain.join("timeseries.csv"), &["segment"]);
    let b = without(&silenced.join("timeseries.csv"), &["segment"]);
    let wb = column(&plain.join("timeseries.csv"), "wingbeat");
    let first_diff = a
        .iter()
        .zip(&b)
        .position(|(x, y)| x != y)
        .expect("the silenced swap changes the flight");
    let at: f64 = wb[first_diff].parse().unwrap();
    println!("the silenced flight departs from the control at wingbeat {at}");
    assert!(at >= 40.0, "departs at {at}, before the swap");
    assert!(at <= 42.0, "departs at {at}");
    std::fs::remove_dir_all(&d).ok();
}

/// Gusts in the body's plane of symmetry, the disturbance the reflex is built for (it holds
/// pitch, not roll): assumptions, no source: a pulse every 10 wingbeats on average, half a
/// wingbeat long, pitch torque of standard deviation 1e-9 N m and forward and vertical forces of
/// standard deviation 1e-6 N (a tenth of the default fly's weight); none about roll or yaw.
const GUSTS: [&str; 4] = [
    "gusts.rate_per_wingbeat=0.1",
    "gusts.duration_wingbeats=0.5",
    "gusts.torque_sd_body_nm=[0.0, 1e-9, 0.0]",
    "gusts.force_sd_body_n=[1e-6, 0.0, 1e-6]",
];

/// Seeded gusts: the same seed gives the same flight to the bit, multi-process and in-process
/// alike; another seed gives another flight; and the gusts do move the fly.
#[test]
fn gusts_same_seed_same_bits_multi_process_and_in_process() {
    let d = scratch("b1-gusts-bits");
    // Gusts about and along every axis here.
    let sets = vec![
        "run.wingbeats=40",
        "circuit.file=b1-reflex-pitch",
        "gusts.rate_per_wingbeat=0.2",
        "gusts.torque_sd_body_nm=[1e-9, 1e-9, 1e-9]",
        "gusts.force_sd_body_n=[1e-6, 1e-6, 1e-6]",
    ];
    let seeded = |s: &'static str| {
        let mut v = sets.clone();
        v.push(s);
        v
    };
    let (mp, ip, other, calm) = (d.join("mp"), d.join("ip"), d.join("other"), d.join("calm"));
    fly(&mp, &seeded("gusts.seed=1"), &[]);
    fly(&ip, &seeded("gusts.seed=1"), &["--in-process"]);
    fly(&other, &seeded("gusts.seed=2"), &[]);
    fly(
        &calm,
        &["run.wingbeats=40", "circuit.file=b1-reflex-pitch"],
        &[],
    );
    for f in ["timeseries.csv", "exchanges.csv"] {
        let a = std::fs::read(mp.join(f)).unwrap();
        let b = std::fs::read(ip.join(f)).unwrap();
        assert!(
            !a.is_empty() && a == b,
            "{f} differs multi-process and in-process"
        );
    }
    let a = std::fs::read(mp.join("timeseries.csv")).unwrap();
    assert_ne!(a, std::fs::read(other.join("timeseries.csv")).unwrap());
    assert_ne!(a, std::fs::read(calm.join("timeseries.csv")).unwrap());
    std::fs::remove_dir_all(&d).ok();
}

/// The default 30 degree perturbation and then gusts in the plane of symmetry (`GUSTS`) for
/// 500 wingbeats, through the three processes: b1-reflex keeps the fly upright; silenced, the
/// fly does not stay upright and loses much more height.
#[test]
fn under_gusts_b1_reflex_keeps_the_fly_upright_and_the_silenced_fly_falls_faster() {
    let d = scratch("b1-reflex-gusts");
    let mut sets = vec!["run.wingbeats=500", "gusts.seed=11"];
    sets.extend(GUSTS);
    let with = |c: &'static str| {
        let mut v = sets.clone();
        v.push(c);
        v
    };
    let control = fly(
        &d.join("control"),
        &with("circuit.file=b1-reflex-pitch"),
        &[],
    );
    let silenced = fly(
        &d.join("silenced"),
        &with("circuit.file=b1-reflex-pitch-silenced"),
        &[],
    );
    for (name, s) in [
        ("b1-reflex-pitch", &control),
        ("b1-reflex-pitch-silenced", &silenced),
    ] {
        println!(
            "gusts, {name}: stayed upright {}, recovered {} after {:?} wingbeats, RMS pitch error {:.2} deg, altitude lost {:.3} m, pitch left 30 deg at {:?}",
            s["stayed_upright"], s["recovered"], s["recovery_wingbeats"].as_f64(),
            s["rms_pitch_error_deg"].as_f64().unwrap(), s["altitude_lost_m"].as_f64().unwrap(),
            s["pitch_left_30deg_at_wingbeat"].as_f64()
        );
    }
    assert_eq!(control["stayed_upright"], true);
    assert!(control["rms_pitch_error_deg"].as_f64().unwrap() < 5.0);
    assert_eq!(silenced["stayed_upright"], false);
    assert!(
        silenced["altitude_lost_m"].as_f64().unwrap()
            > 10.0 * control["altitude_lost_m"].as_f64().unwrap()
    );
    std::fs::remove_dir_all(&d).ok();
}

/// `flyloop run --in-process` performs a scripted swap as the three processes do: b1-reflex
/// handing over to b1-reflex-silenced with its state at wingbeat 30 writes the same bytes
/// in-process and multi-process (the segment and source columns name the new circuit in
/// both), and the swap does change the flight (the twin does not ignore it).
#[test]
fn in_process_twin_performs_a_scripted_swap_bit_for_bit_like_the_processes() {
    let d = scratch("b1-swap-twin");
    let sets = ["run.wingbeats=60", "circuit.file=b1-reflex-pitch"];
    let swap = [
        "--swap-at-wingbeat",
        "30",
        "--swap-circuit",
        "b1-reflex-pitch-silenced",
        "--inherit-state",
    ];
    let (mp, ip, plain) = (d.join("mp"), d.join("ip"), d.join("plain"));
    fly(&mp, &sets, &swap);
    let mut in_process = swap.to_vec();
    in_process.push("--in-process");
    fly(&ip, &sets, &in_process);
    fly(&plain, &sets, &["--in-process"]);
    for f in ["timeseries.csv", "exchanges.csv"] {
        let a = std::fs::read(mp.join(f)).unwrap();
        let b = std::fs::read(ip.join(f)).unwrap();
        assert!(
            !a.is_empty() && a == b,
            "{f} differs multi-process and in-process with a scripted swap"
        );
    }
    let segments = column(&ip.join("timeseries.csv"), "segment");
    assert!(
        segments.iter().any(|s| s != "0"),
        "the in-process run never changed segment: the swap was ignored"
    );
    assert_ne!(
        without(&ip.join("timeseries.csv"), &["segment"]),
        without(&plain.join("timeseries.csv"), &["segment"]),
        "the in-process swap to the silenced circuit changed nothing"
    );
    std::fs::remove_dir_all(&d).ok();
}

/// The chain as linear transformations (the review, section 6.2): `flyloop b1-chain
/// --stage-gains` measures each stage's gain from its own small input through the flight's
/// stages, and the loop gain end to end. Each stage has the sign physics demands (a nose-up
/// rate strains the falling-half-stroke field more; more strain fires MNb1 earlier; a later
/// spike moves the stroke forward; a forward stroke pitches the nose up; so the loop opposes
/// the rate), halving the input changes no gain by more than 5 %, and the product of the
/// stage gains is within 5 % of the end-to-end gain.
#[test]
fn stage_gains_multiply_to_the_end_to_end_loop_gain() {
    let g = stage_gains_json(&[]);
    let stages = g["stages"].as_array().unwrap();
    assert_eq!(stages.len(), 4);
    for s in stages {
        let (k, half, sign) = (
            s["gain"].as_f64().unwrap(),
            s["gain_at_half"].as_f64().unwrap(),
            s["expected_sign"].as_f64().unwrap(),
        );
        assert!(
            k * sign > 0.0,
            "{}: gain {k} has the wrong sign",
            s["stage"]
        );
        assert!(
            (half / k - 1.0).abs() < 0.05,
            "{}: {k} at the input, {half} at half of it: not linear",
            s["stage"]
        );
    }
    let (p, e) = (
        g["product"].as_f64().unwrap(),
        g["end_to_end"].as_f64().unwrap(),
    );
    assert!(
        e < 0.0,
        "the loop must oppose the rate: end-to-end gain {e}"
    );
    assert!(
        (p / e - 1.0).abs() < 0.05,
        "product of the stage gains {p} vs end to end {e}"
    );
}

/// The three-axis chain about roll and yaw (issue 27): `flyloop b1-chain --stage-gains --axis
/// roll|yaw` measures, for `b1-reflex`, each pathway's stages (the MNb1 pair and the yaw pair,
/// each ending on the stroke-offset difference, the amplitude and the wing-pitch asymmetry)
/// from their own small inputs, and the sum of the pathways' products against the end-to-end
/// gain (`b1-reflex` minus the circuit silenced in both pathways and its two angle inputs, the
/// heading and the roll reading, which are terms of their own: reading per rate, mode per
/// reading, rate per mode). In the first pass there is no term between the pathways (each
/// pathway's command acts only after the other's window pass has ended), so the sum must match
/// the end-to-end gain: within 5 % at 4 rad/s of roll and at 1 rad/s of yaw (measured: see
/// docs/guide/reflex.md, "About roll and yaw: a sum of products"). Before the angle inputs
/// were measured as terms, the end-to-end flights left them acting in the silenced reference,
/// and the `angle_inputs` assertions failed. The circuit's leaky integrators (the
/// heading and the roll integral) are in stage 3: their first update moves the command that
/// answers the spike, their later updates the commands stage 4 is fed. The pairs' spikes move in whole
/// integration steps, so their differences are whole half-steps (the chain is a staircase, and
/// halving the input does not halve it: docs/guide/reflex.md); the other stages are linear to
/// a part in a hundred; the loop opposes a roll rate.
#[test]
fn lateral_stage_gains_sum_to_the_end_to_end_loop_gain() {
    for (axis, rate) in [("roll", "4"), ("yaw", "1")] {
        let g = stage_gains_json(&["--axis", axis, "--rate-rad-s", rate]);
        let f = |v: &serde_json::Value| v.as_f64().unwrap();
        let (acts, ends) = (
            g["acts_from_step"].as_array().unwrap(),
            g["window_ends_at_step"].as_array().unwrap(),
        );
        assert!(
            f(&acts[0]) > f(&ends[1]) && f(&acts[1]) > f(&ends[0]),
            "{axis}: a pathway's command acts before the other's window pass ends"
        );
        let step = 0.01; // cycles: 100 steps per wingbeat in the default scenario
        for p in g["pathways"].as_array().unwrap() {
            let s1 = &p["strain_per_rate"];
            assert!(
                (f(&s1["gain_at_half"]) / f(&s1["gain"]) - 1.0).abs() < 0.01,
                "{axis}: strain stage not linear: {s1}"
            );
            let s2 = &p["phase_per_strain"];
            let moved = f(&s2["gain"]) * f(&s2["input"]);
            let halves = moved / (0.5 * step);
            assert!(
                (halves - halves.round()).abs() < 1e-6,
                "{axis}: the pair's difference moved {moved} cycles, not whole half-steps"
            );
            for m in p["modes"].as_array().unwrap() {
                let s3 = &m["mode_per_phase"];
                if f(&s3["gain"]) != 0.0 {
                    assert!(
                        (f(&s3["gain_at_half"]) / f(&s3["gain"]) - 1.0).abs() < 0.01,
                        "{axis}: {s3}"
                    );
                }
                if let Some(s4) = m["rate_per_mode"].as_object() {
                    assert!(
                        (f(&s4["gain_at_half"]) / f(&s4["gain"]) - 1.0).abs() < 0.01,
                        "{axis}: {s4:?}"
                    );
                }
            }
        }
        // The two angle inputs of b1-reflex (heading and roll readings, no spiking stage) are
        // terms of the sum: linear, and the sum is the pathways' and theirs.
        let inputs = g["angle_inputs"].as_array().unwrap();
        assert_eq!(inputs.len(), 2, "{axis}: the angle inputs are not measured");
        let mut parts: f64 = g["pathways"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| f(&p["product"]))
            .sum();
        for a in inputs {
            let a1 = &a["reading_per_rate"];
            assert!(f(&a1["gain"]) != 0.0, "{axis}: {a1}");
            assert!(
                (f(&a1["gain_at_half"]) / f(&a1["gain"]) - 1.0).abs() < 0.01,
                "{axis}: reading stage not linear: {a1}"
            );
            for m in a["modes"].as_array().unwrap() {
                if let Some(s4) = m["rate_per_mode"].as_object() {
                    assert!(
                        (f(&s4["gain_at_half"]) / f(&s4["gain"]) - 1.0).abs() < 0.01,
                        "{axis}: {s4:?}"
                    );
                }
            }
            parts += f(&a["product"]);
        }
        let (sum, e) = (f(&g["sum"]), f(&g["end_to_end"]));
        assert!((parts - sum).abs() < 1e-12, "{axis}: {parts} vs {sum}");
        assert!(e != 0.0 && sum != 0.0, "{axis}: nothing moved ({sum}, {e})");
        assert!(
            (sum / e - 1.0).abs() < 0.05,
            "{axis}: sum of the pathways' products {sum} vs end to end {e}"
        );
        if axis == "roll" {
            assert!(e < 0.0, "the loop must oppose a roll rate: {e}");
        }
    }
}
