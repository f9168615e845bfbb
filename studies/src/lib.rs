//! # studies (many flights, and analyses over them)
//!
//! Sweeps (points, execution, results table, Parquet, Slurm, merge, figures), the closed-loop
//! analysis of the whole loop (`analyze closed-loop`) and the b1 chain (`b1-chain`); the
//! commands' own work: the stability analyses ([`stability`]), the tethered average, trim and
//! physics benchmark ([`physics`]), basis wingstrokes ([`basis_tools`]) and circuit drawing
//! ([`circuit_tools`]). Built on
//! the [`flight`] library.

pub mod b1_chain;
pub mod b1_gains;
pub mod b1_gains_lateral;
pub mod b1_study;
pub mod basis_tools;
pub mod bench;
pub mod bounds;
pub mod circuit_tools;
pub mod closed_loop;
pub mod openloop_sensitivity;
pub mod physics;
pub mod stability;
pub mod sweep;
