//! `flyloop b1-chain --stage-gains --axis roll|yaw`: the three-axis b1 reflex (`b1-reflex`) as
//! a chain of linear transformations about roll or yaw, measured as the pitch chain is
//! (`b1_gains`): every stage from its own small input, in flights of their own through the
//! stages the flight uses (the in-process twin), by central differences, from steady hover.
//!
//! About roll and yaw the two halteres feel the body rate with opposite signs, so the signal is
//! a difference of the two sides, and it runs through two parallel pathways, each ending on
//! more than one wing mode:
//!
//! - the MNb1 pair (its field `FIELD`, its tonic phases `PHI_TONIC_*`): the two Mb1 move the
//!   stroke offsets oppositely, `K_AMP` sets the amplitude asymmetry, `K_ROLL_WP` the
//!   wing-pitch asymmetry;
//! - the yaw pair MNy (`YAW_FIELD`, `PHI_YAW_TONIC_*`): `K_YAW` sets the wing-pitch asymmetry,
//!   `K_YAW_AMP` the amplitude asymmetry.
//!
//! - the angle inputs, where the circuit has them: the heading input (a parameter `K_VIS`, the
//!   weight of its `yaw_rad` afferent: the fly's visual heading reference) and the roll input
//!   (`K_DLR`, of its `roll_rad` afferent: the dorsal light response); on
//!   `sensors.kind = "halteres"` the readings are the haltere stage's integrated attitude. No
//!   spiking stage: each reading goes through a leaky neuron onto the amplitude and the
//!   wing-pitch asymmetry.
//!
//! The loop is then a sum of products, one per pathway and wing mode:
//! dΩ = Σ_pathways M1 M2 Σ_modes M3 M4 dΩ, plus each angle input's Σ_modes A1 A3 M4 dΩ. The stages, for a body rate `r` about the axis:
//!
//! 1. strain per body rate (per pathway): the initial rate `r` with the circuit silenced in
//!    both pathways (the wings do not answer); output: half the left-minus-right difference of
//!    the largest load (`polarity x normal force`) of the pathway's field in the window pass
//!    before the pathway's first spike that follows a whole pass, nN.
//! 2. phase difference per strain difference (per pathway): steady hover with `b1-reflex`, the
//!    sensilla fed the strain signal stage 1's rate causes (half the difference of its two
//!    flights, step by step, both halteres), scaled; output: half the right-minus-left
//!    difference of the pair's spike phases, cycles.
//! 3. mode per phase difference (per pathway and wing mode): steady hover with `b1-reflex`, the
//!    pair's tonic phases moved apart by `p` (left up, right down) from the command that
//!    answers that spike on (the circuit rebuilt with them and given its state); output: the
//!    change of that command's mode (the stroke-offset mode is half the right-minus-left
//!    difference of the two stroke offsets), rad. The pair's phase is held by the circuit until
//!    its next spike, so the later commands up to the reading carry it as well: their changes,
//!    relative to the first, are the shape stage 4 is fed.
//! 4. body rate per mode (per pathway and wing mode): steady hover with `b1-reflex` (the
//!    operating point of the loop), the mode raised by `o` in that command and, in stage 3's shape, in the later ones up to the reading; output:
//!    the change of the body rate about the axis averaged over the wingbeat that ends where the
//!    command after the last pathway's first command starts acting, rad/s.
//!
//! An angle input's stages: A1, the reading per body rate (its afferent at its first command
//! whose reading is not zero, in the flights with everything silenced), rad per rad/s; A3, the
//! mode per reading (the flights with both pathways and the other angle input silenced and
//! this one acting, minus those with everything silenced, at that command; the body is the
//! same in the two up to that command's sample, so the reading is too), rad per rad, with the
//! later commands' changes, relative to the first, as the shape stage 4 is fed. The readings
//! of the later commands integrate the body's turn, which the pathways' commands change once
//! they act: that part is a cross term the sum leaves out (small: the angle an initial rate
//! makes over a wingbeat or two).
//!
//! End to end: the same initial rate with `b1-reflex` minus with the circuit silenced in both
//! pathways and the angle inputs (what the whole reflex adds), read as in stage 4. The sum of the products is
//! compared with it. A term the sum would leave out is one pathway's command turning the body
//! before the other pathway's window pass (the reafference between the two pathways); the
//! output prints the steps, and in the default fly the first pathway's command acts only
//! after the second pathway's window pass has ended, so there is none in the first pass.
//!
//! Both pairs' spikes move in whole integration steps, and the half-difference of a pair in
//! half steps, so a small rate moves a pair's difference by zero or by one step: the lateral
//! chain is a staircase with a dead band, linear only in the sense that its step count
//! follows the input where the input moves it by a whole number of steps.

// The loops run over the two pathways, sides and wing modes, each indexing several parallel
// arrays at once.
#![allow(clippy::needless_range_loop)]

use crate::b1_gains::{
    applied_steps, circuit_param, half_difference_to_sample, quiet_hover, switch_circuit, with_sets,
};
use anyhow::{anyhow, bail, Context};
use flight::twin::{Observer, Twin};
use protocol::modes::Mode;
use protocol::sensors_to_circuit::Afferent;
use serde::Serialize;
use sim::process::{SimSettings, SimStage};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

/// The body axis a lateral chain is measured about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    Roll,
    Yaw,
}

impl Axis {
    /// The component of the body-frame angular velocity (x forward, y left, z up).
    fn component(self) -> usize {
        match self {
            Axis::Roll => 0,
            Axis::Yaw => 2,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Axis::Roll => "roll",
            Axis::Yaw => "yaw",
        }
    }
}

/// One of the two spiking pathways of `b1-reflex`.
struct Pathway {
    name: &'static str,
    neurons: [&'static str; 2],
    field_param: &'static str,
    tonic: [&'static str; 2],
    /// The weights that drive the pair (zeroed to silence it).
    drive: [&'static str; 3],
}

/// An input of an attitude angle (no spiking stage), where the circuit has one.
struct AngleInput {
    name: &'static str,
    /// The parameter that weighs the afferent (zeroed to silence it).
    weight: &'static str,
    afferent: Afferent,
}

const ANGLE_INPUTS: [AngleInput; 2] = [
    AngleInput {
        name: "heading input (yaw_rad)",
        weight: "K_VIS",
        afferent: Afferent::Yaw,
    },
    AngleInput {
        name: "roll input (roll_rad)",
        weight: "K_DLR",
        afferent: Afferent::Roll,
    },
];

const PATHWAYS: [Pathway; 2] = [
    Pathway {
        name: "MNb1 pair",
        neurons: ["MNb1_L", "MNb1_R"],
        field_param: "FIELD",
        tonic: ["PHI_TONIC_L", "PHI_TONIC_R"],
        drive: ["W_CLK", "W_IPSI", "W_CONTRA"],
    },
    Pathway {
        name: "yaw pair (MNy)",
        neurons: ["MNy_L", "MNy_R"],
        field_param: "YAW_FIELD",
        tonic: ["PHI_YAW_TONIC_L", "PHI_YAW_TONIC_R"],
        drive: ["W_YCLK", "W_YAW_IPSI", "W_YAW_CONTRA"],
    },
];

/// The wing modes a pathway can end on (the stroke-offset one is half the right-minus-left
/// difference of the two stroke offsets).
const MODES: [&str; 3] = [
    "stroke-offset difference",
    "amplitude asymmetry",
    "wing-pitch asymmetry",
];

fn read_modes(a: &[f64]) -> [f64; 3] {
    [
        0.5 * (a[Mode::StrokeOffsetRight.slot()] - a[Mode::StrokeOffsetLeft.slot()]),
        a[Mode::AmplitudeAsymmetry.slot()],
        a[Mode::WingPitchAsymmetry.slot()],
    ]
}

fn add_modes(a: &mut [f64], d: [f64; 3]) {
    a[Mode::StrokeOffsetRight.slot()] += d[0];
    a[Mode::StrokeOffsetLeft.slot()] -= d[0];
    a[Mode::AmplitudeAsymmetry.slot()] += d[1];
    a[Mode::WingPitchAsymmetry.slot()] += d[2];
}

/// A pathway's pair at one command: the mean of its two last spikes (cycles since time zero)
/// and half their right-minus-left difference (cycles).
#[derive(Debug, Clone, Copy)]
struct PairSpike {
    mean: f64,
    half_diff: f64,
}

/// What one probing flight recorded.
#[derive(Debug, Clone, Default)]
struct LProbe {
    /// The body-frame angular velocity at every step, by step index.
    omega: Vec<[f64; 3]>,
    /// The normal force on each haltere's base at every step (left, right), N.
    strain: BTreeMap<u64, [f64; 2]>,
    /// Per pathway, per window pass of its field: the largest load of each side, N.
    peaks: [BTreeMap<i64, [f64; 2]>; 2],
    /// Per command: the three wing modes.
    modes: BTreeMap<u64, [f64; 3]>,
    /// Per measurement: the angle inputs' readings the circuit is given, rad.
    angle: BTreeMap<u64, [f64; 2]>,
    /// Per pathway, per command: its pair's last spikes when the command was computed.
    spike: [BTreeMap<u64, Option<PairSpike>>; 2],
    applied_step: BTreeMap<u64, u64>,
    sample_step: BTreeMap<u64, u64>,
    steps_per_wingbeat: f64,
    /// Each pathway field's window start within the wingbeat, and its length, cycles.
    window_start: [f64; 2],
    window: [f64; 2],
}

/// A probing flight's changes to the loop.
#[derive(Default)]
struct Changes<'a> {
    /// Per command, the modes added to it before the sim takes it.
    inject: BTreeMap<u64, [f64; 3]>,
    /// Strain added to the halteres' normal force, by step (left, right), N.
    strain: Option<&'a BTreeMap<u64, [f64; 2]>>,
    /// From this measurement on, the circuit of this table, with the state so far.
    switch: Option<(u64, &'a toml::Table)>,
}

fn probe(
    table: &toml::Table,
    fields: [usize; 2],
    ch: &Changes,
    dir: &Path,
) -> anyhow::Result<LProbe> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).ok();
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let base = Path::new(".");
    let run_id = 17;
    let sim = SimStage::new(SimSettings::from_table(table, base)?, dir, run_id, 1)?;
    let mut twin = Twin::from_table(sim, table, base, run_id)?;
    let mut window_start = [0.0; 2];
    let mut window = [0.0; 2];
    let mut polarity = [0.0; 2];
    {
        let sn = twin
            .sensors
            .stage
            .sensilla()
            .ok_or_else(|| anyhow!("the stage gains need sensors.kind = \"halteres\""))?;
        for (i, &field) in fields.iter().enumerate() {
            let f = sn.params().fields.get(field).ok_or_else(|| {
                anyhow!(
                    "sensilla field {field}: the sensilla file has {} fields",
                    sn.params().fields.len()
                )
            })?;
            window_start[i] = f.preferred_phase - 0.5 * f.window;
            window[i] = f.window;
            polarity[i] = f.polarity;
        }
    }
    if let (Some(a), Some(sn)) = (ch.strain, twin.sensors.stage.sensilla_mut()) {
        sn.add_strain(a.clone());
    }
    let mut flight = Flight {
        p: LProbe {
            window_start,
            window,
            ..LProbe::default()
        },
        window,
        polarity,
        ch,
        base,
        spikes: Default::default(),
    };
    twin.fly(&mut flight)?;
    let Flight { mut p, spikes, .. } = flight;
    let steps = applied_steps(&dir.join("exchanges.csv"))?;
    // A command's update sees the spiking nodes up to and including its sample's step.
    for (&m, &(sample, _)) in &steps {
        let at = sample as f64 / p.steps_per_wingbeat + 1e-9;
        let last = |l: &Vec<f64>| l.iter().rev().find(|x| **x <= at).copied();
        for (k, pair) in spikes.iter().enumerate() {
            let s = match (last(&pair[0]), last(&pair[1])) {
                (Some(l), Some(r)) => Some(PairSpike {
                    mean: 0.5 * (l + r),
                    half_diff: 0.5 * (r - l),
                }),
                _ => None,
            };
            p.spike[k].insert(m, s);
        }
    }
    p.applied_step = steps.iter().map(|(m, (_, a))| (*m, *a)).collect();
    p.sample_step = steps.iter().map(|(m, (s, _))| (*m, *s)).collect();
    std::fs::remove_dir_all(dir).ok();
    Ok(p)
}

struct Flight<'a> {
    p: LProbe,
    window: [f64; 2],
    polarity: [f64; 2],
    ch: &'a Changes<'a>,
    base: &'a Path,
    /// Every spike of each pathway's two neurons (left, right), cycles since time zero.
    spikes: [[Vec<f64>; 2]; 2],
}

impl Observer for Flight<'_> {
    fn record(&mut self, twin: &Twin) -> anyhow::Result<()> {
        let (rec, p) = (twin.record(), &mut self.p);
        p.steps_per_wingbeat = 1.0 / (rec.wingbeat_frequency_hz * rec.dt_s);
        if let Some(sn) = twin.sensors.stage.sensilla() {
            for s in rec.samples() {
                let j = s.step as usize;
                if p.omega.len() <= j {
                    p.omega.resize(j + 1, [f64::NAN; 3]);
                }
                p.omega[j] = s.omega_body_rad_s;
                let lr = sn.strain_n(s, rec.wingbeat_frequency_hz);
                p.strain.insert(s.step, lr);
                for k in 0..2 {
                    let rel = s.wingbeat_phase - p.window_start[k];
                    let pass = rel.floor();
                    if rel - pass < self.window[k] {
                        let e = p.peaks[k]
                            .entry(pass as i64)
                            .or_insert([f64::NEG_INFINITY; 2]);
                        for side in 0..2 {
                            e[side] = e[side].max(self.polarity[k] * lr[side]);
                        }
                    }
                }
            }
        }
        Ok(())
    }

    fn hand_over(&mut self, twin: &mut Twin) -> anyhow::Result<()> {
        for m in twin.measurements().items() {
            let a = ANGLE_INPUTS
                .each_ref()
                .map(|x| m.afferents[x.afferent.slot()]);
            self.p.angle.insert(m.index, a);
        }
        switch_circuit(twin, self.ch.switch, self.base)
    }

    fn commands(&mut self, twin: &mut Twin) -> anyhow::Result<()> {
        // Once per wingbeat cycle per neuron, and an interval is shorter than a cycle, so no
        // spike is missed between two looks.
        let c = twin.circuit.stage.circuit();
        for (k, pw) in PATHWAYS.iter().enumerate() {
            for side in 0..2 {
                if let Some(ph) = c.last_spike_phase(pw.neurons[side]) {
                    let list = &mut self.spikes[k][side];
                    if list.last() != Some(&ph) {
                        list.push(ph);
                    }
                }
            }
        }
        let cmds = twin.commands_mut();
        let n = cmds.n as usize;
        for cmd in cmds.items[..n].iter_mut() {
            if let Some(d) = self.ch.inject.get(&cmd.measurement_index) {
                add_modes(&mut cmd.amplitudes, *d);
            }
            self.p
                .modes
                .insert(cmd.measurement_index, read_modes(&cmd.amplitudes));
        }
        Ok(())
    }
}

impl LProbe {
    /// The body rate about `axis` averaged over the wingbeat that ends at step `end`, rad/s.
    fn mean_rate(&self, axis: Axis, end: u64) -> anyhow::Result<f64> {
        let n = self.steps_per_wingbeat.round() as u64;
        let (a, b) = (end.saturating_sub(n) as usize, end as usize);
        if b >= self.omega.len() {
            bail!("the probing flight ended before step {end}: fly more wingbeats");
        }
        // The trapezoid rule over the steps a..=b.
        let c = axis.component();
        let mut sum = 0.0;
        for j in a..b {
            sum += 0.5 * (self.omega[j][c] + self.omega[j + 1][c]);
        }
        if !sum.is_finite() {
            bail!("the probing flight has no sample between steps {a} and {b}");
        }
        Ok(sum / (b - a) as f64)
    }

    fn spike_of(&self, k: usize, m: u64) -> anyhow::Result<PairSpike> {
        self.spike[k].get(&m).copied().flatten().ok_or_else(|| {
            anyhow!(
                "{}: no spike of both sides before command {m}",
                PATHWAYS[k].name
            )
        })
    }

    fn pass_before(&self, k: usize, phase: f64) -> i64 {
        (phase - self.window_start[k]).floor() as i64
    }

    /// Half the left-minus-right difference of the largest loads in a pass, N.
    fn half_diff_peak(&self, k: usize, pass: i64) -> anyhow::Result<f64> {
        let [l, r] = self.peaks[k]
            .get(&pass)
            .copied()
            .ok_or_else(|| anyhow!("no sample in window pass {pass} of pathway {k}'s field"))?;
        Ok(0.5 * (l - r))
    }

    fn angle_of(&self, k: usize, m: u64) -> anyhow::Result<f64> {
        self.angle
            .get(&m)
            .map(|a| a[k])
            .ok_or_else(|| anyhow!("no measurement {m}"))
    }

    fn modes_of(&self, m: u64) -> anyhow::Result<[f64; 3]> {
        self.modes
            .get(&m)
            .copied()
            .ok_or_else(|| anyhow!("no command answers measurement {m}"))
    }
}

/// One stage's gain (a central difference at the input, and at half of it).
#[derive(Debug, Clone, Serialize)]
pub struct LStage {
    pub stage: String,
    pub unit: String,
    pub input: f64,
    pub input_unit: String,
    pub gain: f64,
    pub gain_at_half: f64,
}

/// A pathway's ending on one wing mode: stages 3 and 4, and its term of the sum.
#[derive(Debug, Clone, Serialize)]
pub struct ModeTerm {
    pub mode: String,
    pub mode_per_phase: LStage,
    /// None where the pathway does not reach the mode (its stage 3 is exactly zero).
    pub rate_per_mode: Option<LStage>,
    /// M1 M2 M3 M4 of this pathway and mode (at the input, and at half of it).
    pub product: f64,
    pub product_at_half: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct PathwayGains {
    pub pathway: String,
    pub field: usize,
    /// The command that answers the pair's first spike that follows a whole window pass.
    pub command: u64,
    pub window_pass: i64,
    pub strain_per_rate: LStage,
    pub phase_per_strain: LStage,
    pub modes: Vec<ModeTerm>,
    /// The pathway's terms summed.
    pub product: f64,
    pub product_at_half: f64,
}

/// An angle input's ending on one wing mode: A3 and stage 4, and its term of the sum.
#[derive(Debug, Clone, Serialize)]
pub struct AngleTerm {
    pub mode: String,
    pub mode_per_reading: LStage,
    /// None where the input does not reach the mode (its A3 is exactly zero).
    pub rate_per_mode: Option<LStage>,
    /// A1 A3 M4 of this mode (at the input, and at half of it).
    pub product: f64,
    pub product_at_half: f64,
}

/// An angle input's part of the loop.
#[derive(Debug, Clone, Serialize)]
pub struct AngleGains {
    pub input: String,
    /// The first command whose reading is not zero (the ones before it read none).
    pub command: u64,
    pub reading_per_rate: LStage,
    pub modes: Vec<AngleTerm>,
    pub product: f64,
    pub product_at_half: f64,
}

/// The lateral chain's gains at one body rate.
#[derive(Debug, Clone, Serialize)]
pub struct LateralGains {
    pub axis: String,
    pub rate_rad_s: f64,
    pub pathways: Vec<PathwayGains>,
    /// The angle inputs' terms, of those the circuit has.
    pub angle_inputs: Vec<AngleGains>,
    /// Every pathway's terms summed, and the angle inputs'.
    pub sum: f64,
    pub sum_at_half: f64,
    pub end_to_end: f64,
    pub end_to_end_at_half: f64,
    /// |sum / end_to_end - 1|.
    pub mismatch: f64,
    pub mismatch_at_half: f64,
    /// The body rate is averaged over the wingbeat that ends at this step.
    pub read_at_step: u64,
    /// Per pathway: the step from which its command acts, and where its field's window pass
    /// (the one its spike follows) ends.
    pub acts_from_step: Vec<u64>,
    pub window_ends_at_step: Vec<u64>,
}

struct Bench<'a> {
    hover: toml::Table,
    /// Which angle inputs the circuit has.
    angle: [bool; 2],
    fields: [usize; 2],
    scratch: &'a Path,
    axis: Axis,
}

struct Op {
    reference: LProbe,
    /// Per pathway: its command, and the window pass before its spike.
    command: [u64; 2],
    window_pass: [i64; 2],
    /// The last command the reading sees.
    last: u64,
    read_at_step: u64,
    acts_from_step: [u64; 2],
    window_ends_at_step: [u64; 2],
    tonic: [[f64; 2]; 2],
}

/// The gains of the lateral chain about `axis` at rate `r` (and `r / 2`).
pub fn measure(
    table: &toml::Table,
    axis: Axis,
    control: &str,
    r: f64,
    wingbeats: u64,
    scratch: &Path,
) -> anyhow::Result<LateralGains> {
    let hover = with_sets(
        &quiet_hover(table, wingbeats)?,
        &[("circuit.file", format!("{control:?}"))],
    )?;
    let mut fields = [0; 2];
    let mut tonic = [[0.0; 2]; 2];
    for (k, pw) in PATHWAYS.iter().enumerate() {
        fields[k] = circuit_param(&hover, control, pw.field_param)? as usize;
        for side in 0..2 {
            tonic[k][side] = circuit_param(&hover, control, pw.tonic[side])?;
        }
    }
    let angle = ANGLE_INPUTS
        .each_ref()
        .map(|a| circuit_param(&hover, control, a.weight).is_ok());
    std::fs::create_dir_all(scratch)?;
    let bench = Bench {
        hover,
        angle,
        fields,
        scratch,
        axis,
    };
    let reference = bench.run(&bench.hover, &Changes::default(), "reference")?;
    let mut command = [0; 2];
    let mut window_pass = [0; 2];
    for k in 0..2 {
        let (m, s) = reference.spike[k]
            .iter()
            .find_map(|(m, s)| {
                s.filter(|s| reference.pass_before(k, s.mean) >= 0)
                    .map(|s| (*m, s))
            })
            .ok_or_else(|| {
                anyhow!(
                    "{}: never fired after a window of its field in {wingbeats} wingbeats of steady hover",
                    PATHWAYS[k].name
                )
            })?;
        command[k] = m;
        window_pass[k] = reference.pass_before(k, s.mean);
    }
    let last = command[0].max(command[1]);
    let read_at_step = *reference
        .applied_step
        .get(&(last + 1))
        .ok_or_else(|| anyhow!("command {} never acted: fly more wingbeats", last + 1))?;
    let mut acts_from_step = [0; 2];
    let mut window_ends_at_step = [0; 2];
    for k in 0..2 {
        acts_from_step[k] = *reference
            .applied_step
            .get(&command[k])
            .ok_or_else(|| anyhow!("command {} never acted", command[k]))?;
        let end = (window_pass[k] as f64 + reference.window_start[k] + reference.window[k])
            * reference.steps_per_wingbeat;
        window_ends_at_step[k] = end.ceil() as u64;
    }
    let op = Op {
        acts_from_step,
        window_ends_at_step,
        reference,
        command,
        window_pass,
        last,
        read_at_step,
        tonic,
    };
    let full = bench.gains_at(&op, r, "full")?;
    let half = bench.gains_at(&op, 0.5 * r, "half")?;
    std::fs::remove_dir_all(scratch).ok();
    let stage = |n: &str, u: &str, iu: &str, f: (f64, f64), h: (f64, f64)| LStage {
        stage: n.to_string(),
        unit: u.to_string(),
        input: f.0,
        input_unit: iu.to_string(),
        gain: f.1,
        gain_at_half: h.1,
    };
    // The body's rate per unit of a wing mode (stage 4), measured at the full and the half input.
    let rate_per_mode = |i: usize, f: Option<(f64, f64)>, h: Option<(f64, f64)>| match (f, h) {
        (Some(a), Some(b)) => Some(stage(
            &format!("{} rate per {}", axis.name(), MODES[i]),
            "rad/s per rad",
            "rad",
            a,
            b,
        )),
        _ => None,
    };
    let mut pathways = Vec::new();
    for k in 0..2 {
        let (f, h) = (&full.pathways[k], &half.pathways[k]);
        let mut modes = Vec::new();
        for i in 0..3 {
            let m3 = stage(MODES[i], "rad per cycle", "cycles", f.m3[i], h.m3[i]);
            let m4 = rate_per_mode(i, f.m4[i], h.m4[i]);
            let term = |p: &PathwayRaw| p.m1.1 * p.m2.1 * p.m3[i].1 * p.m4[i].map_or(0.0, |x| x.1);
            modes.push(ModeTerm {
                mode: MODES[i].to_string(),
                mode_per_phase: m3,
                rate_per_mode: m4,
                product: term(f),
                product_at_half: term(h),
            });
        }
        let product = modes.iter().map(|m| m.product).sum();
        let product_at_half = modes.iter().map(|m| m.product_at_half).sum();
        pathways.push(PathwayGains {
            pathway: PATHWAYS[k].name.to_string(),
            field: fields[k],
            command: op.command[k],
            window_pass: op.window_pass[k],
            strain_per_rate: stage(
                "strain difference per body rate",
                "nN per rad/s",
                "rad/s",
                f.m1,
                h.m1,
            ),
            phase_per_strain: stage(
                "phase difference per strain difference",
                "cycles per nN",
                "nN",
                f.m2,
                h.m2,
            ),
            modes,
            product,
            product_at_half,
        });
    }
    let mut angle_inputs = Vec::new();
    for (f, h) in full.angle.iter().zip(&half.angle) {
        let mut modes = Vec::new();
        for i in 0..3 {
            let m4 = rate_per_mode(i, f.m4[i], h.m4[i]);
            let term = |p: &AngleRaw| p.a1.1 * p.a3[i].1 * p.m4[i].map_or(0.0, |x| x.1);
            modes.push(AngleTerm {
                mode: MODES[i].to_string(),
                mode_per_reading: stage(MODES[i], "rad per rad", "rad", f.a3[i], h.a3[i]),
                rate_per_mode: m4,
                product: term(f),
                product_at_half: term(h),
            });
        }
        angle_inputs.push(AngleGains {
            input: ANGLE_INPUTS[f.input].name.to_string(),
            command: f.command,
            reading_per_rate: stage(
                "reading per body rate",
                "rad per rad/s",
                "rad/s",
                f.a1,
                h.a1,
            ),
            product: modes.iter().map(|m| m.product).sum(),
            product_at_half: modes.iter().map(|m| m.product_at_half).sum(),
            modes,
        });
    }
    let sum: f64 = pathways.iter().map(|p| p.product).sum::<f64>()
        + angle_inputs.iter().map(|a| a.product).sum::<f64>();
    let sum_at_half: f64 = pathways.iter().map(|p| p.product_at_half).sum::<f64>()
        + angle_inputs.iter().map(|a| a.product_at_half).sum::<f64>();
    Ok(LateralGains {
        axis: axis.name().to_string(),
        rate_rad_s: r,
        sum,
        sum_at_half,
        end_to_end: full.e2e,
        end_to_end_at_half: half.e2e,
        mismatch: (sum / full.e2e - 1.0).abs(),
        mismatch_at_half: (sum_at_half / half.e2e - 1.0).abs(),
        pathways,
        angle_inputs,
        read_at_step: op.read_at_step,
        acts_from_step: op.acts_from_step.to_vec(),
        window_ends_at_step: op.window_ends_at_step.to_vec(),
    })
}

/// A pathway's stages at one input as (input amplitude, gain).
struct PathwayRaw {
    m1: (f64, f64),
    m2: (f64, f64),
    m3: [(f64, f64); 3],
    m4: [Option<(f64, f64)>; 3],
}

/// An angle input's stages at one input as (input amplitude, gain).
struct AngleRaw {
    input: usize,
    command: u64,
    a1: (f64, f64),
    a3: [(f64, f64); 3],
    m4: [Option<(f64, f64)>; 3],
}

struct Raw {
    pathways: Vec<PathwayRaw>,
    angle: Vec<AngleRaw>,
    e2e: f64,
}

impl Bench<'_> {
    fn run(&self, t: &toml::Table, ch: &Changes, name: &str) -> anyhow::Result<LProbe> {
        probe(t, self.fields, ch, &self.scratch.join(name))
    }

    /// The hover with the pathways `silenced` (by index) silenced, and the angle inputs the
    /// circuit has but `keep`.
    fn silenced(&self, silenced: &[usize], keep: Option<usize>) -> anyhow::Result<toml::Table> {
        let angles = (0..2)
            .filter(|k| self.angle[*k] && Some(*k) != keep)
            .map(|k| ANGLE_INPUTS[k].weight);
        let sets: Vec<(&str, String)> = silenced
            .iter()
            .flat_map(|k| PATHWAYS[*k].drive.iter().copied())
            .chain(angles)
            .map(|w| (w, "0.0".to_string()))
            .collect();
        let keys: Vec<String> = sets
            .iter()
            .map(|(w, _)| format!("circuit.params.{w}"))
            .collect();
        let sets: Vec<(&str, String)> = keys
            .iter()
            .zip(sets)
            .map(|(k, (_, v))| (k.as_str(), v))
            .collect();
        with_sets(&self.hover, &sets)
    }

    fn with_rate(&self, t: &toml::Table, r: f64) -> anyhow::Result<toml::Table> {
        let mut w = [0.0; 3];
        w[self.axis.component()] = r.to_degrees();
        with_sets(
            t,
            &[(
                "perturbation.omega_body_deg_s",
                format!("[{:?}, {:?}, {:?}]", w[0], w[1], w[2]),
            )],
        )
    }

    fn gains_at(&self, op: &Op, r: f64, tag: &str) -> anyhow::Result<Raw> {
        let off_table = self.silenced(&[0, 1], None)?;
        // End to end, and stage 1 from the same silenced flights.
        let mut e2e = [0.0; 2];
        let mut strain = [[0.0; 2]; 2];
        let mut profile: [BTreeMap<u64, [f64; 2]>; 2] = Default::default();
        let mut off_runs = Vec::new();
        let mut angle_runs: [Vec<LProbe>; 2] = Default::default();
        for (i, sgn) in [1.0, -1.0].into_iter().enumerate() {
            let on = self.run(
                &self.with_rate(&self.hover, sgn * r)?,
                &Changes::default(),
                &format!("{tag}-on"),
            )?;
            let mut off = self.run(
                &self.with_rate(&off_table, sgn * r)?,
                &Changes::default(),
                &format!("{tag}-off"),
            )?;
            e2e[i] = on.mean_rate(self.axis, op.read_at_step)?
                - off.mean_rate(self.axis, op.read_at_step)?;
            for k in 0..2 {
                strain[k][i] = off.half_diff_peak(k, op.window_pass[k])?;
            }
            profile[i] = std::mem::take(&mut off.strain);
            for k in (0..2).filter(|k| self.angle[*k]) {
                angle_runs[k].push(self.run(
                    &self.with_rate(&self.silenced(&[0, 1], Some(k))?, sgn * r)?,
                    &Changes::default(),
                    &format!("{tag}-angle"),
                )?);
            }
            off_runs.push(off);
        }
        let e2e = (e2e[0] - e2e[1]) / (2.0 * r);
        let mut angle = Vec::new();
        for k in (0..2).filter(|k| self.angle[*k]) {
            angle.push(self.angle_gains(op, k, r, &off_runs, &angle_runs[k], tag)?);
        }
        let mut pathways = Vec::new();
        for k in 0..2 {
            let m1 = (strain[k][0] - strain[k][1]) / (2.0 * r) * 1e9; // nN per rad/s
            let s = (m1 * r).abs();
            let m2 = self.phase_per_strain(op, k, r, m1, &profile, tag)?;
            // Where the pair's difference does not move at this input (the spike moves in whole
            // integration steps), stages 3 and 4 are probed at one step, the smallest change
            // the pair can make; the pathway's term is then zero through stage 2.
            let step = 1.0 / op.reference.steps_per_wingbeat;
            let p = if m2 == 0.0 { step } else { (m2 * s).abs() };
            let mut m3 = [(p, 0.0); 3];
            let mut m4 = [None; 3];
            let (gains, shapes) = self.mode_per_phase(op, k, p, tag)?;
            for i in 0..3 {
                m3[i].1 = gains[i];
                if gains[i] != 0.0 {
                    let o = (gains[i] * p).abs();
                    m4[i] = Some((o, self.rate_per_mode(op, k, i, o, &shapes[i], tag)?));
                }
            }
            pathways.push(PathwayRaw {
                m1: (r, m1),
                m2: (s, m2),
                m3,
                m4,
            });
        }
        Ok(Raw {
            pathways,
            angle,
            e2e,
        })
    }

    /// Angle input k's stages, from the flights at `+r` and `-r` with everything silenced
    /// (`off`) and with that input alone acting (`on`).
    fn angle_gains(
        &self,
        op: &Op,
        k: usize,
        r: f64,
        off: &[LProbe],
        on: &[LProbe],
        tag: &str,
    ) -> anyhow::Result<AngleRaw> {
        let dh =
            |m: u64| -> anyhow::Result<f64> { Ok(off[0].angle_of(k, m)? - off[1].angle_of(k, m)?) };
        let mut command = None;
        for m in 0..=op.last {
            if dh(m)? != 0.0 {
                command = Some(m);
                break;
            }
        }
        let mut a3 = [(0.0, 0.0); 3];
        let mut m4 = [None; 3];
        let Some(c) = command else {
            // No reading before the body rate is read: the input adds nothing.
            return Ok(AngleRaw {
                input: k,
                command: op.last + 1,
                a1: (r, 0.0),
                a3,
                m4,
            });
        };
        let dh0 = dh(c)?;
        let a1 = dh0 / (2.0 * r);
        let h = (a1 * r).abs();
        let delta = |m: u64| -> anyhow::Result<[f64; 3]> {
            let (a, b, x, y) = (
                on[0].modes_of(m)?,
                off[0].modes_of(m)?,
                on[1].modes_of(m)?,
                off[1].modes_of(m)?,
            );
            Ok([0, 1, 2].map(|i| (a[i] - b[i]) - (x[i] - y[i])))
        };
        // Each command's change of the three modes, from the reading's first command on.
        let deltas = (c..=op.last)
            .map(|m| Ok((m, delta(m)?)))
            .collect::<anyhow::Result<BTreeMap<u64, [f64; 3]>>>()?;
        let d0 = deltas[&c];
        for i in 0..3 {
            let g = d0[i] / dh0;
            a3[i] = (h, g);
            if g != 0.0 {
                let shape: BTreeMap<u64, f64> =
                    deltas.iter().map(|(m, d)| (*m, d[i] / d0[i])).collect();
                let o = (g * h).abs();
                m4[i] = Some((o, self.rate_per_mode(op, 0, i, o, &shape, tag)?));
            }
        }
        Ok(AngleRaw {
            input: k,
            command: c,
            a1: (r, a1),
            a3,
            m4,
        })
    }

    /// Stage 2 of pathway k.
    fn phase_per_strain(
        &self,
        op: &Op,
        k: usize,
        r: f64,
        m1: f64,
        profile: &[BTreeMap<u64, [f64; 2]>; 2],
        tag: &str,
    ) -> anyhow::Result<f64> {
        let command = op.command[k];
        let s = (m1 * r).abs();
        let shape = half_difference_to_sample(profile, &op.reference.sample_step, command)?;
        let t = &self.hover;
        let mut phase = [0.0; 2];
        for (i, sgn) in [1.0, -1.0].into_iter().enumerate() {
            let scale = sgn * s / (m1 * r);
            let added: BTreeMap<u64, [f64; 2]> = shape
                .iter()
                .map(|(j, a)| (*j, [scale * a[0], scale * a[1]]))
                .collect();
            let ch = Changes {
                strain: Some(&added),
                ..Changes::default()
            };
            phase[i] = self
                .run(t, &ch, &format!("{tag}-sensilla"))?
                .spike_of(k, command)?
                .half_diff;
        }
        Ok((phase[0] - phase[1]) / (2.0 * s))
    }

    /// Stage 3 of pathway k: each mode's gain at its command, and the shape of its change over
    /// the commands up to the reading (relative to the first).
    #[allow(clippy::type_complexity)]
    fn mode_per_phase(
        &self,
        op: &Op,
        k: usize,
        p: f64,
        tag: &str,
    ) -> anyhow::Result<([f64; 3], [BTreeMap<u64, f64>; 3])> {
        let m0 = op.command[k];
        let [tl, tr] = op.tonic[k];
        let mut runs = Vec::new();
        for sgn in [1.0, -1.0] {
            let t = with_sets(
                &self.hover,
                &[
                    (
                        &format!("circuit.params.{}", PATHWAYS[k].tonic[0]),
                        format!("{:?}", (tl + sgn * p).rem_euclid(1.0)),
                    ),
                    (
                        &format!("circuit.params.{}", PATHWAYS[k].tonic[1]),
                        format!("{:?}", (tr - sgn * p).rem_euclid(1.0)),
                    ),
                ],
            )?;
            let ch = Changes {
                switch: Some((m0, &t)),
                ..Changes::default()
            };
            runs.push(self.run(&self.hover, &ch, &format!("{tag}-phase"))?);
        }
        let mut gains = [0.0; 3];
        let mut shapes: [BTreeMap<u64, f64>; 3] = Default::default();
        let d0 = {
            let (a, b) = (runs[0].modes_of(m0)?, runs[1].modes_of(m0)?);
            [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
        };
        for m in m0..=op.last {
            let (a, b) = (runs[0].modes_of(m)?, runs[1].modes_of(m)?);
            for i in 0..3 {
                if d0[i] != 0.0 {
                    shapes[i].insert(m, (a[i] - b[i]) / d0[i]);
                }
            }
        }
        for i in 0..3 {
            gains[i] = d0[i] / (2.0 * p);
        }
        Ok((gains, shapes))
    }

    /// Stage 4 of pathway k and mode i: the mode raised by o in stage 3's shape.
    fn rate_per_mode(
        &self,
        op: &Op,
        _k: usize,
        i: usize,
        o: f64,
        shape: &BTreeMap<u64, f64>,
        tag: &str,
    ) -> anyhow::Result<f64> {
        let t = &self.hover;
        let mut body = [0.0; 2];
        for (n, sgn) in [1.0, -1.0].into_iter().enumerate() {
            let inject = shape
                .iter()
                .map(|(m, f)| {
                    let mut d = [0.0; 3];
                    d[i] = sgn * o * f;
                    (*m, d)
                })
                .collect();
            let ch = Changes {
                inject,
                ..Changes::default()
            };
            body[n] = self
                .run(t, &ch, &format!("{tag}-mode"))?
                .mean_rate(self.axis, op.read_at_step)?;
        }
        Ok((body[0] - body[1]) / (2.0 * o))
    }
}

/// Prints the gains to `out` (a table, or JSON).
pub fn print(g: &LateralGains, json: bool, out: &mut dyn Write) -> anyhow::Result<()> {
    if json {
        writeln!(out, "{}", serde_json::to_string_pretty(g)?)?;
        return Ok(());
    }
    writeln!(
        out,
        "the b1 chain about {} as a sum of products, at a body rate of {} rad/s (and half of it); the body rate is read over the wingbeat up to step {}:",
        g.axis, g.rate_rad_s, g.read_at_step
    )?;
    writeln!(
        out,
        "pathway,stage,input,input_unit,gain,gain_at_half_input,unit"
    )?;
    let row = |out: &mut dyn Write, pw: &str, s: &LStage| {
        writeln!(
            out,
            "{},{},{:.6},{},{:.6e},{:.6e},{}",
            pw, s.stage, s.input, s.input_unit, s.gain, s.gain_at_half, s.unit
        )
    };
    for p in &g.pathways {
        row(out, &p.pathway, &p.strain_per_rate)?;
        row(out, &p.pathway, &p.phase_per_strain)?;
        for m in &p.modes {
            row(out, &p.pathway, &m.mode_per_phase)?;
            if let Some(s) = &m.rate_per_mode {
                row(out, &p.pathway, s)?;
            }
        }
    }
    for p in &g.pathways {
        for m in &p.modes {
            writeln!(
                out,
                "term {} -> {}: {:.6} (at half input {:.6})",
                p.pathway, m.mode, m.product, m.product_at_half
            )?;
        }
    }
    for h in &g.angle_inputs {
        let pw = h.input.as_str();
        row(out, pw, &h.reading_per_rate)?;
        for m in &h.modes {
            row(out, pw, &m.mode_per_reading)?;
            if let Some(s) = &m.rate_per_mode {
                row(out, pw, s)?;
            }
        }
        for m in &h.modes {
            writeln!(
                out,
                "term {pw} -> {}: {:.6} (at half input {:.6})",
                m.mode, m.product, m.product_at_half
            )?;
        }
        writeln!(
            out,
            "{pw} (its first command with a reading: {}): {:.6} (at half input {:.6})",
            h.command, h.product, h.product_at_half
        )?;
    }
    for (k, p) in g.pathways.iter().enumerate() {
        writeln!(
            out,
            "pathway {} (command {}, after window pass {} of field {}, which ends at step {}; the command acts from step {}): {:.6} (at half input {:.6})",
            p.pathway, p.command, p.window_pass, p.field, g.window_ends_at_step[k], g.acts_from_step[k], p.product, p.product_at_half
        )?;
    }
    writeln!(out,
        "sum of the products {:.6} (at half input {:.6}); end to end {:.6} (at half input {:.6}); mismatch {:.2} % ({:.2} %)",
        g.sum, g.sum_at_half, g.end_to_end, g.end_to_end_at_half, 100.0 * g.mismatch, 100.0 * g.mismatch_at_half
    )?;
    Ok(())
}
