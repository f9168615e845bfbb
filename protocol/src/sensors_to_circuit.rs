//! Messages from the sensor process to the circuit: the measurements taken in one interval,
//! and, beside them, the interval's step clock and the spikes of the haltere sensilla.
//!
//! A batch carries, for every integration step it covers (`first_step ..
//! first_step + n_steps`), the sim's wingbeat phase at that step, and every sensilla spike of
//! those steps, each at the step it was emitted in; the steps are the new ones of the interval
//! record the measurements came from, so every step of a run is in exactly one batch. A
//! spiking circuit runs its neurons step by step through them (`circuit::engine`), so spike
//! times are exact to a step, not to an exchange. At most [`MAX_SPIKES_PER_INTERVAL`] spikes
//! travel in one batch; spikes beyond that are counted in `dropped_spikes`, and a circuit that
//! reads spikes refuses such a batch (`circuit::stage`: the run stops with an error naming the
//! count, the limit and what to change), so no flight goes on with a truncated spike train.
//!
//! **How many spikes an exchange can carry.** A sensillum fires at most once per pass of its
//! field's window (`sensors::sensilla`), and an exchange covers at most one regular exchange
//! interval, `1 / exchanges_per_wingbeat` of a wingbeat (a measurement may end it earlier,
//! never later: `schedule::Schedule::exchange_end`), whatever the sensing interval. So an
//! exchange holds at most one or two passes of each field (two only when the interval and the
//! window together span more than a wingbeat), on each of the two halteres. The shipped
//! sensilla file (five fields, 224 sensilla per haltere) emits at most 448 spikes in one
//! exchange at one exchange per wingbeat, and 320 at two (the falling half-stroke's three
//! fields); `sensors::sensilla::Sensilla::max_spikes_per_exchange` computes the bound for any
//! file and schedule. The bound is 1024 to keep that with room to spare at 16 KiB; the largest
//! file the sensilla loader accepts (16 fields of 256 sensilla, windows of a whole wingbeat)
//! could emit 16384, a 256 KiB message per exchange, which is not worth its memory for a case
//! that is refused when it happens.

use crate::sim_to_sensors::MAX_SAMPLES_PER_RECORD;
use crate::Header;
use iceoryx2::prelude::ZeroCopySend;

/// Most measurements in one exchange interval.
pub const MAX_MEASUREMENTS_PER_INTERVAL: usize = 64;
/// Most sensilla spikes in one exchange interval; more are dropped and counted, and a spiking
/// circuit refuses the batch (module docs: how many an exchange can carry).
pub const MAX_SPIKES_PER_INTERVAL: usize = 1024;
/// Most steps one batch covers (a record's samples: the first record also carries step 0).
pub const MAX_STEPS_PER_BATCH: usize = MAX_SAMPLES_PER_RECORD;
/// Number of afferent channels in a measurement.
pub const N_AFFERENTS: usize = 12;

/// The afferent channels, by slot. Rates follow the body axes with the sign conventions of the
/// crate docs: `pitch_rate` is nose-up positive (it is `-omega_body_y`), `roll_rate` right wing
/// down positive (`omega_body_x`), `yaw_rate` nose left positive (`omega_body_z`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(usize)]
pub enum Afferent {
    /// Roll rate, rad/s.
    RollRate = 0,
    /// Pitch rate (nose up positive), rad/s.
    PitchRate = 1,
    /// Yaw rate (nose left positive), rad/s.
    YawRate = 2,
    /// Roll angle, rad, within +-pi/2 (yaw-pitch-roll Euler angles on the branch where pitch
    /// runs through nose-vertical).
    Roll = 3,
    /// Body pitch minus the trimmed hover pitch, rad, in (-pi, pi]; continuous through
    /// nose-vertical.
    Pitch = 4,
    /// Yaw (heading) angle, rad.
    Yaw = 5,
    /// Height of the centre of mass above its start, m.
    Altitude = 6,
    /// Vertical velocity, m/s.
    VerticalVelocity = 7,
    /// Horizontal velocity along the heading, m/s.
    ForwardVelocity = 8,
    /// Horizontal velocity to the fly's left, m/s.
    LateralVelocity = 9,
}

impl Afferent {
    /// Every channel, in slot order.
    pub const ALL: [Afferent; 10] = [
        Afferent::RollRate,
        Afferent::PitchRate,
        Afferent::YawRate,
        Afferent::Roll,
        Afferent::Pitch,
        Afferent::Yaw,
        Afferent::Altitude,
        Afferent::VerticalVelocity,
        Afferent::ForwardVelocity,
        Afferent::LateralVelocity,
    ];

    /// The name used in circuit files and `exchanges.csv`.
    pub const fn name(self) -> &'static str {
        match self {
            Afferent::RollRate => "roll_rate_rad_s",
            Afferent::PitchRate => "pitch_rate_rad_s",
            Afferent::YawRate => "yaw_rate_rad_s",
            Afferent::Roll => "roll_rad",
            Afferent::Pitch => "pitch_rad",
            Afferent::Yaw => "yaw_rad",
            Afferent::Altitude => "altitude_m",
            Afferent::VerticalVelocity => "vertical_velocity_m_s",
            Afferent::ForwardVelocity => "forward_velocity_m_s",
            Afferent::LateralVelocity => "lateral_velocity_m_s",
        }
    }

    pub const fn slot(self) -> usize {
        self as usize
    }

    pub fn from_name(name: &str) -> Option<Afferent> {
        Afferent::ALL.into_iter().find(|a| a.name() == name)
    }

    pub fn names() -> Vec<&'static str> {
        Afferent::ALL.iter().map(|a| a.name()).collect()
    }
}

/// One measurement, taken at `t_s = t0 + m * Ts`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("flyloop::Measurement")]
pub struct Measurement {
    /// Measurement index `m`.
    pub index: u64,
    /// The last integration step whose sample the measurement used (its time is at or before
    /// `t_s`).
    pub sample_step: u64,
    /// Nominal sensing time, s.
    pub t_s: f64,
    /// Afferent values by [`Afferent`] slot; unused slots are NaN-free zeros.
    pub afferents: [f64; N_AFFERENTS],
}

/// One spike of a haltere sensillum.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("flyloop::Spike")]
pub struct Spike {
    /// Global integration step in which the spike was emitted.
    pub step: u64,
    /// Haltere: 0 left, 1 right.
    pub haltere: u16,
    /// Field of campaniform sensilla on that haltere (index in the sensilla file).
    pub field: u16,
    /// Sensillum within the field.
    pub unit: u32,
}

/// Haltere index of the left haltere in [`Spike::haltere`].
pub const HALTERE_LEFT: u16 = 0;
/// Haltere index of the right haltere in [`Spike::haltere`].
pub const HALTERE_RIGHT: u16 = 1;

/// The measurements taken in one interval, in index order, and the interval's steps and
/// spikes (module docs).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("flyloop::MeasurementBatch")]
pub struct MeasurementBatch {
    pub header: Header,
    /// Measurements in use.
    pub n: u32,
    pub reserved: u32,
    pub items: [Measurement; MAX_MEASUREMENTS_PER_INTERVAL],
    /// First integration step covered.
    pub first_step: u64,
    /// Steps covered (entries of `wingbeat_phase` in use).
    pub n_steps: u32,
    /// Spikes in use.
    pub n_spikes: u32,
    /// Spikes of the covered steps that did not fit and were dropped.
    pub dropped_spikes: u32,
    pub reserved2: u32,
    /// Integration step, s (0 in a batch that covers no step).
    pub dt_s: f64,
    /// The sim's wingbeat phase (cycles since time zero) at each covered step.
    pub wingbeat_phase: [f64; MAX_STEPS_PER_BATCH],
    /// Spikes of the covered steps, in step order.
    pub spikes: [Spike; MAX_SPIKES_PER_INTERVAL],
}

impl MeasurementBatch {
    pub fn items(&self) -> &[Measurement] {
        &self.items[..self.n as usize]
    }

    /// The wingbeat phase of the covered steps.
    pub fn phases(&self) -> &[f64] {
        &self.wingbeat_phase[..(self.n_steps as usize).min(MAX_STEPS_PER_BATCH)]
    }

    /// The spikes in use.
    pub fn spikes(&self) -> &[Spike] {
        &self.spikes[..(self.n_spikes as usize).min(MAX_SPIKES_PER_INTERVAL)]
    }

    /// Every spike the sensilla emitted in the covered steps: those carried and those dropped.
    pub fn spikes_emitted(&self) -> u64 {
        self.n_spikes as u64 + self.dropped_spikes as u64
    }

    /// Adds a spike, or counts it as dropped when the batch is full.
    pub fn push_spike(&mut self, spike: Spike) {
        let n = self.n_spikes as usize;
        if n < MAX_SPIKES_PER_INTERVAL {
            self.spikes[n] = spike;
            self.n_spikes += 1;
        } else {
            self.dropped_spikes = self.dropped_spikes.saturating_add(1);
        }
    }

    pub fn empty(header: Header) -> Self {
        Self {
            header,
            n: 0,
            reserved: 0,
            items: [Measurement::default(); MAX_MEASUREMENTS_PER_INTERVAL],
            first_step: 0,
            n_steps: 0,
            n_spikes: 0,
            dropped_spikes: 0,
            reserved2: 0,
            dt_s: 0.0,
            wingbeat_phase: [0.0; MAX_STEPS_PER_BATCH],
            spikes: [Spike::default(); MAX_SPIKES_PER_INTERVAL],
        }
    }
}

impl crate::header::Framed for MeasurementBatch {
    fn header(&self) -> &Header {
        &self.header
    }
}

impl crate::header::Reusable for MeasurementBatch {
    fn reset(&mut self) {
        self.header = Header::default();
        self.n = 0;
        self.reserved = 0;
        self.first_step = 0;
        self.n_steps = 0;
        self.n_spikes = 0;
        self.dropped_spikes = 0;
        self.reserved2 = 0;
        self.dt_s = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    #[test]
    fn layouts_are_fixed() {
        assert_eq!(size_of::<Measurement>(), 24 + 8 * N_AFFERENTS);
        assert_eq!(offset_of!(Measurement, index), 0);
        assert_eq!(offset_of!(Measurement, sample_step), 8);
        assert_eq!(offset_of!(Measurement, t_s), 16);
        assert_eq!(offset_of!(Measurement, afferents), 24);
        assert_eq!(offset_of!(MeasurementBatch, n), 48);
        assert_eq!(offset_of!(MeasurementBatch, items), 56);
        let tail = 56 + MAX_MEASUREMENTS_PER_INTERVAL * size_of::<Measurement>();
        assert_eq!(offset_of!(MeasurementBatch, first_step), tail);
        assert_eq!(offset_of!(MeasurementBatch, n_steps), tail + 8);
        assert_eq!(offset_of!(MeasurementBatch, n_spikes), tail + 12);
        assert_eq!(offset_of!(MeasurementBatch, dropped_spikes), tail + 16);
        assert_eq!(offset_of!(MeasurementBatch, dt_s), tail + 24);
        assert_eq!(offset_of!(MeasurementBatch, wingbeat_phase), tail + 32);
        let spikes = tail + 32 + 8 * MAX_STEPS_PER_BATCH;
        assert_eq!(offset_of!(MeasurementBatch, spikes), spikes);
        assert_eq!(size_of::<Spike>(), 16);
        assert_eq!(offset_of!(Spike, haltere), 8);
        assert_eq!(offset_of!(Spike, field), 10);
        assert_eq!(offset_of!(Spike, unit), 12);
        assert_eq!(
            size_of::<MeasurementBatch>(),
            spikes + MAX_SPIKES_PER_INTERVAL * size_of::<Spike>()
        );
        unsafe {
            assert_eq!(
                <MeasurementBatch as ZeroCopySend>::type_name(),
                "flyloop::MeasurementBatch"
            );
        }
    }

    #[test]
    fn spikes_beyond_the_bound_are_counted_as_dropped() {
        let mut b = MeasurementBatch::empty(Header::default());
        for i in 0..MAX_SPIKES_PER_INTERVAL + 3 {
            b.push_spike(Spike {
                step: i as u64,
                ..Spike::default()
            });
        }
        assert_eq!(b.spikes().len(), MAX_SPIKES_PER_INTERVAL);
        assert_eq!(b.dropped_spikes, 3);
        assert_eq!(b.spikes()[5].step, 5);
    }

    #[test]
    fn names_round_trip() {
        for (i, a) in Afferent::ALL.iter().enumerate() {
            assert_eq!(a.slot(), i);
            assert!(a.slot() < N_AFFERENTS);
            assert_eq!(Afferent::from_name(a.name()), Some(*a));
        }
    }
}
