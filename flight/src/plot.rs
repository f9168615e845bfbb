//! Plots as PNG and SVG (plotters), with an embedded font so that they render the same on any
//! machine.

use anyhow::anyhow;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// Registers the embedded font (once); every figure calls it before drawing text.
pub fn register_font() {
    REGISTER.call_once(|| {
        // The embedded font is valid; a failure would only lose text, not the plot.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// One named line.
pub struct Line {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// One panel of a figure: stacked panels share the x axis.
#[derive(Default)]
pub struct Panel {
    pub y_label: String,
    pub lines: Vec<Line>,
    /// Light traces drawn behind `lines`, each in a pale shade of the colour of the line with
    /// the same index (for example the raw signal behind its wingbeat mean).
    pub faint: Vec<Line>,
    /// Reference levels drawn as dashed grey lines across the panel: (legend label, y).
    pub levels: Vec<(String, f64)>,
}

const COLORS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// A line with at most this many points is drawn with a marker at each point, so a reader
/// sees where the data are and where the line only joins them.
pub const MARKERS_UP_TO: usize = 40;

/// The colour `c` faded towards white (`keep` of it kept).
fn pale(c: RGBColor, keep: f64) -> RGBColor {
    let f = |v: u8| (255.0 - (255.0 - v as f64) * keep).round() as u8;
    RGBColor(f(c.0), f(c.1), f(c.2))
}

fn finite(points: &[(f64, f64)]) -> impl Iterator<Item = (f64, f64)> + '_ {
    points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
}

/// The runs of finite points: a line is broken where a value is missing (not joined across).
fn segments(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    points
        .split(|(x, y)| !(x.is_finite() && y.is_finite()))
        .filter(|s| !s.is_empty())
        .map(<[_]>::to_vec)
        .collect()
}

fn has_markers(l: &Line) -> bool {
    let n = finite(&l.points).count();
    n > 0 && n <= MARKERS_UP_TO
}

fn bounds(panel: &Panel) -> (f64, f64, f64, f64) {
    let mut b = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for l in panel.lines.iter().chain(&panel.faint) {
        for (x, y) in finite(&l.points) {
            b = (b.0.min(x), b.1.max(x), b.2.min(y), b.3.max(y));
        }
    }
    if !b.0.is_finite() {
        return (0.0, 1.0, 0.0, 1.0);
    }
    for (_, y) in &panel.levels {
        b = (b.0, b.1, b.2.min(*y), b.3.max(*y));
    }
    if b.1 <= b.0 {
        b = (b.0 - 0.5, b.1 + 0.5, b.2, b.3);
    }
    if b.3 <= b.2 {
        let h = if b.2 == 0.0 { 1.0 } else { 0.1 * b.2.abs() };
        b = (b.0, b.1, b.2 - h, b.3 + h);
    }
    let pad = (b.3 - b.2) * 0.05;
    // Markers at the ends of the x range would sit on the frame: leave them room.
    let xpad = if panel.lines.iter().any(has_markers) {
        (b.1 - b.0) * 0.03
    } else {
        0.0
    };
    (b.0 - xpad, b.1 + xpad, b.2 - pad, b.3 + pad)
}

/// A tick label: as many decimals as the tick spacing of a `span`-wide axis needs, never
/// `-0`, and no `.0` on whole numbers.
pub fn tick_text(v: f64, span: f64) -> String {
    let step = (span / 10.0).abs().max(1e-300);
    let decimals = (-step.log10().floor()).clamp(0.0, 12.0) as usize;
    let mut t = format!("{v:.decimals$}");
    if t.parse::<f64>().is_ok_and(|x| x == 0.0) {
        t = "0".into();
    }
    t
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    x_label: &str,
    panels: &[Panel],
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("plot: {e:?}");
    root.fill(&WHITE).map_err(e)?;
    let (w, _) = root.dim_in_pixel();
    // The title shrinks until it fits the width.
    let mut size = 22.0;
    while size > 11.0 {
        let (tw, _) = root
            .estimate_text_size(title, &TextStyle::from(("sans-serif", size).into_font()))
            .map_err(e)?;
        if tw + 20 <= w {
            break;
        }
        size -= 1.0;
    }
    let root = root.titled(title, ("sans-serif", size)).map_err(e)?;
    // Legends go in a column right of the plots, the same width for every panel so that the
    // stacked x axes line up; never over the data.
    let legend_font = ("sans-serif", 13).into_font();
    let mut legend_w = 0u32;
    let labels = panels.iter().flat_map(|p| {
        p.lines
            .iter()
            .chain(&p.faint)
            .map(|l| l.label.as_str())
            .chain(p.levels.iter().map(|(l, _)| l.as_str()))
    });
    for l in labels {
        if !l.is_empty() {
            let (tw, _) = root
                .estimate_text_size(l, &TextStyle::from(legend_font.clone()))
                .map_err(e)?;
            legend_w = legend_w.max(tw + 44);
        }
    }
    let legend_w = legend_w.min(w / 3);
    let areas = root.split_evenly((panels.len().max(1), 1));
    for (panel, area) in panels.iter().zip(areas) {
        let (plot_area, legend_area) = if legend_w > 0 {
            let (a, b) = area.split_horizontally(area.dim_in_pixel().0 - legend_w);
            (a, Some(b))
        } else {
            (area, None)
        };
        let (x0, x1, y0, y1) = bounds(panel);
        let mut chart = ChartBuilder::on(&plot_area)
            .margin(10)
            .margin_right(28)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(e)?;
        let (xs, ys) = (x1 - x0, y1 - y0);
        let xf = move |v: &f64| tick_text(*v, xs);
        let yf = move |v: &f64| tick_text(*v, ys);
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(panel.y_label.as_str())
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(e)?;
        // A panel with nothing to draw says so, rather than showing empty axes.
        if panel
            .lines
            .iter()
            .chain(&panel.faint)
            .all(|l| finite(&l.points).next().is_none())
        {
            let (pw, ph) = plot_area.dim_in_pixel();
            plot_area
                .draw(&Text::new(
                    "no values to draw (none of the points has one)",
                    (pw as i32 / 2 - 150, ph as i32 / 2 - 20),
                    ("sans-serif", 15).into_font(),
                ))
                .map_err(e)?;
        }
        for (_, y) in &panel.levels {
            chart
                .draw_series(DashedLineSeries::new(
                    [(x0, *y), (x1, *y)],
                    8,
                    5,
                    LEVEL.stroke_width(1),
                ))
                .map_err(e)?;
        }
        for (i, l) in panel.faint.iter().enumerate() {
            let color = pale(COLORS[i % COLORS.len()], 0.35);
            for seg in segments(&l.points) {
                chart
                    .draw_series(LineSeries::new(seg, color.stroke_width(1)))
                    .map_err(e)?;
            }
        }
        // The first line on top: it is the one the figure is about.
        for (i, l) in panel.lines.iter().enumerate().rev() {
            let color = COLORS[i % COLORS.len()];
            for seg in segments(&l.points) {
                chart
                    .draw_series(LineSeries::new(seg, color.stroke_width(2)))
                    .map_err(e)?;
            }
            if has_markers(l) {
                chart
                    .draw_series(finite(&l.points).map(|p| Circle::new(p, 3, color.filled())))
                    .map_err(e)?;
            }
        }
        if let Some(la) = legend_area {
            draw_legend(&la, panel, &legend_font)?;
        }
    }
    root.present().map_err(e)?;
    Ok(())
}

/// The colour of the dashed level lines.
const LEVEL: RGBColor = RGBColor(110, 110, 110);

/// A panel's legend, in the column right of its plot: the lines, the faint lines, the levels.
fn draw_legend<DB: DrawingBackend>(
    la: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel,
    legend_font: &FontDesc,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("plot: {e:?}");
    let mut y = 14i32;
    let entries = panel
        .lines
        .iter()
        .enumerate()
        .map(|(i, l)| (l, COLORS[i % COLORS.len()], 2, has_markers(l)))
        .chain(
            panel
                .faint
                .iter()
                .enumerate()
                .map(|(i, l)| (l, pale(COLORS[i % COLORS.len()], 0.35), 1, false)),
        );
    for (l, color, width, marker) in entries {
        if l.label.is_empty() {
            continue;
        }
        la.draw(&PathElement::new(
            vec![(4, y), (28, y)],
            color.stroke_width(width),
        ))
        .map_err(e)?;
        if marker {
            la.draw(&Circle::new((16, y), 3, color.filled()))
                .map_err(e)?;
        }
        la.draw(&Text::new(
            l.label.as_str(),
            (34, y - 7),
            legend_font.clone(),
        ))
        .map_err(e)?;
        y += 20;
    }
    for (label, _) in &panel.levels {
        if label.is_empty() {
            continue;
        }
        la.draw(&PathElement::new(
            vec![(4, y), (10, y)],
            LEVEL.stroke_width(1),
        ))
        .map_err(e)?;
        la.draw(&PathElement::new(
            vec![(15, y), (21, y)],
            LEVEL.stroke_width(1),
        ))
        .map_err(e)?;
        la.draw(&Text::new(label.as_str(), (34, y - 7), legend_font.clone()))
            .map_err(e)?;
        y += 20;
    }
    Ok(())
}

/// Writes `<stem>.png` and `<stem>.svg`.
pub fn figure(stem: &Path, title: &str, x_label: &str, panels: &[Panel]) -> anyhow::Result<()> {
    register_font();
    let h = 300 * panels.len().max(1) as u32 + 40;
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    draw(
        BitMapBackend::new(&png, (1000, h)).into_drawing_area(),
        title,
        x_label,
        panels,
    )?;
    draw(
        SVGBackend::new(&svg, (1000, h)).into_drawing_area(),
        title,
        x_label,
        panels,
    )?;
    Ok(())
}

/// Means of `points` over each whole wingbeat `[k, k + 1)` (x in wingbeats), placed at the
/// middle of the wingbeat: the within-wingbeat oscillation averaged out.
pub fn wingbeat_means(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut acc: Option<(f64, f64, usize)> = None;
    for (x, y) in finite(points) {
        let k = x.floor();
        match &mut acc {
            Some((kk, sum, n)) if *kk == k => {
                *sum += y;
                *n += 1;
            }
            _ => {
                if let Some((kk, sum, n)) = acc {
                    out.push((kk + 0.5, sum / n as f64));
                }
                acc = Some((k, y, 1));
            }
        }
    }
    // The last sample (at the final whole wingbeat) starts a wingbeat that was not flown.
    if let Some((kk, sum, n)) = acc {
        if n > 1 {
            out.push((kk + 0.5, sum / n as f64));
        }
    }
    out
}

/// What the title of a run's plot says about it: the run directory's name and, from its
/// `scenario.toml`, the perturbation, circuit, sensors and schedule.
fn run_title(run_dir: &Path) -> String {
    let name = run_dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| run_dir.display().to_string());
    let Some(t) = std::fs::read_to_string(run_dir.join(protocol::rundir::SCENARIO))
        .ok()
        .and_then(|t| t.parse::<toml::Table>().ok())
    else {
        return name;
    };
    let get = |sec: &str, key: &str| t.get(sec).and_then(|s| s.get(key)).cloned();
    let num = |sec: &str, key: &str| {
        get(sec, key).and_then(|v| v.as_float().or(v.as_integer().map(|i| i as f64)))
    };
    let text = |sec: &str, key: &str| get(sec, key).and_then(|v| v.as_str().map(str::to_string));
    let mut parts = Vec::new();
    let pert: Vec<String> = [
        ("pitch", "pitch_deg"),
        ("roll", "roll_deg"),
        ("yaw", "yaw_deg"),
    ]
    .iter()
    .filter_map(|(n, k)| {
        num("perturbation", k)
            .filter(|v| *v != 0.0)
            .map(|v| format!("{n} {v:+} deg"))
    })
    .collect();
    if !pert.is_empty() {
        parts.push(pert.join(", "));
    }
    // An open-loop flight used neither circuit nor sensors nor the sensing schedule.
    let open_loop = protocol::rundir::read_json(&run_dir.join(protocol::rundir::MANIFEST))
        .is_ok_and(|m| {
            let open = crate::run::Execution::OpenLoop.name();
            m["mode"] == open || m["execution"] == open
        });
    if open_loop {
        parts.push("open loop (trimmed wingstroke, no sensors, no circuit)".to_string());
        return format!("{name}: {}", parts.join(", "));
    }
    if let Some(c) = text("circuit", "file") {
        let c = Path::new(&c)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or(c);
        parts.push(c);
    }
    if let Some(s) = text("sensors", "kind") {
        parts.push(s);
    }
    if let (Some(ts), Some(td)) = (
        num("schedule", "sensing_interval_wingbeats"),
        num("schedule", "delay_wingbeats"),
    ) {
        // A delay the schedule raised is named with the delay flown (summary.json).
        let raised = protocol::rundir::read_json(&run_dir.join(protocol::rundir::SUMMARY))
            .ok()
            .and_then(|v| v["delay_raised"]["applied_delay_wingbeats_max"].as_f64());
        match raised {
            Some(a) => parts.push(format!(
                "Ts {ts} wb, Td {td} wb (raised: acts after {} wb)",
                (a * 1e6).round() / 1e6
            )),
            None => parts.push(format!("Ts {ts} wb, Td {td} wb")),
        }
    }
    if parts.is_empty() {
        name
    } else {
        format!("{name}: {}", parts.join(", "))
    }
}

/// The plot of one run (`plot.png`, `plot.svg`): pitch from trim (unwrapped), roll and yaw in
/// one panel, the forward and vertical velocity in the other, each a
/// wingbeat mean over its light raw trace.
pub fn run_figure(
    run_dir: &Path,
    series: &crate::summary::Series,
    reference_pitch_deg: f64,
) -> anyhow::Result<()> {
    let wb = &series.wingbeat;
    let pitch: Vec<(f64, f64)> = wb
        .iter()
        .copied()
        .zip(crate::summary::pitch_from_trim_deg(
            series,
            reference_pitch_deg,
        ))
        .collect();
    // Roll and yaw by flyloop's one definition of them (`summary::attitude_series`: the
    // attitude afferents' Euler angles, kept through nose-vertical, yaw continuous).
    type Points = Vec<(f64, f64)>;
    let (roll, yaw): (Points, Points) = if series.q.len() == wb.len() {
        wb.iter()
            .zip(crate::summary::attitude_series(&series.q))
            .map(|(w, (r, y))| ((*w, r), (*w, y)))
            .unzip()
    } else {
        wb.iter()
            .zip(series.roll_deg.iter().zip(&series.yaw_deg))
            .map(|(w, (r, y))| ((*w, *r), (*w, *y)))
            .unzip()
    };
    let pair =
        |v: &[f64]| -> Vec<(f64, f64)> { wb.iter().copied().zip(v.iter().copied()).collect() };
    let (fwd, up) = (pair(&series.vx_m_s), pair(&series.vz_m_s));
    figure(
        &run_dir.join(protocol::rundir::PLOT_STEM),
        &run_title(run_dir),
        "wingbeats",
        &[
            Panel {
                y_label: "angle (deg)".into(),
                lines: vec![
                    Line {
                        label: "pitch from trim (deg, unwrapped)".into(),
                        points: pitch,
                    },
                    Line {
                        label: "roll (deg)".into(),
                        points: roll,
                    },
                    Line {
                        label: "yaw (deg, continuous)".into(),
                        points: yaw,
                    },
                ],
                ..Panel::default()
            },
            Panel {
                y_label: "velocity (m/s)".into(),
                lines: vec![
                    Line {
                        label: "forward (world x), wingbeat mean".into(),
                        points: wingbeat_means(&fwd),
                    },
                    Line {
                        label: "vertical, wingbeat mean".into(),
                        points: wingbeat_means(&up),
                    },
                ],
                faint: vec![
                    Line {
                        label: "forward, within the wingbeat".into(),
                        points: fwd,
                    },
                    Line {
                        label: "vertical, within the wingbeat".into(),
                        points: up,
                    },
                ],
                ..Panel::default()
            },
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_have_no_negative_zero_and_no_needless_decimals() {
        assert_eq!(tick_text(-0.0, 1.0), "0");
        assert_eq!(tick_text(-0.00001, 1.0), "0");
        assert_eq!(tick_text(200.0, 200.0), "200");
        assert_eq!(tick_text(0.25, 0.5), "0.25");
        assert_eq!(tick_text(-0.05, 0.4), "-0.05");
    }

    #[test]
    fn a_line_breaks_where_a_value_is_missing() {
        let s = segments(&[(0.0, 1.0), (1.0, f64::NAN), (2.0, 3.0), (3.0, 4.0)]);
        assert_eq!(s, vec![vec![(0.0, 1.0)], vec![(2.0, 3.0), (3.0, 4.0)]]);
    }

    #[test]
    fn wingbeat_means_average_each_whole_wingbeat() {
        // A zigzag of +-1 around 2 w (w = wingbeats), 4 samples a wingbeat, over 3 wingbeats.
        let pts: Vec<(f64, f64)> = (0..=12)
            .map(|i| {
                let w = i as f64 / 4.0;
                (w, 2.0 * w + if i % 2 == 0 { 1.0 } else { -1.0 })
            })
            .collect();
        let m = wingbeat_means(&pts);
        assert_eq!(m.len(), 3, "{m:?}");
        // Wingbeat 0: samples at 0, .25, .5, .75: mean of 2w is 0.75, the zigzag cancels.
        assert_eq!(m[0], (0.5, 0.75));
        assert_eq!(m[2], (2.5, 4.75));
    }
}
