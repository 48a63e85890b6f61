//! `ecnp bench`: the flags, then [`ecnp_vision::bench`] (throughput, the limit, the levers) or
//! [`ecnp_harness::bench`] (the sweep of `--jobs` against threads), printed as text or JSON.

use anyhow::Result;
use clap::Args;
use ecnp_vision::model::MemoryFormat;

use super::common::RunArgs;

/// Flags of `bench`.
#[derive(Args)]
pub struct BenchArgs {
    /// Timed training steps (after warm-up).
    #[arg(long, default_value_t = 30)]
    pub train_steps: usize,
    /// Timed evaluation batches (after warm-up).
    #[arg(long, default_value_t = 10)]
    pub eval_batches: usize,
    /// Timed ResNet-18 training steps (after warm-up; 0 leaves it out).
    #[arg(long, default_value_t = 5)]
    pub resnet_steps: usize,
    /// The memory format both models (and, with `--sweep`, the sweep's models) compute in:
    /// contiguous: every model's unless its experiment sets it.
    #[arg(long, default_value = "contiguous", value_parser = ecnp_core::closed_set::parser::<MemoryFormat>())]
    pub memory_format: MemoryFormat,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Instead: paper-preset models per hour in steady state with one job of all the cores and
    /// with one job per core.
    #[arg(long)]
    pub sweep: bool,
    /// Instead: each lever alone against the step training runs, in alternating pairs of
    /// `--train-steps` steps and `--eval-batches` evaluation batches.
    #[arg(long, conflicts_with = "sweep")]
    pub levers: bool,
    /// Alternating pairs per lever (with `--levers`).
    #[arg(long, default_value_t = 6, requires = "levers")]
    pub pairs: usize,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Run `bench`.
pub fn run(a: BenchArgs) -> Result<()> {
    let print = |text: String, json: String| println!("{}", if a.json { json } else { text });
    if a.sweep {
        // The sweep sets its own threads (one job of every core, then one job per core): a
        // --threads it would not use is refused rather than ignored.
        anyhow::ensure!(
            a.run.threads.is_none(),
            "--threads {}: --sweep compares one job of all the cores with one job per core, and sets the threads itself; leave --threads out",
            a.run.threads.unwrap_or_default()
        );
        let s = ecnp_harness::bench::sweep(
            &std::env::current_exe()?,
            a.memory_format,
            a.run.data_dir.as_deref(),
        )?;
        print(s.text(), s.json());
        return Ok(());
    }
    let (device, threads) = a.run.setup()?;
    if a.levers {
        let r = ecnp_vision::bench::levers::levers(
            device,
            threads,
            a.pairs,
            a.train_steps,
            a.eval_batches,
        )?;
        print(r.text(), r.json());
        return Ok(());
    }
    let t = ecnp_vision::bench::measure(
        device,
        threads,
        a.memory_format,
        a.train_steps,
        a.eval_batches,
        a.resnet_steps,
    )?;
    print(t.text(), t.json());
    Ok(())
}
