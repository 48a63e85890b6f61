//! Rows grouped into cells (condition, depth, norm, noise, σ, E0, SNR matching) across seeds, and
//! the small helpers every table builder shares: the distinct values of a column, the variants of
//! a condition, the paper's value of a cell, the notes a table carries.

use std::collections::BTreeMap;

use ecnp_core::ConditionKind;
use ecnp_core::arch::Norm;
use ecnp_core::results::{ExperimentResult, PaperPoint, ResultRow, RowCondition, RowNoise};
use ecnp_core::stats::{mean, sample_std};

/// Identifies a cell across seeds: condition, depth, norm, noise, σ (as text, so it can be a key).
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct CellKey {
    /// Condition.
    pub condition: RowCondition,
    /// Depth if any.
    pub depth: Option<usize>,
    /// Norm if any.
    pub norm: Option<Norm>,
    /// Noise.
    pub noise: RowNoise,
    /// σ, formatted.
    pub sigma: String,
    /// The condition's E0 where it has one, formatted.
    pub e0: Option<String>,
    /// SNR-matched σ.
    pub snr: bool,
}

/// σ as a key: the shortest text that round-trips.
pub fn sigma_key(s: f64) -> String {
    format!("{s}")
}

pub(crate) fn key_of(r: &ResultRow) -> CellKey {
    CellKey {
        condition: r.condition,
        depth: r.depth,
        norm: r.norm,
        noise: r.noise,
        sigma: sigma_key(r.level),
        e0: r.e0.map(sigma_key),
        snr: r.snr_matched,
    }
}

/// Retained values over seeds, per cell.
pub fn by_cell(result: &ExperimentResult) -> BTreeMap<CellKey, Vec<f64>> {
    let mut m: BTreeMap<CellKey, Vec<f64>> = BTreeMap::new();
    for r in &result.rows {
        m.entry(key_of(r)).or_default().push(r.retained);
    }
    m
}

/// The paper's value for a cell: only raw σ, and only the paper's own budget where a cell has one
/// (E0 = 64 for the pipelines, ρ0 = 1 for ResNet-18).
pub fn paper_for<'a>(result: &'a ExperimentResult, k: &CellKey) -> Option<&'a PaperPoint> {
    if k.snr || k.e0.as_deref().is_some_and(|e| e != "64" && e != "1") {
        return None;
    }
    // The paper has one penalty; its values stand beside both batch reductions.
    let condition = k
        .condition
        .kind()
        .map_or(k.condition.name(), ConditionKind::name);
    let norm = k.norm.map(Norm::name);
    result.paper.iter().find(|p| {
        p.condition == condition
            && p.depth == k.depth
            && p.norm.as_deref() == norm
            && p.noise == k.noise.name()
            && sigma_key(p.sigma) == k.sigma
    })
}

/// The header notes every table carries: preset, what it changed, seeds, sizes.
pub fn notes(result: &ExperimentResult) -> Vec<String> {
    let mut n = vec![format!(
        "preset: {} · init: {} · n = {} seed{} ({}) · {} · {} training images · {} test images · {} threads on {}",
        result.preset,
        result.init,
        result.seeds.len(),
        if result.seeds.len() == 1 { "" } else { "s" },
        result
            .seeds
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        epochs_note(result),
        result.train_images,
        result.test_images,
        result.threads,
        result.device
    )];
    if result.preset_changes.is_empty() {
        n.push("the paper's protocol, unchanged".into());
    } else {
        n.push(format!(
            "preset changes vs the paper: {}",
            result.preset_changes.join("; ")
        ));
    }
    n
}

/// `30 epochs`, or per norm where they differ (`epochs 30 with bn, 40 with none`).
pub fn epochs_note(result: &ExperimentResult) -> String {
    if result.epochs_by_norm.is_empty() {
        return format!("{} epochs", result.epochs);
    }
    let parts: Vec<String> = result
        .epochs_by_norm
        .iter()
        .map(|(norm, e)| format!("{e} with {norm}"))
        .collect();
    format!("epochs {}", parts.join(", "))
}

pub(crate) fn mean_std(v: &[f64]) -> String {
    let m = mean(v).unwrap_or(f64::NAN);
    if v.len() > 1 {
        format!("{m:.1} ± {:.1}", sample_std(v).unwrap_or(f64::NAN))
    } else {
        format!("{m:.1}")
    }
}

pub(crate) fn paper_text(p: Option<&PaperPoint>) -> String {
    match p {
        Some(p) => match p.std {
            Some(s) => format!("{:.1} ± {s:.1}", p.retained),
            None => format!("{:.1}", p.retained),
        },
        None => "–".into(),
    }
}

pub(crate) fn sigmas(result: &ExperimentResult) -> Vec<String> {
    distinct_sorted(result.rows.iter().map(|r| r.level))
        .into_iter()
        .map(sigma_key)
        .collect()
}

/// The distinct values of `it`, in first-seen order.
pub(crate) fn distinct_values<T: PartialEq>(it: impl IntoIterator<Item = T>) -> Vec<T> {
    let mut v: Vec<T> = vec![];
    for x in it {
        if !v.contains(&x) {
            v.push(x);
        }
    }
    v
}

/// The distinct numbers of `it` (equal bits are one value), smallest first.
pub(crate) fn distinct_sorted(it: impl IntoIterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = distinct_values(it.into_iter().map(f64::to_bits))
        .into_iter()
        .map(f64::from_bits)
        .collect();
    v.sort_by(f64::total_cmp);
    v
}

/// The distinct values of `f` over `rows`, in row order.
pub(crate) fn distinct<T: PartialEq>(rows: &[ResultRow], f: impl Fn(&ResultRow) -> T) -> Vec<T> {
    distinct_values(rows.iter().map(f))
}

/// A condition and its budget as cell keys write it (`None` for a condition without one).
pub(crate) type Variant = (RowCondition, Option<String>);

/// The result's (condition, E0) pairs in row order.
pub(crate) fn variants_of(result: &ExperimentResult) -> Vec<Variant> {
    distinct(&result.rows, |r| (r.condition, r.e0.map(sigma_key)))
}

/// Whether `condition` comes at several budgets among `variants`.
pub(crate) fn several_budgets(variants: &[Variant], condition: RowCondition) -> bool {
    variants.iter().filter(|(c, _)| *c == condition).count() > 1
}

/// A variant's name in headers and legends: the budget is named only where its condition comes
/// at several.
pub(crate) fn variant_label(variants: &[Variant], (c, e): &Variant) -> String {
    match e {
        Some(e) if several_budgets(variants, *c) => format!("{c} E0={e}"),
        _ => c.name().into(),
    }
}

/// The conservation variant that gaps are measured from: the paper's own E0 = 64 where several
/// budgets are in the grid, else the only one.
pub(crate) fn reference_conservation(variants: &[Variant]) -> Option<Variant> {
    variants
        .iter()
        .filter(|(c, _)| *c == RowCondition::CONSERVATION)
        .min_by_key(|(_, e)| e.as_deref() != Some("64"))
        .cloned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distinct_sorted_keeps_one_of_each_number_smallest_first() {
        assert_eq!(
            distinct_sorted([0.5, 0.1, 0.5, 2.0, 0.0, 0.1]),
            vec![0.0, 0.1, 0.5, 2.0]
        );
    }

    #[test]
    fn a_header_gives_the_epochs_of_each_norm_where_they_differ() {
        let mut r = crate::fixtures::result(vec![]);
        r.epochs = 30;
        assert_eq!(epochs_note(&r), "30 epochs");
        r.epochs_by_norm = [("bn".to_string(), 30), ("none".to_string(), 40)].into();
        assert_eq!(epochs_note(&r), "epochs 30 with bn, 40 with none");
        assert!(
            notes(&r)[0].contains(" · epochs 30 with bn, 40 with none · "),
            "{}",
            notes(&r)[0]
        );
    }
}
