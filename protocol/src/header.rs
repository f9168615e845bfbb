//! The header every message carries.

use iceoryx2::prelude::ZeroCopySend;

/// Version of the message layouts and of the schedule contract. A peer that reports another
/// version is refused at connect time.
pub const PROTOCOL_VERSION: u32 = 3;

/// The common header of every flyloop message.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("flyloop::Header")]
pub struct Header {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// Explicit padding so the layout is the same in every language.
    pub reserved: u32,
    /// Identifier of the run (the same in all processes of one run).
    pub run_id: u64,
    /// Identifier of the sending process instance (changes when a process is replaced).
    pub sender_instance_id: u64,
    /// Exchange interval this message belongs to.
    pub interval: u64,
    /// Simulated time the message refers to (the interval's end for records), in ns.
    pub sim_time_ns: i64,
    /// Per-sender sequence number, starting at 0.
    pub sequence: u64,
}

impl Header {
    /// A header for `interval` stamped with the current protocol version.
    pub fn new(
        run_id: u64,
        sender_instance_id: u64,
        interval: u64,
        sim_time_ns: i64,
        sequence: u64,
    ) -> Self {
        Self {
            protocol_version: PROTOCOL_VERSION,
            reserved: 0,
            run_id,
            sender_instance_id,
            interval,
            sim_time_ns,
            sequence,
        }
    }

    /// Checks that a received header belongs to this run and speaks this protocol.
    pub fn check(&self, run_id: u64) -> Result<(), HeaderError> {
        if self.protocol_version != PROTOCOL_VERSION {
            return Err(HeaderError::Version {
                theirs: self.protocol_version,
                ours: PROTOCOL_VERSION,
            });
        }
        if self.run_id != run_id {
            return Err(HeaderError::Run {
                theirs: self.run_id,
                ours: run_id,
            });
        }
        Ok(())
    }
}

/// A message that carries a [`Header`].
pub trait Framed {
    fn header(&self) -> &Header;
}

/// A large message whose writer sets every field a reader reads, so that a shared-memory
/// slot can be reused without zeroing it whole first
/// ([`crate::services::Outbox::send_reused`]).
///
/// [`Reusable::reset`] sets the header and every scalar field (counts, reserved words, per
/// batch values) to zero; the arrays keep what an earlier message left in them. A writer then
/// fills whole elements `..n` of each array, and readers read only the elements in use (the
/// types' slice accessors), so the bytes a reader sees are those of a zeroed slot.
pub trait Reusable: Framed {
    fn reset(&mut self);
}

impl Framed for Header {
    fn header(&self) -> &Header {
        self
    }
}

/// Why a received message was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HeaderError {
    #[error("peer speaks flyloop protocol version {theirs}, this process speaks {ours}: rebuild both from the same source")]
    Version { theirs: u32, ours: u32 },
    #[error("message of run {theirs:#x} reached run {ours:#x}: the iceoryx2 namespaces of two runs overlap")]
    Run { theirs: u64, ours: u64 },
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{align_of, offset_of, size_of};

    #[test]
    fn layout_is_fixed() {
        assert_eq!(size_of::<Header>(), 48);
        assert_eq!(align_of::<Header>(), 8);
        assert_eq!(offset_of!(Header, protocol_version), 0);
        assert_eq!(offset_of!(Header, reserved), 4);
        assert_eq!(offset_of!(Header, run_id), 8);
        assert_eq!(offset_of!(Header, sender_instance_id), 16);
        assert_eq!(offset_of!(Header, interval), 24);
        assert_eq!(offset_of!(Header, sim_time_ns), 32);
        assert_eq!(offset_of!(Header, sequence), 40);
        assert_eq!(
            unsafe { <Header as iceoryx2::prelude::ZeroCopySend>::type_name() },
            "flyloop::Header"
        );
    }

    #[test]
    fn other_version_and_other_run_are_refused() {
        let mut h = Header::new(7, 1, 0, 0, 0);
        assert!(h.check(7).is_ok());
        assert!(matches!(h.check(8), Err(HeaderError::Run { .. })));
        h.protocol_version = PROTOCOL_VERSION + 1;
        assert!(matches!(h.check(7), Err(HeaderError::Version { .. })));
    }
}

#[cfg(test)]
mod reuse_tests {
    use super::Reusable;
    use crate::circuit_to_sim::CommandBatch;
    use crate::sensors_to_circuit::MeasurementBatch;
    use crate::sim_to_sensors::IntervalRecord;
    use std::mem::{offset_of, size_of};

    /// Fills a `T` with 0xFF bytes, resets it, and returns its bytes.
    fn reset_bytes<T: Reusable>(msg: &mut T) -> Vec<u8> {
        let p = msg as *mut T;
        // SAFETY: flyloop messages are integers and floats: any bit pattern is a valid value.
        unsafe { std::ptr::write_bytes(p, 0xFF, 1) };
        msg.reset();
        // SAFETY: reads the `size_of::<T>()` initialised bytes of the box.
        unsafe { std::slice::from_raw_parts(p as *const u8, size_of::<T>()).to_vec() }
    }

    fn zero(bytes: &[u8], from: usize, to: usize, what: &str) {
        let bad = (from..to).find(|i| bytes[*i] != 0);
        assert_eq!(bad, None, "{what}: byte {bad:?} of {from}..{to} not reset");
    }

    #[test]
    fn reset_zeroes_the_header_and_every_field_outside_the_arrays() {
        let r = reset_bytes(&mut *IntervalRecord::boxed_zeroed());
        zero(&r, 0, offset_of!(IntervalRecord, samples), "IntervalRecord");
        assert_eq!(
            r[offset_of!(IntervalRecord, samples)],
            0xFF,
            "arrays are kept"
        );
        let empty = crate::Header::default();
        let m = reset_bytes(&mut *Box::new(MeasurementBatch::empty(empty)));
        zero(
            &m,
            0,
            offset_of!(MeasurementBatch, items),
            "MeasurementBatch",
        );
        let tail = offset_of!(MeasurementBatch, first_step);
        let phases = offset_of!(MeasurementBatch, wingbeat_phase);
        zero(&m, tail, phases, "MeasurementBatch");
        assert_eq!(m[phases], 0xFF, "arrays are kept");
        let c = reset_bytes(&mut *Box::new(CommandBatch::empty(empty)));
        zero(&c, 0, offset_of!(CommandBatch, items), "CommandBatch");
    }
}
