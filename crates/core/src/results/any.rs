//! A result file of any kind, told apart by its shape and parsed by that kind's schema alone.

use super::{ExperimentResult, RobotResult, TheoryResult};
use crate::tolerance::ToleranceResult;

/// Which kind a result file is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResultKind {
    /// Experiments 1–4, 6, the controls, `ecnp seam eval`: its `rows`.
    Vision,
    /// Experiment 5: its `cells`.
    Robot,
    /// The theory: its `attenuation` rows.
    Theory,
    /// Experiment 5's tolerance map: its `points`.
    Tolerance,
}

impl ResultKind {
    /// The field only this kind's files have: what a file is told apart by. Every kind has been
    /// written with it since its first version, so every file ever written is told apart.
    pub fn marker(self) -> &'static str {
        match self {
            ResultKind::Vision => "rows",
            ResultKind::Robot => "cells",
            ResultKind::Theory => "attenuation",
            ResultKind::Tolerance => "points",
        }
    }

    /// Every kind, in the order a file is tried against their markers.
    pub const ALL: [ResultKind; 4] = [
        ResultKind::Vision,
        ResultKind::Robot,
        ResultKind::Theory,
        ResultKind::Tolerance,
    ];
}

/// A result file of any kind.
#[derive(Clone, Debug, PartialEq)]
pub enum AnyResult {
    /// Experiments 1–4, 6, the controls.
    Vision(ExperimentResult),
    /// Experiment 5.
    Robot(RobotResult),
    /// The theory measured on trained models.
    Theory(TheoryResult),
    /// Experiment 5's controller tolerance map and its predictions.
    Tolerance(ToleranceResult),
}

/// Why bytes are not a result file.
#[derive(Debug, thiserror::Error)]
pub enum NotAResult {
    /// Not a JSON object at all.
    #[error("not a JSON object: {0}")]
    NotJson(#[source] serde_json::Error),
    /// A JSON object without any kind's marker field.
    #[error("no field rows, cells, attenuation or points: not a result of any kind")]
    UnknownKind,
    /// A file of a known kind that its schema does not read.
    #[error("a {kind:?} result its schema does not read: {source}")]
    Malformed {
        /// The kind its marker names.
        kind: ResultKind,
        /// What the parser said.
        #[source]
        source: serde_json::Error,
    },
}

impl AnyResult {
    /// Parse a result file's JSON: its kind from its marker field ([`ResultKind::marker`]), then
    /// that kind's schema, so that an error is the one of the schema the file was meant to have.
    pub fn from_json(bytes: &[u8]) -> Result<AnyResult, NotAResult> {
        let value: serde_json::Map<String, serde_json::Value> =
            serde_json::from_slice(bytes).map_err(NotAResult::NotJson)?;
        let kind = ResultKind::ALL
            .into_iter()
            .find(|k| value.contains_key(k.marker()))
            .ok_or(NotAResult::UnknownKind)?;
        let value = serde_json::Value::Object(value);
        let malformed = |source| NotAResult::Malformed { kind, source };
        Ok(match kind {
            ResultKind::Vision => {
                AnyResult::Vision(serde_json::from_value(value).map_err(malformed)?)
            }
            ResultKind::Robot => {
                AnyResult::Robot(serde_json::from_value(value).map_err(malformed)?)
            }
            ResultKind::Theory => {
                AnyResult::Theory(serde_json::from_value(value).map_err(malformed)?)
            }
            ResultKind::Tolerance => {
                AnyResult::Tolerance(serde_json::from_value(value).map_err(malformed)?)
            }
        })
    }

    /// Its kind.
    pub fn kind(&self) -> ResultKind {
        match self {
            AnyResult::Vision(_) => ResultKind::Vision,
            AnyResult::Robot(_) => ResultKind::Robot,
            AnyResult::Theory(_) => ResultKind::Theory,
            AnyResult::Tolerance(_) => ResultKind::Tolerance,
        }
    }

    /// The version of the layout it was written in.
    pub fn schema(&self) -> u32 {
        match self {
            AnyResult::Vision(v) => v.schema,
            AnyResult::Robot(v) => v.schema,
            AnyResult::Theory(v) => v.schema,
            AnyResult::Tolerance(v) => v.schema,
        }
    }

    /// The vision result, if it is one.
    pub fn as_vision(&self) -> Option<&ExperimentResult> {
        match self {
            AnyResult::Vision(v) => Some(v),
            _ => None,
        }
    }

    /// The robot result, if it is one.
    pub fn as_robot(&self) -> Option<&RobotResult> {
        match self {
            AnyResult::Robot(r) => Some(r),
            _ => None,
        }
    }

    /// The preset it was measured at (`paper`, `quick`, `smoke`).
    pub fn preset(&self) -> &str {
        match self {
            AnyResult::Vision(v) => &v.preset,
            AnyResult::Robot(r) => &r.preset,
            AnyResult::Theory(t) => &t.preset,
            AnyResult::Tolerance(t) => &t.preset,
        }
    }

    /// The experiment id.
    pub fn id(&self) -> &str {
        match self {
            AnyResult::Vision(v) => &v.experiment,
            AnyResult::Robot(r) => &r.experiment,
            AnyResult::Theory(t) => &t.experiment,
            AnyResult::Tolerance(t) => &t.experiment,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_is_told_apart_by_its_marker_and_read_by_that_schema_only() {
        let t = ToleranceResult::new("quick", [0.5, 0.0, 0.42], 0.43, 2);
        let bytes = serde_json::to_vec(&t).unwrap();
        let back = AnyResult::from_json(&bytes).unwrap();
        assert_eq!(
            (back.kind(), back.id(), back.preset()),
            (ResultKind::Tolerance, t.experiment.as_str(), "quick")
        );
        assert_eq!(back, AnyResult::Tolerance(t));
        // A vision file with one bad field: the vision schema's own error, not another kind's.
        let err = AnyResult::from_json(br#"{"rows": 3}"#).unwrap_err();
        assert!(
            matches!(
                err,
                NotAResult::Malformed {
                    kind: ResultKind::Vision,
                    ..
                }
            ),
            "{err}"
        );
        assert!(matches!(
            AnyResult::from_json(br#"{"other": 1}"#),
            Err(NotAResult::UnknownKind)
        ));
        assert!(matches!(
            AnyResult::from_json(b"{"),
            Err(NotAResult::NotJson(_))
        ));
        assert!(matches!(
            AnyResult::from_json(b"[1]"),
            Err(NotAResult::NotJson(_))
        ));
    }
}
