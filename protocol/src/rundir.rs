//! The run directory: every file a run writes and every column of its two CSV files, named
//! once, and the one reader of them. The sim writes its headers from [`timeseries::ALL`] and
//! [`exchanges::header`]; the summary, the plots, the viewer, the sweeps and the end-to-end
//! tests read through [`Csv`], [`read_events`] and [`read_json`].
//!
//! The one I/O of this crate: reading these files (it never writes them).
//!
//! ## The rule for a cut-off last line
//! The sim writes whole rows and flushes at the end of every exchange; a process killed while
//! writing leaves at most one cut-off last line (one without its line end). That line is left
//! out ([`Csv::cut_off`] says so); every other line must be whole: a row with another number of
//! fields than the header is refused, naming the file and the line.

use std::path::{Path, PathBuf};

/// `scenario.toml`: the resolved scenario the run flew (every default filled in).
pub const SCENARIO: &str = "scenario.toml";
/// `manifest.json`: the launcher's record of the run (versions, mode, run id, `wall_time_s`,
/// `complete`); its presence marks a directory that holds a run.
pub const MANIFEST: &str = "manifest.json";
/// `timeseries.csv`: the flight, `output.samples_per_wingbeat` rows per wingbeat
/// (columns: [`timeseries`]).
pub const TIMESERIES: &str = "timeseries.csv";
/// `exchanges.csv`: one row per measurement whose command acts before the run ends
/// (columns: [`exchanges`]).
pub const EXCHANGES: &str = "exchanges.csv";
/// `events.jsonl`: one JSON object per line (`event`, and `wingbeat` when it happened in the
/// flight), appended by the launcher and the sim.
pub const EVENTS: &str = "events.jsonl";
/// `sim.json`: the sim's facts about the flight (`reference_pitch_deg`,
/// `wingbeat_frequency_hz`, `dt_s`, `steps_per_wingbeat`, `intervals`, `wingbeats`,
/// `hover_start`).
pub const SIM_INFO: &str = "sim.json";
/// `timing.json`: the sim's wall time of the loop (`loop_wall_s`, `intervals`,
/// `wingbeats_per_wall_s`); never part of the results.
pub const TIMING: &str = "timing.json";
/// `summary.json`: the summary computed from `timeseries.csv` (and `complete`); at
/// `output.level = "summary"` from [`SUMMARY_INPUT`] instead, the same bytes.
pub const SUMMARY: &str = "summary.json";
/// `summary-input.bin`: at `output.level = "summary"`, the columns the summary needs, as the
/// sim recorded them in binary (no text); the launcher reads it into `summary.json` and
/// removes it (a dead run's copy stays until a later flyloop finishes the run).
pub const SUMMARY_INPUT: &str = "summary-input.bin";
/// The stem of the run's plot: `plot.png` and `plot.svg`.
pub const PLOT_STEM: &str = "plot";
/// `flyloop.lock`: held by the launcher for the whole run (a second run into the same
/// directory is refused).
pub const LOCK: &str = "flyloop.lock";
/// `view.html`: the viewer's replay (written by `flyloop view`).
pub const VIEW: &str = "view.html";
/// `strip.png`: the viewer's strip of key moments (`flyloop view --frames`).
pub const STRIP: &str = "strip.png";
/// `logs/`: each process's stderr (multi-process runs), `<label>.log`.
pub const LOGS: &str = "logs";
/// `error.txt`: why a sweep point failed (in the point's run directory).
pub const ERROR: &str = "error.txt";

/// Column-name constants, each with its doc comment, and `$list`: all of them in file order.
macro_rules! columns {
    ($(#[doc = $list_doc:expr])* $list:ident; $( $(#[doc = $doc:expr])* $name:ident = $text:literal, )*) => {
        $( $(#[doc = $doc])* pub const $name: &str = $text; )*
        $(#[doc = $list_doc])*
        pub const $list: &[&str] = &[$($name),*];
        /// Each column of the list with the lines of its doc comment (its dictionary entry).
        pub const DOCS: &[(&str, &[&str])] = &[$(($text, &[$($doc),*])),*];
    };
}

/// `timeseries.columns.json`: what each column of `timeseries.csv` holds (beside it in a run
/// directory that has the file).
pub const TIMESERIES_COLUMNS: &str = "timeseries.columns.json";
/// `exchanges.columns.json`: what each column of `exchanges.csv` holds.
pub const EXCHANGES_COLUMNS: &str = "exchanges.columns.json";

/// A column dictionary as its `*.columns.json` file has it: `{"columns": [{"column", "what"},
/// ...]}`, in column order, as `results.columns.json` of a sweep.
pub fn dictionary_json(columns: &[(String, String)]) -> String {
    let cols: Vec<serde_json::Value> = columns
        .iter()
        .map(|(c, w)| serde_json::json!({"column": c, "what": w}))
        .collect();
    let mut text = serde_json::to_string_pretty(&serde_json::json!({ "columns": cols }))
        .expect("a JSON value serializes");
    text.push('\n');
    text
}

/// The doc lines of a column as one sentence.
fn doc_text(lines: &[&str]) -> String {
    lines.iter().map(|l| l.trim()).collect::<Vec<_>>().join(" ")
}

/// The columns of `timeseries.csv`, in file order. Positions and velocities are in the world
/// frame (z up), angles and rates follow the conventions of the crate docs.
pub mod timeseries {
    columns! {
        /// Every column, in file order.
        ALL;
        /// Integration step of the row (count from 0).
        STEP = "step",
        /// Simulated time, s.
        T_S = "t_s",
        /// Simulated time, wingbeats (`step` over the steps per wingbeat).
        WINGBEAT = "wingbeat",
        /// The circuit segment flying (0 until the first hand-over, then 1, ...).
        SEGMENT = "segment",
        /// Centre of mass, world x (forward at the start), m.
        X_M = "x_m",
        /// Centre of mass, world y, m.
        Y_M = "y_m",
        /// Centre of mass, world z (up), m.
        Z_M = "z_m",
        /// Velocity, world x, m/s.
        VX_M_S = "vx_m_s",
        /// Velocity, world y, m/s.
        VY_M_S = "vy_m_s",
        /// Velocity, world z (up), m/s.
        VZ_M_S = "vz_m_s",
        /// Attitude quaternion (body to world), w.
        QW = "qw",
        /// Attitude quaternion, x.
        QX = "qx",
        /// Attitude quaternion, y.
        QY = "qy",
        /// Attitude quaternion, z.
        QZ = "qz",
        /// Body pitch (yaw-pitch-roll Euler angles), nose up positive, deg.
        PITCH_DEG = "pitch_deg",
        /// Body roll (Euler), right wing down positive, deg.
        ROLL_DEG = "roll_deg",
        /// Body yaw (Euler), nose left positive, deg.
        YAW_DEG = "yaw_deg",
        /// Pitch minus the trimmed hover pitch, unwrapped through whole turns, deg (runs
        /// written before it was added lack it).
        PITCH_FROM_TRIM_DEG = "pitch_from_trim_deg",
        /// Body angular velocity about body x (forward), rad/s.
        OMEGA_X_RAD_S = "omega_x_rad_s",
        /// Body angular velocity about body y (left), rad/s.
        OMEGA_Y_RAD_S = "omega_y_rad_s",
        /// Body angular velocity about body z (up), rad/s.
        OMEGA_Z_RAD_S = "omega_z_rad_s",
        /// Right wing stroke angle, rad.
        STROKE_R_RAD = "stroke_r_rad",
        /// Right wing deviation angle, rad.
        DEVIATION_R_RAD = "deviation_r_rad",
        /// Right wing pitch (rotation) angle, rad.
        WING_PITCH_R_RAD = "wing_pitch_r_rad",
        /// Left wing stroke angle, rad.
        STROKE_L_RAD = "stroke_l_rad",
        /// Left wing deviation angle, rad.
        DEVIATION_L_RAD = "deviation_l_rad",
        /// Left wing pitch (rotation) angle, rad.
        WING_PITCH_L_RAD = "wing_pitch_l_rad",
    }

    /// The header line (without its line end).
    pub fn header() -> String {
        ALL.join(",")
    }

    /// Every column with what it holds, in file order.
    pub fn dictionary() -> Vec<(String, String)> {
        DOCS.iter()
            .map(|(c, d)| (c.to_string(), super::doc_text(d)))
            .collect()
    }
}

/// The columns of `exchanges.csv`: [`FIXED`], then one per afferent channel (its
/// [`crate::sensors_to_circuit::Afferent::name`], the value measured), then one per command
/// mode, `cmd_<mode name>` (the amplitude commanded, in the mode's unit).
pub mod exchanges {
    use crate::modes::Mode;
    use crate::sensors_to_circuit::Afferent;

    columns! {
        /// The columns before the afferents, in file order.
        FIXED;
        /// Index of the measurement (count from 0).
        MEASUREMENT = "measurement",
        /// The circuit segment whose command acted.
        SEGMENT = "segment",
        /// Who answered: `circuit-<instance id>`, `fallback-hold` or `fallback-open-loop`;
        /// `-rejected` appended when the sim refused the command (not finite).
        SOURCE = "source",
        /// Sensing time of the measurement, s.
        T_S = "t_s",
        /// Integration step at which it was sensed.
        SAMPLE_STEP = "sample_step",
        /// The delay asked for (`schedule.delay_wingbeats`), wingbeats after sensing.
        REQUESTED_DELAY_WB = "requested_delay_wb",
        /// The delay the command acted with, wingbeats after sensing.
        APPLIED_DELAY_WB = "applied_delay_wb",
        /// 1 when the schedule raised the delay to the next exchange boundary, else 0.
        RAISED = "raised",
        /// Integration step at which the command started to act.
        APPLIED_STEP = "applied_step",
        /// Simulated time at which the command started to act, s.
        APPLIED_T_S = "applied_t_s",
        /// `wall` clock mode: measured sensing-to-arrival wall time, s; empty in lockstep.
        LATENCY_WALL_S = "latency_wall_s",
    }

    /// The prefix of a command column.
    pub const CMD_PREFIX: &str = "cmd_";

    /// The command column of a mode.
    pub fn cmd_column(m: Mode) -> String {
        format!("{CMD_PREFIX}{}", m.name())
    }

    /// Every column of a file whose commands are `modes`, in file order.
    pub fn columns(modes: &[Mode]) -> Vec<String> {
        FIXED
            .iter()
            .map(|c| c.to_string())
            .chain(Afferent::ALL.iter().map(|a| a.name().to_string()))
            .chain(modes.iter().map(|m| cmd_column(*m)))
            .collect()
    }

    /// The header line (without its line end).
    pub fn header(modes: &[Mode]) -> String {
        columns(modes).join(",")
    }

    /// Every column of a file whose commands are `modes`, with what it holds, in file order.
    pub fn dictionary(modes: &[Mode]) -> Vec<(String, String)> {
        FIXED
            .iter()
            .map(|c| {
                let d = DOCS
                    .iter()
                    .find(|(n, _)| n == c)
                    .map_or(&[][..], |(_, d)| *d);
                (c.to_string(), super::doc_text(d))
            })
            .chain(Afferent::ALL.iter().map(|a| {
                (
                    a.name().to_string(),
                    format!(
                        "afferent channel {}: the value the sensors measured for the circuit \
                         (the name ends in its unit)",
                        a.name()
                    ),
                )
            }))
            .chain(modes.iter().map(|m| {
                (
                    cmd_column(*m),
                    format!(
                        "the amplitude the command sets for mode {}, {} (what the sim took: a \
                         rejected command's row holds the command kept instead)",
                        m.name(),
                        m.unit()
                    ),
                )
            }))
            .collect()
    }

    /// Whether `name` may head a column of `exchanges.csv`.
    pub fn known(name: &str) -> bool {
        FIXED.contains(&name)
            || Afferent::ALL.iter().any(|a| a.name() == name)
            || name
                .strip_prefix(CMD_PREFIX)
                .is_some_and(|m| Mode::ALL.iter().any(|k| k.name() == m))
    }
}

/// Which CSV of a run directory a file is: the schema its header is checked against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Schema {
    /// `timeseries.csv` ([`timeseries`]).
    Timeseries,
    /// `exchanges.csv` ([`exchanges`]).
    Exchanges,
}

impl Schema {
    fn known(self, name: &str) -> bool {
        match self {
            Schema::Timeseries => timeseries::ALL.contains(&name),
            Schema::Exchanges => exchanges::known(name),
        }
    }
}

/// Why a run-directory file could not be read. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("cannot read {}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{} is empty (not even a header)", path.display())]
    Empty { path: PathBuf },
    #[error("{}: unknown column {column:?} in the header (not in the run-directory schema)", path.display())]
    UnknownColumn { path: PathBuf, column: String },
    #[error("{}: no column {column}", path.display())]
    MissingColumn { path: PathBuf, column: String },
    #[error("{} line {line}: {found} fields, the header has {expected}", path.display())]
    Fields {
        path: PathBuf,
        line: usize,
        found: usize,
        expected: usize,
    },
    #[error("{} line {line}, column {column}: {text:?} is not a number", path.display())]
    NotANumber {
        path: PathBuf,
        line: usize,
        column: String,
        text: String,
    },
    #[error("{} line {line}: not JSON: {message}", path.display())]
    Json {
        path: PathBuf,
        line: usize,
        message: String,
    },
}

/// The lines of a run's text file without a cut-off last line (one without its line end: what
/// a process killed while writing leaves); every other line is whole.
pub fn whole_lines(text: &str) -> Vec<&str> {
    let mut lines: Vec<&str> = text.lines().collect();
    if !text.is_empty() && !text.ends_with('\n') {
        lines.pop();
    }
    lines
}

fn read_text(path: &Path) -> Result<String, ReadError> {
    std::fs::read_to_string(path).map_err(|source| ReadError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// A CSV file of a run directory, read whole: its header (checked against its [`Schema`]) and
/// its whole rows, by column name.
#[derive(Debug, Clone)]
pub struct Csv {
    path: PathBuf,
    header: Vec<String>,
    rows: Vec<Vec<String>>,
    cut_off: bool,
}

impl Csv {
    /// Reads `path` as a file of `schema`: refuses an empty file, a header column the schema
    /// does not name and a row with another number of fields than the header; leaves out a
    /// cut-off last line.
    pub fn open(path: &Path, schema: Schema) -> Result<Csv, ReadError> {
        Self::parse(path, &read_text(path)?, schema)
    }

    /// [`Csv::open`] on text already read from `path`.
    pub fn parse(path: &Path, text: &str, schema: Schema) -> Result<Csv, ReadError> {
        let lines = whole_lines(text);
        let cut_off = lines.len() < text.lines().count();
        let Some((first, rest)) = lines.split_first() else {
            return Err(ReadError::Empty {
                path: path.to_path_buf(),
            });
        };
        let header: Vec<String> = first.split(',').map(str::to_string).collect();
        if let Some(c) = header.iter().find(|c| !schema.known(c)) {
            return Err(ReadError::UnknownColumn {
                path: path.to_path_buf(),
                column: c.clone(),
            });
        }
        let rows = rest
            .iter()
            .enumerate()
            .map(|(n, line)| {
                let f: Vec<String> = line.split(',').map(str::to_string).collect();
                if f.len() != header.len() {
                    return Err(ReadError::Fields {
                        path: path.to_path_buf(),
                        line: n + 2,
                        found: f.len(),
                        expected: header.len(),
                    });
                }
                Ok(f)
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Csv {
            path: path.to_path_buf(),
            header,
            rows,
            cut_off,
        })
    }

    /// The file read.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The header's columns, in file order.
    pub fn header(&self) -> &[String] {
        &self.header
    }

    /// The whole rows, each as many fields as the header.
    pub fn rows(&self) -> &[Vec<String>] {
        &self.rows
    }

    /// Whether a cut-off last line was left out.
    pub fn cut_off(&self) -> bool {
        self.cut_off
    }

    /// The number of (whole) rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// True when the file has a header and no row.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// Whether the file has the column.
    pub fn has(&self, column: &str) -> bool {
        self.index(column).is_some()
    }

    fn index(&self, column: &str) -> Option<usize> {
        self.header.iter().position(|h| h == column)
    }

    /// The cells of a column, as written.
    pub fn text(&self, column: &str) -> Result<Vec<&str>, ReadError> {
        let i = self.index(column).ok_or_else(|| ReadError::MissingColumn {
            path: self.path.clone(),
            column: column.to_string(),
        })?;
        Ok(self.rows.iter().map(|r| r[i].as_str()).collect())
    }

    /// A column of numbers; an empty cell is `None` (`latency_wall_s` in lockstep).
    pub fn numbers_or_empty(&self, column: &str) -> Result<Vec<Option<f64>>, ReadError> {
        self.text(column)?
            .into_iter()
            .enumerate()
            .map(|(n, s)| {
                if s.is_empty() {
                    return Ok(None);
                }
                s.parse::<f64>()
                    .map(Some)
                    .map_err(|_| ReadError::NotANumber {
                        path: self.path.clone(),
                        line: n + 2,
                        column: column.to_string(),
                        text: s.to_string(),
                    })
            })
            .collect()
    }

    /// A column of numbers: every cell must be one.
    pub fn numbers(&self, column: &str) -> Result<Vec<f64>, ReadError> {
        self.text(column)?
            .into_iter()
            .enumerate()
            .map(|(n, s)| {
                s.parse::<f64>().map_err(|_| ReadError::NotANumber {
                    path: self.path.clone(),
                    line: n + 2,
                    column: column.to_string(),
                    text: s.to_string(),
                })
            })
            .collect()
    }
}

/// One line of `events.jsonl`.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Line number in the file (from 1).
    pub line: usize,
    /// The line as written.
    pub text: String,
    /// The line parsed.
    pub value: serde_json::Value,
}

/// Reads `events.jsonl` (no file: no events): every whole line must be a JSON value; blank
/// lines are skipped and a cut-off last line is left out, as in [`Csv`].
pub fn read_events(path: &Path) -> Result<Vec<Event>, ReadError> {
    if !path.is_file() {
        return Ok(Vec::new());
    }
    let text = read_text(path)?;
    let mut out = Vec::new();
    for (n, line) in whole_lines(&text).into_iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let value = serde_json::from_str(line).map_err(|e| ReadError::Json {
            path: path.to_path_buf(),
            line: n + 1,
            message: e.to_string(),
        })?;
        out.push(Event {
            line: n + 1,
            text: line.to_string(),
            value,
        });
    }
    Ok(out)
}

/// Reads a JSON file of a run directory (`summary.json`, `manifest.json`, `sim.json`,
/// `timing.json`).
pub fn read_json(path: &Path) -> Result<serde_json::Value, ReadError> {
    let text = read_text(path)?;
    serde_json::from_str(&text).map_err(|e| ReadError::Json {
        path: path.to_path_buf(),
        line: e.line(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("flyloop-rundir-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// A `timeseries.csv` row with `wingbeat` = `w` and zeros elsewhere.
    fn row(w: f64) -> String {
        let mut f = vec!["0".to_string(); timeseries::ALL.len()];
        f[2] = format!("{w:?}");
        f.join(",")
    }

    fn ts(text: &str) -> Result<Csv, ReadError> {
        Csv::parse(Path::new("run/timeseries.csv"), text, Schema::Timeseries)
    }

    #[test]
    fn a_cut_off_last_line_is_left_out() {
        let h = timeseries::header();
        // Cut inside the last field: as many fields as the header, but no line end.
        let last = row(0.1);
        let text = format!(
            "{h}\n{}\n{}\n{}",
            row(0.0),
            row(0.05),
            &last[..last.len() - 1]
        );
        let c = ts(&text).unwrap();
        assert!(c.cut_off());
        assert_eq!(c.numbers(timeseries::WINGBEAT).unwrap(), vec![0.0, 0.05]);
        // Cut after a few fields: left out just the same.
        let c = ts(&format!("{h}\n{}\n0,0", row(0.0))).unwrap();
        assert_eq!(c.len(), 1);
    }

    #[test]
    fn a_whole_last_line_is_kept() {
        let h = timeseries::header();
        let c = ts(&format!("{h}\n{}\n{}\n", row(0.0), row(0.05))).unwrap();
        assert!(!c.cut_off());
        assert_eq!(c.numbers(timeseries::WINGBEAT).unwrap(), vec![0.0, 0.05]);
    }

    #[test]
    fn only_the_last_line_may_be_cut() {
        let h = timeseries::header();
        let e = ts(&format!("{h}\n{}\n{}\n", &row(0.0)[..9], row(0.05)))
            .unwrap_err()
            .to_string();
        assert!(e.contains("run/timeseries.csv line 2"), "{e}");
        assert!(
            e.contains(&format!("the header has {}", timeseries::ALL.len())),
            "{e}"
        );
    }

    #[test]
    fn an_empty_file_is_refused_and_a_header_alone_has_no_rows() {
        let e = ts("").unwrap_err().to_string();
        assert!(e.contains("run/timeseries.csv is empty"), "{e}");
        // A header cut off before its line end is no header either.
        assert!(matches!(ts("step,t_s"), Err(ReadError::Empty { .. })));
        let c = ts(&format!("{}\n", timeseries::header())).unwrap();
        assert!(c.is_empty());
        assert_eq!(c.numbers(timeseries::T_S).unwrap(), Vec::<f64>::new());
    }

    #[test]
    fn a_header_mismatch_names_the_column() {
        let h = timeseries::header().replace("pitch_deg,", "pitch_degrees,");
        let e = ts(&format!("{h}\n")).unwrap_err().to_string();
        assert!(e.contains("run/timeseries.csv"), "{e}");
        assert!(e.contains("unknown column \"pitch_degrees\""), "{e}");
        // A known column the file lacks is named when it is asked for.
        let c = ts("step,t_s\n0,0.0\n").unwrap();
        let e = c.numbers(timeseries::PITCH_DEG).unwrap_err().to_string();
        assert_eq!(e, "run/timeseries.csv: no column pitch_deg");
        assert!(!c.has(timeseries::PITCH_DEG) && c.has(timeseries::T_S));
    }

    #[test]
    fn a_non_numeric_cell_names_row_and_column() {
        let c = ts("step,t_s\n0,0.0\n1,abc\n2,0.2\n").unwrap();
        let e = c.numbers(timeseries::T_S).unwrap_err().to_string();
        assert_eq!(
            e,
            "run/timeseries.csv line 3, column t_s: \"abc\" is not a number"
        );
        assert_eq!(c.numbers(timeseries::STEP).unwrap(), vec![0.0, 1.0, 2.0]);
    }

    #[test]
    fn exchanges_columns_follow_the_afferents_and_modes() {
        use crate::modes::Mode;
        let h = exchanges::header(&Mode::ALL);
        let cols: Vec<&str> = h.split(',').collect();
        assert_eq!(cols[..exchanges::FIXED.len()], *exchanges::FIXED);
        assert!(cols.iter().all(|c| exchanges::known(c)), "{h}");
        assert!(cols.contains(&"cmd_stroke_offset"), "{h}");
        assert!(!exchanges::known("cmd_no_such_mode"));
        let text = format!("{h}\n");
        let c = Csv::parse(Path::new("x/exchanges.csv"), &text, Schema::Exchanges).unwrap();
        assert_eq!(c.header().len(), cols.len());
        // The schemas are told apart: a time-series column is no exchange column.
        let e = Csv::parse(
            Path::new("x/exchanges.csv"),
            "measurement,pitch_deg\n",
            Schema::Exchanges,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("unknown column \"pitch_deg\""), "{e}");
    }

    #[test]
    fn every_column_of_both_files_is_in_its_dictionary_in_file_order() {
        use crate::modes::Mode;
        let t = timeseries::dictionary();
        let names: Vec<&str> = t.iter().map(|(c, _)| c.as_str()).collect();
        assert_eq!(names, timeseries::ALL);
        let e = exchanges::dictionary(&Mode::ALL);
        let names: Vec<String> = e.iter().map(|(c, _)| c.clone()).collect();
        assert_eq!(names, exchanges::columns(&Mode::ALL));
        for (c, what) in t.iter().chain(&e) {
            assert!(what.len() > 10, "{c}: {what:?}");
        }
        let json: serde_json::Value = serde_json::from_str(&dictionary_json(&t)).unwrap();
        assert_eq!(json["columns"][0]["column"], "step");
        assert_eq!(
            json["columns"][0]["what"],
            "Integration step of the row (count from 0)."
        );
    }

    #[test]
    fn empty_cells_are_none_where_allowed() {
        let text = "measurement,latency_wall_s\n0,\n1,0.002\n";
        let c = Csv::parse(Path::new("x/exchanges.csv"), text, Schema::Exchanges).unwrap();
        assert_eq!(
            c.numbers_or_empty(exchanges::LATENCY_WALL_S).unwrap(),
            vec![None, Some(0.002)]
        );
        let e = c
            .numbers(exchanges::LATENCY_WALL_S)
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2, column latency_wall_s"), "{e}");
    }

    #[test]
    fn events_skip_blank_lines_leave_out_a_cut_last_line_and_name_a_bad_one() {
        let d = scratch("events");
        let p = d.join(EVENTS);
        std::fs::write(
            &p,
            "{\"event\":\"start\"}\n\n{\"event\":\"stop\",\"wingbeat\":2}\n{\"ev",
        )
        .unwrap();
        let ev = read_events(&p).unwrap();
        assert_eq!(ev.len(), 2);
        assert_eq!(ev[1].line, 3);
        assert_eq!(ev[1].value["wingbeat"], 2);
        std::fs::write(&p, "{\"event\":\"start\"}\nnot json\n{}\n").unwrap();
        let e = read_events(&p).unwrap_err().to_string();
        assert!(e.contains("events.jsonl line 2: not JSON"), "{e}");
        assert!(read_events(&d.join("none.jsonl")).unwrap().is_empty());
        let e = read_json(&d.join(SUMMARY)).unwrap_err().to_string();
        assert!(e.contains("cannot read") && e.contains(SUMMARY), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
