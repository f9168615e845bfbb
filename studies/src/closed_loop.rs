//! The fly's closed loop as a [`PeriodicLoop`]: the sim, sensor and circuit stages of the
//! in-process twin ([`flight::twin::Twin`]), driven interval by interval in the twin's order, restarted from copies of
//! one state at a period boundary (see [`sim::analysis::closed_loop`] for the method).
//!
//! The period is the least common multiple of the wingbeat and `Ts` (`Ts = p/q` wingbeats in
//! lowest terms: `p` wingbeats, `q` measurements). The coordinates of the loop's state at a
//! period boundary:
//!
//! - the body's longitudinal state `[U_x, U_z, theta, omega]` (world forward and vertical
//!   velocity, pitch, pitch rate); the lateral states stay zero by the wings' mirror symmetry
//!   and the commands' (the circuits analysed drive symmetric modes), position does not enter
//!   the dynamics (circuits that read the altitude are refused);
//! - the command memory of every mode the circuit drives: the amplitude held, then the level of
//!   every blend running or pending (commands computed and not yet acting);
//! - the circuit's delay lines and plastic weights (its node activities are overwritten at
//!   every update before they are read, so they carry nothing over).
//!
//! Not a coordinate: the sensors' integrated attitude is perturbed with the body (its error
//! against the true attitude, the integral's memory, is kept). That error is a neutral
//! direction of the gyro loop: an offset of the sensed pitch moves the whole controlled flight
//! to another steady state, a multiplier of exactly 1 that says nothing about stability.

use crate::bounds::{above, number, whole};
use anyhow::{bail, Context};
use flight::scenario::set_dotted;
use flight::twin::{Observer, Twin, Unobserved};
use glam::{DQuat, DVec3};
use protocol::sensors_to_circuit::Afferent;
use sim::analysis::closed_loop::{
    analyze_loop, rational, ClosedLoopAnalysis, NoOrbit, PeriodicLoop,
};
use sim::analysis::floquet::ShootingOptions;
use sim::process::{SimSettings, SimStage};
use sim::{euler_rad, BodyState, FlightSim};
use std::path::{Path, PathBuf};

/// The run id of the analysis' stages (they check it in every header).
const RUN_ID: u64 = 0xF10C_0E7A_0000_0001;

/// Largest denominator of `Ts = p/q` accepted.
pub const MAX_DENOMINATOR: u64 = 1024;

/// The delays the commands of one period act with, as the schedule flies them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AppliedDelay {
    /// Smallest and largest applied delay over the period's measurements, wingbeats.
    pub min_wb: f64,
    pub max_wb: f64,
    /// Commands acting later than asked (0 on every schedule this version flies).
    pub raised: u64,
}

impl AppliedDelay {
    /// "0.25 wingbeat(s)", or the range when the rounding to a step differs between samples.
    pub fn describe(&self) -> String {
        let r = |x: f64| (x * 1e6).round() / 1e6;
        if (self.max_wb - self.min_wb).abs() < 1e-9 {
            format!("{} wingbeat(s)", r(self.min_wb))
        } else {
            format!(
                "{} to {} wingbeat(s) (Td rounded up to the next integration step)",
                r(self.min_wb),
                r(self.max_wb)
            )
        }
    }
}

/// The applied delay of the first `measurements` measurements of `sched`.
pub fn applied_delay(sched: &protocol::schedule::Schedule, measurements: u64) -> AppliedDelay {
    let spw = sched.steps_per_wingbeat() as f64;
    let mut out = AppliedDelay {
        min_wb: f64::INFINITY,
        max_wb: f64::NEG_INFINITY,
        raised: 0,
    };
    for m in 0..measurements.max(1) {
        let a = sched.action(m);
        let d = a.step as f64 / spw - sched.sensing_time_wb(m);
        out.min_wb = out.min_wb.min(d);
        out.max_wb = out.max_wb.max(d);
        out.raised += a.raised as u64;
    }
    out
}

/// The loop's period for a sensing interval `ts` (wingbeats), `p` for `ts = p/q`.
pub fn period_of(ts: f64) -> Option<u64> {
    rational(ts, MAX_DENOMINATOR).map(|(p, _)| p)
}

/// What every loop of one scenario shares: the resolved table (perturbation removed) and the
/// trimmed flight on its hover start.
#[derive(Debug, Clone)]
pub struct LoopSetup {
    table: toml::Table,
    base_dir: PathBuf,
    flight: FlightSim,
}

impl LoopSetup {
    /// The scenario's loop around its unperturbed flight: the `[perturbation]` section is left
    /// out (the orbit is sought near hover).
    pub fn new(table: &toml::Table, base_dir: &Path) -> anyhow::Result<Self> {
        let mut table = table.clone();
        table.remove("perturbation");
        table.remove("gusts");
        let settings = SimSettings::from_table(&table, base_dir)?;
        let flight = FlightSim::new(&settings.setup).context("cannot set up the flight")?;
        Ok(Self {
            table,
            base_dir: base_dir.to_path_buf(),
            flight,
        })
    }

    /// The table with `--set`-style overrides.
    pub fn with(&self, sets: &[(&str, String)]) -> anyhow::Result<LoopSetup> {
        let mut s = self.clone();
        for (k, v) in sets {
            set_dotted(&mut s.table, k, v)?;
        }
        Ok(s)
    }

    pub fn table(&self) -> &toml::Table {
        &self.table
    }
}

/// One coordinate of the circuit's memory.
#[derive(Debug, Clone)]
enum CircuitKey {
    Delay(String, usize),
    Weight(String),
}

/// The fly's loop at one schedule.
#[derive(Debug, Clone)]
pub struct FlyLoop {
    period_wb: u64,
    measurements_per_period: u64,
    slots: Vec<(usize, &'static str)>,
    levels: usize,
    circuit_keys: Vec<CircuitKey>,
    frequency_hz: f64,
}

/// Runs the exchanges of the next `wingbeats` wingbeats ([`Twin::wingbeats`]).
pub fn run_wingbeats(st: &mut Twin, wingbeats: u64) -> anyhow::Result<()> {
    st.wingbeats(wingbeats, &mut Unobserved)
}

impl FlyLoop {
    /// The loop of `setup`'s scenario and its state at a period boundary after enough periods
    /// from the hover start for the delay line to fill. Refuses a `Ts` that is not `p/q` with
    /// `q <= 1024`, or whose period exceeds `max_period_wb` wingbeats.
    pub fn new(setup: &LoopSetup, max_period_wb: u64) -> anyhow::Result<(FlyLoop, Twin)> {
        let settings = SimSettings::from_table(&setup.table, &setup.base_dir)?;
        let sched = settings.schedule.clone();
        let ts = sched.sensing_interval_wb;
        let Some((p, q)) = rational(ts, MAX_DENOMINATOR) else {
            bail!(
                "schedule.sensing_interval_wingbeats = {ts}: the closed-loop analysis needs a \
                 rational Ts = p/q wingbeats with q <= {MAX_DENOMINATOR} (the loop is periodic \
                 over p wingbeats)"
            );
        };
        if p > max_period_wb {
            bail!(
                "schedule.sensing_interval_wingbeats = {ts} = {p}/{q}: the loop's period, the \
                 least common multiple of the wingbeat and Ts, is {p} wingbeats, above \
                 --max-period-wingbeats = {max_period_wb}"
            );
        }
        let sim = SimStage::headless(setup.flight.clone(), settings, RUN_ID);
        let mut st = Twin::from_table(sim, &setup.table, &setup.base_dir, RUN_ID)?;
        let circuit = &st.circuit;
        if circuit
            .stage
            .circuit()
            .input_afferents()
            .contains(&Afferent::Altitude)
        {
            bail!(
                "circuit {:?} reads the altitude, which is not periodic: the closed-loop \
                 analysis leaves position out",
                circuit.stage.circuit().name()
            );
        }
        let slots: Vec<(usize, &'static str)> = circuit
            .stage
            .output_modes()
            .iter()
            .map(|m| (m.slot(), m.name()))
            .collect();
        // Warm up: whole periods from the hover start until the commands in the delay and the
        // blends have their steady number (and the circuit's delay lines are full).
        let warm_wb = sched.delay_wb + ts + sched.blend_wb + 2.0;
        let periods = ((warm_wb / p as f64).ceil() as u64).max(1);
        run_wingbeats(&mut st, periods * p)?;
        st.sensors
            .stage
            .clone()
            .rebase_last_sample(&st.sim.flight().sample())
            .map_err(|e| {
                anyhow::anyhow!(
                    "sensors.kind = {:?}: the closed-loop analysis cannot perturb this sensor: {e}",
                    st.sensors.stage.config().kind.name()
                )
            })?;
        let snap = st.circuit.stage.snapshot();
        let mut circuit_keys = Vec::new();
        for (name, line) in &snap.delay_lines {
            circuit_keys.extend((0..line.len()).map(|i| CircuitKey::Delay(name.clone(), i)));
        }
        circuit_keys.extend(snap.weights.keys().map(|k| CircuitKey::Weight(k.clone())));
        let levels = slots
            .first()
            .map(|(s, _)| st.sim.flight().command_levels(*s).len())
            .unwrap_or(0);
        let lp = FlyLoop {
            period_wb: p,
            measurements_per_period: q,
            slots,
            levels,
            circuit_keys,
            frequency_hz: st.sim.flight().wingbeat_frequency_hz(),
        };
        Ok((lp, st))
    }

    pub fn period_wingbeats(&self) -> u64 {
        self.period_wb
    }

    pub fn measurements_per_period(&self) -> u64 {
        self.measurements_per_period
    }
}

impl PeriodicLoop for FlyLoop {
    type State = Twin;

    fn names(&self) -> Vec<String> {
        let mut v: Vec<String> = [
            "U_x (forward) m/s",
            "U_z (vertical) m/s",
            "pitch rad",
            "pitch rate / wingbeat frequency, rad",
        ]
        .map(String::from)
        .to_vec();
        for (_, name) in &self.slots {
            v.push(format!("{name} held"));
            v.extend((1..self.levels).map(|j| format!("{name} command {j} in the delay")));
        }
        for k in &self.circuit_keys {
            v.push(match k {
                CircuitKey::Delay(n, i) => format!("circuit delay line {n}[{i}]"),
                CircuitKey::Weight(n) => format!("circuit plastic weight {n}"),
            });
        }
        v
    }

    /// 1 in every coordinate: m/s, rad, the pitch rate in rad per 1/f (the rate divided by
    /// the wingbeat frequency `f`, so that the shooting's acceptance, which is absolute in each
    /// coordinate, means the same for the rate as for the pitch: with the rate in rad/s a
    /// residual of 1e-3 rad/s, 4e-6 of the scaled target, refused a converged orbit), and the
    /// commands' and circuit's own units.
    fn scales(&self) -> Vec<f64> {
        vec![1.0; self.names().len()]
    }

    fn encode(&self, st: &Twin) -> anyhow::Result<Vec<f64>> {
        let b = st.sim.flight().state();
        let mut x = vec![
            b.velocity_m_s.x,
            b.velocity_m_s.z,
            euler_rad(b.attitude)[0],
            -b.omega_body_rad_s.y / self.frequency_hz,
        ];
        for (slot, name) in &self.slots {
            let l = st.sim.flight().command_levels(*slot);
            if l.len() != self.levels {
                bail!(
                    "{name}: {} command levels at a period boundary, expected {} (the schedule \
                     is not periodic over {} wingbeats)",
                    l.len(),
                    self.levels,
                    self.period_wb
                );
            }
            x.extend(l);
        }
        let snap = st.circuit.stage.snapshot();
        for k in &self.circuit_keys {
            x.push(match k {
                CircuitKey::Delay(n, i) => snap.delay_lines[n][*i],
                CircuitKey::Weight(n) => snap.weights[n],
            });
        }
        Ok(x)
    }

    fn decode(&self, base: &Twin, x: &[f64]) -> anyhow::Result<Twin> {
        let mut st = base.clone();
        let b = st.sim.flight().state();
        st.sim.set_body_state(BodyState {
            position_m: b.position_m,
            velocity_m_s: DVec3::new(x[0], 0.0, x[1]),
            attitude: DQuat::from_rotation_y(-x[2]),
            omega_body_rad_s: DVec3::new(0.0, -x[3] * self.frequency_hz, 0.0),
        });
        let sample = st.sim.flight().sample();
        st.sensors
            .stage
            .rebase_last_sample(&sample)
            .map_err(|e| anyhow::anyhow!("sensors: {e}"))?;
        let mut i = 4;
        for (slot, _) in &self.slots {
            let now = st.sim.flight().command_levels(*slot);
            for (j, level) in now.iter().enumerate() {
                let h = x[i] - level;
                if h != 0.0 {
                    st.sim.shift_command_level(j, *slot, h);
                }
                i += 1;
            }
        }
        if !self.circuit_keys.is_empty() {
            let mut snap = st.circuit.stage.snapshot();
            for k in &self.circuit_keys {
                match k {
                    CircuitKey::Delay(n, j) => {
                        if let Some(line) = snap.delay_lines.get_mut(n) {
                            line[*j] = x[i];
                        }
                    }
                    CircuitKey::Weight(n) => {
                        snap.weights.insert(n.clone(), x[i]);
                    }
                }
                i += 1;
            }
            st.circuit.stage.restore(&snap);
        }
        Ok(st)
    }

    fn run_period(&self, st: &mut Twin) -> anyhow::Result<()> {
        run_wingbeats(st, self.period_wb)
    }

    fn period(&self) -> f64 {
        self.period_wb as f64
    }
}

/// A nonlinear flight through the same stages, in the twin's order, from the hover start
/// pitched up by `pitch_deg` (as `perturbation.pitch_deg` starts a run): the pitch error from
/// the trimmed pitch, degrees, at every whole wingbeat `0..=wingbeats`.
pub fn fly_pitch(setup: &LoopSetup, pitch_deg: f64, wingbeats: u64) -> anyhow::Result<Vec<f64>> {
    let settings = SimSettings::from_table(&setup.table, &setup.base_dir)?;
    let mut flight = setup.flight.clone();
    let s = flight.state();
    let pitch = euler_rad(s.attitude)[0] + pitch_deg.to_radians();
    flight.set_state(BodyState {
        position_m: DVec3::ZERO,
        velocity_m_s: s.velocity_m_s,
        attitude: DQuat::from_rotation_y(-pitch),
        omega_body_rad_s: s.omega_body_rad_s,
    });
    let reference = flight.reference_pitch_rad();
    let sim = SimStage::headless(flight, settings, RUN_ID);
    let mut st = Twin::from_table(sim, &setup.table, &setup.base_dir, RUN_ID)?;
    // As a run's timeseries.csv and sim.json have them: degrees first, then the difference.
    let error = |st: &Twin| {
        euler_rad(st.sim.flight().state().attitude)[0].to_degrees() - reference.to_degrees()
    };
    let mut out = vec![error(&st)];
    for _ in 0..wingbeats {
        run_wingbeats(&mut st, 1)?;
        out.push(error(&st));
    }
    Ok(out)
}

/// The verdict of a flight's pitch error at whole wingbeats, for a loop periodic over
/// `period` wingbeats: the flight settles on a periodic orbit (true) when over the last
/// quarter of the flight the pitch error stays within 20 degrees and its change over one
/// period, `e[n] - e[n - period]`, is smaller in size than over the first quarter.
pub fn flight_decays(pitch_error_deg: &[f64], period: usize) -> bool {
    let p = period.max(1);
    let d: Vec<f64> = (p..pitch_error_deg.len())
        .map(|n| (pitch_error_deg[n] - pitch_error_deg[n - p]).abs())
        .map(|v| if v.is_finite() { v } else { f64::INFINITY })
        .collect();
    let n = d.len();
    if n < 4 {
        return false;
    }
    let env = |r: std::ops::Range<usize>| d[r].iter().fold(0.0f64, |m, v| m.max(*v));
    let late = pitch_error_deg[pitch_error_deg.len() * 3 / 4..]
        .iter()
        .all(|e| e.abs() < 20.0);
    late && env(3 * n / 4..n) < env(0..n / 4)
}

/// Shooting settings of the closed-loop analysis: the open-loop defaults with the scaled
/// target at 1e-11 (the loop's map is a longer computation than one wingbeat's) and the
/// acceptance at 1e-4 in each coordinate's unit: where a real multiplier is close to +1 the
/// Newton matrix `M - I` is nearly singular and the iteration stalls at residuals of about
/// 1e-7 rad (the multipliers of the best iterate are then still those of the orbit to that
/// order; `orbit_converged` says so).
pub fn shooting(fd_eps: f64) -> ShootingOptions {
    ShootingOptions {
        tolerance: 1e-11,
        accept: 1e-4,
        fd_eps,
        ..ShootingOptions::default()
    }
}

/// The largest modulus among the modes the pitch loop acts on: every multiplier except those
/// whose eigenvector is largest, relative to the coordinates' scales, in the vertical velocity
/// (the heave mode, which a loop on the stroke offset hardly touches: 0.9817 over one
/// wingbeat, open loop and at nearly every gain).
pub fn pitch_modulus(a: &ClosedLoopAnalysis) -> f64 {
    a.modes
        .iter()
        .filter(|m| {
            let top = m
                .vector
                .iter()
                .zip(&a.scales)
                .map(|(c, s)| c.norm() / s)
                .enumerate()
                .max_by(|x, y| x.1.total_cmp(&y.1))
                .map(|(i, _)| i);
            top != Some(1)
        })
        .map(|m| m.modulus())
        .fold(0.0, f64::max)
}

/// The mean body pitch over the next `wingbeats` wingbeats of `st`, rad: every integration
/// step of each regular interval, both ends included, as the sensors receive them when no
/// boundary is added (a boundary the schedule adds inside an interval does not count its
/// sample twice, and an exchange of no step counts nothing, so the mean does not depend on
/// the delay's exchanges).
fn mean_pitch_rad(st: &mut Twin, wingbeats: u64) -> anyhow::Result<f64> {
    /// Sums the pitch of every sample the sim publishes.
    struct MeanPitch {
        sum: f64,
        count: usize,
        regular: u64,
    }
    impl Observer for MeanPitch {
        fn interval_end(&mut self, twin: &Twin) -> anyhow::Result<()> {
            let samples = twin.record().samples();
            if samples.len() < 2 {
                return Ok(());
            }
            let skip = !samples[0].step.is_multiple_of(self.regular);
            for s in samples.iter().skip(skip as usize) {
                let q = s.quaternion_wxyz;
                self.sum += euler_rad(DQuat::from_xyzw(q[1], q[2], q[3], q[0]))[0];
                self.count += 1;
            }
            Ok(())
        }
    }
    let mut m = MeanPitch {
        sum: 0.0,
        count: 0,
        regular: u64::from(st.sim.schedule().steps_per_interval),
    };
    st.wingbeats(wingbeats, &mut m)?;
    if m.count == 0 {
        bail!("no body samples over {wingbeats} wingbeats");
    }
    Ok(m.sum / m.count as f64)
}

/// The mean body pitch of the uncontrolled hover orbit (the trimmed flight on its hover start,
/// no command) over `wingbeats` wingbeats, rad, at every integration step.
fn hover_mean_pitch_rad(setup: &LoopSetup, wingbeats: u64) -> f64 {
    let mut f = setup.flight.clone();
    let n = wingbeats * f.steps_per_wingbeat() as u64;
    let mut sum = 0.0;
    for _ in 0..n {
        f.step();
        sum += euler_rad(f.state().attitude)[0];
    }
    sum / n as f64
}

/// The controlled orbit's steady pitch offset, degrees: its mean pitch over one period minus
/// the uncontrolled hover orbit's mean pitch over as many wingbeats (nose up positive). The
/// within-wingbeat rocking, the same on both orbits to first order, cancels; what is left is
/// the attitude the controller holds the fly at on its steady orbit.
pub fn steady_pitch_offset_deg(
    setup: &LoopSetup,
    lp: &FlyLoop,
    base: &Twin,
    a: &ClosedLoopAnalysis,
) -> anyhow::Result<f64> {
    let mut st = lp.decode(base, &a.orbit.x)?;
    let orbit = mean_pitch_rad(&mut st, lp.period_wb)?;
    Ok((orbit - hover_mean_pitch_rad(setup, lp.period_wb)).to_degrees())
}

/// The closed-loop analysis of `setup`'s scenario and its orbit's steady pitch offset
/// ([`steady_pitch_offset_deg`]).
pub fn analyze_with_offset(
    setup: &LoopSetup,
    max_period_wb: u64,
    fd_eps: f64,
) -> anyhow::Result<(FlyLoop, ClosedLoopAnalysis, f64)> {
    let (lp, base) = FlyLoop::new(setup, max_period_wb)?;
    let a = analyze_loop(&lp, base.clone(), &shooting(fd_eps))?;
    let offset = steady_pitch_offset_deg(setup, &lp, &base, &a)?;
    Ok((lp, a, offset))
}

/// The closed-loop analysis of `setup`'s scenario.
pub fn analyze(
    setup: &LoopSetup,
    max_period_wb: u64,
    fd_eps: f64,
) -> anyhow::Result<(FlyLoop, ClosedLoopAnalysis)> {
    let (lp, base) = FlyLoop::new(setup, max_period_wb)?;
    let a = analyze_loop(&lp, base, &shooting(fd_eps))?;
    Ok((lp, a))
}

// ---------------------------------------------------------------------------------------------
// `flyloop analyze closed-loop`

/// Arguments of `flyloop analyze closed-loop`.
#[derive(Debug, Clone, clap::Args)]
pub struct ClosedLoopArgs {
    /// Scenario file; default: the embedded default scenario (its perturbation is ignored).
    pub scenario: Option<PathBuf>,
    /// Override a scenario field by its dotted path, e.g.
    /// `--set schedule.delay_wingbeats=0.25`.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub sets: Vec<String>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Refuse a Ts whose period with the wingbeat (the least common multiple: p wingbeats for
    /// Ts = p/q) is longer than this, wingbeats.
    #[arg(long, default_value_t = 64, value_parser = whole(1, 100_000).parser::<u64>())]
    pub max_period_wingbeats: u64,
    /// Also find the largest stable delay Td for the scenario's Ts (scan, then bisection on
    /// the largest multiplier's modulus).
    #[arg(long)]
    pub critical_delay: bool,
    /// The critical delay against Ts over FROM:TO:STEP wingbeats (CSV and PNG/SVG in --out).
    #[arg(long, value_name = "FROM:TO:STEP")]
    pub sweep_ts: Option<String>,
    /// Largest delay searched, wingbeats.
    #[arg(long, default_value_t = 4.0, value_parser = above(0.0, flight::settings::MAX_DELAY_WINGBEATS).parser::<f64>())]
    pub max_delay_wingbeats: f64,
    /// Step of the delay scan before bisection, wingbeats.
    #[arg(long, default_value_t = 0.125, value_parser = number(1e-4, flight::settings::MAX_DELAY_WINGBEATS).parser::<f64>())]
    pub delay_scan_step: f64,
    /// Bisection stops when the bracket is this narrow, wingbeats.
    #[arg(long, default_value_t = 1.0 / 256.0, value_parser = number(1e-9, 1.0).parser::<f64>())]
    pub delay_tolerance: f64,
    /// Choose the gains: the (K_THETA, K_OMEGA) of the grid (--k-theta, --k-omega) whose pitch
    /// modes (every multiplier but the heave mode's) have the smallest largest modulus at the
    /// scenario's Ts and Td among those whose controlled orbit's steady pitch offset is at most
    /// --max-offset-deg, refined on a grid ten times finer around the best.
    #[arg(long)]
    pub tune_gains: bool,
    /// The gain rule's bound on the controlled orbit's steady pitch offset (its mean pitch
    /// minus the uncontrolled hover orbit's), degrees.
    #[arg(long, default_value_t = 0.5, value_parser = above(0.0, 90.0).parser::<f64>())]
    pub max_offset_deg: f64,
    /// Grid of K_THETA for --tune-gains, FROM:TO:STEP (rad per rad).
    #[arg(long, default_value = "-1.0:-0.05:0.05", allow_hyphen_values = true)]
    pub k_theta: String,
    /// Grid of K_OMEGA for --tune-gains, FROM:TO:STEP (rad per rad/s).
    #[arg(long, default_value = "-0.008:0.0:0.0005", allow_hyphen_values = true)]
    pub k_omega: String,
    /// Where the sweep's CSV and figures go.
    #[arg(long, default_value = "runs/analysis/closed-loop")]
    pub out: PathBuf,
    /// Threads (default: every core); results do not depend on it.
    #[arg(long, value_parser = whole(1, 1024).parser::<usize>())]
    pub jobs: Option<usize>,
    /// Relative finite-difference step of the monodromy matrix.
    #[arg(long, default_value_t = 1e-5, value_parser = above(0.0, 0.1).parser::<f64>())]
    pub fd_eps: f64,
    /// With --sweep-ts: at every Ts and every delay of FROM:TO:STEP, compare the linear
    /// verdict with a nonlinear flight from a 5-degree pitch-up start (agreement.csv).
    #[arg(long, value_name = "FROM:TO:STEP")]
    pub agreement_delays: Option<String>,
    /// Length of those flights, wingbeats.
    #[arg(long, default_value_t = 240, value_parser = whole(1, 100_000).parser::<u64>())]
    pub flight_wingbeats: u64,
}

/// `FROM:TO:STEP` to the grid values, rounded to 1e-9.
pub fn grid(s: &str, what: &str) -> anyhow::Result<Vec<f64>> {
    let p: Vec<f64> = s
        .split(':')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("{what} {s}: want FROM:TO:STEP"))?;
    if p.len() != 3 || p.iter().any(|v| !v.is_finite()) || p[2] <= 0.0 || p[1] < p[0] {
        bail!("{what} {s}: want FROM:TO:STEP with STEP > 0 and TO >= FROM");
    }
    let n = ((p[1] - p[0]) / p[2] + 1e-9).floor() as usize;
    if n > 100_000 {
        bail!("{what} {s}: more than 100000 points");
    }
    Ok((0..=n)
        .map(|i| ((p[0] + i as f64 * p[2]) * 1e9).round() / 1e9)
        .collect())
}

fn sets_of(args: &ClosedLoopArgs) -> anyhow::Result<LoopSetup> {
    let r = flight::scenario::load(args.scenario.as_deref(), &args.sets)?;
    let base = std::env::current_dir()?;
    LoopSetup::new(&r.table, &base)
}

/// The largest multiplier's modulus at delay `td` (infinite when no orbit is found: the loop
/// is not steady there).
fn modulus_at(setup: &LoopSetup, td: f64, args: &ClosedLoopArgs) -> anyhow::Result<f64> {
    let s = setup.with(&[("schedule.delay_wingbeats", format!("{td}"))])?;
    match analyze(&s, args.max_period_wingbeats, args.fd_eps) {
        Ok((_, a)) => Ok(a.max_modulus),
        Err(e) if e.downcast_ref::<NoOrbit>().is_some() => Ok(f64::INFINITY),
        Err(e) => Err(e),
    }
}

/// A critical delay (`None`: unstable at Td = 0) and the (Td, max |mu|) evaluated on the way.
type Search = (Option<f64>, Vec<(f64, f64)>);

/// The critical delay for the setup's Ts: `None` when unstable at Td = 0.
fn critical_delay(setup: &LoopSetup, args: &ClosedLoopArgs) -> anyhow::Result<Search> {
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

fn multipliers_json(a: &ClosedLoopAnalysis) -> Vec<serde_json::Value> {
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
pub fn run_closed_loop(args: &ClosedLoopArgs) -> anyhow::Result<()> {
    let setup = sets_of(args)?;
    if let Some(s) = &args.sweep_ts {
        return sweep_ts(&setup, s, args);
    }
    if args.tune_gains {
        return tune_gains(&setup, args);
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
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!(
        "closed loop: Ts = {} wingbeat(s), Td = {} wingbeat(s): periodic over {} wingbeat(s), \
         {} measurement(s); every command acts {} after its sensing time",
        sched.sensing_interval_wb,
        sched.delay_wb,
        lp.period_wingbeats(),
        lp.measurements_per_period(),
        applied.describe()
    );
    println!(
        "orbit: Newton shooting, {} iteration(s), residual {residual:.1e}{}",
        a.orbit.iterations,
        if a.orbit.converged {
            ""
        } else {
            " (stalled above the target: a multiplier is near +1)"
        }
    );
    for (n, x) in a.names.iter().zip(&a.orbit.x) {
        println!("  {n:<40} {x:+.6e}");
    }
    println!("multipliers over the period (modulus, argument in degrees, per wingbeat):");
    for m in &a.modes {
        println!(
            "  {:+.6} {:+.6}i   |mu| = {:.6}   arg = {:+8.2}   {:.6}/wingbeat",
            m.value.re,
            m.value.im,
            m.modulus(),
            m.value.arg().to_degrees(),
            m.modulus().powf(1.0 / a.period)
        );
    }
    let e = a.e_folding();
    println!(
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
    );
    println!(
        "largest modulus of the pitch modes (all but the heave mode): {:.6}",
        pitch_modulus(&a)
    );
    println!(
        "steady pitch offset (the orbit's mean pitch minus the uncontrolled hover orbit's): \
         {offset:+.3} degrees"
    );
    println!("stable: {}", a.stable());
    if let Some((c, _)) = crit {
        match c {
            Some(c) if c >= args.max_delay_wingbeats => println!(
                "critical delay: stable at every delay up to {} wingbeats",
                args.max_delay_wingbeats
            ),
            Some(c) => println!("critical delay: {c:.4} wingbeats"),
            None => println!("critical delay: none (unstable at Td = 0)"),
        }
    }
    Ok(())
}

/// Runs `f` over `items` on `jobs` threads; results in item order, whatever the threads.
fn parallel<T: Sync, R: Send>(items: &[T], jobs: usize, f: &(dyn Fn(&T) -> R + Sync)) -> Vec<R> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Mutex;
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<R>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1).min(items.len().max(1)) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= items.len() {
                    break;
                }
                let r = f(&items[i]);
                out.lock().expect("no thread panics holding the lock")[i] = Some(r);
            });
        }
    });
    out.into_inner()
        .expect("no thread panicked")
        .into_iter()
        .map(|r| r.expect("every item was computed"))
        .collect()
}

fn jobs(args: &ClosedLoopArgs) -> usize {
    args.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    })
}

/// One row of the sweep.
struct SweepRow {
    ts: f64,
    /// (Td, max |mu|, flight settles) at the agreement delays.
    checks: Vec<(f64, f64, bool)>,
    period: Option<u64>,
    critical: Result<Option<f64>, String>,
    modulus_td0: Option<f64>,
    evaluations: usize,
    wall_s: f64,
}

/// The row of one sensing interval: its critical delay and, at the agreement delays, the
/// linear verdict beside a flight's.
fn sweep_row(
    setup: &LoopSetup,
    ts: f64,
    agreement: Option<&[f64]>,
    args: &ClosedLoopArgs,
) -> SweepRow {
    let t = std::time::Instant::now();
    let run = || -> anyhow::Result<(u64, Search)> {
        let s = setup.with(&[("schedule.sensing_interval_wingbeats", format!("{ts}"))])?;
        let period = match rational(ts, MAX_DENOMINATOR) {
            Some((p, _)) => p,
            None => 0,
        };
        Ok((period, critical_delay(&s, args)?))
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
        Ok((p, (c, trace))) => SweepRow {
            checks: checks(p),
            ts,
            period: Some(p),
            critical: Ok(c),
            modulus_td0: trace.first().map(|t| t.1),
            evaluations: trace.len(),
            wall_s: t.elapsed().as_secs_f64(),
        },
        Err(e) => SweepRow {
            checks: Vec::new(),
            ts,
            period: None,
            critical: Err(format!("{e:#}")),
            modulus_td0: None,
            evaluations: 0,
            wall_s: t.elapsed().as_secs_f64(),
        },
    }
}

/// `agreement.csv`: at each (Ts, Td) checked, the linear verdict against a flight's, and the
/// share that agree away from the critical delay.
fn write_agreement(rows: &[SweepRow], args: &ClosedLoopArgs) -> anyhow::Result<()> {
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

fn sweep_ts(setup: &LoopSetup, spec: &str, args: &ClosedLoopArgs) -> anyhow::Result<()> {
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
    let mut csv = String::from(
        "Ts_wingbeats,period_wingbeats,critical_delay_wingbeats,stable_at_max_delay,max_modulus_td0,evaluations,wall_s,error\n",
    );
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
        writeln!(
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
    let stem = args.out.join("critical-delay");
    flight::plot::figure(
        &stem,
        "Critical delay of the closed loop (Floquet multipliers), 0 where unstable at every delay",
        "sensing interval Ts, wingbeats",
        &[flight::plot::Panel {
            y_label: "largest stable delay Td, wingbeats".into(),
            lines: vec![flight::plot::Line {
                label: "critical delay".into(),
                points,
            }],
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
        println!(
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
        );
    } else {
        print!("{csv}");
    }
    Ok(())
}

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

fn tune_gains(setup: &LoopSetup, args: &ClosedLoopArgs) -> anyhow::Result<()> {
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
        println!(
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
        );
    } else {
        println!(
            "gains minimising the largest pitch-mode multiplier (all but the heave mode) at Ts = {}, Td = {}, with the steady pitch offset at most {bound} degrees (grid K_THETA {}, K_OMEGA {}, {} points, then 441 points ten times finer around the best):",
            sched.sensing_interval_wb, sched.delay_wb, args.k_theta, args.k_omega, coarse.len()
        );
        for (what, b) in [("coarse", b0), ("fine", b1)] {
            println!(
                "  {what:<7} K_THETA = {:?}, K_OMEGA = {:?}: max |mu| = {:.6} ({:.6} per wingbeat), steady pitch offset {:+.3} degrees",
                b.k_theta,
                b.k_omega,
                b.pitch_modulus,
                per_wb(b.pitch_modulus),
                b.offset_deg
            );
        }
    }
    Ok(())
}
