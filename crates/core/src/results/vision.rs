//! The vision experiments' result (Experiments 1–4, 6, the controls, `ecnp seam eval`): one
//! [`ResultRow`] per measured cell, the paper's values beside them as [`PaperPoint`]s.

use serde::{Deserialize, Serialize};

use super::{Metric, PENALTY_SUM, TableKind, check_retained, check_score, legacy_schema, wire};
use crate::arch::{ArchKind, Norm};
use crate::condition::{ConditionKind, PenaltyReduction};
use crate::noise::{Boundaries, NoiseKind};
use crate::seam::{GuardKind, SeamChange, SeamCondition};

/// One measured cell: a model evaluated under one perturbation. In files it is today's flat row
/// of names ([`super::wire`]); in memory every closed set is its enum, parsed once on reading.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "super::wire::RowWire", into = "super::wire::RowWire")]
pub struct ResultRow {
    /// Key of the trained model (`ecnp seam eval`: the sweep's name).
    pub model_key: String,
    /// Architecture; `None` for someone's own TorchScript modules (`ecnp seam eval`).
    pub arch: Option<ArchKind>,
    /// Pipeline depth, where it applies.
    pub depth: Option<usize>,
    /// ResNet normalisation, where it applies.
    pub norm: Option<Norm>,
    /// ResNet-18's channel multiplier, in a width study's rows (absent elsewhere: the result's
    /// preset changes say the one width).
    pub width: Option<f64>,
    /// What the model was trained with, what stands at its seam, or what guards it.
    pub condition: RowCondition,
    /// Energy budget of the condition where it has one.
    pub e0: Option<f64>,
    /// Training seed.
    pub seed: u64,
    /// What perturbs it: a noise kind, or what changed underneath Experiment 6's downstream module.
    pub noise: RowNoise,
    /// The perturbation's level: σ of a noise (`RowNoise::Noise`), or the level of what changed
    /// underneath Experiment 6's D (`RowNoise::Change`: a gain, fine-tuning epochs, a severity, or
    /// σ of its Gaussian noise). Files spell it `sigma` either way ([`wire`]).
    pub level: f64,
    /// Where the noise enters; `None` at the seam between two modules (Experiment 6, `ecnp seam
    /// eval`).
    pub boundaries: Option<Boundaries>,
    /// Whether σ was scaled per condition to a matched SNR.
    pub snr_matched: bool,
    /// What the perturbation's size was measured against (the seam's signal unless said).
    pub budget: crate::noise::BudgetRef,
    /// For SNR-matched cells, what σ was multiplied by at each boundary: the model's clean
    /// per-dimension RMS there (mean over the test images).
    pub snr_scale: Option<Vec<f64>>,
    /// Accuracy under this noise (%).
    pub accuracy: f64,
    /// Clean accuracy of the same model through the same path (%).
    pub clean_accuracy: f64,
    /// `accuracy / clean_accuracy · 100`.
    pub retained: f64,
    /// A cell whose noise rests on one random draw for the whole evaluation (the systematic
    /// bias vector), measured over several independent draws on the same model: the retained %
    /// over them (the row's own `retained` is draw 0, the paper's definition). Absent elsewhere.
    pub draws: Option<Draws>,
    /// Samples whose module output held NaN or ±inf, counted as wrong (`ecnp seam eval
    /// --non-finite wrong`); absent where such a sample is an error instead (everywhere else).
    pub non_finite: Option<u64>,
}

/// What a row's model was trained with (Experiments 1–4, the controls), what stands at its seam
/// (Experiment 6), or what guards someone's modules (`ecnp seam eval`): three closed sets, told
/// apart by the row's architecture.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum RowCondition {
    /// A condition trained into the model; the penalty's batch reduction is part of it.
    Trained {
        /// The condition.
        kind: ConditionKind,
        /// The penalty's reduction (`None` for every other condition).
        reduction: Option<PenaltyReduction>,
    },
    /// What stands at Experiment 6's seam.
    Seam(SeamCondition),
    /// `ecnp seam eval`'s guard.
    Guard(GuardKind),
}

impl RowCondition {
    /// The paper's baseline.
    pub const BASELINE: RowCondition = RowCondition::of(ConditionKind::Baseline);
    /// The paper's energy penalty (batch mean).
    pub const PENALTY: RowCondition = RowCondition::of(ConditionKind::Penalty);
    /// The paper's conservation.
    pub const CONSERVATION: RowCondition = RowCondition::of(ConditionKind::Conservation);
    /// The fixed-energy control.
    pub const L2FIXED: RowCondition = RowCondition::of(ConditionKind::L2fixed);

    /// The trained condition `kind` with every default setting (the penalty's batch mean, the
    /// paper's reduction): what a table selects the paper's rows by.
    pub const fn of(kind: ConditionKind) -> RowCondition {
        let reduction = match kind {
            ConditionKind::Penalty => Some(PenaltyReduction::BatchMean),
            _ => None,
        };
        RowCondition::Trained { kind, reduction }
    }

    /// The trained condition a result file names: a condition's name, or [`PENALTY_SUM`] for the
    /// batch-sum penalty (a plain `penalty` is the batch mean).
    pub fn parse_trained(name: &str) -> Result<RowCondition, crate::CoreError> {
        match name {
            PENALTY_SUM => Ok(RowCondition::trained(
                ConditionKind::Penalty,
                PenaltyReduction::BatchSum,
            )),
            c => c.parse::<ConditionKind>().map(RowCondition::of),
        }
    }

    /// A trained condition; `reduction` is kept for the penalty only.
    pub fn trained(kind: ConditionKind, reduction: PenaltyReduction) -> RowCondition {
        RowCondition::Trained {
            kind,
            reduction: (kind == ConditionKind::Penalty).then_some(reduction),
        }
    }

    /// Its name in result files and tables: the batch-sum penalty is [`PENALTY_SUM`], apart from
    /// the batch-mean `penalty` of the paper's rows.
    pub fn name(&self) -> &'static str {
        match *self {
            RowCondition::Trained {
                kind: ConditionKind::Penalty,
                reduction: Some(PenaltyReduction::BatchSum),
            } => PENALTY_SUM,
            RowCondition::Trained { kind, .. } => kind.name(),
            RowCondition::Seam(s) => s.name(),
            RowCondition::Guard(g) => g.name(),
        }
    }

    /// The trained condition, if it is one.
    pub fn kind(&self) -> Option<ConditionKind> {
        match *self {
            RowCondition::Trained { kind, .. } => Some(kind),
            _ => None,
        }
    }
}

impl std::fmt::Display for RowCondition {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What perturbs a row's cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum RowNoise {
    /// Noise (or an attack) at the boundaries; the row's `level` is its σ.
    Noise(NoiseKind),
    /// Experiment 6: what changed underneath the downstream module; the row's `level` is its level.
    Change(SeamChange),
}

impl RowNoise {
    /// Its name in result files.
    pub fn name(&self) -> &'static str {
        match *self {
            RowNoise::Noise(k) => k.name(),
            RowNoise::Change(c) => c.name(),
        }
    }

    /// The noise kind, if it is one.
    pub fn kind(&self) -> Option<NoiseKind> {
        match *self {
            RowNoise::Noise(k) => Some(k),
            RowNoise::Change(_) => None,
        }
    }

    /// Whether it is an attack, computed through the model rather than drawn.
    pub fn is_attack(&self) -> bool {
        self.kind().is_some_and(NoiseKind::is_attack)
    }

    /// The change, if it is one.
    pub fn change(&self) -> Option<SeamChange> {
        match *self {
            RowNoise::Change(c) => Some(c),
            RowNoise::Noise(_) => None,
        }
    }
}

/// Retained % of one cell over independent draws of its evaluation's random quantity.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Draws {
    /// How many draws (draw 0, the row's own, among them).
    pub count: usize,
    /// Their mean.
    pub mean: f64,
    /// Their sample standard deviation.
    pub sd: f64,
}

/// A value the paper reports, identified by the same fields as a [`ResultRow`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PaperPoint {
    /// Condition name.
    pub condition: String,
    /// Depth, where it applies.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<usize>,
    /// ResNet normalisation, where it applies.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub norm: Option<String>,
    /// Noise kind name.
    pub noise: String,
    /// Noise level.
    pub sigma: f64,
    /// Retained accuracy (%), or the robot's success count where `successes` applies.
    pub retained: f64,
    /// Its standard deviation where the paper gives one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub std: Option<f64>,
}

/// Everything one experiment measured, with the settings that produced it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExperimentResult {
    /// The layout version ([`SCHEMA`]; 1 when absent).
    #[serde(default = "legacy_schema")]
    pub schema: u32,
    /// Experiment id (`exp1`, …).
    pub experiment: String,
    /// Human title.
    pub title: String,
    /// Which table layout presents it.
    pub table: TableKind,
    /// The layer initialisation every model of it started from (`pytorch`, `torchvision`, `tch`).
    #[serde(default = "legacy_init")]
    pub init: String,
    /// Preset name.
    pub preset: String,
    /// What the preset changed relative to the paper's protocol, one line each (empty for `paper`).
    pub preset_changes: Vec<String>,
    /// Seeds trained.
    pub seeds: Vec<u64>,
    /// Training epochs actually run (the first model's).
    pub epochs: usize,
    /// Training epochs by normalisation, where models of different norms trained for different
    /// epochs (Exp 4: 30 with BatchNorm, 40 without); empty otherwise, and then left out of a file.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub epochs_by_norm: std::collections::BTreeMap<String, usize>,
    /// Training images per model.
    pub train_images: usize,
    /// Test images each cell is evaluated on.
    pub test_images: usize,
    /// Input normalisation (channel means, stds).
    pub normalization: ([f32; 3], [f32; 3]),
    /// Device and threads.
    pub device: String,
    /// Intra-op threads.
    pub threads: i32,
    /// The measured cells, each at the paper's budget reference (the seam's signal): what every
    /// table and claim of the paper's protocol reads.
    pub rows: Vec<ResultRow>,
    /// The same kinds of cells measured like for like (docs/protocol.md, "Like for like"): their
    /// budget against the upstream module's raw output or the centred signal
    /// ([`crate::noise::BudgetRef`]); kept apart from `rows` so that no table of the paper's
    /// protocol reads them by accident.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub like_for_like: Vec<ResultRow>,
    /// The paper's values for the same cells.
    pub paper: Vec<PaperPoint>,
    /// Each model's clean per-dimension RMS at each boundary (mean over the test images), by model
    /// key: the feature scale that a fixed σ is measured against.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub boundary_rms: std::collections::BTreeMap<String, Vec<f64>>,
    /// Each model's per-sample mean's share of the clean energy at each boundary (mean over the
    /// test images), by model key, where the experiment measures it (its budgets beyond the
    /// signal's own): how much of `σ·‖x‖` is the mean's.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub boundary_mean_share: std::collections::BTreeMap<String, Vec<f64>>,
    /// Each model's trainable parameter count (BatchNorm's weight and bias counted, its running
    /// statistics not), by model key: the paper's Table 1.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub parameters: std::collections::BTreeMap<String, i64>,
    /// A stable hash of the experiment spec that made it (absent in files from before it was
    /// recorded): a result file is never replaced by one of a different spec.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spec_key: Option<String>,
    /// What the rows' `accuracy` and `clean_accuracy` score (absent: accuracy).
    #[serde(default, skip_serializing_if = "Metric::is_accuracy")]
    pub metric: Metric,
}

/// Result files written before the initialisation was a setting all came from tch's layer defaults.
fn legacy_init() -> String {
    "tch".into()
}

impl ExperimentResult {
    /// The result of experiment `experiment` in this layout version ([`SCHEMA`]), scoring
    /// accuracy, with nothing else said yet: what every builder (each engine, each test) starts
    /// from and fills in (`ExperimentResult { rows, ..ExperimentResult::new(…) }`).
    pub fn new(experiment: &str, title: &str, table: TableKind) -> ExperimentResult {
        ExperimentResult {
            schema: crate::results::SCHEMA,
            experiment: experiment.into(),
            title: title.into(),
            table,
            init: String::new(),
            preset: String::new(),
            preset_changes: vec![],
            seeds: vec![],
            epochs: 0,
            epochs_by_norm: Default::default(),
            train_images: 0,
            test_images: 0,
            normalization: ([0.0; 3], [1.0; 3]),
            device: String::new(),
            threads: 0,
            rows: vec![],
            like_for_like: vec![],
            paper: vec![],
            boundary_rms: Default::default(),
            boundary_mean_share: Default::default(),
            parameters: Default::default(),
            spec_key: None,
            metric: Metric::Accuracy,
        }
    }

    /// Check every row's scores ([`check_score`], [`check_retained`]) before the result is written.
    pub fn check_values(&self) -> Result<(), crate::CoreError> {
        for r in self.rows.iter().chain(&self.like_for_like) {
            check_score(
                self.metric,
                "accuracy",
                r.accuracy,
                &self.experiment,
                &r.model_key,
            )?;
            check_score(
                self.metric,
                "clean accuracy",
                r.clean_accuracy,
                &self.experiment,
                &r.model_key,
            )?;
            check_retained(r.retained, &self.experiment, &r.model_key)?;
        }
        Ok(())
    }

    /// The CSV of the rows at the paper's budget reference (header + one line each; the
    /// like-for-like cells are in the JSON file only).
    pub fn to_csv(&self) -> String {
        let mut s = String::from(
            "experiment,preset,init,model_key,arch,depth,norm,condition,e0,penalty_reduction,seed,noise,sigma,boundaries,snr_matched,snr_scale,accuracy,clean_accuracy,retained\n",
        );
        for r in &self.rows {
            let opt = |v: Option<String>| v.unwrap_or_default();
            let t = crate::io::csv_text;
            s.push_str(&format!(
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.4},{:.4},{:.4}\n",
                t(&self.experiment),
                t(&self.preset),
                t(&self.init),
                t(&r.model_key),
                r.arch.map_or(wire::TORCHSCRIPT, ArchKind::name),
                opt(r.depth.map(|d| d.to_string())),
                r.norm.map_or("", Norm::name),
                r.condition.name(),
                opt(r.e0.map(|e| e.to_string())),
                wire::reduction_of(&r.condition).map_or("", PenaltyReduction::name),
                r.seed,
                r.noise.name(),
                r.level,
                r.boundaries.map_or(wire::SEAM, Boundaries::name),
                r.snr_matched,
                // One value per boundary, `;`-separated so the column stays one field.
                opt(r.snr_scale.as_ref().map(|v| v
                    .iter()
                    .map(|x| format!("{x:.6}"))
                    .collect::<Vec<_>>()
                    .join(";"))),
                r.accuracy,
                r.clean_accuracy,
                r.retained
            ));
        }
        s
    }
}

impl std::fmt::Display for RowNoise {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
