//! The report crate's error: every failure names the file or figure it concerns.

use std::path::PathBuf;

use thiserror::Error;

/// What can go wrong while reading results or writing tables, figures and the page.
#[derive(Debug, Error)]
pub enum ReportError {
    /// A run folder without a readable `results/`.
    #[error("{path}: cannot read the results folder (run `ecnp reproduce` first)")]
    NoResultsFolder {
        /// The folder.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A `results/` folder without a single result file.
    #[error("{0}: no result files")]
    NoResults(PathBuf),
    /// A JSON file in `results/` that is not one of ecnp's result kinds.
    #[error("{path}: not an ecnp result file")]
    NotAResult {
        /// The file.
        path: PathBuf,
        /// Why: not JSON, no kind's marker, or what the kind's schema said.
        #[source]
        source: ecnp_core::results::NotAResult,
    },
    /// A result file written by a newer ecnp.
    #[error("{path}: {why}")]
    NewerSchema {
        /// The file.
        path: PathBuf,
        /// What to do.
        why: String,
    },
    /// Reading or writing a file.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// The plotting library failed to draw a figure.
    #[error("figure {figure}: {why}")]
    Draw {
        /// The figure's file name (without extension).
        figure: String,
        /// What the plotting library said.
        why: String,
    },
}

impl ReportError {
    /// A closure for `map_err` that names `path` in an I/O error.
    pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> ReportError {
        let path = path.into();
        move |source| ReportError::Io { path, source }
    }
}

/// The report crate's result.
pub type Result<T> = std::result::Result<T, ReportError>;
