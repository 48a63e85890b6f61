//! `ecnp slurm`: a sweep as a Slurm job array (one task per model to train) and a finishing job.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand};
use ecnp_harness::slurm::{self, SubmitOptions, TaskState};

use super::common::{Console, RunArgs};
use super::reproduce::SelectionArgs;

/// `ecnp slurm …`
#[derive(Subcommand)]
pub enum SlurmCommand {
    /// Write (and submit) the array of a sweep's models to train, and the job that assembles the results.
    Submit(Box<SubmitArgs>),
    /// What is done, running, failed or pending in each submission under a run folder.
    Status {
        /// The run folder given to `submit --out`.
        out: PathBuf,
    },
    /// One array task (run by `train.sbatch`): train and evaluate one model.
    #[command(hide = true)]
    Task {
        /// The submission's request.json.
        request: PathBuf,
        /// The task's index (a line of --models).
        index: usize,
        /// The submission's models.txt.
        #[arg(long)]
        models: PathBuf,
    },
    /// The finishing job (run by `finish.sbatch`).
    #[command(hide = true)]
    Finish {
        /// The submission's request.json.
        request: PathBuf,
    },
}

/// Flags of `slurm submit`.
#[derive(Args)]
pub struct SubmitArgs {
    #[command(flatten)]
    pub selection: SelectionArgs,
    /// The run folder, on a filesystem every node sees.
    #[arg(long)]
    pub out: PathBuf,
    /// Memory per task (sbatch --mem).
    #[arg(long, default_value = "8G")]
    pub mem: String,
    /// Time limit per task, minutes (default: twice the calibrated time of the slowest model + 10).
    #[arg(long)]
    pub task_minutes: Option<u64>,
    /// Time limit of the finishing job, minutes.
    #[arg(long, default_value_t = 240)]
    pub finish_minutes: u64,
    /// Another #SBATCH option for both scripts, as given (repeatable), e.g. --sbatch-option=--partition=gpu.
    #[arg(long = "sbatch-option", allow_hyphen_values = true)]
    pub sbatch_options: Vec<String>,
    /// Write the scripts and print the commands; submit nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// The sbatch program.
    #[arg(long, default_value = "sbatch")]
    pub sbatch: PathBuf,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Run `slurm …`.
pub fn run(c: SlurmCommand) -> Result<()> {
    match c {
        SlurmCommand::Submit(a) => {
            let a = *a;
            if a.selection.list {
                print!("{}", ecnp_core::registry::markdown_list());
                return Ok(());
            }
            // One thread per model unless told: cores are best spent on models (see `--jobs`).
            let compute = ecnp_vision::compute::Compute {
                threads: Some(a.run.threads.unwrap_or(1)),
                ..a.run.compute()
            };
            let req = a.selection.request(a.out, &a.run, compute, 1, None);
            let opts = SubmitOptions {
                mem: a.mem,
                task_minutes: a.task_minutes,
                finish_minutes: a.finish_minutes,
                extra: a.sbatch_options,
                dry_run: a.dry_run,
                exe: std::env::current_exe()?,
                sbatch: a.sbatch,
            };
            slurm::submit(&req, &opts, &mut Console::new())?;
        }
        SlurmCommand::Status { out } => {
            for slurm::SubmissionStatus { dir, tasks, finish } in slurm::status(&out)? {
                let count =
                    |f: &dyn Fn(&TaskState) -> bool| tasks.iter().filter(|(_, s)| f(s)).count();
                println!(
                    "{}: {} tasks · {} done · {} running · {} failed · {} pending · finishing job {}",
                    dir.display(),
                    tasks.len(),
                    count(&|s| *s == TaskState::Done),
                    count(&|s| *s == TaskState::Running),
                    count(&|s| matches!(s, TaskState::Failed(_))),
                    count(&|s| *s == TaskState::Pending),
                    match finish {
                        Some(0) => "done".to_string(),
                        Some(code) => format!("failed (exit {code})"),
                        None => "not ended".to_string(),
                    }
                );
                for (i, (key, state)) in tasks.iter().enumerate() {
                    let s = match state {
                        TaskState::Done => "done".to_string(),
                        TaskState::Running => "running".to_string(),
                        TaskState::Failed(code) => {
                            format!("failed (exit {code}; see logs/train-{i}.out)")
                        }
                        TaskState::Pending => "pending".to_string(),
                    };
                    println!("  task {i:>3}  model {key}  {s}");
                }
            }
        }
        SlurmCommand::Task {
            request,
            index,
            models,
        } => slurm::task(&request, index, &models, &mut Console::new())?,
        SlurmCommand::Finish { request } => slurm::finish(&request, &mut Console::new())?,
    }
    Ok(())
}
