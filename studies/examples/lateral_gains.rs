//! The lateral gain rule of `circuits/pd-time-delayed-3axis-linear.toml` (the rule of
//! `pd-time-delayed-3axis` until its gains were chosen by flights): over a grid of the roll and
//! yaw gains, the largest roll- or yaw-labelled multiplier of the closed loop at each of the
//! given delays, and the points ranked by the largest of them.
//!
//! ```sh
//! cargo run --release -p flyloop-studies --example lateral_gains -- \
//!   --set circuit.file=pd-time-delayed-3axis-linear --ts 1 --td 0.5,1 \
//!   --k-phi 0.02,0.04,0.08 --k-p 0,0.0001,0.0003 --k-psi 0.04,0.08 --k-r 0.001,0.004 \
//!   --jobs 2 --out runs/lateral-gains.csv
//! ```
//!
//! At every point of the grid (every combination of the four lists) and every delay it analyses
//! the closed loop over the full state (the default scenario with the `--set` overrides; ideal
//! senses unless they say otherwise) at the sensing interval `--ts`, labels each multiplier by
//! the axis its mode mostly moves (as `flyloop analyze closed-loop` does) and keeps the largest
//! modulus among the roll and yaw modes (a loop with no orbit counts as infinite). A point's
//! score is the largest of those over the delays (the modulus is per period of the loop); the
//! points are written one a row and the ten lowest scores printed.

use anyhow::{anyhow, bail, Context};
use studies::closed_loop::{axis_moduli_with, LoopSetup};

fn list(s: &str, what: &str) -> anyhow::Result<Vec<f64>> {
    s.split(',')
        .map(|v| {
            let x: f64 = v.trim().parse().with_context(|| format!("{what} {v:?}"))?;
            if !x.is_finite() {
                bail!("{what} {v:?}: want a finite number");
            }
            Ok(x)
        })
        .collect()
}

/// The largest pitch, roll and yaw moduli at one point and delay: infinite with no orbit.
fn moduli(setup: &LoopSetup, ts: f64, td: f64, g: [f64; 4]) -> anyhow::Result<[f64; 3]> {
    let sets = [
        ("schedule.sensing_interval_wingbeats", format!("{ts}")),
        ("schedule.delay_wingbeats", format!("{td}")),
        ("circuit.params.K_PHI", format!("{:?}", g[0])),
        ("circuit.params.K_P", format!("{:?}", g[1])),
        ("circuit.params.K_PSI", format!("{:?}", g[2])),
        ("circuit.params.K_R", format!("{:?}", g[3])),
    ];
    let m = axis_moduli_with(setup, &sets, 64, 1e-5)?;
    Ok([m[0], m[1], m[2]])
}

fn main() -> anyhow::Result<()> {
    let mut sets = Vec::new();
    let mut ts = 1.0f64;
    let mut tds = vec![0.5, 1.0];
    let mut lists: [Vec<f64>; 4] = [vec![0.08], vec![0.0003], vec![0.08], vec![0.004]];
    let mut jobs = 2usize;
    let mut out: Option<std::path::PathBuf> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut val = || args.next().ok_or_else(|| anyhow!("{a} needs a value"));
        match a.as_str() {
            "--set" => sets.push(val()?),
            "--ts" => ts = val()?.parse().context("--ts")?,
            "--td" => tds = list(&val()?, "--td")?,
            "--k-phi" => lists[0] = list(&val()?, "--k-phi")?,
            "--k-p" => lists[1] = list(&val()?, "--k-p")?,
            "--k-psi" => lists[2] = list(&val()?, "--k-psi")?,
            "--k-r" => lists[3] = list(&val()?, "--k-r")?,
            "--jobs" => jobs = val()?.parse().context("--jobs")?,
            "--out" => out = Some(val()?.into()),
            _ => bail!("unknown argument {a:?}: see the example's header"),
        }
    }
    if !(ts > 0.0 && ts.is_finite()) {
        bail!("--ts {ts}: want a positive number of wingbeats");
    }
    if let Some(d) = tds.iter().find(|d| d.is_nan() || **d < 0.0) {
        bail!("--td {d}: want delays of 0 wingbeats or more");
    }
    let r = flight::scenario::load(None, &sets)?;
    let setup = LoopSetup::new(&r.table, &std::env::current_dir()?)?;
    let mut points: Vec<[f64; 4]> = Vec::new();
    for &a in &lists[0] {
        for &b in &lists[1] {
            for &c in &lists[2] {
                for &d in &lists[3] {
                    points.push([a, b, c, d]);
                }
            }
        }
    }
    let work: Vec<(usize, usize)> = (0..points.len())
        .flat_map(|p| (0..tds.len()).map(move |d| (p, d)))
        .collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let done = std::sync::Mutex::new(vec![None; work.len()]);
    let started = std::time::Instant::now();
    std::thread::scope(|sc| {
        for _ in 0..jobs.max(1) {
            sc.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(&(p, d)) = work.get(i) else { break };
                let m = moduli(&setup, ts, tds[d], points[p]).map_err(|e| format!("{e:#}"));
                done.lock().unwrap()[i] = Some(m);
            });
        }
    });
    let done = done.into_inner().unwrap();
    let mut csv = String::from("K_PHI,K_P,K_PSI,K_R");
    for d in &tds {
        csv.push_str(&format!(",pitch_td{d},roll_td{d},yaw_td{d}"));
    }
    csv.push_str(",score\n");
    let mut ranked: Vec<(f64, usize)> = Vec::new();
    for (p, g) in points.iter().enumerate() {
        csv.push_str(&format!("{},{},{},{}", g[0], g[1], g[2], g[3]));
        let mut score = 0.0f64;
        for d in 0..tds.len() {
            let m = match &done[p * tds.len() + d] {
                Some(Ok(m)) => *m,
                Some(Err(e)) => bail!("K {g:?} at Td {}: {e}", tds[d]),
                None => bail!("K {g:?} at Td {}: not analysed", tds[d]),
            };
            score = score.max(m[1]).max(m[2]);
            csv.push_str(&format!(",{},{},{}", m[0], m[1], m[2]));
        }
        csv.push_str(&format!(",{score}\n"));
        ranked.push((score, p));
    }
    if let Some(o) = &out {
        std::fs::write(o, csv).with_context(|| format!("cannot write {}", o.display()))?;
        println!("wrote {}", o.display());
    }
    println!(
        "{} analyses in {:.0} s at {jobs} threads (Ts {ts}, Td {tds:?})",
        work.len(),
        started.elapsed().as_secs_f64()
    );
    ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
    println!("K_PHI K_P K_PSI K_R: largest lateral modulus");
    for (s, p) in ranked.iter().take(10) {
        let g = points[*p];
        println!("{} {} {} {}: {s:.4}", g[0], g[1], g[2], g[3]);
    }
    Ok(())
}
