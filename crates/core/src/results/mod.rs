//! The result files every experiment writes and the report reads: plain data, no tensors.
//!
//! `results/<exp>.json` is one [`ExperimentResult`]; the CSV beside it has one line per
//! [`ResultRow`]. The paper's reported values travel with the result as [`PaperPoint`]s so that a
//! table can put them beside ours without knowing the paper.

use serde::{Deserialize, Serialize};

pub use crate::condition::PENALTY_SUM;

mod any;
mod robot;
mod slot;
mod theory;
mod vision;
pub mod wire;

pub use any::{AnyResult, NotAResult, ResultKind};
pub use robot::{
    CoverageLook, CoverageMap, PerceptionErrors, RobotCell, RobotPairs, RobotPaperPoint,
    RobotResult, RobotWorkspace,
};
pub use slot::{ResultSlot, SlotError};
pub use theory::{AttenuationRow, CompoundingRow, TheoryResult};
pub use vision::{Draws, ExperimentResult, PaperPoint, ResultRow, RowCondition, RowNoise};

pub(crate) use crate::schema::legacy_schema;
pub use crate::schema::{SCHEMA, check_schema};

crate::closed_set! {
    /// What a result's rows score: `accuracy` and `clean_accuracy` hold a top-1 accuracy in % (every
    /// experiment of the paper), or a mean squared error (`ecnp seam eval --metric mse`).
    #[derive(Default)]
    pub enum Metric: "metric" {
        /// Top-1 accuracy (%) against class-index labels.
        #[default]
        Accuracy => "accuracy",
        /// Mean squared error against targets of the outputs' shape.
        Mse => "mse",
    }
}

impl Metric {
    /// Whether it is the default, accuracy (result files leave it out then).
    pub fn is_accuracy(&self) -> bool {
        *self == Metric::Accuracy
    }
}

/// Check one measured score before anything writes it: finite, and an accuracy within [0, 100]
/// (an MSE ≥ 0). `what` names the value in the error.
pub fn check_score(
    metric: Metric,
    what: &'static str,
    value: f64,
    experiment: &str,
    model_key: &str,
) -> Result<(), crate::CoreError> {
    let bad = |why| {
        Err(crate::CoreError::BadValue {
            experiment: experiment.into(),
            model_key: model_key.into(),
            what,
            value,
            why,
        })
    };
    if !value.is_finite() {
        return bad("is not finite");
    }
    match metric {
        Metric::Accuracy if !(0.0..=100.0).contains(&value) => {
            bad("is no accuracy (outside [0, 100] %)")
        }
        Metric::Mse if value < 0.0 => bad("is no squared error (negative)"),
        _ => Ok(()),
    }
}

/// Retained accuracy, the paper's measure: `score / clean × 100`, and 0 for a model with no clean
/// accuracy (nothing to retain).
pub fn retained(score: f64, clean: f64) -> f64 {
    if clean > 0.0 {
        100.0 * score / clean
    } else {
        0.0
    }
}

/// Check a retained value `100·score(σ)/score(0)` (or its inverse for MSE): finite and ≥ 0.
pub fn check_retained(
    value: f64,
    experiment: &str,
    model_key: &str,
) -> Result<(), crate::CoreError> {
    let bad = |why| {
        Err(crate::CoreError::BadValue {
            experiment: experiment.into(),
            model_key: model_key.into(),
            what: "retained",
            value,
            why,
        })
    };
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retained_is_the_share_of_the_clean_score_and_nothing_without_one() {
        assert_eq!(retained(30.0, 60.0), 50.0);
        assert_eq!(retained(0.0, 0.0), 0.0);
    }

    #[test]
    fn scores_are_checked_before_anything_is_written() {
        assert!(check_score(Metric::Accuracy, "accuracy", 100.0, "e", "k").is_ok());
        assert!(check_score(Metric::Accuracy, "accuracy", 0.0, "e", "k").is_ok());
        let err = check_score(Metric::Accuracy, "accuracy", 853.125, "seam", "k")
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "seam: accuracy = 853.125 of model k is no accuracy (outside [0, 100] %); nothing written"
        );
        assert!(
            check_score(Metric::Accuracy, "clean accuracy", f64::NAN, "e", "k")
                .unwrap_err()
                .to_string()
                .contains("is not finite")
        );
        // An MSE may exceed 100, never be negative.
        assert!(check_score(Metric::Mse, "accuracy", 853.125, "e", "k").is_ok());
        assert!(check_score(Metric::Mse, "accuracy", -1.0, "e", "k").is_err());
        assert!(check_retained(108.8, "e", "k").is_ok());
        assert!(
            check_retained(f64::INFINITY, "e", "k").is_err()
                && check_retained(-0.5, "e", "k").is_err()
        );
        assert_eq!("mse".parse::<Metric>().unwrap(), Metric::Mse);
        assert!(
            "auc"
                .parse::<Metric>()
                .unwrap_err()
                .to_string()
                .contains("expected one of: accuracy, mse")
        );
    }

    #[test]
    fn a_row_condition_has_one_name_and_a_reduction_only_on_the_penalty() {
        use crate::condition::{ConditionKind, PenaltyReduction};
        assert_eq!(
            RowCondition::trained(ConditionKind::Penalty, PenaltyReduction::BatchSum).name(),
            PENALTY_SUM
        );
        assert_eq!(
            RowCondition::trained(ConditionKind::Baseline, PenaltyReduction::BatchSum),
            RowCondition::BASELINE
        );
        assert_eq!(
            RowCondition::parse_trained("penalty").unwrap(),
            RowCondition::PENALTY
        );
        assert_eq!(
            RowCondition::parse_trained(PENALTY_SUM).unwrap().kind(),
            Some(ConditionKind::Penalty)
        );
        assert!(RowCondition::parse_trained("seam_batchnorm").is_err());
        assert_eq!(
            RowCondition::Seam(crate::SeamCondition::Batchnorm).name(),
            "seam_batchnorm"
        );
        assert_eq!(RowNoise::Change(crate::SeamChange::Gain).kind(), None);
        assert!(RowNoise::Noise(crate::NoiseKind::PgdTransfer).is_attack());
    }

    #[test]
    fn csv_has_one_line_per_row() {
        let row = ResultRow {
            model_key: "k".into(),
            arch: Some(crate::arch::ArchKind::Pipeline),
            depth: Some(2),
            norm: None,
            width: None,
            condition: RowCondition::trained(crate::ConditionKind::Baseline, Default::default()),
            e0: None,
            seed: 42,
            noise: RowNoise::Noise(crate::NoiseKind::Gaussian),
            level: 0.1,
            boundaries: Some(crate::noise::Boundaries::First),
            snr_matched: false,
            budget: Default::default(),
            snr_scale: None,
            accuracy: 50.0,
            clean_accuracy: 80.0,
            retained: 62.5,
            draws: None,
            non_finite: None,
        };
        let r = ExperimentResult {
            init: "pytorch".into(),
            preset: "smoke".into(),
            seeds: vec![42],
            epochs: 1,
            train_images: 10,
            test_images: 10,
            normalization: ([0.5; 3], [0.25; 3]),
            device: "cpu".into(),
            threads: 2,
            rows: vec![row.clone(), row],
            ..ExperimentResult::new("exp1", "t", TableKind::Seeds)
        };
        let csv = r.to_csv();
        assert_eq!(csv.lines().count(), 3);
        assert!(
            csv.lines()
                .nth(1)
                .unwrap()
                .ends_with("first,false,,50.0000,80.0000,62.5000")
        );
        let mut snr = r.clone();
        snr.rows[0].snr_matched = true;
        snr.rows[0].snr_scale = Some(vec![0.5, 1.25]);
        let line = snr.to_csv().lines().nth(1).unwrap().to_string();
        assert!(
            line.ends_with("first,true,0.500000;1.250000,50.0000,80.0000,62.5000"),
            "{line}"
        );
        assert_eq!(
            line.split(',').count(),
            snr.to_csv().lines().next().unwrap().split(',').count()
        );
        assert!(line.starts_with("exp1,smoke,pytorch,k,"), "{line}");
    }

    #[test]
    fn files_from_before_the_init_setting_read_as_tch() {
        let mut v = serde_json::to_value(ExperimentResult {
            init: "pytorch".into(),
            preset: "quick".into(),
            epochs: 3,
            device: "Cpu".into(),
            threads: 2,
            ..ExperimentResult::new("exp1", "t", TableKind::Seeds)
        })
        .unwrap();
        v.as_object_mut().unwrap().remove("init");
        v.as_object_mut().unwrap().remove("schema");
        let old: ExperimentResult = serde_json::from_value(v).unwrap();
        assert_eq!(
            (old.init.as_str(), old.schema),
            ("tch", 1),
            "files without them are tch-init, layout 1"
        );
        assert!(check_schema(SCHEMA, "f").is_ok() && check_schema(1, "f").is_ok());
        assert!(
            check_schema(SCHEMA + 1, "f")
                .unwrap_err()
                .contains("upgrade ecnp")
        );
    }
}
