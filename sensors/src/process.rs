//! `flyloop-sensors serve`: the sensor process of a multi-process run. It answers every
//! interval record with the measurements the schedule places in that interval.

use crate::ScheduledSensors;
use protocol::control::{Status, StatusKind};
use protocol::scenario::{section, FallbackConfig, RunConfig};
use protocol::sensors_to_circuit::MeasurementBatch;
use protocol::services::{
    relay_run, run_relay, wait_for_subscribers, Inbox, Ipc, Outbox, RelaySettings, RunNamespace,
    Topic,
};
use protocol::sim_to_sensors::IntervalRecord;
use protocol::stage::Answer;
use protocol::worker::{report, Next, PointInbox};
use std::path::PathBuf;
use std::time::Duration;

/// Options of `flyloop-sensors serve` (the launcher passes them; its `main` parses them).
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// The resolved scenario (the run directory's `scenario.toml`).
    pub scenario: PathBuf,
    /// The run id, hexadecimal (the run namespace of the iceoryx2 services).
    pub run_id: u64,
    /// This process instance's id.
    pub instance: u64,
}

/// Options of `flyloop-sensors worker` (a trio's launcher passes them; its `main` parses them).
#[derive(Debug, Clone)]
pub struct WorkerOptions {
    /// The trio's id, hexadecimal (the namespace of its iceoryx2 services).
    pub trio: u64,
    /// This process instance's id.
    pub instance: u64,
}

/// The relay settings of a run of `table`.
fn relay_settings(
    table: &toml::Table,
    sensors: &ScheduledSensors,
) -> anyhow::Result<RelaySettings> {
    let run: RunConfig = section(table, "run")?;
    let fallback: FallbackConfig = section(table, "fallback")?;
    Ok(RelaySettings {
        node_name: "sensors",
        input: Topic::Records,
        output: Topic::Measurements,
        // The circuit, and the sim's exchange log.
        output_subscribers: 2,
        intervals: sensors.schedule.exchanges_for(run.wingbeats),
        silent_after: Duration::from_secs_f64(fallback.silent_after_s),
    })
}

/// Runs the sensor process to the end of the run.
pub fn serve(args: &ServeOptions) -> anyhow::Result<()> {
    let (table, base) = protocol::scenario::read_scenario_file(&args.scenario)?;
    let run_id = args.run_id;
    let mut sensors = ScheduledSensors::from_table(&table, &base, run_id, args.instance)?;
    let settings = relay_settings(&table, &sensors)?;
    let fault = protocol::fault::from_env("sensors", args.instance)
        .map_err(|e| anyhow::anyhow!("FLYLOOP_FAULT: {e}"))?;
    run_relay(
        &RunNamespace::new(run_id),
        &settings,
        |rec: &IntervalRecord, out: &mut MeasurementBatch| {
            protocol::fault::act(fault, rec.header.interval);
            sensors.answer(rec, out)
        },
    )?;
    Ok(())
}

/// Runs the sensor worker of a trio: opens the trio's services once, then serves point after
/// point (each with a sensor stage built afresh from the point's scenario), until told to stop.
pub fn worker(args: &WorkerOptions) -> anyhow::Result<()> {
    let ns = RunNamespace::new(args.trio);
    let node = ns.node("sensors")?;
    let inbox = Inbox::<IntervalRecord>::open(&node, &ns, Topic::Records)?;
    let outbox = Outbox::<MeasurementBatch>::open(&node, &ns, Topic::Measurements)?;
    // One wake-up of the circuit for all the batches answered before a sleep (design §3,
    // "Wake-ups in a trio"); `relay_run` sends it.
    outbox.defer_wakeups();
    let status = Outbox::<Status>::open(&node, &ns, Topic::Status)?;
    let points = PointInbox::open(&node, &ns, args.instance)?;
    let waitset = iceoryx2::prelude::WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(|e| anyhow::anyhow!("cannot create a WaitSet: {e:?}"))?;
    let _guard = waitset
        .attach_notification(inbox.listener())
        .map_err(|e| anyhow::anyhow!("cannot attach to the WaitSet: {e:?}"))?;
    let startup = RelaySettings {
        node_name: "sensors",
        input: Topic::Records,
        output: Topic::Measurements,
        output_subscribers: 2,
        intervals: 0,
        silent_after: Duration::from_secs(30),
    };
    wait_for_subscribers::<_, protocol::header::HeaderError>(&outbox, &startup)?;
    report(&status, args.trio, args.instance, StatusKind::Ready, 0)?;
    loop {
        let order = match points.next()? {
            Next::Stop => return Ok(()),
            Next::Point(o) => o,
        };
        let label = order.label();
        let (table, base) = protocol::scenario::read_scenario_file(&order.scenario)?;
        let mut sensors = ScheduledSensors::from_table(&table, &base, order.run_id, args.instance)
            .map_err(|e| anyhow::anyhow!("point {label}: {e:#}"))?;
        let settings = relay_settings(&table, &sensors)?;
        let fault = protocol::fault::for_point("sensors", args.instance, &label)
            .map_err(|e| anyhow::anyhow!("FLYLOOP_TRIO_FAULT: {e}"))?;
        report(&status, order.run_id, args.instance, StatusKind::Ready, 0)?;
        relay_run(
            &inbox,
            &outbox,
            &waitset,
            &settings,
            Some(order.run_id),
            |rec: &IntervalRecord, out: &mut MeasurementBatch| {
                protocol::fault::act(fault, rec.header.interval);
                sensors.answer(rec, out)
            },
        )
        .map_err(|e| anyhow::anyhow!("point {label}: {e}"))?;
        report(
            &status,
            order.run_id,
            args.instance,
            StatusKind::PointDone,
            settings.intervals,
        )?;
    }
}
