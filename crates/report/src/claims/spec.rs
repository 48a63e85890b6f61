//! The claims file (`experiments/claims.toml`) as data: each claim's text, what it measures, how
//! the paper states it, which cells it selects, its margin and the reason for that margin.

use serde::Deserialize;

use ecnp_core::arch::Norm;
use ecnp_core::noise::BudgetRef;
use ecnp_core::results::{PaperPoint, ResultRow};

use super::BUILTIN;
use crate::tables::sigma_key;

/// What the claims file says of a whole run.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rule {
    /// Below this mean clean accuracy (%) of its models, a vision claim is inconclusive.
    pub min_clean_accuracy: f64,
    /// An effect's margin: this share of the paper's |effect| …
    pub effect_margin_share: f64,
    /// … but never below this for a vision effect (pp) …
    pub effect_margin_floor_vision: f64,
    /// … nor below this for a robot one (pp).
    pub effect_margin_floor_robot: f64,
    /// Why, one line each (printed with the rule).
    pub effect_margin_reason: String,
}

impl Rule {
    /// The margin of claim `c` whose paper value is `paper`: its own where it states one, else
    /// an effect's from the rule; with its reason.
    pub fn margin_of(&self, c: &ClaimSpec, paper: Option<f64>) -> Option<(f64, String)> {
        if let (Some(m), Some(why)) = (c.margin, c.margin_reason.as_ref()) {
            return Some((m, why.clone()));
        }
        let p = paper?.abs();
        let floor = if c.measure == Measure::Robot {
            self.effect_margin_floor_robot
        } else {
            self.effect_margin_floor_vision
        };
        Some((
            floor.max(self.effect_margin_share * p),
            self.effect_margin_reason.clone(),
        ))
    }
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

/// Which rows of a result (raw σ at the paper's budget unless it says otherwise).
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
    /// A width study's ResNet-18 width (rows only: the paper's points are at full width).
    pub width: Option<f64>,
    /// SNR-matched σ instead of raw σ (rows only: the paper has raw σ alone).
    #[serde(default)]
    pub snr_matched: bool,
    /// What the budget is measured against (rows only: the paper's is the signal, the default);
    /// another reference's cells are the result's like-for-like rows.
    #[serde(default)]
    pub budget: BudgetRef,
}

impl Selector {
    /// Whether a cell with these coordinates is selected (rows and paper points share them).
    fn matches(
        &self,
        condition: &str,
        sigma: f64,
        depth: Option<usize>,
        norm: Option<&str>,
        noise: &str,
    ) -> bool {
        condition == self.condition
            && sigma_key(sigma) == sigma_key(self.sigma)
            && self.depth.is_none_or(|d| depth == Some(d))
            && self.norm.as_deref().is_none_or(|n| norm == Some(n))
            && self.noise.as_ref().is_none_or(|n| noise == n)
    }

    pub(crate) fn row(&self, r: &ResultRow) -> bool {
        r.snr_matched == self.snr_matched
            && r.budget == self.budget
            && self.width.is_none_or(|w| r.width == Some(w))
            && self.matches(
                r.condition.name(),
                r.level,
                r.depth,
                r.norm.map(Norm::name),
                r.noise.name(),
            )
    }

    pub(crate) fn point<'a>(&self, points: &'a [PaperPoint]) -> Option<&'a PaperPoint> {
        points
            .iter()
            .find(|p| self.matches(&p.condition, p.sigma, p.depth, p.norm.as_deref(), &p.noise))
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
    /// The robot's conservation cell compared with off: `conservation` (E0 at the scene's cube,
    /// the default) or `conservation_<calibration>` of a grid with several strategies.
    pub seam: Option<String>,
    /// A claim the paper makes but never tests, tested by an experiment beyond the paper: shown in
    /// the report's section of its own.
    #[serde(default)]
    pub beyond: bool,
    /// One of the paper's headline claims, one per experiment of its abstract: the report's first
    /// table.
    #[serde(default)]
    pub headline: bool,
    /// A claim of the paper judged again on a variant of its protocol (a setting the paper leaves
    /// open, read another way, such as Exp 5 without the grasp-height clamp, or a second seed where
    /// the paper has one, such as Exp 4's no-BN pair at seed 123): not counted among
    /// the paper's claims.
    #[serde(default)]
    pub variant: bool,
    /// The equivalence margin (pp): a difference within ± it is too small to count (required for
    /// a level, a claim of no effect or of a positive difference in words; an effect without one
    /// takes the rule's, [`Rule::margin_of`]).
    pub margin: Option<f64>,
    /// Why the margin is what it is, one line (required with `margin`).
    pub margin_reason: Option<String>,
    /// The significance the paper names for it (Exp 1's p < 0.001): our Welch p over seeds must
    /// be below it too (required for `paper_says = "significant"`, refused elsewhere).
    pub p_below: Option<f64>,
    /// The experiment whose pooled seed SD at the claim's σ (and noise, where `a` names one)
    /// stands in where a side has one seed; Exp 1 unless said (a one-seed attack claim takes the
    /// five-seed attack's spread, not Gaussian noise's).
    pub proxy: Option<String>,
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
                Measure::Level => {
                    c.a.is_some() && c.b.is_none() && c.paper_says == PaperSays::Level
                }
                _ if c.paper_says == PaperSays::Positive && c.paper.is_some() => false,
                Measure::Difference => {
                    c.a.is_some() && c.b.is_some() && c.paper_says != PaperSays::Level
                }
                Measure::Robot => {
                    c.noise.is_some()
                        && c.a.is_none()
                        && c.b.is_none()
                        && c.paper_says != PaperSays::Level
                }
            } && (c.seam.is_none() || c.measure == Measure::Robot);
            // An effect may state its own margin; else the rule's applies.
            let needs_margin = matches!(
                c.paper_says,
                PaperSays::NoEffect | PaperSays::Positive | PaperSays::Level
            );
            if (needs_margin && c.margin.is_none())
                || c.margin.is_some() != c.margin_reason.is_some()
                || c.margin.is_some_and(|m| !(m.is_finite() && m > 0.0))
            {
                return Err(format!(
                    "{origin}: claim {} ({}): a level, a claim of no effect or of a positive difference needs `margin` (pp, > 0) and a \
                     one-line `margin_reason`; an effect may state both, else the rule's effect margin applies",
                    i + 1,
                    c.text
                ));
            }
            if (c.paper_says == PaperSays::Significant) != c.p_below.is_some()
                || c.p_below.is_some_and(|p| !(p > 0.0 && p < 1.0))
            {
                return Err(format!(
                    "{origin}: claim {} ({}): a claim the paper tests as significant states `p_below` (its p, in (0, 1)); others do not",
                    i + 1,
                    c.text
                ));
            }
            if !ok || (c.quantity == Quantity::Accuracy && c.paper.is_none()) {
                return Err(format!(
                    "{origin}: claim {} ({}): a level needs `a` and paper_says = \"level\", a difference `a`, `b` and an effect, \
                     a robot claim `noise` (and only a robot claim a `seam`); an accuracy claim states its `paper` value",
                    i + 1,
                    c.text
                ));
            }
        }
        Ok(f)
    }

    /// The shipped file.
    pub fn builtin() -> ClaimsFile {
        ClaimsFile::from_toml(BUILTIN, "built-in claims.toml")
            .expect("the shipped claims file parses")
    }
}
