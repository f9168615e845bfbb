//! The `run`, `fly`, `validate` and `bench cosim` commands.

use anyhow::{bail, Context};
use clap::Args;
use flight::run::{self, Execution};
use flight::scenario;
use std::path::{Path, PathBuf};

/// Arguments of `flyloop run`.
#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    /// Scenario file; default: the embedded default scenario.
    pub scenario: Option<PathBuf>,
    /// Override a scenario field by its dotted path, e.g. `--set schedule.delay_wingbeats=0.25`.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub sets: Vec<String>,
    /// Run directory; default: runs/<name>-<UTC time>, e.g. runs/default-20251224T130034.500Z.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Drive the three stages in this process (the in-process twin) instead of three processes.
    #[arg(long)]
    pub in_process: bool,
    /// Put the three processes on one CPU (faster when the delay is under an exchange interval
    /// and the loop is strictly sequential; results are the same bits either way).
    #[arg(long)]
    pub pin_one_core: bool,
    /// A scripted hot swap: at this wingbeat another circuit (`--swap-circuit`) takes over.
    #[arg(long, requires = "swap_circuit")]
    pub swap_at_wingbeat: Option<u64>,
    /// The circuit (shipped name or file) that takes over at `--swap-at-wingbeat`.
    #[arg(long, requires = "swap_at_wingbeat")]
    pub swap_circuit: Option<String>,
    /// With a swap: the new circuit inherits the old one's state.
    #[arg(long)]
    pub inherit_state: bool,
    /// With a swap: the program of the new circuit process (default: the run's).
    #[arg(long)]
    pub swap_binary: Option<String>,
}

/// Arguments of `flyloop swap`.
#[derive(Debug, Clone, Args)]
pub struct SwapArgs {
    /// The running run: its run directory.
    pub run: PathBuf,
    /// The circuit (shipped name or file) that takes over.
    #[arg(long)]
    pub circuit: String,
    /// Another circuit program (a new build of flyloop-circuit, or the Python circuit's wrapper).
    #[arg(long)]
    pub binary: Option<String>,
    /// The new circuit inherits the old one's state (activities, delay lines, plastic weights).
    #[arg(long)]
    pub inherit_state: bool,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 60.0)]
    pub timeout_s: f64,
}

/// Arguments of `flyloop fly`.
#[derive(Debug, Clone, Args)]
pub struct FlyArgs {
    /// Fly with the trimmed wingstroke and no control (the only mode of `fly`).
    #[arg(long, required = true)]
    pub open_loop: bool,
    /// Wingbeats to fly (sets run.wingbeats).
    #[arg(long)]
    pub wingbeats: Option<u64>,
    /// Override a scenario field by its dotted path, e.g. `--set perturbation.pitch_deg=1`.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub sets: Vec<String>,
    /// Scenario file to start from; default: the embedded default with no perturbation.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Run directory.
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `flyloop validate`.
#[derive(Debug, Clone, Args)]
pub struct ValidateArgs {
    /// A scenario, sweep or circuit file.
    pub file: PathBuf,
    /// Overrides to check with a scenario.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub sets: Vec<String>,
}

fn print_outcome(o: &run::Outcome) {
    let s = &o.summary;
    // What the summary warns of (how the flight started) is said here too, not only in a log.
    if let Ok(v) = protocol::rundir::read_json(&o.run_dir.join(protocol::rundir::SUMMARY)) {
        for w in v["warnings"].as_array().into_iter().flatten() {
            if let Some(w) = w.as_str() {
                eprintln!("flyloop: warning: {w}");
            }
        }
    }
    eprintln!(
        "flyloop: run written to {} in {:.2} s: final pitch error {:.2} deg, RMS {:.2} deg, recovered {}{}",
        o.run_dir.display(),
        o.wall_s,
        s.pitch.final_deg,
        s.pitch.rms_deg,
        s.pitch.recovered,
        s.pitch.recovery_wingbeats.map(|w| format!(" at wingbeat {w:.1}")).unwrap_or_default()
    );
    println!("{}", o.run_dir.display());
}

pub fn run(a: &RunArgs) -> anyhow::Result<()> {
    // A sweep file (it has [[axis]]) runs as a sweep.
    if let Some(f) = a
        .scenario
        .as_deref()
        .filter(|f| studies::sweep::is_sweep_file(f))
    {
        return super::sweep::run_from_run_command(f, a.out.clone(), a.in_process, &a.sets);
    }
    let mut resolved = scenario::load(a.scenario.as_deref(), &a.sets)?;
    if let (Some(w), Some(c)) = (a.swap_at_wingbeat, &a.swap_circuit) {
        scenario::add_swap(
            &mut resolved,
            scenario::SwapConfig {
                at_wingbeat: w,
                circuit: c.clone(),
                inherit_state: a.inherit_state,
                binary: a.swap_binary.clone(),
            },
        )?;
    }
    run::check_run_name(&resolved.scenario.run.name)?;
    let dir = a
        .out
        .clone()
        .unwrap_or_else(|| scenario::default_run_dir(&resolved.scenario.run.name));
    // Once per run, before it flies: whether the schedule lets any command act later than
    // asked (it serves every delay in lockstep, so this says nothing unless that changes).
    if let Ok(sched) = protocol::schedule::Schedule::new(&resolved.scenario.schedule) {
        let raised = flight::summary::raised_by_schedule(&sched, resolved.scenario.run.wingbeats);
        if let Some(w) = raised.warning() {
            eprintln!("{w}");
        }
    }
    let mode = if a.in_process {
        Execution::InProcess
    } else {
        Execution::MultiProcess
    };
    let o = run::run_with(
        &resolved,
        &dir,
        mode,
        run::Options {
            pin_one_core: a.pin_one_core,
        },
    )?;
    print_outcome(&o);
    if resolved.scenario.clock.mode == protocol::scenario::ClockMode::Wall {
        say_late_commands(&o.run_dir);
    }
    Ok(())
}

/// Wall clock mode: how many commands arrived later than they asked to act (they acted when
/// they arrived), from the run's summary.
fn say_late_commands(run_dir: &Path) {
    let Ok(v) = protocol::rundir::read_json(&run_dir.join(protocol::rundir::SUMMARY)) else {
        return;
    };
    let r = &v["delay_raised"];
    let (Some(late), Some(of)) = (r["measurements"].as_u64(), r["of"].as_u64()) else {
        return;
    };
    eprintln!(
        "flyloop: wall clock: {late} of {of} commands arrived later than asked (Td = {} wingbeats) \
         and acted on arrival, at {} to {} wingbeats after sensing (summary.json delay_raised; \
         measured latencies in exchanges.csv latency_wall_s)",
        r["requested_delay_wingbeats"],
        r["every_applied_delay_wingbeats_min"],
        r["every_applied_delay_wingbeats_max"]
    );
}

pub fn fly(a: &FlyArgs) -> anyhow::Result<()> {
    // The command's own defaults, which a `--set` of the same path overrides.
    let mut sets: Vec<(String, String)> = ["perturbation.pitch_deg=0", "run.name=\"open-loop\""]
        .iter()
        .map(|s| (s.to_string(), format!("flyloop fly's default {s}")))
        .collect();
    if let Some(w) = a.wingbeats {
        sets.push((format!("run.wingbeats={w}"), format!("--wingbeats {w}")));
    }
    sets.extend(a.sets.iter().map(|s| (s.clone(), format!("--set {s}"))));
    let resolved = scenario::load_labelled(a.scenario.as_deref(), &sets)?;
    let o = run::run(&resolved, &a.out, Execution::OpenLoop)?;
    print_outcome(&o);
    Ok(())
}

/// `flyloop swap`: asks a running `flyloop run` (through its run directory) to hand its
/// circuit over, and waits for the answer.
pub fn swap(a: &SwapArgs) -> anyhow::Result<()> {
    let asked =
        flight::live_swap::request(&a.run, &a.circuit, a.binary.as_deref(), a.inherit_state)?;
    eprintln!(
        "flyloop swap: asked {} to hand over to {}",
        a.run.display(),
        asked.circuit
    );
    let v = asked.wait(a.timeout_s)?;
    println!("{v}");
    if v["ok"] == true {
        // What the hand-over did (and whether --inherit-state restored anything).
        if let Some(d) = v["detail"].as_str() {
            eprintln!("flyloop swap: {d}");
        }
        return Ok(());
    }
    bail!("the swap failed: {}", v["detail"]);
}

fn looks_like_circuit(path: &Path) -> anyhow::Result<bool> {
    let text = protocol::scenario::read_input_file(path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    // Not TOML at all: the scenario reader names the file and the line, as `run` does.
    let Ok(t) = toml::from_str::<toml::Table>(&text) else {
        return Ok(false);
    };
    // A circuit file's [circuit] header (name, description, no_outputs) is no scenario's
    // [circuit] section (file, params): a circuit file with no nodes is still one.
    let header = t
        .get("circuit")
        .and_then(|c| c.as_table())
        .is_some_and(|c| {
            c.contains_key("name") || c.contains_key("description") || c.contains_key("no_outputs")
        });
    Ok(header
        || t.contains_key("node")
        || t.contains_key("nodes")
        || t.contains_key("edge")
        || t.contains_key("edges"))
}

pub fn validate(a: &ValidateArgs) -> anyhow::Result<()> {
    if looks_like_circuit(&a.file)? {
        let msg = studies::circuit_tools::validate_circuit_file(&a.file)?;
        println!("{}: circuit OK: {msg}", a.file.display());
        return Ok(());
    }
    if studies::sweep::is_sweep_file(&a.file) {
        return validate_sweep(a);
    }
    let r = scenario::load(Some(&a.file), &a.sets)?;
    println!(
        "{}: scenario OK: {} wingbeats, Ts {} wb, Td {} wb, sensors {:?}, circuit {}",
        a.file.display(),
        r.scenario.run.wingbeats,
        r.scenario.schedule.sensing_interval_wingbeats,
        r.scenario.schedule.delay_wingbeats,
        r.scenario.sensors.kind,
        r.scenario.circuit.file
    );
    Ok(())
}

/// Validates a sweep the way `flyloop sweep` reads it, then every point's resolved scenario
/// (a point `run` would fail is refused here, with the same message) and every figure its
/// `[plot]` asks for, reporting every problem in one pass.
fn validate_sweep(a: &ValidateArgs) -> anyhow::Result<()> {
    let ok = studies::sweep::validate(&a.file, &a.sets)?;
    println!("{}: {ok}", a.file.display());
    Ok(())
}

/// Arguments of `flyloop settings`.
#[derive(Debug, Clone, Args)]
pub struct SettingsArgs {
    /// Print JSON (one object per setting) for tools.
    #[arg(long)]
    pub json: bool,
    /// Print the Markdown table the guide shows (docs/guide/settings.md).
    #[arg(long, conflicts_with = "json")]
    pub markdown: bool,
}

/// `flyloop settings`: every scenario setting, from the table validation checks against.
pub fn settings(a: &SettingsArgs) -> anyhow::Result<()> {
    let text = if a.json {
        format!(
            "{}\n",
            serde_json::to_string_pretty(&flight::settings_list::rows())?
        )
    } else if a.markdown {
        flight::settings_list::markdown()
    } else {
        flight::settings_list::text()
    };
    // Piped into `head` and the like: a closed pipe ends the listing, it is not an error.
    use std::io::Write;
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => r.context("cannot write the settings to stdout"),
    }
}
