//! `flyloop view`: a 3-D replay of a run directory as one self-contained HTML file, and still
//! frames of it rendered by the same page in headless Chromium.
//!
//! The page draws with three.js (vendored in `viewer/assets/three/`, version
//! [`THREE_VERSION`], MIT licence, embedded in the binary and inlined into every file), so a
//! viewer works offline and from `file://`. The page does no kinematics of its own: this module
//! computes every pose it draws with the sim's code, from the run's fly preset and the wing
//! angles in `timeseries.csv`:
//!
//! - the body pose (position, quaternion body -> world) is the row's;
//! - each wing's rotation is `sim::model::wing_frame` of the row's stroke, deviation and wing
//!   pitch, the same function the equations of motion use, so the stroke-plane tilt, the
//!   angle conventions and the left-right mirror are the sim's (see the `sim` crate docs);
//! - the wing outline is the preset's planform (`sim::fly::WingGeometry::chord_at`), leading
//!   edge at `x0 c(r)` in front of the pitch axis, trailing edge `(1 - x0) c(r)` behind it;
//! - each haltere knob is `sensors::haltere::knob_kinematics` at the row's wingbeat phase, with
//!   the run's haltere file (or the default set).
//!
//! Between two stored samples the page interpolates (positions linearly, rotations by slerp);
//! at a sample it shows the sample exactly. Units in the page are millimetres.
//!
//! Long runs are decimated so the file stays small (at most `--max-frames` frames): first
//! fewer samples per wingbeat (a divisor of the stored rate, never fewer than 8 per wingbeat),
//! then every k-th whole wingbeat. What was kept is stated in the page and in
//! `window.flyloop.state().decimation`.
//!
//! The page's hash selects a mode, so a headless browser can drive it without a protocol:
//! `#seek=W` (show wingbeat `W`, write the state into `<pre id="flyloop-state">`),
//! `#test=W1,W2,...` (the same for several wingbeats, with pixel counts of the drawn fly),
//! `#speed=S` (a fraction of real time, 1 to 0.001), `#play=MS` (play; write the state again
//! `MS` ms later), `#strip=W1,W2,...&tile=WxH` (one tile per wingbeat in a row: the frame
//! strip). In a page, `window.flyloop` offers `seek(wingbeat)`, `play()`, `pause()`,
//! `setSpeed(fraction)`, `state()` and `pixelStats()`.

pub mod chromium;

use anyhow::{anyhow, bail, Context};
use glam::{DMat3, DQuat};
use protocol::rundir::{self, timeseries as ts, Csv, Schema};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The vendored three.js release (npm package `three`).
pub const THREE_VERSION: &str = "0.170.0";
const THREE_JS: &str = include_str!("../assets/three/three.module.min.js");
const ORBIT_JS: &str = include_str!("../assets/three/OrbitControls.js");
const THREE_LICENSE: &str = include_str!("../assets/three/LICENSE");
const TEMPLATE: &str = include_str!("../assets/viewer/viewer.html");
const VIEWER_JS: &str = include_str!("../assets/viewer/viewer.js");

/// Fewest samples per wingbeat the decimation keeps: below that a wingstroke is no longer
/// recognisable (the stroke reversals fall between frames).
pub const MIN_SAMPLES_PER_WINGBEAT: usize = 8;

/// Tile size of the frame strip, pixels.
const STRIP_TILE: (u32, u32) = (320, 270);

/// Options of `flyloop view` (the launcher parses them; see its `ViewArgs`).
#[derive(Debug, Clone)]
pub struct ViewOptions {
    /// A run directory written by `flyloop run`.
    pub run_dir: PathBuf,
    /// The HTML file to write; default: RUN_DIR/view.html.
    pub out: Option<PathBuf>,
    /// Most frames to embed: longer runs keep fewer samples per wingbeat (not under 8), then
    /// every k-th wingbeat.
    pub max_frames: usize,
    /// Also render a strip of key moments to DIR/strip.png with the same page in headless
    /// Chromium.
    pub frames: Option<PathBuf>,
    /// Wingbeats shown in the strip, comma-separated; default: picked from the attitude error.
    pub at: Vec<f64>,
    /// The Chromium executable for --frames.
    pub chromium: PathBuf,
}

/// `flyloop view`: writes the page (and the strip), and says so on `log`.
pub fn run_view(a: &ViewOptions, log: &mut dyn std::io::Write) -> anyhow::Result<()> {
    let run = RunData::load(&a.run_dir)?;
    let html = render_html(&run, a.max_frames)?;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| a.run_dir.join(rundir::VIEW));
    std::fs::write(&out, &html).with_context(|| format!("cannot write {}", out.display()))?;
    writeln!(
        log,
        "flyloop: viewer written to {} ({:.2} MB, {} frames of {} rows)",
        out.display(),
        html.len() as f64 / 1e6,
        run.decimate(a.max_frames).len(),
        run.rows.len()
    )?;
    if let Some(dir) = &a.frames {
        let at = if a.at.is_empty() {
            run.key_moments()
        } else {
            a.at.clone()
        };
        let png = render_strip(&a.chromium, &out, dir, &at)?;
        writeln!(
            log,
            "flyloop: frame strip of wingbeats {} written to {}",
            at.iter()
                .map(|w| format!("{w}"))
                .collect::<Vec<_>>()
                .join(", "),
            png.display()
        )?;
    }
    Ok(())
}

/// One row of `timeseries.csv`, the fields the viewer needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub wingbeat: f64,
    pub segment: f64,
    pub pos_m: [f64; 3],
    /// Body -> world, `[w, x, y, z]`.
    pub q_wxyz: [f64; 4],
    /// Euler pitch as `timeseries.csv` writes it, then roll and yaw by flyloop's one definition
    /// ([`sensors::attitude::roll_yaw_series_deg`]).
    pub euler_deg: [f64; 3],
    /// Pitch from trim, unwrapped: `timeseries.csv`'s `pitch_from_trim_deg`, computed by the
    /// same code from the quaternions (so runs written before that column show it too).
    pub pitch_from_trim_deg: f64,
    /// Right then left: stroke, deviation, wing pitch, rad.
    pub angles_rad: [f64; 6],
}

/// The circuit's commands as applied, from `exchanges.csv`.
#[derive(Debug, Clone, Default)]
pub struct Commands {
    pub applied_wingbeat: Vec<f64>,
    /// Mode name (without `cmd_`) -> one value per measurement; modes that are zero throughout
    /// are left out.
    pub modes: BTreeMap<String, Vec<f64>>,
}

/// A run directory, read.
#[derive(Debug, Clone)]
pub struct RunData {
    pub dir: PathBuf,
    pub fly: sim::Fly,
    pub halteres: sensors::haltere::HaltereParams,
    pub frequency_hz: f64,
    pub reference_pitch_deg: f64,
    pub run_wingbeats: f64,
    pub samples_per_wingbeat: usize,
    pub rows: Vec<Row>,
    pub commands: Commands,
    /// Lines of `events.jsonl` that carry a `wingbeat`, plus the segment boundaries of the
    /// time series.
    pub events: Vec<Value>,
    pub summary: Value,
}

/// The error for a folder without `scenario.toml`: a sweep's output folder (or its `points/`)
/// is named as one, with a point to view instead.
fn not_a_run_dir(dir: &Path) -> anyhow::Error {
    let sweep_out = if dir.join("sweep.json").is_file() {
        Some(dir.to_path_buf())
    } else {
        dir.file_name()
            .filter(|n| *n == "points")
            .and(dir.parent())
            .filter(|p| p.join("sweep.json").is_file())
            .map(Path::to_path_buf)
    };
    let Some(out) = sweep_out else {
        return anyhow!(
            "{} is not a run directory: it has no {}",
            dir.display(),
            rundir::SCENARIO
        );
    };
    let first = std::fs::read_dir(out.join("points"))
        .map(|d| {
            d.flatten()
                .map(|e| e.path())
                .filter(|p| p.join(rundir::SCENARIO).is_file())
                .min()
        })
        .ok()
        .flatten();
    let example = match first {
        Some(p) => format!(", e.g. `flyloop view {}`", p.display()),
        None => String::new(),
    };
    anyhow!(
        "{} is the output folder of a sweep (it has sweep.json), not a run directory: view one of its points, {}/<label>{example}",
        out.display(),
        out.join("points").display()
    )
}

/// The error for a run directory flown at `output.level = "summary"`: it names the directory,
/// says why there is nothing to replay and how to fly the point again with its time series (a
/// sweep point: the sweep again with `--keep-runs` and the point's label, which keeps the
/// other finished points; any run: `flyloop run` on its `scenario.toml` at level `full`).
fn no_time_series(dir: &Path) -> anyhow::Error {
    let label = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "LABEL".into());
    // A sweep point's folder is <sweep output>/points/<label>, beside the sweep's sweep.json.
    let sweep_out = dir
        .parent()
        .filter(|p| p.file_name().is_some_and(|n| n == "points"))
        .and_then(Path::parent)
        .filter(|s| s.join("sweep.json").is_file());
    let sweep_hint = match sweep_out {
        Some(out) => {
            let origin = std::fs::read_to_string(out.join("sweep.json"))
                .ok()
                .and_then(|t| serde_json::from_str::<Value>(&t).ok())
                .and_then(|v| v["origin"].as_str().map(String::from))
                .unwrap_or_else(|| "SWEEP_FILE".into());
            format!(
                "`flyloop sweep {origin} --out {} --keep-runs {label}` (add the --shard you used, if any; the finished points are kept, not flown again)",
                out.display()
            )
        }
        None => format!("`flyloop sweep SWEEP_FILE --out SWEEP_DIR --keep-runs {label}`"),
    };
    anyhow!(
        "{} was flown at output.level = \"summary\" (the default of a sweep's points): it keeps summary.json but no time series, so there is nothing to replay. Fly it again with its time series: {sweep_hint}, or `flyloop run {} --set output.level=full --out NEW_DIR`",
        dir.display(),
        dir.join(rundir::SCENARIO).display()
    )
}

fn read(path: &Path) -> anyhow::Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
}

/// Per wanted column of a run's CSV file, its values (through the run directory's one
/// reader: a killed run's cut-off last line is left out, and said so).
fn csv_columns(path: &Path, schema: Schema, wanted: &[&str]) -> anyhow::Result<Vec<Vec<f64>>> {
    columns_of(&Csv::open(path, schema)?, wanted)
}

/// [`csv_columns`] of a file already read.
fn columns_of(c: &Csv, wanted: &[&str]) -> anyhow::Result<Vec<Vec<f64>>> {
    let path = c.path();
    if c.cut_off() {
        eprintln!(
            "flyloop: warning: {} ends in a cut-off line (a killed run): it is left out",
            path.display()
        );
    }
    Ok(wanted
        .iter()
        .map(|w| c.numbers(w))
        .collect::<Result<Vec<_>, _>>()?)
}

const TS_COLUMNS: [&str; 18] = [
    ts::WINGBEAT,
    ts::SEGMENT,
    ts::X_M,
    ts::Y_M,
    ts::Z_M,
    ts::QW,
    ts::QX,
    ts::QY,
    ts::QZ,
    ts::PITCH_DEG,
    ts::ROLL_DEG,
    ts::YAW_DEG,
    ts::STROKE_R_RAD,
    ts::DEVIATION_R_RAD,
    ts::WING_PITCH_R_RAD,
    ts::STROKE_L_RAD,
    ts::DEVIATION_L_RAD,
    ts::WING_PITCH_L_RAD,
];

impl RunData {
    /// Reads a run directory: `scenario.toml` (the fly preset, the haltere file, the output
    /// rate), `sim.json`, `timeseries.csv`, `exchanges.csv`, `events.jsonl`, `summary.json`.
    pub fn load(dir: &Path) -> anyhow::Result<RunData> {
        if !dir.is_dir() {
            bail!("{} is not a run directory", dir.display());
        }
        if !dir.join(rundir::SCENARIO).is_file() {
            return Err(not_a_run_dir(dir));
        }
        let scenario: toml::Table = toml::from_str(&read(&dir.join(rundir::SCENARIO))?)
            .with_context(|| format!("{}", dir.join(rundir::SCENARIO).display()))?;
        let section = |name: &str| {
            scenario
                .get(name)
                .and_then(|v| v.as_table())
                .cloned()
                .unwrap_or_default()
        };
        let level = section("output")
            .get("level")
            .and_then(|v| v.as_str().map(String::from));
        if level.as_deref() == Some("summary") && !dir.join(rundir::TIMESERIES).exists() {
            return Err(no_time_series(dir));
        }
        let fly_section = section("fly");
        let preset = fly_section
            .get("preset")
            .and_then(|v| v.as_str())
            .unwrap_or("cornell");
        let fly = match sim::FlySpec::parse(preset) {
            sim::FlySpec::Path(p) if p.is_relative() => sim::FlySpec::Path(dir.join(p)),
            spec => spec,
        }
        .load()
        .with_context(|| format!("the run's fly preset {preset:?}"))?;
        let halteres = match section("sensors")
            .get("haltere_file")
            .and_then(|v| v.as_str())
        {
            Some(f) => {
                let p = Path::new(f);
                let p = if p.is_relative() {
                    dir.join(p)
                } else {
                    p.to_path_buf()
                };
                sensors::haltere::HaltereParams::from_file(&p)?
            }
            None => sensors::haltere::HaltereParams::dickinson_drosophila(),
        };
        let samples_per_wingbeat = section("output")
            .get("samples_per_wingbeat")
            .and_then(|v| v.as_integer())
            .unwrap_or(20)
            .max(1) as usize;
        let sim_json: Value = serde_json::from_str(&read(&dir.join(rundir::SIM_INFO))?)
            .with_context(|| format!("{}", dir.join(rundir::SIM_INFO).display()))?;
        let num = |k: &str| {
            sim_json
                .get(k)
                .and_then(Value::as_f64)
                .ok_or_else(|| anyhow!("{}: no number {k}", dir.join(rundir::SIM_INFO).display()))
        };
        let frequency_hz = num("wingbeat_frequency_hz")?;
        let reference_pitch_deg = num("reference_pitch_deg")?;

        let c = csv_columns(
            &dir.join(rundir::TIMESERIES),
            Schema::Timeseries,
            &TS_COLUMNS,
        )?;
        let mut from_trim = sim::pitch::PitchFromTrim::new(reference_pitch_deg);
        // Roll and yaw by flyloop's one definition (the attitude afferents' Euler angles, kept
        // through nose-vertical, yaw continuous), not the timeseries' Euler columns, which fold
        // at nose-vertical.
        let roll_yaw = sensors::attitude::roll_yaw_series_deg(
            &(0..c[0].len())
                .map(|i| [c[5][i], c[6][i], c[7][i], c[8][i]])
                .collect::<Vec<_>>(),
        );
        let rows: Vec<Row> = (0..c[0].len())
            .map(|i| {
                let q_wxyz = [c[5][i], c[6][i], c[7][i], c[8][i]];
                Row {
                    wingbeat: c[0][i],
                    segment: c[1][i],
                    pos_m: [c[2][i], c[3][i], c[4][i]],
                    q_wxyz,
                    euler_deg: [c[9][i], roll_yaw[i].0, roll_yaw[i].1],
                    pitch_from_trim_deg: from_trim.next(q_wxyz),
                    angles_rad: std::array::from_fn(|k| c[12 + k][i]),
                }
            })
            .collect();
        if rows.is_empty() {
            bail!("{}: no rows", dir.join(rundir::TIMESERIES).display());
        }
        let run_wingbeats = num("wingbeats").unwrap_or(rows[rows.len() - 1].wingbeat);
        let commands = read_commands(&dir.join(rundir::EXCHANGES), frequency_hz)?;
        let mut events = read_events(&dir.join(rundir::EVENTS))?;
        for w in rows.windows(2) {
            if w[1].segment != w[0].segment {
                events.push(json!({
                    "wingbeat": w[1].wingbeat,
                    "event": "segment",
                    "text": format!("segment {} starts", w[1].segment),
                }));
            }
        }
        let summary = rundir::read_json(&dir.join(rundir::SUMMARY)).unwrap_or(Value::Null);
        Ok(RunData {
            dir: dir.to_path_buf(),
            fly,
            halteres,
            frequency_hz,
            reference_pitch_deg,
            run_wingbeats,
            samples_per_wingbeat,
            rows,
            commands,
            events,
            summary,
        })
    }

    /// The rows kept for at most `max_frames` frames (see the module docs); the last row is
    /// always kept, so the timeline ends where the run ends.
    pub fn decimate(&self, max_frames: usize) -> Vec<usize> {
        let (row_stride, wb_stride) = self.strides(max_frames);
        self.keep(row_stride, wb_stride)
    }

    /// Every `row_stride`-th sample of every `wb_stride`-th wingbeat, and the last row.
    fn keep(&self, row_stride: usize, wb_stride: usize) -> Vec<usize> {
        let spw = self.samples_per_wingbeat as i64;
        let mut keep: Vec<usize> = (0..self.rows.len())
            .filter(|&i| {
                let sample = (self.rows[i].wingbeat * spw as f64).round() as i64;
                sample.rem_euclid(row_stride as i64) == 0
                    && sample.div_euclid(spw).rem_euclid(wb_stride as i64) == 0
            })
            .collect();
        if keep.last() != Some(&(self.rows.len() - 1)) {
            keep.push(self.rows.len() - 1);
        }
        keep
    }

    /// `(every k-th sample kept, every m-th wingbeat kept)` for at most `max_frames` frames:
    /// the smallest `k` (a divisor of the samples per wingbeat leaving at least
    /// [`MIN_SAMPLES_PER_WINGBEAT`]) that fits, else the largest such `k` and the smallest `m`.
    pub fn strides(&self, max_frames: usize) -> (usize, usize) {
        let n = self.rows.len();
        let spw = self.samples_per_wingbeat;
        let max_frames = max_frames.max(spw + 1);
        if n <= max_frames {
            return (1, 1);
        }
        let min_per_wb = MIN_SAMPLES_PER_WINGBEAT.min(spw);
        let divisors: Vec<usize> = (1..=spw)
            .filter(|k| spw.is_multiple_of(*k) && spw / k >= min_per_wb)
            .collect();
        if let Some(&k) = divisors
            .iter()
            .find(|&&k| self.keep(k, 1).len() <= max_frames)
        {
            return (k, 1);
        }
        let k = *divisors.last().unwrap_or(&1);
        let mut m = n.div_ceil(k).div_ceil(max_frames).max(2);
        while self.keep(k, m).len() > max_frames {
            m += 1;
        }
        (k, m)
    }

    /// Wingbeats for the frame strip: the start, the largest attitude error (if it grew), the
    /// error falling through 3/4, 1/2, 1/4 and 1/10 of it, and the end. Each is moved to the
    /// nearest earlier mid-half-stroke (`n + 0.25` or `n + 0.75`, where the wings stand out
    /// sideways) and kept half a wingbeat apart. The attitude error is the rotation angle from
    /// the run's final attitude (the hover it recovered to, if it did).
    pub fn key_moments(&self) -> Vec<f64> {
        let q = |r: &Row| {
            let [w, x, y, z] = r.q_wxyz;
            DQuat::from_xyzw(x, y, z, w).normalize()
        };
        let end = self.rows[self.rows.len() - 1];
        let q_end = q(&end);
        let err: Vec<f64> = self
            .rows
            .iter()
            .map(|r| q(r).angle_between(q_end).to_degrees())
            .collect();
        let (i_peak, peak) =
            err.iter()
                .copied()
                .enumerate()
                .fold((0, 0.0), |a, (i, e)| if e > a.1 { (i, e) } else { a });
        let mut picks = vec![0.0];
        if peak - err[0] > 0.1 * peak {
            picks.push(self.rows[i_peak].wingbeat);
        }
        for frac in [0.75, 0.5, 0.25, 0.1] {
            if let Some(j) = (i_peak..err.len()).find(|&j| err[j] < peak * frac) {
                picks.push(self.rows[j].wingbeat);
            }
        }
        picks.push(end.wingbeat);
        let snap = |w: f64| {
            let s = (w - 0.25).div_euclid(0.5) * 0.5 + 0.25;
            s.clamp(0.25f64.min(end.wingbeat), end.wingbeat)
        };
        let mut out: Vec<f64> = Vec::new();
        for w in picks {
            let s = snap(w);
            if out.iter().all(|o| (o - s).abs() >= 0.5) {
                out.push(s);
            }
        }
        out.sort_by(f64::total_cmp);
        out
    }
}

fn read_commands(path: &Path, frequency_hz: f64) -> anyhow::Result<Commands> {
    if !path.is_file() {
        return Ok(Commands::default());
    }
    let c = Csv::open(path, Schema::Exchanges)?;
    let names: Vec<&str> = c
        .header()
        .iter()
        .filter_map(|h| h.strip_prefix(rundir::exchanges::CMD_PREFIX))
        .collect();
    let mut wanted = vec![rundir::exchanges::APPLIED_T_S.to_string()];
    wanted.extend(
        names
            .iter()
            .map(|n| format!("{}{n}", rundir::exchanges::CMD_PREFIX)),
    );
    let wanted: Vec<&str> = wanted.iter().map(String::as_str).collect();
    let cols = columns_of(&c, &wanted)?;
    let mut commands = Commands {
        applied_wingbeat: cols[0].iter().map(|t| t * frequency_hz).collect(),
        modes: BTreeMap::new(),
    };
    for (name, col) in names.iter().zip(&cols[1..]) {
        if col.iter().any(|v| *v != 0.0) {
            commands.modes.insert(name.to_string(), col.clone());
        }
    }
    Ok(commands)
}

fn read_events(path: &Path) -> anyhow::Result<Vec<Value>> {
    let mut out = Vec::new();
    for e in rundir::read_events(path)? {
        if let Some(w) = e.value.get("wingbeat").and_then(Value::as_f64) {
            let name = e
                .value
                .get("event")
                .and_then(Value::as_str)
                .unwrap_or("event")
                .to_string();
            out.push(json!({"wingbeat": w, "event": name, "text": e.text}));
        }
    }
    Ok(out)
}

/// A number with at most `decimals` decimals, trailing zeros dropped (`null` if not finite).
fn push_num(out: &mut String, v: f64, decimals: usize) {
    if !v.is_finite() {
        out.push_str("null");
        return;
    }
    let s = format!("{v:.decimals$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s.as_str()
    };
    out.push_str(if s == "-0" { "0" } else { s });
}

fn push_array(out: &mut String, name: &str, vals: impl Iterator<Item = f64>, decimals: usize) {
    let _ = write!(out, "\"{name}\":[");
    for (i, v) in vals.enumerate() {
        if i > 0 {
            out.push(',');
        }
        push_num(out, v, decimals);
    }
    out.push(']');
}

fn quat_wxyz(m: DMat3) -> [f64; 4] {
    let q = DQuat::from_mat3(&m).normalize();
    // One hemisphere throughout, so the page's slerp between neighbours takes the short way.
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    [s * q.w, s * q.x, s * q.y, s * q.z]
}

/// Both wings' rotations (wing -> body, `[w, x, y, z]`, right then left) for one row, by the
/// sim's own `wing_frame`.
pub fn wing_quats(fly: &sim::Fly, angles_rad: &[f64; 6]) -> [[f64; 4]; 2] {
    std::array::from_fn(|wing| {
        let a = &angles_rad[3 * wing..3 * wing + 3];
        let state = [[a[0], 0.0, 0.0], [a[1], 0.0, 0.0], [a[2], 0.0, 0.0]];
        quat_wxyz(sim::model::wing_frame(fly, wing, &state).rot)
    })
}

/// The data the page replays, as JSON text (numbers rounded for size: 0.1 um, 1e-4 of a unit
/// quaternion, 1e-3 deg).
pub fn payload(run: &RunData, max_frames: usize) -> String {
    use sensors::haltere::{HaltereGeometry, Side};
    let keep = run.decimate(max_frames);
    let strides = run.strides(max_frames);
    let rows: Vec<&Row> = keep.iter().map(|&i| &run.rows[i]).collect();
    // Right then left, as the wings.
    let hal = [
        HaltereGeometry::new(&run.halteres, Side::Right),
        HaltereGeometry::new(&run.halteres, Side::Left),
    ];
    let meta = meta(run, rows.len(), strides, &hal);
    let mut out = String::with_capacity(rows.len() * 260 + 4096);
    out.push_str("{\"meta\":");
    out.push_str(&meta.to_string());
    out.push_str(",\"frames\":{");
    push_frames(&mut out, run, &rows, &hal);
    out.push_str("},\"commands\":{");
    push_commands(&mut out, &run.commands);
    out.push_str("}},\"events\":");
    out.push_str(&Value::from(run.events.clone()).to_string());
    out.push('}');
    // Inside a <script> element nothing may close it: "</" only occurs in JSON strings,
    // where "<\/" means the same.
    out.replace("</", "<\\/")
}

/// The wing's outline in the wing frame (x span, y towards the leading edge), mm: leading edge
/// root to tip, then trailing edge tip to root.
fn wing_outline_mm(g: &sim::fly::WingGeometry) -> Vec<[f64; 2]> {
    let mm = 1e3;
    let x0 = g.x0;
    let n_outline = 48;
    let edge = |k: usize| {
        let r = g.length_m * k as f64 / n_outline as f64;
        (r, g.chord_at(r))
    };
    let mut outline: Vec<[f64; 2]> = (0..=n_outline)
        .map(edge)
        .map(|(r, c)| [r * mm, x0 * c * mm])
        .collect();
    outline.extend(
        (0..=n_outline)
            .rev()
            .map(edge)
            .map(|(r, c)| [r * mm, -(1.0 - x0) * c * mm]),
    );
    outline
}

/// The body's height semi-axis: the preset gives no body width or height, so the viewer draws
/// the body 0.4 body lengths wide and, if it can, just tall enough for the wing hinges to sit
/// on its back.
fn body_half_height_m(fly: &sim::Fly) -> f64 {
    let body_len = fly.file.body.length_m;
    let a = body_len / 2.0;
    let h = fly.wing.hinges_m[0];
    if h.x.abs() < a {
        h.z.abs() / (1.0 - (h.x / a).powi(2)).sqrt()
    } else {
        0.25 * body_len
    }
    .clamp(0.15 * body_len, 0.3 * body_len)
}

/// The page's `meta`: the run, the decimation and the geometry of body, wings and halteres.
fn meta(
    run: &RunData,
    frames: usize,
    (row_stride, wb_stride): (usize, usize),
    hal: &[sensors::haltere::HaltereGeometry; 2],
) -> Value {
    let fly = &run.fly;
    let g = &fly.wing;
    let mm = 1e3;
    let x0 = g.x0;
    let outline = wing_outline_mm(g);
    let body_len = fly.file.body.length_m;
    let a = body_len / 2.0;
    let c = body_half_height_m(fly);
    json!({
        "format": 1,
        "run": run.dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        "fly": fly.name,
        "three_version": THREE_VERSION,
        "frequency_hz": run.frequency_hz,
        "reference_pitch_deg": run.reference_pitch_deg,
        "run_wingbeats": run.run_wingbeats,
        "samples_per_wingbeat": run.samples_per_wingbeat,
        "decimation": {
            "rows": run.rows.len(),
            "frames": frames,
            "row_stride": row_stride,
            "wingbeat_stride": wb_stride,
            "samples_per_wingbeat_shown": run.samples_per_wingbeat / row_stride,
        },
        "body": {
            "length_mm": body_len * mm,
            "semi_axes_mm": [a * mm, 0.2 * body_len * mm, c * mm],
            "stroke_plane_to_body_axis_deg": fly.file.body.stroke_plane_to_body_axis_deg,
        },
        "wing": {
            "length_mm": g.length_m * mm,
            "max_chord_mm": g.max_chord_m * mm,
            "pitch_axis_from_leading_edge": x0,
            "outline_mm": outline,
            "hinges_mm": g.hinges_m.iter().map(|h| (*h * mm).to_array()).collect::<Vec<_>>(),
        },
        "halteres": {
            "bases_mm": hal.iter().map(|h| (h.base_m * mm).to_array()).collect::<Vec<_>>(),
            "stalk_mm": run.halteres.stalk_length_m * mm,
        },
        "summary": run.summary,
    })
}

/// The frames' columns: time, body pose, wing angles and orientations, haltere knobs.
fn push_frames(
    out: &mut String,
    run: &RunData,
    rows: &[&Row],
    hal: &[sensors::haltere::HaltereGeometry; 2],
) {
    use sensors::haltere::{knob_kinematics, StrokeWaveform};
    let fly = &run.fly;
    let mm = 1e3;
    let wave = StrokeWaveform::from_params(&run.halteres);
    push_array(out, "wingbeat", rows.iter().map(|r| r.wingbeat), 5);
    out.push(',');
    push_array(
        out,
        "pos_mm",
        rows.iter().flat_map(|r| r.pos_m.map(|p| p * mm)),
        4,
    );
    out.push(',');
    push_array(out, "q", rows.iter().flat_map(|r| r.q_wxyz), 5);
    out.push(',');
    push_array(out, "euler_deg", rows.iter().flat_map(|r| r.euler_deg), 3);
    out.push(',');
    push_array(
        out,
        "pitch_from_trim_deg",
        rows.iter().map(|r| r.pitch_from_trim_deg),
        3,
    );
    out.push(',');
    push_array(out, "angles_rad", rows.iter().flat_map(|r| r.angles_rad), 4);
    out.push(',');
    push_array(
        out,
        "wing_q",
        rows.iter()
            .flat_map(|r| wing_quats(fly, &r.angles_rad).into_iter().flatten()),
        4,
    );
    out.push(',');
    push_array(
        out,
        "knob_mm",
        rows.iter().flat_map(|r| {
            hal.iter()
                .flat_map(|h| {
                    (knob_kinematics(h, &wave, r.wingbeat, run.frequency_hz).0 * mm).to_array()
                })
                .collect::<Vec<_>>()
        }),
        4,
    );
}

/// The applied commands, thinned to at most a few thousand points.
fn push_commands(out: &mut String, commands: &Commands) {
    // At most a few thousand command points: the plot is a few hundred pixels wide.
    let n_cmd = commands.applied_wingbeat.len();
    let stride = n_cmd.div_ceil(4000).max(1);
    let pick = |v: &[f64]| v.iter().copied().step_by(stride).collect::<Vec<_>>();
    push_array(
        out,
        "wingbeat",
        pick(&commands.applied_wingbeat).into_iter(),
        4,
    );
    out.push_str(",\"modes\":{");
    for (i, (name, vals)) in commands.modes.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        push_array(out, name, pick(vals).into_iter(), 6);
    }
}

/// The whole page.
pub fn render_html(run: &RunData, max_frames: usize) -> anyhow::Result<String> {
    let title = format!(
        "flyloop view: {}",
        run.dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    );
    let title = title
        .replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;");
    for (name, js) in [
        ("three.js", THREE_JS),
        ("OrbitControls", ORBIT_JS),
        ("viewer", VIEWER_JS),
    ] {
        if js.contains("</script") {
            bail!("the embedded {name} source contains </script and cannot be inlined");
        }
    }
    let parts = [
        ("{{TITLE}}", title.as_str()),
        ("{{THREE_VERSION}}", THREE_VERSION),
        ("{{THREE_LICENSE}}", &THREE_LICENSE.replace("--", "- -")),
        ("{{DATA}}", &payload(run, max_frames)),
        ("{{THREE_JS}}", THREE_JS),
        ("{{ORBIT_JS}}", ORBIT_JS),
        ("{{VIEWER_JS}}", VIEWER_JS),
    ];
    // One pass over the template, so nothing inserted is searched for placeholders again.
    let mut html =
        String::with_capacity(TEMPLATE.len() + parts.iter().map(|p| p.1.len()).sum::<usize>());
    let mut rest = TEMPLATE;
    while let Some(start) = rest.find("{{") {
        let (key, value) = parts
            .iter()
            .find(|(k, _)| rest[start..].starts_with(k))
            .ok_or_else(|| {
                anyhow!(
                    "viewer template: unknown placeholder at {:?}",
                    &rest[start..(start + 20).min(rest.len())]
                )
            })?;
        html.push_str(&rest[..start]);
        html.push_str(value);
        rest = &rest[start + key.len()..];
    }
    html.push_str(rest);
    Ok(html)
}

fn file_url(path: &Path) -> anyhow::Result<String> {
    let abs = std::fs::canonicalize(path)
        .with_context(|| format!("cannot resolve {}", path.display()))?;
    let mut url = String::from("file://");
    for b in abs.to_string_lossy().bytes() {
        if b.is_ascii_alphanumeric() || b"/-._~".contains(&b) {
            url.push(b as char);
        } else {
            let _ = write!(url, "%{b:02X}");
        }
    }
    Ok(url)
}

/// Renders the strip of `wingbeats` from the viewer at `html` into `dir/strip.png`.
pub fn render_strip(
    chromium: &Path,
    html: &Path,
    dir: &Path,
    wingbeats: &[f64],
) -> anyhow::Result<PathBuf> {
    if wingbeats.is_empty() {
        bail!("--frames: no wingbeats to show");
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let png = dir.join(rundir::STRIP);
    let _ = std::fs::remove_file(&png);
    let profile = std::env::temp_dir().join(format!(
        "flyloop-view-{}-{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default()
            .as_nanos()
    ));
    std::fs::create_dir_all(&profile)?;
    let (tw, th) = STRIP_TILE;
    let list = wingbeats
        .iter()
        .map(|w| format!("{w}"))
        .collect::<Vec<_>>()
        .join(",");
    let url = format!("{}#strip={list}&tile={tw}x{th}", file_url(html)?);
    let out = chromium::command(chromium, &profile)
        .arg(format!(
            "--window-size={},{}",
            tw * wingbeats.len() as u32,
            th
        ))
        .arg(format!(
            "--screenshot={}",
            std::path::absolute(&png)?.display()
        ))
        .arg(&url)
        .output();
    let _ = std::fs::remove_dir_all(&profile);
    let out = out.with_context(|| {
        format!(
            "cannot start {} (install Chromium, e.g. the Debian package chromium, or pass --chromium)",
            chromium.display()
        )
    })?;
    if !out.status.success() || !png.is_file() {
        let err = String::from_utf8_lossy(&out.stderr);
        let tail: Vec<&str> = err.lines().rev().take(8).collect();
        bail!(
            "{} did not write {} ({}):\n{}",
            chromium.display(),
            png.display(),
            out.status,
            tail.into_iter().rev().collect::<Vec<_>>().join("\n")
        );
    }
    Ok(png)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    fn synthetic_run(wingbeats: usize, spw: usize) -> RunData {
        let row = Row {
            wingbeat: 0.0,
            segment: 0.0,
            pos_m: [0.0; 3],
            q_wxyz: [1.0, 0.0, 0.0, 0.0],
            euler_deg: [0.0; 3],
            pitch_from_trim_deg: 0.0,
            angles_rad: [0.0; 6],
        };
        RunData {
            dir: PathBuf::from("synthetic"),
            fly: sim::FlySpec::default().load().unwrap(),
            halteres: sensors::haltere::HaltereParams::dickinson_drosophila(),
            frequency_hz: 250.0,
            reference_pitch_deg: 45.0,
            run_wingbeats: wingbeats as f64,
            samples_per_wingbeat: spw,
            rows: (0..=wingbeats * spw)
                .map(|i| Row {
                    wingbeat: i as f64 / spw as f64,
                    ..row
                })
                .collect(),
            commands: Commands::default(),
            events: Vec::new(),
            summary: Value::Null,
        }
    }

    /// Short runs keep every sample; long ones thin each wingbeat first (never under 8
    /// samples), then whole wingbeats; the cap holds and the last sample stays.
    #[test]
    fn decimation_keeps_the_cap_and_the_end() {
        let r = synthetic_run(200, 20);
        assert_eq!(r.strides(6000), (1, 1));
        assert_eq!(r.decimate(6000).len(), 4001);
        assert_eq!(r.strides(2500), (2, 1));
        for (wb, cap) in [(1000, 6000), (5000, 6000), (777, 1234)] {
            let r = synthetic_run(wb, 20);
            let keep = r.decimate(cap);
            let (k, m) = r.strides(cap);
            assert!(
                keep.len() <= cap,
                "{wb} wingbeats, cap {cap}: {}",
                keep.len()
            );
            assert_eq!(*keep.last().unwrap(), r.rows.len() - 1);
            assert!(20 / k >= MIN_SAMPLES_PER_WINGBEAT);
            assert!(
                m == 1 || r.keep(k, m - 1).len() > cap,
                "m = {m} is not the least"
            );
        }
    }

    #[test]
    fn numbers_are_short_and_valid_json() {
        let mut s = String::new();
        for v in [1.5, -0.00001, 2.0, f64::NAN, -3.25] {
            push_num(&mut s, v, 4);
            s.push(' ');
        }
        assert_eq!(s, "1.5 0 2 null -3.25 ");
    }

    /// The wing at stroke 90 deg, no deviation, wing pitch 90 deg sticks out sideways (right
    /// wing along -y, left along +y) with its chord perpendicular to the stroke plane: the
    /// conventions of the sim crate docs, reached through the sim's own `wing_frame`.
    #[test]
    fn wing_quaternions_follow_the_sim_conventions() {
        let fly = sim::FlySpec::default().load().unwrap();
        let h = std::f64::consts::FRAC_PI_2;
        let [r, l] = wing_quats(&fly, &[h, 0.0, h, h, 0.0, h]);
        let rot = |q: [f64; 4], v: DVec3| DQuat::from_xyzw(q[1], q[2], q[3], q[0]) * v;
        let (span_r, span_l) = (rot(r, DVec3::X), rot(l, DVec3::X));
        assert!((span_r - DVec3::NEG_Y).length() < 1e-3, "{span_r}");
        assert!((span_l - DVec3::Y).length() < 1e-3, "{span_l}");
        let normal = fly.stroke_plane.z_axis;
        for q in [r, l] {
            let chord = rot(q, DVec3::Y);
            assert!(chord.dot(normal).abs() > 0.999, "{chord}");
        }
    }
}
