//! `flyloop b1-chain`: the haltere-to-wing-hinge reflex, wingbeat by wingbeat
//! (`studies::b1_chain`): its arguments.

use clap::Args;
use std::path::PathBuf;
use studies::b1_chain::{B1ChainOptions, DEFAULT_PROBE_RATE_RAD_S};

// The arguments of `flyloop b1-chain` (no doc comment: the subcommand's help is its variant's).
#[derive(Debug, Args)]
pub struct B1ChainArgs {
    /// Scenario file (default: the embedded default).
    pub scenario: Option<PathBuf>,
    /// Overrides, as for `flyloop run`.
    #[arg(long = "set")]
    pub sets: Vec<String>,
    /// Print every wingbeat's row (default: every 10th).
    #[arg(long)]
    pub every: Option<u64>,
    /// Average the MNb1 spike phases over the wingbeats from this one on and print them.
    #[arg(long)]
    pub calibrate_from: Option<u64>,
    /// Where the twin writes its run directory (default: a folder under the system's temp dir).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Measure the chain as linear transformations: each stage's gain from its own small input,
    /// their product, and the loop gain end to end (from steady hover; see `b1_gains`).
    #[arg(long)]
    pub stage_gains: bool,
    /// With `--stage-gains`: the nose-up body rate the chain is probed with, rad/s (the
    /// other stages' inputs follow from it; every gain is also measured at half of it).
    #[arg(long, default_value_t = DEFAULT_PROBE_RATE_RAD_S)]
    pub rate_rad_s: f64,
    /// With `--stage-gains`: print JSON.
    #[arg(long)]
    pub json: bool,
    /// With `--stage-gains`: the body axis: `pitch` (the pitch-only `b1-reflex-pitch`), `roll`
    /// or `yaw` (the three-axis `b1-reflex`, a sum over its two pathways and their wing modes).
    #[arg(long, default_value = "pitch", value_parser = ["pitch", "roll", "yaw"])]
    pub axis: String,
    /// The output folder of the MNb1 silencing sweep (`flyloop sweep
    /// scenarios/mnb1-silencing.toml`): print its per-group table (nothing is flown).
    #[arg(long)]
    pub study: Option<PathBuf>,
    /// With `--study`: write its figures (PNG and SVG) into this folder.
    #[arg(long, requires = "study")]
    pub figures: Option<PathBuf>,
    /// With `--study`: the open-loop e-folding time to print beside it, wingbeats (`flyloop
    /// analyze averaged` reports it).
    #[arg(long, requires = "study")]
    pub e_fold_wingbeats: Option<f64>,
}

impl B1ChainArgs {
    /// The library's options (the same fields).
    pub fn options(&self) -> B1ChainOptions {
        B1ChainOptions {
            scenario: self.scenario.clone(),
            sets: self.sets.clone(),
            every: self.every,
            calibrate_from: self.calibrate_from,
            out: self.out.clone(),
            stage_gains: self.stage_gains,
            rate_rad_s: self.rate_rad_s,
            json: self.json,
            axis: self.axis.clone(),
            study: self.study.clone(),
            figures: self.figures.clone(),
            e_fold_wingbeats: self.e_fold_wingbeats,
        }
    }
}

pub fn run(a: &B1ChainArgs) -> anyhow::Result<()> {
    studies::b1_chain::run(&a.options(), &mut std::io::stdout().lock())
}
