//! `ecnp reproduce`: run experiments end to end and print the paper's tables beside ours.

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Args;
use ecnp_core::Preset;
use ecnp_harness::Request;

use super::common::{Console, RunArgs};

/// Flags of `reproduce`.
#[derive(Args)]
pub struct ReproduceArgs {
    /// Experiment: an id of the registry (exp1 … exp5, controls, e0, init_tch, penalty,
    /// penalty_resnet, schedule, v2, exp5_attempts, theory), a comma-separated list of them, or all
    /// (everything, then the report).
    pub experiment: String,
    /// smoke (tests), quick (a laptop), paper (the exact protocol).
    #[arg(long, default_value = "quick")]
    pub preset: Preset,
    /// Output folder (models/, evals/, results/).
    #[arg(long, default_value = "runs/quick")]
    pub out: PathBuf,
    /// Folder of experiment TOML files (default: ./experiments, else the built-in copies).
    #[arg(long)]
    pub experiments_dir: Option<PathBuf>,
    /// Train these seeds instead of each vision experiment's own (e.g. `--seeds 42,123,456` for the
    /// multi-seed Experiment 4 the paper lacks); results say so.
    #[arg(long, value_delimiter = ',')]
    pub seeds: Option<Vec<u64>>,
    /// Menagerie franka_emika_panda folder for Experiment 5 (default: $ECNP_MENAGERIE_DIR).
    #[arg(long)]
    pub model_dir: Option<PathBuf>,
    /// Worker processes training models side by side, each with --threads (default: the cores
    /// divided by --threads, on the CPU; 1 with CUDA).
    #[arg(long)]
    pub jobs: Option<usize>,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Run `reproduce`.
pub fn run(a: ReproduceArgs) -> Result<()> {
    let compute = a.run.compute();
    let jobs = a.jobs.unwrap_or_else(|| ecnp_harness::workers::default_jobs(&compute));
    anyhow::ensure!(jobs >= 1, "--jobs must be at least 1, got 0");
    let request = Request {
        selection: a.experiment,
        preset: a.preset,
        out: a.out,
        experiments_dir: a.experiments_dir,
        seeds: a.seeds,
        data_dir: a.run.data_dir.clone(),
        model_dir: a.model_dir,
        compute,
        jobs,
        worker_exe: Some(std::env::current_exe()?),
    };
    ecnp_harness::reproduce(&request, &mut Console::new())?;
    Ok(())
}

/// Run one worker of `reproduce --jobs N`: its lines go to stdout, which the run reads.
pub fn worker(request: &Path, index: usize) -> Result<()> {
    ecnp_harness::workers::work(request, index, None, &mut Console::new())?;
    Ok(())
}
