//! Service names, the iceoryx2 configuration, and the channels built from them.
//!
//! Every builder setting of every flyloop service lives here, because iceoryx2 refuses to open
//! a service with settings other than the ones it was created with. The `Config` is built in
//! code, never looked up from a file, so three processes started from different working
//! directories cannot silently disagree; each run gets its own file prefix and root path, so
//! any number of runs share one machine without cross-talk.
//!
//! Each topic is a publish-subscribe service paired with an event service of the same name: a
//! publisher `send` wakes nobody, so every send is followed by a `notify`, and receivers sleep in
//! a `WaitSet` on the paired listener.

use crate::header::Reusable;
use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetAttachmentId, WaitSetRunResult};
use std::fmt::Debug;
use std::path::PathBuf;

/// The iceoryx2 service flavour flyloop uses: shared memory between processes.
pub type Ipc = ipc::Service;

/// Most samples a subscriber may hold unread. It bounds how far a pipelined sim may run ahead
/// of its consumers; [`crate::schedule::Schedule`] refuses delays that would need more.
pub const QUEUE_DEPTH: usize = 64;

/// Most publishers and most subscribers of one topic (an old and a new circuit during a swap,
/// the launcher, a `flyloop swap` from another terminal...).
pub const MAX_PORTS: usize = 8;

/// Most nodes attached to one service.
pub const MAX_NODES: usize = 16;

/// The topics of one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// sim -> sensors: [`crate::sim_to_sensors::IntervalRecord`].
    Records,
    /// sensors -> circuit (and the sim's logger): [`crate::sensors_to_circuit::MeasurementBatch`].
    Measurements,
    /// circuit -> sim: [`crate::circuit_to_sim::CommandBatch`].
    Commands,
    /// launcher -> processes: [`crate::control::Control`].
    Control,
    /// processes -> launcher and peers: [`crate::control::Status`].
    Status,
    /// circuit -> successor and launcher: [`crate::control::SnapshotMsg`].
    Snapshots,
    /// launcher -> a trio's workers: [`crate::control::BeginPoint`].
    Points,
    /// Hop `n` of the bare three-process ring used to measure iceoryx2's own round trip.
    Ring(u8),
}

impl Topic {
    pub const fn name(self) -> &'static str {
        match self {
            Topic::Records => "records",
            Topic::Measurements => "measurements",
            Topic::Commands => "commands",
            Topic::Control => "control",
            Topic::Status => "status",
            Topic::Snapshots => "snapshots",
            Topic::Points => "points",
            Topic::Ring(0) => "ring0",
            Topic::Ring(1) => "ring1",
            Topic::Ring(_) => "ring2",
        }
    }
}

/// Errors of the transport, with the iceoryx2 cause as text.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("iceoryx2: cannot {what}: {cause}")]
    Iceoryx { what: String, cause: String },
}

fn iox<E: Debug>(what: impl Into<String>) -> impl FnOnce(E) -> TransportError {
    let what = what.into();
    move |e| TransportError::Iceoryx {
        what,
        cause: format!("{e:?}"),
    }
}

/// What one wait in a `WaitSet` saw ([`wait_once`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wakeup {
    /// The wait ended before its timeout: a notification woke it, or an inbox that had given
    /// a sample was drained instead of sleeping (either way: look at the inboxes again).
    pub notified: bool,
    /// SIGTERM or SIGINT arrived: the process is asked to end.
    pub terminate: bool,
}

/// An inbox whose listener is attached to a `WaitSet` ([`wait_once`] settles it).
pub trait Ear {
    /// Drains the listener if the inbox gave a sample or was woken since the last drain; says
    /// whether it did.
    fn settle(&self) -> bool;
    /// The wait woke: the listener is to be drained before the next sleep.
    fn woke(&self);
    /// The listener, to attach to a `WaitSet`.
    fn listener(&self) -> &Listener<Ipc>;
}

/// Waits once in `waitset` for a notification, at most `timeout`. `ears` are the inboxes
/// whose listeners are attached to it, and the caller looks at every one of them between two
/// calls.
///
/// **Drain, look, then sleep** (design §3, "Waiting"). iceoryx2 0.10's listener keeps a
/// notification state beside its socket: a notify that finds it `NOTIFIED` sends no datagram,
/// and a drain (`try_wait`) sets it idle and then empties the socket. A notify that runs
/// inside a drain (after the state is set idle, its datagram read by the drain) leaves the
/// state `NOTIFIED` over an empty socket, so every later notify is skipped and a `WaitSet`,
/// which sleeps on the socket alone, is never woken again until the listener is drained
/// (`protocol/tests/lost_wakeup.rs` shows it). The sample of that notify was sent before it,
/// so a look after the drain finds it. The rule that makes a lost wake-up impossible: never
/// sleep while a listener may hold that state unseen, i.e. drain a listener after its inbox
/// gave a sample (or its wait woke), then look again, and sleep only when that look found
/// nothing. So this call first drains every ear that gave or woke since its last drain and,
/// if there was one, returns at once (`notified`) for the caller to look again; otherwise it
/// sleeps. A listener left undrained would make every wait return at once (the spin of
/// upstream issue #1680); here it is drained at the next call.
///
/// Not knowing which listener woke, it counts every ear as woken (each is drained before the
/// next sleep); with several ears, [`Attached::wait_once`] drains only those that woke.
pub fn wait_once(
    waitset: &WaitSet<Ipc>,
    timeout: std::time::Duration,
    ears: &[&dyn Ear],
) -> Result<Wakeup, TransportError> {
    wait_marking(waitset, timeout, ears, |_, _| true)
}

/// [`wait_once`]; after a wake-up, `fired(id, i)` says whether ear `i` is among those that
/// woke it (the others are not drained: a listener that did not wake the wait has its
/// datagram still in its socket, or its state is settled by the drain after its inbox gives
/// the sample of its notification).
fn wait_marking(
    waitset: &WaitSet<Ipc>,
    timeout: std::time::Duration,
    ears: &[&dyn Ear],
    fired: impl Fn(&WaitSetAttachmentId<Ipc>, usize) -> bool,
) -> Result<Wakeup, TransportError> {
    let mut settled = false;
    for e in ears {
        settled |= e.settle();
    }
    if settled {
        return Ok(Wakeup {
            notified: true,
            terminate: false,
        });
    }
    let mut notified = false;
    let r = waitset.wait_and_process_once_with_timeout(
        |id| {
            notified = true;
            for (i, e) in ears.iter().enumerate() {
                if fired(&id, i) {
                    e.woke();
                }
            }
            CallbackProgression::Continue
        },
        timeout,
    );
    if r.is_err() {
        for e in ears {
            e.woke();
        }
    }
    let r = r.map_err(iox("wait in the WaitSet"))?;
    Ok(Wakeup {
        notified,
        terminate: matches!(
            r,
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
        ),
    })
}

/// The ears of one `WaitSet`, attached to it with their guards: a wait then knows which
/// listener woke it and drains that one alone ([`Attached::wait_once`]), where [`wait_once`]
/// drains every ear after any wake-up (a process with four inboxes paid eight `recvfrom`s per
/// exchange for it).
pub struct Attached<'w, 'a> {
    waitset: &'w WaitSet<Ipc>,
    ears: Vec<&'a dyn Ear>,
    guards: Vec<iceoryx2::waitset::WaitSetGuard<'w, 'a, Ipc>>,
}

impl<'w, 'a> Attached<'w, 'a> {
    /// Attaches the listener of every ear of `ears` to `waitset`.
    pub fn new(waitset: &'w WaitSet<Ipc>, ears: &[&'a dyn Ear]) -> Result<Self, TransportError> {
        let mut guards = Vec::with_capacity(ears.len());
        for e in ears {
            guards.push(
                waitset
                    .attach_notification(e.listener())
                    .map_err(iox("attach a listener to the WaitSet"))?,
            );
        }
        Ok(Self {
            waitset,
            ears: ears.to_vec(),
            guards,
        })
    }

    /// [`wait_once`] on the attached ears, draining after a wake-up only the listeners that
    /// woke it.
    pub fn wait_once(&self, timeout: std::time::Duration) -> Result<Wakeup, TransportError> {
        wait_marking(self.waitset, timeout, &self.ears, |id, i| {
            id.has_event_from(&self.guards[i])
        })
    }
}

/// Names and files of one run's iceoryx2 namespace.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunNamespace {
    pub run_id: u64,
}

impl RunNamespace {
    pub fn new(run_id: u64) -> Self {
        Self { run_id }
    }

    /// File prefix of every shared-memory file of this run (in `/dev/shm`).
    pub fn prefix(&self) -> String {
        format!("flyloop_{}_", crate::RunId(self.run_id))
    }

    /// Root directory of this run's iceoryx2 files.
    pub fn root_path(&self) -> PathBuf {
        std::env::temp_dir()
            .join("flyloop-iox2")
            .join(crate::RunId(self.run_id).to_string())
    }

    /// The service name of `topic`: `flyloop/<run-id>/<topic>`.
    pub fn service_name(&self, topic: &str) -> String {
        format!("flyloop/{}/{topic}", crate::RunId(self.run_id))
    }

    /// The iceoryx2 configuration of this run.
    pub fn config(&self) -> Result<Config, TransportError> {
        let mut config = Config::default();
        config.global.prefix =
            FileName::new(self.prefix().as_bytes()).map_err(iox("use the run prefix"))?;
        let mut root = self.root_path().to_string_lossy().into_owned();
        if !root.ends_with('/') {
            root.push('/');
        }
        config
            .global
            .set_root_path(&Path::new(root.as_bytes()).map_err(iox("use the run root path"))?);
        Ok(config)
    }

    /// A node of this run, named after its process (`sim`, `sensors`, `circuit`, ...).
    pub fn node(&self, name: &str) -> Result<Node<Ipc>, TransportError> {
        let config = self.config()?;
        NodeBuilder::new()
            .name(&NodeName::new(name).map_err(iox("name the node"))?)
            .config(&config)
            .create::<Ipc>()
            .map_err(iox(format!("create node {name}")))
    }

    /// Removes every file this run left: its `/dev/shm` files and its root path. Call only when
    /// every process of the run has ended.
    pub fn remove_files(&self) -> usize {
        let prefix = self.prefix();
        let mut removed = 0;
        if let Ok(entries) = std::fs::read_dir("/dev/shm") {
            for e in entries.flatten() {
                if e.file_name().to_string_lossy().starts_with(&prefix)
                    && std::fs::remove_file(e.path()).is_ok()
                {
                    removed += 1;
                }
            }
        }
        if std::fs::remove_dir_all(self.root_path()).is_ok() {
            removed += 1;
        }
        removed
    }

    /// Files of this run still present (for tests and the launcher's final check).
    pub fn leftover_files(&self) -> Vec<PathBuf> {
        let prefix = self.prefix();
        let mut left = Vec::new();
        if let Ok(entries) = std::fs::read_dir("/dev/shm") {
            for e in entries.flatten() {
                if e.file_name().to_string_lossy().starts_with(&prefix) {
                    left.push(e.path());
                }
            }
        }
        if self.root_path().exists() {
            left.push(self.root_path());
        }
        left
    }
}

fn service_name(ns: &RunNamespace, topic: Topic) -> Result<ServiceName, TransportError> {
    ServiceName::new(&ns.service_name(topic.name())).map_err(iox("name the service"))
}

fn pubsub<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    ns: &RunNamespace,
    topic: Topic,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>,
    TransportError,
> {
    node.service_builder(&service_name(ns, topic)?)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(QUEUE_DEPTH)
        .history_size(0)
        .subscriber_max_borrowed_samples(2)
        .max_publishers(MAX_PORTS)
        .max_subscribers(MAX_PORTS)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(iox(format!("open the {} topic", topic.name())))
}

fn event(
    node: &Node<Ipc>,
    ns: &RunNamespace,
    topic: Topic,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>, TransportError> {
    node.service_builder(&service_name(ns, topic)?)
        .event()
        .max_notifiers(MAX_PORTS)
        .max_listeners(MAX_PORTS)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(iox(format!("open the {} event", topic.name())))
}

/// The sending end of a topic: a publisher and its paired notifier.
///
/// A send wakes the receivers at once, unless the outbox defers its wake-ups
/// ([`Outbox::defer_wakeups`], a trio's workers): then the samples are sent as they are
/// written and one notification for all of them goes out at [`Outbox::wake_pending`], which
/// the owner calls before it sleeps and when its part of a point is done (design §3, "Wake-ups
/// in a trio").
pub struct Outbox<T: Debug + ZeroCopySend + 'static> {
    publisher: Publisher<Ipc, T, ()>,
    notifier: Notifier<Ipc>,
    subscribers: iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>,
    /// Sends leave the notification to [`Outbox::wake_pending`].
    deferred: std::cell::Cell<bool>,
    /// Samples sent whose notification has not gone out yet.
    pending: std::cell::Cell<usize>,
}

/// Most samples a deferring outbox sends before it notifies anyway: a sender that never
/// sleeps (a sim flying on its fallback after its circuit was lost) must not fill a queue its
/// receiver is not woken to empty. A quarter of [`QUEUE_DEPTH`], above the longest burst a
/// pipelined point sends (its delay in exchange intervals: 8 at 4 wingbeats and 2 exchanges
/// per wingbeat).
pub const MAX_DEFERRED: usize = QUEUE_DEPTH / 4;

impl<T: Debug + ZeroCopySend + 'static> Outbox<T> {
    pub fn open(node: &Node<Ipc>, ns: &RunNamespace, topic: Topic) -> Result<Self, TransportError> {
        let factory = pubsub::<T>(node, ns, topic)?;
        let publisher = factory
            .publisher_builder()
            // Never block on a full queue: a dead subscriber's queue stays full until its node is
            // cleaned up. In a healthy run no queue fills (the schedule bounds how far the sim
            // runs ahead, well below QUEUE_DEPTH), and a lost message shows as a gap in the
            // measurement indices, which the receivers refuse loudly.
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .max_loaned_samples(2)
            .create()
            .map_err(iox(format!("create the {} publisher", topic.name())))?;
        let notifier = event(node, ns, topic)?
            .notifier_builder()
            .create()
            .map_err(iox(format!("create the {} notifier", topic.name())))?;
        Ok(Self {
            publisher,
            notifier,
            subscribers: factory,
            deferred: std::cell::Cell::new(false),
            pending: std::cell::Cell::new(0),
        })
    }

    /// Number of subscribers connected now.
    pub fn subscriber_count(&self) -> usize {
        self.subscribers.dynamic_config().number_of_subscribers()
    }

    /// From now on a send does not notify: the samples wait in the receivers' queues, unseen
    /// by a sleeping receiver, until [`Outbox::wake_pending`] sends one notification for all of
    /// them (or [`MAX_DEFERRED`] of them are waiting). The owner must call that before every
    /// sleep and when it stops sending, or the receivers sleep on (their silence limit would
    /// end it).
    pub fn defer_wakeups(&self) {
        self.deferred.set(true);
    }

    /// Sends the notification of the samples sent since the last one, if any (nothing when
    /// wake-ups are not deferred: every send has notified).
    pub fn wake_pending(&self) -> Result<(), TransportError> {
        if self.pending.replace(0) > 0 {
            self.notifier.notify().map_err(iox("notify"))?;
        }
        Ok(())
    }

    /// After a sample was sent: notify now, or leave it to [`Outbox::wake_pending`] (unless
    /// [`MAX_DEFERRED`] samples are waiting).
    fn wake(&self) -> Result<(), TransportError> {
        if self.deferred.get() {
            self.pending.set(self.pending.get() + 1);
            if self.pending.get() < MAX_DEFERRED {
                return Ok(());
            }
            self.pending.set(0);
        }
        self.notifier.notify().map_err(iox("notify"))?;
        Ok(())
    }

    /// Writes a message in place in shared memory (zeroed first), sends it and wakes the
    /// receivers.
    pub fn send_with(&self, fill: impl FnOnce(&mut T)) -> Result<(), TransportError> {
        let mut sample = self.publisher.loan_uninit().map_err(iox("loan a sample"))?;
        let slot = sample.payload_mut();
        // SAFETY: flyloop messages are plain `repr(C)` structs of integers and floats, for
        // which all-zero bits are a valid value; the zeroed value is then a valid `T`.
        let sample = unsafe {
            std::ptr::write_bytes(slot.as_mut_ptr(), 0, 1);
            fill(&mut *slot.as_mut_ptr());
            sample.assume_init()
        };
        sample.send().map_err(iox("send a sample"))?;
        self.wake()?;
        Ok(())
    }

    /// [`Outbox::send_with`] for a large message: the slot is not zeroed whole (for an
    /// interval record that is about 117 KiB per interval), only [`Reusable::reset`], so
    /// `fill` must write whole elements of every array up to the counts it sets.
    pub fn send_reused(&self, fill: impl FnOnce(&mut T)) -> Result<(), TransportError>
    where
        T: Reusable,
    {
        self.try_send_reused(|msg| {
            fill(msg);
            Ok::<(), std::convert::Infallible>(())
        })
        .map(|_| ())
    }

    /// [`Outbox::send_reused`] with a `fill` that may fail: then nothing is sent (the loaned
    /// slot goes back unsent, so no reader ever sees a half-written message) and its error is
    /// returned inside the `Ok`; the outer error is the transport's.
    pub fn try_send_reused<E>(
        &self,
        fill: impl FnOnce(&mut T) -> Result<(), E>,
    ) -> Result<Result<(), E>, TransportError>
    where
        T: Reusable,
    {
        let mut sample = self.publisher.loan_uninit().map_err(iox("loan a sample"))?;
        let slot = sample.payload_mut();
        // SAFETY: the slot's bytes are initialised: iceoryx2's data segment is a shared-memory
        // file, zero when created, and each slot then holds zeros or an earlier message of
        // this type. flyloop messages are plain `repr(C)` structs of integers and floats, for
        // which every bit pattern is a valid value, so the slot is a valid `T`.
        let (sample, filled) = unsafe {
            let msg = &mut *slot.as_mut_ptr();
            msg.reset();
            let filled = fill(msg);
            (sample.assume_init(), filled)
        };
        if filled.is_err() {
            return Ok(filled);
        }
        sample.send().map_err(iox("send a sample"))?;
        self.wake()?;
        Ok(filled)
    }
}

/// The receiving end of a topic: a subscriber and its paired listener.
pub struct Inbox<T: Debug + ZeroCopySend + 'static> {
    subscriber: Subscriber<Ipc, T, ()>,
    listener: Listener<Ipc>,
    publishers: iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>,
    /// A sample was taken (or a wait woke) since the listener was last drained: drain it and
    /// look again before sleeping ([`wait_once`]).
    unsettled: std::cell::Cell<bool>,
}

impl<T: Debug + ZeroCopySend + 'static> Inbox<T> {
    pub fn open(node: &Node<Ipc>, ns: &RunNamespace, topic: Topic) -> Result<Self, TransportError> {
        let factory = pubsub::<T>(node, ns, topic)?;
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(QUEUE_DEPTH)
            .create()
            .map_err(iox(format!("create the {} subscriber", topic.name())))?;
        let listener = event(node, ns, topic)?
            .listener_builder()
            .create()
            .map_err(iox(format!("create the {} listener", topic.name())))?;
        Ok(Self {
            subscriber,
            listener,
            publishers: factory,
            unsettled: std::cell::Cell::new(true),
        })
    }

    /// Number of publishers connected now.
    pub fn publisher_count(&self) -> usize {
        self.publishers.dynamic_config().number_of_publishers()
    }

    /// Number of subscribers connected now, this one included.
    pub fn subscriber_count(&self) -> usize {
        self.publishers.dynamic_config().number_of_subscribers()
    }

    /// The listener, to attach to a `WaitSet`.
    pub fn listener(&self) -> &Listener<Ipc> {
        &self.listener
    }

    /// Consumes pending wake-ups now. [`wait_once`] does it when it is needed; a loop that
    /// waits through it never calls this.
    pub fn drain_wakeups(&self) {
        self.unsettled.set(false);
        // A failed drain only means the next wait wakes at once and we come back here.
        let _ = self.listener.try_wait(|_| {});
    }

    /// Every message received so far, copied out (for small control messages).
    pub fn take_all(&self) -> Result<Vec<T>, TransportError>
    where
        T: Copy,
    {
        let mut v = Vec::new();
        self.receive_each(|m: &T| -> Result<(), TransportError> {
            v.push(*m);
            Ok(())
        })?;
        Ok(v)
    }

    /// Takes the next received message, if any, handing it to `f`.
    pub fn receive_one<R>(&self, f: impl FnOnce(&T) -> R) -> Result<Option<R>, TransportError> {
        match self.subscriber.receive().map_err(iox("receive a sample"))? {
            Some(sample) => {
                self.unsettled.set(true);
                Ok(Some(f(&sample)))
            }
            None => Ok(None),
        }
    }

    /// Hands every received message to `f`, in order, stopping at the first error; returns how
    /// many there were.
    pub fn receive_each<E: From<TransportError>>(
        &self,
        f: impl FnMut(&T) -> Result<(), E>,
    ) -> Result<usize, E> {
        receive_each(&self.subscriber, Some(&self.unsettled), f)
    }
}

/// Hands every message `subscriber` holds to `f`, in order, stopping at the first error, and
/// returns how many there were; `unsettled` (an [`Inbox`]'s) is set by every sample taken.
fn receive_each<T: Debug + ZeroCopySend + 'static, E: From<TransportError>>(
    subscriber: &Subscriber<Ipc, T, ()>,
    unsettled: Option<&std::cell::Cell<bool>>,
    mut f: impl FnMut(&T) -> Result<(), E>,
) -> Result<usize, E> {
    let mut n = 0;
    while let Some(sample) = subscriber.receive().map_err(iox("receive a sample"))? {
        if let Some(u) = unsettled {
            u.set(true);
        }
        f(&sample)?;
        n += 1;
    }
    Ok(n)
}

impl<T: Debug + ZeroCopySend + 'static> Ear for Inbox<T> {
    fn settle(&self) -> bool {
        if !self.unsettled.get() {
            return false;
        }
        self.drain_wakeups();
        true
    }

    fn woke(&self) {
        self.unsettled.set(true);
    }

    fn listener(&self) -> &Listener<Ipc> {
        &self.listener
    }
}

/// The receiving end of a topic that wakes nobody: a subscriber without a listener, so the
/// sender's notify sends it no datagram. Its owner reads it when something else woke it: the
/// sim reads the measurements (for its exchange log) when it takes the commands that answer
/// them, which the circuit sends only after the sensors sent the measurements.
pub struct Mailbox<T: Debug + ZeroCopySend + 'static> {
    subscriber: Subscriber<Ipc, T, ()>,
}

impl<T: Debug + ZeroCopySend + 'static> Mailbox<T> {
    pub fn open(node: &Node<Ipc>, ns: &RunNamespace, topic: Topic) -> Result<Self, TransportError> {
        let subscriber = pubsub::<T>(node, ns, topic)?
            .subscriber_builder()
            .buffer_size(QUEUE_DEPTH)
            .create()
            .map_err(iox(format!("create the {} subscriber", topic.name())))?;
        Ok(Self { subscriber })
    }

    /// Hands every received message to `f`, in order, stopping at the first error; returns how
    /// many there were.
    pub fn receive_each<E: From<TransportError>>(
        &self,
        f: impl FnMut(&T) -> Result<(), E>,
    ) -> Result<usize, E> {
        receive_each(&self.subscriber, None, f)
    }
}

/// Why a relay loop ended early.
#[derive(Debug, thiserror::Error)]
pub enum RelayError<E: std::error::Error + 'static> {
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error("{0}")]
    Stage(#[source] E),
    #[error("terminated by a signal after {done} of {total} intervals")]
    Terminated { done: u64, total: u64 },
    #[error("no {topic} for {silent_s:.1} s wall time after {done} of {total} intervals: the upstream process is silent or dead")]
    Silent {
        topic: &'static str,
        silent_s: f64,
        done: u64,
        total: u64,
    },
    #[error("waiting for {0}")]
    Startup(String),
}

/// The settings of a relay process (the sensor and circuit processes).
pub struct RelaySettings {
    pub node_name: &'static str,
    pub input: Topic,
    pub output: Topic,
    /// Subscribers that must be connected to the output before the first send.
    pub output_subscribers: usize,
    /// Intervals in the run: the process ends after answering the message of the last one
    /// (interval `intervals - 1`), however many it answered (a restarted process joins late).
    pub intervals: u64,
    /// Wall-clock silence after which the upstream process counts as lost.
    pub silent_after: std::time::Duration,
}

/// The loop of a process that answers every input message with one output message: it sleeps
/// in a `WaitSet` on the input's listener, answers in place in shared memory, and ends after
/// `intervals` messages, on SIGTERM/SIGINT, or when the input falls silent.
pub fn run_relay<In, Out, E>(
    ns: &RunNamespace,
    s: &RelaySettings,
    answer: impl FnMut(&In, &mut Out) -> Result<(), E>,
) -> Result<(), RelayError<E>>
where
    In: Debug + ZeroCopySend + crate::header::Framed + 'static,
    Out: Debug + ZeroCopySend + Reusable + 'static,
    E: std::error::Error + 'static,
{
    let node = ns.node(s.node_name)?;
    let inbox = Inbox::<In>::open(&node, ns, s.input)?;
    let outbox = Outbox::<Out>::open(&node, ns, s.output)?;
    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(iox("create a WaitSet"))?;
    let _guard = waitset
        .attach_notification(inbox.listener())
        .map_err(iox("attach to the WaitSet"))?;
    wait_for_subscribers(&outbox, s)?;
    relay_run(&inbox, &outbox, &waitset, s, None, answer)
}

/// Waits (at most `max(silent_after, 30 s)`) until `s.output_subscribers` subscribers are
/// connected to `outbox`.
pub fn wait_for_subscribers<Out, E>(
    outbox: &Outbox<Out>,
    s: &RelaySettings,
) -> Result<(), RelayError<E>>
where
    Out: Debug + ZeroCopySend + 'static,
    E: std::error::Error + 'static,
{
    let start = std::time::Instant::now();
    let startup = s.silent_after.max(std::time::Duration::from_secs(30));
    while outbox.subscriber_count() < s.output_subscribers {
        if start.elapsed() > startup {
            return Err(RelayError::Startup(format!(
                "{} subscribers of the {} topic for {:.0} s",
                s.output_subscribers,
                s.output.name(),
                startup.as_secs_f64()
            )));
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    Ok(())
}

/// The relay loop of one run on ports already open (`waitset` must have `inbox`'s listener
/// attached, and nothing else). With `only_run`, messages whose header names another run are
/// dropped unanswered (a trio worker: what is left of an earlier point).
pub fn relay_run<In, Out, E>(
    inbox: &Inbox<In>,
    outbox: &Outbox<Out>,
    waitset: &WaitSet<Ipc>,
    s: &RelaySettings,
    only_run: Option<u64>,
    mut answer: impl FnMut(&In, &mut Out) -> Result<(), E>,
) -> Result<(), RelayError<E>>
where
    In: Debug + ZeroCopySend + crate::header::Framed + 'static,
    Out: Debug + ZeroCopySend + Reusable + 'static,
    E: std::error::Error + 'static,
{
    let mut done = 0u64;
    let mut finished = false;
    let mut last_heard = std::time::Instant::now();
    // Inputs found after a wait that slept to its timeout: wake-ups that never came (none
    // since the waits drain, look, then sleep; said on stderr if one ever is).
    let (mut timed_out, mut missed) = (false, 0u64);
    while !finished {
        let mut failure = None;
        let got = inbox.receive_each(|msg: &In| -> Result<(), TransportError> {
            if only_run.is_some_and(|r| msg.header().run_id != r) {
                return Ok(());
            }
            if failure.is_none() && !finished {
                if let Err(e) = outbox.try_send_reused(|out| answer(msg, out))? {
                    failure = Some(e);
                }
                done += 1;
                finished = msg.header().interval + 1 >= s.intervals;
            }
            Ok(())
        })?;
        if let Some(e) = failure {
            return Err(RelayError::Stage(e));
        }
        if got > 0 {
            if timed_out {
                missed += 1;
            }
            timed_out = false;
            last_heard = std::time::Instant::now();
            continue;
        }
        // Everything that has come is answered: wake the receivers before sleeping.
        outbox.wake_pending()?;
        let w = wait_once(waitset, s.silent_after, &[inbox])?;
        let woke = w.notified;
        timed_out = !woke;
        if w.terminate {
            return Err(RelayError::Terminated {
                done,
                total: s.intervals,
            });
        }
        // Upstream silence alone is no reason to end: the sim may be waiting for a lost circuit
        // (its fallback decides). Only a silence far beyond any wait ends an orphaned relay.
        let orphaned = s.silent_after.max(std::time::Duration::from_secs(2)) * 30;
        if !woke && last_heard.elapsed() >= orphaned {
            return Err(RelayError::Silent {
                topic: s.input.name(),
                silent_s: last_heard.elapsed().as_secs_f64(),
                done,
                total: s.intervals,
            });
        }
    }
    // The last answers' notification, if deferred.
    outbox.wake_pending()?;
    if missed > 0 {
        eprintln!(
            "{}: {missed} input(s) of the {} topic found only after a wait slept to its timeout (a wake-up that never came)",
            s.node_name,
            s.input.name(),
        );
    }
    Ok(())
}
