//! Both sides of a claim from the results: our estimate with its 95% interval (over seeds, over
//! bias draws, Exp 1's seed SD as a one-seed proxy, Newcombe's interval for the robot) and the
//! paper's value with its spread (its Table 2 ± as a sample SD, or a stated proxy).

use std::collections::BTreeMap;

use ecnp_core::results::{ExperimentResult, PaperPoint, ResultRow, RobotPaperPoint, RobotResult};
use ecnp_core::stats::{
    Component, Interval, PairCounts, mean, newcombe_ci, newcombe_paired_ci, sample_std,
    welch_t_test,
};
use serde::Deserialize;

use super::spec::*;
use super::verdict::*;
use crate::tables::sigma_key;

pub(crate) fn quantity(q: Quantity, r: &ResultRow) -> f64 {
    match (q, r.draws) {
        // A cell measured over several draws is judged on their mean (draw 0 alone is one draw).
        (Quantity::Retained, Some(d)) => d.mean,
        (Quantity::Retained, None) => r.retained,
        (Quantity::Accuracy, _) => r.accuracy,
    }
}

/// What the rows `sel` selects hold: the mean per seed (several rows per seed only where a grid
/// repeats a cell), their mean clean accuracy, and, for cells measured over several draws, the
/// draws' mean SD and count.
pub(crate) struct Selected {
    pub(crate) per_seed: Vec<f64>,
    pub(crate) clean: Option<f64>,
    pub(crate) draws: Option<(f64, usize)>,
    /// Every selected cell with noise sits at a bound (retained exactly 0 % or 100 %).
    pub(crate) at_bound: bool,
}

pub(crate) fn select(r: &ExperimentResult, sel: &Selector, q: Quantity) -> Selected {
    let mut by_seed: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    let (mut clean, mut draw_sd, mut draw_n) = (vec![], vec![], usize::MAX);
    let mut at_bound = sel.sigma > 0.0;
    let rows = if sel.budget.is_signal() {
        &r.rows
    } else {
        &r.like_for_like
    };
    for row in rows.iter().filter(|x| sel.row(x)) {
        at_bound &= row.retained == 0.0 || row.retained == 100.0;
        by_seed.entry(row.seed).or_default().push(quantity(q, row));
        clean.push(row.clean_accuracy);
        if let Some(d) = row.draws {
            draw_sd.push(d.sd);
            draw_n = draw_n.min(d.count);
        }
    }
    let draws = mean(&draw_sd).ok().map(|sd| (sd, draw_n));
    let per_seed: Vec<f64> = by_seed
        .values()
        .map(|v| v.iter().sum::<f64>() / v.len() as f64)
        .collect();
    let at_bound = at_bound && !per_seed.is_empty();
    Selected {
        per_seed,
        clean: mean(&clean).ok(),
        draws,
        at_bound,
    }
}

/// How close to 0 % or 100 % retained every cell of a proxy must lie for its spread to count as
/// the bound's, not the seeds' (pp): a floor compresses a spread, so a proxy measured there is no
/// spread (Exp 7 at quick, PGD at σ = 0.2: 15 models within 0.08 % of 0 gave a one-seed claim an
/// interval ±0.1 pp wide).
const PROXY_AT_BOUND: f64 = 1.0;

/// A proxy experiment's seed standard deviation at σ (and `noise`, where given), pooled over its
/// conditions, and its degrees of freedom (Exp 1's unless a claim names another). A proxy whose
/// every cell lies within [`PROXY_AT_BOUND`] of a bound gives a spread of 0 (then the claim is
/// saturated, not judged).
pub(crate) fn seed_proxy(
    e1: Option<&ExperimentResult>,
    at: &Selector,
    noise: Option<&String>,
    q: Quantity,
) -> Option<(f64, f64)> {
    let e1 = e1?;
    let conditions: std::collections::BTreeSet<&str> =
        e1.rows.iter().map(|r| r.condition.name()).collect();
    let (mut ss, mut df, mut at_bound) = (0.0, 0.0, true);
    for c in conditions {
        // The same σ mode and budget as the claim's cell: a like-for-like cell's spread is its own.
        let sel = Selector {
            condition: c.into(),
            depth: None,
            norm: None,
            noise: noise.cloned(),
            width: None,
            ..at.clone()
        };
        let v = select(e1, &sel, q).per_seed;
        if v.len() >= 2 {
            ss += sample_std(&v).ok()?.powi(2) * (v.len() - 1) as f64;
            df += (v.len() - 1) as f64;
            at_bound &= v
                .iter()
                .all(|x| *x <= PROXY_AT_BOUND || *x >= 100.0 - PROXY_AT_BOUND);
        }
    }
    (df > 0.0).then(|| (if at_bound { 0.0 } else { (ss / df).sqrt() }, df))
}

/// Our side of a vision claim: a level over seeds or a difference of two conditions, its variance
/// from the seeds (Exp 1's pooled seed SD at the same σ where a side has one seed), plus, for cells
/// measured over several bias draws with one seed, the draws' own spread of their mean.
pub(crate) fn vision_estimate(
    c: &ClaimSpec,
    r: &ExperimentResult,
    e1: Option<&ExperimentResult>,
) -> Option<Estimate> {
    let a = c.a.as_ref()?;
    let sa = select(r, a, c.quantity);
    let ma = mean(&sa.per_seed).ok()?;
    let sb = match &c.b {
        Some(b) => {
            let s = select(r, b, c.quantity);
            if s.per_seed.is_empty() {
                return None;
            }
            Some(s)
        }
        None => None,
    };
    let clean_accuracy = match (sa.clean, sb.as_ref().and_then(|s| s.clean)) {
        (Some(x), Some(y)) => Some((x + y) / 2.0),
        (x, y) => x.or(y),
    };
    let n = sa
        .per_seed
        .len()
        .min(sb.as_ref().map_or(usize::MAX, |s| s.per_seed.len()));
    let mut components = vec![];
    let mut how = vec![];
    let value = match &sb {
        None => ma,
        Some(s) => ma - mean(&s.per_seed).ok()?,
    };
    let saturated_cells = sa.at_bound && sb.as_ref().is_none_or(|s| s.at_bound);
    let df_per = if sb.is_some() {
        DfRule::Difference
    } else {
        DfRule::Level
    };
    let (replicates, p, proxy_zero) = if n >= 2 {
        let mut add = |v: &[f64]| {
            components.push(Component {
                variance: sample_std(v).unwrap_or(0.0).powi(2) / v.len() as f64,
                df: (v.len() - 1) as f64,
            })
        };
        add(&sa.per_seed);
        if let Some(s) = &sb {
            add(&s.per_seed);
        }
        how.push(match &sb {
            None => format!("t over n = {n} seeds"),
            Some(s) => format!(
                "Welch over n = {} and {} seeds",
                sa.per_seed.len(),
                s.per_seed.len()
            ),
        });
        let per_one = sample_std(&sa.per_seed).unwrap_or(0.0).powi(2)
            + sb.as_ref()
                .map_or(0.0, |s| sample_std(&s.per_seed).unwrap_or(0.0).powi(2));
        let p = sb
            .as_ref()
            .and_then(|s| welch_t_test(&sa.per_seed, &s.per_seed).ok())
            .map(|w| w.p);
        (
            Some(Replicates {
                per_one,
                now: n as u64,
                df_per,
                unit: "seeds",
            }),
            p,
            false,
        )
    } else {
        // Exp 1 holds one noise kind, so its proxy ignores the claim's; another proxy is taken
        // at the claim's own noise.
        let noise = c.proxy.as_ref().and(a.noise.as_ref());
        let Some((sd, df)) = seed_proxy(e1, a, noise, c.quantity) else {
            let why = match (e1, c.proxy.as_deref()) {
                (None, Some(p)) => format!("{p} not run"),
                (None, None) => "Exp 1 not run".into(),
                (Some(_), p) => format!(
                    "{} has no cells at this σ mode and budget",
                    p.unwrap_or("Exp 1")
                ),
            };
            let ours = Side {
                value,
                components: vec![],
                how: format!("n = 1 seed, no proxy ({why})"),
                reported_sd: None,
            };
            return Some(Estimate {
                ours,
                interval: None,
                interval90: None,
                clean_accuracy,
                replicates: None,
                p: None,
                saturated: saturated_cells,
            });
        };
        // A difference of two one-seed cells carries the seed variance twice, measured once.
        let sides = if sb.is_some() { 2.0 } else { 1.0 };
        components.push(Component {
            variance: sides * sd * sd,
            df,
        });
        how.push(match (&c.proxy, noise) {
            (Some(p), Some(k)) => format!(
                "n = 1 seed; {p}'s seed sd at σ = {} for {k} ({sd:.2}, {df} df) as proxy",
                a.sigma
            ),
            (Some(p), None) => format!(
                "n = 1 seed; {p}'s seed sd at σ = {} ({sd:.2}, {df} df) as proxy",
                a.sigma
            ),
            _ => format!(
                "n = 1 seed; Exp 1's seed sd at σ = {} ({sd:.2}, {df} df) as proxy",
                a.sigma
            ),
        });
        for s in std::iter::once(&sa).chain(sb.as_ref()) {
            if let Some((dsd, k)) = s.draws {
                components.push(Component {
                    variance: dsd * dsd / k as f64,
                    df: (k - 1) as f64,
                });
            }
        }
        if let Some((dsd, k)) = sa.draws {
            how.push(format!("the mean over {k} bias draws (their sd {dsd:.1})"));
        }
        (
            Some(Replicates {
                per_one: sides * sd * sd,
                now: 1,
                df_per,
                unit: "seeds",
            }),
            None,
            sd == 0.0,
        )
    };
    let ours = Side {
        value,
        components,
        how: how.join("; "),
        reported_sd: None,
    };
    Some(Estimate {
        interval: ours.interval(),
        interval90: None,
        ours,
        clean_accuracy,
        replicates,
        p,
        saturated: saturated_cells || proxy_zero,
    })
}

/// The `seam` cells' (a conservation seam under one calibration, `conservation` by default) and
/// off's successes and trials of a noise kind, pooled over its σ levels.
pub(crate) fn robot_counts<'a>(
    cells: impl Iterator<Item = (&'a str, &'a str, u64, u64)>,
    noise: &str,
    seam: &str,
) -> Option<((u64, u64), (u64, u64))> {
    let (mut con, mut off) = ((0, 0), (0, 0));
    for (_, this, s, t) in cells.filter(|c| c.0 == noise) {
        let side = match this {
            "off" => &mut off,
            x if x == seam => &mut con,
            _ => continue,
        };
        side.0 += s;
        side.1 += t;
    }
    (con.1 > 0 && off.1 > 0).then_some((con, off))
}

/// The binomial variance (pp²) of a difference of two success rates, normal approximation.
pub(crate) fn rate_difference_variance((sc, nc): (u64, u64), (so, no): (u64, u64)) -> f64 {
    let v = |s: u64, n: u64| {
        let p = s as f64 / n as f64;
        p * (1.0 - p) / n as f64
    };
    1e4 * (v(sc, nc) + v(so, no))
}

pub(crate) fn robot_estimate(c: &ClaimSpec, r: &RobotResult) -> Option<Estimate> {
    let noise = c.noise.as_deref()?;
    // A paired design (the result keeps its pairs): the claim's seam − off over the pairs, Newcombe's
    // interval for paired proportions, trials pooled over the σ levels.
    let seam = c.seam.as_deref().unwrap_or("conservation");
    let pairs: Vec<PairCounts> = r
        .pairs
        .iter()
        .filter(|p| p.noise == noise && p.first == "off" && p.second == seam)
        .map(|p| p.counts)
        .collect();
    if !pairs.is_empty() {
        let t = pairs.iter().fold(PairCounts::default(), |a, b| a.plus(*b));
        let n = t.n();
        if n == 0 {
            return None;
        }
        let nf = n as f64;
        let theta = (t.second_only as f64 - t.first_only as f64) / nf;
        let (lo95, hi95) = newcombe_paired_ci(t, 0.95).ok()?;
        let (lo90, hi90) = newcombe_paired_ci(t, 0.90).ok()?;
        // Per pair, the variance of the difference of two outcomes: discordance minus θ².
        let per_one = 1e4 * ((t.first_only + t.second_only) as f64 / nf - theta * theta).max(0.0);
        let ours = Side {
            value: 100.0 * theta,
            components: vec![Component {
                variance: per_one / nf,
                df: f64::INFINITY,
            }],
            how: format!(
                "paired Newcombe, {n} pairs over the σ levels ({} both verified, {} off only, {} conservation only, {} neither)",
                t.both, t.first_only, t.second_only, t.neither
            ),
            reported_sd: None,
        };
        let i95 = Interval {
            lo: 100.0 * lo95,
            hi: 100.0 * hi95,
            df: f64::INFINITY,
        };
        let i90 = Interval {
            lo: 100.0 * lo90,
            hi: 100.0 * hi90,
            df: f64::INFINITY,
        };
        return Some(Estimate {
            ours,
            interval: Some(i95),
            interval90: Some(i90),
            clean_accuracy: None,
            replicates: Some(Replicates {
                per_one,
                now: n,
                df_per: DfRule::Infinite,
                unit: "trial pairs",
            }),
            p: None,
            saturated: false,
        });
    }
    let ((sc, nc), (so, no)) = robot_counts(
        r.cells
            .iter()
            .map(|x| (x.noise.as_str(), x.seam.as_str(), x.successes, x.trials)),
        noise,
        seam,
    )?;
    let value = 100.0 * (sc as f64 / nc as f64 - so as f64 / no as f64);
    let (lo, hi) = newcombe_ci(sc, nc, so, no, 0.95).ok()?;
    let (lo90, hi90) = newcombe_ci(sc, nc, so, no, 0.90).ok()?;
    let variance = rate_difference_variance((sc, nc), (so, no));
    let ours = Side {
        value,
        components: vec![Component {
            variance,
            df: f64::INFINITY,
        }],
        how: format!("Newcombe, {sc}/{nc} vs {so}/{no} trials over the σ levels"),
        reported_sd: None,
    };
    Some(Estimate {
        ours,
        interval: Some(Interval {
            lo: 100.0 * lo,
            hi: 100.0 * hi,
            df: f64::INFINITY,
        }),
        interval90: Some(Interval {
            lo: 100.0 * lo90,
            hi: 100.0 * hi90,
            df: f64::INFINITY,
        }),
        clean_accuracy: None,
        replicates: Some(Replicates {
            per_one: variance * nc.min(no) as f64,
            now: nc.min(no),
            df_per: DfRule::Infinite,
            unit: "trials a seam",
        }),
        p: None,
        saturated: false,
    })
}

/// Table 2's SD (the paper's own seed spread over 5 seeds) at a selector's σ and condition, the
/// stand-in for the spread of a number the paper reports from one seed.
pub(crate) fn table2_sd(sel: &Selector, exp1_points: &[PaperPoint]) -> Option<f64> {
    exp1_points
        .iter()
        .find(|p| p.condition == sel.condition && sigma_key(p.sigma) == sigma_key(sel.sigma))
        .and_then(|p| p.std)
}

/// The paper's side of a claim: its value from its experiment's points (or the claim's stated
/// value), and its spread: Table 2's ± over 5 seeds read as a sample SD where the paper reports
/// one (Exp 1); where it reports one seed, Table 2's SD at the same σ and condition as the seed
/// spread of that one number; for a cell our draws measured, our draw SD as the spread of the
/// paper's one draw; otherwise taken as exact.
pub(crate) fn paper_side(
    c: &ClaimSpec,
    points: &[PaperPoint],
    robot: &[RobotPaperPoint],
    drawn: &[(f64, usize)],
) -> Option<Side> {
    let exp1 = registry_points("exp1").0;
    let mut components = vec![];
    let mut how = vec![];
    let mut reported = vec![];
    let mut spread = |sel: &Selector, point: Option<&PaperPoint>| match point.and_then(|p| p.std) {
        Some(sd) => {
            reported.push(sd);
            components.push(Component {
                variance: sd * sd / 5.0,
                df: 4.0,
            });
            how.push(format!("±{sd:.1} over 5 seeds (sample SD)"));
        }
        None => match table2_sd(sel, &exp1) {
            Some(sd) if c.quantity == Quantity::Retained => {
                components.push(Component {
                    variance: sd * sd,
                    df: 4.0,
                });
                how.push(format!(
                    "one seed; Table 2's sd at σ = {} for {} ({sd:.1}) as proxy",
                    sel.sigma, sel.condition
                ));
            }
            _ => how.push("taken as exact (no spread to be had)".into()),
        },
    };
    let value = match c.measure {
        Measure::Level => {
            let a = c.a.as_ref()?;
            let p = a.point(points);
            let value = c.paper.or(p.map(|p| p.retained))?;
            spread(a, if c.paper.is_some() { None } else { p });
            value
        }
        Measure::Difference => {
            let (a, b) = (c.a.as_ref()?, c.b.as_ref()?);
            let (pa, pb) = (a.point(points), b.point(points));
            let value = c
                .paper
                .or(pa.zip(pb).map(|(x, y)| x.retained - y.retained))?;
            spread(a, pa);
            spread(b, pb);
            value
        }
        Measure::Robot => {
            // The paper has one conservation seam (its E0 at its one cube).
            let (con, off) = robot_counts(
                robot
                    .iter()
                    .map(|x| (x.noise.as_str(), x.seam.as_str(), x.successes, x.trials)),
                c.noise.as_deref()?,
                "conservation",
            )?;
            components.push(Component {
                variance: rate_difference_variance(con, off),
                df: f64::INFINITY,
            });
            how.push(format!(
                "binomial, {}/{} vs {}/{} trials",
                con.0, con.1, off.0, off.1
            ));
            c.paper
                .unwrap_or(100.0 * (con.0 as f64 / con.1 as f64 - off.0 as f64 / off.1 as f64))
        }
    };
    // Each cell the paper measured with one bias draw carries that cell's own draw SD (ours over
    // our draws of the same cell).
    for &(sd, k) in drawn {
        components.push(Component {
            variance: sd * sd,
            df: (k - 1) as f64,
        });
        how.push(format!(
            "one bias draw: our {k} draws' sd ({sd:.1}) as its spread"
        ));
    }
    // A difference's printed ± is the root of its two sides' squared SDs (independent seeds).
    let reported_sd =
        (!reported.is_empty()).then(|| reported.iter().map(|s| s * s).sum::<f64>().sqrt());
    Some(Side {
        value,
        components,
        how: how.join(", "),
        reported_sd,
    })
}

/// The paper's points of a registry experiment, read from its shipped file or from the one its
/// `paper_from` names (for claims whose experiment has no result yet).
pub(crate) fn registry_points(id: &str) -> (Vec<PaperPoint>, Vec<RobotPaperPoint>) {
    #[derive(Deserialize)]
    struct Points<P> {
        #[serde(default = "Vec::new")]
        paper: Vec<P>,
        /// Another experiment whose points these are (a study beside the paper, as exp4_seeds).
        paper_from: Option<String>,
    }
    let Some(text) = ecnp_core::registry::find(id).ok().and_then(|e| e.builtin) else {
        return (vec![], vec![]);
    };
    let vision = toml::from_str::<Points<PaperPoint>>(text).ok();
    if let Some(from) = vision
        .as_ref()
        .and_then(|p| p.paper_from.as_deref())
        .filter(|f| *f != id)
    {
        return registry_points(from);
    }
    let robot = toml::from_str::<Points<RobotPaperPoint>>(text)
        .map(|p| p.paper)
        .unwrap_or_default();
    (vision.map(|p| p.paper).unwrap_or_default(), robot)
}
