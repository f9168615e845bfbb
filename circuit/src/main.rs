//! `flyloop-circuit`: the circuit process, and tools on circuit files.

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// The neural circuit process of flyloop.
#[derive(Debug, Parser)]
#[command(name = "flyloop-circuit", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Serve one run: measurements in, commands out, over iceoryx2.
    Serve(ServeArgs),
    /// Run as the circuit worker of a trio: serve point after point (a sweep's long-lived
    /// process; the launcher starts it).
    Worker(WorkerArgs),
    /// Check a circuit file (or a shipped circuit's name) without running it.
    Validate {
        /// The circuit file, or a shipped name such as `pid-pitch`.
        file: PathBuf,
    },
    /// Time the update of a random sparse circuit (no criterion; prints the mean).
    Bench {
        /// Neurons in the random circuit.
        #[arg(long, default_value_t = 5000)]
        neurons: usize,
        /// Incoming edges per neuron.
        #[arg(long, default_value_t = 10)]
        fan_in: usize,
        /// Updates to time.
        #[arg(long, default_value_t = 20000)]
        updates: usize,
    },
}

fn bench(neurons: usize, fan_in: usize, updates: usize) -> anyhow::Result<()> {
    let report = circuit::bench::time_updates(neurons, fan_in, updates)?;
    eprintln!("{}", report.summary);
    println!("{report}");
    Ok(())
}

/// Arguments of `flyloop-circuit serve` (the launcher passes them).
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// The resolved scenario (the run directory's `scenario.toml`).
    #[arg(long)]
    pub scenario: PathBuf,
    /// The run id, hexadecimal.
    #[arg(long)]
    pub run_id: String,
    /// This process instance's id.
    #[arg(long, default_value_t = 3)]
    pub instance: u64,
    /// Use this circuit (a shipped name or a file) instead of the scenario's `circuit.file`;
    /// the scenario's `circuit.params` then do not apply.
    #[arg(long)]
    pub circuit_file: Option<String>,
    /// Start as the successor of a hot swap: wait for the old circuit to hand over.
    #[arg(long)]
    pub standby: bool,
    /// With `--standby`: take over the old circuit's state (by node name).
    #[arg(long)]
    pub inherit_state: bool,
    /// Restore this snapshot (JSON) before the first update (a restarted circuit).
    #[arg(long)]
    pub inherit_file: Option<PathBuf>,
    /// Hand over to a standby successor at this interval (a scripted swap).
    #[arg(long)]
    pub hand_over_at: Option<u64>,
    /// Stamp messages with this protocol version instead of ours (for testing that peers of
    /// another version are refused).
    #[arg(long, hide = true)]
    pub pretend_protocol_version: Option<u32>,
    /// Misbehave, for fault tests: `crash-at:N`, `hang-at:N`, `late-ms:M`, `nan-at:N`,
    /// `huge-at:N` (N an interval), or `ignore-sigterm`.
    #[arg(long, hide = true)]
    pub fault: Option<String>,
}

impl ServeArgs {
    /// The library's options (the same fields).
    fn options(&self) -> circuit::process::ServeOptions {
        circuit::process::ServeOptions {
            scenario: self.scenario.clone(),
            run_id: self.run_id.clone(),
            instance: self.instance,
            circuit_file: self.circuit_file.clone(),
            standby: self.standby,
            inherit_state: self.inherit_state,
            inherit_file: self.inherit_file.clone(),
            hand_over_at: self.hand_over_at,
            pretend_protocol_version: self.pretend_protocol_version,
            fault: self.fault.clone(),
        }
    }
}

/// Arguments of `flyloop-circuit worker` (a trio's launcher passes them).
#[derive(Debug, Clone, clap::Args)]
pub struct WorkerArgs {
    /// The trio's id, hexadecimal (the namespace of its iceoryx2 services).
    #[arg(long)]
    pub trio: String,
    /// This process instance's id.
    #[arg(long, default_value_t = 3)]
    pub instance: u64,
}

impl WorkerArgs {
    /// The library's options (the same fields).
    fn options(&self) -> circuit::process::WorkerOptions {
        circuit::process::WorkerOptions {
            trio: self.trio.clone(),
            instance: self.instance,
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Serve(args) => circuit::process::serve(&args.options()),
        Command::Worker(args) => circuit::process::worker(&args.options()),
        Command::Validate { file } => circuit::validate_file(file)
            .map(|summary| println!("{summary}"))
            .map_err(anyhow::Error::from),
        Command::Bench {
            neurons,
            fan_in,
            updates,
        } => bench(*neurons, *fan_in, *updates),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("flyloop-circuit: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
