//! `ecnp`: the one command line of the project. Each subcommand parses its flags and hands over to a
//! library crate; nothing here computes results of its own.

mod cmd;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Energy-Conserved Neural Pipelines: operators, experiments and the paper's tables.
#[derive(Parser)]
#[command(name = "ecnp", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// CIFAR-10: check a copy or fetch the official archive.
    #[command(subcommand)]
    Data(cmd::data::DataCommand),
    /// Train one model into a run folder (or report the one already there).
    Train(cmd::train::TrainArgs),
    /// Evaluate one trained model under a noise sweep.
    Eval(cmd::eval::EvalArgs),
    /// Run experiments (train what is missing, evaluate, write results) and print the tables.
    Reproduce(cmd::reproduce::ReproduceArgs),
    /// Throughput of the depth-2 pipeline: training step, epoch, evaluation (`--sweep`: models per hour by --jobs).
    Bench(cmd::bench::BenchArgs),
    /// Experiment 5's robot pipeline: `demo`, `reproduce`, `verify-model` (run `ecnp robot --help`).
    #[command(disable_help_flag = true)]
    Robot {
        /// Arguments for the robot binary.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Build the HTML report (figures, tables, claims) from a run folder's results.
    Report(cmd::report::ReportArgs),
    /// Print the tables of finished results, optionally as Markdown.
    Tables(cmd::tables::TablesArgs),
    /// Re-score every kept model here against its kept results (weights, data, clean and σ = 0.2 cells).
    Verify(cmd::verify::VerifyArgs),
    /// The seam between your own two modules (TorchScript): `eval` sweeps noise at it under each guard.
    #[command(subcommand)]
    Seam(cmd::seam::SeamCommand),
    /// Sweeps on a Slurm cluster: `submit` (a job array, one task per model), `status`.
    #[command(subcommand)]
    Slurm(cmd::slurm::SlurmCommand),
    /// One worker of `reproduce --jobs N` (started by it, not by hand).
    #[command(hide = true)]
    Worker {
        /// The request the run wrote.
        request: std::path::PathBuf,
        /// This worker's number.
        index: usize,
    },
}

fn main() -> ExitCode {
    ecnp_core::pipe::quiet_on_closed_pipe();
    ecnp_vision::compute::prefer_huge_pages();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Data(c) => cmd::data::run(c),
        Command::Train(a) => cmd::train::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Reproduce(a) => cmd::reproduce::run(a),
        Command::Bench(a) => cmd::bench::run(a),
        Command::Robot { args } => cmd::robot::delegate(&args),
        Command::Report(a) => cmd::report::run(a),
        Command::Tables(a) => cmd::tables::run(a),
        Command::Verify(a) => cmd::verify::run(a),
        Command::Slurm(c) => cmd::slurm::run(c),
        Command::Seam(c) => cmd::seam::run(c),
        Command::Worker { request, index } => cmd::reproduce::worker(&request, index),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            for line in ecnp_core::error::report_lines(e.as_ref()) {
                eprintln!("{line}");
            }
            ExitCode::FAILURE
        }
    }
}
