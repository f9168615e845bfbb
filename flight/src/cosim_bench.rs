//! `bench cosim`: the multi-process loop's wall time over the in-process twin's at delays of 0,
//! one and two exchange intervals, beside the floor of the bare iceoryx2 ring
//! ([`crate::ring`]) measured in the same invocation, with a verdict per delay and, when a
//! target is missed, the reason the measurements point to.
//!
//! At Td = 0 the loop is sequential: every exchange waits for the three-hop round trip, so its
//! floor is the ring's round trip and there is no target. With a delay of one exchange interval
//! or more the sim runs ahead while the sensors and the circuit answer (a pipelined sim never
//! waits): its floor is the ring's send, and the target is at most
//! [`PIPELINED_TARGET_RATIO`] times the twin. That target cannot be met when the round trip is
//! longer than the delay window (the sim then waits for its commands after all), nor when the
//! three processes do not get a core each (the sensors and the circuit then take the sim's).

use crate::procs::new_run_id;
use crate::ring::{self, median, RingFloor};
use crate::run::{self, Execution};
use crate::scenario;
use anyhow::bail;
use serde_json::json;

/// The target of a pipelined loop (a delay of at least one exchange interval): at most this
/// many times the in-process twin's wall time.
pub const PIPELINED_TARGET_RATIO: f64 = 1.1;

/// The delays `bench cosim` flies, in wingbeats: 0 and, at the default two exchanges per
/// wingbeat, one and two exchange intervals.
pub const DELAYS_WINGBEATS: [f64; 3] = [0.0, 0.5, 1.0];

/// Round trips of the bare ring per measurement.
const RING_ROUNDS: u64 = 2000;

/// One delay's medians, as `bench cosim --json` prints them (times in seconds, costs in us).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DelayRow {
    pub delay_wingbeats: f64,
    pub delay_intervals: f64,
    /// Intervals the schedule lets the sim integrate while a round trip is on its way
    /// ([`ahead_intervals`]): 0 is sequential.
    pub ahead_intervals: u64,
    pub in_process_s: f64,
    pub multi_process_s: f64,
    pub multi_process_pinned_s: f64,
    pub ratio_multi_over_in: f64,
    pub ratio_pinned_over_in: f64,
    /// The twin's wall time per exchange interval.
    pub interval_in_process_us: f64,
    pub per_exchange_overhead_us: f64,
    pub per_exchange_overhead_pinned_us: f64,
    /// The ratio the ring's floor alone would give: the twin plus one round trip per exchange
    /// (Td = 0) or plus one send per exchange (pipelined).
    pub floor_ratio: f64,
    /// [`PIPELINED_TARGET_RATIO`] when pipelined, none at Td = 0.
    pub target_ratio: Option<f64>,
    /// "met", "NOT met" or "no target".
    pub verdict: String,
    /// What the numbers say about the cost (always given; the reason when a target is missed).
    pub reason: String,
}

/// The machine's state around the measurement.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Machine {
    pub cores: usize,
    /// 1-minute load average before the bench started anything.
    pub load_before: f64,
    pub load_after: f64,
}

/// The 1-minute load average (NaN where the kernel does not say).
pub fn load_average() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(f64::NAN)
}

/// The number of cores this process may use.
pub fn cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// Medians of one delay's rounds, with the ring's floor measured beside them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    pub delay_wingbeats: f64,
    pub exchanges_per_wingbeat: u32,
    pub exchanges: f64,
    pub in_process_s: f64,
    pub multi_process_s: f64,
    pub multi_process_pinned_s: f64,
    pub ratio_multi_over_in: f64,
    pub ratio_pinned_over_in: f64,
    /// Intervals the sim may integrate between publishing a measurement and needing its
    /// command ([`ahead_intervals`]): 0 is a sequential loop, 1 or more a pipeline.
    pub ahead_intervals: u64,
}

/// How many exchanges the sim can integrate, under `cfg`, while a measurement's round trip is
/// on its way: the fewest, over measurements of the steady run (the first few, which have no
/// earlier exchange, left out), of the exchanges between the one that publishes a measurement
/// and the one before which its command must be held, less one. A measurement on a regular
/// boundary (step `kS`) is published with the interval that ends there; with a delay of one
/// interval its command acts at `(k+1)S`, so the sim integrates interval `k` while the round
/// trip runs: one to spare. A delay shorter than the wait for the next boundary leaves none:
/// the round trip is on the critical path (docs/design.md §2).
pub fn ahead_intervals(cfg: &protocol::schedule::ScheduleConfig) -> anyhow::Result<u64> {
    let s = protocol::schedule::Schedule::new(cfg)?;
    let exchanges: Vec<_> = s.exchanges().take(4096).collect();
    let mut fewest = None;
    for m in 4..36 {
        let published = s.exchange_of(m);
        let a = s.action(m).step;
        // The first exchange that integrates past the action step needs the command.
        let Some(needed) = exchanges.iter().find(|e| e.end_step > a) else {
            break;
        };
        let spare = needed.index.saturating_sub(published + 1);
        fewest = Some(fewest.map_or(spare, |f: u64| f.min(spare)));
    }
    Ok(fewest.unwrap_or(0))
}

/// The verdict of one delay, from its medians, the ring's floor and the machine.
pub fn judge(m: &Measured, floor: &RingFloor, machine: &Machine) -> DelayRow {
    let us = |s: f64| s / m.exchanges * 1e6;
    let interval = us(m.in_process_s);
    let overhead = us(m.multi_process_s - m.in_process_s);
    let delay_intervals = m.delay_wingbeats * m.exchanges_per_wingbeat as f64;
    // The target is the issue's: 1.1x from a delay of one interval on. Whether the loop can
    // overlap is the schedule's to say (ahead_intervals).
    let targeted = delay_intervals >= 1.0 - 1e-9;
    let pipelined = m.ahead_intervals >= 1;
    let (rt, send) = (floor.round_trip_s * 1e6, floor.send_s * 1e6);
    let floor_ratio = 1.0 + if pipelined { send } else { rt } / interval;
    let ratio = m.ratio_multi_over_in;
    let (target_ratio, verdict) = if !targeted {
        (None, "no target".to_string())
    } else if ratio <= PIPELINED_TARGET_RATIO {
        (Some(PIPELINED_TARGET_RATIO), "met".to_string())
    } else {
        (Some(PIPELINED_TARGET_RATIO), "NOT met".to_string())
    };
    let sequential = format!(
        "sequential: each exchange waits for a three-hop round trip, {rt:.1} us in the bare ring (floor {floor_ratio:.3}x); the loop pays {overhead:.1} us per exchange over the twin's {interval:.1} us interval"
    );
    let reason = if !targeted {
        sequential
    } else if !pipelined {
        let verdict = if ratio <= PIPELINED_TARGET_RATIO {
            "met all the same".to_string()
        } else {
            format!(
                "the {PIPELINED_TARGET_RATIO}x target is impossible here: the floor alone is {floor_ratio:.3}x"
            )
        };
        format!(
            "{sequential}. The schedule makes this delay sequential: {delay_intervals:.2} interval(s) after its sample a command is due before the exchange after the one that publishes its measurement ends, so no exchange is left to overlap with the round trip; {verdict} (a pipeline needs a command due at least one whole exchange after its measurement is published)"
        )
    } else {
        pipelined_reason(ratio, m.ahead_intervals, interval, overhead, floor, machine)
    };
    DelayRow {
        delay_wingbeats: m.delay_wingbeats,
        delay_intervals,
        ahead_intervals: m.ahead_intervals,
        in_process_s: m.in_process_s,
        multi_process_s: m.multi_process_s,
        multi_process_pinned_s: m.multi_process_pinned_s,
        ratio_multi_over_in: ratio,
        ratio_pinned_over_in: m.ratio_pinned_over_in,
        interval_in_process_us: interval,
        per_exchange_overhead_us: overhead,
        per_exchange_overhead_pinned_us: us(m.multi_process_pinned_s - m.in_process_s),
        floor_ratio,
        target_ratio,
        verdict,
        reason,
    }
}

/// What limits a pipelined loop: the round trip against the delay window, the transport's own
/// send cost, or the cores.
fn pipelined_reason(
    ratio: f64,
    ahead_intervals: u64,
    interval_us: f64,
    overhead_us: f64,
    floor: &RingFloor,
    machine: &Machine,
) -> String {
    let (rt, send) = (floor.round_trip_s * 1e6, floor.send_s * 1e6);
    let window = ahead_intervals as f64 * interval_us;
    let allowed = (PIPELINED_TARGET_RATIO - 1.0) * interval_us;
    let head = format!(
        "pipelined: the sim runs {ahead_intervals} interval(s) ({window:.0} us) ahead; the bare ring's send costs it {send:.1} us per exchange (floor {:.3}x) and its round trip ({rt:.1} us) {} the window; the loop pays {overhead_us:.1} us per exchange, {allowed:.1} us allowed",
        1.0 + send / interval_us,
        if rt < window { "fits in" } else { "exceeds" }
    );
    if ratio <= PIPELINED_TARGET_RATIO {
        return head;
    }
    let share = 100.0 * send / allowed;
    // Other work takes more than half a core of what the three processes could have.
    let wanted = machine.cores.min(3) as f64;
    let loaded = machine.cores as f64 - machine.load_before < wanted - 0.5;
    let why = if rt >= window {
        "the target is impossible here: this VM's wake-up latency makes the round trip longer than the delay window, so the sim waits for its commands".to_string()
    } else if send >= allowed {
        "the target is impossible here: the transport's own send already costs more than the allowance".to_string()
    } else if machine.cores < 3 {
        // Fewer cores than processes is the structural reason; the load is said beside it.
        format!(
            "the transport is not the cost (its floor is {share:.0} % of the allowance): three processes share {} cores, so the sensors and the circuit take turns on the sim's core{}",
            machine.cores,
            if loaded {
                format!(" (and the load average was {:.1} before the bench)", machine.load_before)
            } else {
                String::new()
            }
        )
    } else if loaded {
        format!(
            "the transport is not the cost (its floor is {share:.0} % of the allowance): the machine was loaded (load average {:.1} before the bench, on {} cores), so the three processes did not get a core each and the sensors and the circuit took the sim's; measure on a quiet machine",
            machine.load_before, machine.cores
        )
    } else {
        format!(
            "the transport is not the cost (its floor is {share:.0} % of the allowance): the rest is the processes' own work per exchange"
        )
    };
    format!("{head}; {why}")
}

/// Flies the default scenario for `wingbeats` at each of [`DELAYS_WINGBEATS`], `repeats` times
/// each in-process, multi-process and multi-process on one core (interleaved), beside the bare
/// ring, and returns what `bench cosim --json` prints. Progress goes to stderr.
pub fn measure(wingbeats: u64, repeats: u32) -> anyhow::Result<serde_json::Value> {
    if repeats == 0 {
        bail!("--repeats must be at least 1");
    }
    let load_before = load_average();
    let root = std::env::temp_dir().join(format!("flyloop-bench-{:016x}", new_run_id()));
    let result = measure_in(&root, wingbeats, repeats, load_before);
    let _ = std::fs::remove_dir_all(&root);
    result
}

fn measure_in(
    root: &std::path::Path,
    wingbeats: u64,
    repeats: u32,
    load_before: f64,
) -> anyhow::Result<serde_json::Value> {
    // The floor, before and after the loops: the better of the two (the least disturbed).
    let ring_before = (
        ring::floor(RING_ROUNDS, false)?,
        ring::floor(RING_ROUNDS, true)?,
    );
    eprintln!(
        "bench cosim: bare iceoryx2 ring: round trip {:.1} us free, {:.1} us on one core; send {:.1} us",
        ring_before.0.round_trip_s * 1e6,
        ring_before.1.round_trip_s * 1e6,
        ring_before.0.send_s * 1e6
    );
    let mut measured = Vec::new();
    for delay in DELAYS_WINGBEATS {
        measured.push(measure_delay(root, wingbeats, repeats, delay)?);
    }
    let ring_after = (
        ring::floor(RING_ROUNDS, false)?,
        ring::floor(RING_ROUNDS, true)?,
    );
    let best = |a: RingFloor, b: RingFloor| RingFloor {
        round_trip_s: a.round_trip_s.min(b.round_trip_s),
        send_s: a.send_s.min(b.send_s),
    };
    let free = best(ring_before.0, ring_after.0);
    let pinned = best(ring_before.1, ring_after.1);
    let machine = Machine {
        cores: cores(),
        load_before,
        load_after: load_average(),
    };
    let rows: Vec<DelayRow> = measured.iter().map(|m| judge(m, &free, &machine)).collect();
    Ok(json!({
        "wingbeats": wingbeats,
        "repeats": repeats,
        "machine": machine,
        "floor": {
            "round_trip_us": free.round_trip_s * 1e6,
            "round_trip_pinned_us": pinned.round_trip_s * 1e6,
            "send_us": free.send_s * 1e6,
            "send_pinned_us": pinned.send_s * 1e6,
            "rounds": RING_ROUNDS,
        },
        "target_ratio_pipelined": PIPELINED_TARGET_RATIO,
        "runs": rows,
    }))
}

/// `repeats` interleaved rounds of one delay: in-process, multi-process, multi-process on one
/// core; their medians.
fn measure_delay(
    root: &std::path::Path,
    wingbeats: u64,
    repeats: u32,
    delay: f64,
) -> anyhow::Result<Measured> {
    let sets = vec![
        format!("run.wingbeats={wingbeats}"),
        format!("schedule.delay_wingbeats={delay}"),
    ];
    let resolved = scenario::load(None, &sets)?;
    let (mut free, mut pinned, mut inproc) = (Vec::new(), Vec::new(), Vec::new());
    let (mut r_free, mut r_pinned) = (Vec::new(), Vec::new());
    for r in 0..repeats {
        // The integration loop's own wall time (start-up of processes and trim excluded).
        let time = |mode: Execution, pin: bool, tag: &str| -> anyhow::Result<f64> {
            let dir = root.join(format!("{tag}-{delay}-{r}"));
            run::run_with(&resolved, &dir, mode, run::Options { pin_one_core: pin })?;
            let t = protocol::rundir::read_json(&dir.join(protocol::rundir::TIMING))?;
            let _ = std::fs::remove_dir_all(&dir);
            t["loop_wall_s"]
                .as_f64()
                .ok_or_else(|| anyhow::anyhow!("timing.json without loop_wall_s"))
        };
        // Interleaved, so a drift of the machine's speed hits all three alike.
        let i = time(Execution::InProcess, false, "ip")?;
        let m = time(Execution::MultiProcess, false, "mp")?;
        let p = time(Execution::MultiProcess, true, "pin")?;
        eprintln!("bench cosim: Td={delay} wb, round {}: in-process {i:.3} s, multi-process {m:.3} s ({:.3}x), pinned to one core {p:.3} s ({:.3}x)", r + 1, m / i, p / i);
        free.push(m);
        pinned.push(p);
        inproc.push(i);
        r_free.push(m / i);
        r_pinned.push(p / i);
    }
    let per_wb = resolved.scenario.schedule.exchanges_per_wingbeat;
    let ahead = ahead_intervals(&resolved.scenario.schedule)?;
    Ok(Measured {
        ahead_intervals: ahead,
        delay_wingbeats: delay,
        exchanges_per_wingbeat: per_wb,
        // As the schedule cuts them (a delay below the wait for the next boundary adds some).
        exchanges: protocol::schedule::Schedule::new(&resolved.scenario.schedule)?
            .exchanges_for(wingbeats) as f64,
        in_process_s: median(inproc),
        multi_process_s: median(free),
        multi_process_pinned_s: median(pinned),
        ratio_multi_over_in: median(r_free),
        ratio_pinned_over_in: median(r_pinned),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn measured(delay_wb: f64, ip: f64, mp: f64) -> Measured {
        Measured {
            // Measurements on regular boundaries: one interval of delay leaves one to spare.
            ahead_intervals: (delay_wb * 2.0).round() as u64,
            delay_wingbeats: delay_wb,
            exchanges_per_wingbeat: 2,
            exchanges: 2000.0,
            in_process_s: ip,
            multi_process_s: mp,
            multi_process_pinned_s: mp,
            ratio_multi_over_in: mp / ip,
            ratio_pinned_over_in: mp / ip,
        }
    }

    const FLOOR: RingFloor = RingFloor {
        round_trip_s: 90e-6,
        send_s: 8e-6,
    };
    const QUIET: Machine = Machine {
        cores: 4,
        load_before: 0.1,
        load_after: 0.1,
    };

    #[test]
    fn td_zero_has_no_target_and_its_floor_is_the_round_trip() {
        // 1 s over 2000 exchanges: 500 us an interval; a 90 us round trip gives 1.18x.
        let r = judge(&measured(0.0, 1.0, 1.3), &FLOOR, &QUIET);
        assert_eq!(r.verdict, "no target");
        assert_eq!(r.target_ratio, None);
        assert!((r.floor_ratio - 1.18).abs() < 1e-12, "{}", r.floor_ratio);
        assert!((r.per_exchange_overhead_us - 150.0).abs() < 1e-9);
        assert!(r.reason.starts_with("sequential"), "{}", r.reason);
    }

    #[test]
    fn a_pipelined_delay_is_judged_against_the_target() {
        // One interval of delay from samples on the boundaries: one to spare, the floor is
        // the send's.
        let met = judge(&measured(0.5, 1.0, 1.008), &FLOOR, &QUIET);
        assert_eq!((met.verdict.as_str(), met.delay_intervals), ("met", 1.0));
        assert_eq!(met.target_ratio, Some(PIPELINED_TARGET_RATIO));
        assert!(
            (met.floor_ratio - 1.016).abs() < 1e-12,
            "{}",
            met.floor_ratio
        );
        assert!(met
            .reason
            .starts_with("pipelined: the sim runs 1 interval(s)"));
        let missed = judge(&measured(0.5, 1.0, 1.2), &FLOOR, &QUIET);
        assert_eq!(
            (missed.verdict.as_str(), missed.delay_intervals),
            ("NOT met", 1.0)
        );
        assert!(missed.reason.contains("own work"), "{}", missed.reason);
        let two = Machine { cores: 2, ..QUIET };
        let r = judge(&measured(0.5, 1.0, 1.2), &FLOOR, &two);
        assert!(r.reason.contains("share 2 cores"), "{}", r.reason);
        // Fewer cores than processes is said first even when the load is up as well.
        let busy = Machine {
            cores: 2,
            load_before: 0.7,
            ..QUIET
        };
        let r = judge(&measured(0.5, 1.0, 1.2), &FLOOR, &busy);
        assert!(
            r.reason.contains("share 2 cores") && r.reason.contains("load average was 0.7"),
            "{}",
            r.reason
        );
    }

    #[test]
    fn a_delay_with_no_exchange_to_spare_is_sequential_by_the_schedule() {
        // One interval of delay from samples late in an interval (phase 0.4 at Ts = 0.5:
        // ahead_intervals is 0). The target stays, the floor is the round trip's and the
        // reason says why.
        let r = judge(
            &Measured {
                ahead_intervals: 0,
                ..measured(0.5, 1.0, 1.2)
            },
            &FLOOR,
            &QUIET,
        );
        assert_eq!((r.verdict.as_str(), r.target_ratio), ("NOT met", Some(1.1)));
        assert!((r.floor_ratio - 1.18).abs() < 1e-12, "{}", r.floor_ratio);
        assert!(
            r.reason
                .contains("The schedule makes this delay sequential")
                && r.reason
                    .contains("impossible here: the floor alone is 1.180x"),
            "{}",
            r.reason
        );
    }

    #[test]
    fn the_schedule_leaves_an_interval_to_spare_from_one_interval_of_delay() {
        let cfg = |delay: f64, ts: f64, phase: f64| protocol::schedule::ScheduleConfig {
            delay_wingbeats: delay,
            sensing_interval_wingbeats: ts,
            sensing_phase_wingbeats: phase,
            ..Default::default()
        };
        // Half-wingbeat intervals, sensing on every regular boundary (the default scenario):
        // a sample there is published with the interval that ends there.
        assert_eq!(ahead_intervals(&cfg(0.0, 0.5, 0.0)).unwrap(), 0);
        assert_eq!(ahead_intervals(&cfg(0.25, 0.5, 0.0)).unwrap(), 0);
        assert_eq!(ahead_intervals(&cfg(0.5, 0.5, 0.0)).unwrap(), 1);
        assert_eq!(ahead_intervals(&cfg(1.0, 0.5, 0.0)).unwrap(), 2);
        assert_eq!(ahead_intervals(&cfg(1.5, 0.5, 0.0)).unwrap(), 3);
        // Sensing late in an interval: one interval of delay is due before the next
        // exchange ends; half as much again leaves one to spare.
        assert_eq!(ahead_intervals(&cfg(0.5, 0.5, 0.4)).unwrap(), 0);
        assert_eq!(ahead_intervals(&cfg(0.75, 0.5, 0.4)).unwrap(), 1);
    }

    #[test]
    fn a_missed_target_names_its_reason() {
        // A 600 us round trip does not fit in the one 500 us interval the sim has to spare
        // at one interval of delay: the sim waits.
        let slow = RingFloor {
            round_trip_s: 600e-6,
            send_s: 8e-6,
        };
        let r = judge(&measured(0.5, 1.0, 1.3), &slow, &QUIET);
        assert!(
            r.reason.contains("exceeds the window") && r.reason.contains("impossible"),
            "{}",
            r.reason
        );
        // Loaded, on enough cores: the floor is small, the cores are taken.
        let loaded = Machine {
            cores: 4,
            load_before: 6.0,
            load_after: 6.0,
        };
        let r = judge(&measured(0.5, 1.0, 1.3), &FLOOR, &loaded);
        assert!(
            r.reason.contains("load average 6.0") && r.reason.contains("not the cost"),
            "{}",
            r.reason
        );
    }

    #[test]
    fn no_repeats_is_refused() {
        let e = measure(1, 0).unwrap_err();
        assert_eq!(e.to_string(), "--repeats must be at least 1");
    }
}
