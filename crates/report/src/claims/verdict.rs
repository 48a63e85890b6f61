//! The verdict rule ([`super::RULE_TEXT`] in words, `docs/protocol.md` "Verdicts v3"): both sides'
//! estimates with their spread, and [`judge`], which can say no; [`v2`], the rule it replaced,
//! kept only for the simulation that compares the two (`examples/verdict_rules.rs`).

use ecnp_core::stats::{Component, Interval, satterthwaite_ci};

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
    /// Every cell at a bound (retained 0 % or 100 %), or a spread that is a proxy of zero: no
    /// interval worth the name, so not judged (counted apart).
    Saturated,
    /// No result to judge.
    NotRun,
}

impl Verdict {
    /// Every verdict, in the order the counts are printed.
    pub const ALL: [Verdict; 8] = [
        Verdict::Reproduced,
        Verdict::Weaker,
        Verdict::Stronger,
        Verdict::NotReproduced,
        Verdict::Underpowered,
        Verdict::Inconclusive,
        Verdict::Saturated,
        Verdict::NotRun,
    ];

    /// The text shown.
    pub fn label(self) -> &'static str {
        match self {
            Verdict::Reproduced => "reproduced",
            Verdict::Weaker => "weaker",
            Verdict::Stronger => "stronger",
            Verdict::NotReproduced => "not reproduced",
            Verdict::Underpowered => "underpowered",
            Verdict::Inconclusive => "inconclusive",
            Verdict::Saturated => "saturated",
            Verdict::NotRun => "not run",
        }
    }

    /// The page's CSS class.
    pub fn class(self) -> &'static str {
        match self {
            Verdict::Reproduced => "holds",
            Verdict::Weaker | Verdict::Stronger => "partly",
            Verdict::NotReproduced => "does-not-hold",
            Verdict::Underpowered
            | Verdict::Inconclusive
            | Verdict::Saturated
            | Verdict::NotRun => "not-run",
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
        self.interval_at(0.95)
    }

    /// Its own interval at confidence `level`.
    pub fn interval_at(&self, level: f64) -> Option<Interval> {
        if self.components.is_empty() {
            return Some(Interval {
                lo: self.value,
                hi: self.value,
                df: f64::INFINITY,
            });
        }
        satterthwaite_ci(self.value, &self.components, level).ok()
    }
}

/// How our side's spread scales with more replicates (seeds, or trials a seam): what the
/// "decide with" column projects, our estimate and per-replicate spread kept as measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Replicates {
    /// The variance of our estimate from one replicate (pp²): ours at n is `per_one / n`.
    pub per_one: f64,
    /// Replicates now.
    pub now: u64,
    /// Degrees of freedom at n replicates: n − 1 for a level, 2(n − 1) for a difference of two
    /// conditions of n seeds each, ∞ for trials.
    pub df_per: DfRule,
    /// What a replicate is, for the table.
    pub unit: &'static str,
}

/// Degrees of freedom at n replicates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DfRule {
    /// n − 1 (one condition over seeds).
    Level,
    /// 2(n − 1) (two conditions over seeds each).
    Difference,
    /// ∞ (binomial trials, normal approximation).
    Infinite,
}

impl DfRule {
    #[cfg(test)]
    pub(crate) fn at_for_tests(self, n: u64) -> f64 {
        self.at(n)
    }

    fn at(self, n: u64) -> f64 {
        let n = n as f64;
        match self {
            DfRule::Level => (n - 1.0).max(1.0),
            DfRule::Difference => (2.0 * (n - 1.0)).max(1.0),
            DfRule::Infinite => f64::INFINITY,
        }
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
    /// How its spread scales with replicates, where it does.
    pub replicates: Option<Replicates>,
    /// Welch's p of the two conditions over our seeds (a difference over ≥ 2 seeds a side).
    pub p: Option<f64>,
    /// Its cells all sit at a bound, or its spread is a proxy of zero.
    pub saturated: bool,
    /// Our own 90% interval where it is not the components' (the robot's Newcombe intervals, with
    /// `interval`): the rule takes both instead of the components'.
    pub interval90: Option<Interval>,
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
    /// Ours − the paper's with the 90% and 95% intervals from both sides' spreads, as shown.
    pub versus: String,
    /// The margin, as shown.
    pub margin: String,
    /// For an underpowered claim, the replicates that would decide it, as shown.
    pub decide: String,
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
    /// One of the paper's headline claims ([`ClaimSpec::headline`]).
    pub headline: bool,
    /// The experiment that measures it (its section of the report).
    pub experiment: String,
}

/// What the rule needs of a claim: what the paper says, our estimate and its intervals, the
/// paper's value, ours − the paper's at 90 % and 95 %, the margin, and a named significance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Judgement {
    /// What the paper asserts.
    pub says: PaperSays,
    /// Our estimate.
    pub ours: f64,
    /// Our own 95% interval.
    pub ours95: Interval,
    /// Our own 90% interval (a claim of no effect is equivalent to zero when it lies within ± the
    /// margin).
    pub ours90: Interval,
    /// The paper's value (None for a claim in words).
    pub paper: Option<f64>,
    /// Ours − the paper's, both sides' spreads counted, at 95 %.
    pub d95: Option<Interval>,
    /// … and at 90 % (the two one-sided tests of equivalence at 5 % each).
    pub d90: Option<Interval>,
    /// The margin, pp.
    pub margin: f64,
    /// A significance the paper names: our p and the bound it must be under.
    pub significance: Option<(f64, f64)>,
}

fn within(i: Interval, m: f64) -> bool {
    -m <= i.lo && i.hi <= m
}

/// The verdict rule v3 ([`super::RULE_TEXT`]): reproduced is shown equivalent within the margin;
/// weaker, stronger, not reproduced are shown different; the rest is underpowered.
pub fn judge(j: &Judgement) -> Verdict {
    let m = j.margin;
    match j.says {
        PaperSays::Level => {
            let (Some(d95), Some(d90)) = (j.d95, j.d90) else {
                return Verdict::Inconclusive;
            };
            if within(d90, m) {
                Verdict::Reproduced
            } else if d95.hi < 0.0 {
                Verdict::Weaker
            } else if d95.lo > 0.0 {
                Verdict::Stronger
            } else {
                Verdict::Underpowered
            }
        }
        PaperSays::Effect | PaperSays::Significant => {
            let (Some(p), Some(d95), Some(d90)) = (j.paper, j.d95, j.d90) else {
                return Verdict::Inconclusive;
            };
            let sign = if p < 0.0 { -1.0 } else { 1.0 };
            // On the paper's side of zero: our interval, and ours − the paper's, turned so that
            // "short of the paper" is negative whatever its sign.
            let (lo, hi) = if sign > 0.0 {
                (j.ours95.lo, j.ours95.hi)
            } else {
                (-j.ours95.hi, -j.ours95.lo)
            };
            let (dlo, dhi) = if sign > 0.0 {
                (d95.lo, d95.hi)
            } else {
                (-d95.hi, -d95.lo)
            };
            let significant = lo > 0.0;
            let named_met = j.significance.is_none_or(|(p, below)| p < below);
            if significant && within(d90, m) {
                if named_met {
                    Verdict::Reproduced
                } else {
                    Verdict::Underpowered
                }
            } else if hi < 0.0 {
                Verdict::NotReproduced
            } else if dhi < 0.0 {
                if significant {
                    Verdict::Weaker
                } else {
                    Verdict::NotReproduced
                }
            } else if dlo > 0.0 {
                Verdict::Stronger
            } else {
                Verdict::Underpowered
            }
        }
        PaperSays::NoEffect => {
            if within(j.ours90, m) {
                Verdict::Reproduced
            } else if !j.ours95.contains(0.0) {
                Verdict::NotReproduced
            } else {
                Verdict::Underpowered
            }
        }
        PaperSays::Positive => {
            if j.ours95.lo > 0.0 {
                Verdict::Reproduced
            } else if j.ours95.hi < 0.0 || within(j.ours90, m) {
                Verdict::NotReproduced
            } else {
                Verdict::Underpowered
            }
        }
    }
}

/// The judgement of `ours` (value and components) against `paper` (value and components), the
/// intervals computed from both: what [`judge`] takes. `paired_ours` replaces our own 95% and 90%
/// intervals where they are not the components' (the robot's Newcombe intervals).
pub fn judgement(
    says: PaperSays,
    ours: &Side,
    paper: Option<&Side>,
    margin: f64,
    significance: Option<(f64, f64)>,
    paired_ours: Option<(Interval, Interval)>,
) -> Option<Judgement> {
    let (ours95, ours90) = match paired_ours {
        Some(p) => p,
        None => (ours.interval_at(0.95)?, ours.interval_at(0.90)?),
    };
    // Ours − the paper's from both sides' components (a paired design's own component is the
    // variance of its mean pair difference, so the pairing enters here too).
    let d = |level: f64| {
        paper.and_then(|p| {
            let comps: Vec<Component> = ours
                .components
                .iter()
                .chain(&p.components)
                .copied()
                .collect();
            let v = ours.value - p.value;
            if comps.is_empty() {
                Some(Interval {
                    lo: v,
                    hi: v,
                    df: f64::INFINITY,
                })
            } else {
                satterthwaite_ci(v, &comps, level).ok()
            }
        })
    };
    let (d95, d90) = (d(0.95), d(0.90));
    Some(Judgement {
        says,
        ours: ours.value,
        ours95,
        ours90,
        paper: paper.map(|p| p.value),
        d95,
        d90,
        margin,
        significance,
    })
}

/// The fewest replicates (more than now, at most `cap`) at which [`judge`] would decide a claim
/// now underpowered, our estimate and per-replicate spread kept as measured and the paper's side
/// unchanged; `None` when no number up to `cap` decides it (the paper's own spread keeps it open).
pub fn replicates_to_decide(
    says: PaperSays,
    ours: f64,
    reps: Replicates,
    paper: Option<&Side>,
    margin: f64,
    significance_below: Option<f64>,
    cap: u64,
) -> Option<u64> {
    (reps.now + 1..=cap).find(|&n| {
        let own = Side {
            value: ours,
            components: vec![Component {
                variance: reps.per_one / n as f64,
                df: reps.df_per.at(n),
            }],
            how: String::new(),
            reported_sd: None,
        };
        let significance = significance_below.map(|below| {
            let se = (reps.per_one / n as f64).sqrt();
            let t = if se > 0.0 {
                ours.abs() / se
            } else {
                f64::INFINITY
            };
            (ecnp_core::stats::t_two_sided_p(t, reps.df_per.at(n)), below)
        });
        judgement(says, &own, paper, margin, significance, None)
            .is_some_and(|j| judge(&j) != Verdict::Underpowered)
    })
}

/// The rule v3 replaced (2026-12-18 to 2026-12-24), kept for the simulation that compares the two
/// on the same draws: "reproduced" was "significant and not shown different", a level's interval
/// had to hold zero and lie within the margin, a claim of no effect had to fit its 95 % interval
/// inside the margin.
pub mod v2 {
    use super::{PaperSays, Verdict};
    use ecnp_core::stats::Interval;

    /// What v2 took of a claim.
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

    /// The v2 verdict.
    pub fn judge(j: &Judgement) -> Verdict {
        let o = j.ours_interval;
        let has_zero = o.contains(0.0);
        match j.says {
            PaperSays::Level => match j.difference {
                // Consistent with the paper's value, and precise enough to tell it from a level more
                // than the margin away; consistent but wider than that: the design cannot tell.
                Some(d) if d.contains(0.0) && j.margin.is_none_or(|m| -m <= d.lo && d.hi <= m) => {
                    Verdict::Reproduced
                }
                Some(d) if d.contains(0.0) => Verdict::Underpowered,
                Some(d) if d.hi < 0.0 => Verdict::Weaker,
                Some(_) => Verdict::Stronger,
                None => Verdict::Inconclusive,
            },
            PaperSays::Effect | PaperSays::Significant => {
                let (Some(p), Some(d)) = (j.paper, j.difference) else {
                    return Verdict::Inconclusive;
                };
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
}
