//! # flyloop (the launcher)
//!
//! The `flyloop` command: runs scenarios through the three processes (or in one process, the
//! twin), writes run directories, and hosts the physics, analysis and study commands. Each
//! command is a thin layer over the libraries (`sim`, `sensors`, `circuit`, `protocol`).

pub mod analyze_cmds;
pub mod b1_chain;
pub mod b1_gains;
pub mod b1_study;
pub mod basis_cmds;
pub mod circuit_cmds;
pub mod clean;
pub mod closed_loop;
pub mod commands;
pub mod physics_cmds;
pub mod plot;
pub mod ring;
pub mod run;
pub mod scenario;
pub mod settings;
pub mod summary;
pub mod supervise;
pub mod sweep;
pub mod view;
