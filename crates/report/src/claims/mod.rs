//! The claims table: each quantitative claim of the paper, the paper's value, ours with a 95%
//! interval, and a verdict by a rule that can say no. The claims are data
//! (`experiments/claims.toml`); the paper's values come from the experiment files' `[[paper]]`
//! points by the same measure as ours, so no paper number is written in code.
//!
//! **Intervals.** A level: t over seeds. A difference of two conditions: Welch's interval over
//! seeds. With one seed, Exp 1's seed standard deviation at the same σ (pooled over its conditions)
//! stands in as a stated proxy, with its own degrees of freedom; without Exp 1 there is no
//! interval. The robot: the Newcombe (hybrid score) interval of the difference of the two success
//! rates, trials pooled over the noise kind's σ levels.
//!
//! **Rule** ([`RULE_TEXT`], printed on the page): see [`judge`].
//!
//! One file per stage: [`spec`] (the claims file as data), [`estimate`] (both sides from the
//! results), [`verdict`] (the rule), [`table`] (the tables); [`claims`] puts them together.

mod estimate;
pub mod spec;
pub mod table;
pub mod verdict;

use std::collections::BTreeMap;

use ecnp_core::results::AnyResult;
use ecnp_core::stats::{Component, Interval, satterthwaite_ci95};

use estimate::*;
pub use spec::{ClaimSpec, ClaimsFile, Measure, PaperSays, Quantity, Rule, Selector};
pub use table::{claims_by_preset, claims_table, claims_tables, counts, side_by_side_table};
pub use verdict::{Claim, Estimate, Judgement, Side, Verdict, judge};

/// The shipped claims file.
pub const BUILTIN: &str = include_str!("../../../../experiments/claims.toml");

/// The verdict rule, as printed beside the table.
pub const RULE_TEXT: &str = "Each side carries its spread: ours from our seeds (one seed: Exp 1's pooled seed SD at the same σ as a proxy), \
the paper's from its Table 2 ± over 5 seeds read as a sample SD (a number it reports from one seed: Table 2's SD at the same σ and condition \
as a proxy); a cell that rests on one random bias vector is measured over 30 draws and judged on their mean, and the paper's one draw carries \
our draws' SD. The difference ours − paper gets a 95% interval with Welch–Satterthwaite's degrees of freedom over both sides. \
A level is reproduced when that interval holds zero and lies within ± the level's own margin, underpowered when it holds zero but reaches \
beyond the margin (our design cannot tell the paper's level from one the margin away), else weaker (ours below) or stronger (above). An effect is reproduced when our own \
interval excludes zero with the paper's sign and the difference's interval holds zero; weaker or stronger when the difference's interval \
lies wholly short of or beyond zero on the paper's side; not reproduced when ours is significant with the opposite sign, or holds zero \
while the difference's interval excludes zero; underpowered when our interval holds both zero and the paper's value (our design cannot tell \
them apart). A claim of no effect, or of a positive difference in words, has its own margin: no effect is reproduced when our interval lies \
within ± the margin, not reproduced when it lies wholly outside; a positive difference is reproduced when our interval lies above zero, not \
reproduced when it lies below zero or within ± the margin; either is underpowered when our interval is wider than the margin on each side. \
Any claim is inconclusive without an interval or when its models did not learn (mean clean accuracy below the threshold); not run when its \
experiment has no result. The power column is our interval's half-width: the smallest difference our design can tell apart.";

/// Every claim of `file`, judged on `results` (by experiment id).
pub fn claims(file: &ClaimsFile, results: &BTreeMap<String, AnyResult>) -> Vec<Claim> {
    let e1 = results.get("exp1").and_then(AnyResult::as_vision);
    file.claim.iter().map(|c| claim(file, c, results, e1)).collect()
}

/// A claim's value as its table shows it: a level in %, a difference in pp.
fn shown(c: &ClaimSpec, v: f64) -> String {
    if c.measure == Measure::Level { format!("{v:.1}%") } else { format!("{v:+.1} pp") }
}

/// Claim `c` against `results` (Experiment 1's result `e1` is the default proxy of a
/// one-seed experiment's spread).
fn claim(file: &ClaimsFile, c: &ClaimSpec, results: &BTreeMap<String, AnyResult>, e1: Option<&ecnp_core::results::ExperimentResult>) -> Claim {
    let result = results.get(&c.experiment);
    // The points the result carries (copied from its experiment file when it ran), else the
    // shipped file's.
    let (points, robot_points) = match result {
        Some(AnyResult::Vision(r)) if !r.paper.is_empty() => (r.paper.clone(), vec![]),
        Some(AnyResult::Robot(r)) if !r.paper.is_empty() => (vec![], r.paper.clone()),
        _ => registry_points(&c.experiment),
    };
    // A cell our draws measured is one draw on the paper's side too.
    let drawn = match result {
        Some(AnyResult::Vision(r)) => c.a.as_ref().and_then(|a| select(r, a, c.quantity).draws),
        _ => None,
    };
    let paper = if c.paper_says == PaperSays::Positive { None } else { paper_side(c, &points, &robot_points, drawn) };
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
        Some(AnyResult::Vision(r)) => vision_estimate(c, r, c.proxy.as_ref().map_or(e1, |p| results.get(p).and_then(AnyResult::as_vision))),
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
        power: j.power,
        method: j.method,
        preset,
        verdict: j.verdict,
        beyond: c.beyond,
        experiment: c.experiment.clone(),
    }
}

/// What a claim's row says of our side: our value, its difference from the paper's, our
/// interval's half-width, how both sides were estimated, and the verdict.
struct Judged {
    ours: String,
    versus: String,
    power: String,
    method: String,
    verdict: Verdict,
}

/// Judge claim `c` from our `estimate` and the `paper` side (`ran`: whether its experiment has a
/// result at all).
fn judged(file: &ClaimsFile, c: &ClaimSpec, estimate: Option<&Estimate>, paper: Option<&Side>, ran: bool) -> Judged {
    let row = |ours: String, versus: String, power: String, method: String, verdict| Judged { ours, versus, power, method, verdict };
    let dash = || "–".to_string();
    let Some(e) = estimate else {
        let why = if ran { "no interval: one seed and no proxy (Exp 1 not run), or no such cells" } else { "–" };
        return row(dash(), dash(), dash(), why.to_string(), if ran { Verdict::Inconclusive } else { Verdict::NotRun });
    };
    let Some(interval) = e.interval else {
        return row(shown(c, e.ours.value), dash(), dash(), format!("ours: {}", e.ours.how), Verdict::Inconclusive);
    };
    let ours = format!("{} [{:.1}, {:.1}]", shown(c, e.ours.value), interval.lo, interval.hi);
    let power = format!("±{:.1} pp", interval.half_width());
    let difference = paper.and_then(|p| {
        let comps: Vec<Component> = e.ours.components.iter().chain(&p.components).copied().collect();
        if comps.is_empty() {
            Some(Interval { lo: e.ours.value - p.value, hi: e.ours.value - p.value, df: f64::INFINITY })
        } else {
            satterthwaite_ci95(e.ours.value - p.value, &comps).ok()
        }
    });
    let versus = match difference {
        Some(d) => format!("{:+.1} pp [{:.1}, {:.1}]", e.ours.value - paper.map_or(0.0, |p| p.value), d.lo, d.hi),
        None => dash(),
    };
    let method = match paper {
        Some(p) => format!("ours: {}; paper: {}", e.ours.how, p.how),
        None => format!("ours: {}", e.ours.how),
    };
    if e.clean_accuracy.is_some_and(|a| a < file.rule.min_clean_accuracy) {
        let why = format!("{method}; models at {:.1}% clean accuracy, below {:.0}%", e.clean_accuracy.unwrap_or(0.0), file.rule.min_clean_accuracy);
        return row(shown(c, e.ours.value), versus, power, why, Verdict::Inconclusive);
    }
    if paper.is_none() && !matches!(c.paper_says, PaperSays::Positive | PaperSays::NoEffect) {
        return row(ours, versus, power, format!("{method}; no paper value"), Verdict::Inconclusive);
    }
    let j = Judgement { says: c.paper_says, ours: e.ours.value, ours_interval: interval, paper: paper.map(|p| p.value), difference, margin: c.margin };
    let method = match c.margin {
        Some(m) => format!("{method}; margin ±{m} pp"),
        None => method,
    };
    row(ours, versus, power, method, judge(&j))
}

#[cfg(test)]
mod tests;
