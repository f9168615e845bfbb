//! `flyloop b1-chain`: looks inside the haltere-to-wing-hinge reflex while the fly flies.
//!
//! Flies a scenario in-process (the twin's stages and schedule) and prints, wingbeat by
//! wingbeat, what each stage of the b1 chain did: the largest strain each sensilla field felt
//! in its window, the spikes of each haltere's sensilla, each MNb1's spike phase, the stroke
//! offset each wing was commanded and the body's pitch and roll. `--calibrate` prints the tonic
//! firing phases of the two MNb1 averaged over the given wingbeats (what the circuit's
//! `PHI_TONIC_*` parameters hold).

use anyhow::Context;
use flight::scenario;
use flight::twin::{Observer, Twin};
use protocol::modes::Mode;
use protocol::sim_to_sensors::IntervalRecord;
use sim::process::{SimSettings, SimStage};
use std::io::Write;
use std::path::PathBuf;

/// Options of `flyloop b1-chain` (the launcher parses them; see its `B1ChainArgs`).
#[derive(Debug, Clone)]
pub struct B1ChainOptions {
    /// Scenario file (default: the embedded default).
    pub scenario: Option<PathBuf>,
    /// Overrides, as for `flyloop run`.
    pub sets: Vec<String>,
    /// Print every wingbeat's row (default: every 10th).
    pub every: Option<u64>,
    /// Average the MNb1 spike phases over the wingbeats from this one on and print them.
    pub calibrate_from: Option<u64>,
    /// Where the twin writes its run directory (default: a folder under the system's temp dir).
    pub out: Option<PathBuf>,
    /// Measure the chain as linear transformations: each stage's gain from its own small input,
    /// their product, and the loop gain end to end (from steady hover; see `b1_gains`).
    pub stage_gains: bool,
    /// With `--stage-gains`: the nose-up body rate the chain is probed with, rad/s (the
    /// other stages' inputs follow from it; every gain is also measured at half of it).
    pub rate_rad_s: f64,
    /// With `--stage-gains`: print JSON.
    pub json: bool,
    /// With `--stage-gains`: the body axis, `pitch` (the pitch-only `b1-reflex-pitch`), `roll`
    /// or `yaw` (the three-axis `b1-reflex`, its two pathways).
    pub axis: String,
    /// The output folder of the MNb1 silencing sweep (`flyloop sweep
    /// scenarios/mnb1-silencing.toml`): print its per-group table (nothing is flown).
    pub study: Option<PathBuf>,
    /// With `--study`: write its figures (PNG and SVG) into this folder.
    pub figures: Option<PathBuf>,
    /// With `--study`: the open-loop e-folding time to print beside it, wingbeats (`flyloop
    /// analyze averaged` reports it).
    pub e_fold_wingbeats: Option<f64>,
}

/// The default probing rate of `--stage-gains`, rad/s.
/// Small enough that halving it changes no stage gain by more than a part in a thousand
/// (at 0.25 rad/s the spike-phase gain already changes by a third: the spike moves in whole
/// steps, and the staircase shows).
pub const DEFAULT_PROBE_RATE_RAD_S: f64 = 0.2;

/// One wingbeat of the chain.
#[derive(Debug, Clone, Default)]
pub struct ChainRow {
    pub wingbeat: u64,
    /// Largest `polarity x strain` in each field's window, per haltere (left, right), nN.
    pub field_peak_nn: [Vec<f64>; 2],
    /// Sensilla spikes per haltere in the wingbeat.
    pub spikes: [u32; 2],
    /// Phase of each MNb1's last spike (cycles in [0, 1)), if it fired.
    pub mnb1_phase: [Option<f64>; 2],
    /// The commanded per-wing stroke offsets (left, right), rad.
    pub stroke_offset: [f64; 2],
    /// Body pitch and roll at the wingbeat's end, deg.
    pub pitch_deg: f64,
    pub roll_deg: f64,
}

/// Flies the scenario in-process and returns one row per wingbeat.
pub fn trace(table: &toml::Table, run_dir: &std::path::Path) -> anyhow::Result<Vec<ChainRow>> {
    let base = std::path::Path::new(".");
    let settings = SimSettings::from_table(table, base)?;
    let wingbeats = settings.run.wingbeats;
    let run_id = 7;
    let sim = SimStage::new(settings, run_dir, run_id, 1)?;
    let twin = Twin::from_table(sim, table, base, run_id)?;
    let n_fields = twin
        .sensors
        .stage
        .sensilla()
        .map_or(0, |s| s.params().fields.len());
    let mut chain = Chain {
        n_fields,
        wingbeats,
        rows: Vec::new(),
        last_step: None,
        offsets: [0.0; 2],
    };
    twin.fly(&mut chain)?;
    Ok(chain.rows)
}

/// The rows as the twin flies: what each stage did, read after every interval.
struct Chain {
    n_fields: usize,
    /// The run's wingbeats (`run.wingbeats`).
    wingbeats: u64,
    rows: Vec<ChainRow>,
    last_step: Option<u64>,
    offsets: [f64; 2],
}

impl Observer for Chain {
    fn interval_end(&mut self, twin: &Twin) -> anyhow::Result<()> {
        let (rec, meas, cmds) = (twin.record(), twin.measurements(), twin.commands());
        for c in cmds.items() {
            self.offsets = [
                c.amplitudes[Mode::StrokeOffsetLeft.slot()],
                c.amplitudes[Mode::StrokeOffsetRight.slot()],
            ];
        }
        let f = rec.wingbeat_frequency_hz;
        for s in rec.samples() {
            if matches!(self.last_step, Some(l) if s.step <= l) {
                continue;
            }
            self.last_step = Some(s.step);
            let wb = s.wingbeat_phase.floor().max(0.0) as u64;
            // The flight's last sample is the instant it ends (phase = run.wingbeats): the
            // start of a wingbeat that is not flown, whose row would hold that one sample,
            // in no field's window (a row of -inf peaks).
            if wb >= self.wingbeats {
                continue;
            }
            while self.rows.len() as u64 <= wb {
                self.rows.push(ChainRow {
                    wingbeat: self.rows.len() as u64,
                    field_peak_nn: [
                        vec![f64::NEG_INFINITY; self.n_fields],
                        vec![f64::NEG_INFINITY; self.n_fields],
                    ],
                    ..ChainRow::default()
                });
            }
            let row = &mut self.rows[wb as usize];
            if let Some(sn) = twin.sensors.stage.sensilla() {
                let strain = sn.strain_n(s, f);
                for (fi, field) in sn.params().fields.iter().enumerate() {
                    let rel = s.wingbeat_phase - (field.preferred_phase - 0.5 * field.window);
                    if rel - rel.floor() < field.window {
                        for (peaks, f_n) in row.field_peak_nn.iter_mut().zip(strain) {
                            let v = field.polarity * f_n * 1e9;
                            peaks[fi] = peaks[fi].max(v);
                        }
                    }
                }
            }
            let [w, x, y, z] = s.quaternion_wxyz;
            let q = glam::DQuat::from_xyzw(x, y, z, w).normalize();
            let nose = q * glam::DVec3::X;
            let left = q * glam::DVec3::Y;
            row.pitch_deg = nose.z.clamp(-1.0, 1.0).asin().to_degrees();
            row.roll_deg = (-left.z).clamp(-1.0, 1.0).asin().to_degrees();
            row.stroke_offset = self.offsets;
        }
        for sp in meas.spikes() {
            let wb = (sp.step as f64 / sim_steps_per_wingbeat(rec)).floor() as usize;
            if let Some(row) = self.rows.get_mut(wb) {
                row.spikes[sp.haltere.min(1) as usize] += 1;
            }
        }
        let c = twin.circuit.stage.circuit();
        for (i, name) in ["MNb1_L", "MNb1_R"].iter().enumerate() {
            if let Some(p) = c.last_spike_phase(name) {
                if let Some(row) = self.rows.get_mut(p.floor().max(0.0) as usize) {
                    row.mnb1_phase[i] = Some(p - p.floor());
                }
            }
        }
        Ok(())
    }
}

fn sim_steps_per_wingbeat(rec: &IntervalRecord) -> f64 {
    1.0 / (rec.wingbeat_frequency_hz * rec.dt_s)
}

pub fn run(a: &B1ChainOptions, w: &mut dyn Write) -> anyhow::Result<()> {
    if let Some(out) = &a.study {
        return crate::b1_study::run(out, a.figures.as_deref(), a.e_fold_wingbeats, w);
    }
    let r = scenario::load(a.scenario.as_deref(), &a.sets)?;
    if a.stage_gains {
        if !(a.rate_rad_s.is_finite() && a.rate_rad_s > 0.0 && a.rate_rad_s <= 50.0) {
            anyhow::bail!(
                "--rate-rad-s {}: allowed above 0 and at most 50 rad/s",
                a.rate_rad_s
            );
        }
        let scratch = crate::b1_gains::scratch_dir();
        let lateral = match a.axis.as_str() {
            "pitch" => None,
            "roll" => Some(crate::b1_gains_lateral::Axis::Roll),
            "yaw" => Some(crate::b1_gains_lateral::Axis::Yaw),
            other => anyhow::bail!("--axis {other:?}: allowed pitch, roll or yaw"),
        };
        if let Some(axis) = lateral {
            let g = crate::b1_gains_lateral::measure(
                &r.table,
                axis,
                "b1-reflex",
                a.rate_rad_s,
                8,
                &scratch,
            );
            std::fs::remove_dir_all(&scratch).ok();
            return crate::b1_gains_lateral::print(&g?, a.json, w);
        }
        let g = crate::b1_gains::measure(
            &r.table,
            "b1-reflex-pitch",
            "b1-reflex-pitch-silenced",
            a.rate_rad_s,
            8,
            &scratch,
        );
        // The probing flights' folders go, whether or not the measurement worked.
        std::fs::remove_dir_all(&scratch).ok();
        let g = g?;
        return crate::b1_gains::print(&g, a.json, w);
    }
    let dir = a.out.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("flyloop-b1-chain-{}", std::process::id()))
    });
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let rows = trace(&r.table, &dir)?;
    let every = a.every.unwrap_or(10).max(1);
    writeln!(w, "wingbeat,peak_L_nn,peak_R_nn,spikes_L,spikes_R,mnb1_L,mnb1_R,offset_L_rad,offset_R_rad,pitch_deg,roll_deg")?;
    // A field whose window held no sample in the wingbeat has no peak: "-".
    let fmt_peaks = |v: &[f64]| {
        v.iter()
            .map(|x| {
                if x.is_finite() {
                    format!("{x:.2}")
                } else {
                    "-".to_string()
                }
            })
            .collect::<Vec<_>>()
            .join("/")
    };
    let fmt_phase = |p: Option<f64>| p.map_or("-".to_string(), |p| format!("{p:.4}"));
    for row in rows.iter().filter(|r| r.wingbeat % every == 0) {
        writeln!(
            w,
            "{},{},{},{},{},{},{},{:.6},{:.6},{:.3},{:.3}",
            row.wingbeat,
            fmt_peaks(&row.field_peak_nn[0]),
            fmt_peaks(&row.field_peak_nn[1]),
            row.spikes[0],
            row.spikes[1],
            fmt_phase(row.mnb1_phase[0]),
            fmt_phase(row.mnb1_phase[1]),
            row.stroke_offset[0],
            row.stroke_offset[1],
            row.pitch_deg,
            row.roll_deg
        )?;
    }
    if let Some(from) = a.calibrate_from {
        for (i, side) in ["left", "right"].iter().enumerate() {
            let ph: Vec<f64> = rows
                .iter()
                .filter(|r| r.wingbeat >= from)
                .filter_map(|r| r.mnb1_phase[i])
                .collect();
            let mean = ph.iter().sum::<f64>() / ph.len().max(1) as f64;
            writeln!(
                w,
                "tonic phase of the {side} MNb1 over {} wingbeats: {mean:.6} cycles",
                ph.len()
            )?;
        }
    }
    if a.out.is_none() {
        std::fs::remove_dir_all(&dir).ok();
    }
    Ok(())
}
