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
    let s = summary::summarize(&input.series, info.reference_pitch_deg);
    let mut v = serde_json::to_value(&s)?;
    v["complete"] = json!(complete);
    if let Some(lat) = summary::latency_distribution(&input.exchanges)? {
        v["latency"] = lat;
    }
    v["delay_raised"] = json!(summary::raised_in_exchanges(&input.exchanges));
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
