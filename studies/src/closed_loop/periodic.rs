//! The fly's loop as a [`PeriodicLoop`]: its setup, its state at a period boundary, its map,
//! the nonlinear flights beside it, and the analysis of one schedule.

use super::*;

/// The run id of the analysis' stages (they check it in every header).
pub(super) const RUN_ID: u64 = 0xF10C_0E7A_0000_0001;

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

/// The schedule's period for a sensing interval `ts` (wingbeats), `p` for `ts = p/q`: the
/// loop's ([`FlyLoop::period_wingbeats`]) for the ideal senses; for the halteres the loop's is
/// a multiple of it, for the decoder's own clock.
pub fn period_of(ts: f64) -> Option<u64> {
    rational(ts, MAX_DENOMINATOR).map(|(p, _)| p)
}

fn gcd(a: u64, b: u64) -> u64 {
    if b == 0 {
        a.max(1)
    } else {
        gcd(b, a % b)
    }
}

/// What every loop of one scenario shares: the resolved table (perturbation removed) and the
/// trimmed flight on its hover start.
#[derive(Debug, Clone)]
pub struct LoopSetup {
    table: toml::Table,
    pub(super) base_dir: PathBuf,
    flight: FlightSim,
    /// The body coordinates of the loop's state; `None`: chosen by the circuit
    /// ([`BodyCoordinates::of_circuit`]).
    pub coordinates: Option<BodyCoordinates>,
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
            coordinates: None,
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

/// The body coordinates of the loop's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BodyCoordinates {
    /// `[U_x, U_z, pitch, pitch rate]`: the lateral states stay zero by the wings' mirror
    /// symmetry when the circuit drives only symmetric modes and reads no lateral afferent.
    Longitudinal,
    /// `[U_x, U_y, U_z, roll, pitch, yaw, roll rate, pitch rate, yaw rate]`: the whole rigid
    /// body but its position (which does not enter the dynamics). The yaw is a coordinate
    /// because a circuit may steer on it; the heading is otherwise neutral.
    Full,
}

impl BodyCoordinates {
    pub fn parse(s: &str) -> Option<Option<BodyCoordinates>> {
        match s {
            "auto" => Some(None),
            "longitudinal" => Some(Some(BodyCoordinates::Longitudinal)),
            "full" => Some(Some(BodyCoordinates::Full)),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            BodyCoordinates::Longitudinal => "longitudinal",
            BodyCoordinates::Full => "full",
        }
    }

    /// Full when the circuit drives a mode that is not mirror-symmetric or reads a lateral
    /// afferent (roll, yaw, their rates, the lateral velocity); longitudinal otherwise.
    pub fn of_circuit(modes: &[Mode], afferents: &[Afferent]) -> BodyCoordinates {
        let lateral_mode = modes.iter().any(|m| {
            !matches!(
                m,
                Mode::StrokeOffset
                    | Mode::AmplitudeSymmetric
                    | Mode::BasisPitchTorque
                    | Mode::BasisVerticalForce
                    | Mode::BasisForwardForce
            )
        });
        let lateral_sense = afferents.iter().any(|a| {
            matches!(
                a,
                Afferent::Roll
                    | Afferent::Yaw
                    | Afferent::RollRate
                    | Afferent::YawRate
                    | Afferent::LateralVelocity
            )
        });
        if lateral_mode || lateral_sense {
            BodyCoordinates::Full
        } else {
            BodyCoordinates::Longitudinal
        }
    }
}

/// The rotation axis a coordinate, and a mode of the loop, belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Axis {
    Pitch,
    Roll,
    Yaw,
    /// The vertical-velocity mode (its eigenvector is largest in `U_z`).
    Heave,
}

impl Axis {
    /// The three rotation axes, in the order the per-axis results are written.
    pub const ROTATIONS: [Axis; 3] = [Axis::Pitch, Axis::Roll, Axis::Yaw];

    pub fn name(self) -> &'static str {
        match self {
            Axis::Pitch => "pitch",
            Axis::Roll => "roll",
            Axis::Yaw => "yaw",
            Axis::Heave => "heave",
        }
    }

    /// The axis a command mode acts on (review Fig. 6a), `None` for a mode that is not one
    /// rotation's.
    pub fn of_mode(m: Mode) -> Option<Axis> {
        match m {
            Mode::StrokeOffset | Mode::BasisPitchTorque => Some(Axis::Pitch),
            Mode::AmplitudeAsymmetry | Mode::BasisRollTorque => Some(Axis::Roll),
            Mode::WingPitchAsymmetry | Mode::BasisYawTorque => Some(Axis::Yaw),
            _ => None,
        }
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
    coordinates: BodyCoordinates,
    slots: Vec<(usize, &'static str, Option<Axis>)>,
    levels: usize,
    circuit_keys: Vec<CircuitKey>,
    /// The sensors stage's memory ([`sensors::SensorStage::memory`]): its names.
    sensor_names: Vec<String>,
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
        let modes = circuit.stage.output_modes();
        let slots: Vec<(usize, &'static str, Option<Axis>)> = modes
            .iter()
            .map(|m| (m.slot(), m.name(), Axis::of_mode(*m)))
            .collect();
        let coordinates = setup.coordinates.unwrap_or_else(|| {
            BodyCoordinates::of_circuit(&modes, &circuit.stage.circuit().input_afferents())
        });
        // Warm up: whole periods from the hover start until the commands in the delay and the
        // blends have their steady number (and the circuit's delay lines are full).
        let warm_wb = sched.delay_wb + ts + sched.blend_wb + 2.0;
        let periods = ((warm_wb / p as f64).ceil() as u64).max(1);
        run_wingbeats(&mut st, periods * p)?;
        // The sensors' own clock: the loop repeats only over a multiple of it (the haltere
        // decoder refreshes the integral's rate every 12 of the default 100 steps per
        // wingbeat, so at Ts = 1 the loop's period is 3 wingbeats: over one wingbeat the
        // flight from the orbit came back with its refreshes at other steps).
        let repeats = {
            let clock = st.sensors.stage.clock_steps();
            let steps = p * u64::from(sched.steps_per_wingbeat());
            clock / gcd(clock, steps)
        };
        let (p, q) = (p * repeats, q * repeats);
        if p > max_period_wb {
            bail!(
                "schedule.sensing_interval_wingbeats = {ts}: the loop's period, the least \
                 common multiple of the wingbeat, Ts and the sensors' clock ({} steps), is {p} \
                 wingbeats, above --max-period-wingbeats = {max_period_wb}",
                st.sensors.stage.clock_steps()
            );
        }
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
        if st.sensors.stage.config().kind == sensors::SensorKind::Halteres
            && !st.circuit.stage.circuit().sensilla_nodes().is_empty()
        {
            bail!(
                "circuit {:?} reads the haltere sensilla's spikes, events that do not change \
                 smoothly with the state: the closed-loop analysis cannot linearise them",
                st.circuit.stage.circuit().name()
            );
        }
        let lateral = coordinates == BodyCoordinates::Full;
        st.sensors.stage.memory(lateral).map_err(|e| {
            anyhow::anyhow!(
                "sensors.kind = {:?}: the closed-loop analysis cannot take this sensor's memory: {e}",
                st.sensors.stage.config().kind.name()
            )
        })?;
        let sensor_names = st.sensors.stage.memory_names(lateral);
        let snap = st.circuit.stage.snapshot();
        let mut circuit_keys = Vec::new();
        for (name, line) in &snap.delay_lines {
            circuit_keys.extend((0..line.len()).map(|i| CircuitKey::Delay(name.clone(), i)));
        }
        circuit_keys.extend(snap.weights.keys().map(|k| CircuitKey::Weight(k.clone())));
        let levels = slots
            .first()
            .map(|(s, _, _)| st.sim.flight().command_levels(*s).len())
            .unwrap_or(0);
        let lp = FlyLoop {
            period_wb: p,
            measurements_per_period: q,
            coordinates,
            slots,
            levels,
            circuit_keys,
            sensor_names,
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

    pub fn coordinates(&self) -> BodyCoordinates {
        self.coordinates
    }

    /// Whether the state has lateral coordinates (and the sensors' memory the wings' motion).
    fn lateral(&self) -> bool {
        self.coordinates == BodyCoordinates::Full
    }

    /// The number of body coordinates (the first ones of the state).
    fn body_len(&self) -> usize {
        match self.coordinates {
            BodyCoordinates::Longitudinal => 4,
            BodyCoordinates::Full => 9,
        }
    }

    /// The axis each coordinate belongs to: a rotation's angle and rate and the commands of
    /// the modes that act on it; `U_z` to the heave; the horizontal velocities and the
    /// circuit's memory to none.
    pub fn coordinate_axes(&self) -> Vec<Option<Axis>> {
        let mut v = match self.coordinates {
            BodyCoordinates::Longitudinal => {
                vec![
                    None,
                    Some(Axis::Heave),
                    Some(Axis::Pitch),
                    Some(Axis::Pitch),
                ]
            }
            BodyCoordinates::Full => vec![
                None,
                None,
                Some(Axis::Heave),
                Some(Axis::Roll),
                Some(Axis::Pitch),
                Some(Axis::Yaw),
                Some(Axis::Roll),
                Some(Axis::Pitch),
                Some(Axis::Yaw),
            ],
        };
        for (_, _, axis) in &self.slots {
            v.extend(std::iter::repeat_n(*axis, self.levels));
        }
        v.extend(std::iter::repeat_n(None, self.circuit_keys.len()));
        // The sensors' memory: the attitude errors and the rates of the integral by their
        // axis, the decoder's window to none.
        let n = self.sensor_names.len();
        if n > 0 {
            v.extend([
                Some(Axis::Pitch),
                Some(Axis::Roll),
                Some(Axis::Roll),
                Some(Axis::Pitch),
                Some(Axis::Yaw),
            ]);
            v.extend(std::iter::repeat_n(None, n - 5));
        }
        v
    }
}

impl PeriodicLoop for FlyLoop {
    type State = Twin;

    fn names(&self) -> Vec<String> {
        let body: &[&str] = match self.coordinates {
            BodyCoordinates::Longitudinal => &[
                "U_x (forward) m/s",
                "U_z (vertical) m/s",
                "pitch rad",
                "pitch rate / wingbeat frequency, rad",
            ],
            BodyCoordinates::Full => &[
                "U_x (world) m/s",
                "U_y (world) m/s",
                "U_z (vertical) m/s",
                "roll rad",
                "pitch rad",
                "yaw rad",
                "roll rate / wingbeat frequency, rad",
                "pitch rate / wingbeat frequency, rad",
                "yaw rate / wingbeat frequency, rad",
            ],
        };
        let mut v: Vec<String> = body.iter().map(|s| s.to_string()).collect();
        for (_, name, _) in &self.slots {
            v.push(format!("{name} held"));
            v.extend((1..self.levels).map(|j| format!("{name} command {j} in the delay")));
        }
        for k in &self.circuit_keys {
            v.push(match k {
                CircuitKey::Delay(n, i) => format!("circuit delay line {n}[{i}]"),
                CircuitKey::Weight(n) => format!("circuit plastic weight {n}"),
            });
        }
        v.extend(self.sensor_names.iter().cloned());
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
        let f = self.frequency_hz;
        let w = b.omega_body_rad_s;
        let [pitch, roll, yaw] = euler_rad(b.attitude);
        let mut x = match self.coordinates {
            BodyCoordinates::Longitudinal => {
                vec![b.velocity_m_s.x, b.velocity_m_s.z, pitch, -w.y / f]
            }
            BodyCoordinates::Full => {
                let v = b.velocity_m_s;
                vec![v.x, v.y, v.z, roll, pitch, yaw, w.x / f, -w.y / f, w.z / f]
            }
        };
        for (slot, name, _) in &self.slots {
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
        x.extend(
            st.sensors
                .stage
                .memory(self.lateral())
                .map_err(|e| anyhow::anyhow!("sensors: {e}"))?,
        );
        Ok(x)
    }

    fn decode(&self, base: &Twin, x: &[f64]) -> anyhow::Result<Twin> {
        let mut st = base.clone();
        // The commands first, then the body: the body's state is held as momenta, which
        // depend on the wings' pose, which the commands move. Set the other way round, the
        // body's velocities and rates were those of `x` under the base's pose and moved off
        // `x` when the commands moved the wings, so that `encode(decode(x)) != x` in every
        // period that started from perturbed commands: the flight from a perturbed orbit left
        // the monodromy's prediction at its second period (2.4x in the forward velocity on
        // the ideal gyro at Ts = 1, 10 % through the halteres), though the first agreed.
        let mut i = self.body_len();
        for (slot, _, _) in &self.slots {
            let now = st.sim.flight().command_levels(*slot);
            for (j, level) in now.iter().enumerate() {
                let h = x[i] - level;
                if h != 0.0 {
                    st.sim.shift_command_level(j, *slot, h);
                }
                i += 1;
            }
        }
        let b = st.sim.flight().state();
        let f = self.frequency_hz;
        st.sim.set_body_state(match self.coordinates {
            BodyCoordinates::Longitudinal => BodyState {
                position_m: b.position_m,
                velocity_m_s: DVec3::new(x[0], 0.0, x[1]),
                attitude: DQuat::from_rotation_y(-x[2]),
                omega_body_rad_s: DVec3::new(0.0, -x[3] * f, 0.0),
            },
            // The attitude is `Rz(yaw) Ry(-pitch) Rx(roll)`, as `euler_rad` reads it.
            BodyCoordinates::Full => BodyState {
                position_m: b.position_m,
                velocity_m_s: DVec3::new(x[0], x[1], x[2]),
                attitude: DQuat::from_rotation_z(x[5])
                    * DQuat::from_rotation_y(-x[4])
                    * DQuat::from_rotation_x(x[3]),
                omega_body_rad_s: DVec3::new(x[6] * f, -x[7] * f, x[8] * f),
            },
        });
        let sample = st.sim.flight().sample();
        st.sensors
            .stage
            .rebase_last_sample(&sample)
            .map_err(|e| anyhow::anyhow!("sensors: {e}"))?;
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
        st.sensors
            .stage
            .set_memory(self.lateral(), &x[i..])
            .map_err(|e| anyhow::anyhow!("sensors: {e}"))?;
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

/// Which axis a mode mostly moves, and how much of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModeAxis {
    pub axis: Axis,
    /// The eigenvector's share (sum of squared components, relative to the coordinates'
    /// scales, over the whole vector's) in each rotation's coordinates: its angle, its rate
    /// (in rad per 1/f, the same unit as the angle) and the commands of the modes that act on
    /// it. Pitch, roll, yaw.
    pub weights: [f64; 3],
}

/// The axis of every mode of `a` (in its order), for a loop whose coordinates belong to the
/// axes `axes` ([`FlyLoop::coordinate_axes`]): the heave when the eigenvector's largest
/// component (relative to the scales) is the vertical velocity, as [`pitch_modulus`] has it;
/// otherwise the rotation with the largest weight (pitch on a tie).
pub fn mode_axes(a: &ClosedLoopAnalysis, axes: &[Option<Axis>]) -> Vec<ModeAxis> {
    a.modes
        .iter()
        .map(|m| {
            let comps: Vec<f64> = m
                .vector
                .iter()
                .zip(&a.scales)
                .map(|(c, s)| c.norm() / s)
                .collect();
            let total: f64 = comps.iter().map(|c| c * c).sum();
            let mut weights = [0.0; 3];
            for (c, ax) in comps.iter().zip(axes) {
                if let Some(k) = ax.and_then(|x| Axis::ROTATIONS.iter().position(|r| *r == x)) {
                    weights[k] += c * c;
                }
            }
            if total > 0.0 {
                weights.iter_mut().for_each(|w| *w /= total);
            }
            let top = comps
                .iter()
                .enumerate()
                .max_by(|x, y| x.1.total_cmp(y.1))
                .map(|(i, _)| i);
            let axis = if top.and_then(|i| axes.get(i).copied().flatten()) == Some(Axis::Heave) {
                Axis::Heave
            } else {
                let mut k = 0;
                for j in 1..3 {
                    if weights[j] > weights[k] {
                        k = j;
                    }
                }
                Axis::ROTATIONS[k]
            };
            ModeAxis { axis, weights }
        })
        .collect()
}

/// The largest modulus among the modes of each rotation (pitch, roll, yaw; 0 for an axis
/// with no mode) and over all modes, heave included.
pub fn axis_moduli(a: &ClosedLoopAnalysis, labels: &[ModeAxis]) -> [f64; 4] {
    let mut out = [0.0; 4];
    for (m, l) in a.modes.iter().zip(labels) {
        if let Some(k) = Axis::ROTATIONS.iter().position(|r| *r == l.axis) {
            out[k] = f64::max(out[k], m.modulus());
        }
        out[3] = f64::max(out[3], m.modulus());
    }
    out
}

/// The mean body pitch over the next `wingbeats` wingbeats of `st`, rad: every integration
/// step of each regular interval, both ends included, as the sensors receive them when no
/// boundary is added (a boundary the schedule adds inside an interval does not count its
/// sample twice, and an exchange of no step counts nothing, so the mean does not depend on
/// the delay's exchanges).
pub(super) fn mean_pitch_rad(st: &mut Twin, wingbeats: u64) -> anyhow::Result<f64> {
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
pub(super) fn hover_mean_pitch_rad(setup: &LoopSetup, wingbeats: u64) -> f64 {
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
