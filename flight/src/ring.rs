//! iceoryx2's own round trip on this machine: a bare ring of three processes passing a header
//! around with the same channels, WaitSets and events flyloop uses, but no physics. It is the
//! floor the co-simulation's per-exchange overhead is compared with.

use anyhow::{anyhow, Context};
use clap::Args;
use iceoryx2::prelude::*;
use protocol::services::{run_relay, Inbox, Ipc, Outbox, RelaySettings, RunNamespace, Topic};
use protocol::Header;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Arguments of the hidden `flyloop bench ring-relay` (a ring member).
#[derive(Debug, Clone, Args)]
pub struct RingRelayArgs {
    #[arg(long)]
    pub run_id: String,
    /// 1 or 2: which hop this member answers.
    #[arg(long)]
    pub hop: u8,
    #[arg(long)]
    pub rounds: u64,
}

#[derive(Debug, thiserror::Error)]
#[error("never fails")]
struct Never;

/// A ring member: receives on hop `n - 1`, answers on hop `n`.
pub fn relay(a: &RingRelayArgs) -> anyhow::Result<()> {
    let run_id = u64::from_str_radix(&a.run_id, 16)?;
    let s = RelaySettings {
        node_name: if a.hop == 1 { "ring1" } else { "ring2" },
        input: Topic::Ring(a.hop - 1),
        output: Topic::Ring(a.hop),
        output_subscribers: 1,
        intervals: a.rounds,
        silent_after: Duration::from_secs(30),
    };
    run_relay(
        &RunNamespace::new(run_id),
        &s,
        |h: &Header, out: &mut Header| -> Result<(), Never> {
            *out = *h;
            Ok(())
        },
    )
    .map_err(|e| anyhow!("bench ring member {}: {e}", a.hop))
}

/// Median round-trip time of the bare ring, seconds; `pin` puts all three on CPU 0.
pub fn round_trip(rounds: u64, pin: bool) -> anyhow::Result<f64> {
    let run_id = crate::procs::new_run_id();
    let ns = RunNamespace::new(run_id);
    let me = std::env::current_exe()?;
    let mut children = Vec::new();
    for hop in [1u8, 2] {
        let mut c = Command::new(&me);
        c.args([
            "bench",
            "ring-relay",
            "--run-id",
            &format!("{run_id:016x}"),
            "--hop",
            &hop.to_string(),
            "--rounds",
            &rounds.to_string(),
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null());
        crate::procs::pin_command(&mut c, pin);
        children.push(c.spawn().context("cannot start a ring member")?);
    }
    crate::procs::pin_self(pin);
    let result = (|| -> anyhow::Result<f64> {
        let node = ns.node("ring0")?;
        let out = Outbox::<Header>::open(&node, &ns, Topic::Ring(0))?;
        let inbox = Inbox::<Header>::open(&node, &ns, Topic::Ring(2))?;
        let ws = WaitSetBuilder::new()
            .create::<Ipc>()
            .context("bench ring: cannot create the WaitSet of ring member 0")?;
        let _g = ws
            .attach_notification(inbox.listener())
            .context("bench ring: cannot attach ring member 0's inbox to its WaitSet")?;
        let start = Instant::now();
        while out.subscriber_count() < 1 || inbox.publisher_count() < 1 {
            if start.elapsed() > Duration::from_secs(30) {
                return Err(anyhow!("ring members did not connect"));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        let mut times = Vec::with_capacity(rounds as usize);
        for i in 0..rounds {
            let t = Instant::now();
            out.send_with(|h| {
                h.sequence = i;
                h.interval = i;
            })?;
            loop {
                let got =
                    inbox.receive_each(|_| -> Result<(), protocol::services::TransportError> {
                        Ok(())
                    })?;
                if got > 0 {
                    break;
                }
                protocol::services::wait_once(&ws, Duration::from_secs(10), || {
                    inbox.drain_wakeups()
                })
                .with_context(|| format!("bench ring: waiting for round {i} to come back"))?;
            }
            times.push(t.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        Ok(times[times.len() / 2])
    })();
    crate::procs::pin_self(false);
    for mut c in children {
        let _ = c.wait();
    }
    ns.remove_files();
    result
}
