//! `ecnp reproduce`: run experiments end to end and print the paper's tables beside ours.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use ecnp_vision::experiment;
use ecnp_vision::reproduce::{self, Context};

use super::common::RunArgs;
use super::tables::print_tables;

/// The experiments `all` runs, in order.
pub const ALL: [&str; 3] = ["exp1", "exp2", "exp3"];

/// Flags of `reproduce`.
#[derive(Args)]
pub struct ReproduceArgs {
    /// Experiment: exp1, exp2, exp3 or all.
    pub experiment: String,
    /// smoke (tests), quick (a laptop), paper (the exact protocol).
    #[arg(long, default_value = "quick")]
    pub preset: String,
    /// Output folder (models/, evals/, results/).
    #[arg(long, default_value = "runs/quick")]
    pub out: PathBuf,
    /// Folder of experiment TOML files (default: ./experiments, else the built-in copies).
    #[arg(long)]
    pub experiments_dir: Option<PathBuf>,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Run `reproduce`.
pub fn run(a: ReproduceArgs) -> Result<()> {
    let names: Vec<&str> = if a.experiment == "all" { ALL.to_vec() } else { vec![a.experiment.as_str()] };
    // Parse and resolve everything first, so a bad file or preset fails before any training.
    let specs = names
        .iter()
        .map(|n| experiment::load(n, a.experiments_dir.as_deref()))
        .collect::<Result<Vec<_>, _>>()?;
    let (device, threads) = a.run.setup()?;
    let (source, cifar, norm) = a.run.load_data()?;
    let fingerprint = reproduce::fingerprint(&cifar);
    let resolved = specs
        .iter()
        .map(|s| s.resolve(&a.preset, &fingerprint))
        .collect::<Result<Vec<_>, _>>()?;
    println!(
        "ecnp reproduce {} · preset {} · data {} · {:?} · {threads} threads · out {}",
        a.experiment,
        a.preset,
        source.path().display(),
        device,
        a.out.display()
    );
    let mut log = |l: &str| println!("{l}");
    let mut ctx = Context { out: a.out.clone(), data: &cifar, norm, fingerprint, device, threads, log: &mut log };
    let mut results = vec![];
    for r in &resolved {
        if !r.changes.is_empty() {
            (ctx.log)(&format!("{}: preset {} changes: {}", r.spec.name, r.preset, r.changes.join("; ")));
        }
        results.push(reproduce::run(&mut ctx, r)?);
    }
    println!();
    print_tables(&results);
    println!("results written to {}", a.out.join("results").display());
    Ok(())
}
