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

/// The largest modulus of each rotation's modes and of all modes (pitch, roll, yaw, all) at
/// delay `td`: all infinite when no orbit is found.
pub(super) fn axis_moduli_at(
    setup: &LoopSetup,
    td: f64,
    args: &ClosedLoopOptions,
) -> anyhow::Result<[f64; 4]> {
    axis_moduli_with(
        setup,
        &[("schedule.delay_wingbeats", format!("{td}"))],
        args.max_period_wingbeats,
        args.fd_eps,
    )
}

/// The largest modulus of each rotation's modes and of all modes (pitch, roll, yaw, all) of
/// `setup` with the dotted settings `sets` applied (a schedule, gains): all infinite when no
/// orbit is found (the loop is not steady there). `max_period_wingbeats` and `fd_eps` as in
/// [`FlyLoop::new`] and [`shooting`].
pub fn axis_moduli_with(
    setup: &LoopSetup,
    sets: &[(&str, String)],
    max_period_wingbeats: u64,
    fd_eps: f64,
) -> anyhow::Result<[f64; 4]> {
    let s = setup.with(sets)?;
    match FlyLoop::new(&s, max_period_wingbeats).and_then(|(lp, base)| {
        let a = analyze_loop(&lp, base, &shooting(fd_eps))?;
        Ok((lp, a))
    }) {
        Ok((lp, a)) => Ok(axis_moduli(&a, &mode_axes(&a, &lp.coordinate_axes()))),
        Err(e) if e.downcast_ref::<NoOrbit>().is_some() => Ok([f64::INFINITY; 4]),
        Err(e) => Err(e),
    }
}

/// The critical delay of every rotation (the delay at which the first of its modes leaves the
/// unit circle: pitch, roll, yaw) and of the whole loop, each by the scan and bisection of
/// [`critical_delay`] on its own largest modulus. One analysis per delay serves them all
/// (remembered by delay). `None`: unstable at Td = 0; the search's ceiling: stable up to it.
#[derive(Debug, Clone)]
pub struct AxisSearch {
    pub overall: Option<f64>,
    pub axes: [Option<f64>; 3],
    /// For an axis unstable at Td = 0: the first delay of the scan at which it is stable, if
    /// any, and its critical delay from there (the scan and bisection again, from that delay
    /// up): the window of delays the axis tolerates.
    pub windows: [Option<(f64, f64)>; 3],
    /// (Td, [pitch, roll, yaw, all]) evaluated, in delay order.
    pub trace: Vec<(f64, [f64; 4])>,
}

impl AxisSearch {
    /// The rotation whose critical delay is the smallest (the one that sets the bound), and
    /// by how much it is below the next one's (infinite when no other axis loses stability
    /// within the search); an axis unstable at Td = 0 counts as a critical delay of 0. `None`
    /// when none loses stability within the search.
    pub fn bound(&self, ceiling: f64) -> Option<(Axis, f64)> {
        let c = |x: Option<f64>| x.map(|v| if v >= ceiling { f64::INFINITY } else { v });
        let mut v: Vec<(f64, Axis)> = self
            .axes
            .iter()
            .zip(Axis::ROTATIONS)
            .map(|(d, a)| (c(*d).unwrap_or(0.0), a))
            .collect();
        // A stable sort: on a tie the first of pitch, roll, yaw.
        v.sort_by(|x, y| x.0.total_cmp(&y.0));
        if v[0].0.is_infinite() {
            return None;
        }
        Some((v[0].1, v[1].0 - v[0].0))
    }
}

pub fn axis_critical_delays(
    setup: &LoopSetup,
    args: &ClosedLoopOptions,
) -> anyhow::Result<AxisSearch> {
    use std::collections::BTreeMap;
    let mut memo: BTreeMap<u64, [f64; 4]> = BTreeMap::new();
    let mut eval = |td: f64, k: usize| -> anyhow::Result<f64> {
        if let Some(v) = memo.get(&td.to_bits()) {
            return Ok(v[k]);
        }
        let v = axis_moduli_at(setup, td, args)?;
        memo.insert(td.to_bits(), v);
        Ok(v[k])
    };
    let hi = args.max_delay_wingbeats;
    let n = (hi / args.delay_scan_step).round().max(1.0) as usize;
    let search = |eval: &mut dyn FnMut(f64, usize) -> anyhow::Result<f64>,
                  k: usize,
                  from: f64|
     -> anyhow::Result<Option<f64>> {
        sim::analysis::closed_loop::critical_value(
            from,
            hi,
            args.delay_scan_step,
            args.delay_tolerance,
            &mut |td| eval(td, k),
            &mut Vec::new(),
        )
    };
    let overall = search(&mut eval, 3, 0.0)?;
    let axes = [
        search(&mut eval, 0, 0.0)?,
        search(&mut eval, 1, 0.0)?,
        search(&mut eval, 2, 0.0)?,
    ];
    let mut windows = [None; 3];
    for k in 0..3 {
        if axes[k].is_some() {
            continue;
        }
        // The same grid as the scan's, from the first point after 0.
        for i in 1..n {
            let td = hi * i as f64 / n as f64;
            if eval(td, k)? < 1.0 {
                if let Some(c) = search(&mut eval, k, td)? {
                    windows[k] = Some((td, c));
                }
                break;
            }
        }
    }
    let mut trace: Vec<(f64, [f64; 4])> = memo
        .into_iter()
        .map(|(b, v)| (f64::from_bits(b), v))
        .collect();
    trace.sort_by(|x, y| x.0.total_cmp(&y.0));
    Ok(AxisSearch {
        overall,
        axes,
        windows,
        trace,
    })
}
