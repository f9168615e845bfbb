//! `flyloop-sim`: the physics process of a flyloop run.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// The body-and-wings physics process of flyloop (started by `flyloop run`).
#[derive(Debug, Parser)]
#[command(name = "flyloop-sim", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Serve one run: integrate, publish records, apply commands, write the time series.
    Serve(sim::process::ServeArgs),
    /// Run as the sim worker of a trio: fly point after point (a sweep's long-lived process;
    /// the launcher starts it).
    Worker(sim::process::serve::WorkerArgs),
}

fn main() -> ExitCode {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Warn);
    let cli = Cli::parse();
    let r = match &cli.command {
        Command::Serve(a) => sim::process::serve(a),
        Command::Worker(a) => sim::process::serve::worker(a),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("flyloop-sim: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
