//! A result slot: `results/<experiment>.json` (and its CSV) of one run folder, claimed by one spec.
//!
//! Every engine that writes an [`ExperimentResult`] (the grid, the modular one, `ecnp seam eval`)
//! first takes its slot with [`RunDir::result_slot`], before anything trains, and writes through
//! it at the end: a folder holding another spec's result is refused at once, not after hours of
//! training, and one experiment's result never silently replaces another's.

use std::path::PathBuf;

use thiserror::Error;

use super::ExperimentResult;
use crate::RunDir;

/// Why a result slot cannot be taken or written.
#[derive(Debug, Error)]
pub enum SlotError {
    /// The slot holds a file that is not a result this build can read.
    #[error("{}: not a readable result file ({why}); move it away and run again", path.display())]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// The parser's reason.
        why: String,
    },
    /// The slot holds the result of a different spec under the same experiment name.
    #[error("{}: made by a different {name} spec (key {found}, this one {key}); move it away or use another --out", path.display())]
    OtherSpec {
        /// The file.
        path: PathBuf,
        /// The experiment's name.
        name: String,
        /// The key of the spec that made the file.
        found: String,
        /// The key of the spec of this run.
        key: String,
    },
    /// A result handed to a slot that is not its own (an engine's bug, never a user's input).
    #[error(
        "result {experiment} (spec key {found:?}) was handed to the slot of {name} (key {key})"
    )]
    NotThisSlot {
        /// The result's experiment.
        experiment: String,
        /// The result's spec key.
        found: Option<String>,
        /// The slot's experiment.
        name: String,
        /// The slot's spec key.
        key: String,
    },
    /// A non-finite or out-of-range score: a misfit input or a bug, refused, never written.
    #[error(transparent)]
    Values(#[from] crate::CoreError),
    /// The file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
}

/// The slot of experiment `name` for the spec keyed `key`: free, from before spec keys, or
/// holding this very spec's result. Made by [`RunDir::result_slot`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ResultSlot {
    run: RunDir,
    name: String,
    key: String,
}

impl RunDir {
    /// Take the slot `results/<name>.json` for the spec keyed `key`: it is absent, predates spec
    /// keys, or was made by the same spec. Anything else is an error that names the file.
    pub fn result_slot(&self, name: &str, key: &str) -> Result<ResultSlot, SlotError> {
        let path = self.result_json(name);
        let bytes = match std::fs::read(&path) {
            Ok(b) => Some(b),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(source) => return Err(SlotError::Io { path, source }),
        };
        if let Some(bytes) = bytes {
            let old: ExperimentResult =
                serde_json::from_slice(&bytes).map_err(|e| SlotError::Unreadable {
                    path: path.clone(),
                    why: e.to_string(),
                })?;
            if let Some(found) = old.spec_key.filter(|k| k != key) {
                return Err(SlotError::OtherSpec {
                    path,
                    name: name.to_string(),
                    found,
                    key: key.to_string(),
                });
            }
        }
        Ok(ResultSlot {
            run: self.clone(),
            name: name.to_string(),
            key: key.to_string(),
        })
    }
}

impl ResultSlot {
    /// The experiment whose slot this is.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The key of the spec that holds it.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// Write `result` as `results/<name>.json` and `.csv`, each atomically, once its values are
    /// checked ([`ExperimentResult::check_values`]). The result must be this slot's: its
    /// experiment and spec key.
    pub fn write(&self, result: &ExperimentResult) -> Result<(), SlotError> {
        if result.experiment != self.name || result.spec_key.as_deref() != Some(self.key.as_str()) {
            return Err(SlotError::NotThisSlot {
                experiment: result.experiment.clone(),
                found: result.spec_key.clone(),
                name: self.name.clone(),
                key: self.key.clone(),
            });
        }
        result.check_values()?;
        let json = serde_json::to_vec_pretty(result).expect("a result serialises");
        self.run
            .write_result(&self.name, &json, result.to_csv().as_bytes())
            .map_err(|(path, source)| SlotError::Io { path, source })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(name: &str, key: &str) -> ExperimentResult {
        let mut r: ExperimentResult = serde_json::from_value(serde_json::json!({
            "experiment": name, "title": "t", "table": "seeds", "preset": "smoke", "preset_changes": [],
            "seeds": [42], "epochs": 1, "train_images": 10, "test_images": 10, "normalization": [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]],
            "device": "Cpu", "threads": 1, "rows": [], "paper": []
        }))
        .unwrap();
        r.spec_key = Some(key.to_string());
        r
    }

    #[test]
    fn a_slot_takes_its_own_spec_and_refuses_another() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::new(dir.path());
        // Free: taken, written, taken again by the same spec.
        let slot = run.result_slot("exp1", "aaaa").unwrap();
        slot.write(&result("exp1", "aaaa")).unwrap();
        assert!(run.result_csv("exp1").exists());
        run.result_slot("exp1", "aaaa").unwrap();
        // Another spec of the same experiment is refused, naming the file and both keys.
        let e = run.result_slot("exp1", "bbbb").unwrap_err().to_string();
        assert!(
            e.contains(
                "results/exp1.json: made by a different exp1 spec (key aaaa, this one bbbb)"
            ),
            "{e}"
        );
        // A result that is not the slot's is never written.
        assert!(matches!(
            slot.write(&result("exp2", "aaaa")),
            Err(SlotError::NotThisSlot { .. })
        ));
        assert!(matches!(
            slot.write(&result("exp1", "cccc")),
            Err(SlotError::NotThisSlot { .. })
        ));
        // A file from before spec keys is taken; an unreadable one is refused.
        let mut old = result("exp3", "x");
        old.spec_key = None;
        run.write_result("exp3", &serde_json::to_vec(&old).unwrap(), b"")
            .unwrap();
        run.result_slot("exp3", "dddd").unwrap();
        std::fs::write(run.result_json("exp4"), b"{").unwrap();
        assert!(matches!(
            run.result_slot("exp4", "eeee"),
            Err(SlotError::Unreadable { .. })
        ));
    }
}
