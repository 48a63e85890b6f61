//! The sections of an experiment file as data: the model grid, the training protocol and what a
//! condition may override of it, the evaluation grid, a preset's changes.

use crate::eval::{Boundaries, BudgetRef, Cell};
use crate::model::{ArchKind, InitScheme, MemoryFormat, Norm, PenaltyReduction};
use crate::train::Schedule;
use ecnp_core::{ConditionKind, NoiseKind};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The model grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelGrid {
    /// `pipeline` or `resnet18`.
    pub arch: ArchKind,
    /// Pipeline depths.
    #[serde(default)]
    pub depths: Vec<usize>,
    /// Feature dimension d (pipeline).
    #[serde(default = "default_d")]
    pub d: i64,
    /// ResNet normalisations (`bn`, `none`).
    #[serde(default)]
    pub norms: Vec<Norm>,
    /// ResNet channel multiplier.
    #[serde(default = "default_width")]
    pub width: f64,
    /// Several ResNet channel multipliers, a full grid at each (a width study; its rows carry
    /// their width). Empty: `width` alone. A preset or `--width` cannot change them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub widths: Vec<f64>,
    /// Hidden width of the blocks' learned gates, for the gated conditions (`conservation_v2`,
    /// `bigger_baseline`); the other conditions of the grid keep the plain pipeline.
    #[serde(default)]
    pub gate_hidden: Option<i64>,
    /// The memory format the convolutions compute in (`contiguous`, the default, or
    /// `channels_last`): part of every model's key, so models of one never stand in for the other.
    #[serde(default, skip_serializing_if = "MemoryFormat::is_contiguous")]
    pub memory_format: MemoryFormat,
    /// The transformer's shape (`arch = "vit"`, Experiment 8); each of `norms` (`pre_ln`, `none`)
    /// is a grid point. Absent, and left out of the spec's key, for every other architecture.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vit: Option<crate::model::vit::VitShape>,
    /// Settings that differ at one width of a width study, keyed by the width as written in
    /// `widths` (`[model.by_width."0.5"]`): a study can compute its new widths channels-last while
    /// the width whose models already exist keeps their format, and so their keys.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub by_width: BTreeMap<String, WidthOverride>,
}

/// What one width of a width study sets differently from the grid.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WidthOverride {
    /// The memory format of this width's models instead of `model.memory_format`.
    pub memory_format: Option<MemoryFormat>,
}

impl ModelGrid {
    /// The memory format of the models at `width`: its `by_width` entry's, else the grid's.
    pub fn memory_format_at(&self, width: f64) -> MemoryFormat {
        self.by_width
            .iter()
            .find(|(k, _)| k.parse::<f64>().ok() == Some(width))
            .and_then(|(_, o)| o.memory_format)
            .unwrap_or(self.memory_format)
    }
}

pub(crate) fn default_penalty_reduction() -> Vec<PenaltyReduction> {
    vec![PenaltyReduction::BatchMean]
}

pub(crate) fn default_d() -> i64 {
    64
}

pub(crate) fn default_width() -> f64 {
    1.0
}

/// Training settings that differ for one ResNet normalisation (the paper trains the no-BN models
/// longer, slower and with clipping).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainOverride {
    /// Epochs.
    pub epochs: Option<usize>,
    /// Learning rate.
    pub lr: Option<f64>,
    /// Gradient-norm clipping.
    pub grad_clip: Option<f64>,
}

/// The training protocol and the condition × seed grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainGrid {
    /// Conditions.
    pub conditions: Vec<ConditionKind>,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Epochs (paper protocol).
    pub epochs: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Learning-rate schedule.
    pub schedule: Schedule,
    /// Energy budgets to sweep (one model per value for conditions that use E0).
    pub e0: Vec<f64>,
    /// Penalty weight λ.
    pub lambda: f64,
    /// The penalty's batch reductions to train (one penalty model per value; default batch mean).
    #[serde(default = "default_penalty_reduction")]
    pub penalty_reduction: Vec<PenaltyReduction>,
    /// Layer initialisation (default: PyTorch's `reset_parameters`, as the paper's harness).
    #[serde(default)]
    pub init: InitScheme,
    /// Augmentation.
    #[serde(default)]
    pub augment: bool,
    /// Gradient-norm clipping.
    #[serde(default)]
    pub grad_clip: Option<f64>,
    /// AdamW's decoupled weight decay (0: the paper's Adam; left out of the spec's key then).
    #[serde(default, skip_serializing_if = "crate::train::is_zero")]
    pub weight_decay: f64,
    /// Epochs of linear learning-rate warm-up before the schedule (0: none; left out of the
    /// spec's key then).
    #[serde(default, skip_serializing_if = "crate::train::is_zero_epochs")]
    pub warmup_epochs: usize,
    /// Per-normalisation overrides (ResNet), keyed `bn` / `none`.
    #[serde(default)]
    pub by_norm: BTreeMap<Norm, TrainOverride>,
}

/// The evaluation grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalGrid {
    /// Noise kinds.
    pub noise: Vec<NoiseKind>,
    /// Noise levels (0 first: it is the clean reference).
    pub sigmas: Vec<f64>,
    /// Where noise enters.
    pub boundaries: Boundaries,
    /// Evaluation batch size.
    #[serde(default = "default_eval_batch")]
    pub batch: i64,
    /// Also (or only) evaluate with σ scaled at each boundary by the condition's clean
    /// per-dimension RMS there, so every condition faces the same signal-to-noise ratio.
    #[serde(default = "default_snr")]
    pub snr_matched: Vec<bool>,
    /// The systematic bias is one vector drawn per evaluation, so a cell of it is one random
    /// draw: with this set, every systematic-bias cell (σ > 0) is evaluated with this many
    /// independent vectors on the same model (draw 0 is the cell's own, the paper's definition),
    /// and its row reports their mean and spread. Absent: the one draw.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bias_draws: Option<usize>,
    /// What the perturbations' sizes are measured against at boundary 0 (the seam's signal, the
    /// upstream module's raw output, the centred signal): each budget beyond the signal's own
    /// adds the cells it applies to (attacks, norm-relative noise, SNR-matched σ), so that
    /// guards can be compared like for like. Absent: the signal's own only.
    #[serde(
        default = "default_budgets",
        skip_serializing_if = "is_default_budgets"
    )]
    pub budgets: Vec<BudgetRef>,
}

pub(crate) fn default_budgets() -> Vec<BudgetRef> {
    vec![BudgetRef::Signal]
}

fn is_default_budgets(b: &[BudgetRef]) -> bool {
    b == [BudgetRef::Signal]
}

pub(crate) fn default_snr() -> Vec<bool> {
    vec![false]
}

pub(crate) fn default_eval_batch() -> i64 {
    1000
}

/// What a preset may change.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PresetSpec {
    /// Epochs instead of the protocol's.
    pub epochs: Option<usize>,
    /// Train on the first n images of each class.
    pub train_per_class: Option<usize>,
    /// Evaluate on the first n test images of each class.
    pub test_per_class: Option<usize>,
    /// ResNet channel multiplier instead of the protocol's.
    pub width: Option<f64>,
    /// Epochs per normalisation (ResNet), instead of the protocol's.
    #[serde(default)]
    pub epochs_by_norm: BTreeMap<Norm, usize>,
    /// A smaller transformer than the protocol's (`arch = "vit"`: the smoke preset's, so that the
    /// test suite runs Experiment 8 in seconds); recorded among the preset's changes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vit: Option<crate::model::vit::VitShape>,
}

impl EvalGrid {
    /// How many draws `cell` is evaluated with: [`EvalGrid::bias_draws`] for a systematic-bias
    /// cell with noise, else 1.
    pub fn draws_of(&self, cell: &Cell) -> usize {
        match self.bias_draws {
            Some(k) if cell.noise == NoiseKind::SystematicBias && cell.sigma > 0.0 => k,
            _ => 1,
        }
    }
}
