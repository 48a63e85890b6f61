//! `ecnp bench`: throughput of the depth-2 pipeline — training img/s at batch 256 (Adam, the
//! baseline condition; ecnp's Adam, as training uses) and evaluation img/s at batch 1000 — on random CIFAR-shaped data, so it needs
//! no data set. `bench/reference_pytorch.py` measures the same model and step in PyTorch; `make bench`
//! runs both and prints the ratio.

use std::time::Instant;

use anyhow::Result;
use clap::Args;
use ecnp_vision::model::{Arch, Condition, InitScheme, PipelineConfig};
use ecnp_vision::optim::Adam;
use ecnp_vision::train;
use tch::{Kind, Tensor, nn};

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
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Run `bench`.
pub fn run(a: BenchArgs) -> Result<()> {
    let (device, threads) = a.run.setup()?;
    tch::manual_seed(0);
    let vs = nn::VarStore::new(device);
    let net = Arch::Pipeline(PipelineConfig { depth: 2, d: 64, gate_hidden: None }).init(&vs.root(), InitScheme::Pytorch);
    let mut opt = Adam::new(&vs, 1e-3);
    let cond = Condition::Baseline;
    let x = Tensor::randn([256, 3, 32, 32], (Kind::Float, device));
    let y = Tensor::randint(10, [256], (Kind::Int64, device));
    let step = |opt: &mut Adam| -> Result<()> {
        let (loss, _) = train::loss(net.as_ref(), &cond, &x, &y)?;
        opt.zero_grad();
        loss.backward();
        opt.step();
        Ok(())
    };
    for _ in 0..5 {
        step(&mut opt)?;
    }
    let t0 = Instant::now();
    for _ in 0..a.train_steps {
        step(&mut opt)?;
    }
    let train_ips = (a.train_steps * 256) as f64 / t0.elapsed().as_secs_f64();

    let xe = Tensor::randn([1000, 3, 32, 32], (Kind::Float, device));
    let eval_once = || {
        let _g = tch::no_grad_guard();
        net.forward(&xe, &cond, false).map(|o| o.logits.sum(Kind::Float).double_value(&[]))
    };
    eval_once()?;
    let t0 = Instant::now();
    for _ in 0..a.eval_batches {
        eval_once()?;
    }
    let eval_ips = (a.eval_batches * 1000) as f64 / t0.elapsed().as_secs_f64();
    if a.json {
        println!(
            "{{\"impl\": \"ecnp (tch)\", \"threads\": {threads}, \"device\": \"{device:?}\", \"train_img_per_s\": {train_ips:.1}, \"eval_img_per_s\": {eval_ips:.1}}}"
        );
    } else {
        println!("ecnp (tch) depth-2 pipeline on {device:?}, {threads} threads");
        println!("  train  batch 256:  {train_ips:8.1} img/s  ({} steps)", a.train_steps);
        println!("  eval   batch 1000: {eval_ips:8.1} img/s  ({} batches)", a.eval_batches);
    }
    Ok(())
}
