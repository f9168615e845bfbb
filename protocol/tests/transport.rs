//! The channels really move messages through iceoryx2 shared memory, runs stay apart, and a
//! run's files can be removed afterwards.

use protocol::services::{Inbox, Outbox, RunNamespace, Topic};
use protocol::sim_to_sensors::IntervalRecord;
use protocol::Header;

fn ns(tag: u64) -> RunNamespace {
    RunNamespace::new((std::process::id() as u64) << 16 | tag)
}

/// A receiver's callback that appends each record's interval to `seen`.
fn intervals_into(
    seen: &mut Vec<u64>,
) -> impl FnMut(&IntervalRecord) -> Result<(), protocol::services::TransportError> + '_ {
    move |r| {
        seen.push(r.header.interval);
        Ok(())
    }
}

/// One sim-to-sensors pair of run `tag` (an outbox, an inbox and a WaitSet attached to the
/// inbox's listener) handed to `body`; the run's files are removed afterwards and must all go.
fn with_pair(
    tag: u64,
    body: impl FnOnce(
        &RunNamespace,
        &Outbox<IntervalRecord>,
        &Inbox<IntervalRecord>,
        &iceoryx2::waitset::WaitSet<protocol::services::Ipc>,
    ),
) {
    use iceoryx2::prelude::*;
    let a = ns(tag);
    {
        let node = a.node("sim").unwrap();
        let node2 = a.node("sensors").unwrap();
        let out = Outbox::<IntervalRecord>::open(&node, &a, Topic::Records).unwrap();
        let inbox = Inbox::<IntervalRecord>::open(&node2, &a, Topic::Records).unwrap();
        let ws = WaitSetBuilder::new()
            .create::<protocol::services::Ipc>()
            .unwrap();
        let _guard = ws.attach_notification(inbox.listener()).unwrap();
        body(&a, &out, &inbox, &ws);
    }
    a.remove_files();
    assert!(a.leftover_files().is_empty(), "{:?}", a.leftover_files());
}

#[test]
fn a_record_crosses_and_runs_do_not_cross_talk() {
    let a = ns(1);
    let b = ns(2);
    {
        let node_a = a.node("sim").unwrap();
        let node_a2 = a.node("sensors").unwrap();
        let node_b = b.node("sensors").unwrap();
        let out = Outbox::<IntervalRecord>::open(&node_a, &a, Topic::Records).unwrap();
        let inbox = Inbox::<IntervalRecord>::open(&node_a2, &a, Topic::Records).unwrap();
        let other = Inbox::<IntervalRecord>::open(&node_b, &b, Topic::Records).unwrap();
        assert_eq!(
            out.subscriber_count(),
            1,
            "only this run's subscriber is connected"
        );
        out.send_with(|r| {
            r.header = Header::new(a.run_id, 1, 7, 0, 0);
            r.n_samples = 3;
            r.samples[2].t_s = 0.125;
        })
        .unwrap();
        let mut seen = Vec::new();
        let n = inbox
            .receive_each(
                |r: &IntervalRecord| -> Result<(), protocol::services::TransportError> {
                    seen.push((
                        r.header.interval,
                        r.samples()[2].t_s,
                        r.header.check(a.run_id).is_ok(),
                    ));
                    Ok(())
                },
            )
            .unwrap();
        assert_eq!(n, 1);
        assert_eq!(seen, vec![(7, 0.125, true)]);
        let n_other = other
            .receive_each(|_| -> Result<(), protocol::services::TransportError> { Ok(()) })
            .unwrap();
        assert_eq!(n_other, 0, "another run's subscriber must see nothing");
    }
    a.remove_files();
    b.remove_files();
    assert!(a.leftover_files().is_empty(), "{:?}", a.leftover_files());
    assert!(b.leftover_files().is_empty());
}

/// `wait_once`: a notification wakes it; a listener that woke, or whose inbox gave a sample,
/// is drained at the next call, which then returns at once (look again) instead of sleeping;
/// the call after that sleeps to its timeout when nothing was sent.
#[test]
fn wait_once_wakes_on_a_notification_and_drains_before_it_sleeps() {
    use protocol::services::wait_once;
    use std::time::{Duration, Instant};
    with_pair(3, |a, out, inbox, ws| {
        let short = Duration::from_millis(30);
        // A new inbox is drained first: the first call returns at once.
        let w = wait_once(ws, Duration::from_secs(10), &[inbox]).unwrap();
        assert!(w.notified && !w.terminate, "{w:?}");

        let t = Instant::now();
        let w = wait_once(ws, short, &[inbox]).unwrap();
        assert!(!w.notified && !w.terminate, "{w:?}");
        assert!(t.elapsed() >= short, "returned after {:?}", t.elapsed());

        out.send_with(|r| r.header = Header::new(a.run_id, 1, 0, 0, 0))
            .unwrap();
        let w = wait_once(ws, Duration::from_secs(10), &[inbox]).unwrap();
        assert!(w.notified, "{w:?}");
        // Woken: this call drains and returns without sleeping.
        let w = wait_once(ws, Duration::from_secs(10), &[inbox]).unwrap();
        assert!(w.notified, "{w:?}");
        // The look takes the sample: drained once more before any sleep.
        let got = inbox
            .receive_each(|_| -> Result<(), protocol::services::TransportError> { Ok(()) })
            .unwrap();
        assert_eq!(got, 1);
        let w = wait_once(ws, Duration::from_secs(10), &[inbox]).unwrap();
        assert!(w.notified, "{w:?}");
        // Drained and nothing new: the next wait sleeps until its timeout.
        let t = Instant::now();
        let w = wait_once(ws, short, &[inbox]).unwrap();
        assert!(!w.notified, "{w:?}");
        assert!(t.elapsed() >= short, "returned after {:?}", t.elapsed());
    });
}

/// `Attached::wait_once` drains only the listener that woke it: after a notification on one of
/// two inboxes the other is left as it was (`wait_once`, which cannot tell them apart, marks
/// both), and the other's later notification still wakes the wait; a quiet wait then sleeps to
/// its timeout.
#[test]
fn an_attached_wait_drains_only_the_listener_that_woke_it() {
    use iceoryx2::prelude::*;
    use protocol::control::Status;
    use protocol::services::{Attached, Ear, Ipc};
    use std::time::{Duration, Instant};
    let a = ns(4);
    {
        let node = a.node("sender").unwrap();
        let node2 = a.node("receiver").unwrap();
        let out_r = Outbox::<IntervalRecord>::open(&node, &a, Topic::Records).unwrap();
        let out_s = Outbox::<Status>::open(&node, &a, Topic::Status).unwrap();
        let records = Inbox::<IntervalRecord>::open(&node2, &a, Topic::Records).unwrap();
        let status = Inbox::<Status>::open(&node2, &a, Topic::Status).unwrap();
        let ws = WaitSetBuilder::new().create::<Ipc>().unwrap();
        let ears = Attached::new(&ws, &[&records, &status]).unwrap();
        let long = Duration::from_secs(10);
        let short = Duration::from_millis(30);
        // New inboxes are drained first, then a quiet wait sleeps.
        assert!(ears.wait_once(long).unwrap().notified);
        assert!(!ears.wait_once(short).unwrap().notified);

        out_s.send_with(|_| {}).unwrap();
        assert!(ears.wait_once(long).unwrap().notified);
        assert!(
            !records.settle(),
            "the records' listener did not wake the wait and is not drained"
        );
        assert!(status.settle(), "the status listener woke it: drained");

        out_r
            .send_with(|r| r.header = Header::new(a.run_id, 1, 0, 0, 0))
            .unwrap();
        assert!(
            ears.wait_once(long).unwrap().notified,
            "the records wake it"
        );
        assert!(!status.settle());
        assert!(records.settle());
        let took = |n: usize| n == 1;
        assert!(took(
            records
                .receive_each(|_| -> Result<(), protocol::services::TransportError> { Ok(()) })
                .unwrap()
        ));
        assert!(took(
            status
                .receive_each(|_| -> Result<(), protocol::services::TransportError> { Ok(()) })
                .unwrap()
        ));
        // Both inboxes gave a sample: drained (returns at once), then a quiet wait sleeps.
        assert!(ears.wait_once(long).unwrap().notified);
        let t = Instant::now();
        assert!(!ears.wait_once(short).unwrap().notified);
        assert!(t.elapsed() >= short, "returned after {:?}", t.elapsed());
    }
    a.remove_files();
    assert!(a.leftover_files().is_empty(), "{:?}", a.leftover_files());
}

/// A `Mailbox` receives what is sent, in order, without a listener: nothing wakes for it.
#[test]
fn a_mailbox_receives_without_a_listener() {
    use protocol::services::Mailbox;
    let a = ns(5);
    {
        let node = a.node("sensors").unwrap();
        let node2 = a.node("sim").unwrap();
        let out = Outbox::<IntervalRecord>::open(&node, &a, Topic::Records).unwrap();
        let mailbox = Mailbox::<IntervalRecord>::open(&node2, &a, Topic::Records).unwrap();
        assert_eq!(out.subscriber_count(), 1);
        for k in 0..3 {
            out.send_with(|r| r.header = Header::new(a.run_id, 1, k, 0, k))
                .unwrap();
        }
        let mut seen = Vec::new();
        mailbox.receive_each(intervals_into(&mut seen)).unwrap();
        assert_eq!(seen, vec![0, 1, 2]);
    }
    a.remove_files();
    assert!(a.leftover_files().is_empty(), "{:?}", a.leftover_files());
}

/// Deferred wake-ups (a trio's workers, design §3 "Wake-ups in a trio"): sends into a deferring
/// outbox reach the queue at once but wake nobody, so a wait sleeps to its timeout; one
/// `wake_pending` then wakes it once for all of them, every sample is there in order, and a
/// second `wake_pending` with nothing sent since sends nothing (the next wait sleeps again).
#[test]
fn deferred_sends_wake_the_receiver_once_at_wake_pending() {
    use protocol::services::wait_once;
    use std::time::{Duration, Instant};
    with_pair(6, |a, out, inbox, ws| {
        let short = Duration::from_millis(30);
        // A new inbox is drained first.
        assert!(wait_once(ws, short, &[inbox]).unwrap().notified);
        out.defer_wakeups();
        for k in 0..3 {
            out.send_reused(|r| r.header = Header::new(a.run_id, 1, k, 0, k))
                .unwrap();
        }
        // Sent but not notified: the wait sleeps to its timeout.
        let t = Instant::now();
        let w = wait_once(ws, short, &[inbox]).unwrap();
        assert!(!w.notified, "a deferred send woke the receiver: {w:?}");
        assert!(t.elapsed() >= short, "returned after {:?}", t.elapsed());
        // One notification for the three.
        out.wake_pending().unwrap();
        let w = wait_once(ws, Duration::from_secs(10), &[inbox]).unwrap();
        assert!(w.notified, "{w:?}");
        let mut seen = Vec::new();
        inbox.receive_each(intervals_into(&mut seen)).unwrap();
        assert_eq!(seen, vec![0, 1, 2]);
        // Drained after the take; nothing pending, so this sends no notification.
        assert!(wait_once(ws, short, &[inbox]).unwrap().notified);
        out.wake_pending().unwrap();
        let t = Instant::now();
        let w = wait_once(ws, short, &[inbox]).unwrap();
        assert!(!w.notified, "{w:?}");
        assert!(t.elapsed() >= short, "returned after {:?}", t.elapsed());
        // A sender that never calls wake_pending still wakes the receiver once
        // MAX_DEFERRED samples wait (a queue is never filled unseen).
        let n = protocol::services::MAX_DEFERRED as u64;
        for k in 0..n {
            out.send_reused(|r| r.header = Header::new(a.run_id, 1, 3 + k, 0, 3 + k))
                .unwrap();
        }
        let w = wait_once(ws, Duration::from_secs(10), &[inbox]).unwrap();
        assert!(w.notified, "{w:?}");
        let got = inbox
            .receive_each(|_| -> Result<(), protocol::services::TransportError> { Ok(()) })
            .unwrap();
        assert_eq!(got as u64, n);
    });
}
