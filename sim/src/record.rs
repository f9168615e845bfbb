//! What the summary of a run needs, recorded in binary (`summary-input.bin`, written at
//! `output.level = "summary"` instead of the two CSV files).
//!
//! The summary is computed from numbers: those of `timeseries.csv` and `exchanges.csv`, which
//! the sim writes with `{:?}` (the shortest text that reads back as the same `f64`), or these,
//! the same `f64`s as their bits. So a summary from this file is the same bytes as one from the
//! CSV files, and a flight recorded here formats no text at all.
//!
//! The file: [`MAGIC`], then records, each a tag byte and a fixed payload, little-endian:
//! - [`ROW`]: one time-series row, [`ROW_VALUES`] `f64`s in the order of [`RowValue`];
//! - [`EXCHANGE`]: one row of the exchange log: `raised` (a byte, 0 or 1), the requested and
//!   the applied delay (`f64`, wingbeats), whether a wall-clock latency follows (a byte) and
//!   the latency (`f64`, s; 0 when none).
//!
//! It is written a whole record at a time into a 64 KiB buffer, which reaches the file when
//! it is full (whole records only) and at the flight's end; unlike the CSV files it is not
//! flushed at every exchange interval (only the launcher reads it, after the flight). A
//! process killed while flying leaves whole records up to its last full buffer, and at most
//! one cut-off last record, which the reader leaves out.

use anyhow::{bail, Context};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The first bytes of the file (its format version is in them).
pub const MAGIC: &[u8; 8] = b"FLYSUM1\n";
/// Tag of a time-series row.
pub const ROW: u8 = b'T';
/// Tag of an exchange row.
pub const EXCHANGE: u8 = b'X';
/// Values of a row.
pub const ROW_VALUES: usize = 15;
const ROW_BYTES: usize = 8 * ROW_VALUES;
const EXCHANGE_BYTES: usize = 1 + 8 + 8 + 1 + 8;

/// The values of a row, in record order (each as the `timeseries.csv` column of that name).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(usize)]
pub enum RowValue {
    Wingbeat,
    PitchDeg,
    RollDeg,
    YawDeg,
    XM,
    YM,
    ZM,
    VxMS,
    VyMS,
    VzMS,
    Qw,
    Qx,
    Qy,
    Qz,
    PitchFromTrimDeg,
}

/// One row of the exchange log, as far as the summary reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExchangeFact {
    /// The schedule raised the command's delay (`exchanges.csv`'s `raised`).
    pub raised: bool,
    pub requested_delay_wb: f64,
    pub applied_delay_wb: f64,
    /// The measured sensing-to-arrival latency (wall clock mode only).
    pub latency_wall_s: Option<f64>,
}

/// A whole `summary-input.bin`, read.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recorded {
    pub rows: Vec<[f64; ROW_VALUES]>,
    pub exchanges: Vec<ExchangeFact>,
}

impl Recorded {
    /// One value of every row.
    pub fn column(&self, v: RowValue) -> Vec<f64> {
        self.rows.iter().map(|r| r[v as usize]).collect()
    }
}

/// The writer of `summary-input.bin`: whole records to its buffer, on disk at [`flush`].
///
/// [`flush`]: RecordFile::flush
pub struct RecordFile {
    path: PathBuf,
    out: BufWriter<File>,
}

impl RecordFile {
    /// Creates the file and writes its magic.
    pub fn create(path: &Path) -> anyhow::Result<Self> {
        let file =
            File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        let mut f = Self {
            path: path.to_path_buf(),
            out: BufWriter::with_capacity(1 << 16, file),
        };
        f.write(MAGIC)?;
        Ok(f)
    }

    fn write(&mut self, bytes: &[u8]) -> anyhow::Result<()> {
        self.out
            .write_all(bytes)
            .with_context(|| format!("cannot write {}", self.path.display()))
    }

    /// Appends a time-series row.
    pub fn row(&mut self, values: &[f64; ROW_VALUES]) -> anyhow::Result<()> {
        let mut rec = [0u8; 1 + ROW_BYTES];
        rec[0] = ROW;
        for (i, v) in values.iter().enumerate() {
            rec[1 + 8 * i..9 + 8 * i].copy_from_slice(&v.to_le_bytes());
        }
        self.write(&rec)
    }

    /// Appends an exchange row.
    pub fn exchange(&mut self, x: &ExchangeFact) -> anyhow::Result<()> {
        let mut rec = [0u8; 1 + EXCHANGE_BYTES];
        rec[0] = EXCHANGE;
        rec[1] = x.raised as u8;
        rec[2..10].copy_from_slice(&x.requested_delay_wb.to_le_bytes());
        rec[10..18].copy_from_slice(&x.applied_delay_wb.to_le_bytes());
        rec[18] = x.latency_wall_s.is_some() as u8;
        rec[19..27].copy_from_slice(&x.latency_wall_s.unwrap_or(0.0).to_le_bytes());
        self.write(&rec)
    }

    /// Puts the records written so far on disk.
    pub fn flush(&mut self) -> anyhow::Result<()> {
        self.out
            .flush()
            .with_context(|| format!("cannot write {}", self.path.display()))
    }
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    f64::from_le_bytes(a)
}

/// Reads a `summary-input.bin` (a cut-off last record is left out; anything else that is not
/// a whole record is refused, naming the file and the byte offset).
pub fn read(path: &Path) -> anyhow::Result<Recorded> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    parse(path, &bytes)
}

/// [`read`] from the file's bytes (`path` names it in errors).
pub fn parse(path: &Path, bytes: &[u8]) -> anyhow::Result<Recorded> {
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        bail!(
            "{}: not a summary input of this flyloop (it starts with {:?}, expected {:?})",
            path.display(),
            String::from_utf8_lossy(&bytes[..bytes.len().min(MAGIC.len())]),
            String::from_utf8_lossy(MAGIC)
        );
    }
    let mut r = Recorded::default();
    let mut at = MAGIC.len();
    while at < bytes.len() {
        let size = match bytes[at] {
            ROW => ROW_BYTES,
            EXCHANGE => EXCHANGE_BYTES,
            t => bail!(
                "{}: byte {at}: unknown record tag {t:#04x} (expected {:?} or {:?})",
                path.display(),
                ROW as char,
                EXCHANGE as char
            ),
        };
        let body = at + 1;
        if body + size > bytes.len() {
            // The cut-off last record of a process killed while writing.
            break;
        }
        let b = &bytes[body..body + size];
        if bytes[at] == ROW {
            let mut row = [0.0; ROW_VALUES];
            for (i, v) in row.iter_mut().enumerate() {
                *v = f64_at(b, 8 * i);
            }
            r.rows.push(row);
        } else {
            r.exchanges.push(ExchangeFact {
                raised: b[0] != 0,
                requested_delay_wb: f64_at(b, 1),
                applied_delay_wb: f64_at(b, 9),
                latency_wall_s: (b[17] != 0).then(|| f64_at(b, 18)),
            });
        }
        at = body + size;
    }
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_read_back_bit_for_bit_and_a_cut_off_last_record_is_left_out() {
        let dir = std::env::temp_dir().join(format!("flyloop-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("summary-input.bin");
        let mut f = RecordFile::create(&p).unwrap();
        let mut row = [0.0; ROW_VALUES];
        for (i, v) in row.iter_mut().enumerate() {
            *v = (i as f64 + 0.1) / 3.0;
        }
        row[3] = -0.0;
        row[4] = f64::INFINITY;
        let x = ExchangeFact {
            raised: true,
            requested_delay_wb: 0.1,
            applied_delay_wb: 0.5,
            latency_wall_s: Some(1e-4),
        };
        f.row(&row).unwrap();
        f.exchange(&x).unwrap();
        f.exchange(&ExchangeFact {
            latency_wall_s: None,
            raised: false,
            ..x
        })
        .unwrap();
        f.row(&row).unwrap();
        f.flush().unwrap();
        drop(f);
        let mut bytes = std::fs::read(&p).unwrap();
        let r = parse(&p, &bytes).unwrap();
        assert_eq!(r.rows.len(), 2);
        for (a, b) in r.rows[0].iter().zip(&row) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        assert_eq!(r.exchanges[0], x);
        assert_eq!(r.exchanges[1].latency_wall_s, None);
        assert!(!r.exchanges[1].raised);
        assert_eq!(r.column(RowValue::RollDeg), vec![row[2], row[2]]);
        // Cut inside the last row: it is left out.
        bytes.truncate(bytes.len() - 5);
        assert_eq!(parse(&p, &bytes).unwrap().rows.len(), 1);
        // A stray byte where a record starts is refused with its offset.
        let mut bad = bytes[..MAGIC.len()].to_vec();
        bad.push(b'?');
        let e = parse(&p, &bad).unwrap_err().to_string();
        assert!(e.contains("byte 8: unknown record tag"), "{e}");
        let e = parse(&p, b"timeseries").unwrap_err().to_string();
        assert!(e.contains("not a summary input"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
