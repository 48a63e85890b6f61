//! One model's training as data: the schedule and the run config (stored with the model, hashed
//! into its key).

use crate::error::VisionError;
use crate::model::{Arch, BoundaryAffine, Condition, InitScheme, PipelineConfig};
use serde::{Deserialize, Serialize};

/// How the learning rate moves over the run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    /// `lr·½(1 + cos(π·e/E))` for epoch e of E, constant within an epoch.
    CosinePerEpoch,
    /// `lr·½(1 + cos(π·t/T))` for step t of T.
    CosinePerStep,
    /// No schedule.
    Constant,
}

impl Schedule {
    /// The learning rate at `epoch` (of `epochs`) and step `step` of `steps_per_epoch`.
    pub fn lr(
        &self,
        base: f64,
        epoch: usize,
        epochs: usize,
        step: usize,
        steps_per_epoch: usize,
    ) -> f64 {
        let cosine = |t: f64| base * 0.5 * (1.0 + (std::f64::consts::PI * t).cos());
        match self {
            Schedule::CosinePerEpoch => cosine(epoch as f64 / epochs as f64),
            Schedule::CosinePerStep => {
                let total = (epochs * steps_per_epoch) as f64;
                cosine((epoch * steps_per_epoch + step) as f64 / total)
            }
            Schedule::Constant => base,
        }
    }
}

/// Everything that determines a trained model. Its canonical TOML is hashed to key the model, so
/// two experiments that need the same model train it once.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Architecture.
    pub arch: Arch,
    /// How the layers start (PyTorch's `reset_parameters` unless said otherwise).
    pub init: InitScheme,
    /// Condition trained under.
    pub condition: Condition,
    /// Seed of the initialisation, shuffling and augmentation.
    pub seed: u64,
    /// Epochs.
    pub epochs: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Adam's base learning rate.
    pub lr: f64,
    /// Learning-rate schedule.
    pub schedule: Schedule,
    /// Gradient-norm clipping (None = off).
    pub grad_clip: Option<f64>,
    /// AdamW's decoupled weight decay (`torch.optim.AdamW`'s `weight_decay`): every parameter
    /// shrunk by `lr·weight_decay` before each step. 0 is the paper's Adam, and is left out of the
    /// key's TOML, so no model trained before it existed changes its key.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub weight_decay: f64,
    /// Epochs of linear learning-rate warm-up before the schedule ([`TrainConfig::lr_at`]); 0 (the
    /// paper's) is left out of the key's TOML.
    #[serde(default, skip_serializing_if = "is_zero_epochs")]
    pub warmup_epochs: usize,
    /// Random crop + flip augmentation.
    pub augment: bool,
    /// Train on the first n images of each class only (None = all 50,000).
    pub train_per_class: Option<usize>,
    /// A fingerprint of the training data, so a different copy retrains (for a downstream module:
    /// also the key of the upstream module whose outputs it trains on).
    pub data_fingerprint: String,
    /// The key of the trained model whose weights this run starts from instead of its own
    /// initialisation (a fine-tuning); absent from the key's TOML when None, so no other model's
    /// key depends on it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_from: Option<String>,
}

/// Whether a setting is zero: a zero weight decay (or warm-up) is left out of a serialised config,
/// so no key made before the setting existed changes.
pub(crate) fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// As [`is_zero`], for a count of epochs.
pub(crate) fn is_zero_epochs(n: &usize) -> bool {
    *n == 0
}

impl TrainConfig {
    /// The learning rate of step `step` (of `steps`) of epoch `epoch`: over the first
    /// `warmup_epochs` it rises linearly per step to `lr` (`lr·(t+1)/(W·steps)` at step t), then
    /// the schedule runs over the epochs that remain as if they were the whole run (timm's and
    /// most vision transformers' warm-up, then cosine); without warm-up, the schedule alone.
    pub fn lr_at(&self, epoch: usize, step: usize, steps: usize) -> f64 {
        let w = self.warmup_epochs.min(self.epochs.saturating_sub(1));
        let t = epoch * steps + step;
        if t < w * steps {
            return self.lr * (t + 1) as f64 / (w * steps) as f64;
        }
        self.schedule
            .lr(self.lr, epoch - w, self.epochs - w, step, steps)
    }

    /// The canonical TOML of this configuration.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a TrainConfig serialises")
    }

    /// The key of the model this configuration trains: 16 hex digits of a stable hash of its TOML.
    pub fn key(&self) -> String {
        ecnp_core::rng::key_of(self.to_toml().as_bytes())
    }

    /// Check the settings a run cannot proceed without.
    pub fn validate(&self) -> Result<(), VisionError> {
        let bad = |why: String| Err(VisionError::TrainSetting { why });
        if self.epochs == 0 {
            return bad("epochs must be at least 1".into());
        }
        if self.batch_size < 2 {
            return bad(format!(
                "batch_size must be at least 2 (BatchNorm), got {}",
                self.batch_size
            ));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(format!("lr must be finite and > 0, got {}", self.lr));
        }
        match self.arch {
            Arch::Pipeline(p) => {
                if p.depth < 1 || p.d < 1 {
                    return bad(format!(
                        "pipeline depth and d must be ≥ 1, got depth {} d {}",
                        p.depth, p.d
                    ));
                }
            }
            Arch::Resnet18(r) => {
                if !(r.width.is_finite() && r.width > 0.0 && r.width <= 4.0) {
                    return bad(format!("resnet width must be in (0, 4], got {}", r.width));
                }
            }
            Arch::Downstream(c) => {
                if c.d < 1 {
                    return bad(format!("a downstream module's d must be ≥ 1, got {}", c.d));
                }
                if self.augment {
                    return bad("a downstream module trains on seam signals, which have no image to augment (set augment = false)".into());
                }
            }
            Arch::Vit(c) => {
                c.check()?;
                if c.front == crate::model::vit::VitFront::Seam && self.augment {
                    return bad("a transformer behind a seam trains on seam signals, which have no image to augment (set augment = false)".into());
                }
            }
        }
        let gated = matches!(self.arch, Arch::Pipeline(PipelineConfig { gate_hidden: Some(h), .. }) if h > 0);
        if self.condition.gated() != gated {
            return bad(format!(
                "condition {} {} a gated pipeline (model.gate_hidden); got {}",
                self.condition.name(),
                if self.condition.gated() {
                    "needs"
                } else {
                    "does not run on"
                },
                self.arch.describe()
            ));
        }
        let affine = match self.arch {
            Arch::Pipeline(p) => p.boundary_affine,
            _ => BoundaryAffine::None,
        };
        if self.condition.boundary_affine() != affine {
            return bad(format!(
                "condition {} reads its boundaries through {:?} affine parameters, the architecture has {:?} ({}): only the pipeline carries them, and only under the affine controls",
                self.condition.name(),
                self.condition.boundary_affine(),
                affine,
                self.arch.describe()
            ));
        }
        if let Some(e0) = self.condition.e0()
            && !(e0.is_finite() && e0 > 0.0)
        {
            return bad(format!(
                "E0 must be finite and > 0, got {e0} (the energy budget of {})",
                self.condition.name()
            ));
        }
        if let Some((lambda, _)) = self.condition.penalty()
            && !(lambda.is_finite() && lambda >= 0.0)
        {
            return bad(format!("λ must be finite and ≥ 0, got {lambda}"));
        }
        if let Some(c) = self.grad_clip
            && !(c.is_finite() && c > 0.0)
        {
            return bad(format!("grad_clip must be finite and > 0, got {c}"));
        }
        if self.train_per_class == Some(0) {
            return bad("train_per_class must be at least 1, got 0".into());
        }
        if self.init == InitScheme::Torchvision && !matches!(self.arch, Arch::Resnet18(_)) {
            return bad(format!(
                "init = \"torchvision\" is torchvision's ResNet initialisation; {} takes pytorch or tch",
                self.arch.describe()
            ));
        }
        Ok(())
    }
}
