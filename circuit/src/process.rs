//! `flyloop-circuit serve`: the circuit process of a multi-process run.
//!
//! It answers every interval's measurements with one command per measurement, publishes its
//! whole state after every interval (a [`protocol::control::SnapshotMsg`]), and takes part in
//! the hand-over of a hot swap (see [`protocol::control`]): as the old circuit it answers up to
//! the agreed interval and hands over; started with `--standby` it waits for the hand-over,
//! optionally restores the old circuit's snapshot, and answers from there on.
//!
//! As a trio worker (`flyloop-circuit worker`) it publishes no snapshot per interval (a trio
//! has no swaps, and the JSON text of a snapshot costs more than the interval's update): its
//! sign of progress for the launcher is a [`StatusKind::Progress`] report at most every
//! [`PROGRESS_EVERY`] of wall time while it answers.

use crate::{CircuitConfig, CircuitStage, FramedCircuit, Snapshot};
use anyhow::{anyhow, bail, Context};
use iceoryx2::prelude::*;
use protocol::circuit_to_sim::CommandBatch;
use protocol::control::{Control, ControlKind, SnapshotMsg, Status, StatusKind, AT_NEXT_INTERVAL};
use protocol::scenario::{section, FallbackConfig, RunConfig};
use protocol::schedule::{Schedule, ScheduleConfig};
use protocol::sensors_to_circuit::MeasurementBatch;
use protocol::services::{Attached, Ear, Inbox, Ipc, Outbox, RunNamespace, Topic};
use protocol::stage::Answer;
use protocol::Header;
use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Options of `flyloop-circuit serve` (the launcher passes them; its `main` parses them).
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// The resolved scenario (the run directory's `scenario.toml`).
    pub scenario: PathBuf,
    /// The run id, hexadecimal.
    pub run_id: String,
    /// This process instance's id.
    pub instance: u64,
    /// Use this circuit (a shipped name or a file) instead of the scenario's `circuit.file`;
    /// the scenario's `circuit.params` then do not apply.
    pub circuit_file: Option<String>,
    /// Start as the successor of a hot swap: wait for the old circuit to hand over.
    pub standby: bool,
    /// With `--standby`: take over the old circuit's state (by node name).
    pub inherit_state: bool,
    /// Restore this snapshot (JSON) before the first update (a restarted circuit).
    pub inherit_file: Option<PathBuf>,
    /// Hand over to a standby successor at this interval (a scripted swap).
    pub hand_over_at: Option<u64>,
    /// Stamp messages with this protocol version instead of ours (for testing that peers of
    /// another version are refused).
    pub pretend_protocol_version: Option<u32>,
    /// Misbehave, for fault tests: `crash-at:N`, `hang-at:N`, `late-ms:M`, `nan-at:N`,
    /// `huge-at:N` (N an interval), or `ignore-sigterm`.
    pub fault: Option<String>,
}

use protocol::fault::Fault;

fn parse_fault(arg: Option<&str>, instance: u64) -> anyhow::Result<Fault> {
    match arg {
        Some(s) => protocol::fault::parse_kind(s).map_err(|e| anyhow!("--fault: {e}")),
        None => protocol::fault::from_env("circuit", instance)
            .map_err(|e| anyhow!("FLYLOOP_FAULT: {e}")),
    }
}

/// How often, at most, a trio's circuit reports [`StatusKind::Progress`] while it answers.
pub const PROGRESS_EVERY: Duration = Duration::from_millis(100);

fn iox<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> anyhow::Error {
    move |e| anyhow!("iceoryx2: cannot {what}: {e:?}")
}

/// Runs the circuit process to the end of the run (or of its part in it).
pub fn serve(args: &ServeOptions) -> anyhow::Result<()> {
    let (table, base) = protocol::scenario::read_scenario_file(&args.scenario)?;
    let run_id = protocol::RunId::parse(&args.run_id)
        .with_context(|| format!("--run-id {:?}", args.run_id))?;
    let mut cfg: CircuitConfig = section(&table, "circuit")?;
    if let Some(f) = &args.circuit_file {
        cfg = CircuitConfig {
            file: f.clone(),
            params: Default::default(),
        };
    }
    let stage =
        CircuitStage::new(&cfg, &base).with_context(|| format!("circuit {:?}", cfg.file))?;
    let mut circuit = FramedCircuit::new(stage, run_id, args.instance);
    if let Some(v) = args.pretend_protocol_version {
        circuit.protocol_version = v;
    }
    if let Some(f) = &args.inherit_file {
        let text =
            std::fs::read_to_string(f).with_context(|| format!("cannot read {}", f.display()))?;
        let snap: Snapshot =
            serde_json::from_str(&text).with_context(|| format!("{}", f.display()))?;
        let report = circuit.stage.restore(&snap);
        eprintln!(
            "flyloop-circuit {}: restored {}: {report}",
            args.instance,
            f.display()
        );
    }
    let fault = parse_fault(args.fault.as_deref(), args.instance)?;
    let mut p = Process::new(RunNamespace::new(run_id), circuit, &table, fault)?;
    p.active = !args.standby;
    p.inherit = args.inherit_state;
    p.hand_over_at = args.hand_over_at;
    p.run()
}

/// What answers a batch in the circuit's place: given the framed circuit (which frames the
/// commands as it does in a flight: header, measurement indices, sensing times), the
/// measurements and the command slot, it writes the commands. [`serve_answering`] drives it.
pub type Answerer =
    Box<dyn FnMut(&mut FramedCircuit, &MeasurementBatch, &mut CommandBatch) -> anyhow::Result<()>>;

/// The circuit process's part of a run (instance `instance` of run `run_id`, on the resolved
/// `scenario`), served from inside another program (`flight::peer`: a learning agent in the
/// circuit's place): the same ports, statuses, snapshots and loop as `flyloop-circuit serve`,
/// but every batch is answered by `answer`. The host program's signals stay its own (the
/// WaitSet does not handle them); a [`ControlKind::Stop`] for `instance` ends it.
pub fn serve_answering(
    scenario: &std::path::Path,
    run_id: u64,
    instance: u64,
    answer: Answerer,
) -> anyhow::Result<()> {
    let (table, base) = protocol::scenario::read_scenario_file(scenario)?;
    let circuit = FramedCircuit::from_table(&table, &base, run_id, instance)?;
    let mut p = Process::new(RunNamespace::new(run_id), circuit, &table, Fault::None)?;
    p.answer = Some(answer);
    p.own_signals = false;
    // Nobody takes over from an agent (no swap, no restart): its state is not published.
    p.snapshot_every_interval = false;
    p.run()
}

/// Options of `flyloop-circuit worker` (a trio's launcher passes them; its `main` parses them).
#[derive(Debug, Clone)]
pub struct WorkerOptions {
    /// The trio's id, hexadecimal (the namespace of its iceoryx2 services).
    pub trio: String,
    /// This process instance's id.
    pub instance: u64,
}

/// Runs the circuit worker of a trio: opens the trio's services once, then serves point after
/// point (each with a circuit built afresh from the point's scenario), until told to stop.
pub fn worker(args: &WorkerOptions) -> anyhow::Result<()> {
    let trio = protocol::worker::parse_hex(&args.trio).map_err(|e| anyhow!("--trio {e}"))?;
    let ns = RunNamespace::new(trio);
    let ports = Ports::open(&ns, args.instance, true)?;
    // One wake-up of the sim for all the batches answered before a sleep (design §3,
    // "Wake-ups in a trio"); `serve` sends it before every wait, and below at the point's end.
    ports.commands.defer_wakeups();
    let points = protocol::worker::PointInbox::open(&ports.node, &ns, args.instance)?;
    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(iox("create a WaitSet"))?;
    let ears = Attached::new(&waitset, &ports.ears())?;
    wait_for_sim(&ports, Duration::from_secs(30))?;
    protocol::worker::report(&ports.status_out, trio, args.instance, StatusKind::Ready, 0)?;
    loop {
        let order = match points.next()? {
            protocol::worker::Next::Stop => return Ok(()),
            protocol::worker::Next::Point(o) => o,
        };
        let label = order.label();
        let (table, base) = protocol::scenario::read_scenario_file(&order.scenario)?;
        let circuit = FramedCircuit::from_table(&table, &base, order.run_id, args.instance)
            .map_err(|e| anyhow!("point {label}: circuit: {e:#}"))?;
        let fault = protocol::fault::for_point("circuit", args.instance, &label)
            .map_err(|e| anyhow!("FLYLOOP_TRIO_FAULT: {e}"))?;
        let mut p = Process::new(ns, circuit, &table, fault)?;
        p.drop_foreign = true;
        p.snapshot_every_interval = false;
        p.progress_every = Some(PROGRESS_EVERY);
        p.serve(&ports, &ears)
            .map_err(|e| anyhow!("point {label}: {e:#}"))?;
        // The last commands' wake-up.
        ports.commands.wake_pending()?;
        let served = p.last_answered.map_or(0, |l| l + 1);
        protocol::worker::report(
            &ports.status_out,
            order.run_id,
            args.instance,
            StatusKind::PointDone,
            served,
        )?;
    }
}

/// Waits until the sim subscribes to the commands.
fn wait_for_sim(ports: &Ports, startup: Duration) -> anyhow::Result<()> {
    let t0 = Instant::now();
    while ports.commands.subscriber_count() < 1 {
        if t0.elapsed() > startup {
            bail!(
                "no sim subscribed to the commands for {:.0} s",
                startup.as_secs_f64()
            );
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(())
}

struct Process {
    ns: RunNamespace,
    circuit: FramedCircuit,
    intervals: u64,
    silent_after: Duration,
    /// Answering measurements (false while a standby waits for its hand-over).
    active: bool,
    inherit: bool,
    /// Values restored when it took over with the old circuit's state (reported in its
    /// `TookOver` status).
    restored: Option<usize>,
    last_answered: Option<u64>,
    /// The first interval a successor answers.
    hand_over_at: Option<u64>,
    /// The successor that reported ready.
    successor: Option<u64>,
    /// For a standby: the interval the old circuit handed over at.
    take_over_at: Option<u64>,
    /// For a standby: measurements received before taking over.
    pending: VecDeque<Box<MeasurementBatch>>,
    /// For a standby: the old circuit's recent snapshots by interval.
    snapshots: BTreeMap<u64, String>,
    fault: Fault,
    status_seq: u64,
    /// A trio worker: measurements of another run (an earlier point) are dropped unanswered.
    drop_foreign: bool,
    /// Publish a snapshot after every interval answered (a run of its own: what a swap's
    /// successor and a restarted circuit inherit). A hand-over publishes one regardless.
    snapshot_every_interval: bool,
    /// A trio worker: report [`StatusKind::Progress`] at most this often while answering.
    progress_every: Option<Duration>,
    last_progress: Instant,
    /// Answers in the circuit's place ([`serve_answering`]); `None`: the circuit answers.
    answer: Option<Answerer>,
    /// The WaitSet handles SIGINT and SIGTERM (a process of its own); off inside a host
    /// program.
    own_signals: bool,
}

struct Ports {
    node: Node<Ipc>,
    measurements: Inbox<MeasurementBatch>,
    commands: Outbox<CommandBatch>,
    snapshots_out: Outbox<SnapshotMsg>,
    snapshots_in: Option<Inbox<SnapshotMsg>>,
    status_out: Outbox<Status>,
    status_in: Inbox<Status>,
    control: Inbox<Control>,
}

enum Next {
    Continue,
    Finished,
}

impl Ports {
    /// The inboxes whose listeners are attached to the circuit's `WaitSet`.
    fn ears(&self) -> Vec<&dyn Ear> {
        let mut v: Vec<&dyn Ear> = vec![&self.measurements, &self.control, &self.status_in];
        if let Some(s) = &self.snapshots_in {
            v.push(s);
        }
        v
    }

    fn open(ns: &RunNamespace, instance: u64, active: bool) -> anyhow::Result<Self> {
        let node = ns.node(&format!("circuit-{instance}"))?;
        Ok(Ports {
            measurements: Inbox::open(&node, ns, Topic::Measurements)?,
            commands: Outbox::open(&node, ns, Topic::Commands)?,
            snapshots_out: Outbox::open(&node, ns, Topic::Snapshots)?,
            snapshots_in: if active {
                None
            } else {
                Some(Inbox::open(&node, ns, Topic::Snapshots)?)
            },
            status_out: Outbox::open(&node, ns, Topic::Status)?,
            status_in: Inbox::open(&node, ns, Topic::Status)?,
            control: Inbox::open(&node, ns, Topic::Control)?,
            node,
        })
    }
}

impl Process {
    fn status(&mut self, ports: &Ports, kind: StatusKind, interval: u64) -> anyhow::Result<()> {
        let (run_id, instance) = (self.circuit.run_id, self.circuit.instance_id);
        let seq = self.status_seq;
        self.status_seq += 1;
        let detail = match (kind, self.restored) {
            (StatusKind::TookOver, Some(n)) => u32::try_from(n).unwrap_or(u32::MAX - 1) + 1,
            _ => 0,
        };
        ports.status_out.send_with(|s| {
            s.header = Header::new(run_id, instance, interval, 0, seq);
            s.kind = kind as u32;
            s.detail = detail;
            s.instance = instance;
            s.interval = interval;
        })?;
        Ok(())
    }

    fn publish_snapshot(&mut self, ports: &Ports, interval: u64) -> anyhow::Result<()> {
        let text = serde_json::to_string(&self.circuit.stage.snapshot())?;
        let (run_id, instance) = (self.circuit.run_id, self.circuit.instance_id);
        let mut fits = true;
        ports.snapshots_out.send_with(|m| {
            m.header = Header::new(run_id, instance, interval, 0, interval);
            fits = m.set_text(&text);
        })?;
        if !fits {
            bail!(
                "the circuit's snapshot ({} bytes) exceeds the snapshot message",
                text.len()
            );
        }
        Ok(())
    }

    fn new(
        ns: RunNamespace,
        circuit: FramedCircuit,
        table: &toml::Table,
        fault: Fault,
    ) -> anyhow::Result<Self> {
        let run: RunConfig = section(table, "run")?;
        let schedule = Schedule::new(&section::<ScheduleConfig>(table, "schedule")?)?;
        let fallback: FallbackConfig = section(table, "fallback")?;
        Ok(Process {
            ns,
            circuit,
            intervals: schedule.exchanges_for(run.wingbeats),
            silent_after: Duration::from_secs_f64(fallback.silent_after_s),
            active: true,
            inherit: false,
            restored: None,
            last_answered: None,
            hand_over_at: None,
            successor: None,
            take_over_at: None,
            pending: VecDeque::new(),
            snapshots: BTreeMap::new(),
            fault,
            status_seq: 0,
            drop_foreign: false,
            snapshot_every_interval: true,
            progress_every: None,
            last_progress: Instant::now(),
            answer: None,
            own_signals: true,
        })
    }

    fn run(&mut self) -> anyhow::Result<()> {
        let ports = Ports::open(&self.ns, self.circuit.instance_id, self.active)?;
        let signals = if self.own_signals {
            SignalHandlingMode::HandleTerminationRequests
        } else {
            SignalHandlingMode::Disabled
        };
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(signals)
            .create::<Ipc>()
            .map_err(iox("create a WaitSet"))?;
        let ears = Attached::new(&waitset, &ports.ears())?;
        self.serve(&ports, &ears)
    }

    /// Serves the run on open ports (`ears` are their listeners, attached) until its last interval,
    /// a hand-over or a `Stop`.
    fn serve(&mut self, ports: &Ports, ears: &Attached) -> anyhow::Result<()> {
        let instance = self.circuit.instance_id;
        if self.fault == Fault::IgnoreSigterm {
            // SAFETY: installs the "ignore" disposition; no handler code runs.
            unsafe {
                libc::signal(libc::SIGTERM, libc::SIG_IGN);
            }
        }
        let startup = self.silent_after.max(Duration::from_secs(30));
        // Every instance says it is up and listening (the launcher, an old circuit waiting to
        // hand over, and a sim waiting for a replacement listen).
        self.status(ports, StatusKind::Ready, 0)?;
        wait_for_sim(ports, startup)?;
        let mut last_heard = Instant::now();
        let mut said_silent: Option<Instant> = None;
        loop {
            let mut progressed = false;
            for c in self.drain_controls(ports)? {
                progressed = true;
                if let Next::Finished = self.on_control(ports, &c)? {
                    return Ok(());
                }
            }
            for s in ports.status_in.take_all()? {
                self.on_status(&s);
            }
            if let Some(si) = &ports.snapshots_in {
                let snaps = &mut self.snapshots;
                si.receive_each(
                    |m: &SnapshotMsg| -> Result<(), protocol::services::TransportError> {
                        if let Some(t) = m.text() {
                            snaps.insert(m.header.interval, t.to_string());
                            while snaps.len() > 8 {
                                snaps.pop_first();
                            }
                        }
                        Ok(())
                    },
                )?;
            }
            if !self.active && self.take_over_at.is_some() {
                self.take_over(ports, ears)?;
                progressed = true;
            }
            // Measurements, one batch at a time, each answered where it lies in shared memory.
            loop {
                let got = ports
                    .measurements
                    .receive_one(|b: &MeasurementBatch| self.take_batch(ports, b, ears))?;
                let Some(next) = got else { break };
                progressed = true;
                if let Next::Finished = next? {
                    return Ok(());
                }
            }
            if progressed {
                last_heard = Instant::now();
                continue;
            }
            // The commands answered since the last sleep go out with one wake-up (deferred in
            // a trio; nothing is pending otherwise).
            ports.commands.wake_pending()?;
            let w = ears.wait_once(self.silent_after)?;
            let woke = w.notified;
            if w.terminate && self.fault != Fault::IgnoreSigterm {
                bail!(
                    "terminated by a signal after interval {:?}",
                    self.last_answered
                );
            }
            if !woke && last_heard.elapsed() >= self.silent_after && self.active {
                // Upstream silence: a standby may wait indefinitely, an active circuit reports.
                if ports.node.wait(Duration::ZERO).is_err() && self.fault != Fault::IgnoreSigterm {
                    bail!("terminated by a signal");
                }
                // Said once per silence limit (a wait may also return early, e.g. after a drain).
                if said_silent.is_none_or(|t| t.elapsed() >= self.silent_after) {
                    said_silent = Some(Instant::now());
                    eprintln!(
                        "flyloop-circuit {instance}: no measurements for {:.1} s after interval {:?}",
                        last_heard.elapsed().as_secs_f64(),
                        self.last_answered
                    );
                }
                if last_heard.elapsed() >= self.silent_after * 30 {
                    bail!(
                        "no measurements for {:.0} s: the sensor process is gone",
                        last_heard.elapsed().as_secs_f64()
                    );
                }
            }
        }
    }

    /// One received batch: dropped (another run's), kept for later (a standby), or answered.
    fn take_batch(
        &mut self,
        ports: &Ports,
        b: &MeasurementBatch,
        ears: &Attached,
    ) -> anyhow::Result<Next> {
        if self.drop_foreign && b.header.run_id != self.circuit.run_id {
            return Ok(Next::Continue);
        }
        if !self.active {
            self.pending.push_back(Box::new(*b));
            while self.pending.len() > protocol::services::QUEUE_DEPTH {
                self.pending.pop_front();
            }
            return Ok(Next::Continue);
        }
        self.on_batch(ports, b, ears)
    }

    fn drain_controls(&mut self, ports: &Ports) -> anyhow::Result<Vec<Control>> {
        Ok(ports.control.take_all()?)
    }

    fn on_control(&mut self, ports: &Ports, c: &Control) -> anyhow::Result<Next> {
        if c.target_instance != self.circuit.instance_id
            || c.header.check(self.circuit.run_id).is_err()
        {
            return Ok(Next::Continue);
        }
        match ControlKind::from_u32(c.kind) {
            Some(ControlKind::HandOver) => {
                let next = self.last_answered.map(|l| l + 1).unwrap_or(0);
                let k = if c.at_interval == AT_NEXT_INTERVAL {
                    next
                } else {
                    c.at_interval
                };
                if k < next {
                    eprintln!("flyloop-circuit {}: hand-over at interval {k} refused: already answered {next}", self.circuit.instance_id);
                    self.status(ports, StatusKind::Refused, k)?;
                } else {
                    self.hand_over_at = Some(k);
                    self.successor = self.successor.or(Some(c.successor_instance));
                }
            }
            Some(ControlKind::Stop) => return Ok(Next::Finished),
            Some(ControlKind::SuccessorFailed) => {
                eprintln!(
                    "flyloop-circuit {}: the successor failed; this circuit stays in charge",
                    self.circuit.instance_id
                );
                self.hand_over_at = None;
                self.successor = None;
            }
            _ => {}
        }
        Ok(Next::Continue)
    }

    fn on_status(&mut self, s: &Status) {
        if s.header.check(self.circuit.run_id).is_err() || s.instance == self.circuit.instance_id {
            return;
        }
        match StatusKind::from_u32(s.kind) {
            Some(StatusKind::Ready) if s.instance > self.circuit.instance_id => {
                self.successor.get_or_insert(s.instance);
            }
            Some(StatusKind::HandedOver) if !self.active => {
                self.take_over_at = Some(s.interval);
            }
            _ => {}
        }
    }

    /// The standby takes over at `take_over_at`.
    fn take_over(&mut self, ports: &Ports, ears: &Attached) -> anyhow::Result<()> {
        let k = self.take_over_at.unwrap_or(0);
        if self.inherit && k > 0 {
            // The old circuit publishes its snapshot of k - 1 right before handing over.
            let t0 = Instant::now();
            loop {
                if let Some(si) = &ports.snapshots_in {
                    let snaps = &mut self.snapshots;
                    si.receive_each(
                        |m: &SnapshotMsg| -> Result<(), protocol::services::TransportError> {
                            if let Some(t) = m.text() {
                                snaps.insert(m.header.interval, t.to_string());
                            }
                            Ok(())
                        },
                    )?;
                }
                if self.snapshots.contains_key(&(k - 1)) || t0.elapsed() > self.silent_after {
                    break;
                }
                std::thread::sleep(Duration::from_micros(200));
            }
            let Some(text) = self.snapshots.get(&(k - 1)) else {
                self.status(ports, StatusKind::Failed, k)?;
                bail!("hand-over at interval {k}: the old circuit's snapshot of interval {} never arrived", k - 1);
            };
            let snap: Snapshot =
                serde_json::from_str(text).context("the old circuit's snapshot")?;
            let report = self.circuit.stage.restore(&snap);
            self.restored = Some(report.restored);
            eprintln!(
                "flyloop-circuit {}: inherited the state of interval {}: {report}",
                self.circuit.instance_id,
                k - 1
            );
        }
        self.active = true;
        self.last_answered = k.checked_sub(1);
        self.status(ports, StatusKind::TookOver, k)?;
        let pending: Vec<Box<MeasurementBatch>> = self.pending.drain(..).collect();
        for b in pending {
            if let Next::Finished = self.on_batch(ports, &b, ears)? {
                break;
            }
        }
        Ok(())
    }

    fn on_batch(
        &mut self,
        ports: &Ports,
        b: &MeasurementBatch,
        ears: &Attached,
    ) -> anyhow::Result<Next> {
        let k = b.header.interval;
        if self.last_answered.is_some_and(|l| k <= l) {
            return Ok(Next::Continue); // a repeat (forwarded at a hand-over)
        }
        if let Some(h) = self.hand_over_at {
            if k >= h {
                if self.wait_for_successor(ports, ears)? {
                    // The successor may have subscribed after this batch was sent: send it on.
                    let fwd = Outbox::<MeasurementBatch>::open(
                        &ports.node,
                        &self.ns,
                        Topic::Measurements,
                    )?;
                    let t0 = Instant::now();
                    while fwd.subscriber_count() < 2 && t0.elapsed() < Duration::from_secs(1) {
                        std::thread::sleep(Duration::from_micros(200));
                    }
                    fwd.send_with(|out| *out = *b)?;
                    if let Some(l) = self.last_answered {
                        self.publish_snapshot(ports, l)?;
                    }
                    self.status(ports, StatusKind::HandedOver, h)?;
                    eprintln!(
                        "flyloop-circuit {}: handed over at interval {h}",
                        self.circuit.instance_id
                    );
                    return Ok(Next::Finished);
                }
                eprintln!("flyloop-circuit {}: no successor ready for the hand-over at interval {h}: staying in charge", self.circuit.instance_id);
                self.status(ports, StatusKind::Refused, h)?;
                self.hand_over_at = None;
            }
        }
        protocol::fault::act(self.fault, k);
        let fault = self.fault;
        let circuit = &mut self.circuit;
        let answer = &mut self.answer;
        // A batch the circuit refuses (another run's, or spikes lost) gets no answer: the
        // command is not sent, and the error ends the process.
        ports.commands.try_send_reused(|out| {
            match answer {
                Some(f) => {
                    circuit.check(b)?;
                    f(circuit, b, out)?
                }
                None => circuit.answer(b, out)?,
            }
            let bad = match fault {
                Fault::NanAt(n) if k == n => Some(f64::NAN),
                Fault::HugeAt(n) if k == n => Some(1.0e3),
                _ => None,
            };
            if let Some(v) = bad {
                for c in &mut out.items[..out.n as usize] {
                    for a in c.amplitudes.iter_mut() {
                        *a = v;
                    }
                }
            }
            Ok::<(), anyhow::Error>(())
        })??;
        self.last_answered = Some(k);
        if self.snapshot_every_interval {
            self.publish_snapshot(ports, k)?;
        }
        if let Some(every) = self.progress_every {
            if self.last_progress.elapsed() >= every {
                self.status(ports, StatusKind::Progress, k)?;
                self.last_progress = Instant::now();
            }
        }
        if k + 1 >= self.intervals {
            return Ok(Next::Finished);
        }
        Ok(Next::Continue)
    }

    /// Waits (up to the silence limit) for a successor to report ready.
    fn wait_for_successor(&mut self, ports: &Ports, ears: &Attached) -> anyhow::Result<bool> {
        let t0 = Instant::now();
        loop {
            for s in ports.status_in.take_all()? {
                self.on_status(&s);
            }
            for c in self.drain_controls(ports)? {
                self.on_control(ports, &c)?;
            }
            if self.hand_over_at.is_none() {
                return Ok(false);
            }
            if self.successor.is_some() {
                return Ok(true);
            }
            // Give up before the sim's own silence limit would declare this circuit lost.
            if t0.elapsed() > self.silent_after / 2 {
                return Ok(false);
            }
            ports.commands.wake_pending()?;
            // A failed wait only shortens the pause; the loop checks the time itself.
            let _ = ears.wait_once(Duration::from_millis(20));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::header::Reusable;
    use protocol::sensors_to_circuit::{Afferent, Measurement};

    #[test]
    fn commands_written_into_a_reused_slot_read_the_same_as_into_a_zeroed_one() {
        let table = toml::Table::new();
        let here = std::path::Path::new(".");
        let mut fresh = FramedCircuit::from_table(&table, here, 7, 3).unwrap();
        let mut reused = FramedCircuit::from_table(&table, here, 7, 3).unwrap();
        for k in 0..6u64 {
            let mut batch = Box::new(MeasurementBatch::empty(Header::new(7, 2, k, 0, k)));
            batch.n = 3;
            for i in 0..3 {
                let mut m = Measurement {
                    index: 3 * k + i,
                    sample_step: 10 * (3 * k + i),
                    t_s: 0.001 * (3 * k + i) as f64,
                    ..Measurement::default()
                };
                m.afferents[Afferent::Pitch.slot()] = 0.05 * (k as f64 - 2.0);
                m.afferents[Afferent::PitchRate.slot()] = 0.3 * i as f64;
                batch.items[i as usize] = m;
            }
            let mut zeroed = Box::new(CommandBatch::empty(Header::default()));
            fresh.answer(&batch, &mut zeroed).unwrap();
            let mut slot = Box::new(CommandBatch::empty(Header::default()));
            // SAFETY: integers and floats only: any bit pattern is a valid value.
            unsafe { std::ptr::write_bytes(&mut *slot as *mut CommandBatch, 0x5A, 1) };
            slot.reset();
            reused.answer(&batch, &mut slot).unwrap();
            assert_eq!(slot.header, zeroed.header);
            assert_eq!((slot.n, slot.reserved), (zeroed.n, zeroed.reserved));
            assert_eq!(slot.items(), zeroed.items());
            assert_eq!(zeroed.items().len(), 3);
        }
    }
}
