//! `ecnp eval`: evaluate one trained model under a noise sweep.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use ecnp_core::NoiseKind;
use ecnp_vision::checkpoint;
use ecnp_vision::eval::{self, Boundaries, Cell};

use super::common::RunArgs;

/// Flags of `eval`.
#[derive(Args)]
pub struct EvalArgs {
    /// Run folder holding models/<key>/.
    #[arg(long)]
    pub out: PathBuf,
    /// The model's key.
    #[arg(long)]
    pub model: String,
    /// Noise kind: gaussian, systematic_bias, adversarial, dropout.
    #[arg(long, default_value = "gaussian")]
    pub noise: NoiseKind,
    /// Noise levels, comma-separated (0 is always added as the clean reference).
    #[arg(long, value_delimiter = ',', default_value = "0.1,0.2,0.5")]
    pub sigmas: Vec<f64>,
    /// Where noise enters: first or every.
    #[arg(long, default_value = "first")]
    pub boundaries: String,
    /// Evaluate on the first n test images per class only.
    #[arg(long)]
    pub test_per_class: Option<usize>,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Run `eval`.
pub fn run(a: EvalArgs) -> Result<()> {
    let boundaries = match a.boundaries.as_str() {
        "first" => Boundaries::First,
        "every" => Boundaries::Every,
        other => anyhow::bail!("--boundaries must be first or every, got '{other}'"),
    };
    let (device, _) = a.run.setup()?;
    let (meta, _vs, net) = checkpoint::load(&a.out, &a.model, device)?;
    let (_, cifar, _) = a.run.load_data()?;
    let test = match a.test_per_class {
        Some(n) => cifar.test.first_per_class(n),
        None => cifar.test.clone(),
    };
    // The model's own normalisation, not the data's: it is what the model was trained with.
    let (tx, ty) = test.to_tensors(&meta.normalization, device);
    let front = eval::front(net.as_ref(), &meta.config.condition, &tx, &ty, 1000);
    let mut sigmas = vec![0.0];
    sigmas.extend(a.sigmas.iter().copied().filter(|s| *s != 0.0));
    println!("model {} ({} · {}), {} noise at {} boundary, {} test images", meta.key, meta.config.arch.describe(), meta.config.condition.name(), a.noise, boundaries.name(), test.len());
    println!("{:>8} {:>10} {:>10}", "sigma", "accuracy", "retained");
    let mut clean = 0.0;
    for s in sigmas {
        let cell = Cell { noise: a.noise, sigma: s, boundaries, snr_scale: None };
        let acc = eval::accuracy(net.as_ref(), &meta.config.condition, &front, &cell, eval::cell_seed(meta.config.seed, &meta.key, &cell))?;
        if s == 0.0 {
            clean = acc;
        }
        println!("{s:>8} {acc:>9.2}% {:>9.1}%", 100.0 * acc / clean);
    }
    Ok(())
}
