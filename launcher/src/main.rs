use clap::{Parser, Subcommand};
mod cli;

use cli::{analyze, b1_chain, basis, bench, circuit, physics, run, sweep, view};
use std::process::ExitCode;

/// flyloop: a fruit fly that keeps itself aloft, as three processes in closed loop.
#[derive(Debug, Parser)]
#[command(name = "flyloop", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a closed-loop flight (default: the embedded default scenario) and write its run directory.
    Run(run::RunArgs),
    /// Hand the circuit of a running run over to another circuit (a live hot swap).
    Swap(run::SwapArgs),
    /// Free flight with the trimmed wingstroke and no control, in-process.
    Fly(run::FlyArgs),
    /// Remove the shared memory of dead runs (whose launcher was killed) and finish their run
    /// directories as incomplete; live runs are left alone.
    Clean,
    /// Check a scenario or circuit file without running it.
    Validate(run::ValidateArgs),
    /// Every scenario setting `--set` takes: dotted path, type, default, unit, allowed range and
    /// meaning (the same table validation checks against).
    Settings(run::SettingsArgs),
    /// Hold the body fixed, flap the wings, and report the wingbeat-mean force and torque.
    Tethered(physics::TetheredArgs),
    /// Find the hover kinematics of a fly.
    Trim(physics::TrimArgs),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Circuit tools.
    #[command(subcommand)]
    Circuit(CircuitCommand),
    /// Replay a run in 3-D: write one self-contained HTML file (and, with --frames, a strip
    /// of key moments rendered by headless Chromium).
    View(view::ViewArgs),
    /// Run a sweep file: many closed-loop flights, N at a time, resumable; or print its Slurm
    /// job-array script (`sweep sbatch`), or join its shards (`sweep merge`).
    Sweep(sweep::SweepArgs),
    /// Redraw a sweep's figures from its results.csv, without flying again.
    Plot(sweep::PlotArgs),
    /// Stability of the uncontrolled fly: the averaged linear model and Floquet multipliers.
    #[command(subcommand)]
    Analyze(analyze::AnalyzeCommand),
    /// Basis wingstrokes: fit them by regression, check a basis file on a fly, draw them.
    #[command(subcommand)]
    Basis(basis::BasisCommand),
    /// Look inside the haltere-to-wing-hinge (b1) reflex while the fly flies: sensilla strain
    /// and spikes, MNb1 spike phases, per-wing stroke offsets, wingbeat by wingbeat.
    #[command(name = "b1-chain")]
    B1Chain(b1_chain::B1ChainArgs),
}

#[derive(Debug, Subcommand)]
enum BenchCommand {
    /// Wingbeats simulated per wall second on one core.
    Physics(physics::BenchPhysicsArgs),
    /// The multi-process loop over its in-process twin at Td = 0 and pipelined, beside the
    /// floor of a bare iceoryx2 ring, with a verdict and its reason.
    Cosim(bench::BenchCosimArgs),
    /// Updates per second of a large random circuit (the graph engine's cost).
    Circuit(circuit::BenchCircuitArgs),
    /// A member of the bare iceoryx2 ring that `bench cosim` measures (started by it).
    #[command(hide = true)]
    RingRelay(flight::ring::RingRelayArgs),
    /// Aggregate closed-loop wingbeats per second of a sweep through processes and in-process,
    /// as a fraction of the physics per core used, against the targets.
    Sweep(bench::BenchSweepArgs),
}

#[derive(Debug, Subcommand)]
enum CircuitCommand {
    /// Draw a circuit file as a graph (Graphviz dot or SVG).
    Draw(circuit::DrawArgs),
}

/// With this variable set (to anything), `flyloop` parses its arguments and exits 0 without
/// running anything; arguments clap refuses print clap's error and exit 2, as always. The docs
/// test (`tests/docs.rs`) checks every `flyloop` command line of the README and the guide so.
const PARSE_ONLY_ENV: &str = "FLYLOOP_PARSE_ONLY";

fn main() -> ExitCode {
    let cli = Cli::parse();
    if std::env::var_os(PARSE_ONLY_ENV).is_some() {
        return ExitCode::SUCCESS;
    }
    let result = match &cli.command {
        Command::Run(a) => run::run(a),
        Command::Fly(a) => run::fly(a),
        Command::Swap(a) => run::swap(a),
        Command::Validate(a) => run::validate(a),
        Command::Settings(a) => run::settings(a),
        Command::Clean => flight::clean::run_clean(),
        Command::Tethered(a) => physics::run_tethered(a),
        Command::Trim(a) => physics::run_trim(a),
        Command::Bench(BenchCommand::Physics(a)) => physics::run_bench_physics(a),
        Command::Bench(BenchCommand::Cosim(a)) => bench::cosim(a),
        Command::Bench(BenchCommand::Circuit(a)) => circuit::run_bench_circuit(a),
        Command::Bench(BenchCommand::RingRelay(a)) => flight::ring::relay(a),
        Command::Circuit(CircuitCommand::Draw(a)) => circuit::run_draw(a),
        Command::View(a) => view::run(a),
        Command::Sweep(a) => match &a.sub {
            Some(sweep::SweepSub::Sbatch(s)) => sweep::sbatch(s),
            Some(sweep::SweepSub::Merge(m)) => sweep::merge(m),
            None => sweep::run_sweep(&a.run),
        },
        Command::Plot(a) => sweep::plot(a),
        Command::Basis(c) => basis::run(c),
        Command::Analyze(a) => analyze::run(a),
        Command::B1Chain(a) => b1_chain::run(a),
        Command::Bench(BenchCommand::Sweep(a)) => bench::sweep(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("flyloop: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
