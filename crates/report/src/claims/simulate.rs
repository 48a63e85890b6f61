//! The verdict rules simulated on their own model (`docs/protocol.md`, "Verdicts v3"): for each
//! kind of claim the project judges, both sides are drawn as the rule assumes they arise (our
//! seeds or trials, the paper's mean and its reported spread), at a true value equal to the
//! paper's and at 1× and 2× the margin away from it, and each draw is judged by v2 and by v3.
//! What comes out is how often each verdict is given: a rule whose "reproduced" is right must give
//! it rarely when the truth is a margin away. `examples/verdict_rules.rs` prints it.

use ecnp_core::rng::{SeededRng, seeded};
use ecnp_core::stats::{
    Component, Interval, PairCounts, mean, newcombe_ci, newcombe_paired_ci, sample_std,
    satterthwaite_ci95, welch_t_test,
};
use rand::Rng;
use rand_distr::{Binomial, ChiSquared, Distribution, Normal};

use super::spec::PaperSays;
use super::verdict::{Side, Verdict, judge, judgement, v2};

/// One kind of claim: how it is stated, its margins under each rule, and how one draw of both
/// sides is made at a true offset from the paper's value.
#[derive(Clone, Copy)]
pub struct Case {
    /// What it models, for the table.
    pub name: &'static str,
    /// What the paper asserts.
    pub says: PaperSays,
    /// v3's margin, pp.
    pub margin: f64,
    /// v2's margin (levels and claims in words only).
    pub v2_margin: Option<f64>,
    draw: fn(&mut SeededRng, f64) -> Drawn,
}

/// One draw of both sides.
struct Drawn {
    ours: Side,
    paper: Option<Side>,
    /// Our own intervals where they are not the components' (the robot's Newcombe), for v3 (paired)
    /// and for v2 (unpaired, as v2 judged them).
    own: Option<(Interval, Interval)>,
    v2_own: Option<Interval>,
    /// The components v2 judged ours − paper with, where they differ from v3's (the robot's
    /// unpaired ones).
    v2_components: Option<Vec<Component>>,
    p: Option<f64>,
}

fn normal(rng: &mut SeededRng, mean: f64, sd: f64) -> f64 {
    Normal::new(mean, sd).expect("sd ≥ 0").sample(rng)
}

/// A sample SD over `df` degrees of freedom whose truth is `sd`.
fn sample_sd(rng: &mut SeededRng, sd: f64, df: f64) -> f64 {
    sd * (ChiSquared::new(df).expect("df > 0").sample(rng) / df).sqrt()
}

fn side(value: f64, components: Vec<Component>) -> Side {
    Side {
        value,
        components,
        how: String::new(),
        reported_sd: None,
    }
}

/// The paper's Table 2 level: 77.4 ± 1.0 over 5 seeds.
fn paper_level(rng: &mut SeededRng) -> Side {
    let sd = sample_sd(rng, 1.0, 4.0);
    side(
        normal(rng, 77.4, 1.0 / 5f64.sqrt()),
        vec![Component {
            variance: sd * sd / 5.0,
            df: 4.0,
        }],
    )
}

fn level_one_seed(rng: &mut SeededRng, offset: f64) -> Drawn {
    // One seed, Exp 1's pooled seed SD (1.0, 12 df) as the proxy.
    let proxy = sample_sd(rng, 1.0, 12.0);
    let ours = side(
        normal(rng, 77.4 + offset, 1.0),
        vec![Component {
            variance: proxy * proxy,
            df: 12.0,
        }],
    );
    Drawn {
        ours,
        paper: Some(paper_level(rng)),
        own: None,
        v2_own: None,
        v2_components: None,
        p: None,
    }
}

fn level_five_seeds(rng: &mut SeededRng, offset: f64) -> Drawn {
    let v: Vec<f64> = (0..5).map(|_| normal(rng, 77.4 + offset, 1.0)).collect();
    let sd = sample_std(&v).unwrap_or(0.0);
    let ours = side(
        mean(&v).unwrap_or(0.0),
        vec![Component {
            variance: sd * sd / 5.0,
            df: 4.0,
        }],
    );
    Drawn {
        ours,
        paper: Some(paper_level(rng)),
        own: None,
        v2_own: None,
        v2_components: None,
        p: None,
    }
}

fn effect_one_seed(rng: &mut SeededRng, offset: f64) -> Drawn {
    // Exp 4's no-BN gap (+26.2, one seed each side): ours two one-seed cells with the proxy, the
    // paper's one-seed gap with Table 2's SDs (1.0, 1.1) as its spread.
    let proxy = sample_sd(rng, 1.0, 12.0);
    let ours = side(
        normal(rng, 26.2 + offset, 2f64.sqrt()),
        vec![Component {
            variance: 2.0 * proxy * proxy,
            df: 12.0,
        }],
    );
    let paper = side(
        normal(rng, 26.2, (1.0f64 + 1.21).sqrt()),
        vec![
            Component {
                variance: 1.0,
                df: 4.0,
            },
            Component {
                variance: 1.21,
                df: 4.0,
            },
        ],
    );
    Drawn {
        ours,
        paper: Some(paper),
        own: None,
        v2_own: None,
        v2_components: None,
        p: None,
    }
}

fn effect_five_seeds(rng: &mut SeededRng, offset: f64) -> Drawn {
    // Exp 1's gap (+42.3, 5 seeds a side, SDs 1.0 and 1.1), ours likewise, with Welch's p.
    let (a, b): (Vec<f64>, Vec<f64>) = (
        (0..5).map(|_| normal(rng, 77.4 + offset, 1.0)).collect(),
        (0..5).map(|_| normal(rng, 35.1, 1.1)).collect(),
    );
    let (sa, sb) = (sample_std(&a).unwrap_or(0.0), sample_std(&b).unwrap_or(0.0));
    let ours = side(
        mean(&a).unwrap_or(0.0) - mean(&b).unwrap_or(0.0),
        vec![
            Component {
                variance: sa * sa / 5.0,
                df: 4.0,
            },
            Component {
                variance: sb * sb / 5.0,
                df: 4.0,
            },
        ],
    );
    let (pa, pb) = (sample_sd(rng, 1.0, 4.0), sample_sd(rng, 1.1, 4.0));
    let paper = side(
        normal(rng, 42.3, (1.0f64 / 5.0 + 1.21 / 5.0).sqrt()),
        vec![
            Component {
                variance: pa * pa / 5.0,
                df: 4.0,
            },
            Component {
                variance: pb * pb / 5.0,
                df: 4.0,
            },
        ],
    );
    Drawn {
        ours,
        paper: Some(paper),
        own: None,
        v2_own: None,
        v2_components: None,
        p: welch_t_test(&a, &b).ok().map(|w| w.p),
    }
}

/// 270 pairs of trials a seam, the off seam at 0.55, the pairs correlated (φ = 0.7, within the
/// 0.66–0.89 measured on Exp 5's): the pair counts, and the paper's 270 trials a seam.
fn robot(rng: &mut SeededRng, gap: f64, paper_gap: f64) -> Drawn {
    let (p1, p2, n) = (0.55f64, (0.55 + gap).clamp(0.0, 1.0), 270u64);
    let both = (p1 * p2 + 0.7 * (p1 * (1.0 - p1) * p2 * (1.0 - p2)).sqrt()).min(p1.min(p2));
    let probs = [both, p1 - both, p2 - both, 1.0 - p1 - p2 + both];
    let mut t = PairCounts::default();
    for _ in 0..n {
        let u: f64 = rng.random();
        let (mut acc, mut k) = (0.0, 3);
        for (i, p) in probs.iter().enumerate() {
            acc += p;
            if u < acc {
                k = i;
                break;
            }
        }
        match k {
            0 => t.both += 1,
            1 => t.first_only += 1,
            2 => t.second_only += 1,
            _ => t.neither += 1,
        }
    }
    let nf = n as f64;
    let theta = (t.second_only as f64 - t.first_only as f64) / nf;
    let per_pair = 1e4 * ((t.first_only + t.second_only) as f64 / nf - theta * theta).max(0.0);
    let pct = |(lo, hi): (f64, f64)| Interval {
        lo: 100.0 * lo,
        hi: 100.0 * hi,
        df: f64::INFINITY,
    };
    let own95 = pct(newcombe_paired_ci(t, 0.95).expect("pairs"));
    let own90 = pct(newcombe_paired_ci(t, 0.90).expect("pairs"));
    let ours = side(
        100.0 * theta,
        vec![Component {
            variance: per_pair / nf,
            df: f64::INFINITY,
        }],
    );
    // v2 judged the same trials unpaired: the margins' counts, Newcombe's independent interval.
    let (s2, s1) = (t.both + t.second_only, t.both + t.first_only);
    let v2_own = pct(newcombe_ci(s2, n, s1, n, 0.95).expect("trials"));
    let binomial = |s: u64| {
        let p = s as f64 / nf;
        1e4 * p * (1.0 - p) / nf
    };
    let v2_ours = side(
        100.0 * theta,
        vec![Component {
            variance: binomial(s1) + binomial(s2),
            df: f64::INFINITY,
        }],
    );
    let (po, pc) = (
        Binomial::new(n, 0.55).expect("p").sample(rng),
        Binomial::new(n, (0.55 + paper_gap).clamp(0.0, 1.0))
            .expect("p")
            .sample(rng),
    );
    let paper = side(
        100.0 * (pc as f64 - po as f64) / nf,
        vec![Component {
            variance: binomial(po) + binomial(pc),
            df: f64::INFINITY,
        }],
    );
    // v2's components are the unpaired ones; v3's the pairs'.
    Drawn {
        ours,
        paper: Some(paper),
        own: Some((own95, own90)),
        v2_own: Some(v2_own),
        v2_components: Some(v2_ours.components),
        p: None,
    }
}

fn robot_effect(rng: &mut SeededRng, offset: f64) -> Drawn {
    robot(rng, 0.189 + offset / 100.0, 0.189)
}

fn robot_no_effect(rng: &mut SeededRng, offset: f64) -> Drawn {
    let mut d = robot(rng, offset / 100.0, 0.0);
    d.paper = None;
    d
}

fn no_effect_one_seed(rng: &mut SeededRng, offset: f64) -> Drawn {
    // Exp 2's depth invariance: depth 5 − depth 2 of one seed each, Exp 1's proxy.
    let proxy = sample_sd(rng, 1.0, 12.0);
    Drawn {
        ours: side(
            normal(rng, offset, 2f64.sqrt()),
            vec![Component {
                variance: 2.0 * proxy * proxy,
                df: 12.0,
            }],
        ),
        paper: None,
        own: None,
        v2_own: None,
        v2_components: None,
        p: None,
    }
}

fn positive_five_seeds(rng: &mut SeededRng, offset: f64) -> Drawn {
    // Exp 6: a difference over 5 seeds a side (SD 1.0), no paper value.
    let (a, b): (Vec<f64>, Vec<f64>) = (
        (0..5).map(|_| normal(rng, 60.0 + offset, 1.0)).collect(),
        (0..5).map(|_| normal(rng, 60.0, 1.0)).collect(),
    );
    let (sa, sb) = (sample_std(&a).unwrap_or(0.0), sample_std(&b).unwrap_or(0.0));
    let ours = side(
        mean(&a).unwrap_or(0.0) - mean(&b).unwrap_or(0.0),
        vec![
            Component {
                variance: sa * sa / 5.0,
                df: 4.0,
            },
            Component {
                variance: sb * sb / 5.0,
                df: 4.0,
            },
        ],
    );
    Drawn {
        ours,
        paper: None,
        own: None,
        v2_own: None,
        v2_components: None,
        p: None,
    }
}

/// The kinds of claim simulated, with their margins.
pub fn cases() -> Vec<Case> {
    use PaperSays::*;
    vec![
        Case {
            name: "level, one seed (Exp 2–4)",
            says: Level,
            margin: 4.0,
            v2_margin: Some(4.0),
            draw: level_one_seed,
        },
        Case {
            name: "level, five seeds (Exp 1)",
            says: Level,
            margin: 4.0,
            v2_margin: Some(4.0),
            draw: level_five_seeds,
        },
        Case {
            name: "effect, one seed (Exp 4's +26.2)",
            says: Effect,
            margin: 26.2 / 4.0,
            v2_margin: None,
            draw: effect_one_seed,
        },
        Case {
            name: "effect, five seeds, p < 0.001 (Exp 1's +42.3)",
            says: Significant,
            margin: 42.3 / 4.0,
            v2_margin: None,
            draw: effect_five_seeds,
        },
        Case {
            name: "robot effect, 270 pairs (Exp 5's +18.9)",
            says: Effect,
            margin: 5.0,
            v2_margin: None,
            draw: robot_effect,
        },
        Case {
            name: "no effect, one seed (Exp 2's depth invariance)",
            says: NoEffect,
            margin: 2.0,
            v2_margin: Some(2.0),
            draw: no_effect_one_seed,
        },
        Case {
            name: "no effect, 270 pairs (Exp 5's Gaussian)",
            says: NoEffect,
            margin: 5.0,
            v2_margin: Some(5.0),
            draw: robot_no_effect,
        },
        Case {
            name: "positive in words, five seeds (Exp 6)",
            says: Positive,
            margin: 2.0,
            v2_margin: Some(2.0),
            draw: positive_five_seeds,
        },
    ]
}

/// How often each verdict came out of `draws` draws.
#[derive(Clone, Debug, PartialEq)]
pub struct Rates {
    /// (verdict, share of the draws) in [`Verdict::ALL`]'s order, zero shares left out.
    pub shares: Vec<(Verdict, f64)>,
}

impl Rates {
    /// The share of `v`.
    pub fn of(&self, v: Verdict) -> f64 {
        self.shares
            .iter()
            .find(|(x, _)| *x == v)
            .map_or(0.0, |(_, s)| *s)
    }

    fn from(verdicts: &[Verdict]) -> Rates {
        let n = verdicts.len().max(1) as f64;
        Rates {
            shares: Verdict::ALL
                .iter()
                .map(|v| (*v, verdicts.iter().filter(|x| *x == v).count() as f64 / n))
                .filter(|(_, s)| *s > 0.0)
                .collect(),
        }
    }

    /// "reproduced 94.1 %, underpowered 5.9 %".
    pub fn text(&self) -> String {
        self.shares
            .iter()
            .map(|(v, s)| format!("{} {:.1} %", v.label(), 100.0 * s))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// One case at one truth: the truth's offset from the paper's value in margins (a claim of no
/// effect or in words: from zero), and how often each rule gave each verdict.
#[derive(Clone, Debug, PartialEq)]
pub struct SimRow {
    /// The case's name.
    pub case: &'static str,
    /// Margins away (0, 1, 2), on the short side of the paper's value (a claim in words: from zero upwards).
    pub margins_away: u32,
    /// v2's verdicts.
    pub v2: Rates,
    /// v3's verdicts.
    pub v3: Rates,
}

/// Simulate every case at 0, 1 and 2 margins away, `draws` draws each, from `seed`.
pub fn simulate(draws: usize, seed: u64) -> Vec<SimRow> {
    let mut out = vec![];
    for (ci, case) in cases().into_iter().enumerate() {
        for k in 0..=2u32 {
            let mut rng = seeded(seed ^ ((ci as u64) << 32) ^ k as u64);
            // Levels and effects: the truth short of the paper's by k margins; a claim of no
            // effect: k margins from zero; a positive claim in words: k margins above zero.
            let offset = match case.says {
                PaperSays::Level | PaperSays::Effect | PaperSays::Significant => {
                    -(k as f64) * case.margin
                }
                PaperSays::NoEffect | PaperSays::Positive => k as f64 * case.margin,
            };
            let (mut a, mut b) = (vec![], vec![]);
            for _ in 0..draws {
                let d = (case.draw)(&mut rng, offset);
                let v2_components = d
                    .v2_components
                    .clone()
                    .unwrap_or_else(|| d.ours.components.clone());
                a.push(judge_v2(case, &d, &v2_components));
                let significance =
                    (case.says == PaperSays::Significant).then(|| (d.p.unwrap_or(1.0), 0.001));
                b.push(
                    judgement(
                        case.says,
                        &d.ours,
                        d.paper.as_ref(),
                        case.margin,
                        significance,
                        d.own,
                    )
                    .map_or(Verdict::Inconclusive, |j| judge(&j)),
                );
            }
            out.push(SimRow {
                case: case.name,
                margins_away: k,
                v2: Rates::from(&a),
                v3: Rates::from(&b),
            });
        }
    }
    out
}

fn judge_v2(case: Case, d: &Drawn, components: &[Component]) -> Verdict {
    let own = match d.v2_own {
        Some(i) => Some(i),
        None => satterthwaite_ci95(d.ours.value, components).ok(),
    };
    let Some(ours_interval) = own else {
        return Verdict::Inconclusive;
    };
    let difference = d.paper.as_ref().and_then(|p| {
        let comps: Vec<Component> = components.iter().chain(&p.components).copied().collect();
        satterthwaite_ci95(d.ours.value - p.value, &comps).ok()
    });
    v2::judge(&v2::Judgement {
        says: case.says,
        ours: d.ours.value,
        ours_interval,
        paper: d.paper.as_ref().map(|p| p.value),
        difference,
        margin: case.v2_margin,
    })
}

/// The simulation as a table: per case and truth, v2's and v3's verdicts.
pub fn table(rows: &[SimRow], draws: usize) -> crate::table::Table {
    crate::table::Table {
        title: format!("The verdict rules on their own model: how often each verdict comes out ({draws} draws a row)"),
        notes: vec![
            "truth: 0 = the paper's value (a claim of no effect: zero; in words: zero); 1, 2 = that many margins short of it (no effect, in words: above zero)"
                .into(),
            "v3 may call a claim reproduced at 1 margin away at most 5 % of the time (in words: at 0)".into(),
        ],
        header: ["claim kind", "truth (margins away)", "v2", "v3"].map(String::from).to_vec(),
        rows: rows.iter().map(|r| vec![r.case.to_string(), r.margins_away.to_string(), r.v2.text(), r.v3.text()]).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn v3_calls_a_claim_a_margin_away_reproduced_at_most_five_percent_of_the_time() {
        // 2,000 draws a row: a share's binomial SE at 5 % is 0.49 pp, so 5 % + 3 SE = 6.5 % is
        // the bound a rule at its nominal 5 % passes with all but certainty.
        let rows = simulate(2000, 11);
        for r in &rows {
            let false_case = match r.case {
                c if c.starts_with("positive") => r.margins_away == 0,
                _ => r.margins_away == 1,
            };
            if false_case {
                assert!(
                    r.v3.of(Verdict::Reproduced) <= 0.065,
                    "{}: {}",
                    r.case,
                    r.v3.text()
                );
            }
        }
        // And it is not a rule that never says yes: at the paper's own value a five-seed level
        // and Exp 1's effect are reproduced most of the time.
        let at = |case: &str, k: u32| {
            rows.iter()
                .find(|r| r.case.starts_with(case) && r.margins_away == k)
                .unwrap()
        };
        assert!(
            at("level, five seeds", 0).v3.of(Verdict::Reproduced) > 0.8,
            "{}",
            at("level, five seeds", 0).v3.text()
        );
        assert!(
            at("effect, five seeds", 0).v3.of(Verdict::Reproduced) > 0.8,
            "{}",
            at("effect, five seeds", 0).v3.text()
        );
        // Two margins away, the five-seed level is told weaker, not waved through.
        assert!(at("level, five seeds", 2).v3.of(Verdict::Weaker) > 0.8);
    }
}
