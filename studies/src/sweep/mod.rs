//! Studies: sweeps of many closed-loop flights (docs/design.md §7).
//!
//! A sweep file is TOML:
//!
//! ```toml
//! scenario = "default.toml"      # optional: the scenario every point starts from
//! [sweep]
//! name = "sensing-phase-diagram" # names the default output folder, runs/sweeps/<name>
//! repeats = 1                    # > 1: each point flown with sensors.seed = seed, seed+1, ...
//! [base]                         # overrides by dotted path, as `flyloop run --set`
//! run.wingbeats = 120
//! [[axis]]
//! path = "schedule.sensing_interval_wingbeats"
//! name = "Ts"                    # optional short name for labels and plots
//! linspace = [0.25, 4.0, 31]     # or: values = [0.5, 1.0, 2.0]
//! zip = "a"                      # optional: axes with the same zip group advance together
//! [plot]                         # optional: which figures the sweep draws
//! heatmap = [{ x = "Ts", y = "Td", metric = "rms_pitch_error_deg", boundary = "stayed_upright" }]
//! lines = ["Ts"]
//! pitch_curves = false
//! ```
//!
//! Axes form a full grid (the first axis varies slowest); axes that share a `zip` group take
//! their values in step and count as one axis of the grid. Points are numbered in that order,
//! and everything a sweep writes is ordered by point number, so results do not depend on how
//! many points ran at once, on which shard ran them, or on whether the sweep was resumed.
//!
//! Relative file paths in `scenario`, `[base]` and axis values are taken relative to the sweep
//! file's folder.
//!
//! Output level: each point flies at `output.level = "summary"` (`"series"` when the figures
//! ask for pitch curves, which are drawn from the points' time series) unless the sweep file
//! sets `output.level` (in `[base]`, on an axis, or `--set`); the points [`KeepRuns`] names
//! (`--keep-runs`) fly at `"full"`. The level never enters the results.

pub mod exec;
pub mod merge;
pub mod metrics;
pub mod parquet_out;
pub mod plots;
pub mod redraw;
pub mod results;
pub mod slurm;

use anyhow::{anyhow, bail, Context};
use flight::scenario::is_file_ref;
use protocol::scenario::OutputLevel;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Which points of a sweep write a whole run directory (`--keep-runs`).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum KeepRuns {
    /// None: every point at the sweep's level.
    #[default]
    None,
    /// Every point at `full`.
    All,
    /// The points with these labels (as in `sweep.json`) at `full`.
    Labels(Vec<String>),
}

impl KeepRuns {
    /// `all`, or labels separated by commas.
    pub fn parse(s: &str) -> KeepRuns {
        if s.trim() == "all" {
            return KeepRuns::All;
        }
        let labels: Vec<String> = s
            .split(',')
            .map(str::trim)
            .filter(|l| !l.is_empty())
            .map(String::from)
            .collect();
        if labels.is_empty() {
            KeepRuns::None
        } else {
            KeepRuns::Labels(labels)
        }
    }

    /// Whether the point labelled `label` keeps its whole run directory.
    pub fn keeps(&self, label: &str) -> bool {
        match self {
            KeepRuns::None => false,
            KeepRuns::All => true,
            KeepRuns::Labels(l) => l.iter().any(|x| x == label),
        }
    }
}

/// The `[sweep]` table.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct SweepSection {
    name: Option<String>,
    repeats: Option<u32>,
    description: Option<String>,
}

/// One `[[axis]]` as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct AxisSpec {
    path: String,
    name: Option<String>,
    values: Option<Vec<toml::Value>>,
    linspace: Option<(f64, f64, u32)>,
    zip: Option<String>,
}

/// A heatmap request: two axes (by name or path), a metric, and a boolean metric whose change
/// is drawn as the boundary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeatmapSpec {
    pub x: String,
    pub y: String,
    #[serde(default = "default_metric")]
    pub metric: String,
    #[serde(default = "default_boundary")]
    pub boundary: Option<String>,
    /// Colour scale limits; default: the data's range (RMS pitch: 0 to 45 degrees).
    #[serde(default)]
    pub vmin: Option<f64>,
    #[serde(default)]
    pub vmax: Option<f64>,
}

fn default_metric() -> String {
    "rms_pitch_error_deg".into()
}

fn default_boundary() -> Option<String> {
    Some("stayed_upright".into())
}

/// The `[plot]` table.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlotSpec {
    pub heatmap: Vec<HeatmapSpec>,
    /// Axes (by name or path) to draw the metrics against, one figure each.
    pub lines: Vec<String>,
    /// Pitch against wingbeats, one curve per point, from each point's `timeseries.csv`.
    pub pitch_curves: bool,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFileSpec {
    scenario: Option<String>,
    #[serde(default)]
    sweep: SweepSection,
    #[serde(default)]
    base: toml::Table,
    #[serde(default)]
    axis: Vec<AxisSpec>,
    plot: Option<PlotSpec>,
}

/// One axis, expanded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Axis {
    /// Dotted scenario path.
    pub path: String,
    /// Short name (labels, plots).
    pub name: String,
    pub values: Vec<toml::Value>,
    /// Axes with the same group advance together.
    pub group: usize,
}

/// One point of a sweep: its number, label and the value of every axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub index: usize,
    /// `<index>-<short label>`: the name of its run directory under `points/`.
    pub label: String,
    /// One value per axis, in axis order.
    pub values: Vec<toml::Value>,
}

/// What [`Sweep::load_with_problems`] found wrong with a sweep file: its axis paths and value
/// types, and the figures of its `[plot]`. Each entry names the file.
#[derive(Debug, Clone, Default)]
pub struct SweepProblems {
    pub paths: Vec<String>,
    pub plot: Vec<String>,
}

/// A sweep file, read and expanded.
#[derive(Debug, Clone)]
pub struct Sweep {
    pub name: String,
    pub origin: String,
    /// The folder relative paths are taken against.
    pub base_dir: PathBuf,
    pub scenario: Option<PathBuf>,
    /// `[base]` as `path=value` overrides, then any `--set` added by [`Sweep::add_sets`].
    pub base_sets: Vec<String>,
    /// How many of `base_sets` the sweep file's `[base]` wrote (the rest are `--set`s).
    pub file_sets: usize,
    pub axes: Vec<Axis>,
    pub points: Vec<Point>,
    pub plot: PlotSpec,
    /// The sweep file's text, copied into the output folder.
    pub text: String,
    /// The points flown at `output.level = "full"` ([`Sweep::with_keep_runs`]).
    pub keep: KeepRuns,
    /// The line of every dotted path of `text` (for the labels of `[base]`), found once for
    /// the text it was found in: every point's resolution names them, and parsing the sweep
    /// file again for each point cost more than a point's circuit.
    pub(crate) lines: std::sync::OnceLock<(String, std::collections::BTreeMap<String, usize>)>,
}

/// Whether a TOML file is a sweep file (it has `[[axis]]`).
pub fn is_sweep_file(path: &Path) -> bool {
    protocol::scenario::read_input_file(path)
        .ok()
        .and_then(|t| toml::from_str::<toml::Table>(&t).ok())
        .is_some_and(|t| t.contains_key("axis"))
}

/// Makes a relative file reference absolute against the sweep file's folder.
fn absolutize_value(base: &Path, v: &mut toml::Value) {
    if let toml::Value::String(s) = v {
        if is_file_ref(s) && !Path::new(s.as_str()).is_absolute() {
            *s = base.join(s.as_str()).to_string_lossy().into_owned();
        }
    }
}

/// Flattens a table into (dotted path, leaf value) pairs.
fn flatten(prefix: &str, t: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
    for (k, v) in t {
        let p = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(sub) => flatten(&p, sub, out),
            _ => out.push((p, v.clone())),
        }
    }
}

/// A value as `--set` text (TOML syntax).
fn set_text(path: &str, v: &toml::Value) -> String {
    format!("{path}={v}")
}

/// A value as a CSV field or a label: numbers in their shortest exact form, strings bare.
pub fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::Float(f) => format!("{f}"),
        toml::Value::Integer(i) => format!("{i}"),
        toml::Value::String(s) => s.clone(),
        toml::Value::Boolean(b) => format!("{b}"),
        other => other.to_string(),
    }
}

/// A value as a number, if it is one.
pub fn value_f64(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

/// Rounds to 12 significant digits, so that `linspace` gives 0.3, not 0.30000000000000004.
fn tidy(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    format!("{x:.11e}").parse().unwrap_or(x)
}

fn short_name(path: &str) -> String {
    let last = path.rsplit('.').next().unwrap_or(path);
    match last {
        "sensing_interval_wingbeats" => "Ts".into(),
        "delay_wingbeats" => "Td".into(),
        "wingbeats" => "wb".into(),
        "pitch_deg" => "pitch".into(),
        "roll_deg" => "roll".into(),
        "file" => "circuit".into(),
        other => other.into(),
    }
}

fn label_part(v: &toml::Value) -> String {
    let s = match v {
        toml::Value::String(s) => Path::new(s)
            .file_stem()
            .map(|x| x.to_string_lossy().into_owned())
            .unwrap_or_else(|| s.clone()),
        other => value_text(other),
    };
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The `scenario` file every point starts from (at the top or inside `[base]`), resolved
/// against `base_dir` and checked to exist.
fn scenario_file(
    spec: &mut SweepFileSpec,
    origin: &str,
    base_dir: &Path,
) -> anyhow::Result<Option<PathBuf>> {
    // `scenario` may sit at the top or inside [base].
    let in_base = spec.base.remove("scenario");
    let scenario = match (spec.scenario.take(), in_base) {
        (Some(_), Some(_)) => {
            bail!(
                "sweep file {origin}: `scenario` is given both at the top and in [base]: keep one"
            )
        }
        (Some(s), None) => Some(s),
        (None, Some(toml::Value::String(s))) => Some(s),
        (None, Some(v)) => {
            bail!("sweep file {origin}: base.scenario = {v}: must be a file path")
        }
        (None, None) => None,
    };
    let scenario = scenario.map(|s| {
        let p = PathBuf::from(&s);
        if p.is_absolute() {
            p
        } else {
            base_dir.join(p)
        }
    });
    if let Some(s) = &scenario {
        if !s.is_file() {
            bail!(
                "sweep file {origin}: scenario = {:?}: no such file",
                s.display()
            );
        }
    }
    Ok(scenario)
}

/// Axis `i` of the file with its values (`values` or `linspace`, file paths made absolute) and
/// its zip group (a new group unless it shares a `zip` name).
fn expand_axis(
    i: usize,
    a: &AxisSpec,
    origin: &str,
    base_dir: &Path,
    axes: &[Axis],
    groups: &mut Vec<String>,
) -> anyhow::Result<Axis> {
    let where_ = format!("sweep file {origin}: axis {} ({})", i + 1, a.path);
    let mut values = match (&a.values, a.linspace) {
        (Some(_), Some(_)) => {
            bail!("{where_}: give either `values` or `linspace`, not both")
        }
        (None, None) => {
            bail!("{where_}: no values: give `values = [...]` or `linspace = [start, stop, n]`")
        }
        (Some(v), None) => v.clone(),
        (None, Some((a0, a1, n))) => {
            if n == 0 || !a0.is_finite() || !a1.is_finite() {
                bail!("{where_}: linspace = [{a0}, {a1}, {n}]: start and stop must be finite numbers and n at least 1");
            }
            if n == 1 {
                vec![toml::Value::Float(a0)]
            } else {
                (0..n)
                    .map(|k| {
                        let t = k as f64 / (n - 1) as f64;
                        toml::Value::Float(tidy(a0 + (a1 - a0) * t))
                    })
                    .collect()
            }
        }
    };
    if values.is_empty() {
        bail!("{where_}: values is empty: give at least one value");
    }
    for v in values.iter_mut() {
        absolutize_value(base_dir, v);
    }
    if axes.iter().any(|x: &Axis| x.path == a.path) {
        bail!("{where_}: the path appears on two axes");
    }
    let group = match &a.zip {
        Some(g) => match groups.iter().position(|x| x == g) {
            Some(k) => k,
            None => {
                groups.push(g.clone());
                groups.len() - 1
            }
        },
        None => {
            groups.push(format!("\u{0}axis{i}"));
            groups.len() - 1
        }
    };
    Ok(Axis {
        path: a.path.clone(),
        name: a.name.clone().unwrap_or_else(|| short_name(&a.path)),
        values,
        group,
    })
}

/// `sweep.repeats > 1`: one more axis, `sensors.seed` from the base's seed up.
fn add_repeats(
    spec: &SweepFileSpec,
    origin: &str,
    axes: &mut Vec<Axis>,
    groups: &mut Vec<String>,
) -> anyhow::Result<()> {
    let repeats = spec.sweep.repeats.unwrap_or(1);
    if repeats == 0 || repeats > 10_000 {
        bail!("sweep file {origin}: sweep.repeats = {repeats}: allowed 1 to 10000");
    }
    if repeats > 1 {
        if axes.iter().any(|a| a.path == "sensors.seed") {
            bail!("sweep file {origin}: sweep.repeats and an axis on sensors.seed both set the seed: keep one");
        }
        let seed0 = spec
            .base
            .get("sensors")
            .and_then(|s| s.get("seed"))
            .and_then(|s| s.as_integer())
            .unwrap_or(0);
        axes.push(Axis {
            path: "sensors.seed".into(),
            name: "seed".into(),
            values: (0..repeats as i64)
                .map(|r| toml::Value::Integer(seed0 + r))
                .collect(),
            group: groups.len(),
        });
        groups.push("\u{0}repeats".into());
    }
    Ok(())
}

/// Each axis's name heads its column of `results.csv`: not a fixed column's name, not empty,
/// no CSV specials, no two alike.
fn check_axis_names(axes: &[Axis], origin: &str) -> anyhow::Result<()> {
    let mut names = std::collections::BTreeSet::new();
    for a in axes {
        // The name heads the axis's column of results.csv.
        let reserved = ["point", "label", "status", "error"]
            .into_iter()
            .chain(metrics::METRICS.iter().map(|m| m.name))
            .any(|r| r == a.name);
        if reserved || a.name.is_empty() || a.name.contains([',', '"', '\n', '\r']) {
            bail!(
                "sweep file {origin}: axis {}: name = {:?}: a column of results.csv has that name, or it is empty or holds a comma, quote or line break: choose another",
                a.path,
                a.name
            );
        }
        if !names.insert(a.name.clone()) {
            bail!(
                "sweep file {origin}: two axes are named {:?}: give them distinct `name`s",
                a.name
            );
        }
    }
    Ok(())
}

/// The number of values of each zip group; zipped axes must be equally long.
fn zip_group_lengths(axes: &[Axis], groups: usize, origin: &str) -> anyhow::Result<Vec<usize>> {
    // Zipped axes must be equally long.
    let mut group_len = vec![0usize; groups];
    for a in axes {
        let g = &mut group_len[a.group];
        if *g != 0 && *g != a.values.len() {
            bail!(
                "sweep file {origin}: axis {} has {} values but the other axes of its zip group have {}: zipped axes need equal lengths",
                a.path,
                a.values.len(),
                g
            );
        }
        *g = a.values.len();
    }
    Ok(group_len)
}

/// The points of the grid, numbered with the first group slowest, with their labels.
fn grid_points(axes: &[Axis], group_len: &[usize]) -> Vec<Point> {
    let total: usize = group_len.iter().product();
    let groups = group_len.len();
    let width = total.saturating_sub(1).to_string().len().max(4);
    let mut points = Vec::with_capacity(total);
    for index in 0..total {
        // Mixed-radix digits, first group slowest.
        let mut rest = index;
        let mut digit = vec![0usize; groups];
        for g in (0..groups).rev() {
            digit[g] = rest % group_len[g];
            rest /= group_len[g];
        }
        let values: Vec<toml::Value> = axes
            .iter()
            .map(|a| a.values[digit[a.group]].clone())
            .collect();
        let mut label: String = format!("{index:0width$}-");
        let parts: Vec<String> = axes
            .iter()
            .zip(&values)
            .map(|(a, v)| format!("{}{}", a.name, label_part(v)))
            .collect();
        let mut short = parts.join("-");
        if short.len() > 80 {
            short.truncate(80);
        }
        label.push_str(&short);
        points.push(Point {
            index,
            label,
            values,
        });
    }
    points
}

impl Sweep {
    /// Where the sweep writes unless told: `runs/sweeps/<name>`, under runs/ with the runs
    /// themselves; no time stamp, so a rerun resumes.
    pub fn default_out(&self) -> PathBuf {
        PathBuf::from("runs").join("sweeps").join(&self.name)
    }

    /// Reads and expands a sweep file (before the checks of its paths and figures); errors name
    /// the file, the field and what is allowed.
    fn read(path: &Path) -> anyhow::Result<Sweep> {
        let text = protocol::scenario::read_input_file(path)
            .with_context(|| format!("cannot read sweep file {}", path.display()))?;
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let dir = if dir.as_os_str().is_empty() {
            std::env::current_dir()?
        } else {
            dir
        };
        Self::expand(&text, &path.display().to_string(), &dir)
    }

    /// [`Sweep::load`] from text; `base_dir` resolves relative paths.
    pub fn from_text(text: &str, origin: &str, base_dir: &Path) -> anyhow::Result<Sweep> {
        Sweep::expand(text, origin, base_dir)?.refuse_problems()
    }

    /// Parses and expands a sweep file's text (its axes and points), before the checks of its
    /// paths and figures.
    fn expand(text: &str, origin: &str, base_dir: &Path) -> anyhow::Result<Sweep> {
        let mut spec: SweepFileSpec =
            toml::from_str(text).map_err(|e| anyhow!("sweep file {origin}: {e}"))?;
        if spec.axis.is_empty() {
            bail!("sweep file {origin}: no [[axis]]: a sweep needs at least one axis");
        }
        let scenario = scenario_file(&mut spec, origin, base_dir)?;
        let mut base = Vec::new();
        flatten("", &spec.base, &mut base);
        let mut base_sets = Vec::new();
        for (p, mut v) in base {
            absolutize_value(base_dir, &mut v);
            base_sets.push(set_text(&p, &v));
        }

        let mut groups: Vec<String> = Vec::new();
        let mut axes = Vec::new();
        for (i, a) in spec.axis.iter().enumerate() {
            let axis = expand_axis(i, a, origin, base_dir, &axes, &mut groups)?;
            axes.push(axis);
        }
        add_repeats(&spec, origin, &mut axes, &mut groups)?;
        check_axis_names(&axes, origin)?;
        let group_len = zip_group_lengths(&axes, groups.len(), origin)?;
        let total: usize = group_len.iter().product();
        if total > 1_000_000 {
            bail!("sweep file {origin}: {total} points: at most 1000000");
        }
        let name = spec.sweep.name.clone().unwrap_or_else(|| "sweep".into());
        if name.is_empty() || name.contains('/') {
            bail!("sweep file {origin}: sweep.name = {name:?}: a non-empty name without '/'");
        }
        let _ = &spec.sweep.description;
        let points = grid_points(&axes, &group_len);
        let sweep = Sweep {
            name,
            origin: origin.to_string(),
            base_dir: base_dir.to_path_buf(),
            scenario,
            file_sets: base_sets.len(),
            base_sets,
            axes,
            points,
            plot: spec.plot.clone().unwrap_or_default(),
            text: text.to_string(),
            keep: KeepRuns::None,
            lines: Default::default(),
        };
        Ok(sweep)
    }

    /// Reads a sweep file and checks every axis path and value type and every figure its
    /// `[plot]` asks for, refusing it with every problem found (before anything is flown).
    pub fn load(path: &Path) -> anyhow::Result<Sweep> {
        Sweep::read(path)?.refuse_problems()
    }

    /// The sweep if its paths and figures have no problem, else every problem.
    fn refuse_problems(self) -> anyhow::Result<Sweep> {
        let all: Vec<String> = self
            .check_paths()
            .into_iter()
            .chain(self.check_plot())
            .collect();
        match all.len() {
            0 => Ok(self),
            1 => bail!("{}", all[0]),
            n => bail!(
                "sweep file {}: {n} problems:\n  {}",
                self.origin,
                all.join("\n").replace('\n', "\n  ")
            ),
        }
    }

    /// [`Sweep::load`], returning the problems of its paths and of its `[plot]` beside the
    /// sweep instead of refusing it (for `flyloop validate`, which also checks every point).
    /// A file that cannot be read or whose axes cannot be expanded is refused at once.
    pub fn load_with_problems(path: &Path) -> anyhow::Result<(Sweep, SweepProblems)> {
        let sweep = Sweep::read(path)?;
        let problems = SweepProblems {
            paths: sweep.check_paths(),
            plot: sweep.check_plot(),
        };
        Ok((sweep, problems))
    }

    /// Checks that every axis path is a scenario field and every axis value has its type and
    /// lies in its field's allowed range (each bad value its own problem, so a sweep lists them
    /// all before anything is flown). `[base]` is checked for names and types only: a point
    /// that fails for another reason (a circuit file that does not exist, a combination the
    /// flight refuses) is a failed point, not a failed sweep.
    fn check_paths(&self) -> Vec<String> {
        match self.path_problems() {
            Ok(found) => found,
            Err(e) => vec![format!("{e:#}")],
        }
    }

    /// The problems of [`Sweep::check_paths`]: `[base]` and every axis value (each axis's
    /// values all checked, every axis); an error when the starting scenario cannot be read.
    fn path_problems(&self) -> anyhow::Result<Vec<String>> {
        let (start_name, start_text) = match &self.scenario {
            Some(p) => (
                p.display().to_string(),
                protocol::scenario::read_input_file(p)
                    .with_context(|| format!("cannot read scenario {}", p.display()))?,
            ),
            None => (
                "embedded default".to_string(),
                flight::scenario::DEFAULT_SCENARIO.to_string(),
            ),
        };
        let start = toml::from_str::<toml::Table>(&start_text)
            .map_err(|e| anyhow!("scenario {start_name}: {e}"))?;
        let mut t = start.clone();
        for s in &self.base_sets {
            let (k, v) = flight::scenario::parse_set(s)?;
            flight::scenario::set_dotted(&mut t, &k, &v)
                .with_context(|| format!("sweep file {}: [base] {k}", self.origin))?;
        }
        let mut found = Vec::new();
        // Types and names only here; the axis values' ranges below.
        let problems = flight::settings::check_table(&t, false);
        if !problems.is_empty() {
            let mut origin = flight::settings::Origin::file(&start_name, &start_text);
            for (k, label) in self.labelled_base_sets() {
                origin.add_override(&k, label);
            }
            found.push(origin.report(&problems));
        }
        for (i, a) in self.axes.iter().enumerate() {
            for v in &a.values {
                let mut u = t.clone();
                if let Err(e) = flight::scenario::set_dotted(&mut u, &a.path, &v.to_string()) {
                    found.push(format!(
                        "sweep file {}: axis {} ({}): {e:#}",
                        self.origin,
                        i + 1,
                        a.path
                    ));
                    continue;
                }
                if let Some(p) = flight::settings::check_table(&u, true)
                    .into_iter()
                    .find(|p| {
                        p.path == a.path
                            || p.path.starts_with(&format!("{}.", a.path))
                            // An axis on a list of tables (`swap`): its entries' fields.
                            || p.path.starts_with(&format!("{}[", a.path))
                            || a.path.starts_with(&format!("{}.", p.path))
                    })
                {
                    found.push(format!(
                        "sweep file {}: axis {} ({}) = {}: {}",
                        self.origin,
                        i + 1,
                        a.path,
                        flight::settings::shown(v),
                        p.text()
                    ));
                }
            }
        }
        Ok(found)
    }

    /// `[base]` (and `--set` overrides added to it) as `(path=value, where it was written)`.
    fn labelled_base_sets(&self) -> Vec<(String, String)> {
        let kept = self.lines.get_or_init(|| {
            (
                self.text.clone(),
                flight::settings::line_map(&self.text, ""),
            )
        });
        // `text` is public: a changed text is mapped afresh.
        let fresh;
        let lines = if kept.0 == self.text {
            &kept.1
        } else {
            fresh = flight::settings::line_map(&self.text, "");
            &fresh
        };
        self.base_sets
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let k = s.split_once('=').map(|(k, _)| k.trim()).unwrap_or(s);
                let line = lines
                    .get(&format!("base.{k}"))
                    .filter(|_| i < self.file_sets);
                let label = match line {
                    Some(l) => format!("sweep file {}:{l}: [base] {k}", self.origin),
                    None => format!("--set {s}"),
                };
                (k.to_string(), label)
            })
            .collect()
    }

    /// Adds `--set` overrides after `[base]` (for every point). One that makes a point fail is
    /// refused here, naming the `--set`, before anything is flown or written: a rerun with a
    /// bad `--set` would otherwise rewrite a finished sweep's results with every point failed.
    pub fn add_sets(&mut self, sets: &[String]) -> anyhow::Result<()> {
        for s in sets {
            flight::scenario::parse_set(s)?;
            self.base_sets.push(s.clone());
        }
        if sets.is_empty() {
            return Ok(());
        }
        for p in &self.points {
            if let Err(e) = self.resolve(p) {
                let msg = format!("{e:#}");
                if sets.iter().any(|s| msg.contains(&format!("--set {s}"))) {
                    bail!(
                        "sweep file {}: point {}: {msg}\nthe --set is refused for the whole sweep: nothing was flown or written",
                        self.origin,
                        p.label
                    );
                }
            }
        }
        Ok(())
    }

    /// Every problem of the figures `[plot]` asks for: what drawing them after the flights
    /// would refuse (an axis that is not one, a heatmap over an axis of words or over two
    /// axes that advance together, an unknown metric, colour limits that are not a range),
    /// checked before anything is flown.
    fn check_plot(&self) -> Vec<String> {
        let mut found = Vec::new();
        let origin = &self.origin;
        let metric_names = metrics::names;
        let known = |m: &str| metrics::find(m).is_some();
        let numeric = |what: &str, i: usize, found: &mut Vec<String>| {
            let a = &self.axes[i];
            if a.values.iter().any(|v| value_f64(v).is_none()) {
                found.push(format!(
                    "sweep file {origin}: {what}: axis {} ({}) has values that are not numbers; allowed: an axis of numbers",
                    a.name, a.path
                ));
            }
        };
        for (k, h) in self.plot.heatmap.iter().enumerate() {
            let what = format!("plot.heatmap[{k}]");
            let mut ends = Vec::new();
            for (end, n) in [("x", &h.x), ("y", &h.y)] {
                match self.axis_by_name(n) {
                    Ok(i) => {
                        numeric(&format!("{what}.{end} = {n:?}"), i, &mut found);
                        ends.push(i);
                    }
                    Err(e) => found.push(format!("sweep file {origin}: {what}.{end}: {e}")),
                }
            }
            if let [x, y] = ends[..] {
                if x == y {
                    found.push(format!(
                        "sweep file {origin}: {what}: x and y are the same axis ({}); allowed: two different axes",
                        h.x
                    ));
                } else if self.axes[x].group == self.axes[y].group {
                    found.push(format!(
                        "sweep file {origin}: {what}: axes {} and {} advance together (one zip group), so only the diagonal would have values; allowed: two axes of different zip groups",
                        self.axes[x].name, self.axes[y].name
                    ));
                }
            }
            if !known(&h.metric) {
                found.push(format!(
                    "sweep file {origin}: {what}.metric = {:?}: allowed {}",
                    h.metric,
                    metric_names()
                ));
            }
            if let Some(b) = h.boundary.as_deref().filter(|b| !known(b)) {
                found.push(format!(
                    "sweep file {origin}: {what}.boundary = {b:?}: allowed {}",
                    metric_names()
                ));
            }
            let limits = [("vmin", h.vmin), ("vmax", h.vmax)];
            for (n, v) in limits {
                if let Some(v) = v.filter(|v| !v.is_finite()) {
                    found.push(format!(
                        "sweep file {origin}: {what}.{n} = {v}: allowed a finite number"
                    ));
                }
            }
            if let (Some(lo), Some(hi)) = (h.vmin, h.vmax) {
                if lo >= hi {
                    found.push(format!(
                        "sweep file {origin}: {what}: vmin = {lo} is not below vmax = {hi}; allowed: vmin < vmax"
                    ));
                }
            }
        }
        for (k, l) in self.plot.lines.iter().enumerate() {
            match self.axis_by_name(l) {
                Ok(i) => numeric(&format!("plot.lines[{k}] = {l:?}"), i, &mut found),
                Err(e) => found.push(format!("sweep file {origin}: plot.lines[{k}]: {e}")),
            }
        }
        found
    }

    /// An axis by its short name or its path.
    pub fn axis_by_name(&self, n: &str) -> anyhow::Result<usize> {
        axis_index(&self.axes, n)
    }

    /// The `--set` overrides of a point: `[base]`, then its axis values.
    pub fn point_sets(&self, p: &Point) -> Vec<String> {
        let mut sets = self.base_sets.clone();
        for (a, v) in self.axes.iter().zip(&p.values) {
            sets.push(set_text(&a.path, v));
        }
        sets
    }

    /// Resolves a point into the scenario its run will fly.
    pub fn resolve(&self, p: &Point) -> anyhow::Result<flight::scenario::Resolved> {
        // The sweep's level first, so that the sweep file's own `output.level` overrides it.
        let mut sets: Vec<(String, String)> = vec![(
            format!("output.level=\"{}\"", self.default_level().name()),
            "the sweep's output level".to_string(),
        )];
        sets.extend(
            self.labelled_base_sets()
                .into_iter()
                .zip(&self.base_sets)
                .map(|((_, label), s)| (s.clone(), label)),
        );
        for (i, (a, v)) in self.axes.iter().zip(&p.values).enumerate() {
            let s = set_text(&a.path, v);
            sets.push((
                s.clone(),
                format!(
                    "sweep file {}: axis {} ({}) = {}",
                    self.origin,
                    i + 1,
                    a.path,
                    flight::settings::shown(v)
                ),
            ));
        }
        if self.keep.keeps(&p.label) {
            sets.push((
                format!("output.level=\"{}\"", OutputLevel::Full.name()),
                format!("--keep-runs {}", p.label),
            ));
        }
        flight::scenario::load_labelled(self.scenario.as_deref(), &sets)
    }

    /// The level of a point that neither the sweep file nor `--keep-runs` sets: `summary`, or
    /// `series` when the figures draw pitch curves (from the points' `timeseries.csv`).
    pub fn default_level(&self) -> OutputLevel {
        if self.plot_or_default().pitch_curves {
            OutputLevel::Series
        } else {
            OutputLevel::Summary
        }
    }

    /// The sweep with the points `keep` names flown at `full`; a label that is no point of the
    /// sweep is refused, naming a few that are.
    pub fn with_keep_runs(&self, keep: &KeepRuns) -> anyhow::Result<Sweep> {
        if let KeepRuns::Labels(labels) = keep {
            for l in labels {
                if !self.points.iter().any(|p| &p.label == l) {
                    let some: Vec<&str> = self
                        .points
                        .iter()
                        .take(4)
                        .map(|p| p.label.as_str())
                        .collect();
                    bail!(
                        "--keep-runs {l:?}: no point of sweep {} has that label; labels are as in sweep.json, for instance {}{} (or `all`)",
                        self.name,
                        some.join(", "),
                        if self.points.len() > some.len() { ", ..." } else { "" }
                    );
                }
            }
        }
        Ok(Sweep {
            keep: keep.clone(),
            ..self.clone()
        })
    }

    /// The figures to draw: the `[plot]` table, or defaults from the axes (two numeric axes
    /// or more: the heatmap of the first two; one: lines).
    pub fn plot_or_default(&self) -> PlotSpec {
        default_plot(&self.plot, &self.axes)
    }
}

/// `flyloop validate` of a sweep file (the command and the Python package): the sweep as
/// `flyloop sweep` reads it (with `sets` added), then every point's resolved scenario (a point
/// `run` would fail is refused here, with the same message) and every figure its `[plot]`
/// asks for, reporting every problem in one pass. Returns what the command prints after the
/// file's name for a good sweep.
pub fn validate(file: &Path, sets: &[String]) -> anyhow::Result<String> {
    let (mut sweep, problems) = Sweep::load_with_problems(file)?;
    flight::scenario::refuse_repeated_sets(sets.iter().map(String::as_str))?;
    sweep.add_sets(sets)?;
    let mut failed = Vec::new();
    // A point is resolved only when the paths and types are right (else every point would
    // repeat the same problem).
    if problems.paths.is_empty() {
        for p in &sweep.points {
            if let Err(e) = sweep.resolve(p) {
                failed.push(format!("point {}: {e:#}", p.label).replace('\n', "\n    "));
            }
        }
    }
    let n = sweep.points.len();
    if failed.is_empty() && problems.paths.is_empty() && problems.plot.is_empty() {
        return Ok(format!(
            "sweep OK: {n} points, every point's scenario resolved and checked, and its figures"
        ));
    }
    let mut report: Vec<String> = problems
        .paths
        .iter()
        .chain(&problems.plot)
        .map(|p| p.replace('\n', "\n    "))
        .collect();
    if !failed.is_empty() {
        const SHOWN: usize = 20;
        let more = if failed.len() > SHOWN {
            format!("\n    ... and {} more", failed.len() - SHOWN)
        } else {
            String::new()
        };
        report.push(format!(
            "{} of {n} points would fail:\n    {}{more}",
            failed.len(),
            failed[..failed.len().min(SHOWN)].join("\n    ")
        ));
    }
    bail!(
        "sweep file {}: {} problem{}:\n  {}",
        file.display(),
        report.len(),
        if report.len() == 1 { "" } else { "s" },
        report.join("\n  ")
    )
}

/// An axis of `axes` by short name or path.
pub fn axis_index(axes: &[Axis], n: &str) -> anyhow::Result<usize> {
    axes.iter()
        .position(|a| a.name == n || a.path == n)
        .ok_or_else(|| {
            anyhow!(
                "no axis {n:?}: the axes are {}",
                axes.iter()
                    .map(|a| format!("{} ({})", a.name, a.path))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })
}

/// The `[plot]` table if it asks for anything, else figures chosen from the axes: a heatmap
/// over the first two axes of numbers that do not advance together, and the metrics against
/// the first axis of numbers.
pub fn default_plot(plot: &PlotSpec, axes: &[Axis]) -> PlotSpec {
    if !plot.heatmap.is_empty() || !plot.lines.is_empty() || plot.pitch_curves {
        return plot.clone();
    }
    let numeric: Vec<&Axis> = axes
        .iter()
        .filter(|a| a.path != "sensors.seed" && a.values.iter().all(|v| value_f64(v).is_some()))
        .collect();
    let mut p = PlotSpec::default();
    // A heatmap needs two axes that vary apart: two of one zip group advance together, and
    // a grid of them would show only its diagonal, every other cell empty.
    let second = numeric.iter().skip(1).find(|a| a.group != numeric[0].group);
    if let (Some(first), Some(second)) = (numeric.first(), second) {
        p.heatmap.push(HeatmapSpec {
            x: first.name.clone(),
            y: second.name.clone(),
            metric: default_metric(),
            boundary: default_boundary(),
            vmin: None,
            vmax: None,
        });
    }
    if let Some(a) = numeric.first() {
        p.lines.push(a.name.clone());
    }
    p
}

/// A slice of a sweep: points whose index is `i` modulo `n` (interleaved, so that every shard
/// gets a like share of the cheap and the expensive corners of a grid).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// Parses `I/N` (0 <= I < N).
    pub fn parse(s: &str) -> anyhow::Result<Shard> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| anyhow!("--shard {s:?}: expected I/N, e.g. 0/4"))?;
        let index: usize = i
            .trim()
            .parse()
            .map_err(|_| anyhow!("--shard {s:?}: I must be a whole number"))?;
        let count: usize = n
            .trim()
            .parse()
            .map_err(|_| anyhow!("--shard {s:?}: N must be a whole number"))?;
        if count == 0 || index >= count {
            bail!("--shard {s:?}: allowed 0 <= I < N, N at least 1");
        }
        Ok(Shard { index, count })
    }

    /// The shard of this Slurm array task, if running inside one: task ids counted from
    /// `SLURM_ARRAY_TASK_MIN`, out of `SLURM_ARRAY_TASK_COUNT`.
    pub fn from_slurm_env() -> anyhow::Result<Option<Shard>> {
        let get = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
        let (Some(id), Some(count)) = (get("SLURM_ARRAY_TASK_ID"), get("SLURM_ARRAY_TASK_COUNT"))
        else {
            return Ok(None);
        };
        let num = |k: &str, v: &str| -> anyhow::Result<usize> {
            v.parse()
                .map_err(|_| anyhow!("{k}={v:?}: expected a whole number"))
        };
        let id = num("SLURM_ARRAY_TASK_ID", &id)?;
        let count = num("SLURM_ARRAY_TASK_COUNT", &count)?;
        let min = match get("SLURM_ARRAY_TASK_MIN") {
            Some(m) => num("SLURM_ARRAY_TASK_MIN", &m)?,
            None => 0,
        };
        if count == 0 || id < min || id - min >= count {
            bail!(
                "Slurm array task {id} (min {min}) out of {count} tasks: flyloop needs a contiguous array such as --array=0-{}",
                count.max(1) - 1
            );
        }
        Ok(Some(Shard {
            index: id - min,
            count,
        }))
    }

    pub fn contains(&self, point: usize) -> bool {
        point % self.count == self.index
    }

    /// The tag of this shard's result files: `shard-I-of-N`.
    pub fn tag(&self) -> String {
        format!("shard-{}-of-{}", self.index, self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GRID: &str = r#"
[sweep]
name = "t"
[base]
run.wingbeats = 20
[[axis]]
path = "schedule.sensing_interval_wingbeats"
linspace = [0.5, 1.0, 3]
[[axis]]
path = "schedule.delay_wingbeats"
values = [0.0, 1.5]
"#;

    #[test]
    fn a_grid_has_every_combination_first_axis_slowest() {
        let s = Sweep::from_text(GRID, "grid", Path::new(".")).unwrap();
        assert_eq!(s.points.len(), 6);
        assert_eq!(s.points[1].label, "0001-Ts0.5-Td1.5");
        assert_eq!(s.points[2].values[0].as_float(), Some(0.75));
        assert_eq!(s.base_sets, vec!["run.wingbeats=20".to_string()]);
    }

    #[test]
    fn zipped_axes_advance_together_and_repeats_vary_the_seed() {
        let text = r#"
[sweep]
repeats = 2
[[axis]]
path = "schedule.sensing_interval_wingbeats"
values = [0.5, 1.0]
zip = "a"
[[axis]]
path = "schedule.delay_wingbeats"
values = [0.0, 1.0]
zip = "a"
"#;
        let s = Sweep::from_text(text, "zip", Path::new(".")).unwrap();
        assert_eq!(s.points.len(), 4);
        assert_eq!(s.points[3].label, "0003-Ts1-Td1-seed1");
    }

    #[test]
    fn unknown_paths_and_bad_shapes_are_refused_naming_the_axis() {
        let e = Sweep::from_text(
            &GRID.replace("delay_wingbeats", "delay_wingbeat"),
            "f.toml",
            Path::new("."),
        )
        .unwrap_err();
        let m = format!("{e:#}");
        assert!(
            m.contains("f.toml") && m.contains("axis 2") && m.contains("delay_wingbeat"),
            "{m}"
        );
        let e = Sweep::from_text(
            &GRID.replace("linspace = [0.5, 1.0, 3]", "values = []"),
            "f.toml",
            Path::new("."),
        )
        .unwrap_err();
        assert!(format!("{e:#}").contains("at least one value"));
    }

    #[test]
    fn shards_are_disjoint_and_cover_the_grid() {
        let n = 5;
        for p in 0..23 {
            let owners = (0..n)
                .filter(|&i| Shard { index: i, count: n }.contains(p))
                .count();
            assert_eq!(owners, 1);
        }
        assert!(Shard::parse("3/3").is_err());
        assert_eq!(Shard::parse("1/3").unwrap(), Shard { index: 1, count: 3 });
    }

    /// A sweep axis on `swap` gives each point its own scripted swaps (the MNb1 silencing
    /// study's swap-at-250 group), checked like a scenario's: a swap outside the run fails
    /// that point naming the field, a swap of the wrong shape fails the sweep naming the axis.
    #[test]
    fn an_axis_on_swap_gives_each_point_its_scripted_swaps() {
        let text = r#"
[base]
run.wingbeats = 20
[[axis]]
path = "swap"
values = [[], [{ at_wingbeat = 10, circuit = "pid-pitch", inherit_state = true }], [{ at_wingbeat = 30, circuit = "pid-pitch" }]]
"#;
        let s = Sweep::from_text(text, "swaps.toml", Path::new(".")).unwrap();
        assert_eq!(s.points.len(), 3);
        assert!(s.resolve(&s.points[0]).unwrap().scenario.swap.is_empty());
        let r = s.resolve(&s.points[1]).unwrap();
        assert_eq!(r.scenario.swap.len(), 1);
        assert_eq!(r.scenario.swap[0].at_wingbeat, 10);
        assert!(r.scenario.swap[0].inherit_state);
        let e = format!("{:#}", s.resolve(&s.points[2]).unwrap_err());
        assert!(
            e.contains("swap[0].at_wingbeat") && e.contains("allowed"),
            "{e}"
        );
        let bad = text.replace("at_wingbeat = 10", "at_wingbeat = \"ten\"");
        let e = format!(
            "{:#}",
            Sweep::from_text(&bad, "swaps.toml", Path::new(".")).unwrap_err()
        );
        assert!(e.contains("swaps.toml") && e.contains("swap"), "{e}");
    }

    #[test]
    fn linspace_values_are_tidy() {
        assert_eq!(tidy(0.1 + 0.2), 0.3);
        assert_eq!(tidy(0.375), 0.375);
    }
}
