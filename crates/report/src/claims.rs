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

use std::collections::BTreeMap;

use ecnp_core::results::{ExperimentResult, PaperPoint, ResultRow, RobotPaperPoint, RobotResult};
use ecnp_core::stats::{mean, newcombe_ci95, sample_std, t975, welch_ci95};
use serde::Deserialize;

use crate::tables::{AnyResult, sigma_key};

/// The shipped claims file.
pub const BUILTIN: &str = include_str!("../../../experiments/claims.toml");

/// The verdict rule, as printed beside the table.
pub const RULE_TEXT: &str = "Each claim is judged on our estimate's 95% interval. A level is reproduced when the paper's value lies inside it, \
otherwise ours is weaker (below) or stronger (above). An effect is reproduced when the interval contains the paper's value and excludes zero \
(so ours is significant with the paper's sign); it is weaker or stronger when the interval excludes both zero and the paper's value on the \
paper's side of zero; not reproduced when it excludes the paper's value and either has the opposite sign or contains zero (narrow enough to \
rule the paper's effect out); inconclusive when it contains both the paper's value and zero (too wide to tell). A claim of no effect is \
reproduced when the whole interval lies within ± the margin, not reproduced when it lies wholly outside, inconclusive otherwise. \
A claim the paper makes in words only, that a difference is positive, is reproduced when the interval lies above zero, not \
reproduced when it lies below zero or within ± the margin, inconclusive otherwise. Any claim \
is inconclusive without an interval (one seed and no proxy) or when its models did not learn (mean clean accuracy below the threshold); \
not run when its experiment has no result.";

/// The verdict of one claim.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Verdict {
    /// The paper's value is inside our interval (and, for an effect, ours is significant).
    Reproduced,
    /// Same direction, but our interval lies short of the paper's value (a level: below it).
    Weaker,
    /// Same direction, our interval lies beyond the paper's value (a level: above it).
    Stronger,
    /// Our interval rules the paper's claim out.
    NotReproduced,
    /// Our interval is too wide (or missing, or the models did not learn) to tell.
    Inconclusive,
    /// No result to judge.
    NotRun,
}

impl Verdict {
    /// Every verdict, in the order the counts are printed.
    pub const ALL: [Verdict; 6] = [Verdict::Reproduced, Verdict::Weaker, Verdict::Stronger, Verdict::NotReproduced, Verdict::Inconclusive, Verdict::NotRun];

    /// The text shown.
    pub fn label(self) -> &'static str {
        match self {
            Verdict::Reproduced => "reproduced",
            Verdict::Weaker => "weaker",
            Verdict::Stronger => "stronger",
            Verdict::NotReproduced => "not reproduced",
            Verdict::Inconclusive => "inconclusive",
            Verdict::NotRun => "not run",
        }
    }

    /// The page's CSS class.
    pub fn class(self) -> &'static str {
        match self {
            Verdict::Reproduced => "holds",
            Verdict::Weaker | Verdict::Stronger => "partly",
            Verdict::NotReproduced => "does-not-hold",
            Verdict::Inconclusive | Verdict::NotRun => "not-run",
        }
    }
}

/// What the claims file says of a whole run.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rule {
    /// Below this mean clean accuracy (%) of its models, a vision claim is inconclusive.
    pub min_clean_accuracy: f64,
    /// A no-effect claim's equivalence margin, pp.
    pub no_effect_margin: f64,
}

/// What is computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Measure {
    /// The mean of `a` over seeds.
    Level,
    /// The mean of `a` minus the mean of `b`.
    Difference,
    /// The robot's conservation − off success rate over a noise kind's σ levels.
    Robot,
}

/// Which number of a row.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    /// Accuracy retained, %.
    #[default]
    Retained,
    /// Accuracy, %.
    Accuracy,
}

/// What the paper asserts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PaperSays {
    /// A value.
    Level,
    /// A difference with the paper's sign.
    Effect,
    /// A difference the paper tests as significant.
    Significant,
    /// No difference (neutral, invariant).
    NoEffect,
    /// A positive difference, with no value to compare (a claim the paper makes in words only,
    /// tested beyond the paper).
    Positive,
}

/// Which raw-σ rows of a result.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Selector {
    /// Condition name.
    pub condition: String,
    /// σ.
    pub sigma: f64,
    /// Pipeline depth.
    pub depth: Option<usize>,
    /// ResNet normalisation.
    pub norm: Option<String>,
    /// Noise kind.
    pub noise: Option<String>,
}

impl Selector {
    /// Whether a cell with these coordinates is selected (rows and paper points share them).
    fn matches(&self, condition: &str, sigma: f64, depth: Option<usize>, norm: Option<&String>, noise: &str) -> bool {
        condition == self.condition
            && sigma_key(sigma) == sigma_key(self.sigma)
            && self.depth.is_none_or(|d| depth == Some(d))
            && self.norm.as_ref().is_none_or(|n| norm == Some(n))
            && self.noise.as_ref().is_none_or(|n| noise == n)
    }

    fn row(&self, r: &ResultRow) -> bool {
        !r.snr_matched && self.matches(&r.condition, r.sigma, r.depth, r.norm.as_ref(), &r.noise)
    }

    fn point<'a>(&self, points: &'a [PaperPoint]) -> Option<&'a PaperPoint> {
        points.iter().find(|p| self.matches(&p.condition, p.sigma, p.depth, p.norm.as_ref(), &p.noise))
    }
}

/// One claim of the file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClaimSpec {
    /// Where in the paper.
    pub source: String,
    /// The claim, in our words.
    pub text: String,
    /// The experiment whose result judges it.
    pub experiment: String,
    /// What is computed.
    pub measure: Measure,
    /// Retained or accuracy.
    #[serde(default)]
    pub quantity: Quantity,
    /// What the paper asserts.
    pub paper_says: PaperSays,
    /// The paper's value where no `[[paper]]` point holds it (the text only).
    pub paper: Option<f64>,
    /// The rows measured (level), or the minuend (difference).
    pub a: Option<Selector>,
    /// The subtrahend of a difference.
    pub b: Option<Selector>,
    /// The robot's noise kind.
    pub noise: Option<String>,
    /// A claim the paper makes but never tests, tested by an experiment beyond the paper: shown in
    /// the report's section of its own.
    #[serde(default)]
    pub beyond: bool,
}

/// The claims file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClaimsFile {
    /// The rule's settings.
    pub rule: Rule,
    /// The claims, in the order shown.
    pub claim: Vec<ClaimSpec>,
}

impl ClaimsFile {
    /// Parse and check a claims file; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<ClaimsFile, String> {
        let f: ClaimsFile = toml::from_str(text).map_err(|e| format!("{origin}: {e}"))?;
        for (i, c) in f.claim.iter().enumerate() {
            let ok = match c.measure {
                Measure::Level => c.a.is_some() && c.b.is_none() && c.paper_says == PaperSays::Level,
                _ if c.paper_says == PaperSays::Positive && c.paper.is_some() => false,
                Measure::Difference => c.a.is_some() && c.b.is_some() && c.paper_says != PaperSays::Level,
                Measure::Robot => c.noise.is_some() && c.a.is_none() && c.b.is_none() && c.paper_says != PaperSays::Level,
            };
            if !ok || (c.quantity == Quantity::Accuracy && c.paper.is_none()) {
                return Err(format!(
                    "{origin}: claim {} ({}): a level needs `a` and paper_says = \"level\", a difference `a`, `b` and an effect, \
                     a robot claim `noise`; an accuracy claim states its `paper` value",
                    i + 1,
                    c.text
                ));
            }
        }
        Ok(f)
    }

    /// The shipped file.
    pub fn builtin() -> ClaimsFile {
        ClaimsFile::from_toml(BUILTIN, "built-in claims.toml").expect("the shipped claims file parses")
    }
}

/// Our estimate of a claim.
#[derive(Clone, Debug, PartialEq)]
pub struct Estimate {
    /// The value (%, or pp).
    pub value: f64,
    /// Its 95% interval, where there is one.
    pub interval: Option<(f64, f64)>,
    /// n and how the interval was made.
    pub method: String,
    /// The mean clean accuracy of the models it rests on (vision).
    pub clean_accuracy: Option<f64>,
}

/// One row of the claims table.
#[derive(Clone, Debug, PartialEq)]
pub struct Claim {
    /// Where in the paper.
    pub source: String,
    /// The claim.
    pub text: String,
    /// The paper's value and reported std, as shown.
    pub paper: String,
    /// Ours with its interval, as shown.
    pub ours: String,
    /// n and the interval method.
    pub method: String,
    /// The preset ours came from.
    pub preset: String,
    /// The verdict.
    pub verdict: Verdict,
    /// Tested beyond the paper ([`ClaimSpec::beyond`]).
    pub beyond: bool,
}

/// Judge an estimate with interval `[lo, hi]` against the paper's value `paper`.
pub fn judge(says: PaperSays, value: f64, (lo, hi): (f64, f64), paper: f64, rule: &Rule) -> Verdict {
    let has_paper = lo <= paper && paper <= hi;
    let has_zero = lo <= 0.0 && 0.0 <= hi;
    match says {
        PaperSays::Level => {
            if has_paper {
                Verdict::Reproduced
            } else if paper > hi {
                Verdict::Weaker
            } else {
                Verdict::Stronger
            }
        }
        PaperSays::Effect | PaperSays::Significant => match (has_paper, has_zero) {
            (true, true) => Verdict::Inconclusive,
            (true, false) => Verdict::Reproduced,
            (false, true) => Verdict::NotReproduced,
            (false, false) if value.signum() != paper.signum() => Verdict::NotReproduced,
            (false, false) if value.abs() < paper.abs() => Verdict::Weaker,
            (false, false) => Verdict::Stronger,
        },
        PaperSays::Positive => judge_positive((lo, hi), rule),
        PaperSays::NoEffect => {
            let m = rule.no_effect_margin;
            if -m <= lo && hi <= m {
                Verdict::Reproduced
            } else if lo > m || hi < -m {
                Verdict::NotReproduced
            } else {
                Verdict::Inconclusive
            }
        }
    }
}

/// A positive difference without a value: reproduced when the interval lies above zero; not
/// reproduced when it lies below zero, or within ± the no-effect margin (an advantage too small to
/// matter is ruled in, a meaningful one out); inconclusive otherwise.
pub fn judge_positive((lo, hi): (f64, f64), rule: &Rule) -> Verdict {
    let m = rule.no_effect_margin;
    if lo > 0.0 {
        Verdict::Reproduced
    } else if hi < 0.0 || (-m <= lo && hi <= m) {
        Verdict::NotReproduced
    } else {
        Verdict::Inconclusive
    }
}

fn quantity(q: Quantity, r: &ResultRow) -> f64 {
    match q {
        Quantity::Retained => r.retained,
        Quantity::Accuracy => r.accuracy,
    }
}

/// The mean per seed of the rows `sel` selects (several rows per seed only where a grid repeats a
/// cell), and the mean clean accuracy of those rows.
fn per_seed(r: &ExperimentResult, sel: &Selector, q: Quantity) -> (Vec<f64>, Option<f64>) {
    let mut by_seed: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    let mut clean = vec![];
    for row in r.rows.iter().filter(|x| sel.row(x)) {
        by_seed.entry(row.seed).or_default().push(quantity(q, row));
        clean.push(row.clean_accuracy);
    }
    (by_seed.values().map(|v| v.iter().sum::<f64>() / v.len() as f64).collect(), mean(&clean).ok())
}

/// Exp 1's seed standard deviation at σ, pooled over its conditions, and its degrees of freedom.
fn seed_proxy(e1: Option<&ExperimentResult>, sigma: f64, q: Quantity) -> Option<(f64, f64)> {
    let e1 = e1?;
    let conditions: std::collections::BTreeSet<&str> = e1.rows.iter().map(|r| r.condition.as_str()).collect();
    let (mut ss, mut df) = (0.0, 0.0);
    for c in conditions {
        let sel = Selector { condition: c.into(), sigma, depth: None, norm: None, noise: None };
        let (v, _) = per_seed(e1, &sel, q);
        if v.len() >= 2 {
            ss += sample_std(&v).ok()?.powi(2) * (v.len() - 1) as f64;
            df += (v.len() - 1) as f64;
        }
    }
    (df > 0.0).then(|| ((ss / df).sqrt(), df))
}

fn vision_estimate(c: &ClaimSpec, r: &ExperimentResult, e1: Option<&ExperimentResult>) -> Option<Estimate> {
    let a = c.a.as_ref()?;
    let (va, ca) = per_seed(r, a, c.quantity);
    let ma = mean(&va).ok()?;
    let (vb, cb) = match &c.b {
        Some(b) => {
            let (v, cl) = per_seed(r, b, c.quantity);
            if v.is_empty() {
                return None;
            }
            (Some(v), cl)
        }
        None => (None, None),
    };
    let clean_accuracy = match (ca, cb) {
        (Some(x), Some(y)) => Some((x + y) / 2.0),
        (x, y) => x.or(y),
    };
    let n = va.len().min(vb.as_ref().map_or(usize::MAX, Vec::len));
    let proxy = if n < 2 { seed_proxy(e1, a.sigma, c.quantity) } else { None };
    let proxy_note = |sd: f64, df: f64| format!("n = 1 seed; Exp 1's seed sd at σ = {} ({sd:.2}, {df} df) as proxy", a.sigma);
    let (value, interval, method) = match &vb {
        None => {
            let value = ma;
            if n >= 2 {
                let half = t975((n - 1) as f64) * sample_std(&va).ok()? / (n as f64).sqrt();
                (value, Some((value - half, value + half)), format!("t over n = {n} seeds"))
            } else if let Some((sd, df)) = proxy {
                let half = t975(df) * sd;
                (value, Some((value - half, value + half)), format!("t, {}", proxy_note(sd, df)))
            } else {
                (value, None, "n = 1 seed, no proxy (Exp 1 not run)".into())
            }
        }
        Some(vb) => {
            let mb = mean(vb).ok()?;
            let value = ma - mb;
            if n >= 2 {
                let (sa, sb) = (sample_std(&va).ok()?, sample_std(vb).ok()?);
                let ci = welch_ci95((ma, sa, va.len()), (mb, sb, vb.len()), None).ok()?;
                (value, Some(ci), format!("Welch over n = {} and {} seeds", va.len(), vb.len()))
            } else if let Some((sd, df)) = proxy {
                let ci = welch_ci95((ma, sd, 1), (mb, sd, 1), Some(df)).ok()?;
                (value, Some(ci), format!("Welch, {}", proxy_note(sd, df)))
            } else {
                (value, None, "n = 1 seed, no proxy (Exp 1 not run)".into())
            }
        }
    };
    Some(Estimate { value, interval, method, clean_accuracy })
}

/// Conservation and off successes and trials of a noise kind, pooled over its σ levels.
fn robot_counts<'a>(cells: impl Iterator<Item = (&'a str, &'a str, u64, u64)>, noise: &str) -> Option<((u64, u64), (u64, u64))> {
    let (mut con, mut off) = ((0, 0), (0, 0));
    for (_, seam, s, t) in cells.filter(|c| c.0 == noise) {
        let side = if seam == "off" { &mut off } else { &mut con };
        side.0 += s;
        side.1 += t;
    }
    (con.1 > 0 && off.1 > 0).then_some((con, off))
}

fn robot_estimate(c: &ClaimSpec, r: &RobotResult) -> Option<Estimate> {
    let noise = c.noise.as_deref()?;
    let ((sc, nc), (so, no)) = robot_counts(r.cells.iter().map(|x| (x.noise.as_str(), x.seam.as_str(), x.successes, x.trials)), noise)?;
    let value = 100.0 * (sc as f64 / nc as f64 - so as f64 / no as f64);
    let (lo, hi) = newcombe_ci95(sc, nc, so, no).ok()?;
    let method = format!("Newcombe, {sc}/{nc} vs {so}/{no} trials over the σ levels");
    Some(Estimate { value, interval: Some((100.0 * lo, 100.0 * hi)), method, clean_accuracy: None })
}

/// The paper's value of a claim and its reported std, from the points of its experiment.
fn paper_value(c: &ClaimSpec, points: &[PaperPoint], robot: &[RobotPaperPoint]) -> Option<(f64, Option<f64>)> {
    if let Some(p) = c.paper {
        return Some((p, None));
    }
    match c.measure {
        Measure::Level => c.a.as_ref()?.point(points).map(|p| (p.retained, p.std)),
        Measure::Difference => {
            let (pa, pb) = (c.a.as_ref()?.point(points)?, c.b.as_ref()?.point(points)?);
            let std = pa.std.zip(pb.std).map(|(x, y)| (x * x + y * y).sqrt());
            Some((pa.retained - pb.retained, std))
        }
        Measure::Robot => {
            let ((sc, nc), (so, no)) = robot_counts(robot.iter().map(|x| (x.noise.as_str(), x.seam.as_str(), x.successes, x.trials)), c.noise.as_deref()?)?;
            Some((100.0 * (sc as f64 / nc as f64 - so as f64 / no as f64), None))
        }
    }
}

/// The paper's points of a registry experiment, read from its shipped file (for claims whose
/// experiment has no result yet).
fn registry_points(id: &str) -> (Vec<PaperPoint>, Vec<RobotPaperPoint>) {
    #[derive(Deserialize)]
    struct Points<P> {
        #[serde(default = "Vec::new")]
        paper: Vec<P>,
    }
    let Some(text) = ecnp_core::registry::find(id).ok().and_then(|e| e.builtin) else { return (vec![], vec![]) };
    let vision = toml::from_str::<Points<PaperPoint>>(text).map(|p| p.paper).unwrap_or_default();
    let robot = toml::from_str::<Points<RobotPaperPoint>>(text).map(|p| p.paper).unwrap_or_default();
    (vision, robot)
}

/// Every claim of `file`, judged on `results` (by experiment id).
pub fn claims(file: &ClaimsFile, results: &BTreeMap<String, AnyResult>) -> Vec<Claim> {
    let e1 = results.get("exp1").and_then(AnyResult::as_vision);
    let fmt = |c: &ClaimSpec, v: f64| if c.measure == Measure::Level { format!("{v:.1}%") } else { format!("{v:+.1} pp") };
    file.claim
        .iter()
        .map(|c| {
            let result = results.get(&c.experiment);
            // The points the result carries (copied from its experiment file when it ran), else
            // the shipped file's.
            let (points, robot_points) = match result {
                Some(AnyResult::Vision(r)) if !r.paper.is_empty() => (r.paper.clone(), vec![]),
                Some(AnyResult::Robot(r)) if !r.paper.is_empty() => (vec![], r.paper.clone()),
                _ => registry_points(&c.experiment),
            };
            let paper = paper_value(c, &points, &robot_points);
            let paper_text = match paper {
                _ if c.paper_says == PaperSays::Positive => "> 0 (in words)".into(),
                None if c.paper_says == PaperSays::NoEffect => "≈ 0 (in words)".into(),
                Some((v, Some(sd))) => format!("{} ± {sd:.1}", fmt(c, v)),
                Some((v, None)) => fmt(c, v),
                None => "–".into(),
            };
            let estimate = match result {
                Some(AnyResult::Vision(r)) => vision_estimate(c, r, e1),
                Some(AnyResult::Robot(r)) => robot_estimate(c, r),
                _ => None,
            };
            let preset = match result {
                Some(AnyResult::Vision(r)) => r.preset.clone(),
                Some(AnyResult::Robot(r)) => r.preset.clone(),
                _ => "–".into(),
            };
            let (ours, method, verdict) = match (&estimate, paper) {
                (None, _) => ("–".into(), "–".into(), if result.is_some() { Verdict::Inconclusive } else { Verdict::NotRun }),
                (Some(e), _) if e.clean_accuracy.is_some_and(|a| a < file.rule.min_clean_accuracy) => (
                    fmt(c, e.value),
                    format!("{}; models at {:.1}% clean accuracy, below {:.0}%", e.method, e.clean_accuracy.unwrap_or(0.0), file.rule.min_clean_accuracy),
                    Verdict::Inconclusive,
                ),
                // A claim in words (a sign, or no difference) is judged without a paper value.
                (Some(e), None) if matches!(c.paper_says, PaperSays::Positive | PaperSays::NoEffect) => match e.interval {
                    Some((lo, hi)) => {
                        (format!("{} [{lo:.1}, {hi:.1}]", fmt(c, e.value)), e.method.clone(), judge(c.paper_says, e.value, (lo, hi), 0.0, &file.rule))
                    }
                    None => (fmt(c, e.value), e.method.clone(), Verdict::Inconclusive),
                },
                (Some(e), None) => (fmt(c, e.value), format!("{}; no paper value", e.method), Verdict::Inconclusive),
                (Some(e), Some((p, _))) => match e.interval {
                    Some((lo, hi)) => {
                        (format!("{} [{lo:.1}, {hi:.1}]", fmt(c, e.value)), e.method.clone(), judge(c.paper_says, e.value, (lo, hi), p, &file.rule))
                    }
                    None => (fmt(c, e.value), e.method.clone(), Verdict::Inconclusive),
                },
            };
            Claim { source: c.source.clone(), text: c.text.clone(), paper: paper_text, ours, method, preset, verdict, beyond: c.beyond }
        })
        .collect()
}

/// How many claims got each verdict, in [`Verdict::ALL`]'s order (zero counts left out).
pub fn counts(claims: &[Claim]) -> Vec<(Verdict, usize)> {
    Verdict::ALL.into_iter().map(|v| (v, claims.iter().filter(|c| c.verdict == v).count())).filter(|(_, n)| *n > 0).collect()
}

/// The claims as a table (for `ecnp tables` and the Markdown documents).
pub fn claims_table(claims: &[Claim]) -> crate::table::Table {
    let summary: Vec<String> = counts(claims).iter().map(|(v, n)| format!("{n} {}", v.label())).collect();
    crate::table::Table {
        title: "Claims: the paper's values against ours, with 95% intervals".into(),
        notes: vec![format!("Verdicts: {}.", summary.join(", ")), format!("Rule: {RULE_TEXT}")],
        header: ["source", "claim", "paper", "ours [95% interval]", "n, interval", "preset", "verdict"].map(String::from).to_vec(),
        rows: claims
            .iter()
            .map(|c| vec![c.source.clone(), c.text.clone(), c.paper.clone(), c.ours.clone(), c.method.clone(), c.preset.clone(), c.verdict.label().into()])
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
            let mut line = vec![first.source.clone(), first.text.clone(), first.paper.clone()];
            for (_, c) in by {
                line.push(c[i].ours.clone());
                line.push(c[i].verdict.label().into());
            }
            line
        })
        .collect();
    let mut notes: Vec<String> = by
        .iter()
        .map(|(p, c)| {
            let summary: Vec<String> = counts(c).iter().map(|(v, n)| format!("{n} {}", v.label())).collect();
            format!("Verdicts at the {p} preset: {}.", summary.join(", "))
        })
        .collect();
    notes.push(format!("Rule: {RULE_TEXT}"));
    crate::table::Table {
        title: format!(
            "Claims side by side: the paper's values against ours at each preset ({})",
            by.iter().map(|(p, _)| p.as_str()).collect::<Vec<_>>().join(", ")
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{result, row};
    use ecnp_core::results::RobotCell;

    const RULE: Rule = Rule { min_clean_accuracy: 20.0, no_effect_margin: 5.0 };

    fn find<'a>(claims: &'a [Claim], text: &str) -> &'a Claim {
        claims.iter().find(|c| c.text.starts_with(text)).unwrap_or_else(|| panic!("no claim {text}"))
    }

    fn exp(id: &str, rows: Vec<ResultRow>) -> (String, AnyResult) {
        let mut r = result(rows);
        r.experiment = id.into();
        r.paper = registry_points(id).0;
        (id.into(), AnyResult::Vision(r))
    }

    #[test]
    fn the_rule_on_constructed_intervals() {
        use PaperSays::*;
        // An effect of −0.4 ± 2.0 against the paper's −4.2: zero inside, the paper's value ruled out.
        assert_eq!(judge(Effect, -0.4, (-2.4, 1.6), -4.2, &RULE), Verdict::NotReproduced);
        // The paper's value inside, zero outside: reproduced; both inside: too wide to tell.
        assert_eq!(judge(Significant, 40.0, (30.0, 50.0), 42.3, &RULE), Verdict::Reproduced);
        assert_eq!(judge(Effect, 2.0, (-3.0, 7.0), 4.8, &RULE), Verdict::Inconclusive);
        // Same sign, the paper's value outside on either side; the opposite sign.
        assert_eq!(judge(Effect, 20.0, (15.0, 25.0), 42.3, &RULE), Verdict::Weaker);
        assert_eq!(judge(Effect, 60.0, (55.0, 65.0), 42.3, &RULE), Verdict::Stronger);
        assert_eq!(judge(Effect, -9.0, (-12.0, -6.0), 4.8, &RULE), Verdict::NotReproduced);
        // A level inside and outside its interval.
        assert_eq!(judge(Level, 76.0, (74.0, 78.0), 77.4, &RULE), Verdict::Reproduced);
        assert_eq!(judge(Level, 91.4, (90.2, 92.6), 77.4, &RULE), Verdict::Stronger);
        assert_eq!(judge(Level, 60.0, (58.0, 62.0), 77.4, &RULE), Verdict::Weaker);
        // No effect: inside ± 5 pp, wholly outside, straddling.
        assert_eq!(judge(NoEffect, 0.5, (-2.0, 3.0), -0.3, &RULE), Verdict::Reproduced);
        assert_eq!(judge(NoEffect, 9.0, (6.0, 12.0), -0.3, &RULE), Verdict::NotReproduced);
        assert_eq!(judge(NoEffect, 3.0, (-2.0, 8.0), -0.3, &RULE), Verdict::Inconclusive);
        // A positive difference in words only: above zero; below it, or too small to matter;
        // too wide to tell.
        assert_eq!(judge(Positive, 12.0, (4.0, 20.0), f64::NAN, &RULE), Verdict::Reproduced);
        assert_eq!(judge(Positive, -6.0, (-9.0, -3.0), f64::NAN, &RULE), Verdict::NotReproduced);
        assert_eq!(judge(Positive, 0.5, (-1.0, 2.0), f64::NAN, &RULE), Verdict::NotReproduced);
        assert_eq!(judge(Positive, 4.0, (-3.0, 11.0), f64::NAN, &RULE), Verdict::Inconclusive);
    }

    #[test]
    fn experiment_6_claims_are_judged_by_direction_and_can_fail() {
        // The shipped beyond-the-paper claims, on constructed Exp 6 results: a clear advantage of
        // the training-free seam (reproduced), none at all (not reproduced: within the margin).
        let file = ClaimsFile::builtin();
        let beyond: Vec<ClaimSpec> = file.claim.iter().filter(|c| c.beyond).cloned().collect();
        assert!(beyond.len() >= 8 && beyond.iter().all(|c| c.experiment == "exp6"));
        let exp6 = |gap: f64| {
            let mut rows = vec![];
            for (i, seed) in [1u64, 2, 3].into_iter().enumerate() {
                for (cond, base) in [("conservation_inference", 60.0 + gap), ("none", 60.0)] {
                    let mut x = row(cond, seed, 4.0, base + i as f64);
                    x.noise = "gain".into();
                    x.clean_accuracy = 70.0;
                    rows.push(x);
                }
            }
            let (id, mut r) = exp("exp6", rows);
            if let AnyResult::Vision(v) = &mut r {
                v.table = ecnp_core::results::TableKind::Seam;
            }
            BTreeMap::from([(id, r)])
        };
        let file = ClaimsFile { rule: RULE, claim: beyond };
        let text = "Exp 6: U's output drifts ×4: the training-free conservation seam − no seam";
        let clear = claims(&file, &exp6(30.0));
        assert_eq!(find(&clear, text).verdict, Verdict::Reproduced);
        assert_eq!(find(&clear, text).paper, "> 0 (in words)");
        assert!(clear.iter().all(|c| c.beyond));
        assert_eq!(find(&claims(&file, &exp6(0.0)), text).verdict, Verdict::NotReproduced);
        // Claims whose cells the result lacks are not judged on nothing.
        assert_eq!(find(&clear, "Exp 6: contrast shift, severity 5 (U's").verdict, Verdict::Inconclusive);
        // A direction claim cannot carry a paper value.
        let bad = BUILTIN.replace("paper_says = \"positive\"\nbeyond = true", "paper_says = \"positive\"\npaper = 3.0\nbeyond = true");
        assert!(ClaimsFile::from_toml(&bad, "c.toml").is_err());
    }

    #[test]
    fn each_preset_is_judged_on_its_own_results_side_by_side() {
        // Exp 1's baseline at σ = 0.2: twice the paper's 35.1 at the quick preset (stronger),
        // the paper's own level at the paper preset (reproduced); Exp 4 at quick only.
        let e1 = |preset: &str, level: f64| {
            let rows: Vec<ResultRow> = (1..=5u64).flat_map(|s| [row("baseline", s, 0.0, 100.0), row("baseline", s, 0.2, level + 0.2 * s as f64)]).collect();
            let (_, mut r) = exp("exp1", rows);
            if let AnyResult::Vision(v) = &mut r {
                v.preset = preset.into();
            }
            r
        };
        let (_, mut e4) = exp("exp4", vec![row("baseline", 42, 0.0, 100.0)]);
        if let AnyResult::Vision(v) = &mut e4 {
            v.preset = "quick".into();
        }
        let runs = crate::runs::Runs::from_results(std::path::Path::new("r"), vec![e1("quick", 67.0), e4, e1("paper", 34.5)]);
        let file = ClaimsFile::builtin();
        let by = claims_by_preset(&file, &runs);
        assert_eq!(by.iter().map(|(p, _)| p.as_str()).collect::<Vec<_>>(), ["paper", "quick"]);
        let text = "Exp 1: the baseline retains this much at σ = 0.2";
        assert_eq!((find(&by[0].1, text).verdict, find(&by[1].1, text).verdict), (Verdict::Reproduced, Verdict::Stronger));
        assert_eq!(find(&by[0].1, text).preset, "paper");
        let resnet = "Exp 4: ResNet-18 with BN";
        assert_eq!(find(&by[0].1, resnet).verdict, Verdict::NotRun, "no Exp 4 at the paper preset: nothing borrowed from quick");
        assert_ne!(find(&by[1].1, resnet).verdict, Verdict::NotRun);
        let t = side_by_side_table(&by);
        assert_eq!(t.header[3..], ["ours, paper [95% interval]", "verdict, paper", "ours, quick [95% interval]", "verdict, quick"]);
        let line = t.rows.iter().find(|r| r[1] == text).unwrap();
        assert_eq!((line[4].as_str(), line[6].as_str()), ("reproduced", "stronger"));
        assert!(line[3].starts_with("35.1% [") && line[5].starts_with("67.6% ["), "{line:?}");
        assert_eq!(claims_tables(&file, &runs).len(), 3, "side by side, then each preset's own");
        assert_eq!(claims_tables(&file, &crate::runs::Runs::from_results(std::path::Path::new("r"), vec![e1("quick", 67.0)])).len(), 1);
    }

    #[test]
    fn the_shipped_claims_have_paper_values_from_the_experiment_files() {
        let file = ClaimsFile::builtin();
        let none = claims(&file, &BTreeMap::new());
        assert_eq!(none.len(), file.claim.len());
        assert!(none.iter().all(|c| c.verdict == Verdict::NotRun && c.paper != "–"), "{none:#?}");
        assert_eq!(find(&none, "Exp 1: conservation retains").paper, "77.4% ± 1.0");
        assert_eq!(find(&none, "Exp 1: conservation − baseline").paper, "+42.3 pp ± 1.5");
        assert_eq!(find(&none, "Exp 1: the energy penalty retains less").paper, "−4.2 pp ± 1.4".replace('−', "-"));
        // Table 4 prints +45.1 beside its rounded 77.0 − 32.0: the stated value wins.
        assert_eq!(find(&none, "Exp 3: conservation − baseline on systematic").paper, "+45.1 pp");
        assert_eq!(find(&none, "Exp 3: conservation − baseline on Gaussian").paper, "+40.4 pp");
        assert_eq!(find(&none, "Exp 3: no conservation advantage on dropout").paper, "-0.3 pp");
        assert_eq!(find(&none, "Exp 4: ResNet-18 with BN").paper, "+0.3 pp");
        assert_eq!(find(&none, "Exp 4: ResNet-18 without BN, conservation − baseline at σ = 0.2").paper, "+26.2 pp");
        assert_eq!(find(&none, "Exp 4: ResNet-18 without BN, conservation − baseline at σ = 0.5").paper, "+58.0 pp");
        assert_eq!(find(&none, "Exp 5: conservation is neutral").paper, "+1.9 pp");
        assert_eq!(find(&none, "Exp 2: conservation is depth-invariant").paper, "+0.0 pp");
        assert_eq!(find(&none, "Exp 5: conservation − off on depth drift").paper, "+18.9 pp");
        assert_eq!(find(&none, "Exp 4: with BN, the penalty collapses").paper, "11.0%");
        let bad = BUILTIN.replacen("measure = \"difference\"", "measure = \"level\"", 1);
        assert!(ClaimsFile::from_toml(&bad, "c.toml").unwrap_err().starts_with("c.toml: claim 4 "));
    }

    #[test]
    fn one_seed_is_inconclusive_without_a_proxy_and_judged_with_one() {
        // Exp 3 at n = 1: +2.6 pp on adversarial noise against the paper's +4.8.
        let sel = |c: &str, v: f64| ResultRow { noise: "adversarial".into(), depth: Some(3), ..row(c, 42, 0.2, v) };
        let e3 = exp("exp3", vec![sel("conservation", 97.8), sel("baseline", 95.2)]);
        let file = ClaimsFile::builtin();
        let alone: BTreeMap<_, _> = [e3.clone()].into();
        let c = find(&claims(&file, &alone), "Exp 3: conservation − baseline on adversarial").clone();
        assert_eq!((c.verdict, c.ours.as_str()), (Verdict::Inconclusive, "+2.6 pp"));
        assert!(c.method.contains("no proxy"), "{}", c.method);
        // With Exp 1 (5 seeds, sd ≈ 1.6 at σ = 0.2) as the stated proxy the interval is about ±6 pp:
        // it holds both +4.8 and 0, so still too wide to tell.
        let mut rows = vec![];
        for (seed, b, p, k) in [(1, 33.0, 30.0, 77.0), (2, 35.0, 31.0, 76.0), (3, 36.0, 32.0, 79.0), (4, 34.0, 30.0, 78.0), (5, 37.0, 31.5, 77.5)] {
            rows.extend([row("baseline", seed, 0.2, b), row("penalty", seed, 0.2, p), row("conservation", seed, 0.2, k)]);
        }
        let both: BTreeMap<_, _> = [e3, exp("exp1", rows)].into();
        let all = claims(&file, &both);
        let c = find(&all, "Exp 3: conservation − baseline on adversarial");
        assert_eq!(c.verdict, Verdict::Inconclusive);
        assert!(c.method.starts_with("Welch, n = 1 seed; Exp 1's seed sd at σ = 0.2 (") && c.method.contains("12 df"), "{}", c.method);
        // Exp 1 itself: 5 seeds each, a t interval and Welch's.
        assert_eq!(find(&all, "Exp 1: conservation retains").verdict, Verdict::Reproduced);
        assert_eq!(find(&all, "Exp 1: conservation − baseline").verdict, Verdict::Reproduced);
        assert_eq!(find(&all, "Exp 1: the energy penalty retains less").verdict, Verdict::Reproduced);
        assert!(find(&all, "Exp 1: the baseline retains").method.starts_with("t over n = 5 seeds"));
    }

    #[test]
    fn a_robot_gap_with_90_trials_per_cell() {
        // +8.9 pp (85 vs 77 of 90) against the paper's −4.4 (73 vs 77 of 90) on Gaussian noise.
        let cell = |seam: &str, s: u64| RobotCell {
            noise: "gaussian".into(),
            sigma: 0.02,
            seam: seam.into(),
            successes: s,
            trials: 90,
            per_run: vec![],
            placed: s,
            mean_attempts: 1.0,
            wilson_lo: 0.0,
            wilson_hi: 1.0,
        };
        let paper = |seam: &str, s: u64| RobotPaperPoint { noise: "gaussian".into(), sigma: 0.02, seam: seam.into(), successes: s, trials: 90 };
        let r = RobotResult {
            experiment: "exp5".into(),
            schema: ecnp_core::results::SCHEMA,
            title: "E5".into(),
            preset: "paper".into(),
            preset_changes: vec![],
            seeds: vec![1, 2, 3],
            trials_per_run: 30,
            e0: 0.4264,
            p_clean: [0.5, 0.0, 0.42],
            max_attempts: 2,
            cells: vec![cell("off", 77), cell("conservation", 85)],
            paper: vec![paper("off", 77), paper("conservation", 73)],
        };
        let spec = |says: PaperSays| ClaimSpec {
            source: "t".into(),
            text: "gap".into(),
            experiment: "exp5".into(),
            measure: Measure::Robot,
            quantity: Quantity::Retained,
            paper_says: says,
            paper: None,
            a: None,
            b: None,
            noise: Some("gaussian".into()),
            beyond: false,
        };
        let results: BTreeMap<_, _> = [("exp5".to_string(), AnyResult::Robot(r))].into();
        let judged = |says| claims(&ClaimsFile { rule: RULE, claim: vec![spec(says)] }, &results).remove(0);
        let effect = judged(PaperSays::Effect);
        // Newcombe's interval is [−0.1, +18.2] pp: it holds zero but rules out the paper's −4.4,
        // so the paper's (small, negative) effect is not reproduced. (The old rule said "does not
        // hold" from the sign alone, with no interval.)
        assert_eq!(effect.ours, "+8.9 pp [-0.1, 18.2]");
        assert_eq!((effect.paper.as_str(), effect.verdict), ("-4.4 pp", Verdict::NotReproduced));
        // Read as the paper's claim of neutrality (±5 pp), the same interval cannot tell.
        assert_eq!(judged(PaperSays::NoEffect).verdict, Verdict::Inconclusive);
    }

    #[test]
    fn models_that_did_not_learn_give_no_verdict() {
        // The smoke preset's models sit near chance (clean accuracy 12%): retained % is noise.
        let mut rows = vec![];
        for seed in 1..=5 {
            for (c, v) in [("baseline", 35.0), ("penalty", 31.0), ("conservation", 77.4)] {
                rows.push(ResultRow { clean_accuracy: 12.0, accuracy: 0.12 * v, ..row(c, seed, 0.2, v + seed as f64 * 0.1) });
            }
        }
        let results: BTreeMap<_, _> = [exp("exp1", rows)].into();
        let all = claims(&ClaimsFile::builtin(), &results);
        let judged: Vec<&Claim> = all.iter().filter(|c| c.verdict != Verdict::NotRun).collect();
        assert_eq!(judged.len(), 5);
        for c in judged {
            assert_eq!(c.verdict, Verdict::Inconclusive, "{c:?}");
            assert!(c.method.ends_with("models at 12.0% clean accuracy, below 20%"), "{}", c.method);
        }
        let t = claims_table(&all);
        assert_eq!(t.notes[0], format!("Verdicts: 5 inconclusive, {} not run.", all.len() - 5));
    }
}
