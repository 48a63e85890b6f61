//! Several run folders read as one, so that a report can stand on the paper preset's results
//! where they exist and on a reduced preset's elsewhere (`ecnp report --results measured/paper
//! --results measured/quick`). Every result keeps its own preset; nothing is mixed inside a table.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ecnp_core::preset::Preset;

use crate::error::Result;
use crate::read::read_results;
use ecnp_core::results::AnyResult;

/// The results of one or more run folders.
#[derive(Clone, Debug, PartialEq)]
pub struct Runs {
    /// The folders, as given.
    pub folders: Vec<PathBuf>,
    /// Every result of every folder, in folder order; an experiment id appears at most once per
    /// preset (the first folder given wins).
    pub all: Vec<AnyResult>,
}

/// How faithful a result's preset is to the paper's protocol: `paper` above `quick` above
/// `smoke`; a preset this ecnp does not know ranks below them all.
pub fn fidelity(r: &AnyResult) -> Option<Preset> {
    r.preset().parse().ok()
}

impl Runs {
    /// Read the results of every folder in `folders` (each must hold some: the error names the
    /// one that does not).
    pub fn read(folders: &[PathBuf]) -> Result<Runs> {
        let mut all: Vec<AnyResult> = vec![];
        for f in folders {
            for r in read_results(f)? {
                if !all
                    .iter()
                    .any(|x| x.id() == r.id() && x.preset() == r.preset())
                {
                    all.push(r);
                }
            }
        }
        Ok(Runs {
            folders: folders.to_vec(),
            all,
        })
    }

    /// One folder's results.
    pub fn one(folder: &Path) -> Result<Runs> {
        Runs::read(&[folder.to_path_buf()])
    }

    /// Results already in memory, as if read from folder `folder`.
    pub fn from_results(folder: &Path, results: Vec<AnyResult>) -> Runs {
        Runs {
            folders: vec![folder.to_path_buf()],
            all: results,
        }
    }

    /// Per experiment id, the result of the most faithful preset among the folders.
    pub fn best(&self) -> BTreeMap<String, AnyResult> {
        let mut best: BTreeMap<String, AnyResult> = BTreeMap::new();
        for r in &self.all {
            match best.get(r.id()) {
                Some(b) if fidelity(b) >= fidelity(r) => {}
                _ => {
                    best.insert(r.id().to_string(), r.clone());
                }
            }
        }
        best
    }

    /// The presets present, most faithful first.
    pub fn presets(&self) -> Vec<String> {
        let mut p: Vec<&AnyResult> = vec![];
        for r in &self.all {
            if !p.iter().any(|x| x.preset() == r.preset()) {
                p.push(r);
            }
        }
        p.sort_by_key(|r| std::cmp::Reverse(fidelity(r)));
        p.into_iter().map(|r| r.preset().to_string()).collect()
    }

    /// The results of one preset, by experiment id.
    pub fn of_preset(&self, preset: &str) -> BTreeMap<String, AnyResult> {
        self.all
            .iter()
            .filter(|r| r.preset() == preset)
            .map(|r| (r.id().to_string(), r.clone()))
            .collect()
    }

    /// The folders as one line of text (for a page's or a document's header).
    pub fn describe(&self) -> String {
        self.folders
            .iter()
            .map(|f| f.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{result, row};

    fn write(dir: &Path, id: &str, preset: &str, retained: f64) {
        let mut r = result(vec![
            row("baseline", 1, 0.0, 100.0),
            row("baseline", 1, 0.2, retained),
        ]);
        r.experiment = id.into();
        r.preset = preset.into();
        let p = dir.join("results").join(format!("{id}.json"));
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, serde_json::to_vec(&r).unwrap()).unwrap();
    }

    fn retained(r: &AnyResult) -> f64 {
        r.as_vision().unwrap().rows[1].retained
    }

    #[test]
    fn the_paper_preset_wins_wherever_it_exists_and_the_rest_keeps_its_own() {
        let (quick, paper) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        write(quick.path(), "exp1", "quick", 67.0);
        write(quick.path(), "exp4", "quick", 40.0);
        write(paper.path(), "exp1", "paper", 35.0);
        // The order of the folders does not matter: the preset does.
        for folders in [
            vec![quick.path().to_path_buf(), paper.path().to_path_buf()],
            vec![paper.path().to_path_buf(), quick.path().to_path_buf()],
        ] {
            let runs = Runs::read(&folders).unwrap();
            let best = runs.best();
            assert_eq!(
                (best["exp1"].preset(), retained(&best["exp1"])),
                ("paper", 35.0)
            );
            assert_eq!(
                (best["exp4"].preset(), retained(&best["exp4"])),
                ("quick", 40.0)
            );
            assert_eq!(runs.presets(), ["paper", "quick"]);
            assert_eq!(runs.of_preset("quick").len(), 2);
            assert_eq!(runs.of_preset("paper").keys().collect::<Vec<_>>(), ["exp1"]);
        }
    }

    #[test]
    fn within_one_preset_the_first_folder_given_wins_and_a_folder_without_results_is_named() {
        let (a, b, empty) = (
            tempfile::tempdir().unwrap(),
            tempfile::tempdir().unwrap(),
            tempfile::tempdir().unwrap(),
        );
        write(a.path(), "exp1", "quick", 60.0);
        write(b.path(), "exp1", "quick", 70.0);
        let runs = Runs::read(&[b.path().to_path_buf(), a.path().to_path_buf()]).unwrap();
        assert_eq!(runs.all.len(), 1);
        assert_eq!(retained(&runs.best()["exp1"]), 70.0);
        let err = Runs::read(&[a.path().to_path_buf(), empty.path().to_path_buf()])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains(&empty.path().display().to_string()) && err.contains("results"),
            "{err}"
        );
    }
}
