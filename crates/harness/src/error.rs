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
    #[error(transparent)]
    Robot(#[from] RobotLaunchError),
    /// `ecnp verify` found kept numbers this machine does not give back, or files it cannot read.
    #[error("verify: {count} of the kept numbers or files do not check out; the first: {first}")]
    Verify {
        /// How many cells or files failed.
        count: usize,
        /// The first, with its file.
        first: String,
    },
    /// `--seeds` given without a seed.
    #[error("--seeds needs at least one seed")]
    NoSeeds,
    /// `--jobs > 1` without the program that runs a worker.
    #[error("--jobs > 1 needs the ecnp binary to start its workers")]
    NoWorkerExe,
    /// A worker process could not be started.
    #[error("{}: cannot start worker {index}: {source}", exe.display())]
    WorkerStart {
        /// The program.
        exe: PathBuf,
        /// The worker's index.
        index: usize,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Waiting for a worker failed.
    #[error("worker {index}: {source}")]
    WorkerWait {
        /// The worker's index.
        index: usize,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Workers that exited unsuccessfully (what the others finished is kept).
    #[error("{}; what the workers finished is kept", failed.iter().map(ToString::to_string).collect::<Vec<_>>().join("; "))]
    WorkersFailed {
        /// Each failed worker.
        failed: Vec<WorkerFailed>,
    },
    /// A worker's request file that does not parse.
    #[error("{}: not a run request ({source})", path.display())]
    NotARequest {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        #[source]
        source: serde_json::Error,
    },
    /// Slurm's `sbatch` could not be run, or refused the job array.
    #[error(transparent)]
    Slurm(#[from] SlurmError),
    /// A downloaded robot model whose checksum is not the pinned one (nothing was installed).
    #[error(
        "{url}: SHA-256 {found} does not match the {expected} that menagerie.sha256 lists; nothing was installed (is {env} the franka_emika_panda folder at commit {commit}?)"
    )]
    ModelChecksum {
        /// Where it came from.
        url: String,
        /// Its SHA-256.
        found: String,
        /// The pinned SHA-256.
        expected: String,
        /// The variable that names a mirror.
        env: &'static str,
        /// The Menagerie commit pinned.
        commit: &'static str,
    },
    /// The sweep bench could not run or read what it ran.
    #[error("the sweep bench: {why}")]
    Bench {
        /// What went wrong.
        why: String,
    },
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

/// One worker that exited unsuccessfully.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WorkerFailed {
    /// Its index (`w<index>` in the log).
    pub index: usize,
    /// Its exit status, as the OS reports it.
    pub status: String,
    /// The last non-empty line it printed (its error, as a rule).
    pub last_line: String,
}

impl std::fmt::Display for WorkerFailed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "worker {} ({}): {}",
            self.index, self.status, self.last_line
        )
    }
}

/// Why the robot binary could not run, or failed.
#[derive(Debug, Error)]
pub enum RobotLaunchError {
    /// The path of the running binary is unknown.
    #[error("cannot locate the running binary: {0}")]
    CurrentExe(#[source] std::io::Error),
    /// `ecnp-robot` is not beside `ecnp`.
    #[error("{}: not found; build the workspace (`make build`) so that ecnp-robot sits beside ecnp", .0.display())]
    BinaryMissing(PathBuf),
    /// libmujoco was found nowhere.
    #[error(
        "{library} not found (looked in: {looked}); run `make setup`, which unpacks it from the PyPI wheel \
         mujoco==3.17.0 into .deps/, or put a folder holding it on LD_LIBRARY_PATH"
    )]
    LibraryMissing {
        /// The library's file name.
        library: &'static str,
        /// Where it was looked for.
        looked: String,
    },
    /// The library path could not be joined into LD_LIBRARY_PATH.
    #[error("{var}: {source}")]
    LibraryPath {
        /// The variable that named it.
        var: &'static str,
        /// Why.
        #[source]
        source: std::env::JoinPathsError,
    },
    /// The binary could not be started.
    #[error("cannot start {}: {source}", bin.display())]
    Start {
        /// The binary.
        bin: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The loader could not start it (exit 127).
    #[error("{} could not start (exit 127): a shared library is missing; run `make setup`", .0.display())]
    SharedLibrary(PathBuf),
    /// It ran and failed.
    #[error("ecnp robot {command} failed (exit {code})")]
    Failed {
        /// Its subcommand.
        command: String,
        /// Its exit code.
        code: i32,
    },
    /// It was killed by a signal.
    #[error("ecnp robot was killed by a signal")]
    Killed,
}

/// Why a Slurm submission or its status could not be had.
#[derive(Debug, Error)]
pub enum SlurmError {
    /// `sbatch` could not be run.
    #[error("{}: {source}; is Slurm installed here?", sbatch.display())]
    NoSbatch {
        /// The program.
        sbatch: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// `sbatch` refused the job array.
    #[error("sbatch {args} failed: {stderr}")]
    Refused {
        /// Its arguments.
        args: String,
        /// What it printed.
        stderr: String,
    },
    /// No submission folder under the run folder.
    #[error("{}: {source}; no Slurm submission under {}", root.display(), out.display())]
    NoSubmission {
        /// The `slurm/` folder.
        root: PathBuf,
        /// The run folder.
        out: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A task index past the submission's list of models.
    #[error("{}: no line {index}", models.display())]
    NoTask {
        /// The list of models.
        models: PathBuf,
        /// The task's index.
        index: usize,
    },
}
