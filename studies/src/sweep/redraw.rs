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
    /// Draw these axes' curves of each CSV (`pitch`, `roll`, `yaw`: the per-axis columns of a
    /// loop over the full state) instead of its overall critical delay.
    pub critical_delay_axes: &'a [String],
}

impl Request<'_> {
    fn asks_for_figures(&self) -> bool {
        !self.heatmaps.is_empty() || !self.lines.is_empty() || self.pitch_curves
    }
}

/// A `--heatmap X,Y[,METRIC[,BOUNDARY]]` flag (default metric `rms_pitch_error_deg`, boundary
/// where the fly stays upright, `stayed_upright`).
pub fn heatmap_flag(h: &str) -> anyhow::Result<HeatmapSpec> {
    let parts: Vec<&str> = h.split(',').map(str::trim).collect();
    let (x, y, metric, boundary) = match parts.as_slice() {
        [x, y] => (*x, *y, "rms_pitch_error_deg", "stayed_upright"),
        [x, y, m] => (*x, *y, *m, "stayed_upright"),
        [x, y, m, b] => (*x, *y, *m, *b),
        _ => bail!("--heatmap {h:?}: expected X,Y or X,Y,METRIC or X,Y,METRIC,BOUNDARY"),
    };
    for (what, name) in [("metric", metric), ("boundary", boundary)] {
        if super::metrics::find(name).is_none() {
            bail!(
                "--heatmap {h:?}: {what} {name:?}: allowed {}",
                super::metrics::names()
            );
        }
    }
    Ok(HeatmapSpec {
        x: x.into(),
        y: y.into(),
        metric: metric.into(),
        boundary: Some(boundary.into()),
        vmin: None,
        vmax: None,
    })
}

/// The figure a `--heatmap` flag asks for: the sweep file's own heatmap of the same axes,
/// metric and boundary when it has one (with its colour limits), else the flag's.
fn as_the_sweep_draws_it(flag: HeatmapSpec, own: &[HeatmapSpec]) -> HeatmapSpec {
    own.iter()
        .find(|o| {
            (&o.x, &o.y, &o.metric, &o.boundary) == (&flag.x, &flag.y, &flag.metric, &flag.boundary)
        })
        .cloned()
        .unwrap_or(flag)
}

/// Draws what `r` asks for (or the sweep's own figures) into `dir/plots`; the stems written.
pub fn redraw(dir: &Path, r: &Request) -> anyhow::Result<Vec<PathBuf>> {
    if !r.critical_delay_axes.is_empty() && r.critical_delay.is_empty() {
        bail!("--critical-delay-axes picks the curves of a --critical-delay CSV: give --critical-delay");
    }
    let overlays = r
        .critical_delay
        .iter()
        .map(|p| {
            if r.critical_delay_axes.is_empty() {
                plots::read_critical_delay(p).map(|o| vec![o])
            } else {
                plots::read_critical_delay_axes(p, r.critical_delay_axes)
            }
        })
        .collect::<anyhow::Result<Vec<Vec<Overlay>>>>()?;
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
        return plots::draw_all_with(
            dir,
            &[dir.to_path_buf()],
            overlays.first().map(Vec::as_slice),
        );
    }
    let rec = SweepRecord::read(dir)?;
    let table = Table::read_results(&dir.join("results.csv"), &rec.axes)?;
    let out = dir.join("plots");
    std::fs::create_dir_all(&out)?;
    let mut written = Vec::new();
    let own = super::default_plot(&rec.plot, &rec.axes).heatmap;
    for h in r.heatmaps {
        let spec = as_the_sweep_draws_it(heatmap_flag(h)?, &own);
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
    fn a_heatmap_flag_naming_a_figure_of_the_sweep_file_takes_its_colour_limits() {
        let own = vec![HeatmapSpec {
            vmin: Some(0.0),
            vmax: Some(20.0),
            ..heatmap_flag("Ts,Td,rms_roll_error_deg,roll_recovered").unwrap()
        }];
        let same = as_the_sweep_draws_it(
            heatmap_flag("Ts,Td,rms_roll_error_deg,roll_recovered").unwrap(),
            &own,
        );
        assert_eq!((same.vmin, same.vmax), (Some(0.0), Some(20.0)));
        // Another boundary is another figure: the flag's own (the metric's scale).
        let other = as_the_sweep_draws_it(heatmap_flag("Ts,Td,rms_roll_error_deg").unwrap(), &own);
        assert_eq!((other.vmin, other.vmax), (None, None));
        assert_eq!(other.boundary.as_deref(), Some("stayed_upright"));
    }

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
        let e = format!("{:#}", heatmap_flag("Ts,Td,recovered,x").unwrap_err());
        assert!(e.contains("boundary \"x\""), "{e}");
        let h = heatmap_flag("Ts,Td,rms_roll_error_deg,roll_recovered").unwrap();
        assert_eq!(h.boundary.as_deref(), Some("roll_recovered"));
        assert!(heatmap_flag("Ts,Td,recovered,x,y").is_err());
    }
}
