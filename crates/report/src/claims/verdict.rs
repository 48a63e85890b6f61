//! The verdict rule ([`super::RULE_TEXT`] in words): both sides' estimates with their spread, and
//! [`judge`], which can say no.

use ecnp_core::stats::{Component, Interval, satterthwaite_ci95};

use super::spec::PaperSays;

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
    /// Our design cannot tell the paper's value from zero (for a claim of no effect: from the
    /// margin; for a level: from a level more than the margin away): our interval holds both, and
    /// more seeds or trials would be needed. A named kind of inconclusive.
    Underpowered,
    /// Our interval is missing, the models did not learn, or the paper's own spread leaves both
    /// readings open.
    Inconclusive,
    /// No result to judge.
    NotRun,
}

impl Verdict {
    /// Every verdict, in the order the counts are printed.
    pub const ALL: [Verdict; 7] =
        [Verdict::Reproduced, Verdict::Weaker, Verdict::Stronger, Verdict::NotReproduced, Verdict::Underpowered, Verdict::Inconclusive, Verdict::NotRun];

    /// The text shown.
    pub fn label(self) -> &'static str {
        match self {
            Verdict::Reproduced => "reproduced",
            Verdict::Weaker => "weaker",
            Verdict::Stronger => "stronger",
            Verdict::NotReproduced => "not reproduced",
            Verdict::Underpowered => "underpowered",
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
            Verdict::Underpowered | Verdict::Inconclusive | Verdict::NotRun => "not-run",
        }
    }
}

/// One side of a claim's comparison (ours, or the paper's): an estimate and the components of
/// its sampling variance, each with the degrees of freedom it was measured with.
#[derive(Clone, Debug, PartialEq)]
pub struct Side {
    /// The estimate (%, or pp).
    pub value: f64,
    /// Its variance's parts (none: taken as exact).
    pub components: Vec<Component>,
    /// How the spread was obtained, for the table's "interval" column.
    pub how: String,
    /// The SD the paper prints beside its value (its Table 2 ±), where it prints one.
    pub reported_sd: Option<f64>,
}

impl Side {
    /// Its own 95% interval (the point itself where it is taken as exact).
    pub fn interval(&self) -> Option<Interval> {
        if self.components.is_empty() {
            return Some(Interval { lo: self.value, hi: self.value, df: f64::INFINITY });
        }
        satterthwaite_ci95(self.value, &self.components).ok()
    }
}

/// Our estimate of a claim.
#[derive(Clone, Debug, PartialEq)]
pub struct Estimate {
    /// Ours, with its spread.
    pub ours: Side,
    /// Our own 95% interval, where there is one (a robot claim's is Newcombe's, not symmetric).
    pub interval: Option<Interval>,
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
    /// Ours − the paper's with the 95% interval from both sides' spreads, as shown.
    pub versus: String,
    /// The smallest difference from ours our interval can tell apart (its half-width), as shown
    /// beside the paper's effect.
    pub power: String,
    /// n and how each side's spread was obtained.
    pub method: String,
    /// The preset ours came from.
    pub preset: String,
    /// The verdict.
    pub verdict: Verdict,
    /// Tested beyond the paper ([`ClaimSpec::beyond`]).
    pub beyond: bool,
    /// The experiment that measures it (its section of the report).
    pub experiment: String,
}

/// What the rule needs of a claim: what the paper says, its value and spread, ours and ours'
/// interval, and (for a claim in words) its equivalence margin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Judgement {
    /// What the paper asserts.
    pub says: PaperSays,
    /// Our estimate.
    pub ours: f64,
    /// Our own 95% interval.
    pub ours_interval: Interval,
    /// The paper's value (None for a claim in words).
    pub paper: Option<f64>,
    /// The 95% interval of ours − the paper's, both sides' spreads counted (None in words).
    pub difference: Option<Interval>,
    /// The claim's equivalence margin, pp (levels, claims of no effect, and of a positive
    /// difference in words).
    pub margin: Option<f64>,
}

/// The verdict rule ([`RULE_TEXT`]).
pub fn judge(j: &Judgement) -> Verdict {
    let o = j.ours_interval;
    let has_zero = o.contains(0.0);
    match j.says {
        PaperSays::Level => match j.difference {
            // Consistent with the paper's value, and precise enough to tell it from a level more
            // than the margin away; consistent but wider than that: the design cannot tell.
            Some(d) if d.contains(0.0) && j.margin.is_none_or(|m| -m <= d.lo && d.hi <= m) => Verdict::Reproduced,
            Some(d) if d.contains(0.0) => Verdict::Underpowered,
            Some(d) if d.hi < 0.0 => Verdict::Weaker,
            Some(_) => Verdict::Stronger,
            None => Verdict::Inconclusive,
        },
        PaperSays::Effect | PaperSays::Significant => {
            let (Some(p), Some(d)) = (j.paper, j.difference) else { return Verdict::Inconclusive };
            let sign = if p < 0.0 { -1.0 } else { 1.0 };
            if !has_zero {
                if j.ours.signum() != sign {
                    Verdict::NotReproduced
                } else if d.contains(0.0) {
                    Verdict::Reproduced
                } else if (sign > 0.0 && d.hi < 0.0) || (sign < 0.0 && d.lo > 0.0) {
                    // Ours lies short of the paper's on the paper's side of zero.
                    Verdict::Weaker
                } else {
                    Verdict::Stronger
                }
            } else if o.contains(p) {
                // Our interval holds both zero and the paper's value: our design cannot tell them apart.
                Verdict::Underpowered
            } else if !d.contains(0.0) {
                Verdict::NotReproduced
            } else {
                // Ours rules the paper's value out, but the paper's own spread keeps it possible.
                Verdict::Inconclusive
            }
        }
        PaperSays::NoEffect => {
            let m = j.margin.unwrap_or(0.0);
            if -m <= o.lo && o.hi <= m {
                Verdict::Reproduced
            } else if o.lo > m || o.hi < -m {
                Verdict::NotReproduced
            } else if o.half_width() > m {
                Verdict::Underpowered
            } else {
                Verdict::Inconclusive
            }
        }
        PaperSays::Positive => {
            let m = j.margin.unwrap_or(0.0);
            if o.lo > 0.0 {
                Verdict::Reproduced
            } else if o.hi < 0.0 || (-m <= o.lo && o.hi <= m) {
                Verdict::NotReproduced
            } else if o.half_width() > m {
                Verdict::Underpowered
            } else {
                Verdict::Inconclusive
            }
        }
    }
}
