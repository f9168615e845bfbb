//! The asking side of a live swap (`flyloop swap`): a request file in a running run's
//! `requests/` folder, which the run's supervisor picks up, and the result file it answers in.

use crate::procs::new_run_id;
use crate::scenario::is_file_ref;
use crate::supervise::SwapRequest;
use anyhow::{bail, Context};
use std::path::{Path, PathBuf};

/// A request handed to a running run.
#[derive(Debug, Clone)]
pub struct Asked {
    /// The circuit asked for, as the run will load it (absolute when it is a file).
    pub circuit: String,
    /// Where the run writes its answer.
    pub result_file: PathBuf,
}

/// Whether `run_dir` is a multi-process run that is still running: it has a `requests/`
/// folder and its manifest does not say it has finished.
pub fn is_running(run_dir: &Path) -> bool {
    // A running run's manifest says `"finished": false` until it ends.
    let finished = protocol::rundir::read_json(&run_dir.join(protocol::rundir::MANIFEST))
        .ok()
        .is_some_and(|m| m["finished"] != serde_json::Value::Bool(false));
    run_dir.join("requests").is_dir() && !finished
}

/// Asks the running run in `run_dir` to hand its circuit over to `circuit` (a shipped name or
/// a file, taken relative to the current folder), after checking that the circuit loads.
pub fn request(
    run_dir: &Path,
    circuit: &str,
    binary: Option<&str>,
    inherit_state: bool,
) -> anyhow::Result<Asked> {
    let requests = run_dir.join("requests");
    if !is_running(run_dir) {
        bail!(
            "{} is not a running multi-process run (no requests/ folder, or it has finished: its manifest.json says so)",
            run_dir.display()
        );
    }
    let here = std::env::current_dir()?;
    let abs = |s: &str| -> String {
        if is_file_ref(s) && !Path::new(s).is_absolute() {
            here.join(s).to_string_lossy().into_owned()
        } else {
            s.to_string()
        }
    };
    let cfg = circuit::CircuitConfig {
        file: abs(circuit),
        params: Default::default(),
    };
    circuit::CircuitStage::new(&cfg, Path::new("."))
        .with_context(|| format!("--circuit {circuit:?}"))?;
    let req = SwapRequest {
        circuit: cfg.file.clone(),
        binary: binary.map(abs),
        inherit_state,
    };
    let stem = format!("swap-{}", new_run_id());
    let tmp = requests.join(format!("{stem}.tmp"));
    std::fs::write(&tmp, serde_json::to_string(&req)?)
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, requests.join(format!("{stem}.request")))
        .with_context(|| format!("cannot hand {} to the run", tmp.display()))?;
    Ok(Asked {
        circuit: req.circuit,
        result_file: requests.join(format!("{stem}.result")),
    })
}

impl Asked {
    /// Waits (at most `timeout_s`) for the run's answer: `{"ok", "successor", "detail"}`.
    pub fn wait(&self, timeout_s: f64) -> anyhow::Result<serde_json::Value> {
        let t0 = std::time::Instant::now();
        loop {
            if let Ok(text) = std::fs::read_to_string(&self.result_file) {
                return Ok(serde_json::from_str(&text)?);
            }
            if t0.elapsed().as_secs_f64() > timeout_s {
                bail!("no answer from the run within {timeout_s} s (is it still running?)");
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "flyloop-live-swap-{name}-{}",
            protocol::RunId(new_run_id())
        ));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn only_an_unfinished_run_with_a_requests_folder_is_running() {
        let d = scratch("running");
        assert!(!is_running(&d), "no requests/ folder");
        std::fs::create_dir_all(d.join("requests")).unwrap();
        assert!(is_running(&d), "no manifest yet: starting");
        std::fs::write(d.join("manifest.json"), r#"{"finished": false}"#).unwrap();
        assert!(is_running(&d));
        std::fs::write(d.join("manifest.json"), r#"{"finished": true}"#).unwrap();
        assert!(!is_running(&d));
        let e = request(&d, "pd-time-delayed", None, false).unwrap_err();
        assert!(
            format!("{e}").contains("is not a running multi-process run"),
            "{e}"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_request_names_the_circuit_and_waits_for_the_answer() {
        let d = scratch("request");
        std::fs::create_dir_all(d.join("requests")).unwrap();
        let e = request(&d, "no-such-circuit", None, false).unwrap_err();
        assert!(
            format!("{e:#}").starts_with("--circuit \"no-such-circuit\""),
            "{e:#}"
        );
        let asked = request(&d, "pid-pitch", Some("bin/circuit"), true).unwrap();
        assert_eq!(asked.circuit, "pid-pitch");
        let req = asked.result_file.with_extension("request");
        let r: SwapRequest = serde_json::from_str(&std::fs::read_to_string(&req).unwrap()).unwrap();
        assert!(r.inherit_state);
        let bin = r.binary.unwrap();
        assert!(
            Path::new(&bin).is_absolute() && bin.ends_with("bin/circuit"),
            "{bin}"
        );
        assert!(asked.wait(0.05).is_err(), "no answer yet");
        std::fs::write(&asked.result_file, r#"{"ok": true, "successor": 4}"#).unwrap();
        assert_eq!(asked.wait(0.05).unwrap()["successor"], 4);
        std::fs::remove_dir_all(&d).unwrap();
    }
}
