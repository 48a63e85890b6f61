//! # ecnp-report
//!
//! Everything a reader sees, built from result files only (no tensors, no simulator): the paper's
//! tables with the paper's values beside ours ([`tables`]), the figures as PNG and SVG
//! ([`figures`], drawn by [`plot`]), the claims table with verdicts ([`claims`]) and one
//! self-contained HTML page ([`html`]); the theory measured on trained models ([`theory`]). A
//! report may stand on several run folders at once ([`runs`]): each experiment at its most
//! faithful preset, the claims judged at every preset side by side.

#![warn(missing_docs)]

pub mod catalogue;
pub mod claims;
pub mod documents;
pub mod error;
pub mod figures;
#[cfg(test)]
mod fixtures;
pub mod front;
pub mod html;
pub mod ladder;
pub mod page;
pub mod plot;
pub mod read;
pub mod runs;
pub mod summary;
pub mod table;
pub mod tables;
pub mod theory;
pub mod tolerance;

pub use ecnp_core::results::AnyResult;
pub use error::ReportError;
pub use read::{read_result, read_results};
pub use runs::Runs;
pub use table::Table;
