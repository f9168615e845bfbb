//! The figures of a sweep, drawn from `results.csv` (and, for pitch curves, each point's
//! `timeseries.csv`), so `flyloop plot DIR` redraws them without flying again:
//!
//! - `plots/heatmap-<metric>-<x>-<y>.{png,svg}`: one metric over two axes (the phase diagram),
//!   with the boundary where a yes/no metric (default `stayed_upright`) changes drawn along the
//!   cell edges;
//! - `plots/lines-<x>.{png,svg}`: the main metrics against one axis;
//! - `plots/pitch-curves.{png,svg}`: pitch against wingbeats, one curve per point.
//!
//! Where a figure has fewer dimensions than the sweep (repeats, other axes), the points that
//! share a cell are averaged (a yes/no metric becomes the fraction of yes).

use super::metrics;
use super::results::{path_unit, SweepRecord, Table};
use super::{axis_index, value_f64, HeatmapSpec};
use anyhow::{anyhow, bail};
use flight::plot::{Line, Panel};
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use protocol::rundir;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A cell value as a number: numbers as they are, true/false as 1/0, empty as none.
fn num(s: &str) -> Option<f64> {
    match s {
        "true" => Some(1.0),
        "false" => Some(0.0),
        "" => None,
        s => s.parse().ok(),
    }
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn metric_label(m: &str) -> String {
    metrics::find(m).map_or_else(|| m.to_string(), |k| k.meaning.to_string())
}

/// Draws every figure the sweep in `out` asks for (or its defaults). `search` lists the folders
/// whose `points/` may hold the point runs (merged shards may live apart).
pub fn draw_all(out: &Path, search: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    draw_all_with(out, search, None)
}

/// [`draw_all`], with curves drawn over every heatmap.
pub fn draw_all_with(
    out: &Path,
    search: &[PathBuf],
    overlay: Option<&[Overlay]>,
) -> anyhow::Result<Vec<PathBuf>> {
    let rec = SweepRecord::read(out)?;
    let table = Table::read_results(&out.join("results.csv"), &rec.axes)?;
    let spec = super::default_plot(&rec.plot, &rec.axes);
    let dir = out.join("plots");
    std::fs::create_dir_all(&dir)?;
    let mut written = Vec::new();
    for h in &spec.heatmap {
        written.push(heatmap(&rec, &table, h, &dir, overlay)?);
    }
    for l in &spec.lines {
        written.push(lines(&rec, &table, l, &dir)?);
    }
    if spec.pitch_curves {
        written.push(pitch_curves(&rec, &table, search, &dir)?);
    }
    Ok(written)
}

fn sorted_unique(v: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut u: Vec<f64> = v.filter(|x| x.is_finite()).collect();
    u.sort_by(f64::total_cmp);
    u.dedup();
    u
}

/// Cell edges around sorted centres: midpoints inside, the first and last centres at the ends,
/// so the cells cover the grid's own extent and no more (the end cells are half cells). A
/// single value has no extent: its cell is one unit wide around it.
fn edges(c: &[f64]) -> Vec<f64> {
    if c.len() == 1 {
        return vec![c[0] - 0.5, c[0] + 0.5];
    }
    let mut e = vec![c[0]];
    for w in c.windows(2) {
        e.push((w[0] + w[1]) / 2.0);
    }
    e.push(c[c.len() - 1]);
    e
}

/// The viridis colour map (anchors of matplotlib's, linearly interpolated), `t` in [0, 1].
pub fn viridis(t: f64) -> RGBColor {
    const A: [(f64, [f64; 3]); 5] = [
        (0.0, [68.0, 1.0, 84.0]),
        (0.25, [59.0, 82.0, 139.0]),
        (0.5, [33.0, 145.0, 140.0]),
        (0.75, [94.0, 201.0, 98.0]),
        (1.0, [253.0, 231.0, 37.0]),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let k = A.iter().position(|(x, _)| *x >= t).unwrap_or(4).max(1);
    let (x0, c0) = A[k - 1];
    let (x1, c1) = A[k];
    let u = (t - x0) / (x1 - x0);
    let c = |i: usize| (c0[i] + (c1[i] - c0[i]) * u).round() as u8;
    RGBColor(c(0), c(1), c(2))
}

/// The grid of one heatmap: centres, the metric per cell (mean), the boundary metric per cell.
pub struct Grid {
    pub xs: Vec<f64>,
    pub ys: Vec<f64>,
    pub value: Vec<Vec<Option<f64>>>,
    pub stable: Vec<Vec<Option<bool>>>,
    /// Cells with a point whose commands acted later than its delay asks
    /// (`delay_raised_measurements` above 0): marked with a cross.
    pub raised: Vec<Vec<bool>>,
}

/// Averages the table into the cells of two axes.
pub fn grid(rec: &SweepRecord, t: &Table, h: &HeatmapSpec) -> anyhow::Result<Grid> {
    grid_where(rec, t, h, None)
}

/// [`grid`] over the rows whose column `only.0` reads `only.1` (one panel of small multiples).
fn grid_where(
    rec: &SweepRecord,
    t: &Table,
    h: &HeatmapSpec,
    only: Option<(usize, &str)>,
) -> anyhow::Result<Grid> {
    let ax = axis_index(&rec.axes, &h.x)?;
    let ay = axis_index(&rec.axes, &h.y)?;
    if ax == ay {
        bail!("heatmap: x and y are the same axis ({})", h.x);
    }
    for a in [ax, ay] {
        if rec.axes[a].values.iter().any(|v| value_f64(v).is_none()) {
            bail!(
                "heatmap: axis {} has values that are not numbers",
                rec.axes[a].name
            );
        }
    }
    let cx = t.col(&rec.axes[ax].path)?;
    let cy = t.col(&rec.axes[ay].path)?;
    let cm = t.col(&h.metric)?;
    let cb = match &h.boundary {
        Some(b) => Some(t.col(b)?),
        None => None,
    };
    // Tables written before the column existed have none: nothing to mark.
    let craised = t.col("delay_raised_measurements").ok();
    let xs = sorted_unique(rec.axes[ax].values.iter().filter_map(value_f64));
    let ys = sorted_unique(rec.axes[ay].values.iter().filter_map(value_f64));
    let mut acc: BTreeMap<(usize, usize), (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    let mut raised = vec![vec![false; ys.len()]; xs.len()];
    for r in &t.rows {
        if only.is_some_and(|(c, v)| r.get(c).map(String::as_str) != Some(v)) {
            continue;
        }
        let (Some(x), Some(y)) = (num(&r[cx]), num(&r[cy])) else {
            continue;
        };
        let (Some(i), Some(j)) = (
            xs.iter().position(|v| *v == x),
            ys.iter().position(|v| *v == y),
        ) else {
            continue;
        };
        if craised.and_then(|c| num(&r[c])).is_some_and(|n| n > 0.0) {
            raised[i][j] = true;
        }
        let e = acc.entry((i, j)).or_default();
        if let Some(m) = num(&r[cm]) {
            e.0.push(m);
        }
        if let Some(b) = cb.and_then(|c| num(&r[c])) {
            e.1.push(b);
        }
    }
    let mut value = vec![vec![None; ys.len()]; xs.len()];
    let mut stable = vec![vec![None; ys.len()]; xs.len()];
    for ((i, j), (m, b)) in acc {
        value[i][j] = mean(&m);
        stable[i][j] = mean(&b).map(|f| f >= 0.5);
    }
    Ok(Grid {
        xs,
        ys,
        value,
        stable,
        raised,
    })
}

/// Segments (in data coordinates) along the cell edges that separate a stable cell from an
/// unstable one.
pub fn boundary_segments(g: &Grid) -> Vec<[(f64, f64); 2]> {
    let ex = edges(&g.xs);
    let ey = edges(&g.ys);
    let mut segs = Vec::new();
    for i in 0..g.xs.len() {
        for j in 0..g.ys.len() {
            let Some(s) = g.stable[i][j] else { continue };
            if i + 1 < g.xs.len() && g.stable[i + 1][j].is_some_and(|t| t != s) {
                segs.push([(ex[i + 1], ey[j]), (ex[i + 1], ey[j + 1])]);
            }
            if j + 1 < g.ys.len() && g.stable[i][j + 1].is_some_and(|t| t != s) {
                segs.push([(ex[i], ey[j + 1]), (ex[i + 1], ey[j + 1])]);
            }
        }
    }
    segs
}

/// The texts of a heatmap.
struct Labels<'a> {
    title: &'a str,
    x: &'a str,
    y: &'a str,
    metric: &'a str,
    boundary: Option<&'a str>,
    /// What a grey cell means (the metric has no value there).
    missing: &'a str,
}

/// Colour of a cell above the colour scale.
pub const OVER: RGBColor = RGBColor(230, 60, 170);
/// Colour of a cell below the colour scale.
pub const UNDER: RGBColor = RGBColor(25, 25, 25);
/// Colour of a cell without a value.
pub const MISSING: RGBColor = RGBColor(190, 190, 190);

/// The colour scale of a heatmap and how many cells fall outside it or have no value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scale {
    pub vmin: f64,
    pub vmax: f64,
    pub over: usize,
    pub under: usize,
    pub missing: usize,
}

impl Scale {
    /// The scale `[vmin, vmax]` (from the spec, else the data's range, else 0 to 1), widened to a
    /// unit around the value when the range is empty, with the cells counted against it.
    pub fn new(g: &Grid, vmin: Option<f64>, vmax: Option<f64>) -> Scale {
        Self::shared(&[g], vmin, vmax)
    }

    /// One scale for several grids (small multiples), the cells of all of them counted.
    pub fn shared(grids: &[&Grid], vmin: Option<f64>, vmax: Option<f64>) -> Scale {
        let vals: Vec<f64> = grids
            .iter()
            .flat_map(|g| g.value.iter().flatten().flatten().copied())
            .filter(|v| v.is_finite())
            .collect();
        let dmin = vals.iter().copied().fold(f64::INFINITY, f64::min);
        let dmax = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mut lo = vmin.unwrap_or(if dmin.is_finite() { dmin } else { 0.0 });
        let mut hi = vmax.unwrap_or(if dmax.is_finite() { dmax } else { lo + 1.0 });
        if hi <= lo || hi.is_nan() || lo.is_nan() {
            // One value everywhere (or limits given the wrong way round): a unit around it,
            // so the bar has a height and the cells its middle colour.
            let mid = if vmin.is_some() { lo } else { (lo + hi) / 2.0 };
            lo = mid - 0.5;
            hi = mid + 0.5;
        }
        let total: usize = grids.iter().map(|g| g.xs.len() * g.ys.len()).sum();
        Scale {
            vmin: lo,
            vmax: hi,
            over: vals.iter().filter(|v| **v > hi).count(),
            under: vals.iter().filter(|v| **v < lo).count(),
            missing: total - vals.len(),
        }
    }

    /// The colour of a value.
    pub fn color(&self, v: Option<f64>) -> RGBColor {
        match v {
            Some(v) if v.is_finite() && v > self.vmax => OVER,
            Some(v) if v.is_finite() && v < self.vmin => UNDER,
            Some(v) if v.is_finite() => viridis((v - self.vmin) / (self.vmax - self.vmin)),
            _ => MISSING,
        }
    }
}

/// A curve drawn over a heatmap: `(x, y)` points, `None` breaking the line, in its colour
/// (solid, or dashed for the lower edge of a window of stable delays).
#[derive(Debug, Clone, PartialEq)]
pub struct Overlay {
    pub label: String,
    pub points: Vec<Option<(f64, f64)>>,
    pub colour: RGBColor,
    pub dashed: bool,
}

/// The overall critical delay's colour (cyan), and each rotation's: pitch cyan, roll orange,
/// yaw white.
pub const CURVE: RGBColor = RGBColor(0, 220, 255);
const AXIS_CURVES: [(&str, RGBColor); 3] = [
    ("pitch", CURVE),
    ("roll", RGBColor(255, 140, 0)),
    ("yaw", RGBColor(255, 255, 255)),
];

/// Reads a critical-delay curve from a CSV with a header: the x column is the first whose name
/// is, in any case, `ts_wingbeats`, `ts` or `sensing_interval_wingbeats` (`flyloop analyze
/// closed-loop --sweep-ts` writes `Ts_wingbeats`); the y column the first
/// whose name starts with `critical_delay`. A row whose y is empty or not a number (no stable
/// delay at that Ts) breaks the curve.
pub fn read_critical_delay(path: &Path) -> anyhow::Result<Overlay> {
    let t = Table::read(path)?;
    let (cx, points) = ts_column(&t, path)?;
    let cy = column(
        &t,
        path,
        &|h| h.starts_with("critical_delay"),
        "critical delay (critical_delay_wingbeats)",
    )?;
    Ok(Overlay {
        label: "linear: critical delay (closed-loop Floquet)".into(),
        points: points(cx, cy),
        colour: CURVE,
        dashed: false,
    })
}

/// The per-axis curves of a critical-delay CSV of a loop over the full state (`flyloop analyze
/// closed-loop --sweep-ts` on a three-axis circuit), one or two per axis named (`pitch`,
/// `roll`, `yaw`), each in the axis' colour: the axis' critical delay
/// (`critical_delay_AXIS_wingbeats`) where it is stable at Td = 0, else the upper edge of its
/// window of stable delays (`window_critical_delay_AXIS_wingbeats`), as one solid curve; and,
/// where a window applies, its lower edge (`stable_from_AXIS_wingbeats`, the first delay of
/// the search's scan at which the axis is stable) as a dashed curve.
pub fn read_critical_delay_axes(path: &Path, axes: &[String]) -> anyhow::Result<Vec<Overlay>> {
    let t = Table::read(path)?;
    let (cx, _) = ts_column(&t, path)?;
    let mut out = Vec::new();
    for a in axes {
        let a = a.trim();
        let Some((_, colour)) = AXIS_CURVES.iter().find(|(n, _)| *n == a) else {
            bail!("--critical-delay-axes {a:?}: allowed pitch, roll, yaw");
        };
        let exact = |name: String| {
            let n = name.clone();
            column(&t, path, &move |h| h == n, &name)
        };
        let crit = exact(format!("critical_delay_{a}_wingbeats"))?;
        let from = exact(format!("stable_from_{a}_wingbeats"))?;
        let upper = exact(format!("window_critical_delay_{a}_wingbeats"))?;
        let cell = |r: &Vec<String>, c: usize| {
            r.get(c)
                .and_then(|v| v.trim().parse::<f64>().ok())
                .filter(|v| v.is_finite())
        };
        let mut top = Vec::new();
        let mut bottom = Vec::new();
        for r in t
            .rows
            .iter()
            .filter(|r| !r.iter().all(|c| c.trim().is_empty()))
        {
            let x = cell(r, cx);
            let Some(x) = x else {
                bail!(
                    "{}: a Ts that is not a number: {:?}",
                    path.display(),
                    r.get(cx)
                );
            };
            let window =
                cell(r, crit).is_none() && cell(r, from).is_some() && cell(r, upper).is_some();
            top.push(
                cell(r, crit)
                    .or(if window { cell(r, upper) } else { None })
                    .map(|y| (x, y)),
            );
            bottom.push(if window {
                cell(r, from).map(|y| (x, y))
            } else {
                None
            });
        }
        out.push(Overlay {
            label: format!("linear {a}: critical delay (upper edge of a stable window)"),
            points: top,
            colour: *colour,
            dashed: false,
        });
        if bottom.iter().any(Option::is_some) {
            out.push(Overlay {
                label: format!("linear {a}: lower edge of its stable window"),
                points: bottom,
                colour: *colour,
                dashed: true,
            });
        }
    }
    Ok(out)
}

/// The first column whose (trimmed) name passes `ok`, or an error naming the file and `what`.
fn column(t: &Table, path: &Path, ok: &dyn Fn(&str) -> bool, what: &str) -> anyhow::Result<usize> {
    t.header.iter().position(|h| ok(h.trim())).ok_or_else(|| {
        anyhow!(
            "{}: no {what} column (header: {})",
            path.display(),
            t.header.join(",")
        )
    })
}

/// The Ts column of a critical-delay CSV, and the reader of a curve from it: one point per row
/// (blank rows skipped), broken where the y column is empty or not a number.
#[allow(clippy::type_complexity)]
fn ts_column<'t>(
    t: &'t Table,
    path: &'t Path,
) -> anyhow::Result<(usize, impl Fn(usize, usize) -> Vec<Option<(f64, f64)>> + 't)> {
    let cx = column(
        t,
        path,
        &|h| {
            ["ts_wingbeats", "ts", "sensing_interval_wingbeats"]
                .contains(&h.to_ascii_lowercase().as_str())
        },
        "Ts (Ts_wingbeats)",
    )?;
    for (k, r) in t.rows.iter().enumerate() {
        if r.iter().all(|c| c.trim().is_empty()) {
            continue;
        }
        let x = r.get(cx).and_then(|c| c.trim().parse::<f64>().ok());
        if !x.is_some_and(|x| x.is_finite()) {
            bail!(
                "{} line {}: Ts {:?} is not a number",
                path.display(),
                k + 2,
                r.get(cx)
            );
        }
    }
    let points = move |cx: usize, cy: usize| {
        t.rows
            .iter()
            .filter(|r| !r.iter().all(|c| c.trim().is_empty()))
            .map(|r| {
                let x = r[cx].trim().parse::<f64>().unwrap_or(f64::NAN);
                r.get(cy)
                    .and_then(|c| c.trim().parse::<f64>().ok())
                    .filter(|y| y.is_finite())
                    .map(|y| (x, y))
            })
            .collect()
    };
    Ok((cx, points))
}

/// The runs of consecutive points of an overlay, clipped to `[x0, x1]`.
fn overlay_runs(o: &Overlay, (x0, x1): (f64, f64)) -> Vec<Vec<(f64, f64)>> {
    let mut runs = vec![Vec::new()];
    for p in &o.points {
        match p {
            Some((x, y)) if *x >= x0 && *x <= x1 => runs.last_mut().unwrap().push((*x, *y)),
            _ => runs.push(Vec::new()),
        }
    }
    runs.retain(|r| !r.is_empty());
    runs
}

/// The cells of one panel, the nonlinear boundary along their edges and the overlaid curve; the
/// legend on the `first` panel only.
fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    l: &Labels,
    p: &HeatPanel,
    sc: &Scale,
    first: bool,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("plot: {e:?}");
    let g = p.grid;
    let ex = edges(&g.xs);
    let ey = edges(&g.ys);
    let (x0, x1) = (ex[0], ex[ex.len() - 1]);
    let (y0, y1) = (ey[0], ey[ey.len() - 1]);
    let mut chart = ChartBuilder::on(area)
        .margin(10)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(l.x)
        .y_desc(l.y)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(e)?;
    let mut cells = Vec::new();
    for i in 0..g.xs.len() {
        for j in 0..g.ys.len() {
            cells.push(Rectangle::new(
                [(ex[i], ey[j]), (ex[i + 1], ey[j + 1])],
                sc.color(g.value[i][j]).filled(),
            ));
        }
    }
    chart.draw_series(cells).map_err(e)?;
    let mut legend = false;
    // A cell flown at another delay than its label says so: a cross over it.
    let mut crosses = Vec::new();
    for i in 0..g.xs.len() {
        for j in 0..g.ys.len() {
            if g.raised[i][j] {
                let (a, b) = ((ex[i], ey[j]), (ex[i + 1], ey[j + 1]));
                crosses.push(vec![a, b]);
                crosses.push(vec![(a.0, b.1), (b.0, a.1)]);
            }
        }
    }
    if !crosses.is_empty() {
        let series = chart
            .draw_series(
                crosses
                    .into_iter()
                    .map(|c| PathElement::new(c, BLACK.stroke_width(2))),
            )
            .map_err(e)?;
        legend = first;
        series
            .label("crossed: commands acted later than the cell's delay")
            .legend(|(x, y)| PathElement::new(vec![(x, y - 5), (x + 20, y + 5)], BLACK));
    }
    let segs = boundary_segments(g);
    if !segs.is_empty() {
        let white = WHITE.stroke_width(5);
        let red = RGBColor(220, 20, 60).stroke_width(3);
        chart
            .draw_series(segs.iter().map(|s| PathElement::new(s.to_vec(), white)))
            .map_err(e)?;
        let series = chart
            .draw_series(segs.iter().map(|s| PathElement::new(s.to_vec(), red)))
            .map_err(e)?;
        if let Some(b) = l.boundary {
            legend = first;
            series
                .label(format!("nonlinear flights: where {b} changes"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], red));
        }
    }
    for o in p.overlay {
        let runs = overlay_runs(o, (x0, x1));
        let clip = |r: &Vec<(f64, f64)>| -> Vec<(f64, f64)> {
            r.iter().map(|&(x, y)| (x, y.clamp(y0, y1))).collect()
        };
        let black = BLACK.stroke_width(5);
        let colour = o.colour.stroke_width(3);
        let series = if o.dashed {
            // Dashes of 8 pixels, gaps of 5, outlined like the solid curves.
            chart
                .draw_series(
                    runs.iter()
                        .map(|r| DashedPathElement::new(clip(r), 8, 5, black)),
                )
                .map_err(e)?;
            chart
                .draw_series(
                    runs.iter()
                        .map(|r| DashedPathElement::new(clip(r), 8, 5, colour)),
                )
                .map_err(e)?
        } else {
            chart
                .draw_series(runs.iter().map(|r| PathElement::new(clip(r), black)))
                .map_err(e)?;
            chart
                .draw_series(runs.iter().map(|r| PathElement::new(clip(r), colour)))
                .map_err(e)?
        };
        legend = first;
        series
            .label(o.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
    }
    if legend {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(e)?;
    }
    Ok(())
}

/// One panel of a heatmap figure.
struct HeatPanel<'a> {
    caption: Option<String>,
    grid: &'a Grid,
    /// The curves drawn over it (none, or a critical delay, or one or two per axis).
    overlay: &'a [Overlay],
}

fn draw_heatmap<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    l: &Labels,
    panels: &[HeatPanel],
    sc: &Scale,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("plot: {e:?}");
    root.fill(&WHITE).map_err(e)?;
    let root = root.titled(l.title, ("sans-serif", 20)).map_err(e)?;
    let (main, bar) = root.split_horizontally(root.dim_in_pixel().0.saturating_sub(150));
    let areas = main.split_evenly((1, panels.len().max(1)));
    for (k, (p, area)) in panels.iter().zip(areas).enumerate() {
        let area = match &p.caption {
            Some(c) => area.titled(c, ("sans-serif", 15)).map_err(e)?,
            None => area,
        };
        draw_panel(&area, l, p, sc, k == 0)?;
    }
    // Colour bar: the scale, a box above it for cells over the scale (with their count), one
    // below for cells without a value (grey), and one for cells under the scale if any.
    let (bw, bh) = bar.dim_in_pixel();
    let (top, bottom) = (80i32, bh as i32 - 120);
    let (bar_area, _) = bar.split_vertically(bottom.max(top + 10) as u32);
    let (_, bar_area) = bar_area.split_vertically(top as u32);
    let mut cb = ChartBuilder::on(&bar_area)
        .margin_right(75)
        .y_label_area_size(0)
        .right_y_label_area_size(45)
        .build_cartesian_2d(0.0..1.0, sc.vmin..sc.vmax)
        .map_err(e)?;
    cb.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_desc(l.metric)
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(e)?;
    let n = 100;
    let span = sc.vmax - sc.vmin;
    cb.draw_series((0..n).map(|k| {
        let a = sc.vmin + span * k as f64 / n as f64;
        let b = sc.vmin + span * (k + 1) as f64 / n as f64;
        Rectangle::new(
            [(0.0, a), (1.0, b)],
            viridis((k as f64 + 0.5) / n as f64).filled(),
        )
    }))
    .map_err(e)?;
    let bar_x1 = (bw as i32 - 75 - 45).max(20);
    let font = ("sans-serif", 12).into_font();
    let swatch = |y: i32, c: RGBColor, line1: String, line2: String| -> anyhow::Result<()> {
        bar.draw(&Rectangle::new([(0, y), (bar_x1, y + 16)], c.filled()))
            .map_err(e)?;
        bar.draw(&Rectangle::new([(0, y), (bar_x1, y + 16)], BLACK))
            .map_err(e)?;
        bar.draw(&Text::new(line1, (0, y + 19), font.clone()))
            .map_err(e)?;
        bar.draw(&Text::new(line2, (0, y + 33), font.clone()))
            .map_err(e)?;
        Ok(())
    };
    let cells = |n: usize| format!("{n} cell{}", if n == 1 { "" } else { "s" });
    swatch(
        top - 56,
        OVER,
        format!("over {}", short(sc.vmax)),
        cells(sc.over),
    )?;
    let mut y = bottom + 8;
    if sc.under > 0 {
        swatch(
            y,
            UNDER,
            format!("under {}", short(sc.vmin)),
            cells(sc.under),
        )?;
        y += 48;
    }
    swatch(y, MISSING, l.missing.to_string(), cells(sc.missing))?;
    root.present().map_err(e)?;
    Ok(())
}

/// A number for a label: at most 3 decimals, no trailing zeros.
fn short(v: f64) -> String {
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_string()
}

fn file_part(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Draws one heatmap, with an optional curve (the linear critical delay) over it; returns the
/// stem written (`.png` and `.svg`).
pub fn heatmap(
    rec: &SweepRecord,
    t: &Table,
    h: &HeatmapSpec,
    dir: &Path,
    overlay: Option<&[Overlay]>,
) -> anyhow::Result<PathBuf> {
    let groups: Vec<Vec<Overlay>> = overlay.map(|o| vec![o.to_vec()]).unwrap_or_default();
    heatmap_facets(rec, t, h, dir, None, &groups)
}

/// Draws a heatmap, or with `facet` (an axis) one panel per value of that axis side by side on
/// one colour scale (small multiples); each panel is captioned with the values of every other
/// axis that are constant in it (so a zipped pair of gains reads as a pair). `overlays` are
/// groups of curves (one critical-delay CSV's), drawn one group per panel in order (a single
/// group over every panel).
pub fn heatmap_facets(
    rec: &SweepRecord,
    t: &Table,
    h: &HeatmapSpec,
    dir: &Path,
    facet: Option<&str>,
    overlays: &[Vec<Overlay>],
) -> anyhow::Result<PathBuf> {
    flight::plot::register_font();
    let ax = &rec.axes[axis_index(&rec.axes, &h.x)?];
    let ay = &rec.axes[axis_index(&rec.axes, &h.y)?];
    let mut grids = Vec::new();
    let mut captions = Vec::new();
    match facet {
        None => {
            grids.push(grid(rec, t, h)?);
            captions.push(None);
        }
        Some(f) => {
            let af = axis_index(&rec.axes, f)?;
            if rec.axes[af].name == ax.name || rec.axes[af].name == ay.name {
                bail!("heatmap: the facet axis {f} is also a heatmap axis");
            }
            let cf = t.col(&rec.axes[af].path)?;
            let mut seen: Vec<String> = Vec::new();
            for r in &t.rows {
                if let Some(v) = r.get(cf) {
                    if !seen.contains(v) {
                        seen.push(v.clone());
                    }
                }
            }
            for v in &seen {
                grids.push(grid_where(rec, t, h, Some((cf, v)))?);
                captions.push(Some(facet_caption(rec, t, (cf, v), &[&ax.path, &ay.path])));
            }
        }
    }
    if overlays.len() > 1 && overlays.len() != grids.len() {
        bail!(
            "heatmap: {} overlay curves for {} panels: give one, or one per panel",
            overlays.len(),
            grids.len()
        );
    }
    let (lo, hi) = match metrics::find(&h.metric).map(|m| m.scale) {
        Some(metrics::ColourScale::Fixed { min, max }) => (Some(min), Some(max)),
        _ => (None, None),
    };
    let sc = Scale::shared(
        &grids.iter().collect::<Vec<_>>(),
        h.vmin.or(lo),
        h.vmax.or(hi),
    );
    let mut name = format!(
        "heatmap-{}-{}-{}",
        file_part(&h.metric),
        file_part(&ax.name),
        file_part(&ay.name)
    );
    if let Some(f) = facet {
        name.push_str(&format!("-by-{}", file_part(f)));
    }
    // An overlay is a figure of its own (`flyloop plot --critical-delay`): under the sweep
    // figure's name, a resumed sweep redrawing its figures would replace it without a word.
    if !overlays.is_empty() {
        name.push_str("-with-critical-delay");
    }
    let stem = dir.join(name);
    let title = format!(
        "{}: {} over {} and {}",
        rec.name,
        metric_label(&h.metric),
        ax.name,
        ay.name
    );
    let xl = format!("{} ({})", ax.name, ax.path);
    let yl = format!("{} ({})", ay.name, ay.path);
    let ml = metric_label(&h.metric);
    let missing = metrics::find(&h.metric).map_or("no value (failed)", |m| m.empty_cell);
    let labels = Labels {
        title: &title,
        x: &xl,
        y: &yl,
        metric: &ml,
        boundary: h.boundary.as_deref(),
        missing,
    };
    let panels: Vec<HeatPanel> = grids
        .iter()
        .zip(captions)
        .enumerate()
        .map(|(k, (g, caption))| HeatPanel {
            caption,
            grid: g,
            overlay: if overlays.len() > 1 {
                overlays.get(k).map_or(&[], Vec::as_slice)
            } else {
                overlays.first().map_or(&[], Vec::as_slice)
            },
        })
        .collect();
    let size = if panels.len() > 1 {
        (150 + 520 * panels.len() as u32, 600u32)
    } else {
        (920, 720)
    };
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    draw_heatmap(
        BitMapBackend::new(&png, size).into_drawing_area(),
        &labels,
        &panels,
        &sc,
    )?;
    draw_heatmap(
        SVGBackend::new(&svg, size).into_drawing_area(),
        &labels,
        &panels,
        &sc,
    )?;
    Ok(stem)
}

/// `name = value` of every axis (but the heatmap's own) that is constant over the rows whose
/// column `only.0` reads `only.1`.
fn facet_caption(rec: &SweepRecord, t: &Table, only: (usize, &str), skip: &[&str]) -> String {
    let rows: Vec<&Vec<String>> = t
        .rows
        .iter()
        .filter(|r| r.get(only.0).map(String::as_str) == Some(only.1))
        .collect();
    let mut parts = Vec::new();
    for a in &rec.axes {
        if skip.contains(&a.path.as_str()) {
            continue;
        }
        let Ok(c) = t.col(&a.path) else { continue };
        let first = rows.first().and_then(|r| r.get(c));
        if let Some(v) = first {
            if rows.iter().all(|r| r.get(c) == Some(v)) {
                parts.push(format!("{} = {v}", a.name));
            }
        }
    }
    parts.join(", ")
}

/// One curve of [`lines`] as it is gathered: x (by its bits) -> (x, the values there), and
/// the flights left out because they tumbled.
type Curve = (BTreeMap<u64, (f64, Vec<f64>)>, usize);

/// The main metrics against one axis: one curve per combination of the other axes when there
/// are at most 8 of them, else their mean. A mean says what it is over (the legend names the
/// axes averaged over), and a flight that tumbled (`stayed_upright` false: its pitch error
/// runs to tens of degrees and would swamp the mean) is left out of every curve, the legend
/// saying how many were.
pub fn lines(rec: &SweepRecord, t: &Table, axis: &str, dir: &Path) -> anyhow::Result<PathBuf> {
    let (panels, title) = line_panels(rec, t, axis)?;
    let a = &rec.axes[axis_index(&rec.axes, axis)?];
    let stem = dir.join(format!("lines-{}", file_part(&a.name)));
    flight::plot::figure(&stem, &title, &format!("{} ({})", a.name, a.path), &panels)?;
    Ok(stem)
}

/// The panels of [`lines`] and its title.
fn line_panels(rec: &SweepRecord, t: &Table, axis: &str) -> anyhow::Result<(Vec<Panel>, String)> {
    let ai = axis_index(&rec.axes, axis)?;
    let a = &rec.axes[ai];
    if a.values.iter().any(|v| value_f64(v).is_none()) {
        bail!("lines: axis {} has values that are not numbers", a.name);
    }
    let cx = t.col(&a.path)?;
    let others: Vec<usize> = (0..rec.axes.len())
        .filter(|&k| k != ai && rec.axes[k].values.len() > 1)
        .collect();
    let other_cols: Vec<usize> = others
        .iter()
        .map(|&k| t.col(&rec.axes[k].path))
        .collect::<anyhow::Result<_>>()?;
    let combos: usize = others.iter().map(|&k| rec.axes[k].values.len()).product();
    let split = !others.is_empty() && combos <= 8;
    let upright = t.col("stayed_upright").ok();
    let averaged = others
        .iter()
        .map(|&k| rec.axes[k].name.clone())
        .collect::<Vec<_>>()
        .join(", ");
    let mut any_tumbled = false;
    let mut panels = Vec::new();
    for m in metrics::LINE_FIGURES {
        let cm = t.col(m)?;
        let mut acc: BTreeMap<String, Curve> = BTreeMap::new();
        for r in &t.rows {
            let Some(x) = num(&r[cx]) else {
                continue;
            };
            let key = if split {
                others
                    .iter()
                    .zip(&other_cols)
                    .map(|(&k, &c)| {
                        let u = path_unit(&rec.axes[k].path);
                        if u.is_empty() {
                            format!("{} = {}", rec.axes[k].name, r[c])
                        } else {
                            format!("{} = {} {u}", rec.axes[k].name, r[c])
                        }
                    })
                    .collect::<Vec<_>>()
                    .join(", ")
            } else if others.is_empty() {
                String::new()
            } else {
                format!("mean over {averaged}")
            };
            let curve = acc.entry(key).or_default();
            if upright.is_some_and(|c| r[c] == "false") {
                curve.1 += 1;
                any_tumbled = true;
                continue;
            }
            let Some(v) = num(&r[cm]) else {
                continue;
            };
            curve
                .0
                .entry(x.to_bits())
                .or_insert((x, Vec::new()))
                .1
                .push(v);
        }
        let lines = acc
            .into_iter()
            .map(|(key, (pts, tumbled))| {
                let mut points: Vec<(f64, f64)> = pts
                    .into_values()
                    .filter_map(|(x, v)| mean(&v).map(|m| (x, m)))
                    .collect();
                points.sort_by(|p, q| p.0.total_cmp(&q.0));
                let label = match (key.is_empty(), tumbled) {
                    (_, 0) => key,
                    (true, k) => format!("{k} flight(s) that tumbled left out"),
                    (false, k) => format!("{key} ({k} that tumbled left out)"),
                };
                Line { label, points }
            })
            .collect();
        panels.push(Panel {
            y_label: metric_label(m),
            lines,
            ..Panel::default()
        });
    }
    let title = if any_tumbled {
        format!(
            "{}: metrics against {} (flights that stayed upright)",
            rec.name, a.name
        )
    } else {
        format!("{}: metrics against {}", rec.name, a.name)
    };
    Ok((panels, title))
}

/// Body pitch from trim, unwrapped through full turns, against wingbeats: the run's
/// `pitch_from_trim_deg` column (computed the same way from the quaternions for runs written
/// before it existed), the pitch the summary measures.
pub fn unwrapped_pitch(ts: &Path, reference_deg: f64) -> anyhow::Result<Vec<(f64, f64)>> {
    let s = flight::summary::read_series(ts)?;
    let p = flight::summary::pitch_from_trim_deg(&s, reference_deg);
    Ok(s.wingbeat.iter().copied().zip(p).collect())
}

/// `name = value unit` for a legend.
fn value_with_unit(a: &super::Axis, v: &toml::Value) -> String {
    let u = path_unit(&a.path);
    let v = super::value_text(v);
    if u.is_empty() {
        format!("{} = {v}", a.name)
    } else {
        format!("{} = {v} {u}", a.name)
    }
}

const CLIP_DEG: f64 = 200.0;

/// Pitch against wingbeats, one curve per point that finished.
pub fn pitch_curves(
    rec: &SweepRecord,
    t: &Table,
    search: &[PathBuf],
    dir: &Path,
) -> anyhow::Result<PathBuf> {
    let cs = t.col("status")?;
    let cp = t.col("point")?;
    let varying: Vec<usize> = (0..rec.axes.len())
        .filter(|&k| rec.axes[k].values.len() > 1)
        .collect();
    let mut lines = Vec::new();
    for r in &t.rows {
        if r[cs] != "ok" {
            continue;
        }
        let Some(p) = r[cp].parse::<usize>().ok().and_then(|i| rec.points.get(i)) else {
            continue;
        };
        let Some(run) = search
            .iter()
            .map(|d| d.join("points").join(&p.label))
            .find(|d| d.join(rundir::TIMESERIES).is_file())
        else {
            eprintln!(
                "plot: no timeseries.csv for point {} in {}: left out of the pitch curves",
                p.label,
                search
                    .iter()
                    .map(|d| d.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            continue;
        };
        let summary = rundir::read_json(&run.join(rundir::SUMMARY))?;
        let reference = summary["reference_pitch_deg"].as_f64().unwrap_or(0.0);
        let points = unwrapped_pitch(&run.join(rundir::TIMESERIES), reference)?;
        let label = varying
            .iter()
            .map(|&k| value_with_unit(&rec.axes[k], &p.values[k]))
            .collect::<Vec<_>>()
            .join(", ");
        lines.push(Line { label, points });
    }
    // A fly that tumbles turns through thousands of degrees: the first panel clips at
    // +-200 degrees so that the recoveries stay readable, the second shows everything.
    let clipped: Vec<Line> = lines
        .iter()
        .map(|l| Line {
            label: l.label.clone(),
            points: l
                .points
                .iter()
                // Beyond the clip the curve leaves the panel (a flat line at the edge would
                // read as data).
                .map(|&(w, p)| (w, if p.abs() <= CLIP_DEG { p } else { f64::NAN }))
                .collect(),
        })
        .collect();
    let tumbled = lines
        .iter()
        .any(|l| l.points.iter().any(|p| p.1.abs() > CLIP_DEG));
    let mut panels = vec![Panel {
        y_label: if tumbled {
            "pitch from trim (deg), within +-200".into()
        } else {
            "pitch from trim (deg)".into()
        },
        lines: clipped,
        ..Panel::default()
    }];
    if tumbled {
        panels.push(Panel {
            y_label: "pitch from trim (deg), whole turns".into(),
            lines,
            ..Panel::default()
        });
    }
    let stem = dir.join("pitch-curves");
    flight::plot::figure(
        &stem,
        &format!("{}: body pitch after the perturbation", rec.name),
        "wingbeats",
        &panels,
    )?;
    Ok(stem)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edges_surround_each_centre() {
        // The cells stay inside the grid's own extent: a delay axis from 0 draws nothing
        // below 0.
        assert_eq!(edges(&[0.0, 1.0, 3.0]), vec![0.0, 0.5, 2.0, 3.0]);
        assert_eq!(edges(&[2.0]), vec![1.5, 2.5]);
    }

    #[test]
    fn the_boundary_runs_between_stable_and_unstable_cells() {
        let g = Grid {
            xs: vec![0.0, 1.0],
            ys: vec![0.0, 1.0],
            value: vec![vec![Some(1.0); 2]; 2],
            stable: vec![vec![Some(true), Some(false)], vec![Some(true), Some(true)]],
            raised: vec![vec![false; 2]; 2],
        };
        let s = boundary_segments(&g);
        // Cell (0,1) is unstable: it borders (0,0) below and (1,1) to the right.
        assert_eq!(s.len(), 2);
        assert!(s.contains(&[(0.0, 0.5), (0.5, 0.5)]));
        assert!(s.contains(&[(0.5, 0.5), (0.5, 1.0)]));
    }

    fn grid_of(values: &[Option<f64>]) -> Grid {
        Grid {
            xs: (0..values.len()).map(|i| i as f64).collect(),
            ys: vec![0.0],
            value: values.iter().map(|v| vec![*v]).collect(),
            stable: vec![vec![None]; values.len()],
            raised: vec![vec![false]; values.len()],
        }
    }

    #[test]
    fn the_scale_counts_cells_over_it_and_cells_without_a_value() {
        let g = grid_of(&[Some(1.0), Some(50.0), Some(80.0), None, Some(-2.0)]);
        let sc = Scale::new(&g, Some(0.0), Some(45.0));
        assert_eq!((sc.over, sc.under, sc.missing), (2, 1, 1));
        assert_eq!(sc.color(Some(50.0)), OVER);
        assert_eq!(sc.color(Some(-2.0)), UNDER);
        assert_eq!(sc.color(None), MISSING);
        assert_eq!(sc.color(Some(45.0)), viridis(1.0));
    }

    #[test]
    fn a_scale_of_one_value_is_not_degenerate() {
        let g = grid_of(&[Some(3.0), Some(3.0), None]);
        let sc = Scale::new(&g, None, None);
        assert_eq!((sc.vmin, sc.vmax), (2.5, 3.5));
        assert_eq!(sc.color(Some(3.0)), viridis(0.5));
        assert_eq!((sc.over, sc.under, sc.missing), (0, 0, 1));
        let none = Scale::new(&grid_of(&[None]), None, None);
        assert!(none.vmax > none.vmin);
    }

    #[test]
    fn a_critical_delay_csv_reads_as_a_curve_broken_where_no_delay_is_stable() {
        let dir = std::env::temp_dir().join(format!("flyloop-overlay-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("critical.csv");
        std::fs::write(
            &p,
            "Ts_wingbeats,period_wingbeats,critical_delay_wingbeats\n0.5,1,1.25\n1,1,1.0\n2,2,\n3,3,0.5\n",
        )
        .unwrap();
        let o = read_critical_delay(&p).unwrap();
        assert_eq!(
            o.points,
            vec![Some((0.5, 1.25)), Some((1.0, 1.0)), None, Some((3.0, 0.5))]
        );
        assert_eq!(
            overlay_runs(&o, (0.0, 4.0)),
            vec![vec![(0.5, 1.25), (1.0, 1.0)], vec![(3.0, 0.5)]]
        );
        std::fs::write(&p, "a,b\n1,2\n").unwrap();
        let err = read_critical_delay(&p).unwrap_err().to_string();
        assert!(err.contains("critical.csv") && err.contains("Ts"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_three_axis_csv_reads_as_one_curve_per_axis_and_a_dashed_lower_edge_for_a_window() {
        let dir = std::env::temp_dir().join(format!("flyloop-axes-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("critical-3axis.csv");
        std::fs::write(
            &p,
            "Ts_wingbeats,critical_delay_wingbeats,critical_delay_pitch_wingbeats,\
             critical_delay_roll_wingbeats,critical_delay_yaw_wingbeats,\
             stable_from_pitch_wingbeats,stable_from_roll_wingbeats,stable_from_yaw_wingbeats,\
             window_critical_delay_pitch_wingbeats,window_critical_delay_roll_wingbeats,\
             window_critical_delay_yaw_wingbeats\n\
             0.5,,1.45,,0.74,,0.25,,,0.31,\n\
             1,,0.99,,2.21,,0.25,,,0.72,\n\
             1.5,,0.91,,0.27,,,,,,\n",
        )
        .unwrap();
        let o = read_critical_delay_axes(&p, &["pitch".into(), "roll".into()]).unwrap();
        assert_eq!(o.len(), 3, "{o:?}");
        assert_eq!(
            o[0].points,
            vec![Some((0.5, 1.45)), Some((1.0, 0.99)), Some((1.5, 0.91))]
        );
        assert!(!o[0].dashed && o[0].label.contains("pitch"));
        // Roll: unstable at Td = 0, so its window's edges; none at 1.5.
        assert_eq!(
            o[1].points,
            vec![Some((0.5, 0.31)), Some((1.0, 0.72)), None]
        );
        assert_eq!(
            o[2].points,
            vec![Some((0.5, 0.25)), Some((1.0, 0.25)), None]
        );
        assert!(o[2].dashed && o[1].colour == o[2].colour && o[1].colour != o[0].colour);
        // Yaw has no window anywhere: one curve.
        assert_eq!(
            read_critical_delay_axes(&p, &["yaw".into()]).unwrap().len(),
            1
        );
        let e = read_critical_delay_axes(&p, &["heave".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("heave") && e.contains("pitch, roll, yaw"), "{e}");
        // A pitch-only table has no per-axis columns: refused, naming the file and column.
        let q = dir.join("critical.csv");
        std::fs::write(&q, "Ts_wingbeats,critical_delay_wingbeats\n1,0.99\n").unwrap();
        let e = read_critical_delay_axes(&q, &["roll".into()])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("critical.csv") && e.contains("critical_delay_roll_wingbeats"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn viridis_runs_from_purple_to_yellow() {
        assert_eq!(viridis(0.0), RGBColor(68, 1, 84));
        assert_eq!(viridis(1.0), RGBColor(253, 231, 37));
        assert_eq!(viridis(f64::NAN), RGBColor(68, 1, 84));
    }

    fn axis(path: &str, name: &str, values: &[f64], group: usize) -> super::super::Axis {
        super::super::Axis {
            path: path.into(),
            name: name.into(),
            values: values.iter().map(|v| toml::Value::Float(*v)).collect(),
            group,
        }
    }

    /// Issue 32, item 20: the line plots averaged over flights that tumbled (an RMS pitch
    /// error of 85 to 91 degrees beside ones of 1) and did not say what the mean was over. The
    /// mean is of the upright flights, and the legend names the axis averaged over and the
    /// flights left out.
    #[test]
    fn a_plotted_mean_names_what_it_is_over_and_leaves_out_the_tumbled() {
        let ts = axis("schedule.sensing_interval_wingbeats", "Ts", &[0.5, 1.0], 0);
        let td_values: Vec<f64> = (0..10).map(f64::from).collect();
        let td = axis("schedule.delay_wingbeats", "Td", &td_values, 1);
        let rec = SweepRecord {
            name: "s".into(),
            origin: "s.toml".into(),
            axes: vec![ts.clone(), td.clone()],
            points: Vec::new(),
            plot: Default::default(),
        };
        let header: Vec<String> = [
            ts.path.as_str(),
            td.path.as_str(),
            "rms_pitch_error_deg",
            "max_abs_pitch_error_deg",
            "recovery_wingbeats",
            "altitude_lost_m",
            "stayed_upright",
        ]
        .map(String::from)
        .to_vec();
        let mut rows = Vec::new();
        for x in [0.5, 1.0] {
            for d in 0..10 {
                let tumbled = d == 9;
                let rms = if tumbled { 88.0 } else { 1.0 };
                rows.push(vec![
                    format!("{x}"),
                    format!("{d}"),
                    format!("{rms}"),
                    format!("{rms}"),
                    String::new(),
                    "0.001".into(),
                    format!("{}", !tumbled),
                ]);
            }
        }
        let t = Table {
            header,
            rows,
            aliases: Vec::new(),
        };
        let (panels, title) = line_panels(&rec, &t, "Ts").unwrap();
        let rms = &panels[0].lines;
        assert_eq!(rms.len(), 1);
        assert_eq!(rms[0].label, "mean over Td (2 that tumbled left out)");
        assert_eq!(rms[0].points, vec![(0.5, 1.0), (1.0, 1.0)]);
        assert!(title.ends_with("(flights that stayed upright)"), "{title}");
    }

    /// Issue 32, item 20: two axes that advance together (one zip group) were drawn as a
    /// heatmap whose never-flown combinations read "no value (failed)". No default heatmap is
    /// drawn over them; one over axes of different groups still is.
    #[test]
    fn no_default_heatmap_is_drawn_over_axes_that_advance_together() {
        let kp = axis("circuit.params.K_P", "Kp", &[0.1, 0.2, 0.3], 0);
        let kd = axis("circuit.params.K_D", "Kd", &[0.01, 0.02, 0.03], 0);
        let p = super::super::default_plot(&Default::default(), &[kp.clone(), kd.clone()]);
        assert!(p.heatmap.is_empty(), "{:?}", p.heatmap);
        assert_eq!(p.lines, vec!["Kp".to_string()]);
        let td = axis("schedule.delay_wingbeats", "Td", &[0.0, 1.0], 1);
        let p = super::super::default_plot(&Default::default(), &[kp, kd, td]);
        assert_eq!(
            (p.heatmap[0].x.as_str(), p.heatmap[0].y.as_str()),
            ("Kp", "Td")
        );
    }
}
