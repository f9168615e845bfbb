//! `flyloop b1-chain --stage-gains`: the b1 reflex as a chain of linear transformations (the
//! review, section 6.2: "the body's initial rotational rate causes a proportional small strain,
//! which leads to a proportional change in muscle stiffness, and a subsequent proportional
//! shift in the wing strokes, which further leads to a proportional change in the rate of
//! rotation of the body": dΩ(t + τ) = M1 M2 ... Mn dΩ(t)).
//!
//! Every gain is measured through the stages the flight uses (the in-process twin: the sim,
//! the sensors stage with its sensilla, the circuit stage), each stage driven by its own small
//! input in a flight of its own, by a central difference (the flight with `+a` minus the
//! flight with `-a`, over `2a`), which cancels the even-order terms:
//!
//! 1. strain per body rate: an initial nose-up pitch rate `q` (rad/s) in a flight whose MNb1
//!    are silenced (the wings do not answer); output: the change of the largest load
//!    (`polarity x normal force`) of the circuit's sensilla field in the window pass that
//!    precedes the first MNb1 spike, mean of the two halteres, nN.
//! 2. spike phase per strain: steady hover with b1-reflex, the sensilla fed the strain signal
//!    that stage 1's rate causes (its flights' difference, step by step, on both halteres),
//!    scaled to a peak load change of `s` nN and added to the strain they feel; the body does
//!    not turn. Output: the change of that MNb1 spike's phase, mean of the two sides, cycles.
//! 3. stroke shift per phase: steady hover with b1-reflex, both tonic phases `PHI_TONIC_*`
//!    lowered by `p` cycles from the command that answers that spike on (the circuit is
//!    rebuilt with them and given its state so far, so earlier spikes are read as before; the
//!    spike_phase node then reads this one later by `p`); output: the change of that command
//!    (the mean of the two per-wing stroke offsets), rad.
//! 4. body rate per stroke shift: steady hover with b1-reflex (the operating point of the loop:
//!    the commands before it as in the loop), that command's two stroke offsets raised by `o`
//!    rad after the circuit computed it (through the sim's command path: same action time,
//!    same blend; later commands act only after the reading);
//!    output: the change of the nose-up pitch rate averaged over the wingbeat that ends where
//!    the next command starts acting, rad/s.
//!
//! End to end: the initial nose-up rate `q` with b1-reflex minus the same with MNb1 silenced
//! (what the loop adds), read as in stage 4. Each stage's input amplitude is the one the chain
//! hands it at `q` (stage 1's output at `q` is stage 2's input, and so on), so the product is
//! compared at the operating point of the end-to-end measurement.

use anyhow::{anyhow, bail, Context};
use circuit::FramedCircuit;
use flight::scenario;
use flight::twin::{Observer, Twin};
use protocol::modes::Mode;
use serde::Serialize;
use sim::process::{SimSettings, SimStage};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The sensilla field the b1 circuits hear (their `FIELD` parameter).
const DEFAULT_FIELD: usize = 1;

/// What one probing flight recorded.
#[derive(Debug, Clone, Default)]
struct Probe {
    /// Nose-up pitch (rad) at every step, by step index.
    pitch: Vec<f64>,
    /// The normal force on each haltere's base at every step (left, right), N.
    strain: BTreeMap<u64, [f64; 2]>,
    /// Per window pass of the field: the largest load, mean of the two halteres, N.
    window_peak: BTreeMap<i64, f64>,
    /// Per command (by measurement index): the mean of the two stroke offsets, rad.
    offset: BTreeMap<u64, f64>,
    /// Per command: the mean phase of the two MNb1's last spikes when it was computed, cycles
    /// since time zero (none before both fired).
    spike: BTreeMap<u64, Option<f64>>,
    /// Per command: the step from which it acts, and its measurement's sample step.
    applied_step: BTreeMap<u64, u64>,
    sample_step: BTreeMap<u64, u64>,
    steps_per_wingbeat: f64,
    dt_s: f64,
    /// The field window's start within the wingbeat, cycles.
    window_start: f64,
}

/// Flies `table` in-process; `inject` adds `(measurement index, rad)` to both stroke offsets
/// of that command before the sim takes it.
fn probe(
    table: &toml::Table,
    field: usize,
    inject: Option<(u64, f64)>,
    added_strain: Option<&BTreeMap<u64, [f64; 2]>>,
    switch: Option<(u64, &toml::Table)>,
    dir: &Path,
) -> anyhow::Result<Probe> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).ok();
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let base = Path::new(".");
    let run_id = 17;
    let sim = SimStage::new(SimSettings::from_table(table, base)?, dir, run_id, 1)?;
    let mut twin = Twin::from_table(sim, table, base, run_id)?;
    let (window_start, window) = {
        let sn = twin
            .sensors
            .stage
            .sensilla()
            .ok_or_else(|| anyhow!("the stage gains need sensors.kind = \"halteres\""))?;
        let f = sn.params().fields.get(field).ok_or_else(|| {
            anyhow!(
                "sensilla field {field}: the sensilla file has {} fields",
                sn.params().fields.len()
            )
        })?;
        ((f.preferred_phase - 0.5 * f.window), f.window)
    };
    if let (Some(a), Some(sn)) = (added_strain, twin.sensors.stage.sensilla_mut()) {
        sn.add_strain(a.clone());
    }
    let mut flight = ProbeFlight {
        p: Probe {
            window_start,
            ..Probe::default()
        },
        field,
        window,
        inject,
        switch,
        base,
        spikes: [Vec::new(), Vec::new()],
    };
    twin.fly(&mut flight)?;
    let ProbeFlight { mut p, spikes, .. } = flight;
    let steps = applied_steps(&dir.join("exchanges.csv"))?;
    // A command's update sees the spiking nodes up to and including its sample's step.
    for (&m, &(sample, _)) in &steps {
        let at = sample as f64 / p.steps_per_wingbeat + 1e-9;
        let last = |l: &Vec<f64>| l.iter().rev().find(|x| **x <= at).copied();
        let spike = match (last(&spikes[0]), last(&spikes[1])) {
            (Some(a), Some(b)) => Some(0.5 * (a + b)),
            _ => None,
        };
        p.spike.insert(m, spike);
    }
    p.applied_step = steps.iter().map(|(m, (_, a))| (*m, *a)).collect();
    p.sample_step = steps.iter().map(|(m, (s, _))| (*m, *s)).collect();
    std::fs::remove_dir_all(dir).ok();
    Ok(p)
}

/// What a probing flight reads and changes as the twin flies it.
struct ProbeFlight<'a> {
    p: Probe,
    field: usize,
    window: f64,
    inject: Option<(u64, f64)>,
    switch: Option<(u64, &'a toml::Table)>,
    base: &'a Path,
    /// Every spike of the two MNb1 (phases, cycles since time zero).
    spikes: [Vec<f64>; 2],
}

impl Observer for ProbeFlight<'_> {
    fn record(&mut self, twin: &Twin) -> anyhow::Result<()> {
        let (rec, p) = (twin.record(), &mut self.p);
        p.dt_s = rec.dt_s;
        p.steps_per_wingbeat = 1.0 / (rec.wingbeat_frequency_hz * rec.dt_s);
        if let Some(sn) = twin.sensors.stage.sensilla() {
            let polarity = sn.params().fields[self.field].polarity;
            for s in rec.samples() {
                let j = s.step as usize;
                let [w, x, y, z] = s.quaternion_wxyz;
                let q = glam::DQuat::from_xyzw(x, y, z, w).normalize();
                let nose = q * glam::DVec3::X;
                if p.pitch.len() <= j {
                    p.pitch.resize(j + 1, f64::NAN);
                }
                p.pitch[j] = nose.z.clamp(-1.0, 1.0).asin();
                let [l, r] = sn.strain_n(s, rec.wingbeat_frequency_hz);
                p.strain.insert(s.step, [l, r]);
                let rel = s.wingbeat_phase - p.window_start;
                let pass = rel.floor();
                if rel - pass < self.window {
                    let load = polarity * 0.5 * (l + r);
                    let e = p
                        .window_peak
                        .entry(pass as i64)
                        .or_insert(f64::NEG_INFINITY);
                    *e = e.max(load);
                }
            }
        }
        Ok(())
    }

    fn hand_over(&mut self, twin: &mut Twin) -> anyhow::Result<()> {
        switch_circuit(twin, self.switch, self.base)
    }

    fn commands(&mut self, twin: &mut Twin) -> anyhow::Result<()> {
        // Every spike of the two MNb1 (at most one per side and wingbeat cycle, and an
        // interval is shorter than a cycle, so none is missed between two looks).
        let c = twin.circuit.stage.circuit();
        for (list, name) in self.spikes.iter_mut().zip(["MNb1_L", "MNb1_R"]) {
            if let Some(ph) = c.last_spike_phase(name) {
                if list.last() != Some(&ph) {
                    list.push(ph);
                }
            }
        }
        let (sl, sr) = (
            Mode::StrokeOffsetLeft.slot(),
            Mode::StrokeOffsetRight.slot(),
        );
        let cmds = twin.commands_mut();
        let n = cmds.n as usize;
        for cmd in cmds.items[..n].iter_mut() {
            if let Some((m, d)) = self.inject {
                if cmd.measurement_index == m {
                    cmd.amplitudes[sl] += d;
                    cmd.amplitudes[sr] += d;
                }
            }
            self.p.offset.insert(
                cmd.measurement_index,
                0.5 * (cmd.amplitudes[sl] + cmd.amplitudes[sr]),
            );
        }
        Ok(())
    }
}

/// `measurement -> (sample_step, applied_step)` from a run's `exchanges.csv`.
pub(crate) fn applied_steps(path: &Path) -> anyhow::Result<BTreeMap<u64, (u64, u64)>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |n: &str| {
        head.iter()
            .position(|h| *h == n)
            .ok_or_else(|| anyhow!("{}: no column {n}", path.display()))
    };
    let (cm, cs, ca) = (
        col("measurement")?,
        col("sample_step")?,
        col("applied_step")?,
    );
    let mut out = BTreeMap::new();
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        if let (Some(m), Some(s), Some(a)) = (f.get(cm), f.get(cs), f.get(ca)) {
            if let (Ok(m), Ok(s), Ok(a)) = (m.parse(), s.parse(), a.parse()) {
                out.insert(m, (s, a));
            }
        }
    }
    Ok(out)
}

impl Probe {
    /// Nose-up pitch rate averaged over the wingbeat that ends at step `end`, rad/s.
    fn mean_rate(&self, end: u64) -> anyhow::Result<f64> {
        let n = self.steps_per_wingbeat.round() as u64;
        let (a, b) = (end.saturating_sub(n) as usize, end as usize);
        let (pa, pb) = (
            self.pitch.get(a).copied().unwrap_or(f64::NAN),
            self.pitch.get(b).copied().unwrap_or(f64::NAN),
        );
        if !(pa.is_finite() && pb.is_finite()) {
            bail!("the probing flight ended before step {end}: fly more wingbeats");
        }
        Ok((pb - pa) / ((b - a) as f64 * self.dt_s))
    }

    fn offset_of(&self, m: u64) -> anyhow::Result<f64> {
        self.offset
            .get(&m)
            .copied()
            .ok_or_else(|| anyhow!("no command answers measurement {m}"))
    }

    fn spike_of(&self, m: u64) -> anyhow::Result<f64> {
        self.spike
            .get(&m)
            .copied()
            .flatten()
            .ok_or_else(|| anyhow!("no MNb1 spike before command {m}"))
    }

    /// The window pass that precedes a spike at `phase` (cycles since time zero).
    fn pass_before(&self, phase: f64) -> i64 {
        (phase - self.window_start).floor() as i64
    }

    fn peak_of(&self, pass: i64) -> anyhow::Result<f64> {
        self.window_peak
            .get(&pass)
            .copied()
            .ok_or_else(|| anyhow!("no sample in window pass {pass}"))
    }
}

/// One stage's gain.
#[derive(Debug, Clone, Serialize)]
pub struct StageGain {
    pub stage: String,
    pub unit: String,
    /// The input amplitude `a` of the central difference.
    pub input: f64,
    pub input_unit: String,
    /// (out(+a) - out(-a)) / 2a.
    pub gain: f64,
    /// The same with the input halved.
    pub gain_at_half: f64,
    /// The sign physics demands: +1 or -1.
    pub expected_sign: f64,
}

/// The chain's gains at one body-rate amplitude.
#[derive(Debug, Clone, Serialize)]
pub struct StageGains {
    pub rate_rad_s: f64,
    pub stages: Vec<StageGain>,
    pub product: f64,
    pub product_at_half: f64,
    pub end_to_end: f64,
    pub end_to_end_at_half: f64,
    /// |product / end_to_end - 1|.
    pub mismatch: f64,
    pub mismatch_at_half: f64,
    /// The command that answers the first MNb1 spike (its measurement index), and the steps
    /// from which it and the next one act.
    pub command: u64,
    pub acts_from_step: u64,
    pub read_at_step: u64,
    /// The window pass of the field the first spike follows.
    pub window_pass: i64,
}

pub(crate) fn with_sets(
    table: &toml::Table,
    sets: &[(&str, String)],
) -> anyhow::Result<toml::Table> {
    let mut t = table.clone();
    for (k, v) in sets {
        scenario::set_dotted(&mut t, k, v)?;
    }
    Ok(t)
}

/// From measurement `m` of `switch` on, the twin flies the circuit of its table, with the
/// circuit's state so far (a probe's one changed input, or its silenced variant).
pub(crate) fn switch_circuit(
    twin: &mut Twin,
    switch: Option<(u64, &toml::Table)>,
    base: &Path,
) -> anyhow::Result<()> {
    if let Some((m, t)) = switch {
        if twin.measurements().items().iter().any(|x| x.index == m) {
            let run_id = twin.circuit.run_id;
            let mut next = FramedCircuit::from_table(t, base, run_id, 3)?;
            next.stage.restore(&twin.circuit.stage.snapshot());
            twin.circuit = next;
        }
    }
    Ok(())
}

/// The scenario on halteres from trimmed hover, `wingbeats` long: no start, no gusts (the base
/// every stage-gain flight of the chain sets its one input on).
pub(crate) fn quiet_hover(table: &toml::Table, wingbeats: u64) -> anyhow::Result<toml::Table> {
    with_sets(
        table,
        &[
            ("sensors.kind", "\"halteres\"".into()),
            ("perturbation.pitch_deg", "0.0".into()),
            ("perturbation.roll_deg", "0.0".into()),
            ("perturbation.yaw_deg", "0.0".into()),
            ("perturbation.omega_body_deg_s", "[0.0, 0.0, 0.0]".into()),
            ("gusts.rate_per_wingbeat", "0.0".into()),
            ("run.wingbeats", wingbeats.to_string()),
        ],
    )
}

/// The circuit's parameter `name` (its file's value unless the scenario overrides it).
pub(crate) fn circuit_param(table: &toml::Table, circuit: &str, name: &str) -> anyhow::Result<f64> {
    if let Some(v) = table
        .get("circuit")
        .and_then(|c| c.get("params"))
        .and_then(|p| p.get(name))
    {
        return v
            .as_float()
            .or_else(|| v.as_integer().map(|i| i as f64))
            .ok_or_else(|| anyhow!("circuit.params.{name}: not a number"));
    }
    let spec = circuit::load_spec(circuit, Path::new("."))?;
    spec.params
        .iter()
        .find(|p| p.name == name)
        .map(|p| p.value)
        .ok_or_else(|| anyhow!("circuit {circuit}: no parameter {name}"))
}

/// The gains of the chain at nose-up rate `q` (and `q / 2`), flying `wingbeats` each.
pub fn measure(
    table: &toml::Table,
    control: &str,
    silenced: &str,
    q: f64,
    wingbeats: u64,
    scratch: &Path,
) -> anyhow::Result<StageGains> {
    let hover = quiet_hover(table, wingbeats)?;
    std::fs::create_dir_all(scratch)?;
    let bench = Bench {
        hover,
        control,
        silenced,
        field: DEFAULT_FIELD,
        scratch,
    };
    let op = OperatingPoint::find(&bench, wingbeats)?;
    let (full, e2e) = bench.gains_at(&op, q, "full")?;
    let (half, e2e_half) = bench.gains_at(&op, 0.5 * q, "half")?;
    std::fs::remove_dir_all(scratch).ok();
    let names = [
        ("strain per body rate", "nN per rad/s", "rad/s", 1.0),
        ("spike phase per strain", "cycles per nN", "nN", -1.0),
        ("stroke shift per phase", "rad per cycle", "cycles", 1.0),
        ("body rate per stroke shift", "rad/s per rad", "rad", 1.0),
    ];
    let stages: Vec<StageGain> = names
        .iter()
        .zip(full.iter().zip(&half))
        .map(|((n, u, iu, sign), (f, h))| StageGain {
            stage: n.to_string(),
            unit: u.to_string(),
            input: f.0,
            input_unit: iu.to_string(),
            gain: f.1,
            gain_at_half: h.1,
            expected_sign: *sign,
        })
        .collect();
    let product: f64 = stages.iter().map(|s| s.gain).product();
    let product_at_half: f64 = stages.iter().map(|s| s.gain_at_half).product();
    Ok(StageGains {
        rate_rad_s: q,
        product,
        product_at_half,
        end_to_end: e2e,
        end_to_end_at_half: e2e_half,
        mismatch: (product / e2e - 1.0).abs(),
        mismatch_at_half: (product_at_half / e2e_half - 1.0).abs(),
        stages,
        command: op.command,
        acts_from_step: op.acts_from_step,
        read_at_step: op.read_at_step,
        window_pass: op.window_pass,
    })
}

/// The steady hover the gains are measured about, the two circuits and where flights write.
struct Bench<'a> {
    hover: toml::Table,
    control: &'a str,
    silenced: &'a str,
    field: usize,
    scratch: &'a Path,
}

/// The operating point: which command answers the first spike, when it and the next act.
struct OperatingPoint {
    /// The steady hover with the control circuit.
    reference: Probe,
    command: u64,
    acts_from_step: u64,
    read_at_step: u64,
    window_pass: i64,
    /// The control circuit's tonic phases (left, right).
    phi: [f64; 2],
}

impl OperatingPoint {
    fn find(bench: &Bench, wingbeats: u64) -> anyhow::Result<OperatingPoint> {
        let reference = bench.run(&bench.with_circuit(bench.control)?, None, "reference")?;
        // The first spike that follows a whole window pass of the field (one before it fires on
        // the clock alone: no sensilla spike has reached it yet).
        let command = *reference
            .spike
            .iter()
            .find(|(_, s)| s.is_some_and(|p| reference.pass_before(p) >= 0))
            .ok_or_else(|| {
                anyhow!("MNb1 never fired after a window of the field in {wingbeats} wingbeats of steady hover")
            })?
            .0;
        let acts_from_step = *reference
            .applied_step
            .get(&command)
            .ok_or_else(|| anyhow!("command {command} never acted"))?;
        let read_at_step = *reference
            .applied_step
            .get(&(command + 1))
            .ok_or_else(|| anyhow!("command {} never acted: fly more wingbeats", command + 1))?;
        let window_pass = reference.pass_before(reference.spike_of(command)?);
        let phi_l = circuit_param(&bench.hover, bench.control, "PHI_TONIC_L")?;
        let phi_r = circuit_param(&bench.hover, bench.control, "PHI_TONIC_R")?;
        Ok(OperatingPoint {
            reference,
            command,
            acts_from_step,
            read_at_step,
            window_pass,
            phi: [phi_l, phi_r],
        })
    }
}

/// The silenced flights' strain samples at +q and at -q, keyed by step.
type StrainProfiles = [BTreeMap<u64, [f64; 2]>; 2];

/// Half the difference of the `+` and `-` strain profiles (`profile[0]` minus `profile[1]`),
/// step by step up to the step at which `command` was sampled (`sample_step`, command to step):
/// the signal of the `+` input alone, as a central difference.
pub(crate) fn half_difference_to_sample(
    profile: &StrainProfiles,
    sample_step: &BTreeMap<u64, u64>,
    command: u64,
) -> anyhow::Result<BTreeMap<u64, [f64; 2]>> {
    let sample = sample_step
        .get(&command)
        .copied()
        .ok_or_else(|| anyhow!("no sample step for command {command}"))?;
    Ok(profile[0]
        .iter()
        .filter(|(j, _)| **j <= sample)
        .filter_map(|(j, a)| {
            let b = profile[1].get(j)?;
            Some((*j, [0.5 * (a[0] - b[0]), 0.5 * (a[1] - b[1])]))
        })
        .collect())
}

impl Bench<'_> {
    /// The hover with circuit file `c`.
    fn with_circuit(&self, c: &str) -> anyhow::Result<toml::Table> {
        with_sets(&self.hover, &[("circuit.file", format!("{c:?}"))])
    }

    /// One probing flight of `t` in the scratch directory `name`.
    fn run(
        &self,
        t: &toml::Table,
        inject: Option<(u64, f64)>,
        name: &str,
    ) -> anyhow::Result<Probe> {
        probe(t, self.field, inject, None, None, &self.scratch.join(name))
    }

    /// The four stage gains at rate `q` as (input amplitude, gain), and the end-to-end gain.
    fn gains_at(
        &self,
        op: &OperatingPoint,
        q: f64,
        tag: &str,
    ) -> anyhow::Result<(Vec<(f64, f64)>, f64)> {
        let (m1, m_e2e, profile) = self.strain_per_rate(op, q, tag)?;
        let s = (m1 * q).abs();
        let m2 = self.phase_per_strain(op, q, m1, &profile, tag)?;
        let p = (m2 * s).abs();
        let m3 = self.stroke_per_phase(op, p, tag)?;
        let o = (m3 * p).abs();
        let m4 = self.rate_per_stroke(op, o, tag)?;
        Ok((vec![(q, m1), (s, m2), (p, m3), (o, m4)], m_e2e))
    }

    /// End to end, and stage 1 from the same silenced flights: (stage 1 gain, end-to-end gain,
    /// the strain of the silenced flights at +q and -q).
    fn strain_per_rate(
        &self,
        op: &OperatingPoint,
        q: f64,
        tag: &str,
    ) -> anyhow::Result<(f64, f64, StrainProfiles)> {
        let mut e2e = [0.0; 2];
        let mut strain = [0.0; 2];
        let mut profile: StrainProfiles = Default::default();
        for (i, sgn) in [1.0, -1.0].into_iter().enumerate() {
            let on = self.run(
                &rate(&self.with_circuit(self.control)?, sgn * q)?,
                None,
                &format!("{tag}-on"),
            )?;
            let off = self.run(
                &rate(&self.with_circuit(self.silenced)?, sgn * q)?,
                None,
                &format!("{tag}-off"),
            )?;
            e2e[i] = on.mean_rate(op.read_at_step)? - off.mean_rate(op.read_at_step)?;
            strain[i] = off.peak_of(op.window_pass)?;
            profile[i] = off.strain;
        }
        let m_e2e = (e2e[0] - e2e[1]) / (2.0 * q);
        let m1 = (strain[0] - strain[1]) / (2.0 * q) * 1e9; // nN per rad/s
        Ok((m1, m_e2e, profile))
    }

    /// Stage 2: the strain signal the rate q causes (half the difference of the two silenced
    /// flights, step by step, both halteres), scaled to a peak load change of s nN and added to
    /// the strain the sensilla of a hovering fly feel.
    fn phase_per_strain(
        &self,
        op: &OperatingPoint,
        q: f64,
        m1: f64,
        profile: &StrainProfiles,
        tag: &str,
    ) -> anyhow::Result<f64> {
        let command = op.command;
        let s = (m1 * q).abs();
        let shape = half_difference_to_sample(profile, &op.reference.sample_step, command)?;
        // shape is the signal of +q; its peak load change is m1 q nN = s sign(m1).
        let mut phase = [0.0; 2];
        for (i, sgn) in [1.0, -1.0].into_iter().enumerate() {
            let scale = sgn * s / (m1 * q);
            let added: BTreeMap<u64, [f64; 2]> = shape
                .iter()
                .map(|(j, a)| (*j, [scale * a[0], scale * a[1]]))
                .collect();
            let t = self.with_circuit(self.control)?;
            phase[i] = probe(
                &t,
                self.field,
                None,
                Some(&added),
                None,
                &self.scratch.join(format!("{tag}-sensilla")),
            )?
            .spike_of(command)?;
        }
        Ok((phase[0] - phase[1]) / (2.0 * s))
    }

    /// Stage 3: the spike read later by p cycles (the circuit's tonic phases lowered by p from
    /// the command that answers it on, with the state so far).
    fn stroke_per_phase(&self, op: &OperatingPoint, p: f64, tag: &str) -> anyhow::Result<f64> {
        let [phi_l, phi_r] = op.phi;
        let mut off = [0.0; 2];
        for (i, sgn) in [1.0, -1.0].into_iter().enumerate() {
            let plain = self.with_circuit(self.control)?;
            let t = with_sets(
                &plain,
                &[
                    (
                        "circuit.params.PHI_TONIC_L",
                        format!("{:?}", (phi_l - sgn * p).rem_euclid(1.0)),
                    ),
                    (
                        "circuit.params.PHI_TONIC_R",
                        format!("{:?}", (phi_r - sgn * p).rem_euclid(1.0)),
                    ),
                ],
            )?;
            off[i] = probe(
                &plain,
                self.field,
                None,
                None,
                Some((op.command, &t)),
                &self.scratch.join(format!("{tag}-phase")),
            )?
            .offset_of(op.command)?;
        }
        Ok((off[0] - off[1]) / (2.0 * p))
    }

    /// Stage 4: that command's stroke offsets raised by o rad.
    fn rate_per_stroke(&self, op: &OperatingPoint, o: f64, tag: &str) -> anyhow::Result<f64> {
        let mut body = [0.0; 2];
        for (i, sgn) in [1.0, -1.0].into_iter().enumerate() {
            let t = self.with_circuit(self.control)?;
            body[i] = self
                .run(&t, Some((op.command, sgn * o)), &format!("{tag}-stroke"))?
                .mean_rate(op.read_at_step)?;
        }
        Ok((body[0] - body[1]) / (2.0 * o))
    }
}

/// `t` with a nose-up body rate `q`: -q about the body's y axis (y points to the left wing).
fn rate(t: &toml::Table, q: f64) -> anyhow::Result<toml::Table> {
    with_sets(
        t,
        &[(
            "perturbation.omega_body_deg_s",
            format!("[0.0, {:?}, 0.0]", -q.to_degrees()),
        )],
    )
}

/// Prints the gains to `out` (a table, or JSON).
pub fn print(g: &StageGains, json: bool, out: &mut dyn Write) -> anyhow::Result<()> {
    if json {
        writeln!(out, "{}", serde_json::to_string_pretty(g)?)?;
        return Ok(());
    }
    writeln!(out,
        "the b1 chain as linear transformations, at a nose-up body rate of {} rad/s (and half of it):",
        g.rate_rad_s
    )?;
    writeln!(out,
        "  the first MNb1 spike follows window pass {} of the field; command {} answers it from step {}; the body rate is read over the wingbeat up to step {}",
        g.window_pass, g.command, g.acts_from_step, g.read_at_step
    )?;
    writeln!(
        out,
        "stage,input,input_unit,gain,gain_at_half_input,unit,sign_expected"
    )?;
    for s in &g.stages {
        writeln!(
            out,
            "{},{:.6},{},{:.6e},{:.6e},{},{}",
            s.stage,
            s.input,
            s.input_unit,
            s.gain,
            s.gain_at_half,
            s.unit,
            if s.expected_sign > 0.0 { "+" } else { "-" }
        )?;
    }
    writeln!(out,
        "product of the stage gains {:.6} (at half input {:.6}); end to end {:.6} (at half input {:.6}); mismatch {:.2} % ({:.2} %)",
        g.product,
        g.product_at_half,
        g.end_to_end,
        g.end_to_end_at_half,
        100.0 * g.mismatch,
        100.0 * g.mismatch_at_half
    )?;
    Ok(())
}

/// A scratch folder for the probing flights.
pub fn scratch_dir() -> PathBuf {
    std::env::temp_dir().join(format!("flyloop-b1-gains-{}", std::process::id()))
}
