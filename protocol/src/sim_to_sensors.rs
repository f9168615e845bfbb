//! Messages from the sim to the sensor process: one record per exchange interval.

use crate::Header;
use iceoryx2::prelude::ZeroCopySend;

/// Most integration steps in one exchange interval.
pub const MAX_STEPS_PER_INTERVAL: usize = 512;
/// Samples in a record: the interval's start state and the state after every step.
pub const MAX_SAMPLES_PER_RECORD: usize = MAX_STEPS_PER_INTERVAL + 1;
/// Most commands that can start acting inside one interval.
pub const MAX_APPLIED_PER_INTERVAL: usize = 64;

/// The body's state at one integration step, with what the sensors need.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("flyloop::BodySample")]
pub struct BodySample {
    /// Global integration step index (step `j` is at `t = j * dt`).
    pub step: u64,
    /// Simulated time, s.
    pub t_s: f64,
    /// Position of the body's centre of mass in the world frame, m.
    pub position_m: [f64; 3],
    /// Velocity of the body's centre of mass in the world frame, m/s.
    pub velocity_m_s: [f64; 3],
    /// Orientation `[w, x, y, z]`, rotating body-frame vectors into the world frame.
    pub quaternion_wxyz: [f64; 4],
    /// Angular velocity of the body, body frame, rad/s.
    pub omega_body_rad_s: [f64; 3],
    /// Angular acceleration of the body, body frame, rad/s^2.
    pub omega_dot_body_rad_s2: [f64; 3],
    /// Linear acceleration of the body's centre of mass, world frame, m/s^2 (kinematic: gravity
    /// is not included; a body at rest has zero).
    pub accel_world_m_s2: [f64; 3],
    /// Wingbeat phase in cycles since time zero (`t * f`); a whole number at every dorsal
    /// stroke reversal. The halteres beat in antiphase with it.
    pub wingbeat_phase: f64,
    /// Wing angles relative to the body, rad: right stroke, deviation, pitch; then left.
    pub wing_angles_rad: [f64; 6],
}

/// A command that started acting inside the interval.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("flyloop::AppliedCommand")]
pub struct AppliedCommand {
    /// Index `m` of the measurement this command answers.
    pub measurement_index: u64,
    /// Global step at which it started acting.
    pub applied_step: u64,
    /// Requested action time `t_s + Td`, s.
    pub requested_t_s: f64,
    /// Actual action time, s.
    pub applied_t_s: f64,
    /// 1 when the schedule raised the delay to the next exchange boundary, else 0.
    pub raised: u32,
    /// Explicit padding.
    pub reserved: u32,
}

/// Everything the sim publishes at the end of interval `header.interval`.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("flyloop::IntervalRecord")]
pub struct IntervalRecord {
    pub header: Header,
    /// Samples in use (steps per interval + 1).
    pub n_samples: u32,
    /// Commands in use in `applied`.
    pub n_applied: u32,
    /// Wingbeat frequency, Hz.
    pub wingbeat_frequency_hz: f64,
    /// Integration step, s.
    pub dt_s: f64,
    /// Body pitch of trimmed hover, rad: attitude afferents report pitch relative to it.
    pub reference_pitch_rad: f64,
    /// States from the interval's start to its end, inclusive.
    pub samples: [BodySample; MAX_SAMPLES_PER_RECORD],
    /// Commands that started acting in this interval.
    pub applied: [AppliedCommand; MAX_APPLIED_PER_INTERVAL],
}

impl IntervalRecord {
    /// The samples in use.
    pub fn samples(&self) -> &[BodySample] {
        &self.samples[..self.n_samples as usize]
    }

    /// The applied commands in use.
    pub fn applied(&self) -> &[AppliedCommand] {
        &self.applied[..self.n_applied as usize]
    }

    /// Sets every field to zero in place (as a fresh shared-memory loan is filled).
    pub fn clear(&mut self) {
        // SAFETY: all-zero bits are a valid value of every field (integers and floats).
        unsafe { std::ptr::write_bytes(self as *mut Self, 0, 1) }
    }

    /// An empty record on the heap (the record is about 125 KiB: too large for a stack value).
    pub fn boxed_zeroed() -> Box<Self> {
        // SAFETY: every field is a plain integer or float, for which all-zero bits are valid.
        unsafe {
            let layout = std::alloc::Layout::new::<Self>();
            let ptr = std::alloc::alloc_zeroed(layout) as *mut Self;
            if ptr.is_null() {
                std::alloc::handle_alloc_error(layout);
            }
            Box::from_raw(ptr)
        }
    }
}

impl crate::header::Framed for IntervalRecord {
    fn header(&self) -> &Header {
        &self.header
    }
}

impl crate::header::Reusable for IntervalRecord {
    fn reset(&mut self) {
        self.header = Header::default();
        self.n_samples = 0;
        self.n_applied = 0;
        self.wingbeat_frequency_hz = 0.0;
        self.dt_s = 0.0;
        self.reference_pitch_rad = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{align_of, offset_of, size_of};

    #[test]
    fn layouts_are_fixed() {
        assert_eq!(size_of::<BodySample>(), 8 * 28);
        assert_eq!(offset_of!(BodySample, step), 0);
        assert_eq!(offset_of!(BodySample, t_s), 8);
        assert_eq!(offset_of!(BodySample, position_m), 16);
        assert_eq!(offset_of!(BodySample, velocity_m_s), 40);
        assert_eq!(offset_of!(BodySample, quaternion_wxyz), 64);
        assert_eq!(offset_of!(BodySample, omega_body_rad_s), 96);
        assert_eq!(offset_of!(BodySample, omega_dot_body_rad_s2), 120);
        assert_eq!(offset_of!(BodySample, accel_world_m_s2), 144);
        assert_eq!(offset_of!(BodySample, wingbeat_phase), 168);
        assert_eq!(offset_of!(BodySample, wing_angles_rad), 176);
        assert_eq!(size_of::<AppliedCommand>(), 40);
        assert_eq!(offset_of!(AppliedCommand, raised), 32);
        assert_eq!(offset_of!(IntervalRecord, header), 0);
        assert_eq!(offset_of!(IntervalRecord, n_samples), 48);
        assert_eq!(offset_of!(IntervalRecord, n_applied), 52);
        assert_eq!(offset_of!(IntervalRecord, wingbeat_frequency_hz), 56);
        assert_eq!(offset_of!(IntervalRecord, dt_s), 64);
        assert_eq!(offset_of!(IntervalRecord, reference_pitch_rad), 72);
        assert_eq!(offset_of!(IntervalRecord, samples), 80);
        assert_eq!(
            offset_of!(IntervalRecord, applied),
            80 + MAX_SAMPLES_PER_RECORD * size_of::<BodySample>()
        );
        assert_eq!(
            size_of::<IntervalRecord>(),
            80 + MAX_SAMPLES_PER_RECORD * size_of::<BodySample>() + MAX_APPLIED_PER_INTERVAL * 40
        );
        assert_eq!(align_of::<IntervalRecord>(), 8);
        unsafe {
            assert_eq!(
                <IntervalRecord as ZeroCopySend>::type_name(),
                "flyloop::IntervalRecord"
            );
            assert_eq!(
                <BodySample as ZeroCopySend>::type_name(),
                "flyloop::BodySample"
            );
        }
    }

    #[test]
    fn boxed_zeroed_is_empty() {
        let r = IntervalRecord::boxed_zeroed();
        assert!(r.samples().is_empty());
        assert!(r.applied().is_empty());
    }
}
