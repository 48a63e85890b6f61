//! `ecnp train`: train one model (or find it already trained) into a run folder.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use ecnp_vision::experiment::ModelJob;
use ecnp_vision::model::{Arch, Condition, InitScheme, PenaltyReduction, PipelineConfig};
use ecnp_vision::reproduce::{self, Context, ensure_model};
use ecnp_vision::train::{Schedule, TrainConfig};

use super::common::RunArgs;

/// Flags of `train` (defaults: the paper's protocol for Experiments 1–3).
#[derive(Args)]
pub struct TrainArgs {
    /// Condition: baseline, penalty, conservation, rmsnorm, layernorm, l2fixed.
    #[arg(long, default_value = "conservation")]
    pub condition: String,
    /// Pipeline depth K.
    #[arg(long, default_value_t = 2)]
    pub depth: usize,
    /// Feature dimension d.
    #[arg(long, default_value_t = 64)]
    pub d: i64,
    /// Seed.
    #[arg(long, default_value_t = 42)]
    pub seed: u64,
    /// Epochs.
    #[arg(long, default_value_t = 30)]
    pub epochs: usize,
    /// Batch size.
    #[arg(long, default_value_t = 256)]
    pub batch_size: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Energy budget E0.
    #[arg(long, default_value_t = 64.0)]
    pub e0: f64,
    /// Penalty weight λ.
    #[arg(long, default_value_t = 1e-3)]
    pub lambda: f64,
    /// The penalty's reduction over the batch: batch_mean or batch_sum.
    #[arg(long, default_value = "batch_mean")]
    pub penalty_reduction: PenaltyReduction,
    /// Layer initialisation: pytorch (PyTorch's reset_parameters) or tch (tch's defaults).
    #[arg(long, default_value = "pytorch")]
    pub init: InitScheme,
    /// Train on the first n images per class only.
    #[arg(long)]
    pub train_per_class: Option<usize>,
    /// Random crop + flip augmentation.
    #[arg(long)]
    pub augment: bool,
    /// Run folder (the model goes to <out>/models/<key>/).
    #[arg(long, default_value = "runs/manual")]
    pub out: PathBuf,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Run `train`.
pub fn run(a: TrainArgs) -> Result<()> {
    let condition = Condition::from_name(&a.condition, a.e0, a.lambda)
        .map_err(anyhow::Error::msg)?
        .with_penalty_reduction(a.penalty_reduction);
    let (device, threads) = a.run.setup()?;
    let (_, cifar, norm) = a.run.load_data()?;
    let fingerprint = reproduce::fingerprint(&cifar);
    let config = TrainConfig {
        arch: Arch::Pipeline(PipelineConfig { depth: a.depth, d: a.d, gate_hidden: None }),
        init: a.init,
        condition,
        seed: a.seed,
        epochs: a.epochs,
        batch_size: a.batch_size,
        lr: a.lr,
        schedule: Schedule::CosinePerEpoch,
        grad_clip: None,
        augment: a.augment,
        train_per_class: a.train_per_class,
        data_fingerprint: fingerprint.clone(),
    };
    config.validate()?;
    let (tx, ty) = cifar.test.to_tensors(&norm, device);
    let mut log = |l: &str| println!("{l}");
    let mut ctx = Context { out: a.out.clone(), data: &cifar, norm, fingerprint, device, threads, log: &mut log };
    let job = ModelJob { config, depth: Some(a.depth) };
    let (meta, _) = ensure_model(&mut ctx, &job, "manual", (&tx, &ty), "[train]")?;
    println!("model {} at {}", meta.key, ecnp_vision::checkpoint::model_dir(&a.out, &meta.key).display());
    Ok(())
}
