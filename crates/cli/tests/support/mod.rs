//! Helpers shared by the integration tests that compare run folders.

use std::path::{Path, PathBuf};

/// The results, evaluations and weights under `dir` (relative path → bytes): what two runs of the
/// same grid must agree on byte for byte (model metadata records wall-clock time, so models are
/// compared by their weights).
pub fn outcome(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = vec![];
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().map(|e| e.unwrap().path()) {
            let rel = e.strip_prefix(dir).unwrap().to_path_buf();
            if e.is_dir() {
                stack.push(e);
            } else if rel.starts_with("results")
                || rel.starts_with("evals")
                || rel.ends_with("model.safetensors")
            {
                out.push((rel, std::fs::read(&e).unwrap()));
            }
        }
    }
    out.sort();
    out
}
