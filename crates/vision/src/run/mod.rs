//! What a run shares, whichever engine runs its experiments (the grid, [`crate::grid`]; Exp 6,
//! [`crate::modular`]): the run's [`Context`] (the folder, the data, the device), its store of
//! evaluations and locks ([`EvalCache`], [`lock_model`]), its models made on demand
//! ([`ensure_model`]: reused, resumed or trained), the plan printed before it starts ([`plan`]),
//! and what a worker's pass did ([`WorkDone`]).
//!
//! Everything finished is on disk before the next step starts, and every write is atomic:
//! * a trained model is `models/<key>/` (see [`crate::checkpoint`]), reused by any experiment whose
//!   grid contains the same resolved training config;
//! * evaluated cells are `evals/<key>.json` ([`EvalCache`]: a map from cell label to accuracy, plus
//!   `boundary_rms/<i>/<test set>` → the clean per-dimension RMS at boundary i), rewritten after each
//!   model's cells are done;
//! * an experiment's rows are `results/<exp>.json` and `results/<exp>.csv`.
//!
//! So a run killed at any moment and started again retrains no finished model and re-evaluates no
//! finished cell.

mod context;
mod models;
mod plan;
mod store;

pub(crate) use context::ResultHead;
pub use context::{Context, TrainingSet, fingerprint};
pub use models::{ensure_model, ensure_model_on};
pub use plan::{Plan, ToTrain, plan};
pub use store::{EvalCache, lock_model};

/// What a worker pass did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WorkDone {
    /// Models this pass trained or evaluated.
    pub made: usize,
    /// Models already whole (trained, every cell evaluated).
    pub whole: usize,
    /// Models another process held (it is making them).
    pub busy: usize,
}
