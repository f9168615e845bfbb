//! `flyloop plot DIR`: a sweep's figures redrawn from its results table, either the ones the
//! sweep asks for or the ones given on the command line.

use super::plots::{self, Overlay};
use super::results::{SweepRecord, Table};
use super::HeatmapSpec;
use anyhow::bail;
use std::path::{Path, PathBuf};

/// The figures asked for on the command line; none: the sweep's own.
#[derive(Debug, Clone, Default)]
pub struct Request<'a> {
    /// `X,Y[,METRIC]` each.
    pub heatmaps: &'a [String],
    /// An axis each.
    pub lines: &'a [String],
    pub pitch_curves: bool,
    /// Draw each heatmap as small multiples over this axis.
    pub facet: Option<&'a str>,
    /// Critical-delay curves (CSV) to draw over the heatmaps: one, or one per facet panel.
    pub critical_delay: &'a [PathBuf],
}

impl Request<'_> {
    fn asks_for_figures(&self) -> bool {
        !self.heatmaps.is_empty() || !self.lines.is_empty() || self.pitch_curves
    }
}

/// A `--heatmap X,Y[,METRIC]` flag (default metric `rms_pitch_error_deg`, boundary where the
/// fly stays upright).
pub fn heatmap_flag(h: &str) -> anyhow::Result<HeatmapSpec> {
    let parts: Vec<&str> = h.split(',').map(str::trim).collect();
    let (x, y, metric) = match parts.as_slice() {
        [x, y] => (*x, *y, "rms_pitch_error_deg"),
        [x, y, m] => (*x, *y, *m),
        _ => bail!("--heatmap {h:?}: expected X,Y or X,Y,METRIC"),
    };
    if super::metrics::find(metric).is_none() {
        bail!(
            "--heatmap {h:?}: metric {metric:?}: allowed {}",
            super::metrics::names()
        );
    }
    Ok(HeatmapSpec {
        x: x.into(),
        y: y.into(),
        metric: metric.into(),
        boundary: Some("stayed_upright".into()),
        vmin: None,
        vmax: None,
    })
}

/// Draws what `r` asks for (or the sweep's own figures) into `dir/plots`; the stems written.
pub fn redraw(dir: &Path, r: &Request) -> anyhow::Result<Vec<PathBuf>> {
    let overlays = r
        .critical_delay
        .iter()
        .map(|p| plots::read_critical_delay(p))
        .collect::<anyhow::Result<Vec<Overlay>>>()?;
    if r.facet.is_some() && r.heatmaps.is_empty() {
        bail!(
            "--facet draws the --heatmap figures as small multiples: give --heatmap X,Y[,METRIC]"
        );
    }
    if !r.asks_for_figures() {
        if overlays.len() > 1 {
            bail!(
                "--critical-delay given {} times: without --facet give it once",
                overlays.len()
            );
        }
        return plots::draw_all_with(dir, &[dir.to_path_buf()], overlays.first());
    }
    let rec = SweepRecord::read(dir)?;
    let table = Table::read_results(&dir.join("results.csv"), &rec.axes)?;
    let out = dir.join("plots");
    std::fs::create_dir_all(&out)?;
    let mut written = Vec::new();
    for h in r.heatmaps {
        let spec = heatmap_flag(h)?;
        written.push(plots::heatmap_facets(
            &rec, &table, &spec, &out, r.facet, &overlays,
        )?);
    }
    for l in r.lines {
        written.push(plots::lines(&rec, &table, l, &out)?);
    }
    if r.pitch_curves {
        written.push(plots::pitch_curves(
            &rec,
            &table,
            &[dir.to_path_buf()],
            &out,
        )?);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_heatmap_flag_takes_two_axes_and_an_optional_known_metric() {
        let h = heatmap_flag("Ts, Td").unwrap();
        assert_eq!((h.x.as_str(), h.y.as_str()), ("Ts", "Td"));
        assert_eq!(h.metric, "rms_pitch_error_deg");
        assert_eq!(h.boundary.as_deref(), Some("stayed_upright"));
        assert_eq!(heatmap_flag("Ts,Td,recovered").unwrap().metric, "recovered");
        let e = format!("{:#}", heatmap_flag("Ts,Td,speed").unwrap_err());
        assert!(
            e.contains("metric \"speed\"") && e.contains("altitude_lost_m"),
            "{e}"
        );
        assert!(heatmap_flag("Ts").is_err());
        assert!(heatmap_flag("Ts,Td,recovered,x").is_err());
    }
}
