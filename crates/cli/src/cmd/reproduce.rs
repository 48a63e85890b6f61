//! `ecnp reproduce`: run experiments end to end and print the paper's tables beside ours.

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Args;
use ecnp_core::Preset;
use ecnp_harness::Request;
use ecnp_vision::compute::Compute;

use super::common::{Console, RunArgs};

/// Which experiments, at which preset, from which files: shared by `reproduce` and `slurm submit`.
#[derive(Args)]
pub struct SelectionArgs {
    // The ids come from the registry itself, so the help never misses one.
    #[arg(help = experiment_help(), required_unless_present = "list")]
    pub experiment: Option<ecnp_core::registry::Selection>,
    /// Print every experiment (id, what runs it, title) as a Markdown table, and exit.
    #[arg(long, exclusive = true)]
    pub list: bool,
    /// smoke (tests), quick (a laptop), paper (the exact protocol).
    #[arg(long, default_value = "quick", value_parser = ecnp_core::closed_set::parser::<Preset>())]
    pub preset: Preset,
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
    /// ResNet-18's channel multiplier instead of the preset's (e.g. `--preset paper --width 0.25`:
    /// Experiment 4 at the paper's protocol at a quarter of its width); recorded as a preset change
    /// in every table, and keyed into the result's slot. Experiments without a ResNet ignore it.
    #[arg(long)]
    pub width: Option<f64>,
}

impl SelectionArgs {
    /// The request for this selection, run into `out` with `run`'s data and `compute`.
    pub fn request(
        self,
        out: PathBuf,
        run: &RunArgs,
        compute: Compute,
        jobs: usize,
        worker_exe: Option<PathBuf>,
    ) -> Request {
        Request {
            selection: self
                .experiment
                .expect("clap requires an experiment unless --list"),
            preset: self.preset,
            out,
            experiments_dir: self.experiments_dir,
            seeds: self.seeds,
            data_dir: run.data_dir.clone(),
            model_dir: self.model_dir,
            compute,
            jobs,
            worker_exe,
            overrides: ecnp_vision::experiment::Overrides { width: self.width },
        }
    }
}

/// Flags of `reproduce`.
#[derive(Args)]
pub struct ReproduceArgs {
    #[command(flatten)]
    pub selection: SelectionArgs,
    /// Output folder (models/, evals/, results/).
    #[arg(long, default_value = "runs/quick")]
    pub out: PathBuf,
    /// Worker processes training models side by side, each with --threads (default: the cores
    /// divided by --threads, on the CPU; 1 with CUDA).
    #[arg(long)]
    pub jobs: Option<usize>,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Run `reproduce`.
pub fn run(a: ReproduceArgs) -> Result<()> {
    if a.selection.list {
        print!("{}", ecnp_core::registry::markdown_list());
        return Ok(());
    }
    let compute = a.run.compute();
    let jobs = a
        .jobs
        .unwrap_or_else(|| ecnp_harness::workers::default_jobs(&compute));
    anyhow::ensure!(jobs >= 1, "--jobs must be at least 1, got 0");
    let compute = ecnp_harness::workers::threads_per_job(compute, jobs);
    let request = a
        .selection
        .request(a.out, &a.run, compute, jobs, Some(std::env::current_exe()?));
    ecnp_harness::reproduce(&request, &mut Console::new())?;
    Ok(())
}

/// Run one worker of `reproduce --jobs N`: its lines go to stdout, which the run reads.
pub fn worker(request: &Path, index: usize) -> Result<()> {
    ecnp_harness::workers::work(request, index, None, &mut Console::new())?;
    Ok(())
}

/// The experiment argument's help, listing every id of the registry.
fn experiment_help() -> String {
    format!(
        "Experiment: an id of the registry ({}), a comma-separated list of them, or all (everything, then the report)",
        ecnp_core::registry::ids().collect::<Vec<_>>().join(", ")
    )
}
