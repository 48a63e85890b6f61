//! Errors of the vision crate.

use std::path::PathBuf;

use thiserror::Error;

/// What can go wrong loading data or running a pipeline. Data errors name the file, what was
/// expected and what was found.
#[derive(Debug, Error)]
pub enum VisionError {
    /// No CIFAR-10 at the resolved location.
    #[error(
        "no CIFAR-10 found at {path} ({source_of_path}): expected data_batch_1.bin … data_batch_5.bin \
         and test_batch.bin, or cifar-10-binary.tar.gz; run `ecnp data fetch` or pass --data-dir"
    )]
    NotFound {
        /// The location that was searched.
        path: PathBuf,
        /// Where that location came from (flag, environment, cache).
        source_of_path: String,
    },
    /// A batch file is missing from an otherwise valid location.
    #[error(
        "{file}: missing; expected it beside the other CIFAR-10 batch files (re-fetch with `ecnp data fetch`)"
    )]
    MissingFile {
        /// The file that should be there.
        file: PathBuf,
    },
    /// A batch file whose size is not 10,000 records of 3,073 bytes.
    #[error(
        "{file}: expected {expected} bytes (10,000 records of 3,073 bytes), found {found}; the file is truncated or not CIFAR-10 binary"
    )]
    BadSize {
        /// The offending file.
        file: PathBuf,
        /// The size it must have.
        expected: u64,
        /// The size it has.
        found: u64,
    },
    /// A label byte outside 0..=9.
    #[error("{file}: record {record} has label {label}, expected 0..=9; the file is corrupt")]
    BadLabel {
        /// The offending file.
        file: PathBuf,
        /// Index of the record within the file.
        record: usize,
        /// The label byte found.
        label: u8,
    },
    /// A `.tar.gz` that cannot be read to the end.
    #[error(
        "{file}: cannot read the archive ({why}); it is truncated or corrupt, delete it and fetch again"
    )]
    Archive {
        /// The archive.
        file: PathBuf,
        /// The underlying reason.
        why: String,
    },
    /// A download whose checksum does not match.
    #[error(
        "{file}: {kind} {found} does not match the pinned {expected}; the download is corrupt, nothing was installed"
    )]
    Checksum {
        /// The downloaded file.
        file: PathBuf,
        /// Which checksum.
        kind: &'static str,
        /// The official checksum.
        expected: String,
        /// The checksum of what arrived.
        found: String,
    },
    /// A download that failed.
    #[error("downloading {url} failed: {why}")]
    Download {
        /// The address.
        url: String,
        /// The reason.
        why: String,
    },
    /// An I/O error on a named path.
    #[error("{path}: {source}")]
    Io {
        /// The path being read or written.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// An error from libtorch.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    /// An error from the core operators or noise.
    #[error(transparent)]
    Core(#[from] ecnp_core::CoreError),
    /// An experiment file (or the built-in copy named by `origin`) with a bad setting.
    #[error("{origin}: {why}")]
    ExperimentFile {
        /// The file, or `built-in <id>.toml`.
        origin: String,
        /// The setting and what is wrong with it.
        why: String,
    },
    /// A command-line flag with a bad value.
    #[error("{flag}: {why}")]
    Flag {
        /// The flag, as typed (`--threads`).
        flag: &'static str,
        /// What is wrong, and what to do.
        why: String,
    },
    /// A result slot that is taken by another spec, or a result it cannot write.
    #[error(transparent)]
    Slot(#[from] ecnp_core::results::SlotError),
    /// A training configuration a run cannot proceed with (`why` names the setting).
    #[error("{why}")]
    TrainSetting {
        /// The setting and what is wrong with it.
        why: String,
    },
    /// The training loss stopped being finite.
    #[error(
        "training loss became {loss} at epoch {epoch} step {step} ({arch}, {condition}); lower the learning rate or enable gradient clipping"
    )]
    Diverged {
        /// The loss.
        loss: f64,
        /// The epoch, from 1.
        epoch: usize,
        /// The step within it, from 1.
        step: usize,
        /// The architecture, described.
        arch: String,
        /// The condition's name.
        condition: String,
    },
    /// A snapshot, its weights or its optimizer state that does not fit the run resuming from it.
    #[error("{part}: {why}")]
    Snapshot {
        /// Which part: `snapshot`, `weights` or `optimizer state`.
        part: &'static str,
        /// What does not fit.
        why: String,
    },
    /// The weights of the model a run starts from do not fit it.
    #[error("starting from model {parent:?}: {source}")]
    StartFrom {
        /// The model started from.
        parent: String,
        /// What does not fit.
        #[source]
        source: Box<VisionError>,
    },
    /// A model starts from one that is not trained in the run folder.
    #[error("model {key} starts from model {parent}, which is not trained under {}: train it first", out.display())]
    ParentMissing {
        /// The model to train.
        key: String,
        /// The model it starts from.
        parent: String,
        /// The run folder.
        out: PathBuf,
    },
    /// A file of a model folder that is unreadable or changed since it was written.
    #[error("{}: {why}", path.display())]
    ModelFile {
        /// The file.
        path: PathBuf,
        /// What is wrong, and what to do.
        why: String,
    },
    /// A user's input to `seam eval` (a TorchScript module, a safetensors file, a calibration, or
    /// the data) that does not fit.
    #[error("{file}: {why}")]
    SeamInput {
        /// The file or data named.
        file: String,
        /// What does not fit, and what to do.
        why: String,
    },
    /// A seam calibration that cannot be measured or used.
    #[error("seam calibration {why}")]
    Calibration {
        /// What is wrong.
        why: String,
    },
    /// A module's outputs hold NaN or ±inf for some samples: they have no prediction, and are not
    /// scored as if they had one.
    #[error(
        "{module}: returned NaN or ±inf for {count} of {samples} samples (the first: sample {first}) {during}; fix the module, \
         or pass --non-finite wrong to count those samples as wrong (their count is printed beside the score)"
    )]
    NonFinite {
        /// The module (its file).
        module: String,
        /// Samples with a non-finite output.
        count: i64,
        /// Samples evaluated.
        samples: i64,
        /// The index of the first.
        first: i64,
        /// Where: "on the clean inputs", "under cell …".
        during: String,
    },
    /// A gradient attack through a map that passes no gradient back to the seam.
    #[error("a gradient attack cannot run: {why}")]
    NoGradient {
        /// What the map returned, and what to do.
        why: String,
    },
    /// An evaluation cell that cannot be computed as asked.
    #[error("cell {cell}: {why}")]
    Cell {
        /// The cell's label.
        cell: String,
        /// Why not.
        why: String,
    },
}

impl VisionError {
    /// Wrap an I/O error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> VisionError {
        let path = path.into();
        move |source| VisionError::Io { path, source }
    }
}
