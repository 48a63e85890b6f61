//! Training: the resolved run configuration, the loss of each condition, and the loop.
//!
//! Adam ([`crate::optim`], PyTorch's), a cosine learning-rate schedule (per epoch by default, as
//! PyTorch's `CosineAnnealingLR` stepped once per epoch with `T_max = epochs`), batches reshuffled
//! every epoch from the run's seed. Training is always clean: noise enters only at evaluation.
//!
//! After every epoch the loop hands a [`Snapshot`] (weights, Adam's state, the augmentation
//! stream's position, the epoch table) to [`TrainHooks::checkpoint`]; a run started again from one
//! goes on bit for bit as if it had never stopped (the shuffle of each epoch is derived from the
//! seed and the epoch alone).

mod config;

pub use config::{Schedule, TrainConfig};
pub(crate) use config::{is_zero, is_zero_epochs};

use crate::data::augment::augment;
use crate::error::VisionError;
use crate::model::{BoundaryNet, Condition, PenaltyReduction};
use crate::ops;
use crate::optim::Adam;
use ecnp_core::rng::{derive_seed, seeded};
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};
use std::time::Instant;
use tch::{Device, Kind, Tensor, nn};

/// One row of the per-epoch table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    /// 1-based epoch.
    pub epoch: usize,
    /// Learning rate used.
    pub lr: f64,
    /// Mean training loss (cross-entropy plus any penalty).
    pub loss: f64,
    /// Training accuracy over the epoch (%).
    pub train_acc: f64,
    /// Clean accuracy on the monitoring test subset (%).
    pub test_acc: f64,
    /// Wall-clock seconds of the epoch's training steps.
    pub seconds: f64,
    /// The CPU the epoch ran on ([`ecnp_core::machine::cpu`]): a run resumed on another machine
    /// says which of its seconds came from which (absent in records written before it was kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu: Option<String>,
}

/// The header of the per-epoch table (fixed columns).
pub const EPOCH_HEADER: &str = "epoch      lr      loss  train_acc  test_acc   seconds";

impl EpochRecord {
    /// The row in [`EPOCH_HEADER`]'s columns.
    pub fn line(&self) -> String {
        format!(
            "{:>5}  {:.1e}  {:>8.4}  {:>8.2}%  {:>7.2}%  {:>8.1}",
            self.epoch, self.lr, self.loss, self.train_acc, self.test_acc, self.seconds
        )
    }
}

/// Training data on the device: normalised images and labels.
pub struct TrainData<'a> {
    /// `[N, 3, 32, 32]`
    pub images: &'a Tensor,
    /// `[N]`
    pub labels: &'a Tensor,
}

/// A trained network with its variables.
pub struct Trained {
    /// The variables (parameters and BN running statistics).
    pub vs: nn::VarStore,
    /// The network.
    pub net: Box<dyn BoundaryNet>,
    /// The per-epoch table.
    pub epochs: Vec<EpochRecord>,
}

/// Build an untrained network for `config` on `device`, initialised from the run's seed.
pub fn init(config: &TrainConfig, device: Device) -> (nn::VarStore, Box<dyn BoundaryNet>) {
    let _rng = crate::model::init::seed_global_generator(
        derive_seed(config.seed, "init") as i64 & i64::MAX,
    );
    let vs = nn::VarStore::new(device);
    let net = config.arch.init(&vs.root(), config.init);
    (vs, net)
}

/// The training loss of a batch: cross-entropy (batch mean) plus, for the penalty condition,
/// `λ·Σ_k E(x_k)`: per-sample energies reduced over the batch by the condition's
/// [`PenaltyReduction`], summed over boundaries.
pub fn loss(
    net: &dyn BoundaryNet,
    condition: &Condition,
    images: &Tensor,
    labels: &Tensor,
) -> Result<(Tensor, Tensor), VisionError> {
    let out = net.forward(images, condition, true)?;
    let mut loss = out.logits.cross_entropy_for_logits(labels);
    if let Some((lambda, reduction)) = condition.penalty() {
        for b in &out.boundaries {
            let e = ops::energy(b);
            let reduced = match reduction {
                PenaltyReduction::BatchMean => e.mean(Kind::Float),
                PenaltyReduction::BatchSum => e.sum(Kind::Float),
            };
            loss += reduced * lambda;
        }
    }
    Ok((loss, out.logits))
}

/// Clean accuracy (%) of `net` on `images`, in evaluation mode, in batches of `batch`.
pub fn accuracy(
    net: &dyn BoundaryNet,
    condition: &Condition,
    images: &Tensor,
    labels: &Tensor,
    batch: i64,
) -> Result<f64, VisionError> {
    let _guard = tch::no_grad_guard();
    let mut correct = 0i64;
    for (x, y) in crate::eval::batches(images, labels, batch) {
        correct += crate::eval::correct(&net.forward(&x, condition, false)?.logits, &y);
    }
    Ok(100.0 * correct as f64 / images.size()[0] as f64)
}

/// Where a run stands after a finished epoch: everything it needs to go on bit for bit.
pub struct Snapshot {
    /// The epoch table so far (its length is the number of epochs done).
    pub epochs: Vec<EpochRecord>,
    /// Every variable of the network (parameters and BatchNorm statistics), by name. In a snapshot
    /// handed to [`TrainHooks::checkpoint`] these (and `adam`) are the live tensors: write or copy
    /// them before returning.
    pub weights: Vec<(String, Tensor)>,
    /// Adam's state ([`Adam::state`]).
    pub adam: Vec<(String, Tensor)>,
    /// How far the augmentation stream has gone (ChaCha's word position).
    pub augment_position: u128,
    /// Seconds spent training so far.
    pub seconds: f64,
}

/// What the loop reports while it runs. Every method has a default that ignores it.
pub trait TrainHooks {
    /// A training step finished (`step` of `steps` in the epoch).
    fn step(&mut self, _step: usize, _steps: usize) {}
    /// An epoch finished, with its row of the table.
    fn epoch(&mut self, _record: &EpochRecord) {}
    /// An epoch before the last finished: keep `snapshot` to resume from. An error stops training.
    fn checkpoint(&mut self, _snapshot: &Snapshot) -> Result<(), VisionError> {
        Ok(())
    }
}

/// Hooks that ignore everything.
pub struct Quiet;

impl TrainHooks for Quiet {}

/// Where a run starts.
pub enum Start {
    /// From the config's own initialisation.
    Init,
    /// From a trained model's weights (every variable, by name; [`TrainConfig::start_from`]), with
    /// a fresh optimizer.
    Weights(Vec<(String, Tensor)>),
    /// From a [`Snapshot`] of the same config, as if the run had never stopped.
    Resume(Snapshot),
}

/// Train `config` on `train` from `start`, reporting to `hooks` (each epoch's row after checking the
/// `monitor` subset). A non-finite loss stops the run with an error naming the epoch and step.
pub fn train(
    config: &TrainConfig,
    train: &TrainData<'_>,
    monitor: &TrainData<'_>,
    device: Device,
    start: Start,
    hooks: &mut dyn TrainHooks,
) -> Result<Trained, VisionError> {
    config.validate()?;
    let (vs, net) = init(config, device);
    let resume = match start {
        Start::Init => None,
        Start::Weights(w) => {
            load_weights(&vs, w).map_err(|e| VisionError::StartFrom {
                parent: config.start_from.clone().unwrap_or_else(|| "?".into()),
                source: Box::new(e),
            })?;
            None
        }
        Start::Resume(s) => Some(s),
    };
    let mut opt = Adam::new(&vs, config.lr).with_weight_decay(config.weight_decay);
    let n = train.images.size()[0] as usize;
    let bs = config.batch_size;
    // A last batch of one sample would break BatchNorm's training statistics: it is dropped.
    let steps = if n % bs == 1 { n / bs } else { n.div_ceil(bs) };
    let mut aug_rng = seeded(derive_seed(config.seed, "augment"));
    let mut records = vec![];
    let mut seconds_before = 0.0;
    if let Some(s) = resume {
        if s.epochs.len() >= config.epochs {
            let why = format!(
                "after {} epochs it cannot resume a run of {}",
                s.epochs.len(),
                config.epochs
            );
            return Err(VisionError::Snapshot {
                part: "snapshot",
                why,
            });
        }
        load_weights(&vs, s.weights)?;
        opt.load_state(s.adam)?;
        if opt.steps() != (s.epochs.len() * steps) as i64 {
            let why = format!(
                "its optimizer took {} steps, {} epochs of {steps} take {}: it is of another run",
                opt.steps(),
                s.epochs.len(),
                s.epochs.len() * steps
            );
            return Err(VisionError::Snapshot {
                part: "snapshot",
                why,
            });
        }
        aug_rng.set_word_pos(s.augment_position);
        records = s.epochs;
        seconds_before = s.seconds;
    }
    let pass = Pass {
        config,
        train,
        net: net.as_ref(),
        device,
        n,
        steps,
    };
    let t_start = Instant::now();
    let cpu = ecnp_core::machine::cpu();
    for epoch in records.len()..config.epochs {
        let t0 = Instant::now();
        let (loss, train_acc, lr) = pass.epoch(epoch, &mut opt, &mut aug_rng, hooks)?;
        let seconds = t0.elapsed().as_secs_f64();
        let test_acc = accuracy(
            net.as_ref(),
            &config.condition,
            monitor.images,
            monitor.labels,
            1000,
        )?;
        let rec = EpochRecord {
            epoch: epoch + 1,
            lr,
            loss,
            train_acc,
            test_acc,
            seconds,
            cpu: Some(cpu.clone()),
        };
        hooks.epoch(&rec);
        records.push(rec);
        if epoch + 1 < config.epochs {
            let mut weights: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
            weights.sort_by(|a, b| a.0.cmp(&b.0));
            hooks.checkpoint(&Snapshot {
                epochs: records.clone(),
                weights,
                adam: opt.state(),
                augment_position: aug_rng.get_word_pos(),
                seconds: seconds_before + t_start.elapsed().as_secs_f64(),
            })?;
        }
    }
    Ok(Trained {
        vs,
        net,
        epochs: records,
    })
}

/// One training run's passes over its data: `steps` batches of `config.batch_size` of the `n`
/// training images an epoch.
struct Pass<'a> {
    config: &'a TrainConfig,
    train: &'a TrainData<'a>,
    net: &'a dyn BoundaryNet,
    device: Device,
    n: usize,
    steps: usize,
}

impl Pass<'_> {
    /// Epoch `epoch` (from 0): the images in its seeded order, each batch augmented from
    /// `aug_rng`'s stream when the config says so, one optimizer step per batch. Returns the mean
    /// training loss, the training accuracy (%) and the learning rate of its last step.
    fn epoch(
        &self,
        epoch: usize,
        opt: &mut Adam,
        aug_rng: &mut ecnp_core::rng::SeededRng,
        hooks: &mut dyn TrainHooks,
    ) -> Result<(f64, f64, f64), VisionError> {
        let (config, n, steps, bs) = (self.config, self.n, self.steps, self.config.batch_size);
        let mut order: Vec<i64> = (0..n as i64).collect();
        order.shuffle(&mut seeded(derive_seed(
            config.seed,
            &format!("shuffle/{epoch}"),
        )));
        let order = Tensor::from_slice(&order).to_device(self.device);
        let (mut loss_sum, mut correct, mut seen) = (0.0, 0i64, 0i64);
        let mut lr = config.lr;
        for step in 0..steps {
            lr = config.lr_at(epoch, step, steps);
            opt.set_lr(lr);
            let len = bs.min(n - step * bs) as i64;
            let idx = order.narrow(0, (step * bs) as i64, len);
            let mut x = self.train.images.index_select(0, &idx);
            if config.augment {
                x = augment(&x, aug_rng);
            }
            let y = self.train.labels.index_select(0, &idx);
            let (l, logits) = loss(self.net, &config.condition, &x, &y)?;
            let lv = l.double_value(&[]);
            if !lv.is_finite() {
                return Err(VisionError::Diverged {
                    loss: lv,
                    epoch: epoch + 1,
                    step: step + 1,
                    arch: config.arch.describe(),
                    condition: config.condition.name().into(),
                });
            }
            opt.zero_grad();
            l.backward();
            if let Some(c) = config.grad_clip {
                opt.clip_grad_norm(c);
            }
            opt.step();
            loss_sum += lv * len as f64;
            correct += tch::no_grad(|| crate::eval::correct(&logits, &y));
            seen += len;
            hooks.step(step + 1, steps);
        }
        Ok((
            loss_sum / seen as f64,
            100.0 * correct as f64 / seen as f64,
            lr,
        ))
    }
}

/// Copy `weights` into `vs`: exactly its variables, each of its shape, or an error naming the first
/// that is not.
fn load_weights(vs: &nn::VarStore, weights: Vec<(String, Tensor)>) -> Result<(), VisionError> {
    let vars = vs.variables();
    let bad = |why: String| {
        Err(VisionError::Snapshot {
            part: "weights",
            why,
        })
    };
    if weights.len() != vars.len() {
        return bad(format!(
            "{} tensors for a model of {}",
            weights.len(),
            vars.len()
        ));
    }
    tch::no_grad(|| {
        for (name, w) in weights {
            let Some(v) = vars.get(&name) else {
                return bad(format!("{name} is not a variable of this model"));
            };
            if v.size() != w.size() {
                return bad(format!(
                    "{name} has shape {:?}, the model's {:?}",
                    w.size(),
                    v.size()
                ));
            }
            v.shallow_clone().copy_(&w);
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synthetic::batch_bytes;
    use crate::data::{Split, cifar::parse_batch};
    use crate::model::PipelineConfig;
    use crate::model::{Arch, InitScheme};

    fn tiny() -> (Tensor, Tensor) {
        let mut s = Split {
            labels: vec![],
            pixels: vec![],
        };
        parse_batch(std::path::Path::new("synthetic"), &batch_bytes(1), &mut s).unwrap();
        let s = s.first_per_class(12);
        let norm = s.channel_stats();
        s.to_tensors(&norm, Device::Cpu)
    }

    fn config(condition: Condition) -> TrainConfig {
        TrainConfig {
            arch: Arch::Pipeline(PipelineConfig::plain(3, 16)),
            init: InitScheme::Pytorch,
            condition,
            seed: 5,
            epochs: 2,
            batch_size: 32,
            lr: 1e-3,
            schedule: Schedule::CosinePerEpoch,
            grad_clip: Some(1.0),
            weight_decay: 0.0,
            warmup_epochs: 0,
            augment: true,
            train_per_class: Some(12),
            data_fingerprint: "test".into(),
            start_from: None,
        }
    }

    #[test]
    fn same_seed_same_threads_same_model() {
        let (x, y) = tiny();
        let data = TrainData {
            images: &x,
            labels: &y,
        };
        for cond in [
            Condition::Penalty {
                lambda: 1e-3,
                reduction: PenaltyReduction::BatchSum,
            },
            Condition::Conservation { e0: 16.0 },
        ] {
            let run = || {
                let t = train(
                    &config(cond),
                    &data,
                    &data,
                    Device::Cpu,
                    Start::Init,
                    &mut Quiet,
                )
                .unwrap();
                let acc = accuracy(t.net.as_ref(), &cond, &x, &y, 50).unwrap();
                let w = t.vs.variables()["head.weight"].copy();
                (acc, w, t.epochs)
            };
            let (a1, w1, e1) = run();
            let (a2, w2, e2) = run();
            assert_eq!(a1, a2);
            assert!(w1.equal(&w2), "weights differ between identical runs");
            let numbers = |e: &[EpochRecord]| -> Vec<(f64, f64, f64)> {
                e.iter()
                    .map(|r| (r.loss, r.train_acc, r.test_acc))
                    .collect()
            };
            assert_eq!(numbers(&e1), numbers(&e2));
            assert_eq!(e1.len(), 2);
        }
    }

    #[test]
    fn a_fine_tuning_starts_from_the_given_weights() {
        let (x, y) = tiny();
        let data = TrainData {
            images: &x,
            labels: &y,
        };
        let parent = train(
            &config(Condition::Baseline),
            &data,
            &data,
            Device::Cpu,
            Start::Init,
            &mut Quiet,
        )
        .unwrap();
        let weights: Vec<(String, Tensor)> = parent
            .vs
            .variables()
            .into_iter()
            .map(|(k, v)| (k, v.copy()))
            .collect();
        // A learning rate too small to move anything: the run ends where it started, at the parent's
        // weights, not at its own initialisation.
        let child = TrainConfig {
            epochs: 1,
            lr: 1e-30,
            augment: false,
            start_from: Some("parent".into()),
            ..config(Condition::Baseline)
        };
        let t = train(
            &child,
            &data,
            &data,
            Device::Cpu,
            Start::Weights(weights),
            &mut Quiet,
        )
        .unwrap();
        let (w, own) = (
            t.vs.variables()["head.weight"].copy(),
            init(&child, Device::Cpu).0.variables()["head.weight"].copy(),
        );
        let theirs = parent.vs.variables()["head.weight"].copy();
        assert!(w.allclose(&theirs, 1e-6, 1e-6, false) && !w.allclose(&own, 1e-3, 1e-3, false));
        // Weights of another architecture are refused by name.
        let other: Vec<(String, Tensor)> = vec![(
            "head.weight".into(),
            Tensor::zeros([3, 3], (Kind::Float, Device::Cpu)),
        )];
        let err = train(
            &child,
            &data,
            &data,
            Device::Cpu,
            Start::Weights(other),
            &mut Quiet,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(err.contains("starting from model \"parent\""), "{err}");
    }

    /// Keeps a deep copy of the snapshot after epoch `at`.
    struct KeepAt(usize, Option<Snapshot>);

    impl TrainHooks for KeepAt {
        fn checkpoint(&mut self, s: &Snapshot) -> Result<(), VisionError> {
            let copy =
                |v: &[(String, Tensor)]| v.iter().map(|(n, t)| (n.clone(), t.copy())).collect();
            if s.epochs.len() == self.0 {
                self.1 = Some(Snapshot {
                    epochs: s.epochs.clone(),
                    weights: copy(&s.weights),
                    adam: copy(&s.adam),
                    ..*s
                });
            }
            Ok(())
        }
    }

    #[test]
    fn an_epoch_record_written_before_the_cpu_was_kept_reads_and_writes_without_it() {
        let old =
            r#"{"epoch":1,"lr":0.001,"loss":2.25,"train_acc":10.5,"test_acc":11.0,"seconds":5.5}"#;
        let record: EpochRecord = serde_json::from_str(old).unwrap();
        assert_eq!(record.cpu, None);
        assert_eq!(serde_json::to_string(&record).unwrap(), old);
        let kept = EpochRecord {
            cpu: Some("AMD EPYC (family 25, model 1)".into()),
            ..record
        };
        assert!(
            serde_json::to_string(&kept)
                .unwrap()
                .ends_with(r#""seconds":5.5,"cpu":"AMD EPYC (family 25, model 1)"}"#)
        );
    }

    #[test]
    fn a_resumed_run_is_bit_identical_to_an_uninterrupted_one() {
        let (x, y) = tiny();
        let data = TrainData {
            images: &x,
            labels: &y,
        };
        let cfg = TrainConfig {
            epochs: 3,
            ..config(Condition::Conservation { e0: 16.0 })
        };
        let weights = |t: &Trained| {
            let mut v: Vec<(String, Tensor)> = t.vs.variables().into_iter().collect();
            v.sort_by(|a, b| a.0.cmp(&b.0));
            v
        };
        let mut keep = KeepAt(1, None);
        let straight = train(&cfg, &data, &data, Device::Cpu, Start::Init, &mut keep).unwrap();
        let snapshot = keep.1.expect("a snapshot after epoch 1");
        assert_eq!(snapshot.epochs.len(), 1);
        let resumed = train(
            &cfg,
            &data,
            &data,
            Device::Cpu,
            Start::Resume(snapshot),
            &mut Quiet,
        )
        .unwrap();
        for ((n, a), (_, b)) in weights(&straight).iter().zip(weights(&resumed).iter()) {
            assert!(a.equal(b), "{n} differs after resuming");
        }
        let numbers = |e: &[EpochRecord]| -> Vec<(f64, f64, f64)> {
            e.iter()
                .map(|r| (r.loss, r.train_acc, r.test_acc))
                .collect()
        };
        assert_eq!(numbers(&straight.epochs), numbers(&resumed.epochs));
        // Every epoch names the CPU it ran on, the snapshot's own included.
        let here = ecnp_core::machine::cpu();
        assert!(
            resumed
                .epochs
                .iter()
                .all(|r| r.cpu.as_deref() == Some(here.as_str())),
            "{:?}",
            resumed.epochs
        );

        // A snapshot of another run is refused, naming why.
        let mut keep = KeepAt(2, None);
        train(&cfg, &data, &data, Device::Cpu, Start::Init, &mut keep).unwrap();
        let short = TrainConfig {
            epochs: 2,
            ..cfg.clone()
        };
        let err = train(
            &short,
            &data,
            &data,
            Device::Cpu,
            Start::Resume(keep.1.take().unwrap()),
            &mut Quiet,
        )
        .err()
        .unwrap()
        .to_string();
        assert_eq!(err, "snapshot: after 2 epochs it cannot resume a run of 2");
    }

    #[test]
    fn a_channels_last_model_resumes_from_disk_bit_identically_and_loads_as_trained() {
        use crate::checkpoint::{self, ModelMeta, Resumable};
        use crate::model::MemoryFormat;
        let (x, y) = tiny();
        let data = TrainData {
            images: &x,
            labels: &y,
        };
        let arch = Arch::Pipeline(PipelineConfig {
            memory_format: MemoryFormat::ChannelsLast,
            ..PipelineConfig::plain(3, 16)
        });
        let cfg = TrainConfig {
            epochs: 3,
            arch,
            ..config(Condition::Conservation { e0: 16.0 })
        };
        let mut keep = KeepAt(1, None);
        let straight = train(&cfg, &data, &data, Device::Cpu, Start::Init, &mut keep).unwrap();
        // The weights and Adam's moments are channels-last in memory; the files hold their values.
        assert_eq!(
            straight.vs.variables()["module_a.conv1.weight"].stride(),
            vec![27, 1, 9, 3]
        );
        let tmp = tempfile::tempdir().unwrap();
        let run = ecnp_core::RunDir::new(tmp.path());
        checkpoint::save_snapshot(&run, &cfg, &keep.1.unwrap(), 1).unwrap();
        let Resumable::From(snapshot, 1) = checkpoint::load_snapshot(&run, &cfg) else {
            panic!("the snapshot reads back")
        };
        let resumed = train(
            &cfg,
            &data,
            &data,
            Device::Cpu,
            Start::Resume(snapshot),
            &mut Quiet,
        )
        .unwrap();
        let vars = straight.vs.variables();
        for (n, v) in resumed.vs.variables() {
            assert!(v.equal(&vars[&n]), "{n} differs after resuming from disk");
        }
        // Saved and loaded, the model computes in its config's format: the same logits, bit for bit.
        let meta = ModelMeta {
            key: cfg.key(),
            config: cfg.clone(),
            normalization: crate::data::Normalization {
                mean: [0.0; 3],
                std: [1.0; 3],
            },
            epochs: straight.epochs.clone(),
            clean_test_acc: 0.0,
            test_images: 0,
            threads: 1,
            device: "Cpu".into(),
            train_seconds: 0.0,
            preset: "test".into(),
            weights_sha256: None,
            optimizer: None,
        };
        checkpoint::save(&run, &straight.vs, &meta).unwrap();
        let (_, _vs, net) = checkpoint::load(&run, &cfg.key(), Device::Cpu).unwrap();
        let logits = |n: &dyn BoundaryNet| {
            tch::no_grad(|| n.forward(&x, &cfg.condition, false).unwrap().logits)
        };
        assert!(logits(net.as_ref()).equal(&logits(straight.net.as_ref())));
    }

    #[test]
    fn the_memory_format_is_keyed_and_contiguous_keys_did_not_move() {
        use crate::model::{MemoryFormat, Norm, ResnetConfig};
        // exp4_seeds' seed-123 no-BN baseline, trained before the setting existed
        // (measured/paper/models/af5b75725cd03d4a): its key must stay.
        let resnet = |memory_format| TrainConfig {
            arch: Arch::Resnet18(ResnetConfig {
                memory_format,
                ..ResnetConfig::new(Norm::None, 0.25)
            }),
            init: InitScheme::Pytorch,
            condition: Condition::Baseline,
            seed: 123,
            epochs: 40,
            batch_size: 256,
            lr: 3e-4,
            schedule: Schedule::CosinePerEpoch,
            grad_clip: Some(1.0),
            weight_decay: 0.0,
            warmup_epochs: 0,
            augment: true,
            train_per_class: None,
            data_fingerprint: "ec614491a84d8eb4".into(),
            start_from: None,
        };
        let (old, new) = (
            resnet(MemoryFormat::Contiguous),
            resnet(MemoryFormat::ChannelsLast),
        );
        assert_eq!(old.key(), "af5b75725cd03d4a");
        assert!(!old.to_toml().contains("memory_format"));
        assert!(
            new.to_toml().contains("memory_format = \"channels_last\""),
            "{}",
            new.to_toml()
        );
        assert_ne!(new.key(), old.key());
        let parsed: TrainConfig = toml::from_str(&new.to_toml()).unwrap();
        assert_eq!(parsed, new);
        let pipeline = |memory_format| TrainConfig {
            arch: Arch::Pipeline(PipelineConfig {
                memory_format,
                ..PipelineConfig::plain(3, 16)
            }),
            ..config(Condition::Baseline)
        };
        assert_ne!(
            pipeline(MemoryFormat::Contiguous).key(),
            pipeline(MemoryFormat::ChannelsLast).key()
        );
    }

    #[test]
    fn keys_follow_the_config() {
        let a = config(Condition::Baseline);
        let mut b = a.clone();
        assert_eq!(a.key(), b.key());
        b.seed = 6;
        assert_ne!(a.key(), b.key());
        assert_eq!(a.key().len(), 16);
        let mut tch_init = a.clone();
        tch_init.init = InitScheme::Tch;
        assert_ne!(a.key(), tch_init.key(), "the init is part of the model key");
        let mut bad = a.clone();
        bad.batch_size = 1;
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("batch_size must be at least 2")
        );
        bad = a.clone();
        bad.init = InitScheme::Torchvision;
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("takes pytorch or tch")
        );
    }

    #[test]
    fn the_affine_controls_need_their_affine_and_nothing_else_has_one() {
        let affine = |cond: Condition| TrainConfig {
            arch: Arch::Pipeline(PipelineConfig::plain(3, 16).under(&cond, None)),
            ..config(cond)
        };
        for cond in [
            Condition::RmsnormAffine,
            Condition::LayernormAffine,
            Condition::Rmsnorm,
            Condition::Baseline,
        ] {
            affine(cond).validate().unwrap();
        }
        // The gain-less form's key does not move (its config serialises without the field), and
        // the affine form is another model.
        assert_eq!(
            affine(Condition::Rmsnorm).key(),
            config(Condition::Rmsnorm).key()
        );
        assert_ne!(
            affine(Condition::RmsnormAffine).key(),
            TrainConfig {
                condition: Condition::RmsnormAffine,
                ..config(Condition::Rmsnorm)
            }
            .key()
        );
        let missing = TrainConfig {
            condition: Condition::LayernormAffine,
            ..config(Condition::Layernorm)
        };
        let err = missing.validate().unwrap_err().to_string();
        assert!(err.contains("condition layernorm_affine reads its boundaries through GainBias affine parameters, the architecture has None"), "{err}");
        let stray = TrainConfig {
            condition: Condition::Layernorm,
            ..affine(Condition::LayernormAffine)
        };
        assert!(
            stray
                .validate()
                .unwrap_err()
                .to_string()
                .contains("boundary affine")
        );
        let resnet = TrainConfig {
            arch: Arch::Resnet18(crate::model::ResnetConfig::new(
                crate::model::Norm::None,
                0.125,
            )),
            ..config(Condition::RmsnormAffine)
        };
        assert!(
            resnet
                .validate()
                .unwrap_err()
                .to_string()
                .contains("only the pipeline carries them")
        );
    }

    #[test]
    fn cosine_schedules() {
        let s = Schedule::CosinePerEpoch;
        assert_eq!(s.lr(1e-3, 0, 30, 5, 10), 1e-3);
        assert!((s.lr(1e-3, 15, 30, 0, 10) - 5e-4).abs() < 1e-15);
        let p = Schedule::CosinePerStep;
        assert!((p.lr(1.0, 1, 2, 0, 10) - 0.5).abs() < 1e-12);
        assert_eq!(Schedule::Constant.lr(0.1, 3, 4, 1, 2), 0.1);
    }

    #[test]
    fn warm_up_rises_per_step_then_the_schedule_runs_over_the_rest() {
        let mut c = TrainConfig {
            epochs: 4,
            ..config(Condition::Baseline)
        };
        c.schedule = Schedule::CosinePerStep;
        c.lr = 1e-3;
        // Without warm-up the schedule alone.
        assert_eq!(c.lr_at(2, 3, 10), c.schedule.lr(1e-3, 2, 4, 3, 10));
        // Two epochs of warm-up over 10 steps each: step t at lr·(t+1)/20, the full rate at its
        // last step; then the cosine over the two epochs left, from the full rate.
        c.warmup_epochs = 2;
        assert!((c.lr_at(0, 0, 10) - 1e-3 / 20.0).abs() < 1e-18);
        assert!((c.lr_at(1, 9, 10) - 1e-3).abs() < 1e-18);
        assert_eq!(c.lr_at(2, 0, 10), 1e-3);
        assert!((c.lr_at(3, 0, 10) - 5e-4).abs() < 1e-15);
        // A warm-up as long as the run leaves its last epoch to the schedule.
        c.warmup_epochs = 9;
        assert_eq!(c.lr_at(3, 0, 10), 1e-3);
        // Weight decay and warm-up are absent from the key of a model without them, so no model
        // key of before changes.
        let plain = config(Condition::Baseline);
        assert!(!plain.to_toml().contains("weight_decay") && !plain.to_toml().contains("warmup"));
        let mut decayed = config(Condition::Baseline);
        decayed.weight_decay = 0.05;
        assert_ne!(decayed.key(), plain.key());
    }
}
