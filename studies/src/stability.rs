//! Flight stability of the uncontrolled fly (`flyloop analyze averaged` and `flyloop analyze
//! floquet`): the analyses over [`sim::analysis`] and their text, JSON and figure.
//!
//! - averaged: the wingbeat-averaged longitudinal model (Wang 2016, eqs 1-4) linearized about
//!   trimmed hover or steady vertical flight; eigenvalues, eigenvectors, growth time.
//! - floquet: the periodic orbit of the full simulation by Newton shooting on the
//!   stroke-synchronous return map, its monodromy matrix by finite differences and the Floquet
//!   multipliers (Wang 2016, section 2.2, Fig. 3); a sweep over vertical speed draws the
//!   stability diagram (moduli of the multipliers against ascent speed, after Fig. 3b).

use anyhow::Context;
use nalgebra::Complex;
use serde_json::{json, Value};
use sim::analysis::averaged::{analyze_averaged, trim_vertical, AveragedAnalysis, AveragedOptions};
use sim::analysis::floquet::{FloquetAnalysis, FloquetOptions, ShootingOptions, StateSpace};
use sim::analysis::floquet_checks::{self, analyze_floquet_with_retry, convergence_study};
use sim::analysis::{mode_shape, Mode};
use sim::{AeroOptions, Fly, Kinematics, TrimOptions};
use std::fmt::Write as _;
use std::io::Write;
use std::path::PathBuf;

/// The fly, its air and the output form, shared by both analyses.
#[derive(Debug, Clone)]
pub struct Flight {
    pub fly: Fly,
    pub aero: AeroOptions,
    /// Use the hover trim at every vertical speed instead of trimming for each.
    pub hover_trim: bool,
    /// JSON instead of text.
    pub json: bool,
}

/// Options of the averaged analysis.
#[derive(Debug, Clone)]
pub struct Averaged {
    pub flight: Flight,
    /// Vertical speed of the equilibrium, m/s (positive up).
    pub vertical_speed_m_s: f64,
    /// Samples per wingbeat of the averages.
    pub samples_per_wingbeat: Option<u32>,
    /// Scale of the difference steps of the derivatives.
    pub step_scale: Option<f64>,
}

/// Options of the Floquet analysis.
#[derive(Debug, Clone)]
pub struct Floquet {
    pub flight: Flight,
    /// Vertical speed(s), m/s; several make a sweep and its diagram.
    pub vertical_speed_m_s: Vec<f64>,
    /// A sweep `FROM:TO:STEP` of vertical speeds (instead of listing them).
    pub sweep: Option<String>,
    /// Wingbeats q per application of the return map.
    pub wingbeats_per_period: u32,
    /// State of the return map: `longitudinal` or `full`.
    pub state: String,
    pub steps_per_wingbeat: u32,
    pub blades_per_wing: u32,
    /// Relative finite-difference step of the monodromy matrix.
    pub fd_eps: f64,
    /// Also report the multipliers' convergence.
    pub convergence: bool,
    /// Also fly the open-loop hover for this many wingbeats (first speed only).
    pub open_loop_check: Option<u32>,
    /// Stem of the stability diagram (`.png`, `.svg`, `.csv`), written for several speeds.
    pub plot: PathBuf,
}

/// A trimmed wingstroke for one vertical speed, and how it was obtained.
struct Trimmed {
    kinematics: Kinematics,
    pitch_rad: f64,
    amplitude_scale: f64,
    stroke_shift_rad: f64,
    note: String,
}

fn trimmed(fly: &Fly, aero: &AeroOptions, v: f64, hover_only: bool) -> anyhow::Result<Trimmed> {
    let opts = TrimOptions::default();
    let hover = || -> anyhow::Result<Trimmed> {
        let t = sim::trim_hover(fly, aero, &opts).context("hover trim")?;
        Ok(Trimmed {
            kinematics: t.kinematics,
            pitch_rad: t.body_pitch_rad,
            amplitude_scale: t.amplitude_scale,
            stroke_shift_rad: t.stroke_shift_rad,
            note: "hover trim".into(),
        })
    };
    if hover_only || v == 0.0 {
        return hover();
    }
    match trim_vertical(fly, aero, v, &opts) {
        Ok(t) => Ok(Trimmed {
            kinematics: t.kinematics,
            pitch_rad: t.body_pitch_rad,
            amplitude_scale: t.amplitude_scale,
            stroke_shift_rad: t.stroke_shift_rad,
            note: format!("trimmed for {v} m/s"),
        }),
        // The hover wingstroke would fly its own orbit near zero speed, not this one.
        Err(e) => Err(anyhow::anyhow!(
            "no wingstroke trimmed for {v} m/s ({e}); use --hover-trim to fly the hover one"
        )),
    }
}

fn complex_json(c: Complex<f64>) -> Value {
    json!({"re": c.re, "im": c.im})
}

/// Text of a mode shape relative to the pitch component (or the largest one).
fn shape_text(mode: &Mode, names: &[&str], pitch: usize, scales: &[f64]) -> String {
    let (r, shape) = mode_shape(&mode.vector, pitch, scales);
    let mut s = format!("      per unit {}:", names[r]);
    for (name, (mag, ph)) in names.iter().zip(shape) {
        let _ = write!(s, " {name} {mag:.4} at {ph:+.0} deg;");
    }
    s
}

fn averaged_json(a: &AveragedAnalysis) -> Value {
    json!({
        "vertical_speed_m_s": a.vertical_speed_m_s,
        "equilibrium": a.equilibrium,
        "residual": a.residual,
        "matrix": a.matrix,
        "eigenvalues": a.modes.iter().map(|m| json!({
            "re": m.value.re,
            "im": m.value.im,
            "efold_wingbeats": a.frequency_hz / m.value.re,
            "vector": m.vector.iter().map(|c| complex_json(*c)).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "growth_wingbeats": a.growth_wingbeats,
        "step_check_relative": a.step_check_relative,
    })
}

/// The averaged analysis, its text or JSON written to `out`.
pub fn averaged(args: &Averaged, out: &mut dyn Write) -> anyhow::Result<()> {
    let f = &args.flight;
    let (fly, aero) = (&f.fly, &f.aero);
    let v = args.vertical_speed_m_s;
    let t = trimmed(fly, aero, v, f.hover_trim)?;
    let mut opts = AveragedOptions::default();
    if let Some(n) = args.samples_per_wingbeat {
        opts.samples_per_wingbeat = n.max(4);
    }
    if let Some(k) = args.step_scale {
        opts.steps = opts.steps.map(|h| h * k);
    }
    let a = analyze_averaged(fly, &t.kinematics, t.pitch_rad, v, aero, &opts);
    if f.json {
        let mut j = averaged_json(&a);
        j["fly"] = json!(fly.name);
        j["trim"] = json!({
            "note": t.note,
            "body_pitch_deg": t.pitch_rad.to_degrees(),
            "amplitude_scale": t.amplitude_scale,
            "stroke_shift_deg": t.stroke_shift_rad.to_degrees(),
        });
        writeln!(out, "{}", serde_json::to_string_pretty(&j)?)?;
        return Ok(());
    }
    let names = sim::analysis::averaged::STATE_NAMES;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "averaged longitudinal model of {} at vertical speed {v} m/s ({}; body pitch {:.3} deg)",
        fly.name,
        t.note,
        t.pitch_rad.to_degrees()
    );
    let _ = writeln!(
        s,
        "  equilibrium residual dx/dt: {:?}",
        a.residual.map(|r| format!("{r:.2e}"))
    );
    let _ = writeln!(
        s,
        "  A = df/dx (rows d/dt of, columns d/d of: U_x, U_z, theta, omega), SI:"
    );
    for (i, row) in a.matrix.iter().enumerate() {
        let _ = writeln!(
            s,
            "    {:<26} {}",
            names[i],
            row.iter()
                .map(|v| format!("{v:>12.4e}"))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
    let _ = writeln!(
        s,
        "  eigenvalues (1/s), difference steps / 10 change them by {:.1e} of the largest:",
        a.step_check_relative
    );
    let scales = [1.0, 1.0, 1.0, a.frequency_hz];
    for m in &a.modes {
        let wb = a.frequency_hz / m.value.re;
        let kind = if m.value.re > 0.0 {
            format!("UNSTABLE, grows e-fold in {wb:.2} wingbeats")
        } else {
            format!("decays e-fold in {:.2} wingbeats", -wb)
        };
        let osc = if m.value.im.abs() > 0.0 {
            format!(
                ", period {:.1} wingbeats",
                2.0 * std::f64::consts::PI * a.frequency_hz / m.value.im.abs()
            )
        } else {
            String::new()
        };
        let _ = writeln!(s, "    {:+.4} {:+.4}i: {kind}{osc}", m.value.re, m.value.im);
        let _ = writeln!(s, "{}", shape_text(m, &names, 2, &scales));
    }
    match a.growth_wingbeats {
        Some(g) => {
            let _ = writeln!(s, "  hover is unstable: growth time {g:.2} wingbeats");
        }
        None => {
            let _ = writeln!(s, "  every mode decays: stable");
        }
    }
    out.write_all(s.as_bytes())?;
    Ok(())
}

/// One point of the Floquet analysis.
struct Point {
    v: f64,
    trim: Trimmed,
    floquet: FloquetAnalysis,
    averaged: AveragedAnalysis,
}

fn floquet_opts(args: &Floquet, v: f64, space: StateSpace) -> FloquetOptions {
    FloquetOptions {
        vertical_speed_m_s: v,
        wingbeats_per_period: args.wingbeats_per_period.max(1),
        space,
        steps_per_wingbeat: args.steps_per_wingbeat,
        blades_per_wing: args.blades_per_wing,
        shooting: ShootingOptions {
            fd_eps: args.fd_eps,
            ..Default::default()
        },
    }
}

fn speeds(args: &Floquet) -> anyhow::Result<Vec<f64>> {
    let Some(s) = &args.sweep else {
        return Ok(args.vertical_speed_m_s.clone());
    };
    // The grid the closed-loop analysis reads its FROM:TO:STEP options with: finite ends, a
    // positive step, at most 100000 points, rounded to 1e-9 so that the speeds print as given.
    crate::closed_loop::grid(s, "--sweep")
}

fn multipliers_json(a: &FloquetAnalysis) -> Vec<Value> {
    a.modes
        .iter()
        .map(|m| {
            json!({
                "re": m.value.re,
                "im": m.value.im,
                "modulus": m.modulus(),
                "unstable": m.modulus() > 1.0,
                "efold_wingbeats": a.wingbeats_per_period as f64 / m.modulus().ln(),
                "vector": m.vector.iter().map(|c| complex_json(*c)).collect::<Vec<_>>(),
            })
        })
        .collect()
}

fn point_json(p: &Point, fly: &Fly) -> Value {
    let a = &p.floquet;
    json!({
        "fly": fly.name,
        "vertical_speed_m_s": p.v,
        "trim": {
            "note": p.trim.note,
            "body_pitch_deg": p.trim.pitch_rad.to_degrees(),
            "amplitude_scale": p.trim.amplitude_scale,
            "stroke_shift_deg": p.trim.stroke_shift_rad.to_degrees(),
        },
        "state": a.space.names(),
        "wingbeats_per_period": a.wingbeats_per_period,
        "orbit": {
            "x": a.orbit.x,
            "periodicity_residual": a.orbit.residual,
            "newton_iterations": a.orbit.iterations,
            "mean_velocity_m_s": a.mean_velocity_m_s,
            "mean_pitch_deg": a.mean_pitch_rad.to_degrees(),
        },
        "monodromy": "central finite differences",
        "multipliers": multipliers_json(a),
        "growth_wingbeats": a.growth_wingbeats,
        "averaged_model": {
            "eigenvalues": p.averaged.modes.iter().map(|m| complex_json(m.value)).collect::<Vec<_>>(),
            "growth_wingbeats": p.averaged.growth_wingbeats,
        },
    })
}

fn point_text(p: &Point) -> String {
    let a = &p.floquet;
    let names = a.space.names();
    let q = a.wingbeats_per_period;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "vertical speed {} m/s ({}; body pitch {:.3} deg, amplitude x{:.5}, stroke shift {:+.4} deg)",
        p.v,
        p.trim.note,
        p.trim.pitch_rad.to_degrees(),
        p.trim.amplitude_scale,
        p.trim.stroke_shift_rad.to_degrees()
    );
    let _ = writeln!(
        s,
        "  periodic orbit over q = {q} wingbeat(s), {} Newton iterations; start state:",
        a.orbit.iterations
    );
    for (i, n) in names.iter().enumerate() {
        let _ = writeln!(
            s,
            "    {n:<26} {:>+14.8e}   |P(x) - x| = {:.1e}",
            a.orbit.x[i],
            a.orbit.residual[i].abs()
        );
    }
    let mv = a.mean_velocity_m_s;
    let _ = writeln!(
        s,
        "  orbit mean: velocity ({:+.5}, {:+.5}, {:+.5}) m/s, pitch {:.3} deg",
        mv[0],
        mv[1],
        mv[2],
        a.mean_pitch_rad.to_degrees()
    );
    let _ = writeln!(
        s,
        "  Floquet multipliers (monodromy by central differences):"
    );
    for m in &a.modes {
        let modulus = m.modulus();
        let kind = if modulus > 1.0 {
            format!(
                "UNSTABLE, e-fold in {:.2} wingbeats",
                q as f64 / modulus.ln()
            )
        } else {
            format!(
                "stable, decays e-fold in {:.2} wingbeats",
                -(q as f64) / modulus.ln()
            )
        };
        let _ = writeln!(
            s,
            "    {:+.6} {:+.6}i  |mu| = {modulus:.6}  {kind}",
            m.value.re, m.value.im
        );
        let pitch = names
            .iter()
            .position(|n| n.starts_with("theta") || n.starts_with("pitch"));
        let _ = writeln!(s, "{}", shape_text(m, names, pitch.unwrap_or(0), &a.scales));
    }
    match a.growth_wingbeats {
        Some(g) => {
            let _ = writeln!(s, "  unstable: growth time q / ln|mu| = {g:.2} wingbeats");
        }
        None => {
            let _ = writeln!(s, "  every multiplier inside the unit circle: stable");
        }
    }
    let _ = writeln!(
        s,
        "  averaged model at the same trim: growth time {}",
        p.averaged
            .growth_wingbeats
            .map(|g| format!("{g:.2} wingbeats"))
            .unwrap_or("none (stable)".into())
    );
    s
}

/// The convergence table: the multipliers as the difference step, then the integration step,
/// shrink (the orbit is found again at each integration step).
fn convergence(
    fly: &Fly,
    aero: &AeroOptions,
    trim: &Trimmed,
    args: &Floquet,
    v: f64,
    space: StateSpace,
) -> (String, Value) {
    let mut s = String::from(
        "  convergence of the moduli |mu| (largest first) and the growth time:\n    steps/wingbeat   fd eps   |mu|                                         growth wb   max |P(x)-x|\n",
    );
    let mut rows = Vec::new();
    let opts = floquet_opts(args, v, space);
    for row in convergence_study(fly, &trim.kinematics, trim.pitch_rad, aero, &opts) {
        let (spw, eps) = (row.steps_per_wingbeat, row.fd_eps);
        let c = match row.result {
            Ok(c) => c,
            Err(e) => {
                let _ = writeln!(s, "    {spw:>14}   {eps:>6.0e}   failed: {e}");
                rows.push(json!({
                    "steps_per_wingbeat": spw,
                    "fd_eps": eps,
                    "error": e.to_string(),
                }));
                continue;
            }
        };
        let res = c.max_periodicity_residual;
        let _ = writeln!(
            s,
            "    {spw:>14}   {eps:>6.0e}   {:<44} {:>9}   {res:.1e}",
            c.moduli
                .iter()
                .map(|m| format!("{m:.7}"))
                .collect::<Vec<_>>()
                .join(" "),
            c.growth_wingbeats
                .map(|g| format!("{g:.4}"))
                .unwrap_or("-".into())
        );
        rows.push(json!({
            "steps_per_wingbeat": spw,
            "fd_eps": eps,
            "moduli": c.moduli,
            "multipliers": c.multipliers.iter().map(|m| complex_json(*m)).collect::<Vec<_>>(),
            "growth_wingbeats": c.growth_wingbeats,
            "max_periodicity_residual": res,
        }));
    }
    (s, Value::Array(rows))
}

/// The Floquet analysis at one speed, retried with other step counts when the orbit is not
/// found ([`analyze_floquet_with_retry`]).
fn shoot(
    fly: &Fly,
    aero: &AeroOptions,
    trim: &Trimmed,
    args: &Floquet,
    v: f64,
    space: StateSpace,
) -> Result<(FloquetAnalysis, Option<u32>), sim::SimError> {
    let opts = floquet_opts(args, v, space);
    analyze_floquet_with_retry(fly, &trim.kinematics, trim.pitch_rad, aero, &opts)
}

/// The Floquet analysis, each speed's result written to `out` as it is found (text), or all
/// of them at the end (JSON); the stability diagram for several speeds.
pub fn floquet(args: &Floquet, out: &mut dyn Write) -> anyhow::Result<()> {
    let f = &args.flight;
    let (fly, aero) = (&f.fly, &f.aero);
    let space = StateSpace::parse(&args.state)
        .with_context(|| format!("--state {}: allowed longitudinal or full", args.state))?;
    let vs = speeds(args)?;
    let mut points = Vec::new();
    let mut failed = Vec::new();
    for &v in &vs {
        let trim = match trimmed(fly, aero, v, f.hover_trim) {
            Ok(t) => t,
            Err(e) if vs.len() > 1 => {
                if !f.json {
                    writeln!(out, "{v:+.3} m/s: {e:#}")?;
                }
                failed.push(json!({"vertical_speed_m_s": v, "error": format!("{e:#}")}));
                continue;
            }
            Err(e) => return Err(e),
        };
        let mut trim = trim;
        match shoot(fly, aero, &trim, args, v, space) {
            Ok((floquet, retried)) => {
                if let Some(spw) = retried {
                    trim.note += &format!(
                        "; orbit with {spw} steps per wingbeat (none to 1e-8 with {})",
                        args.steps_per_wingbeat
                    );
                }
                let averaged = analyze_averaged(
                    fly,
                    &trim.kinematics,
                    trim.pitch_rad,
                    v,
                    aero,
                    &AveragedOptions::default(),
                );
                let p = Point {
                    v,
                    trim,
                    floquet,
                    averaged,
                };
                if !f.json && vs.len() == 1 {
                    out.write_all(point_text(&p).as_bytes())?;
                } else if !f.json {
                    let m = &p.floquet.modes;
                    writeln!(
                        out,
                        "{v:+.3} m/s: |mu| {}  growth {} (averaged model {}, step check {:.0e})  ({})",
                        m.iter()
                            .map(|m| format!("{:.5}", m.modulus()))
                            .collect::<Vec<_>>()
                            .join(" "),
                        p.floquet
                            .growth_wingbeats
                            .map(|g| format!("{g:.2} wb"))
                            .unwrap_or("stable".into()),
                        p.averaged
                            .growth_wingbeats
                            .map(|g| format!("{g:.2} wb"))
                            .unwrap_or("stable".into()),
                        p.averaged.step_check_relative,
                        p.trim.note
                    )?;
                }
                points.push(p);
            }
            Err(e) => {
                if !f.json {
                    writeln!(out, "{v:+.3} m/s: no periodic orbit found: {e}")?;
                }
                failed.push(json!({"vertical_speed_m_s": v, "error": e.to_string()}));
            }
        }
    }
    let conv = if args.convergence {
        points
            .first()
            .map(|p| convergence(fly, aero, &p.trim, args, p.v, space))
    } else {
        None
    };
    let olc = match (args.open_loop_check, points.first()) {
        (Some(n), Some(p)) => Some(open_loop_check(fly, aero, p, args, n)?),
        _ => None,
    };
    if vs.len() > 1 && !points.is_empty() {
        plot_diagram(&points, args)?;
        if !f.json {
            writeln!(
                out,
                "stability diagram: {}.png, .svg and .csv (its data)",
                args.plot.display()
            )?;
        }
    }
    if f.json {
        let mut j = if vs.len() == 1 && points.len() == 1 {
            point_json(&points[0], fly)
        } else {
            json!({
                "fly": fly.name,
                "points": points.iter().map(|p| point_json(p, fly)).collect::<Vec<_>>(),
                "failed": failed,
            })
        };
        if let Some((_, rows)) = &conv {
            j["convergence"] = rows.clone();
        }
        if let Some((_, v)) = &olc {
            j["open_loop_check"] = v.clone();
        }
        writeln!(out, "{}", serde_json::to_string_pretty(&j)?)?;
    } else {
        if let Some((text, _)) = &conv {
            out.write_all(text.as_bytes())?;
        }
        if let Some((text, _)) = &olc {
            out.write_all(text.as_bytes())?;
        }
    }
    Ok(())
}

/// The open-loop check ([`sim::analysis::floquet_checks::open_loop_check`]) with the run
/// summary's e-folding estimate (envelope of the pitch error from 2 to 30 degrees) applied to
/// the flight and to the linear prediction.
fn open_loop_check(
    fly: &Fly,
    aero: &AeroOptions,
    p: &Point,
    args: &Floquet,
    wingbeats: u32,
) -> anyhow::Result<(String, Value)> {
    let a = &p.floquet;
    let c = floquet_checks::open_loop_check(
        fly,
        &p.trim.kinematics,
        p.trim.pitch_rad,
        aero,
        a,
        args.steps_per_wingbeat,
        args.blades_per_wing,
        wingbeats,
    )?;
    let (lin_wb, lin_pitch) = c.linear_prediction();
    let efold_run = flight::summary::efold(&c.sample_wingbeats, &c.pitch_error_deg);
    let efold_lin = flight::summary::efold(&lin_wb, &lin_pitch);
    let mut s =
        format!(
        "  open-loop check ({wingbeats} wingbeats from the hover start pitched up 1 deg):\n    \
         summary e-fold estimate of the run: {}\n    the same estimate on the linear \
         prediction M^n e0: {}\n    Floquet growth time: {}\n    wingbeat  pitch dev (run, deg)  \
         linear M^n e0 (deg)\n",
        efold_run.map(|g| format!("{g:.2} wingbeats")).unwrap_or("-".into()),
        efold_lin.map(|g| format!("{g:.2} wingbeats")).unwrap_or("-".into()),
        a.growth_wingbeats.map(|g| format!("{g:.2} wingbeats")).unwrap_or("-".into()),
    );
    let mut rows = Vec::new();
    for sp in &c.section {
        let w = sp.wingbeat;
        if w.is_multiple_of(5) {
            let _ = writeln!(
                s,
                "    {w:>8}  {:>+20.4}  {:>+20.4}",
                sp.pitch_deviation_deg, sp.linear_prediction_deg
            );
        }
        rows.push(json!({
            "wingbeat": w,
            "pitch_deviation_deg": sp.pitch_deviation_deg,
            "linear_prediction_deg": sp.linear_prediction_deg,
        }));
    }
    Ok((
        s,
        json!({
            "wingbeats": wingbeats,
            "summary_efold_of_run_wingbeats": efold_run,
            "summary_efold_of_linear_prediction_wingbeats": efold_lin,
            "floquet_growth_wingbeats": a.growth_wingbeats,
            "section": rows,
        }),
    ))
}

/// The table behind the stability diagram, one row per speed: the x of the figure (the
/// orbit's mean vertical speed), the moduli and arguments of the Floquet multipliers ranked by
/// modulus, the averaged model's `exp(lambda q T)` likewise, and both growth rates. The
/// figure draws exactly these columns; `<stem>.csv` holds them.
fn diagram_table(points: &[Point], q: f64) -> (Vec<String>, Vec<Vec<f64>>) {
    let n = points[0].floquet.modes.len();
    let mut header = vec!["mean_vertical_speed_m_s".to_string()];
    for k in 1..=n {
        header.push(format!("mu{k}_abs"));
        header.push(format!("mu{k}_arg_deg"));
    }
    for k in 1..=4 {
        header.push(format!("averaged{k}_abs"));
        header.push(format!("averaged{k}_arg_deg"));
    }
    header.push("growth_per_wingbeat".into());
    header.push("averaged_growth_per_wingbeat".into());
    let rows = points
        .iter()
        .map(|p| {
            let mut r = vec![p.floquet.mean_velocity_m_s[2]];
            for k in 0..n {
                match p.floquet.modes.get(k) {
                    Some(m) => r.extend([m.modulus(), m.value.arg().to_degrees()]),
                    None => r.extend([f64::NAN, f64::NAN]),
                }
            }
            let mut avg: Vec<_> = p
                .averaged
                .modes
                .iter()
                .map(|m| (m.value * (q / p.averaged.frequency_hz)).exp())
                .collect();
            avg.sort_by(|a, b| b.norm().total_cmp(&a.norm()));
            for k in 0..4 {
                match avg.get(k) {
                    Some(z) => r.extend([z.norm(), z.arg().to_degrees()]),
                    None => r.extend([f64::NAN, f64::NAN]),
                }
            }
            r.push(p.floquet.modes[0].modulus().ln() / q);
            r.push(p.averaged.modes[0].value.re / p.averaged.frequency_hz);
            r
        })
        .collect();
    (header, rows)
}

/// The stability diagram against vertical speed (after Wang 2016, Fig. 3b): the moduli of the
/// Floquet multipliers of the full simulation against 1 (a multiplier outside the unit
/// circle is an unstable mode, whatever its argument), the same for the averaged model's
/// `exp(lambda q T)`, and the growth rates. Writes `<stem>.png`, `.svg` and `.csv`.
fn plot_diagram(points: &[Point], args: &Floquet) -> anyhow::Result<()> {
    use flight::plot::{figure, Line, Panel};
    if let Some(dir) = args.plot.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
    }
    let q = args.wingbeats_per_period.max(1) as f64;
    let (header, rows) = diagram_table(points, q);
    let mut csv = header.join(",");
    csv.push('\n');
    for r in &rows {
        csv.push_str(
            &r.iter()
                .map(|v| {
                    if v.is_finite() {
                        format!("{v:?}")
                    } else {
                        String::new()
                    }
                })
                .collect::<Vec<_>>()
                .join(","),
        );
        csv.push('\n');
    }
    let csv_path = args.plot.with_extension("csv");
    std::fs::write(&csv_path, csv).with_context(|| format!("writing {}", csv_path.display()))?;
    let col = |name: &str| header.iter().position(|h| h == name).expect("own column");
    let series = |name: &str| -> Vec<(f64, f64)> {
        let c = col(name);
        rows.iter().map(|r| (r[0], r[c])).collect()
    };
    let level = |label: &str, y: f64| vec![(label.to_string(), y)];
    let n = points[0].floquet.modes.len();
    let rank = |k: usize| match k {
        1 => " (largest)".to_string(),
        2 => " (= |mu1| where they are a complex pair)".to_string(),
        _ => String::new(),
    };
    // The first line is drawn on top, so mu1 shows where a complex pair shares its modulus.
    let full: Vec<Line> = (1..=n)
        .map(|k| Line {
            label: format!("|mu{k}|{}", rank(k)),
            points: series(&format!("mu{k}_abs")),
        })
        .collect();
    let avg: Vec<Line> = (1..=4)
        .map(|k| Line {
            label: format!("|exp(lambda{k} qT)|"),
            points: series(&format!("averaged{k}_abs")),
        })
        .collect();
    let growth = vec![
        Line {
            label: "full simulation, ln|mu1| / q".into(),
            points: series("growth_per_wingbeat"),
        },
        Line {
            label: "averaged model, Re lambda1 / f".into(),
            points: series("averaged_growth_per_wingbeat"),
        },
    ];
    figure(
        &args.plot,
        &format!(
            "Stability of uncontrolled vertical flight (multipliers over q = {q} wingbeat(s)); unstable where |mu| > 1"
        ),
        "vertical speed of the periodic orbit (mean), m/s, ascent positive",
        &[
            Panel {
                y_label: "|mu|, full simulation".into(),
                lines: full,
                levels: level("|mu| = 1: stability boundary", 1.0),
                ..Panel::default()
            },
            Panel {
                y_label: "|exp(lambda qT)|, averaged".into(),
                lines: avg,
                levels: level("1: stability boundary", 1.0),
                ..Panel::default()
            },
            Panel {
                y_label: "growth rate, 1/wingbeat".into(),
                lines: growth,
                levels: level("0: stability boundary", 0.0),
                ..Panel::default()
            },
        ],
    )
}
