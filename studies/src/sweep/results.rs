//! The results table of a sweep: its columns (`results.csv`, described by
//! `results.columns.json`), its rows, the record of the sweep beside it (`sweep.json`) and its
//! reading back. Execution writes it, merge joins shards of it, and the figures read it; none of
//! them needs another.

use super::{Axis, PlotSpec, Point, Sweep};
use anyhow::{anyhow, Context};
use serde::{Deserialize, Serialize};
use std::path::Path;

use super::metrics::METRICS;

/// What `sweep.json` records: enough to plot and merge without the sweep file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepRecord {
    pub name: String,
    pub origin: String,
    pub axes: Vec<Axis>,
    pub points: Vec<Point>,
    pub plot: PlotSpec,
}

impl SweepRecord {
    pub fn of(s: &Sweep) -> Self {
        SweepRecord {
            name: s.name.clone(),
            origin: s.origin.clone(),
            axes: s.axes.clone(),
            points: s.points.clone(),
            plot: s.plot.clone(),
        }
    }

    pub fn read(dir: &Path) -> anyhow::Result<Self> {
        let p = dir.join("sweep.json");
        let text = std::fs::read_to_string(&p).with_context(|| {
            format!(
                "{}: no sweep.json: not the output folder of a sweep",
                dir.display()
            )
        })?;
        serde_json::from_str(&text).with_context(|| format!("{} is damaged", p.display()))
    }
}

/// One line, for a CSV field: no commas, quotes or line breaks (the full text is in the point's
/// `error.txt`).
fn csv_clean(s: &str) -> String {
    s.chars()
        .map(|c| match c {
            ',' => ';',
            '"' => '\'',
            '\n' | '\r' => ' ',
            c => c,
        })
        .collect()
}

/// One row of `results.csv`: the point, its axis values, and the metrics of its summary
/// (`Ok`) or why it failed (`Err`).
pub fn results_row(p: &Point, outcome: Result<&serde_json::Value, &String>) -> String {
    let mut r = vec![p.index.to_string(), p.label.clone()];
    r.extend(p.values.iter().map(|v| csv_clean(&super::value_text(v))));
    match outcome {
        Ok(summary) => {
            r.push("ok".into());
            r.push(String::new());
            r.extend(super::metrics::cells(summary).0);
        }
        Err(error) => {
            r.push("failed".into());
            r.push(csv_clean(error));
            r.extend(METRICS.iter().map(|_| String::new()));
        }
    }
    r.join(",")
}

/// The header of `results.csv`: each axis column is headed by the axis's name (`Ts`, as in
/// the sweep file and `flyloop plot --heatmap Ts,Td`); `results.columns.json` gives its path.
pub fn results_header(axes: &[Axis]) -> String {
    let mut h = vec!["point".to_string(), "label".to_string()];
    h.extend(axes.iter().map(|a| a.name.clone()));
    h.push("status".into());
    h.push("error".into());
    h.extend(METRICS.iter().map(|m| m.name.to_string()));
    h.join(",")
}

/// The header older versions wrote (axis columns by dotted path); merge still reads it.
pub fn legacy_results_header(axes: &[Axis]) -> String {
    let mut h = vec!["point".to_string(), "label".to_string()];
    h.extend(axes.iter().map(|a| a.path.clone()));
    h.push("status".into());
    h.push("error".into());
    h.extend(METRICS.iter().map(|m| m.name.to_string()));
    h.join(",")
}

/// `results.columns.json`: what each column of `results.csv` holds (axes with their scenario
/// path and values' unit, metrics with their meaning, unit and the rule they are computed by),
/// in column order.
pub fn results_columns(axes: &[Axis]) -> String {
    use serde_json::json;
    let mut cols = vec![
        json!({"column": "point", "what": "point number (row order)"}),
        json!({"column": "label", "what": "the point's run directory under points/"}),
    ];
    for a in axes {
        cols.push(json!({
            "column": a.name,
            "what": "axis",
            "path": a.path,
            "unit": path_unit(&a.path),
        }));
    }
    cols.push(json!({"column": "status", "what": "ok or failed"}));
    cols.push(json!({"column": "error", "what": "why a failed point failed"}));
    for m in METRICS {
        cols.push(json!({"column": m.name, "what": m.meaning, "unit": m.unit, "rule": m.rule}));
    }
    let mut text =
        serde_json::to_string_pretty(&json!({ "columns": cols })).expect("a JSON value serializes");
    text.push('\n');
    text
}

/// `results.csv` as columns.
pub struct Table {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
    /// Other names of columns: (alias, header name). An axis column is headed by the axis's
    /// name (older files: by its dotted path); either finds it.
    pub aliases: Vec<(String, String)>,
}

impl Table {
    pub fn read(path: &Path) -> anyhow::Result<Table> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let mut lines = text.lines();
        let header: Vec<String> = lines
            .next()
            .ok_or_else(|| anyhow!("{} is empty", path.display()))?
            .split(',')
            .map(str::to_string)
            .collect();
        let rows = lines
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect();
        Ok(Table {
            header,
            rows,
            aliases: Vec::new(),
        })
    }

    /// A sweep's `results.csv`, whose axis columns answer to the axis name and to its path.
    pub fn read_results(path: &Path, axes: &[Axis]) -> anyhow::Result<Table> {
        let mut t = Table::read(path)?;
        for a in axes {
            t.aliases.push((a.path.clone(), a.name.clone()));
            t.aliases.push((a.name.clone(), a.path.clone()));
        }
        Ok(t)
    }

    pub fn col(&self, name: &str) -> anyhow::Result<usize> {
        let find = |n: &str| self.header.iter().position(|h| h == n);
        find(name)
            .or_else(|| {
                self.aliases
                    .iter()
                    .filter(|(a, _)| a == name)
                    .find_map(|(_, h)| find(h))
            })
            .ok_or_else(|| anyhow!("results.csv has no column {name}"))
    }
}

/// The unit of a scenario path, from its name's suffix (`_deg`: deg, ...); empty if none.
pub fn path_unit(path: &str) -> &'static str {
    let last = path.rsplit('.').next().unwrap_or(path);
    const UNITS: &[(&str, &str)] = &[
        ("_deg_s", "deg/s"),
        ("_deg", "deg"),
        ("_rad_s", "rad/s"),
        ("_rad", "rad"),
        ("_wingbeats", "wingbeats"),
        ("_m_s", "m/s"),
        ("_m", "m"),
        ("_s", "s"),
        ("_hz", "Hz"),
        ("_nm", "N m"),
    ];
    UNITS
        .iter()
        .find(|(suffix, _)| last.ends_with(suffix))
        .map(|(_, u)| *u)
        .unwrap_or("")
}

pub const TIMING_HEADER: &str = "point,label,status,wall_time_s";

/// Writes `path` through a temporary file and a rename, so a reader never sees half a file
/// (shards of one array may share an output folder).
pub fn write_atomic(path: &Path, text: &str) -> anyhow::Result<()> {
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    std::fs::write(&tmp, text).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_AXES: &str = r#"
[sweep]
name = "t"
[[axis]]
path = "schedule.sensing_interval_wingbeats"
name = "Ts"
values = [0.5, 1.0]
[[axis]]
path = "schedule.delay_wingbeats"
values = [0.0]
"#;

    #[test]
    fn a_results_table_reads_back_by_axis_name_path_and_metric() {
        let s = Sweep::from_text(TWO_AXES, "t", Path::new(".")).unwrap();
        let summary = serde_json::json!({
            "rms_pitch_error_deg": 1.25, "stayed_upright": true, "recovery_wingbeats": null,
        });
        let why = "no orbit, \"really\"\nsecond line".to_string();
        let mut text = results_header(&s.axes) + "\n";
        text += &(results_row(&s.points[0], Ok(&summary)) + "\n");
        text += &(results_row(&s.points[1], Err(&why)) + "\n");
        let dir = std::env::temp_dir().join(format!("studies-results-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("results.csv");
        write_atomic(&path, &text).unwrap();
        let t = Table::read_results(&path, &s.axes).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();

        assert_eq!(t.rows.len(), 2);
        assert!(t.rows.iter().all(|r| r.len() == t.header.len()));
        // The axis answers to its name and to its dotted path.
        assert_eq!(
            t.col("Ts").unwrap(),
            t.col("schedule.sensing_interval_wingbeats").unwrap()
        );
        assert_eq!(t.rows[1][t.col("Ts").unwrap()], "1");
        assert_eq!(t.rows[0][t.col("rms_pitch_error_deg").unwrap()], "1.25");
        assert_eq!(t.rows[0][t.col("stayed_upright").unwrap()], "true");
        assert_eq!(t.rows[0][t.col("recovery_wingbeats").unwrap()], "");
        assert_eq!(t.rows[0][t.col("status").unwrap()], "ok");
        // A failure's text is one CSV field: no comma, quote or line break left.
        assert_eq!(t.rows[1][t.col("status").unwrap()], "failed");
        assert_eq!(
            t.rows[1][t.col("error").unwrap()],
            "no orbit; 'really' second line"
        );
        assert!(t.col("no_such_metric").is_err());
    }

    #[test]
    fn the_column_description_lists_every_column_in_order_with_axis_units() {
        let s = Sweep::from_text(TWO_AXES, "t", Path::new(".")).unwrap();
        let v: serde_json::Value = serde_json::from_str(&results_columns(&s.axes)).unwrap();
        let cols: Vec<&str> = v["columns"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["column"].as_str().unwrap())
            .collect();
        assert_eq!(cols.join(","), results_header(&s.axes));
        assert_eq!(v["columns"][2]["unit"], "wingbeats");
        assert_eq!(v["columns"][3]["path"], "schedule.delay_wingbeats");
    }

    #[test]
    fn units_come_from_the_last_name_of_the_path() {
        assert_eq!(path_unit("perturbation.pitch_deg"), "deg");
        assert_eq!(path_unit("x.rate_deg_s"), "deg/s");
        assert_eq!(path_unit("circuit.params.K_THETA"), "");
    }
}
