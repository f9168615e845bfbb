//! What a run directory gets when its run ends, however it ended: `summary.json` and, at
//! `output.level = "full"`, the figure, from the files the sim wrote. A finished run and a dead
//! run that `flyloop clean` finishes get the same.

use crate::summary;
use anyhow::Context;
use protocol::rundir;
use protocol::scenario::{OutputConfig, OutputLevel};
use serde_json::json;
use sim::process::SimInfo;
use std::path::Path;

/// The output level the run in `run_dir` was flown at (from its `scenario.toml`; `full` when
/// it does not say, as for runs written before levels existed).
pub fn level_of(run_dir: &Path) -> OutputLevel {
    std::fs::read_to_string(run_dir.join(rundir::SCENARIO))
        .ok()
        .and_then(|t| toml::from_str::<toml::Table>(&t).ok())
        .and_then(|t| protocol::scenario::section::<OutputConfig>(&t, "output").ok())
        .map(|o| o.level)
        .unwrap_or_default()
}

/// Writes `summary.json` (and at `full` the plot) from the files of the run; the binary
/// summary input of a `summary` run is removed once the summary is written.
pub fn postprocess(run_dir: &Path, complete: bool) -> anyhow::Result<summary::Summary> {
    let info: SimInfo = serde_json::from_str(
        &std::fs::read_to_string(run_dir.join(rundir::SIM_INFO))
            .with_context(|| format!("no sim.json in {}", run_dir.display()))?,
    )?;
    let input = summary::read_input(run_dir)?;
    let s = summary::summarize(
        &input.series,
        info.reference_pitch_deg,
        info.wingbeat_frequency_hz,
    );
    let mut v = serde_json::to_value(&s)?;
    v["complete"] = json!(complete);
    if let Some(lat) = summary::latency_distribution(&input.exchanges)? {
        v["latency"] = lat;
    }
    let raised = summary::raised_in_exchanges(&input.exchanges);
    // Flat, for the sweep's results table: the delay flown and how many commands acted later
    // than asked.
    if let Some(r) = &raised {
        v["applied_delay_wingbeats_min"] = json!(r.every_applied_delay_wingbeats_min);
        v["applied_delay_wingbeats_max"] = json!(r.every_applied_delay_wingbeats_max);
        v["delay_raised_measurements"] = json!(r.measurements);
    }
    v["delay_raised"] = json!(raised);
    let warnings = start_warnings(run_dir, &info);
    if !warnings.is_empty() {
        v["warnings"] = json!(warnings);
    }
    write_dictionaries(run_dir)?;
    let sp = run_dir.join(rundir::SUMMARY);
    std::fs::write(&sp, serde_json::to_string_pretty(&v)?)
        .with_context(|| format!("cannot write {}", sp.display()))?;
    if input.recorded {
        let bin = run_dir.join(rundir::SUMMARY_INPUT);
        std::fs::remove_file(&bin).with_context(|| format!("cannot remove {}", bin.display()))?;
    }
    if level_of(run_dir) == OutputLevel::Full {
        crate::plot::run_figure(run_dir, &input.series, info.reference_pitch_deg)?;
    }
    Ok(s)
}

/// What the summary (and `flyloop run` on stderr) must say about how the flight started: a
/// hover orbit asked for and not found (the flight then starts from the held-body mean, off
/// this fly's hover), and that the shipped circuits' gains were chosen for the default fly.
/// Empty for a flight that started where it was asked to (so its summary keeps its bytes).
pub fn start_warnings(run_dir: &Path, info: &SimInfo) -> Vec<String> {
    if info.hover_start == "periodic-orbit" || info.hover_start_note.is_empty() {
        return Vec::new();
    }
    let table = std::fs::read_to_string(run_dir.join(rundir::SCENARIO))
        .ok()
        .and_then(|t| toml::from_str::<toml::Table>(&t).ok())
        .unwrap_or_default();
    let field = |section: &str, key: &str| {
        table
            .get(section)
            .and_then(|s| s.get(key))
            .and_then(|v| v.as_str())
            .unwrap_or("")
            .to_string()
    };
    let (preset, circuit) = (field("fly", "preset"), field("circuit", "file"));
    let mut w = format!(
        "fly.preset = {preset:?}: no periodic orbit near hover was found ({}); the flight started from the held-body mean instead, which is not a hover of this fly, so it starts off balance",
        info.hover_start_note
    );
    if circuit::shipped::shipped(&circuit).is_some() && preset != "cornell" {
        w.push_str(&format!(
            "; and the gains of the shipped circuit {circuit:?} were chosen for the default fly (\"cornell\"), not for this one"
        ));
    }
    vec![w]
}

/// The column dictionaries beside the CSV files the run wrote (`timeseries.columns.json`,
/// `exchanges.columns.json`).
fn write_dictionaries(run_dir: &Path) -> anyhow::Result<()> {
    let pairs = [
        (
            rundir::TIMESERIES,
            rundir::TIMESERIES_COLUMNS,
            rundir::timeseries::dictionary(),
        ),
        (
            rundir::EXCHANGES,
            rundir::EXCHANGES_COLUMNS,
            rundir::exchanges::dictionary(&protocol::modes::Mode::ALL),
        ),
    ];
    for (csv, json, dict) in pairs {
        if run_dir.join(csv).is_file() {
            let p = run_dir.join(json);
            std::fs::write(&p, rundir::dictionary_json(&dict))
                .with_context(|| format!("cannot write {}", p.display()))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::modes::Mode;
    use protocol::rundir::{exchanges as ex, timeseries as ts};
    use sim::record::{ExchangeFact, RecordFile, RowValue as V, ROW_VALUES};
    use std::fmt::Write as _;

    const COLUMNS: [(V, &str); ROW_VALUES] = [
        (V::Wingbeat, ts::WINGBEAT),
        (V::PitchDeg, ts::PITCH_DEG),
        (V::RollDeg, ts::ROLL_DEG),
        (V::YawDeg, ts::YAW_DEG),
        (V::XM, ts::X_M),
        (V::YM, ts::Y_M),
        (V::ZM, ts::Z_M),
        (V::VxMS, ts::VX_M_S),
        (V::VyMS, ts::VY_M_S),
        (V::VzMS, ts::VZ_M_S),
        (V::Qw, ts::QW),
        (V::Qx, ts::QX),
        (V::Qy, ts::QY),
        (V::Qz, ts::QZ),
        (V::PitchFromTrimDeg, ts::PITCH_FROM_TRIM_DEG),
    ];

    fn run_dir(name: &str, level: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("flyloop-finish-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let info = SimInfo {
            reference_pitch_deg: 41.5,
            wingbeat_frequency_hz: 218.0,
            dt_s: 1.0 / 21800.0,
            steps_per_wingbeat: 100,
            intervals: 20,
            wingbeats: 10,
            hover_start: "periodic-orbit".into(),
            hover_start_note: String::new(),
        };
        std::fs::write(
            d.join(rundir::SIM_INFO),
            serde_json::to_string_pretty(&info).unwrap(),
        )
        .unwrap();
        std::fs::write(
            d.join(rundir::SCENARIO),
            format!("[output]\nlevel = \"{level}\"\n"),
        )
        .unwrap();
        d
    }

    /// Rows of a flight that recovers, drifts and ends in a state that is not finite, with
    /// values whose text is awkward (-0, tiny, huge).
    fn rows() -> Vec<[f64; ROW_VALUES]> {
        (0..201)
            .map(|i| {
                let w = i as f64 * 0.05;
                let e = 30.0 * (-w / 3.0).exp() * (1.7 * w).cos();
                let h = (e + 41.5).to_radians() / 2.0;
                let mut r = [0.0; ROW_VALUES];
                r[V::Wingbeat as usize] = w;
                r[V::PitchDeg as usize] = e + 41.5;
                r[V::RollDeg as usize] = if i == 3 { -0.0 } else { 0.3 * w.sin() };
                r[V::YawDeg as usize] = 1e-300 * w;
                r[V::XM as usize] = 1e-3 * w / 7.0;
                r[V::YM as usize] = -2e-4 * w;
                r[V::ZM as usize] = -1e-4 * w * w;
                r[V::VxMS as usize] = 0.01 / 3.0;
                r[V::VyMS as usize] = -0.002;
                r[V::VzMS as usize] = 1e20 * f64::EPSILON;
                r[V::Qw as usize] = h.cos();
                r[V::Qy as usize] = h.sin();
                r[V::PitchFromTrimDeg as usize] = if i == 200 { f64::NAN } else { e };
                r
            })
            .collect()
    }

    fn facts() -> Vec<ExchangeFact> {
        (0..20)
            .map(|i| ExchangeFact {
                raised: i % 3 == 0,
                requested_delay_wb: 0.1,
                applied_delay_wb: if i % 3 == 0 {
                    0.5
                } else {
                    0.1 + i as f64 * 1e-17
                },
                latency_wall_s: (i % 2 == 0).then_some(1e-4 * (i as f64 + 1.0) / 3.0),
            })
            .collect()
    }

    fn write_csv(d: &Path, rows: &[[f64; ROW_VALUES]], facts: &[ExchangeFact]) {
        let mut t = ts::header();
        for r in rows {
            t.push('\n');
            let cells: Vec<String> = ts::ALL
                .iter()
                .map(|c| match COLUMNS.iter().find(|(_, n)| n == c) {
                    Some((v, _)) => format!("{:?}", r[*v as usize]),
                    None => "0".into(),
                })
                .collect();
            t.push_str(&cells.join(","));
        }
        t.push('\n');
        std::fs::write(d.join(rundir::TIMESERIES), t).unwrap();
        let cols = ex::columns(&Mode::ALL);
        let mut x = ex::header(&Mode::ALL);
        for f in facts {
            x.push('\n');
            for (k, c) in cols.iter().enumerate() {
                if k > 0 {
                    x.push(',');
                }
                match c.as_str() {
                    ex::RAISED => x.push_str(if f.raised { "1" } else { "0" }),
                    ex::REQUESTED_DELAY_WB => write!(x, "{:?}", f.requested_delay_wb).unwrap(),
                    ex::APPLIED_DELAY_WB => write!(x, "{:?}", f.applied_delay_wb).unwrap(),
                    ex::LATENCY_WALL_S => {
                        if let Some(l) = f.latency_wall_s {
                            write!(x, "{l:?}").unwrap();
                        }
                    }
                    ex::SOURCE => x.push_str("circuit-3"),
                    _ => x.push('0'),
                }
            }
        }
        x.push('\n');
        std::fs::write(d.join(rundir::EXCHANGES), x).unwrap();
    }

    /// A run cut short (as `flyloop clean` finishes it) at `summary` and at `series`, with the
    /// same numbers: the binary input gives the same `summary.json` bytes as the CSV text, wall
    /// latencies and raised delays included; the input is removed, and neither level draws.
    #[test]
    fn the_binary_summary_input_gives_the_summary_of_the_csv_files() {
        let (rows, facts) = (rows(), facts());
        let bin = run_dir("bin", "summary");
        let mut f = RecordFile::create(&bin.join(rundir::SUMMARY_INPUT)).unwrap();
        for r in &rows {
            f.row(r).unwrap();
        }
        for x in &facts {
            f.exchange(x).unwrap();
        }
        f.flush().unwrap();
        drop(f);
        let csv = run_dir("csv", "series");
        write_csv(&csv, &rows, &facts);
        postprocess(&bin, false).unwrap();
        postprocess(&csv, false).unwrap();
        let a = std::fs::read_to_string(bin.join(rundir::SUMMARY)).unwrap();
        let b = std::fs::read_to_string(csv.join(rundir::SUMMARY)).unwrap();
        assert_eq!(a, b);
        let v: serde_json::Value = serde_json::from_str(&a).unwrap();
        assert_eq!(v["latency"]["commands"], 10, "{v}");
        assert_eq!(v["delay_raised"]["measurements"], 7, "{v}");
        assert_eq!(v["complete"], false);
        assert!(!bin.join(rundir::SUMMARY_INPUT).exists());
        for d in [&bin, &csv] {
            assert!(!d.join("plot.png").exists());
        }
        assert_eq!(level_of(&bin), OutputLevel::Summary);
        std::fs::remove_dir_all(&bin).unwrap();
        std::fs::remove_dir_all(&csv).unwrap();
    }
}
