//! Circuit tools (`flyloop circuit draw`, `flyloop bench circuit`, validation of a circuit
//! file) over the circuit library.

use anyhow::Context;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

/// What [`draw`] made.
#[derive(Debug, Clone, PartialEq)]
pub enum Drawing {
    /// No output file was named: the circuit's Graphviz dot text, for stdout.
    Dot(String),
    /// The file was written: the line saying so (which file, in what form).
    Written(String),
}

/// The verdict of `bench circuit` on a time per update: the budget is one update within its
/// exchange interval, half a wingbeat of the default fly (250 Hz), while the physics takes
/// about as long.
pub fn budget_verdict(seconds_per_update: f64) -> String {
    let budget_s = 0.5 / 250.0;
    let t = seconds_per_update;
    format!(
        "against the budget of one update within half a wingbeat at 250 Hz ({:.0} us): {} ({:.0} us per update, {:.3} of the budget)",
        budget_s * 1e6,
        if t <= budget_s { "met" } else { "NOT met" },
        t * 1e6,
        t / budget_s
    )
}

/// Renders dot text to SVG with Graphviz's `dot`, if it is installed.
fn graphviz_svg(dot: &str) -> anyhow::Result<Option<String>> {
    let child = Command::new("dot")
        .arg("-Tsvg")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn();
    let mut child = match child {
        Ok(c) => c,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).context("cannot start Graphviz dot"),
    };
    child
        .stdin
        .take()
        .context("no stdin for Graphviz dot")?
        .write_all(dot.as_bytes())
        .context("cannot feed Graphviz dot")?;
    let out = child.wait_with_output().context("Graphviz dot failed")?;
    if !out.status.success() {
        anyhow::bail!(
            "Graphviz dot failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    Ok(Some(
        String::from_utf8(out.stdout).context("Graphviz dot wrote non-UTF-8 SVG")?,
    ))
}

/// Draws a circuit file as a graph: its dot text, or the file `out` (`.dot`/`.gv` or `.svg`:
/// laid out by Graphviz `dot` if installed, else in flyloop's own layered layout).
pub fn draw(file: &Path, out: Option<&Path>) -> anyhow::Result<Drawing> {
    let circuit = circuit::load(&file.to_string_lossy(), Path::new(""), &BTreeMap::new())?;
    let dot = circuit::draw::to_dot(&circuit);
    let Some(out) = out else {
        return Ok(Drawing::Dot(dot));
    };
    let ext = out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let (text, how) = match ext.as_deref() {
        Some("dot") | Some("gv") => (dot, "Graphviz dot text"),
        Some("svg") => match graphviz_svg(&dot)? {
            Some(svg) => (svg, "SVG laid out by Graphviz dot"),
            None => (
                circuit::draw::to_svg(&circuit),
                "SVG in flyloop's own layered layout (Graphviz dot is not installed)",
            ),
        },
        _ => anyhow::bail!(
            "cannot tell the format of {}: name it .dot or .svg",
            out.display()
        ),
    };
    std::fs::write(out, text).with_context(|| format!("cannot write {}", out.display()))?;
    Ok(Drawing::Written(format!("wrote {} ({how})", out.display())))
}

/// Validates a circuit file; the error names the file, line and reason.
pub fn validate_circuit_file(path: &Path) -> anyhow::Result<String> {
    Ok(circuit::validate_file(path)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    use std::path::PathBuf;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("flyloop-circuit-cmds-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    #[test]
    fn validate_reports_a_summary_or_the_line() {
        let ok = validate_circuit_file(Path::new("pid-pitch")).unwrap();
        assert!(
            ok.contains("OK") && ok.contains("outputs: stroke_offset"),
            "{ok}"
        );
        let bad = scratch("bad.toml");
        std::fs::write(
            &bad,
            "[[node]]\nname = \"u\"\nkind = \"output\"\nmode = \"warp\"\n",
        )
        .unwrap();
        let e = format!("{:#}", validate_circuit_file(&bad).unwrap_err());
        let _ = std::fs::remove_file(&bad);
        assert!(e.contains(&format!("{}:4:", bad.display())), "{e}");
    }

    #[test]
    fn draw_writes_dot_and_svg_and_refuses_other_names() {
        let dot = scratch("p.dot");
        draw(Path::new("pid-3axis"), Some(&dot)).unwrap();
        let text = std::fs::read_to_string(&dot).unwrap();
        assert!(text.starts_with("digraph \"pid-3axis\""), "{text}");
        match draw(Path::new("pid-3axis"), None).unwrap() {
            Drawing::Dot(d) => assert_eq!(d, text),
            other => panic!("no dot text without an output file: {other:?}"),
        }
        let svg = scratch("p.svg");
        draw(Path::new("pid-pitch"), Some(&svg)).unwrap();
        let text = std::fs::read_to_string(&svg).unwrap();
        assert!(text.contains("<svg"), "{text}");
        assert!(text.contains("err_delayed"));
        for f in [&dot, &svg] {
            let _ = std::fs::remove_file(f);
        }
        assert!(draw(Path::new("pid-pitch"), Some(&scratch("p.png"))).is_err());
    }
}
