//! # ecnp-report
//!
//! Everything a reader sees, built from result files only (no tensors, no simulator): the paper's
//! tables with the paper's values beside ours ([`tables`]).

#![warn(missing_docs)]

pub mod table;
pub mod tables;

pub use table::Table;
