//! The external circuit peer: a program that is not a circuit process (the Python package's
//! environment, whose learning agent answers the measurements) takes the circuit process's
//! place in a multi-process run. The sim and sensors processes are started and supervised as
//! in any flight ([`crate::supervise::run_processes`]); the circuit's side of the run is
//! served on a thread of this program by the circuit's own loop
//! ([`circuit::process::serve_answering`]: the same services, statuses, framing and order),
//! with an [`Answerer`] writing the commands.
//!
//! Instance 3 (the first circuit's id), so the run's messages and files carry the ids of a
//! flight with the circuit process. An agent is no process the supervisor can restart or
//! swap: a scenario with `[[swap]]` or `processes.circuit` is refused ([`refuse_unservable`]).
//!
//! [`RecordTap`] lets the peer see the sim's interval records (the true state at a
//! measurement's sample, for a reward): an extra subscriber of the records, opened before the
//! sim starts; the sim never waits for it.

use anyhow::{anyhow, bail};
pub use circuit::process::Answerer;
use protocol::services::{Inbox, Ipc, RunNamespace, Topic};
use protocol::sim_to_sensors::IntervalRecord;
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The circuit instance an external peer serves as (the first circuit's).
pub const INSTANCE: u64 = 3;

/// Refuses what an external peer cannot be: a circuit swapped or replaced by a program.
pub fn refuse_unservable(resolved: &crate::scenario::Resolved) -> anyhow::Result<()> {
    let s = &resolved.scenario;
    if !s.swap.is_empty() {
        bail!(
            "[[swap]] at wingbeat {}: the agent is the circuit of this flight, nothing swaps it (remove the [[swap]] tables)",
            s.swap[0].at_wingbeat
        );
    }
    if let Some(c) = &s.processes.circuit {
        bail!(
            "processes.circuit = {}: the agent takes the circuit process's place (remove processes.circuit)",
            serde_json::to_string(c).unwrap_or_default()
        );
    }
    Ok(())
}

/// The circuit's side of one run, served on a thread of this program.
pub struct Peer {
    thread: Option<JoinHandle<Result<(), String>>>,
    ended: Option<Result<(), String>>,
}

impl Peer {
    /// Starts serving run `run_id` on its resolved `scenario`: `make` (called on the peer's
    /// thread, before the peer says it is ready, so what it opens is in place before the sim
    /// starts) gives the answerer.
    pub fn start(
        scenario: &Path,
        run_id: u64,
        make: Box<dyn FnOnce(RunNamespace) -> anyhow::Result<Answerer> + Send>,
    ) -> anyhow::Result<Self> {
        let scenario: PathBuf = scenario.to_path_buf();
        let thread = std::thread::Builder::new()
            .name("flyloop-circuit-peer".into())
            .spawn(move || {
                let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    let answer = make(RunNamespace::new(run_id))?;
                    circuit::process::serve_answering(&scenario, run_id, INSTANCE, answer)
                }));
                match r {
                    Ok(r) => r.map_err(|e| format!("{e:#}")),
                    Err(_) => Err("the circuit peer panicked".into()),
                }
            })
            .map_err(|e| anyhow!("cannot start the circuit peer's thread: {e}"))?;
        Ok(Self {
            thread: Some(thread),
            ended: None,
        })
    }

    /// How it ended, once it has (`Err`: why it failed).
    pub fn ended(&mut self) -> Option<&Result<(), String>> {
        if self.thread.as_ref().is_some_and(|t| t.is_finished()) {
            let t = self.thread.take().expect("checked above");
            self.ended = Some(
                t.join()
                    .unwrap_or_else(|_| Err("the circuit peer panicked".into())),
            );
        }
        self.ended.as_ref()
    }

    /// Waits at most `limit` for it to end; true when it has.
    pub fn wait(&mut self, limit: Duration) -> bool {
        let t0 = Instant::now();
        while self.ended().is_none() {
            if t0.elapsed() > limit {
                return false;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        true
    }
}

/// The sim's interval records, as an extra subscriber sees them (its own node, opened on the
/// peer's thread).
pub struct RecordTap {
    records: Inbox<IntervalRecord>,
    later: std::cell::RefCell<std::collections::VecDeque<Box<IntervalRecord>>>,
    _node: iceoryx2::node::Node<Ipc>,
}

impl RecordTap {
    /// Subscribes to the records of `ns`, then waits (at most `limit`) until the sensors
    /// subscribe too: the sim starts publishing when it sees a subscriber, which must be the
    /// sensors, not this tap.
    pub fn open(ns: &RunNamespace, limit: Duration) -> anyhow::Result<Self> {
        let node = ns.node(&format!("agent-{INSTANCE}"))?;
        let records = Inbox::<IntervalRecord>::open(&node, ns, Topic::Records)?;
        let t0 = Instant::now();
        while records.subscriber_count() < 2 {
            if t0.elapsed() > limit {
                bail!(
                    "the sensors process did not subscribe to the sim's records within {:.0} s",
                    limit.as_secs_f64()
                );
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok(Self {
            records,
            later: Default::default(),
            _node: node,
        })
    }

    /// `f` of the record of `interval` (older records are dropped, later ones kept): the sim
    /// publishes it before the sensors measure it, so it is here by the time its
    /// measurements are.
    pub fn with_record<R>(
        &self,
        interval: u64,
        f: impl FnOnce(&IntervalRecord) -> R,
    ) -> anyhow::Result<R> {
        let mut later = self.later.borrow_mut();
        later.retain(|r| r.header.interval >= interval);
        if let Some(i) = later.iter().position(|r| r.header.interval == interval) {
            let r = later.remove(i).expect("found above");
            return Ok(f(&r));
        }
        let mut f = Some(f);
        let mut out = None;
        self.records
            .receive_each(|r: &IntervalRecord| -> anyhow::Result<()> {
                if r.header.interval == interval {
                    if let Some(f) = f.take() {
                        out = Some(f(r));
                    }
                } else if r.header.interval > interval {
                    // A sim running ahead (a delay longer than an interval): kept for later.
                    let mut copy = IntervalRecord::boxed_zeroed();
                    *copy = *r;
                    later.push_back(copy);
                }
                Ok(())
            })?;
        out.ok_or_else(|| {
            anyhow!("the sim's record of interval {interval} did not reach the agent")
        })
    }
}
