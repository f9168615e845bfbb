//! The critical delay: the largest stable Td for one Ts (scan, then bisection).

use super::*;

/// The largest multiplier's modulus at delay `td` (infinite when no orbit is found: the loop
/// is not steady there).
pub(super) fn modulus_at(
    setup: &LoopSetup,
    td: f64,
    args: &ClosedLoopOptions,
) -> anyhow::Result<f64> {
    let s = setup.with(&[("schedule.delay_wingbeats", format!("{td}"))])?;
    match analyze(&s, args.max_period_wingbeats, args.fd_eps) {
        Ok((_, a)) => Ok(a.max_modulus),
        Err(e) if e.downcast_ref::<NoOrbit>().is_some() => Ok(f64::INFINITY),
        Err(e) => Err(e),
    }
}

/// A critical delay (`None`: unstable at Td = 0) and the (Td, max |mu|) evaluated on the way.
pub(super) type Search = (Option<f64>, Vec<(f64, f64)>);

/// The critical delay for the setup's Ts: `None` when unstable at Td = 0.
pub(super) fn critical_delay(
    setup: &LoopSetup,
    args: &ClosedLoopOptions,
) -> anyhow::Result<Search> {
    let mut trace = Vec::new();
    let c = sim::analysis::closed_loop::critical_value(
        0.0,
        args.max_delay_wingbeats,
        args.delay_scan_step,
        args.delay_tolerance,
        &mut |td| modulus_at(setup, td, args),
        &mut trace,
    )?;
    Ok((c, trace))
}
