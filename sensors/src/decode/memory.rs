//! The decoder's memory as numbers, for shooting methods (the closed-loop Floquet analysis):
//! what the decoder carries from one sample to the next that a perturbation of the body could
//! change. Read and written here, beside the decoder, so that a shooting method never keeps a
//! copy of the decoder's workings.

use super::HalteresSense;

impl HalteresSense {
    /// How many of the newest window entries the next readings use: each reading is a fit
    /// over one cycle (`n + 1` entries, both ends) less the drift of its signals' mean
    /// against the cycle before, so two cycles (`2 n + 1` entries) without a lead, and three
    /// with one (the reading one cycle earlier, and its drift). (With the drift's cycle left
    /// out, a flight from a perturbed orbit left the monodromy's prediction by 6 % at its
    /// second period: the map reset that cycle to the unperturbed one at every period.)
    fn remembered_entries(&self, lead: f64) -> usize {
        let n = self.window_steps;
        if lead == 0.0 {
            2 * n + 1
        } else {
            3 * n + 1
        }
    }

    /// Names of [`HalteresSense::memory`]'s numbers, for a decoder read with `lead` (any
    /// nonzero lead, pitch's or the lateral one, reads the cycle before), with the wings'
    /// motion when `wings`.
    pub fn memory_names(&self, lead: f64, wings: bool) -> Vec<String> {
        let mut v = Vec::new();
        for j in 0..self.remembered_entries(lead) {
            for side in ["left", "right"] {
                v.push(format!("haltere signal {side}, {j} steps back, rad"));
            }
        }
        if self.lowpass_hz.is_some() {
            for side in ["left", "right"] {
                v.push(format!("haltere sensilla filter {side}, rad"));
            }
        }
        if self.wings_remembered(wings) {
            for j in 0..self.remembered_entries(lead) {
                for what in [
                    "stroke asymmetry",
                    "stroke symmetric part",
                    "wing pitch asymmetry",
                ] {
                    v.push(format!("efference copy: wing {what}, {j} steps back, rad"));
                }
            }
        }
        v
    }

    /// Whether the memory holds the wings' motion: asked for (`wings`) and read (an
    /// efference copy is set).
    fn wings_remembered(&self, wings: bool) -> bool {
        wings && self.efference.is_some()
    }

    /// The decoder's memory that the body's motion writes: the sensilla signal of each
    /// haltere at every entry of the window the next readings use (newest first), and the
    /// sensilla filter's signal state when there is one, each times the beat period (rad: the
    /// signals are in rad/s); with `wings` and an efference copy, then the wings' motion the
    /// copy reads at the same entries (its stroke asymmetry, symmetric part and wing pitch
    /// asymmetry, rad), which the circuit's commands write. Leave the wings out only where
    /// they stay mirror-symmetric (a pitch-only loop on the longitudinal state): their
    /// asymmetry is then exactly zero and the copy reads nothing. Not in it, because no
    /// perturbation changes it: the reference waveforms and the times (the clock's), the
    /// forces' noise (refused by the caller), and the true rates kept for the steady-flight
    /// reading (read only until that reading is taken). `None` before a whole window has been
    /// sensed.
    pub fn memory(&self, lead: f64, wings: bool) -> Option<Vec<f64>> {
        let m = self.remembered_entries(lead);
        if self.window_steps == 0 || self.len < m {
            return None;
        }
        let t = self.beat_period_s;
        let mut v: Vec<f64> = self
            .window(0, m - 1)
            .flat_map(|e| [e.signal[0] * t, e.signal[1] * t])
            .collect();
        if self.lowpass_hz.is_some() {
            let f = self.filtered?;
            v.extend([f[0] * t, f[1] * t]);
        }
        if self.wings_remembered(wings) {
            v.extend(self.window(0, m - 1).flat_map(|e| e.wing));
        }
        Some(v)
    }

    /// Writes [`HalteresSense::memory`]'s numbers back (the same length; `Err` otherwise).
    pub fn set_memory(&mut self, lead: f64, wings: bool, x: &[f64]) -> Result<(), String> {
        let m = self.remembered_entries(lead);
        let filter = 2 * self.lowpass_hz.is_some() as usize;
        let wing = 3 * m * self.wings_remembered(wings) as usize;
        let want = 2 * m + filter + wing;
        if x.len() != want || self.len < m || self.beat_period_s <= 0.0 {
            return Err(format!(
                "haltere memory of {} numbers, expected {want} (a window of {m} entries sensed)",
                x.len()
            ));
        }
        let t = self.beat_period_s;
        let cap = self.ring.len();
        for j in 0..m {
            let e = &mut self.ring[(self.head + cap - j) % cap];
            e.signal = [x[2 * j] / t, x[2 * j + 1] / t];
        }
        if self.lowpass_hz.is_some() {
            if let Some(f) = self.filtered.as_mut() {
                f[0] = x[2 * m] / t;
                f[1] = x[2 * m + 1] / t;
            }
        }
        if wing > 0 {
            let w = &x[2 * m + filter..];
            for j in 0..m {
                let e = &mut self.ring[(self.head + cap - j) % cap];
                e.wing = [w[3 * j], w[3 * j + 1], w[3 * j + 2]];
            }
        }
        Ok(())
    }

    /// The sensilla force noise, N (a decoder with noise is not periodic).
    pub fn force_noise_n(&self) -> f64 {
        self.noise_n
    }
}

impl HalteresSense {
    /// The beat period of the last sample, s (0 before one).
    pub fn beat_period_s(&self) -> f64 {
        self.beat_period_s
    }
}
