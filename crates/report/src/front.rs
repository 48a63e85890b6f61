//! The README's figures: drawn from the kept results by the report's own code and committed under
//! `docs/figures/`, so that the front page shows the answer before anything runs. `make report`
//! writes them again; a test fails when the committed copy differs from what the kept results
//! give, so the picture never drifts from the numbers.

use std::path::{Path, PathBuf};

use ecnp_core::results::AnyResult;

use crate::error::Result;
use crate::figures;
use crate::runs::Runs;

/// Write the README's figures from `runs` (each experiment at its most faithful preset) into
/// `dir`: Figure 1 (Experiments 1–3), as PNG and SVG. Returns the files written (none when
/// Exp 1–3 are missing).
pub fn write_front_figures(runs: &Runs, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(crate::ReportError::io(dir))?;
    let best = runs.best();
    let vision = |id: &str| match best.get(id) {
        Some(AnyResult::Vision(r)) => Some(r),
        _ => None,
    };
    let f1 = figures::figure1(dir, vision("exp1"), vision("exp2"), vision("exp3"))?;
    Ok(f1.into_iter().flat_map(|f| [f.png, f.svg]).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_committed_front_figure_is_what_the_kept_results_draw() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let runs = Runs::read(&[root.join("measured/paper"), root.join("measured/quick")]).unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let written = write_front_figures(&runs, tmp.path()).unwrap();
        assert_eq!(written.len(), 2);
        for svg in written {
            let name = svg.file_name().unwrap();
            let committed = root.join("docs/figures").join(name);
            let (ours, kept) = (
                std::fs::read(&svg).unwrap(),
                std::fs::read(&committed).unwrap_or_default(),
            );
            assert!(
                ours == kept,
                "{} differs from what measured/ draws: run `make report` and commit it",
                committed.display()
            );
        }
    }
}
