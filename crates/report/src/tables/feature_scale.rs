//! The feature-scale account of a ResNet-18 result (a study beside the paper): is a model's
//! robustness to raw σ its signal-to-noise ratio, and nothing else?
//!
//! Noise of raw σ at a boundary whose clean per-dimension RMS is r has the SNR of matched level
//! s = σ / r (an SNR-matched cell scales σ by r at each boundary). If retention depends on that
//! SNR alone, a model's raw-σ retention is read off a matched-SNR curve at σ / r: its own (does
//! raw σ act through the scale only?) or its conservation twin's (is the baseline's deficit its
//! feature scale alone?). Conservation's boundaries carry RMS √ρ0 = 1 by construction, so its raw
//! and matched curves are one. With three boundaries of different RMS, one level stands for the
//! three: σ over their geometric mean (the mean of the log-levels), an approximation that the
//! "own curve" column measures. Across a width ladder, the baseline's RMS trend extrapolated to
//! full width predicts the paper's full-width cell ([`full_width_prediction`]).

use ecnp_core::NoiseKind;
use ecnp_core::arch::Norm;
use ecnp_core::results::{ExperimentResult, ResultRow, RowCondition, RowNoise};
use ecnp_core::stats::t975;

use super::cells::{distinct_sorted, distinct_values, notes};
use crate::table::Table;

/// One model's Gaussian cells at every boundary: its clean RMS there and its two retention curves.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelScale {
    /// The model's key.
    pub model_key: String,
    /// Its condition.
    pub condition: RowCondition,
    /// Its normalisation.
    pub norm: Option<Norm>,
    /// Its width, in a width study's rows.
    pub width: Option<f64>,
    /// Its seed.
    pub seed: u64,
    /// Clean per-dimension RMS at each boundary (the SNR-matched cells' multiplier).
    pub rms: Vec<f64>,
    /// (σ, retained %) at raw σ, σ = 0 first.
    pub raw: Vec<(f64, f64)>,
    /// (matched level, retained %) at SNR-matched σ, 0 first.
    pub matched: Vec<(f64, f64)>,
}

impl ModelScale {
    /// The one RMS that stands for the boundaries: their geometric mean.
    pub fn effective_rms(&self) -> f64 {
        (self.rms.iter().map(|r| r.ln()).sum::<f64>() / self.rms.len() as f64).exp()
    }

    /// Its measured raw-σ retention at `sigma`.
    pub fn raw_at(&self, sigma: f64) -> Option<f64> {
        self.raw.iter().find(|(s, _)| *s == sigma).map(|(_, r)| *r)
    }
}

/// The models of `result` that were evaluated at raw and at matched SNR under Gaussian noise, in
/// row order.
pub fn model_scales(result: &ExperimentResult) -> Vec<ModelScale> {
    let gaussian: Vec<&ResultRow> = result
        .rows
        .iter()
        .filter(|r| r.noise == RowNoise::Noise(NoiseKind::Gaussian))
        .collect();
    let mut out = vec![];
    for key in distinct_values(gaussian.iter().map(|r| r.model_key.clone())) {
        let rows: Vec<&&ResultRow> = gaussian.iter().filter(|r| r.model_key == key).collect();
        let Some(rms) = rows.iter().find_map(|r| r.snr_scale.clone()) else {
            continue;
        };
        if rms.is_empty() || rms.iter().any(|r| !(r.is_finite() && *r > 0.0)) {
            continue;
        }
        let curve = |snr: bool| {
            let mut c: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| r.snr_matched == snr)
                .map(|r| (r.level, r.retained))
                .collect();
            c.sort_by(|a, b| a.0.total_cmp(&b.0));
            c
        };
        let first = rows[0];
        out.push(ModelScale {
            model_key: key,
            condition: first.condition,
            norm: first.norm,
            width: first.width,
            seed: first.seed,
            rms,
            raw: curve(false),
            matched: curve(true),
        });
    }
    out
}

/// A retention curve read at level `s`: linear in s from its first point (σ = 0) to the next,
/// linear in ln s between the measured levels above (retention falls roughly evenly per factor of
/// σ there), and held at its last value beyond the largest level (`held` says so). `None` for a
/// curve of fewer than two points.
pub fn curve_at(curve: &[(f64, f64)], s: f64) -> Option<Reading> {
    let (&(s0, r0), &(s1, r1)) = (curve.first()?, curve.get(1)?);
    let (last_s, last_r) = *curve.last()?;
    if s >= last_s {
        return Some(Reading {
            retained: last_r,
            held: s > last_s,
        });
    }
    if s <= s1 {
        let t = if s1 > s0 {
            ((s - s0) / (s1 - s0)).max(0.0)
        } else {
            1.0
        };
        return Some(Reading {
            retained: r0 + t * (r1 - r0),
            held: false,
        });
    }
    let i = curve.windows(2).position(|w| s >= w[0].0 && s <= w[1].0)?;
    let ((a, ra), (b, rb)) = (curve[i], curve[i + 1]);
    let t = (s.ln() - a.ln()) / (b.ln() - a.ln());
    Some(Reading {
        retained: ra + t * (rb - ra),
        held: false,
    })
}

/// A value read off a curve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading {
    /// Retained %.
    pub retained: f64,
    /// Read beyond the curve's largest level (its last value, held).
    pub held: bool,
}

impl Reading {
    fn text(&self) -> String {
        format!("{:.1}{}", self.retained, if self.held { "*" } else { "" })
    }
}

/// The σ the feature-scale tables read.
pub const SIGMAS: [f64; 2] = [0.2, 0.5];

/// Per model: the clean RMS at each boundary, and at each σ of [`SIGMAS`] the raw retention
/// measured beside the one predicted from the model's own matched-SNR curve and from its
/// conservation twin's (same norm, width and seed, else seed 42's). `None` when no model was
/// evaluated at matched SNR.
pub fn feature_scale_table(result: &ExperimentResult) -> Option<Table> {
    let models = model_scales(result);
    let boundaries = models.iter().map(|m| m.rms.len()).max()?;
    let twin = |m: &ModelScale| -> Option<&ModelScale> {
        let cons = |x: &&ModelScale| {
            x.condition == RowCondition::CONSERVATION && x.norm == m.norm && x.width == m.width
        };
        models
            .iter()
            .filter(cons)
            .find(|x| x.seed == m.seed)
            .or_else(|| models.iter().find(cons))
    };
    let mut header: Vec<String> = ["norm", "width", "condition", "seed"]
        .into_iter()
        .map(String::from)
        .collect();
    header.extend((1..=boundaries).map(|b| format!("RMS b{b}")));
    header.push("r (geo. mean)".into());
    for s in SIGMAS {
        header.extend([
            format!("σ={s} measured"),
            format!("σ={s} own curve at σ/r"),
            format!("σ={s} conservation's curve at σ/r"),
        ]);
    }
    let mut rows = vec![];
    for m in &models {
        let r = m.effective_rms();
        let mut row = vec![
            m.norm.map_or("–".into(), |n| n.name().to_string()),
            m.width.map_or("–".into(), |w| format!("×{w}")),
            m.condition.name().into(),
            m.seed.to_string(),
        ];
        row.extend((0..boundaries).map(|b| m.rms.get(b).map_or("–".into(), |v| format!("{v:.4}"))));
        row.push(format!("{r:.4}"));
        for s in SIGMAS {
            row.push(m.raw_at(s).map_or("–".into(), |v| format!("{v:.1}")));
            row.push(curve_at(&m.matched, s / r).map_or("–".into(), |x| x.text()));
            row.push(
                twin(m)
                    .and_then(|t| curve_at(&t.matched, s / r))
                    .map_or("–".into(), |x| x.text()),
            );
        }
        rows.push(row);
    }
    let mut notes = notes(result);
    notes.push(
        "r: the geometric mean of the boundaries' clean per-dimension RMS; raw σ there is matched level σ/r. A prediction is a matched-SNR curve read at σ/r \
         (linear in ln σ between measured levels); * = beyond the curve's largest level, its last value held"
            .into(),
    );
    Some(Table {
        title: format!(
            "{} — feature scale: raw-σ retention measured and predicted from the clean RMS",
            result.title
        ),
        notes,
        header,
        rows,
    })
}

/// The full-width cell predicted from a width ladder: the no-BN baseline's effective RMS fitted
/// as a power of the width (least squares of ln r on ln w), extrapolated to `width` with its 95 %
/// prediction interval (t with n − 2 degrees of freedom), and read off the widest baseline's own
/// matched-SNR curve (the own-curve reading is the one the ladder's models bear out; the
/// conservation twin's curve lies below the no-BN baseline's at ×0.25); the gap is the widest
/// conservation model's measured raw retention minus the prediction.
#[derive(Clone, Debug, PartialEq)]
pub struct WidthPrediction {
    /// The widths fitted.
    pub widths: Vec<f64>,
    /// The width predicted.
    pub width: f64,
    /// The fitted exponent b of r ∝ w^b.
    pub exponent: f64,
    /// The predicted effective RMS and its 95 % prediction interval.
    pub rms: (f64, f64, f64),
    /// One prediction per σ of [`SIGMAS`].
    pub cells: Vec<PredictedCell>,
}

/// One σ of a [`WidthPrediction`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PredictedCell {
    /// σ.
    pub sigma: f64,
    /// The baseline's retained %: at the predicted RMS, and at the interval's ends.
    pub baseline: (f64, f64, f64),
    /// Conservation − baseline (pp), likewise.
    pub gap: (f64, f64, f64),
}

/// [`WidthPrediction`] at `width` from `result`'s no-BN models, `None` with fewer than three
/// widths (a line through two points has no residual to size its interval by).
pub fn full_width_prediction(result: &ExperimentResult, width: f64) -> Option<WidthPrediction> {
    let models = model_scales(result);
    let no_bn = |c: RowCondition| {
        models.iter().filter(move |m| {
            m.norm == Some(Norm::None) && m.condition == c && m.width.is_some() && m.seed == 42
        })
    };
    let points: Vec<(f64, f64)> = no_bn(RowCondition::BASELINE)
        .map(|m| (m.width.unwrap_or(1.0).ln(), m.effective_rms().ln()))
        .collect();
    let widths = distinct_sorted(no_bn(RowCondition::BASELINE).filter_map(|m| m.width));
    if widths.len() < 3 || widths.len() != points.len() {
        return None;
    }
    let n = points.len() as f64;
    let (mx, my) = (
        points.iter().map(|p| p.0).sum::<f64>() / n,
        points.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let b = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / sxx;
    let a = my - b * mx;
    let residual: f64 = points
        .iter()
        .map(|p| (p.1 - a - b * p.0).powi(2))
        .sum::<f64>()
        / (n - 2.0);
    let x0 = width.ln();
    let half = t975(n - 2.0) * (residual * (1.0 + 1.0 / n + (x0 - mx).powi(2) / sxx)).sqrt();
    let fit = a + b * x0;
    let rms = (fit.exp(), (fit - half).exp(), (fit + half).exp());
    let widest =
        |c| no_bn(c).max_by(|x, y| x.width.unwrap_or(0.0).total_cmp(&y.width.unwrap_or(0.0)));
    let (curve, conservation) = (
        widest(RowCondition::BASELINE)?,
        widest(RowCondition::CONSERVATION)?,
    );
    let mut cells = vec![];
    for sigma in SIGMAS {
        let at = |r: f64| curve_at(&curve.matched, sigma / r).map(|x| x.retained);
        // A smaller RMS is a larger matched level, so a lower retention: the RMS interval's lower
        // end gives the baseline's lower end, and the gap's upper one.
        let baseline = (at(rms.0)?, at(rms.1)?, at(rms.2)?);
        let cons = conservation.raw_at(sigma)?;
        cells.push(PredictedCell {
            sigma,
            baseline,
            gap: (cons - baseline.0, cons - baseline.2, cons - baseline.1),
        });
    }
    Some(WidthPrediction {
        widths,
        width,
        exponent: b,
        rms,
        cells,
    })
}

/// [`full_width_prediction`] at the paper's width as a table, with the paper's gap beside it.
pub fn full_width_table(result: &ExperimentResult) -> Option<Table> {
    let p = full_width_prediction(result, 1.0)?;
    let paper = |c: &str, s: f64| {
        result
            .paper
            .iter()
            .find(|x| x.condition == c && x.norm.as_deref() == Some("none") && x.sigma == s)
            .map(|x| x.retained)
    };
    let header = [
        "σ",
        "baseline retained % predicted [95 %]",
        "baseline (paper)",
        "cons − base (pp) predicted [95 %]",
        "cons − base (pp, paper)",
    ]
    .map(String::from)
    .to_vec();
    let rows = p
        .cells
        .iter()
        .map(|c| {
            let paper_base = paper("baseline", c.sigma);
            let paper_gap = paper("conservation", c.sigma)
                .zip(paper_base)
                .map(|(x, y)| x - y);
            vec![
                format!("{}", c.sigma),
                format!(
                    "{:.1} [{:.1}, {:.1}]",
                    c.baseline.0, c.baseline.1, c.baseline.2
                ),
                paper_base.map_or("–".into(), |v| format!("{v:.1}")),
                format!("{:+.1} [{:+.1}, {:+.1}]", c.gap.0, c.gap.1, c.gap.2),
                paper_gap.map_or("–".into(), |v| format!("{v:+.1}")),
            ]
        })
        .collect();
    let mut notes = notes(result);
    notes.push(format!(
        "the no-BN baseline's r fitted as r ∝ w^b over widths {} (b = {:.2}), extrapolated to ×{}: r = {:.4} [{:.4}, {:.4}] (95 % prediction interval, t with {} df); \
         read off the widest baseline's matched-SNR curve; the gap takes the widest conservation model's measured raw retention",
        p.widths.iter().map(|w| format!("×{w}")).collect::<Vec<_>>().join(", "),
        p.exponent,
        p.width,
        p.rms.0,
        p.rms.1,
        p.rms.2,
        p.widths.len() - 2
    ));
    Some(Table {
        title: format!(
            "{} — predicted at full width from the RMS trend (no BN)",
            result.title
        ),
        notes,
        header,
        rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{result, row};

    /// A no-BN model at `width` whose boundaries all carry RMS `r`, with a matched curve that is
    /// the same for every model (retention a function of SNR alone) and raw retention read from it.
    fn model(c: &str, width: f64, r: f64) -> Vec<ResultRow> {
        let curve = |s: f64| 100.0 / (1.0 + (s / 0.4).powi(2));
        let mut rows = vec![];
        for snr in [false, true] {
            for s in [0.0, 0.1, 0.2, 0.5, 1.0, 2.0] {
                let level = if snr { s } else { s / r };
                rows.push(ResultRow {
                    model_key: format!("{c}-{width}"),
                    norm: Some(Norm::None),
                    width: Some(width),
                    snr_matched: snr,
                    budget: Default::default(),
                    snr_scale: snr.then(|| vec![r; 3]),
                    ..row(c, 42, s, curve(level))
                });
            }
        }
        rows
    }

    #[test]
    fn a_curve_is_read_linearly_near_zero_log_linearly_between_levels_and_held_beyond() {
        let c = [(0.0, 100.0), (0.1, 90.0), (0.2, 80.0), (0.4, 60.0)];
        assert_eq!(curve_at(&c, 0.05).unwrap().retained, 95.0);
        assert_eq!(curve_at(&c, 0.2).unwrap().retained, 80.0);
        // Half-way in ln σ between 0.2 and 0.4 is 0.2·√2.
        assert!((curve_at(&c, 0.2 * 2f64.sqrt()).unwrap().retained - 70.0).abs() < 1e-9);
        assert_eq!(
            curve_at(&c, 3.0).unwrap(),
            Reading {
                retained: 60.0,
                held: true
            }
        );
        assert_eq!(curve_at(&c[..1], 0.1), None);
    }

    #[test]
    fn when_retention_is_snr_alone_every_prediction_equals_the_measurement() {
        let mut rows = model("baseline", 0.5, 0.5);
        rows.extend(model("conservation", 0.5, 1.0));
        let t = feature_scale_table(&result(rows)).unwrap();
        assert_eq!(
            t.header[4..8],
            ["RMS b1", "RMS b2", "RMS b3", "r (geo. mean)"]
        );
        let base = &t.rows[0];
        // Baseline at r = 0.5: raw σ 0.2 is matched level 0.4, where the curve is 50.0. The
        // matched grid has 0.2 (80.0) and 0.5 (39.0); read log-linearly between them, 0.4 gives
        // 80 − 41.0·ln 2/ln 2.5 = 49.0: the reading's own error, 1.0 pp on this curve.
        let [measured, own, twin] = [8, 9, 10].map(|i| base[i].parse::<f64>().unwrap());
        assert_eq!(measured, 50.0, "{base:?}");
        assert_eq!(own, 49.0, "{base:?}");
        assert_eq!(twin, own, "one curve for both: the twin predicts the same");
        // Conservation at r = 1: raw is matched, each prediction is its own measurement.
        let cons = &t.rows[1];
        assert_eq!(cons[8], cons[9]);
        assert_eq!(cons[9], cons[10]);
    }

    #[test]
    fn the_full_width_prediction_extrapolates_the_rms_power_law_and_needs_three_widths() {
        // r = 0.8·w^0.5 exactly, with a little scatter so the interval has a width.
        let mut rows = vec![];
        for (w, wobble) in [(0.125, 1.02), (0.25, 0.98), (0.5, 1.01)] {
            rows.extend(model("baseline", w, 0.8 * f64::sqrt(w) * wobble));
            rows.extend(model("conservation", w, 1.0));
        }
        let p = full_width_prediction(&result(rows.clone()), 1.0).unwrap();
        assert_eq!(p.widths, [0.125, 0.25, 0.5]);
        assert!((p.exponent - 0.5).abs() < 0.05, "{p:?}");
        assert!(
            p.rms.1 < p.rms.0 && p.rms.0 < p.rms.2 && (p.rms.0 - 0.8).abs() < 0.05,
            "{p:?}"
        );
        for c in &p.cells {
            assert!(
                c.baseline.1 <= c.baseline.0 && c.baseline.0 <= c.baseline.2,
                "{c:?}"
            );
            assert!(c.gap.1 <= c.gap.0 && c.gap.0 <= c.gap.2, "{c:?}");
        }
        // Two widths: no residual, no prediction.
        rows.retain(|r| r.width != Some(0.125));
        assert_eq!(full_width_prediction(&result(rows), 1.0), None);
    }
}
