//! Reading a run folder's result files: one file, or every `results/*.json` of a folder.

use std::path::Path;

use ecnp_core::RunDir;
use ecnp_core::results::AnyResult;

use crate::error::{ReportError, Result};

/// Read one result file, refusing one of a newer layout than this build writes.
pub fn read_result(path: &Path) -> Result<AnyResult> {
    let bytes = std::fs::read(path).map_err(ReportError::io(path))?;
    let r = AnyResult::from_json(&bytes).map_err(|source| ReportError::NotAResult {
        path: path.to_path_buf(),
        source,
    })?;
    ecnp_core::results::check_schema(r.schema(), "the file").map_err(|why| {
        ReportError::NewerSchema {
            path: path.to_path_buf(),
            why,
        }
    })?;
    Ok(r)
}

/// Read every `results/*.json` of the run folder `run`, in file-name order.
pub fn read_results(run: &Path) -> Result<Vec<AnyResult>> {
    let dir = RunDir::new(run).results();
    let rd = std::fs::read_dir(&dir).map_err(|source| ReportError::NoResultsFolder {
        path: dir.clone(),
        source,
    })?;
    let mut paths: Vec<std::path::PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    paths.sort();
    let mut out: Vec<AnyResult> = vec![];
    let mut seen: Vec<(String, std::path::PathBuf)> = vec![];
    for p in paths {
        let r = read_result(&p)?;
        if let Some((_, first)) = seen.iter().find(|(id, _)| id == r.id()) {
            return Err(ReportError::Twice {
                first: first.clone(),
                second: p,
                id: r.id().to_string(),
            });
        }
        seen.push((r.id().to_string(), p.clone()));
        out.push(r);
    }
    // Checked after every file is read, so that two files claiming one experiment are named together.
    for (id, p) in &seen {
        if p.file_stem().is_none_or(|s| s.to_string_lossy() != *id) {
            return Err(ReportError::Misnamed {
                path: p.clone(),
                id: id.clone(),
            });
        }
    }
    if out.is_empty() {
        return Err(ReportError::NoResults(dir));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{result, row};

    #[test]
    fn reading_results_names_what_is_wrong() {
        use crate::error::ReportError;
        let tmp = tempfile::tempdir().unwrap();
        let run = tmp.path();
        let err = read_results(run).unwrap_err();
        assert!(
            matches!(err, ReportError::NoResultsFolder { .. })
                && err.to_string().ends_with(
                    "results: cannot read the results folder (run `ecnp reproduce` first)"
                ),
            "{err}"
        );
        std::fs::create_dir_all(run.join("results")).unwrap();
        assert!(matches!(
            read_results(run).unwrap_err(),
            ReportError::NoResults(_)
        ));
        let mut r = result(vec![row("baseline", 1, 0.0, 100.0)]);
        r.experiment = "exp1".into();
        std::fs::write(
            run.join("results/exp1.json"),
            serde_json::to_vec(&r).unwrap(),
        )
        .unwrap();
        std::fs::write(run.join("results/exp1.csv"), "not read").unwrap();
        let back = read_results(run).unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].as_vision(), Some(&r));
        let mut newer = r.clone();
        newer.schema = ecnp_core::results::SCHEMA + 1;
        std::fs::write(
            run.join("results/exp1.json"),
            serde_json::to_vec(&newer).unwrap(),
        )
        .unwrap();
        assert!(
            read_results(run)
                .unwrap_err()
                .to_string()
                .contains("newer than this ecnp's"),
            "a newer layout is refused"
        );
        std::fs::write(
            run.join("results/exp1.json"),
            serde_json::to_vec(&r).unwrap(),
        )
        .unwrap();
        std::fs::write(run.join("results/broken.json"), "{").unwrap();
        let err = read_results(run).unwrap_err();
        assert!(
            err.to_string()
                .ends_with("results/broken.json: not an ecnp result file"),
            "{err}"
        );
        assert!(
            std::error::Error::source(&err).is_some(),
            "the parser's message is kept as the cause"
        );
        // A file renamed by hand: its content is exp1's, its name says exp2.
        std::fs::remove_file(run.join("results/broken.json")).unwrap();
        std::fs::copy(run.join("results/exp1.json"), run.join("results/exp2.json")).unwrap();
        let err = read_results(run).unwrap_err().to_string();
        assert!(
            err.contains("results/exp1.json and ")
                && err.ends_with("results/exp2.json: two results of exp1 in one folder; keep one"),
            "{err}"
        );
        std::fs::remove_file(run.join("results/exp1.json")).unwrap();
        let err = read_results(run).unwrap_err().to_string();
        assert!(err.ends_with("results/exp2.json: holds the result of exp1, not of exp2; rename it to exp1.json or move it away"), "{err}");
        std::fs::rename(run.join("results/exp2.json"), run.join("results/exp1.json")).unwrap();
        std::fs::write(run.join("results/broken.json"), "{").unwrap();
        // A file of a known kind that its schema does not read: the cause names the kind.
        std::fs::write(run.join("results/broken.json"), br#"{"cells": 3}"#).unwrap();
        let err = read_results(run).unwrap_err();
        assert!(
            std::error::Error::source(&err)
                .unwrap()
                .to_string()
                .starts_with("a Robot result its schema does not read"),
            "{err}"
        );
    }
}
