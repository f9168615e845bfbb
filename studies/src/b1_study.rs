//! `flyloop b1-chain --study SWEEP_OUT`: the MNb1 silencing study's numbers and figures from
//! the output folder of `flyloop sweep scenarios/mnb1-silencing.toml` (the three-axis reflex)
//! or `scenarios/mnb1-silencing-pitch.toml` (the pitch-only one).
//!
//! The points fall into groups by the circuit they start with and the circuit they swap to:
//! control (a circuit not named `silenced`), each silenced circuit flown from the start in a
//! group of its own (`b1-reflex-silenced`, `b1-reflex-yaw-silenced`, ...), and each scripted
//! swap (silenced at wingbeat W, to the circuit named). Per group: the descent rate (height
//! lost per second, over the whole flight, and for a swap group before and after the swap),
//! the RMS pitch error from trim, roll and tilt from upright (after the swap for a swap group),
//! the fraction of flies that stay upright (the summary's `stayed_upright`), and per axis the
//! time from silencing to losing control: the first wingbeat at which the pitch error from
//! trim, the roll or the tilt (the angle of the body's up axis from its hover direction) is
//! more than 30 degrees from where it was at the silencing (wingbeat 0 for a group silenced
//! from the start, W for a swap group), and which of pitch and roll went first. The heading is
//! drawn, not counted: the hover does not depend on it.

use anyhow::{anyhow, Context};
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The angle from where an axis was at the silencing at which a fly has lost control, deg.
pub const LOST_AT_DEG: f64 = 30.0;

/// The axes whose loss is timed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Axis {
    Pitch,
    Roll,
    Tilt,
}

/// One fly of the study.
#[derive(Debug, Clone)]
struct Fly {
    group: String,
    /// The wingbeat of the silencing (0: silenced from the start), if silenced.
    silenced_at: Option<f64>,
    wingbeat: Vec<f64>,
    pitch_error_deg: Vec<f64>,
    roll_deg: Vec<f64>,
    /// Heading change from the start, deg (unwrapped).
    yaw_deg: Vec<f64>,
    tilt_deg: Vec<f64>,
    height_m: Vec<f64>,
    forward_m: Vec<f64>,
    frequency_hz: f64,
    stayed_upright: bool,
}

/// Wingbeats from silencing to losing an axis: median, min, max over the flies that lost it,
/// and how many did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Lost {
    pub wingbeats: Option<(f64, f64, f64)>,
    pub flies: usize,
}

/// Per-group results.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Group {
    pub group: String,
    pub flies: usize,
    /// Height lost per second over the whole flight, mean and standard deviation, m/s.
    pub descent_m_s: (f64, f64),
    /// For a swap group: before and after the swap, means, m/s.
    pub descent_before_after_m_s: Option<(f64, f64)>,
    /// RMS pitch error from trim over the whole flight (after the swap for a swap group),
    /// mean and standard deviation, deg.
    pub rms_pitch_deg: (f64, f64),
    /// RMS roll from upright, the same way, deg.
    pub rms_roll_deg: (f64, f64),
    /// RMS tilt from upright, the same way, deg.
    pub rms_tilt_deg: (f64, f64),
    pub upright_fraction: f64,
    /// Wingbeats from silencing to a pitch error 30 degrees from the silencing's: median, min,
    /// max; flies that lost control / flies silenced.
    pub lost_control_wingbeats: Option<(f64, f64, f64)>,
    pub lost_control_flies: usize,
    /// The same for the roll and the tilt.
    pub lost_roll: Lost,
    pub lost_tilt: Lost,
    /// Of the silenced flies that lost pitch or roll: how many lost pitch first, and roll.
    pub first_pitch_roll: (usize, usize),
}

fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (m, var.sqrt())
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn read_fly(dir: &Path) -> anyhow::Result<Fly> {
    let read = |f: &str| {
        std::fs::read_to_string(dir.join(f))
            .with_context(|| format!("cannot read {}", dir.join(f).display()))
    };
    let sim: serde_json::Value = serde_json::from_str(&read("sim.json")?)?;
    let summary: serde_json::Value = serde_json::from_str(&read("summary.json")?)?;
    let scenario: toml::Table = toml::from_str(&read("scenario.toml")?)?;
    let circuit = scenario
        .get("circuit")
        .and_then(|c| c.get("file"))
        .and_then(|f| f.as_str())
        .unwrap_or("?");
    let circuit = Path::new(circuit)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let swap = scenario
        .get("swap")
        .and_then(|s| s.as_array())
        .and_then(|a| a.first());
    let swap_at = swap
        .and_then(|w| w.get("at_wingbeat"))
        .and_then(|w| w.as_integer());
    let swap_to = swap
        .and_then(|w| w.get("circuit"))
        .and_then(|c| c.as_str())
        .map(|c| {
            Path::new(c)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default()
        })
        .unwrap_or_default();
    let (group, silenced_at) = match (circuit.as_str(), swap_at) {
        (c, Some(w)) => (
            format!("{c}, silenced at wingbeat {w} ({swap_to})"),
            Some(w as f64),
        ),
        (c, None) if c.contains("silenced") => (format!("silenced ({c})"), Some(0.0)),
        (c, None) => (format!("control ({c})"), None),
    };
    let series = flight::summary::read_series(&dir.join("timeseries.csv"))?;
    let reference = sim["reference_pitch_deg"]
        .as_f64()
        .ok_or_else(|| anyhow!("{}: sim.json has no reference_pitch_deg", dir.display()))?;
    let pitch = flight::summary::pitch_from_trim_deg(&series, reference);
    let attitude = flight::summary::attitude_series(&series.q);
    let yaw0 = attitude.first().map(|a| a.1).unwrap_or(0.0);
    let z0 = series.z_m.first().copied().unwrap_or(0.0);
    let x0 = series.x_m.first().copied().unwrap_or(0.0);
    Ok(Fly {
        group,
        silenced_at,
        wingbeat: series.wingbeat.clone(),
        pitch_error_deg: pitch,
        roll_deg: attitude.iter().map(|a| a.0).collect(),
        yaw_deg: attitude.iter().map(|a| a.1 - yaw0).collect(),
        tilt_deg: flight::summary::tilt_series(&series.q, reference),
        height_m: series.z_m.iter().map(|z| z - z0).collect(),
        forward_m: series.x_m.iter().map(|x| x - x0).collect(),
        frequency_hz: sim["wingbeat_frequency_hz"].as_f64().unwrap_or(f64::NAN),
        stayed_upright: summary["stayed_upright"].as_bool().unwrap_or(false),
    })
}

impl Fly {
    /// The index of the first sample at or after wingbeat `w`.
    fn at(&self, w: f64) -> usize {
        self.wingbeat.partition_point(|x| *x < w)
    }

    fn descent_m_s(&self, from: f64, to: f64) -> f64 {
        let (a, b) = (self.at(from), self.at(to).min(self.wingbeat.len() - 1));
        let dt = (self.wingbeat[b] - self.wingbeat[a]) / self.frequency_hz;
        -(self.height_m[b] - self.height_m[a]) / dt
    }

    fn series(&self, axis: Axis) -> &[f64] {
        match axis {
            Axis::Pitch => &self.pitch_error_deg,
            Axis::Roll => &self.roll_deg,
            Axis::Tilt => &self.tilt_deg,
        }
    }

    fn rms(&self, axis: Axis, from: f64) -> f64 {
        let v = &self.series(axis)[self.at(from)..];
        (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
    }

    /// Wingbeats from `from` to the first sample at which `axis` is more than
    /// [`LOST_AT_DEG`] from its value at `from` (a fly silenced in mid-flight may be some
    /// degrees off already, and a yawing fly's pitch from trim moves with its heading).
    fn lost_after(&self, axis: Axis, from: f64) -> Option<f64> {
        let i = self.at(from);
        let v = self.series(axis);
        let at = v.get(i).copied().unwrap_or(0.0);
        v[i.min(v.len())..]
            .iter()
            .position(|p| (p - at).abs() > LOST_AT_DEG)
            .map(|k| self.wingbeat[i + k] - from)
    }
}

fn lost(fs: &[&Fly], axis: Axis) -> Lost {
    let mut v: Vec<f64> = fs
        .iter()
        .filter_map(|f| f.silenced_at.and_then(|w| f.lost_after(axis, w)))
        .collect();
    let flies = v.len();
    let wingbeats = (!v.is_empty()).then(|| {
        let m = median(&mut v);
        (m, v[0], v[v.len() - 1])
    });
    Lost { wingbeats, flies }
}

fn read_flies(sweep_out: &Path) -> anyhow::Result<Vec<Fly>> {
    let points = sweep_out.join("points");
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(&points)
        .with_context(|| format!("cannot read {}", points.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("summary.json").is_file())
        .collect();
    dirs.sort();
    if dirs.is_empty() {
        anyhow::bail!("{}: no finished points", points.display());
    }
    dirs.iter().map(|d| read_fly(d)).collect()
}

/// The per-group numbers.
fn groups(flies: &[Fly]) -> Vec<Group> {
    let mut by: BTreeMap<String, Vec<&Fly>> = BTreeMap::new();
    for f in flies {
        by.entry(f.group.clone()).or_default().push(f);
    }
    let mut out: Vec<Group> = by
        .into_iter()
        .map(|(g, fs)| {
            let end = fs[0].wingbeat.last().copied().unwrap_or(0.0);
            let descent: Vec<f64> = fs.iter().map(|f| f.descent_m_s(0.0, end)).collect();
            let swap = fs[0].silenced_at.filter(|w| *w > 0.0);
            let before_after = swap.map(|w| {
                (
                    mean_sd(&fs.iter().map(|f| f.descent_m_s(0.0, w)).collect::<Vec<_>>()).0,
                    mean_sd(&fs.iter().map(|f| f.descent_m_s(w, end)).collect::<Vec<_>>()).0,
                )
            });
            let from = swap.unwrap_or(0.0);
            let rms = |axis| mean_sd(&fs.iter().map(|f| f.rms(axis, from)).collect::<Vec<_>>());
            let pitch = lost(&fs, Axis::Pitch);
            let mut first = (0, 0);
            for f in &fs {
                let Some(w) = f.silenced_at else { continue };
                match (f.lost_after(Axis::Pitch, w), f.lost_after(Axis::Roll, w)) {
                    (Some(p), Some(r)) if p <= r => first.0 += 1,
                    (Some(_), None) => first.0 += 1,
                    (_, Some(_)) => first.1 += 1,
                    (None, None) => {}
                }
            }
            Group {
                group: g,
                flies: fs.len(),
                descent_m_s: mean_sd(&descent),
                descent_before_after_m_s: before_after,
                rms_pitch_deg: rms(Axis::Pitch),
                rms_roll_deg: rms(Axis::Roll),
                rms_tilt_deg: rms(Axis::Tilt),
                upright_fraction: fs.iter().filter(|f| f.stayed_upright).count() as f64
                    / fs.len() as f64,
                lost_control_wingbeats: pitch.wingbeats,
                lost_control_flies: pitch.flies,
                lost_roll: lost(&fs, Axis::Roll),
                lost_tilt: lost(&fs, Axis::Tilt),
                first_pitch_roll: first,
            }
        })
        .collect();
    // Control first, then silenced from the start, then swaps.
    out.sort_by_key(|g| {
        (
            !g.group.starts_with("control"),
            !g.group.starts_with("silenced ("),
            g.group.clone(),
        )
    });
    out
}

/// `median (range; n of N flies)` of a lost time, or what stands in for it.
fn lost_cell(l: &Lost, g: &Group) -> String {
    match l.wingbeats {
        Some((m, lo, hi)) => format!(
            "median {m:.1} (range {lo:.1} to {hi:.1}; {} of {} flies)",
            l.flies, g.flies
        ),
        None if g.group.starts_with("control") => "not silenced".to_string(),
        None => format!("never (0 of {} flies)", g.flies),
    }
}

/// The study's table as Markdown.
fn table(gs: &[Group], e_fold_wb: Option<f64>) -> String {
    let mut s = String::from(
        "| group | flies | descent rate (m/s) | RMS pitch / roll / tilt (deg) | stay upright | silencing to 30 deg of pitch (wingbeats) | of roll | of tilt | first lost: pitch / roll |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for g in gs {
        let descent = match g.descent_before_after_m_s {
            Some((b, a)) => format!(
                "{:.4} ± {:.4} (before the swap {:.4}, after {:.4})",
                g.descent_m_s.0, g.descent_m_s.1, b, a
            ),
            None => format!("{:.4} ± {:.4}", g.descent_m_s.0, g.descent_m_s.1),
        };
        let mut rms = format!(
            "{:.2} ± {:.2} / {:.2} ± {:.2} / {:.2} ± {:.2}",
            g.rms_pitch_deg.0,
            g.rms_pitch_deg.1,
            g.rms_roll_deg.0,
            g.rms_roll_deg.1,
            g.rms_tilt_deg.0,
            g.rms_tilt_deg.1
        );
        if g.descent_before_after_m_s.is_some() {
            rms.push_str(" (after the swap)");
        }
        let pitch = Lost {
            wingbeats: g.lost_control_wingbeats,
            flies: g.lost_control_flies,
        };
        let first = if g.group.starts_with("control") {
            "-".to_string()
        } else {
            format!("{} / {}", g.first_pitch_roll.0, g.first_pitch_roll.1)
        };
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.0} % | {} | {} | {} | {} |\n",
            g.group,
            g.flies,
            descent,
            rms,
            100.0 * g.upright_fraction,
            lost_cell(&pitch, g),
            lost_cell(&g.lost_roll, g),
            lost_cell(&g.lost_tilt, g),
            first
        ));
    }
    if let Some(e) = e_fold_wb {
        s.push_str(&format!(
            "\nOpen-loop e-folding time of the pitch mode (`flyloop analyze averaged`): {e:.2} wingbeats.\n"
        ));
    }
    s
}

const GROUP_COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Wingbeat means of `y` against `x` (both per sample).
fn means(x: &[f64], y: &[f64]) -> Vec<(f64, f64)> {
    let pts: Vec<(f64, f64)> = x.iter().copied().zip(y.iter().copied()).collect();
    flight::plot::wingbeat_means(&pts)
}

type Pick = fn(&Fly) -> Vec<(f64, f64)>;

/// The y range of a panel: the data's, padded by a twentieth (at least `min_span`), so no
/// curve is clipped.
fn y_range(series: &[(usize, Vec<(f64, f64)>)], min_span: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (_, s) in series {
        for (_, y) in s {
            if y.is_finite() {
                lo = lo.min(*y);
                hi = hi.max(*y);
            }
        }
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return (-1.0, 1.0);
    }
    if hi - lo < min_span {
        let mid = 0.5 * (lo + hi);
        (lo, hi) = (mid - 0.5 * min_span, mid + 0.5 * min_span);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// Panels of every fly of `groups`, coloured by group: `(x label, y label, smallest y span,
/// pick)`; each panel's y range holds all of its data.
fn draw_figure<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    flies: &[&Fly],
    groups: &[String],
    panels: &[(&str, &str, f64, Pick)],
    marker: Option<f64>,
) -> anyhow::Result<()> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing the figure: {x:?}");
    root.fill(&WHITE).map_err(e)?;
    let root = root
        .titled(title, ("sans-serif", 22).into_font())
        .map_err(e)?;
    let areas = root.split_evenly((panels.len(), 1));
    for (area, (x_label, y_label, min_span, pick)) in areas.iter().zip(panels) {
        let series: Vec<(usize, Vec<(f64, f64)>)> = flies
            .iter()
            .map(|f| {
                let g = groups.iter().position(|g| *g == f.group).unwrap_or(0);
                (g, pick(f))
            })
            .collect();
        let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
        for (_, s) in &series {
            for (x, _) in s {
                x0 = x0.min(*x);
                x1 = x1.max(*x);
            }
        }
        if !(x0.is_finite() && x1 > x0) {
            (x0, x1) = (0.0, 1.0);
        }
        let (y0, y1) = y_range(&series, *min_span);
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc(*x_label)
            .y_desc(*y_label)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(e)?;
        for (g, s) in &series {
            let c = GROUP_COLORS[g % GROUP_COLORS.len()].mix(0.45);
            chart
                .draw_series(LineSeries::new(s.iter().copied(), c.stroke_width(1)))
                .map_err(e)?;
        }
        if let Some(w) = marker.filter(|_| x_label.starts_with("wingbeat")) {
            chart
                .draw_series(LineSeries::new(
                    vec![(w, y0), (w, y1)],
                    BLACK.mix(0.6).stroke_width(1),
                ))
                .map_err(e)?;
        }
        for (i, g) in groups.iter().enumerate() {
            let c = GROUP_COLORS[i % GROUP_COLORS.len()];
            let y = 20 + 20 * i as i32;
            area.draw(&PathElement::new(
                vec![(90, y), (120, y)],
                c.stroke_width(3),
            ))
            .map_err(e)?;
            area.draw(&Text::new(
                format!(
                    "{g} ({} flies)",
                    flies.iter().filter(|f| f.group == *g).count()
                ),
                (126, y - 7),
                ("sans-serif", 14).into_font(),
            ))
            .map_err(e)?;
        }
    }
    root.present().map_err(e)?;
    Ok(())
}

fn figure(
    stem: &Path,
    title: &str,
    flies: &[&Fly],
    groups: &[String],
    marker: Option<f64>,
) -> anyhow::Result<()> {
    flight::plot::register_font();
    let mut panels: Vec<(&str, &str, f64, Pick)> = vec![(
        "wingbeats",
        "pitch error from trim (deg, wingbeat mean)",
        10.0,
        |f| means(&f.wingbeat, &f.pitch_error_deg),
    )];
    // The lateral panels when there is lateral motion to draw (the pitch-only study has none).
    let lateral = flies
        .iter()
        .any(|f| f.roll_deg.iter().chain(&f.yaw_deg).any(|a| a.abs() > 1.0));
    if lateral {
        panels.push((
            "wingbeats",
            "roll from upright (deg, wingbeat mean)",
            10.0,
            |f| means(&f.wingbeat, &f.roll_deg),
        ));
        panels.push((
            "wingbeats",
            "heading change (deg, wingbeat mean)",
            10.0,
            |f| means(&f.wingbeat, &f.yaw_deg),
        ));
        panels.push((
            "wingbeats",
            "tilt from upright (deg, wingbeat mean)",
            10.0,
            |f| means(&f.wingbeat, &f.tilt_deg),
        ));
    }
    panels.push(("wingbeats", "height (m)", 0.2, |f| {
        means(&f.wingbeat, &f.height_m)
    }));
    panels.push((
        "forward position (m): the path in the sagittal plane",
        "height (m)",
        0.2,
        |f| {
            f.forward_m
                .iter()
                .copied()
                .zip(f.height_m.iter().copied())
                .step_by(25)
                .collect()
        },
    ));
    let size = (1000, 330 * panels.len() as u32 + 10);
    draw_figure(
        BitMapBackend::new(&stem.with_extension("png"), size).into_drawing_area(),
        title,
        flies,
        groups,
        &panels,
        marker,
    )?;
    draw_figure(
        SVGBackend::new(&stem.with_extension("svg"), size).into_drawing_area(),
        title,
        flies,
        groups,
        &panels,
        marker,
    )?;
    Ok(())
}

/// Reads the study, prints its table to `out`, writes its figures into `figures` (if given).
pub fn run(
    sweep_out: &Path,
    figures: Option<&Path>,
    e_fold_wb: Option<f64>,
    out: &mut dyn Write,
) -> anyhow::Result<()> {
    let flies = read_flies(sweep_out)?;
    let gs = groups(&flies);
    write!(out, "{}", table(&gs, e_fold_wb))?;
    if let Some(dir) = figures {
        std::fs::create_dir_all(dir)?;
        let names: Vec<String> = gs.iter().map(|g| g.group.clone()).collect();
        let pick = |want: &dyn Fn(&str) -> bool| -> (Vec<&Fly>, Vec<String>) {
            let ns: Vec<String> = names.iter().filter(|n| want(n)).cloned().collect();
            (flies.iter().filter(|f| ns.contains(&f.group)).collect(), ns)
        };
        // Named after the sweep (mnb1-silencing, mnb1-silencing-pitch, ...).
        let stem = sweep_out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .filter(|n| !n.is_empty())
            .unwrap_or_else(|| "mnb1-silencing".to_string());
        let (a, an) = pick(&|n| !n.contains("at wingbeat"));
        figure(
            &dir.join(&stem),
            "Silencing under gusts: control vs silenced flies",
            &a,
            &an,
            None,
        )?;
        let (b, bn) = pick(&|n| n.contains("at wingbeat"));
        if !b.is_empty() {
            let w = b[0].silenced_at;
            figure(
                &dir.join(format!("{stem}-swap")),
                "Silenced in mid-flight by a scripted hot swap",
                &b,
                &bn,
                w,
            )?;
        }
        eprintln!("figures written to {}", dir.display());
    }
    writeln!(out, "\n{}", serde_json::to_string_pretty(&gs)?)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fly of `group` whose roll runs away at `roll_rate` and pitch at `pitch_rate` (deg per
    /// wingbeat) from the silencing at `at`.
    fn fly(group: &str, at: Option<f64>, pitch_rate: f64, roll_rate: f64) -> Fly {
        let wingbeat: Vec<f64> = (0..500).map(|i| i as f64).collect();
        let from = at.unwrap_or(1e9);
        let ramp = |r: f64| -> Vec<f64> {
            wingbeat
                .iter()
                .map(|w| if *w > from { r * (w - from) } else { 1.0 })
                .collect()
        };
        Fly {
            group: group.to_string(),
            silenced_at: at,
            pitch_error_deg: ramp(pitch_rate),
            roll_deg: ramp(roll_rate),
            yaw_deg: vec![0.0; 500],
            tilt_deg: ramp(pitch_rate.max(roll_rate)),
            height_m: vec![0.0; 500],
            forward_m: vec![0.0; 500],
            wingbeat,
            frequency_hz: 250.0,
            stayed_upright: at.is_none(),
        }
    }

    /// Every silenced circuit is a group of its own (the study lumped them together before),
    /// ordered control, silenced from the start, swaps; each group's loss times are counted
    /// from its silencing, per axis, and the axis lost first is the one that went first.
    #[test]
    fn each_silenced_circuit_is_its_own_group_with_per_axis_loss_times() {
        let flies = vec![
            fly("control (b1-reflex)", None, 0.0, 0.0),
            fly("silenced (b1-reflex-silenced)", Some(0.0), 1.0, 0.5),
            fly("silenced (b1-reflex-yaw-silenced)", Some(0.0), 0.25, 2.0),
            fly(
                "b1-reflex, silenced at wingbeat 250 (b1-reflex-silenced)",
                Some(250.0),
                2.0,
                1.0,
            ),
        ];
        let gs = groups(&flies);
        let names: Vec<&str> = gs.iter().map(|g| g.group.as_str()).collect();
        assert_eq!(
            names,
            [
                "control (b1-reflex)",
                "silenced (b1-reflex-silenced)",
                "silenced (b1-reflex-yaw-silenced)",
                "b1-reflex, silenced at wingbeat 250 (b1-reflex-silenced)",
            ]
        );
        assert_eq!(gs[0].lost_control_flies, 0);
        // Pitch at 1 deg/wingbeat is more than 30 from its start (1 deg) at wingbeat 32.
        assert_eq!(gs[1].lost_control_wingbeats.map(|l| l.0), Some(32.0));
        assert_eq!(gs[1].lost_roll.wingbeats.map(|l| l.0), Some(63.0));
        assert_eq!(gs[1].first_pitch_roll, (1, 0));
        assert_eq!(gs[2].first_pitch_roll, (0, 1));
        assert_eq!(gs[2].lost_roll.wingbeats.map(|l| l.0), Some(16.0));
        // The swap group counts from wingbeat 250, from where the fly was then.
        assert_eq!(gs[3].lost_control_wingbeats.map(|l| l.0), Some(16.0));
        assert!(gs[3].descent_before_after_m_s.is_some());
    }
}
