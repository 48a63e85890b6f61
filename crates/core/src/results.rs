//! The result files every experiment writes and the report reads: plain data, no tensors.
//!
//! `results/<exp>.json` is one [`ExperimentResult`]; the CSV beside it has one line per
//! [`ResultRow`]. The paper's reported values travel with the result as [`PaperPoint`]s so that a
//! table can put them beside ours without knowing the paper.

use serde::{Deserialize, Serialize};

pub use crate::condition::PENALTY_SUM;

/// The version of the result files' layout this build writes. Files without one are version 1
/// (every reader here still reads them); a file of a newer version is refused with a message.
pub const SCHEMA: u32 = 2;

fn legacy_schema() -> u32 {
    1
}

/// Refuse a file written by a newer ecnp, whose fields this build cannot know.
pub fn check_schema(found: u32, what: &str) -> Result<(), String> {
    if found > SCHEMA {
        return Err(format!(
            "{what} has schema {found}, newer than this ecnp's {SCHEMA}: upgrade ecnp to read it (or rerun it with this one into another folder)"
        ));
    }
    Ok(())
}

/// What a result's rows score: `accuracy` and `clean_accuracy` hold a top-1 accuracy in % (every
/// experiment of the paper), or a mean squared error (`ecnp seam eval --metric mse`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    /// Top-1 accuracy (%) against class-index labels.
    #[default]
    Accuracy,
    /// Mean squared error against targets of the outputs' shape.
    Mse,
}

impl Metric {
    /// Both, in the order the command line lists them.
    pub const ALL: [Metric; 2] = [Metric::Accuracy, Metric::Mse];

    /// Its name on the command line and in result files.
    pub fn name(self) -> &'static str {
        match self {
            Metric::Accuracy => "accuracy",
            Metric::Mse => "mse",
        }
    }

    /// Whether it is the default, accuracy (result files leave it out then).
    pub fn is_accuracy(&self) -> bool {
        *self == Metric::Accuracy
    }
}

impl std::str::FromStr for Metric {
    type Err = String;

    fn from_str(s: &str) -> Result<Metric, String> {
        Metric::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| format!("unknown metric '{s}' (expected accuracy or mse)"))
    }
}

/// Check one measured score before anything writes it: finite, and an accuracy within [0, 100]
/// (an MSE ≥ 0). `what` names the value in the error.
pub fn check_score(metric: Metric, what: &'static str, value: f64, experiment: &str, model_key: &str) -> Result<(), crate::CoreError> {
    let bad = |why| Err(crate::CoreError::BadValue { experiment: experiment.into(), model_key: model_key.into(), what, value, why });
    if !value.is_finite() {
        return bad("is not finite");
    }
    match metric {
        Metric::Accuracy if !(0.0..=100.0).contains(&value) => bad("is no accuracy (outside [0, 100] %)"),
        Metric::Mse if value < 0.0 => bad("is no squared error (negative)"),
        _ => Ok(()),
    }
}

/// Check a retained value `100·score(σ)/score(0)` (or its inverse for MSE): finite and ≥ 0.
pub fn check_retained(value: f64, experiment: &str, model_key: &str) -> Result<(), crate::CoreError> {
    let bad = |why| Err(crate::CoreError::BadValue { experiment: experiment.into(), model_key: model_key.into(), what: "retained", value, why });
    if !value.is_finite() {
        return bad("is not finite");
    }
    if value < 0.0 {
        return bad("is negative");
    }
    Ok(())
}

/// Which table layout presents an experiment's rows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TableKind {
    /// Conditions × σ over seeds (Table 2).
    Seeds,
    /// Conditions × depth (Table 3).
    Depth,
    /// Conditions × noise kind (Table 4).
    Noise,
    /// ResNet-18 with and without BatchNorm (Tables 5–6).
    Resnet,
    /// Conditions × E0 (the budget sweep).
    E0,
    /// Seam conditions × what changed underneath the downstream module (Experiment 6).
    Seam,
    /// `ecnp seam eval` on someone's two modules: guards × σ per noise kind, no paper values.
    SeamEval,
    /// ResNet-18 at several widths: the conservation − baseline gap by width, per normalisation.
    Width,
}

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scores_are_checked_before_anything_is_written() {
        assert!(check_score(Metric::Accuracy, "accuracy", 100.0, "e", "k").is_ok());
        assert!(check_score(Metric::Accuracy, "accuracy", 0.0, "e", "k").is_ok());
        let err = check_score(Metric::Accuracy, "accuracy", 853.125, "seam", "k").unwrap_err().to_string();
        assert_eq!(err, "seam: accuracy = 853.125 of model k is no accuracy (outside [0, 100] %); nothing written");
        assert!(check_score(Metric::Accuracy, "clean accuracy", f64::NAN, "e", "k").unwrap_err().to_string().contains("is not finite"));
        // An MSE may exceed 100, never be negative.
        assert!(check_score(Metric::Mse, "accuracy", 853.125, "e", "k").is_ok());
        assert!(check_score(Metric::Mse, "accuracy", -1.0, "e", "k").is_err());
        assert!(check_retained(108.8, "e", "k").is_ok());
        assert!(check_retained(f64::INFINITY, "e", "k").is_err() && check_retained(-0.5, "e", "k").is_err());
        assert_eq!("mse".parse::<Metric>().unwrap(), Metric::Mse);
        assert!("auc".parse::<Metric>().unwrap_err().contains("expected accuracy or mse"));
    }

    #[test]
    fn csv_has_one_line_per_row() {
        let row = ResultRow {
            model_key: "k".into(),
            arch: "pipeline".into(),
            depth: Some(2),
            norm: None,
            width: None,
            condition: "baseline".into(),
            e0: None,
            penalty_reduction: None,
            seed: 42,
            noise: "gaussian".into(),
            sigma: 0.1,
            boundaries: "first".into(),
            snr_matched: false,
            snr_scale: None,
            accuracy: 50.0,
            clean_accuracy: 80.0,
            retained: 62.5,
            draws: None,
        };
        let r = ExperimentResult {
            experiment: "exp1".into(),
            schema: crate::results::SCHEMA,
            title: "t".into(),
            table: TableKind::Seeds,
            init: "pytorch".into(),
            preset: "smoke".into(),
            preset_changes: vec![],
            seeds: vec![42],
            epochs: 1,
            train_images: 10,
            test_images: 10,
            normalization: ([0.5; 3], [0.25; 3]),
            device: "cpu".into(),
            threads: 2,
            rows: vec![row.clone(), row],
            paper: vec![],
            boundary_rms: Default::default(),
            parameters: Default::default(),
            spec_key: None,
            metric: Metric::Accuracy,
        };
        let csv = r.to_csv();
        assert_eq!(csv.lines().count(), 3);
        assert!(csv.lines().nth(1).unwrap().ends_with("first,false,,50.0000,80.0000,62.5000"));
        let mut snr = r.clone();
        snr.rows[0].snr_matched = true;
        snr.rows[0].snr_scale = Some(vec![0.5, 1.25]);
        let line = snr.to_csv().lines().nth(1).unwrap().to_string();
        assert!(line.ends_with("first,true,0.500000;1.250000,50.0000,80.0000,62.5000"), "{line}");
        assert_eq!(line.split(',').count(), snr.to_csv().lines().next().unwrap().split(',').count());
        assert!(line.starts_with("exp1,smoke,pytorch,k,"), "{line}");
    }

    #[test]
    fn files_from_before_the_init_setting_read_as_tch() {
        let mut v = serde_json::to_value(ExperimentResult {
            experiment: "exp1".into(),
            schema: crate::results::SCHEMA,
            title: "t".into(),
            table: TableKind::Seeds,
            init: "pytorch".into(),
            preset: "quick".into(),
            preset_changes: vec![],
            seeds: vec![],
            epochs: 3,
            train_images: 0,
            test_images: 0,
            normalization: ([0.0; 3], [1.0; 3]),
            device: "Cpu".into(),
            threads: 2,
            rows: vec![],
            paper: vec![],
            boundary_rms: Default::default(),
            parameters: Default::default(),
            spec_key: None,
            metric: Metric::Accuracy,
        })
        .unwrap();
        v.as_object_mut().unwrap().remove("init");
        v.as_object_mut().unwrap().remove("schema");
        let old: ExperimentResult = serde_json::from_value(v).unwrap();
        assert_eq!((old.init.as_str(), old.schema), ("tch", 1), "files without them are tch-init, layout 1");
        assert!(check_schema(SCHEMA, "f").is_ok() && check_schema(1, "f").is_ok());
        assert!(check_schema(SCHEMA + 1, "f").unwrap_err().contains("upgrade ecnp"));
    }
}

/// One robot cell (noise kind, σ, seam): successes pooled over runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotCell {
    /// Noise kind name (`none` for the clean control).
    pub noise: String,
    /// σ, m.
    pub sigma: f64,
    /// `off` or `conservation`.
    pub seam: String,
    /// Verified grasps.
    pub successes: u64,
    /// Trials.
    pub trials: u64,
    /// Successes per run (seed), in run order.
    pub per_run: Vec<u64>,
    /// Cubes placed (reported, not the success criterion).
    pub placed: u64,
    /// Mean grasp attempts per trial.
    pub mean_attempts: f64,
    /// Wilson 95% interval of the success rate, lower end.
    pub wilson_lo: f64,
    /// Upper end.
    pub wilson_hi: f64,
}

/// A paper value for a robot cell: successes out of trials.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotPaperPoint {
    /// Noise kind name.
    pub noise: String,
    /// σ, m.
    pub sigma: f64,
    /// Seam.
    pub seam: String,
    /// Successes.
    pub successes: u64,
    /// Trials.
    pub trials: u64,
}

/// Everything Experiment 5 measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotResult {
    /// The layout version ([`SCHEMA`]; 1 when absent).
    #[serde(default = "legacy_schema")]
    pub schema: u32,
    /// `exp5`.
    pub experiment: String,
    /// Title.
    pub title: String,
    /// Preset.
    pub preset: String,
    /// What the preset changed.
    pub preset_changes: Vec<String>,
    /// Run seeds.
    pub seeds: Vec<u64>,
    /// Trials per cell per run.
    pub trials_per_run: u64,
    /// The calibrated E0 (m²).
    pub e0: f64,
    /// The clean cube position the calibration used.
    pub p_clean: [f64; 3],
    /// Grasp attempts allowed per trial.
    pub max_attempts: usize,
    /// Cells.
    pub cells: Vec<RobotCell>,
    /// The paper's Table 7.
    pub paper: Vec<RobotPaperPoint>,
}

/// Theorem 2.1 measured on one trained conservation pipeline at one σ (Gaussian noise at
/// boundary 0): means over the test images.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AttenuationRow {
    /// The model.
    pub model_key: String,
    /// Its condition (`conservation`, …).
    pub condition: String,
    /// Its energy budget E0.
    pub e0: f64,
    /// Its seed.
    pub seed: u64,
    /// Noise level.
    pub sigma: f64,
    /// Mean `E(ε)`.
    pub noise_energy: f64,
    /// Mean `E(s·ε)`, the noise left after the budget.
    pub conserved_energy: f64,
    /// Mean of the theorem's `E0·E(ε)/(E0 + E(ε))`.
    pub theorem_energy: f64,
    /// Mean per-sample ratio `E(s·ε)` / theorem.
    pub mean_ratio: f64,
    /// Share of samples with `E(s·ε)` at or below the theorem's value.
    pub share_within: f64,
    /// Share of samples strictly attenuated, `E(s·ε) < E(ε)`.
    pub share_attenuated: f64,
    /// Mean energy of the actual error after the budget, `E(B(x + ε) − x)`.
    pub error_energy: f64,
    /// Test images measured.
    pub samples: usize,
}

/// Eq. 1 measured on one trained baseline pipeline: Gaussian noise at boundary 0, its energy at
/// boundary `boundary` (after that many blocks) against the product of the blocks' squared
/// spectral norms (BatchNorm folded, evaluation mode).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CompoundingRow {
    /// The model.
    pub model_key: String,
    /// Its condition.
    pub condition: String,
    /// Pipeline depth.
    pub depth: usize,
    /// Its seed.
    pub seed: u64,
    /// Noise level at boundary 0.
    pub sigma: f64,
    /// Boundary index (0 = where the noise enters).
    pub boundary: usize,
    /// Mean noise energy `E(x̃_k − x_k)` there.
    pub noise_energy: f64,
    /// That mean over the mean `E(ε_0)`.
    pub measured_gain: f64,
    /// Eq. 1's factor `Π_{j ≤ k} σ_max(W_j)²`.
    pub bound_gain: f64,
    /// Share of samples whose noise energy is within Eq. 1's bound.
    pub share_within: f64,
}

/// The theory measured on a run's trained models (`results/theory.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TheoryResult {
    /// The layout version ([`SCHEMA`]; 1 when absent).
    #[serde(default = "legacy_schema")]
    pub schema: u32,
    /// `theory`.
    pub experiment: String,
    /// Preset of the models.
    pub preset: String,
    /// Their initialisation.
    pub init: String,
    /// What the preset changed (from the source experiments).
    pub preset_changes: Vec<String>,
    /// Test images per measurement.
    pub test_images: usize,
    /// Theorem 2.1 rows.
    pub attenuation: Vec<AttenuationRow>,
    /// Eq. 1 rows.
    pub compounding: Vec<CompoundingRow>,
}
