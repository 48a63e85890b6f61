//! What `ecnp seam eval` is asked: the guards, the sweep (noise kinds, σ, scales) and the data,
//! each checked before anything is loaded.

use crate::error::VisionError;
use crate::seam::{Calibration, SeamGuard};
/// How the downstream module's outputs are scored (the result records it).
pub use ecnp_core::results::Metric;
/// What a sample with a non-finite module output counts as.
pub use ecnp_core::seam::NonFinite;
use ecnp_core::{Noise, NoiseKind};

/// The guards `ecnp seam eval` sweeps (core's closed set); [`guard`] builds one.
pub use ecnp_core::seam::GuardKind;

/// The guard `kind` names, with the budget `calibration` measured.
pub fn guard(kind: GuardKind, calibration: &Calibration) -> SeamGuard {
    match kind {
        GuardKind::Off => SeamGuard::Off,
        GuardKind::Conservation => SeamGuard::calibrated(calibration),
        GuardKind::Rmsnorm => SeamGuard::Rmsnorm,
        GuardKind::Layernorm => SeamGuard::Layernorm,
    }
}

/// What to sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepSpec {
    /// The result's name (`results/<name>.json`) and the name noise draws are seeded by.
    pub name: String,
    /// Noise kinds.
    pub noise: Vec<NoiseKind>,
    /// Noise levels (σ = 0, the clean reference, is always measured).
    pub sigmas: Vec<f64>,
    /// Guards.
    pub guards: Vec<GuardKind>,
    /// Raw σ and/or σ × the clean upstream outputs' per-dimension RMS.
    pub snr_matched: Vec<bool>,
    /// The score.
    pub metric: Metric,
    /// Evaluation batch.
    pub batch: i64,
    /// The seed noise draws derive from (with the name and the cell).
    pub seed: u64,
    /// A sample whose module output holds NaN or ±inf: an error, or counted wrong.
    pub non_finite: NonFinite,
}

impl SweepSpec {
    /// Check everything a sweep needs before anything is loaded: a valid name, a batch, at least
    /// one noise kind, guard and scale, and every σ valid for every kind.
    pub fn check(&self) -> Result<(), VisionError> {
        ecnp_core::io::check_name("--name", &self.name)?;
        if self.batch < 1 {
            return Err(VisionError::Flag {
                flag: "--batch",
                why: format!("must be at least 1, got {}", self.batch),
            });
        }
        if self.noise.is_empty() || self.guards.is_empty() || self.snr_matched.is_empty() {
            return Err(VisionError::Flag {
                flag: "--noise, --guards, --scales",
                why: "each needs at least one value".into(),
            });
        }
        if let Some(k) = self.noise.iter().find(|k| k.is_attack()) {
            // An attack's budget is already relative to each sample's norm, and it ascends a
            // classifier's loss: there is no second scale and no regression loss to attack.
            if self.snr_matched.contains(&true) {
                return Err(VisionError::Flag {
                    flag: "--scales",
                    why: format!(
                        "{k} is an attack of budget σ·‖x‖ per sample, already relative to the signal: use --scales raw"
                    ),
                });
            }
            if self.metric != Metric::Accuracy {
                return Err(VisionError::Flag {
                    flag: "--noise",
                    why: format!(
                        "{k} is an attack on a classifier's loss: it needs --metric accuracy"
                    ),
                });
            }
        }
        if self.non_finite == NonFinite::Wrong && self.metric != Metric::Accuracy {
            return Err(VisionError::Flag {
                flag: "--non-finite",
                why: "wrong counts a sample as a wrong prediction, which --metric mse has no notion of: a non-finite regression output is an error".into(),
            });
        }
        for kind in &self.noise {
            for sigma in &self.sigmas {
                Noise::new(*kind, *sigma).map_err(|e| VisionError::Flag {
                    flag: "--sigmas",
                    why: e.to_string(),
                })?;
            }
        }
        Ok(())
    }
}

/// Where `ecnp seam eval` takes its samples from.
#[derive(Clone, Debug)]
pub enum DataChoice {
    /// CIFAR-10's test images (normalised by the training split's channel statistics, as the
    /// project's own models are), from this folder (None: `$ECNP_DATA_DIR`, then the user cache).
    Cifar {
        /// The folder.
        dir: Option<std::path::PathBuf>,
        /// The first n test images of each class only.
        test_per_class: Option<usize>,
    },
    /// `inputs` and `labels` tensors of a safetensors file.
    Safetensors(std::path::PathBuf),
}

/// One `ecnp seam eval`.
#[derive(Clone, Debug)]
pub struct SeamEval {
    /// The upstream TorchScript file.
    pub upstream: std::path::PathBuf,
    /// The downstream TorchScript file.
    pub downstream: std::path::PathBuf,
    /// The samples.
    pub data: DataChoice,
    /// A calibration to use instead of measuring one (`Calibration::save`'s JSON).
    pub calibration: Option<std::path::PathBuf>,
    /// The run folder: `results/<name>.json` and `.csv`, and `seam/<name>.calibration.json`.
    pub out: std::path::PathBuf,
    /// What to sweep.
    pub spec: SweepSpec,
}
