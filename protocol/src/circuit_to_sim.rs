//! Messages from the circuit to the sim: one wing command per measurement.

use crate::modes::MAX_MODES;
use crate::sensors_to_circuit::MAX_MEASUREMENTS_PER_INTERVAL;
use crate::Header;
use iceoryx2::prelude::ZeroCopySend;

/// The circuit's answer to measurement `measurement_index`: the amplitude of every mode.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("flyloop::Command")]
pub struct Command {
    /// Index `m` of the measurement answered.
    pub measurement_index: u64,
    /// Sensing time of that measurement, s.
    pub t_s: f64,
    /// Mode amplitudes by [`crate::modes::Mode`] slot, in each mode's unit.
    pub amplitudes: [f64; MAX_MODES],
}

/// The commands answering one interval's measurements, in index order.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("flyloop::CommandBatch")]
pub struct CommandBatch {
    pub header: Header,
    pub n: u32,
    pub reserved: u32,
    pub items: [Command; MAX_MEASUREMENTS_PER_INTERVAL],
}

impl CommandBatch {
    pub fn items(&self) -> &[Command] {
        &self.items[..self.n as usize]
    }

    pub fn empty(header: Header) -> Self {
        Self {
            header,
            n: 0,
            reserved: 0,
            items: [Command::default(); MAX_MEASUREMENTS_PER_INTERVAL],
        }
    }
}

impl crate::header::Framed for CommandBatch {
    fn header(&self) -> &Header {
        &self.header
    }
}

impl crate::header::Reusable for CommandBatch {
    fn reset(&mut self) {
        self.header = Header::default();
        self.n = 0;
        self.reserved = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    #[test]
    fn layouts_are_fixed() {
        assert_eq!(size_of::<Command>(), 16 + 8 * MAX_MODES);
        assert_eq!(offset_of!(Command, t_s), 8);
        assert_eq!(offset_of!(Command, amplitudes), 16);
        assert_eq!(offset_of!(CommandBatch, n), 48);
        assert_eq!(offset_of!(CommandBatch, items), 56);
        assert_eq!(
            size_of::<CommandBatch>(),
            56 + MAX_MEASUREMENTS_PER_INTERVAL * size_of::<Command>()
        );
        unsafe {
            assert_eq!(
                <CommandBatch as ZeroCopySend>::type_name(),
                "flyloop::CommandBatch"
            );
        }
    }
}
