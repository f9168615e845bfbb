//! `flyloop basis fit | check | plot`: the arguments; the work and its printing are
//! [`studies::basis_tools`].

use super::flags::AirArgs;
use clap::{Args, Subcommand};
use std::path::PathBuf;
use studies::basis_tools as tools;

/// The `basis` subcommands.
#[derive(Debug, Subcommand)]
pub enum BasisCommand {
    /// Fit basis wingstrokes by regression on perturbed tethered wingstrokes and write them.
    Fit(FitArgs),
    /// Report what each mode of a basis file really produces on a fly.
    Check(CheckArgs),
    /// Draw each basis wingstroke against the baseline (PNG and SVG).
    Plot(PlotArgs),
}

/// The fly and air, shared by the subcommands.
#[derive(Debug, Clone, Args)]
pub struct FlyArgs {
    /// Fly preset name (cornell, flybody, beatus-flysim) or a preset file; default: the
    /// basis file's fly, else cornell.
    #[arg(long)]
    pub fly: Option<String>,
    #[command(flatten)]
    pub air: AirArgs,
}

/// Arguments of `flyloop basis fit`.
#[derive(Debug, Clone, Args)]
pub struct FitArgs {
    #[command(flatten)]
    pub air: FlyArgs,
    /// Tethered wingstrokes (a multiple of 4: each draw, its negative and both mirror images).
    #[arg(long, default_value_t = 400)]
    pub samples: usize,
    /// Seed of the generator (the same seed writes the same file, bit for bit).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Legendre degree of each perturbation curve.
    #[arg(long, default_value_t = 7)]
    pub degree: usize,
    /// Perturbation bounds of stroke, deviation and wing pitch, deg (0 leaves an angle out).
    #[arg(long, value_delimiter = ',', num_args = 3, default_values_t = [3.0, 0.0, 0.0])]
    pub bounds_deg: Vec<f64>,
    /// Samples per wingbeat of each tethered average.
    #[arg(long, default_value_t = 200)]
    pub samples_per_wingbeat: u32,
    /// Output basis file (JSON).
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `flyloop basis check`.
#[derive(Debug, Clone, Args)]
pub struct CheckArgs {
    /// A basis file (fitted or written by hand).
    pub file: PathBuf,
    #[command(flatten)]
    pub air: FlyArgs,
    /// Check amplitude as a fraction of W R (torques) or W (forces).
    #[arg(long, default_value_t = 0.01)]
    pub amplitude: f64,
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `flyloop basis plot`.
#[derive(Debug, Clone, Args)]
pub struct PlotArgs {
    pub file: PathBuf,
    #[command(flatten)]
    pub air: FlyArgs,
    /// Amplitude drawn, as a fraction of W R (torques) or W (forces); rad for other modes.
    #[arg(long, default_value_t = 0.1)]
    pub amplitude: f64,
    /// Output directory (one PNG and one SVG per mode); default: next to the file.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

fn air(a: &FlyArgs) -> tools::FlyArgs {
    tools::FlyArgs {
        fly: a.fly.clone(),
        aero: a.air.aero.clone(),
        terms: a.air.terms.clone(),
    }
}

pub fn run(cmd: &BasisCommand) -> anyhow::Result<()> {
    let out = &mut std::io::stdout().lock();
    match cmd {
        BasisCommand::Fit(a) => tools::fit(
            &tools::FitArgs {
                air: air(&a.air),
                samples: a.samples,
                seed: a.seed,
                degree: a.degree,
                bounds_deg: a.bounds_deg.clone(),
                samples_per_wingbeat: a.samples_per_wingbeat,
                out: a.out.clone(),
            },
            out,
        ),
        BasisCommand::Check(a) => tools::check(
            &tools::CheckArgs {
                file: a.file.clone(),
                air: air(&a.air),
                amplitude: a.amplitude,
                json: a.json,
            },
            out,
        ),
        BasisCommand::Plot(a) => tools::plot(&tools::PlotArgs {
            file: a.file.clone(),
            air: air(&a.air),
            amplitude: a.amplitude,
            out: a.out.clone(),
        }),
    }
}
