//! The critical delay against Ts (`--sweep-ts`), and its agreement with flights.

use super::*;

/// One row of the sweep.
pub(super) struct SweepRow {
    ts: f64,
    /// (Td, max |mu|, flight settles) at the agreement delays.
    checks: Vec<(f64, f64, bool)>,
    period: Option<u64>,
    critical: Result<Option<f64>, String>,
    modulus_td0: Option<f64>,
    /// The per-axis search, for a loop over the full state.
    axes: Option<AxisSearch>,
    evaluations: usize,
    wall_s: f64,
}

/// The row of one sensing interval: its critical delay and, at the agreement delays, the
/// linear verdict beside a flight's.
pub(super) fn sweep_row(
    setup: &LoopSetup,
    ts: f64,
    agreement: Option<&[f64]>,
    args: &ClosedLoopOptions,
) -> SweepRow {
    let t = std::time::Instant::now();
    let run = || -> anyhow::Result<(u64, Search, Option<AxisSearch>)> {
        let s = setup.with(&[("schedule.sensing_interval_wingbeats", format!("{ts}"))])?;
        let (lp, _) = FlyLoop::new(&s, args.max_period_wingbeats)?;
        // The loop's period: the schedule's, or a multiple of it for the sensors' own clock.
        let period = lp.period_wingbeats();
        if lp.coordinates() == BodyCoordinates::Full {
            let a = axis_critical_delays(&s, args)?;
            let trace = a.trace.iter().map(|(d, v)| (*d, v[3])).collect();
            return Ok((period, (a.overall, trace), Some(a)));
        }
        Ok((period, critical_delay(&s, args)?, None))
    };
    let checks = |p: u64| -> Vec<(f64, f64, bool)> {
        let Some(d) = agreement else {
            return Vec::new();
        };
        d.iter()
            .filter_map(|&td| {
                let s = setup
                    .with(&[
                        ("schedule.sensing_interval_wingbeats", format!("{ts}")),
                        ("schedule.delay_wingbeats", format!("{td}")),
                    ])
                    .ok()?;
                let m = modulus_at(&s, td, args).ok()?;
                let f = fly_pitch(&s, 5.0, args.flight_wingbeats).ok()?;
                Some((td, m, flight_decays(&f, p as usize)))
            })
            .collect()
    };
    match run() {
        Ok((p, (c, trace), axes)) => SweepRow {
            checks: checks(p),
            ts,
            period: Some(p),
            critical: Ok(c),
            modulus_td0: trace.first().map(|t| t.1),
            axes,
            evaluations: trace.len(),
            wall_s: t.elapsed().as_secs_f64(),
        },
        Err(e) => SweepRow {
            checks: Vec::new(),
            ts,
            period: None,
            critical: Err(format!("{e:#}")),
            modulus_td0: None,
            axes: None,
            evaluations: 0,
            wall_s: t.elapsed().as_secs_f64(),
        },
    }
}

/// `agreement.csv`: at each (Ts, Td) checked, the linear verdict against a flight's, and the
/// share that agree away from the critical delay.
pub(super) fn write_agreement(rows: &[SweepRow], args: &ClosedLoopOptions) -> anyhow::Result<()> {
    use std::fmt::Write as _;
    let mut a = String::from(
        "Ts_wingbeats,Td_wingbeats,max_modulus,linear_stable,flight_settles,distance_to_critical_delay,away,agree\n",
    );
    let (mut n_away, mut n_agree, mut n_all, mut n_all_agree) = (0, 0, 0, 0);
    for r in rows {
        for &(td, m, settles) in &r.checks {
            let dist = match r.critical {
                Ok(Some(c)) if c < args.max_delay_wingbeats => (td - c).abs(),
                _ => f64::INFINITY,
            };
            let away = dist > 1.0 / 16.0;
            let agree = (m < 1.0) == settles;
            n_all += 1;
            n_all_agree += agree as usize;
            if away {
                n_away += 1;
                n_agree += agree as usize;
            }
            writeln!(
                a,
                "{:?},{td:?},{m:?},{},{},{dist:?},{},{}",
                r.ts,
                (m < 1.0) as u8,
                settles as u8,
                away as u8,
                agree as u8
            )?;
        }
    }
    let p = args.out.join("agreement.csv");
    std::fs::write(&p, a).with_context(|| format!("cannot write {}", p.display()))?;
    eprintln!(
        "agreement with {}-wingbeat flights from 5 degrees: {n_agree} of {n_away} points more \
         than 1/16 wingbeat from the critical delay ({:.1} %), {n_all_agree} of {n_all} in all; {}",
        args.flight_wingbeats,
        100.0 * n_agree as f64 / n_away.max(1) as f64,
        p.display()
    );
    Ok(())
}

pub(super) fn sweep_ts(
    setup: &LoopSetup,
    spec: &str,
    args: &ClosedLoopOptions,
    out: &mut dyn Write,
) -> anyhow::Result<()> {
    let values = grid(spec, "--sweep-ts")?;
    let agreement = match &args.agreement_delays {
        Some(d) => Some(grid(d, "--agreement-delays")?),
        None => None,
    };
    let t0 = std::time::Instant::now();
    let rows = parallel(&values, jobs(args), &|&ts: &f64| {
        sweep_row(setup, ts, agreement.as_deref(), args)
    });
    let wall = t0.elapsed().as_secs_f64();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let csv_path = args.out.join("critical-delay.csv");
    // The per-axis columns only for loops over the full state: a longitudinal sweep's table
    // keeps the columns it always had.
    let per_axis = rows.iter().any(|r| r.axes.is_some());
    let mut csv = String::from(
        "Ts_wingbeats,period_wingbeats,critical_delay_wingbeats,stable_at_max_delay,max_modulus_td0,evaluations,wall_s,error",
    );
    if per_axis {
        csv.push_str(",critical_delay_pitch_wingbeats,critical_delay_roll_wingbeats,critical_delay_yaw_wingbeats,bound_axis,bound_margin_wingbeats,max_modulus_td0_pitch,max_modulus_td0_roll,max_modulus_td0_yaw,stable_from_pitch_wingbeats,stable_from_roll_wingbeats,stable_from_yaw_wingbeats,window_critical_delay_pitch_wingbeats,window_critical_delay_roll_wingbeats,window_critical_delay_yaw_wingbeats");
    }
    csv.push('\n');
    use std::fmt::Write as _;
    for r in &rows {
        let (c, all, err) = match &r.critical {
            Ok(Some(c)) => (
                format!("{c:?}"),
                (*c >= args.max_delay_wingbeats) as u8,
                String::new(),
            ),
            Ok(None) => (String::new(), 0, String::new()),
            Err(e) => (String::new(), 0, e.replace(['\n', ','], " ")),
        };
        write!(
            csv,
            "{:?},{},{},{},{},{},{:.3},{}",
            r.ts,
            r.period.map(|p| p.to_string()).unwrap_or_default(),
            c,
            all,
            r.modulus_td0.map(|m| format!("{m:?}")).unwrap_or_default(),
            r.evaluations,
            r.wall_s,
            err
        )?;
        if per_axis {
            match &r.axes {
                Some(a) => {
                    let d = |x: Option<f64>| x.map(|v| format!("{v:?}")).unwrap_or_default();
                    let (axis, margin) = match a.bound(args.max_delay_wingbeats) {
                        Some((ax, m)) => (
                            ax.name().to_string(),
                            if m.is_finite() {
                                format!("{m:?}")
                            } else {
                                String::new()
                            },
                        ),
                        None => (String::new(), String::new()),
                    };
                    let td0 = a.trace.first().map(|t| t.1);
                    let m = |k: usize| td0.map(|v| format!("{:?}", v[k])).unwrap_or_default();
                    write!(
                        csv,
                        ",{},{},{},{axis},{margin},{},{},{}",
                        d(a.axes[0]),
                        d(a.axes[1]),
                        d(a.axes[2]),
                        m(0),
                        m(1),
                        m(2)
                    )?;
                    for j in [0, 1] {
                        for w in &a.windows {
                            let v = w.map(|w| if j == 0 { w.0 } else { w.1 });
                            write!(csv, ",{}", d(v))?;
                        }
                    }
                }
                None => csv.push_str(",,,,,,,,,,,,,,"),
            }
        }
        csv.push('\n');
    }
    std::fs::write(&csv_path, &csv)
        .with_context(|| format!("cannot write {}", csv_path.display()))?;
    let points: Vec<(f64, f64)> = rows
        .iter()
        .filter_map(|r| match r.critical {
            Ok(Some(c)) => Some((r.ts, c)),
            Ok(None) => Some((r.ts, 0.0)),
            Err(_) => None,
        })
        .collect();
    let mut lines = vec![flight::plot::Line {
        label: "critical delay".into(),
        points,
    }];
    if per_axis {
        for (k, axis) in Axis::ROTATIONS.iter().enumerate() {
            lines.push(flight::plot::Line {
                label: format!("{} modes", axis.name()),
                points: rows
                    .iter()
                    .filter_map(|r| {
                        let a = r.axes.as_ref()?;
                        Some((r.ts, a.axes[k].unwrap_or(0.0)))
                    })
                    .collect(),
            });
        }
    }
    let stem = args.out.join("critical-delay");
    flight::plot::figure(
        &stem,
        "Critical delay of the closed loop (Floquet multipliers), 0 where unstable at every delay",
        "sensing interval Ts, wingbeats",
        &[flight::plot::Panel {
            y_label: "largest stable delay Td, wingbeats".into(),
            lines,
            faint: Vec::new(),
            levels: Vec::new(),
        }],
    )?;
    if agreement.is_some() {
        write_agreement(&rows, args)?;
    }
    let failed = rows.iter().filter(|r| r.critical.is_err()).count();
    eprintln!(
        "closed-loop sweep: {} sensing intervals in {wall:.1} s on {} thread(s); {failed} failed; {} and {}.png/.svg",
        rows.len(),
        jobs(args),
        csv_path.display(),
        stem.display()
    );
    if args.json {
        writeln!(
            out,
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "wall_s": wall,
                "threads": jobs(args),
                "csv": csv_path,
                "rows": rows.iter().map(|r| serde_json::json!({
                    "Ts_wingbeats": r.ts,
                    "period_wingbeats": r.period,
                    "critical_delay_wingbeats": r.critical.as_ref().ok().cloned().flatten(),
                    "error": r.critical.as_ref().err(),
                })).collect::<Vec<_>>(),
            }))?
        )?;
    } else {
        write!(out, "{csv}")?;
    }
    Ok(())
}
