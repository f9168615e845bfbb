//! `flyloop analyze closed-loop` at one schedule: the analysis and its text or JSON.

use super::*;

pub(super) fn multipliers_json(a: &ClosedLoopAnalysis) -> Vec<serde_json::Value> {
    a.modes
        .iter()
        .map(|m| {
            serde_json::json!({
                "modulus": m.modulus(),
                "argument": m.value.arg(),
                "re": m.value.re,
                "im": m.value.im,
                "per_wingbeat": m.modulus().powf(1.0 / a.period),
            })
        })
        .collect()
}

/// Runs `flyloop analyze closed-loop`.
pub fn run_closed_loop(args: &ClosedLoopOptions, out: &mut dyn Write) -> anyhow::Result<()> {
    let setup = sets_of(args)?;
    if let Some(s) = &args.sweep_ts {
        return sweep_ts(&setup, s, args, out);
    }
    if args.tune_gains {
        return tune_gains(&setup, args, out);
    }
    let t0 = std::time::Instant::now();
    let (lp, a, offset) = analyze_with_offset(&setup, args.max_period_wingbeats, args.fd_eps)?;
    let sched = SimSettings::from_table(setup.table(), &setup.base_dir)?.schedule;
    let crit = if args.critical_delay {
        Some(critical_delay(&setup, args)?)
    } else {
        None
    };
    let residual = a.orbit.residual.iter().fold(0.0f64, |m, r| m.max(r.abs()));
    let applied = applied_delay(&sched, lp.measurements_per_period());
    if applied.raised > 0 {
        bail!(
            "schedule.delay_wingbeats = {}: {} of the period's {} commands would act later than \
             asked ({} to {} wingbeats after sensing); the analysis refuses a delay it cannot fly",
            sched.delay_wb,
            applied.raised,
            lp.measurements_per_period(),
            applied.min_wb,
            applied.max_wb
        );
    }
    if args.json {
        let mut v = serde_json::json!({
            "sensing_interval_wingbeats": sched.sensing_interval_wb,
            "delay_wingbeats": sched.delay_wb,
            "applied_delay_wingbeats_min": applied.min_wb,
            "applied_delay_wingbeats_max": applied.max_wb,
            "period_wingbeats": lp.period_wingbeats(),
            "measurements_per_period": lp.measurements_per_period(),
            "state": a.names,
            "orbit": a.orbit.x,
            "orbit_residual": residual,
            "newton_iterations": a.orbit.iterations,
            "orbit_converged": a.orbit.converged,
            "multipliers": multipliers_json(&a),
            "max_modulus": a.max_modulus,
            "pitch_modes_max_modulus": pitch_modulus(&a),
            "steady_pitch_offset_deg": offset,
            "factor_per_wingbeat": a.factor_per_unit(),
            "e_folding_wingbeats": a.e_folding(),
            "stable": a.stable(),
            "wall_s": t0.elapsed().as_secs_f64(),
        });
        if let Some((c, trace)) = &crit {
            v["critical_delay_wingbeats"] = serde_json::json!(c);
            v["critical_delay_search"] = serde_json::json!(trace);
        }
        writeln!(out, "{}", serde_json::to_string_pretty(&v)?)?;
        return Ok(());
    }
    writeln!(
        out,
        "closed loop: Ts = {} wingbeat(s), Td = {} wingbeat(s): periodic over {} wingbeat(s), \
         {} measurement(s); every command acts {} after its sensing time",
        sched.sensing_interval_wb,
        sched.delay_wb,
        lp.period_wingbeats(),
        lp.measurements_per_period(),
        applied.describe()
    )?;
    writeln!(
        out,
        "orbit: Newton shooting, {} iteration(s), residual {residual:.1e}{}",
        a.orbit.iterations,
        if a.orbit.converged {
            ""
        } else {
            " (stalled above the target: a multiplier is near +1)"
        }
    )?;
    for (n, x) in a.names.iter().zip(&a.orbit.x) {
        writeln!(out, "  {n:<40} {x:+.6e}")?;
    }
    writeln!(
        out,
        "multipliers over the period (modulus, argument in degrees, per wingbeat):"
    )?;
    for m in &a.modes {
        writeln!(
            out,
            "  {:+.6} {:+.6}i   |mu| = {:.6}   arg = {:+8.2}   {:.6}/wingbeat",
            m.value.re,
            m.value.im,
            m.modulus(),
            m.value.arg().to_degrees(),
            m.modulus().powf(1.0 / a.period)
        )?;
    }
    let e = a.e_folding();
    writeln!(
        out,
        "largest modulus {:.6}: {} by {:.6} per wingbeat ({} in {:.1} wingbeats)",
        a.max_modulus,
        if a.stable() { "decays" } else { "grows" },
        a.factor_per_unit(),
        if a.stable() {
            "e-fold decay"
        } else {
            "e-folds"
        },
        e.abs()
    )?;
    writeln!(
        out,
        "largest modulus of the pitch modes (all but the heave mode): {:.6}",
        pitch_modulus(&a)
    )?;
    writeln!(
        out,
        "steady pitch offset (the orbit's mean pitch minus the uncontrolled hover orbit's): \
         {offset:+.3} degrees"
    )?;
    writeln!(out, "stable: {}", a.stable())?;
    if let Some((c, _)) = crit {
        match c {
            Some(c) if c >= args.max_delay_wingbeats => writeln!(
                out,
                "critical delay: stable at every delay up to {} wingbeats",
                args.max_delay_wingbeats
            )?,
            Some(c) => writeln!(out, "critical delay: {c:.4} wingbeats")?,
            None => writeln!(out, "critical delay: none (unstable at Td = 0)")?,
        }
    }
    Ok(())
}
