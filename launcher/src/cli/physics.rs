//! `flyloop tethered`, `flyloop trim` and `flyloop bench physics`: the arguments; the work and
//! its printing are [`studies::physics`].

use super::flags::{load_fly, FlyAirArgs};
use clap::Args;
use std::path::PathBuf;
use studies::bounds::whole;
use studies::physics;

/// Arguments of `flyloop tethered`.
#[derive(Debug, Clone, Args)]
pub struct TetheredArgs {
    #[command(flatten)]
    pub setup: FlyAirArgs,
    /// Kinematics file (as written by `flyloop trim`); default: the preset's own.
    #[arg(long)]
    pub kinematics: Option<PathBuf>,
    /// Body pitch (long axis above the horizontal), deg; default: the kinematics file's hover
    /// pitch, else the stroke plane level.
    #[arg(long, allow_hyphen_values = true)]
    pub body_pitch_deg: Option<f64>,
    /// Wingbeats in the time series (the held body's forces repeat every wingbeat).
    #[arg(long, default_value_t = 1)]
    pub wingbeats: u32,
    /// Samples per wingbeat.
    #[arg(long, default_value_t = 200)]
    pub samples_per_wingbeat: u32,
    /// Write the per-sample time series to this CSV file.
    #[arg(long)]
    pub series: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `flyloop trim`.
#[derive(Debug, Clone, Args)]
pub struct TrimArgs {
    #[command(flatten)]
    pub setup: FlyAirArgs,
    /// Write the trimmed kinematics to this file (loadable with `--kinematics`); default stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `flyloop bench physics`.
#[derive(Debug, Clone, Args)]
pub struct BenchPhysicsArgs {
    #[arg(long)]
    pub json: bool,
    /// Wingbeats to time.
    #[arg(long, default_value_t = 2000, value_parser = whole(1, 10_000_000).parser::<u32>())]
    pub wingbeats: u32,
    /// Another `flyloop` executable (say a build of an earlier commit) to measure beside this
    /// one: both run `bench physics` as child processes, alternately, and the ratio of their
    /// rates is compared with the 1.3 target.
    #[arg(long)]
    pub baseline: Option<PathBuf>,
    /// Rounds of the side-by-side measurement (each runs both executables once, the order
    /// swapped every round).
    #[arg(long, default_value_t = 6, value_parser = whole(1, 1000).parser::<u32>())]
    pub rounds: u32,
}

fn fly_air(setup: &FlyAirArgs) -> anyhow::Result<physics::FlyAir> {
    Ok(physics::FlyAir {
        fly: load_fly(&setup.fly)?,
        aero: setup.air.options()?,
        aero_name: setup.air.aero.clone(),
        terms: setup.air.terms.clone(),
    })
}

pub fn run_tethered(a: &TetheredArgs) -> anyhow::Result<()> {
    let opts = physics::Tethered {
        setup: fly_air(&a.setup)?,
        kinematics: a.kinematics.clone(),
        body_pitch_deg: a.body_pitch_deg,
        wingbeats: a.wingbeats,
        samples_per_wingbeat: a.samples_per_wingbeat,
        series: a.series.clone(),
        json: a.json,
    };
    physics::tethered(&opts, &mut std::io::stdout().lock())
}

pub fn run_trim(a: &TrimArgs) -> anyhow::Result<()> {
    let opts = physics::Trim {
        setup: fly_air(&a.setup)?,
        out: a.out.clone(),
        json: a.json,
    };
    physics::trim(&opts, &mut std::io::stdout().lock())
}

pub fn run_bench_physics(a: &BenchPhysicsArgs) -> anyhow::Result<()> {
    let opts = physics::BenchPhysics {
        json: a.json,
        wingbeats: a.wingbeats,
        baseline: a.baseline.clone(),
        rounds: a.rounds,
    };
    physics::bench_physics(&opts, &mut std::io::stdout().lock())
}
