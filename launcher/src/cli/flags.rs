//! Flag groups that several commands share, each defined once.

use anyhow::Context;
use clap::Args;
use sim::{AeroOptions, CoefficientSet, Fly, FlySpec};

/// The air: `--aero` (translational coefficients) and `--terms` (aerodynamic terms).
#[derive(Debug, Clone, Args)]
pub struct AirArgs {
    /// Translational coefficients: dickinson1999 or plate.
    #[arg(long, default_value = "dickinson1999")]
    pub aero: String,
    /// Aerodynamic terms, comma-separated: translational, rotational, added-mass.
    #[arg(long, default_value = "translational,rotational,added-mass")]
    pub terms: String,
}

impl AirArgs {
    /// The aerodynamic options these flags name.
    pub fn options(&self) -> anyhow::Result<AeroOptions> {
        let coefficients = CoefficientSet::parse(&self.aero)
            .with_context(|| format!("--aero {}: allowed dickinson1999 or plate", self.aero))?;
        AeroOptions {
            coefficients,
            ..Default::default()
        }
        .with_terms(&self.terms)
        .map_err(|e| anyhow::anyhow!("--terms: {e}"))
    }
}

/// A fly and its air: `--fly` (default cornell), `--aero`, `--terms`.
#[derive(Debug, Clone, Args)]
pub struct FlyAirArgs {
    /// Fly preset name (cornell, flybody, beatus-flysim) or a preset file.
    #[arg(long, default_value = "cornell")]
    pub fly: String,
    #[command(flatten)]
    pub air: AirArgs,
}

/// Loads a fly preset by name or file.
pub fn load_fly(name: &str) -> anyhow::Result<Fly> {
    let spec = FlySpec::parse(name);
    spec.load()
        .with_context(|| format!("loading fly {}", spec.label()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        f: FlyAirArgs,
    }

    #[test]
    fn defaults_are_the_cornell_fly_in_dickinson_air_with_every_term() {
        let c = Cli::try_parse_from(["x"]).unwrap();
        assert_eq!(c.f.fly, "cornell");
        assert_eq!(c.f.air.options().unwrap(), AeroOptions::default());
    }

    #[test]
    fn a_bad_aero_or_term_is_refused_naming_the_flag() {
        let c = Cli::try_parse_from(["x", "--aero", "wind"]).unwrap();
        let e = format!("{:#}", c.f.air.options().unwrap_err());
        assert!(
            e.contains("--aero wind: allowed dickinson1999 or plate"),
            "{e}"
        );
        let c = Cli::try_parse_from(["x", "--terms", "translational,drag"]).unwrap();
        let e = format!("{:#}", c.f.air.options().unwrap_err());
        assert!(e.starts_with("--terms: "), "{e}");
    }
}
