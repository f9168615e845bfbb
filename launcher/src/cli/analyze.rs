//! `flyloop analyze averaged | floquet | closed-loop`: the arguments; the analyses and their
//! printing are [`studies::stability`] and [`studies::closed_loop`].

use super::flags::{load_fly, FlyAirArgs};
use clap::{Args, Subcommand};
use std::path::PathBuf;
use studies::bounds::{above, number, whole};

/// The fastest vertical flight the analyses take, m/s (an assumption: well past what a fruit
/// fly flies, so that only nonsense is refused).
const MAX_SPEED: f64 = 10.0;
use studies::stability;

/// The analyses.
#[derive(Debug, Subcommand)]
pub enum AnalyzeCommand {
    /// The wingbeat-averaged longitudinal model linearized about hover (or steady vertical
    /// flight): eigenvalues, modes, growth time.
    Averaged(AveragedArgs),
    /// Floquet multipliers of the periodic orbit of the full simulation; with several vertical
    /// speeds, the stability diagram.
    Floquet(FloquetArgs),
    /// Floquet multipliers of the controlled loop (sim, sensors, circuit; sampled every Ts,
    /// acting Td later) over its period; the critical delay; its sweep over Ts; gains by rule.
    ClosedLoop(studies::closed_loop::ClosedLoopArgs),
}

/// Options shared by both analyses.
#[derive(Debug, Clone, Args)]
pub struct FlightArgs {
    #[command(flatten)]
    pub setup: FlyAirArgs,
    /// Use the hover trim at every vertical speed instead of trimming for each.
    #[arg(long)]
    pub hover_trim: bool,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `flyloop analyze averaged`.
#[derive(Debug, Clone, Args)]
pub struct AveragedArgs {
    #[command(flatten)]
    pub flight: FlightArgs,
    /// Vertical speed of the equilibrium, m/s (positive up).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true, value_parser = number(-MAX_SPEED, MAX_SPEED).parser::<f64>())]
    pub vertical_speed_m_s: f64,
    /// Samples per wingbeat of the averages.
    #[arg(long, value_parser = whole(4, 100_000).parser::<u32>())]
    pub samples_per_wingbeat: Option<u32>,
    /// Scale of the difference steps of the derivatives (1: 1e-4 m/s, 1e-5 rad, 0.01 rad/s).
    #[arg(long, value_parser = above(0.0, 1000.0).parser::<f64>())]
    pub step_scale: Option<f64>,
}

/// Arguments of `flyloop analyze floquet`.
#[derive(Debug, Clone, Args)]
pub struct FloquetArgs {
    #[command(flatten)]
    pub flight: FlightArgs,
    /// Vertical speed(s), m/s (positive up); several make a sweep and its diagram.
    #[arg(long, num_args = 1.., default_values_t = [0.0], allow_negative_numbers = true, value_parser = number(-MAX_SPEED, MAX_SPEED).parser::<f64>())]
    pub vertical_speed_m_s: Vec<f64>,
    /// A sweep FROM:TO:STEP of vertical speeds, m/s (instead of listing them).
    #[arg(long, allow_hyphen_values = true)]
    pub sweep: Option<String>,
    /// Wingbeats q per application of the return map.
    #[arg(long, default_value_t = 1, value_parser = whole(1, 1000).parser::<u32>())]
    pub wingbeats_per_period: u32,
    /// State of the return map: longitudinal (4) or full (8: with roll, yaw rate and sideslip).
    #[arg(long, default_value = "longitudinal")]
    pub state: String,
    /// RK4 steps per wingbeat.
    #[arg(long, default_value_t = 100, value_parser = whole(4, 100_000).parser::<u32>())]
    pub steps_per_wingbeat: u32,
    /// Blade elements per wing.
    #[arg(long, default_value_t = 10, value_parser = whole(1, 1000).parser::<u32>())]
    pub blades_per_wing: u32,
    /// Relative finite-difference step of the monodromy matrix.
    #[arg(long, default_value_t = 1e-5, value_parser = above(0.0, 0.1).parser::<f64>())]
    pub fd_eps: f64,
    /// Print the multipliers' convergence as the difference step and the integration step
    /// shrink.
    #[arg(long)]
    pub convergence: bool,
    /// Also fly the open-loop hover with a 1 degree pitch-up start for this many wingbeats,
    /// in-process, and compare its growth with the multipliers' (first speed only).
    #[arg(long, value_parser = whole(1, 100_000).parser::<u32>())]
    pub open_loop_check: Option<u32>,
    /// Stem of the stability diagram (`.png`, `.svg`, and `.csv` with the data it draws), written for several speeds.
    #[arg(long, default_value = "runs/analysis/stability-vertical")]
    pub plot: PathBuf,
}

pub fn run(cmd: &AnalyzeCommand) -> anyhow::Result<()> {
    let out = &mut std::io::stdout().lock();
    match cmd {
        AnalyzeCommand::Averaged(a) => stability::averaged(
            &stability::Averaged {
                flight: flight(&a.flight)?,
                vertical_speed_m_s: a.vertical_speed_m_s,
                samples_per_wingbeat: a.samples_per_wingbeat,
                step_scale: a.step_scale,
            },
            out,
        ),
        AnalyzeCommand::Floquet(a) => stability::floquet(
            &stability::Floquet {
                flight: flight(&a.flight)?,
                vertical_speed_m_s: a.vertical_speed_m_s.clone(),
                sweep: a.sweep.clone(),
                wingbeats_per_period: a.wingbeats_per_period,
                state: a.state.clone(),
                steps_per_wingbeat: a.steps_per_wingbeat,
                blades_per_wing: a.blades_per_wing,
                fd_eps: a.fd_eps,
                convergence: a.convergence,
                open_loop_check: a.open_loop_check,
                plot: a.plot.clone(),
            },
            out,
        ),
        AnalyzeCommand::ClosedLoop(a) => studies::closed_loop::run_closed_loop(a),
    }
}

fn flight(f: &FlightArgs) -> anyhow::Result<stability::Flight> {
    Ok(stability::Flight {
        fly: load_fly(&f.setup.fly)?,
        aero: f.setup.air.options()?,
        hover_trim: f.hover_trim,
        json: f.json,
    })
}
