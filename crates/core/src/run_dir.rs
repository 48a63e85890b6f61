//! A run folder's layout: the one place that knows where each kind of file lives.
//!
//! Every engine (the grid, the modular and the robot one), the harness, the report and the CLI
//! reach a run folder's files through [`RunDir`], so the layout below is written down once:
//!
//! ```text
//! <out>/results/<experiment>.json, .csv   one result per experiment (see crate::results)
//! <out>/models/<key>/                     a finished model (model.safetensors, meta.json, …)
//! <out>/models/.<key>.partial/epoch-<n>/  the snapshots of a model in training
//! <out>/evals/<key>.json                  what is measured of one model so far
//! <out>/evals/<key>.seam-calibration.json the E0 calibrated on upstream model <key> (Exp 6)
//! <out>/locks/                            the per-model locks of every process sharing <out>
//! <out>/robot/<experiment>-trials.jsonl   the robot's trial log, one line per finished trial
//! <out>/seam/<name>.calibration.json      the calibrated E0 of `ecnp seam eval`
//! <out>/slurm/<submission>/               one Slurm submission: its script, request, logs
//! <out>/report/                           the HTML page and its figures
//! ```

use std::path::{Path, PathBuf};

/// A run folder (`--out`): the paths of its parts, its locks and its atomic writers.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    /// The run folder at `root` (nothing is created).
    pub fn new(root: impl Into<PathBuf>) -> RunDir {
        RunDir { root: root.into() }
    }

    /// The folder itself.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `results/`: one JSON (and CSV) per experiment.
    pub fn results(&self) -> PathBuf {
        self.root.join("results")
    }

    /// `results/<name>.json`.
    pub fn result_json(&self, name: &str) -> PathBuf {
        self.results().join(format!("{name}.json"))
    }

    /// `results/<name>.csv`.
    pub fn result_csv(&self, name: &str) -> PathBuf {
        self.results().join(format!("{name}.csv"))
    }

    /// `models/`: the finished models, and the snapshots of those in training.
    pub fn models(&self) -> PathBuf {
        self.root.join("models")
    }

    /// `models/<key>/`: model `key` once finished.
    pub fn model(&self, key: &str) -> PathBuf {
        self.models().join(key)
    }

    /// `models/.<key>.partial/`: the per-epoch snapshots of model `key` while it trains (hidden,
    /// so that a listing of finished models never counts it).
    pub fn snapshots(&self, key: &str) -> PathBuf {
        self.models().join(format!(".{key}.partial"))
    }

    /// `evals/<key>.json`: what is measured of model `key` so far.
    pub fn evals(&self, key: &str) -> PathBuf {
        self.evals_dir().join(format!("{key}.json"))
    }

    /// `evals/<key>.seam-calibration.json`: the seam's E0 calibrated on upstream model `key`
    /// (Experiment 6), kept beside its evaluations.
    pub fn seam_calibration(&self, key: &str) -> PathBuf {
        self.evals_dir()
            .join(format!("{key}.seam-calibration.json"))
    }

    /// `evals/`: what is measured of each model.
    fn evals_dir(&self) -> PathBuf {
        self.root.join("evals")
    }

    /// `locks/`: the per-model locks.
    pub fn locks(&self) -> PathBuf {
        self.root.join("locks")
    }

    /// `robot/`: the robot's trial logs and their locks.
    pub fn robot(&self) -> PathBuf {
        self.root.join("robot")
    }

    /// `seam/<name>.calibration.json`: the E0 that `ecnp seam eval` calibrated for `name`.
    pub fn calibration(&self, name: &str) -> PathBuf {
        self.root
            .join("seam")
            .join(format!("{name}.calibration.json"))
    }

    /// `slurm/`: one folder per Slurm submission (its script, request, task logs and statuses).
    pub fn slurm(&self) -> PathBuf {
        self.root.join("slurm")
    }

    /// `report/`: the page and its figures.
    pub fn report(&self) -> PathBuf {
        self.root.join("report")
    }

    /// Model `key`'s lock: the one writer of that model among every process sharing this folder.
    /// Calls `waiting` once if another process holds it, then waits.
    pub fn lock_model(
        &self,
        key: &str,
        waiting: &mut dyn FnMut(),
    ) -> std::io::Result<crate::io::WorkLock> {
        crate::io::WorkLock::acquire(&self.locks(), key, waiting)
    }

    /// Model `key`'s lock if no other process holds it now, else None.
    pub fn try_lock_model(&self, key: &str) -> std::io::Result<Option<crate::io::WorkLock>> {
        crate::io::WorkLock::try_acquire(&self.locks(), key)
    }

    /// Remove what killed processes left half-written in `models/`, `evals/`, `results/` and
    /// `seam/` (their temporaries whose process is gone; a live process's are left alone).
    pub fn remove_stale_temporaries(&self) {
        for dir in [
            self.models(),
            self.evals_dir(),
            self.results(),
            self.root.join("seam"),
        ] {
            crate::io::remove_stale_temporaries(&dir);
        }
    }

    /// Remove every temporary of model `key` in `models/` and `evals/`, whichever process (on
    /// whichever machine) left it: only for the holder of the model's lock.
    pub fn remove_temporaries_of(&self, key: &str) {
        for dir in [self.models(), self.evals_dir()] {
            crate::io::remove_temporaries_of(&dir, key);
        }
    }

    /// Write experiment `name`'s result, JSON then CSV, each atomically (a reader never sees half
    /// a file; a crash between the two leaves the JSON, from which the CSV can be written again).
    /// Returns the path that failed with its error.
    pub fn write_result(
        &self,
        name: &str,
        json: &[u8],
        csv: &[u8],
    ) -> Result<(), (PathBuf, std::io::Error)> {
        for (path, bytes) in [(self.result_json(name), json), (self.result_csv(name), csv)] {
            crate::io::write_atomic(&path, bytes).map_err(|e| (path, e))?;
        }
        Ok(())
    }
}

impl AsRef<Path> for RunDir {
    fn as_ref(&self) -> &Path {
        &self.root
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layout_is_the_documented_one() {
        let d = RunDir::new("/runs/q");
        assert_eq!(
            d.result_json("exp1"),
            Path::new("/runs/q/results/exp1.json")
        );
        assert_eq!(d.result_csv("exp1"), Path::new("/runs/q/results/exp1.csv"));
        assert_eq!(d.model("ab12"), Path::new("/runs/q/models/ab12"));
        assert_eq!(
            d.snapshots("ab12"),
            Path::new("/runs/q/models/.ab12.partial")
        );
        assert_eq!(d.evals("ab12"), Path::new("/runs/q/evals/ab12.json"));
        assert_eq!(
            d.seam_calibration("ab12"),
            Path::new("/runs/q/evals/ab12.seam-calibration.json")
        );
        assert_eq!(d.locks(), Path::new("/runs/q/locks"));
        assert_eq!(
            d.calibration("mine"),
            Path::new("/runs/q/seam/mine.calibration.json")
        );
        assert_eq!(d.slurm(), Path::new("/runs/q/slurm"));
        assert_eq!(d.report(), Path::new("/runs/q/report"));
        assert_eq!(d.robot(), Path::new("/runs/q/robot"));
    }

    #[test]
    fn a_result_is_written_whole_and_a_failure_names_its_file() {
        let tmp = tempfile::tempdir().unwrap();
        let d = RunDir::new(tmp.path());
        d.write_result("exp9", b"{}", b"a,b\n").unwrap();
        assert_eq!(std::fs::read(d.result_json("exp9")).unwrap(), b"{}");
        assert_eq!(std::fs::read(d.result_csv("exp9")).unwrap(), b"a,b\n");
        // A file where the results folder should be: the error names the JSON it could not write.
        let blocked = RunDir::new(tmp.path().join("blocked"));
        std::fs::write(tmp.path().join("blocked"), b"").unwrap();
        let (path, _) = blocked.write_result("exp9", b"{}", b"").unwrap_err();
        assert_eq!(path, blocked.result_json("exp9"));
    }
}
