//! Gain tuning by rule (`--tune-gains`).

use super::*;

/// One point of the gain rule: the pitch modes' largest modulus and the steady pitch offset
/// (both infinite where no orbit is found).
#[derive(Debug, Clone, Copy)]
pub struct GainPoint {
    pub k_theta: f64,
    pub k_omega: f64,
    pub pitch_modulus: f64,
    pub offset_deg: f64,
}

impl GainPoint {
    /// Inside the rule's constraint: an orbit exists and its steady pitch offset is at most
    /// `max_offset_deg` in size.
    pub fn feasible(&self, max_offset_deg: f64) -> bool {
        self.pitch_modulus.is_finite() && self.offset_deg.abs() <= max_offset_deg
    }
}

/// The gain rule's two numbers at (K_THETA, K_OMEGA) for `setup`'s schedule.
pub fn gain_point(
    setup: &LoopSetup,
    k_theta: f64,
    k_omega: f64,
    max_period_wb: u64,
    fd_eps: f64,
) -> GainPoint {
    let eval = || -> anyhow::Result<(f64, f64)> {
        let s = setup.with(&[
            ("circuit.params.K_THETA", format!("{k_theta:?}")),
            ("circuit.params.K_OMEGA", format!("{k_omega:?}")),
        ])?;
        let (_, a, offset) = analyze_with_offset(&s, max_period_wb, fd_eps)?;
        Ok((pitch_modulus(&a), offset))
    };
    let (pitch_modulus, offset_deg) = eval().unwrap_or((f64::INFINITY, f64::INFINITY));
    GainPoint {
        k_theta,
        k_omega,
        pitch_modulus,
        offset_deg,
    }
}

/// The rule's choice among `points`: the smallest pitch-mode modulus among the feasible ones
/// (the first in grid order on a tie).
pub fn best_gain_point(points: &[GainPoint], max_offset_deg: f64) -> Option<GainPoint> {
    points
        .iter()
        .filter(|p| p.feasible(max_offset_deg))
        .fold(None, |best: Option<GainPoint>, p| match best {
            Some(b) if b.pitch_modulus <= p.pitch_modulus => Some(b),
            _ => Some(*p),
        })
}

pub(super) fn tune_gains(
    setup: &LoopSetup,
    args: &ClosedLoopOptions,
    out: &mut dyn Write,
) -> anyhow::Result<()> {
    let kt = grid(&args.k_theta, "--k-theta")?;
    let kw = grid(&args.k_omega, "--k-omega")?;
    let bound = args.max_offset_deg;
    if !(bound.is_finite() && bound > 0.0) {
        bail!("--max-offset-deg {bound}: want a positive number of degrees");
    }
    let eval = |&(a, b): &(f64, f64)| -> GainPoint {
        gain_point(setup, a, b, args.max_period_wingbeats, args.fd_eps)
    };
    let coarse: Vec<(f64, f64)> = kt
        .iter()
        .flat_map(|a| kw.iter().map(move |b| (*a, *b)))
        .collect();
    let cp = parallel(&coarse, jobs(args), &eval);
    let Some(b0) = best_gain_point(&cp, bound) else {
        bail!(
            "--tune-gains: no gains of the grid (K_THETA {}, K_OMEGA {}) hold the steady pitch \
             offset within {bound} degrees",
            args.k_theta,
            args.k_omega
        );
    };
    let st = |g: &[f64]| if g.len() > 1 { g[1] - g[0] } else { 0.0 };
    let (dt, dw) = (st(&kt), st(&kw));
    let fine: Vec<(f64, f64)> = (-10..=10)
        .flat_map(|i| {
            (-10..=10).map(move |j| {
                let r = |x: f64| (x * 1e12).round() / 1e12;
                (
                    r(b0.k_theta + i as f64 * dt / 10.0),
                    r(b0.k_omega + j as f64 * dw / 10.0),
                )
            })
        })
        .collect();
    let fp = parallel(&fine, jobs(args), &eval);
    let b1 = best_gain_point(&fp, bound).unwrap_or(b0);
    let sched = SimSettings::from_table(setup.table(), &setup.base_dir)?.schedule;
    let per_wb = |m: f64| {
        m.powf(
            1.0 / rational(sched.sensing_interval_wb, MAX_DENOMINATOR)
                .map(|p| p.0 as f64)
                .unwrap_or(1.0),
        )
    };
    if args.json {
        let pt = |p: &GainPoint| {
            serde_json::json!([p.k_theta, p.k_omega, p.pitch_modulus, p.offset_deg])
        };
        writeln!(
            out,
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "rule": format!("minimise the largest modulus of the pitch modes' closed-loop multipliers (every mode but the heave mode, whose eigenvector is largest in the vertical velocity) among the gains whose controlled orbit's steady pitch offset is at most {bound} degrees in size, over the coarse grid, then over a grid ten times finer within one coarse step of the best"),
                "sensing_interval_wingbeats": sched.sensing_interval_wb,
                "delay_wingbeats": sched.delay_wb,
                "max_offset_deg": bound,
                "coarse": {"K_THETA": b0.k_theta, "K_OMEGA": b0.k_omega, "pitch_modes_max_modulus": b0.pitch_modulus, "steady_pitch_offset_deg": b0.offset_deg, "points": coarse.len()},
                "K_THETA": b1.k_theta, "K_OMEGA": b1.k_omega, "pitch_modes_max_modulus": b1.pitch_modulus,
                "steady_pitch_offset_deg": b1.offset_deg,
                "factor_per_wingbeat": per_wb(b1.pitch_modulus),
                "grid_columns": ["K_THETA", "K_OMEGA", "pitch_modes_max_modulus", "steady_pitch_offset_deg"],
                "grid": cp.iter().map(pt).collect::<Vec<_>>(),
                "fine_grid": fp.iter().map(pt).collect::<Vec<_>>(),
            }))?
        )?;
    } else {
        writeln!(out,
            "gains minimising the largest pitch-mode multiplier (all but the heave mode) at Ts = {}, Td = {}, with the steady pitch offset at most {bound} degrees (grid K_THETA {}, K_OMEGA {}, {} points, then 441 points ten times finer around the best):",
            sched.sensing_interval_wb, sched.delay_wb, args.k_theta, args.k_omega, coarse.len()
        )?;
        for (what, b) in [("coarse", b0), ("fine", b1)] {
            writeln!(out,
                "  {what:<7} K_THETA = {:?}, K_OMEGA = {:?}: max |mu| = {:.6} ({:.6} per wingbeat), steady pitch offset {:+.3} degrees",
                b.k_theta,
                b.k_omega,
                b.pitch_modulus,
                per_wb(b.pitch_modulus),
                b.offset_deg
            )?;
        }
    }
    Ok(())
}
