//! `ecnp seam eval`: the seam between anyone's two TorchScript modules.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand};
use ecnp_core::NoiseKind;
use ecnp_vision::compute::{Compute, DeviceChoice};
use ecnp_vision::seam_eval::{self, DataChoice, GuardKind, Metric, SeamEval, SweepSpec};

/// `ecnp seam …`.
#[derive(Subcommand)]
pub enum SeamCommand {
    /// Sweep noise at the seam of two TorchScript modules under each guard; write result files.
    Eval(SeamEvalArgs),
}

/// Flags of `seam eval`.
#[derive(Args)]
pub struct SeamEvalArgs {
    /// The upstream module (TorchScript `.pt`).
    #[arg(long)]
    pub upstream: PathBuf,
    /// The downstream module (TorchScript `.pt`), fed the upstream module's outputs.
    #[arg(long)]
    pub downstream: PathBuf,
    /// Inputs and labels: a safetensors file with `inputs` and `labels` tensors (default: CIFAR-10's test images).
    #[arg(long)]
    pub inputs: Option<PathBuf>,
    /// CIFAR-10 location, when no --inputs (default: $ECNP_DATA_DIR, then the user cache).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// With CIFAR-10: the first n test images of each class only.
    #[arg(long)]
    pub test_per_class: Option<usize>,
    /// A calibration (JSON, as this command writes) instead of measuring E0 on the clean upstream outputs.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Run folder: results/<name>.json and .csv, seam/<name>.calibration.json.
    #[arg(long)]
    pub out: PathBuf,
    /// The result's name; also what the noise draws are seeded by (with --seed).
    #[arg(long, default_value = "seam")]
    pub name: String,
    /// Noise kinds, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "gaussian,systematic_bias,dropout,adversarial", value_parser = ecnp_core::closed_set::parser::<NoiseKind>())]
    pub noise: Vec<NoiseKind>,
    /// Noise levels, comma-separated (0, the clean reference, is always measured; default Exp 3's,
    /// valid for every kind: dropout's σ is a probability).
    #[arg(long, value_delimiter = ',', default_value = "0.05,0.1,0.2,0.5")]
    pub sigmas: Vec<f64>,
    /// Seam guards, comma-separated (conservation is the training-free seam, its E0 calibrated).
    #[arg(long, value_delimiter = ',', default_value = "off,conservation,rmsnorm,layernorm", value_parser = ecnp_core::closed_set::parser::<GuardKind>())]
    pub guards: Vec<GuardKind>,
    /// σ scales, comma-separated: raw, and/or snr (σ × the clean upstream outputs' per-dimension RMS).
    #[arg(long, value_delimiter = ',', default_value = "raw,snr")]
    pub scales: Vec<String>,
    /// The score: accuracy (labels are class indices) or mse (labels are targets).
    #[arg(long, default_value = "accuracy", value_parser = ecnp_core::closed_set::parser::<Metric>())]
    pub metric: Metric,
    /// The seed the noise draws derive from.
    #[arg(long, default_value_t = 42)]
    pub seed: u64,
    /// Evaluation batch.
    #[arg(long, default_value_t = 1000)]
    pub batch: i64,
    /// Device (auto: CUDA when libtorch sees a GPU, else the CPU).
    #[arg(long, default_value = "auto", value_parser = ecnp_core::closed_set::parser::<DeviceChoice>())]
    pub device: DeviceChoice,
    /// Intra-op threads (default: all cores).
    #[arg(long)]
    pub threads: Option<i32>,
    /// A sample whose module output holds NaN or ±inf: error (stop, naming the module and how
    /// many), or wrong (count it as a wrong prediction; the count is printed beside each score).
    #[arg(long, default_value = "error")]
    pub non_finite: seam_eval::NonFinite,
}

/// Run `seam …`.
pub fn run(c: SeamCommand) -> Result<()> {
    let SeamCommand::Eval(a) = c;
    let snr_matched = a
        .scales
        .iter()
        .map(|s| match s.as_str() {
            "raw" => Ok(false),
            "snr" => Ok(true),
            other => Err(anyhow::anyhow!(
                "--scales: unknown scale '{other}' (expected raw or snr)"
            )),
        })
        .collect::<Result<Vec<bool>>>()?;
    let (device, threads) = Compute {
        device: a.device,
        threads: a.threads,
    }
    .setup()?;
    let data = match a.inputs {
        Some(p) => DataChoice::Safetensors(p),
        None => DataChoice::Cifar {
            dir: a.data_dir,
            test_per_class: a.test_per_class,
        },
    };
    let spec = SweepSpec {
        name: a.name,
        noise: a.noise,
        sigmas: a.sigmas,
        guards: a.guards,
        snr_matched,
        metric: a.metric,
        batch: a.batch,
        seed: a.seed,
        non_finite: a.non_finite,
    };
    let req = SeamEval {
        upstream: a.upstream,
        downstream: a.downstream,
        data,
        calibration: a.calibration,
        out: a.out,
        spec,
    };
    let outcome = seam_eval::evaluate(&req, device, threads)?;
    for t in ecnp_report::tables::tables_for(&outcome.result) {
        println!("{}", t.to_text());
    }
    // Retained is relative to each guard's own clean score, which a training-free guard can move:
    // both belong side by side.
    let mut clean = vec![];
    for r in outcome
        .result
        .rows
        .iter()
        .filter(|r| r.level == 0.0 && !r.snr_matched)
    {
        let line = format!("{} {:.4}", r.condition, r.clean_accuracy);
        if !clean.contains(&line) {
            clean.push(line);
        }
    }
    println!(
        "clean {} per guard: {}",
        req.spec.metric.name(),
        clean.join(", ")
    );
    let c = &outcome.calibration;
    let sig = |x: f64| ecnp_report::table::significant(x, 6);
    println!(
        "calibration: E0 = {} (per-sample energy sd {}, {} samples)",
        sig(c.mean_energy),
        sig(c.energy_std),
        c.samples
    );
    println!(
        "throughput: sweep {:.0} samples/s (noise, guard, downstream per cell, the upstream outputs reused); plain forward of both modules {:.0} samples/s",
        outcome.sweep_samples_per_second, outcome.plain_samples_per_second
    );
    println!(
        "results written to {}",
        ecnp_core::RunDir::new(&req.out).results().display()
    );
    Ok(())
}
