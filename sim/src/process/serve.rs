//! `flyloop-sim serve`: the sim process of a multi-process run.

use super::{SimSettings, SimStage};
use anyhow::{bail, Context};
use iceoryx2::prelude::*;
use protocol::circuit_to_sim::CommandBatch;
use protocol::control::{Control, ControlKind, Status, StatusKind};
use protocol::scenario::{section, FallbackConfig, FallbackPolicy};
use protocol::sensors_to_circuit::MeasurementBatch;
use protocol::services::{Attached, Ear, Inbox, Ipc, Mailbox, Outbox, RunNamespace, Topic};
use protocol::sim_to_sensors::IntervalRecord;
use protocol::stage::Take;
use protocol::worker::{report, Next, PointInbox};
use protocol::Header;
use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Options of `flyloop-sim serve` (the launcher passes them; its `main` parses them).
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// The resolved scenario (the run directory's `scenario.toml`).
    pub scenario: PathBuf,
    /// The run directory to write into.
    pub run_dir: PathBuf,
    /// The run id, hexadecimal.
    pub run_id: String,
    /// This process instance's id.
    pub instance: u64,
}

/// Parses a hexadecimal run id.
pub fn parse_run_id(s: &str) -> anyhow::Result<u64> {
    protocol::RunId::parse(s).with_context(|| format!("--run-id {s:?}"))
}

/// Waits, polling, until `ok()` holds (used only at start-up, before the first message).
pub fn wait_until(
    what: &str,
    timeout: Duration,
    mut ok: impl FnMut() -> bool,
) -> anyhow::Result<()> {
    let start = Instant::now();
    while !ok() {
        if start.elapsed() > timeout {
            bail!(
                "gave up after {:.0} s waiting for {what}",
                timeout.as_secs_f64()
            );
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(())
}

/// Why `fallback.policy = "wait"` and `clock.mode = "wall"` do not go together.
pub const WAIT_IN_WALL_MODE: &str =
    "fallback.policy = \"wait\" cannot be used with clock.mode = \"wall\": \
`wait` stops the flight until a replacement circuit answers, and a wall-clock run's clock is the \
wall clock, which does not stop; use `hold` or `open-loop` in wall mode, or `wait` in lockstep";

/// Runs the sim process to the end of the run.
pub fn serve(args: &ServeOptions) -> anyhow::Result<()> {
    let (settings, fallback) = read_settings(&args.scenario)?;
    let run_id = parse_run_id(&args.run_id)?;
    let fault = protocol::fault::from_env("sim", args.instance)
        .map_err(|e| anyhow::anyhow!("FLYLOOP_FAULT: {e}"))?;
    let ns = RunNamespace::new(run_id);
    let node = ns.node("sim")?;
    let ports = Ports::open(&node, &ns)?;
    let stage = SimStage::new(settings, &args.run_dir, run_id, args.instance)?;
    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(|e| anyhow::anyhow!("cannot create a WaitSet: {e:?}"))?;
    let ears = Attached::new(&waitset, &ports.ears())?;
    let startup = Duration::from_secs_f64(fallback.silent_after_s.max(30.0));
    wait_until(
        "the sensor process to subscribe to the records",
        startup,
        || ports.records.subscriber_count() >= 1,
    )?;
    let point = Point {
        run_id,
        instance: args.instance,
        fallback,
        fault,
        known_circuits: Vec::new(),
    };
    fly(&node, &ports, &ears, stage, point)
}

/// Options of `flyloop-sim worker` (a trio's launcher passes them; its `main` parses them).
#[derive(Debug, Clone)]
pub struct WorkerOptions {
    /// The trio's id, hexadecimal (the namespace of its iceoryx2 services).
    pub trio: String,
    /// This process instance's id.
    pub instance: u64,
}

/// The instance ids of the sensors and the circuit of a trio (as in a run of its own).
const TRIO_PEERS: [u64; 2] = [2, 3];

/// Runs the sim worker of a trio: opens the trio's services once, then flies point after point
/// (each with a stage built afresh from the point's scenario, writing into the point's run
/// directory what `serve` writes), until told to stop.
pub fn worker(args: &WorkerOptions) -> anyhow::Result<()> {
    let trio = parse_run_id(&args.trio)?;
    let ns = RunNamespace::new(trio);
    let node = ns.node("sim")?;
    let ports = Ports::open(&node, &ns)?;
    // One wake-up of the sensors for all the records integrated before a sleep (design §3,
    // "Wake-ups in a trio"); `fly` sends it before every wait and at the point's end.
    ports.records.defer_wakeups();
    let status = Outbox::<Status>::open(&node, &ns, Topic::Status)?;
    let points = PointInbox::open(&node, &ns, args.instance)?;
    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(|e| anyhow::anyhow!("cannot create a WaitSet: {e:?}"))?;
    let ears = Attached::new(&waitset, &ports.ears())?;
    let startup = Duration::from_secs(30);
    wait_until(
        "the sensor worker to subscribe to the records",
        startup,
        || ports.records.subscriber_count() >= 1,
    )?;
    report(&status, trio, args.instance, StatusKind::Ready, 0)?;
    loop {
        let order = match points.next()? {
            Next::Stop => return Ok(()),
            Next::Point(o) => o,
        };
        let label = order.label();
        let in_point = |e: anyhow::Error| anyhow::anyhow!("point {label}: {e:#}");
        ports.only_run.set(Some(order.run_id));
        let (settings, fallback) = read_settings(&order.scenario).map_err(in_point)?;
        let fault = protocol::fault::for_point("sim", args.instance, &label)
            .map_err(|e| anyhow::anyhow!("FLYLOOP_TRIO_FAULT: {e}"))?;
        let stage = SimStage::new(settings, &order.run_dir, order.run_id, args.instance)
            .map_err(in_point)?;
        let intervals = stage.intervals();
        let startup = Duration::from_secs_f64(fallback.silent_after_s.max(30.0));
        let known_circuits =
            wait_for_peers(&ports, &ears, order.run_id, startup).map_err(in_point)?;
        let point = Point {
            run_id: order.run_id,
            instance: args.instance,
            fallback,
            fault,
            known_circuits,
        };
        fly(&node, &ports, &ears, stage, point).map_err(in_point)?;
        report(
            &status,
            order.run_id,
            args.instance,
            StatusKind::PointDone,
            intervals,
        )?;
    }
}

/// Waits until the trio's sensors and circuit report ready for run `run_id` (their stages are
/// built: the first record will be answered); returns the circuits among them.
fn wait_for_peers(
    ports: &Ports,
    ears: &Attached,
    run_id: u64,
    timeout: Duration,
) -> anyhow::Result<Vec<u64>> {
    let t0 = Instant::now();
    let mut ready = Vec::new();
    loop {
        for s in ports.status.take_all()? {
            if s.header.run_id == run_id
                && StatusKind::from_u32(s.kind) == Some(StatusKind::Ready)
                && !ready.contains(&s.instance)
            {
                ready.push(s.instance);
            }
        }
        if TRIO_PEERS.iter().all(|i| ready.contains(i)) {
            return Ok(ready.into_iter().filter(|i| *i >= 3).collect());
        }
        if t0.elapsed() > timeout {
            bail!(
                "gave up after {:.0} s waiting for the sensors and the circuit to be ready (ready: {ready:?})",
                timeout.as_secs_f64()
            );
        }
        let w = ears.wait_once(Duration::from_millis(100))?;
        if w.terminate {
            bail!("terminated by a signal before the first interval");
        }
    }
}

/// What a flight needs besides its stage and ports.
struct Point {
    run_id: u64,
    instance: u64,
    fallback: FallbackConfig,
    fault: protocol::fault::Fault,
    /// Circuits already known to be ready.
    known_circuits: Vec<u64>,
}

/// Flies the stage to the end of its run on open ports, and finishes its files.
fn fly(
    node: &Node<Ipc>,
    ports: &Ports,
    ears: &Attached,
    mut stage: SimStage,
    point: Point,
) -> anyhow::Result<()> {
    let fault = point.fault;
    let mut watch = Watch {
        run_id: point.run_id,
        instance: point.instance,
        policy: point.fallback.policy,
        silent_after: Duration::from_secs_f64(point.fallback.silent_after_s),
        lost: None,
        known_circuits: point.known_circuits,
    };
    let result = (|| -> anyhow::Result<()> {
        while !stage.finished() {
            watch.await_interval(ports, &mut stage, ears)?;
            protocol::fault::act(fault, stage.next_interval());
            // A pipelined sim may never sleep: look for SIGTERM/SIGINT once per interval.
            if node.wait(Duration::ZERO).is_err() {
                bail!(
                    "terminated by a signal at interval {}",
                    stage.next_interval()
                );
            }
            let fallback = (watch.lost.is_some() && watch.policy != FallbackPolicy::Wait)
                .then_some(watch.policy);
            run_interval(ports, &mut stage, fallback)?;
        }
        // The last records' wake-up, if deferred.
        ports.records.wake_pending()?;
        // Log the last interval's exchanges that arrive in time; nothing waits on them.
        ports.take_measurements(&mut stage)?;
        Ok(())
    })();
    match result {
        Ok(()) => {
            stage.finish()?;
            Ok(())
        }
        Err(e) => {
            // Keep everything written so far.
            let _ = stage.flush();
            Err(e)
        }
    }
}

/// Reads the resolved scenario's sim settings and fallback, refusing `wait` in wall mode.
fn read_settings(scenario: &Path) -> anyhow::Result<(SimSettings, FallbackConfig)> {
    let (table, base) = protocol::scenario::read_scenario_file(scenario)?;
    let settings = SimSettings::from_table(&table, &base)
        .with_context(|| format!("{}", scenario.display()))?;
    let fallback: FallbackConfig = section(&table, "fallback")?;
    if settings.clock.mode == protocol::scenario::ClockMode::Wall
        && fallback.policy == FallbackPolicy::Wait
    {
        bail!("{}: {WAIT_IN_WALL_MODE}", scenario.display());
    }
    Ok((settings, fallback))
}

/// The sim's publishers and subscribers.
struct Ports {
    records: Outbox<IntervalRecord>,
    /// Read for the exchange log, never waited on: every measurement is in before the
    /// command that answers it, which wakes the sim (the circuit answers a batch only after
    /// the sensors sent it, and the sim's subscriber holds it from that send on).
    measurements: Mailbox<MeasurementBatch>,
    commands: Inbox<CommandBatch>,
    control: Inbox<Control>,
    status: Inbox<Status>,
    /// For `wait`: a replacement circuit is handed the measurements it missed.
    replay: Outbox<MeasurementBatch>,
    /// A trio worker: the point's run id; exchanges of another run (an earlier point) are
    /// dropped. `None` in a run of its own, where another run's message is an error.
    only_run: Cell<Option<u64>>,
}

impl Ports {
    fn open(node: &Node<Ipc>, ns: &RunNamespace) -> anyhow::Result<Ports> {
        Ok(Ports {
            records: Outbox::open(node, ns, Topic::Records)?,
            measurements: Mailbox::open(node, ns, Topic::Measurements)?,
            commands: Inbox::open(node, ns, Topic::Commands)?,
            control: Inbox::open(node, ns, Topic::Control)?,
            status: Inbox::open(node, ns, Topic::Status)?,
            replay: Outbox::open(node, ns, Topic::Measurements)?,
            only_run: Cell::new(None),
        })
    }

    fn mine(&self, run_id: u64) -> bool {
        self.only_run.get().is_none_or(|r| r == run_id)
    }

    /// Hands the measurements received to the stage; returns how many were its run's.
    fn take_measurements(&self, stage: &mut SimStage) -> anyhow::Result<usize> {
        let mut n = 0;
        self.measurements.receive_each(|b| {
            if !self.mine(b.header.run_id) {
                return Ok(());
            }
            n += 1;
            stage.take(b)
        })?;
        Ok(n)
    }

    /// Hands the commands received to the stage; returns how many were its run's.
    fn take_commands(&self, stage: &mut SimStage) -> anyhow::Result<usize> {
        let mut n = 0;
        self.commands.receive_each(|b| {
            if !self.mine(b.header.run_id) {
                return Ok(());
            }
            n += 1;
            stage.take(b)
        })?;
        Ok(n)
    }

    /// The inboxes whose listeners are attached to the sim's `WaitSet`: the commands, the
    /// launcher's word and the peers' reports (the measurements wake nobody).
    fn ears(&self) -> [&dyn Ear; 3] {
        [&self.commands, &self.control, &self.status]
    }
}

/// Runs the next interval, taking the exchanges that arrive meanwhile, and publishes its record.
/// `fallback`: the circuit is lost (wall clock): its commands come from this policy as their
/// steps come.
fn run_interval(
    ports: &Ports,
    stage: &mut SimStage,
    fallback: Option<FallbackPolicy>,
) -> anyhow::Result<()> {
    let mut err = None;
    ports.records.send_reused(|rec| {
        let mut take = |st: &mut SimStage| -> anyhow::Result<()> {
            ports.take_measurements(st)?;
            ports.take_commands(st)?;
            if let Some(policy) = fallback {
                st.fill_from_fallback_by_now(policy)?;
            }
            Ok(())
        };
        if let Err(e) = stage.run_interval_with(rec, &mut take) {
            err = Some(e);
        }
    })?;
    match err {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// What the sim knows of its circuit: whether it is lost, and which circuits said they are ready.
struct Watch {
    run_id: u64,
    instance: u64,
    policy: FallbackPolicy,
    silent_after: Duration,
    /// Why the loop is without its circuit, if it is.
    lost: Option<String>,
    known_circuits: Vec<u64>,
}

impl Watch {
    /// Takes exchanges until the stage can run its next interval (or a lost circuit's commands
    /// come from the fallback).
    fn await_interval(
        &mut self,
        ports: &Ports,
        stage: &mut SimStage,
        ears: &Attached,
    ) -> anyhow::Result<()> {
        let mut last_heard = Instant::now();
        loop {
            ports.take_measurements(stage)?;
            let got_c = ports.take_commands(stage)?;
            // The silence limit runs from the last command: the measurements wake nobody, so
            // one that came while the sim slept is only seen when it wakes.
            if got_c > 0 {
                last_heard = Instant::now();
            }
            self.heed_control(ports, stage)?;
            self.heed_status(ports, stage)?;
            if self.lost.is_some()
                && matches!(stage.current_source(), Some(super::Source::Circuit(_)))
                && got_c > 0
            {
                stage.event(
                    "circuit_recovered",
                    serde_json::json!({"source": stage.current_source().map(|s| format!("{s:?}"))}),
                );
                eprintln!("flyloop-sim: a circuit answers again");
                self.lost = None;
            }
            if stage.ready() {
                // Paced by the wall clock the sim never waits: a lost circuit's commands
                // come from the fallback, one per measurement, as in lockstep.
                if self.lost.is_some()
                    && stage.is_wall_clock()
                    && self.policy != FallbackPolicy::Wait
                {
                    stage.fill_from_fallback(self.policy)?;
                }
                return Ok(());
            }
            if self.lost.is_some() && self.policy != FallbackPolicy::Wait {
                stage.fill_from_fallback(self.policy)?;
                return Ok(());
            }
            // The records integrated since the last sleep go out with one wake-up (deferred
            // in a trio; nothing is pending otherwise).
            ports.records.wake_pending()?;
            let w = ears.wait_once(self.silent_after).with_context(|| {
                format!(
                    "waiting for the commands of interval {}",
                    stage.next_interval()
                )
            })?;
            let woke = w.notified;
            if w.terminate {
                bail!(
                    "terminated by a signal at interval {}",
                    stage.next_interval()
                );
            }
            if !woke && last_heard.elapsed() >= self.silent_after && self.lost.is_none() {
                self.note_silence(stage, last_heard);
            }
        }
    }

    /// The launcher's word that a peer is gone.
    fn heed_control(&mut self, ports: &Ports, stage: &mut SimStage) -> anyhow::Result<()> {
        for c in ports.control.take_all()? {
            if c.header.check(self.run_id).is_ok()
                && ControlKind::from_u32(c.kind) == Some(ControlKind::PeerLost)
                && self.lost.is_none()
            {
                let why = format!(
                    "process instance {} is gone (seen by the launcher)",
                    c.target_instance
                );
                stage.event("peer_lost", serde_json::json!({"instance": c.target_instance, "policy": format!("{:?}", self.policy), "detected_by": "launcher"}));
                eprintln!("flyloop-sim: {why}; fallback {:?}", self.policy);
                self.lost = Some(why);
            }
        }
        Ok(())
    }

    /// Circuits that say they are ready; a replacement is handed what the old circuit left
    /// unanswered.
    fn heed_status(&mut self, ports: &Ports, stage: &mut SimStage) -> anyhow::Result<()> {
        for s in ports.status.take_all()? {
            if s.header.check(self.run_id).is_ok()
                && StatusKind::from_u32(s.kind) == Some(StatusKind::Ready)
                && !self.known_circuits.contains(&s.instance)
            {
                self.known_circuits.push(s.instance);
                if self.lost.is_some() {
                    let pending = stage.unanswered_measurements();
                    for (k, ms) in &pending {
                        ports.replay.send_with(|b| {
                            b.header = Header::new(self.run_id, self.instance, *k, 0, 0);
                            b.n = ms.len() as u32;
                            b.items[..ms.len()].copy_from_slice(ms);
                        })?;
                    }
                    stage.event("replacement_ready", serde_json::json!({"instance": s.instance, "replayed_intervals": pending.len()}));
                }
            }
        }
        Ok(())
    }

    /// No command for `silent_after`: the circuit (or the sensors) count as lost.
    fn note_silence(&mut self, stage: &mut SimStage, last_heard: Instant) {
        let why = format!(
            "no command for {:.1} s wall time at interval {} (holding {} of {} commands due): the circuit (or the sensors) are silent or dead",
            last_heard.elapsed().as_secs_f64(),
            stage.next_interval(),
            stage.commands_received(),
            stage.commands_needed()
        );
        stage.event("peer_silent", serde_json::json!({"silent_s": last_heard.elapsed().as_secs_f64(), "policy": format!("{:?}", self.policy), "detected_by": "sim deadline"}));
        eprintln!("flyloop-sim: {why}; fallback {:?}", self.policy);
        self.lost = Some(why);
    }
}
