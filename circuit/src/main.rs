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
    Serve(circuit::process::ServeArgs),
    /// Run as the circuit worker of a trio: serve point after point (a sweep's long-lived
    /// process; the launcher starts it).
    Worker(circuit::process::WorkerArgs),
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

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Serve(args) => circuit::process::serve(args),
        Command::Worker(args) => circuit::process::worker(args),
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
