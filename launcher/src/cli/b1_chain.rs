//! `flyloop b1-chain`: the haltere-to-wing-hinge reflex, wingbeat by wingbeat
//! (`studies::b1_chain`).

pub use studies::b1_chain::B1ChainArgs;

pub fn run(a: &B1ChainArgs) -> anyhow::Result<()> {
    studies::b1_chain::run(a)
}
