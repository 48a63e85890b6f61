//! `ecnp bench`: throughput of the depth-2 pipeline — training img/s at batch 256 (Adam, the
//! baseline condition; ecnp's Adam, as training uses), the same through a whole epoch of the
//! training loop (shuffling, batching, the per-epoch monitor included), and evaluation img/s at
//! batch 1000 — on random CIFAR-shaped data, so it needs no data set.
//! `bench/reference_pytorch.py` measures the same model and step in PyTorch; `make bench` runs
//! both, alternating, and prints the ratio.
//!
//! Beside them, the limit: the machine's dense-GEMM rate at the same thread count (libtorch's
//! matmul of two 1024 × 1024 matrices, the best of its timed repeats), and each training step's
//! achieved rate from the model's counted FLOPs ([`Arch::train_flops_per_image`]) as a fraction of
//! it, for the depth-2 pipeline and for Exp 4's ResNet-18 at width ×0.25 (batch 256, BatchNorm).
//!
//! `ecnp bench --sweep` measures what `--jobs` is for: models per hour of a small sweep (Exp 1's
//! three conditions × two seeds, 1 epoch on 5,000 images) run by `reproduce` with one job of all
//! the cores and with one job per core, each in a fresh folder.

use std::time::Instant;

use anyhow::Result;
use clap::Args;
use ecnp_vision::model::{Arch, BoundaryNet, Condition, InitScheme, Norm, PipelineConfig, ResnetConfig};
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
    /// Timed ResNet-18 training steps (after warm-up; 0 leaves it out).
    #[arg(long, default_value_t = 5)]
    pub resnet_steps: usize,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Instead: models per hour of a small sweep with one job and with one job per core.
    #[arg(long)]
    pub sweep: bool,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Run `bench`.
pub fn run(a: BenchArgs) -> Result<()> {
    if a.sweep {
        return sweep(&a);
    }
    let (device, threads) = a.run.setup()?;
    // Seeded draws, under the global generator's lock only while drawing (the epoch bench below
    // initialises a model of its own).
    let rng = ecnp_vision::model::init::seed_global_generator(0);
    let vs = nn::VarStore::new(device);
    let net = PIPELINE.init(&vs.root(), InitScheme::Pytorch);
    let x = Tensor::randn([256, 3, 32, 32], (Kind::Float, device));
    let y = Tensor::randint(10, [256], (Kind::Int64, device));
    let xe = Tensor::randn([1000, 3, 32, 32], (Kind::Float, device));
    drop(rng);
    let cond = Condition::Baseline;
    let train_ips = step_throughput(net.as_ref(), &vs, &x, &y, 5, a.train_steps)?;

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
    let epoch_ips = epoch_throughput(device, a.train_steps)?;
    let gemm = gemm_gflops(device);
    let pipeline_gflops = train_ips * PIPELINE.train_flops_per_image() as f64 / 1e9;
    // (images/s, GFLOP/s) of the ResNet step, unless `--resnet-steps 0` leaves it out.
    let resnet = match a.resnet_steps {
        0 => None,
        steps => Some(resnet_throughput(device, steps)?),
    }
    .map(|ips: f64| (ips, ips * RESNET.train_flops_per_image() as f64 / 1e9));
    let huge = ecnp_vision::compute::huge_pages();
    // A measurement left out is null in the JSON.
    let json_number = |x: Option<f64>| x.map_or("null".into(), |x| format!("{x:.2}"));
    if a.json {
        println!(
            "{{\"impl\": \"ecnp (tch)\", \"threads\": {threads}, \"device\": \"{device:?}\", \"huge_pages\": \"{huge}\", \"train_img_per_s\": {train_ips:.1}, \"epoch_img_per_s\": {epoch_ips:.1}, \"eval_img_per_s\": {eval_ips:.1}, \"gemm_gflops\": {gemm:.2}, \"train_gflops\": {pipeline_gflops:.2}, \"resnet_train_img_per_s\": {}, \"resnet_train_gflops\": {}}}",
            json_number(resnet.map(|r| r.0)),
            json_number(resnet.map(|r| r.1))
        );
    } else {
        println!("ecnp (tch) depth-2 pipeline on {device:?}, {threads} threads, huge pages {huge}");
        println!("  train  batch 256:  {train_ips:8.1} img/s  ({} steps)", a.train_steps);
        println!("  epoch  batch 256:  {epoch_ips:8.1} img/s  (the training loop, {} steps; {:.1}% of the step)", a.train_steps, 100.0 * epoch_ips / train_ips);
        println!("  eval   batch 1000: {eval_ips:8.1} img/s  ({} batches)", a.eval_batches);
        println!("the limit: dense GEMM (1024 × 1024 matmul) {gemm:.1} GFLOP/s on {threads} threads");
        println!(
            "  pipeline train step: {pipeline_gflops:6.2} GFLOP/s = {:.1}% of it ({:.1} MFLOP per image)",
            100.0 * pipeline_gflops / gemm,
            PIPELINE.train_flops_per_image() as f64 / 1e6
        );
        if let Some((resnet_ips, resnet_gflops)) = resnet {
            println!(
                "  ResNet-18 ×0.25 train step (batch 256, BN): {resnet_ips:.1} img/s, {resnet_gflops:6.2} GFLOP/s = {:.1}% of it ({:.1} MFLOP per image)",
                100.0 * resnet_gflops / gemm,
                RESNET.train_flops_per_image() as f64 / 1e6
            );
        }
    }
    Ok(())
}

/// The benched pipeline.
const PIPELINE: Arch = Arch::Pipeline(PipelineConfig { depth: 2, d: 64, gate_hidden: None });
/// Exp 4's ResNet-18 as this machine trains it at the paper's protocol.
const RESNET: Arch = Arch::Resnet18(ResnetConfig { norm: Norm::Bn, width: 0.25 });

/// The machine's dense-GEMM rate at the current thread count, GFLOP/s: the best of 10 timed
/// 1024 × 1024 × 1024 matmuls (2·1024³ FLOPs each) after 3 untimed ones. The best, not the median:
/// it is the ceiling a step is compared with.
fn gemm_gflops(device: tch::Device) -> f64 {
    let n = 1024;
    let rng = ecnp_vision::model::init::lock_global_generator();
    let (a, b) = (Tensor::randn([n, n], (Kind::Float, device)), Tensor::randn([n, n], (Kind::Float, device)));
    drop(rng);
    let once = || {
        let t = Instant::now();
        // Reading one element forces the product on a lazy (CUDA) device.
        let _ = a.matmul(&b).double_value(&[0, 0]);
        t.elapsed().as_secs_f64()
    };
    for _ in 0..3 {
        once();
    }
    let best = (0..10).map(|_| once()).fold(f64::INFINITY, f64::min);
    2.0 * (n as f64).powi(3) / best / 1e9
}

/// Images per second of Exp 4's ResNet-18 ×0.25 training step (batch 256, baseline, ecnp's Adam),
/// over `steps` timed steps after 2 untimed ones.
fn resnet_throughput(device: tch::Device, steps: usize) -> Result<f64> {
    let rng = ecnp_vision::model::init::seed_global_generator(0);
    let vs = nn::VarStore::new(device);
    let net = RESNET.init(&vs.root(), InitScheme::Pytorch);
    let x = Tensor::randn([256, 3, 32, 32], (Kind::Float, device));
    let y = Tensor::randint(10, [256], (Kind::Int64, device));
    drop(rng);
    step_throughput(net.as_ref(), &vs, &x, &y, 2, steps)
}

/// Images per second of `net`'s training step on the batch `x`, `y` (the baseline condition,
/// ecnp's Adam over `vs`, as training uses): `steps` timed steps after `warm` untimed ones.
fn step_throughput(net: &dyn BoundaryNet, vs: &nn::VarStore, x: &Tensor, y: &Tensor, warm: usize, steps: usize) -> Result<f64> {
    let mut opt = Adam::new(vs, 1e-3);
    let mut step = || -> Result<()> {
        let (loss, _) = train::loss(net, &Condition::Baseline, x, y)?;
        opt.zero_grad();
        loss.backward();
        opt.step();
        Ok(())
    };
    for _ in 0..warm {
        step()?;
    }
    let t0 = Instant::now();
    for _ in 0..steps {
        step()?;
    }
    Ok((steps as i64 * x.size()[0]) as f64 / t0.elapsed().as_secs_f64())
}

/// Images per second of one epoch of `train::train` over `steps` batches of 256 random images
/// (shuffling, batching, loss and Adam, the end-of-epoch monitor on 1,000 images), after a warm-up.
fn epoch_throughput(device: tch::Device, steps: usize) -> Result<f64> {
    let n = (steps * 256) as i64;
    let rng = ecnp_vision::model::init::lock_global_generator();
    let images = Tensor::randn([n, 3, 32, 32], (Kind::Float, device));
    let labels = Tensor::randint(10, [n], (Kind::Int64, device));
    drop(rng);
    let monitor = (images.narrow(0, 0, 1000.min(n)), labels.narrow(0, 0, 1000.min(n)));
    let config = train::TrainConfig {
        arch: PIPELINE,
        init: InitScheme::Pytorch,
        condition: Condition::Baseline,
        seed: 0,
        epochs: 1,
        batch_size: 256,
        lr: 1e-3,
        schedule: train::Schedule::CosinePerEpoch,
        grad_clip: None,
        augment: false,
        train_per_class: None,
        data_fingerprint: "bench".into(),
        start_from: None,
    };
    let data = train::TrainData { images: &images, labels: &labels };
    let mon = train::TrainData { images: &monitor.0, labels: &monitor.1 };
    let mut seconds = 0.0;
    for _ in 0..2 {
        // The second run is timed: the first warms the allocator and the kernels.
        let t = train::train(&config, &data, &mon, device, train::Start::Init, &mut train::Quiet)?;
        seconds = t.epochs[0].seconds;
    }
    Ok(n as f64 / seconds)
}

/// `--sweep`: models per hour with `--jobs 1 --threads <cores>` and `--jobs <cores> --threads 1`.
fn sweep(a: &BenchArgs) -> Result<()> {
    let cores = ecnp_core::machine::cores();
    let exe = std::env::current_exe()?;
    let tmp = std::env::temp_dir().join(format!("ecnp-bench-sweep-{}", std::process::id()));
    let experiments = tmp.join("experiments");
    std::fs::create_dir_all(&experiments)?;
    // Exp 1's file with a smoke preset of 1 epoch on 500 images per class.
    let exp1 = ecnp_core::registry::find("exp1")?.builtin.ok_or_else(|| anyhow::anyhow!("no built-in exp1"))?;
    let exp1 = exp1.replace("[presets.smoke]\nepochs = 1\ntrain_per_class = 20", "[presets.smoke]\nepochs = 1\ntrain_per_class = 500");
    anyhow::ensure!(exp1.contains("train_per_class = 500"), "exp1's smoke preset changed: update the sweep bench");
    std::fs::write(experiments.join("exp1.toml"), exp1)?;
    let mut rows = vec![];
    for (jobs, threads) in [(1, cores), (cores, 1)] {
        let out = tmp.join(format!("jobs{jobs}"));
        let mut cmd = std::process::Command::new(&exe);
        cmd.args(["reproduce", "exp1", "--preset", "smoke", "--seeds", "1,2", "--device", "cpu"])
            .args(["--jobs", &jobs.to_string(), "--threads", &threads.to_string(), "--out"])
            .arg(&out)
            .arg("--experiments-dir")
            .arg(&experiments);
        if let Some(d) = &a.run.data_dir {
            cmd.arg("--data-dir").arg(d);
        }
        let t0 = Instant::now();
        let o = cmd.output()?;
        let seconds = t0.elapsed().as_secs_f64();
        anyhow::ensure!(o.status.success(), "the sweep with --jobs {jobs} failed:\n{}", String::from_utf8_lossy(&o.stderr));
        let models = std::fs::read_dir(ecnp_core::RunDir::new(&out).models())?
            .filter(|e| e.as_ref().is_ok_and(|e| !e.file_name().to_string_lossy().starts_with('.')))
            .count();
        rows.push((jobs, threads, models, seconds, models as f64 * 3600.0 / seconds));
    }
    let _ = std::fs::remove_dir_all(&tmp);
    if a.json {
        let items: Vec<String> = rows
            .iter()
            .map(|(j, t, m, s, h)| format!("{{\"jobs\": {j}, \"threads\": {t}, \"models\": {m}, \"seconds\": {s:.1}, \"models_per_hour\": {h:.1}}}"))
            .collect();
        println!("{{\"cores\": {cores}, \"sweep\": [{}]}}", items.join(", "));
    } else {
        println!("sweep: exp1's 3 conditions × 2 seeds, 1 epoch on 5,000 images, from a fresh folder, {cores} cores");
        for (j, t, m, s, h) in &rows {
            println!("  --jobs {j} --threads {t}: {m} models in {s:.1} s = {h:.0} models/h");
        }
        println!("  speed-up of one job per core: {:.2}x", rows[1].4 / rows[0].4);
    }
    Ok(())
}
