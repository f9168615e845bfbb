//! # studies (many flights, and analyses over them)
//!
//! Sweeps (points, execution, results table, Parquet, Slurm, merge, figures), the closed-loop
//! analysis of the whole loop (`analyze closed-loop`) and the b1 chain (`b1-chain`). Built on
//! the [`flight`] library.

pub mod b1_chain;
pub mod b1_gains;
pub mod b1_study;
pub mod bench;
pub mod closed_loop;
pub mod sweep;
