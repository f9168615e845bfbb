//! Messages that steer a run rather than fly it: the launcher's controls, the processes'
//! status reports, and the circuit's state snapshots.
//!
//! ## Hand-over (hot swap) of the circuit
//! 1. The launcher starts the successor in standby (`serve --standby`). It loads its circuit,
//!    subscribes to measurements, snapshots and controls, and reports [`StatusKind::Ready`].
//! 2. The launcher sends [`ControlKind::HandOver`] to the old circuit (`target_instance`),
//!    naming the successor and the first interval the successor answers (`at_interval`;
//!    [`AT_NEXT_INTERVAL`]: the old circuit's next one).
//! 3. The old circuit answers every interval before `at_interval`, publishes its snapshot after
//!    the last of them (it publishes one after every interval anyway), reports
//!    [`StatusKind::HandedOver`] with `interval = at_interval`, and ends. If it has already
//!    answered `at_interval`, it reports [`StatusKind::Refused`] and stays in charge.
//! 4. The successor, on `HandedOver`, restores the snapshot of interval `at_interval - 1` if it
//!    inherits state, answers from `at_interval` on, and reports [`StatusKind::TookOver`].
//!
//! No interval passes without a command: the sim waits (lockstep) for the command of every
//! measurement, whoever sends it.
//!
//! ## Points of a worker trio (a sweep's long-lived sim, sensors and circuit)
//! A trio's three workers (`flyloop-sim worker`, ...) open one namespace (the trio's id) and
//! fly point after point in it. Between points:
//! 1. The launcher publishes a [`BeginPoint`] on the `points` topic: the point's run id (every
//!    message of the point carries it in its header), its sequence number in the trio, and the
//!    paths of its resolved `scenario.toml` and run directory.
//! 2. Each worker builds its stage afresh from that scenario (nothing of the previous point is
//!    kept) and drops every message whose header names another run. The sensors and the
//!    circuit report [`StatusKind::Ready`] with the point's run id; the sim starts the first
//!    interval when both have.
//!    While it answers, the circuit reports [`StatusKind::Progress`] at most every 100 ms of
//!    wall time (it publishes no snapshot per interval in a trio): the launcher's sign of
//!    progress for the hang limit.
//! 3. At the end of its part of the point each worker reports [`StatusKind::PointDone`] and
//!    waits for the next `BeginPoint` or a [`ControlKind::Stop`]. A worker that fails a point
//!    says why on stderr and ends; the launcher fails the point and starts a new trio.

use crate::Header;
use iceoryx2::prelude::ZeroCopySend;

/// Room for one snapshot's JSON text.
pub const MAX_SNAPSHOT_BYTES: usize = 64 * 1024 - 64;

/// `at_interval` meaning "at the old circuit's next interval".
pub const AT_NEXT_INTERVAL: u64 = u64::MAX;

/// What a [`Control`] asks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ControlKind {
    /// The target circuit hands over to `successor_instance` at `at_interval`.
    HandOver = 1,
    /// The target process ends now.
    Stop = 2,
    /// To the sim: the process `target_instance` is gone (the launcher saw it exit).
    PeerLost = 3,
    /// To the old circuit: the successor died before taking over; carry on.
    SuccessorFailed = 4,
    /// In a [`BeginPoint`] (never in a [`Control`]): a trio's workers fly the point it names.
    BeginPoint = 5,
}

impl ControlKind {
    pub fn from_u32(v: u32) -> Option<Self> {
        [
            Self::HandOver,
            Self::Stop,
            Self::PeerLost,
            Self::SuccessorFailed,
            Self::BeginPoint,
        ]
        .into_iter()
        .find(|k| *k as u32 == v)
    }
}

/// A control from the launcher.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("flyloop::Control")]
pub struct Control {
    pub header: Header,
    /// A [`ControlKind`].
    pub kind: u32,
    pub reserved: u32,
    /// The process instance the control is for.
    pub target_instance: u64,
    /// For [`ControlKind::HandOver`]: the successor's instance id.
    pub successor_instance: u64,
    /// For [`ControlKind::HandOver`]: the first interval the successor answers.
    pub at_interval: u64,
}

/// What a [`Status`] reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum StatusKind {
    /// A standby process is loaded and subscribed.
    Ready = 1,
    /// The old circuit answered every interval before `interval` and ended its service.
    HandedOver = 2,
    /// The successor answers from `interval` on.
    TookOver = 3,
    /// The old circuit had already answered `interval`; it stays in charge.
    Refused = 4,
    /// A process refused its inputs (bad circuit file, failed restore); `interval` is where.
    Failed = 5,
    /// A trio worker finished its part of the point `header.run_id`; `interval` is how many
    /// intervals it served.
    PointDone = 6,
    /// A trio's circuit answers the point `header.run_id`: it has answered `interval` (sent
    /// at most every 100 ms of wall time; the launcher's sign that the point is not hung).
    Progress = 7,
}

impl StatusKind {
    pub fn from_u32(v: u32) -> Option<Self> {
        [
            Self::Ready,
            Self::HandedOver,
            Self::TookOver,
            Self::Refused,
            Self::Failed,
            Self::PointDone,
            Self::Progress,
        ]
        .into_iter()
        .find(|k| *k as u32 == v)
    }
}

/// A report from a process.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("flyloop::Status")]
pub struct Status {
    pub header: Header,
    /// A [`StatusKind`].
    pub kind: u32,
    /// `TookOver` of a successor that inherited the old circuit's state: 1 + the number of
    /// values it restored (so 1: nothing, the two circuits share no names). 0 otherwise, or
    /// not reported (a circuit that does not say).
    pub detail: u32,
    /// The reporting process's instance id.
    pub instance: u64,
    /// The interval the report is about.
    pub interval: u64,
}

/// Room for one path of a [`BeginPoint`] (Linux `PATH_MAX`).
pub const MAX_POINT_PATH_BYTES: usize = 4096;

/// The launcher's word to a trio's workers that a new point begins (topic `points`).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("flyloop::BeginPoint")]
pub struct BeginPoint {
    /// `run_id`: the point's run id (not the trio's namespace id).
    pub header: Header,
    /// [`ControlKind::BeginPoint`].
    pub kind: u32,
    /// Bytes of `scenario` in use.
    pub scenario_len: u32,
    /// The point's sequence number in its trio, from 0.
    pub sequence: u64,
    /// Bytes of `run_dir` in use.
    pub run_dir_len: u32,
    pub reserved: u32,
    /// The resolved scenario's path, UTF-8.
    pub scenario: [u8; MAX_POINT_PATH_BYTES],
    /// The run directory's path, UTF-8.
    pub run_dir: [u8; MAX_POINT_PATH_BYTES],
}

impl BeginPoint {
    /// Fills the message in place; an error when a path is not UTF-8 or does not fit.
    pub fn fill(
        &mut self,
        header: Header,
        sequence: u64,
        scenario: &std::path::Path,
        run_dir: &std::path::Path,
    ) -> Result<(), String> {
        fn put(to: &mut [u8; MAX_POINT_PATH_BYTES], p: &std::path::Path) -> Result<u32, String> {
            let s = p
                .to_str()
                .ok_or_else(|| format!("path {} is not UTF-8", p.display()))?;
            if s.len() > MAX_POINT_PATH_BYTES {
                return Err(format!(
                    "path {} is longer than {MAX_POINT_PATH_BYTES} bytes",
                    p.display()
                ));
            }
            to[..s.len()].copy_from_slice(s.as_bytes());
            Ok(s.len() as u32)
        }
        self.header = header;
        self.kind = ControlKind::BeginPoint as u32;
        self.sequence = sequence;
        self.scenario_len = put(&mut self.scenario, scenario)?;
        self.run_dir_len = put(&mut self.run_dir, run_dir)?;
        Ok(())
    }

    /// The scenario path, if the message is whole.
    pub fn scenario_path(&self) -> Option<std::path::PathBuf> {
        text(&self.scenario, self.scenario_len).map(Into::into)
    }

    /// The run directory, if the message is whole.
    pub fn run_dir_path(&self) -> Option<std::path::PathBuf> {
        text(&self.run_dir, self.run_dir_len).map(Into::into)
    }
}

fn text(b: &[u8; MAX_POINT_PATH_BYTES], len: u32) -> Option<&str> {
    let n = len as usize;
    if n == 0 || n > MAX_POINT_PATH_BYTES {
        return None;
    }
    std::str::from_utf8(&b[..n]).ok()
}

/// The circuit's whole state after answering interval `header.interval`, as JSON text (the
/// circuit crate's `Snapshot`).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("flyloop::SnapshotMsg")]
pub struct SnapshotMsg {
    pub header: Header,
    /// Bytes of `json` in use.
    pub len: u32,
    pub reserved: u32,
    pub json: [u8; MAX_SNAPSHOT_BYTES],
}

impl SnapshotMsg {
    /// The JSON text, if it is UTF-8.
    pub fn text(&self) -> Option<&str> {
        std::str::from_utf8(&self.json[..(self.len as usize).min(MAX_SNAPSHOT_BYTES)]).ok()
    }

    /// Copies `text` in; false when it does not fit.
    pub fn set_text(&mut self, text: &str) -> bool {
        let b = text.as_bytes();
        if b.len() > MAX_SNAPSHOT_BYTES {
            return false;
        }
        self.json[..b.len()].copy_from_slice(b);
        self.len = b.len() as u32;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    #[test]
    fn layouts_are_fixed() {
        assert_eq!(size_of::<Control>(), 48 + 32);
        assert_eq!(offset_of!(Control, kind), 48);
        assert_eq!(offset_of!(Control, target_instance), 56);
        assert_eq!(offset_of!(Control, successor_instance), 64);
        assert_eq!(offset_of!(Control, at_interval), 72);
        assert_eq!(size_of::<Status>(), 48 + 24);
        assert_eq!(offset_of!(Status, kind), 48);
        assert_eq!(offset_of!(Status, instance), 56);
        assert_eq!(offset_of!(Status, interval), 64);
        assert_eq!(offset_of!(SnapshotMsg, len), 48);
        assert_eq!(offset_of!(SnapshotMsg, json), 56);
        assert_eq!(size_of::<SnapshotMsg>(), 56 + MAX_SNAPSHOT_BYTES);
        assert_eq!(offset_of!(BeginPoint, kind), 48);
        assert_eq!(offset_of!(BeginPoint, scenario_len), 52);
        assert_eq!(offset_of!(BeginPoint, sequence), 56);
        assert_eq!(offset_of!(BeginPoint, run_dir_len), 64);
        assert_eq!(offset_of!(BeginPoint, scenario), 72);
        assert_eq!(offset_of!(BeginPoint, run_dir), 72 + MAX_POINT_PATH_BYTES);
        assert_eq!(size_of::<BeginPoint>(), 72 + 2 * MAX_POINT_PATH_BYTES);
        unsafe {
            assert_eq!(
                <BeginPoint as ZeroCopySend>::type_name(),
                "flyloop::BeginPoint"
            );
            assert_eq!(<Control as ZeroCopySend>::type_name(), "flyloop::Control");
            assert_eq!(<Status as ZeroCopySend>::type_name(), "flyloop::Status");
            assert_eq!(
                <SnapshotMsg as ZeroCopySend>::type_name(),
                "flyloop::SnapshotMsg"
            );
        }
    }

    #[test]
    fn kinds_round_trip_and_text_fits() {
        for k in [
            ControlKind::HandOver,
            ControlKind::Stop,
            ControlKind::PeerLost,
            ControlKind::SuccessorFailed,
            ControlKind::BeginPoint,
        ] {
            assert_eq!(ControlKind::from_u32(k as u32), Some(k));
        }
        assert_eq!(StatusKind::from_u32(9), None);
        assert_eq!(StatusKind::from_u32(6), Some(StatusKind::PointDone));
        let mut m = SnapshotMsg {
            header: Header::default(),
            len: 0,
            reserved: 0,
            json: [0; MAX_SNAPSHOT_BYTES],
        };
        assert!(m.set_text("{\"a\":1}"));
        assert_eq!(m.text(), Some("{\"a\":1}"));
        assert!(!m.set_text(&"x".repeat(MAX_SNAPSHOT_BYTES + 1)));
    }

    #[test]
    fn a_begin_point_carries_its_paths_and_refuses_what_does_not_fit() {
        // SAFETY: all-zero bits are a valid BeginPoint (integers and byte arrays).
        let mut b: Box<BeginPoint> = Box::new(unsafe { std::mem::zeroed() });
        assert_eq!(b.scenario_path(), None);
        let h = Header::new(7, 0, 0, 0, 0);
        let (sc, rd) = (
            std::path::Path::new("/x/points/3-a/scenario.toml"),
            std::path::Path::new("/x/points/3-a"),
        );
        b.fill(h, 4, sc, rd).unwrap();
        assert_eq!(b.header.run_id, 7);
        assert_eq!(ControlKind::from_u32(b.kind), Some(ControlKind::BeginPoint));
        assert_eq!(b.sequence, 4);
        assert_eq!(b.scenario_path().as_deref(), Some(sc));
        assert_eq!(b.run_dir_path().as_deref(), Some(rd));
        let long = "a/".repeat(MAX_POINT_PATH_BYTES);
        let e = b.fill(h, 5, std::path::Path::new(&long), rd).unwrap_err();
        assert!(e.contains("longer than 4096 bytes"), "{e}");
    }
}
