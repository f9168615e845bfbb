//! The supervisor of a multi-process run: it starts the three processes, watches them, hands
//! the circuit over at scripted and live swaps, restarts a lost process per the scenario's
//! restart policy (handing a restarted circuit the last snapshot), tells the sim when a peer is
//! gone, and stops everything cleanly on failure or on a signal. It is not in the loop: the
//! sim, sensors and circuit talk to each other directly.
//!
//! Process instance ids: sim 1, sensors 2, first circuit 3; every process started later (a
//! swap's successor, a restart) gets the next free id from 4 on.

use crate::procs::{
    die_with_launcher, executable, pin_command, terminate_child, EventLog, StderrTail,
};
use crate::scenario::{Resolved, SwapConfig};
use anyhow::{anyhow, bail, Context};
use protocol::control::{Control, ControlKind, SnapshotMsg, Status, StatusKind, AT_NEXT_INTERVAL};
use protocol::scenario::FallbackPolicy;
use protocol::schedule::Schedule;
use protocol::services::Ipc;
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

/// True once SIGINT or SIGTERM reached the launcher (after [`catch_termination`]).
pub(crate) fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::SeqCst)
}

/// Forgets a caught SIGINT or SIGTERM: for a program that goes on after an interrupted run
/// and flies again (the Python package, in a notebook), whose next run must not stop at once.
/// The `flyloop` command ends after an interrupted run and never calls it.
pub fn clear_interrupted() {
    INTERRUPTED.store(false, Ordering::SeqCst);
}

/// Catches SIGINT and SIGTERM so that a supervised run (or a trio) stops its processes,
/// removes its shared memory and keeps its files, instead of dying with them.
pub(crate) fn catch_termination() {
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
    /// Killed by the supervisor as hung: why (it stopped answering).
    hung: Option<String>,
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
    fn scripted(w: &SwapConfig, schedule: &Schedule) -> Self {
        Self {
            id: format!("scripted@{}", w.at_wingbeat),
            circuit: w.circuit.clone(),
            inherit: w.inherit_state,
            at_interval: Some(schedule.exchange_at_wingbeat(w.at_wingbeat)),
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

/// The supervisor's own ports on the run's namespace: controls out, status and snapshots in.
/// Fields drop in order, so the ports go before their node.
struct Links {
    control: Outbox<Control>,
    status: Inbox<Status>,
    snapshots: Inbox<SnapshotMsg>,
    _node: iceoryx2::node::Node<Ipc>,
}

impl Links {
    fn open(ns: &RunNamespace) -> anyhow::Result<Self> {
        let node = ns.node("launcher")?;
        Ok(Self {
            control: Outbox::<Control>::open(&node, ns, Topic::Control)?,
            status: Inbox::<Status>::open(&node, ns, Topic::Status)?,
            snapshots: Inbox::<SnapshotMsg>::open(&node, ns, Topic::Snapshots)?,
            _node: node,
        })
    }
}

/// The supervisor of one multi-process run: its processes, their swaps and restarts, and how
/// the run is ending. [`run_processes`] starts it and calls [`Supervisor::step`] until every
/// process has ended.
struct Supervisor<'a> {
    run_dir: &'a Path,
    scenario_path: String,
    run_id: u64,
    pin: bool,
    resolved: &'a Resolved,
    events: &'a mut EventLog,
    links: Links,
    procs: Vec<Proc>,
    next_instance: u64,
    restarts: u32,
    failure: Option<String>,
    latest_snapshot: Option<CircuitSnapshot>,
    last_snapshot_at: Option<Instant>,
    /// The run's schedule: which exchange a wingbeat starts with.
    schedule: Schedule,
    scripted: Vec<SwapConfig>,
    next_scripted: usize,
    /// Circuit instances that reported ready (so they listen to controls).
    ready: Vec<u64>,
    /// Controls for processes that are not listening yet.
    pending_controls: Vec<PendingControl>,
    /// Where live swap requests arrive (`RUN_DIR/requests/`).
    requests: PathBuf,
    /// A circuit silent for longer than this is hung.
    silent_after: Duration,
    /// When the processes were asked to stop (SIGTERM).
    stopping_since: Option<Instant>,
    /// When the sim ended cleanly.
    sim_done_at: Option<Instant>,
    /// Restarts waiting out their backoff.
    restart_due: Vec<DueRestart>,
    /// Peers lost for good while the sim flew on under the fallback: what was lost and how.
    /// The run ends in failure naming them, after the flight (the fallback kept it going).
    lost_for_good: Vec<String>,
    /// Instances the sim is told again and again are gone (a peer that died before the sim
    /// listened would otherwise be lost on the sim for `fallback.silent_after_s`), and when
    /// it was last told.
    retell_lost: Vec<(u64, Role)>,
    last_retold: Option<Instant>,
    /// Whether the circuit in charge has ever answered (published a snapshot).
    circuit_answered: bool,
    sim_started_at: Option<Instant>,
    /// The circuit's side served by this program in place of a circuit process
    /// ([`crate::peer`]), and when it was last asked to stop.
    peer: Option<&'a mut crate::peer::Peer>,
    peer_stop_first: Option<Instant>,
    peer_stop_last: Option<Instant>,
}

/// The newest snapshot of the circuit in charge (what a restarted circuit inherits).
#[derive(Debug, Clone)]
struct CircuitSnapshot {
    /// The circuit instance that published it.
    from_instance: u64,
    /// The interval after which it was taken.
    interval: u64,
    /// The snapshot, as the message carries it (JSON text).
    json: String,
}

/// A control waiting for its circuit to listen.
#[derive(Debug, Clone, Copy)]
struct PendingControl {
    kind: ControlKind,
    /// The circuit instance it is for.
    target: u64,
    /// The successor instance of a hand-over.
    successor: u64,
    /// The interval it names.
    at: u64,
}

/// A restart waiting out its backoff.
#[derive(Debug, Clone, Copy)]
struct DueRestart {
    at: Instant,
    role: Role,
}

/// Checks the scripted swaps of `resolved` and returns them in the order they happen.
fn scripted_swaps(resolved: &Resolved) -> anyhow::Result<Vec<SwapConfig>> {
    let s = &resolved.scenario;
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
    Ok(scripted)
}

/// Writes a live swap request's result for `flyloop swap`; a failure to write it is an event
/// (and a line on stderr), since the run itself goes on.
fn write_swap_result(events: &mut EventLog, file: &Path, result: &serde_json::Value) {
    if let Err(e) = std::fs::write(file, result.to_string()) {
        events.log(
            "swap_result_unwritten",
            json!({"file": file.display().to_string(), "error": e.to_string()}),
        );
        eprintln!(
            "flyloop: cannot write the swap result {}: {e}",
            file.display()
        );
    }
}

/// Runs the three processes of `resolved` to the end of the run, or, with `peer` (started on
/// this run), the sim and the sensors with the peer in the circuit process's place: they are
/// started and supervised as in any run; the peer is waited for (it says it is ready) before the
/// sim starts, its failure fails the run, and it is stopped before the run's shared memory is
/// removed.
pub fn run_processes(
    resolved: &Resolved,
    scenario: &Path,
    run_dir: &Path,
    run_id: u64,
    pin: bool,
    events: &mut EventLog,
    peer: Option<&mut crate::peer::Peer>,
) -> anyhow::Result<()> {
    let names: &[&str] = if peer.is_some() {
        crate::peer::refuse_unservable(resolved)?;
        &["flyloop-sim", "flyloop-sensors"]
    } else {
        &["flyloop-sim", "flyloop-sensors", "flyloop-circuit"]
    };
    for n in names {
        executable(n)?;
    }
    let s = &resolved.scenario;
    let ns = RunNamespace::new(run_id);
    let scripted = scripted_swaps(resolved)?;
    let links = Links::open(&ns)?;
    let mut sup = Supervisor {
        run_dir,
        scenario_path: scenario.to_string_lossy().into_owned(),
        run_id,
        pin,
        resolved,
        events: &mut *events,
        links,
        procs: Vec::new(),
        next_instance: 4,
        restarts: 0,
        failure: None,
        latest_snapshot: None,
        last_snapshot_at: None,
        schedule: Schedule::new(&s.schedule)?,
        scripted,
        next_scripted: 0,
        ready: Vec::new(),
        pending_controls: Vec::new(),
        requests: run_dir.join("requests"),
        silent_after: Duration::from_secs_f64(s.fallback.silent_after_s),
        stopping_since: None,
        sim_done_at: None,
        restart_due: Vec::new(),
        lost_for_good: Vec::new(),
        retell_lost: Vec::new(),
        last_retold: None,
        circuit_answered: false,
        sim_started_at: None,
        peer,
        peer_stop_first: None,
        peer_stop_last: None,
    };
    catch_termination();
    sup.start()?;
    while !sup.step()? {
        std::thread::sleep(Duration::from_millis(5));
    }
    let mut failure = sup.failure.take();
    if failure.is_none() && sup.lost_for_good.is_empty() {
        sup.note_unrecovered_silence();
    }
    if failure.is_none() && !sup.lost_for_good.is_empty() {
        failure = Some(sup.lost_for_good.join("; "));
    }
    // The supervisor's ports close before the run's files are removed.
    drop(sup);
    // Every process of the run has ended: clean up what dead ones left, then the run's files.
    ns.remove_files();
    let left = ns.leftover_files();
    if !left.is_empty() {
        events.log(
            "leftover_files",
            json!({"files": left.iter().map(|p| p.display().to_string()).collect::<Vec<_>>()}),
        );
    }
    match failure {
        Some(f) => Err(anyhow!("run failed: {f}")),
        None => Ok(()),
    }
}

impl Supervisor<'_> {
    /// The wingbeat (from time zero) at which exchange `k` starts.
    fn exchange_wingbeat(&self, k: u64) -> f64 {
        self.schedule.exchange(k).start_step as f64 / self.schedule.steps_per_wingbeat() as f64
    }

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
                &protocol::RunId(self.run_id).to_string(),
                "--instance",
                &instance.to_string(),
            ])
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        pin_command(&mut cmd, self.pin);
        die_with_launcher(&mut cmd);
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
            hung: None,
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
        kind: ControlKind,
        target: u64,
        successor: u64,
        at: u64,
    ) -> Result<(), TransportError> {
        if self.ready.contains(&target) {
            self.send_control(kind, target, successor, at)
        } else {
            self.pending_controls.push(PendingControl {
                kind,
                target,
                successor,
                at,
            });
            Ok(())
        }
    }

    fn send_control(
        &self,
        kind: ControlKind,
        target: u64,
        successor: u64,
        at: u64,
    ) -> Result<(), TransportError> {
        self.links.control.send_with(|c| {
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
    fn start_standby(&mut self, t: SwapTicket, binary: Option<&str>) -> anyhow::Result<()> {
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
            extra.push(
                self.schedule
                    .exchange_at_wingbeat(next.at_wingbeat)
                    .to_string(),
            );
        }
        let program = self.circuit_program(binary);
        let i = self.spawn(Role::Standby, instance, &extra, program.as_ref())?;
        self.events.log("swap_started", json!({"swap": t.id, "successor": instance, "circuit": t.circuit, "inherit_state": t.inherit, "at_interval": t.at_interval}));
        self.procs[i].swap = Some(t);
        Ok(())
    }

    fn finish_swap(&mut self, instance: u64, ok: bool, detail: &str) {
        let Some(p) = self.procs.iter_mut().find(|p| p.instance == instance) else {
            return;
        };
        let Some(t) = p.swap.take() else { return };
        if ok {
            p.role = Role::Circuit;
            self.events.log("swap_done", json!({"swap": t.id, "successor": instance, "circuit": t.circuit, "detail": detail}));
            eprintln!(
                "flyloop: swap {}: circuit instance {instance} ({}) is in charge: {detail}",
                t.id, t.circuit
            );
        } else {
            self.events.log("swap_failed", json!({"swap": t.id, "successor": instance, "circuit": t.circuit, "detail": detail}));
            eprintln!(
                "flyloop: SWAP FAILED ({}): {detail}; the old circuit stays in charge",
                t.id
            );
        }
        if let Some(f) = &t.result_file {
            let result = json!({"ok": ok, "successor": instance, "detail": detail});
            write_swap_result(self.events, f, &result);
        }
    }

    /// Starts the sensors, the first circuit (and a scripted swap's successor), waits until the
    /// circuits listen when a scripted swap needs them to, then starts the sim.
    fn start(&mut self) -> anyhow::Result<()> {
        let sensors_prog = self.resolved.scenario.processes.sensors.clone();
        self.spawn(Role::Sensors, 2, &[], sensors_prog.as_ref())?;
        let mut first = Vec::new();
        if let Some(w) = self.scripted.first() {
            first = vec![
                "--hand-over-at".to_string(),
                self.schedule
                    .exchange_at_wingbeat(w.at_wingbeat)
                    .to_string(),
            ];
        }
        if self.peer.is_none() {
            let prog = self.circuit_program(None);
            self.spawn(Role::Circuit, 3, &first, prog.as_ref())?;
        }
        for p in &self.procs {
            self.events.log(
                "process_started",
                json!({"process": p.label, "instance": p.instance, "pid": p.child.id()}),
            );
        }
        if let Some(w) = self.scripted.first().cloned() {
            self.next_scripted = 1;
            let t = SwapTicket::scripted(&w, &self.schedule);
            self.start_standby(t, w.binary.as_deref())?;
        }
        // With a scripted swap, the sim starts only when the circuits listen, so the hand-over
        // happens exactly at its interval however slowly the processes start.
        // A peer of this program opens its ports (and its view of the records) before it says
        // it is ready: the sim starts after that.
        if self.next_scripted > 0 || self.peer.is_some() {
            self.wait_for_circuits()?;
        }
        // Tell the old circuit whom it hands over to (it may have missed the successor's ready).
        if let (Some(w), Some(succ)) = (self.scripted.first(), self.standby()) {
            let at = self.schedule.exchange_at_wingbeat(w.at_wingbeat);
            self.control_circuit(ControlKind::HandOver, 3, succ, at)?;
        }
        let rd = self.run_dir.to_string_lossy().into_owned();
        let i = self.spawn(Role::Sim, 1, &["--run-dir".into(), rd], None)?;
        self.sim_started_at = Some(Instant::now());
        self.events.log(
            "process_started",
            json!({"process": "flyloop-sim", "instance": 1, "pid": self.procs[i].child.id()}),
        );
        std::fs::create_dir_all(&self.requests)?;
        Ok(())
    }

    /// The instance of the swap successor started first (in standby), if any.
    fn standby(&self) -> Option<u64> {
        self.procs
            .iter()
            .find(|p| p.role == Role::Standby)
            .map(|p| p.instance)
    }

    /// Waits (at most 30 s, or until a signal) until the first circuit and the standby
    /// successor report ready, or the successor has ended.
    fn wait_for_circuits(&mut self) -> anyhow::Result<()> {
        let standby = self.standby();
        let t0 = Instant::now();
        loop {
            let mut ready = Vec::new();
            self.links
                .status
                .receive_each(|m: &Status| -> Result<(), TransportError> {
                    if StatusKind::from_u32(m.kind) == Some(StatusKind::Ready) {
                        ready.push(m.instance);
                    }
                    Ok(())
                })?;
            for i in ready {
                if !self.ready.contains(&i) {
                    self.ready.push(i);
                }
            }
            let standby_gone = self
                .procs
                .iter_mut()
                .any(|p| p.role == Role::Standby && matches!(p.child.try_wait(), Ok(Some(_))));
            if self.ready.contains(&3)
                && (standby.is_none_or(|i| self.ready.contains(&i)) || standby_gone)
            {
                return Ok(());
            }
            if t0.elapsed() > Duration::from_secs(30) || INTERRUPTED.load(Ordering::SeqCst) {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// One round of supervision. Returns true when every process has ended and no restart is
    /// due: the run is over.
    fn step(&mut self) -> anyhow::Result<bool> {
        if self.failure.is_none() && INTERRUPTED.load(Ordering::SeqCst) {
            self.events.log(
                "interrupted",
                json!({"reason": "SIGINT or SIGTERM to flyloop"}),
            );
            self.failure =
                Some("interrupted by a signal; the files written so far are kept".into());
        }
        self.take_snapshots()?;
        self.take_status()?;
        if self.failure.is_none() {
            self.take_swap_requests();
        }
        self.take_exits()?;
        self.start_due_restarts()?;
        self.check_hung();
        self.retell_lost_peers()?;
        self.watch_peer();
        let all_done = self.procs.iter().all(|p| p.status.is_some());
        if all_done && self.restart_due.is_empty() && self.peer_done()? {
            return Ok(true);
        }
        self.stop_when_due();
        Ok(false)
    }

    /// A peer in the circuit's place that failed (the agent stopped: an episode closed) fails
    /// the run, which stops the processes.
    fn watch_peer(&mut self) {
        let Some(Err(e)) = self.peer.as_deref_mut().and_then(|p| p.ended()).cloned() else {
            return;
        };
        if self.failure.is_none() {
            self.events.log(
                "process_failed",
                json!({"process": "circuit peer", "instance": crate::peer::INSTANCE, "error": e}),
            );
            self.failure = Some(format!("the agent in the circuit's place: {e}"));
        }
    }

    /// Whether the peer in the circuit's place (if any) has ended. Called
    /// once the processes have ended: the peer is asked to stop (a `Stop` control, again every
    /// 50 ms; one answering its last measurement ends when the agent has answered it); one
    /// still busy after 35 s (an agent that never answers) is left to end by itself.
    fn peer_done(&mut self) -> anyhow::Result<bool> {
        let Some(peer) = self.peer.as_deref_mut() else {
            return Ok(true);
        };
        if peer.ended().is_some() {
            self.watch_peer();
            return Ok(true);
        }
        let now = Instant::now();
        let first = *self.peer_stop_first.get_or_insert(now);
        if now.duration_since(first) > Duration::from_secs(35) {
            self.events.log(
                "process_abandoned",
                json!({"process": "circuit peer", "reason": "still answering 35 s after the processes ended"}),
            );
            return Ok(true);
        }
        if self
            .peer_stop_last
            .is_none_or(|t| now.duration_since(t) > Duration::from_millis(50))
        {
            self.send_control(ControlKind::Stop, crate::peer::INSTANCE, 0, 0)?;
            self.peer_stop_last = Some(now);
        }
        Ok(false)
    }

    /// Snapshots: keeps the newest of the circuit in charge (what a restarted circuit inherits,
    /// and the sign that the circuit still answers).
    fn take_snapshots(&mut self) -> anyhow::Result<()> {
        let current = self.current_circuit();
        let mut newest = None;
        self.links
            .snapshots
            .receive_each(|m: &SnapshotMsg| -> Result<(), TransportError> {
                if Some(m.header.sender_instance_id) == current {
                    if let Some(t) = m.text() {
                        newest = Some(CircuitSnapshot {
                            from_instance: m.header.sender_instance_id,
                            interval: m.header.interval,
                            json: t.to_string(),
                        });
                    }
                }
                Ok(())
            })?;
        if let Some(snapshot) = newest {
            self.latest_snapshot = Some(snapshot);
            self.last_snapshot_at = Some(Instant::now());
            self.circuit_answered = true;
        }
        Ok(())
    }

    /// Status reports: circuits that listen, and the steps of a hand-over.
    fn take_status(&mut self) -> anyhow::Result<()> {
        let mut reports = Vec::new();
        self.links
            .status
            .receive_each(|s: &Status| -> Result<(), TransportError> {
                reports.push(*s);
                Ok(())
            })?;
        for r in reports {
            match StatusKind::from_u32(r.kind) {
                Some(StatusKind::Ready) => self.on_ready(r.instance)?,
                Some(StatusKind::HandedOver) => {
                    if let Some(p) = self.procs.iter_mut().find(|p| p.instance == r.instance) {
                        p.role = Role::Retired;
                    }
                    self.events.log("handed_over", json!({"instance": r.instance, "at_interval": r.interval, "wingbeat": self.exchange_wingbeat(r.interval)}));
                }
                Some(StatusKind::TookOver) => {
                    let inherited = self
                        .procs
                        .iter()
                        .find(|p| p.instance == r.instance)
                        .and_then(|p| p.swap.as_ref())
                        .is_some_and(|t| t.inherit);
                    let mut detail = format!("took over at interval {}", r.interval);
                    // 1 + values restored, 0 when the circuit does not say.
                    if inherited && r.detail == 1 {
                        detail.push_str(", but --inherit-state restored nothing: the two circuits share no node or edge name, so the successor starts from its own fresh state");
                        self.events.log(
                            "inherit_restored_nothing",
                            json!({"instance": r.instance, "at_interval": r.interval}),
                        );
                    } else if inherited && r.detail > 1 {
                        detail.push_str(&format!(
                            ", inheriting {} values of the old circuit's state",
                            r.detail - 1
                        ));
                    }
                    self.finish_swap(r.instance, true, &detail);
                    self.events.log("took_over", json!({"instance": r.instance, "at_interval": r.interval, "wingbeat": self.exchange_wingbeat(r.interval)}));
                    if let Some(w) = self.scripted.get(self.next_scripted).cloned() {
                        self.next_scripted += 1;
                        let t = SwapTicket::scripted(&w, &self.schedule);
                        self.start_standby(t, w.binary.as_deref())?;
                    }
                }
                Some(StatusKind::Refused) => self.on_refused(r.interval),
                _ => {}
            }
        }
        Ok(())
    }

    /// A circuit listens: send it what waited for it, and if it is a live swap's successor, ask
    /// the circuit in charge to hand over.
    fn on_ready(&mut self, instance: u64) -> anyhow::Result<()> {
        if !self.ready.contains(&instance) {
            self.ready.push(instance);
        }
        let due: Vec<_> = self
            .pending_controls
            .iter()
            .filter(|c| c.target == instance)
            .copied()
            .collect();
        self.pending_controls.retain(|c| c.target != instance);
        for c in due {
            self.send_control(c.kind, c.target, c.successor, c.at)?;
        }
        let live = self
            .procs
            .iter()
            .find(|p| p.instance == instance && p.role == Role::Standby)
            .and_then(|p| p.swap.clone());
        if let (Some(t), Some(old)) = (live, self.current_circuit()) {
            // A live swap hands over at the old circuit's next interval, a scripted one at its
            // own.
            let at = t.at_interval.unwrap_or(AT_NEXT_INTERVAL);
            self.control_circuit(ControlKind::HandOver, old, instance, at)?;
        }
        Ok(())
    }

    /// The old circuit refused the hand-over: the swap failed, its successor is stopped.
    fn on_refused(&mut self, interval: u64) {
        let standby = self
            .procs
            .iter()
            .filter(|p| p.role == Role::Standby && p.status.is_none())
            .map(|p| p.instance)
            .next();
        if let Some(i) = standby {
            self.finish_swap(
                i,
                false,
                &format!("the old circuit refused the hand-over at interval {interval}"),
            );
            if let Some(p) = self.procs.iter_mut().find(|p| p.instance == i) {
                terminate_child(&mut p.child);
            }
        }
    }

    /// Live swap requests from `flyloop swap`: each starts a successor in standby, or is
    /// answered at once with why it cannot.
    fn take_swap_requests(&mut self) {
        let Ok(dir) = std::fs::read_dir(&self.requests) else {
            return;
        };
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
                        result_file: Some(result_file.clone()),
                    };
                    if let Err(e) = self.start_standby(t, req.binary.as_deref()) {
                        let result = json!({"ok": false, "detail": format!("{e:#}")});
                        write_swap_result(self.events, &result_file, &result);
                    }
                }
                Err(e) => {
                    let result = json!({"ok": false, "detail": format!("bad request: {e}")});
                    write_swap_result(self.events, &result_file, &result);
                }
            }
        }
    }

    /// Processes that have ended since the last round: what each ending means for the run.
    fn take_exits(&mut self) -> anyhow::Result<()> {
        let mut exited = Vec::new();
        for (i, p) in self.procs.iter_mut().enumerate() {
            if p.status.is_none() {
                if let Some(st) = p.child.try_wait()? {
                    p.status = Some(st);
                    exited.push(i);
                }
            }
        }
        for i in exited {
            self.on_exit(i)?;
        }
        Ok(())
    }

    fn on_exit(&mut self, i: usize) -> anyhow::Result<()> {
        let (label, role, instance, st) = {
            let p = &self.procs[i];
            (
                p.label.clone(),
                p.role,
                p.instance,
                p.status.unwrap_or_default(),
            )
        };
        let crashed = !st.success();
        let tail = {
            let from_pipe = self.procs[i].tail.text();
            if from_pipe.is_empty() {
                log_tail(self.run_dir, &label)
            } else {
                from_pipe
            }
        };
        self.events.log(if crashed { "process_failed" } else { "process_exited" }, json!({"process": label, "instance": instance, "status": st.to_string(), "stderr_tail": tail}));
        if self.failure.is_some() {
            return Ok(());
        }
        match role {
            Role::Sim if crashed => self.failure = Some(format!("{label} ended with {st}: {tail}")),
            Role::Sim => self.sim_done_at = Some(Instant::now()),
            Role::Standby => {
                self.finish_swap(
                    instance,
                    false,
                    &format!("the successor ended before taking over ({st}): {tail}"),
                );
                if let Some(old) = self.current_circuit() {
                    self.control_circuit(ControlKind::SuccessorFailed, old, instance, 0)?;
                }
            }
            Role::Retired => {}
            // A peer ended in failure while the sim still flies (a clean exit is the end of
            // its part of the run).
            Role::Circuit | Role::Sensors if crashed && self.sim_done_at.is_none() => {
                // A peer is gone while the sim still flies.
                if role == Role::Circuit && self.current_circuit().is_some() {
                    return Ok(()); // another circuit is in charge
                }
                self.send_control(ControlKind::PeerLost, instance, 0, 0)?;
                let how = match &self.procs[i].hung {
                    Some(why) => why.clone(),
                    None => format!("ended with {st}"),
                };
                self.on_peer_lost(&label, role, instance, &how, &tail);
            }
            _ => {}
        }
        Ok(())
    }

    /// A lost sensor or circuit process: restart it if the scenario allows another restart,
    /// else fail the run (fallback `wait`) or fly on under the fallback.
    fn on_peer_lost(&mut self, label: &str, role: Role, instance: u64, how: &str, tail: &str) {
        let s = &self.resolved.scenario;
        let r = &s.restart;
        let allowed = match role {
            Role::Circuit => r.circuit,
            _ => r.sensors,
        };
        if allowed && self.restarts < r.max_restarts {
            let backoff = r.backoff_s * 2f64.powi(self.restarts as i32);
            self.restarts += 1;
            self.events.log("restart_scheduled", json!({"process": label, "in_s": backoff, "restart": self.restarts, "of": r.max_restarts}));
            eprintln!(
                "flyloop: {} {how}; restarting it in {backoff} s (restart {} of {})",
                self.program_of(role, label),
                self.restarts,
                r.max_restarts
            );
            self.restart_due.push(DueRestart {
                at: Instant::now() + Duration::from_secs_f64(backoff),
                role,
            });
        } else if s.fallback.policy == FallbackPolicy::Wait {
            self.failure = Some(format!(
                "{} {how}: it is gone, the fallback is `wait` and no restart is allowed (restart.{} = {}, {} of {} restarts used): the run cannot go on",
                self.program_of(role, label),
                if role == Role::Circuit { "circuit" } else { "sensors" },
                allowed,
                self.restarts,
                r.max_restarts
            ));
        } else {
            self.events.log("fallback", json!({"process": label, "policy": format!("{:?}", s.fallback.policy), "restart": false}));
            let policy = match s.fallback.policy {
                FallbackPolicy::OpenLoop => "open-loop",
                _ => "hold",
            };
            let tail = if tail.is_empty() {
                String::new()
            } else {
                format!(" (its stderr: {tail})")
            };
            let what = format!(
                "{} {how}{tail}, {}; the sim flew on under fallback.policy = \"{policy}\", without it",
                self.program_of(role, label),
                self.since_sim_start()
            );
            eprintln!("flyloop: {what}; the run will end in failure");
            self.lost_for_good.push(what);
            self.retell_lost.push((instance, role));
        }
    }

    /// How messages name the program of a lost peer: the `processes.*` command the scenario
    /// gave, or the built-in executable.
    fn program_of(&self, role: Role, label: &str) -> String {
        let (key, cmd) = match role {
            Role::Sensors => ("sensors", &self.resolved.scenario.processes.sensors),
            _ => ("circuit", &self.resolved.scenario.processes.circuit),
        };
        match cmd {
            Some(c) => format!(
                "processes.{key} = {} (the {key} process {label})",
                serde_json::to_string(c).unwrap_or_default()
            ),
            None => format!("the {key} process {label} (built-in, processes.{key} not set)"),
        }
    }

    /// A peer the sim found silent by its own deadline and flew without to the end (the sim may
    /// finish before the hung-circuit check here fires): lost for good as well. Read from the
    /// sim's events: its last `peer_silent` with no `circuit_recovered` after it.
    fn note_unrecovered_silence(&mut self) {
        let Ok(events) =
            protocol::rundir::read_events(&self.run_dir.join(protocol::rundir::EVENTS))
        else {
            return;
        };
        let last = events.iter().map(|e| &e.value).rfind(|v| {
            v["process"] == "flyloop-sim"
                && (v["event"] == "peer_silent" || v["event"] == "circuit_recovered")
        });
        if let Some(v) = last.filter(|v| v["event"] == "peer_silent") {
            let policy = match self.resolved.scenario.fallback.policy {
                FallbackPolicy::OpenLoop => "open-loop",
                _ => "hold",
            };
            let how = if self.circuit_answered {
                "stopped answering"
            } else {
                "never answered"
            };
            self.lost_for_good.push(format!(
                "{} (or the sensors) {how}: the sim heard no command for {:.1} s at wingbeat {:.2} and flew on under fallback.policy = \"{policy}\", without it, to the end",
                self.program_of(Role::Circuit, "flyloop-circuit"),
                v["silent_s"].as_f64().unwrap_or(f64::NAN),
                v["wingbeat"].as_f64().unwrap_or(f64::NAN),
            ));
        }
    }

    /// When it happened, as messages say it: seconds after the sim started.
    fn since_sim_start(&self) -> String {
        match self.sim_started_at {
            Some(t) => format!("{:.2} s after the sim started", t.elapsed().as_secs_f64()),
            None => "before the sim started".to_string(),
        }
    }

    /// Tells the sim again that the peers lost for good are gone, every 50 ms while it flies: a
    /// peer that died before the sim listened (a circuit program that exits at once) is then
    /// answered by the fallback at once, not after `fallback.silent_after_s` of silence. The
    /// sim takes the first word and ignores repeats.
    fn retell_lost_peers(&mut self) -> anyhow::Result<()> {
        if self.retell_lost.is_empty()
            || self.failure.is_some()
            || self.sim_done_at.is_some()
            || self.alive(Role::Sim).count() == 0
            || self
                .last_retold
                .is_some_and(|t| t.elapsed() < Duration::from_millis(50))
        {
            return Ok(());
        }
        // A circuit in charge again (a live swap's successor): the loss is over for it.
        let circuit_back = self.current_circuit().is_some();
        let due: Vec<u64> = self
            .retell_lost
            .iter()
            .filter(|(_, r)| !(circuit_back && *r == Role::Circuit))
            .map(|(i, _)| *i)
            .collect();
        for i in due {
            self.send_control(ControlKind::PeerLost, i, 0, 0)?;
        }
        self.last_retold = Some(Instant::now());
        Ok(())
    }

    /// Restarts whose backoff has passed; a restarted circuit inherits the newest snapshot.
    fn start_due_restarts(&mut self) -> anyhow::Result<()> {
        let now = Instant::now();
        let due: Vec<Role> = self
            .restart_due
            .iter()
            .filter(|d| d.at <= now)
            .map(|d| d.role)
            .collect();
        self.restart_due.retain(|d| d.at > now);
        for role in due {
            if self.failure.is_some() {
                break;
            }
            let instance = self.next_instance;
            self.next_instance += 1;
            let mut extra = Vec::new();
            if role == Role::Circuit {
                if let Some(CircuitSnapshot {
                    from_instance: from,
                    interval,
                    json: text,
                }) = &self.latest_snapshot
                {
                    let dir = self.run_dir.join("snapshots");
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
                self.circuit_program(None)
            } else {
                self.resolved.scenario.processes.sensors.clone()
            };
            let i = self.spawn(role, instance, &extra, prog.as_ref())?;
            if role == Role::Circuit {
                self.circuit_answered = false;
            }
            let p = &self.procs[i];
            self.events.log("process_restarted", json!({"process": p.label, "instance": instance, "pid": p.child.id(), "inherits": extra.get(1)}));
        }
        Ok(())
    }

    /// A circuit that is alive but has stopped answering (no snapshot for `silent_after`
    /// while the sim and the sensors run): hung, so it is killed and treated as lost. One that
    /// never answers is found by the sim's own deadline, which starts when the sim flies (its
    /// set-up, such as finding the hover orbit, takes a while), and is reported when the run
    /// ends ([`Supervisor::note_unrecovered_silence`]).
    fn check_hung(&mut self) {
        if self.failure.is_some() || self.sim_done_at.is_some() {
            return;
        }
        let (Some(t), Some(cur)) = (self.last_snapshot_at, self.current_circuit()) else {
            return;
        };
        if t.elapsed() > self.silent_after
            && self.alive(Role::Sim).count() > 0
            && self.alive(Role::Sensors).count() > 0
        {
            let silent = t.elapsed().as_secs_f64();
            let why = format!("stopped answering (no snapshot for {silent:.1} s; killed)");
            if let Some(p) = self
                .procs
                .iter_mut()
                .find(|p| p.instance == cur && p.status.is_none())
            {
                self.events.log("process_hung", json!({"process": p.label, "instance": cur, "silent_s": silent, "action": "SIGKILL"}));
                eprintln!(
                    "flyloop: {} has not answered for {silent:.1} s: killing it",
                    p.label
                );
                p.hung = Some(why);
                let _ = p.child.kill();
            }
            self.last_snapshot_at = None;
        }
    }

    /// Ending the run: after the sim ends the others end by themselves (given a second), after
    /// a failure they are asked to stop; whoever has not stopped 5 s after SIGTERM is killed.
    fn stop_when_due(&mut self) {
        if let Some(t) = self.sim_done_at {
            if t.elapsed() > Duration::from_secs(1) && self.stopping_since.is_none() {
                for p in self.procs.iter_mut().filter(|p| p.status.is_none()) {
                    self.events.log("process_stopped", json!({"process": p.label, "reason": "still running 1 s after the sim finished"}));
                    terminate_child(&mut p.child);
                }
                self.stopping_since = Some(Instant::now());
            }
            self.restart_due.clear();
        }
        if self.failure.is_some() && self.stopping_since.is_none() {
            for p in self.procs.iter_mut().filter(|p| p.status.is_none()) {
                terminate_child(&mut p.child);
            }
            self.stopping_since = Some(Instant::now());
            self.restart_due.clear();
        }
        if let Some(t) = self.stopping_since {
            if t.elapsed() > Duration::from_secs(5) {
                for p in self.procs.iter_mut().filter(|p| p.status.is_none()) {
                    let _ = p.child.kill();
                    self.events.log(
                        "process_killed",
                        json!({"process": p.label, "reason": "did not stop 5 s after SIGTERM"}),
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::procs::new_run_id;

    fn swap(at_wingbeat: u64) -> SwapConfig {
        SwapConfig {
            at_wingbeat,
            circuit: "pid-pitch".into(),
            inherit_state: true,
            binary: None,
        }
    }

    #[test]
    fn scripted_swaps_come_in_order_and_inside_the_run() {
        let mut r = crate::scenario::load(None, &["run.wingbeats=100".to_string()]).unwrap();
        r.scenario.swap = vec![swap(60), swap(20)];
        let s = scripted_swaps(&r).unwrap();
        assert_eq!(
            s.iter().map(|w| w.at_wingbeat).collect::<Vec<_>>(),
            [20, 60]
        );
        let sched = Schedule::new(&r.scenario.schedule).unwrap();
        let t = SwapTicket::scripted(&s[0], &sched);
        assert_eq!(t.at_interval, Some(40));
        // A delay that adds an exchange per wingbeat (samples mid-interval, Td below the
        // wait for the next boundary): wingbeat 20 starts at exchange 60.
        let short = Schedule::new(&protocol::schedule::ScheduleConfig {
            sensing_phase_wingbeats: 0.3,
            delay_wingbeats: 0.1,
            ..Default::default()
        })
        .unwrap();
        assert_eq!(SwapTicket::scripted(&s[0], &short).at_interval, Some(60));
        assert_eq!(t.id, "scripted@20");
        assert!(t.inherit && t.result_file.is_none());
        for at in [0, 100, 150] {
            r.scenario.swap = vec![swap(at)];
            let e = scripted_swaps(&r).unwrap_err().to_string();
            assert_eq!(
                e,
                format!("swap.at_wingbeat = {at}: allowed 1 to 99 (inside the run)")
            );
        }
    }

    #[test]
    fn a_swap_result_that_cannot_be_written_is_an_event() {
        let d = std::env::temp_dir().join(format!(
            "flyloop-swap-result-{}",
            protocol::RunId(new_run_id())
        ));
        std::fs::create_dir_all(&d).unwrap();
        let mut events = EventLog::create(&d).unwrap();
        let ok = d.join("a.result");
        write_swap_result(&mut events, &ok, &json!({"ok": true}));
        assert_eq!(std::fs::read_to_string(&ok).unwrap(), r#"{"ok":true}"#);
        let unwritable = d.join("no-such-folder").join("b.result");
        write_swap_result(&mut events, &unwritable, &json!({"ok": false}));
        let log = std::fs::read_to_string(d.join("events.jsonl")).unwrap();
        let e: serde_json::Value = serde_json::from_str(log.lines().last().unwrap()).unwrap();
        assert_eq!(e["event"], "swap_result_unwritten");
        assert!(e["file"].as_str().unwrap().ends_with("b.result"), "{e}");
        assert!(!e["error"].as_str().unwrap().is_empty());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn the_log_tail_is_the_last_three_lines_that_say_something() {
        let d = std::env::temp_dir().join(format!(
            "flyloop-log-tail-{}",
            protocol::RunId(new_run_id())
        ));
        std::fs::create_dir_all(d.join("logs")).unwrap();
        std::fs::write(d.join("logs/flyloop-sim.log"), "a\nb\n\nc\nd\n\n").unwrap();
        assert_eq!(log_tail(&d, "flyloop-sim"), "b | c | d");
        assert_eq!(log_tail(&d, "flyloop-circuit"), "");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
