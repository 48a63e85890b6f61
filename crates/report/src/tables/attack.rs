//! Experiment 7's sanity checks, per condition, from the result itself: an attack that a guard
//! could make look weak by masking its gradient would show here as an attack that does less than
//! random noise of the same energy, less than the paper's scaling noise, more at a smaller budget,
//! or less than the same attack crafted without the guard.

use std::collections::BTreeMap;

use ecnp_core::NoiseKind;
use ecnp_core::results::{ExperimentResult, ResultRow, RowCondition};

use super::cells::{distinct, notes};
use crate::table::Table;

/// Retained % of one model by (noise, σ), raw σ only.
type ByCell = BTreeMap<(NoiseKind, u64), f64>;

fn attacks() -> impl Iterator<Item = NoiseKind> {
    NoiseKind::ALL.into_iter().filter(|k| k.is_attack())
}

/// Counts of a check: how many held of how many were checked.
#[derive(Default)]
struct Count {
    held: usize,
    of: usize,
}

impl Count {
    fn add(&mut self, holds: bool) {
        self.of += 1;
        self.held += usize::from(holds);
    }

    fn text(&self) -> String {
        if self.of == 0 {
            "–".into()
        } else {
            format!("{} of {}", self.held, self.of)
        }
    }
}

/// The checks of one condition's models.
#[derive(Default)]
struct Checks {
    models: usize,
    below_random: Count,
    below_scaling: Count,
    monotone: Count,
    /// The largest (white-box − transfer) retained over models and σ: > 0 where the transfer did more.
    transfer_gap: Option<f64>,
}

impl Checks {
    fn model(&mut self, cells: &ByCell, sigmas: &[u64]) {
        self.models += 1;
        let at = |noise: NoiseKind, s: u64| cells.get(&(noise, s)).copied();
        for k in attacks() {
            let mut last = None;
            let mut monotone = true;
            for &s in sigmas {
                let Some(v) = at(k, s) else { continue };
                if let Some(random) = at(NoiseKind::GaussianEnergy, s) {
                    self.below_random.add(v <= random);
                }
                if let Some(scaling) = at(NoiseKind::Adversarial, s) {
                    self.below_scaling.add(v <= scaling);
                }
                monotone &= last.is_none_or(|l| v <= l);
                last = Some(v);
            }
            if last.is_some() {
                self.monotone.add(monotone);
            }
        }
        for &s in sigmas {
            if let (Some(white), Some(transfer)) =
                (at(NoiseKind::Pgd, s), at(NoiseKind::PgdTransfer, s))
            {
                self.transfer_gap = Some(
                    self.transfer_gap
                        .map_or(white - transfer, |g: f64| g.max(white - transfer)),
                );
            }
        }
    }
}

/// The sanity checks of a result with attack cells, one row per condition; None without them.
pub fn attack_checks_table(result: &ExperimentResult) -> Option<Table> {
    let raw: Vec<&ResultRow> = result.rows.iter().filter(|r| !r.snr_matched).collect();
    if !raw.iter().any(|r| r.noise.is_attack()) {
        return None;
    }
    // σ as exact bits, ascending, the clean σ = 0 left out (every kind is the identity there).
    let mut sigmas: Vec<f64> = raw.iter().map(|r| r.level).filter(|s| *s > 0.0).collect();
    sigmas.sort_by(f64::total_cmp);
    sigmas.dedup();
    let sigmas: Vec<u64> = sigmas.into_iter().map(f64::to_bits).collect();
    let mut by_model: BTreeMap<(RowCondition, &str), ByCell> = BTreeMap::new();
    for r in &raw {
        if let Some(noise) = r.noise.kind() {
            by_model
                .entry((r.condition, r.model_key.as_str()))
                .or_default()
                .insert((noise, r.level.to_bits()), r.retained);
        }
    }
    let mut rows = vec![];
    for condition in distinct(&result.rows, |r| r.condition) {
        let mut checks = Checks::default();
        for cells in by_model
            .iter()
            .filter(|((c, _), _)| *c == condition)
            .map(|(_, v)| v)
        {
            checks.model(cells, &sigmas);
        }
        rows.push(vec![
            condition.name().to_string(),
            checks.models.to_string(),
            checks.below_random.text(),
            checks.below_scaling.text(),
            checks.monotone.text(),
            checks
                .transfer_gap
                .map_or("–".into(), |g| format!("{g:+.1}")),
        ]);
    }
    let header = [
        "condition",
        "models",
        "attack ≤ random of its energy",
        "attack ≤ the paper's adversarial",
        "falls with σ",
        "white-box − transfer, largest (pp)",
    ]
    .map(String::from)
    .to_vec();
    Some(Table {
        title: format!(
            "{} — the attacks' sanity checks per model and σ > 0: each attack retains no more than random noise of its energy and the paper's adversarial noise, and no more at a larger budget; a transfer attack (crafted without the guard) that did more than the white-box one would show a masked gradient",
            result.title
        ),
        notes: notes(result),
        header,
        rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{result, row};

    fn cell(condition: &str, seed: u64, noise: &str, sigma: f64, retained: f64) -> ResultRow {
        ResultRow {
            noise: crate::fixtures::noise(noise),
            model_key: format!("{condition}-{seed}"),
            ..row(condition, seed, sigma, retained)
        }
    }

    #[test]
    fn the_checks_count_what_holds_and_catch_a_masked_gradient() {
        let mut rows = vec![];
        for seed in [1, 2] {
            for (noise, at) in [
                ("gaussian_energy", [98.0, 76.0]),
                ("adversarial", [99.0, 93.0]),
                ("pgd", [10.0, 0.0]),
                ("pgd_transfer", [11.0, 0.0]),
            ] {
                for (sigma, v) in [0.05, 0.2].into_iter().zip(at) {
                    rows.push(cell("baseline", seed, noise, sigma, v));
                }
            }
            // A guard that hid its gradient: white-box PGD does less than random noise at 0.2,
            // rises with σ, and the transfer attack beats it.
            for (noise, at) in [
                ("gaussian_energy", [98.0, 76.0]),
                ("adversarial", [100.0, 100.0]),
                ("pgd", [60.0, 80.0]),
                ("pgd_transfer", [10.0, 0.0]),
            ] {
                for (sigma, v) in [0.05, 0.2].into_iter().zip(at) {
                    rows.push(cell("conservation", seed, noise, sigma, v));
                }
            }
        }
        let t = attack_checks_table(&result(rows)).unwrap();
        let get = |c: &str| t.rows.iter().find(|r| r[0] == c).unwrap().clone();
        // Per model: 2 attacks × 2 σ against each reference; 2 attacks' σ sequences.
        assert_eq!(
            get("baseline"),
            ["baseline", "2", "8 of 8", "8 of 8", "4 of 4", "+0.0"]
        );
        assert_eq!(
            get("conservation"),
            ["conservation", "2", "6 of 8", "8 of 8", "2 of 4", "+80.0"]
        );
        assert!(
            attack_checks_table(&result(vec![cell("baseline", 1, "gaussian", 0.2, 50.0)]))
                .is_none(),
            "no attack, no table"
        );
    }
}
