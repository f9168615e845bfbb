//! The stroke phase visited by each sample, and what the sensor reads there.
//!
//! ```sh
//! cargo run --release -p flyloop-studies --example stroke_phase -- --orbit ORBIT_RUN --out docs/stroke-phase RUN...
//! ```
//!
//! For each closed-loop run directory (its `exchanges.csv`, `timeseries.csv`, `sim.json`,
//! `scenario.toml`) it draws, against wingbeats: the stroke phase at which each sample was
//! taken (0 = the stroke reversal at the back), the pitch rate the circuit received, beside
//! what the unperturbed hover orbit reads at that same stroke phase, and the body pitch from
//! trim. `ORBIT_RUN` is a run of the unperturbed fly whose `timeseries.csv` has a row at every
//! integration step of at least one wingbeat (`flyloop fly --open-loop --wingbeats 2
//! --set perturbation.pitch_deg=0 --set output.samples_per_wingbeat=100`). Writes
//! `STEM.png` and `STEM.svg`.

use anyhow::{anyhow, bail, Context};
use flight::plot::{figure, Line, Panel};
use protocol::rundir::{self, Csv, Schema};
use protocol::sensors_to_circuit::Afferent;
use std::path::{Path, PathBuf};
use studies::sweep::plots::unwrapped_pitch;

fn steps_per_wingbeat(run: &Path) -> anyhow::Result<f64> {
    let text = std::fs::read_to_string(run.join(rundir::SCENARIO))
        .with_context(|| format!("cannot read {}", run.join(rundir::SCENARIO).display()))?;
    let v: toml::Table = toml::from_str(&text)?;
    let s = &v["schedule"];
    let n = s["exchanges_per_wingbeat"].as_integer().unwrap_or(2) as f64;
    let spi = s["steps_per_interval"].as_integer().unwrap_or(0) as f64;
    if spi > 0.0 {
        Ok(spi * n)
    } else {
        Ok(s["steps_per_wingbeat"].as_integer().unwrap_or(100) as f64)
    }
}

fn reference_pitch_deg(run: &Path) -> anyhow::Result<f64> {
    let text = std::fs::read_to_string(run.join(rundir::SIM_INFO))
        .with_context(|| format!("cannot read {}", run.join(rundir::SIM_INFO).display()))?;
    let v: serde_json::Value = serde_json::from_str(&text)?;
    v["reference_pitch_deg"]
        .as_f64()
        .ok_or_else(|| anyhow!("{}: no reference_pitch_deg", run.display()))
}

fn label(run: &Path) -> anyhow::Result<String> {
    let text = std::fs::read_to_string(run.join(rundir::SCENARIO))?;
    let v: toml::Table = toml::from_str(&text)?;
    let s = &v["schedule"];
    let g = |k: &str| s.get(k).and_then(|x| x.as_float()).unwrap_or(0.0);
    Ok(format!(
        "Ts = {}, Td = {}",
        g("sensing_interval_wingbeats"),
        g("delay_wingbeats")
    ))
}

/// The hover orbit's nose-up pitch rate against the step within the wingbeat (one wingbeat of
/// rows, taken from the orbit run's last whole wingbeat).
fn orbit_rate(orbit: &Path, spw: usize) -> anyhow::Result<Vec<f64>> {
    let p = orbit.join(rundir::TIMESERIES);
    let t = Csv::open(&p, Schema::Timeseries)?;
    let mut by_step = vec![f64::NAN; spw];
    let steps = t.numbers(rundir::timeseries::STEP)?;
    for (step, w) in steps
        .into_iter()
        .zip(t.numbers(rundir::timeseries::OMEGA_Y_RAD_S)?)
    {
        // Body y points to the fly's left: a nose-up rotation is negative about it.
        by_step[step as usize % spw] = -w;
    }
    if by_step.iter().any(|v| !v.is_finite()) {
        bail!(
            "{}: needs a row at every integration step of a wingbeat (output.samples_per_wingbeat = {spw})",
            p.display()
        );
    }
    Ok(by_step)
}

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let (mut orbit, mut out, mut runs) = (None, None, Vec::<PathBuf>::new());
    while let Some(a) = args.next() {
        match a.as_str() {
            "--orbit" => orbit = args.next().map(PathBuf::from),
            "--out" => out = args.next().map(PathBuf::from),
            _ => runs.push(PathBuf::from(a)),
        }
    }
    let (Some(orbit), Some(out)) = (orbit, out) else {
        bail!("usage: stroke_phase --orbit ORBIT_RUN --out STEM RUN...");
    };
    if runs.is_empty() {
        bail!("give at least one closed-loop run directory");
    }
    let spw = steps_per_wingbeat(&runs[0])?;
    let orbit_by_step = orbit_rate(&orbit, spw as usize)?;
    let (mut phase, mut rate, mut pitch) = (Vec::new(), Vec::new(), Vec::new());
    for run in &runs {
        let name = label(run)?;
        let p = run.join(rundir::EXCHANGES);
        let t = Csv::open(&p, Schema::Exchanges)?;
        let steps = t.numbers(rundir::exchanges::SAMPLE_STEP)?;
        let rates = t.numbers(Afferent::PitchRate.name())?;
        let mut ph = Vec::new();
        let mut sensed = Vec::new();
        let mut read = Vec::new();
        for (step, r) in steps.into_iter().zip(rates) {
            let wb = step / spw;
            let within = step as usize % spw as usize;
            ph.push((wb, within as f64 / spw));
            sensed.push((wb, r));
            read.push((wb, orbit_by_step[within]));
        }
        phase.push(Line {
            label: name.clone(),
            points: ph,
        });
        rate.push(Line {
            label: format!("{name}: sensed"),
            points: sensed,
        });
        rate.push(Line {
            label: format!("{name}: hover orbit at that phase"),
            points: read,
        });
        pitch.push(Line {
            label: name,
            points: unwrapped_pitch(&run.join(rundir::TIMESERIES), reference_pitch_deg(run)?)?,
        });
    }
    figure(
        &out,
        "Stroke phase of each sample, the pitch rate sensed, and the pitch",
        "wingbeats",
        &[
            Panel {
                y_label: "stroke phase of the sample (wingbeat)".into(),
                lines: phase,
                faint: Vec::new(),
                levels: Vec::new(),
            },
            Panel {
                y_label: "pitch rate sensed (rad/s)".into(),
                lines: rate,
                faint: Vec::new(),
                levels: Vec::new(),
            },
            Panel {
                y_label: "body pitch from trim (deg)".into(),
                lines: pitch,
                faint: Vec::new(),
                levels: Vec::new(),
            },
        ],
    )?;
    println!("{}.png", out.display());
    Ok(())
}
