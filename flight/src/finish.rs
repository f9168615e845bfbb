//! What a run directory gets when its run ends, however it ended: `summary.json` and the
//! figure, from the files the sim wrote. A finished run and a dead run that `flyloop clean`
//! finishes get the same.

use crate::summary;
use anyhow::Context;
use serde_json::json;
use sim::process::SimInfo;
use std::path::Path;

/// Writes `summary.json` and the plot from the files of the run.
pub fn postprocess(run_dir: &Path, complete: bool) -> anyhow::Result<summary::Summary> {
    let info: SimInfo = serde_json::from_str(
        &std::fs::read_to_string(run_dir.join("sim.json"))
            .with_context(|| format!("no sim.json in {}", run_dir.display()))?,
    )?;
    let series = summary::read_series(&run_dir.join("timeseries.csv"))?;
    let s = summary::summarize(&series, info.reference_pitch_deg);
    let mut v = serde_json::to_value(&s)?;
    v["complete"] = json!(complete);
    if let Some(lat) = summary::latency_distribution(&run_dir.join("exchanges.csv"))? {
        v["latency"] = lat;
    }
    v["delay_raised"] = json!(summary::raised_in_exchanges(
        &run_dir.join("exchanges.csv")
    )?);
    let sp = run_dir.join("summary.json");
    std::fs::write(&sp, serde_json::to_string_pretty(&v)?)
        .with_context(|| format!("cannot write {}", sp.display()))?;
    crate::plot::run_figure(run_dir, &series, info.reference_pitch_deg)?;
    Ok(s)
}
