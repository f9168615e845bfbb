//! The physics benchmark: free flight from trimmed hover, one core; and the same flight with a
//! commanded wingstroke (the closed loop's physics without sensors, circuit or recording).

use crate::{FlightSetup, FlightSim, SimError};
use protocol::modes::{Mode, MAX_MODES};
use std::time::Instant;

/// What the benchmark measured.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BenchResult {
    /// Wingbeats per wall second in the fastest of the timed segments (the least disturbed
    /// by other load on the machine).
    pub wingbeats_per_s: f64,
    /// Over all timed segments together.
    pub wingbeats_per_s_overall: f64,
    /// The same flight with a stroke-offset command every half wingbeat
    /// ([`commanded_stroke_offset_rad`]), blended in as the closed loop blends its commands:
    /// wingbeats per wall second in the fastest of as many timed segments, measured in the same
    /// invocation after the baseline flight's.
    pub commanded_wingbeats_per_s: f64,
    /// Over all its timed segments together.
    pub commanded_wingbeats_per_s_overall: f64,
    pub wingbeats: u32,
    pub segments: u32,
    pub wall_s: f64,
    pub steps_per_wingbeat: u32,
    pub blade_elements_per_wing: u32,
    pub fly: String,
}

/// The stroke offset the commanded flight asks for at its `k`-th half wingbeat, rad: a fixed
/// small sine sequence (amplitude 0.05 rad, well within the mode's limit of
/// [`Mode::limit`]).
pub fn commanded_stroke_offset_rad(k: u64) -> f64 {
    0.05 * (0.9 * k as f64).sin()
}

/// Runs `wingbeats` of `sim`, scheduling [`commanded_stroke_offset_rad`] at the start of every
/// half wingbeat when `commanded`.
fn fly(sim: &mut FlightSim, wingbeats: u32, commanded: bool) {
    if !commanded {
        sim.run_wingbeats(wingbeats);
        return;
    }
    let half = sim.steps_per_wingbeat() as u64 / 2;
    for _ in 0..2 * wingbeats {
        let step = sim.step_index();
        let mut amps = [0.0; MAX_MODES];
        amps[Mode::StrokeOffset.slot()] = commanded_stroke_offset_rad(step / half);
        sim.schedule_command(step, &amps);
        sim.run_steps(half);
    }
}

/// The fastest and the total of `segments` timed flights of `per` wingbeats each from `start`.
fn timed(start: &FlightSim, per: u32, segments: u32, commanded: bool) -> (f64, f64) {
    let mut best = f64::INFINITY;
    let mut total = 0.0;
    for _ in 0..segments {
        let mut s = start.clone();
        let t0 = Instant::now();
        fly(&mut s, per, commanded);
        let dt = t0.elapsed().as_secs_f64();
        std::hint::black_box(s.sample());
        best = best.min(dt);
        total += dt;
    }
    (best, total)
}

/// Simulates `wingbeats` of free flight from trimmed hover (default setup: the cornell fly,
/// 100 steps per wingbeat, 10 blade elements per wing, all aerodynamic terms) in `segments`
/// timed pieces, and reports the fastest piece and the whole; then the same with a commanded
/// wingstroke.
pub fn bench_physics(wingbeats: u32, segments: u32) -> Result<BenchResult, SimError> {
    let setup = FlightSetup::default();
    let mut sim = FlightSim::new(&setup)?;
    // Every segment restarts from the same hover state and simulates the same flight (a long
    // open-loop flight would tumble and fall).
    sim.run_wingbeats(1);
    let start_state = sim.clone();
    let segments = segments.max(1);
    let per = (wingbeats / segments).max(1);
    let (best, total) = timed(&start_state, per, segments, false);
    let (c_best, c_total) = timed(&start_state, per, segments, true);
    Ok(BenchResult {
        wingbeats_per_s: per as f64 / best,
        wingbeats_per_s_overall: (per * segments) as f64 / total,
        commanded_wingbeats_per_s: per as f64 / c_best,
        commanded_wingbeats_per_s_overall: (per * segments) as f64 / c_total,
        wingbeats: per * segments,
        segments,
        wall_s: total,
        steps_per_wingbeat: setup.steps_per_wingbeat,
        blade_elements_per_wing: setup.blades_per_wing,
        fly: setup.fly.label(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The commanded flight schedules its stroke offset at every half wingbeat (the last
    /// command is the sequence's term for the last half wingbeat flown) and flies off the
    /// baseline flight; the uncommanded one schedules nothing.
    #[test]
    fn the_commanded_flight_commands_every_half_wingbeat() {
        let setup = FlightSetup {
            hover_start: crate::HoverStart::HeldBodyMean,
            ..FlightSetup::default()
        };
        let start = FlightSim::new(&setup).unwrap();
        let (mut plain, mut commanded) = (start.clone(), start.clone());
        fly(&mut plain, 2, false);
        fly(&mut commanded, 2, true);
        assert_eq!(plain.step_index(), commanded.step_index());
        let slot = Mode::StrokeOffset.slot();
        assert_eq!(plain.command_levels(slot), vec![0.0]);
        let levels = commanded.command_levels(slot);
        assert_eq!(*levels.last().unwrap(), commanded_stroke_offset_rad(3));
        assert!(commanded_stroke_offset_rad(3).abs() > 0.01);
        assert!(commanded_stroke_offset_rad(3).abs() <= Mode::StrokeOffset.limit());
        let (a, b) = (plain.sample(), commanded.sample());
        assert_ne!(a.wing_angles_rad, b.wing_angles_rad);
        assert_ne!(a.position_m, b.position_m);
    }
}
