//! The tables of the grid experiments (1–4 and the controls): Table 2 by seed, Table 3 by depth,
//! Table 4 by noise type, the bias draws, the width study, ResNet-18's Tables 5–6, SNR matching.

use ecnp_core::arch::{ArchKind, Norm};
use ecnp_core::results::{ExperimentResult, ResultRow, RowCondition, RowNoise};
use ecnp_core::stats::{mean, sample_std, welch_t_test};
use ecnp_core::{ConditionKind, NoiseKind};

use super::cells::*;
use crate::table::Table;

/// A table of a result without rows: its title and notes, nothing measured.
fn empty_table(result: &ExperimentResult) -> Table {
    Table {
        title: format!("{} — no rows", result.title),
        notes: notes(result),
        header: vec![],
        rows: vec![],
    }
}

/// How a table names a normalisation of the rows' architecture: a transformer's `none` is
/// without LayerNorm, a ResNet's without BatchNorm.
fn norm_label(norm: Norm, rows: &[ResultRow]) -> &'static str {
    let transformer = rows.iter().any(|r| r.arch == Some(ArchKind::Vit));
    match norm {
        Norm::Bn => "with BatchNorm",
        Norm::None if transformer => "without LayerNorm",
        Norm::None => "without BatchNorm",
        Norm::PreLn => "with pre-LN",
    }
}

/// Table 2's layout: σ × condition, mean ± std over seeds, the paper beside, Welch's p. Where a
/// condition was trained at several E0, each E0 is its own column.
pub fn seeds_table(result: &ExperimentResult) -> Table {
    let cells = by_cell(result);
    let variants = variants_of(result);
    let label = |v: &Variant| variant_label(&variants, v);
    let Some(first) = result.rows.first() else {
        return empty_table(result);
    };
    let (noise, depth, norm, snr) = (first.noise, first.depth, first.norm, first.snr_matched);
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
    let base = variants
        .iter()
        .find(|(c, _)| *c == RowCondition::BASELINE)
        .cloned();
    if let (Some(cv), Some(_)) = (&cons, &base) {
        let which = if several_budgets(&variants, RowCondition::CONSERVATION) {
            label(cv).replacen("conservation", "cons", 1)
        } else {
            "cons".into()
        };
        header.push(format!("{which} − base (pp)"));
        header.push("Welch p".into());
    }
    let mut rows = vec![];
    for s in sigmas(result) {
        let key = |(c, e): &Variant| CellKey {
            condition: *c,
            depth,
            norm,
            noise,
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
                    row.push(format!(
                        "{:+.1}",
                        mean(a).unwrap_or(0.0) - mean(b).unwrap_or(0.0)
                    ));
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
    Table {
        title: format!("{} — retained % ({noise} noise, {which})", result.title),
        notes: notes(result),
        header,
        rows,
    }
}

/// Table 3's layout: depth rows, (σ, condition) columns at the paper's two σ, ours (paper).
pub fn depth_table(result: &ExperimentResult, focus: &[f64]) -> Table {
    let cells = by_cell(result);
    let conditions = distinct(&result.rows, |r| r.condition);
    let depths = distinct(&result.rows, |r| r.depth);
    let Some(noise) = result.rows.first().map(|r| r.noise) else {
        return empty_table(result);
    };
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
                let e0 = result
                    .rows
                    .iter()
                    .find(|r| r.condition == *c)
                    .and_then(|r| r.e0.map(sigma_key));
                let k = CellKey {
                    condition: *c,
                    depth: *d,
                    norm: None,
                    noise,
                    sigma: sigma_key(*s),
                    e0,
                    snr: false,
                };
                let ours = cells.get(&k).map(|v| mean_std(v)).unwrap_or("–".into());
                row.push(format!("{ours} ({})", paper_text(paper_for(result, &k))));
            }
        }
        rows.push(row);
    }
    Table {
        title: format!("{} — retained %", result.title),
        notes: notes(result),
        header,
        rows,
    }
}

/// The whole grid: one row per (condition, depth/norm, noise), one column per σ.
pub fn grid_table(result: &ExperimentResult) -> Table {
    let cells = by_cell(result);
    let ss = sigmas(result);
    let mut header = vec!["condition".to_string(), "model".into(), "noise".into()];
    header.extend(ss.iter().map(|s| format!("σ={s}")));
    let mut rows = vec![];
    let groups = distinct(&result.rows, |r| {
        (
            r.condition,
            r.e0.map(sigma_key),
            r.depth,
            r.norm,
            r.noise,
            r.snr_matched,
        )
    });
    for (c, e0, d, n, noise, snr) in groups {
        let mut model = match (&d, &n) {
            (Some(d), _) => format!("depth {d}"),
            (None, Some(n)) => format!("norm {}", n.name()),
            _ => String::new(),
        };
        if let Some(e) = &e0 {
            model.push_str(&format!(" E0={e}"));
        }
        let noise_label = if snr {
            format!("{noise} (SNR-matched)")
        } else {
            noise.name().to_string()
        };
        let mut row = vec![c.name().to_string(), model, noise_label];
        for s in &ss {
            let k = CellKey {
                condition: c,
                depth: d,
                norm: n,
                noise,
                sigma: s.clone(),
                e0: e0.clone(),
                snr,
            };
            row.push(cells.get(&k).map(|v| mean_std(v)).unwrap_or("–".into()));
        }
        rows.push(row);
    }
    Table {
        title: format!("{} — full grid, retained %", result.title),
        notes: vec![],
        header,
        rows,
    }
}

/// Table 4's layout: noise types at one σ, baseline vs conservation, the advantage, the paper beside.
pub fn noise_table(result: &ExperimentResult, sigma: f64) -> Table {
    let cells = by_cell(result);
    let noises = distinct(&result.rows, |r| r.noise);
    let depth = result.rows.first().and_then(|r| r.depth);
    let header = [
        "noise",
        "baseline (ours)",
        "conservation (ours)",
        "advantage (ours)",
        "baseline (paper)",
        "conservation (paper)",
        "advantage (paper)",
    ]
    .map(String::from)
    .to_vec();
    let mut rows = vec![];
    for n in noises {
        let e0 = |c: RowCondition| {
            result
                .rows
                .iter()
                .find(|r| r.condition == c)
                .and_then(|r| r.e0.map(sigma_key))
        };
        let k = |c: RowCondition| CellKey {
            condition: c,
            depth,
            norm: None,
            noise: n,
            sigma: sigma_key(sigma),
            e0: e0(c),
            snr: false,
        };
        let get = |c: RowCondition| cells.get(&k(c)).and_then(|v| mean(v).ok());
        let pget = |c: RowCondition| paper_for(result, &k(c)).map(|p| p.retained);
        let fmt = |v: Option<f64>| v.map(|v| format!("{v:.1}")).unwrap_or("–".into());
        let adv = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) => format!("{:+.1}", a - b),
            _ => "–".into(),
        };
        let (base, cons) = (RowCondition::BASELINE, RowCondition::CONSERVATION);
        let (b, c, pb, pc) = (get(base), get(cons), pget(base), pget(cons));
        rows.push(vec![
            n.name().to_string(),
            fmt(b),
            fmt(c),
            adv(c, b),
            fmt(pb),
            fmt(pc),
            adv(pc, pb),
        ]);
    }
    Table {
        title: format!("{} — retained % at σ = {sigma}", result.title),
        notes: notes(result),
        header,
        rows,
    }
}

/// The systematic-bias cells measured over several bias draws, beside the same model's Gaussian
/// cell at the same σ: the draw the paper's definition makes (draw 0), the mean and SD over the
/// draws, and whether the mean differs from the Gaussian cell (a t interval over the draws; the
/// Gaussian cell is itself an average over every test image's own draw). None without draws.
pub fn draws_table(result: &ExperimentResult) -> Option<Table> {
    let drawn: Vec<&ResultRow> = result
        .rows
        .iter()
        .filter(|r| r.draws.is_some() && !r.snr_matched)
        .collect();
    let k = drawn.first()?.draws?.count;
    let header = [
        "condition",
        "model",
        "σ",
        "Gaussian",
        "bias, draw 0 (the paper's one)",
        &format!("bias, mean ± sd over {k} draws"),
        "mean − Gaussian [95%]",
    ]
    .map(String::from)
    .to_vec();
    let mut rows = vec![];
    for r in drawn {
        let d = r.draws?;
        let gauss = result.rows.iter().find(|g| {
            g.model_key == r.model_key
                && g.noise == RowNoise::Noise(NoiseKind::Gaussian)
                && g.level == r.level
                && !g.snr_matched
        });
        let (gauss_text, diff) = match gauss {
            Some(g) => {
                let half =
                    ecnp_core::stats::t975((d.count - 1) as f64) * d.sd / (d.count as f64).sqrt();
                let gap = d.mean - g.retained;
                (
                    format!("{:.1}", g.retained),
                    format!("{gap:+.1} [{:.1}, {:.1}]", gap - half, gap + half),
                )
            }
            None => ("–".into(), "–".into()),
        };
        let short_key: String = r.model_key.chars().take(8).collect();
        rows.push(vec![
            r.condition.name().to_string(),
            short_key,
            sigma_key(r.level),
            gauss_text,
            format!("{:.1}", r.retained),
            format!("{:.1} ± {:.1}", d.mean, d.sd),
            diff,
        ]);
    }
    Some(Table {
        title: format!(
            "{} — systematic bias over {k} independent bias vectors per cell, beside the Gaussian cell, retained %",
            result.title
        ),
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
    for (norm, snr) in distinct(&result.rows, |r| (r.norm, r.snr_matched))
        .into_iter()
        .filter_map(|(n, s)| n.map(|n| (n, s)))
    {
        let rows: Vec<&ResultRow> = result
            .rows
            .iter()
            .filter(|r| r.norm == Some(norm) && r.snr_matched == snr)
            .collect();
        let widths = distinct_sorted(rows.iter().filter_map(|r| r.width));
        let conditions = distinct_values(rows.iter().map(|r| r.condition));
        let at = |w: f64, c: RowCondition, s: f64| -> Option<&ResultRow> {
            rows.iter()
                .copied()
                .find(|r| r.width == Some(w) && r.condition == c && r.level == s)
        };
        let mut header = vec!["width".to_string()];
        header.extend(conditions.iter().map(|c| format!("clean acc % {c}")));
        for s in sigmas {
            header.extend(conditions.iter().map(|c| format!("σ={s} {c}")));
            header.push(format!("σ={s} cons − base (pp)"));
        }
        let mut lines = vec![];
        for w in widths {
            let mut line = vec![format!("×{w}")];
            line.extend(conditions.iter().map(|c| {
                at(w, *c, 0.0).map_or("–".into(), |r| format!("{:.2}", r.clean_accuracy))
            }));
            for s in sigmas {
                line.extend(
                    conditions.iter().map(|c| {
                        at(w, *c, *s).map_or("–".into(), |r| format!("{:.1}", r.retained))
                    }),
                );
                line.push(
                    match (
                        at(w, RowCondition::CONSERVATION, *s),
                        at(w, RowCondition::BASELINE, *s),
                    ) {
                        (Some(c), Some(b)) => format!("{:+.1}", c.retained - b.retained),
                        _ => "–".into(),
                    },
                );
            }
            lines.push(line);
        }
        let paper: Vec<String> = sigmas
            .iter()
            .filter_map(|s| {
                let p = |c: &str| {
                    result
                        .paper
                        .iter()
                        .find(|p| {
                            p.condition == c
                                && p.norm.as_deref() == Some(norm.name())
                                && p.sigma == *s
                        })
                        .map(|p| p.retained)
                };
                p(RowCondition::CONSERVATION.name())
                    .zip(p(RowCondition::BASELINE.name()))
                    .map(|(c, b)| format!("{:+.1} pp at σ = {s}", c - b))
            })
            .collect();
        let mut notes = notes(result);
        // The paper measured raw σ only.
        if !paper.is_empty() && !snr {
            notes.push(format!(
                "the paper's conservation − baseline at full width: {}",
                paper.join(", ")
            ));
        }
        let label = norm_label(norm, &result.rows);
        let mode = if snr { ", SNR-matched σ" } else { "" };
        out.push(Table {
            title: format!("{} — {label}{mode} — retained % by width", result.title),
            notes,
            header,
            rows: lines,
        });
    }
    out
}

/// The part of a result for one ResNet normalisation (rows and paper values).
pub fn for_norm(result: &ExperimentResult, norm: Norm) -> ExperimentResult {
    let mut r = result.clone();
    r.rows.retain(|x| x.norm == Some(norm));
    r.paper.retain(|x| x.norm.as_deref() == Some(norm.name()));
    r
}

/// Tables 5 and 6's layout: for each normalisation, σ × condition (ours beside the paper), then the
/// clean accuracies.
pub fn resnet_tables(result: &ExperimentResult) -> Vec<Table> {
    let mut out = vec![];
    // One table per norm and σ mode (raw, SNR-matched).
    for (n, snr) in distinct(&result.rows, |r| (r.norm, r.snr_matched))
        .into_iter()
        .filter_map(|(n, s)| n.map(|n| (n, s)))
    {
        let mut part = for_norm(result, n);
        part.rows.retain(|r| r.snr_matched == snr);
        let mut t = seeds_table(&part);
        let label = norm_label(n, &result.rows);
        let mode = if snr { ", SNR-matched σ" } else { "" };
        t.title = format!("{} — {label}{mode} — retained %", result.title);
        out.push(t);
    }
    let header = [
        "norm",
        "condition",
        "clean acc % (ours)",
        "clean acc % (paper)",
    ]
    .map(String::from)
    .to_vec();
    let mut rows = vec![];
    for (c, n) in distinct(&result.rows, |r| (r.condition, r.norm)) {
        let accs: Vec<f64> = distinct(
            &result
                .rows
                .iter()
                .filter(|r| r.condition == c && r.norm == n)
                .cloned()
                .collect::<Vec<_>>(),
            |r| (r.seed, r.clean_accuracy.to_bits()),
        )
        .into_iter()
        .map(|(_, b)| f64::from_bits(b))
        .collect();
        let paper = result
            .paper
            .iter()
            .find(|p| {
                p.condition == c.name()
                    && p.norm.as_deref() == n.map(Norm::name)
                    && p.noise == "clean_accuracy"
            })
            .map(|p| format!("{:.2}", p.retained))
            .unwrap_or("–".into());
        rows.push(vec![
            n.map_or("", Norm::name).to_string(),
            c.name().to_string(),
            mean_std(&accs),
            paper,
        ]);
    }
    out.push(Table {
        title: format!("{} — clean test accuracy", result.title),
        notes: notes(result),
        header,
        rows,
    });
    out
}

/// What the controls' tables say of the gain-less RMSNorm: not a second control beside conservation.
const SAME_FUNCTION: &str = "rmsnorm is conservation's function where E0 = d, as every controls file sets it (B then C rescale each sample to energy E0, RMSNorm to energy d: Proposition 2.1), and l2fixed is that function again (no longer trained): their gap is the rounding of E that training amplifies, not a second control";

/// Every condition at one σ, at raw and at SNR-matched σ, beside the reference conservation
/// (E0 = 64 where several budgets are in the grid): the controls' result in one small table, one
/// per normalisation where the grid has several (each titled by it). Empty unless the result has
/// both σ modes and a conservation condition.
pub fn snr_focus_tables(result: &ExperimentResult, sigma: f64) -> Vec<Table> {
    let norms = distinct_values(result.rows.iter().map(|r| r.norm));
    norms
        .iter()
        .filter_map(|&norm| {
            let named = norm
                .filter(|_| norms.len() > 1)
                .map(|n| norm_label(n, &result.rows));
            snr_focus_table(result, sigma, norm, named)
        })
        .collect()
}

/// [`snr_focus_tables`]'s table of the rows of normalisation `norm`, its title naming `named`.
fn snr_focus_table(
    result: &ExperimentResult,
    sigma: f64,
    norm: Option<Norm>,
    named: Option<&str>,
) -> Option<Table> {
    if !(result.rows.iter().any(|r| r.snr_matched) && result.rows.iter().any(|r| !r.snr_matched)) {
        return None;
    }
    let cells = by_cell(result);
    let variants = variants_of(result);
    let reference = reference_conservation(&variants)?;
    let first = result.rows.iter().find(|r| r.norm == norm)?;
    let key = |(c, e): &Variant, snr: bool| CellKey {
        condition: *c,
        depth: first.depth,
        norm,
        noise: first.noise,
        sigma: sigma_key(sigma),
        e0: e.clone(),
        snr,
    };
    let label = |v: &Variant| variant_label(&variants, v);
    let gap = |v: &Variant, snr: bool| match (
        cells.get(&key(v, snr)),
        cells.get(&key(&reference, snr)),
    ) {
        (Some(a), Some(b)) if v != &reference => format!(
            "{:+.1}",
            mean(a).unwrap_or(f64::NAN) - mean(b).unwrap_or(f64::NAN)
        ),
        (Some(_), Some(_)) => "·".into(),
        _ => "–".into(),
    };
    let cell = |v: &Variant, snr: bool| {
        cells
            .get(&key(v, snr))
            .map(|x| mean_std(x))
            .unwrap_or("–".into())
    };
    let r = label(&reference);
    let header = vec![
        "condition".to_string(),
        "raw σ: retained %".into(),
        format!("raw σ: − {r} (pp)"),
        "SNR-matched σ: retained %".into(),
        format!("SNR-matched σ: − {r} (pp)"),
    ];
    let rows = variants
        .iter()
        .map(|v| {
            vec![
                label(v),
                cell(v, false),
                gap(v, false),
                cell(v, true),
                gap(v, true),
            ]
        })
        .collect();
    let mut notes = notes(result);
    if variants
        .iter()
        .any(|(c, _)| *c == RowCondition::of(ConditionKind::Rmsnorm))
    {
        notes.push(SAME_FUNCTION.into());
    }
    Some(Table {
        title: match named {
            Some(n) => format!(
                "{} — {n}, at σ = {sigma}, raw and SNR-matched",
                result.title
            ),
            None => format!("{} — at σ = {sigma}, raw and SNR-matched", result.title),
        },
        notes,
        header,
        rows,
    })
}

/// What SNR-matched σ was multiplied by, per condition and boundary: each model's clean
/// per-dimension RMS there, mean ± sd over seeds. `None` when no row is SNR-matched (or the result
/// predates recorded scales).
pub fn snr_scale_table(result: &ExperimentResult) -> Option<Table> {
    let scaled: Vec<&ResultRow> = result
        .rows
        .iter()
        .filter(|r| r.snr_scale.is_some())
        .collect();
    let width = scaled
        .iter()
        .filter_map(|r| r.snr_scale.as_ref().map(Vec::len))
        .max()?;
    let header = ["condition", "model"]
        .into_iter()
        .map(String::from)
        .chain((1..=width).map(|b| format!("boundary {b}")))
        .collect();
    let mut rows = vec![];
    let owned: Vec<ResultRow> = scaled.iter().map(|r| (*r).clone()).collect();
    for (c, e0, d, n, w) in distinct(&owned, |r| {
        (
            r.condition,
            r.e0.map(sigma_key),
            r.depth,
            r.norm,
            r.width.map(sigma_key),
        )
    }) {
        // One scale per model (every SNR-matched cell of a model carries the same one).
        let group: Vec<ResultRow> = owned
            .iter()
            .filter(|r| {
                r.condition == c
                    && r.e0.map(sigma_key) == e0
                    && r.depth == d
                    && r.norm == n
                    && r.width.map(sigma_key) == w
            })
            .cloned()
            .collect();
        let per_model: Vec<Vec<f64>> = distinct(&group, |r| {
            (r.model_key.clone(), r.snr_scale.clone().unwrap_or_default())
        })
        .into_iter()
        .map(|(_, s)| s)
        .collect();
        let model = match (d, &n, &e0, &w) {
            (Some(d), _, Some(e), _) => format!("depth {d} E0={e}"),
            (Some(d), _, None, _) => format!("depth {d}"),
            (None, Some(n), _, Some(w)) => format!("norm {} ×{w}", n.name()),
            (None, Some(n), _, None) => format!("norm {}", n.name()),
            _ => String::new(),
        };
        let mut row = vec![c.name().to_string(), model];
        for b in 0..width {
            let v: Vec<f64> = per_model.iter().filter_map(|s| s.get(b).copied()).collect();
            row.push(if v.is_empty() {
                "–".into()
            } else {
                scale_text(&v)
            });
        }
        rows.push(row);
    }
    let mut notes = notes(result);
    notes.push("SNR-matched σ = σ × this scale: the model's clean per-dimension RMS at the boundary (mean over test images; mean ± sd over seeds)".into());
    Some(Table {
        title: format!("{} — σ multiplier of the SNR-matched cells", result.title),
        notes,
        header,
        rows,
    })
}

/// [`mean_std`] at the 4 decimals a scale needs.
fn scale_text(v: &[f64]) -> String {
    let m = mean(v).unwrap_or(f64::NAN);
    match sample_std(v) {
        Ok(sd) if v.len() > 1 => format!("{m:.4} ± {sd:.4}"),
        _ => format!("{m:.4}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{result, row};
    use crate::tables::tables_for;

    #[test]
    fn the_width_table_gives_the_gap_by_width() {
        let mut rows = vec![];
        for (w, base, cons) in [(0.5, 80.0, 95.0), (0.125, 60.0, 70.0)] {
            for (c, v) in [("baseline", base), ("conservation", cons)] {
                for (sigma, r) in [(0.0, 100.0), (0.2, v)] {
                    rows.push(ResultRow {
                        norm: Some(ecnp_core::arch::Norm::None),
                        width: Some(w),
                        clean_accuracy: 50.0,
                        ..row(c, 42, sigma, r)
                    });
                }
            }
        }
        let t = &width_tables(&result(rows), &[0.2])[0];
        assert_eq!(
            t.header,
            [
                "width",
                "clean acc % baseline",
                "clean acc % conservation",
                "σ=0.2 baseline",
                "σ=0.2 conservation",
                "σ=0.2 cons − base (pp)"
            ]
        );
        // Smallest width first, the gap conservation − baseline.
        assert_eq!(
            t.rows[0],
            ["×0.125", "50.00", "50.00", "60.0", "70.0", "+10.0"]
        );
        assert_eq!(t.rows[1][5], "+15.0");
        assert!(t.title.ends_with("without BatchNorm — retained % by width"));
    }

    #[test]
    fn seeds_table_aggregates_and_tests() {
        let mut rows = vec![];
        for (seed, b, c) in [(1, 50.0, 90.0), (2, 52.0, 91.0), (3, 54.0, 92.0)] {
            rows.extend([
                row("baseline", seed, 0.0, 100.0),
                row("conservation", seed, 0.0, 100.0),
            ]);
            rows.extend([
                row("baseline", seed, 0.1, b),
                row("conservation", seed, 0.1, c),
            ]);
        }
        let t = seeds_table(&result(rows));
        assert_eq!(t.header.len(), 1 + 2 * 2 + 2);
        assert_eq!(t.rows.len(), 2);
        assert_eq!(t.rows[0][1], "100.0 ± 0.0");
        // σ = 0.1: baseline 52 ± 2, paper 58.3 ± 1.1; conservation 91 ± 1; gap +39.
        assert_eq!(
            &t.rows[1][..5],
            ["0.1", "52.0 ± 2.0", "58.3 ± 1.1", "91.0 ± 1.0", "–"]
        );
        assert_eq!(t.rows[1][5], "+39.0");
        // Welch: t = 39/sqrt(4/3 + 1/3) → p ≈ 1.3e-4 on ≈ 2.9 df; just check it is small.
        let p: f64 = t.rows[1][6].parse().unwrap();
        assert!(p < 1e-3, "{p}");
        assert!(
            t.notes[0].starts_with("preset: smoke · init: pytorch · n = 3 seeds (1, 2, 3)"),
            "{}",
            t.notes[0]
        );
        // Without a single paper value, no "(paper)" columns.
        let mut bare = result(
            t.rows
                .iter()
                .map(|_| row("baseline", 1, 0.0, 100.0))
                .collect(),
        );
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
        assert!(
            tables_for(&r)
                .iter()
                .any(|x| x.title.ends_with("σ multiplier of the SNR-matched cells"))
        );
        let mut raw = r.clone();
        raw.rows.retain(|x| !x.snr_matched);
        assert!(snr_scale_table(&raw).is_none());
        // Without a conservation condition there is no focus table.
        assert!(snr_focus_tables(&r, 0.1).is_empty());
    }

    #[test]
    fn snr_focus_table_compares_with_conservation_in_both_modes() {
        let mut rows = vec![];
        for seed in [1, 2] {
            for (c, raw, snr) in [
                ("baseline", 45.0, 90.0),
                ("conservation", 88.0, 88.0),
                ("l2fixed", 87.0, 87.5),
            ] {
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
        let t = snr_focus_tables(&result(rows), 0.2).remove(0);
        assert_eq!(t.header[2], "raw σ: − conservation (pp)");
        assert_eq!(
            t.rows[0],
            ["baseline", "46.5 ± 0.7", "-43.0", "91.5 ± 0.7", "+2.0"]
        );
        assert_eq!(t.rows[1][2], "·");
        assert_eq!(t.rows[2][2..], ["-1.0", "89.0 ± 0.7", "-0.5"]);
        assert!(!t.title.contains("LayerNorm"));
        // A grid of two normalisations gets a table for each, named by it, each from its own
        // rows only (the transformer without LayerNorm here 20 pp above the pre-LN one).
        let mut two = vec![];
        for (norm, up) in [(Norm::PreLn, 0.0), (Norm::None, 20.0)] {
            for seed in [1, 2] {
                for (c, raw, snr) in [("baseline", 45.0, 60.0), ("conservation", 70.0, 50.0)] {
                    let mut a = row(c, seed, 0.2, raw + up + seed as f64);
                    let mut b = row(c, seed, 0.2, snr + up + seed as f64);
                    b.snr_matched = true;
                    for x in [&mut a, &mut b] {
                        x.norm = Some(norm);
                        x.arch = Some(ArchKind::Vit);
                    }
                    two.extend([a, b]);
                }
            }
        }
        let t = snr_focus_tables(&result(two), 0.2);
        assert_eq!(t.len(), 2);
        assert!(
            t[0].title.contains("— with pre-LN, at σ = 0.2"),
            "{}",
            t[0].title
        );
        assert!(
            t[1].title.contains("— without LayerNorm, at σ = 0.2"),
            "{}",
            t[1].title
        );
        assert_eq!(
            t[0].rows[0],
            ["baseline", "46.5 ± 0.7", "-25.0", "61.5 ± 0.7", "+10.0"]
        );
        assert_eq!(t[1].rows[0][1], "66.5 ± 0.7");
    }
}
