//! The physics commands over the sim library: the tethered average (`flyloop tethered`), the
//! hover trim (`flyloop trim`) and the physics benchmark (`flyloop bench physics`, also
//! side by side with another executable); their text and JSON.

use anyhow::Context;
use sim::{AeroOptions, CoefficientSet, Fly, FlySpec, Kinematics, KinematicsFile, TetheredOptions};
use std::io::Write;
use std::path::PathBuf;

/// The aerodynamic options that `--aero` (translational coefficients) and `--terms` name.
pub fn air_options(aero: &str, terms: &str) -> anyhow::Result<AeroOptions> {
    let coefficients = CoefficientSet::parse(aero)
        .with_context(|| format!("--aero {aero}: allowed dickinson1999 or plate"))?;
    AeroOptions {
        coefficients,
        ..Default::default()
    }
    .with_terms(terms)
    .map_err(|e| anyhow::anyhow!("--terms: {e}"))
}

/// Loads a fly preset by name or file.
pub fn load_fly(name: &str) -> anyhow::Result<Fly> {
    let spec = FlySpec::parse(name);
    spec.load()
        .with_context(|| format!("loading fly {}", spec.label()))
}

/// A fly in its air, with the names of the air as given (`--aero`, `--terms`).
#[derive(Debug, Clone)]
pub struct FlyAir {
    pub fly: Fly,
    pub aero: AeroOptions,
    pub aero_name: String,
    pub terms: String,
}

/// Options of the tethered average.
#[derive(Debug, Clone)]
pub struct Tethered {
    pub setup: FlyAir,
    /// Kinematics file; default: the preset's own.
    pub kinematics: Option<PathBuf>,
    /// Body pitch, deg; default: the kinematics' hover pitch, else the stroke plane level.
    pub body_pitch_deg: Option<f64>,
    /// Wingbeats in the time series.
    pub wingbeats: u32,
    pub samples_per_wingbeat: u32,
    /// Write the per-sample time series to this CSV file.
    pub series: Option<PathBuf>,
    pub json: bool,
}

/// Options of the hover trim.
#[derive(Debug, Clone)]
pub struct Trim {
    pub setup: FlyAir,
    /// Write the trimmed kinematics here instead of to `out`.
    pub out: Option<PathBuf>,
    pub json: bool,
}

/// Options of the physics benchmark.
#[derive(Debug, Clone)]
pub struct BenchPhysics {
    pub json: bool,
    /// Wingbeats to time.
    pub wingbeats: u32,
    /// Another `flyloop` executable to measure beside this one.
    pub baseline: Option<PathBuf>,
    /// Rounds of the side-by-side measurement.
    pub rounds: u32,
}

/// The speed-up `bench physics --baseline` checks for (issue 16's physics-step target).
pub const PHYSICS_SPEEDUP_TARGET: f64 = 1.3;

/// The tethered average; the series file if asked, the text or JSON to `out`.
pub fn tethered(args: &Tethered, out: &mut dyn Write) -> anyhow::Result<()> {
    let (fly, aero) = (&args.setup.fly, &args.setup.aero);
    let kinematics = match &args.kinematics {
        Some(p) => Kinematics::from_file(&KinematicsFile::load(p)?)
            .with_context(|| format!("kinematics {}", p.display()))?,
        None => fly.kinematics.clone(),
    };
    let chi = fly.file.body.stroke_plane_to_body_axis_deg;
    let pitch_deg = args
        .body_pitch_deg
        .or(kinematics.hover_body_pitch_rad.map(f64::to_degrees))
        .unwrap_or(chi);
    if !pitch_deg.is_finite() {
        anyhow::bail!("--body-pitch-deg must be finite");
    }
    if args.samples_per_wingbeat < 4 {
        anyhow::bail!("--samples-per-wingbeat must be at least 4");
    }
    let opts = TetheredOptions {
        body_pitch_rad: pitch_deg.to_radians(),
        samples_per_wingbeat: args.samples_per_wingbeat,
        keep_series: args.series.is_some(),
        ..Default::default()
    };
    let r = sim::tethered_average(fly, &kinematics, aero, &opts);
    if let Some(path) = &args.series {
        let mut out = String::from(
            "t_s,wingbeat_phase,right_stroke_deg,right_deviation_deg,right_pitch_deg,left_stroke_deg,left_deviation_deg,left_pitch_deg,force_world_x_N,force_world_y_N,force_world_z_N,torque_body_x_Nm,torque_body_y_Nm,torque_body_z_Nm\n",
        );
        let period = 1.0 / kinematics.frequency_hz;
        for wb in 0..args.wingbeats.max(1) {
            for s in &r.series {
                let t = s.t_s + wb as f64 * period;
                let a = s.wing_angles_rad.map(f64::to_degrees);
                let (f, q) = (s.force_world_n, s.torque_body_nm);
                out += &format!(
                    "{t:e},{},{},{},{},{},{},{},{:e},{:e},{:e},{:e},{:e},{:e}\n",
                    t * kinematics.frequency_hz,
                    a[0],
                    a[1],
                    a[2],
                    a[3],
                    a[4],
                    a[5],
                    f[0],
                    f[1],
                    f[2],
                    q[0],
                    q[1],
                    q[2]
                );
            }
        }
        std::fs::write(path, out).with_context(|| format!("writing {}", path.display()))?;
        eprintln!("wrote {}", path.display());
    }
    let v = serde_json::json!({
        "fly": fly.name,
        "aero": args.setup.aero_name,
        "terms": args.setup.terms,
        "body_pitch_deg": r.body_pitch_deg,
        "stroke_plane_to_horizontal_deg": r.stroke_plane_to_horizontal_deg,
        "mean_force_world_N": r.mean_force_world_n,
        "mean_torque_body_Nm": r.mean_torque_body_nm,
        "weight_N": r.weight_n,
        "vertical_force_over_weight": r.mean_force_world_n[2] / r.weight_n,
        "samples_per_wingbeat": args.samples_per_wingbeat,
    });
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&v)?)?;
    } else {
        let f = r.mean_force_world_n;
        let t = r.mean_torque_body_nm;
        writeln!(
            out,
            "fly {} held at body pitch {:.2} deg (stroke plane {:.2} deg to the horizontal)",
            fly.name, r.body_pitch_deg, r.stroke_plane_to_horizontal_deg
        )?;
        writeln!(
            out,
            "mean force, world (x fwd, y left, z up): [{:.4e}, {:.4e}, {:.4e}] N",
            f[0], f[1], f[2]
        )?;
        writeln!(
            out,
            "mean torque about the centre of mass, body: [{:.4e}, {:.4e}, {:.4e}] N m",
            t[0], t[1], t[2]
        )?;
        writeln!(
            out,
            "weight {:.4e} N; vertical force / weight = {:.4}",
            r.weight_n,
            f[2] / r.weight_n
        )?;
    }
    Ok(())
}

/// The hover trim; the kinematics file (or its text to `out`), the JSON to `out`.
pub fn trim(args: &Trim, out: &mut dyn Write) -> anyhow::Result<()> {
    let (fly, aero) = (&args.setup.fly, &args.setup.aero);
    let t = sim::trim_hover(fly, aero, &sim::TrimOptions::default())
        .with_context(|| format!("trimming {}", fly.name))?;
    let file = t.kinematics.to_file();
    let text = format!(
        "# Hover kinematics of fly '{}', trimmed by flyloop ({} coefficients, terms {}).\n# Residuals: vertical force / weight - 1 = {:.3e}, forward force / weight = {:.3e}, pitch torque / (weight x wing length) = {:.3e}.\n{}",
        fly.name,
        args.setup.aero_name,
        args.setup.terms,
        t.residuals[0],
        t.residuals[1],
        t.residuals[2],
        file.to_toml_string()
    );
    match &args.out {
        Some(p) => {
            std::fs::write(p, &text).with_context(|| format!("writing {}", p.display()))?;
            eprintln!("wrote {}", p.display());
        }
        None if !args.json => write!(out, "{text}")?,
        None => {}
    }
    let v = serde_json::json!({
        "fly": fly.name,
        "residuals": {
            "vertical_force_over_weight_minus_1": t.residuals[0],
            "forward_force_over_weight": t.residuals[1],
            "pitch_torque_over_weight_wing_length": t.residuals[2],
        },
        "iterations": t.iterations,
        "body_pitch_deg": t.body_pitch_rad.to_degrees(),
        "stroke_plane_to_horizontal_deg": t.tethered.stroke_plane_to_horizontal_deg,
        "amplitude_scale": t.amplitude_scale,
        "stroke_shift_deg": t.stroke_shift_rad.to_degrees(),
        "mean_force_world_N": t.tethered.mean_force_world_n,
        "mean_torque_body_Nm": t.tethered.mean_torque_body_nm,
        "weight_N": t.tethered.weight_n,
    });
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&v)?)?;
    } else {
        eprintln!(
            "trim of {}: {} iterations, body pitch {:.3} deg, stroke amplitude x{:.4}, stroke offset {:+.3} deg; residuals {:.2e} {:.2e} {:.2e}",
            fly.name,
            t.iterations,
            t.body_pitch_rad.to_degrees(),
            t.amplitude_scale,
            t.stroke_shift_rad.to_degrees(),
            t.residuals[0],
            t.residuals[1],
            t.residuals[2]
        );
    }
    Ok(())
}

/// The project's speed goal for the physics: wingbeats simulated per wall second on one core.
pub const PHYSICS_TARGET_WINGBEATS_PER_S: f64 = 5000.0;

/// What `bench physics` compares against, and whether it was met.
pub fn physics_verdict(wingbeats_per_s: f64) -> String {
    let ratio = wingbeats_per_s / PHYSICS_TARGET_WINGBEATS_PER_S;
    format!(
        "against the target of {PHYSICS_TARGET_WINGBEATS_PER_S:.0} wingbeats/s on one core: {} ({ratio:.2}x the target)",
        if ratio >= 1.0 { "met" } else { "NOT met" }
    )
}

/// The physics benchmark (or the side-by-side one with `baseline`), its result to `out`.
pub fn bench_physics(args: &BenchPhysics, out: &mut dyn Write) -> anyhow::Result<()> {
    if args.wingbeats == 0 {
        anyhow::bail!("--wingbeats must be positive");
    }
    if let Some(base) = &args.baseline {
        return bench_physics_against(args, base, out);
    }
    let r = sim::bench::bench_physics(args.wingbeats, 10)?;
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&r)?)?;
    } else {
        writeln!(
            out,
            "{:.0} wingbeats/s (fastest of {} segments; {:.0} over all {} wingbeats) of free flight from trimmed hover of {}, one core; {} steps per wingbeat, {} blade elements per wing",
            r.wingbeats_per_s, r.segments, r.wingbeats_per_s_overall, r.wingbeats, r.fly, r.steps_per_wingbeat, r.blade_elements_per_wing
        )?;
        writeln!(out, "{}", physics_verdict(r.wingbeats_per_s))?;
        writeln!(
            out,
            "{:.0} commanded wingbeats/s (fastest of {} segments; {:.0} over all): the same flight with a stroke-offset command every half wingbeat, the closed loop's physics without sensors, circuit or recording",
            r.commanded_wingbeats_per_s, r.segments, r.commanded_wingbeats_per_s_overall
        )?;
    }
    Ok(())
}

/// One `bench physics --json` of an executable, as a child process: its fastest-segment rate,
/// and its commanded one (`None` from a build that does not measure it).
fn child_physics_rate(exe: &std::path::Path, wingbeats: u32) -> anyhow::Result<(f64, Option<f64>)> {
    let out = std::process::Command::new(exe)
        .args(["bench", "physics", "--json", "--wingbeats"])
        .arg(wingbeats.to_string())
        .stdin(std::process::Stdio::null())
        .output()
        .with_context(|| format!("could not start {}", exe.display()))?;
    if !out.status.success() {
        anyhow::bail!(
            "{} bench physics failed ({}): {}",
            exe.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).with_context(|| {
        format!(
            "{} bench physics --json printed no JSON (is it a flyloop executable?)",
            exe.display()
        )
    })?;
    let rate = v
        .get("wingbeats_per_s")
        .and_then(serde_json::Value::as_f64)
        .with_context(|| format!("{}: no wingbeats_per_s in its JSON", exe.display()))?;
    let commanded = v
        .get("commanded_wingbeats_per_s")
        .and_then(serde_json::Value::as_f64);
    Ok((rate, commanded))
}

/// The median of the commanded rates when every round has one.
fn commanded_median(v: &[Option<f64>]) -> Option<f64> {
    let all: Option<Vec<f64>> = v.iter().copied().collect();
    all.filter(|a| !a.is_empty()).map(|a| median(&a))
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n.is_multiple_of(2) {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    } else {
        s[n / 2]
    }
}

/// Side-by-side measurement: this executable and `base`, alternately (ABBA order), each
/// running `bench physics` as a child process.
fn bench_physics_against(
    args: &BenchPhysics,
    base: &std::path::Path,
    out: &mut dyn Write,
) -> anyhow::Result<()> {
    let this = std::env::current_exe().context("cannot find this executable")?;
    if !base.is_file() {
        anyhow::bail!("--baseline {}: no such executable", base.display());
    }
    let rounds = args.rounds.max(1);
    let (mut new, mut old) = (Vec::new(), Vec::new());
    let (mut new_c, mut old_c) = (Vec::new(), Vec::new());
    let mut err = std::io::stderr().lock();
    for k in 0..rounds {
        let order: [bool; 2] = if k.is_multiple_of(2) {
            [true, false]
        } else {
            [false, true]
        };
        for is_new in order {
            if is_new {
                let (r, c) = child_physics_rate(&this, args.wingbeats)?;
                new.push(r);
                new_c.push(c);
            } else {
                let (r, c) = child_physics_rate(base, args.wingbeats)?;
                old.push(r);
                old_c.push(c);
            }
        }
        writeln!(
            err,
            "round {}: this {:.0} wingbeats/s, baseline {:.0} wingbeats/s, ratio {:.3}",
            k + 1,
            new[k as usize],
            old[k as usize],
            new[k as usize] / old[k as usize]
        )?;
    }
    let paired: Vec<f64> = new.iter().zip(&old).map(|(a, b)| a / b).collect();
    let ratio = median(&new) / median(&old);
    let lo = paired.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = paired.iter().copied().fold(0.0, f64::max);
    let pass = ratio >= PHYSICS_SPEEDUP_TARGET;
    let (this_c, base_c) = (commanded_median(&new_c), commanded_median(&old_c));
    let commanded_ratio = this_c.zip(base_c).map(|(a, b)| a / b);
    if args.json {
        let j = serde_json::json!({
            "this": this.display().to_string(),
            "baseline": base.display().to_string(),
            "wingbeats_per_round": args.wingbeats,
            "rounds": rounds,
            "this_wingbeats_per_s": new,
            "baseline_wingbeats_per_s": old,
            "this_median": median(&new),
            "baseline_median": median(&old),
            "ratio": ratio,
            "ratio_per_round_min": lo,
            "ratio_per_round_max": hi,
            "target": PHYSICS_SPEEDUP_TARGET,
            "pass": pass,
            "this_commanded_wingbeats_per_s": new_c,
            "baseline_commanded_wingbeats_per_s": old_c,
            "this_commanded_median": this_c,
            "baseline_commanded_median": base_c,
            "commanded_ratio": commanded_ratio,
        });
        writeln!(out, "{}", serde_json::to_string_pretty(&j)?)?;
    } else {
        writeln!(
            out,
            "this build {:.0} wingbeats/s, baseline {} {:.0} wingbeats/s (medians of {} alternating rounds, each the fastest of 10 segments of {} wingbeats, one core); ratio {:.3} (per round {:.3} to {:.3}); target {:.1}: {}",
            median(&new),
            base.display(),
            median(&old),
            rounds,
            args.wingbeats / 10,
            ratio,
            lo,
            hi,
            PHYSICS_SPEEDUP_TARGET,
            if pass { "met" } else { "NOT met" }
        )?;
        match (this_c, base_c) {
            (Some(a), Some(b)) => writeln!(
                out,
                "commanded wingstroke: this build {a:.0} wingbeats/s, baseline {b:.0} wingbeats/s; ratio {:.3}",
                a / b
            )?,
            (Some(a), None) => writeln!(
                out,
                "commanded wingstroke: this build {a:.0} wingbeats/s; the baseline prints no commanded rate"
            )?,
            _ => {}
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_benchmarks_say_what_they_compare_against_and_the_verdict() {
        let v = physics_verdict(6200.0);
        assert!(
            v.contains("target of 5000 wingbeats/s") && v.contains(": met (1.24x"),
            "{v}"
        );
        assert!(physics_verdict(4000.0).contains("NOT met (0.80x"));
    }

    /// A baseline that prints no commanded rate (an older build) gives no commanded median,
    /// and so no commanded ratio; with every round's rate it is the median.
    #[test]
    fn a_missing_commanded_rate_gives_no_commanded_median() {
        assert_eq!(commanded_median(&[Some(1.0), None, Some(3.0)]), None);
        assert_eq!(commanded_median(&[]), None);
        assert_eq!(
            commanded_median(&[Some(1.0), Some(5.0), Some(3.0)]),
            Some(3.0)
        );
    }
}
