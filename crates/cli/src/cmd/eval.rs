//! `ecnp eval`: evaluate one trained model under a noise sweep.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use ecnp_core::results::Metric;
use ecnp_core::{ConditionKind, NoiseKind};
use ecnp_vision::checkpoint;
use ecnp_vision::eval::{self, Boundaries, Cell};
use ecnp_vision::model::Condition;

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
    /// Noise kind.
    #[arg(long, default_value = "gaussian", value_parser = ecnp_core::closed_set::parser::<NoiseKind>())]
    pub noise: NoiseKind,
    /// Noise levels, comma-separated (0 is always added as the clean reference).
    #[arg(long, value_delimiter = ',', default_value = "0.1,0.2,0.5")]
    pub sigmas: Vec<f64>,
    /// Where noise enters.
    #[arg(long, default_value = "first", value_parser = ecnp_core::closed_set::parser::<Boundaries>())]
    pub boundaries: Boundaries,
    /// Evaluate on the first n test images per class only.
    #[arg(long)]
    pub test_per_class: Option<usize>,
    /// Run the trained weights under another boundary condition (e.g. a conservation model as
    /// `l2fixed`, to check that the two compute the same function). Default: the model's own.
    #[arg(long, value_parser = ecnp_core::closed_set::parser::<ConditionKind>())]
    pub condition: Option<ConditionKind>,
    /// E0 for `--condition conservation|l2fixed` (default: the model's own E0, else 64).
    #[arg(long, requires = "condition")]
    pub e0: Option<f64>,
    /// Print one JSON object per σ (full precision) instead of the table.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Run `eval`.
pub fn run(a: EvalArgs) -> Result<()> {
    // Every σ checked before anything loads or prints (a σ beyond SIGMA_MAX would overflow f32).
    for s in &a.sigmas {
        ecnp_core::Noise::new(a.noise, *s).map_err(|e| anyhow::anyhow!("--sigmas: {e}"))?;
    }
    let boundaries = a.boundaries;
    let (device, _) = a.run.setup()?;
    let (meta, _vs, net) = checkpoint::load(&ecnp_core::RunDir::new(&a.out), &a.model, device)?;
    let condition = match &a.condition {
        None => meta.config.condition,
        Some(kind) => {
            let e0 = a.e0.or(meta.config.condition.e0()).unwrap_or(64.0);
            anyhow::ensure!(
                e0.is_finite() && e0 > 0.0,
                "--e0 {e0}: a budget must be finite and > 0"
            );
            let lambda = meta.config.condition.penalty().map_or(0.0, |(l, _)| l);
            Condition::new(*kind, e0, lambda)
        }
    };
    let (_, cifar, _) = a.run.load_data()?;
    let test = match a.test_per_class {
        Some(n) => cifar.test.first_per_class(n),
        None => cifar.test.clone(),
    };
    // The model's own normalisation, not the data's: it is what the model was trained with.
    let (tx, ty) = test.to_tensors(&meta.normalization, device);
    let front = eval::front(net.as_ref(), &condition, &tx, &ty, 1000);
    let mut sigmas = vec![0.0];
    sigmas.extend(a.sigmas.iter().copied().filter(|s| *s != 0.0));
    let run_as = match (&a.condition, condition.e0()) {
        (None, _) => String::new(),
        (Some(_), Some(e0)) => format!(", run as {} E0={e0}", condition.name()),
        (Some(_), None) => format!(", run as {}", condition.name()),
    };
    let say = |line: String| {
        if !a.json {
            println!("{line}");
        }
    };
    say(format!(
        "model {} ({} · {}{run_as}), {} noise at {} boundary, {} test images",
        meta.key,
        meta.config.arch.describe(),
        meta.config.condition.name(),
        a.noise,
        boundaries.name(),
        test.len()
    ));
    say(format!(
        "{:>8} {:>10} {:>10}",
        "sigma", "accuracy", "retained"
    ));
    let mut clean = 0.0;
    for s in sigmas {
        let cell = Cell {
            noise: a.noise,
            sigma: s,
            boundaries,
            snr_matched: false,
            budget: ecnp_core::noise::BudgetRef::Signal,
        };
        // The noise seed depends on the model and the cell only, so runs under different
        // conditions see the same draws.
        let acc = eval::accuracy(
            net.as_ref(),
            &condition,
            &front,
            &cell,
            None,
            eval::cell_seed(meta.config.seed, &meta.key, &cell),
        )?;
        if s == 0.0 {
            clean = acc;
        }
        let retained = 100.0 * acc / clean;
        ecnp_core::results::check_score(Metric::Accuracy, "accuracy", acc, "eval", &meta.key)?;
        ecnp_core::results::check_retained(retained, "eval", &meta.key)?;
        if a.json {
            println!(
                "{}",
                serde_json::json!({ "sigma": s, "accuracy": acc, "retained": retained })
            );
        } else {
            println!("{s:>8} {acc:>9.2}% {retained:>9.1}%");
        }
    }
    Ok(())
}
