//! The schedule contract (docs/design.md §2): when measurements are taken, which interval publishes
//! them, and when their commands act.
//!
//! Simulated time is cut into exchange intervals of `1/n` wingbeat (`n` =
//! `exchanges_per_wingbeat`, default 2: half a wingbeat), each `steps_per_interval` fixed
//! steps: the regular rhythm. Global step `j` sits at `t = j * dt`.
//!
//! - Measurement `m` is taken at `t_s = t0 + m * Ts` and uses the last sample at or before
//!   `t_s` (step `s = floor(t_s / dt)`).
//! - Its command acts at `t_s + Td`, at the first step `a` at or after that time, for every
//!   `Td >= 0`. It can act only after the exchange that publishes its measurement has ended,
//!   so the schedule needs an exchange boundary `b` with `s <= b <= a`. The boundaries are the
//!   regular ones (multiples of `steps_per_interval`) and, where the first regular boundary
//!   after `s` comes later than `a`, the sample step `s` itself. An exchange runs from one
//!   boundary to the next (the first from step 0, which may be a boundary of its own: then the
//!   first exchange has no step) and its record carries the states of both ends.
//! - Measurement `m` is published by the exchange that ends at the first boundary at or after
//!   `s`: a sample on a regular boundary goes with the interval that ends there.
//! - Lockstep: before integrating an exchange, the sim must hold every command whose action
//!   step lies before the exchange's end. All of them answer measurements of earlier
//!   exchanges, so the loop is always causal. With `Td` of at least one interval no boundary
//!   is added and the exchanges are the regular intervals.
//!
//! The first sensing time `t0` is set by `sensing_phase_wingbeats` (the sensing phase: where in
//! the wingbeat the first sample falls, 0 to less than 1) or, under its older name,
//! `sensing_offset_wingbeats` (the same time, allowed to exceed a wingbeat to start sensing
//! later). They are one quantity: give at most one of them. Time zero, and so phase 0, is the
//! stroke reversal at the back of the stroke (start of the downstroke) in the sim's kinematics;
//! 0.25 is mid-downstroke, 0.5 the reversal at the front, 0.75 mid-upstroke.
//!
//! All schedule arithmetic is done on whole steps, derived from wingbeat fractions once, so the
//! same configuration gives the same steps in every process.

use serde::{Deserialize, Serialize};

/// Tolerance (in steps) for deciding that a time lies on a step: absorbs the rounding of
/// `m * Ts * steps_per_wingbeat` without ever moving a time by a visible amount.
const STEP_EPS: f64 = 1e-9;

/// The `[schedule]` section of a scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScheduleConfig {
    /// Exchanges per wingbeat: 1, 2 (default: every half-wingbeat), 4 or 8.
    pub exchanges_per_wingbeat: u32,
    /// Integration steps per exchange interval (default 50 at two exchanges per wingbeat).
    /// When left at 0 it is derived from `steps_per_wingbeat`.
    pub steps_per_interval: u32,
    /// Integration steps per wingbeat (default 100); must be a multiple of
    /// `exchanges_per_wingbeat`.
    pub steps_per_wingbeat: u32,
    /// Sensing interval `Ts`, wingbeats (any positive number, at least one step).
    pub sensing_interval_wingbeats: f64,
    /// Time of the first measurement `t0`, wingbeats (default 0; 0 or more). The older name of
    /// the sensing phase, kept for scenarios that start sensing after the first wingbeat.
    pub sensing_offset_wingbeats: f64,
    /// Sensing phase: the phase within the wingbeat of the first sample, wingbeats (0 to less
    /// than 1; default 0, a sample at the back stroke reversal). With `Ts` a whole number of
    /// wingbeats every sample falls at this phase. Sets `t0` like `sensing_offset_wingbeats`;
    /// give one of the two.
    pub sensing_phase_wingbeats: f64,
    /// Delay `Td` from sensing to action, wingbeats (0 or more).
    pub delay_wingbeats: f64,
    /// Duration of the C2 blend of a command change, wingbeats (default 0.1).
    pub blend_wingbeats: f64,
}

impl Default for ScheduleConfig {
    fn default() -> Self {
        Self {
            exchanges_per_wingbeat: 2,
            steps_per_interval: 0,
            steps_per_wingbeat: 100,
            sensing_interval_wingbeats: 1.0,
            sensing_offset_wingbeats: 0.0,
            sensing_phase_wingbeats: 0.0,
            delay_wingbeats: 0.5,
            blend_wingbeats: 0.1,
        }
    }
}

/// A schedule that cannot work, naming the field and the allowed range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("schedule.{field} = {value}: {reason}")]
pub struct ScheduleError {
    pub field: &'static str,
    pub value: String,
    pub reason: String,
}

fn err(field: &'static str, value: impl ToString, reason: impl Into<String>) -> ScheduleError {
    ScheduleError {
        field,
        value: value.to_string(),
        reason: reason.into(),
    }
}

/// The resolved schedule, in whole steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    /// Exchanges per wingbeat `n`.
    pub exchanges_per_wingbeat: u32,
    /// Steps per interval `S`.
    pub steps_per_interval: u32,
    /// Sensing interval, wingbeats.
    pub sensing_interval_wb: f64,
    /// First sensing time `t0`, wingbeats (from the sensing phase or the sensing offset).
    pub sensing_offset_wb: f64,
    /// Delay, wingbeats.
    pub delay_wb: f64,
    /// Blend duration, wingbeats.
    pub blend_wb: f64,
}

/// What the sensor process must measure: measurement `index` at `t_s`, from the sample of
/// `sample_step`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasurementRequest {
    pub index: u64,
    /// Nominal sensing time, wingbeats since time zero.
    pub t_wb: f64,
    /// Last step at or before the sensing time.
    pub sample_step: u64,
}

/// When the command answering a measurement acts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Action {
    /// The step at which the command starts acting.
    pub step: u64,
    /// The step it asked for (`t_s + Td`, rounded up to a step).
    pub requested_step: u64,
    /// Requested action time, wingbeats.
    pub requested_wb: f64,
    /// True when the command acted later than it asked: never in lockstep (the schedule serves
    /// every delay); in `wall` clock mode, a command that arrived after its requested step.
    pub raised: bool,
}

impl Schedule {
    /// Validates a `[schedule]` section.
    pub fn new(c: &ScheduleConfig) -> Result<Self, ScheduleError> {
        let n = c.exchanges_per_wingbeat;
        if ![1, 2, 4, 8].contains(&n) {
            return Err(err(
                "exchanges_per_wingbeat",
                n,
                "allowed: 1, 2, 4 or 8 (the exchange period must divide the wingbeat)",
            ));
        }
        let s = if c.steps_per_interval > 0 {
            c.steps_per_interval
        } else {
            if c.steps_per_wingbeat == 0 || !c.steps_per_wingbeat.is_multiple_of(n) {
                return Err(err(
                    "steps_per_wingbeat",
                    c.steps_per_wingbeat,
                    format!("must be a positive multiple of exchanges_per_wingbeat ({n}) so every interval has whole steps"),
                ));
            }
            c.steps_per_wingbeat / n
        };
        let max = crate::sim_to_sensors::MAX_STEPS_PER_INTERVAL as u32;
        if s < 4 || s > max {
            return Err(err(
                "steps_per_interval",
                s,
                format!("allowed: 4 to {max} steps per exchange interval"),
            ));
        }
        let spw = (s * n) as f64;
        let ts = c.sensing_interval_wingbeats;
        if !ts.is_finite() || ts * spw < 1.0 - STEP_EPS {
            return Err(err(
                "sensing_interval_wingbeats",
                ts,
                format!(
                    "must be at least one integration step ({} wingbeat) and finite",
                    1.0 / spw
                ),
            ));
        }
        let max_meas = crate::sensors_to_circuit::MAX_MEASUREMENTS_PER_INTERVAL as f64;
        if (1.0 / n as f64) / ts > max_meas - 1.0 {
            return Err(err(
                "sensing_interval_wingbeats",
                ts,
                format!(
                    "too many measurements per exchange interval (at most {} allowed)",
                    max_meas - 1.0
                ),
            ));
        }
        if !c.sensing_offset_wingbeats.is_finite() || c.sensing_offset_wingbeats < 0.0 {
            return Err(err(
                "sensing_offset_wingbeats",
                c.sensing_offset_wingbeats,
                "must be 0 or more",
            ));
        }
        let phase = c.sensing_phase_wingbeats;
        if !phase.is_finite() || !(0.0..1.0).contains(&phase) {
            return Err(err(
                "sensing_phase_wingbeats",
                phase,
                "allowed: 0 to less than 1 wingbeat (the phase within the wingbeat of the first sample; \
                 0 = back stroke reversal, 0.5 = front reversal)",
            ));
        }
        if phase != 0.0 && c.sensing_offset_wingbeats != 0.0 {
            return Err(err(
                "sensing_phase_wingbeats",
                phase,
                format!(
                    "give either sensing_phase_wingbeats or sensing_offset_wingbeats (here {}), not both: \
                     both set the time of the first sample",
                    c.sensing_offset_wingbeats
                ),
            ));
        }
        if !c.delay_wingbeats.is_finite() || c.delay_wingbeats < 0.0 {
            return Err(err(
                "delay_wingbeats",
                c.delay_wingbeats,
                "must be 0 or more: a command cannot act before the measurement it answers",
            ));
        }
        if !c.blend_wingbeats.is_finite() || c.blend_wingbeats <= 0.0 || c.blend_wingbeats > 1.0 {
            return Err(err(
                "blend_wingbeats",
                c.blend_wingbeats,
                "allowed: more than 0, at most 1 wingbeat",
            ));
        }
        Ok(Self {
            exchanges_per_wingbeat: n,
            steps_per_interval: s,
            sensing_interval_wb: ts,
            sensing_offset_wb: c.sensing_offset_wingbeats + phase,
            delay_wb: c.delay_wingbeats,
            blend_wb: c.blend_wingbeats,
        })
    }

    /// Integration steps per wingbeat.
    pub fn steps_per_wingbeat(&self) -> u32 {
        self.steps_per_interval * self.exchanges_per_wingbeat
    }

    /// Steps per interval of the regular rhythm, as `u64`.
    fn interval_steps(&self) -> u64 {
        self.steps_per_interval as u64
    }

    /// The first regular boundary (a multiple of the interval, not time zero) after `step`.
    fn regular_boundary_after(&self, step: u64) -> u64 {
        (step / self.interval_steps() + 1) * self.interval_steps()
    }

    /// Number of exchanges in `wingbeats` wingbeats: the regular intervals and the boundaries
    /// added for delays shorter than the wait for the next regular boundary.
    pub fn exchanges_for(&self, wingbeats: u64) -> u64 {
        let end = wingbeats * self.steps_per_wingbeat() as u64;
        self.exchanges().take_while(|e| e.end_step <= end).count() as u64
    }

    fn time_to_steps(&self, t_wb: f64) -> f64 {
        t_wb * self.steps_per_wingbeat() as f64
    }

    /// Sensing time of measurement `m`, wingbeats.
    pub fn sensing_time_wb(&self, m: u64) -> f64 {
        self.sensing_offset_wb + m as f64 * self.sensing_interval_wb
    }

    /// The request for measurement `m`.
    pub fn request(&self, m: u64) -> MeasurementRequest {
        let t_wb = self.sensing_time_wb(m);
        let sample_step = (self.time_to_steps(t_wb) + STEP_EPS).floor() as u64;
        MeasurementRequest {
            index: m,
            t_wb,
            sample_step,
        }
    }

    /// The step a command answering measurement `m` asks to act at: `t_s + Td`, rounded up to
    /// a step (never before the measurement's own sample).
    fn requested_step(&self, m: u64) -> u64 {
        let t = self.time_to_steps(self.sensing_time_wb(m) + self.delay_wb);
        ((t - STEP_EPS).ceil().max(0.0) as u64).max(self.request(m).sample_step)
    }

    /// The exchange `index` that starts at `start_step`: where it ends. The end is the first
    /// boundary after `start_step` (for the first exchange, at or after it). The boundaries are
    /// the regular ones (every `steps_per_interval` steps) and the sample step `s` of every
    /// measurement whose command is due (`a`, [`Schedule::action`]) before the first regular
    /// boundary after `s`: a command can act only after the exchange that publishes its
    /// measurement has ended, so such a measurement ends an exchange of its own. Measurement
    /// `m` is published by the exchange that ends at the first boundary at or after its sample.
    pub fn exchange_end(&self, index: u64, start_step: u64) -> u64 {
        let regular = self.regular_boundary_after(start_step);
        let from = if index == 0 {
            start_step
        } else {
            start_step + 1
        };
        let m = self.first_measurement_at_or_after_step(from);
        let s = self.request(m).sample_step;
        if s < regular && self.requested_step(m) < regular {
            s
        } else {
            regular
        }
    }

    /// The first exchange of a run.
    pub fn first_exchange(&self) -> Exchange {
        Exchange {
            index: 0,
            start_step: 0,
            end_step: self.exchange_end(0, 0),
        }
    }

    /// The exchange after `e`.
    pub fn next_exchange(&self, e: &Exchange) -> Exchange {
        let index = e.index + 1;
        Exchange {
            index,
            start_step: e.end_step,
            end_step: self.exchange_end(index, e.end_step),
        }
    }

    /// Every exchange from the start of the run, in order (an endless iterator).
    pub fn exchanges(&self) -> impl Iterator<Item = Exchange> + '_ {
        std::iter::successors(Some(self.first_exchange()), move |e| {
            Some(self.next_exchange(e))
        })
    }

    /// The exchange of index `k` (found by walking the exchanges from the start).
    pub fn exchange(&self, k: u64) -> Exchange {
        self.exchanges()
            .nth(k as usize)
            .expect("the exchanges never end")
    }

    /// The first exchange that starts at or after `step` (a scripted swap at a wingbeat: the
    /// regular boundaries are always exchange boundaries, so at a whole wingbeat it starts
    /// there).
    pub fn exchange_starting_at_or_after(&self, step: u64) -> u64 {
        self.exchanges()
            .find(|e| e.start_step >= step)
            .map(|e| e.index)
            .expect("the exchanges never end")
    }

    /// The first exchange of wingbeat `w` (its start is the wingbeat's first step).
    pub fn exchange_at_wingbeat(&self, w: u64) -> u64 {
        self.exchange_starting_at_or_after(w * self.steps_per_wingbeat() as u64)
    }

    /// The exchange that publishes measurement `m`: the one that ends at the first boundary at
    /// or after its sample step.
    pub fn exchange_of(&self, m: u64) -> u64 {
        let s = self.request(m).sample_step;
        self.exchanges()
            .find(|e| e.end_step >= s)
            .map(|e| e.index)
            .expect("the exchanges never end")
    }

    /// Measurements published with exchange `e`, in index order: those whose sample step lies
    /// after its start (for the first exchange, at or after) and at or before its end.
    pub fn requests_in(&self, e: &Exchange) -> impl Iterator<Item = MeasurementRequest> + '_ {
        let from = if e.index == 0 {
            e.start_step
        } else {
            e.start_step + 1
        };
        let first = self.first_measurement_at_or_after_step(from);
        let end = e.end_step;
        (first..)
            .map(move |m| self.request(m))
            .take_while(move |r| r.sample_step <= end)
    }

    /// Smallest `m` whose sample step is at or after `step`.
    fn first_measurement_at_or_after_step(&self, step: u64) -> u64 {
        let approx = ((step as f64 / self.steps_per_wingbeat() as f64 - self.sensing_offset_wb)
            / self.sensing_interval_wb)
            .floor()
            .max(0.0) as u64;
        let mut m = approx.saturating_sub(2);
        while m > 0 && self.request(m).sample_step >= step {
            m -= 1;
        }
        while self.request(m).sample_step < step {
            m += 1;
        }
        m
    }

    /// When the command answering measurement `m` acts: at `t_s + Td`, to the step, for every
    /// delay from zero up (the exchange boundaries make room for it, [`Schedule::exchange_end`]).
    pub fn action(&self, m: u64) -> Action {
        let r = self.request(m);
        let requested_wb = r.t_wb + self.delay_wb;
        let requested_step = self.requested_step(m);
        Action {
            step: requested_step,
            requested_step,
            requested_wb,
            raised: false,
        }
    }

    /// Number of measurements whose commands must be held before integrating up to
    /// `end_step` (the end of the next exchange): every `m` below the returned count acts
    /// before `end_step`. Each of them was published by an exchange that ended at or before
    /// the exchange that ends at `end_step` starts, so the loop is causal.
    pub fn commands_due_before(&self, end_step: u64) -> u64 {
        let delay = self.time_to_steps(self.delay_wb).ceil() as u64 + 1;
        let mut m = self.first_measurement_at_or_after_step(end_step.saturating_sub(delay));
        while m > 0 && self.requested_step(m - 1) >= end_step {
            m -= 1;
        }
        while self.requested_step(m) < end_step {
            m += 1;
        }
        m
    }
}

/// One exchange: the sim integrates from `start_step` to `end_step` and publishes the states of
/// steps `start_step..=end_step` with the exchange's measurements; then the commands due before
/// the next exchange's end must be held. Exchanges are the regular intervals, cut where a
/// delay shorter than the wait for the next regular boundary needs it
/// ([`Schedule::exchange_end`]); the first exchange may have no step at all (a measurement at
/// time zero whose command is due before the first regular boundary).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exchange {
    pub index: u64,
    pub start_step: u64,
    pub end_step: u64,
}

impl Exchange {
    /// Integration steps in the exchange.
    pub fn steps(&self) -> u64 {
        self.end_step - self.start_step
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sched(ts: f64, td: f64) -> Schedule {
        Schedule::new(&ScheduleConfig {
            sensing_interval_wingbeats: ts,
            delay_wingbeats: td,
            ..Default::default()
        })
        .unwrap()
    }

    fn sched_at(ts: f64, td: f64, phase: f64) -> Schedule {
        Schedule::new(&ScheduleConfig {
            sensing_interval_wingbeats: ts,
            delay_wingbeats: td,
            sensing_phase_wingbeats: phase,
            ..Default::default()
        })
        .unwrap()
    }

    /// (Ts, Td, phase) triples covering samples on and off the boundaries, delays of zero,
    /// below an interval, exactly one and more.
    const CASES: &[(f64, f64, f64)] = &[
        (0.25, 0.3, 0.0),
        (0.5, 0.0, 0.0),
        (0.5, 0.1, 0.0),
        (0.7, 0.3, 0.0),
        (1.0, 0.0, 0.0),
        (1.0, 0.125, 0.0),
        (1.0, 0.375, 0.0),
        (1.0, 0.5, 0.0),
        (1.0, 1.0, 0.3),
        (1.0625, 0.0, 0.0),
        (1.0625, 0.25, 0.3),
        (1.3, 0.0, 0.3),
        (0.0625, 0.0, 0.0),
        (0.0625, 0.4, 0.1),
        (0.01, 0.2, 0.0),
        (0.25, 2.2, 0.0),
        (3.0, 0.1, 0.0),
        (3.7, 0.3, 0.9),
    ];

    #[test]
    fn every_measurement_is_in_exactly_one_exchange() {
        for &(ts, td, phase) in CASES {
            let s = sched_at(ts, td, phase);
            let mut next = 0;
            let mut last_end = 0;
            for e in s.exchanges().take(300) {
                assert_eq!(e.start_step, last_end, "{ts} {td} {phase}: contiguous");
                assert!(e.end_step >= e.start_step);
                assert!(e.steps() <= s.steps_per_interval as u64);
                // Only the first exchange may have no step.
                assert!(e.steps() > 0 || e.index == 0, "{ts} {td} {phase} {e:?}");
                for r in s.requests_in(&e) {
                    assert_eq!(r.index, next, "Ts={ts} Td={td} exchange {e:?}");
                    assert_eq!(s.exchange_of(r.index), e.index);
                    assert!(r.sample_step <= e.end_step);
                    next += 1;
                }
                last_end = e.end_step;
            }
            assert!(next > 0);
        }
    }

    #[test]
    fn sampling_never_looks_ahead() {
        let s = sched(0.7, 0.0);
        for m in 0..100 {
            let r = s.request(m);
            let t_steps = r.t_wb * 100.0;
            assert!((r.sample_step as f64) <= t_steps + 1e-6);
            assert!((r.sample_step as f64) > t_steps - 1.0);
        }
    }

    #[test]
    fn every_delay_acts_at_ts_plus_td_to_the_step() {
        for &(ts, td, phase) in CASES {
            let s = sched_at(ts, td, phase);
            for m in 0..200 {
                let a = s.action(m);
                let t = (s.sensing_time_wb(m) + td) * 100.0;
                assert!(!a.raised);
                assert_eq!(a.step, a.requested_step);
                // The first step at or after t_s + Td (never before the sample itself).
                assert!(a.step as f64 >= t - 1e-6, "{ts} {td} {phase} m={m}");
                assert!((a.step as f64) < t + 1.0, "{ts} {td} {phase} m={m}");
            }
        }
        // Ts = 0.5: samples at the interval starts; Td = 0.7 wb = 70 steps.
        assert_eq!(sched(0.5, 0.7).action(3).step, 150 + 70);
        // Td = 0 at a sample on a boundary acts at the sample itself.
        assert_eq!(sched(1.0, 0.0).action(2).step, 200);
        assert_eq!(sched(0.5, 0.1).action(3).step, 160);
    }

    #[test]
    fn delays_of_an_interval_or_more_keep_the_regular_exchanges() {
        for &(ts, td, phase) in &[
            (1.0, 0.5, 0.0),
            (0.7, 0.5, 0.3),
            (0.25, 2.2, 0.0),
            (3.0, 1.0, 0.6),
        ] {
            let s = sched_at(ts, td, phase);
            for e in s.exchanges().take(100) {
                assert_eq!(
                    (e.start_step, e.end_step),
                    (e.index * 50, e.index * 50 + 50)
                );
            }
            assert_eq!(s.exchanges_for(7), 14);
            assert_eq!(s.exchange_at_wingbeat(3), 6);
        }
    }

    #[test]
    fn a_short_delay_ends_an_exchange_at_its_sample() {
        // Td = 0 with a sample at time zero: a first exchange of no step publishes it, and
        // its command acts before the first step; later samples fall on regular boundaries.
        let s = sched(1.0, 0.0);
        let e: Vec<_> = s
            .exchanges()
            .take(4)
            .map(|e| (e.start_step, e.end_step))
            .collect();
        assert_eq!(e, [(0, 0), (0, 50), (50, 100), (100, 150)]);
        assert_eq!(s.exchanges_for(2), 5);
        assert_eq!(s.exchange_at_wingbeat(1), 3);
        assert_eq!(s.commands_due_before(0), 0);
        assert_eq!(s.commands_due_before(50), 1);
        assert_eq!(s.commands_due_before(100), 1);
        assert_eq!(s.commands_due_before(101), 2);
        // Td = 0.125 at phase 0.3: the sample at step 30 ends an exchange (its command acts at
        // 43, before the boundary at 50); the one at 130 too.
        let s = sched_at(1.0, 0.125, 0.3);
        let e: Vec<_> = s
            .exchanges()
            .take(5)
            .map(|e| (e.start_step, e.end_step))
            .collect();
        assert_eq!(e, [(0, 30), (30, 50), (50, 100), (100, 130), (130, 150)]);
        // Td = 0.25 at phase 0.3 acts at 55, after the boundary at 50: nothing added.
        let s = sched_at(1.0, 0.25, 0.3);
        assert_eq!(
            s.exchange(1),
            Exchange {
                index: 1,
                start_step: 50,
                end_step: 100
            }
        );
    }

    #[test]
    fn commands_due_are_those_acting_before_the_exchange_end_and_published_before_it() {
        for &(ts, td, phase) in CASES {
            let s = sched_at(ts, td, phase);
            for e in s.exchanges().take(200) {
                let need = s.commands_due_before(e.end_step);
                for m in 0..need {
                    assert!(s.action(m).step < e.end_step);
                }
                assert!(s.action(need).step >= e.end_step, "Ts={ts} Td={td} {e:?}");
                // Every needed command answers a measurement of an earlier exchange: causal.
                if need > 0 {
                    assert!(s.exchange_of(need - 1) < e.index, "Ts={ts} Td={td} {e:?}");
                }
            }
        }
    }

    #[test]
    fn bad_values_are_refused_with_the_field_name() {
        let e = Schedule::new(&ScheduleConfig {
            delay_wingbeats: -0.1,
            ..Default::default()
        })
        .unwrap_err();
        assert_eq!(e.field, "delay_wingbeats");
        let e = Schedule::new(&ScheduleConfig {
            exchanges_per_wingbeat: 3,
            ..Default::default()
        })
        .unwrap_err();
        assert_eq!(e.field, "exchanges_per_wingbeat");
        let e = Schedule::new(&ScheduleConfig {
            sensing_interval_wingbeats: 0.001,
            ..Default::default()
        })
        .unwrap_err();
        assert_eq!(e.field, "sensing_interval_wingbeats");
        assert!(e
            .to_string()
            .contains("schedule.sensing_interval_wingbeats"));
    }

    #[test]
    fn the_sensing_phase_places_every_whole_wingbeat_sample_in_the_stroke() {
        let s = Schedule::new(&ScheduleConfig {
            sensing_phase_wingbeats: 0.25,
            ..Default::default()
        })
        .unwrap();
        for m in 0..50 {
            let r = s.request(m);
            assert_eq!(r.sample_step, 100 * m + 25, "m = {m}");
        }
        // Td = 0.5 from a mid-downstroke sample acts at mid-upstroke.
        let a = s.action(3);
        assert_eq!((a.step, a.raised), (375, false));
    }

    #[test]
    fn the_sensing_phase_is_the_offset_under_its_new_name() {
        let by_phase = Schedule::new(&ScheduleConfig {
            sensing_interval_wingbeats: 0.37,
            sensing_phase_wingbeats: 0.6,
            ..Default::default()
        })
        .unwrap();
        let by_offset = Schedule::new(&ScheduleConfig {
            sensing_interval_wingbeats: 0.37,
            sensing_offset_wingbeats: 0.6,
            ..Default::default()
        })
        .unwrap();
        assert_eq!(by_phase, by_offset);
        // The default is today's schedule: the first sample at time zero.
        assert_eq!(
            Schedule::new(&ScheduleConfig::default())
                .unwrap()
                .request(0)
                .sample_step,
            0
        );
    }

    #[test]
    fn a_sensing_phase_out_of_range_or_beside_an_offset_is_refused() {
        for bad in [-0.1, 1.0, 1.5, f64::NAN] {
            let e = Schedule::new(&ScheduleConfig {
                sensing_phase_wingbeats: bad,
                ..Default::default()
            })
            .unwrap_err();
            assert_eq!(e.field, "sensing_phase_wingbeats", "{bad}");
            let text = e.to_string();
            assert!(
                text.starts_with("schedule.sensing_phase_wingbeats = "),
                "{text}"
            );
            assert!(text.contains("0 to less than 1 wingbeat"), "{text}");
        }
        let e = Schedule::new(&ScheduleConfig {
            sensing_phase_wingbeats: 0.25,
            sensing_offset_wingbeats: 2.0,
            ..Default::default()
        })
        .unwrap_err();
        assert_eq!(e.field, "sensing_phase_wingbeats");
        assert!(e.to_string().contains("not both"), "{e}");
    }
}
