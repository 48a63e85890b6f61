//! Like for like (docs/protocol.md, "Like for like"): every guard's cells with the budget measured
//! on (a) the seam's signal, the paper's protocol; (b) the upstream module's raw output, where the
//! perturbation then lands, the same tensor for every guard; (c) the signal less its per-sample
//! mean. A guard beats another like for like only where it does at (b) and (c) too; the mean's
//! share of the energy says why (a) and (c) differ.

use ecnp_core::noise::BudgetRef;
use ecnp_core::results::{ExperimentResult, ResultRow, RowCondition, RowNoise};
use ecnp_core::stats::mean;

use super::cells::{distinct, distinct_sorted, mean_std, notes, sigma_key};
use crate::table::Table;

/// The three references in the order the tables print them.
const REFERENCES: [BudgetRef; 3] = [BudgetRef::Signal, BudgetRef::Upstream, BudgetRef::Centred];

/// Mean retained % over seeds of the cells of `condition`, `noise`, σ mode and σ at `budget`
/// (`None` where it was not measured).
fn cell(
    result: &ExperimentResult,
    condition: RowCondition,
    noise: RowNoise,
    snr: bool,
    sigma: f64,
    budget: BudgetRef,
) -> Option<f64> {
    let rows: &[ResultRow] = if budget.is_signal() {
        &result.rows
    } else {
        &result.like_for_like
    };
    let v: Vec<f64> = rows
        .iter()
        .filter(|r| {
            r.condition == condition
                && r.noise == noise
                && r.snr_matched == snr
                && r.level.to_bits() == sigma.to_bits()
                && r.budget == budget
        })
        .map(|r| r.retained)
        .collect();
    mean(&v).ok()
}

/// Retained % at the three budget references side by side: one row per noise kind, σ mode and
/// condition, one column per σ, each cell `signal / upstream / centred` (means over seeds); None
/// for a result without like-for-like cells.
pub fn like_for_like_table(result: &ExperimentResult) -> Option<Table> {
    if result.like_for_like.is_empty() {
        return None;
    }
    let conditions = distinct(&result.rows, |r| r.condition);
    let sigmas = distinct_sorted(result.like_for_like.iter().map(|r| r.level));
    let header = ["noise", "condition"]
        .into_iter()
        .map(String::from)
        .chain(sigmas.iter().map(|s| format!("σ = {}", sigma_key(*s))))
        .collect();
    let mut rows = vec![];
    for (noise, snr) in distinct(&result.like_for_like, |r| (r.noise, r.snr_matched)) {
        let mode = if snr { "matched" } else { "raw" };
        for c in &conditions {
            let mut row = vec![format!("{} ({mode})", noise.name()), c.name().to_string()];
            for &sigma in &sigmas {
                let v: Vec<String> = REFERENCES
                    .iter()
                    .map(|&b| {
                        cell(result, *c, noise, snr, sigma, b)
                            .map_or("–".into(), |m| format!("{m:.1}"))
                    })
                    .collect();
                row.push(v.join(" / "));
            }
            rows.push(row);
        }
    }
    let mut notes = notes(result);
    notes.push(
        "retained % (mean over seeds) as signal / upstream / centred, the budget measured on: the seam's signal after the entry operator (the paper's protocol, ε = σ‖x‖) / the upstream module's raw output, where the perturbation then lands before the entry operator (ε = σ‖f‖: the same tensor for every guard) / the signal less its per-sample mean (ε = σ‖x − mean(x)‖); matched: σ × that reference's clean per-dimension RMS"
            .into(),
    );
    Some(Table {
        title: format!(
            "{} — like for like: the budget on the signal / the upstream output / the centred signal",
            result.title
        ),
        notes,
        header,
        rows,
    })
}

/// Each condition's per-sample mean share of the clean energy at each boundary,
/// `d·mean(x)²/‖x‖²` (mean over test images; mean ± sd over seeds); None where not measured.
pub fn mean_share_table(result: &ExperimentResult) -> Option<Table> {
    let width = result.boundary_mean_share.values().map(Vec::len).max()?;
    let header = std::iter::once("condition".to_string())
        .chain((0..width).map(|b| format!("boundary {b}")))
        .collect();
    let mut rows = vec![];
    for c in distinct(&result.rows, |r| r.condition) {
        let keys = distinct(&result.rows, |r| {
            (r.condition == c).then(|| r.model_key.clone())
        });
        let shares: Vec<&Vec<f64>> = keys
            .iter()
            .flatten()
            .filter_map(|k| result.boundary_mean_share.get(k))
            .collect();
        let mut row = vec![c.name().to_string()];
        for b in 0..width {
            let v: Vec<f64> = shares
                .iter()
                .filter_map(|s| s.get(b).map(|x| 100.0 * x))
                .collect();
            row.push(if v.is_empty() {
                "–".into()
            } else {
                mean_std(&v)
            });
        }
        rows.push(row);
    }
    let mut notes = notes(result);
    notes.push("% of each sample's clean energy at the boundary that is its mean, d·mean(x)²/‖x‖² (mean over the test images): the part of a budget σ‖x‖ that buys no pattern, and what a LayerNorm's centring removes".into());
    Some(Table {
        title: format!(
            "{} — the per-sample mean's share of the energy at each boundary",
            result.title
        ),
        notes,
        header,
        rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ecnp_core::NoiseKind;
    use ecnp_core::results::ResultRow;

    fn row(condition: &str, seed: u64, sigma: f64, budget: BudgetRef, retained: f64) -> ResultRow {
        ResultRow {
            model_key: format!("{condition}-{seed}"),
            noise: RowNoise::Noise(NoiseKind::Pgd),
            budget,
            ..crate::fixtures::row(condition, seed, sigma, retained)
        }
    }

    #[test]
    fn the_three_references_stand_side_by_side_and_the_shares_by_boundary() {
        let (c, l) = ("conservation", "layernorm");
        let mut r = crate::fixtures::result(vec![]);
        for seed in [1, 2] {
            for (cond, a, b, cc) in [(c, 10.0, 11.0, 64.0), (l, 60.0, 9.0, 62.0)] {
                r.rows
                    .push(row(cond, seed, 0.05, BudgetRef::Signal, a + seed as f64));
                r.like_for_like
                    .push(row(cond, seed, 0.05, BudgetRef::Upstream, b));
                r.like_for_like
                    .push(row(cond, seed, 0.05, BudgetRef::Centred, cc));
            }
        }
        let t = like_for_like_table(&r).unwrap();
        assert_eq!(t.header, ["noise", "condition", "σ = 0.05"]);
        assert_eq!(
            t.rows,
            vec![
                vec!["pgd (raw)", "conservation", "11.5 / 11.0 / 64.0"],
                vec!["pgd (raw)", "layernorm", "61.5 / 9.0 / 62.0"]
            ]
        );
        assert!(like_for_like_table(&crate::fixtures::result(vec![])).is_none());
        r.boundary_mean_share
            .insert("conservation-1".into(), vec![0.875, 0.25]);
        r.boundary_mean_share
            .insert("conservation-2".into(), vec![0.885, 0.35]);
        let m = mean_share_table(&r).unwrap();
        assert_eq!(m.rows[0], ["conservation", "88.0 ± 0.7", "30.0 ± 7.1"]);
        assert_eq!(m.rows[1], ["layernorm", "–", "–"]);
    }
}
