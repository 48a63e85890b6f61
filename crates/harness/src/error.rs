//! The harness's error: the engines' own errors, passed through with their causes.

use std::path::PathBuf;

use thiserror::Error;

/// What can stop a reproduction run.
#[derive(Debug, Error)]
pub enum HarnessError {
    /// A vision experiment (its file, data, training or evaluation).
    #[error(transparent)]
    Vision(#[from] ecnp_vision::VisionError),
    /// Reading results, writing tables, figures or the page.
    #[error(transparent)]
    Report(#[from] ecnp_report::ReportError),
    /// An unknown experiment or preset.
    #[error(transparent)]
    Core(#[from] ecnp_core::CoreError),
    /// The robot binary could not run, or failed.
    #[error("{0}")]
    Robot(String),
    /// A bad request (flags that contradict each other).
    #[error("{0}")]
    Request(String),
    /// Reading a file the run wrote.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
    },
}

impl HarnessError {
    /// A closure for `map_err` that names `path` beside an I/O error.
    pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> HarnessError {
        let path = path.into();
        move |source| HarnessError::Io { path, source }
    }
}
