//! The sections of a scenario file that every process reads. The sections that belong to one
//! process (`[fly]` and `[perturbation]` to the sim, `[sensors]`, `[circuit]`) are defined in
//! that process's crate; the launcher composes them into the whole scenario.
//!
//! A scenario is a TOML file. Every process of a run reads the same resolved copy
//! (`scenario.toml` in the run directory), taking the sections it needs with [`section`].

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::io::Read;

/// The largest scenario, circuit or sweep file flyloop reads, bytes (16 MiB: the shipped ones
/// are a few kilobytes; a circuit the circuit process can run is well under it). Without a cap,
/// a file that never ends (`/dev/zero`) was read until memory ran out.
pub const MAX_INPUT_FILE_BYTES: u64 = 16 << 20;

/// Reads a scenario, circuit or sweep file as text, refusing one larger than
/// [`MAX_INPUT_FILE_BYTES`] (after reading no more than that, so that a device or a pipe
/// without end is refused too). The error's text names the limit; the caller names the file.
pub fn read_input_file(path: &std::path::Path) -> std::io::Result<String> {
    let mut text = String::new();
    std::fs::File::open(path)?
        .take(MAX_INPUT_FILE_BYTES + 1)
        .read_to_string(&mut text)?;
    if text.len() as u64 > MAX_INPUT_FILE_BYTES {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!(
                "larger than {} MiB, the most a scenario, circuit or sweep file may be",
                MAX_INPUT_FILE_BYTES >> 20
            ),
        ));
    }
    Ok(text)
}

/// The `[run]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Duration of the flight, wingbeats (1 to 100,000).
    pub wingbeats: u64,
    /// A label for the run, written to the manifest.
    pub name: String,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            wingbeats: 200,
            name: "default".into(),
        }
    }
}

/// How the sim is paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClockMode {
    /// The sim waits for every command due in an interval before integrating it: results do not
    /// depend on OS scheduling.
    Lockstep,
    /// The sim is paced against the wall clock and applies each command at the step in which it
    /// actually arrives.
    Wall,
}

/// The `[clock]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClockConfig {
    pub mode: ClockMode,
    /// In `wall` mode: wall seconds per simulated second (1,000 means a 4 ms wingbeat takes 4 s).
    pub slowdown: f64,
}

impl Default for ClockConfig {
    fn default() -> Self {
        Self {
            mode: ClockMode::Lockstep,
            slowdown: 100.0,
        }
    }
}

/// What the sim does when the sensor or circuit process dies or falls silent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FallbackPolicy {
    /// Keep the last command.
    Hold,
    /// Return to the trimmed wingstroke (all amplitudes zero).
    OpenLoop,
    /// Stop integrating until a replacement process answers.
    Wait,
}

/// The `[fallback]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FallbackConfig {
    pub policy: FallbackPolicy,
    /// Wall-clock seconds without a message before a peer counts as silent.
    pub silent_after_s: f64,
}

impl Default for FallbackConfig {
    fn default() -> Self {
        Self {
            policy: FallbackPolicy::Hold,
            silent_after_s: 10.0,
        }
    }
}

/// The `[output]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputConfig {
    /// Rows of `timeseries.csv` per wingbeat (must divide the steps per wingbeat).
    pub samples_per_wingbeat: u32,
    /// Which files the run directory gets (the summary is the same at every level).
    pub level: OutputLevel,
}

/// How much of a run is written (`output.level`). `summary.json` is the same bytes at every
/// level: only the files beside it change.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OutputLevel {
    /// `summary.json` and the small provenance files; no time series, exchanges or plots.
    Summary,
    /// Plus `timeseries.csv` and `exchanges.csv`; no plots.
    Series,
    /// The whole run directory, with `plot.png` and `plot.svg` (the default of a single run).
    #[default]
    Full,
}

impl OutputLevel {
    /// Every level, in the order of what they write.
    pub const ALL: [OutputLevel; 3] =
        [OutputLevel::Summary, OutputLevel::Series, OutputLevel::Full];

    /// The name a scenario gives it.
    pub fn name(self) -> &'static str {
        match self {
            OutputLevel::Summary => "summary",
            OutputLevel::Series => "series",
            OutputLevel::Full => "full",
        }
    }

    /// Whether `timeseries.csv` and `exchanges.csv` are written.
    pub fn writes_series(self) -> bool {
        self >= OutputLevel::Series
    }
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self {
            samples_per_wingbeat: 20,
            level: OutputLevel::Full,
        }
    }
}

/// A section that could not be read, naming the section and the cause.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("[{section}]: {cause}")]
pub struct SectionError {
    pub section: String,
    pub cause: String,
}

/// Reads section `name` of a scenario table into `T` (its defaults when absent).
pub fn section<T: DeserializeOwned + Default>(
    table: &toml::Table,
    name: &str,
) -> Result<T, SectionError> {
    match table.get(name) {
        None => Ok(T::default()),
        Some(v) => v
            .clone()
            .try_into()
            .map_err(|e: toml::de::Error| SectionError {
                section: name.to_string(),
                cause: e.message().to_string(),
            }),
    }
}

/// A resolved scenario file that could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioFileError {
    #[error("cannot read {path}: {cause}")]
    Read { path: String, cause: String },
    #[error("{path}: {cause}")]
    Parse { path: String, cause: String },
}

/// Reads the resolved scenario a process is started with: its table, and the folder relative
/// paths in it are taken from.
pub fn read_scenario_file(
    path: &std::path::Path,
) -> Result<(toml::Table, std::path::PathBuf), ScenarioFileError> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ScenarioFileError::Read {
        path: shown.clone(),
        cause: e.to_string(),
    })?;
    let table: toml::Table = toml::from_str(&text).map_err(|e| ScenarioFileError::Parse {
        path: shown,
        cause: e.to_string(),
    })?;
    Ok((
        table,
        path.parent().map(|p| p.to_path_buf()).unwrap_or_default(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 32, item 15: `/dev/zero` was read until memory ran out. A file up to the cap is
    /// read whole; one a byte longer, and a device without end, are refused naming the cap.
    #[test]
    fn an_input_file_past_the_cap_is_refused_after_reading_the_cap() {
        let d = std::env::temp_dir().join(format!("flyloop-input-cap-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let f = d.join("big.toml");
        std::fs::write(&f, vec![b'#'; MAX_INPUT_FILE_BYTES as usize]).unwrap();
        assert_eq!(
            read_input_file(&f).unwrap().len() as u64,
            MAX_INPUT_FILE_BYTES
        );
        std::fs::write(&f, vec![b'#'; MAX_INPUT_FILE_BYTES as usize + 1]).unwrap();
        let e = read_input_file(&f).unwrap_err().to_string();
        std::fs::remove_dir_all(&d).unwrap();
        assert!(e.starts_with("larger than 16 MiB"), "{e}");
        let e = read_input_file(std::path::Path::new("/dev/zero"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("larger than 16 MiB"), "{e}");
    }

    #[test]
    fn sections_default_and_refuse_unknown_fields() {
        let t: toml::Table =
            toml::from_str("[run]\nwingbeats = 50\n[clock]\nmode = \"wall\"\n").unwrap();
        let run: RunConfig = section(&t, "run").unwrap();
        assert_eq!(run.wingbeats, 50);
        let clock: ClockConfig = section(&t, "clock").unwrap();
        assert_eq!(clock.mode, ClockMode::Wall);
        let fb: FallbackConfig = section(&t, "fallback").unwrap();
        assert_eq!(fb.policy, FallbackPolicy::Hold);
        let bad: toml::Table = toml::from_str("[run]\nwingbeat = 50\n").unwrap();
        let e = section::<RunConfig>(&bad, "run").unwrap_err();
        assert!(e.cause.contains("wingbeat"), "{e}");
    }
}
