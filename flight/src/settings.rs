//! Every scenario setting in one table: its dotted path, type, unit, allowed range and meaning.
//!
//! The table is what `flyloop settings` prints and what validation checks every scenario
//! against before anything else reads it, so the list and the checks cannot drift apart.
//! A check reports every problem of a table at once, each with its dotted path, the value
//! given and what is allowed; [`Origin`] turns a path into where it was written (the file and
//! line, or the `--set` override). Checks that tie several fields together (the schedule's
//! whole steps, a swap inside the run, files that must load) follow in
//! `scenario::validate`.

use std::collections::BTreeMap;

/// The queue-limited largest delay at one exchange per wingbeat (the tightest limit is
/// checked with the exchange count, in `scenario::validate`).
pub const MAX_DELAY_WINGBEATS: f64 = (protocol::services::QUEUE_DEPTH / 2 - 2) as f64;
const MAX_STEPS: i64 = protocol::sim_to_sensors::MAX_STEPS_PER_INTERVAL as i64;
const MAX_WINGBEATS: i64 = 100_000;
/// The longest `run.name`, bytes: the run folder's name is the label and its time (about 25
/// bytes more), and a file name may be at most 255 bytes.
pub const MAX_LABEL_BYTES: usize = 128;
pub use sim::config::{GUST_FORCE_SD_MAX_N, GUST_TORQUE_SD_MAX_NM};

/// What a setting holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Ty {
    /// A whole number from `min` to `max`; with `zero`, 0 is also allowed (it means "off" or
    /// "derived").
    Int {
        min: i64,
        max: i64,
        zero: bool,
    },
    /// One of these whole numbers.
    IntSet(&'static [i64]),
    /// A finite number from `min` to `max` (`min` itself excluded when `open`); with `zero`,
    /// 0 is also allowed.
    Float {
        min: f64,
        max: f64,
        open: bool,
        zero: bool,
    },
    /// Three finite numbers, each from `min` to `max`.
    Vec3 {
        min: f64,
        max: f64,
    },
    Bool,
    /// Text: a name or a file path.
    Text,
    /// A file path, relative to the scenario's folder.
    File,
    /// A program: a path, or a name found on PATH.
    Program,
    /// A label that becomes a folder name: no path separators.
    Label,
    /// One of these words.
    Enum(&'static [&'static str]),
    /// A list of these words, each at most once.
    EnumList(&'static [&'static str]),
    /// A command line: a non-empty list of strings, the program first.
    Command,
    /// A table of names to finite numbers.
    Params,
}

/// One setting.
#[derive(Debug, Clone, Copy)]
pub struct Setting {
    /// Dotted path; `swap[]` stands for every `[[swap]]` entry.
    pub path: &'static str,
    pub ty: Ty,
    pub unit: &'static str,
    /// May be left out, meaning "none" (not the same as any value).
    pub optional: bool,
    /// Must be given whenever its table is (the members of `perturbation.pulse` and `swap`).
    pub required: bool,
    pub meaning: &'static str,
}

const fn s(path: &'static str, ty: Ty, unit: &'static str, meaning: &'static str) -> Setting {
    Setting {
        path,
        ty,
        unit,
        optional: false,
        required: false,
        meaning,
    }
}

const fn opt(path: &'static str, ty: Ty, unit: &'static str, meaning: &'static str) -> Setting {
    Setting {
        optional: true,
        ..s(path, ty, unit, meaning)
    }
}

const fn req(path: &'static str, ty: Ty, unit: &'static str, meaning: &'static str) -> Setting {
    Setting {
        required: true,
        ..s(path, ty, unit, meaning)
    }
}

const fn int(min: i64, max: i64) -> Ty {
    Ty::Int {
        min,
        max,
        zero: false,
    }
}

const fn num(min: f64, max: f64) -> Ty {
    Ty::Float {
        min,
        max,
        open: false,
        zero: false,
    }
}

/// Three numbers, each from `-max` to `max`.
const fn vec3(max: f64) -> Ty {
    Ty::Vec3 { min: -max, max }
}

/// More than `min`, at most `max`.
const fn above(min: f64, max: f64) -> Ty {
    Ty::Float {
        min,
        max,
        open: true,
        zero: false,
    }
}

/// The words `fly.terms` takes.
pub const AERO_TERMS: &[&str] = &["translational", "rotational", "added-mass"];

/// Every scenario setting.
pub const SETTINGS: &[Setting] = &[
    s("run.wingbeats", int(1, MAX_WINGBEATS), "wingbeats", "duration of the flight"),
    s("run.name", Ty::Label, "", "a label for the run: the manifest's name and the default run directory's"),
    s("schedule.exchanges_per_wingbeat", Ty::IntSet(&[1, 2, 4, 8]), "per wingbeat", "exchange intervals per wingbeat n (the exchange period T/n must divide the wingbeat)"),
    s("schedule.steps_per_interval", Ty::Int { min: 4, max: MAX_STEPS, zero: true }, "steps", "integration steps per exchange interval; 0: steps_per_wingbeat / exchanges_per_wingbeat"),
    s("schedule.steps_per_wingbeat", int(4, 8 * MAX_STEPS), "steps", "integration steps per wingbeat (used when steps_per_interval is 0); a multiple of exchanges_per_wingbeat"),
    s("schedule.sensing_interval_wingbeats", above(0.0, MAX_WINGBEATS as f64), "wingbeats", "sensing interval Ts (at least one integration step)"),
    s("schedule.sensing_offset_wingbeats", num(0.0, MAX_WINGBEATS as f64), "wingbeats", "time of the first measurement t0 (the older name of the sensing phase, allowed past a wingbeat); give it or sensing_phase_wingbeats, not both"),
    s("schedule.sensing_phase_wingbeats", num(0.0, 1.0), "wingbeats", "sensing phase: where in the wingbeat the first sample falls, less than 1 (0: the back stroke reversal, 0.5: the front one)"),
    s("schedule.delay_wingbeats", num(0.0, MAX_DELAY_WINGBEATS), "wingbeats", "delay Td from sensing to action, flown to the step from 0 up (a command due before the next exchange boundary adds one at its sample); at most 30 / exchanges_per_wingbeat (the message queues' depth)"),
    s("schedule.blend_wingbeats", above(0.0, 1.0), "wingbeats", "duration of the smooth (C2) blend of a command change"),
    s("fly.preset", Ty::Text, "", "a built-in fly (cornell, flybody, beatus-flysim) or a fly preset file"),
    opt("fly.kinematics", Ty::File, "", "a kinematics file (as `flyloop trim` writes); none: trim the preset at start"),
    s("fly.aero", Ty::Enum(&["dickinson1999", "plate"]), "", "translational force coefficients"),
    s("fly.terms", Ty::EnumList(AERO_TERMS), "", "aerodynamic terms in use"),
    s("fly.gravity", Ty::Bool, "", "gravity on or off"),
    opt("fly.basis", Ty::File, "", "a basis file whose modes are added to the hand-made ones by slot"),
    s("fly.hover_start", Ty::Enum(&["periodic-orbit", "held-body-mean"]), "", "where the unperturbed flight starts: its periodic orbit (Newton shooting) or the trimmed pitch with the held body's mean momenta"),
    s("perturbation.pitch_deg", num(-180.0, 180.0), "deg", "initial pitch offset from trimmed hover, nose up positive"),
    s("perturbation.roll_deg", num(-180.0, 180.0), "deg", "initial roll, right wing down positive"),
    s("perturbation.yaw_deg", num(-180.0, 180.0), "deg", "initial yaw, nose left positive"),
    s("perturbation.omega_body_deg_s", vec3(20_000.0), "deg/s", "initial body angular velocity [x, y, z], body frame"),
    req("perturbation.pulse.start_wingbeats", num(0.0, MAX_WINGBEATS as f64), "wingbeats", "start of a torque pulse (the pulse table is optional)"),
    req("perturbation.pulse.duration_wingbeats", above(0.0, MAX_WINGBEATS as f64), "wingbeats", "duration of the torque pulse"),
    req("perturbation.pulse.torque_body_nm", vec3(1e-5), "N m", "torque of the pulse [x, y, z], body frame"),
    s("gusts.seed", int(0, i64::MAX), "", "seed of the gusts' generator (xoshiro256** seeded by splitmix64; independent of sensors.seed)"),
    s("gusts.rate_per_wingbeat", num(0.0, 4.0), "per wingbeat", "mean gust pulses per wingbeat: start times a Poisson process (exponential waiting times) from time 0 to the run's end; 0: no gusts"),
    s("gusts.duration_wingbeats", above(0.0, 100.0), "wingbeats", "duration of every gust pulse (constant torque and force while it acts; overlapping pulses add)"),
    s("gusts.torque_sd_body_nm", Ty::Vec3 { min: 0.0, max: GUST_TORQUE_SD_MAX_NM }, "N m", "standard deviation of each gust pulse's torque component [x, y, z], body frame (independent Gaussians of mean 0)"),
    s("gusts.force_sd_body_n", Ty::Vec3 { min: 0.0, max: GUST_FORCE_SD_MAX_N }, "N", "standard deviation of each gust pulse's force component [x, y, z], body frame, at the fly's centre of mass (independent Gaussians of mean 0)"),
    s("sensors.kind", Ty::Enum(&["halteres", "gyro", "attitude"]), "", "which afferents feed the circuit: decoded haltere signals, true rates, or true attitude and rates"),
    opt("sensors.haltere_file", Ty::File, "", "haltere parameter file (kind halteres); none: the embedded Dickinson-lab set"),
    s("sensors.rate_noise_rad_s", num(0.0, 100.0), "rad/s", "white noise on each rate slot"),
    s("sensors.angle_noise_rad", num(0.0, std::f64::consts::PI), "rad", "white noise on each angle slot"),
    s("sensors.seed", int(0, i64::MAX), "", "seed of every noise stream"),
    opt("sensors.lowpass_hz", above(0.0, 1e5), "Hz", "first-order low-pass on the raw signal (halteres: sensilla forces; gyro: rates); none: no filter"),
    opt("sensors.cancel_reafference", Ty::Bool, "", "kind halteres: subtract the steady-flight reading taken over the first wingbeat; none: on"),
    opt("sensors.adaptation_wingbeats", num(1.0, 1e6), "wingbeats", "kind halteres: time constant of the steady-flight reading's adaptation; none: held as taken"),
    opt("sensors.attitude_leak_wingbeats", Ty::Float { min: 1.0, max: 1e6, open: false, zero: true }, "wingbeats", "kind halteres: leak of the integrated pitch towards hover (the roll's is roll_leak_wingbeats); 0: off; none: 6"),
    opt("sensors.decoder_lead_wingbeats", num(0.0, 1.0), "wingbeats", "kind halteres: lead of the haltere pitch reading; 0: off; none: 0.5"),
    opt("sensors.efference_copy", Ty::Bool, "", "kind halteres: take off every reading the reading of the fly's own wingbeat (the hover's and its steering's), calibrated at the start on the scenario's own body; false: the steady-flight reading of the first wingbeat and no steering copy; none: on"),
    opt("sensors.lateral_lead_wingbeats", num(0.0, 1.0), "wingbeats", "kind halteres: lead of the roll and yaw readings; 0: off; none: 0"),
    opt("sensors.roll_leak_wingbeats", Ty::Float { min: 1.0, max: 1e6, open: false, zero: true }, "wingbeats", "kind halteres: leak of the integrated roll towards level; 0: off; none: 60"),
    opt("sensors.efference_switching", Ty::Bool, "", "kind halteres: calibrate the efference copy also on commands switched when the schedule's commands act, per phase of the window's end, on the asymmetry of the window's halves and of the cycle before; none: off (held commands, whole window)"),
    opt("sensors.sensilla_file", Ty::File, "", "kind halteres: campaniform sensilla parameter file (spiking afferents); none: the built-in halteres/sensilla-drosophila.toml"),
    s("circuit.file", Ty::Text, "", "a shipped circuit (pd-time-delayed, pd-time-delayed-3axis, pd-time-delayed-3axis-linear, pid-pitch, pid-3axis, b1-reflex, b1-reflex-silenced, b1-reflex-yaw-silenced, b1-reflex-pitch, b1-reflex-pitch-silenced, b1-reflex-unilateral) or a circuit file"),
    s("circuit.params", Ty::Params, "", "circuit.params.NAME = value replaces the circuit file's [params] NAME (a name the file does not have is refused)"),
    s("clock.mode", Ty::Enum(&["lockstep", "wall"]), "", "lockstep (deterministic) or wall (paced against the wall clock, real latencies)"),
    s("clock.slowdown", num(1.0, 1e6), "wall s per sim s", "in wall mode: wall seconds per simulated second"),
    s("fallback.policy", Ty::Enum(&["hold", "open-loop", "wait"]), "", "what the sim does when a peer dies or falls silent: keep the last command, the trimmed wingstroke, or wait for a replacement"),
    s("fallback.silent_after_s", above(0.0, 3600.0), "s", "wall-clock seconds without a message before a peer counts as silent"),
    s("output.samples_per_wingbeat", int(1, 8 * MAX_STEPS), "per wingbeat", "rows of timeseries.csv per wingbeat (must divide the integration steps per wingbeat)"),
    s("output.level", Ty::Enum(&["summary", "series", "full"]), "", "which files the run writes (summary.json is the same at every level): summary (summary.json, scenario.toml, manifest.json, events.jsonl, sim.json, timing.json), series (plus timeseries.csv and exchanges.csv), full (plus plot.png and plot.svg); a sweep's points default to summary"),
    opt("processes.sensors", Ty::Command, "", "a command line started instead of flyloop-sensors; none: the built-in"),
    opt("processes.circuit", Ty::Command, "", "a command line started instead of flyloop-circuit (for instance the Python circuit); none: the built-in"),
    s("restart.circuit", Ty::Bool, "", "restart a circuit process that died or hung (it inherits the last snapshot)"),
    s("restart.sensors", Ty::Bool, "", "restart a sensor process that died"),
    s("restart.max_restarts", int(0, 100), "", "restarts allowed in one run"),
    s("restart.backoff_s", num(0.0, 60.0), "s", "wait before the first restart, doubled at every further one"),
    req("swap[].at_wingbeat", int(1, MAX_WINGBEATS), "wingbeats", "[[swap]]: the wingbeat at whose start another circuit answers (inside the run)"),
    req("swap[].circuit", Ty::Text, "", "[[swap]]: the shipped circuit or circuit file that takes over"),
    s("swap[].inherit_state", Ty::Bool, "", "[[swap]]: take over the old circuit's state by name"),
    opt("swap[].binary", Ty::Program, "", "[[swap]]: another circuit program; none: the run's"),
];

/// The setting at `path` (`swap[3].circuit` finds `swap[].circuit`).
pub fn find(path: &str) -> Option<&'static Setting> {
    let generic = generic_path(path);
    SETTINGS.iter().find(|s| s.path == generic)
}

/// `swap[3].circuit` -> `swap[].circuit`.
pub fn generic_path(path: &str) -> String {
    let mut out = String::with_capacity(path.len());
    let mut in_index = false;
    for c in path.chars() {
        match c {
            '[' => {
                in_index = true;
                out.push('[');
            }
            ']' => {
                in_index = false;
                out.push(']');
            }
            _ if in_index => {}
            _ => out.push(c),
        }
    }
    out
}

fn fmt_num(x: f64) -> String {
    if x == f64::MAX {
        "any".into()
    } else if x != 0.0 && (x.abs() >= 1e6 || x.abs() < 1e-3) {
        format!("{x:e}")
    } else if x == std::f64::consts::PI {
        "pi".into()
    } else {
        format!("{x}")
    }
}

fn words(list: &[&str]) -> String {
    let q: Vec<String> = list.iter().map(|w| format!("\"{w}\"")).collect();
    match q.len() {
        0 => String::new(),
        1 => q[0].clone(),
        n => format!("{} or {}", q[..n - 1].join(", "), q[n - 1]),
    }
}

impl Ty {
    /// The type, as `flyloop settings` shows it.
    pub fn name(&self) -> &'static str {
        match self {
            Ty::Int { .. } | Ty::IntSet(_) => "integer",
            Ty::Float { .. } => "number",
            Ty::Vec3 { .. } => "[number, number, number]",
            Ty::Bool => "boolean",
            Ty::Text | Ty::Label | Ty::File | Ty::Program => "string",
            Ty::Enum(_) => "string (one of)",
            Ty::EnumList(_) => "list of strings",
            Ty::Command => "list of strings (program, arguments)",
            Ty::Params => "table of numbers",
        }
    }

    /// What is allowed, in words.
    pub fn allowed(&self) -> String {
        match *self {
            Ty::Int { min, max, zero } => {
                let r = if max == i64::MAX {
                    format!("{min} or more")
                } else {
                    format!("{min} to {max}")
                };
                if zero {
                    format!("0 or {r}")
                } else {
                    r
                }
            }
            Ty::IntSet(v) => {
                let t: Vec<String> = v.iter().map(|x| x.to_string()).collect();
                match t.len() {
                    1 => t[0].clone(),
                    n => format!("{} or {}", t[..n - 1].join(", "), t[n - 1]),
                }
            }
            Ty::Float {
                min,
                max,
                open,
                zero,
            } => {
                let r = if open {
                    format!("more than {}, at most {}", fmt_num(min), fmt_num(max))
                } else {
                    format!("{} to {}", fmt_num(min), fmt_num(max))
                };
                if zero {
                    format!("0 or {r}")
                } else {
                    r
                }
            }
            Ty::Vec3 { min, max } => {
                format!("3 numbers, each {} to {}", fmt_num(min), fmt_num(max))
            }
            Ty::Bool => "true or false".into(),
            Ty::Text => "a name or a file path".into(),
            Ty::File => "a file path (relative: to the scenario's folder)".into(),
            Ty::Program => "a program: a path, or a name found on PATH".into(),
            Ty::Label => format!(
                "a non-empty name of at most {MAX_LABEL_BYTES} bytes, without '/', '\\' or \"..\""
            ),
            Ty::Enum(w) => words(w),
            Ty::EnumList(w) => format!("any of {}, each at most once", words(w)),
            Ty::Command => "a non-empty list: the program, then its leading arguments".into(),
            Ty::Params => "NAME = a finite number, for names in the circuit file's [params]".into(),
        }
    }
}

/// A problem with one field.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// Dotted path (`swap[0].circuit`); empty for the whole scenario.
    pub path: String,
    /// What was given (TOML text), if anything.
    pub given: Option<String>,
    /// What is wrong and what is allowed.
    pub reason: String,
}

impl Problem {
    pub fn new(path: impl Into<String>, given: Option<String>, reason: impl Into<String>) -> Self {
        Self {
            path: path.into(),
            given,
            reason: reason.into(),
        }
    }

    /// `path = given: reason`.
    pub fn text(&self) -> String {
        match (&self.given, self.path.is_empty()) {
            (_, true) => self.reason.clone(),
            (Some(g), false) => format!("{} = {g}: {}", self.path, self.reason),
            (None, false) => format!("{}: {}", self.path, self.reason),
        }
    }
}

/// A value as messages show it (long ones cut, large floats in exponent form).
pub fn shown(v: &toml::Value) -> String {
    let t = match v {
        toml::Value::Float(x) if x.is_finite() && x.abs() >= 1e16 => format!("{x:e}"),
        toml::Value::Array(a) => {
            format!("[{}]", a.iter().map(shown).collect::<Vec<_>>().join(", "))
        }
        _ => v.to_string(),
    };
    if t.len() > 80 {
        format!("{}...", &t[..t.floor_char_boundary(77)])
    } else {
        t
    }
}

fn type_word(v: &toml::Value) -> &'static str {
    match v {
        toml::Value::String(_) => "a string",
        toml::Value::Integer(_) => "an integer",
        toml::Value::Float(_) => "a number",
        toml::Value::Boolean(_) => "a boolean",
        toml::Value::Datetime(_) => "a date",
        toml::Value::Array(_) => "a list",
        toml::Value::Table(_) => "a table",
    }
}

fn as_number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(x) => Some(*x),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

fn in_float_range(x: f64, min: f64, max: f64, open: bool, zero: bool) -> bool {
    x.is_finite() && ((zero && x == 0.0) || ((if open { x > min } else { x >= min }) && x <= max))
}

/// Checks one value against its setting; `ranges: false` checks only the type.
/// What a refused value is reported with: its path, the value, and what is allowed.
struct Refusal<'a> {
    path: &'a str,
    v: &'a toml::Value,
    allowed: String,
    unit: String,
}

impl Refusal<'_> {
    fn bad(&self, reason: String) -> Problem {
        Problem::new(self.path, Some(shown(self.v)), reason)
    }

    fn wrong_type(&self, expected: &str) -> Problem {
        self.bad(format!(
            "{} where {expected} is expected; allowed: {}{}",
            type_word(self.v),
            self.allowed,
            self.unit
        ))
    }
}

fn check_value(path: &str, set: &Setting, v: &toml::Value, ranges: bool, out: &mut Vec<Problem>) {
    let r = Refusal {
        path,
        v,
        allowed: set.ty.allowed(),
        unit: if set.unit.is_empty() {
            String::new()
        } else {
            format!(" ({})", set.unit)
        },
    };
    match set.ty {
        Ty::Int { .. } | Ty::IntSet(_) | Ty::Float { .. } | Ty::Vec3 { .. } => {
            check_number(&r, &set.ty, ranges, out)
        }
        Ty::Bool | Ty::Text | Ty::File | Ty::Program | Ty::Label | Ty::Enum(_) => {
            check_word(&r, &set.ty, out)
        }
        Ty::EnumList(_) | Ty::Command | Ty::Params => check_list(&r, &set.ty, out),
    }
}

/// Numbers: integers, sets of integers, floats and 3-vectors, in range when `ranges`.
fn check_number(r: &Refusal, ty: &Ty, ranges: bool, out: &mut Vec<Problem>) {
    let (v, allowed, unit) = (r.v, &r.allowed, &r.unit);
    let bad = |reason: String| r.bad(reason);
    let wrong_type = |expected: &str| r.wrong_type(expected);
    match *ty {
        Ty::Int { min, max, zero } => match v {
            toml::Value::Integer(i) => {
                if ranges && !((zero && *i == 0) || (*i >= min && *i <= max)) {
                    out.push(bad(format!("out of range; allowed: {allowed}{unit}")));
                }
            }
            toml::Value::Float(x) if x.is_finite() && x.fract() != 0.0 => out.push(bad(format!(
                "not a whole number; allowed: whole numbers {allowed}{unit}"
            ))),
            toml::Value::Float(_) => out.push(bad(format!(
                "a number with a decimal point or exponent where an integer is expected (write it without them); allowed: {allowed}{unit}"
            ))),
            _ => out.push(wrong_type("an integer")),
        },
        Ty::IntSet(set_) => match v {
            toml::Value::Integer(i) => {
                if ranges && !set_.contains(i) {
                    out.push(bad(format!("not allowed; allowed: {allowed}{unit}")));
                }
            }
            _ => out.push(wrong_type("an integer")),
        },
        Ty::Float {
            min,
            max,
            open,
            zero,
        } => match as_number(v) {
            Some(x) => {
                if !x.is_finite() {
                    out.push(bad(format!("not a finite number; allowed: {allowed}{unit}")));
                } else if ranges && !in_float_range(x, min, max, open, zero) {
                    out.push(bad(format!("out of range; allowed: {allowed}{unit}")));
                }
            }
            None => out.push(wrong_type("a number")),
        },
        Ty::Vec3 { min, max } => match v {
            toml::Value::Array(a) if a.len() == 3 => {
                for (k, e) in a.iter().enumerate() {
                    match as_number(e) {
                        Some(x) if !x.is_finite() => out.push(bad(format!(
                            "element {k} is not a finite number; allowed: {allowed}{unit}"
                        ))),
                        Some(x) if ranges && !(min..=max).contains(&x) => out.push(bad(format!(
                            "element {k} ({}) is out of range; allowed: {allowed}{unit}",
                            shown(e)
                        ))),
                        Some(_) => {}
                        None => out.push(bad(format!(
                            "element {k} is {}, not a number; allowed: {allowed}{unit}",
                            type_word(e)
                        ))),
                    }
                }
            }
            toml::Value::Array(a) => out.push(bad(format!(
                "{} elements; allowed: {allowed}{unit}",
                a.len()
            ))),
            _ => out.push(wrong_type("a list of 3 numbers")),
        },
        _ => {}
    }
}

/// Single values: booleans, strings, file and program names, labels, words.
fn check_word(r: &Refusal, ty: &Ty, out: &mut Vec<Problem>) {
    let (v, allowed) = (r.v, &r.allowed);
    let bad = |reason: String| r.bad(reason);
    let wrong_type = |expected: &str| r.wrong_type(expected);
    match *ty {
        Ty::Bool if !v.is_bool() => out.push(wrong_type("true or false")),
        Ty::Text | Ty::File | Ty::Program if !v.is_str() => out.push(wrong_type("a string")),
        Ty::Label => match v.as_str() {
            Some(t) => {
                if t.is_empty() || t.contains('/') || t.contains('\\') || t == ".." || t == "." {
                    out.push(bad(format!("not a plain name (a path separator or \"..\" would write outside the runs folder); allowed: {allowed}")));
                } else if t.len() > MAX_LABEL_BYTES {
                    out.push(bad(format!("{} bytes long: too long for a folder name with its time; allowed: {allowed}", t.len())));
                }
            }
            None => out.push(wrong_type("a string")),
        },
        Ty::Enum(w) => match v.as_str() {
            Some(t) => {
                if !w.contains(&t) {
                    out.push(bad(format!("unknown value; allowed: {allowed}")));
                }
            }
            None => out.push(wrong_type("a string")),
        },
        _ => {}
    }
}

/// Lists and tables: lists of words, command lines, circuit parameters.
fn check_list(r: &Refusal, ty: &Ty, out: &mut Vec<Problem>) {
    let (path, v, allowed) = (r.path, r.v, &r.allowed);
    let bad = |reason: String| r.bad(reason);
    let wrong_type = |expected: &str| r.wrong_type(expected);
    match *ty {
        Ty::EnumList(w) => match v.as_array() {
            Some(a) => {
                let mut seen = Vec::new();
                for e in a {
                    match e.as_str() {
                        Some(t) if !w.contains(&t) => {
                            out.push(bad(format!("unknown term \"{t}\"; allowed: {allowed}")))
                        }
                        Some(t) if seen.contains(&t) => {
                            out.push(bad(format!("\"{t}\" twice; allowed: {allowed}")))
                        }
                        Some(t) => seen.push(t),
                        None => out.push(bad(format!(
                            "an element is {}; allowed: {allowed}",
                            type_word(e)
                        ))),
                    }
                }
            }
            None => out.push(wrong_type("a list of strings")),
        },
        Ty::Command => match v.as_array() {
            Some(a) if a.is_empty() => out.push(bad(format!(
                "an empty command line; allowed: {allowed} (or leave it out for the built-in)"
            ))),
            Some(a) => {
                if a.iter().any(|e| !e.is_str()) {
                    out.push(bad(format!("not all strings; allowed: {allowed}")));
                } else if a[0].as_str().is_some_and(|p| p.trim().is_empty()) {
                    out.push(bad(format!("an empty program name; allowed: {allowed}")));
                }
            }
            None => out.push(wrong_type("a list of strings")),
        },
        Ty::Params => match v.as_table() {
            Some(t) => {
                for (name, x) in t {
                    let p = format!("{path}.{name}");
                    match as_number(x) {
                        Some(f) if f.is_finite() => {}
                        Some(_) => out.push(Problem::new(
                            p,
                            Some(shown(x)),
                            "not a finite number; allowed: a finite number",
                        )),
                        None => out.push(Problem::new(
                            p,
                            Some(shown(x)),
                            format!("{} where a number is expected", type_word(x)),
                        )),
                    }
                }
            }
            None => out.push(wrong_type("a table of numbers")),
        },
        _ => {}
    }
}

/// Member names of the table at generic prefix `prefix` (`""`, `perturbation`,
/// `perturbation.pulse`, `swap[]`): (name, is a setting, is a table of settings).
fn members(prefix: &str) -> Vec<&'static str> {
    let mut out: Vec<&'static str> = Vec::new();
    for s in SETTINGS {
        let rest = if prefix.is_empty() {
            Some(s.path)
        } else {
            s.path
                .strip_prefix(prefix)
                .and_then(|r| r.strip_prefix('.'))
        };
        if let Some(r) = rest {
            let name = r.split(['.', '[']).next().unwrap_or(r);
            if !out.contains(&name) {
                out.push(name);
            }
        }
    }
    out
}

/// Checks a whole scenario table against [`SETTINGS`]: unknown fields, types and (with
/// `ranges`) allowed ranges. Returns every problem, in the table's order.
pub fn check_table(table: &toml::Table, ranges: bool) -> Vec<Problem> {
    let mut out = Vec::new();
    walk("", "", table, ranges, &mut out);
    out
}

fn walk(prefix: &str, generic: &str, table: &toml::Table, ranges: bool, out: &mut Vec<Problem>) {
    let names = members(generic);
    for (k, v) in table {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        let gpath = if generic.is_empty() {
            k.clone()
        } else {
            format!("{generic}.{k}")
        };
        if let Some(set) = SETTINGS.iter().find(|s| s.path == gpath) {
            check_value(&path, set, v, ranges, out);
            continue;
        }
        let array_prefix = format!("{gpath}[]");
        if SETTINGS
            .iter()
            .any(|s| s.path.starts_with(&format!("{array_prefix}.")))
        {
            match v.as_array() {
                Some(items) => {
                    for (i, item) in items.iter().enumerate() {
                        let ip = format!("{path}[{i}]");
                        match item.as_table() {
                            Some(t) => walk(&ip, &array_prefix, t, ranges, out),
                            None => out.push(Problem::new(
                                ip,
                                Some(shown(item)),
                                format!(
                                    "{} where a table is expected ([[{k}]] entries)",
                                    type_word(item)
                                ),
                            )),
                        }
                    }
                }
                None => out.push(Problem::new(
                    path,
                    Some(shown(v)),
                    format!(
                        "{} where a list of tables is expected ([[{k}]] entries)",
                        type_word(v)
                    ),
                )),
            }
            continue;
        }
        if SETTINGS
            .iter()
            .any(|s| s.path.starts_with(&format!("{gpath}.")))
        {
            match v.as_table() {
                Some(t) => walk(&path, &gpath, t, ranges, out),
                None => out.push(Problem::new(
                    path,
                    Some(shown(v)),
                    format!(
                        "{} where a table is expected; its fields: {}",
                        type_word(v),
                        members(&gpath).join(", ")
                    ),
                )),
            }
            continue;
        }
        let what = if prefix.is_empty() {
            "unknown section"
        } else {
            "unknown field"
        };
        let known = names.join(", ");
        let hint = close_match(k, &names)
            .map(|m| format!(" (did you mean {m}?)"))
            .unwrap_or_default();
        out.push(Problem::new(
            path,
            None,
            format!("{what}{hint}; allowed: {known}"),
        ));
    }
    // Members that must be given whenever their table is.
    if !generic.is_empty() {
        for s in SETTINGS.iter().filter(|s| s.required) {
            if let Some(name) = s
                .path
                .strip_prefix(generic)
                .and_then(|r| r.strip_prefix('.'))
            {
                if !name.contains('.') && !table.contains_key(name) {
                    out.push(Problem::new(
                        format!("{prefix}.{name}"),
                        None,
                        format!(
                            "missing: required in {prefix}; allowed: {}{}",
                            s.ty.allowed(),
                            if s.unit.is_empty() {
                                String::new()
                            } else {
                                format!(" ({})", s.unit)
                            }
                        ),
                    ));
                }
            }
        }
    }
}

/// A known name one edit (or a transposition) away from `k`.
fn close_match<'a>(k: &str, names: &[&'a str]) -> Option<&'a str> {
    fn dist(a: &str, b: &str) -> usize {
        let a: Vec<char> = a.chars().collect();
        let b: Vec<char> = b.chars().collect();
        let mut prev: Vec<usize> = (0..=b.len()).collect();
        for i in 1..=a.len() {
            let mut cur = vec![i; b.len() + 1];
            for j in 1..=b.len() {
                let c = usize::from(a[i - 1] != b[j - 1]);
                cur[j] = (prev[j] + 1).min(cur[j - 1] + 1).min(prev[j - 1] + c);
            }
            prev = cur;
        }
        prev[b.len()]
    }
    names
        .iter()
        .copied()
        .filter(|n| dist(k, n) <= 2)
        .min_by_key(|n| dist(k, n))
}

/// Where each part of a scenario table came from: a file (with its text, for line numbers)
/// and overrides applied after it.
#[derive(Debug, Clone, Default)]
pub struct Origin {
    /// The file as shown, or "embedded default".
    pub name: String,
    /// Line of each dotted path written in the file.
    lines: BTreeMap<String, usize>,
    /// (dotted path, how to name it), in the order applied: the last one that covers a path
    /// wins.
    overrides: Vec<(String, String)>,
}

impl Origin {
    /// A file (or the embedded default) and its text.
    pub fn file(name: &str, text: &str) -> Self {
        Self {
            name: name.to_string(),
            lines: line_map(text, ""),
            overrides: Vec::new(),
        }
    }

    /// Records an override of `path`, named `label` in messages (`--set a.b=1`).
    pub fn add_override(&mut self, path: &str, label: String) {
        self.overrides.push((path.to_string(), label));
    }

    /// Where `path` was written: the override that set it, or the file and line.
    pub fn locate(&self, path: &str) -> String {
        let covers = |o: &str| {
            o == path
                || path.starts_with(&format!("{o}."))
                || path.starts_with(&format!("{o}["))
                || o.starts_with(&format!("{path}."))
        };
        if let Some((_, label)) = self.overrides.iter().rev().find(|(o, _)| covers(o)) {
            return label.clone();
        }
        let mut p = path.to_string();
        loop {
            if let Some(l) = self.lines.get(&p) {
                return format!("{}:{l}", self.name);
            }
            // A table the file does not have, made by an override of one of its fields.
            if let Some((_, label)) =
                self.overrides.iter().rev().find(|(o, _)| {
                    o.starts_with(&format!("{p}.")) || o.starts_with(&format!("{p}["))
                })
            {
                return label.clone();
            }
            match p.rfind(['.', '[']) {
                Some(i) => p.truncate(i),
                None => return self.name.clone(),
            }
        }
    }

    /// One line per problem: `where: path = given: reason`.
    pub fn lines_for(&self, problems: &[Problem]) -> Vec<String> {
        let mut located: Vec<(usize, String)> = problems
            .iter()
            .map(|p| {
                let at = self.locate(&p.path);
                // In the file's order; overrides and whole-file problems after its lines.
                let line = at
                    .strip_prefix(&format!("{}:", self.name))
                    .and_then(|l| l.parse::<usize>().ok())
                    .unwrap_or(usize::MAX);
                (line, format!("{at}: {}", p.text()))
            })
            .collect();
        located.sort_by_key(|(l, _)| *l);
        located.into_iter().map(|(_, t)| t).collect()
    }

    /// The whole report: one problem on one line, several as a list under the file's name.
    pub fn report(&self, problems: &[Problem]) -> String {
        let lines = self.lines_for(problems);
        match lines.len() {
            1 => lines[0].clone(),
            n => format!("{}: {n} problems:\n  {}", self.name, lines.join("\n  ")),
        }
    }
}

/// Line numbers (1-based) of every dotted path in a TOML text; `[[x]]` entries as `x[i]`.
pub fn line_map(text: &str, prefix: &str) -> BTreeMap<String, usize> {
    let mut out = BTreeMap::new();
    let Ok(doc) = toml::de::DeTable::parse(text) else {
        return out;
    };
    let line = |pos: usize| text[..pos.min(text.len())].matches('\n').count() + 1;
    fn go(
        t: &toml::de::DeTable<'_>,
        prefix: &str,
        line: &dyn Fn(usize) -> usize,
        out: &mut BTreeMap<String, usize>,
    ) {
        for (k, v) in t.iter() {
            let path = if prefix.is_empty() {
                k.get_ref().to_string()
            } else {
                format!("{prefix}.{}", k.get_ref())
            };
            out.entry(path.clone()).or_insert(line(k.span().start));
            match v.get_ref() {
                toml::de::DeValue::Table(inner) => go(inner, &path, line, out),
                toml::de::DeValue::Array(items) => {
                    for (i, item) in items.iter().enumerate() {
                        let ip = format!("{path}[{i}]");
                        out.entry(ip.clone()).or_insert(line(item.span().start));
                        if let toml::de::DeValue::Table(inner) = item.get_ref() {
                            go(inner, &ip, line, out);
                        }
                    }
                }
                _ => {}
            }
        }
    }
    go(doc.get_ref(), prefix, &line, &mut out);
    out
}
