//! Basis wingstrokes (`flyloop basis fit | check | plot`) over [`sim::basis`]: fit them by
//! regression and write the file, check a basis file on a fly, draw each mode; their text.

use crate::physics::{air_options, load_fly};
use anyhow::Context;
use flight::plot::{figure, Line, Panel};
use protocol::modes::Mode;
use sim::basis::{
    check_basis, fit_basis, reference_scales, Baseline, BasisFile, CheckOptions, FitOptions,
    ModeCheck, ANGLES, COMPONENTS,
};
use sim::{AeroOptions, Fly};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The fly (default: the basis file's, else cornell) and the air, as named on the command line.
#[derive(Debug, Clone)]
pub struct FlyArgs {
    pub fly: Option<String>,
    /// Translational coefficients (`--aero`).
    pub aero: String,
    /// Aerodynamic terms (`--terms`).
    pub terms: String,
}

/// Options of the fit.
#[derive(Debug, Clone)]
pub struct FitArgs {
    pub air: FlyArgs,
    /// Tethered wingstrokes (a multiple of 4).
    pub samples: usize,
    pub seed: u64,
    /// Legendre degree of each perturbation curve.
    pub degree: usize,
    /// Perturbation bounds of stroke, deviation and wing pitch, deg.
    pub bounds_deg: Vec<f64>,
    pub samples_per_wingbeat: u32,
    /// Output basis file (JSON).
    pub out: PathBuf,
}

/// Options of the check.
#[derive(Debug, Clone)]
pub struct CheckArgs {
    pub file: PathBuf,
    pub air: FlyArgs,
    /// Check amplitude as a fraction of W R (torques) or W (forces).
    pub amplitude: f64,
    pub json: bool,
}

/// Options of the drawing.
#[derive(Debug, Clone)]
pub struct PlotArgs {
    pub file: PathBuf,
    pub air: FlyArgs,
    /// Amplitude drawn, as a fraction of W R (torques) or W (forces); rad for other modes.
    pub amplitude: f64,
    /// Output directory; default: next to the file.
    pub out: Option<PathBuf>,
}

fn air(args: &FlyArgs, file_fly: Option<&str>) -> anyhow::Result<(Fly, String, AeroOptions)> {
    let label = args
        .fly
        .clone()
        .or(file_fly.map(str::to_string))
        .unwrap_or_else(|| "cornell".to_string());
    let fly = load_fly(&label)?;
    let aero = air_options(&args.aero, &args.terms)?;
    Ok((fly, label, aero))
}

/// The regeneration command of a fit, as written into the file's header.
fn command_line(a: &FitArgs, label: &str) -> String {
    let mut s = format!(
        "flyloop basis fit --fly {label} --samples {} --seed {} --degree {} --bounds-deg {},{},{} --samples-per-wingbeat {}",
        a.samples,
        a.seed,
        a.degree,
        a.bounds_deg[0],
        a.bounds_deg[1],
        a.bounds_deg[2],
        a.samples_per_wingbeat
    );
    if a.air.aero != "dickinson1999" {
        s += &format!(" --aero {}", a.air.aero);
    }
    if a.air.terms != "translational,rotational,added-mass" {
        s += &format!(" --terms {}", a.air.terms);
    }
    s + &format!(" --out {}", a.out.display())
}

/// Fits a basis and writes it; the fit's quality to `out`.
pub fn fit(a: &FitArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let (fly, label, aero) = air(&a.air, None)?;
    if a.bounds_deg.len() != 3 {
        anyhow::bail!("--bounds-deg takes three values: stroke,deviation,pitch");
    }
    let baseline = Baseline::trimmed(&fly, &aero).with_context(|| format!("trimming {label}"))?;
    let opts = FitOptions {
        seed: a.seed,
        samples: a.samples,
        degree: a.degree,
        bounds_deg: [a.bounds_deg[0], a.bounds_deg[1], a.bounds_deg[2]],
        samples_per_wingbeat: a.samples_per_wingbeat,
        ..Default::default()
    };
    let mut basis = fit_basis(&fly, &label, &baseline, &aero, &opts)?;
    basis
        .header
        .push(format!("Regenerate with: {}", command_line(a, &label)));
    basis.write(&a.out)?;
    eprintln!("wrote {}", a.out.display());
    if let Some(fit) = &basis.fit {
        writeln!(
            out,
            "fit: {} tethered wingstrokes, {} unknowns per component, ridge lambda {} (5-fold cross-validation)",
            fit.samples, fit.unknowns, fit.ridge_lambda
        )?;
        writeln!(out, "R^2 (all samples; odd part):")?;
        for (i, c) in COMPONENTS.iter().enumerate() {
            writeln!(out, "  {c:<15} {:.6}  {:.8}", fit.r2[i], fit.r2_odd[i])?;
        }
        print_checks(out, &fit.checks)?;
        for c in &fit.checks {
            let g = c.gain_error.unwrap_or(0.0);
            if g > 0.1 || c.max_cross_talk > 0.1 {
                eprintln!(
                    "warning: {} misses its gain by {g:.3} with cross-talk {:.3} at {} of its reference; \
                     try a higher --degree or more --samples",
                    c.mode, c.max_cross_talk, CheckOptions::default().amplitude_reference
                );
            }
        }
    }
    Ok(())
}

fn print_checks(out: &mut dyn Write, checks: &[ModeCheck]) -> anyhow::Result<()> {
    writeln!(
        out,
        "{:<22} {:>10} {:>15} {:>22} {:>12}",
        "mode", "gain_error", "max_cross_talk", "into", "linear_up_to"
    )?;
    for c in checks {
        let unit = Mode::from_name(&c.mode).map(|m| m.unit()).unwrap_or("");
        let gain = c
            .gain_error
            .map(|g| format!("{g:.4}"))
            .unwrap_or_else(|| "-".to_string());
        writeln!(
            out,
            "{:<22} {:>10} {:>15.4} {:>22} {:>12.3e} {unit} ({:.3} of W R or W)",
            c.mode,
            gain,
            c.max_cross_talk,
            c.max_cross_talk_into,
            c.linear_up_to,
            c.linear_up_to_reference
        )?;
    }
    Ok(())
}

/// Checks a basis file on a fly; the report to `out`.
pub fn check(a: &CheckArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let basis =
        BasisFile::load(&a.file).with_context(|| format!("reading {}", a.file.display()))?;
    let (fly, label, aero) = air(&a.air, basis.fly.as_deref())?;
    if !(a.amplitude.is_finite() && a.amplitude > 0.0) {
        anyhow::bail!("--amplitude must be positive");
    }
    let baseline = Baseline::trimmed(&fly, &aero).with_context(|| format!("trimming {label}"))?;
    let checks = check_basis(
        &fly,
        &baseline,
        &aero,
        &basis,
        &CheckOptions {
            amplitude_reference: a.amplitude,
            ..Default::default()
        },
    )?;
    if a.json {
        let v = serde_json::json!({
            "file": a.file.display().to_string(),
            "fly": label,
            "components": COMPONENTS,
            "modes": checks,
        });
        writeln!(out, "{}", serde_json::to_string_pretty(&v)?)?;
    } else {
        writeln!(
            out,
            "basis {} on fly {label} (per unit amplitude; cross-talk with forces over W and torques over W R)",
            a.file.display()
        )?;
        for c in &checks {
            writeln!(
                out,
                "{}: {}",
                c.mode,
                COMPONENTS
                    .iter()
                    .zip(c.per_unit)
                    .map(|(n, v)| format!("{n} {v:.4e}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )?;
        }
        print_checks(out, &checks)?;
    }
    Ok(())
}

/// Draws each mode of a basis file against the baseline (PNG and SVG).
pub fn plot(a: &PlotArgs) -> anyhow::Result<()> {
    let basis =
        BasisFile::load(&a.file).with_context(|| format!("reading {}", a.file.display()))?;
    let (fly, label, aero) = air(&a.air, basis.fly.as_deref())?;
    let baseline = Baseline::trimmed(&fly, &aero).with_context(|| format!("trimming {label}"))?;
    let dir = match &a.out {
        Some(d) => d.clone(),
        None => a
            .file
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from(".")),
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let shapes = basis.mode_shapes(&a.file.display().to_string())?;
    let scales = reference_scales(&fly);
    let stem = a
        .file
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "basis".to_string());
    let f = baseline.kinematics.frequency_hz;
    for (shape, m) in shapes.iter().zip(&basis.modes) {
        let unit = sim::basis::TARGETS
            .iter()
            .position(|t| t.slot() == shape.slot)
            .map(|i| scales[i])
            .unwrap_or(1.0);
        let amp = a.amplitude * unit;
        let mut panels = Vec::new();
        for (k, angle) in ANGLES.iter().enumerate() {
            let mut lines = Vec::new();
            for (w, wing) in ["right", "left"].iter().enumerate() {
                let n = 400;
                let base: Vec<(f64, f64)> = (0..=n)
                    .map(|j| {
                        let frac = j as f64 / n as f64;
                        let v = baseline.kinematics.wings[w].eval(frac.min(1.0 - 1e-12), f)[k][0];
                        (frac, v.to_degrees())
                    })
                    .collect();
                let with: Vec<(f64, f64)> = base
                    .iter()
                    .map(|&(frac, v)| {
                        let d = shape.curves[w][k]
                            .as_ref()
                            .map(|c| c.eval_phase(frac.min(1.0 - 1e-12), f)[0])
                            .unwrap_or(0.0);
                        (frac, v + (amp * d).to_degrees())
                    })
                    .collect();
                lines.push(Line {
                    label: format!("{wing} baseline"),
                    points: base,
                });
                lines.push(Line {
                    label: format!("{wing} + mode"),
                    points: with,
                });
            }
            panels.push(Panel {
                y_label: format!("{angle} (deg)"),
                lines,
                ..Panel::default()
            });
        }
        let unit_name = Mode::from_name(&m.name).map(|m| m.unit()).unwrap_or("");
        let title = format!(
            "{}: baseline and baseline + {:.3e} {unit_name} x mode ({label})",
            m.name, amp
        );
        let out = dir.join(format!("{stem}-{}", m.name));
        figure(&out, &title, "wingbeat phase", &panels)?;
        eprintln!("wrote {}.png and .svg", out.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small fit writes a loadable file whose header carries the command that regenerates
    /// it; check and plot read it back (the plot as PNG and SVG per mode).
    #[test]
    fn fit_check_plot_round_trip() {
        let dir = std::env::temp_dir().join(format!("flyloop-basis-cmds-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("small.json");
        let air = FlyArgs {
            fly: None,
            aero: "dickinson1999".into(),
            terms: "translational,rotational,added-mass".into(),
        };
        let fit_args = FitArgs {
            air: air.clone(),
            samples: 96,
            seed: 3,
            degree: 5,
            bounds_deg: vec![3.0, 0.0, 0.0],
            samples_per_wingbeat: 64,
            out: out.clone(),
        };
        fit(&fit_args, &mut std::io::sink()).unwrap();
        let basis = BasisFile::load(&out).unwrap();
        assert_eq!(basis.modes.len(), 5);
        let regen = basis.header.last().unwrap();
        assert!(
            regen.contains("--samples 96 --seed 3 --degree 5 --bounds-deg 3,0,0"),
            "{regen}"
        );
        let mut report = Vec::new();
        check(
            &CheckArgs {
                file: out.clone(),
                air: air.clone(),
                amplitude: 0.01,
                json: true,
            },
            &mut report,
        )
        .unwrap();
        let report: serde_json::Value = serde_json::from_slice(&report).unwrap();
        assert_eq!(
            report["modes"].as_array().map(Vec::len),
            Some(5),
            "{report}"
        );
        plot(&PlotArgs {
            file: out.clone(),
            air,
            amplitude: 0.1,
            out: Some(dir.clone()),
        })
        .unwrap();
        for ext in ["png", "svg"] {
            assert!(dir.join(format!("small-basis_pitch_torque.{ext}")).exists());
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
