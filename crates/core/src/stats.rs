//! The statistics the experiments report: mean, sample standard deviation, Welch's t-test, t-based
//! 95% intervals for means and Wilson intervals for success counts. Distributions come from `statrs`.

use statrs::distribution::{ContinuousCDF, Normal, StudentsT};

use crate::error::CoreError;

/// Arithmetic mean. Errors on an empty slice.
pub fn mean(xs: &[f64]) -> Result<f64, CoreError> {
    if xs.is_empty() {
        return Err(CoreError::TooFewValues {
            what: "mean",
            needed: 1,
            got: 0,
        });
    }
    Ok(xs.iter().sum::<f64>() / xs.len() as f64)
}

/// Sample standard deviation (denominator n − 1). A single value has std 0 (reported as "± 0.0",
/// as the paper does for its one-seed tables).
pub fn sample_std(xs: &[f64]) -> Result<f64, CoreError> {
    let m = mean(xs)?;
    if xs.len() == 1 {
        return Ok(0.0);
    }
    let ss: f64 = xs.iter().map(|x| (x - m).powi(2)).sum();
    Ok((ss / (xs.len() - 1) as f64).sqrt())
}

/// The result of Welch's unequal-variance t-test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Welch {
    /// The t statistic (mean(a) − mean(b)) / SE.
    pub t: f64,
    /// Welch–Satterthwaite degrees of freedom.
    pub df: f64,
    /// Two-sided p-value.
    pub p: f64,
}

/// Welch's t-test of `a` against `b`, two-sided. Needs two values on each side. When both samples
/// have zero variance the test is degenerate: p = 1 for equal means, 0 otherwise (t = ±∞).
pub fn welch_t_test(a: &[f64], b: &[f64]) -> Result<Welch, CoreError> {
    for s in [a, b] {
        if s.len() < 2 {
            return Err(CoreError::TooFewValues {
                what: "Welch's t-test",
                needed: 2,
                got: s.len(),
            });
        }
    }
    let (ma, mb) = (mean(a)?, mean(b)?);
    let (va, vb) = (sample_std(a)?.powi(2), sample_std(b)?.powi(2));
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let se2 = va / na + vb / nb;
    if se2 == 0.0 {
        let equal = ma == mb;
        let t = if equal {
            0.0
        } else {
            (ma - mb).signum() * f64::INFINITY
        };
        return Ok(Welch {
            t,
            df: na + nb - 2.0,
            p: if equal { 1.0 } else { 0.0 },
        });
    }
    let t = (ma - mb) / se2.sqrt();
    let df = se2 * se2 / ((va / na).powi(2) / (na - 1.0) + (vb / nb).powi(2) / (nb - 1.0));
    let dist = StudentsT::new(0.0, 1.0, df).expect("df > 0");
    let p = 2.0 * (1.0 - dist.cdf(t.abs()));
    Ok(Welch {
        t,
        df,
        p: p.clamp(0.0, 1.0),
    })
}

/// A t-based 95% interval for the mean: `mean ± t_{0.975, n−1}·s/√n`. A single value gives a
/// zero-width interval at that value.
pub fn mean_ci95(xs: &[f64]) -> Result<(f64, f64), CoreError> {
    let m = mean(xs)?;
    if xs.len() == 1 {
        return Ok((m, m));
    }
    let n = xs.len() as f64;
    let t = StudentsT::new(0.0, 1.0, n - 1.0)
        .expect("n > 1")
        .inverse_cdf(0.975);
    let half = t * sample_std(xs)? / n.sqrt();
    Ok((m - half, m + half))
}

/// The Wilson score 95% interval for `successes` out of `n` trials, as proportions in [0, 1].
pub fn wilson_ci95(successes: u64, n: u64) -> Result<(f64, f64), CoreError> {
    wilson_ci(successes, n, 0.95)
}

/// The Wilson score interval at confidence `level` (0.95, 0.90, …) for `successes` out of `n`.
pub fn wilson_ci(successes: u64, n: u64, level: f64) -> Result<(f64, f64), CoreError> {
    if n == 0 {
        return Err(CoreError::TooFewValues {
            what: "Wilson interval",
            needed: 1,
            got: 0,
        });
    }
    let z = t_quantile((1.0 + level) / 2.0, f64::INFINITY);
    let n = n as f64;
    let p = successes.min(n as u64) as f64 / n;
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / (1.0 + z2 / n);
    Ok(((centre - half).max(0.0), (centre + half).min(1.0)))
}

/// The two-sided p of a t statistic `t` with `df` degrees of freedom (the normal's for infinite df).
pub fn t_two_sided_p(t: f64, df: f64) -> f64 {
    let upper = if df.is_infinite() {
        Normal::new(0.0, 1.0).expect("standard normal").cdf(t.abs())
    } else {
        StudentsT::new(0.0, 1.0, df).expect("df > 0").cdf(t.abs())
    };
    (2.0 * (1.0 - upper)).clamp(0.0, 1.0)
}

/// The `q` quantile of Student's t with `df` degrees of freedom (the standard normal's for
/// infinite df).
pub fn t_quantile(q: f64, df: f64) -> f64 {
    if df.is_infinite() {
        return Normal::new(0.0, 1.0)
            .expect("standard normal")
            .inverse_cdf(q);
    }
    StudentsT::new(0.0, 1.0, df).expect("df > 0").inverse_cdf(q)
}

/// The 0.975 quantile of Student's t with `df` degrees of freedom (the normal's for infinite df).
pub fn t975(df: f64) -> f64 {
    if df.is_infinite() {
        return Normal::new(0.0, 1.0)
            .expect("standard normal")
            .inverse_cdf(0.975);
    }
    StudentsT::new(0.0, 1.0, df)
        .expect("df > 0")
        .inverse_cdf(0.975)
}

/// A 95% interval for a difference of means from summary statistics: `diff ± t_{0.975, df}·se`
/// with `se = sqrt(sa²/na + sb²/nb)`. `df` is Welch–Satterthwaite's from the samples' own sizes,
/// unless `df_override` gives it (when a standard deviation is a proxy measured elsewhere, its
/// own degrees of freedom apply).
pub fn welch_ci95(
    a: (f64, f64, usize),
    b: (f64, f64, usize),
    df_override: Option<f64>,
) -> Result<(f64, f64), CoreError> {
    let ((ma, sa, na), (mb, sb, nb)) = (a, b);
    if na == 0 || nb == 0 {
        return Err(CoreError::TooFewValues {
            what: "difference of means",
            needed: 1,
            got: na.min(nb),
        });
    }
    let (va, vb) = (sa * sa / na as f64, sb * sb / nb as f64);
    let se = (va + vb).sqrt();
    let diff = ma - mb;
    if se == 0.0 {
        return Ok((diff, diff));
    }
    let df = match df_override {
        Some(df) => df,
        None => {
            if na < 2 || nb < 2 {
                return Err(CoreError::TooFewValues {
                    what: "Welch's interval",
                    needed: 2,
                    got: na.min(nb),
                });
            }
            (va + vb).powi(2) / (va * va / (na - 1) as f64 + vb * vb / (nb - 1) as f64)
        }
    };
    let half = t975(df) * se;
    Ok((diff - half, diff + half))
}

/// One side's part in the standard error of a comparison: the variance of its estimate (the
/// square of its standard error) and the degrees of freedom that variance was measured with
/// (`f64::INFINITY` for one known exactly, or taken from a normal approximation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Component {
    /// The estimate's variance.
    pub variance: f64,
    /// Its degrees of freedom.
    pub df: f64,
}

/// A 95% interval from components of variance, each measured with its own degrees of freedom.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
    /// Welch–Satterthwaite's degrees of freedom of the summed variance.
    pub df: f64,
}

impl Interval {
    /// Half its width: the smallest difference from the estimate it can tell apart.
    pub fn half_width(&self) -> f64 {
        (self.hi - self.lo) / 2.0
    }

    /// Whether `x` lies inside it (ends included).
    pub fn contains(&self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }
}

/// `estimate ± t_{0.975, df}·√(Σ vᵢ)` with Welch–Satterthwaite's `df = (Σ vᵢ)² / Σ (vᵢ² / dfᵢ)`:
/// the interval of a difference whose sides each carry their own sampling variance (ours over
/// seeds, the paper's from its reported SD, a proxy's with the df it was measured with). With
/// two components of `s²/n` and `n − 1` df each this is Welch's interval. A total variance of 0
/// gives the point itself (df ∞).
pub fn satterthwaite_ci95(estimate: f64, components: &[Component]) -> Result<Interval, CoreError> {
    satterthwaite_ci(estimate, components, 0.95)
}

/// [`satterthwaite_ci95`] at confidence `level` (0.90 for the two one-sided tests of an
/// equivalence at 5 % each).
pub fn satterthwaite_ci(
    estimate: f64,
    components: &[Component],
    level: f64,
) -> Result<Interval, CoreError> {
    if components.is_empty() {
        return Err(CoreError::TooFewValues {
            what: "an interval's variance components",
            needed: 1,
            got: 0,
        });
    }
    if let Some(c) = components
        .iter()
        .find(|c| !(c.variance.is_finite() && c.variance >= 0.0 && c.df > 0.0))
    {
        return Err(CoreError::BadValue {
            experiment: "statistics".into(),
            model_key: "-".into(),
            what: "variance component",
            value: c.variance,
            why: "must be a finite variance >= 0 with df > 0",
        });
    }
    let v: f64 = components.iter().map(|c| c.variance).sum();
    if v == 0.0 {
        return Ok(Interval {
            lo: estimate,
            hi: estimate,
            df: f64::INFINITY,
        });
    }
    let denominator: f64 = components
        .iter()
        .filter(|c| c.df.is_finite())
        .map(|c| c.variance * c.variance / c.df)
        .sum();
    let df = if denominator == 0.0 {
        f64::INFINITY
    } else {
        v * v / denominator
    };
    let half = t_quantile((1.0 + level) / 2.0, df) * v.sqrt();
    Ok(Interval {
        lo: estimate - half,
        hi: estimate + half,
        df,
    })
}

/// Newcombe's hybrid score 95% interval (his method 10) for the difference of two proportions
/// `s1/n1 − s2/n2`, from the two Wilson intervals.
pub fn newcombe_ci95(s1: u64, n1: u64, s2: u64, n2: u64) -> Result<(f64, f64), CoreError> {
    newcombe_ci(s1, n1, s2, n2, 0.95)
}

/// [`newcombe_ci95`] at confidence `level`.
pub fn newcombe_ci(
    s1: u64,
    n1: u64,
    s2: u64,
    n2: u64,
    level: f64,
) -> Result<(f64, f64), CoreError> {
    let (l1, u1) = wilson_ci(s1, n1, level)?;
    let (l2, u2) = wilson_ci(s2, n2, level)?;
    let (p1, p2) = (s1 as f64 / n1 as f64, s2 as f64 / n2 as f64);
    let d = p1 - p2;
    let lo = d - ((p1 - l1).powi(2) + (u2 - p2).powi(2)).sqrt();
    let hi = d + ((u1 - p1).powi(2) + (p2 - l2).powi(2)).sqrt();
    Ok((lo, hi))
}

/// Paired binary outcomes: how many pairs of trials succeeded on both arms, on the first only, on
/// the second only, on neither (two seams on the same perturbed point, say).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct PairCounts {
    /// Both succeeded.
    pub both: u64,
    /// The first succeeded, the second failed.
    pub first_only: u64,
    /// The second succeeded, the first failed.
    pub second_only: u64,
    /// Both failed.
    pub neither: u64,
}

impl PairCounts {
    /// Pairs.
    pub fn n(&self) -> u64 {
        self.both + self.first_only + self.second_only + self.neither
    }

    /// The sum of two tables (pairs pooled over cells).
    pub fn plus(self, o: PairCounts) -> PairCounts {
        PairCounts {
            both: self.both + o.both,
            first_only: self.first_only + o.first_only,
            second_only: self.second_only + o.second_only,
            neither: self.neither + o.neither,
        }
    }
}

/// Newcombe's interval for the difference of two paired proportions, second − first (his 1998
/// method 10: the two margins' Wilson intervals combined with the pairs' correlation φ, corrected
/// towards 0 by n/2 when positive), at confidence `level`, as proportions.
pub fn newcombe_paired_ci(p: PairCounts, level: f64) -> Result<(f64, f64), CoreError> {
    let n = p.n();
    if n == 0 {
        return Err(CoreError::TooFewValues {
            what: "paired Newcombe interval",
            needed: 1,
            got: 0,
        });
    }
    let (a, b, c, d) = (
        p.both as f64,
        p.first_only as f64,
        p.second_only as f64,
        p.neither as f64,
    );
    let nf = n as f64;
    // Second arm: a + c successes; first arm: a + b.
    let (s2, s1) = (p.both + p.second_only, p.both + p.first_only);
    let (l2, u2) = wilson_ci(s2, n, level)?;
    let (l1, u1) = wilson_ci(s1, n, level)?;
    let (p2, p1) = (s2 as f64 / nf, s1 as f64 / nf);
    let theta = p2 - p1;
    let denominator = ((a + b) * (c + d) * (a + c) * (b + d)).sqrt();
    let num = a * d - b * c;
    let phi = if denominator == 0.0 {
        0.0
    } else if num > 0.0 {
        (num - nf / 2.0).max(0.0) / denominator
    } else {
        num / denominator
    };
    let lo = theta
        - ((p2 - l2).powi(2) - 2.0 * phi * (p2 - l2) * (u1 - p1) + (u1 - p1).powi(2))
            .max(0.0)
            .sqrt();
    let hi = theta
        + ((u2 - p2).powi(2) - 2.0 * phi * (u2 - p2) * (p1 - l1) + (p1 - l1).powi(2))
            .max(0.0)
            .sqrt();
    Ok((lo.max(-1.0), hi.min(1.0)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paired_interval_is_the_unpaired_one_without_correlation_and_narrower_with_it() {
        // ad = bc: φ = 0, and method 10 is the unpaired hybrid score interval of the margins.
        let t = PairCounts {
            both: 10,
            first_only: 10,
            second_only: 10,
            neither: 10,
        };
        let (lo, hi) = newcombe_paired_ci(t, 0.95).unwrap();
        let (ulo, uhi) = newcombe_ci95(20, 40, 20, 40).unwrap();
        assert!(
            (lo - ulo).abs() < 1e-12 && (hi - uhi).abs() < 1e-12,
            "{lo} {hi} vs {ulo} {uhi}"
        );
        // The same margins (27 and 21 of 40 successes) with the pairs strongly agreeing: narrower.
        let agreeing = PairCounts {
            both: 20,
            first_only: 1,
            second_only: 7,
            neither: 12,
        };
        let (plo, phi) = newcombe_paired_ci(agreeing, 0.95).unwrap();
        let (qlo, qhi) = newcombe_ci95(27, 40, 21, 40).unwrap();
        assert!(
            (plo + phi - (qlo + qhi)).abs() < 0.05 && phi - plo < 0.7 * (qhi - qlo),
            "paired {plo} {phi}, unpaired {qlo} {qhi}"
        );
        assert!(
            plo > 0.0 && qlo < 0.0,
            "the pairing decides what the margins alone cannot"
        );
        // Golden: the same table through a second implementation of method 10 (Python, by hand).
        assert!(
            (plo - 0.010307).abs() < 1e-6 && (phi - 0.279303).abs() < 1e-6,
            "{plo} {phi}"
        );
        // At 90 % it is narrower than at 95 %, around the same estimate.
        let (nlo, nhi) = newcombe_paired_ci(agreeing, 0.90).unwrap();
        assert!(nlo > plo && nhi < phi);
        // Every pair agreeing: a zero difference, an interval around it.
        let (zlo, zhi) = newcombe_paired_ci(
            PairCounts {
                both: 25,
                first_only: 0,
                second_only: 0,
                neither: 15,
            },
            0.95,
        )
        .unwrap();
        assert!(zlo < 0.0 && zhi > 0.0 && zhi - zlo < 0.2, "{zlo} {zhi}");
        assert!(newcombe_paired_ci(PairCounts::default(), 0.95).is_err());
        // The level-generic quantiles: 1.645 at 90 % (normal), 2.132 for t with 4 df.
        assert!(
            (t_quantile(0.95, f64::INFINITY) - 1.644854).abs() < 1e-5
                && (t_quantile(0.95, 4.0) - 2.131847).abs() < 1e-5
        );
    }

    #[test]
    fn interval_goldens() {
        // Newcombe (1998), Statistics in Medicine 17:873, Table II, example (a): 56/70 vs 48/80,
        // method 10: 0.0524 to 0.3339.
        let (lo, hi) = newcombe_ci95(56, 70, 48, 80).unwrap();
        assert!(
            (lo - 0.0524).abs() < 5e-5 && (hi - 0.3339).abs() < 5e-5,
            "{lo} {hi}"
        );
        // Example (c): 5/56 vs 0/29 → −0.0381 to 0.1926.
        let (lo, hi) = newcombe_ci95(5, 56, 0, 29).unwrap();
        assert!(
            (lo + 0.0381).abs() < 5e-5 && (hi - 0.1926).abs() < 5e-5,
            "{lo} {hi}"
        );
        // t quantiles: 2.776 at 4 df, 12.706 at 1, 1.960 at infinity.
        assert!(
            (t975(4.0) - 2.7764).abs() < 1e-4
                && (t975(1.0) - 12.7062).abs() < 1e-4
                && (t975(f64::INFINITY) - 1.95996).abs() < 1e-4
        );
        // Welch's interval agrees with its test: p < 0.05 exactly when the interval excludes 0.
        let (a, b) = ([1.0, 2.0, 3.0, 4.0], [2.5, 3.5, 4.5, 5.0]);
        let s = |x: &[f64]| (mean(x).unwrap(), sample_std(x).unwrap(), x.len());
        let (lo, hi) = welch_ci95(s(&a), s(&b), None).unwrap();
        let w = welch_t_test(&a, &b).unwrap();
        assert_eq!(w.p < 0.05, hi < 0.0 || lo > 0.0, "{lo} {hi} p={}", w.p);
        let half = t975(w.df) * (s(&a).1.powi(2) / 4.0 + s(&b).1.powi(2) / 4.0).sqrt();
        assert!(((hi - lo) / 2.0 - half).abs() < 1e-12);
        assert!(welch_ci95((1.0, 0.0, 1), (0.0, 0.0, 1), None).unwrap() == (1.0, 1.0));
        assert!(
            welch_ci95((1.0, 2.0, 1), (0.0, 2.0, 1), None).is_err(),
            "n = 1 needs a proxy's df"
        );
        let (lo, hi) = welch_ci95((1.0, 2.0, 1), (0.0, 2.0, 1), Some(8.0)).unwrap();
        assert!(
            (hi - 1.0 - t975(8.0) * 8f64.sqrt()).abs() < 1e-12
                && (1.0 - lo - (hi - 1.0)).abs() < 1e-12
        );
    }

    #[test]
    fn satterthwaite_goldens() {
        // From tests/golden/welch_components.py (Student's t by the incomplete beta function,
        // the quantile by bisection; no scipy): three cases, to 1e-9.
        let c = |variance: f64, df: f64| Component { variance, df };
        let cases = [
            // Exp 1's conservation level: ours 5 seeds at sd 0.28 against the paper's 77.4 ± 1.0, n = 5.
            (
                -0.94,
                vec![c(0.28f64.powi(2) / 5.0, 4.0), c(1.0 / 5.0, 4.0)],
                (-2.163665682978057, 0.2836656829780573, 4.6233684285518),
            ),
            // One seed on each side: our proxy sd 0.47 (8 df), the paper's Table 2 sd 1.1 (4 df).
            (
                2.5,
                vec![c(0.47f64.powi(2), 8.0), c(1.1f64.powi(2), 4.0)],
                (-0.4924192365929132, 5.492419236592913, 5.502121609596217),
            ),
            // A component known exactly adds variance but no degrees of freedom.
            (
                1.0,
                vec![c(0.5, 3.0), c(0.25, 10.0), c(0.1, f64::INFINITY)],
                (-1.1230466362122735, 3.1230466362122735, 8.065116279069766),
            ),
        ];
        for (estimate, comps, (lo, hi, df)) in cases {
            let i = satterthwaite_ci95(estimate, &comps).unwrap();
            assert!(
                (i.lo - lo).abs() < 1e-9 && (i.hi - hi).abs() < 1e-9 && (i.df - df).abs() < 1e-9,
                "{i:?} vs {lo} {hi} {df}"
            );
        }
        // Two components of s²/n with n − 1 df: exactly Welch's interval.
        let (a, b) = ((3.0, 1.2, 5), (1.0, 0.4, 4));
        let w = welch_ci95(a, b, None).unwrap();
        let s = satterthwaite_ci95(2.0, &[c(1.44 / 5.0, 4.0), c(0.16 / 4.0, 3.0)]).unwrap();
        assert!((s.lo - w.0).abs() < 1e-12 && (s.hi - w.1).abs() < 1e-12);
        assert_eq!(
            satterthwaite_ci95(1.0, &[c(0.0, 4.0)]).unwrap(),
            Interval {
                lo: 1.0,
                hi: 1.0,
                df: f64::INFINITY
            }
        );
        assert!(
            satterthwaite_ci95(1.0, &[]).is_err()
                && satterthwaite_ci95(1.0, &[c(f64::NAN, 4.0)]).is_err()
        );
    }

    #[test]
    fn mean_and_std_golden() {
        let xs = [2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0];
        assert_eq!(mean(&xs).unwrap(), 5.0);
        // Sum of squares 32, n − 1 = 7.
        assert!((sample_std(&xs).unwrap() - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
        assert_eq!(sample_std(&[3.0]).unwrap(), 0.0);
        assert!(mean(&[]).is_err());
    }

    #[test]
    fn welch_golden() {
        // Reference: scipy.stats.ttest_ind([1,2,3,4,5], [2,4,6,8,10], equal_var=False)
        // → t = -1.8973665961010275, df = 5.882352941176471, p = 0.10753119493062728
        let w = welch_t_test(&[1.0, 2.0, 3.0, 4.0, 5.0], &[2.0, 4.0, 6.0, 8.0, 10.0]).unwrap();
        assert!((w.t + 1.897_366_596_101_027_5).abs() < 1e-12);
        assert!((w.df - 5.882_352_941_176_471).abs() < 1e-9);
        assert!((w.p - 0.107_531_194_930_627_28).abs() < 1e-9, "p = {}", w.p);
        let same = welch_t_test(&[1.0, 1.0], &[1.0, 1.0]).unwrap();
        assert_eq!(same.p, 1.0);
        assert!(welch_t_test(&[1.0], &[1.0, 2.0]).is_err());
    }

    #[test]
    fn mean_ci_golden() {
        // Reference: scipy.stats.t.ppf(0.975, 4) = 2.7764451051977934; s = sqrt(2.5), n = 5.
        let (lo, hi) = mean_ci95(&[1.0, 2.0, 3.0, 4.0, 5.0]).unwrap();
        let half = 2.776_445_105_197_793_4 * 2.5f64.sqrt() / 5f64.sqrt();
        assert!((lo - (3.0 - half)).abs() < 1e-9 && (hi - (3.0 + half)).abs() < 1e-9);
    }

    #[test]
    fn wilson_golden() {
        // Reference: statsmodels proportion_confint(82, 90, method='wilson')
        // → (0.8342945337394592, 0.9542695074632055); (0, 10) → (0.0, 0.27753279986288926)
        let (lo, hi) = wilson_ci95(82, 90).unwrap();
        assert!((lo - 0.834_294_533_739_459_2).abs() < 1e-9, "{lo}");
        assert!((hi - 0.954_269_507_463_205_5).abs() < 1e-9, "{hi}");
        let (lo0, hi0) = wilson_ci95(0, 10).unwrap();
        assert!(lo0.abs() < 1e-12, "{lo0}");
        assert!((hi0 - 0.277_532_799_862_889_26).abs() < 1e-9, "{hi0}");
        assert!(wilson_ci95(1, 0).is_err());
    }
}
