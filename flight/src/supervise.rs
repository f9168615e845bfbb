//! The supervisor of a multi-process run: it starts the three processes, watches them, hands
//! the circuit over at scripted and live swaps, restarts a lost process per the scenario's
//! restart policy (handing a restarted circuit the last snapshot), tells the sim when a peer is
//! gone, and stops everything cleanly on failure or on a signal. It is not in the loop: the
//! sim, sensors and circuit talk to each other directly.
//!
//! Process instance ids: sim 1, sensors 2, first circuit 3; every process started later (a
//! swap's successor, a restart) gets the next free id from 4 on.

use crate::run::{executable, pin_command, EventLog};
use crate::scenario::{Resolved, SwapConfig};
use anyhow::{anyhow, bail, Context};
use protocol::control::{Control, ControlKind, SnapshotMsg, Status, StatusKind, AT_NEXT_INTERVAL};
use protocol::scenario::FallbackPolicy;
use protocol::services::{Inbox, Outbox, RunNamespace, Topic, TransportError};
use protocol::Header;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_sig: libc::c_int) {
    INTERRUPTED.store(true, Ordering::SeqCst);
}

/// Catches SIGINT and SIGTERM so that a supervised run stops its processes, removes its
/// shared memory and keeps its files, instead of dying with them.
fn catch_termination() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Sim,
    Sensors,
    /// The circuit in charge.
    Circuit,
    /// A swap's successor, waiting for the hand-over.
    Standby,
    /// An old circuit that has handed over and is ending.
    Retired,
}

struct Proc {
    label: String,
    role: Role,
    instance: u64,
    child: Child,
    status: Option<std::process::ExitStatus>,
    /// For a standby: the swap it serves (index into the live or scripted list), for events.
    swap: Option<SwapTicket>,
    /// The last lines of its stderr, kept in memory as they pass to its log (so they are known
    /// even when the log cannot be written, as on a full disk).
    tail: StderrTail,
}

/// Copies a child's stderr into its log file, keeping the last lines.
#[derive(Clone, Default)]
struct StderrTail {
    lines: std::sync::Arc<std::sync::Mutex<std::collections::VecDeque<String>>>,
    done: std::sync::Arc<AtomicBool>,
}

impl StderrTail {
    fn follow(&self, from: impl std::io::Read + Send + 'static, mut log: std::fs::File) {
        let me = self.clone();
        std::thread::spawn(move || {
            use std::io::{BufRead, Write};
            for line in std::io::BufReader::new(from).lines() {
                let Ok(line) = line else { break };
                // The log is best effort: a full disk must not stop the copy.
                let _ = writeln!(log, "{line}");
                if let Ok(mut l) = me.lines.lock() {
                    if !line.trim().is_empty() {
                        l.push_back(line);
                        if l.len() > 3 {
                            l.pop_front();
                        }
                    }
                }
            }
            me.done.store(true, Ordering::SeqCst);
        });
    }

    /// The last lines, once the child's stderr has closed (waiting at most a second).
    fn text(&self) -> String {
        let t0 = Instant::now();
        while !self.done.load(Ordering::SeqCst) && t0.elapsed() < Duration::from_secs(1) {
            std::thread::sleep(Duration::from_millis(2));
        }
        self.lines
            .lock()
            .map(|l| l.iter().cloned().collect::<Vec<_>>().join(" | "))
            .unwrap_or_default()
    }
}

#[derive(Debug, Clone)]
struct SwapTicket {
    id: String,
    circuit: String,
    inherit: bool,
    at_interval: Option<u64>,
    /// A live request's result file.
    result_file: Option<PathBuf>,
}

impl SwapTicket {
    fn scripted(w: &SwapConfig, intervals_per_wingbeat: u64) -> Self {
        Self {
            id: format!("scripted@{}", w.at_wingbeat),
            circuit: w.circuit.clone(),
            inherit: w.inherit_state,
            at_interval: Some(w.at_wingbeat * intervals_per_wingbeat),
            result_file: None,
        }
    }
}

/// A live swap request, as `flyloop swap` writes it into `RUN_DIR/requests/`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct SwapRequest {
    pub circuit: String,
    pub binary: Option<String>,
    pub inherit_state: bool,
}

fn log_tail(run_dir: &Path, label: &str) -> String {
    let text = std::fs::read_to_string(run_dir.join("logs").join(format!("{label}.log")))
        .unwrap_or_default();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    lines[lines.len().saturating_sub(3)..].join(" | ")
}

struct Supervisor<'a> {
    run_dir: &'a Path,
    scenario_path: String,
    run_id: u64,
    pin: bool,
    resolved: &'a Resolved,
    procs: Vec<Proc>,
    next_instance: u64,
    restarts: u32,
    failure: Option<String>,
    latest_snapshot: Option<(u64, u64, String)>,
    last_snapshot_at: Option<Instant>,
    intervals_per_wingbeat: u64,
    scripted: Vec<SwapConfig>,
    next_scripted: usize,
    /// Circuit instances that reported ready (so they listen to controls).
    ready: Vec<u64>,
    /// Controls for processes that are not listening yet: (kind, target, successor, at).
    pending_controls: Vec<(ControlKind, u64, u64, u64)>,
}

impl Supervisor<'_> {
    fn spawn(
        &mut self,
        role: Role,
        instance: u64,
        extra: &[String],
        program: Option<&Vec<String>>,
    ) -> anyhow::Result<usize> {
        let (default_exe, label) = match role {
            Role::Sim => ("flyloop-sim", "flyloop-sim".to_string()),
            Role::Sensors => (
                "flyloop-sensors",
                if instance == 2 {
                    "flyloop-sensors".into()
                } else {
                    format!("flyloop-sensors-{instance}")
                },
            ),
            _ => (
                "flyloop-circuit",
                if instance == 3 {
                    "flyloop-circuit".into()
                } else {
                    format!("flyloop-circuit-{instance}")
                },
            ),
        };
        let (exe, lead) = match program {
            Some(cmd) => (PathBuf::from(&cmd[0]), cmd[1..].to_vec()),
            None => (executable(default_exe)?, Vec::new()),
        };
        let logs = self.run_dir.join("logs");
        std::fs::create_dir_all(&logs)?;
        let log = std::fs::File::create(logs.join(format!("{label}.log")))?;
        let mut cmd = Command::new(&exe);
        cmd.args(&lead)
            .args([
                "serve",
                "--scenario",
                &self.scenario_path,
                "--run-id",
                &format!("{:016x}", self.run_id),
                "--instance",
                &instance.to_string(),
            ])
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        pin_command(&mut cmd, self.pin);
        crate::run::die_with_launcher(&mut cmd);
        let mut child = cmd
            .spawn()
            .with_context(|| format!("cannot start {}", exe.display()))?;
        let tail = StderrTail::default();
        if let Some(err) = child.stderr.take() {
            tail.follow(err, log);
        }
        self.procs.push(Proc {
            label,
            role,
            instance,
            child,
            status: None,
            swap: None,
            tail,
        });
        Ok(self.procs.len() - 1)
    }

    fn alive(&self, role: Role) -> impl Iterator<Item = &Proc> {
        self.procs
            .iter()
            .filter(move |p| p.role == role && p.status.is_none())
    }

    fn current_circuit(&self) -> Option<u64> {
        self.alive(Role::Circuit).map(|p| p.instance).max()
    }

    /// Sends a control to a circuit once it listens (it has reported ready); until then the
    /// control waits here, so none is lost to a process still starting.
    fn control_circuit(
        &mut self,
        out: &Outbox<Control>,
        kind: ControlKind,
        target: u64,
        successor: u64,
        at: u64,
    ) -> Result<(), TransportError> {
        if self.ready.contains(&target) {
            self.send_control(out, kind, target, successor, at)
        } else {
            self.pending_controls.push((kind, target, successor, at));
            Ok(())
        }
    }

    fn send_control(
        &self,
        out: &Outbox<Control>,
        kind: ControlKind,
        target: u64,
        successor: u64,
        at: u64,
    ) -> Result<(), TransportError> {
        out.send_with(|c| {
            c.header = Header::new(self.run_id, 0, 0, 0, 0);
            c.kind = kind as u32;
            c.target_instance = target;
            c.successor_instance = successor;
            c.at_interval = at;
        })
    }

    fn circuit_program(&self, binary: Option<&str>) -> Option<Vec<String>> {
        match binary {
            Some(b) => Some(vec![b.to_string()]),
            None => self.resolved.scenario.processes.circuit.clone(),
        }
    }

    /// Starts the successor of a swap in standby.
    fn start_standby(
        &mut self,
        events: &mut EventLog,
        t: SwapTicket,
        binary: Option<&str>,
    ) -> anyhow::Result<()> {
        let instance = self.next_instance;
        self.next_instance += 1;
        let mut extra = vec![
            "--standby".to_string(),
            "--circuit-file".to_string(),
            t.circuit.clone(),
        ];
        if t.inherit {
            extra.push("--inherit-state".into());
        }
        // A later scripted swap: this successor hands over in its turn.
        if let Some(next) = self.scripted.get(self.next_scripted) {
            extra.push("--hand-over-at".into());
            extra.push((next.at_wingbeat * self.intervals_per_wingbeat).to_string());
        }
        let program = self.circuit_program(binary);
        let i = self.spawn(Role::Standby, instance, &extra, program.as_ref())?;
        events.log("swap_started", json!({"swap": t.id, "successor": instance, "circuit": t.circuit, "inherit_state": t.inherit, "at_interval": t.at_interval}));
        self.procs[i].swap = Some(t);
        Ok(())
    }

    fn finish_swap(&mut self, events: &mut EventLog, instance: u64, ok: bool, detail: &str) {
        let Some(p) = self.procs.iter_mut().find(|p| p.instance == instance) else {
            return;
        };
        let Some(t) = p.swap.take() else { return };
        if ok {
            p.role = Role::Circuit;
            events.log("swap_done", json!({"swap": t.id, "successor": instance, "circuit": t.circuit, "detail": detail}));
            eprintln!(
                "flyloop: swap {}: circuit instance {instance} ({}) is in charge: {detail}",
                t.id, t.circuit
            );
        } else {
            events.log("swap_failed", json!({"swap": t.id, "successor": instance, "circuit": t.circuit, "detail": detail}));
            eprintln!(
                "flyloop: SWAP FAILED ({}): {detail}; the old circuit stays in charge",
                t.id
            );
        }
        if let Some(f) = &t.result_file {
            let _ = std::fs::write(
                f,
                json!({"ok": ok, "successor": instance, "detail": detail}).to_string(),
            );
        }
    }
}

/// Runs the three processes of `resolved` to the end of the run.
pub fn run_processes(
    resolved: &Resolved,
    scenario: &Path,
    run_dir: &Path,
    run_id: u64,
    pin: bool,
    events: &mut EventLog,
) -> anyhow::Result<()> {
    for n in ["flyloop-sim", "flyloop-sensors", "flyloop-circuit"] {
        executable(n)?;
    }
    let s = &resolved.scenario;
    let ns = RunNamespace::new(run_id);
    let intervals_per_wingbeat = s.schedule.exchanges_per_wingbeat as u64;
    let mut scripted = s.swap.clone();
    scripted.sort_by_key(|w| w.at_wingbeat);
    for w in &scripted {
        if w.at_wingbeat == 0 || w.at_wingbeat >= s.run.wingbeats {
            bail!(
                "swap.at_wingbeat = {}: allowed 1 to {} (inside the run)",
                w.at_wingbeat,
                s.run.wingbeats - 1
            );
        }
    }
    let mut sup = Supervisor {
        run_dir,
        scenario_path: scenario.to_string_lossy().into_owned(),
        run_id,
        pin,
        resolved,
        procs: Vec::new(),
        next_instance: 4,
        restarts: 0,
        failure: None,
        latest_snapshot: None,
        last_snapshot_at: None,
        intervals_per_wingbeat,
        scripted,
        next_scripted: 0,
        ready: Vec::new(),
        pending_controls: Vec::new(),
    };
    // The launcher's own node: controls out, status and snapshots in.
    let node = ns.node("launcher")?;
    let control = Outbox::<Control>::open(&node, &ns, Topic::Control)?;
    let status = Inbox::<Status>::open(&node, &ns, Topic::Status)?;
    let snapshots = Inbox::<SnapshotMsg>::open(&node, &ns, Topic::Snapshots)?;
    catch_termination();
    let rd = run_dir.to_string_lossy().into_owned();
    let sensors_prog = s.processes.sensors.clone();
    sup.spawn(Role::Sensors, 2, &[], sensors_prog.as_ref())?;
    let mut first = Vec::new();
    if let Some(w) = sup.scripted.first() {
        first = vec![
            "--hand-over-at".to_string(),
            (w.at_wingbeat * intervals_per_wingbeat).to_string(),
        ];
    }
    let prog = sup.circuit_program(None);
    sup.spawn(Role::Circuit, 3, &first, prog.as_ref())?;
    for p in &sup.procs {
        events.log(
            "process_started",
            json!({"process": p.label, "instance": p.instance, "pid": p.child.id()}),
        );
    }
    if let Some(w) = sup.scripted.first().cloned() {
        sup.next_scripted = 1;
        let t = SwapTicket::scripted(&w, intervals_per_wingbeat);
        sup.start_standby(events, t, w.binary.as_deref())?;
    }
    // With a scripted swap, the sim starts only when the circuits listen, so the hand-over
    // happens exactly at its interval however slowly the processes start.
    if sup.next_scripted > 0 {
        let standby = sup
            .procs
            .iter()
            .find(|p| p.role == Role::Standby)
            .map(|p| p.instance);
        let t0 = Instant::now();
        loop {
            status.receive_each(|m: &Status| -> Result<(), TransportError> {
                if StatusKind::from_u32(m.kind) == Some(StatusKind::Ready)
                    && !sup.ready.contains(&m.instance)
                {
                    sup.ready.push(m.instance);
                }
                Ok(())
            })?;
            let standby_gone = sup
                .procs
                .iter_mut()
                .any(|p| p.role == Role::Standby && matches!(p.child.try_wait(), Ok(Some(_))));
            if sup.ready.contains(&3)
                && (standby.is_none_or(|i| sup.ready.contains(&i)) || standby_gone)
            {
                break;
            }
            if t0.elapsed() > Duration::from_secs(30) || INTERRUPTED.load(Ordering::SeqCst) {
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    // Tell the old circuit whom it hands over to (it may have missed the successor's ready).
    if let (Some(w), Some(succ)) = (
        sup.scripted.first(),
        sup.procs
            .iter()
            .find(|p| p.role == Role::Standby)
            .map(|p| p.instance),
    ) {
        let at = w.at_wingbeat * intervals_per_wingbeat;
        sup.control_circuit(&control, ControlKind::HandOver, 3, succ, at)?;
    }
    let i = sup.spawn(Role::Sim, 1, &["--run-dir".into(), rd], None)?;
    events.log(
        "process_started",
        json!({"process": "flyloop-sim", "instance": 1, "pid": sup.procs[i].child.id()}),
    );
    let requests = run_dir.join("requests");
    std::fs::create_dir_all(&requests)?;
    let silent_after = Duration::from_secs_f64(s.fallback.silent_after_s);
    let mut stopping_since: Option<Instant> = None;
    let mut sim_done_at: Option<Instant> = None;
    let mut restart_due: Vec<(Instant, Role)> = Vec::new();
    loop {
        if sup.failure.is_none() && INTERRUPTED.load(Ordering::SeqCst) {
            events.log(
                "interrupted",
                json!({"reason": "SIGINT or SIGTERM to flyloop"}),
            );
            sup.failure = Some("interrupted by a signal; the files written so far are kept".into());
        }
        // Snapshots: keep the newest of the circuit in charge.
        let current = sup.current_circuit();
        snapshots.receive_each(|m: &SnapshotMsg| -> Result<(), TransportError> {
            if Some(m.header.sender_instance_id) == current {
                if let Some(t) = m.text() {
                    sup.latest_snapshot = Some((
                        m.header.sender_instance_id,
                        m.header.interval,
                        t.to_string(),
                    ));
                    sup.last_snapshot_at = Some(Instant::now());
                }
            }
            Ok(())
        })?;
        // Status reports: hand-overs.
        let mut reports = Vec::new();
        status.receive_each(|s: &Status| -> Result<(), TransportError> {
            reports.push(*s);
            Ok(())
        })?;
        for r in reports {
            match StatusKind::from_u32(r.kind) {
                Some(StatusKind::Ready) => {
                    if !sup.ready.contains(&r.instance) {
                        sup.ready.push(r.instance);
                    }
                    let due: Vec<_> = sup
                        .pending_controls
                        .iter()
                        .filter(|c| c.1 == r.instance)
                        .copied()
                        .collect();
                    sup.pending_controls.retain(|c| c.1 != r.instance);
                    for (kind, target, successor, at) in due {
                        sup.send_control(&control, kind, target, successor, at)?;
                    }
                    let live = sup
                        .procs
                        .iter()
                        .find(|p| p.instance == r.instance && p.role == Role::Standby)
                        .and_then(|p| p.swap.clone());
                    if let (Some(t), Some(old)) = (live, sup.current_circuit()) {
                        // A live swap hands over at the old circuit's next interval, a scripted
                        // one at its own.
                        let at = t.at_interval.unwrap_or(AT_NEXT_INTERVAL);
                        sup.control_circuit(&control, ControlKind::HandOver, old, r.instance, at)?;
                    }
                }
                Some(StatusKind::HandedOver) => {
                    if let Some(p) = sup.procs.iter_mut().find(|p| p.instance == r.instance) {
                        p.role = Role::Retired;
                    }
                    events.log("handed_over", json!({"instance": r.instance, "at_interval": r.interval, "wingbeat": r.interval as f64 / intervals_per_wingbeat as f64}));
                }
                Some(StatusKind::TookOver) => {
                    sup.finish_swap(
                        events,
                        r.instance,
                        true,
                        &format!("took over at interval {}", r.interval),
                    );
                    events.log("took_over", json!({"instance": r.instance, "at_interval": r.interval, "wingbeat": r.interval as f64 / intervals_per_wingbeat as f64}));
                    if let Some(w) = sup.scripted.get(sup.next_scripted).cloned() {
                        sup.next_scripted += 1;
                        let t = SwapTicket::scripted(&w, intervals_per_wingbeat);
                        sup.start_standby(events, t, w.binary.as_deref())?;
                    }
                }
                Some(StatusKind::Refused) => {
                    let standby = sup
                        .procs
                        .iter()
                        .filter(|p| p.role == Role::Standby && p.status.is_none())
                        .map(|p| p.instance)
                        .next();
                    if let Some(i) = standby {
                        sup.finish_swap(
                            events,
                            i,
                            false,
                            &format!(
                                "the old circuit refused the hand-over at interval {}",
                                r.interval
                            ),
                        );
                        if let Some(p) = sup.procs.iter_mut().find(|p| p.instance == i) {
                            crate::run::terminate_child(&mut p.child);
                        }
                    }
                }
                _ => {}
            }
        }
        // Live swap requests from `flyloop swap`.
        if sup.failure.is_none() {
            if let Ok(dir) = std::fs::read_dir(&requests) {
                let mut files: Vec<PathBuf> = dir
                    .flatten()
                    .map(|e| e.path())
                    .filter(|p| p.extension().is_some_and(|x| x == "request"))
                    .collect();
                files.sort();
                for f in files {
                    let text = std::fs::read_to_string(&f).unwrap_or_default();
                    let _ = std::fs::remove_file(&f);
                    let result_file = f.with_extension("result");
                    match serde_json::from_str::<SwapRequest>(&text) {
                        Ok(req) => {
                            let t = SwapTicket {
                                id: f
                                    .file_stem()
                                    .map(|s| s.to_string_lossy().into_owned())
                                    .unwrap_or_default(),
                                circuit: req.circuit.clone(),
                                inherit: req.inherit_state,
                                at_interval: None,
                                result_file: Some(result_file),
                            };
                            if let Err(e) = sup.start_standby(events, t, req.binary.as_deref()) {
                                let _ = std::fs::write(
                                    f.with_extension("result"),
                                    json!({"ok": false, "detail": format!("{e:#}")}).to_string(),
                                );
                            }
                        }
                        Err(e) => {
                            let _ = std::fs::write(
                                &result_file,
                                json!({"ok": false, "detail": format!("bad request: {e}")})
                                    .to_string(),
                            );
                        }
                    }
                }
            }
        }
        // Exits.
        let mut exited = Vec::new();
        for (i, p) in sup.procs.iter_mut().enumerate() {
            if p.status.is_none() {
                if let Some(st) = p.child.try_wait()? {
                    p.status = Some(st);
                    exited.push(i);
                }
            }
        }
        for i in exited {
            let (label, role, instance, st) = {
                let p = &sup.procs[i];
                (
                    p.label.clone(),
                    p.role,
                    p.instance,
                    p.status.unwrap_or_default(),
                )
            };
            let crashed = !st.success();
            let tail = {
                let from_pipe = sup.procs[i].tail.text();
                if from_pipe.is_empty() {
                    log_tail(run_dir, &label)
                } else {
                    from_pipe
                }
            };
            events.log(if crashed { "process_failed" } else { "process_exited" }, json!({"process": label, "instance": instance, "status": st.to_string(), "stderr_tail": tail}));
            if sup.failure.is_some() {
                continue;
            }
            match role {
                Role::Sim if crashed => {
                    sup.failure = Some(format!("{label} ended with {st}: {tail}"))
                }
                Role::Sim => sim_done_at = Some(Instant::now()),
                Role::Standby => {
                    sup.finish_swap(
                        events,
                        instance,
                        false,
                        &format!("the successor ended before taking over ({st}): {tail}"),
                    );
                    if let Some(old) = sup.current_circuit() {
                        sup.control_circuit(
                            &control,
                            ControlKind::SuccessorFailed,
                            old,
                            instance,
                            0,
                        )?;
                    }
                }
                Role::Retired => {}
                // A peer ended in failure while the sim still flies (a clean exit is the end of
                // its part of the run).
                Role::Circuit | Role::Sensors if crashed && sim_done_at.is_none() => {
                    // A peer is gone while the sim still flies.
                    if role == Role::Circuit && sup.current_circuit().is_some() {
                        continue; // another circuit is in charge
                    }
                    sup.send_control(&control, ControlKind::PeerLost, instance, 0, 0)?;
                    let r = &s.restart;
                    let allowed = match role {
                        Role::Circuit => r.circuit,
                        _ => r.sensors,
                    };
                    if allowed && sup.restarts < r.max_restarts {
                        let backoff = r.backoff_s * 2f64.powi(sup.restarts as i32);
                        sup.restarts += 1;
                        events.log("restart_scheduled", json!({"process": label, "in_s": backoff, "restart": sup.restarts, "of": r.max_restarts}));
                        restart_due.push((Instant::now() + Duration::from_secs_f64(backoff), role));
                    } else if s.fallback.policy == FallbackPolicy::Wait {
                        sup.failure = Some(format!(
                            "{label} is gone ({st}), the fallback is `wait` and no restart is allowed (restart.{} = {}, {} of {} restarts used): the run cannot go on",
                            if role == Role::Circuit { "circuit" } else { "sensors" },
                            allowed,
                            sup.restarts,
                            r.max_restarts
                        ));
                    } else {
                        events.log("fallback", json!({"process": label, "policy": format!("{:?}", s.fallback.policy), "restart": false}));
                    }
                }
                _ => {}
            }
        }
        // Restarts that are due.
        let now = Instant::now();
        let due: Vec<Role> = restart_due
            .iter()
            .filter(|(t, _)| *t <= now)
            .map(|(_, r)| *r)
            .collect();
        restart_due.retain(|(t, _)| *t > now);
        for role in due {
            if sup.failure.is_some() {
                break;
            }
            let instance = sup.next_instance;
            sup.next_instance += 1;
            let mut extra = Vec::new();
            if role == Role::Circuit {
                if let Some((from, interval, text)) = &sup.latest_snapshot {
                    let dir = run_dir.join("snapshots");
                    std::fs::create_dir_all(&dir)?;
                    let f = dir.join(format!("circuit-{from}-interval-{interval}.json"));
                    std::fs::write(&f, text)?;
                    extra = vec![
                        "--inherit-file".to_string(),
                        f.to_string_lossy().into_owned(),
                    ];
                }
            }
            let prog = if role == Role::Circuit {
                sup.circuit_program(None)
            } else {
                s.processes.sensors.clone()
            };
            let i = sup.spawn(role, instance, &extra, prog.as_ref())?;
            let p = &sup.procs[i];
            events.log("process_restarted", json!({"process": p.label, "instance": instance, "pid": p.child.id(), "inherits": extra.get(1)}));
        }
        // A circuit that is alive but has stopped answering: hung.
        if sup.failure.is_none() && sim_done_at.is_none() {
            if let (Some(t), Some(cur)) = (sup.last_snapshot_at, sup.current_circuit()) {
                if t.elapsed() > silent_after
                    && sup.alive(Role::Sim).count() > 0
                    && sup.alive(Role::Sensors).count() > 0
                {
                    if let Some(p) = sup
                        .procs
                        .iter_mut()
                        .find(|p| p.instance == cur && p.status.is_none())
                    {
                        events.log("process_hung", json!({"process": p.label, "instance": cur, "silent_s": t.elapsed().as_secs_f64(), "action": "SIGKILL"}));
                        eprintln!(
                            "flyloop: {} has not answered for {:.1} s: killing it",
                            p.label,
                            t.elapsed().as_secs_f64()
                        );
                        let _ = p.child.kill();
                    }
                    sup.last_snapshot_at = None;
                }
            }
        }
        let all_done = sup.procs.iter().all(|p| p.status.is_some());
        if all_done && restart_due.is_empty() {
            break;
        }
        // After the sim ends, the others end by themselves; give them a moment, then stop them.
        if let Some(t) = sim_done_at {
            if t.elapsed() > Duration::from_secs(1) && stopping_since.is_none() {
                for p in sup.procs.iter_mut().filter(|p| p.status.is_none()) {
                    events.log("process_stopped", json!({"process": p.label, "reason": "still running 1 s after the sim finished"}));
                    crate::run::terminate_child(&mut p.child);
                }
                stopping_since = Some(Instant::now());
            }
            restart_due.clear();
        }
        if sup.failure.is_some() && stopping_since.is_none() {
            for p in sup.procs.iter_mut().filter(|p| p.status.is_none()) {
                crate::run::terminate_child(&mut p.child);
            }
            stopping_since = Some(Instant::now());
            restart_due.clear();
        }
        if let Some(t) = stopping_since {
            if t.elapsed() > Duration::from_secs(5) {
                for p in sup.procs.iter_mut().filter(|p| p.status.is_none()) {
                    let _ = p.child.kill();
                    events.log(
                        "process_killed",
                        json!({"process": p.label, "reason": "did not stop 5 s after SIGTERM"}),
                    );
                }
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    drop(control);
    drop(status);
    drop(snapshots);
    drop(node);
    // Every process of the run has ended: clean up what dead ones left, then the run's files.
    ns.remove_files();
    let left = ns.leftover_files();
    if !left.is_empty() {
        events.log(
            "leftover_files",
            json!({"files": left.iter().map(|p| p.display().to_string()).collect::<Vec<_>>()}),
        );
    }
    match sup.failure {
        Some(f) => Err(anyhow!("run failed: {f}")),
        None => Ok(()),
    }
}
