//! The closed-loop analysis through the halteres: the decoder's memory is part of the loop's
//! state (exported and imported by the sensors stage), checked against the flights.

use flight::scenario;
use sim::analysis::closed_loop::{analyze_loop, PeriodicLoop};
mod agreement;

use studies::closed_loop::{analyze, shooting, FlyLoop, LoopSetup};

fn setup(sets: &[&str]) -> LoopSetup {
    let mut sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    sets.push("sensors.kind=\"halteres\"".into());
    let r = scenario::load(None, &sets).unwrap();
    LoopSetup::new(&r.table, std::path::Path::new(env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// The known answer by an independent route: the flight itself. From the controlled orbit
/// pitched up by 1e-5 rad, the twin flies on with every bit of its memory carried forward
/// by the stages (nothing restored from a copy); the analysis' monodromy matrix `M` predicts
/// the deviation after `n` periods as `M^n dx`. Had the state left out any memory that a
/// perturbation moves (a decoder entry, the integral's rate, the attitude error), the map the
/// matrix linearises would reset it at every period and the flight would leave the
/// prediction; had the period not been the loop's, the flight's next period would not be the
/// map's. They agree to 0.5 % of the deviation's size over 10 periods (30 wingbeats), in
/// every coordinate of the body.
///
/// Failed before the decoder's memory held the cycle its drift term reads (with the lead,
/// the third wingbeat back) and before the loop's period took in the decoder's refresh clock
/// (every 12 of 100 steps: 3 wingbeats at Ts = 1): at the second wingbeat the flight's pitch
/// deviation was 1.056e-5 against the prediction's 0.991e-5 (6 %).
///
/// Still failed with them (run to its end for the first time after the eigenvectors stopped
/// taking hours): at the second period (wingbeat 6) the flown forward-velocity deviation was
/// -2.072e-6 against the prediction's -1.868e-6. That was the loop's decode, not the halteres:
/// it set the body's velocities before the commands, and the body's momenta then moved with
/// the wings' pose (the same on the ideal gyro, below).
#[test]
fn the_haltere_loop_flies_as_its_monodromy_predicts() {
    let s = setup(&[]);
    let names = flies_as_its_monodromy_predicts(&s, 3);
    assert!(names
        .iter()
        .any(|n| n.contains("haltere signal left, 0 steps back")));
}

/// The same check on the ideal gyro (the same controller, sim and circuit; no sensor memory).
/// Failed before the loop's decode set the commands before the body (the body's momenta
/// depend on the wings' pose, which the commands move): at the second period the flown forward
/// velocity deviation was -1.861e-6 against the prediction's -0.771e-6.
#[test]
fn the_gyro_loop_flies_as_its_monodromy_predicts() {
    let r = scenario::load(None, &[]).unwrap();
    let s = LoopSetup::new(&r.table, std::path::Path::new(env!("CARGO_MANIFEST_DIR"))).unwrap();
    flies_as_its_monodromy_predicts(&s, 1);
}

/// From the controlled orbit of `s` (period `period` wingbeats) pitched up by 1e-5 rad, 10
/// periods flown by the stages against `M^n dx`, to 0.5 % of the deviation's size in every
/// body coordinate. Returns the state's names.
fn flies_as_its_monodromy_predicts(s: &LoopSetup, period: u64) -> Vec<String> {
    let (lp, base) = FlyLoop::new(s, 64).unwrap();
    let a = analyze_loop(&lp, base.clone(), &shooting(1e-5)).unwrap();
    let n = a.names.len();
    let mut dx = vec![0.0; n];
    dx[2] = 1e-5;
    let x0: Vec<f64> = a.orbit.x.iter().zip(&dx).map(|(x, d)| x + d).collect();
    let mut st = lp.decode(&base, &x0).unwrap();
    let m = &a.orbit.monodromy;
    let mut pred = nalgebra::DVector::from_vec(dx.clone());
    assert_eq!(lp.period_wingbeats(), period);
    for k in 1..=10 {
        lp.run_period(&mut st).unwrap();
        pred = m * pred;
        let x = lp.encode(&st).unwrap();
        let size = pred.iter().take(4).fold(0.0f64, |s, v| s.max(v.abs()));
        for i in 0..4 {
            let flown = x[i] - a.orbit.x[i];
            assert!(
                (flown - pred[i]).abs() <= 0.005 * size,
                "period {k}, {}: flown {flown:e}, predicted {:e}",
                a.names[i],
                pred[i]
            );
        }
    }
    a.names
}

/// As for the ideal senses (`closed_loop.rs`): for sensing intervals and delays more than
/// 1/16 wingbeat from a change of the linear verdict, the linear verdict through the halteres
/// is the verdict of a nonlinear flight through them from a 5-degree pitch-up start, at 95 %
/// of at least 40 points (Ts = 0.5, 1, 1.5, 2; Td = 0 to 3.5 by quarters). Slow: 180 analyses
/// of about 410 coordinates over 3 to 6 wingbeats (about 4 s of CPU each at Ts = 1) and 60
/// flights of 240 wingbeats: run with
/// `cargo test --release -p flyloop-studies --test closed_loop_halteres -- --ignored`. Not yet
/// run to its end (see docs/guide/stability.md). The suite runs the two points below.
#[test]
#[ignore = "slow (180 haltere analyses); run with --release --ignored"]
fn the_haltere_loops_linear_verdict_agrees_with_its_flights() {
    agreement::linear_verdict_agrees_with_flights(
        |ts| setup(&[&format!("schedule.sensing_interval_wingbeats={ts}")]),
        14,
        40,
    );
}

/// The same check on two points of that grid, one each side of the critical delay at Ts = 1
/// (Td = 0.5, the review's, and Td = 3): stable and settling, unstable and not.
#[test]
fn the_haltere_loops_verdict_agrees_with_its_flights_either_side() {
    agreement::linear_verdict_agrees_on(
        |ts| setup(&[&format!("schedule.sensing_interval_wingbeats={ts}")]),
        &[1.0],
        &[0.5, 3.0],
        2,
    );
}

/// A known answer by hand: with a pitch-only controller nothing acts on roll, so the error of
/// the integrated roll against the true one (the decoder reads no roll in symmetric flight)
/// only leaks towards hover, by `exp(-P / tau)` over a period of `P` wingbeats for the leak's
/// time constant `tau` (`sensors.roll_leak_wingbeats`; `attitude_leak_wingbeats` is pitch's
/// alone since the lateral decoder got its own leak): a multiplier of exactly that size,
/// labelled roll, at two time constants.
#[test]
fn the_integrated_rolls_error_decays_by_its_leak() {
    for tau in [6.0, 3.0] {
        let s = setup(&[&format!("sensors.roll_leak_wingbeats={tau}")]);
        let (lp, a) = analyze(&s, 64, 1e-5).unwrap();
        let want = (-(lp.period_wingbeats() as f64) / tau).exp();
        let labels = studies::closed_loop::mode_axes(&a, &lp.coordinate_axes());
        let hit = a
            .modes
            .iter()
            .zip(&labels)
            .find(|(m, _)| (m.value.re - want).abs() < 1e-4 && m.value.im.abs() < 1e-9);
        let (_, l) = hit.unwrap_or_else(|| {
            panic!(
                "tau {tau}: no multiplier {want} among {:?}",
                a.modes.iter().map(|m| m.value).collect::<Vec<_>>()
            )
        });
        assert_eq!(l.axis, studies::closed_loop::Axis::Roll, "{l:?}");
    }
}

/// A known answer by hand and by an independent route: with both gains at zero the circuit
/// commands nothing, so the body flies its open loop whatever the halteres read, and the
/// haltere loop's multipliers are the body's and the memory's own. The body's are those of
/// the same loop on the ideal gyro (whose state holds no sensor memory), raised to the
/// haltere loop's period (3 wingbeats against the gyro's 1). The memory's by hand: the
/// integrated pitch's and roll's errors against the true ones only leak, by `exp(-P / 6)`
/// and `exp(-P / 60)` over a period of `P` wingbeats (`attitude_leak_wingbeats` and
/// `roll_leak_wingbeats`' defaults); every other number of the memory (the decoder's window
/// of sensilla signals, the rate held between refreshes, the commands) is written over within
/// a period from the body alone: multipliers of zero. So the multipliers larger than 0.01
/// are exactly those six. A memory that `set_memory` wrote back to the wrong place, or that
/// left out a number the decoder reads, would break that structure.
#[test]
fn the_open_haltere_loop_has_the_bodys_multipliers_and_the_leaks() {
    let zero = ["circuit.params.K_THETA=0", "circuit.params.K_OMEGA=0"];
    let (lp, a) = analyze(&setup(&zero), 64, 1e-5).unwrap();
    let p = lp.period_wingbeats();
    assert_eq!(p, 3);
    let gyro = {
        let sets: Vec<String> = zero.iter().map(|s| s.to_string()).collect();
        let r = scenario::load(None, &sets).unwrap();
        LoopSetup::new(&r.table, std::path::Path::new(env!("CARGO_MANIFEST_DIR"))).unwrap()
    };
    let (glp, g) = analyze(&gyro, 64, 1e-5).unwrap();
    assert_eq!(glp.period_wingbeats(), 1);
    let mut want: Vec<nalgebra::Complex<f64>> = g
        .modes
        .iter()
        .map(|m| m.value.powu(p as u32))
        .filter(|v| v.norm() > 0.01)
        .collect();
    assert_eq!(want.len(), 4, "the body's: {want:?}");
    want.push((-(p as f64) / 6.0).exp().into());
    want.push((-(p as f64) / 60.0).exp().into());
    let got: Vec<nalgebra::Complex<f64>> = a
        .modes
        .iter()
        .map(|m| m.value)
        .filter(|v| v.norm() > 0.01)
        .collect();
    println!("got {got:?}\nwant {want:?}");
    assert_eq!(got.len(), want.len(), "got {got:?}, want {want:?}");
    for w in &want {
        assert!(
            got.iter().any(|v| (v - w).norm() < 1e-4),
            "no multiplier {w} among {got:?}"
        );
    }
}
