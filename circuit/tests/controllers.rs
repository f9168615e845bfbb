//! The shipped controllers equal their textbook forms.

use circuit::{load, CircuitConfig, CircuitStage};
use protocol::circuit_to_sim::CommandBatch;
use protocol::modes::Mode;
use protocol::rng::Xoshiro256;
use protocol::sensors_to_circuit::{Afferent, MeasurementBatch};
use protocol::Header;
use std::collections::BTreeMap;
use std::path::Path;

fn params(kv: &[(&str, f64)]) -> BTreeMap<String, f64> {
    kv.iter().map(|(k, v)| (k.to_string(), *v)).collect()
}

/// Feeds `values` (afferent slot, value per measurement) through the stage in batches of
/// varying size and returns the commands.
fn drive(stage: &mut CircuitStage, per_measurement: &[Vec<(Afferent, f64)>]) -> Vec<[f64; 12]> {
    let mut out_all = Vec::new();
    let mut batch = MeasurementBatch::empty(Header::default());
    let mut out = CommandBatch::empty(Header::default());
    let mut next = 0usize;
    let mut size = 1usize;
    while next < per_measurement.len() {
        let n = size.min(per_measurement.len() - next);
        batch.n = n as u32;
        for (k, m) in batch.items[..n].iter_mut().enumerate() {
            m.index = (next + k) as u64;
            m.afferents = [0.0; 12];
            for &(a, v) in &per_measurement[next + k] {
                m.afferents[a.slot()] = v;
            }
        }
        stage.process(&batch, &mut out);
        assert_eq!(out.n as usize, n);
        for (k, c) in out.items().iter().enumerate() {
            assert_eq!(c.measurement_index, (next + k) as u64);
            out_all.push(c.amplitudes);
        }
        next += n;
        size = size % 5 + 1;
    }
    out_all
}

/// `pid-pitch` against a classical discrete PID written out plainly:
///
///     e[n] = pitch[n] - setpoint
///     u[n] = clamp(K_P e[n] + K_D (e[n] - e[n-k]) + K_I sum_{i<n} e[i], -U_MAX, U_MAX),
///     e[m] = 0 for m < 0.
///
/// The integral sums the errors *before* update n: the Hebbian weight changes at the end of
/// an update (engine docs), so the error of update n first acts in update n + 1. The weight
/// itself must be that running sum, bit for bit.
#[test]
fn pid_pitch_equals_a_classical_discrete_pid() {
    // The output's clamp, set so that both the clamped and the free output are exercised.
    const U_MAX: f64 = 1.5;
    for (k, setpoint) in [(1usize, 0.0), (3, 0.05)] {
        let (kp, ki, kd) = (0.7, 0.13, -0.4);
        let cfg = CircuitConfig {
            file: "pid-pitch".into(),
            params: params(&[
                ("K_P", kp),
                ("K_I", ki),
                ("K_D", kd),
                ("DERIV_STEPS", k as f64),
                ("PITCH_SETPOINT", setpoint),
                ("U_MAX", U_MAX),
            ]),
        };
        let mut stage = CircuitStage::new(&cfg, Path::new(".")).unwrap();
        let mut rng = Xoshiro256::seed(42 + k as u64);
        let pitch: Vec<f64> = (0..600).map(|_| 2.0 * rng.next_f64() - 1.0).collect();
        let got = drive(
            &mut stage,
            &pitch
                .iter()
                .map(|&p| vec![(Afferent::Pitch, p)])
                .collect::<Vec<_>>(),
        );

        let e: Vec<f64> = pitch.iter().map(|p| p - setpoint).collect();
        let mut integral = 0.0; // sum_{i<n} e[i]
        let mut clamped = 0;
        for n in 0..e.len() {
            let e_k = if n >= k { e[n - k] } else { 0.0 };
            let u = (kp * e[n] + kd * (e[n] - e_k) + ki * integral).clamp(-U_MAX, U_MAX);
            clamped += usize::from(u.abs() == U_MAX);
            let c = got[n][Mode::StrokeOffset.slot()];
            assert!(
                (c - u).abs() <= 1e-12,
                "k={k} n={n}: circuit {c} vs PID {u}"
            );
            integral += e[n];
        }
        assert!(
            clamped > 10 && clamped < e.len() - 10,
            "the clamp acted {clamped} times of {}",
            e.len()
        );
        let w = stage.circuit().weight("integral").unwrap();
        assert_eq!(
            w.to_bits(),
            integral.to_bits(),
            "the Hebbian weight is the running integral of the error"
        );
    }
}

#[test]
fn the_hebbian_weight_tracks_the_integral_at_every_update() {
    let mut c = load("pid-pitch", Path::new("."), &BTreeMap::new()).unwrap();
    let mut rng = Xoshiro256::seed(7);
    let mut sum = 0.0f64;
    let mut aff = [0.0; 12];
    for _ in 0..200 {
        assert_eq!(c.weight("integral").unwrap().to_bits(), sum.to_bits());
        let e = rng.next_f64() - 0.3;
        aff[Afferent::Pitch.slot()] = e;
        c.step(&aff);
        sum += e;
    }
    assert!(sum.abs() > 1.0, "the test sequence has a bias to integrate");
}

/// The review's discrete time-delayed controller: phi0 = k_theta theta + k_omega omega,
/// exactly (the delay Td is the schedule's, not the circuit's).
#[test]
fn pd_time_delayed_equals_k_theta_theta_plus_k_omega_omega_exactly() {
    for (k_theta, k_omega) in [(None, None), (Some(-1.7), Some(-0.031))] {
        let mut cfg = CircuitConfig::default();
        assert_eq!(cfg.file, "pd-time-delayed");
        if let (Some(t), Some(o)) = (k_theta, k_omega) {
            cfg.params = params(&[("K_THETA", t), ("K_OMEGA", o)]);
        }
        let mut stage = CircuitStage::new(&cfg, Path::new(".")).unwrap();
        let (kt, ko) = (k_theta.unwrap_or(-0.2), k_omega.unwrap_or(-0.00145));
        let mut rng = Xoshiro256::seed(3);
        let inputs: Vec<(f64, f64)> = (0..300)
            .map(|_| (rng.next_f64() - 0.5, 40.0 * (rng.next_f64() - 0.5)))
            .collect();
        let got = drive(
            &mut stage,
            &inputs
                .iter()
                .map(|&(t, o)| vec![(Afferent::Pitch, t), (Afferent::PitchRate, o)])
                .collect::<Vec<_>>(),
        );
        for (n, &(theta, omega)) in inputs.iter().enumerate() {
            let phi0 = kt * theta + ko * omega;
            assert_eq!(
                got[n][Mode::StrokeOffset.slot()].to_bits(),
                phi0.to_bits(),
                "n={n}"
            );
            assert!(got[n][1..].iter().all(|&a| a == 0.0));
        }
    }
}

/// The signs reasoned in the circuit files: a nose-up pitch moves the strokes back, a
/// right-wing-down roll raises the right wing's amplitude, a nose-left yaw adds wing pitch on
/// the right (the yaw sign is an assumption the files ask to check against the sim).
#[test]
fn shipped_gains_correct_in_the_reasoned_directions() {
    let pd = CircuitStage::new(&CircuitConfig::default(), Path::new(".")).unwrap();
    let mut pid = CircuitStage::new(
        &CircuitConfig {
            file: "pid-pitch".into(),
            ..Default::default()
        },
        Path::new("."),
    )
    .unwrap();
    let mut pd = pd;
    let u = drive(&mut pd, &[vec![(Afferent::Pitch, 0.1)]]);
    assert!(u[0][Mode::StrokeOffset.slot()] < 0.0);
    let u = drive(&mut pd, &[vec![(Afferent::PitchRate, 5.0)]]);
    assert!(u[0][Mode::StrokeOffset.slot()] < 0.0);
    let u = drive(&mut pid, &vec![vec![(Afferent::Pitch, 0.1)]; 3]);
    assert!(u.iter().all(|a| a[Mode::StrokeOffset.slot()] < 0.0));

    let mut three = CircuitStage::new(
        &CircuitConfig {
            file: "pid-3axis".into(),
            ..Default::default()
        },
        Path::new("."),
    )
    .unwrap();
    assert_eq!(
        three.output_modes(),
        vec![
            Mode::StrokeOffset,
            Mode::AmplitudeAsymmetry,
            Mode::WingPitchAsymmetry
        ]
    );
    let u = drive(
        &mut three,
        &[vec![
            (Afferent::Pitch, 0.1),
            (Afferent::Roll, 0.1),
            (Afferent::Yaw, 0.1),
        ]],
    );
    assert!(u[0][Mode::StrokeOffset.slot()] < 0.0);
    assert!(u[0][Mode::AmplitudeAsymmetry.slot()] > 0.0);
    assert!(u[0][Mode::WingPitchAsymmetry.slot()] > 0.0);
    // The axes do not talk to each other: changing the roll input alone changes only the roll
    // output. The inputs stay within +-0.11 rad, where the roll output (under 0.1 rad) stays
    // inside the clamp U_MAX = 0.325 rad: at the clamp two different roll inputs give the same
    // output, which would hide an output that ignores its input (with inputs of +-0.5 rad and
    // a 0.3 rad step, as before the clamp was lowered from 0.75 rad, both sides saturate).
    let mut rng = Xoshiro256::seed(5);
    let base: Vec<Vec<(Afferent, f64)>> = (0..50)
        .map(|_| {
            vec![
                (Afferent::Pitch, 0.2 * (rng.next_f64() - 0.5)),
                (Afferent::Roll, 0.2 * (rng.next_f64() - 0.5)),
                (Afferent::Yaw, 0.2 * (rng.next_f64() - 0.5)),
            ]
        })
        .collect();
    let mut other = base.clone();
    for m in &mut other {
        m[1].1 += 0.01;
    }
    let fresh = || {
        CircuitStage::new(
            &CircuitConfig {
                file: "pid-3axis".into(),
                ..Default::default()
            },
            Path::new("."),
        )
        .unwrap()
    };
    let a = drive(&mut fresh(), &base);
    let b = drive(&mut fresh(), &other);
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x[Mode::StrokeOffset.slot()], y[Mode::StrokeOffset.slot()]);
        assert_eq!(
            x[Mode::WingPitchAsymmetry.slot()],
            y[Mode::WingPitchAsymmetry.slot()]
        );
        assert_ne!(
            x[Mode::AmplitudeAsymmetry.slot()],
            y[Mode::AmplitudeAsymmetry.slot()]
        );
    }
}

/// A cycle closed through a delay is legal and computes the recurrence it describes, and the
/// update order is topological whatever the file order (the fixture lists nodes against the
/// flow).
#[test]
fn a_delay_closes_a_cycle_and_order_follows_the_graph_not_the_file() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let mut c = load("delay_cycle_ok.toml", &dir, &BTreeMap::new()).unwrap();
    let mut rng = Xoshiro256::seed(11);
    let mut aff = [0.0; 12];
    let mut x_prev = 0.0;
    let mut clamped = 0;
    for n in 0..400 {
        let e = 3.0 * (rng.next_f64() - 0.5);
        aff[Afferent::Pitch.slot()] = e;
        c.step(&aff);
        let x = 0.5 * x_prev + e;
        let u = x.clamp(-2.0, 2.0);
        clamped += (u != x) as usize;
        let mut out = [0.0; 12];
        c.write_outputs(&mut out);
        assert_eq!(
            out[Mode::StrokeOffset.slot()].to_bits(),
            u.to_bits(),
            "n={n}"
        );
        x_prev = x;
    }
    assert!(clamped > 0, "the clamp was exercised");
}
