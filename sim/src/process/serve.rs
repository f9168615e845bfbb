//! `flyloop-sim serve`: the sim process of a multi-process run.

use super::{SimSettings, SimStage};
use anyhow::{bail, Context};
use iceoryx2::prelude::*;
use protocol::circuit_to_sim::CommandBatch;
use protocol::control::{Control, ControlKind, Status, StatusKind};
use protocol::scenario::{section, FallbackConfig, FallbackPolicy};
use protocol::sensors_to_circuit::MeasurementBatch;
use protocol::services::{wait_once, Inbox, Ipc, Outbox, RunNamespace, Topic};
use protocol::sim_to_sensors::IntervalRecord;
use protocol::Header;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Arguments of `flyloop-sim serve` (the launcher passes them).
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// The resolved scenario (the run directory's `scenario.toml`).
    #[arg(long)]
    pub scenario: PathBuf,
    /// The run directory to write into.
    #[arg(long)]
    pub run_dir: PathBuf,
    /// The run id, hexadecimal.
    #[arg(long)]
    pub run_id: String,
    /// This process instance's id.
    #[arg(long, default_value_t = 1)]
    pub instance: u64,
}

/// Parses a hexadecimal run id.
pub fn parse_run_id(s: &str) -> anyhow::Result<u64> {
    u64::from_str_radix(s.trim_start_matches("0x"), 16)
        .with_context(|| format!("--run-id {s:?} is not a hexadecimal number"))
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
pub fn serve(args: &ServeArgs) -> anyhow::Result<()> {
    let (table, base) = protocol::scenario::read_scenario_file(&args.scenario)?;
    let settings = SimSettings::from_table(&table, &base)
        .with_context(|| format!("{}", args.scenario.display()))?;
    let fallback: FallbackConfig = section(&table, "fallback")?;
    if settings.clock.mode == protocol::scenario::ClockMode::Wall
        && fallback.policy == FallbackPolicy::Wait
    {
        bail!("{}: {WAIT_IN_WALL_MODE}", args.scenario.display());
    }
    let run_id = parse_run_id(&args.run_id)?;
    let fault = protocol::fault::from_env("sim", args.instance)
        .map_err(|e| anyhow::anyhow!("FLYLOOP_FAULT: {e}"))?;
    let ns = RunNamespace::new(run_id);
    let node = ns.node("sim")?;
    let records = Outbox::<IntervalRecord>::open(&node, &ns, Topic::Records)?;
    let measurements = Inbox::<MeasurementBatch>::open(&node, &ns, Topic::Measurements)?;
    let commands = Inbox::<CommandBatch>::open(&node, &ns, Topic::Commands)?;
    let control = Inbox::<Control>::open(&node, &ns, Topic::Control)?;
    let status = Inbox::<Status>::open(&node, &ns, Topic::Status)?;
    // For `wait`: a replacement circuit is handed the measurements it missed.
    let replay = Outbox::<MeasurementBatch>::open(&node, &ns, Topic::Measurements)?;
    let mut stage = SimStage::new(settings, &args.run_dir, run_id, args.instance)?;

    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(|e| anyhow::anyhow!("cannot create a WaitSet: {e:?}"))?;
    let mut guards = Vec::new();
    for l in [
        measurements.listener(),
        commands.listener(),
        control.listener(),
        status.listener(),
    ] {
        guards.push(
            waitset
                .attach_notification(l)
                .map_err(|e| anyhow::anyhow!("cannot attach a listener to the WaitSet: {e:?}"))?,
        );
    }

    let startup = Duration::from_secs_f64(fallback.silent_after_s.max(30.0));
    wait_until(
        "the sensor process to subscribe to the records",
        startup,
        || records.subscriber_count() >= 1,
    )?;
    let silent_after = Duration::from_secs_f64(fallback.silent_after_s);
    // Why the loop is without its circuit, if it is.
    let mut lost: Option<String> = None;
    let mut known_circuits: Vec<u64> = Vec::new();

    let result = (|| -> anyhow::Result<()> {
        while !stage.finished() {
            let mut last_heard = Instant::now();
            loop {
                let got_m = measurements.receive_each(|b| stage.accept_measurements(b))?;
                let got_c = commands.receive_each(|b| stage.accept_commands(b))?;
                if got_m + got_c > 0 {
                    last_heard = Instant::now();
                }
                for c in control.take_all()? {
                    if c.header.check(run_id).is_ok()
                        && ControlKind::from_u32(c.kind) == Some(ControlKind::PeerLost)
                        && lost.is_none()
                    {
                        let why = format!(
                            "process instance {} is gone (seen by the launcher)",
                            c.target_instance
                        );
                        stage.event("peer_lost", serde_json::json!({"instance": c.target_instance, "policy": format!("{:?}", fallback.policy), "detected_by": "launcher"}));
                        eprintln!("flyloop-sim: {why}; fallback {:?}", fallback.policy);
                        lost = Some(why);
                    }
                }
                for s in status.take_all()? {
                    if s.header.check(run_id).is_ok()
                        && StatusKind::from_u32(s.kind) == Some(StatusKind::Ready)
                        && !known_circuits.contains(&s.instance)
                    {
                        known_circuits.push(s.instance);
                        if lost.is_some() {
                            // A replacement: hand it what the old circuit left unanswered.
                            let pending = stage.unanswered_measurements();
                            for (k, ms) in &pending {
                                replay.send_with(|b| {
                                    b.header = Header::new(run_id, args.instance, *k, 0, 0);
                                    b.n = ms.len() as u32;
                                    b.items[..ms.len()].copy_from_slice(ms);
                                })?;
                            }
                            stage.event("replacement_ready", serde_json::json!({"instance": s.instance, "replayed_intervals": pending.len()}));
                        }
                    }
                }
                if lost.is_some()
                    && matches!(stage.current_source(), Some(super::Source::Circuit(_)))
                    && got_c > 0
                {
                    stage.event("circuit_recovered", serde_json::json!({"source": stage.current_source().map(|s| format!("{s:?}"))}));
                    eprintln!("flyloop-sim: a circuit answers again");
                    lost = None;
                }
                if stage.ready() {
                    // Paced by the wall clock the sim never waits: a lost circuit's commands
                    // come from the fallback, one per measurement, as in lockstep.
                    if lost.is_some()
                        && stage.is_wall_clock()
                        && fallback.policy != FallbackPolicy::Wait
                    {
                        stage.fill_from_fallback(fallback.policy)?;
                    }
                    break;
                }
                if lost.is_some() && fallback.policy != FallbackPolicy::Wait {
                    stage.fill_from_fallback(fallback.policy)?;
                    break;
                }
                let w = wait_once(&waitset, silent_after, || {
                    measurements.drain_wakeups();
                    commands.drain_wakeups();
                    control.drain_wakeups();
                    status.drain_wakeups();
                })
                .with_context(|| {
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
                if !woke && last_heard.elapsed() >= silent_after && lost.is_none() {
                    let why = format!(
                        "no command for {:.1} s wall time at interval {} (holding {} of {} commands due): the circuit (or the sensors) are silent or dead",
                        last_heard.elapsed().as_secs_f64(),
                        stage.next_interval(),
                        stage.commands_received(),
                        stage.commands_needed()
                    );
                    stage.event("peer_silent", serde_json::json!({"silent_s": last_heard.elapsed().as_secs_f64(), "policy": format!("{:?}", fallback.policy), "detected_by": "sim deadline"}));
                    eprintln!("flyloop-sim: {why}; fallback {:?}", fallback.policy);
                    lost = Some(why);
                }
            }
            protocol::fault::act(fault, stage.next_interval());
            // A pipelined sim may never sleep: look for SIGTERM/SIGINT once per interval.
            if node.wait(Duration::ZERO).is_err() {
                bail!(
                    "terminated by a signal at interval {}",
                    stage.next_interval()
                );
            }
            let mut err = None;
            records.send_with(|rec| {
                let mut take = |st: &mut SimStage| -> anyhow::Result<()> {
                    measurements.receive_each(|b| st.accept_measurements(b))?;
                    commands.receive_each(|b| st.accept_commands(b))?;
                    Ok(())
                };
                if let Err(e) = stage.run_interval_with(rec, &mut take) {
                    err = Some(e);
                }
            })?;
            if let Some(e) = err {
                return Err(e);
            }
        }
        // Log the last interval's exchanges that arrive in time; nothing waits on them.
        measurements.receive_each(|b| stage.accept_measurements(b))?;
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
