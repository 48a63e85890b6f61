//! The reproduction summary, in the form the ML Reproducibility Challenge's reports take: the
//! scope, what was run (presets, seeds, data, threads and device, training time per experiment),
//! the verdict counts, what was easy, what was difficult, and what could not be run and why. Every
//! line is computed from the results, their models' records and the judged claims; none is typed.

use std::collections::BTreeSet;

use crate::claims::{Claim, ClaimSpec, ClaimsFile, Verdict, claims_by_preset};
use crate::runs::Runs;
use crate::table::Table;
use ecnp_core::results::AnyResult;

/// One line of the summary: its heading, a lead short enough for a first screen, and the items
/// behind it (each result's run, each claim), which the report folds away and the claims
/// documents list after the lead.
#[derive(Clone, Debug, PartialEq)]
pub struct Line {
    /// What the line is about ("Scope", "What was easy", …).
    pub heading: String,
    /// One sentence: a count, or the whole of a line that has no items.
    pub lead: String,
    /// What the lead counts, one per item.
    pub items: Vec<String>,
}

impl Line {
    fn new(heading: impl Into<String>, lead: impl Into<String>, items: Vec<String>) -> Line {
        Line {
            heading: heading.into(),
            lead: lead.into(),
            items,
        }
    }

    /// The lead and its items in one paragraph (the claims documents' form).
    pub fn text(&self) -> String {
        if self.items.is_empty() {
            self.lead.clone()
        } else {
            format!("{}: {}", self.lead, self.items.join("; "))
        }
    }
}

/// Seconds each of `keys` trained for, from `models/<key>/meta.json` in the first of `folders`
/// that holds it (models not found are left out, and counted).
fn training_seconds(folders: &[std::path::PathBuf], keys: &BTreeSet<String>) -> (f64, usize) {
    let (mut seconds, mut found) = (0.0, 0);
    for key in keys {
        let meta = folders
            .iter()
            .map(|f| ecnp_core::RunDir::new(f).model(key).join("meta.json"))
            .find(|p| p.is_file());
        let s = meta
            .and_then(|p| std::fs::read(p).ok())
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
            .and_then(|v| v["train_seconds"].as_f64());
        if let Some(s) = s {
            seconds += s;
            found += 1;
        }
    }
    (seconds, found)
}

/// What one result says about how it was run, in a phrase.
fn how_run(r: &AnyResult, folders: &[std::path::PathBuf]) -> String {
    match r {
        AnyResult::Vision(v) => {
            let keys: BTreeSet<String> = v.rows.iter().map(|x| x.model_key.clone()).collect();
            let (seconds, found) = training_seconds(folders, &keys);
            let time = match found {
                0 => String::new(),
                n if n == keys.len() => format!(", {:.1} h of training", seconds / 3600.0),
                n => format!(
                    ", {:.1} h of training for {n} of its {} models",
                    seconds / 3600.0,
                    keys.len()
                ),
            };
            let changes = if v.preset_changes.is_empty() {
                String::new()
            } else {
                format!("; changed: {}", v.preset_changes.join(", "))
            };
            format!(
                "{} ({} model{}, n = {} seed{}, {}, {} training / {} test images, {} thread{} on {}{time}{changes})",
                v.experiment,
                keys.len(),
                if keys.len() == 1 { "" } else { "s" },
                v.seeds.len(),
                if v.seeds.len() == 1 { "" } else { "s" },
                crate::tables::cells::epochs_note(v),
                v.train_images,
                v.test_images,
                v.threads,
                if v.threads == 1 { "" } else { "s" },
                v.device
            )
        }
        // A camera's ray casts are deterministic too, but have not yet been compared across machines.
        AnyResult::Robot(x) if !x.perception.is_empty() => {
            format!(
                "{} ({} runs × {} trials per cell, deterministic; not yet compared across machines)",
                x.experiment,
                x.seeds.len(),
                x.trials_per_run
            )
        }
        AnyResult::Robot(x) => format!(
            "{} ({} runs × {} trials per cell, bit-identical on every machine)",
            x.experiment,
            x.seeds.len(),
            x.trials_per_run
        ),
        AnyResult::Theory(t) => format!(
            "{} (Theorem 2.1 and Eq. 1 measured on the trained models, {} test images)",
            r.id(),
            t.test_images
        ),
        AnyResult::Tolerance(t) => format!(
            "{} ({} fixed-offset trials of Exp 5's controller, one each: deterministic)",
            r.id(),
            t.points.len()
        ),
    }
}

/// The experiment ids of `claims` with the given verdicts, each once, in order.
fn experiments_of<'a>(claims: impl Iterator<Item = &'a Claim>) -> Vec<String> {
    let mut ids: Vec<String> = vec![];
    for c in claims {
        let id = c.text.split(':').next().unwrap_or_default().to_string();
        if !ids.contains(&id) {
            ids.push(id);
        }
    }
    ids
}

// One function on purpose: the summary's lines in the order the page shows them, each a short
// computation of its own.
/// The summary of `runs` judged by `file`.
pub fn lines(file: &ClaimsFile, runs: &Runs) -> Vec<Line> {
    let by = claims_by_preset(file, runs);
    let count = |f: fn(&ClaimSpec) -> bool| file.claim.iter().filter(|c| f(c)).count();
    // A claim beyond the paper judged again (at more seeds) is one claim in words, counted once.
    let (paper_claims, beyond, variants, beyond_variants) = (
        count(|c| !c.beyond && !c.variant),
        count(|c| c.beyond && !c.variant),
        count(|c| c.variant && !c.beyond),
        count(|c| c.variant && c.beyond),
    );
    // Each count has its clause; the beyond-the-paper one stands alone when no paper claim is
    // judged again, instead of being dropped with the clause it would extend.
    let variants = match (variants, beyond_variants) {
        (0, 0) => String::new(),
        (0, b) => format!("; {b} of the claims beyond it are judged again at more seeds"),
        (v, b) => format!(
            "; {v} of its claims are judged again on a variant of its protocol (a setting it leaves open, read another way, a second seed where it has one, or a wider model where it trains one){}",
            if b == 0 {
                String::new()
            } else {
                format!(", and {b} of the claims beyond it at more seeds")
            }
        ),
    };
    let mut tested_by: Vec<&str> = file
        .claim
        .iter()
        .filter(|c| c.beyond)
        .map(|c| c.experiment.as_str())
        .collect();
    tested_by.sort_unstable();
    tested_by.dedup();
    let mut out: Vec<Line> = vec![Line::new(
        "Scope",
        format!(
            "{paper_claims} quantitative claims of the paper (its abstract, tables and text; Experiments 1–5) and {beyond} it states in words and never tests \
             (beyond the paper: {}){variants}, each judged at every preset measured, on the result files kept in the run folders",
            tested_by.join(", ")
        ),
        vec![],
    )];
    for (preset, _) in &by {
        let results: Vec<String> = runs
            .of_preset(preset)
            .values()
            .map(|r| how_run(r, &runs.folders))
            .collect();
        let lead = format!(
            "{} result{}",
            results.len(),
            if results.len() == 1 { "" } else { "s" }
        );
        out.push(Line::new(
            format!("What was run, {preset} preset"),
            lead,
            results,
        ));
    }
    for (preset, claims) in &by {
        out.push(Line::new(
            format!(
                "Verdicts, {preset} preset (every claim: the paper's, beyond it and the variants)"
            ),
            crate::claims::table::counts_text(claims),
            vec![],
        ));
    }
    // A claim's verdicts across the presets that judged it.
    let n = file.claim.len();
    let judged = |i: usize| -> Vec<(String, Verdict)> {
        by.iter()
            .map(|(p, c)| (p.clone(), c[i].verdict))
            .filter(|(_, v)| *v != Verdict::NotRun)
            .collect()
    };
    let text = |i: usize| {
        by.first()
            .map(|(_, c)| c[i].text.clone())
            .unwrap_or_default()
    };
    let easy: Vec<String> = (0..n)
        .filter(|&i| {
            !judged(i).is_empty() && judged(i).iter().all(|(_, v)| *v == Verdict::Reproduced)
        })
        .map(text)
        .collect();
    out.push(Line::new(
        "What was easy",
        format!(
            "{} claims reproduced at every preset that judged them",
            easy.len()
        ),
        easy,
    ));
    let moved: Vec<String> = (0..n)
        .filter(|&i| {
            judged(i)
                .iter()
                .map(|(_, v)| *v)
                .collect::<BTreeSet<_>>()
                .len()
                > 1
        })
        .map(|i| {
            format!(
                "{} ({})",
                text(i),
                judged(i)
                    .iter()
                    .map(|(p, v)| format!("{p}: {}", v.label()))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })
        .collect();
    let most_faithful = |i: usize| judged(i).first().map(|(_, v)| *v);
    let against: Vec<String> = (0..n)
        .filter(|&i| {
            matches!(
                most_faithful(i),
                Some(Verdict::NotReproduced | Verdict::Weaker | Verdict::Stronger)
            )
        })
        .map(|i| {
            format!(
                "{} ({})",
                text(i),
                most_faithful(i).map(Verdict::label).unwrap_or_default()
            )
        })
        .collect();
    out.push(Line::new(
        "What was difficult",
        format!("{} claims whose verdict depends on the preset", moved.len()),
        moved,
    ));
    out.push(Line::new(
        "What was difficult, as stated",
        format!(
            "{} claims the most faithful preset measured does not reproduce as stated",
            against.len()
        ),
        against,
    ));
    let not_at_paper = match by.iter().find(|(p, _)| p == "paper") {
        Some((_, c)) => {
            let ids = experiments_of(c.iter().filter(|c| c.verdict == Verdict::NotRun));
            if ids.is_empty() {
                "nothing".to_string()
            } else {
                ids.join(", ")
            }
        }
        None => format!(
            "any experiment (only the {} preset was measured)",
            by.iter()
                .map(|(p, _)| p.as_str())
                .collect::<Vec<_>>()
                .join(" and ")
        ),
    };
    let changed: Vec<String> = runs
        .of_preset("paper")
        .values()
        .filter_map(|r| r.as_vision())
        .filter(|v| !v.preset_changes.is_empty())
        .map(|v| {
            format!(
                "{} at the paper preset with {}",
                v.experiment,
                v.preset_changes.join(", ")
            )
        })
        .collect();
    let underpowered = experiments_of(
        by.iter()
            .flat_map(|(_, c)| c.iter().filter(|c| c.verdict == Verdict::Underpowered)),
    );
    out.push(Line::new(
        "What could not be run here, and why",
        format!(
            "no result at the paper preset for: {not_at_paper}{}{}",
            if changed.is_empty() {
                String::new()
            } else {
                format!(
                    "; paper-preset results that change its protocol: {}",
                    changed.join("; ")
                )
            },
            if underpowered.is_empty() {
                String::new()
            } else {
                format!(
                    "; too few seeds or trials to decide ({}): {}",
                    Verdict::Underpowered.label(),
                    underpowered.join(", ")
                )
            }
        ),
        vec![],
    ));
    out
}

/// The summary as a table of notes (one per line, no columns), to head the claims documents.
pub fn table(file: &ClaimsFile, runs: &Runs) -> Table {
    Table {
        title: "Reproduction summary (computed from the results; in the form of the ML Reproducibility Challenge)".into(),
        notes: lines(file, runs).into_iter().map(|l| format!("**{}**: {}", l.heading, l.text())).collect(),
        header: vec![],
        rows: vec![],
    }
}

/// The summary as HTML (a definition list), for the top of the report: each line's lead, its
/// items folded under it (a first screen of counts, the lists one click away).
pub fn html(file: &ClaimsFile, runs: &Runs, esc: impl Fn(&str) -> String) -> String {
    let mut s = String::from("<dl class=\"summary\">\n");
    for l in lines(file, runs) {
        let items = if l.items.is_empty() {
            String::new()
        } else {
            let li: String = l
                .items
                .iter()
                .map(|i| format!("<li>{}</li>", esc(i)))
                .collect();
            format!(
                "<details class=\"items\"><summary>the {}</summary><ul>{li}</ul></details>",
                l.items.len()
            )
        };
        s.push_str(&format!(
            "<dt>{}</dt><dd>{}{items}</dd>\n",
            esc(&l.heading),
            esc(&l.lead)
        ));
    }
    s.push_str("</dl>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{result, row};

    #[test]
    fn the_summary_is_computed_from_the_results() {
        let dir = tempfile::tempdir().unwrap();
        // Two models of Exp 1 at the quick preset, one of them with a meta.json of 1,800 s.
        let mut r = result(
            (1..=2u64)
                .flat_map(|s| {
                    [
                        row("baseline", s, 0.0, 100.0),
                        row("baseline", s, 0.2, 67.0 + s as f64),
                    ]
                })
                .collect(),
        );
        r.experiment = "exp1".into();
        r.preset = "quick".into();
        r.preset_changes = vec!["epochs 30 → 3".into()];
        let key = r.rows[0].model_key.clone();
        std::fs::create_dir_all(dir.path().join("models").join(&key)).unwrap();
        std::fs::write(
            dir.path().join("models").join(&key).join("meta.json"),
            br#"{"train_seconds": 1800.0}"#,
        )
        .unwrap();
        let runs = Runs::from_results(dir.path(), vec![AnyResult::Vision(r)]);
        let file = ClaimsFile::builtin();
        let l: std::collections::BTreeMap<String, String> = lines(&file, &runs)
            .into_iter()
            .map(|l| (l.heading.clone(), l.text()))
            .collect();
        assert!(
            l["Scope"].starts_with(&format!(
                "{} quantitative claims of the paper",
                file.claim
                    .iter()
                    .filter(|c| !c.beyond && !c.variant)
                    .count()
            )),
            "{}",
            l["Scope"]
        );
        assert!(
            l["Scope"].contains("; 6 of its claims are judged again on a variant of its protocol (a setting it leaves open, read another way, a second seed where it has one, or a wider model where it trains one), and 3 of the claims beyond it at more seeds,"),
            "{}",
            l["Scope"]
        );
        // Without a paper claim judged again, the beyond-the-paper ones keep a clause of their own.
        let beyond_only = ClaimsFile {
            rule: file.rule.clone(),
            claim: file
                .claim
                .iter()
                .filter(|c| c.beyond || !c.variant)
                .cloned()
                .collect(),
        };
        let scope = lines(&beyond_only, &runs).remove(0).text();
        assert!(
            scope.contains("(beyond the paper: ")
                && scope.contains(
                    "); 3 of the claims beyond it are judged again at more seeds, each judged"
                )
                && !scope.contains("variant of its protocol"),
            "{scope}"
        );
        let run = &l["What was run, quick preset"];
        assert!(
            run.starts_with("1 result: exp1 (")
                && run.contains("n = 2 seeds")
                && run.contains("changed: epochs 30 → 3"),
            "{run}"
        );
        assert!(run.contains("0.5 h of training for 1 of its"), "{run}");
        assert!(
            l["Verdicts, quick preset (every claim: the paper's, beyond it and the variants)"]
                .contains("not run"),
            "{}",
            l["Verdicts, quick preset (every claim: the paper's, beyond it and the variants)"]
        );
        // Only the quick preset measured: the paper's is missing for every experiment, and says so.
        assert_eq!(
            l["What could not be run here, and why"],
            "no result at the paper preset for: any experiment (only the quick preset was measured)"
        );
        let t = table(&file, &runs);
        assert_eq!(t.notes.len(), l.len());
        assert!(
            t.notes[0].starts_with("**Scope**: ") && !t.to_markdown().contains('|'),
            "a list, not a table"
        );
        let page = html(&file, &runs, |s| s.to_string());
        assert!(page.starts_with("<dl class=\"summary\">\n<dt>Scope</dt>"));
        // The first screen has the counts; the run's record is folded under "the 1".
        assert!(page.contains("<dt>What was run, quick preset</dt><dd>1 result<details class=\"items\"><summary>the 1</summary><ul><li>exp1 ("), "{page}");
    }
}
