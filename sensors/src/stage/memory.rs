//! The stage's memory as numbers, for shooting methods (the closed-loop Floquet analysis): what
//! the stage carries from one sample to the next that a perturbation of the body could change,
//! exported and imported by the stage itself, so that an analysis never keeps a copy of the
//! decoder's workings.
//!
//! Kind `halteres`: the error of the integrated attitude against the true one in pitch and
//! roll (the leak pulls both back towards hover: a state that decays), the rate that drives
//! the integral (held between the decoder's refreshes), the steady-flight reading when it
//! adapts, then the decoder's own memory ([`crate::decode::HalteresSense::memory`]). Not in
//! it: the heading error of the integrated attitude (nothing pulls it back, and a fly turned
//! by any angle flies the same: a neutral direction, a multiplier of exactly 1 that says
//! nothing of stability; [`SensorStage::rebase_last_sample`] keeps it), and a held
//! steady-flight reading (a constant of the loop once taken). The ideal kinds remember nothing
//! a shooting method needs beyond what the rebase keeps: no numbers.

use super::*;

impl SensorStage {
    fn adapting(&self) -> bool {
        self.cancel && self.adapt_wb > 0.0
    }

    /// Names of [`SensorStage::memory`]'s numbers, with units.
    pub fn memory_names(&self) -> Vec<String> {
        let Some(h) = self.halteres.as_ref() else {
            return Vec::new();
        };
        let mut v: Vec<String> = [
            "sensed pitch error (integrated minus true), rad",
            "sensed roll error (integrated minus true), rad",
            "sensed roll rate driving the integral / wingbeat frequency, rad",
            "sensed pitch rate driving the integral / wingbeat frequency, rad",
            "sensed yaw rate driving the integral / wingbeat frequency, rad",
        ]
        .map(String::from)
        .to_vec();
        if self.adapting() {
            for a in ["x", "y", "z"] {
                v.push(format!(
                    "steady-flight reading omega_{a} / wingbeat frequency, rad"
                ));
            }
        }
        v.extend(h.memory_names(self.lead));
        v
    }

    /// The memory at the last sample (see the module docs), or why there is none to take:
    /// noise, or a window not yet sensed, or no steady-flight reading yet.
    pub fn memory(&self) -> Result<Vec<f64>, String> {
        let Some(h) = self.halteres.as_ref() else {
            return Ok(Vec::new());
        };
        if h.force_noise_n() != 0.0 {
            return Err("the sensilla force noise makes the loop aperiodic".into());
        }
        let Some(last) = self.last else {
            return Err("no sample ingested yet".into());
        };
        if self.cancel && self.baseline.is_none() {
            return Err("no steady-flight reading taken yet".into());
        }
        let t = h.beat_period_s();
        let q_true = sample_attitude(&last);
        let (pt, rt, _) = self.heading_true.branch().angles(q_true);
        let (po, ro, _) = self.heading_own.branch().angles(self.q_own);
        let mut v = vec![wrap_pi(po - pt), wrap_pi(ro - rt)];
        let w = self.omega_own;
        v.extend([w.x * t, -w.y * t, w.z * t]);
        if self.adapting() {
            let (b, _) = self.baseline.expect("checked above");
            v.extend([b.x * t, b.y * t, b.z * t]);
        }
        v.extend(
            h.memory(self.lead)
                .ok_or("the decoder has not yet sensed a whole window")?,
        );
        Ok(v)
    }

    /// Writes [`SensorStage::memory`]'s numbers back; the heading of the integrated attitude
    /// is kept.
    pub fn set_memory(&mut self, x: &[f64]) -> Result<(), String> {
        let Some(t) = self.halteres.as_ref().map(|h| h.beat_period_s()) else {
            return if x.is_empty() {
                Ok(())
            } else {
                Err(format!(
                    "{} memory numbers for a stage without memory",
                    x.len()
                ))
            };
        };
        let own = if self.adapting() { 8 } else { 5 };
        if x.len() < own {
            return Err(format!(
                "{} memory numbers, expected at least {own}",
                x.len()
            ));
        }
        let Some(last) = self.last else {
            return Err("no sample ingested yet".into());
        };
        let q_true = sample_attitude(&last);
        let (pt, rt, _) = self.heading_true.branch().angles(q_true);
        let (_, _, yo) = self.heading_own.branch().angles(self.q_own);
        self.q_own = from_euler_angles(pt + x[0], rt + x[1], yo);
        self.omega_own = DVec3::new(x[2] / t, -x[3] / t, x[4] / t);
        if self.adapting() {
            let at = self.baseline.map(|(_, at)| at).unwrap_or(last.t_s);
            self.baseline = Some((DVec3::new(x[5], x[6], x[7]) / t, at));
        }
        let lead = self.lead;
        self.halteres
            .as_mut()
            .expect("checked above")
            .set_memory(lead, &x[own..])
    }
}
