//! `ecnp train`: train one model (or find it already trained) into a run folder.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use ecnp_core::{ConditionKind, Progress};
use ecnp_vision::data::prepared::{Prepared, Which};
use ecnp_vision::experiment::{self, ModelJob};
use ecnp_vision::model::{
    Arch, ArchKind, Condition, InitScheme, MemoryFormat, PenaltyReduction, PipelineConfig,
};
use ecnp_vision::run::{self, Context, ensure_model};
use ecnp_vision::train::TrainConfig;

use super::common::{Console, RunArgs};

/// Flags of `train`. Every unset setting is the protocol of the experiment `--from` names (its
/// file's first depth and seed), so the defaults live in one place: the experiment files.
#[derive(Args)]
pub struct TrainArgs {
    /// The pipeline experiment whose protocol fills every unset flag.
    #[arg(long, default_value = "exp1")]
    pub from: String,
    /// Folder of experiment TOML files (default: ./experiments, else the built-in copies).
    #[arg(long)]
    pub experiments_dir: Option<PathBuf>,
    /// The condition at every boundary.
    #[arg(long, default_value = "conservation", value_parser = ecnp_core::closed_set::parser::<ConditionKind>())]
    pub condition: ConditionKind,
    /// Pipeline depth K.
    #[arg(long)]
    pub depth: Option<usize>,
    /// Feature dimension d.
    #[arg(long)]
    pub d: Option<i64>,
    /// Seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Epochs.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Batch size.
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Adam learning rate.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Energy budget E0.
    #[arg(long)]
    pub e0: Option<f64>,
    /// Penalty weight λ.
    #[arg(long)]
    pub lambda: Option<f64>,
    /// The penalty's reduction over the batch.
    #[arg(long, value_parser = ecnp_core::closed_set::parser::<PenaltyReduction>())]
    pub penalty_reduction: Option<PenaltyReduction>,
    /// Layer initialisation (pytorch: PyTorch's reset_parameters; tch: tch's defaults).
    #[arg(long, value_parser = ecnp_core::closed_set::parser::<InitScheme>())]
    pub init: Option<InitScheme>,
    /// Memory format of the convolutions (part of the model's key; default: the experiment's).
    #[arg(long, value_parser = ecnp_core::closed_set::parser::<MemoryFormat>())]
    pub memory_format: Option<MemoryFormat>,
    /// Train on the first n images per class only.
    #[arg(long)]
    pub train_per_class: Option<usize>,
    /// Random crop + flip augmentation (default: the experiment's).
    #[arg(long)]
    pub augment: Option<bool>,
    /// Run folder (the model goes to <out>/models/<key>/).
    #[arg(long, default_value = "runs/manual")]
    pub out: PathBuf,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Run `train`.
pub fn run(a: TrainArgs) -> Result<()> {
    let spec = experiment::load(&a.from, a.experiments_dir.as_deref())?;
    anyhow::ensure!(
        spec.model.arch == ArchKind::Pipeline,
        "--from {}: `ecnp train` trains pipelines; {} is a {} experiment",
        a.from,
        a.from,
        spec.model.arch.name()
    );
    let (m, t) = (&spec.model, &spec.train);
    let depth = a.depth.unwrap_or(m.depths[0]);
    let condition = Condition::new(
        a.condition,
        a.e0.unwrap_or(t.e0[0]),
        a.lambda.unwrap_or(t.lambda),
    )
    .with_penalty_reduction(a.penalty_reduction.unwrap_or(t.penalty_reduction[0]));
    let (device, threads) = a.run.setup()?;
    let (_, cifar, norm) = a.run.load_data()?;
    let fingerprint = run::fingerprint(&cifar);
    let config = TrainConfig {
        arch: Arch::Pipeline(
            PipelineConfig {
                memory_format: a.memory_format.unwrap_or(m.memory_format),
                ..PipelineConfig::plain(depth, a.d.unwrap_or(m.d))
            }
            .under(&condition, m.gate_hidden),
        ),
        init: a.init.unwrap_or(t.init),
        condition,
        seed: a.seed.unwrap_or(t.seeds[0]),
        epochs: a.epochs.unwrap_or(t.epochs),
        batch_size: a.batch_size.unwrap_or(t.batch_size),
        lr: a.lr.unwrap_or(t.lr),
        schedule: t.schedule,
        grad_clip: t.grad_clip,
        weight_decay: t.weight_decay,
        warmup_epochs: t.warmup_epochs,
        augment: a.augment.unwrap_or(t.augment),
        train_per_class: a.train_per_class,
        data_fingerprint: fingerprint.clone(),
        start_from: None,
    };
    config.validate()?;
    let prepared = Prepared::open_in_cache(&cifar, &norm, &fingerprint);
    let (tx, ty) = prepared.select(Which::Test, &cifar.test, None, device);
    let mut console = Console::new();
    if let Some(note) = prepared.note() {
        console.line(&note);
    }
    let mut ctx = Context {
        out: ecnp_core::RunDir::new(&a.out),
        data: &cifar,
        norm,
        fingerprint,
        prepared: &prepared,
        device,
        threads,
        progress: &mut console,
    };
    let job = ModelJob {
        config,
        depth: Some(depth),
    };
    // One writer per model, as in `reproduce`.
    let _lock = run::lock_model(&mut ctx, &job.config.key(), "[train]")?;
    let (meta, _) = ensure_model(&mut ctx, &job, "manual", (&tx, &ty), "[train]")?;
    println!(
        "model {} at {}",
        meta.key,
        ctx.out.model(&meta.key).display()
    );
    Ok(())
}
