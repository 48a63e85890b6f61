//! A result row as files spell it: today's flat schema of names, which every file in `measured/`
//! was written in. [`ResultRow`] reads and writes through it, so the bytes of a file are the same
//! whichever side wrote them, and a name outside its closed set is refused on reading, once.

use serde::{Deserialize, Serialize};

use super::PENALTY_SUM;
use super::vision::{Draws, ResultRow, RowCondition, RowNoise};
use crate::arch::{ArchKind, Norm};
use crate::condition::{ConditionKind, PenaltyReduction};
use crate::noise::{Boundaries, NoiseKind};
use crate::seam::{GuardKind, SeamChange, SeamCondition};

/// `arch` of the rows of `ecnp seam eval`, whose modules are someone's own TorchScript files.
pub const TORCHSCRIPT: &str = "torchscript";

/// `boundaries` of the rows measured at the seam between two modules.
pub const SEAM: &str = "seam";

/// One row in the file's spelling.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RowWire {
    model_key: String,
    arch: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    depth: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    norm: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    width: Option<f64>,
    condition: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    e0: Option<f64>,
    /// Absent in files written before the reduction was a setting, which all used the batch mean.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    penalty_reduction: Option<String>,
    seed: u64,
    noise: String,
    sigma: f64,
    boundaries: String,
    #[serde(default)]
    snr_matched: bool,
    #[serde(default, skip_serializing_if = "crate::noise::BudgetRef::is_signal")]
    budget: crate::noise::BudgetRef,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    snr_scale: Option<Vec<f64>>,
    accuracy: f64,
    clean_accuracy: f64,
    retained: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    draws: Option<Draws>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    non_finite: Option<u64>,
}

/// The penalty reduction a row's file line carries: the penalty's, nothing for anything else.
pub fn reduction_of(condition: &RowCondition) -> Option<PenaltyReduction> {
    match *condition {
        RowCondition::Trained { reduction, .. } => reduction,
        _ => None,
    }
}

impl From<ResultRow> for RowWire {
    fn from(r: ResultRow) -> RowWire {
        RowWire {
            model_key: r.model_key,
            arch: r.arch.map_or(TORCHSCRIPT, ArchKind::name).into(),
            depth: r.depth,
            norm: r.norm.map(|n| n.name().into()),
            width: r.width,
            condition: r.condition.name().into(),
            e0: r.e0,
            penalty_reduction: reduction_of(&r.condition).map(|p| p.name().into()),
            seed: r.seed,
            noise: r.noise.name().into(),
            sigma: r.level,
            boundaries: r.boundaries.map_or(SEAM, Boundaries::name).into(),
            snr_matched: r.snr_matched,
            budget: r.budget,
            snr_scale: r.snr_scale,
            accuracy: r.accuracy,
            clean_accuracy: r.clean_accuracy,
            retained: r.retained,
            draws: r.draws,
            non_finite: r.non_finite,
        }
    }
}

/// Which of the three closed sets a row's `condition` and `noise` are in, from its `arch`.
enum Family {
    Trained(ArchKind),
    Seam(ArchKind),
    Guard,
}

impl TryFrom<RowWire> for ResultRow {
    type Error = String;

    fn try_from(w: RowWire) -> Result<ResultRow, String> {
        let at = |what: &str, e: &dyn std::fmt::Display| {
            format!("row of model {}: {what}: {e}", w.model_key)
        };
        let family = match w.arch.as_str() {
            TORCHSCRIPT => Family::Guard,
            a => match a.parse::<ArchKind>().map_err(|e| at("arch", &e))? {
                arch @ (ArchKind::Downstream | ArchKind::VitDownstream) => Family::Seam(arch),
                arch => Family::Trained(arch),
            },
        };
        let (arch, condition, noise, boundaries) = match family {
            Family::Trained(arch) => {
                let (kind, reduction) = match w.condition.as_str() {
                    PENALTY_SUM => (ConditionKind::Penalty, PenaltyReduction::BatchSum),
                    c => {
                        let kind = c
                            .parse::<ConditionKind>()
                            .map_err(|e| at("condition", &e))?;
                        let reduction = w
                            .penalty_reduction
                            .as_deref()
                            .map_or(Ok(PenaltyReduction::BatchMean), str::parse)
                            .map_err(|e| at("penalty_reduction", &e))?;
                        (kind, reduction)
                    }
                };
                let condition = RowCondition::trained(kind, reduction);
                // One spelling per condition: a reduction on a row that is no penalty, or a
                // `penalty` row that says batch_sum, is a file this build did not write.
                let written = reduction_of(&condition).map(PenaltyReduction::name);
                if condition.name() != w.condition
                    || (w.penalty_reduction.is_some() && w.penalty_reduction.as_deref() != written)
                {
                    return Err(at(
                        "condition",
                        &format!(
                            "'{}' with penalty_reduction {:?} is not one condition",
                            w.condition, w.penalty_reduction
                        ),
                    ));
                }
                let noise =
                    RowNoise::Noise(w.noise.parse::<NoiseKind>().map_err(|e| at("noise", &e))?);
                (
                    Some(arch),
                    condition,
                    noise,
                    Some(
                        w.boundaries
                            .parse::<Boundaries>()
                            .map_err(|e| at("boundaries", &e))?,
                    ),
                )
            }
            Family::Seam(arch) => {
                let seam = w
                    .condition
                    .parse::<SeamCondition>()
                    .map_err(|e| at("condition", &e))?;
                let change = w.noise.parse::<SeamChange>().map_err(|e| at("noise", &e))?;
                (
                    Some(arch),
                    RowCondition::Seam(seam),
                    RowNoise::Change(change),
                    None,
                )
            }
            Family::Guard => {
                let guard = w
                    .condition
                    .parse::<GuardKind>()
                    .map_err(|e| at("condition", &e))?;
                (
                    None,
                    RowCondition::Guard(guard),
                    RowNoise::Noise(w.noise.parse::<NoiseKind>().map_err(|e| at("noise", &e))?),
                    None,
                )
            }
        };
        if boundaries.is_none() && w.boundaries != SEAM {
            return Err(at(
                "boundaries",
                &format!("'{}' for a row at a seam (expected {SEAM})", w.boundaries),
            ));
        }
        let norm = match w.norm.as_deref() {
            None => None,
            Some(n) => Some(n.parse::<Norm>().map_err(|e| at("norm", &e))?),
        };
        Ok(ResultRow {
            model_key: w.model_key,
            arch,
            depth: w.depth,
            norm,
            width: w.width,
            condition,
            e0: w.e0,
            seed: w.seed,
            noise,
            level: w.sigma,
            boundaries,
            snr_matched: w.snr_matched,
            budget: w.budget,
            snr_scale: w.snr_scale,
            accuracy: w.accuracy,
            clean_accuracy: w.clean_accuracy,
            retained: w.retained,
            draws: w.draws,
            non_finite: w.non_finite,
        })
    }
}
