//! `ecnp verify`: a kept model re-scored on this machine against the numbers its results record.
//!
//! A kept model is checked as a reader would check it: its weights against the SHA-256 recorded
//! when it was saved, the data it was trained on against the copy here (the fingerprint in its
//! key), then its clean accuracy on the test set its results used and every headline cell of its
//! results (σ = [`HEADLINE_SIGMA`], each noise kind that is not an attack, raw and SNR-matched,
//! the signal's budget, one draw) evaluated again with the same seeded noise. The same weights and
//! the same noise give the same decisions up to rounding: a sample whose two largest logits lie
//! within [`eval::NEAR_TIE`] of each other may flip when the reductions are summed in another order
//! (another CPU, another thread count), and no other may. So each cell's tolerance is those near
//! ties, counted on this machine, as percentage points of the test set; a deviation beyond it is
//! a changed file or a changed computation, never numerics.

use ecnp_core::NoiseKind;
use ecnp_core::noise::{Boundaries, BudgetRef};
use ecnp_core::results::{ResultRow, RowNoise};

use crate::checkpoint;
use crate::data::prepared::Which;
use crate::error::VisionError;
use crate::eval::{self, Cell};
use crate::run::Context;

/// The σ of the headline cells checked: every paper claim of Experiments 1–4 and the controls is
/// read at 0.2 (Exp 2's at 0.1 too, on the same models, which 0.2 already covers).
pub const HEADLINE_SIGMA: f64 = 0.2;

/// One cell re-scored.
#[derive(Clone, Debug, PartialEq)]
pub struct CellCheck {
    /// What the cell is (`clean`, `gaussian σ = 0.2 at the first boundary`, …).
    pub what: String,
    /// The accuracy (%) the results keep.
    pub kept: f64,
    /// The accuracy (%) measured here.
    pub here: f64,
    /// How far rounding alone may move it here (pp): the near ties among its decisions.
    pub tolerance: f64,
}

impl CellCheck {
    /// |here − kept| in pp.
    pub fn deviation(&self) -> f64 {
        (self.here - self.kept).abs()
    }

    /// Whether the deviation is within what rounding explains.
    pub fn holds(&self) -> bool {
        self.deviation() <= self.tolerance + 1e-9
    }
}

/// A kept model re-scored.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelCheck {
    /// The model's key.
    pub key: String,
    /// Its cells, the clean one first.
    pub cells: Vec<CellCheck>,
}

/// The cells of `rows` (one model's kept rows, from any of its experiments) that are re-scored:
/// the headline σ, no attack, the signal's budget, one draw; each label once.
fn headline_cells(rows: &[ResultRow]) -> Vec<(Cell, &ResultRow)> {
    let mut out: Vec<(Cell, &ResultRow)> = vec![];
    for r in rows {
        let RowNoise::Noise(kind) = r.noise else {
            continue;
        };
        if kind.is_attack()
            || r.level != HEADLINE_SIGMA
            || !r.budget.is_signal()
            || r.draws.is_some()
        {
            continue;
        }
        let cell = Cell {
            noise: kind,
            sigma: r.level,
            boundaries: r.boundaries.unwrap_or(Boundaries::First),
            snr_matched: r.snr_matched,
            budget: BudgetRef::Signal,
        };
        if !out.iter().any(|(c, _)| c.label("") == cell.label("")) {
            out.push((cell, r));
        }
    }
    out
}

/// Re-score kept model `key` of `ctx.out` on the test set its results used (`test_per_class`
/// images of each class, or all) in evaluation batches of `batch` (its experiment's: the noise
/// of a cell with several boundaries is drawn batch by batch, so the batch size is part of the
/// draw), against its kept `rows`.
pub fn check_model(
    ctx: &mut Context<'_>,
    key: &str,
    rows: &[ResultRow],
    test_per_class: Option<usize>,
    batch: i64,
) -> Result<ModelCheck, VisionError> {
    let (meta, _vs, net) = checkpoint::load(&ctx.out, key, ctx.device)?;
    if meta.config.data_fingerprint != ctx.fingerprint {
        return Err(VisionError::ModelFile {
            path: ctx.out.model(key),
            why: format!(
                "trained on CIFAR-10 with fingerprint {}, but the copy here has {}: check it with `ecnp data check` (or point --data-dir at the official copy)",
                meta.config.data_fingerprint, ctx.fingerprint
            ),
        });
    }
    let condition = &meta.config.condition;
    let (images, labels) = ctx.images(Which::Test, test_per_class);
    let front = eval::front(net.as_ref(), condition, &images, &labels, batch);
    let pp = |ties: Option<i64>, n: i64| ties.map_or(0.0, |t| 100.0 * t as f64 / n as f64);
    let clean_cell = Cell {
        noise: NoiseKind::Gaussian,
        sigma: 0.0,
        boundaries: Boundaries::First,
        snr_matched: false,
        budget: BudgetRef::Signal,
    };
    let clean = eval::score(net.as_ref(), condition, &front, &clean_cell, None, 0)?;
    let kept_clean = rows
        .first()
        .map_or(meta.clean_test_acc, |r| r.clean_accuracy);
    let mut cells = vec![CellCheck {
        what: "clean".into(),
        kept: kept_clean,
        here: clean.accuracy,
        tolerance: pp(clean.near_ties, clean.n),
    }];
    for (cell, row) in headline_cells(rows) {
        let seed = eval::draw_seed(meta.config.seed, key, &cell, 0);
        let s = eval::score(
            net.as_ref(),
            condition,
            &front,
            &cell,
            row.snr_scale.as_deref().filter(|_| cell.snr_matched),
            seed,
        )?;
        let what = format!(
            "{} σ = {}{} at {} boundary",
            cell.noise,
            cell.sigma,
            if cell.snr_matched {
                " (SNR-matched)"
            } else {
                ""
            },
            cell.boundaries.name()
        );
        cells.push(CellCheck {
            what,
            kept: row.accuracy,
            here: s.accuracy,
            tolerance: pp(s.near_ties, s.n),
        });
    }
    Ok(ModelCheck {
        key: key.to_string(),
        cells,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cell_holds_within_its_near_ties_and_fails_beyond() {
        let c = CellCheck {
            what: "clean".into(),
            kept: 76.06,
            here: 76.08,
            tolerance: 0.03,
        };
        assert!(c.holds() && (c.deviation() - 0.02).abs() < 1e-12);
        assert!(
            !CellCheck {
                here: 77.06,
                ..c.clone()
            }
            .holds(),
            "a result moved by 1 pp is no rounding"
        );
        assert!(
            CellCheck {
                here: 76.06,
                tolerance: 0.0,
                ..c
            }
            .holds(),
            "equal is equal"
        );
    }

    #[test]
    fn only_the_headline_cells_without_attacks_draws_or_other_budgets_are_rescored() {
        let row = |noise: NoiseKind, level: f64| ResultRow {
            model_key: "k".into(),
            arch: None,
            depth: Some(2),
            norm: None,
            width: None,
            condition: ecnp_core::results::RowCondition::BASELINE,
            e0: None,
            seed: 1,
            noise: RowNoise::Noise(noise),
            level,
            boundaries: Some(Boundaries::First),
            snr_matched: false,
            budget: BudgetRef::Signal,
            snr_scale: None,
            accuracy: 10.0,
            clean_accuracy: 50.0,
            retained: 20.0,
            draws: None,
            non_finite: None,
        };
        let rows = vec![
            row(NoiseKind::Gaussian, 0.2),
            row(NoiseKind::Gaussian, 0.2),
            row(NoiseKind::Gaussian, 0.5),
            row(NoiseKind::Pgd, 0.2),
            row(NoiseKind::Dropout, 0.2),
            ResultRow {
                budget: BudgetRef::Centred,
                ..row(NoiseKind::GaussianEnergy, 0.2)
            },
        ];
        let picked: Vec<String> = headline_cells(&rows)
            .iter()
            .map(|(c, _)| c.label("k"))
            .collect();
        assert_eq!(picked, ["k/gaussian/0.2/first", "k/dropout/0.2/first"]);
    }
}
