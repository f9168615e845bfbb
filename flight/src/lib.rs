//! # flight (one closed-loop flight)
//!
//! Everything one flight needs, as a library the `flyloop` command and the studies call:
//! scenario resolution and the settings table, `run` (the three processes under supervision,
//! or the in-process twin), the run directory's summary and figure, cleaning up after dead
//! runs, and the bare iceoryx2 ring that `bench cosim` measures.

pub mod clean;
pub mod cosim_bench;
pub mod finish;
pub mod live_swap;
pub mod peer;
pub mod plot;
pub mod procs;
pub mod ring;
pub mod run;
pub mod scenario;
pub mod settings;
pub mod settings_list;
pub mod summary;
pub mod supervise;
pub mod trio;
pub mod twin;
