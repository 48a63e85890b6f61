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
    /// A result file whose content is another experiment's than its name says (renamed or
    /// copied by hand): read, it would stand in for the wrong experiment.
    #[error("{}: holds the result of {id}, not of {}; rename it to {id}.json or move it away", path.display(), path.file_stem().map(|s| s.to_string_lossy()).unwrap_or_default())]
    Misnamed {
        /// The file.
        path: PathBuf,
        /// The experiment its content is.
        id: String,
    },
    /// Two result files of one folder for the same experiment.
    #[error("{} and {}: two results of {id} in one folder; keep one", first.display(), second.display())]
    Twice {
        /// The first file read.
        first: PathBuf,
        /// The second.
        second: PathBuf,
        /// The experiment.
        id: String,
    },
    /// `--only` ids (or a document's) of which no result is in the folders read.
    #[error("--only {only}: no such results under {folders}")]
    NothingSelected {
        /// The ids asked for, comma-separated.
        only: String,
        /// The folders read, in words.
        folders: String,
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
