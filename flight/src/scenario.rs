//! Scenario files: loading (the embedded default or a file), `--set` overrides by dotted path,
//! validation into a resolved scenario, and writing the resolved copy each process reads.

use crate::settings::{self, Origin, Problem};
use anyhow::{anyhow, bail, Context};
use circuit::CircuitConfig;
use protocol::scenario::{ClockConfig, FallbackConfig, OutputConfig, RunConfig};
use protocol::schedule::{Schedule, ScheduleConfig};
use sensors::SensorsConfig;
use serde::{Deserialize, Serialize};
use sim::config::{FlyConfig, GustsConfig, PerturbationConfig};
use sim::process::SimSettings;
use std::path::{Path, PathBuf};

/// The embedded default scenario.
pub const DEFAULT_SCENARIO: &str = include_str!("../../scenarios/default.toml");

/// A whole scenario. Every section has documented defaults; unknown fields are refused.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    pub run: RunConfig,
    pub schedule: ScheduleConfig,
    pub fly: FlyConfig,
    pub perturbation: PerturbationConfig,
    /// Seeded random gusts (`[gusts]`).
    pub gusts: GustsConfig,
    pub sensors: SensorsConfig,
    pub circuit: CircuitConfig,
    pub clock: ClockConfig,
    pub fallback: FallbackConfig,
    pub output: OutputConfig,
    pub processes: ProcessesConfig,
    pub restart: RestartConfig,
    /// Scripted hot swaps of the circuit (`[[swap]]` entries).
    pub swap: Vec<SwapConfig>,
}

/// The `[restart]` section: whether the launcher restarts a lost process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RestartConfig {
    /// Restart a circuit process that died or hung (it inherits the last snapshot).
    pub circuit: bool,
    /// Restart a sensor process that died.
    pub sensors: bool,
    /// Restarts allowed in one run (0 to 100).
    pub max_restarts: u32,
    /// Wait before the first restart, seconds; doubled at every further one.
    pub backoff_s: f64,
}

impl Default for RestartConfig {
    fn default() -> Self {
        Self {
            circuit: false,
            sensors: false,
            max_restarts: 3,
            backoff_s: 0.05,
        }
    }
}

/// One scripted hot swap: at a wingbeat, another circuit takes over.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwapConfig {
    /// The wingbeat at whose start the new circuit answers (an exchange boundary).
    pub at_wingbeat: u64,
    /// A shipped circuit name or a circuit file.
    pub circuit: String,
    /// Take over the old circuit's state (activities, delay lines, plastic weights) by name.
    #[serde(default)]
    pub inherit_state: bool,
    /// Another circuit program (a new build of flyloop-circuit, or the Python circuit's
    /// wrapper); default: the run's circuit program.
    #[serde(default)]
    pub binary: Option<String>,
}

/// The `[processes]` section: which programs the launcher starts. Each entry, when given, is a
/// command line (program and leading arguments) used instead of the built-in executable; the
/// launcher appends `serve --scenario FILE --run-id ID` and the process must speak the protocol
/// (for instance the Python circuit in `circuits/python/`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessesConfig {
    pub sensors: Option<Vec<String>>,
    pub circuit: Option<Vec<String>>,
}

/// A scenario read, overridden and checked, with where it came from.
#[derive(Debug, Clone)]
pub struct Resolved {
    pub scenario: Scenario,
    /// The resolved scenario as a TOML table (what the processes read).
    pub table: toml::Table,
    /// Where it came from: a file path or "embedded default".
    pub origin: String,
    /// Where each field was written (file and line, or the override), for messages.
    pub sources: Origin,
}

/// Sets `path` (dotted) in `table` to `value` (parsed as TOML, or taken as a string).
pub fn set_dotted(table: &mut toml::Table, path: &str, value: &str) -> anyhow::Result<()> {
    let parsed: toml::Value = match toml::from_str::<toml::Table>(&format!("v = {value}")) {
        Ok(mut t) => t
            .remove("v")
            .ok_or_else(|| anyhow!("--set {path}: no value"))?,
        Err(_) => toml::Value::String(value.to_string()),
    };
    let parts: Vec<&str> = path.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        bail!("--set {path}={value}: the path must be dotted names like schedule.delay_wingbeats");
    }
    let mut t = table;
    for p in &parts[..parts.len() - 1] {
        t = t
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| anyhow!("--set {path}={value}: {p} is a value, not a section"))?;
    }
    t.insert(parts[parts.len() - 1].to_string(), parsed);
    Ok(())
}

/// Splits `key=value`.
pub fn parse_set(s: &str) -> anyhow::Result<(String, String)> {
    let (k, v) = s
        .split_once('=')
        .ok_or_else(|| anyhow!("--set {s:?}: expected dotted.key=value"))?;
    Ok((k.trim().to_string(), v.trim().to_string()))
}

/// Refuses a dotted path that two `--set` overrides give: one of them would be dropped without
/// a word (the last used to win), so the command line is refused, naming the path and both.
pub fn refuse_repeated_sets<'a>(sets: impl IntoIterator<Item = &'a str>) -> anyhow::Result<()> {
    let mut seen: std::collections::BTreeMap<String, &str> = Default::default();
    for s in sets {
        let Ok((k, _)) = parse_set(s) else { continue };
        if let Some(first) = seen.insert(k.clone(), s) {
            bail!("--set {k} is given twice (--set {first} and --set {s}): give each path once");
        }
    }
    Ok(())
}

/// Whether a scenario value names a file (and so is taken relative to the file that names it):
/// it has a path separator or ends in `.toml` or `.json`; otherwise it is a built-in name.
pub fn is_file_ref(s: &str) -> bool {
    s.contains('/') || s.ends_with(".toml") || s.ends_with(".json")
}

fn absolutize(base: &Path, s: &mut String) {
    if is_file_ref(s) && !Path::new(s.as_str()).is_absolute() {
        *s = base.join(s.as_str()).to_string_lossy().into_owned();
    }
}

/// Loads a scenario (`None`: the embedded default), applies `--set` overrides, resolves
/// relative file paths against the scenario's folder, and validates every section.
pub fn load(file: Option<&Path>, sets: &[String]) -> anyhow::Result<Resolved> {
    let labelled: Vec<(String, String)> = sets
        .iter()
        .map(|s| (s.clone(), format!("--set {s}")))
        .collect();
    load_labelled(file, &labelled)
}

/// [`load`] with overrides `(path=value, how messages name it)`: a sweep names its `[base]`
/// lines and axis values instead of `--set`.
pub fn load_labelled(file: Option<&Path>, sets: &[(String, String)]) -> anyhow::Result<Resolved> {
    let (text, origin, base) = match file {
        None => (
            DEFAULT_SCENARIO.to_string(),
            "embedded default".to_string(),
            std::env::current_dir()?,
        ),
        Some(p) => {
            if p.is_dir() {
                let scenario = p.join(protocol::rundir::SCENARIO);
                bail!(
                    "{} is a folder, not a scenario file{}",
                    p.display(),
                    if scenario.is_file() {
                        format!(
                            ": to fly its run's scenario again, give {} (with --out a new folder)",
                            scenario.display()
                        )
                    } else {
                        String::new()
                    }
                );
            }
            let text = protocol::scenario::read_input_file(p)
                .with_context(|| format!("cannot read scenario {}", p.display()))?;
            let base = p.parent().map(Path::to_path_buf).unwrap_or_default();
            let base = if base.as_os_str().is_empty() {
                std::env::current_dir()?
            } else {
                base
            };
            (text, p.display().to_string(), base)
        }
    };
    refuse_repeated_sets(
        sets.iter()
            .filter(|(_, l)| l.starts_with("--set "))
            .map(|(s, _)| s.as_str()),
    )?;
    let mut sources = Origin::file(&origin, &text);
    let mut table: toml::Table = toml::from_str(&text).map_err(|e| anyhow!("{origin}: {e}"))?;
    for (s, label) in sets {
        let (k, v) = parse_set(s).with_context(|| label.clone())?;
        set_dotted(&mut table, &k, &v).with_context(|| label.clone())?;
        sources.add_override(&k, label.clone());
    }
    // Every problem in one pass: the fields' own checks, then the checks that tie fields
    // together and the files they name, over the fields that passed (a field refused by its
    // own check is left out, so it takes its default there and is not reported twice).
    let mut found = settings::check_table(&table, true);
    let checked = if found.is_empty() {
        table.clone()
    } else {
        let mut rest = table.clone();
        for p in &found {
            remove_dotted(&mut rest, &p.path);
        }
        rest
    };
    let scenario = match into_scenario(checked, &base, &origin) {
        Ok(s) => s,
        Err(e) if found.is_empty() => return Err(e),
        // What is left does not make a scenario (a table missing a required field): the
        // fields' own problems are all there is to report.
        Err(_) => bail!("{}", sources.report(&found)),
    };
    let own = found.len();
    for p in problems(&scenario) {
        if !found[..own].iter().any(|q| q.path == p.path) {
            found.push(p);
        }
    }
    if !found.is_empty() {
        bail!("{}", sources.report(&found));
    }
    let table =
        toml::Table::try_from(&scenario).context("cannot serialize the resolved scenario")?;
    Ok(Resolved {
        scenario,
        table,
        origin,
        sources,
    })
}

/// The scenario a checked table describes, with its file paths made absolute against `base`
/// (the scenario's folder).
fn into_scenario(table: toml::Table, base: &Path, origin: &str) -> anyhow::Result<Scenario> {
    // Absolute even when the scenario was named by a relative path: the processes read the
    // resolved scenario from the run directory, where a relative `scenarios/x/../file` would
    // name nothing (a circuit file next to a scenario given as `scenarios/experiments/x.toml`
    // was looked for under the run directory before this).
    let base = &std::path::absolute(base).unwrap_or_else(|_| base.to_path_buf());
    // Every field left passed the settings' own checks, so this fails only on a field the
    // table of settings does not describe yet, or on a table a refused field was taken from.
    let mut scenario: Scenario = toml::Value::Table(table)
        .try_into()
        .map_err(|e: toml::de::Error| anyhow!("{origin}: {}", e.message()))?;
    // A preset that is not a built-in name is a file, relative to the scenario like every
    // other file.
    if matches!(
        sim::FlySpec::parse(&scenario.fly.preset),
        sim::FlySpec::Path(_)
    ) && !Path::new(&scenario.fly.preset).is_absolute()
        && !scenario.fly.preset.is_empty()
    {
        scenario.fly.preset = base
            .join(&scenario.fly.preset)
            .to_string_lossy()
            .into_owned();
    }
    if let Some(b) = scenario.fly.basis.as_mut() {
        absolutize(base, b);
    }
    if let Some(k) = scenario.fly.kinematics.as_mut() {
        absolutize(base, k);
    }
    if let Some(h) = scenario.sensors.haltere_file.as_mut() {
        absolutize(base, h);
    }
    if let Some(h) = scenario.sensors.sensilla_file.as_mut() {
        absolutize(base, h);
    }
    absolutize(base, &mut scenario.circuit.file);
    for w in scenario.swap.iter_mut() {
        absolutize(base, &mut w.circuit);
        if let Some(b) = w.binary.as_mut() {
            absolutize(base, b);
        }
    }
    for cmd in [
        &mut scenario.processes.sensors,
        &mut scenario.processes.circuit,
    ]
    .into_iter()
    .flatten()
    {
        for part in cmd.iter_mut() {
            absolutize(base, part);
        }
    }
    Ok(scenario)
}

/// Removes the field at a dotted path (`swap[1].circuit` included) from `table`, if it is there.
fn remove_dotted(table: &mut toml::Table, path: &str) {
    let parts: Vec<&str> = path.split('.').collect();
    let Some((last, head)) = parts.split_last() else {
        return;
    };
    let mut t = table;
    for p in head {
        let next = match p.split_once('[') {
            Some((name, index)) => index
                .trim_end_matches(']')
                .parse::<usize>()
                .ok()
                .and_then(|i| t.get_mut(name)?.as_array_mut()?.get_mut(i)),
            None => t.get_mut(*p),
        };
        match next.and_then(toml::Value::as_table_mut) {
            Some(inner) => t = inner,
            None => return,
        }
    }
    t.remove(*last);
}

/// Adds a scripted swap (the `flyloop run --swap-at-wingbeat` shorthand) and checks it.
pub fn add_swap(r: &mut Resolved, mut w: SwapConfig) -> anyhow::Result<()> {
    let here = std::env::current_dir()?;
    absolutize(&here, &mut w.circuit);
    if let Some(b) = w.binary.as_mut() {
        absolutize(&here, b);
    }
    r.sources.add_override(
        &format!("swap[{}]", r.scenario.swap.len()),
        "--swap-at-wingbeat".into(),
    );
    r.scenario.swap.push(w);
    let found = problems(&r.scenario);
    if !found.is_empty() {
        bail!("{}", r.sources.report(&found));
    }
    r.table =
        toml::Table::try_from(&r.scenario).context("cannot serialize the resolved scenario")?;
    Ok(())
}

/// Checks every section; the error names the field and the allowed range (the first
/// problem's; [`problems`] lists them all).
pub fn validate(s: &Scenario) -> anyhow::Result<()> {
    let table = toml::Table::try_from(s)?;
    let mut all = settings::check_table(&table, true);
    if all.is_empty() {
        all = problems(s);
    }
    match all.first() {
        None => Ok(()),
        Some(p) => bail!("{}", p.text()),
    }
}

/// Whether `program` can be started: a path to an executable file, or a name found on PATH.
pub fn check_program(program: &str) -> Result<(), String> {
    use std::os::unix::fs::PermissionsExt;
    let runnable = |p: &Path| {
        std::fs::metadata(p).is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
    };
    if program.contains('/') {
        let p = Path::new(program);
        return match std::fs::metadata(p) {
            Err(e) => Err(format!("cannot start {program}: {e}")),
            Ok(m) if !m.is_file() => Err(format!("cannot start {program}: not a file")),
            Ok(_) if !runnable(p) => Err(format!("cannot start {program}: not executable")),
            Ok(_) => Ok(()),
        };
    }
    let found = std::env::var_os("PATH")
        .map(|v| std::env::split_paths(&v).any(|d| runnable(&d.join(program))))
        .unwrap_or(false);
    if found {
        Ok(())
    } else {
        Err(format!(
            "cannot start {program}: no such program on PATH (give a path to an executable)"
        ))
    }
}

fn quoted(s: &str) -> Option<String> {
    Some(format!("{s:?}"))
}

/// The setting a message of another crate's check starts with (`fly.aero = ...`).
fn leading_path(msg: &str) -> Option<String> {
    let head: String = msg
        .chars()
        .take_while(|c| c.is_alphanumeric() || matches!(c, '.' | '_' | '[' | ']'))
        .collect();
    settings::find(&head).map(|_| head)
}

/// The checks that tie fields together and the files a run reads (presets, kinematics,
/// circuits, haltere and basis files, programs), after every field has passed
/// [`settings::check_table`]. Returns every problem found; a run refuses the same ones.
pub fn problems(s: &Scenario) -> Vec<Problem> {
    let mut out = Vec::new();
    if s.clock.mode == protocol::scenario::ClockMode::Wall
        && s.fallback.policy == protocol::scenario::FallbackPolicy::Wait
    {
        out.push(Problem::new(
            "fallback.policy",
            Some("wait".into()),
            sim::process::serve::WAIT_IN_WALL_MODE,
        ));
    }
    let here = Path::new(".");
    let schedule = schedule_problems(s, &mut out);
    sensor_problems(s, here, &mut out);
    swap_problems(s, here, &mut out);
    circuit_problems(s, here, &mut out);
    fly_problems(s, &mut out);
    if schedule.is_some() {
        sim_problems(s, here, &mut out);
    }
    out
}

/// The schedule, the delay the queues can hold, and the output rate against the steps; the
/// schedule when it is valid.
fn schedule_problems(s: &Scenario, out: &mut Vec<Problem>) -> Option<Schedule> {
    let schedule = match Schedule::new(&s.schedule) {
        Ok(sch) => Some(sch),
        Err(e) => {
            out.push(Problem::new(
                format!("schedule.{}", e.field),
                Some(e.value.clone()),
                e.reason.clone(),
            ));
            None
        }
    };
    if let Some(sch) = &schedule {
        // The sim may run ahead of its consumers by the delay; the queues must hold that.
        let n = sch.exchanges_per_wingbeat as f64;
        let max = settings::MAX_DELAY_WINGBEATS / n;
        if s.schedule.delay_wingbeats > max {
            out.push(Problem::new(
                "schedule.delay_wingbeats",
                Some(s.schedule.delay_wingbeats.to_string()),
                format!(
                    "too long; allowed: 0 to {max} wingbeats at {n} exchanges per wingbeat (the message queues hold {} exchange intervals ahead)",
                    settings::MAX_DELAY_WINGBEATS
                ),
            ));
        }
        let spw = sch.steps_per_wingbeat();
        let k = s.output.samples_per_wingbeat;
        if k == 0 || !spw.is_multiple_of(k) {
            out.push(Problem::new(
                "output.samples_per_wingbeat",
                Some(k.to_string()),
                format!("must divide the {spw} integration steps per wingbeat"),
            ));
        }
    }
    schedule
}

/// The sensor section and the files it names.
fn sensor_problems(s: &Scenario, here: &Path, out: &mut Vec<Problem>) {
    match s.sensors.validate() {
        Ok(()) => {
            if let Err(e) = sensors::SensorStage::new(&s.sensors, here) {
                out.push(Problem::new("sensors.haltere_file", None, e.to_string()));
            }
        }
        Err(sensors::SensorError::Config {
            field,
            value,
            reason,
        }) => out.push(Problem::new(
            format!("sensors.{field}"),
            Some(value),
            reason,
        )),
        Err(e) => out.push(Problem::new("sensors.haltere_file", None, e.to_string())),
    }
}

/// Each scripted swap: inside the run, with a loadable circuit and a usable binary.
fn swap_problems(s: &Scenario, here: &Path, out: &mut Vec<Problem>) {
    for (i, w) in s.swap.iter().enumerate() {
        if w.at_wingbeat == 0 || w.at_wingbeat >= s.run.wingbeats {
            out.push(Problem::new(
                format!("swap[{i}].at_wingbeat"),
                Some(w.at_wingbeat.to_string()),
                format!(
                    "outside the run; allowed: 1 to {} (run.wingbeats - 1)",
                    s.run.wingbeats.saturating_sub(1)
                ),
            ));
        }
        let cfg = circuit::CircuitConfig {
            file: w.circuit.clone(),
            params: Default::default(),
        };
        if let Err(e) = circuit::CircuitStage::new(&cfg, here) {
            out.push(Problem::new(
                format!("swap[{i}].circuit"),
                quoted(&w.circuit),
                e.to_string(),
            ));
        }
        if let Some(b) = &w.binary {
            if let Err(e) = check_program(b) {
                out.push(Problem::new(format!("swap[{i}].binary"), quoted(b), e));
            }
        }
    }
}

/// The circuit and the programs named for the processes.
fn circuit_problems(s: &Scenario, here: &Path, out: &mut Vec<Problem>) {
    match circuit::CircuitStage::new(&s.circuit, here) {
        Ok(c) => sensilla_problems(s, here, c.circuit(), "circuit.file", &s.circuit.file, out),
        Err(e) => circuit_error(s, here, e, out),
    }
    for (i, w) in s.swap.iter().enumerate() {
        let cfg = circuit::CircuitConfig {
            file: w.circuit.clone(),
            params: Default::default(),
        };
        if let Ok(c) = circuit::CircuitStage::new(&cfg, here) {
            let path = format!("swap[{i}].circuit");
            sensilla_problems(s, here, c.circuit(), &path, &w.circuit, out);
        }
    }
    processes_problems(s, out);
}

/// Sensilla nodes hear only what the sensors make: spikes exist with `sensors.kind =
/// "halteres"` only, and a node's field must be one the sensilla file has. Otherwise the node
/// would stay silent and its reflex never act.
fn sensilla_problems(
    s: &Scenario,
    here: &Path,
    c: &circuit::Circuit,
    path: &str,
    file: &str,
    out: &mut Vec<Problem>,
) {
    let nodes = c.sensilla_nodes();
    let Some(&(first, _, _)) = nodes.first() else {
        return;
    };
    if s.sensors.kind != sensors::SensorKind::Halteres {
        out.push(Problem::new(
            path,
            quoted(file),
            format!(
                "sensilla node {first:?} hears haltere sensilla, which only sensors.kind = \"halteres\" makes (sensors.kind is {:?}): set sensors.kind = \"halteres\", or use a circuit without sensilla nodes",
                format!("{:?}", s.sensors.kind).to_lowercase()
            ),
        ));
        return;
    }
    let Ok(params) = s.sensors.sensilla_params(here) else {
        return; // the sensors' own check names the file
    };
    let n = params.fields.len();
    let which = match &s.sensors.sensilla_file {
        Some(f) => format!("the sensilla file {f}"),
        None => "the default sensilla file (halteres/sensilla-drosophila.toml)".to_string(),
    };
    for (name, _, field) in nodes {
        if let Some(f) = field.filter(|f| usize::from(*f) >= n) {
            let names: Vec<String> = params
                .fields
                .iter()
                .enumerate()
                .map(|(i, x)| format!("{i} {}", x.name))
                .collect();
            out.push(Problem::new(
                path,
                quoted(file),
                format!(
                    "sensilla node {name:?} reads field {f}, which {which} does not have: allowed 0 to {} ({})",
                    n - 1,
                    names.join(", ")
                ),
            ));
        }
    }
}

fn circuit_error(s: &Scenario, here: &Path, e: circuit::CircuitError, out: &mut Vec<Problem>) {
    {
        if matches!(e, circuit::CircuitError::UnknownOverride { .. }) {
            out.push(Problem::new("circuit.params", None, e.to_string()));
        } else {
            // Every problem of the circuit file, as `flyloop validate` of the file reports them.
            let all = match circuit::load_reporting_all(&s.circuit.file, here, &s.circuit.params) {
                Err(all) => all.0,
                Ok(_) => vec![e],
            };
            for e in all {
                out.push(Problem::new(
                    "circuit.file",
                    quoted(&s.circuit.file),
                    e.to_string(),
                ));
            }
        }
    }
}

/// The programs named for the processes.
fn processes_problems(s: &Scenario, out: &mut Vec<Problem>) {
    for (role, cmd) in [
        ("sensors", &s.processes.sensors),
        ("circuit", &s.processes.circuit),
    ] {
        if let Some(program) = cmd.as_ref().and_then(|c| c.first()) {
            if let Err(e) = check_program(program) {
                out.push(Problem::new(
                    format!("processes.{role}"),
                    quoted(program),
                    e,
                ));
            }
        }
    }
}

/// The fly preset and its kinematics file.
fn fly_problems(s: &Scenario, out: &mut Vec<Problem>) {
    if s.fly.terms.is_empty() {
        out.push(Problem::new(
            "fly.terms",
            Some("[]".into()),
            format!(
                "no aerodynamic term: the wings would make no force and the fly would fall; allowed: one or more of {}",
                settings::AERO_TERMS
                    .iter()
                    .map(|t| format!("{t:?}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        ));
    }
    match sim::FlySpec::parse(&s.fly.preset) {
        sim::FlySpec::Path(p) if !p.exists() => {
            out.push(Problem::new(
                "fly.preset",
                quoted(&s.fly.preset),
                format!(
                    "not a built-in fly ({}) and no such file",
                    sim::fly::BUILTIN_FLIES
                        .iter()
                        .map(|(n, _)| *n)
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        }
        spec => {
            if let Err(e) = spec.load() {
                out.push(Problem::new(
                    "fly.preset",
                    quoted(&s.fly.preset),
                    format!("not a usable fly preset: {e}"),
                ));
            }
        }
    }
    if let Some(k) = &s.fly.kinematics {
        let loaded = sim::KinematicsFile::load(Path::new(k))
            .and_then(|f| sim::Kinematics::from_file(&f).map(|_| ()));
        if let Err(e) = loaded {
            out.push(Problem::new("fly.kinematics", quoted(k), e.to_string()));
        }
    }
}

/// What the sim's own settings check refuses (unless a problem of that field is already known).
fn sim_problems(s: &Scenario, here: &Path, out: &mut Vec<Problem>) {
    if let Ok(table) = toml::Table::try_from(s) {
        if let Err(e) = SimSettings::from_table(&table, here) {
            let msg = format!("{e:#}");
            // Messages of the sim's own checks start with their field: `path = given: why`.
            let p = match leading_path(&msg) {
                Some(path) => {
                    let rest = &msg[path.len()..];
                    match rest.strip_prefix(" = ").and_then(|r| r.split_once(": ")) {
                        Some((given, why)) => {
                            Problem::new(path, Some(given.to_string()), why.to_string())
                        }
                        None => Problem::new(
                            path,
                            None,
                            rest.trim_start_matches([':', ' ']).to_string(),
                        ),
                    }
                }
                None => Problem::new("", None, msg),
            };
            if !out.iter().any(|q| q.path == p.path) {
                out.push(p);
            }
        }
    }
}

/// Writes the resolved scenario to `path`.
pub fn write_resolved(r: &Resolved, path: &Path) -> anyhow::Result<()> {
    write_resolved_noted(r, path, None)
}

/// [`write_resolved`] with a note under the heading (comment lines): what of it the run did not
/// use.
pub fn write_resolved_noted(r: &Resolved, path: &Path, note: Option<&str>) -> anyhow::Result<()> {
    let note: String = note
        .map(|n| n.lines().map(|l| format!("# {l}\n")).collect())
        .unwrap_or_default();
    let text = format!(
        "# Resolved scenario (from {}), as every process of this run read it.\n{note}{}",
        r.origin,
        toml::to_string(&r.table)?
    );
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// The default run directory: `runs/<name>-<UTC time>`, the time in ISO 8601's basic form to
/// the millisecond (`default-20251224T130034.500Z`): readable, free of the `:` some file
/// systems refuse, and sorting as the runs were started.
pub fn default_run_dir(name: &str) -> PathBuf {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    PathBuf::from("runs").join(format!("{name}-{}", utc_stamp(t)))
}

/// `YYYYMMDDTHHMMSS.mmmZ` for a time since the Unix epoch (UTC; the proleptic Gregorian
/// calendar, by the days-to-civil conversion of H. Hinnant, "chrono-Compatible Low-Level Date
/// Algorithms").
pub fn utc_stamp(since_epoch: std::time::Duration) -> String {
    let secs = since_epoch.as_secs();
    let (days, rest) = ((secs / 86_400) as i64, secs % 86_400);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}{month:02}{day:02}T{:02}{:02}{:02}.{:03}Z",
        rest / 3600,
        rest % 3600 / 60,
        rest % 60,
        since_epoch.subsec_millis()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A run directory given where a scenario file goes is named as a folder, with its
    /// scenario.toml as the way out (it used to say "cannot read scenario ...: Is a
    /// directory").
    #[test]
    fn a_folder_given_as_the_scenario_is_named_with_its_scenario_file() {
        let d = std::env::temp_dir().join(format!("flyloop-scenario-dir-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let e = load_labelled(Some(&d), &[]).err().unwrap().to_string();
        assert!(e.contains("is a folder, not a scenario file"), "{e}");
        std::fs::write(d.join(protocol::rundir::SCENARIO), "").unwrap();
        let e = load_labelled(Some(&d), &[]).err().unwrap().to_string();
        let _ = std::fs::remove_dir_all(&d);
        assert!(e.contains("to fly its run's scenario again, give"), "{e}");
        assert!(
            e.contains(&format!("{}", d.join("scenario.toml").display())),
            "{e}"
        );
    }

    /// Issue 32, item 25: run folders were named by a Unix timestamp (`default-1766581234-500`).
    /// The stamp is the UTC time, checked against dates worked out by hand (a leap day, the
    /// epoch, the last second of a century), and sorts as the times do.
    #[test]
    fn a_run_folder_is_named_by_its_readable_utc_time() {
        use std::time::Duration;
        for (secs, ms, want) in [
            (0, 0, "19700101T000000.000Z"),
            (1_766_581_234, 500, "20251224T130034.500Z"),
            (951_782_400, 7, "20000229T000000.007Z"),
            (4_102_444_799, 999, "20991231T235959.999Z"),
        ] {
            let t = Duration::from_secs(secs) + Duration::from_millis(ms);
            assert_eq!(utc_stamp(t), want);
        }
        let mut earlier = utc_stamp(Duration::ZERO);
        for secs in (0..4_102_444_800u64).step_by(86_399 * 37) {
            let now = utc_stamp(Duration::from_secs(secs));
            assert!(now >= earlier, "{now} before {earlier}");
            earlier = now;
        }
        let d = default_run_dir("default");
        let n = d.file_name().unwrap().to_string_lossy().into_owned();
        assert!(
            n.starts_with("default-20") && n.ends_with('Z') && n.len() == 28,
            "{n}"
        );
    }

    #[test]
    fn dotted_set_overrides_and_types_values() {
        let mut t: toml::Table = toml::from_str(DEFAULT_SCENARIO).unwrap();
        set_dotted(&mut t, "schedule.delay_wingbeats", "0.25").unwrap();
        set_dotted(&mut t, "sensors.kind", "halteres").unwrap();
        set_dotted(&mut t, "circuit.params.K_P", "0.5").unwrap();
        assert_eq!(t["schedule"]["delay_wingbeats"].as_float(), Some(0.25));
        assert_eq!(t["sensors"]["kind"].as_str(), Some("halteres"));
        assert_eq!(t["circuit"]["params"]["K_P"].as_float(), Some(0.5));
        assert!(set_dotted(&mut t, "run.wingbeats.x", "1").is_err());
    }
}

#[cfg(test)]
mod settings_tests {
    //! The settings table against the scenario's own fields and the embedded default.
    use crate::settings::{check_table, find, Origin, SETTINGS};

    fn leaves(prefix: &str, t: &toml::Table, out: &mut Vec<String>) {
        for (k, v) in t {
            let p = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                toml::Value::Table(inner) if p != "circuit.params" => leaves(&p, inner, out),
                _ => out.push(p),
            }
        }
    }

    /// A field added to a scenario section without a row here would be refused as unknown:
    /// every field of the default scenario (and of a pulse and a swap) must have its row.
    #[test]
    fn every_scenario_field_has_a_setting() {
        let mut s = crate::scenario::Scenario::default();
        s.perturbation.pulse = Some(sim::config::PulseConfig {
            start_wingbeats: 1.0,
            duration_wingbeats: 0.5,
            torque_body_nm: [0.0, 1e-10, 0.0],
        });
        s.swap.push(crate::scenario::SwapConfig {
            at_wingbeat: 2,
            circuit: "pid-pitch".into(),
            inherit_state: false,
            binary: Some("x".into()),
        });
        s.fly.kinematics = Some("k.toml".into());
        s.fly.basis = Some("b.toml".into());
        s.sensors.haltere_file = Some("h.toml".into());
        s.sensors.lowpass_hz = Some(1.0);
        s.sensors.cancel_reafference = Some(true);
        s.sensors.adaptation_wingbeats = Some(10.0);
        s.sensors.attitude_leak_wingbeats = Some(6.0);
        s.sensors.decoder_lead_wingbeats = Some(0.5);
        s.sensors.efference_copy = Some(true);
        s.sensors.lateral_lead_wingbeats = Some(0.0);
        s.sensors.roll_leak_wingbeats = Some(60.0);
        s.sensors.efference_switching = Some(true);
        s.sensors.sensilla_file = Some("s.toml".into());
        s.processes.sensors = Some(vec!["a".into()]);
        s.processes.circuit = Some(vec!["b".into()]);
        let t = toml::Table::try_from(&s).unwrap();
        let mut paths = Vec::new();
        leaves("", &t, &mut paths);
        for p in &paths {
            if p == "swap" {
                continue;
            }
            assert!(find(p).is_some(), "{p} has no row in SETTINGS");
        }
        for k in t["swap"].as_array().unwrap()[0].as_table().unwrap().keys() {
            assert!(find(&format!("swap[0].{k}")).is_some(), "swap.{k}");
        }
        // Every optional row is optional in the struct too: the table above set them all.
        for set in SETTINGS {
            if !set.path.starts_with("swap[]") {
                let p = set.path.to_string();
                assert!(paths.contains(&p), "{p} is listed but not a scenario field");
            }
        }
        assert!(
            check_table(&t, true).is_empty(),
            "{:?}",
            check_table(&t, true)
        );
    }

    /// Issue 32, item 17: the gusts' standard deviations had two ranges (the table: -max to
    /// max; the sim: 0 to max). The table's range is the sim's, in the same words.
    #[test]
    fn the_gust_deviations_have_the_range_the_sim_enforces() {
        for (path, field) in [("gusts.torque_sd_body_nm", 0), ("gusts.force_sd_body_n", 1)] {
            let allowed = find(path).unwrap().ty.allowed();
            let mut g = sim::config::GustsConfig {
                rate_per_wingbeat: 1.0,
                ..Default::default()
            };
            let sd = if field == 0 {
                &mut g.torque_sd_body_nm
            } else {
                &mut g.force_sd_body_n
            };
            sd[1] = -1e-12;
            let e = g.gusts(10.0).unwrap_err().to_string();
            assert!(
                e.contains(&format!("allowed: {allowed} (")),
                "{e} / {allowed}"
            );
            let mut t: toml::Table = toml::from_str(crate::scenario::DEFAULT_SCENARIO).unwrap();
            crate::scenario::set_dotted(&mut t, path, "[0.0, -1e-12, 0.0]").unwrap();
            let p = check_table(&t, true);
            assert_eq!(p.len(), 1, "{p:?}");
            assert!(
                p[0].text().contains(&format!("allowed: {allowed} (")),
                "{p:?}"
            );
        }
    }

    #[test]
    fn the_embedded_default_passes_and_problems_are_all_reported_with_lines() {
        let t: toml::Table = toml::from_str(crate::scenario::DEFAULT_SCENARIO).unwrap();
        assert!(check_table(&t, true).is_empty());
        let text = "[run]\nwingbeats = -1\n\n[clock]\nmode = \"fast\"\nslowdown = inf\n";
        let t: toml::Table = toml::from_str(text).unwrap();
        let p = check_table(&t, true);
        let o = Origin::file("f.toml", text);
        let r = o.report(&p);
        assert!(r.starts_with("f.toml: 3 problems:"), "{r}");
        assert!(
            r.contains("f.toml:2: run.wingbeats = -1: out of range; allowed: 1 to 100000"),
            "{r}"
        );
        assert!(r.contains("f.toml:5: clock.mode = \"fast\""), "{r}");
        assert!(
            r.contains("f.toml:6: clock.slowdown = inf: not a finite number"),
            "{r}"
        );
        // A table made by an override: its missing fields are the override's.
        let mut t: toml::Table = toml::from_str(crate::scenario::DEFAULT_SCENARIO).unwrap();
        crate::scenario::set_dotted(&mut t, "perturbation.pulse.start_wingbeats", "1").unwrap();
        let mut o = Origin::file("d.toml", crate::scenario::DEFAULT_SCENARIO);
        o.add_override(
            "perturbation.pulse.start_wingbeats",
            "--set perturbation.pulse.start_wingbeats=1".into(),
        );
        let r = o.report(&check_table(&t, true));
        assert!(
            r.contains("--set perturbation.pulse.start_wingbeats=1: perturbation.pulse.duration_wingbeats: missing"),
            "{r}"
        );
    }
}
