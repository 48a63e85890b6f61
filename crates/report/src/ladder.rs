//! The width ladder's figure (Experiment 4 without BN by width, a study beside the paper): the
//! conservation − baseline gap and each condition's retention by width, the paper's full-width
//! values beside them at full width, and the full width predicted from the baseline's RMS trend
//! ([`crate::tables::feature_scale::full_width_prediction`]) as an interval there.

use std::path::Path;

use ecnp_core::NoiseKind;
use ecnp_core::arch::Norm;
use ecnp_core::results::{ExperimentResult, ResultRow, RowCondition, RowNoise};

use crate::error::Result as R;
use crate::plot::{Figure, Line, LinePanel, Panel, condition_colour, palette, write_figure};
use crate::tables::cells::distinct_sorted;
use crate::tables::feature_scale::{SIGMAS, full_width_prediction};

/// The ladder's figure from a width study's result; `None` without no-BN rows at two widths.
pub fn ladder_figure(dir: &Path, r: &ExperimentResult) -> R<Option<Figure>> {
    let raw = |x: &&ResultRow| {
        x.norm == Some(Norm::None)
            && !x.snr_matched
            && x.noise == RowNoise::Noise(NoiseKind::Gaussian)
            && x.width.is_some()
    };
    let rows: Vec<&ResultRow> = r.rows.iter().filter(raw).collect();
    let widths = distinct_sorted(rows.iter().filter_map(|x| x.width));
    if widths.len() < 2 {
        return Ok(None);
    }
    let at = |c: RowCondition, w: f64, s: f64| {
        rows.iter()
            .find(|x| x.condition == c && x.width == Some(w) && x.level == s && x.seed == 42)
            .map(|x| x.retained)
    };
    let paper = |c: RowCondition, s: f64| {
        r.paper
            .iter()
            .find(|p| p.condition == c.name() && p.norm.as_deref() == Some("none") && p.sigma == s)
            .map(|p| p.retained)
    };
    let predicted = full_width_prediction(r, 1.0);
    let point = |w: f64, v: f64| (w.log2(), v, v, v);
    let mut gaps = vec![];
    let mut levels = vec![];
    for (i, s) in SIGMAS.into_iter().enumerate() {
        let colour = palette(i);
        let gap = |w: f64| {
            Some(at(RowCondition::CONSERVATION, w, s)? - at(RowCondition::BASELINE, w, s)?)
        };
        let paper_gap = paper(RowCondition::CONSERVATION, s)
            .zip(paper(RowCondition::BASELINE, s))
            .map(|(c, b)| (0.0, c - b));
        gaps.push(Line {
            label: format!("σ = {s}"),
            colour,
            dashed: false,
            points: widths
                .iter()
                .filter_map(|w| gap(*w).map(|g| point(*w, g)))
                .collect(),
            paper: paper_gap.into_iter().collect(),
        });
        if let Some(c) = predicted
            .as_ref()
            .and_then(|p| p.cells.iter().find(|c| c.sigma == s))
        {
            // The interval as a vertical segment at full width, its ends marked.
            gaps.push(Line {
                label: format!("σ = {s}, predicted (95 %)"),
                colour,
                dashed: true,
                points: vec![point(1.0, c.gap.1), point(1.0, c.gap.2)],
                paper: vec![],
            });
        }
        for c in [RowCondition::BASELINE, RowCondition::CONSERVATION] {
            levels.push(Line {
                label: format!("{c} σ = {s}"),
                colour: if i == 0 {
                    condition_colour(c.name())
                } else {
                    condition_colour(c.name()).mix_dark()
                },
                dashed: i == 1,
                points: widths
                    .iter()
                    .filter_map(|w| at(c, *w, s).map(|v| point(*w, v)))
                    .collect(),
                paper: paper(c, s).map(|v| (0.0, v)).into_iter().collect(),
            });
        }
    }
    let x_label = "log₂ width (−3 = ×0.125, −1 = ×0.5, 0 = the paper's full width)".to_string();
    let panels = [
        Panel::Lines(LinePanel {
            title: "conservation − baseline, no BN".into(),
            x_label: x_label.clone(),
            y_label: "gap (pp)".into(),
            y_range: (-10.0, 100.0),
            integer_x: true,
            lines: gaps,
        }),
        Panel::Lines(LinePanel {
            title: "retained, no BN".into(),
            x_label,
            y_label: "accuracy retained (%)".into(),
            y_range: (0.0, 105.0),
            integer_x: true,
            lines: levels,
        }),
    ];
    write_figure(
        dir,
        "ladder",
        &format!(
            "Experiment 4 without BN by width (ours, {} preset; crosses: the paper at full width)",
            r.preset
        ),
        2,
        &panels,
    )
    .map(Some)
}

/// A darker shade of a colour, for a second σ of the same condition.
trait MixDark {
    fn mix_dark(self) -> Self;
}

impl MixDark for plotters::style::RGBColor {
    fn mix_dark(self) -> Self {
        plotters::style::RGBColor(self.0 / 2, self.1 / 2, self.2 / 2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{result, row};

    #[test]
    fn the_ladder_draws_the_gap_and_the_levels_by_width_with_the_paper_at_full_width() {
        let dir = tempfile::tempdir().unwrap();
        let mut rows = vec![];
        for (w, base) in [(0.125, 95.0), (0.25, 90.0), (0.5, 70.0)] {
            for (c, v) in [("baseline", base), ("conservation", 98.0)] {
                for (sigma, ret) in [(0.0, 100.0), (0.2, v), (0.5, v - 20.0)] {
                    rows.push(ResultRow {
                        model_key: format!("{c}{w}"),
                        norm: Some(Norm::None),
                        width: Some(w),
                        ..row(c, 42, sigma, ret)
                    });
                }
            }
        }
        let mut res = result(rows.clone());
        res.paper.push(ecnp_core::results::PaperPoint {
            condition: "baseline".into(),
            depth: None,
            norm: Some("none".into()),
            noise: "gaussian".into(),
            sigma: 0.2,
            retained: 72.3,
            std: None,
        });
        let f = ladder_figure(dir.path(), &res)
            .unwrap()
            .expect("three widths draw");
        assert!(f.png.exists() && f.svg.exists());
        // One width is no ladder.
        rows.retain(|x| x.width == Some(0.5));
        assert!(ladder_figure(dir.path(), &result(rows)).unwrap().is_none());
    }
}
