//! The claims table: each quantitative claim of the paper's abstract and conclusion, the paper's
//! value, ours, the preset it came from, and a verdict by a stated rule.
//!
//! **Rule.** A *level* (a retained percentage) holds when ours is within the tolerance
//! `max(5 pp, 20% of the paper's value)` of the paper's, is partly borne out within twice that, and
//! does not hold beyond. An *effect* (a signed difference in pp) holds within the same tolerance,
//! partly holds when it has the paper's sign but not its size, and does not hold when its sign is
//! the opposite (for a paper value within ±1 pp of zero, "same sign" means within twice the
//! tolerance). A *test* (a significance level, an invariance, a collapse) holds or does not.
//! A claim whose experiment has no result is *not run*.

use ecnp_core::results::{ExperimentResult, RobotResult};
use ecnp_core::stats::{mean, welch_t_test};

use crate::tables::sigma_key;

/// The verdict of one claim.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Reproduced.
    Holds,
    /// The direction is reproduced, the size is not.
    Partly,
    /// Not reproduced.
    DoesNotHold,
    /// No result to judge.
    NotRun,
}

impl Verdict {
    /// The text shown.
    pub fn label(self) -> &'static str {
        match self {
            Verdict::Holds => "holds",
            Verdict::Partly => "partly",
            Verdict::DoesNotHold => "does not hold",
            Verdict::NotRun => "not run",
        }
    }
}

/// One row of the claims table.
#[derive(Clone, Debug, PartialEq)]
pub struct Claim {
    /// Where in the paper.
    pub source: &'static str,
    /// The claim, in our words.
    pub text: String,
    /// The paper's value.
    pub paper: String,
    /// Ours.
    pub ours: String,
    /// The preset ours came from.
    pub preset: String,
    /// The verdict.
    pub verdict: Verdict,
}

/// Everything the claims are judged on.
#[derive(Default)]
pub struct Evidence<'a> {
    /// Experiment 1.
    pub e1: Option<&'a ExperimentResult>,
    /// Experiment 2.
    pub e2: Option<&'a ExperimentResult>,
    /// Experiment 3.
    pub e3: Option<&'a ExperimentResult>,
    /// Experiment 4.
    pub e4: Option<&'a ExperimentResult>,
    /// Experiment 5.
    pub e5: Option<&'a RobotResult>,
}

fn tol(paper: f64) -> f64 {
    (0.2 * paper.abs()).max(5.0)
}

/// Judge a level.
pub fn level(ours: f64, paper: f64) -> Verdict {
    let d = (ours - paper).abs();
    if d <= tol(paper) {
        Verdict::Holds
    } else if d <= 2.0 * tol(paper) {
        Verdict::Partly
    } else {
        Verdict::DoesNotHold
    }
}

/// Judge an effect.
pub fn effect(ours: f64, paper: f64) -> Verdict {
    let d = (ours - paper).abs();
    if d <= tol(paper) {
        Verdict::Holds
    } else if (paper.abs() <= 1.0 && d <= 2.0 * tol(paper)) || (paper.abs() > 1.0 && ours.signum() == paper.signum()) {
        Verdict::Partly
    } else {
        Verdict::DoesNotHold
    }
}

fn retained(r: &ExperimentResult, f: impl Fn(&ecnp_core::results::ResultRow) -> bool, sigma: f64) -> Vec<f64> {
    r.rows.iter().filter(|x| !x.snr_matched && f(x) && sigma_key(x.sigma) == sigma_key(sigma)).map(|x| x.retained).collect()
}

fn m(v: &[f64]) -> Option<f64> {
    mean(v).ok()
}

struct Builder {
    out: Vec<Claim>,
}

impl Builder {
    fn push(&mut self, source: &'static str, text: &str, paper: String, preset: Option<&str>, judged: Option<(String, Verdict)>) {
        let (ours, verdict) = judged.unwrap_or(("–".into(), Verdict::NotRun));
        self.out.push(Claim { source, text: text.into(), paper, ours, preset: preset.unwrap_or("–").into(), verdict });
    }
}

/// All claims, judged on `ev`.
pub fn claims(ev: &Evidence<'_>) -> Vec<Claim> {
    let mut b = Builder { out: vec![] };
    let e1 = ev.e1;
    let p1 = e1.map(|r| r.preset.as_str());
    let cond = |c: &'static str| move |x: &ecnp_core::results::ResultRow| x.condition == c;
    let lvl = |v: Option<f64>, paper: f64| v.map(|v| (format!("{v:.1}%"), level(v, paper)));
    let eff = |v: Option<f64>, paper: f64| v.map(|v| (format!("{v:+.1} pp"), effect(v, paper)));
    for (c, paper, label) in [("conservation", 77.4, "conservation"), ("baseline", 35.1, "baseline"), ("penalty", 30.9, "energy penalty")] {
        b.push(
            "abstract (1), Table 2",
            &format!("Exp 1: {label} retains this much of its clean accuracy at σ = 0.2 (mean of 5 seeds)"),
            format!("{paper}%"),
            p1,
            e1.and_then(|r| lvl(m(&retained(r, cond(c), 0.2)), paper)),
        );
    }
    let gap1 = |r: &ExperimentResult, a: &'static str, s: f64| Some(m(&retained(r, cond(a), s))? - m(&retained(r, cond("baseline"), s))?);
    b.push("conclusion (1)", "Exp 1: conservation − baseline at σ = 0.2", "+42.3 pp".into(), p1, e1.and_then(|r| eff(gap1(r, "conservation", 0.2), 42.3)));
    b.push(
        "abstract (1)",
        "Exp 1: the conservation–baseline difference at σ = 0.2 is significant, p < 0.001 (Welch, 5 seeds)",
        "p < 0.001".into(),
        p1,
        e1.and_then(|r| {
            let w = welch_t_test(&retained(r, cond("conservation"), 0.2), &retained(r, cond("baseline"), 0.2)).ok()?;
            Some((format!("p = {:.1e}", w.p), if w.p < 1e-3 { Verdict::Holds } else { Verdict::DoesNotHold }))
        }),
    );
    b.push(
        "Table 2 (penalty vs baseline at σ = 0.2); the summary's −5.8% is not in any table",
        "Exp 1: the energy penalty retains less than the baseline",
        "−4.2 pp".into(),
        p1,
        e1.and_then(|r| eff(gap1(r, "penalty", 0.2), -4.2)),
    );
    let e2 = ev.e2;
    let p2 = e2.map(|r| r.preset.as_str());
    let at_depth = |r: &ExperimentResult, c: &'static str, d: usize, s: f64| m(&retained(r, move |x| x.condition == c && x.depth == Some(d), s));
    for d in [2, 5] {
        b.push(
            "abstract (2), conclusion (2)",
            &format!("Exp 2: conservation retains this much at depth {d}, σ = 0.1, noise at every boundary"),
            "93.3%".into(),
            p2,
            e2.and_then(|r| lvl(at_depth(r, "conservation", d, 0.1), 93.3)),
        );
    }
    b.push(
        "abstract (2)",
        "Exp 2: conservation is depth-invariant: retained at σ = 0.1 changes by ≤ 2 pp from depth 2 to 5",
        "93.3 → 93.3 (0.0 pp)".into(),
        p2,
        e2.and_then(|r| {
            let vals: Vec<f64> = (2..=5).filter_map(|d| at_depth(r, "conservation", d, 0.1)).collect();
            let spread = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max) - vals.iter().copied().fold(f64::INFINITY, f64::min);
            (!vals.is_empty()).then(|| (format!("spread {spread:.1} pp over depths 2–5"), if spread <= 2.0 { Verdict::Holds } else { Verdict::DoesNotHold }))
        }),
    );
    b.push(
        "§4.2",
        "Exp 2: the conservation advantage is +31 to +43 pp at every depth and σ ∈ {0.1, 0.2}",
        "+31 … +43 pp".into(),
        p2,
        e2.and_then(|r| {
            let gaps: Vec<f64> =
                (2..=5).flat_map(|d| [0.1, 0.2].map(|s| Some(at_depth(r, "conservation", d, s)? - at_depth(r, "baseline", d, s)?))).flatten().collect();
            let (lo, hi) = (gaps.iter().copied().fold(f64::INFINITY, f64::min), gaps.iter().copied().fold(f64::NEG_INFINITY, f64::max));
            let v = if lo >= 31.0 && hi <= 43.0 {
                Verdict::Holds
            } else if lo > 0.0 {
                Verdict::Partly
            } else {
                Verdict::DoesNotHold
            };
            (!gaps.is_empty()).then(|| (format!("{lo:+.1} … {hi:+.1} pp"), v))
        }),
    );
    let e3 = ev.e3;
    let p3 = e3.map(|r| r.preset.as_str());
    for (noise, paper) in [("systematic_bias", 45.1), ("gaussian", 40.4), ("adversarial", 4.8), ("dropout", -0.3)] {
        b.push(
            "abstract (3), Table 4",
            &format!("Exp 3: conservation advantage on {noise} noise at σ = 0.2, depth 3"),
            format!("{paper:+.1} pp"),
            p3,
            e3.and_then(|r| {
                let c = m(&retained(r, move |x| x.noise == noise && x.condition == "conservation", 0.2))?;
                let bl = m(&retained(r, move |x| x.noise == noise && x.condition == "baseline", 0.2))?;
                eff(Some(c - bl), paper)
            }),
        );
    }
    let e4 = ev.e4;
    let p4 = e4.map(|r| r.preset.as_str());
    let gap4 = |r: &ExperimentResult, norm: &'static str, s: f64| {
        let c = m(&retained(r, move |x| x.condition == "conservation" && x.norm.as_deref() == Some(norm), s))?;
        let bl = m(&retained(r, move |x| x.condition == "baseline" && x.norm.as_deref() == Some(norm), s))?;
        Some(c - bl)
    };
    for (norm, s, paper, label) in [("bn", 0.2, 0.3, "with BN"), ("none", 0.2, 26.2, "without BN"), ("none", 0.5, 58.0, "without BN")] {
        b.push(
            "abstract (4), conclusion (4)",
            &format!("Exp 4: ResNet-18 {label}, conservation − baseline at σ = {s}"),
            format!("{paper:+.1} pp"),
            p4,
            e4.and_then(|r| eff(gap4(r, norm, s), paper)),
        );
    }
    b.push(
        "§5.4",
        "Exp 4: the penalty collapses to chance (accuracy ≤ 15%) at σ ≥ 0.5, with and without BN",
        "≈ 11%".into(),
        p4,
        e4.and_then(|r| {
            let accs: Vec<f64> = r.rows.iter().filter(|x| x.condition == "penalty" && x.sigma >= 0.5).map(|x| x.accuracy).collect();
            let worst = accs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (!accs.is_empty()).then(|| (format!("highest {worst:.1}%"), if worst <= 15.0 { Verdict::Holds } else { Verdict::DoesNotHold }))
        }),
    );
    let e5 = ev.e5;
    let p5 = e5.map(|r| r.preset.as_str());
    let gap5 = |r: &RobotResult, noise: &str| {
        let gaps: Vec<f64> = r
            .cells
            .iter()
            .filter(|c| c.noise == noise && c.seam == "conservation")
            .filter_map(|c| {
                let off = r.cells.iter().find(|o| o.noise == noise && o.seam == "off" && sigma_key(o.sigma) == sigma_key(c.sigma))?;
                Some(100.0 * (c.successes as f64 / c.trials as f64 - off.successes as f64 / off.trials as f64))
            })
            .collect();
        m(&gaps)
    };
    b.push(
        "abstract (5), conclusion (5)",
        "Exp 5: average conservation advantage on depth drift (3 σ, 90 trials each)",
        "+18.9 pp".into(),
        p5,
        e5.and_then(|r| eff(gap5(r, "depth_drift"), 18.9)),
    );
    b.push(
        "abstract (5)",
        "Exp 5: conservation is neutral on isotropic Gaussian noise (average gap within ±5 pp)",
        "+1.9 pp (−4.4, +10.0, 0.0)".into(),
        p5,
        e5.and_then(|r| {
            let g = gap5(r, "gaussian")?;
            Some((format!("{g:+.1} pp"), if g.abs() <= 5.0 { Verdict::Holds } else { Verdict::DoesNotHold }))
        }),
    );
    b.out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn verdict_rule() {
        assert_eq!(level(80.0, 77.4), Verdict::Holds);
        assert_eq!(level(95.0, 77.4), Verdict::Partly); // 17.6 > 15.48, ≤ 30.96
        assert_eq!(level(40.0, 77.4), Verdict::DoesNotHold);
        assert_eq!(effect(20.0, 42.3), Verdict::Partly);
        assert_eq!(effect(-3.0, 42.3), Verdict::DoesNotHold);
        assert_eq!(effect(2.5, -0.3), Verdict::Holds); // within 5 pp
        assert_eq!(effect(-12.0, 0.3), Verdict::DoesNotHold);
        assert_eq!(claims(&Evidence::default()).iter().filter(|c| c.verdict != Verdict::NotRun).count(), 0);
    }
}
