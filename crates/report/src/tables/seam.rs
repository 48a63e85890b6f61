//! Experiment 6's tables (the modular regime: D∘U by seam condition and seam change) and those of
//! `ecnp seam eval`.

use ecnp_core::results::{ExperimentResult, ResultRow, RowCondition, RowNoise};

use super::cells::*;
use crate::table::Table;

/// How Experiment 6's tables and figure name a seam condition (any other condition by its name).
pub(crate) fn seam_label(c: &RowCondition) -> String {
    match c {
        RowCondition::Seam(s) => s.label().to_string(),
        other => other.name().to_string(),
    }
}

/// Experiment 6's tables, one per kind of change: for each seam condition, D∘U's clean accuracy and
/// the accuracy retained after each change (mean ± std over seeds).
pub fn seam_tables(result: &ExperimentResult) -> Vec<Table> {
    use ecnp_core::{SeamChange, SeamCondition};
    let groups: [(&str, &[SeamChange], bool); 4] = [
        (
            "U's output drifts in gain, or U is replaced by its fine-tuned update",
            &[SeamChange::Gain, SeamChange::Finetune],
            false,
        ),
        (
            "U's input images shift (severity 1–5)",
            &[
                SeamChange::Brightness,
                SeamChange::Contrast,
                SeamChange::GaussianBlur,
            ],
            false,
        ),
        (
            "Gaussian noise on U's output, raw σ",
            &[SeamChange::Gaussian],
            false,
        ),
        (
            "Gaussian noise on U's output, σ × U's clean per-dimension RMS",
            &[SeamChange::Gaussian],
            true,
        ),
    ];
    let mut tables = vec![];
    for (what, changes, snr) in groups {
        let rows: Vec<&ResultRow> = result
            .rows
            .iter()
            .filter(|r| {
                r.noise.change().is_some_and(|c| changes.contains(&c)) && r.snr_matched == snr
            })
            .collect();
        if rows.is_empty() {
            continue;
        }
        let columns = distinct_values(
            rows.iter()
                .filter_map(|r| Some((r.noise.change()?, r.level.to_bits()))),
        );
        let mut header = vec!["seam".to_string(), "clean D∘U %".to_string()];
        header.extend(columns.iter().map(|(c, l)| c.column(f64::from_bits(*l))));
        let mut lines = vec![];
        for c in distinct_values(rows.iter().map(|r| r.condition)) {
            let label = seam_label(&c);
            let of_c: Vec<&&ResultRow> = rows.iter().filter(|r| r.condition == c).collect();
            // One clean accuracy per model (every cell of a model carries the same).
            let clean: Vec<f64> = distinct_values(
                of_c.iter()
                    .map(|r| (r.model_key.clone(), sigma_key(r.clean_accuracy))),
            )
            .iter()
            .filter_map(|(_, a)| a.parse().ok())
            .collect();
            let mut line = vec![label, mean_std(&clean)];
            for (n, l) in &columns {
                let v: Vec<f64> = of_c
                    .iter()
                    .filter(|r| r.noise == RowNoise::Change(*n) && r.level.to_bits() == *l)
                    .map(|r| r.retained)
                    .collect();
                line.push(if v.is_empty() {
                    "–".into()
                } else {
                    mean_std(&v)
                });
            }
            lines.push(line);
        }
        let mut notes = notes(result);
        notes.push("retained % = accuracy of D∘U after the change / before it × 100, the same seam guard in both; mean ± std over seeds".into());
        tables.push(Table {
            title: format!("{} — {what}", result.title),
            notes,
            header,
            rows: lines,
        });
    }
    // Per seed, the scale of U's outputs: the training-free seam's calibrated budget and the RMS an
    // SNR-matched σ is multiplied by.
    let seeds = distinct_values(result.rows.iter().map(|r| r.seed));
    let calibrated = RowCondition::Seam(SeamCondition::ConservationInference);
    let lines: Vec<Vec<String>> = seeds
        .iter()
        .map(|seed| {
            let of = |c: RowCondition| {
                result
                    .rows
                    .iter()
                    .find(|r| r.seed == *seed && r.condition == c)
            };
            let e0 = of(calibrated)
                .and_then(|r| r.e0)
                .map_or("–".into(), |e| format!("{e:.4}"));
            let rms = result
                .rows
                .iter()
                .find(|r| r.seed == *seed && r.snr_scale.is_some())
                .and_then(|r| r.snr_scale.as_ref()?.first().copied());
            vec![
                seed.to_string(),
                e0,
                rms.map_or("–".into(), |v| format!("{v:.4}")),
            ]
        })
        .collect();
    if !lines.is_empty() {
        let mut notes = notes(result);
        notes.push("E0: the mean energy of U's clean outputs on the training images (the training-free seam's budget); RMS: their per-dimension RMS on the test images (the SNR-matched σ multiplier)".into());
        tables.push(Table {
            title: format!("{} — the scale of U's outputs per seed", result.title),
            notes,
            header: ["seed", "calibrated E0", "U's per-dimension RMS"]
                .map(String::from)
                .to_vec(),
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
    let guards = distinct(&result.rows, |r| r.condition);
    let mut notes = vec![format!(
        "ecnp seam eval · {} samples · metric {} · noise seed {} · {} threads on {}",
        result.test_images,
        metric.name(),
        result
            .seeds
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        result.threads,
        result.device
    )];
    if let Some(e0) = result.rows.iter().find_map(|r| r.e0) {
        notes.push(format!(
            "conservation's budget E0 = {} (the mean energy of the clean upstream outputs)",
            significant(e0, 6)
        ));
    }
    notes.push(match metric {
        ecnp_core::results::Metric::Accuracy => "retained = accuracy under noise / clean accuracy × 100, each guard against its own clean accuracy".into(),
        ecnp_core::results::Metric::Mse => "retained = clean MSE / MSE under noise × 100 (100: undisturbed), each guard against its own clean MSE".into(),
    });
    if result
        .rows
        .iter()
        .any(|r| r.non_finite.is_some_and(|k| k > 0))
    {
        notes.push("[k non-finite]: k samples whose module output held NaN or ±inf, counted as wrong (--non-finite wrong)".into());
    }
    let clean_text = |v: f64| match metric {
        ecnp_core::results::Metric::Accuracy => format!("{v:.2}"),
        ecnp_core::results::Metric::Mse => significant(v, 4),
    };
    let mut tables = vec![];
    for snr in distinct(&result.rows, |r| r.snr_matched) {
        for noise in distinct(&result.rows, |r| r.noise) {
            let rows: Vec<&ResultRow> = result
                .rows
                .iter()
                .filter(|r| r.snr_matched == snr && r.noise == noise)
                .collect();
            let cell = |g: RowCondition, s: f64| {
                rows.iter()
                    .find(|r| r.condition == g && r.level == s)
                    .copied()
            };
            let mut header = vec!["σ".to_string()];
            header.extend(guards.iter().map(|g| g.name().to_string()));
            let mut lines = vec![];
            // A sample whose output held NaN or ±inf was counted wrong: how many, beside the score.
            let counted = |r: &ResultRow, text: String| match r.non_finite {
                Some(k) if k > 0 => format!("{text} [{k} non-finite]"),
                _ => text,
            };
            let mut clean = vec![format!("clean {}", metric.name())];
            clean.extend(guards.iter().map(|g| {
                cell(*g, 0.0).map_or("–".into(), |r| counted(r, clean_text(r.clean_accuracy)))
            }));
            lines.push(clean);
            for s in distinct_sorted(rows.iter().map(|r| r.level))
                .into_iter()
                .filter(|s| *s != 0.0)
            {
                let mut line = vec![sigma_key(s)];
                line.extend(guards.iter().map(|g| {
                    cell(*g, s).map_or("–".into(), |r| counted(r, format!("{:.1}", r.retained)))
                }));
                lines.push(line);
            }
            let which = if snr {
                "σ × the clean upstream outputs' per-dimension RMS"
            } else {
                "raw σ"
            };
            tables.push(Table {
                title: format!("{} — retained %, {noise} noise, {which}", result.title),
                notes: notes.clone(),
                header,
                rows: lines,
            });
        }
    }
    tables
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{result, row};
    use ecnp_core::seam::GuardKind;

    #[test]
    fn samples_counted_wrong_for_a_non_finite_output_stand_beside_their_score() {
        let guard = |g: GuardKind, sigma: f64, retained: f64, k: Option<u64>| ResultRow {
            condition: RowCondition::Guard(g),
            arch: None,
            depth: None,
            boundaries: None,
            non_finite: k,
            ..row("baseline", 42, sigma, retained)
        };
        let mut r = result(vec![
            guard(GuardKind::Off, 0.0, 100.0, Some(3)),
            guard(GuardKind::Off, 0.2, 52.7, Some(41)),
            guard(GuardKind::Conservation, 0.0, 100.0, Some(0)),
        ]);
        r.table = ecnp_core::results::TableKind::SeamEval;
        let t = &seam_eval_tables(&r)[0];
        assert_eq!(
            t.rows[0],
            ["clean accuracy", "80.00 [3 non-finite]", "80.00"]
        );
        assert_eq!(t.rows[1][1], "52.7 [41 non-finite]");
        assert!(
            t.notes.iter().any(|n| n.starts_with(
                "[k non-finite]: k samples whose module output held NaN or ±inf, counted as wrong"
            )),
            "{:?}",
            t.notes
        );
        // Without the policy (every other result) nothing is added.
        r.rows.iter_mut().for_each(|x| x.non_finite = None);
        let t = &seam_eval_tables(&r)[0];
        assert_eq!(t.rows[1][1], "52.7");
        assert!(!t.notes.iter().any(|n| n.contains("non-finite")));
    }
}
