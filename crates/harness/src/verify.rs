//! `ecnp verify`: every kept model of one or more run folders (`measured/paper`, `measured/quick`)
//! re-scored on this machine, and every number its results keep at the headline σ compared with
//! what this machine gives back ([`ecnp_vision::verify`]: the tolerance of each cell is its near
//! ties, the decisions rounding alone may flip). A changed weight byte, a result value edited by
//! hand, a different copy of CIFAR-10 or a changed computation fails it, naming the file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ecnp_core::RunDir;
use ecnp_core::progress::Progress;
use ecnp_core::results::{AnyResult, ResultRow, TableKind};
use ecnp_vision::compute::Compute;
use ecnp_vision::run::{Context, fingerprint};
use ecnp_vision::verify::{CellCheck, check_model};

use crate::error::HarnessError;
use crate::robot::RobotRun;
use ecnp_core::registry::Engine;

/// One kept model: its rows over every experiment that reports it, and its test set.
struct Kept {
    experiments: Vec<String>,
    rows: Vec<ResultRow>,
    test_images: usize,
    /// The evaluation batch of the first experiment that reports it (part of a multi-boundary
    /// cell's draw).
    batch: i64,
}

/// The grid experiments' models of run folder `run`, by key (Exp 6's and `ecnp seam eval`'s rows
/// are other engines' and are not re-scored here).
fn kept_models(run: &Path) -> Result<BTreeMap<String, Kept>, HarnessError> {
    let mut kept: BTreeMap<String, Kept> = BTreeMap::new();
    for r in ecnp_report::read::read_results(run)? {
        let AnyResult::Vision(r) = r else { continue };
        if matches!(r.table, TableKind::Seam | TableKind::SeamEval) {
            continue;
        }
        let batch = ecnp_vision::experiment::load(&r.experiment, None)?
            .eval
            .batch;
        for row in &r.rows {
            let k = kept.entry(row.model_key.clone()).or_insert_with(|| Kept {
                experiments: vec![],
                rows: vec![],
                test_images: r.test_images,
                batch,
            });
            if !k.experiments.contains(&r.experiment) {
                k.experiments.push(r.experiment.clone());
            }
            k.rows.push(row.clone());
        }
    }
    Ok(kept)
}

/// What verify found over every run folder: per experiment, its models, cells and the cell that
/// deviates most beside its tolerance.
#[derive(Debug, Default)]
pub struct Summary {
    /// Models re-scored.
    pub models: usize,
    /// Cells compared.
    pub cells: usize,
    /// Robot trials run again and found as kept.
    pub trials: usize,
    /// Per `<run>: <experiment>`: (models, cells, largest deviation, its tolerance).
    pub by_experiment: BTreeMap<String, (usize, usize, f64, f64)>,
    /// Each failure, with its file.
    pub failures: Vec<String>,
}

/// Re-score every kept model of `runs` on CIFAR-10 from `data_dir` (found or fetched as every
/// command does) with `compute`; Ok when every cell holds, else [`HarnessError::Verify`] naming
/// the first failure (each one is also printed as it is found).
pub fn verify(
    runs: &[PathBuf],
    data_dir: Option<&Path>,
    compute: &Compute,
    progress: &mut dyn Progress,
) -> Result<Summary, HarnessError> {
    let (device, threads) = compute.setup()?;
    let (_source, cifar) = ecnp_vision::data::ensure(data_dir, progress)?;
    let norm = cifar.train.channel_stats();
    let fp = fingerprint(&cifar);
    let prepared = ecnp_vision::data::prepared::Prepared::open_in_cache(&cifar, &norm, &fp);
    let mut summary = Summary::default();
    for run in runs {
        let kept = kept_models(run)?;
        let mut ctx = Context {
            out: RunDir::new(run),
            data: &cifar,
            norm,
            fingerprint: fp.clone(),
            prepared: &prepared,
            device,
            threads,
            progress: &mut *progress,
        };
        ctx.progress.line(&format!(
            "verify {}: {} kept models",
            run.display(),
            kept.len()
        ));
        for (key, k) in &kept {
            let per_class = (k.test_images != cifar.test.len()).then_some(k.test_images / 10);
            let check = match check_model(&mut ctx, key, &k.rows, per_class, k.batch) {
                Ok(c) => c,
                Err(e) => {
                    let why = format!(
                        "{}: model {key} ({}): {e}",
                        run.display(),
                        k.experiments.join(", ")
                    );
                    ctx.progress.line(&format!("  FAILED {why}"));
                    summary.failures.push(why);
                    continue;
                }
            };
            summary.models += 1;
            summary.cells += check.cells.len();
            let worst = check
                .cells
                .iter()
                .max_by(|a, b| {
                    (a.deviation() - a.tolerance).total_cmp(&(b.deviation() - b.tolerance))
                })
                .cloned();
            for e in &k.experiments {
                let s = summary
                    .by_experiment
                    .entry(format!("{}: {e}", run.display()))
                    .or_insert((0, 0, 0.0, 0.0));
                s.0 += 1;
                s.1 += check.cells.len();
                if let Some(w) = &worst
                    && w.deviation() >= s.2
                {
                    (s.2, s.3) = (w.deviation(), w.tolerance);
                }
            }
            for c in check.cells.iter().filter(|c| !c.holds()) {
                let why = format!(
                    "{}: model {key} ({}), {}: kept {:.2} %, here {:.2} % (rounding explains ±{:.2} pp); see {}",
                    run.display(),
                    k.experiments.join(", "),
                    c.what,
                    c.kept,
                    c.here,
                    c.tolerance,
                    RunDir::new(run).results().display()
                );
                ctx.progress.line(&format!("  FAILED {why}"));
                summary.failures.push(why);
            }
            ctx.progress.line(&format!(
                "  {key} ({}): {}",
                k.experiments.join(", "),
                line(&check.cells)
            ));
        }
    }
    for run in runs {
        verify_robot(run, &mut summary, progress)?;
    }
    for (e, (models, cells, dev, tol)) in &summary.by_experiment {
        progress.line(&format!("{e}: {models} models, {cells} cells; largest deviation {dev:.2} pp (rounding explains ±{tol:.2} pp there)"));
    }
    match summary.failures.first() {
        None => {
            let trials = if summary.trials == 0 {
                String::new()
            } else {
                format!(", and {} robot trials bit for bit", summary.trials)
            };
            progress.line(&format!(
                "verify: every kept number checked ({} cells of {} models{trials}) is given back here within rounding",
                summary.cells, summary.models
            ));
            Ok(summary)
        }
        Some(first) => Err(HarnessError::Verify {
            count: summary.failures.len(),
            first: first.clone(),
        }),
    }
}

/// Trials of each robot result run again per cell: Exp 5 is deterministic, so one a cell (the
/// first of its first run) checks every cell's settings, noise stream, seam and calibration in
/// seconds (two a cell, with the workspace grids' 78 cells, took verify past its 10 minutes).
pub const ROBOT_TRIALS_PER_CELL: u64 = 1;

/// The registry's robot run that wrote the result named `result`: its file's experiment and the
/// grasp attempts of a sensitivity run (`exp5_attempts3` is exp5.toml at 3 attempts).
pub fn robot_run_of(result: &str) -> Option<(&'static str, Option<usize>)> {
    ecnp_core::registry::ids()
        .filter_map(|id| ecnp_core::registry::find(id).ok())
        .find_map(|e| {
            let Engine::Robot { max_attempts } = e.engine else {
                return None;
            };
            let base = e.file.and_then(|f| f.strip_suffix(".toml")).unwrap_or(e.id);
            if max_attempts.is_empty() {
                (base == result).then_some((base, None))
            } else {
                max_attempts
                    .iter()
                    .find(|n| ecnp_core::registry::attempts_run_name(base, **n) == result)
                    .map(|n| (base, Some(*n)))
            }
        })
}

/// Every robot result of `run` checked by the robot binary ([`ROBOT_TRIALS_PER_CELL`] kept trials
/// of each cell run again, compared bit for bit); a failure is counted in `summary` and named.
fn verify_robot(
    run: &Path,
    summary: &mut Summary,
    progress: &mut dyn Progress,
) -> Result<(), HarnessError> {
    for r in ecnp_report::read::read_results(run)? {
        let AnyResult::Robot(r) = r else { continue };
        let Some((experiment, max_attempts)) = robot_run_of(&r.experiment) else {
            continue;
        };
        let preset: ecnp_core::Preset = r.preset.parse()?;
        let args = RobotRun {
            preset,
            out: run,
            model_dir: None,
            experiments_dir: None,
            threads: None,
            max_attempts,
            experiment,
        }
        .verify_args(ROBOT_TRIALS_PER_CELL);
        progress.line(&format!(
            "verify {}: {} ({} kept trials a cell run again)",
            run.display(),
            r.experiment,
            ROBOT_TRIALS_PER_CELL
        ));
        match crate::robot::delegate(&args) {
            Ok(()) => summary.trials += r.cells.len() * ROBOT_TRIALS_PER_CELL as usize,
            Err(e) => summary
                .failures
                .push(format!("{}: {}: {e}", run.display(), r.experiment)),
        }
    }
    Ok(())
}

/// A model's cells in one line: the clean one and the largest deviation.
fn line(cells: &[CellCheck]) -> String {
    let clean = &cells[0];
    let worst = cells.iter().map(CellCheck::deviation).fold(0.0, f64::max);
    format!(
        "clean {:.2} % kept, {:.2} % here; {} cells, largest deviation {worst:.2} pp",
        clean.kept,
        clean.here,
        cells.len()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_robot_result_is_found_in_the_registry_with_its_attempts() {
        assert_eq!(robot_run_of("exp5"), Some(("exp5", None)));
        assert_eq!(robot_run_of("exp5_attempts3"), Some(("exp5", Some(3))));
        assert_eq!(robot_run_of("exp5_camera"), Some(("exp5_camera", None)));
        // Not a robot run of the registry (the tolerance map has a kind of its own; a vision id).
        assert_eq!(robot_run_of("exp5_attempts7"), None);
        assert_eq!(robot_run_of("exp1"), None);
    }
}
