//! Helpers for flyloop's end-to-end tests: they run the real executables.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// The folder with the workspace's executables, built on first use with the same profile as
/// the running test (so `cargo test --workspace` alone is enough).
pub fn bin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let exe = std::env::current_exe().expect("test executable path");
        // target/<profile>/deps/<test> -> target/<profile>
        let dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("target folder")
            .to_path_buf();
        let release = dir.file_name().is_some_and(|n| n == "release");
        let mut cmd = Command::new(env!("CARGO"));
        cmd.args(["build", "--workspace", "--bins", "--quiet"])
            .current_dir(env!("CARGO_MANIFEST_DIR"));
        if release {
            cmd.arg("--release");
        }
        let out = cmd.output().expect("run cargo build");
        assert!(
            out.status.success(),
            "cargo build failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        dir
    })
}

/// The `flyloop` executable.
pub fn flyloop() -> Command {
    Command::new(bin_dir().join("flyloop"))
}

/// A fresh, empty scratch folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir()
        .join("flyloop-tests")
        .join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create scratch folder");
    d
}

/// Runs `flyloop` with `args`; panics with its stderr when it fails.
pub fn run_ok(args: &[&str]) -> String {
    let out = flyloop().args(args).output().expect("start flyloop");
    assert!(
        out.status.success(),
        "flyloop {} failed ({}):\n{}",
        args.join(" "),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Runs `flyloop` with `args`, expecting failure; returns stderr.
pub fn run_err(args: &[&str]) -> String {
    let out = flyloop().args(args).output().expect("start flyloop");
    assert!(
        !out.status.success(),
        "flyloop {} should have failed",
        args.join(" ")
    );
    String::from_utf8_lossy(&out.stderr).into_owned()
}

pub use protocol::rundir;

/// Reads a run's `summary.json`.
pub fn summary(run_dir: &Path) -> serde_json::Value {
    rundir::read_json(&run_dir.join(rundir::SUMMARY)).unwrap_or_else(|e| panic!("{e}"))
}

/// A run's `events.jsonl`, every line parsed (through the run directory's reader).
pub fn events(run_dir: &Path) -> Vec<serde_json::Value> {
    rundir::read_events(&run_dir.join(rundir::EVENTS))
        .unwrap_or_else(|e| panic!("{e}"))
        .into_iter()
        .map(|e| e.value)
        .collect()
}

/// A CSV file as header and rows of fields. A run directory's `timeseries.csv` and
/// `exchanges.csv` are read through [`rundir::Csv`] (header checked against the schema, a
/// cut-off last line left out); any other table (a sweep's `results.csv`, ...) as it is.
pub fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let schema = match path.file_name().and_then(|n| n.to_str()) {
        Some(rundir::TIMESERIES) => Some(rundir::Schema::Timeseries),
        Some(rundir::EXCHANGES) => Some(rundir::Schema::Exchanges),
        _ => None,
    };
    if let Some(schema) = schema {
        let c = rundir::Csv::open(path, schema).unwrap_or_else(|e| panic!("{e}"));
        return (c.header().to_vec(), c.rows().to_vec());
    }
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap_or_default()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    (header, rows)
}

/// Shared-memory files of flyloop runs still present.
pub fn leftover_shm() -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with("flyloop_"))
                .collect()
        })
        .unwrap_or_default()
}
