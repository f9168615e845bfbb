//! The one shape of the three stages (docs/design.md §1 and §3).
//!
//! A stage is the object that decides a process's part of the result: the sim's, the sensors'
//! or the circuit's. Its process drives it from its messages, the twin loop (`flight::twin`)
//! drives the three in one thread, and both use the same two verbs: a stage *answers* a
//! message with one of its own ([`Answer`]: the sensors answer a record with measurements, the
//! circuit answers measurements with commands), or *takes* a message it only reads
//! ([`Take`]: the sim takes measurements and commands). The sim is the one stage that starts an
//! interval: it integrates it and fills its record (`SimStage::run_interval`).

/// A stage that answers each message of type `In` with one message of its own.
pub trait Answer<In> {
    /// The answer's message.
    type Output;
    type Error;

    /// Answers `input`, writing the answer (header included) into `out`, a reused buffer
    /// whose header and counts have been reset ([`crate::header::Reusable`]).
    fn answer(&mut self, input: &In, out: &mut Self::Output) -> Result<(), Self::Error>;
}

/// A stage that takes messages of type `In` without answering them.
pub trait Take<In> {
    type Error;

    /// Takes one message.
    fn take(&mut self, input: &In) -> Result<(), Self::Error>;
}
