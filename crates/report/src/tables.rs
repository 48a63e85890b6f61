//! The paper's tables from result files, ours beside the paper's.
//!
//! * `seeds` (Table 2): retained % per σ and condition, mean ± std over seeds, Welch's p for
//!   conservation vs baseline;
//! * `depth` (Table 3): retained % by depth at σ = 0.1 and 0.2, plus the whole depth × σ grid;
//! * `noise` (Table 4): retained % by noise type at σ = 0.2 with the advantage, plus the whole grid.

use ecnp_core::condition::names::{BASELINE, CONSERVATION, PENALTY};
use std::collections::BTreeMap;

use ecnp_core::results::{ExperimentResult, PENALTY_SUM, PaperPoint, ResultRow, TableKind};
use ecnp_core::stats::{mean, sample_std, welch_t_test};

use crate::table::Table;

/// Identifies a cell across seeds: condition, depth, norm, noise, σ (as text, so it can be a key).
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct CellKey {
    /// Condition name.
    pub condition: String,
    /// Depth if any.
    pub depth: Option<usize>,
    /// Norm if any.
    pub norm: Option<String>,
    /// Noise name.
    pub noise: String,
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

fn key_of(r: &ResultRow) -> CellKey {
    CellKey {
        condition: r.condition.clone(),
        depth: r.depth,
        norm: r.norm.clone(),
        noise: r.noise.clone(),
        sigma: sigma_key(r.sigma),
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
    let condition = if k.condition == PENALTY_SUM { PENALTY } else { k.condition.as_str() };
    result.paper.iter().find(|p| p.condition == condition && p.depth == k.depth && p.norm == k.norm && p.noise == k.noise && sigma_key(p.sigma) == k.sigma)
}

/// The header notes every table carries: preset, what it changed, seeds, sizes.
pub fn notes(result: &ExperimentResult) -> Vec<String> {
    let mut n = vec![format!(
        "preset: {} · init: {} · n = {} seed{} ({}) · {} epochs · {} training images · {} test images · {} threads on {}",
        result.preset,
        result.init,
        result.seeds.len(),
        if result.seeds.len() == 1 { "" } else { "s" },
        result.seeds.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", "),
        result.epochs,
        result.train_images,
        result.test_images,
        result.threads,
        result.device
    )];
    if result.preset_changes.is_empty() {
        n.push("the paper's protocol, unchanged".into());
    } else {
        n.push(format!("preset changes vs the paper: {}", result.preset_changes.join("; ")));
    }
    n
}

fn mean_std(v: &[f64]) -> String {
    let m = mean(v).unwrap_or(f64::NAN);
    if v.len() > 1 { format!("{m:.1} ± {:.1}", sample_std(v).unwrap_or(f64::NAN)) } else { format!("{m:.1}") }
}

fn paper_text(p: Option<&PaperPoint>) -> String {
    match p {
        Some(p) => match p.std {
            Some(s) => format!("{:.1} ± {s:.1}", p.retained),
            None => format!("{:.1}", p.retained),
        },
        None => "–".into(),
    }
}

fn sigmas(result: &ExperimentResult) -> Vec<String> {
    distinct_sorted(result.rows.iter().map(|r| r.sigma)).into_iter().map(sigma_key).collect()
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
    let mut v: Vec<f64> = distinct_values(it.into_iter().map(f64::to_bits)).into_iter().map(f64::from_bits).collect();
    v.sort_by(f64::total_cmp);
    v
}

/// The distinct values of `f` over `rows`, in row order.
fn distinct<T: PartialEq>(rows: &[ResultRow], f: impl Fn(&ResultRow) -> T) -> Vec<T> {
    distinct_values(rows.iter().map(f))
}

/// A condition and its budget as cell keys write it (`None` for a condition without one).
pub(crate) type Variant = (String, Option<String>);

/// The result's (condition, E0) pairs in row order.
pub(crate) fn variants_of(result: &ExperimentResult) -> Vec<Variant> {
    distinct(&result.rows, |r| (r.condition.clone(), r.e0.map(sigma_key)))
}

/// Whether `condition` comes at several budgets among `variants`.
pub(crate) fn several_budgets(variants: &[Variant], condition: &str) -> bool {
    variants.iter().filter(|(c, _)| c == condition).count() > 1
}

/// A variant's name in headers and legends: the budget is named only where its condition comes
/// at several.
pub(crate) fn variant_label(variants: &[Variant], (c, e): &Variant) -> String {
    match e {
        Some(e) if several_budgets(variants, c) => format!("{c} E0={e}"),
        _ => c.clone(),
    }
}

/// The conservation variant that gaps are measured from: the paper's own E0 = 64 where several
/// budgets are in the grid, else the only one.
fn reference_conservation(variants: &[Variant]) -> Option<Variant> {
    variants.iter().filter(|(c, _)| c == CONSERVATION).min_by_key(|(_, e)| e.as_deref() != Some("64")).cloned()
}

/// Table 2's layout: σ × condition, mean ± std over seeds, the paper beside, Welch's p. Where a
/// condition was trained at several E0, each E0 is its own column.
pub fn seeds_table(result: &ExperimentResult) -> Table {
    let cells = by_cell(result);
    let variants = variants_of(result);
    let label = |v: &Variant| variant_label(&variants, v);
    let noise = result.rows.first().map(|r| r.noise.clone()).unwrap_or_default();
    let depth = result.rows.first().and_then(|r| r.depth);
    let norm = result.rows.first().and_then(|r| r.norm.clone());
    let snr = result.rows.first().is_some_and(|r| r.snr_matched);
    // A result with no paper values at all (`ecnp seam eval` on someone's modules) gets no
    // "(paper)" columns of dashes.
    let with_paper = !result.paper.is_empty();
    let mut header = vec!["σ".to_string()];
    for v in &variants {
        if with_paper {
            header.push(format!("{} (ours)", label(v)));
            header.push(format!("{} (paper)", label(v)));
        } else {
            header.push(label(v));
        }
    }
    let cons = reference_conservation(&variants);
    let base = variants.iter().find(|(c, _)| c == BASELINE).cloned();
    if let (Some(cv), Some(_)) = (&cons, &base) {
        let which = if several_budgets(&variants, CONSERVATION) { label(cv).replacen("conservation", "cons", 1) } else { "cons".into() };
        header.push(format!("{which} − base (pp)"));
        header.push("Welch p".into());
    }
    let mut rows = vec![];
    for s in sigmas(result) {
        let key = |(c, e): &(String, Option<String>)| CellKey {
            condition: c.clone(),
            depth,
            norm: norm.clone(),
            noise: noise.clone(),
            sigma: s.clone(),
            e0: e.clone(),
            snr,
        };
        let mut row = vec![s.clone()];
        for v in &variants {
            let k = key(v);
            row.push(cells.get(&k).map(|v| mean_std(v)).unwrap_or("–".into()));
            if with_paper {
                row.push(paper_text(paper_for(result, &k)));
            }
        }
        if let (Some(cv), Some(bv)) = (&cons, &base) {
            let (a, b) = (cells.get(&key(cv)), cells.get(&key(bv)));
            match (a, b) {
                (Some(a), Some(b)) => {
                    row.push(format!("{:+.1}", mean(a).unwrap_or(0.0) - mean(b).unwrap_or(0.0)));
                    row.push(match welch_t_test(a, b) {
                        Ok(w) if w.p < 1e-3 => format!("{:.1e}", w.p),
                        Ok(w) => format!("{:.3}", w.p),
                        Err(_) => "n/a (1 seed)".into(),
                    });
                }
                _ => row.extend(["–".to_string(), "–".to_string()]),
            }
        }
        rows.push(row);
    }
    let which = if snr { "SNR-matched σ" } else { "raw σ" };
    Table { title: format!("{} — retained % ({noise} noise, {which})", result.title), notes: notes(result), header, rows }
}

/// Table 3's layout: depth rows, (σ, condition) columns at the paper's two σ, ours (paper).
pub fn depth_table(result: &ExperimentResult, focus: &[f64]) -> Table {
    let cells = by_cell(result);
    let conditions = distinct(&result.rows, |r| r.condition.clone());
    let depths = distinct(&result.rows, |r| r.depth);
    let noise = result.rows.first().map(|r| r.noise.clone()).unwrap_or_default();
    let mut header = vec!["depth".to_string()];
    for s in focus {
        for c in &conditions {
            header.push(format!("σ={s} {c}: ours (paper)"));
        }
    }
    let mut rows = vec![];
    for d in &depths {
        let mut row = vec![d.map(|d| d.to_string()).unwrap_or_default()];
        for s in focus {
            for c in &conditions {
                let e0 = result.rows.iter().find(|r| r.condition == *c).and_then(|r| r.e0.map(sigma_key));
                let k = CellKey { condition: c.clone(), depth: *d, norm: None, noise: noise.clone(), sigma: sigma_key(*s), e0, snr: false };
                let ours = cells.get(&k).map(|v| mean_std(v)).unwrap_or("–".into());
                row.push(format!("{ours} ({})", paper_text(paper_for(result, &k))));
            }
        }
        rows.push(row);
    }
    Table { title: format!("{} — retained %", result.title), notes: notes(result), header, rows }
}

/// The whole grid: one row per (condition, depth/norm, noise), one column per σ.
pub fn grid_table(result: &ExperimentResult) -> Table {
    let cells = by_cell(result);
    let ss = sigmas(result);
    let mut header = vec!["condition".to_string(), "model".into(), "noise".into()];
    header.extend(ss.iter().map(|s| format!("σ={s}")));
    let mut rows = vec![];
    let groups = distinct(&result.rows, |r| (r.condition.clone(), r.e0.map(sigma_key), r.depth, r.norm.clone(), r.noise.clone(), r.snr_matched));
    for (c, e0, d, n, noise, snr) in groups {
        let mut model = match (&d, &n) {
            (Some(d), _) => format!("depth {d}"),
            (None, Some(n)) => format!("norm {n}"),
            _ => String::new(),
        };
        if let Some(e) = &e0 {
            model.push_str(&format!(" E0={e}"));
        }
        let noise_label = if snr { format!("{noise} (SNR-matched)") } else { noise.clone() };
        let mut row = vec![c.clone(), model, noise_label];
        for s in &ss {
            let k = CellKey { condition: c.clone(), depth: d, norm: n.clone(), noise: noise.clone(), sigma: s.clone(), e0: e0.clone(), snr };
            row.push(cells.get(&k).map(|v| mean_std(v)).unwrap_or("–".into()));
        }
        rows.push(row);
    }
    Table { title: format!("{} — full grid, retained %", result.title), notes: vec![], header, rows }
}

/// Table 4's layout: noise types at one σ, baseline vs conservation, the advantage, the paper beside.
pub fn noise_table(result: &ExperimentResult, sigma: f64) -> Table {
    let cells = by_cell(result);
    let noises = distinct(&result.rows, |r| r.noise.clone());
    let depth = result.rows.first().and_then(|r| r.depth);
    let header = ["noise", "baseline (ours)", "conservation (ours)", "advantage (ours)", "baseline (paper)", "conservation (paper)", "advantage (paper)"]
        .map(String::from)
        .to_vec();
    let mut rows = vec![];
    for n in noises {
        let e0 = |c: &str| result.rows.iter().find(|r| r.condition == c).and_then(|r| r.e0.map(sigma_key));
        let k = |c: &str| CellKey { condition: c.into(), depth, norm: None, noise: n.clone(), sigma: sigma_key(sigma), e0: e0(c), snr: false };
        let get = |c: &str| cells.get(&k(c)).and_then(|v| mean(v).ok());
        let pget = |c: &str| paper_for(result, &k(c)).map(|p| p.retained);
        let fmt = |v: Option<f64>| v.map(|v| format!("{v:.1}")).unwrap_or("–".into());
        let adv = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) => format!("{:+.1}", a - b),
            _ => "–".into(),
        };
        let (b, c, pb, pc) = (get(BASELINE), get(CONSERVATION), pget(BASELINE), pget(CONSERVATION));
        rows.push(vec![n.clone(), fmt(b), fmt(c), adv(c, b), fmt(pb), fmt(pc), adv(pc, pb)]);
    }
    Table { title: format!("{} — retained % at σ = {sigma}", result.title), notes: notes(result), header, rows }
}

/// The systematic-bias cells measured over several bias draws, beside the same model's Gaussian
/// cell at the same σ: the draw the paper's definition makes (draw 0), the mean and SD over the
/// draws, and whether the mean differs from the Gaussian cell (a t interval over the draws; the
/// Gaussian cell is itself an average over every test image's own draw). None without draws.
pub fn draws_table(result: &ExperimentResult) -> Option<Table> {
    let drawn: Vec<&ResultRow> = result.rows.iter().filter(|r| r.draws.is_some() && !r.snr_matched).collect();
    let k = drawn.first()?.draws?.count;
    let header = ["condition", "model", "σ", "Gaussian", "bias, draw 0 (the paper's one)", &format!("bias, mean ± sd over {k} draws"), "mean − Gaussian [95%]"]
        .map(String::from)
        .to_vec();
    let mut rows = vec![];
    for r in drawn {
        let d = r.draws?;
        let gauss = result.rows.iter().find(|g| g.model_key == r.model_key && g.noise == "gaussian" && g.sigma == r.sigma && !g.snr_matched);
        let (gauss_text, diff) = match gauss {
            Some(g) => {
                let half = ecnp_core::stats::t975((d.count - 1) as f64) * d.sd / (d.count as f64).sqrt();
                let gap = d.mean - g.retained;
                (format!("{:.1}", g.retained), format!("{gap:+.1} [{:.1}, {:.1}]", gap - half, gap + half))
            }
            None => ("–".into(), "–".into()),
        };
        let short_key: String = r.model_key.chars().take(8).collect();
        rows.push(vec![
            r.condition.clone(),
            short_key,
            sigma_key(r.sigma),
            gauss_text,
            format!("{:.1}", r.retained),
            format!("{:.1} ± {:.1}", d.mean, d.sd),
            diff,
        ]);
    }
    Some(Table {
        title: format!("{} — systematic bias over {k} independent bias vectors per cell, beside the Gaussian cell, retained %", result.title),
        notes: notes(result),
        header,
        rows,
    })
}

/// A width study's layout: per normalisation, one row per width with each condition's clean
/// accuracy and retained % at each σ of `sigmas`, and the conservation − baseline gap there (the
/// paper's gap, at its full width, in the title's notes). One seed: no intervals.
pub fn width_tables(result: &ExperimentResult, sigmas: &[f64]) -> Vec<Table> {
    let mut out = vec![];
    for norm in distinct(&result.rows, |r| r.norm.clone()).into_iter().flatten() {
        let rows: Vec<&ResultRow> = result.rows.iter().filter(|r| r.norm.as_deref() == Some(norm.as_str()) && !r.snr_matched).collect();
        let widths = distinct_sorted(rows.iter().filter_map(|r| r.width));
        let conditions = distinct_values(rows.iter().map(|r| r.condition.clone()));
        let at = |w: f64, c: &str, s: f64| -> Option<&ResultRow> { rows.iter().copied().find(|r| r.width == Some(w) && r.condition == c && r.sigma == s) };
        let mut header = vec!["width".to_string()];
        header.extend(conditions.iter().map(|c| format!("clean acc % {c}")));
        for s in sigmas {
            header.extend(conditions.iter().map(|c| format!("σ={s} {c}")));
            header.push(format!("σ={s} cons − base (pp)"));
        }
        let mut lines = vec![];
        for w in widths {
            let mut line = vec![format!("×{w}")];
            line.extend(conditions.iter().map(|c| at(w, c, 0.0).map_or("–".into(), |r| format!("{:.2}", r.clean_accuracy))));
            for s in sigmas {
                line.extend(conditions.iter().map(|c| at(w, c, *s).map_or("–".into(), |r| format!("{:.1}", r.retained))));
                line.push(match (at(w, CONSERVATION, *s), at(w, BASELINE, *s)) {
                    (Some(c), Some(b)) => format!("{:+.1}", c.retained - b.retained),
                    _ => "–".into(),
                });
            }
            lines.push(line);
        }
        let paper: Vec<String> = sigmas
            .iter()
            .filter_map(|s| {
                let p =
                    |c: &str| result.paper.iter().find(|p| p.condition == c && p.norm.as_deref() == Some(norm.as_str()) && p.sigma == *s).map(|p| p.retained);
                p(CONSERVATION).zip(p(BASELINE)).map(|(c, b)| format!("{:+.1} pp at σ = {s}", c - b))
            })
            .collect();
        let mut notes = notes(result);
        if !paper.is_empty() {
            notes.push(format!("the paper's conservation − baseline at full width: {}", paper.join(", ")));
        }
        let label = if norm == "bn" { "with BatchNorm" } else { "without BatchNorm" };
        out.push(Table { title: format!("{} — {label} — retained % by width", result.title), notes, header, rows: lines });
    }
    out
}

/// The part of a result for one ResNet normalisation (rows and paper values).
pub fn for_norm(result: &ExperimentResult, norm: &str) -> ExperimentResult {
    let mut r = result.clone();
    r.rows.retain(|x| x.norm.as_deref() == Some(norm));
    r.paper.retain(|x| x.norm.as_deref() == Some(norm));
    r
}

/// Tables 5 and 6's layout: for each normalisation, σ × condition (ours beside the paper), then the
/// clean accuracies.
pub fn resnet_tables(result: &ExperimentResult) -> Vec<Table> {
    let norms = distinct(&result.rows, |r| r.norm.clone());
    let mut out = vec![];
    for n in norms.iter().flatten() {
        let part = for_norm(result, n);
        let mut t = seeds_table(&part);
        let label = if n == "bn" { "with BatchNorm" } else { "without BatchNorm" };
        t.title = format!("{} — {label} — retained %", result.title);
        // The per-norm protocol (epochs, lr) may differ: say so from the rows' own models.
        out.push(t);
    }
    let header = ["norm", "condition", "clean acc % (ours)", "clean acc % (paper)"].map(String::from).to_vec();
    let mut rows = vec![];
    for (c, n) in distinct(&result.rows, |r| (r.condition.clone(), r.norm.clone())) {
        let accs: Vec<f64> =
            distinct(&result.rows.iter().filter(|r| r.condition == c && r.norm == n).cloned().collect::<Vec<_>>(), |r| (r.seed, r.clean_accuracy.to_bits()))
                .into_iter()
                .map(|(_, b)| f64::from_bits(b))
                .collect();
        let paper = result
            .paper
            .iter()
            .find(|p| p.condition == c && p.norm == n && p.noise == "clean_accuracy")
            .map(|p| format!("{:.2}", p.retained))
            .unwrap_or("–".into());
        rows.push(vec![n.clone().unwrap_or_default(), c.clone(), mean_std(&accs), paper]);
    }
    out.push(Table { title: format!("{} — clean test accuracy", result.title), notes: notes(result), header, rows });
    out
}

/// Every condition at one σ, at raw and at SNR-matched σ, beside the reference conservation
/// (E0 = 64 where several budgets are in the grid): the controls' result in one small table.
/// `None` unless the result has both σ modes and a conservation condition.
pub fn snr_focus_table(result: &ExperimentResult, sigma: f64) -> Option<Table> {
    if !(result.rows.iter().any(|r| r.snr_matched) && result.rows.iter().any(|r| !r.snr_matched)) {
        return None;
    }
    let cells = by_cell(result);
    let variants = variants_of(result);
    let reference = reference_conservation(&variants)?;
    let first = result.rows.first()?;
    let key = |(c, e): &Variant, snr: bool| CellKey {
        condition: c.clone(),
        depth: first.depth,
        norm: first.norm.clone(),
        noise: first.noise.clone(),
        sigma: sigma_key(sigma),
        e0: e.clone(),
        snr,
    };
    let label = |v: &Variant| variant_label(&variants, v);
    let gap = |v: &Variant, snr: bool| match (cells.get(&key(v, snr)), cells.get(&key(&reference, snr))) {
        (Some(a), Some(b)) if v != &reference => format!("{:+.1}", mean(a).unwrap_or(f64::NAN) - mean(b).unwrap_or(f64::NAN)),
        (Some(_), Some(_)) => "·".into(),
        _ => "–".into(),
    };
    let cell = |v: &Variant, snr: bool| cells.get(&key(v, snr)).map(|x| mean_std(x)).unwrap_or("–".into());
    let r = label(&reference);
    let header = vec![
        "condition".to_string(),
        "raw σ: retained %".into(),
        format!("raw σ: − {r} (pp)"),
        "SNR-matched σ: retained %".into(),
        format!("SNR-matched σ: − {r} (pp)"),
    ];
    let rows = variants.iter().map(|v| vec![label(v), cell(v, false), gap(v, false), cell(v, true), gap(v, true)]).collect();
    Some(Table { title: format!("{} — at σ = {sigma}, raw and SNR-matched", result.title), notes: notes(result), header, rows })
}

/// What SNR-matched σ was multiplied by, per condition and boundary: each model's clean
/// per-dimension RMS there, mean ± sd over seeds. `None` when no row is SNR-matched (or the result
/// predates recorded scales).
pub fn snr_scale_table(result: &ExperimentResult) -> Option<Table> {
    let scaled: Vec<&ResultRow> = result.rows.iter().filter(|r| r.snr_scale.is_some()).collect();
    let width = scaled.iter().filter_map(|r| r.snr_scale.as_ref().map(Vec::len)).max()?;
    let header = ["condition", "model"].into_iter().map(String::from).chain((1..=width).map(|b| format!("boundary {b}"))).collect();
    let mut rows = vec![];
    let owned: Vec<ResultRow> = scaled.iter().map(|r| (*r).clone()).collect();
    for (c, e0, d, n) in distinct(&owned, |r| (r.condition.clone(), r.e0.map(sigma_key), r.depth, r.norm.clone())) {
        // One scale per model (every SNR-matched cell of a model carries the same one).
        let group: Vec<ResultRow> = owned.iter().filter(|r| r.condition == c && r.e0.map(sigma_key) == e0 && r.depth == d && r.norm == n).cloned().collect();
        let per_model: Vec<Vec<f64>> =
            distinct(&group, |r| (r.model_key.clone(), r.snr_scale.clone().unwrap_or_default())).into_iter().map(|(_, s)| s).collect();
        let model = match (d, &n, &e0) {
            (Some(d), _, Some(e)) => format!("depth {d} E0={e}"),
            (Some(d), _, None) => format!("depth {d}"),
            (None, Some(n), _) => format!("norm {n}"),
            _ => String::new(),
        };
        let mut row = vec![c.clone(), model];
        for b in 0..width {
            let v: Vec<f64> = per_model.iter().filter_map(|s| s.get(b).copied()).collect();
            row.push(if v.is_empty() { "–".into() } else { scale_text(&v) });
        }
        rows.push(row);
    }
    let mut notes = notes(result);
    notes.push("SNR-matched σ = σ × this scale: the model's clean per-dimension RMS at the boundary (mean over test images; mean ± sd over seeds)".into());
    Some(Table { title: format!("{} — σ multiplier of the SNR-matched cells", result.title), notes, header, rows })
}

/// [`mean_std`] at the 4 decimals a scale needs.
fn scale_text(v: &[f64]) -> String {
    let m = mean(v).unwrap_or(f64::NAN);
    match sample_std(v) {
        Ok(sd) if v.len() > 1 => format!("{m:.4} ± {sd:.4}"),
        _ => format!("{m:.4}"),
    }
}

/// Experiment 6's tables, one per kind of change: for each seam condition, D∘U's clean accuracy and
/// the accuracy retained after each change (mean ± std over seeds).
pub fn seam_tables(result: &ExperimentResult) -> Vec<Table> {
    use ecnp_core::{SeamChange, SeamCondition};
    let groups: [(&str, &[SeamChange], bool); 4] = [
        ("U's output drifts in gain, or U is replaced by its fine-tuned update", &[SeamChange::Gain, SeamChange::Finetune], false),
        ("U's input images shift (severity 1–5)", &[SeamChange::Brightness, SeamChange::Contrast, SeamChange::GaussianBlur], false),
        ("Gaussian noise on U's output, raw σ", &[SeamChange::Gaussian], false),
        ("Gaussian noise on U's output, σ × U's clean per-dimension RMS", &[SeamChange::Gaussian], true),
    ];
    let mut tables = vec![];
    for (what, changes, snr) in groups {
        let names: Vec<&str> = changes.iter().map(|c| c.name()).collect();
        let rows: Vec<&ResultRow> = result.rows.iter().filter(|r| names.contains(&r.noise.as_str()) && r.snr_matched == snr).collect();
        if rows.is_empty() {
            continue;
        }
        let columns = distinct_values(rows.iter().map(|r| (r.noise.clone(), sigma_key(r.sigma))));
        let mut header = vec!["seam".to_string(), "clean D∘U %".to_string()];
        header.extend(
            columns.iter().map(|(n, l)| n.parse::<SeamChange>().map(|c| c.column(l.parse().unwrap_or(f64::NAN))).unwrap_or_else(|_| format!("{n} {l}"))),
        );
        let mut lines = vec![];
        for c in distinct_values(rows.iter().map(|r| r.condition.clone())) {
            let label = c.parse::<SeamCondition>().map(|s| s.label().to_string()).unwrap_or_else(|_| c.clone());
            let of_c: Vec<&&ResultRow> = rows.iter().filter(|r| r.condition == c).collect();
            // One clean accuracy per model (every cell of a model carries the same).
            let clean: Vec<f64> =
                distinct_values(of_c.iter().map(|r| (r.model_key.clone(), sigma_key(r.clean_accuracy)))).iter().filter_map(|(_, a)| a.parse().ok()).collect();
            let mut line = vec![label, mean_std(&clean)];
            for (n, l) in &columns {
                let v: Vec<f64> = of_c.iter().filter(|r| &r.noise == n && &sigma_key(r.sigma) == l).map(|r| r.retained).collect();
                line.push(if v.is_empty() { "–".into() } else { mean_std(&v) });
            }
            lines.push(line);
        }
        let mut notes = notes(result);
        notes.push("retained % = accuracy of D∘U after the change / before it × 100, the same seam guard in both; mean ± std over seeds".into());
        tables.push(Table { title: format!("{} — {what}", result.title), notes, header, rows: lines });
    }
    // Per seed, the scale of U's outputs: the training-free seam's calibrated budget and the RMS an
    // SNR-matched σ is multiplied by.
    let seeds = distinct_values(result.rows.iter().map(|r| r.seed));
    let calibrated = SeamCondition::ConservationInference.name();
    let lines: Vec<Vec<String>> = seeds
        .iter()
        .map(|seed| {
            let of = |c: &str| result.rows.iter().find(|r| r.seed == *seed && r.condition == c);
            let e0 = of(calibrated).and_then(|r| r.e0).map_or("–".into(), |e| format!("{e:.4}"));
            let rms = result.rows.iter().find(|r| r.seed == *seed && r.snr_scale.is_some()).and_then(|r| r.snr_scale.as_ref()?.first().copied());
            vec![seed.to_string(), e0, rms.map_or("–".into(), |v| format!("{v:.4}"))]
        })
        .collect();
    if !lines.is_empty() {
        let mut notes = notes(result);
        notes.push("E0: the mean energy of U's clean outputs on the training images (the training-free seam's budget); RMS: their per-dimension RMS on the test images (the SNR-matched σ multiplier)".into());
        tables.push(Table {
            title: format!("{} — the scale of U's outputs per seed", result.title),
            notes,
            header: ["seed", "calibrated E0", "U's per-dimension RMS"].map(String::from).to_vec(),
            rows: lines,
        });
    }
    tables
}

/// `ecnp seam eval`'s tables, one per noise kind and σ scale: each guard's retained % by σ, its
/// clean score first. Someone's own modules have no paper values and no preset: the notes say
/// what ran, and the conservation guard's calibrated budget to 6 significant figures.
pub fn seam_eval_tables(result: &ExperimentResult) -> Vec<Table> {
    use crate::table::significant;
    let metric = result.metric;
    let guards = distinct(&result.rows, |r| r.condition.clone());
    let mut notes = vec![format!(
        "ecnp seam eval · {} samples · metric {} · noise seed {} · {} threads on {}",
        result.test_images,
        metric.name(),
        result.seeds.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", "),
        result.threads,
        result.device
    )];
    if let Some(e0) = result.rows.iter().find_map(|r| r.e0) {
        notes.push(format!("conservation's budget E0 = {} (the mean energy of the clean upstream outputs)", significant(e0, 6)));
    }
    notes.push(match metric {
        ecnp_core::results::Metric::Accuracy => "retained = accuracy under noise / clean accuracy × 100, each guard against its own clean accuracy".into(),
        ecnp_core::results::Metric::Mse => "retained = clean MSE / MSE under noise × 100 (100: undisturbed), each guard against its own clean MSE".into(),
    });
    let clean_text = |v: f64| match metric {
        ecnp_core::results::Metric::Accuracy => format!("{v:.2}"),
        ecnp_core::results::Metric::Mse => significant(v, 4),
    };
    let mut tables = vec![];
    for snr in distinct(&result.rows, |r| r.snr_matched) {
        for noise in distinct(&result.rows, |r| r.noise.clone()) {
            let rows: Vec<&ResultRow> = result.rows.iter().filter(|r| r.snr_matched == snr && r.noise == noise).collect();
            let cell = |g: &str, s: f64| rows.iter().find(|r| r.condition == g && r.sigma == s).copied();
            let mut header = vec!["σ".to_string()];
            header.extend(guards.iter().cloned());
            let mut lines = vec![];
            let mut clean = vec![format!("clean {}", metric.name())];
            clean.extend(guards.iter().map(|g| rows.iter().find(|r| &r.condition == g).map_or("–".into(), |r| clean_text(r.clean_accuracy))));
            lines.push(clean);
            for s in distinct_sorted(rows.iter().map(|r| r.sigma)).into_iter().filter(|s| *s != 0.0) {
                let mut line = vec![sigma_key(s)];
                line.extend(guards.iter().map(|g| cell(g, s).map_or("–".into(), |r| format!("{:.1}", r.retained))));
                lines.push(line);
            }
            let which = if snr { "σ × the clean upstream outputs' per-dimension RMS" } else { "raw σ" };
            tables.push(Table { title: format!("{} — retained %, {noise} noise, {which}", result.title), notes: notes.clone(), header, rows: lines });
        }
    }
    tables
}

/// The tables of a result, by its layout: the paper's table first, then the full grid (and, for
/// SNR-matched cells, the σ multipliers they used).
pub fn tables_for(result: &ExperimentResult) -> Vec<Table> {
    match result.table {
        TableKind::Seam => return seam_tables(result),
        TableKind::SeamEval => return seam_eval_tables(result),
        _ => {}
    }
    let main = match result.table {
        TableKind::Seeds | TableKind::E0 => {
            // One table per σ mode (raw, SNR-matched).
            let mut v = vec![];
            for snr in distinct(&result.rows, |r| r.snr_matched) {
                let mut part = result.clone();
                part.rows.retain(|r| r.snr_matched == snr);
                v.push(seeds_table(&part));
            }
            v
        }
        TableKind::Depth => vec![depth_table(result, &[0.1, 0.2])],
        TableKind::Noise => vec![noise_table(result, 0.2)],
        TableKind::Resnet => resnet_tables(result),
        TableKind::Width => width_tables(result, &[0.2, 0.5]),
        TableKind::Seam | TableKind::SeamEval => unreachable!("returned above"),
    };
    let mut v: Vec<Table> = snr_focus_table(result, 0.2).into_iter().collect();
    v.extend(main);
    v.push(grid_table(result));
    v.extend(draws_table(result));
    v.extend(snr_scale_table(result));
    v
}

/// Two results of the same grid measured under different settings (the fidelity studies), side by
/// side: for each condition and σ, R(σ) under `before` and `after` (mean ± std over the seeds both
/// have), their difference, and the clean accuracy and boundary-0 RMS of the models. Only raw-σ rows
/// at the paper's own budget are compared; `seeds` restricts both sides (e.g. to seed 42).
pub fn compare_table(title: &str, before: (&str, &ExperimentResult), after: (&str, &ExperimentResult), sigmas: &[f64], seeds: Option<&[u64]>) -> Table {
    let (bl, b) = before;
    let (al, a) = after;
    let keep = |r: &&ResultRow| !r.snr_matched && r.e0.is_none_or(|e| e == 64.0 || e == 1.0) && seeds.is_none_or(|s| s.contains(&r.seed));
    let rows_of = |x: &ExperimentResult| -> Vec<ResultRow> { x.rows.iter().filter(keep).cloned().collect() };
    let (rb, ra) = (rows_of(b), rows_of(a));
    let rms0 = |x: &ExperimentResult, rows: &[ResultRow], c: &str, n: &Option<String>| -> Vec<f64> {
        let keys = distinct_values(rows.iter().filter(|r| r.condition == c && &r.norm == n).map(|r| r.model_key.clone()));
        keys.iter().filter_map(|k| x.boundary_rms.get(k).and_then(|v| v.first().copied())).collect()
    };
    let clean = |rows: &[ResultRow], c: &str, n: &Option<String>| -> Vec<f64> {
        rows.iter().filter(|r| r.condition == c && &r.norm == n && r.sigma == 0.0).map(|r| r.clean_accuracy).collect()
    };
    let at = |rows: &[ResultRow], c: &str, n: &Option<String>, sigma: f64| -> Vec<f64> {
        rows.iter().filter(|r| r.condition == c && &r.norm == n && r.sigma == sigma).map(|r| r.retained).collect()
    };
    let text = |v: &[f64], digits: usize| -> String {
        match (mean(v), v.len()) {
            (Ok(m), 1) => format!("{m:.digits$}"),
            (Ok(m), _) => format!("{m:.digits$} ± {:.digits$}", sample_std(v).unwrap_or(f64::NAN)),
            _ => "—".into(),
        }
    };
    let mut header = vec!["condition".to_string()];
    if rb.iter().chain(&ra).any(|r| r.norm.is_some()) {
        header.push("norm".into());
    }
    let with_norm = header.len() == 2;
    for s in sigmas {
        header.extend([format!("R({s}) {bl}"), format!("R({s}) {al}"), "Δ pp".into()]);
    }
    header.extend([format!("clean % {bl}"), format!("clean % {al}"), format!("boundary RMS {bl}"), format!("boundary RMS {al}")]);
    let mut rows = vec![];
    for (c, n) in distinct_values(rb.iter().chain(&ra).map(|r| (r.condition.clone(), r.norm.clone()))) {
        let mut line = vec![c.clone()];
        if with_norm {
            line.push(n.clone().unwrap_or_default());
        }
        for &s in sigmas {
            let (vb, va) = (at(&rb, &c, &n, s), at(&ra, &c, &n, s));
            line.push(text(&vb, 1));
            line.push(text(&va, 1));
            line.push(match (mean(&vb), mean(&va)) {
                (Ok(x), Ok(y)) => format!("{:+.1}", y - x),
                _ => "—".into(),
            });
        }
        line.push(text(&clean(&rb, &c, &n), 1));
        line.push(text(&clean(&ra, &c, &n), 1));
        line.push(text(&rms0(b, &rb, &c, &n), 4));
        line.push(text(&rms0(a, &ra, &c, &n), 4));
        rows.push(line);
    }
    let seeds_used = distinct_values(rb.iter().chain(&ra).map(|r| r.seed));
    let mut notes = vec![format!(
        "{bl}: {} (init {}) · {al}: {} (init {}) · seeds {:?} · retained % mean ± std over seeds; Δ = {al} − {bl}",
        b.experiment, b.init, a.experiment, a.init, seeds_used
    )];
    notes.extend(crate::tables::notes(a).into_iter().skip(1));
    notes.push("boundary RMS: the clean per-dimension RMS at the first boundary (the scale a fixed σ meets), mean over test images, then over seeds".into());
    Table { title: title.into(), notes, header, rows }
}

/// Read one result file, refusing one of a newer layout than this build writes.
pub fn read_result(path: &std::path::Path) -> crate::error::Result<AnyResult> {
    use crate::error::ReportError;
    let bytes = std::fs::read(path).map_err(ReportError::io(path))?;
    let r = AnyResult::from_json(&bytes).map_err(|source| ReportError::NotAResult { path: path.to_path_buf(), source })?;
    let schema = match &r {
        AnyResult::Vision(v) => v.schema,
        AnyResult::Robot(v) => v.schema,
        AnyResult::Theory(v) => v.schema,
        AnyResult::Tolerance(v) => v.schema,
    };
    ecnp_core::results::check_schema(schema, "the file").map_err(|why| ReportError::NewerSchema { path: path.to_path_buf(), why })?;
    Ok(r)
}

/// Read every `results/*.json` of the run folder `run`, in file-name order.
pub fn read_results(run: &std::path::Path) -> crate::error::Result<Vec<AnyResult>> {
    use crate::error::ReportError;
    let dir = run.join("results");
    let rd = std::fs::read_dir(&dir).map_err(|source| ReportError::NoResultsFolder { path: dir.clone(), source })?;
    let mut paths: Vec<std::path::PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "json")).collect();
    paths.sort();
    let mut out = vec![];
    for p in paths {
        out.push(read_result(&p)?);
    }
    if out.is_empty() {
        return Err(ReportError::NoResults(dir));
    }
    Ok(out)
}

/// The name `ecnp tables --only` takes for the tables built across results.
pub const COMPARISONS: &str = "comparisons";

/// The tables of `runs` that `only` selects (every one when None): each selected experiment's own
/// at its most faithful preset, then, when `only` is None or names them, the comparisons across
/// results ([`COMPARISONS`]) and the claims ([`CLAIMS`]: one table when the runs hold one preset;
/// with several, the claims side by side, then each preset's own table).
pub fn selected_tables(runs: &crate::runs::Runs, only: Option<&[String]>) -> Vec<Table> {
    let wants = |id: &str| only.is_none_or(|o| o.iter().any(|x| x == id));
    let mut v: Vec<_> = runs.best().values().filter(|r| wants(r.id())).flat_map(|r| r.tables()).collect();
    if wants(COMPARISONS) {
        v.extend(comparison_tables(runs));
    }
    if wants(CLAIMS) {
        let file = crate::claims::ClaimsFile::builtin();
        // The reproduction summary heads the claims.
        v.push(crate::summary::table(&file, runs));
        v.extend(crate::claims::claims_tables(&file, runs));
    }
    v
}

/// The name `ecnp tables --only` takes for the claims table (judged on every result).
pub const CLAIMS: &str = "claims";

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{result, row};

    #[test]
    fn the_width_table_gives_the_gap_by_width() {
        let mut rows = vec![];
        for (w, base, cons) in [(0.5, 80.0, 95.0), (0.125, 60.0, 70.0)] {
            for (c, v) in [("baseline", base), ("conservation", cons)] {
                for (sigma, r) in [(0.0, 100.0), (0.2, v)] {
                    rows.push(ResultRow { norm: Some("none".into()), width: Some(w), clean_accuracy: 50.0, ..row(c, 42, sigma, r) });
                }
            }
        }
        let t = &width_tables(&result(rows), &[0.2])[0];
        assert_eq!(t.header, ["width", "clean acc % baseline", "clean acc % conservation", "σ=0.2 baseline", "σ=0.2 conservation", "σ=0.2 cons − base (pp)"]);
        // Smallest width first, the gap conservation − baseline.
        assert_eq!(t.rows[0], ["×0.125", "50.00", "50.00", "60.0", "70.0", "+10.0"]);
        assert_eq!(t.rows[1][5], "+15.0");
        assert!(t.title.ends_with("without BatchNorm — retained % by width"));
    }

    #[test]
    fn distinct_sorted_keeps_one_of_each_number_smallest_first() {
        assert_eq!(distinct_sorted([0.5, 0.1, 0.5, 2.0, 0.0, 0.1]), vec![0.0, 0.1, 0.5, 2.0]);
    }

    #[test]
    fn reading_results_names_what_is_wrong() {
        use crate::error::ReportError;
        let tmp = tempfile::tempdir().unwrap();
        let run = tmp.path();
        let err = read_results(run).unwrap_err();
        assert!(
            matches!(err, ReportError::NoResultsFolder { .. })
                && err.to_string().ends_with("results: cannot read the results folder (run `ecnp reproduce` first)"),
            "{err}"
        );
        std::fs::create_dir_all(run.join("results")).unwrap();
        assert!(matches!(read_results(run).unwrap_err(), ReportError::NoResults(_)));
        let mut r = result(vec![row("baseline", 1, 0.0, 100.0)]);
        r.experiment = "exp1".into();
        std::fs::write(run.join("results/exp1.json"), serde_json::to_vec(&r).unwrap()).unwrap();
        std::fs::write(run.join("results/exp1.csv"), "not read").unwrap();
        let back = read_results(run).unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].as_vision(), Some(&r));
        let mut newer = r.clone();
        newer.schema = ecnp_core::results::SCHEMA + 1;
        std::fs::write(run.join("results/exp1.json"), serde_json::to_vec(&newer).unwrap()).unwrap();
        assert!(read_results(run).unwrap_err().to_string().contains("newer than this ecnp's"), "a newer layout is refused");
        std::fs::write(run.join("results/exp1.json"), serde_json::to_vec(&r).unwrap()).unwrap();
        std::fs::write(run.join("results/broken.json"), "{").unwrap();
        let err = read_results(run).unwrap_err();
        assert!(err.to_string().ends_with("results/broken.json: not an ecnp result file"), "{err}");
        assert!(std::error::Error::source(&err).is_some(), "the parser's message is kept as the cause");
    }

    #[test]
    fn robot_runs_table_counts_positive_runs() {
        use ecnp_core::results::{RobotCell, RobotResult};
        let cell = |seam: &str, per_run: Vec<u64>| RobotCell {
            noise: "depth_drift".into(),
            sigma: 0.04,
            seam: seam.into(),
            successes: per_run.iter().sum(),
            trials: 30,
            per_run,
            placed: 0,
            mean_attempts: 1.0,
            wilson_lo: 0.0,
            wilson_hi: 1.0,
        };
        let r = RobotResult {
            experiment: "exp5".into(),
            schema: ecnp_core::results::SCHEMA,
            title: "t".into(),
            preset: "quick".into(),
            preset_changes: vec![],
            seeds: vec![1, 2, 3],
            trials_per_run: 10,
            e0: 0.4264,
            p_clean: [0.5, 0.0, 0.42],
            max_attempts: 2,
            cells: vec![cell("off", vec![5, 6, 7]), cell("conservation", vec![7, 6, 9])],
            paper: vec![],
        };
        let t = robot_runs_table(&r);
        assert_eq!(t.rows, vec![vec!["depth_drift", "0.04", "5 / 7 (+20.0)", "6 / 6 (+0.0)", "7 / 9 (+20.0)", "2/3"]]);
        let mut one = r.clone();
        one.max_attempts = 1;
        one.cells[1].successes = 15;
        let t = robot_attempts_table(&[&r, &one]);
        assert_eq!(t.header[2], "max_attempts 1: off / cons (gap pp)");
        assert_eq!(t.rows, vec![vec!["depth_drift", "0.04", "18/30 / 15/30 (-10.0)", "18/30 / 22/30 (+13.3)"]]);
        // Among the comparisons: with the main run, and with the sensitivity runs alone (what
        // `reproduce exp5_attempts` holds); one run alone has nothing to compare.
        let runs = |v: Vec<RobotResult>| crate::runs::Runs::from_results(std::path::Path::new("r"), v.into_iter().map(AnyResult::Robot).collect());
        let attempts = |t: &[Table]| t.iter().filter(|t| t.title.contains("grasp attempts allowed")).count();
        let (mut a1, mut a3) = (one.clone(), r.clone());
        (a1.experiment, a3.experiment, a3.max_attempts) = ("exp5_attempts1".into(), "exp5_attempts3".into(), 3);
        assert_eq!(attempts(&comparison_tables(&runs(vec![r.clone(), one.clone()]))), 1);
        assert_eq!(attempts(&comparison_tables(&runs(vec![a1, a3]))), 1);
        assert_eq!(attempts(&comparison_tables(&runs(vec![r.clone()]))), 0);
    }

    #[test]
    fn parameters_table_puts_our_counts_beside_the_papers() {
        let mut r = result(vec![row("baseline", 1, 0.0, 100.0), row("baseline", 2, 0.0, 100.0), row("conservation", 1, 0.0, 100.0)]);
        r.parameters.insert("baseline1".into(), 61_578);
        r.parameters.insert("baseline2".into(), 61_578);
        r.parameters.insert("conservation1".into(), 61_000);
        r.paper.push(PaperPoint {
            condition: "baseline".into(),
            depth: Some(2),
            norm: None,
            noise: "parameters".into(),
            sigma: 0.0,
            retained: 61_578.0,
            std: None,
        });
        let t = parameters_table(&[&r]).unwrap();
        assert_eq!(t.header, ["condition", "depth 2 (ours)", "depth 2 (paper)"]);
        assert_eq!(t.rows, vec![vec!["baseline", "61,578", "61,578"], vec!["conservation", "61,000", "–"]]);
        assert!(parameters_table(&[&result(vec![])]).is_none());
    }

    #[test]
    fn compare_table_puts_two_settings_side_by_side() {
        let before = result(vec![row("baseline", 1, 0.0, 100.0), row("baseline", 1, 0.2, 40.0), row("baseline", 2, 0.2, 50.0)]);
        let mut after = result(vec![row("baseline", 1, 0.0, 100.0), row("baseline", 1, 0.2, 60.0), row("baseline", 2, 0.2, 70.0)]);
        after.boundary_rms.insert("baseline1".into(), vec![0.5, 0.25]);
        after.init = "pytorch".into();
        let t = compare_table("cmp", ("tch", &before), ("pytorch", &after), &[0.2], None);
        assert_eq!(t.header[1..4], ["R(0.2) tch".to_string(), "R(0.2) pytorch".into(), "Δ pp".into()]);
        assert_eq!(t.rows, vec![vec!["baseline", "45.0 ± 7.1", "65.0 ± 7.1", "+20.0", "80.0", "80.0", "—", "0.5000"]]);
        let one = compare_table("cmp", ("a", &before), ("b", &after), &[0.2], Some(&[2]));
        assert_eq!(one.rows[0][1..4], ["50.0".to_string(), "70.0".into(), "+20.0".into()]);
    }

    #[test]
    fn seeds_table_aggregates_and_tests() {
        let mut rows = vec![];
        for (seed, b, c) in [(1, 50.0, 90.0), (2, 52.0, 91.0), (3, 54.0, 92.0)] {
            rows.extend([row("baseline", seed, 0.0, 100.0), row("conservation", seed, 0.0, 100.0)]);
            rows.extend([row("baseline", seed, 0.1, b), row("conservation", seed, 0.1, c)]);
        }
        let t = seeds_table(&result(rows));
        assert_eq!(t.header.len(), 1 + 2 * 2 + 2);
        assert_eq!(t.rows.len(), 2);
        assert_eq!(t.rows[0][1], "100.0 ± 0.0");
        // σ = 0.1: baseline 52 ± 2, paper 58.3 ± 1.1; conservation 91 ± 1; gap +39.
        assert_eq!(&t.rows[1][..5], ["0.1", "52.0 ± 2.0", "58.3 ± 1.1", "91.0 ± 1.0", "–"]);
        assert_eq!(t.rows[1][5], "+39.0");
        // Welch: t = 39/sqrt(4/3 + 1/3) → p ≈ 1.3e-4 on ≈ 2.9 df; just check it is small.
        let p: f64 = t.rows[1][6].parse().unwrap();
        assert!(p < 1e-3, "{p}");
        assert!(t.notes[0].starts_with("preset: smoke · init: pytorch · n = 3 seeds (1, 2, 3)"), "{}", t.notes[0]);
        // Without a single paper value, no "(paper)" columns.
        let mut bare = result(t.rows.iter().map(|_| row("baseline", 1, 0.0, 100.0)).collect());
        bare.paper.clear();
        let t = seeds_table(&bare);
        assert_eq!(t.header, ["σ", "baseline"]);
        assert_eq!(t.rows[0], ["0", "100.0 ± 0.0"]);
    }

    #[test]
    fn snr_scale_table_has_one_value_per_model() {
        let mut rows = vec![];
        for (seed, scale) in [(1, 0.30), (2, 0.32), (3, 0.34)] {
            for sigma in [0.0, 0.1] {
                rows.push(row("baseline", seed, sigma, 90.0));
                let mut snr = row("baseline", seed, sigma, 95.0);
                snr.snr_matched = true;
                snr.snr_scale = Some(vec![scale]);
                rows.push(snr);
            }
        }
        let r = result(rows);
        let t = snr_scale_table(&r).unwrap();
        assert_eq!(t.header, ["condition", "model", "boundary 1"]);
        // Mean of 0.30, 0.32, 0.34 and its sample sd 0.02: the two σ rows per model count once.
        assert_eq!(t.rows, [["baseline", "depth 2", "0.3200 ± 0.0200"]]);
        assert!(tables_for(&r).iter().any(|x| x.title.ends_with("σ multiplier of the SNR-matched cells")));
        let mut raw = r.clone();
        raw.rows.retain(|x| !x.snr_matched);
        assert!(snr_scale_table(&raw).is_none());
        // Without a conservation condition there is no focus table.
        assert!(snr_focus_table(&r, 0.1).is_none());
    }

    #[test]
    fn snr_focus_table_compares_with_conservation_in_both_modes() {
        let mut rows = vec![];
        for seed in [1, 2] {
            for (c, raw, snr) in [("baseline", 45.0, 90.0), ("conservation", 88.0, 88.0), ("l2fixed", 87.0, 87.5)] {
                let mut a = row(c, seed, 0.2, raw + seed as f64);
                let mut b = row(c, seed, 0.2, snr + seed as f64);
                b.snr_matched = true;
                if c != "baseline" {
                    a.e0 = Some(64.0);
                    b.e0 = Some(64.0);
                }
                rows.extend([a, b]);
            }
        }
        let t = snr_focus_table(&result(rows), 0.2).unwrap();
        assert_eq!(t.header[2], "raw σ: − conservation (pp)");
        assert_eq!(t.rows[0], ["baseline", "46.5 ± 0.7", "-43.0", "91.5 ± 0.7", "+2.0"]);
        assert_eq!(t.rows[1][2], "·");
        assert_eq!(t.rows[2][2..], ["-1.0", "89.0 ± 0.7", "-0.5"]);
    }
}

/// Table 7's layout: successes per noise kind and σ, off vs conservation, the gap, Wilson 95%
/// intervals, the paper's counts beside ours.
pub fn robot_table(r: &ecnp_core::results::RobotResult) -> Table {
    let header = ["noise", "σ (m)", "off (ours)", "conservation (ours)", "gap pp (ours)", "off (paper)", "conservation (paper)", "gap pp (paper)"]
        .map(String::from)
        .to_vec();
    let find = |noise: &str, sigma: f64, seam: &str| r.cells.iter().find(|c| c.noise == noise && sigma_key(c.sigma) == sigma_key(sigma) && c.seam == seam);
    let pfind = |noise: &str, sigma: f64, seam: &str| r.paper.iter().find(|c| c.noise == noise && sigma_key(c.sigma) == sigma_key(sigma) && c.seam == seam);
    let rate = |s: u64, n: u64| if n == 0 { 0.0 } else { 100.0 * s as f64 / n as f64 };
    let mut rows = vec![];
    let groups = {
        let mut g: Vec<(String, f64)> = vec![];
        for c in &r.cells {
            if !g.iter().any(|(n, s)| *n == c.noise && sigma_key(*s) == sigma_key(c.sigma)) {
                g.push((c.noise.clone(), c.sigma));
            }
        }
        g
    };
    for (noise, sigma) in groups {
        let (off, con) = (find(&noise, sigma, "off"), find(&noise, sigma, "conservation"));
        let ours = |c: Option<&ecnp_core::results::RobotCell>| match c {
            Some(c) => format!("{}/{} [{:.0}–{:.0}%]", c.successes, c.trials, 100.0 * c.wilson_lo, 100.0 * c.wilson_hi),
            None => "–".into(),
        };
        let gap = match (off, con) {
            (Some(a), Some(b)) => format!("{:+.1}", rate(b.successes, b.trials) - rate(a.successes, a.trials)),
            _ => "–".into(),
        };
        let (po, pc) = (pfind(&noise, sigma, "off"), pfind(&noise, sigma, "conservation"));
        let paper = |c: Option<&ecnp_core::results::RobotPaperPoint>| c.map(|c| format!("{}/{}", c.successes, c.trials)).unwrap_or("–".into());
        let pgap = match (po, pc) {
            (Some(a), Some(b)) => format!("{:+.1}", rate(b.successes, b.trials) - rate(a.successes, a.trials)),
            _ => "–".into(),
        };
        rows.push(vec![noise.clone(), sigma_key(sigma), ours(off), ours(con), gap, paper(po), paper(pc), pgap]);
    }
    let notes = vec![
        format!(
            "preset: {} · n = {} runs (seeds {}) × {} trials per cell · E0 = {:.4} m² from p_clean = ({:.3}, {:.3}, {:.3}) · up to {} grasp attempts per trial",
            r.preset,
            r.seeds.len(),
            r.seeds.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", "),
            r.trials_per_run,
            r.e0,
            r.p_clean[0],
            r.p_clean[1],
            r.p_clean[2],
            r.max_attempts
        ),
        if r.preset_changes.is_empty() {
            "the paper's protocol, unchanged".into()
        } else {
            format!("preset changes vs the paper: {}", r.preset_changes.join("; "))
        },
        "success = the sequencer's verified grasp (test-lift and post-lift checks); [..] = Wilson 95% interval".into(),
    ];
    Table { title: r.title.clone(), notes, header, rows }
}

/// Experiment 5 run by run: for each noise and σ, the gap (conservation − off, pp) in every run
/// (seed) and how many runs are positive, the evidence behind the paper's "all three cells
/// positive in all three runs" for depth drift.
pub fn robot_runs_table(r: &ecnp_core::results::RobotResult) -> Table {
    let mut header = vec!["noise".to_string(), "σ (m)".into()];
    for s in &r.seeds {
        header.push(format!("run {s}: off / cons (gap pp)"));
    }
    header.push("runs with gap > 0".into());
    let mut rows = vec![];
    for off in r.cells.iter().filter(|c| c.seam == "off") {
        let Some(con) = r.cells.iter().find(|c| c.seam == "conservation" && c.noise == off.noise && sigma_key(c.sigma) == sigma_key(off.sigma)) else {
            continue;
        };
        let mut line = vec![off.noise.clone(), sigma_key(off.sigma)];
        let mut positive = 0;
        for (a, b) in off.per_run.iter().zip(&con.per_run) {
            let gap = 100.0 * (*b as f64 - *a as f64) / r.trials_per_run as f64;
            positive += usize::from(gap > 0.0);
            line.push(format!("{a} / {b} ({gap:+.1})"));
        }
        line.push(format!("{positive}/{}", off.per_run.len().min(con.per_run.len())));
        rows.push(line);
    }
    let notes = vec![format!("preset: {} · {} trials per cell per run · successes per run, off / conservation", r.preset, r.trials_per_run)];
    Table { title: "Experiment 5 per run: the conservation gap in each run".into(), notes, header, rows }
}

/// Experiment 5's sensitivity to the grasp attempts allowed per trial: for each noise and σ,
/// off / conservation successes and the gap under every `max_attempts` among `runs` (the main run
/// and its `exp5_attempts<n>` runs), in attempt order.
pub fn robot_attempts_table(runs: &[&ecnp_core::results::RobotResult]) -> Table {
    let mut runs: Vec<_> = runs.to_vec();
    runs.sort_by_key(|r| r.max_attempts);
    let mut header = vec!["noise".to_string(), "σ (m)".into()];
    for r in &runs {
        header.push(format!("max_attempts {}: off / cons (gap pp)", r.max_attempts));
    }
    let cells = |r: &ecnp_core::results::RobotResult, noise: &str, sigma: f64| {
        let f = |seam: &str| r.cells.iter().find(|c| c.noise == noise && sigma_key(c.sigma) == sigma_key(sigma) && c.seam == seam);
        match (f("off"), f("conservation")) {
            (Some(a), Some(b)) => {
                let rate = |c: &ecnp_core::results::RobotCell| 100.0 * c.successes as f64 / c.trials.max(1) as f64;
                format!("{}/{} / {}/{} ({:+.1})", a.successes, a.trials, b.successes, b.trials, rate(b) - rate(a))
            }
            _ => "–".into(),
        }
    };
    let groups = runs.first().map(|r| distinct_values(r.cells.iter().map(|c| (c.noise.clone(), c.sigma.to_bits())))).unwrap_or_default();
    let rows = groups
        .iter()
        .map(|(n, s)| {
            let mut line = vec![n.clone(), sigma_key(f64::from_bits(*s))];
            line.extend(runs.iter().map(|r| cells(r, n, f64::from_bits(*s))));
            line
        })
        .collect();
    let notes = vec![format!(
        "preset: {} · the same trials (seeds, noise draws) under each max_attempts; the protocol's value is exp5.toml's, the others are a sensitivity table, not a tuning",
        runs.first().map(|r| r.preset.as_str()).unwrap_or("")
    )];
    Table { title: "Experiment 5: success vs grasp attempts allowed per trial".into(), notes, header, rows }
}

/// The paper's Table 1 from our models: trainable parameters by condition and pipeline depth over
/// every pipeline result among `results`, the paper's counts beside (its `parameters` points).
pub fn parameters_table(results: &[&ExperimentResult]) -> Option<Table> {
    let mut ours: BTreeMap<(String, usize), Vec<i64>> = BTreeMap::new();
    let mut paper: BTreeMap<(String, usize), f64> = BTreeMap::new();
    let mut order: Vec<String> = vec![];
    for r in results {
        for row in r.rows.iter().filter(|x| x.arch == "pipeline") {
            let (Some(d), Some(n)) = (row.depth, r.parameters.get(&row.model_key)) else { continue };
            let v = ours.entry((row.condition.clone(), d)).or_default();
            if !v.contains(n) {
                v.push(*n);
            }
            if !order.contains(&row.condition) {
                order.push(row.condition.clone());
            }
        }
        for p in r.paper.iter().filter(|p| p.noise == "parameters") {
            if let Some(d) = p.depth {
                paper.insert((p.condition.clone(), d), p.retained);
                if !order.contains(&p.condition) {
                    order.push(p.condition.clone());
                }
            }
        }
    }
    if ours.is_empty() {
        return None;
    }
    let mut depths: Vec<usize> = ours.keys().chain(paper.keys()).map(|(_, d)| *d).collect();
    depths.sort();
    depths.dedup();
    let mut header = vec!["condition".to_string()];
    for d in &depths {
        header.push(format!("depth {d} (ours)"));
        header.push(format!("depth {d} (paper)"));
    }
    let count = |n: i64| {
        let s = n.to_string();
        let mut out = String::new();
        for (i, ch) in s.chars().enumerate() {
            if i > 0 && (s.len() - i).is_multiple_of(3) {
                out.push(',');
            }
            out.push(ch);
        }
        out
    };
    let rows = order
        .iter()
        .map(|c| {
            let mut line = vec![c.clone()];
            for d in &depths {
                line.push(match ours.get(&(c.clone(), *d)).map(Vec::as_slice) {
                    Some([n]) => count(*n),
                    Some(v) if !v.is_empty() => format!("varies: {}", v.iter().map(|n| count(*n)).collect::<Vec<_>>().join(", ")),
                    _ => "–".into(),
                });
                line.push(paper.get(&(c.clone(), *d)).map(|p| count(*p as i64)).unwrap_or("–".into()));
            }
            line
        })
        .collect();
    let notes = vec![
        "trainable parameters of the models trained here (BatchNorm's weight and bias counted, running statistics not); – : not trained / not reported".into(),
    ];
    Some(Table { title: "Table 1: parameters by condition and depth".into(), notes, header, rows })
}

/// The tables built from several results: the paper's Table 1, then the fidelity comparisons of
/// two results where both are among `runs` at one preset (Experiment 1 under tch's init vs
/// PyTorch's, and its seed-42 models with the cosine schedule stepped per epoch vs per step). Each
/// comparison uses the most faithful preset that has both sides; two presets are never mixed in
/// one table.
pub fn comparison_tables(runs: &crate::runs::Runs) -> Vec<Table> {
    let best = runs.best();
    let vision: Vec<&ExperimentResult> = best.values().filter_map(|r| r.as_vision()).collect();
    let mut v: Vec<Table> = parameters_table(&vision).into_iter().collect();
    let presets = runs.presets();
    // Experiment 5's runs under each max_attempts (the main run among them or not: the sensitivity
    // runs alone are several), at the most faithful preset that has more than one.
    let is_robot = |x: &ecnp_core::results::RobotResult| x.experiment == "exp5" || x.experiment.starts_with("exp5_attempts");
    let robots_at = |p: &String| -> Vec<&ecnp_core::results::RobotResult> {
        runs.all.iter().filter_map(|r| r.as_robot()).filter(|x| is_robot(x) && &x.preset == p).collect()
    };
    if let Some(robots) = presets.iter().map(robots_at).find(|r| r.len() > 1) {
        v.push(robot_attempts_table(&robots));
    }
    let pair = |a: &str, b: &str| {
        presets.iter().find_map(|p| {
            let find = |id: &str| runs.all.iter().filter_map(|r| r.as_vision()).find(|v| v.experiment == id && &v.preset == p);
            Some((find(a)?, find(b)?))
        })
    };
    if let Some((before, after)) = pair("init_tch", "exp1") {
        v.push(compare_table(
            "Initialisation before/after: Experiment 1 under tch's layer defaults vs PyTorch's reset_parameters",
            ("tch init", before),
            ("PyTorch init", after),
            &[0.1, 0.2, 0.5],
            None,
        ));
    }
    if let Some((epoch, step)) = pair("exp1", "schedule") {
        v.push(compare_table(
            "Schedule sensitivity: cosine per epoch (Experiment 1's models) vs per step, seed 42",
            ("per epoch", epoch),
            ("per step", step),
            &[0.1, 0.2, 0.5],
            Some(&[42]),
        ));
    }
    v
}

/// A result file of either kind.
#[derive(Clone, Debug, PartialEq)]
pub enum AnyResult {
    /// Experiments 1–4 and the controls.
    Vision(ExperimentResult),
    /// Experiment 5.
    Robot(ecnp_core::results::RobotResult),
    /// The theory measured on trained models.
    Theory(ecnp_core::results::TheoryResult),
    /// Experiment 5's controller tolerance map and its predictions.
    Tolerance(ecnp_core::tolerance::ToleranceResult),
}

impl AnyResult {
    /// Parse a result file's JSON.
    pub fn from_json(bytes: &[u8]) -> std::result::Result<AnyResult, serde_json::Error> {
        match serde_json::from_slice::<ExperimentResult>(bytes) {
            Ok(v) => Ok(AnyResult::Vision(v)),
            Err(e) => serde_json::from_slice(bytes)
                .map(AnyResult::Robot)
                .or_else(|_| serde_json::from_slice(bytes).map(AnyResult::Theory))
                .or_else(|_| serde_json::from_slice(bytes).map(AnyResult::Tolerance))
                .map_err(|_| e),
        }
    }

    /// The vision result, if it is one.
    pub fn as_vision(&self) -> Option<&ExperimentResult> {
        match self {
            AnyResult::Vision(v) => Some(v),
            _ => None,
        }
    }

    /// The robot result, if it is one.
    pub fn as_robot(&self) -> Option<&ecnp_core::results::RobotResult> {
        match self {
            AnyResult::Robot(r) => Some(r),
            _ => None,
        }
    }

    /// The preset it was measured at (`paper`, `quick`, `smoke`).
    pub fn preset(&self) -> &str {
        match self {
            AnyResult::Vision(v) => &v.preset,
            AnyResult::Robot(r) => &r.preset,
            AnyResult::Theory(t) => &t.preset,
            AnyResult::Tolerance(t) => &t.preset,
        }
    }

    /// The experiment id.
    pub fn id(&self) -> &str {
        match self {
            AnyResult::Vision(v) => &v.experiment,
            AnyResult::Robot(r) => &r.experiment,
            AnyResult::Theory(t) => &t.experiment,
            AnyResult::Tolerance(t) => &t.experiment,
        }
    }

    /// Its tables.
    pub fn tables(&self) -> Vec<Table> {
        match self {
            AnyResult::Vision(v) => tables_for(v),
            AnyResult::Robot(r) => vec![robot_table(r), robot_runs_table(r)],
            AnyResult::Theory(t) => crate::theory::tables(t),
            AnyResult::Tolerance(t) => crate::tolerance::tables(t),
        }
    }
}
