//! The commands, one file per command family: each parses its arguments and prints; the work is
//! done by the libraries (`flight`, `studies`, `viewer`, and the process crates).

pub mod analyze;
pub mod b1_chain;
pub mod basis;
pub mod bench;
pub mod circuit;
pub mod flags;
pub mod physics;
pub mod run;
pub mod sweep;
pub mod view;
