//! The vision experiments' result (Experiments 1–4, 6, the controls, `ecnp seam eval`): one
//! [`ResultRow`] per measured cell, the paper's values beside them as [`PaperPoint`]s.

use serde::{Deserialize, Serialize};

use super::{Metric, TableKind, check_retained, check_score, legacy_schema};

/// One measured cell: a trained model evaluated under one noise setting.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResultRow {
    /// Key of the trained model.
    pub model_key: String,
    /// Architecture name (`pipeline`, `resnet18`).
    pub arch: String,
    /// Pipeline depth, where it applies.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<usize>,
    /// ResNet normalisation (`bn` / `none`), where it applies.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub norm: Option<String>,
    /// ResNet-18's channel multiplier, in a width study's rows (absent elsewhere: the result's
    /// preset changes say the one width).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width: Option<f64>,
    /// Condition name.
    pub condition: String,
    /// Energy budget of the condition where it has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub e0: Option<f64>,
    /// The penalty's batch reduction (`batch_mean` / `batch_sum`) for penalty rows; absent in
    /// files written before it was a setting, which all used the batch mean.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub penalty_reduction: Option<String>,
    /// Training seed.
    pub seed: u64,
    /// Noise kind name.
    pub noise: String,
    /// Noise level.
    pub sigma: f64,
    /// `first` or `every`.
    pub boundaries: String,
    /// Whether σ was scaled per condition to a matched SNR.
    #[serde(default)]
    pub snr_matched: bool,
    /// For SNR-matched cells, what σ was multiplied by at each boundary: the model's clean
    /// per-dimension RMS there (mean over the test images).
    #[serde(default, skip_serializing_if = "Option::is_none")]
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
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub draws: Option<Draws>,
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
    /// Training epochs actually run.
    pub epochs: usize,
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
    /// The measured cells.
    pub rows: Vec<ResultRow>,
    /// The paper's values for the same cells.
    pub paper: Vec<PaperPoint>,
    /// Each model's clean per-dimension RMS at each boundary (mean over the test images), by model
    /// key: the feature scale that a fixed σ is measured against.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub boundary_rms: std::collections::BTreeMap<String, Vec<f64>>,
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
    /// Check every row's scores ([`check_score`], [`check_retained`]) before the result is written.
    pub fn check_values(&self) -> Result<(), crate::CoreError> {
        for r in &self.rows {
            check_score(self.metric, "accuracy", r.accuracy, &self.experiment, &r.model_key)?;
            check_score(self.metric, "clean accuracy", r.clean_accuracy, &self.experiment, &r.model_key)?;
            check_retained(r.retained, &self.experiment, &r.model_key)?;
        }
        Ok(())
    }

    /// The CSV of the rows (header + one line each).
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
                t(&r.arch),
                opt(r.depth.map(|d| d.to_string())),
                t(&opt(r.norm.clone())),
                t(&r.condition),
                opt(r.e0.map(|e| e.to_string())),
                t(&opt(r.penalty_reduction.clone())),
                r.seed,
                t(&r.noise),
                r.sigma,
                t(&r.boundaries),
                r.snr_matched,
                // One value per boundary, `;`-separated so the column stays one field.
                opt(r.snr_scale.as_ref().map(|v| v.iter().map(|x| format!("{x:.6}")).collect::<Vec<_>>().join(";"))),
                r.accuracy,
                r.clean_accuracy,
                r.retained
            ));
        }
        s
    }
}
