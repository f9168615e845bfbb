//! Where the halteres' decoded rates come from in a closed-loop flight: the evidence behind
//! the haltere decoder's design (docs/design.md, the halteres in three dimensions).
//!
//! Flies a scenario in the in-process twin (the default scenario with the `--set` overrides
//! given) and, at every whole wingbeat, splits the normal force on each haltere's base into its
//! terms (gravity, linear acceleration, angular acceleration, centrifugal, Coriolis) and puts
//! each through the decoder's whole-cycle phase-locked fit alone (the fit is linear, so the
//! terms' readings add up to the reading of their sum). The Coriolis term is split once more,
//! into the reading of the wingbeat's mean rate (the rate the decoder should report) and what
//! the rate's oscillation within the wingbeat adds (rectification). Written, one row per
//! wingbeat, to `<out>/budget.csv`: the true body rates averaged over the wingbeat and each
//! term's pitch, roll and yaw reading, rad/s.
//!
//! ```text
//! cargo run --release -p flyloop-flight --example haltere_budget -- \
//!     --out /tmp/budget --set circuit.file=pid-3axis --set sensors.kind=halteres \
//!     --set perturbation.roll_deg=1
//! ```

use anyhow::{bail, Context};
use flight::scenario;
use flight::twin::{Observer, Twin};
use glam::DVec3;
use protocol::sim_to_sensors::BodySample;
use sensors::haltere::{
    knob_forces_at, BodyMotion, HaltereGeometry, HaltereParams, KnobForces, Side, StrokeWaveform,
};
use sim::process::{SimSettings, SimStage};
use std::io::Write;
use std::path::{Path, PathBuf};

const TERMS: [&str; 11] = [
    "gravity",
    "linear_acc",
    "angular_acc",
    "centrifugal",
    "coriolis_mean_rate",
    "coriolis_oscillation",
    "total",
    "k6",
    "k10",
    "k16",
    "k10r",
];

struct Row {
    t_s: f64,
    /// Per side, per term (the first six of TERMS), the normal force over `2 m L f`.
    sig: [[f64; 6]; 2],
    /// `u_e`, `u_z`.
    reference: [f64; 2],
    omega: DVec3,
    /// Knob position and velocity relative to the body, per side.
    pv: [(DVec3, DVec3); 2],
    /// The total normal force over `2 m L f`, per side.
    total: [f64; 2],
    phase: f64,
}

fn normal_terms(f: &KnobForces, n: DVec3) -> [f64; 5] {
    [
        f.gravity.dot(n),
        f.linear_acc.dot(n),
        f.angular_acc.dot(n),
        f.centrifugal.dot(n),
        f.coriolis.dot(n),
    ]
}

fn main() -> anyhow::Result<()> {
    let mut sets = Vec::new();
    let mut out: Option<PathBuf> = None;
    let mut linearity = false;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--set" => sets.push(args.next().context("--set needs key=value")?),
            "--out" => out = Some(PathBuf::from(args.next().context("--out needs a folder")?)),
            "--linearity" => linearity = true,
            other => {
                bail!("unknown argument {other}: give --set key=value, --out DIR and --linearity")
            }
        }
    }
    if linearity {
        let resolved = scenario::load(None, &sets)?;
        return linearity_table(&resolved.table);
    }
    let out = out.context("--out DIR is required")?;
    std::fs::create_dir_all(&out)?;
    let resolved = scenario::load(None, &sets)?;
    let table = &resolved.table;
    let base = Path::new(".");
    let params = HaltereParams::dickinson_drosophila();
    let geoms = [
        HaltereGeometry::new(&params, Side::Left),
        HaltereGeometry::new(&params, Side::Right),
    ];
    let wave = StrokeWaveform::from_params(&params);
    let two_m_l = 2.0 * params.knob_mass_kg * params.stalk_length_m;
    let (sb, cb) = params.stroke_plane_tilt_rad.sin_cos();

    let run_dir = out.join("run");
    std::fs::create_dir_all(&run_dir)?;
    let settings = SimSettings::from_table(table, base)?;
    let sim = SimStage::new(settings, &run_dir, 1, 1)?;
    let twin = Twin::from_table(sim, table, base, 1)?;

    let mut csv = std::fs::File::create(out.join("budget.csv"))?;
    let mut header = String::from("wingbeat,true_pitch_rate,true_roll_rate,true_yaw_rate");
    for t in TERMS {
        for ax in ["pitch", "roll", "yaw"] {
            header.push_str(&format!(",{t}_{ax}"));
        }
    }
    writeln!(csv, "{header}")?;
    let mut obs = Budget {
        geoms,
        wave,
        two_m_l,
        sb,
        cb,
        rows: Vec::new(),
        last_step: None,
        csv,
    };
    // The closed loop as a flight flies it (the twin's interval order); the budget reads each
    // interval's record before the sensors do.
    twin.fly(&mut obs)?;
    eprintln!("wrote {}", out.join("budget.csv").display());
    Ok(())
}

/// The reading error of the decoder alone against the command each steering mode holds, for
/// command sizes from 0.025 to 0.75 rad (the efference copy's calibration flights,
/// `sensors::efference`), and what the calibrated map predicts: is the reafference linear in
/// the command, and up to which size? Printed as a markdown table, per unit of command.
fn linearity_table(table: &toml::Table) -> anyhow::Result<()> {
    use sensors::efference::{calibrate, calibration_flight, CALIBRATION_WINGBEATS, STEERING};
    let settings = SimSettings::from_table(table, Path::new("."))?;
    let params = HaltereParams::dickinson_drosophila();
    let mut setup = settings.setup.clone();
    setup.initial_pitch_offset_deg = 0.0;
    setup.initial_roll_deg = 0.0;
    setup.initial_yaw_deg = 0.0;
    setup.initial_omega_body_rad_s = [0.0; 3];
    setup.torque_pulse = None;
    setup.gusts = None;
    let cal = calibrate(&setup, &params, None, (0.5, 0.0), None)?;
    println!(
        "hover reading (body frame, rad/s): {:.4?}",
        cal.hover_reading_rad_s
    );
    let (before, after) = cal.rms_error();
    println!("map (rad/s per unit asymmetry; rows pitch, roll, yaw; columns amplitude, stroke offset, wing pitch):");
    for row in cal.map.rate_per_asymmetry {
        println!("  {:10.3} {:10.3} {:10.3}", row[0], row[1], row[2]);
    }
    println!(
        "calibration windows' RMS reading error, rad/s (pitch, roll, yaw): {before:.3?} -> {after:.3?}\n"
    );
    let hover = sim::FlightSim::new(&setup)?;
    println!("| mode | command (rad) | reading error per rad of command (pitch, roll, yaw; rad/s per rad), wingbeats 2-4 mean | left after the efference copy (rad/s) | true rate (rad/s) |");
    println!("|---|---|---|---|---|");
    for mode in STEERING {
        for c in [0.025, 0.05, 0.1, 0.2, 0.4, 0.75, -0.1, -0.4] {
            let w = calibration_flight(&hover, &params, None, mode, c, CALIBRATION_WINGBEATS, 100);
            let n = w.len() as f64;
            let mut e = [0.0; 3];
            let mut left = [0.0; 3];
            let mut tr = [0.0; 3];
            for x in &w {
                let p = cal.map.predict(&x.asymmetry);
                for i in 0..3 {
                    e[i] += x.reading_error_rad_s[i] / c / n;
                    left[i] += (x.reading_error_rad_s[i] - p[i]) / n;
                    tr[i] += x.true_rate_rad_s[i] / n;
                }
            }
            println!(
                "| {} | {c} | {:.1}, {:.1}, {:.1} | {:.2}, {:.2}, {:.2} | {:.2}, {:.2}, {:.2} |",
                mode.0, e[0], e[1], e[2], left[0], left[1], left[2], tr[0], tr[1], tr[2]
            );
        }
    }
    Ok(())
}

/// What the budget keeps between intervals: the knob geometry and the rows of the last wingbeat.
struct Budget {
    geoms: [HaltereGeometry; 2],
    wave: StrokeWaveform,
    two_m_l: f64,
    sb: f64,
    cb: f64,
    rows: Vec<Row>,
    last_step: Option<u64>,
    csv: std::fs::File,
}

impl Observer for Budget {
    fn record(&mut self, twin: &Twin) -> anyhow::Result<()> {
        let rec = twin.record();
        let f = rec.wingbeat_frequency_hz;
        let spw = (1.0 / (f * rec.dt_s)).round() as usize;
        for s in rec.samples() {
            if matches!(self.last_step, Some(l) if s.step <= l) {
                continue;
            }
            self.last_step = Some(s.step);
            self.rows
                .push(row(s, f, &self.geoms, &self.wave, self.two_m_l));
            if self.rows.len() > spw && s.step.is_multiple_of(spw as u64) {
                let w = &self.rows[self.rows.len() - spw - 1..];
                let line = budget(w, s, spw, self.sb, self.cb, &self.geoms, f, self.two_m_l);
                writeln!(self.csv, "{line}")?;
            }
        }
        Ok(())
    }
}

fn row(
    s: &BodySample,
    f: f64,
    geoms: &[HaltereGeometry; 2],
    wave: &StrokeWaveform,
    two_m_l: f64,
) -> Row {
    let motion = BodyMotion::from_sample(s);
    let stroke = wave.eval(s.wingbeat_phase);
    let scale = 1.0 / (two_m_l * f);
    let mut sig = [[0.0; 6]; 2];
    for (i, g) in geoms.iter().enumerate() {
        let terms = normal_terms(&knob_forces_at(g, stroke, &motion, f), g.n);
        for k in 0..5 {
            sig[i][k] = terms[k] * scale;
        }
    }
    let (th, d1, _) = stroke;
    let pv = [0, 1].map(|i| {
        let (p, v, _) = sensors::haltere::knob_kinematics_at(&geoms[i], stroke, f);
        (p, v)
    });
    Row {
        t_s: s.t_s,
        sig,
        reference: [d1 * th.cos(), d1 * th.sin()],
        omega: DVec3::from_array(s.omega_body_rad_s),
        pv,
        total: [0, 1].map(|i| sig[i][..5].iter().sum()),
        phase: s.wingbeat_phase,
    }
}

/// Fits `c0 + a_e u_e + a_z u_z` to `y` over the window (trapezoid weights), returns `(a_e, a_z)`.
fn fit(w: &[Row], y: impl Fn(&Row) -> f64) -> (f64, f64) {
    let n = w.len() - 1;
    let mut g = nalgebra::Matrix3::<f64>::zeros();
    let mut b = nalgebra::Vector3::<f64>::zeros();
    for (j, r) in w.iter().enumerate() {
        let wt = if j == 0 || j == n { 0.5 } else { 1.0 };
        let phi = nalgebra::Vector3::new(1.0, r.reference[0], r.reference[1]);
        g += phi * phi.transpose() * wt;
        b += phi * (wt * y(r));
    }
    let x = g.lu().solve(&b).unwrap_or_default();
    (x[1], x[2])
}

/// The model-based fit: the signal of each haltere as the normal force of a body rate that
/// is its mean plus `k` harmonics of the wingbeat on each of the haltere's two sensed axes
/// (e and z), Coriolis and angular acceleration both, plus an offset; returns the mean rate on
/// (e, z) per side.
#[allow(dead_code)]
fn model_fit(
    w: &[Row],
    k: usize,
    geoms: &[HaltereGeometry; 2],
    f: f64,
    two_m_l: f64,
) -> [[f64; 2]; 2] {
    let n = w.len() - 1;
    let mut out = [[0.0; 2]; 2];
    for side in 0..2 {
        let g = &geoms[side];
        let axes = [g.e, g.z];
        let m = g.mass_kg;
        let scale = 1.0 / (two_m_l * f);
        let nb = 1 + 2 * (1 + 2 * k);
        let mut gram = nalgebra::DMatrix::<f64>::zeros(nb, nb);
        let mut rhs = nalgebra::DVector::<f64>::zeros(nb);
        let t0 = w[0].phase;
        for (j, r) in w.iter().enumerate() {
            let wt = if j == 0 || j == n { 0.5 } else { 1.0 };
            let (p, v) = r.pv[side];
            let mut phi = vec![1.0];
            for a in axes {
                // mean rate: Coriolis only
                phi.push((v.cross(a) * (2.0 * m)).dot(g.n) * scale);
                for h in 1..=k {
                    let wh = std::f64::consts::TAU * h as f64 * f;
                    let x = std::f64::consts::TAU * h as f64 * (r.phase - t0);
                    for (om, omd) in [(x.cos(), -wh * x.sin()), (x.sin(), wh * x.cos())] {
                        let force = -(a.cross(p) * (m * omd)) + v.cross(a) * (2.0 * m * om);
                        phi.push(force.dot(g.n) * scale);
                    }
                }
            }
            let phi = nalgebra::DVector::from_vec(phi);
            gram += &phi * phi.transpose() * wt;
            rhs += &phi * (wt * r.total[side]);
        }
        let x = gram.svd(true, true).solve(&rhs, 1e-12).unwrap();
        out[side] = [x[1], x[2 + 2 * k]];
    }
    out
}

/// The rate kernel: Fourier weights `w(h)` (no mean) per side and sensed axis (e, z) whose
/// reading of the normal force is, as nearly as `harmonics` allow, the plain time mean of the
/// body rate on that axis, whatever the rate does within the wingbeat.
pub fn design_kernel(
    g: &HaltereGeometry,
    wave: &StrokeWaveform,
    harmonics: usize,
    ridge: f64,
) -> [Vec<f64>; 2] {
    let l = g.length_m;
    let bxn = g.base_m.cross(g.n);
    let (be, bz) = (bxn.dot(g.e) / l, bxn.dot(g.z) / l);
    let grid = 512;
    let nu = 2 * harmonics;
    let mut out = [vec![0.0; nu], vec![0.0; nu]];
    for (target, o) in out.iter_mut().enumerate() {
        let mut a = nalgebra::DMatrix::<f64>::zeros(2 * grid + nu, nu);
        let mut b = nalgebra::DVector::<f64>::zeros(2 * grid + nu);
        for j in 0..grid {
            let h = j as f64 / grid as f64;
            let (th, d1, _) = wave.eval(h);
            let (sn, cs) = th.sin_cos();
            for k in 0..harmonics {
                let wk = std::f64::consts::TAU * (k + 1) as f64;
                let (sk, ck) = (wk * h).sin_cos();
                for (col, (w, wd)) in [(2 * k, (ck, -wk * sk)), (2 * k + 1, (sk, wk * ck))] {
                    a[(2 * j, col)] = wd * (sn + be) - w * d1 * cs;
                    a[(2 * j + 1, col)] = wd * (-cs + bz) - w * d1 * sn;
                }
            }
            b[2 * j + target] = 1.0;
        }
        for c in 0..nu {
            a[(2 * grid + c, c)] = ridge;
        }
        let x = a.svd(true, true).solve(&b, 1e-12).unwrap();
        for c in 0..nu {
            o[c] = x[c];
        }
    }
    out
}

fn kernel_at(coef: &[f64], h: f64) -> f64 {
    let mut w = 0.0;
    for k in 0..coef.len() / 2 {
        let wk = std::f64::consts::TAU * (k + 1) as f64;
        let (sk, ck) = (wk * h).sin_cos();
        w += coef[2 * k] * ck + coef[2 * k + 1] * sk;
    }
    w
}

/// The kernel reading of the window: per side the (e, z) rates, solved so a steady rate reads
/// exactly.
fn kernel_read(
    w: &[Row],
    kernels: &[[Vec<f64>; 2]; 2],
    geoms: &[HaltereGeometry; 2],
) -> [[f64; 2]; 2] {
    let n = w.len() - 1;
    let mut out = [[0.0; 2]; 2];
    for side in 0..2 {
        let sg = geoms[side].coriolis_sign();
        let mut mean = 0.0;
        for (j, r) in w.iter().enumerate() {
            let wt = if j == 0 || j == n { 0.5 } else { 1.0 };
            mean += wt * r.total[side];
        }
        mean /= n as f64;
        let mut m = [[0.0; 2]; 2];
        let mut y = [0.0; 2];
        for (j, r) in w.iter().enumerate() {
            let wt = if j == 0 || j == n { 0.5 } else { 1.0 };
            for a in 0..2 {
                let k = kernel_at(&kernels[side][a], r.phase);
                y[a] += wt * k * (r.total[side] - mean);
                m[a][0] += wt * k * sg * r.reference[0];
                m[a][1] += wt * k * sg * r.reference[1];
            }
        }
        let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        out[side] = [
            (y[0] * m[1][1] - m[0][1] * y[1]) / det,
            (m[0][0] * y[1] - m[1][0] * y[0]) / det,
        ];
    }
    out
}

#[allow(clippy::too_many_arguments)]
fn budget(
    w: &[Row],
    s: &BodySample,
    spw: usize,
    sb: f64,
    cb: f64,
    geoms: &[HaltereGeometry; 2],
    f: f64,
    two_m_l: f64,
) -> String {
    let n = w.len() - 1;
    let mut mean = DVec3::ZERO;
    for (j, r) in w.iter().enumerate() {
        let wt = if j == 0 || j == n { 0.5 } else { 1.0 };
        mean += r.omega * wt;
    }
    mean /= n as f64;
    let _ = w[0].t_s;
    let mut line = format!("{},{},{},{}", s.step / spw as u64, -mean.y, mean.x, mean.z);
    // The Coriolis reading of the mean rate, per side: sigma (u_e Omega.e + u_z Omega_z),
    // built from the geometry (e_L, e_R) so it is the exact reading of a steady rate.
    let e = [
        DVec3::new(-sb, cb, 0.0), // left
        DVec3::new(-sb, -cb, 0.0),
    ];
    let sigma = [1.0f64, -1.0]; // -sigma_decoder: the left haltere's Coriolis sign is +1
    let mut readings = Vec::new();
    for k in 0..7 {
        let mut lat = [0.0; 2];
        let mut yaw = [0.0; 2];
        for side in 0..2 {
            // The decoder's per-side sign (coriolis_sign: +1 right, -1 left).
            let sg = -sigma[side];
            let y = |r: &Row| -> f64 {
                let ideal = sg * (r.reference[0] * mean.dot(e[side]) + r.reference[1] * mean.z);
                match k {
                    0..=3 => r.sig[side][k],
                    4 => ideal,
                    5 => r.sig[side][4] - ideal,
                    _ => r.sig[side][..5].iter().sum(),
                }
            };
            let (ae, az) = fit(w, y);
            lat[side] = sg * ae;
            yaw[side] = sg * az;
        }
        let [l, r] = lat;
        let pitch = (r - l) / (2.0 * cb);
        let roll = -(r + l) / (2.0 * sb);
        let yaw = 0.5 * (yaw[0] + yaw[1]);
        readings.push((pitch, roll, yaw));
    }
    let wave = StrokeWaveform::from_params(&HaltereParams::dickinson_drosophila());
    for (hh, ridge) in [(6usize, 1e-3), (10, 1e-3), (16, 1e-3), (10, 1e-2)] {
        let kernels = [0, 1].map(|i| design_kernel(&geoms[i], &wave, hh, ridge));
        let m = kernel_read(w, &kernels, geoms);
        let _ = (f, two_m_l);
        let (l, r) = (m[0][0], m[1][0]);
        let pitch = (r - l) / (2.0 * cb);
        let roll = -(r + l) / (2.0 * sb);
        readings.push((pitch, roll, 0.5 * (m[0][1] + m[1][1])));
    }
    for (p, r, y) in readings {
        line.push_str(&format!(",{p:.5},{r:.5},{y:.5}"));
    }
    line
}
