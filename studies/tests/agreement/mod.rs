//! The check both closed-loop test files make of the linear verdict against nonlinear flights:
//! on a grid of sensing intervals and delays, away from the stability boundary, the analysis'
//! largest multiplier inside the unit circle must mean a flight that settles, and outside it
//! one that does not.

use studies::closed_loop::{analyze, flight_decays, fly_pitch, FlyLoop, LoopSetup};

/// Flies the grid Ts in {0.5, 1, 1.5, 2} x Td in {0, 0.25, ..., 0.25 * `last_k`} from
/// `base(Ts)` and asserts that at least `min_points` points lie away from the boundary (their
/// verdict the same a sixteenth of a wingbeat either side) and that the verdict and the flight
/// (a 5-degree pitch start, 240 wingbeats) agree at 95 % of them or more.
pub fn linear_verdict_agrees_with_flights(
    base: impl Fn(f64) -> LoopSetup,
    last_k: usize,
    min_points: usize,
) {
    let delays: Vec<f64> = (0..=last_k).map(|k| 0.25 * k as f64).collect();
    linear_verdict_agrees_on(base, &[0.5, 1.0, 1.5, 2.0], &delays, min_points);
}

/// [`linear_verdict_agrees_with_flights`] on the grid `ts` x `delays` (wingbeats).
pub fn linear_verdict_agrees_on(
    base: impl Fn(f64) -> LoopSetup,
    ts_values: &[f64],
    delays: &[f64],
    min_points: usize,
) {
    let mut agree = 0;
    let mut total = 0;
    let mut report = Vec::new();
    for &ts in ts_values {
        let base = base(ts);
        let at = |td: f64| {
            base.with(&[("schedule.delay_wingbeats", format!("{td}"))])
                .unwrap()
        };
        let modulus = |td: f64| -> f64 {
            analyze(&at(td), 64, 1e-5)
                .map(|(_, a)| a.max_modulus)
                .unwrap_or(f64::INFINITY)
        };
        // The loop's period (the sensors' clock may make it a multiple of the schedule's).
        let period = FlyLoop::new(&at(0.0), 64).unwrap().0.period_wingbeats() as usize;
        for &td in delays {
            let m = modulus(td);
            let near = [td - 1.0 / 16.0, td + 1.0 / 16.0]
                .iter()
                .filter(|d| **d >= 0.0)
                .any(|d| (modulus(*d) < 1.0) != (m < 1.0));
            if near {
                report.push(format!("Ts {ts} Td {td}: max |mu| {m:.4}, near a boundary"));
                continue;
            }
            let flight = fly_pitch(&at(td), 5.0, 240).unwrap();
            let settles = flight_decays(&flight, period);
            let ok = settles == (m < 1.0);
            total += 1;
            agree += ok as usize;
            report.push(format!(
                "Ts {ts} Td {td}: max |mu| {m:.4}, flight settles {settles}{}",
                if ok { "" } else { "  DISAGREE" }
            ));
        }
    }
    let frac = agree as f64 / total as f64;
    println!("{agree} of {total}: {report:#?}");
    assert!(total >= min_points, "{report:#?}");
    assert!(frac >= 0.95, "{agree} of {total}: {report:#?}");
}
