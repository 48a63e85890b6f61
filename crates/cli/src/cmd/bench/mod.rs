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
//! `ecnp bench --levers` measures each lever of [`ecnp_vision::levers`] alone against the step
//! training runs, in alternating pairs, and splits a step into its parts ([`levers`]).
//!
//! `ecnp bench --sweep` measures what `--jobs` is for: paper-preset models per hour in steady
//! state (Exp 1's model on all 50,000 images, its epochs after the first) run by `reproduce` with
//! one job of all the cores and with one job per core, each in a fresh folder.

use std::time::Instant;

use anyhow::Result;
use clap::Args;
use ecnp_vision::model::{Arch, BoundaryNet, Condition, InitScheme, MemoryFormat, Norm, PipelineConfig, ResnetConfig};
use ecnp_vision::optim::Adam;
use ecnp_vision::train;
use tch::{Kind, Tensor, nn};

use super::common::RunArgs;

mod levers;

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
    /// contiguous (every model's unless its experiment sets it) or channels_last.
    #[arg(long, default_value = "contiguous")]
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
    if a.sweep {
        // The sweep sets its own threads (one job of every core, then one job per core): a
        // --threads it would not use is refused rather than ignored.
        anyhow::ensure!(
            a.run.threads.is_none(),
            "--threads {}: --sweep compares one job of all the cores with one job per core, and sets the threads itself; leave --threads out",
            a.run.threads.unwrap_or_default()
        );
        return sweep(&a);
    }
    let (device, threads) = a.run.setup()?;
    if a.levers {
        return levers::run(device, threads, a.pairs, a.train_steps, a.eval_batches, a.json);
    }
    // Seeded draws, under the global generator's lock only while drawing (the epoch bench below
    // initialises a model of its own).
    let format = a.memory_format;
    let (pipeline, resnet_arch) = (Arch::Pipeline(pipeline_config(format)), resnet(format));
    let rng = ecnp_vision::model::init::seed_global_generator(0);
    let vs = nn::VarStore::new(device);
    let net = pipeline.init(&vs.root(), InitScheme::Pytorch);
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
    let epoch_ips = epoch_throughput(device, pipeline, a.train_steps)?;
    let [forward_ms, backward_ms, optimiser_ms] = levers::step_split(device, pipeline_config(format), &x, &y, a.train_steps)?;
    let gemm = gemm_gflops(device);
    let pipeline_gflops = train_ips * pipeline.train_flops_per_image() as f64 / 1e9;
    // (images/s, GFLOP/s) of the ResNet step, unless `--resnet-steps 0` leaves it out.
    let resnet = match a.resnet_steps {
        0 => None,
        steps => Some(resnet_throughput(device, resnet_arch, steps)?),
    }
    .map(|ips: f64| (ips, ips * resnet_arch.train_flops_per_image() as f64 / 1e9));
    let huge = ecnp_vision::compute::huge_pages();
    // Timings are bound to the CPU model (docs/timings.md): every record names it.
    let cpu = ecnp_core::machine::cpu();
    // A measurement left out is null in the JSON.
    let json_number = |x: Option<f64>| x.map_or("null".into(), |x| format!("{x:.2}"));
    if a.json {
        println!(
            "{{\"impl\": \"ecnp (tch)\", \"cpu\": {}, \"threads\": {threads}, \"device\": \"{device:?}\", \"huge_pages\": \"{huge}\", \"memory_format\": \"{format}\", \"train_img_per_s\": {train_ips:.1}, \"epoch_img_per_s\": {epoch_ips:.1}, \"eval_img_per_s\": {eval_ips:.1}, \"gemm_gflops\": {gemm:.2}, \"train_gflops\": {pipeline_gflops:.2}, \"resnet_train_img_per_s\": {}, \"resnet_train_gflops\": {}, \"step_ms\": {{\"forward\": {forward_ms:.2}, \"backward\": {backward_ms:.2}, \"optimiser\": {optimiser_ms:.2}}}}}",
            serde_json::Value::from(cpu.as_str()),
            json_number(resnet.map(|r| r.0)),
            json_number(resnet.map(|r| r.1))
        );
    } else {
        println!("ecnp (tch) depth-2 pipeline on {device:?} ({cpu}), {threads} threads, huge pages {huge}, memory format {format}");
        println!("  train  batch 256:  {train_ips:8.1} img/s  ({} steps)", a.train_steps);
        println!("  epoch  batch 256:  {epoch_ips:8.1} img/s  (the training loop, {} steps; {:.1}% of the step)", a.train_steps, 100.0 * epoch_ips / train_ips);
        println!("  eval   batch 1000: {eval_ips:8.1} img/s  ({} batches)", a.eval_batches);
        println!("  a step's parts (medians): forward + loss {forward_ms:.1} ms, backward {backward_ms:.1} ms, Adam {optimiser_ms:.2} ms");
        println!("the limit: dense GEMM (1024 × 1024 matmul) {gemm:.1} GFLOP/s on {threads} threads");
        println!(
            "  pipeline train step: {pipeline_gflops:6.2} GFLOP/s = {:.1}% of it ({:.1} MFLOP per image)",
            100.0 * pipeline_gflops / gemm,
            pipeline.train_flops_per_image() as f64 / 1e6
        );
        if let Some((resnet_ips, resnet_gflops)) = resnet {
            println!(
                "  ResNet-18 ×0.25 train step (batch 256, BN): {resnet_ips:.1} img/s, {resnet_gflops:6.2} GFLOP/s = {:.1}% of it ({:.1} MFLOP per image)",
                100.0 * resnet_gflops / gemm,
                resnet_arch.train_flops_per_image() as f64 / 1e6
            );
        }
    }
    Ok(())
}

/// The benched pipeline's settings, computing in `format` (also the levers' copies, [`levers`]).
const fn pipeline_config(format: MemoryFormat) -> PipelineConfig {
    PipelineConfig { memory_format: format, ..PipelineConfig::plain(2, 64) }
}

/// Exp 4's ResNet-18 as this machine trains it at the paper's protocol, computing in `format`.
const fn resnet(format: MemoryFormat) -> Arch {
    Arch::Resnet18(ResnetConfig { memory_format: format, ..ResnetConfig::new(Norm::Bn, 0.25) })
}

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
fn resnet_throughput(device: tch::Device, arch: Arch, steps: usize) -> Result<f64> {
    let rng = ecnp_vision::model::init::seed_global_generator(0);
    let vs = nn::VarStore::new(device);
    let net = arch.init(&vs.root(), InitScheme::Pytorch);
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
fn epoch_throughput(device: tch::Device, arch: Arch, steps: usize) -> Result<f64> {
    let n = (steps * 256) as i64;
    let rng = ecnp_vision::model::init::lock_global_generator();
    let images = Tensor::randn([n, 3, 32, 32], (Kind::Float, device));
    let labels = Tensor::randint(10, [n], (Kind::Int64, device));
    drop(rng);
    let monitor = (images.narrow(0, 0, 1000.min(n)), labels.narrow(0, 0, 1000.min(n)));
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

/// The paper preset's epochs for Exp 1's model: a steady-state epoch's seconds × this is one
/// model's training time.
const PAPER_EPOCHS: f64 = 30.0;

/// Epochs each sweep model trains: the first carries the worker's start (data, allocator,
/// kernels), the rest are the steady state.
const SWEEP_EPOCHS: usize = 2;

/// One configuration of the sweep bench, measured.
struct SweepRow {
    jobs: usize,
    threads: usize,
    models: usize,
    /// Wall-clock seconds of the whole `reproduce`, start-up and evaluation included.
    seconds: f64,
    /// Median seconds of a steady-state epoch (every epoch after each model's first).
    steady_epoch: f64,
}

impl SweepRow {
    /// Paper-preset models an hour in steady state: `jobs` models at once, each taking 30
    /// steady epochs.
    fn steady_models_per_hour(&self) -> f64 {
        self.jobs as f64 * 3600.0 / (PAPER_EPOCHS * self.steady_epoch)
    }

    /// Models an hour of this short sweep, start-up included.
    fn wall_models_per_hour(&self) -> f64 {
        self.models as f64 * 3600.0 / self.seconds
    }
}

/// Exp 1's experiment file as the sweep bench runs it: the baseline only, its smoke preset made
/// the paper's data for [`SWEEP_EPOCHS`] epochs, and `format` in its [model] table (a keyed
/// setting, so the two formats' models are other models).
fn sweep_experiment(exp1: &str, format: MemoryFormat) -> Result<String> {
    let model_table = match format {
        MemoryFormat::Contiguous => "[model]\n".to_string(),
        format => format!("[model]\nmemory_format = \"{format}\"\n"),
    };
    let edited = exp1
        .replace("conditions = [\"baseline\", \"penalty\", \"conservation\"]", "conditions = [\"baseline\"]")
        .replace("[presets.smoke]\nepochs = 1\ntrain_per_class = 20\n", &format!("[presets.smoke]\nepochs = {SWEEP_EPOCHS}\n"))
        .replacen("[model]\n", &model_table, 1);
    anyhow::ensure!(
        edited.contains("conditions = [\"baseline\"]")
            && edited.contains(&format!("[presets.smoke]\nepochs = {SWEEP_EPOCHS}\ntest_per_class"))
            && edited.contains(&model_table),
        "exp1's conditions, smoke preset or [model] table changed: update the sweep bench"
    );
    Ok(edited)
}

/// `--sweep`: Exp 1's paper-preset model (baseline, two seeds, all 50,000 training images) run by
/// `reproduce` with `--jobs 1 --threads <cores>` and with `--jobs <cores> --threads 1`, each in a
/// fresh folder for two epochs. The steady state, which a 30-epoch sweep spends almost all its
/// time in, is read from the models' own epoch records; the wall clock is printed beside it.
fn sweep(a: &BenchArgs) -> Result<()> {
    let cores = ecnp_core::machine::cores();
    let exe = std::env::current_exe()?;
    let tmp = std::env::temp_dir().join(format!("ecnp-bench-sweep-{}", std::process::id()));
    let experiments = tmp.join("experiments");
    std::fs::create_dir_all(&experiments)?;
    let exp1 = ecnp_core::registry::find("exp1")?.builtin.ok_or_else(|| anyhow::anyhow!("no built-in exp1"))?;
    let edited = sweep_experiment(exp1, a.memory_format)?;
    std::fs::write(experiments.join("exp1.toml"), edited)?;
    let mut rows = vec![];
    for (jobs, threads) in [(1, cores), (cores, 1)] {
        let out = tmp.join(format!("jobs{jobs}"));
        let mut cmd = std::process::Command::new(&exe);
        cmd.args(["reproduce", "exp1", "--preset", "smoke", "--device", "cpu", "--seeds"])
            .arg((1..=cores.max(2)).map(|s| s.to_string()).collect::<Vec<_>>().join(","))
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
        let run = ecnp_core::RunDir::new(&out);
        let (mut models, mut steady) = (0, vec![]);
        for entry in std::fs::read_dir(run.models())? {
            let name = entry?.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') {
                continue;
            }
            let meta = ecnp_vision::checkpoint::load_meta(&run, &name)?;
            models += 1;
            steady.extend(meta.epochs.iter().skip(1).map(|e| e.seconds));
        }
        anyhow::ensure!(!steady.is_empty(), "the sweep with --jobs {jobs} recorded no steady-state epoch");
        steady.sort_by(f64::total_cmp);
        let steady_epoch = steady[steady.len() / 2];
        rows.push(SweepRow { jobs, threads, models, seconds, steady_epoch });
    }
    let _ = std::fs::remove_dir_all(&tmp);
    let ratio = rows[1].steady_models_per_hour() / rows[0].steady_models_per_hour();
    let cpu = ecnp_core::machine::cpu();
    if a.json {
        let items: Vec<String> = rows
            .iter()
            .map(|r| {
                format!(
                    "{{\"jobs\": {}, \"threads\": {}, \"models\": {}, \"seconds\": {:.1}, \"models_per_hour\": {:.1}, \"steady_epoch_seconds\": {:.2}, \"steady_models_per_hour\": {:.2}}}",
                    r.jobs,
                    r.threads,
                    r.models,
                    r.seconds,
                    r.wall_models_per_hour(),
                    r.steady_epoch,
                    r.steady_models_per_hour()
                )
            })
            .collect();
        println!(
            "{{\"cores\": {cores}, \"cpu\": {}, \"memory_format\": \"{}\", \"sweep\": [{}], \"steady_speedup\": {ratio:.3}}}",
            serde_json::Value::from(cpu.as_str()),
            a.memory_format,
            items.join(", ")
        );
    } else {
        println!(
            "sweep: Exp 1's paper-preset model (baseline, 50,000 images, {}), {SWEEP_EPOCHS} epochs per model, from a fresh folder, {cores} cores of {}",
            a.memory_format, cpu
        );
        for r in &rows {
            println!(
                "  --jobs {} --threads {}: steady epoch {:.1} s = {:.2} paper-preset models/h; wall {} models in {:.1} s = {:.1} models/h",
                r.jobs,
                r.threads,
                r.steady_epoch,
                r.steady_models_per_hour(),
                r.models,
                r.seconds,
                r.wall_models_per_hour()
            );
        }
        println!(
            "  steady-state speed-up of one job per core: {ratio:.2}x (wall clock {:.2}x)",
            rows[1].wall_models_per_hour() / rows[0].wall_models_per_hour()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{MemoryFormat, SweepRow, sweep_experiment};
    use ecnp_core::Preset;
    use ecnp_vision::experiment::ExperimentSpec;
    use ecnp_vision::model::{Arch, Condition};

    #[test]
    fn the_sweep_trains_exp1s_paper_data_baseline_in_the_asked_memory_format() {
        let exp1 = ecnp_core::registry::find("exp1").unwrap().builtin.unwrap();
        let paper = ExperimentSpec::from_toml(exp1, "exp1").unwrap().resolve(Preset::Paper, "fp").unwrap().models;
        let paper_baselines: Vec<_> = paper.iter().filter(|j| j.config.condition == Condition::Baseline).collect();
        for format in [MemoryFormat::Contiguous, MemoryFormat::ChannelsLast] {
            let text = sweep_experiment(exp1, format).unwrap();
            let models = ExperimentSpec::from_toml(&text, "sweep").unwrap().resolve(Preset::Smoke, "fp").unwrap().models;
            assert_eq!(models.len(), paper_baselines.len(), "{format}: the baseline models only");
            for (m, p) in models.iter().map(|j| &j.config).zip(paper_baselines.iter().map(|j| &j.config)) {
                assert_eq!(m.condition, Condition::Baseline);
                assert_eq!(m.epochs, super::SWEEP_EPOCHS);
                assert_eq!((m.train_per_class, m.batch_size, m.lr), (p.train_per_class, p.batch_size, p.lr), "{format}: the paper's data and step");
                assert_eq!(m.train_per_class, None, "all 50,000 images");
                let Arch::Pipeline(arch) = m.arch else { panic!("exp1 trains pipelines") };
                assert_eq!(arch.memory_format, format);
            }
        }
    }

    #[test]
    fn steady_models_per_hour_counts_the_jobs_side_by_side_and_30_epochs_a_model() {
        // 2026-12-22's measurement: one 2-thread job at 76.6 s an epoch, two 1-thread jobs at 152.7 s.
        let one = SweepRow { jobs: 1, threads: 2, models: 2, seconds: 312.2, steady_epoch: 76.6 };
        let two = SweepRow { jobs: 2, threads: 1, models: 2, seconds: 296.6, steady_epoch: 152.7 };
        assert!((one.steady_models_per_hour() - 3600.0 / (30.0 * 76.6)).abs() < 1e-12);
        assert!((two.steady_models_per_hour() - 2.0 * 3600.0 / (30.0 * 152.7)).abs() < 1e-12);
        assert!((two.steady_models_per_hour() / one.steady_models_per_hour() - 1.0033).abs() < 1e-4);
        // The wall clock counts every model the short sweep made, start-up included.
        assert!((two.wall_models_per_hour() - 2.0 * 3600.0 / 296.6).abs() < 1e-12);
    }
}
