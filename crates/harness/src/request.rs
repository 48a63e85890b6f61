//! What a reproduction run is asked to do: [`Request`], as the CLI builds it and as a worker or a
//! Slurm task reads it back from its JSON.

use ecnp_core::{Preset, RunDir};
use ecnp_vision::compute::Compute;
use ecnp_vision::engine::SpecRequest;
use std::path::PathBuf;

/// What to reproduce, where, and how.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Request {
    /// The experiments (`all`, or ids): named in the run's header line; `all` builds the report.
    pub selection: ecnp_core::registry::Selection,
    /// The preset.
    pub preset: Preset,
    /// The output folder (`models/`, `evals/`, `results/`, `robot/`, `report/`).
    pub out: PathBuf,
    /// Folder of experiment files (None: `./experiments`, else the built-in copies).
    pub experiments_dir: Option<PathBuf>,
    /// Train these seeds instead of each vision experiment's own; results say so.
    pub seeds: Option<Vec<u64>>,
    /// CIFAR-10 (None: `$ECNP_DATA_DIR`, then the user cache).
    pub data_dir: Option<PathBuf>,
    /// The Menagerie Panda folder for the robot (None: `$ECNP_MENAGERIE_DIR`).
    pub model_dir: Option<PathBuf>,
    /// Device and threads (per model).
    pub compute: Compute,
    /// Worker processes that train and evaluate the vision models side by side, each one model at
    /// a time with `compute`'s threads ([`crate::workers`]); 1 trains in this process.
    pub jobs: usize,
    /// The program that runs a worker (`<it> worker <request.json> <index>`): the `ecnp` binary.
    /// Needed only when `jobs > 1`.
    pub worker_exe: Option<PathBuf>,
    /// Settings changed on top of the preset (`--width`), recorded among its changes.
    #[serde(default)]
    pub overrides: ecnp_vision::experiment::Overrides,
}

impl Request {
    /// The run folder `out`, whose layout [`RunDir`] owns.
    pub fn run_dir(&self) -> RunDir {
        RunDir::new(&self.out)
    }

    /// What the request asks of every vision spec on top of its file.
    pub(crate) fn spec_request(&self) -> SpecRequest {
        SpecRequest {
            preset: self.preset,
            seeds: self.seeds.clone(),
            overrides: self.overrides,
        }
    }
}
