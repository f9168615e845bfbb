//! The run id: the 64 bits that name a run's iceoryx2 namespace (`flyloop/<run id>/...`), and
//! how it is written (manifest, events, process arguments, shared-memory file names) and read
//! back, in one place.

use std::fmt;
use std::str::FromStr;

/// A run's id, written as 16 lowercase hexadecimal digits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct RunId(pub u64);

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:016x}", self.0)
    }
}

/// Why a text is not a run id.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("run id {text:?} is not a hexadecimal 64-bit number (1 to 16 hexadecimal digits, optionally after 0x)")]
pub struct RunIdError {
    pub text: String,
}

impl FromStr for RunId {
    type Err = RunIdError;

    /// 1 to 16 hexadecimal digits, optionally after `0x` (what [`RunId`]'s `Display` writes,
    /// and what a person types).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let digits = s.strip_prefix("0x").unwrap_or(s);
        let bad = || RunIdError {
            text: s.to_string(),
        };
        if digits.is_empty() || digits.len() > 16 || !digits.bytes().all(|b| b.is_ascii_hexdigit())
        {
            return Err(bad());
        }
        u64::from_str_radix(digits, 16)
            .map(RunId)
            .map_err(|_| bad())
    }
}

impl RunId {
    /// Parses `s` ([`FromStr`]) into the bare number.
    pub fn parse(s: &str) -> Result<u64, RunIdError> {
        s.parse::<RunId>().map(|r| r.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_id_reads_back_what_it_writes_and_refuses_anything_else() {
        for id in [0u64, 1, 0xF10C_0E7A_0000_0001, u64::MAX] {
            let text = RunId(id).to_string();
            assert_eq!(text.len(), 16);
            assert_eq!(RunId::parse(&text), Ok(id));
            assert_eq!(RunId::parse(&format!("0x{text}")), Ok(id));
        }
        assert_eq!(RunId::parse("7"), Ok(7));
        for bad in ["", "0x", "xyz", "+1", "-1", "1 ", "00000000000000001"] {
            let e = RunId::parse(bad).unwrap_err().to_string();
            assert!(e.contains("not a hexadecimal 64-bit number"), "{bad}: {e}");
        }
    }
}
