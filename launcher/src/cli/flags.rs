//! Flag groups that several commands share, each defined once.

use clap::Args;
use sim::AeroOptions;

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
        studies::physics::air_options(&self.aero, &self.terms)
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

pub use studies::physics::load_fly;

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
