//! The claims as tables: one preset's, and several presets side by side.

use super::*;

/// How many claims got each verdict, in [`Verdict::ALL`]'s order (zero counts left out).
pub fn counts(claims: &[Claim]) -> Vec<(Verdict, usize)> {
    Verdict::ALL
        .into_iter()
        .map(|v| (v, claims.iter().filter(|c| c.verdict == v).count()))
        .filter(|(_, n)| *n > 0)
        .collect()
}

/// The counts as one line that says how many claims it counts, the saturated claims (not judged)
/// apart from the judged ones: "of 31 claims: 13 reproduced, 2 weaker, 16 not run; 1 saturated
/// (not judged)". (Two counts of different sets of claims once disagreed on one page without a
/// word; every count now names its total.)
pub fn counts_text(claims: &[Claim]) -> String {
    let all = counts(claims);
    let judged: Vec<String> = all
        .iter()
        .filter(|(v, _)| *v != Verdict::Saturated)
        .map(|(v, n)| format!("{n} {}", v.label()))
        .collect();
    let total = format!(
        "of {} claim{}: ",
        claims.len(),
        if claims.len() == 1 { "" } else { "s" }
    );
    match all.iter().find(|(v, _)| *v == Verdict::Saturated) {
        Some((_, n)) => format!("{total}{}; {n} saturated (not judged)", judged.join(", ")),
        None => format!("{total}{}", judged.join(", ")),
    }
}

/// The claims as a table (for `ecnp tables` and the Markdown documents).
pub fn claims_table(claims: &[Claim]) -> crate::table::Table {
    crate::table::Table {
        title: "Claims: the paper's values against ours, with 90% and 95% intervals".into(),
        notes: vec![
            format!("Verdicts {}.", counts_text(claims)),
            format!("Rule: {RULE_TEXT}"),
        ],
        header: [
            "source",
            "claim",
            "paper",
            "ours [95% interval]",
            "ours − paper [90%], [95%]",
            "margin",
            "power (±)",
            "how each side's spread was had",
            "preset",
            "verdict",
            "decided by",
        ]
        .map(String::from)
        .to_vec(),
        rows: claims
            .iter()
            .map(|c| {
                vec![
                    c.source.clone(),
                    c.text.clone(),
                    c.paper.clone(),
                    c.ours.clone(),
                    c.versus.clone(),
                    c.margin.clone(),
                    c.power.clone(),
                    c.method.clone(),
                    c.preset.clone(),
                    c.verdict.label().into(),
                    c.decide.clone(),
                ]
            })
            .collect(),
    }
}

/// Every claim of `file` judged at each preset of `runs`, most faithful preset first: one list per
/// preset, each in the file's order (a claim whose experiment has no result at a preset is "not
/// run" there). Presets are never mixed within one judgement.
pub fn claims_by_preset(file: &ClaimsFile, runs: &crate::runs::Runs) -> Vec<(String, Vec<Claim>)> {
    runs.presets()
        .into_iter()
        .map(|p| {
            let judged = claims(file, &runs.of_preset(&p));
            (p, judged)
        })
        .collect()
}

/// The claims side by side, one pair of columns (ours with its interval, the verdict) per preset.
/// `by` is [`claims_by_preset`]'s answer (or a part of each list, the same claims in each).
pub fn side_by_side_table(by: &[(String, Vec<Claim>)]) -> crate::table::Table {
    let mut header: Vec<String> = ["source", "claim", "paper"].map(String::from).to_vec();
    for (p, _) in by {
        header.push(format!("ours, {p} [95% interval]"));
        header.push(format!("verdict, {p}"));
    }
    let n = by.first().map(|(_, c)| c.len()).unwrap_or(0);
    let rows = (0..n)
        .map(|i| {
            let first = &by[0].1[i];
            let mut line = vec![
                first.source.clone(),
                first.text.clone(),
                first.paper.clone(),
            ];
            for (_, c) in by {
                line.push(c[i].ours.clone());
                line.push(c[i].verdict.label().into());
            }
            line
        })
        .collect();
    let mut notes: Vec<String> = by
        .iter()
        .map(|(p, c)| format!("Verdicts at the {p} preset, {}.", counts_text(c)))
        .collect();
    notes.push(format!("Rule: {RULE_TEXT}"));
    crate::table::Table {
        title: format!(
            "Claims side by side: the paper's values against ours at each preset ({})",
            by.iter()
                .map(|(p, _)| p.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ),
        notes,
        header,
        rows,
    }
}

/// The claims tables of `runs`: with one preset, its claims table; with several, the claims side
/// by side, then each preset's own table (with n and the interval's method).
pub fn claims_tables(file: &ClaimsFile, runs: &crate::runs::Runs) -> Vec<crate::table::Table> {
    let by = claims_by_preset(file, runs);
    match by.as_slice() {
        [] => vec![claims_table(&claims(file, &BTreeMap::new()))],
        [(_, one)] => vec![claims_table(one)],
        _ => std::iter::once(side_by_side_table(&by))
            .chain(by.iter().map(|(p, c)| {
                let mut t = claims_table(c);
                t.title = format!("{} — {p} preset", t.title);
                t
            }))
            .collect(),
    }
}
