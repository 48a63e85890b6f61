//! What `ecnp bench` measures: throughput of the depth-2 pipeline — training img/s at batch 256
//! (Adam, the baseline condition; ecnp's Adam, as training uses), the same through a whole epoch
//! of the training loop (shuffling, batching, the per-epoch monitor included), and evaluation
//! img/s at batch 1000 — on random CIFAR-shaped data, so it needs no data set.
//! `bench/reference_pytorch.py` measures the same model and step in PyTorch; `make bench` runs
//! both, alternating, and prints the ratio.
//!
//! Beside them, the limit: the machine's dense-GEMM rate at the same thread count (libtorch's
//! matmul of two 1024 × 1024 matrices, the best of its timed repeats), and each training step's
//! achieved rate from the model's counted FLOPs ([`Arch::train_flops_per_image`]) as a fraction of
//! it, for the depth-2 pipeline and for Exp 4's ResNet-18 at width ×0.25 (batch 256, BatchNorm).
//! [`levers`] measures each lever of [`crate::levers`] alone against the step training runs. The
//! sweep of `--jobs` against threads is the harness's (it runs `reproduce`).

use std::time::Instant;

use tch::{Device, Kind, Tensor, nn};

use crate::error::VisionError;
use crate::model::{
    Arch, BoundaryNet, Condition, InitScheme, MemoryFormat, Norm, PipelineConfig, ResnetConfig,
};
use crate::optim::Adam;
use crate::train;

pub mod levers;

/// What one `ecnp bench` run measured.
#[derive(Clone, Debug, PartialEq)]
pub struct Throughput {
    /// The CPU model (timings are bound to it: docs/timings.md).
    pub cpu: String,
    /// Threads libtorch computed on.
    pub threads: i32,
    /// The device.
    pub device: Device,
    /// Transparent huge pages as the kernel reports them.
    pub huge_pages: String,
    /// The memory format both models computed in.
    pub format: MemoryFormat,
    /// Timed training steps and evaluation batches.
    pub train_steps: usize,
    /// Timed evaluation batches.
    pub eval_batches: usize,
    /// Training images per second (batch 256).
    pub train_ips: f64,
    /// Images per second through one epoch of the training loop.
    pub epoch_ips: f64,
    /// Evaluation images per second (batch 1000).
    pub eval_ips: f64,
    /// A step's median parts, ms: forward and loss, backward, Adam.
    pub step_ms: [f64; 3],
    /// The dense-GEMM rate, GFLOP/s.
    pub gemm_gflops: f64,
    /// The pipeline's training step, GFLOP/s, and its MFLOP per image.
    pub pipeline: (f64, f64),
    /// Exp 4's ResNet-18 ×0.25 training step: img/s, GFLOP/s and MFLOP per image (None when left out).
    pub resnet: Option<(f64, f64, f64)>,
}

/// Measure on `device` at `threads` (already set): `train_steps` timed training steps,
/// `eval_batches` timed evaluation batches, `resnet_steps` ResNet steps (0 leaves it out), both
/// models computing in `format`.
pub fn measure(
    device: Device,
    threads: i32,
    format: MemoryFormat,
    train_steps: usize,
    eval_batches: usize,
    resnet_steps: usize,
) -> Result<Throughput, VisionError> {
    // Seeded draws, under the global generator's lock only while drawing (the epoch bench below
    // initialises a model of its own).
    let (pipeline, resnet_arch) = (Arch::Pipeline(pipeline_config(format)), resnet(format));
    let rng = crate::model::init::seed_global_generator(0);
    let vs = nn::VarStore::new(device);
    let net = pipeline.init(&vs.root(), InitScheme::Pytorch);
    let x = Tensor::randn([256, 3, 32, 32], (Kind::Float, device));
    let y = Tensor::randint(10, [256], (Kind::Int64, device));
    let xe = Tensor::randn([1000, 3, 32, 32], (Kind::Float, device));
    drop(rng);
    let train_ips = step_throughput(net.as_ref(), &vs, &x, &y, 5, train_steps)?;
    let eval_once = || {
        let _g = tch::no_grad_guard();
        net.forward(&xe, &Condition::Baseline, false)
            .map(|o| o.logits.sum(Kind::Float).double_value(&[]))
    };
    eval_once()?;
    let t0 = Instant::now();
    for _ in 0..eval_batches {
        eval_once()?;
    }
    let eval_ips = (eval_batches * 1000) as f64 / t0.elapsed().as_secs_f64();
    let epoch_ips = epoch_throughput(device, pipeline, train_steps)?;
    let step_ms = levers::step_split(device, pipeline_config(format), &x, &y, train_steps)?;
    let gemm_gflops = gemm_gflops(device);
    let mflop = |a: Arch| a.train_flops_per_image() as f64 / 1e6;
    let resnet = match resnet_steps {
        0 => None,
        steps => {
            let ips = resnet_throughput(device, resnet_arch, steps)?;
            Some((ips, ips * mflop(resnet_arch) / 1e3, mflop(resnet_arch)))
        }
    };
    Ok(Throughput {
        cpu: ecnp_core::machine::cpu(),
        threads,
        device,
        huge_pages: crate::compute::huge_pages(),
        format,
        train_steps,
        eval_batches,
        train_ips,
        epoch_ips,
        eval_ips,
        step_ms,
        gemm_gflops,
        pipeline: (train_ips * mflop(pipeline) / 1e3, mflop(pipeline)),
        resnet,
    })
}

impl Throughput {
    /// One JSON object (a measurement left out is null).
    pub fn json(&self) -> String {
        let number = |x: Option<f64>| x.map_or("null".into(), |x| format!("{x:.2}"));
        let [forward, backward, optimiser] = self.step_ms;
        format!(
            "{{\"impl\": \"ecnp (tch)\", \"cpu\": {}, \"threads\": {}, \"device\": \"{:?}\", \"huge_pages\": \"{}\", \"memory_format\": \"{}\", \"train_img_per_s\": {:.1}, \"epoch_img_per_s\": {:.1}, \"eval_img_per_s\": {:.1}, \"gemm_gflops\": {:.2}, \"train_gflops\": {:.2}, \"resnet_train_img_per_s\": {}, \"resnet_train_gflops\": {}, \"step_ms\": {{\"forward\": {forward:.2}, \"backward\": {backward:.2}, \"optimiser\": {optimiser:.2}}}}}",
            serde_json::Value::from(self.cpu.as_str()),
            self.threads,
            self.device,
            self.huge_pages,
            self.format,
            self.train_ips,
            self.epoch_ips,
            self.eval_ips,
            self.gemm_gflops,
            self.pipeline.0,
            number(self.resnet.map(|r| r.0)),
            number(self.resnet.map(|r| r.1))
        )
    }

    /// The lines a person reads.
    pub fn text(&self) -> String {
        let [forward, backward, optimiser] = self.step_ms;
        let (gemm, (gflops, mflop)) = (self.gemm_gflops, self.pipeline);
        let mut s = format!(
            "ecnp (tch) depth-2 pipeline on {:?} ({}), {} threads, huge pages {}, memory format {}\n",
            self.device, self.cpu, self.threads, self.huge_pages, self.format
        );
        s += &format!(
            "  train  batch 256:  {:8.1} img/s  ({} steps)\n",
            self.train_ips, self.train_steps
        );
        s += &format!(
            "  epoch  batch 256:  {:8.1} img/s  (the training loop, {} steps; {:.1}% of the step)\n",
            self.epoch_ips,
            self.train_steps,
            100.0 * self.epoch_ips / self.train_ips
        );
        s += &format!(
            "  eval   batch 1000: {:8.1} img/s  ({} batches)\n",
            self.eval_ips, self.eval_batches
        );
        s += &format!(
            "  a step's parts (medians): forward + loss {forward:.1} ms, backward {backward:.1} ms, Adam {optimiser:.2} ms\n"
        );
        s += &format!(
            "the limit: dense GEMM (1024 × 1024 matmul) {gemm:.1} GFLOP/s on {} threads\n",
            self.threads
        );
        s += &format!(
            "  pipeline train step: {gflops:6.2} GFLOP/s = {:.1}% of it ({mflop:.1} MFLOP per image)",
            100.0 * gflops / gemm
        );
        if let Some((ips, gflops, mflop)) = self.resnet {
            s += &format!(
                "\n  ResNet-18 ×0.25 train step (batch 256, BN): {ips:.1} img/s, {gflops:6.2} GFLOP/s = {:.1}% of it ({mflop:.1} MFLOP per image)",
                100.0 * gflops / gemm
            );
        }
        s
    }
}

/// The benched pipeline's settings, computing in `format` (also the levers' copies, [`levers`]).
pub const fn pipeline_config(format: MemoryFormat) -> PipelineConfig {
    PipelineConfig {
        memory_format: format,
        ..PipelineConfig::plain(2, 64)
    }
}

/// Exp 4's ResNet-18 as this machine trains it at the paper's protocol, computing in `format`.
pub const fn resnet(format: MemoryFormat) -> Arch {
    Arch::Resnet18(ResnetConfig {
        memory_format: format,
        ..ResnetConfig::new(Norm::Bn, 0.25)
    })
}

/// The machine's dense-GEMM rate at the current thread count, GFLOP/s: the best of 10 timed
/// 1024 × 1024 × 1024 matmuls (2·1024³ FLOPs each) after 3 untimed ones. The best, not the median:
/// it is the ceiling a step is compared with.
pub fn gemm_gflops(device: tch::Device) -> f64 {
    let n = 1024;
    let rng = crate::model::init::lock_global_generator();
    let (a, b) = (
        Tensor::randn([n, n], (Kind::Float, device)),
        Tensor::randn([n, n], (Kind::Float, device)),
    );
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
pub fn resnet_throughput(
    device: tch::Device,
    arch: Arch,
    steps: usize,
) -> Result<f64, VisionError> {
    let rng = crate::model::init::seed_global_generator(0);
    let vs = nn::VarStore::new(device);
    let net = arch.init(&vs.root(), InitScheme::Pytorch);
    let x = Tensor::randn([256, 3, 32, 32], (Kind::Float, device));
    let y = Tensor::randint(10, [256], (Kind::Int64, device));
    drop(rng);
    step_throughput(net.as_ref(), &vs, &x, &y, 2, steps)
}

/// Images per second of `net`'s training step on the batch `x`, `y` (the baseline condition,
/// ecnp's Adam over `vs`, as training uses): `steps` timed steps after `warm` untimed ones.
pub fn step_throughput(
    net: &dyn BoundaryNet,
    vs: &nn::VarStore,
    x: &Tensor,
    y: &Tensor,
    warm: usize,
    steps: usize,
) -> Result<f64, VisionError> {
    let mut opt = Adam::new(vs, 1e-3);
    let mut step = || -> Result<(), VisionError> {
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
pub fn epoch_throughput(device: tch::Device, arch: Arch, steps: usize) -> Result<f64, VisionError> {
    let n = (steps * 256) as i64;
    let rng = crate::model::init::lock_global_generator();
    let images = Tensor::randn([n, 3, 32, 32], (Kind::Float, device));
    let labels = Tensor::randint(10, [n], (Kind::Int64, device));
    drop(rng);
    let monitor = (
        images.narrow(0, 0, 1000.min(n)),
        labels.narrow(0, 0, 1000.min(n)),
    );
    let config = train::TrainConfig {
        arch,
        init: InitScheme::Pytorch,
        condition: Condition::Baseline,
        seed: 0,
        epochs: 1,
        batch_size: 256,
        lr: 1e-3,
        schedule: train::Schedule::CosinePerEpoch,
        grad_clip: None,
        weight_decay: 0.0,
        warmup_epochs: 0,
        augment: false,
        train_per_class: None,
        data_fingerprint: "bench".into(),
        start_from: None,
    };
    let data = train::TrainData {
        images: &images,
        labels: &labels,
    };
    let mon = train::TrainData {
        images: &monitor.0,
        labels: &monitor.1,
    };
    let mut seconds = 0.0;
    for _ in 0..2 {
        // The second run is timed: the first warms the allocator and the kernels.
        let t = train::train(
            &config,
            &data,
            &mon,
            device,
            train::Start::Init,
            &mut train::Quiet,
        )?;
        seconds = t.epochs[0].seconds;
    }
    Ok(n as f64 / seconds)
}
