//! `bench cosim`: the multi-process loop's wall time over the in-process twin's, and the cost
//! per exchange against iceoryx2's own three-process round trip, measured side by side.

use crate::procs::new_run_id;
use crate::run::{self, Execution};
use crate::scenario;
use anyhow::bail;
use serde_json::json;

/// The project's aim for the co-simulation: the multi-process loop at most this many times
/// the in-process twin's wall time.
pub const COSIM_AIM_RATIO: f64 = 1.2;

/// What `bench cosim` compares against, and the verdict.
pub fn verdict(ratio: f64, overhead_us: f64, round_trip_us: f64) -> String {
    format!(
        "against the aim of at most {COSIM_AIM_RATIO}x the in-process twin: {}; the {overhead_us:.1} us per exchange is {:.2}x iceoryx2's own round trip measured just now ({round_trip_us:.1} us)",
        if ratio <= COSIM_AIM_RATIO {
            format!("met ({ratio:.3}x)")
        } else {
            format!("NOT met ({ratio:.3}x)")
        },
        overhead_us / round_trip_us
    )
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Flies the default scenario for `wingbeats` at delays 0 and 1 wingbeat, `repeats` times
/// each in-process, multi-process and multi-process on one core (interleaved), and returns
/// the medians as `bench cosim --json` prints them. Progress goes to stderr.
pub fn measure(wingbeats: u64, repeats: u32) -> anyhow::Result<serde_json::Value> {
    if repeats == 0 {
        bail!("--repeats must be at least 1");
    }
    let root = std::env::temp_dir().join(format!("flyloop-bench-{:016x}", new_run_id()));
    // iceoryx2's own three-process round trip, measured here, now.
    let ring_free = crate::ring::round_trip(2000, false)?;
    let ring_pinned = crate::ring::round_trip(2000, true)?;
    eprintln!(
        "bench cosim: bare iceoryx2 three-process round trip: {:.1} us free, {:.1} us on one core",
        ring_free * 1e6,
        ring_pinned * 1e6
    );
    let mut rows = Vec::new();
    for delay in [0.0, 1.0] {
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
        let exchanges =
            (wingbeats * resolved.scenario.schedule.exchanges_per_wingbeat as u64) as f64;
        let (m, p, i) = (median(free), median(pinned), median(inproc));
        rows.push(json!({
            "delay_wingbeats": delay,
            "in_process_s": i,
            "multi_process_s": m,
            "multi_process_pinned_s": p,
            "ratio_multi_over_in": median(r_free),
            "ratio_pinned_over_in": median(r_pinned),
            "per_exchange_overhead_us": (m - i) / exchanges * 1e6,
            "per_exchange_overhead_pinned_us": (p - i) / exchanges * 1e6,
        }));
    }
    let _ = std::fs::remove_dir_all(&root);
    Ok(json!({
        "wingbeats": wingbeats,
        "repeats": repeats,
        "iceoryx2_round_trip_us": ring_free * 1e6,
        "iceoryx2_round_trip_pinned_us": ring_pinned * 1e6,
        "runs": rows,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_verdict_says_what_it_compares_against() {
        let c = verdict(1.26, 41.0, 94.0);
        assert!(
            c.contains("aim of at most 1.2x") && c.contains("NOT met (1.260x)"),
            "{c}"
        );
        assert!(c.contains("0.44x iceoryx2's own round trip"), "{c}");
        assert!(verdict(1.2, 10.0, 94.0).contains(": met (1.200x)"));
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
    }

    #[test]
    fn no_repeats_is_refused() {
        let e = measure(1, 0).unwrap_err();
        assert_eq!(e.to_string(), "--repeats must be at least 1");
    }
}
