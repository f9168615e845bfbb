//! `flyloop circuit draw` and `flyloop bench circuit`: the arguments and the printing; the work
//! is [`studies::circuit_tools`] and the circuit library.

use clap::Args;
use std::path::PathBuf;
use studies::bounds::whole;
use studies::circuit_tools::{self as tools, Drawing};

/// Arguments of `flyloop circuit draw`.
#[derive(Debug, Clone, Args)]
pub struct DrawArgs {
    /// The circuit file.
    pub file: PathBuf,
    /// Output file (.dot or .svg); default: the circuit's Graphviz dot on stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Arguments of the circuit update benchmark.
#[derive(Debug, Clone, Args)]
pub struct BenchCircuitArgs {
    /// Neurons in the random sparse circuit.
    #[arg(long, default_value_t = 5000, value_parser = whole(1, 10_000_000).parser::<usize>())]
    pub neurons: usize,
    /// Incoming edges per neuron.
    #[arg(long, default_value_t = 10, value_parser = whole(1, 1000).parser::<usize>())]
    pub fan_in: usize,
    /// Updates to time.
    #[arg(long, default_value_t = 20000, value_parser = whole(1, 1_000_000_000).parser::<usize>())]
    pub updates: usize,
}

/// Times the update of a random sparse circuit and prints the mean time per update.
pub fn run_bench_circuit(args: &BenchCircuitArgs) -> anyhow::Result<()> {
    let report = circuit::bench::time_updates(args.neurons, args.fan_in, args.updates)?;
    eprintln!("{}", report.summary);
    println!("{report}");
    println!("{}", tools::budget_verdict(report.seconds_per_update));
    Ok(())
}

pub fn run_draw(args: &DrawArgs) -> anyhow::Result<()> {
    match tools::draw(&args.file, args.out.as_deref())? {
        Drawing::Dot(dot) => print!("{dot}"),
        Drawing::Written(line) => eprintln!("{line}"),
    }
    Ok(())
}
