//! The claims table: each quantitative claim of the paper, the paper's value, ours with a 95%
//! interval, and a verdict by a rule that can say no. The claims are data
//! (`experiments/claims.toml`); the paper's values come from the experiment files' `[[paper]]`
//! points by the same measure as ours, so no paper number is written in code.
//!
//! **Intervals.** A level: t over seeds. A difference of two conditions: Welch's interval over
//! seeds. With one seed, Exp 1's seed standard deviation at the same σ (pooled over its conditions)
//! stands in as a stated proxy, with its own degrees of freedom; without Exp 1 there is no
//! interval. The robot: Newcombe's interval for paired proportions (the two seams' trials meet
//! the same perturbed point), pairs pooled over the noise kind's σ levels; a result written
//! before pairs were kept takes the unpaired hybrid score interval.
//!
//! **Rule** ([`RULE_TEXT`], printed on the page): see [`judge`] (v3; [`verdict::v2`] is the rule
//! it replaced, kept for the simulation in `examples/verdict_rules.rs`).
//!
//! One file per stage: [`spec`] (the claims file as data), [`estimate`] (both sides from the
//! results), [`verdict`] (the rule), [`table`] (the tables); [`claims`] puts them together.

mod estimate;
pub mod simulate;
pub mod spec;
pub mod table;
pub mod verdict;

use std::collections::BTreeMap;

use ecnp_core::results::AnyResult;
use ecnp_core::stats::Component;

use estimate::*;
pub use spec::{ClaimSpec, ClaimsFile, Measure, PaperSays, Quantity, Rule, Selector};
pub use table::{claims_by_preset, claims_table, claims_tables, counts, side_by_side_table};
pub use verdict::{Claim, DfRule, Estimate, Judgement, Replicates, Side, Verdict, judge};

/// The shipped claims file.
pub const BUILTIN: &str = include_str!("../../../../experiments/claims.toml");

/// The verdict rule, as printed beside the table (`docs/protocol.md`, "Verdicts v3").
pub const RULE_TEXT: &str = "v3. Each side carries its spread: ours from our seeds (one seed: Exp 1's pooled seed SD at the same σ as a proxy; \
the robot: Newcombe's interval for paired proportions over the pairs of trials that meet the same perturbed point), the paper's from its \
Table 2 ± over 5 seeds read as a sample SD (a number it reports from one seed: Table 2's SD at the same σ and condition as a proxy; the robot: \
binomial over its trials); a cell that rests on one random bias vector is judged on the mean over 30 draws, and the paper's one draw of each \
such cell carries that cell's draw SD. Ours − paper gets 90% and 95% intervals with Welch–Satterthwaite's degrees of freedom. Every claim has \
a margin: a level 4 pp; an effect max(4 pp vision / 5 pp robot, ¼ of the paper's |effect|) unless it states its own; a claim of no effect or \
of a positive difference in words its own. Reproduced = shown equivalent: the 90% interval of ours − paper lies within ± the margin (two \
one-sided tests at 5% each), for an effect also our own 95% interval excludes zero with the paper's sign (and a named significance holds: Exp \
1's p < 0.001), for a claim of no effect our own 90% interval lies within ± the margin. Weaker / stronger = ours − paper's 95% interval \
lies below / above zero (an effect below zero whose own interval is not significant with the paper's sign: not reproduced); not reproduced \
also when our effect is significant with the opposite sign, when a claim of no effect's own 95% interval excludes zero, and when a positive \
difference's interval lies below zero or its 90% interval within ± its margin. Otherwise underpowered, with the seeds (or trials) that would \
decide it, our estimate and per-seed spread kept. Saturated: every cell at a bound (0% or 100%) or a proxy spread of 0, not judged. \
Inconclusive without an interval or when the models did not learn (mean clean accuracy below the threshold); not run without a result.";

/// Every claim of `file`, judged on `results` (by experiment id).
pub fn claims(file: &ClaimsFile, results: &BTreeMap<String, AnyResult>) -> Vec<Claim> {
    let e1 = results.get("exp1").and_then(AnyResult::as_vision);
    file.claim
        .iter()
        .map(|c| claim(file, c, results, e1))
        .collect()
}

/// A claim's value as its table shows it: a level in %, a difference in pp.
fn shown(c: &ClaimSpec, v: f64) -> String {
    if c.measure == Measure::Level {
        format!("{v:.1}%")
    } else {
        format!("{v:+.1} pp")
    }
}

/// Claim `c` against `results` (Experiment 1's result `e1` is the default proxy of a
/// one-seed experiment's spread).
fn claim(
    file: &ClaimsFile,
    c: &ClaimSpec,
    results: &BTreeMap<String, AnyResult>,
    e1: Option<&ecnp_core::results::ExperimentResult>,
) -> Claim {
    let result = results.get(&c.experiment);
    // The points the result carries (copied from its experiment file when it ran), else the
    // shipped file's.
    let (points, robot_points) = match result {
        Some(AnyResult::Vision(r)) if !r.paper.is_empty() => (r.paper.clone(), vec![]),
        Some(AnyResult::Robot(r)) if !r.paper.is_empty() => (vec![], r.paper.clone()),
        _ => registry_points(&c.experiment),
    };
    // A cell our draws measured is one draw on the paper's side too, each with its own draws' SD.
    let drawn: Vec<(f64, usize)> = match result {
        Some(AnyResult::Vision(r)) => {
            c.a.iter()
                .chain(c.b.iter())
                .filter_map(|s| select(r, s, c.quantity).draws)
                .collect()
        }
        _ => vec![],
    };
    let paper = if c.paper_says == PaperSays::Positive {
        None
    } else {
        paper_side(c, &points, &robot_points, &drawn)
    };
    let paper_text = match &paper {
        _ if c.paper_says == PaperSays::Positive => "> 0 (in words)".into(),
        None if c.paper_says == PaperSays::NoEffect => "≈ 0 (in words)".into(),
        Some(p) => match p.reported_sd {
            Some(sd) => format!("{} ± {sd:.1}", shown(c, p.value)),
            None => shown(c, p.value),
        },
        None => "–".into(),
    };
    let estimate = match result {
        Some(AnyResult::Vision(r)) => vision_estimate(
            c,
            r,
            c.proxy
                .as_ref()
                .map_or(e1, |p| results.get(p).and_then(AnyResult::as_vision)),
        ),
        Some(AnyResult::Robot(r)) => robot_estimate(c, r),
        _ => None,
    };
    let preset = match result {
        Some(AnyResult::Vision(r)) => r.preset.clone(),
        Some(AnyResult::Robot(r)) => r.preset.clone(),
        _ => "–".into(),
    };
    let j = judged(file, c, estimate.as_ref(), paper.as_ref(), result.is_some());
    Claim {
        source: c.source.clone(),
        text: c.text.clone(),
        paper: paper_text,
        ours: j.ours,
        versus: j.versus,
        margin: j.margin,
        decide: j.decide,
        power: j.power,
        method: j.method,
        preset,
        verdict: j.verdict,
        beyond: c.beyond,
        headline: c.headline,
        experiment: c.experiment.clone(),
    }
}

/// What a claim's row says of our side: our value, its difference from the paper's, our
/// interval's half-width, how both sides were estimated, the margin, what would decide it, and
/// the verdict.
struct Judged {
    ours: String,
    versus: String,
    power: String,
    method: String,
    margin: String,
    decide: String,
    verdict: Verdict,
}

/// The most replicates the "decide with" column looks for: 200 seeds, or 20,000 trials.
fn replicate_cap(unit: &str) -> u64 {
    if unit == "seeds" { 200 } else { 20_000 }
}

/// Judge claim `c` from our `estimate` and the `paper` side (`ran`: whether its experiment has a
/// result at all).
fn judged(
    file: &ClaimsFile,
    c: &ClaimSpec,
    estimate: Option<&Estimate>,
    paper: Option<&Side>,
    ran: bool,
) -> Judged {
    let dash = || "–".to_string();
    let row = |ours: String, versus: String, power: String, method: String, verdict| Judged {
        ours,
        versus,
        power,
        method,
        margin: dash(),
        decide: dash(),
        verdict,
    };
    let Some(e) = estimate else {
        let why = if ran {
            "no interval: one seed and no proxy (Exp 1 not run), or no such cells"
        } else {
            "–"
        };
        return row(
            dash(),
            dash(),
            dash(),
            why.to_string(),
            if ran {
                Verdict::Inconclusive
            } else {
                Verdict::NotRun
            },
        );
    };
    let Some(interval) = e.interval else {
        return row(
            shown(c, e.ours.value),
            dash(),
            dash(),
            format!("ours: {}", e.ours.how),
            Verdict::Inconclusive,
        );
    };
    let ours = format!(
        "{} [{:.1}, {:.1}]",
        shown(c, e.ours.value),
        interval.lo,
        interval.hi
    );
    let power = format!("±{:.1} pp", interval.half_width());
    let method = match paper {
        Some(p) => format!("ours: {}; paper: {}", e.ours.how, p.how),
        None => format!("ours: {}", e.ours.how),
    };
    if e.saturated {
        return row(
            ours,
            dash(),
            power,
            format!(
                "{method}; every cell at a bound (0 % or 100 %) or a proxy spread of 0: not judged"
            ),
            Verdict::Saturated,
        );
    }
    let Some((margin, _)) = file.rule.margin_of(c, paper.map(|p| p.value)) else {
        return row(
            ours,
            dash(),
            power,
            format!("{method}; no paper value"),
            Verdict::Inconclusive,
        );
    };
    let named = c.p_below;
    let own = e.interval90.map(|i90| (interval, i90));
    let Some(j) = verdict::judgement(
        c.paper_says,
        &e.ours,
        paper,
        margin,
        named.map(|b| (e.p.unwrap_or(1.0), b)),
        own,
    ) else {
        return row(ours, dash(), power, method, Verdict::Inconclusive);
    };
    let versus = match (j.d90, j.d95) {
        (Some(d90), Some(d95)) => format!(
            "{:+.1} pp, 90% [{:.1}, {:.1}], 95% [{:.1}, {:.1}]",
            j.ours - j.paper.unwrap_or(0.0),
            d90.lo,
            d90.hi,
            d95.lo,
            d95.hi
        ),
        _ => dash(),
    };
    if e.clean_accuracy
        .is_some_and(|a| a < file.rule.min_clean_accuracy)
    {
        let why = format!(
            "{method}; models at {:.1}% clean accuracy, below {:.0}%",
            e.clean_accuracy.unwrap_or(0.0),
            file.rule.min_clean_accuracy
        );
        return row(
            shown(c, e.ours.value),
            versus,
            power,
            why,
            Verdict::Inconclusive,
        );
    }
    if paper.is_none() && !matches!(c.paper_says, PaperSays::Positive | PaperSays::NoEffect) {
        return row(
            ours,
            versus,
            power,
            format!("{method}; no paper value"),
            Verdict::Inconclusive,
        );
    }
    let verdict = judge(&j);
    // The paper's three runs used one harness and one seed: if they are one run replicated, its
    // counts carry a third of the trials they seem to (the sensitivity the protocol asks for).
    let method = match (c.measure, paper) {
        (Measure::Robot, Some(p)) => {
            let thrice = Side {
                components: p
                    .components
                    .iter()
                    .map(|k| Component {
                        variance: 3.0 * k.variance,
                        ..*k
                    })
                    .collect(),
                ..p.clone()
            };
            let alt = verdict::judgement(c.paper_says, &e.ours, Some(&thrice), margin, None, own)
                .map_or(Verdict::Inconclusive, |j| judge(&j));
            format!(
                "{method}; if the paper's three runs are one run replicated (a third of its trials): {}",
                alt.label()
            )
        }
        _ => method,
    };
    let method = match (named, e.p) {
        (Some(b), Some(p)) => format!(
            "{method}; Welch p = {} (the paper's p < {b})",
            crate::table::significant(p, 2)
        ),
        (Some(b), None) => {
            format!("{method}; no p over seeds (the paper's p < {b} cannot be checked)")
        }
        _ => method,
    };
    let decide = match (verdict, e.replicates) {
        (Verdict::Underpowered, Some(r)) => match verdict::replicates_to_decide(
            c.paper_says,
            e.ours.value,
            r,
            paper,
            margin,
            named,
            replicate_cap(r.unit),
        ) {
            Some(n) => format!("{n} {} (now {})", r.unit, r.now),
            None => format!(
                "not by more {} (up to {}): the paper's own spread",
                r.unit,
                replicate_cap(r.unit)
            ),
        },
        (Verdict::Underpowered, None) => "–".into(),
        _ => String::new(),
    };
    Judged {
        ours,
        versus,
        power,
        method,
        margin: format!("±{margin:.1} pp"),
        decide,
        verdict,
    }
}

#[cfg(test)]
mod tests;
