//! The linear verdict of each rotation against the flights of the per-axis sensing diagrams.
//!
//! ```sh
//! cargo run --release -p flyloop-studies --example axis_agreement -- \
//!   --set circuit.file=pd-time-delayed-3axis --ts 0.5,1,1.5,2 --td 0:4:0.125 --jobs 2 \
//!   --flights roll=runs/sweeps/sensing-phase-diagram-roll/results.csv:roll_recovered \
//!   --flights yaw=runs/sweeps/sensing-phase-diagram-yaw/results.csv:yaw_recovered \
//!   --out docs/sensing-phase-diagram-axes-agreement.csv
//! ```
//!
//! At every (Ts, Td) of the grid it analyses the closed loop over the full state (the default
//! scenario with the `--set` overrides; ideal senses unless they say otherwise) at Td and at
//! Td -+ 1/16 wingbeat, and takes each rotation's largest multiplier (the modes labelled by the
//! axis they mostly move, as `flyloop analyze closed-loop` labels them; no orbit found counts
//! as unstable). An axis' linear verdict is "stable" when its largest modulus is below 1; a
//! point is away from that axis' boundary when the verdict is the same a sixteenth of a
//! wingbeat either side (the rule of the pitch study's agreement grid). Each `--flights
//! AXIS=RESULTS:METRIC` gives that axis' flown verdict: the yes/no METRIC of the sweep's
//! `results.csv` at the same (Ts, Td) (its axes named `Ts` and `Td`). It writes one row per
//! point with every axis' moduli, verdicts and agreement, and prints per axis how many points
//! away from its boundary agree.

use anyhow::{anyhow, bail, Context};
use std::collections::BTreeMap;
use std::path::PathBuf;
use studies::closed_loop::{axis_moduli_with, grid, LoopSetup};

const AXES: [&str; 3] = ["pitch", "roll", "yaw"];

struct Flights {
    axis: usize,
    path: PathBuf,
    metric: String,
    /// (Ts, Td) in units of 1e-9 wingbeat -> the verdict.
    verdict: BTreeMap<(i64, i64), bool>,
}

fn key(ts: f64, td: f64) -> (i64, i64) {
    ((ts * 1e9).round() as i64, (td * 1e9).round() as i64)
}

fn read_flights(spec: &str) -> anyhow::Result<Flights> {
    let (axis, rest) = spec
        .split_once('=')
        .ok_or_else(|| anyhow!("--flights {spec:?}: want AXIS=RESULTS.csv:METRIC"))?;
    let (path, metric) = rest
        .rsplit_once(':')
        .ok_or_else(|| anyhow!("--flights {spec:?}: want AXIS=RESULTS.csv:METRIC"))?;
    let axis = AXES
        .iter()
        .position(|a| *a == axis)
        .ok_or_else(|| anyhow!("--flights {spec:?}: axis {axis:?}: allowed pitch, roll, yaw"))?;
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {path}"))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| anyhow!("{path}: no column {name:?}"))
    };
    let (cts, ctd, cm) = (col("Ts")?, col("Td")?, col(metric)?);
    let mut verdict = BTreeMap::new();
    for (n, l) in lines.enumerate() {
        let r: Vec<&str> = l.split(',').collect();
        let num = |c: usize| -> anyhow::Result<f64> {
            r.get(c)
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| anyhow!("{path} line {}: not a number in column {c}", n + 2))
        };
        let v = match r.get(cm).copied() {
            Some("true") => true,
            Some("false") => false,
            other => bail!(
                "{path} line {}: {metric} is {other:?}, not true or false",
                n + 2
            ),
        };
        verdict.insert(key(num(cts)?, num(ctd)?), v);
    }
    Ok(Flights {
        axis,
        path: path.into(),
        metric: metric.into(),
        verdict,
    })
}

/// Each rotation's largest multiplier modulus at (ts, td): infinite when no orbit is found.
fn moduli(setup: &LoopSetup, ts: f64, td: f64) -> anyhow::Result<[f64; 3]> {
    let sets = [
        ("schedule.sensing_interval_wingbeats", format!("{ts}")),
        ("schedule.delay_wingbeats", format!("{td}")),
    ];
    let m = axis_moduli_with(setup, &sets, 64, 1e-5)?;
    Ok([m[0], m[1], m[2]])
}

fn main() -> anyhow::Result<()> {
    let mut sets = Vec::new();
    let mut ts_list = "0.5,1,1.5,2".to_string();
    let mut td_grid = "0:4:0.125".to_string();
    let mut jobs = 2usize;
    let mut flights = Vec::new();
    let mut out: Option<PathBuf> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut val = || args.next().ok_or_else(|| anyhow!("{a} needs a value"));
        match a.as_str() {
            "--set" => sets.push(val()?),
            "--ts" => ts_list = val()?,
            "--td" => td_grid = val()?,
            "--jobs" => jobs = val()?.parse().context("--jobs")?,
            "--flights" => flights.push(read_flights(&val()?)?),
            "--out" => out = Some(val()?.into()),
            _ => bail!("unknown argument {a:?}: see the example's header"),
        }
    }
    let ts: Vec<f64> = ts_list
        .split(',')
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .with_context(|| format!("--ts {v:?}"))
        })
        .collect::<anyhow::Result<_>>()?;
    let tds = grid(&td_grid, "--td")?;
    let r = flight::scenario::load(None, &sets)?;
    let setup = LoopSetup::new(&r.table, &std::env::current_dir()?)?;
    // Every delay analysed once: the grid's and a sixteenth either side.
    let mut work: Vec<(f64, f64)> = Vec::new();
    for &t in &ts {
        for &d in &tds {
            for dd in [d - 1.0 / 16.0, d, d + 1.0 / 16.0] {
                if dd >= 0.0 && !work.iter().any(|w| key(w.0, w.1) == key(t, dd)) {
                    work.push((t, dd));
                }
            }
        }
    }
    let next = std::sync::atomic::AtomicUsize::new(0);
    let done = std::sync::Mutex::new(BTreeMap::new());
    let started = std::time::Instant::now();
    std::thread::scope(|sc| {
        for _ in 0..jobs.max(1) {
            sc.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(&(t, d)) = work.get(i) else { break };
                let m = moduli(&setup, t, d);
                done.lock().unwrap().insert(key(t, d), m);
            });
        }
    });
    let done = done.into_inner().unwrap();
    let at = |t: f64, d: f64| -> anyhow::Result<Option<[f64; 3]>> {
        match done.get(&key(t, d)) {
            None => Ok(None),
            Some(Ok(m)) => Ok(Some(*m)),
            Some(Err(e)) => Err(anyhow!("Ts {t} Td {d}: {e:#}")),
        }
    };
    let mut csv = String::from("Ts_wingbeats,Td_wingbeats");
    for a in AXES {
        csv.push_str(&format!(
            ",max_modulus_{a},linear_stable_{a},near_boundary_{a}"
        ));
    }
    for f in &flights {
        let a = AXES[f.axis];
        csv.push_str(&format!(",flight_{a}_{},agree_{a}", f.metric));
    }
    csv.push('\n');
    // Per axis with flights: (agree away, away, agree all, all).
    let mut tally = vec![(0usize, 0usize, 0usize, 0usize); flights.len()];
    let mut disagree: Vec<String> = Vec::new();
    for &t in &ts {
        for &d in &tds {
            let m = at(t, d)?.expect("every grid point analysed");
            let stable = m.map(|v| v < 1.0);
            let mut near = [false; 3];
            for dd in [d - 1.0 / 16.0, d + 1.0 / 16.0] {
                if let Some(n) = at(t, dd)? {
                    for k in 0..3 {
                        near[k] |= (n[k] < 1.0) != stable[k];
                    }
                }
            }
            csv.push_str(&format!("{t},{d}"));
            for k in 0..3 {
                csv.push_str(&format!(",{},{},{}", m[k], stable[k], near[k]));
            }
            for (f, tl) in flights.iter().zip(tally.iter_mut()) {
                let Some(&v) = f.verdict.get(&key(t, d)) else {
                    bail!("{}: no point at Ts {t}, Td {d}", f.path.display());
                };
                let ok = v == stable[f.axis];
                csv.push_str(&format!(",{v},{ok}"));
                tl.2 += ok as usize;
                tl.3 += 1;
                if !near[f.axis] {
                    tl.0 += ok as usize;
                    tl.1 += 1;
                    if !ok {
                        disagree.push(format!(
                            "{} Ts {t} Td {d}: linear max |mu| {:.4}, flight {} {v}",
                            AXES[f.axis], m[f.axis], f.metric
                        ));
                    }
                }
            }
            csv.push('\n');
        }
    }
    if let Some(o) = &out {
        std::fs::write(o, csv).with_context(|| format!("cannot write {}", o.display()))?;
        println!("wrote {}", o.display());
    }
    println!(
        "{} analyses in {:.0} s at {jobs} threads",
        work.len(),
        started.elapsed().as_secs_f64()
    );
    for (f, tl) in flights.iter().zip(&tally) {
        println!(
            "{}: {} of {} points away from the linear boundary agree with {} ({:.1} %), {} of {} in all",
            AXES[f.axis],
            tl.0,
            tl.1,
            f.metric,
            100.0 * tl.0 as f64 / tl.1.max(1) as f64,
            tl.2,
            tl.3
        );
    }
    for d in disagree {
        println!("  disagree: {d}");
    }
    Ok(())
}
