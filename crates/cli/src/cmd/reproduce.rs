//! `ecnp reproduce`: run experiments end to end and print the paper's tables beside ours.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use ecnp_vision::experiment;
use ecnp_vision::reproduce::{self, Context};

use ecnp_report::tables::AnyResult;

use super::common::RunArgs;
use super::tables::print_tables;

/// The experiments `all` runs, in order: the paper's five, the controls and the E0 sweep, then the
/// fidelity studies (the init before/after, the penalty's reduction, the schedule, §5.2's V2), then
/// the theory measured on the trained models.
pub const ALL: [&str; 14] =
    ["exp1", "exp2", "exp3", "exp4", "exp5", "controls", "e0", "init_tch", "penalty", "penalty_resnet", "schedule", "v2", EXP5_ATTEMPTS, THEORY];

/// Not an experiment of its own: Theorem 2.1 and Eq. 1 measured on the models of [`THEORY_SOURCES`],
/// after every vision experiment of the run.
const THEORY: &str = "theory";

/// The experiments whose models the theory is measured on: Exp 1's and the E0 sweep's conservation
/// models (Theorem 2.1), Exp 1's and Exp 2's baselines of depth 2–5 (Eq. 1).
const THEORY_SOURCES: [&str; 3] = ["exp1", "e0", "exp2"];

/// The experiments run by the robot binary rather than on libtorch: Experiment 5, and its
/// sensitivity to the grasp attempts allowed per trial (1 and 3 beside the protocol's 2).
const ROBOT: [&str; 2] = ["exp5", EXP5_ATTEMPTS];

/// The name of Experiment 5's `max_attempts` sensitivity runs.
const EXP5_ATTEMPTS: &str = "exp5_attempts";

/// The `max_attempts` values of the sensitivity runs besides the protocol's.
const ATTEMPTS: [usize; 2] = [1, 3];

/// Flags of `reproduce`.
#[derive(Args)]
pub struct ReproduceArgs {
    /// Experiment: exp1 … exp5, controls, e0, init_tch, penalty, penalty_resnet, schedule, v2,
    /// exp5_attempts (Exp 5 with 1 and 3 grasp attempts), theory (measured on exp1's, e0's and exp2's models), a comma-separated list of them, or all
    /// (everything, then the report).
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
    /// Train these seeds instead of each vision experiment's own (e.g. `--seeds 42,123,456` for the
    /// multi-seed Experiment 4 the paper lacks); results say so.
    #[arg(long, value_delimiter = ',')]
    pub seeds: Option<Vec<u64>>,
    /// Menagerie franka_emika_panda folder for Experiment 5 (default: $ECNP_MENAGERIE_DIR).
    #[arg(long)]
    pub model_dir: Option<PathBuf>,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Run `reproduce`.
pub fn run(a: ReproduceArgs) -> Result<()> {
    let names: Vec<&str> = if a.experiment == "all" { ALL.to_vec() } else { a.experiment.split(',').map(str::trim).collect() };
    let theory = names.contains(&THEORY);
    let (robot, vision): (Vec<&str>, Vec<&str>) = names.iter().filter(|n| **n != THEORY).partition(|n| ROBOT.contains(n));
    if !robot.is_empty() {
        // Fail early on a missing libmujoco, before hours of training.
        super::robot::check_libmujoco()?;
    }
    let mut results = vec![];
    if !vision.is_empty() || theory {
        results = run_vision(&a, &vision, theory)?;
    }
    for name in &robot {
        let runs: Vec<Option<usize>> = if *name == EXP5_ATTEMPTS { ATTEMPTS.iter().map(|n| Some(*n)).collect() } else { vec![None] };
        for attempts in runs {
            let mut args: Vec<String> = ["reproduce", "--preset", &a.preset, "--out"].iter().map(|s| s.to_string()).collect();
            args.push(a.out.display().to_string());
            if let Some(d) = &a.model_dir {
                args.extend(["--model-dir".into(), d.display().to_string()]);
            }
            if let Some(d) = &a.experiments_dir {
                args.extend(["--experiments-dir".into(), d.display().to_string()]);
            }
            if let Some(t) = a.run.threads {
                args.extend(["--threads".into(), t.to_string()]);
            }
            if let Some(n) = attempts {
                args.extend(["--max-attempts".into(), n.to_string()]);
            }
            super::robot::delegate(&args)?;
            let file = match attempts {
                Some(n) => format!("results/exp5_attempts{n}.json"),
                None => "results/exp5.json".into(),
            };
            let bytes = std::fs::read(a.out.join(file))?;
            results.push(AnyResult::from_json(&bytes)?);
        }
    }
    println!();
    print_tables(&results);
    println!("results written to {}", a.out.join("results").display());
    if a.experiment == "all" {
        let page = ecnp_report::html::build(&a.out, &a.out.join("report")).map_err(|e| anyhow::anyhow!("{e}"))?;
        println!("report written to {}", page.display());
    }
    Ok(())
}

fn run_vision(a: &ReproduceArgs, names: &[&str], theory: bool) -> Result<Vec<AnyResult>> {
    // Parse and resolve everything first, so a bad file or preset fails before any training.
    let load = |names: &[&str]| -> Result<Vec<experiment::ExperimentSpec>> {
        let mut specs = names.iter().map(|n| experiment::load(n, a.experiments_dir.as_deref())).collect::<Result<Vec<_>, _>>()?;
        if let Some(seeds) = &a.seeds {
            anyhow::ensure!(!seeds.is_empty(), "--seeds needs at least one seed");
            for s in &mut specs {
                s.train.seeds = seeds.clone();
            }
        }
        Ok(specs)
    };
    let specs = load(names)?;
    let theory_specs = if theory { load(&THEORY_SOURCES)? } else { vec![] };
    let (device, threads) = a.run.setup()?;
    let (source, cifar, norm) = a.run.load_data()?;
    let fingerprint = reproduce::fingerprint(&cifar);
    let mut resolved = specs
        .iter()
        .map(|s| s.resolve(&a.preset, &fingerprint))
        .collect::<Result<Vec<_>, _>>()?;
    let theory_sources = theory_specs.iter().map(|s| s.resolve(&a.preset, &fingerprint)).collect::<Result<Vec<_>, _>>()?;
    if let Some(seeds) = &a.seeds {
        for r in &mut resolved {
            r.changes.push(format!("seeds set by --seeds to {seeds:?}"));
        }
    }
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
        results.push(AnyResult::Vision(reproduce::run(&mut ctx, r)?));
    }
    if theory {
        results.push(AnyResult::Theory(reproduce::run_theory(&mut ctx, &theory_sources)?));
    }
    Ok(results)
}
