//! `flyloop-sim`: the physics process of a flyloop run.

use clap::{Parser, Subcommand};
use std::path::PathBuf;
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
    Serve(ServeArgs),
    /// Run as the sim worker of a trio: fly point after point (a sweep's long-lived process;
    /// the launcher starts it).
    Worker(WorkerArgs),
}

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

impl ServeArgs {
    /// The library's options (the same fields).
    fn options(&self) -> sim::process::serve::ServeOptions {
        sim::process::serve::ServeOptions {
            scenario: self.scenario.clone(),
            run_dir: self.run_dir.clone(),
            run_id: self.run_id.clone(),
            instance: self.instance,
        }
    }
}

/// Arguments of `flyloop-sim worker` (a trio's launcher passes them).
#[derive(Debug, Clone, clap::Args)]
pub struct WorkerArgs {
    /// The trio's id, hexadecimal (the namespace of its iceoryx2 services).
    #[arg(long)]
    pub trio: String,
    /// This process instance's id.
    #[arg(long, default_value_t = 1)]
    pub instance: u64,
}

impl WorkerArgs {
    /// The library's options (the same fields).
    fn options(&self) -> sim::process::serve::WorkerOptions {
        sim::process::serve::WorkerOptions {
            trio: self.trio.clone(),
            instance: self.instance,
        }
    }
}

fn main() -> ExitCode {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Warn);
    let cli = Cli::parse();
    let r = match &cli.command {
        Command::Serve(a) => sim::process::serve(&a.options()),
        Command::Worker(a) => sim::process::serve::worker(&a.options()),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("flyloop-sim: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
