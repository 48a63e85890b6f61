//! The report's figures, built from result files.
//!
//! (The page numbers them in its order: `page::figure_numbers`.)
//!
//! * Experiments 1–3: retained vs σ with 95% bands over seeds; bars at σ = 0.2; depth
//!   invariance; advantage by depth; retained vs σ per noise type; advantage by noise type.
//! * Experiment 4: ResNet-18 with and without BN, retained vs σ, three conditions.
//! * Experiment 5: verified grasps per noise type and σ, off vs conservation, Wilson 95%.
//! * Exp 5 in a workspace: the camera's clean error over the region, a map per cube yaw.
//! * Controls and the E0 sweep: retained vs σ per condition (raw and SNR-matched σ).
//! * Experiment 7: retained vs the budget σ per attack and per condition, random noise of the
//!   same energy beside them.
//!
//! Wherever the paper has a value for a drawn cell it stands beside ours: a cross in the line's
//! colour on line panels, a black tick across a bar (`docs/protocol.md`, "Report and verdicts").

use std::path::Path;

use ecnp_core::arch::Norm;
use ecnp_core::results::{ExperimentResult, ResultRow, RobotResult, RowCondition, RowNoise};
use ecnp_core::stats::{mean, mean_ci95};
use plotters::style::RGBColor;

use crate::plot::{
    BarPanel, Figure, Line, LinePanel, MapPanel, Panel, condition_colour, ordered, palette,
    write_figure, write_figure_sized,
};
use crate::tables::cells::{
    distinct_sorted, distinct_values, key_of, paper_for, several_budgets, sigma_key, variant_label,
    variants_of,
};

use crate::error::Result as R;

const BASELINE: RowCondition = RowCondition::BASELINE;
const CONSERVATION: RowCondition = RowCondition::CONSERVATION;
const L2FIXED: RowCondition = RowCondition::L2FIXED;
const RMSNORM: RowCondition = RowCondition::of(ecnp_core::ConditionKind::Rmsnorm);

/// One line to draw: legend label, colour, dashed, and which rows it averages.
type Variant = (String, RGBColor, bool, Box<dyn Fn(&ResultRow) -> bool>);

/// Retained values over seeds for the rows matching `pred`, at σ.
fn values(r: &ExperimentResult, sigma: f64, pred: &dyn Fn(&ResultRow) -> bool) -> Vec<f64> {
    r.rows
        .iter()
        .filter(|x| pred(x) && sigma_key(x.level) == sigma_key(sigma))
        .map(|x| x.retained)
        .collect()
}

fn sigmas(r: &ExperimentResult) -> Vec<f64> {
    distinct_sorted(r.rows.iter().map(|x| x.level))
}

/// The paper's retained value for the cell of the rows matching `pred` at σ (the cell of the
/// first such row: a line's or a bar's rows differ only by seed), where the paper has one.
fn paper_at(r: &ExperimentResult, sigma: f64, pred: &dyn Fn(&ResultRow) -> bool) -> Option<f64> {
    let row = r
        .rows
        .iter()
        .find(|x| pred(x) && sigma_key(x.level) == sigma_key(sigma))?;
    paper_for(r, &key_of(row)).map(|p| p.retained)
}

/// The paper's conservation − baseline at σ for the rows matching `pred`, where it has both.
fn paper_advantage(
    r: &ExperimentResult,
    sigma: f64,
    pred: &dyn Fn(&ResultRow) -> bool,
) -> Option<f64> {
    let at = |c: RowCondition| paper_at(r, sigma, &|x| pred(x) && x.condition == c);
    Some(at(CONSERVATION)? - at(BASELINE)?)
}

/// (mean, CI low, CI high) of a sample; a single value has a zero-width band.
fn summary(v: &[f64]) -> Option<(f64, f64, f64)> {
    let m = mean(v).ok()?;
    let (lo, hi) = mean_ci95(v).ok()?;
    Some((m, lo, hi))
}

/// Retained vs σ, one line per variant selected by `key` (label, colour, dashed, predicate).
fn sigma_lines(r: &ExperimentResult, variants: Vec<Variant>) -> Vec<Line> {
    let ss = sigmas(r);
    variants
        .into_iter()
        .map(|(label, colour, dashed, pred)| Line {
            label,
            colour,
            dashed,
            points: ss
                .iter()
                .filter_map(|s| summary(&values(r, *s, &*pred)).map(|(m, lo, hi)| (*s, m, lo, hi)))
                .collect(),
            paper: ss
                .iter()
                .filter_map(|s| paper_at(r, *s, &*pred).map(|p| (*s, p)))
                .collect(),
        })
        .filter(|l| !l.points.is_empty())
        .collect()
}

/// Conservation − baseline over seeds, paired by seed, for the rows matching `pred` at σ: (mean,
/// 95% CI). With one seed the interval has zero width and the bar is drawn without one.
fn advantage(
    r: &ExperimentResult,
    sigma: f64,
    pred: &dyn Fn(&ResultRow) -> bool,
) -> Option<(f64, f64, f64)> {
    let diffs: Vec<f64> = r
        .seeds
        .iter()
        .filter_map(|seed| {
            let at = |c: RowCondition| {
                mean(&values(r, sigma, &|x| {
                    pred(x) && x.seed == *seed && x.condition == c
                }))
                .ok()
            };
            Some(at(CONSERVATION)? - at(BASELINE)?)
        })
        .collect();
    summary(&diffs)
}

fn condition_lines(
    r: &ExperimentResult,
    extra: impl Fn(&ResultRow) -> bool + Copy + 'static,
) -> Vec<Line> {
    let conds = variants_of(r);
    let several = |c: RowCondition| several_budgets(&conds, c);
    // A condition with several budgets gets ordered colours (by E0), the others their own.
    let rank = |c: RowCondition, e: &Option<String>| {
        let mut es: Vec<f64> = conds
            .iter()
            .filter(|(d, _)| *d == c)
            .filter_map(|(_, e)| e.as_ref()?.parse().ok())
            .collect();
        es.sort_by(f64::total_cmp);
        let mine: Option<f64> = e.as_ref().and_then(|e| e.parse().ok());
        (
            es.iter().position(|x| Some(*x) == mine).unwrap_or(0),
            es.len(),
        )
    };
    let variants = conds
        .iter()
        .map(|(c, e)| {
            let (c2, e2) = (*c, e.clone());
            let label = variant_label(&conds, &(*c, e.clone()));
            let colour = if several(*c) {
                let (i, n) = rank(*c, e);
                ordered(i, n)
            } else {
                condition_colour(c.name())
            };
            let pred: Box<dyn Fn(&ResultRow) -> bool> =
                Box::new(move |x| x.condition == c2 && x.e0.map(sigma_key) == e2 && extra(x));
            // l2fixed and rmsnorm compute conservation's function (at E0 = d): dashed, so the line
            // they cover shows through.
            (
                label,
                colour,
                *c == BASELINE || *c == L2FIXED || *c == RMSNORM,
                pred,
            )
        })
        .collect();
    sigma_lines(r, variants)
}

/// Figure 1 from Experiments 1, 2 and 3 (any may be missing; its panels are then left out).
pub fn figure1(
    dir: &Path,
    e1: Option<&ExperimentResult>,
    e2: Option<&ExperimentResult>,
    e3: Option<&ExperimentResult>,
) -> R<Option<Figure>> {
    let mut panels = vec![];
    panels.extend(e1.map(exp1_panels).into_iter().flatten());
    panels.extend(e2.map(exp2_panels).into_iter().flatten());
    panels.extend(e3.map(exp3_panels).into_iter().flatten());
    if panels.is_empty() {
        return Ok(None);
    }
    let title = format!(
        "Figure 1 — Experiments 1–3 ({})",
        presets_note(&[(1, e1), (2, e2), (3, e3)])
    );
    Ok(Some(write_figure(dir, "figure1", &title, 2, &panels)?))
}

/// Figure 1's Experiment 1 panels: retained against σ, and at σ = 0.2 by condition.
fn exp1_panels(r: &ExperimentResult) -> Vec<Panel> {
    let mut panels = vec![];
    panels.push(Panel::Lines(LinePanel {
        title: format!("Exp 1: retained vs σ (n = {} seeds, 95% CI)", r.seeds.len()),
        x_label: "Gaussian noise σ at the first boundary".into(),
        y_label: "accuracy retained (%)".into(),
        y_range: (0.0, 105.0),
        integer_x: false,
        lines: condition_lines(r, |_| true),
    }));
    let conds = distinct_values(r.rows.iter().map(|x| x.condition));
    let vals: Vec<(f64, f64, f64)> = conds
        .iter()
        .filter_map(|c| summary(&values(r, 0.2, &|x| x.condition == *c)))
        .collect();
    panels.push(Panel::Bars(BarPanel {
        title: "Exp 1: retained at σ = 0.2 (95% CI)".into(),
        x_label: String::new(),
        y_label: "accuracy retained (%)".into(),
        groups: vec!["σ = 0.2".into()],
        series: conds
            .iter()
            .map(|c| (c.name().to_string(), condition_colour(c.name())))
            .collect(),
        values: vec![vals],
        paper: vec![
            conds
                .iter()
                .map(|c| paper_at(r, 0.2, &|x| x.condition == *c))
                .collect(),
        ],
    }));
    panels
}

/// Figure 1's Experiment 2 panels: retained against depth, and the advantage by depth.
fn exp2_panels(r: &ExperimentResult) -> Vec<Panel> {
    let mut panels = vec![];
    let depths = distinct_values(r.rows.iter().filter_map(|x| x.depth));
    let mut lines = vec![];
    for (si, s) in [0.1, 0.2].iter().enumerate() {
        for c in [BASELINE, CONSERVATION] {
            let points = depths
                .iter()
                .filter_map(|d| {
                    summary(&values(r, *s, &|x| x.condition == c && x.depth == Some(*d)))
                        .map(|(m, lo, hi)| (*d as f64, m, lo, hi))
                })
                .collect();
            let paper = depths
                .iter()
                .filter_map(|d| {
                    paper_at(r, *s, &|x| x.condition == c && x.depth == Some(*d))
                        .map(|p| (*d as f64, p))
                })
                .collect();
            lines.push(Line {
                label: format!("{c}, σ = {s}"),
                colour: condition_colour(c.name()),
                dashed: si == 1,
                points,
                paper,
            });
        }
    }
    panels.push(Panel::Lines(LinePanel {
        title: "Exp 2: noise at every boundary".into(),
        x_label: "pipeline depth K (K injections)".into(),
        y_label: "accuracy retained (%)".into(),
        y_range: (0.0, 105.0),
        integer_x: true,
        lines,
    }));
    let adv = |d: usize, s: f64| advantage(r, s, &|x| x.depth == Some(d));
    panels.push(Panel::Bars(BarPanel {
        title: format!("Exp 2: conservation advantage by depth ({})", seeds_note(r)),
        x_label: String::new(),
        y_label: "conservation − baseline (pp)".into(),
        groups: depths.iter().map(|d| format!("K = {d}")).collect(),
        series: vec![
            ("σ = 0.1".into(), palette(0)),
            ("σ = 0.2".into(), palette(1)),
        ],
        values: depths
            .iter()
            .map(|d| [0.1, 0.2].iter().filter_map(|s| adv(*d, *s)).collect())
            .collect(),
        paper: depths
            .iter()
            .map(|d| {
                [0.1, 0.2]
                    .iter()
                    .map(|s| paper_advantage(r, *s, &|x| x.depth == Some(*d)))
                    .collect()
            })
            .collect(),
    }));
    panels
}

/// Figure 1's Experiment 3 panels: retained against σ by noise type, and the advantage at σ = 0.2.
fn exp3_panels(r: &ExperimentResult) -> Vec<Panel> {
    let mut panels = vec![];
    let noises = distinct_values(r.rows.iter().map(|x| x.noise));
    let mut variants: Vec<Variant> = vec![];
    for (i, n) in noises.iter().enumerate() {
        for c in [CONSERVATION, BASELINE] {
            let n2 = *n;
            // One legend entry per noise type; the title says which style is which condition.
            let label = if c == BASELINE {
                String::new()
            } else {
                n.name().to_string()
            };
            variants.push((
                label,
                palette(i),
                c == BASELINE,
                Box::new(move |x| x.noise == n2 && x.condition == c),
            ));
        }
    }
    panels.push(Panel::Lines(LinePanel {
        title: "Exp 3: solid conservation, dashed baseline".into(),
        x_label: "noise level σ at the first boundary".into(),
        y_label: "accuracy retained (%)".into(),
        y_range: (0.0, 105.0),
        integer_x: false,
        lines: sigma_lines(r, variants),
    }));
    let adv: Vec<Vec<(f64, f64, f64)>> = noises
        .iter()
        .map(|n| advantage(r, 0.2, &|x| x.noise == *n).into_iter().collect())
        .collect();
    panels.push(Panel::Bars(BarPanel {
        title: format!(
            "Exp 3: advantage at σ = 0.2 by noise type ({})",
            seeds_note(r)
        ),
        x_label: String::new(),
        y_label: "conservation − baseline (pp)".into(),
        groups: noises.iter().map(|n| n.name().to_string()).collect(),
        series: vec![("advantage".into(), condition_colour(CONSERVATION.name()))],
        values: adv,
        paper: noises
            .iter()
            .map(|n| vec![paper_advantage(r, 0.2, &|x| x.noise == *n)])
            .collect(),
    }));
    panels
}

/// Figure 2 from Experiment 4.
pub fn figure2(dir: &Path, e4: &ExperimentResult) -> R<Figure> {
    let mut panels = vec![];
    for (norm, label) in [
        (Norm::Bn, "with BatchNorm"),
        (Norm::None, "without BatchNorm"),
    ] {
        // The paper's σ: SNR-matched cells have their own table (the feature scale).
        let lines = condition_lines(e4, move |x| x.norm == Some(norm) && !x.snr_matched);
        if !lines.is_empty() {
            panels.push(Panel::Lines(LinePanel {
                title: format!("ResNet-18 {label}"),
                x_label: "Gaussian σ at the three stage boundaries".into(),
                y_label: "accuracy retained (%)".into(),
                y_range: (0.0, 105.0),
                integer_x: false,
                lines,
            }));
        }
    }
    write_figure(
        dir,
        "figure2",
        &format!(
            "Figure 2 — Experiment 4, ResNet-18 (ours, {} preset)",
            e4.preset
        ),
        2,
        &panels,
    )
}

/// Figure 3 from Experiment 5.
pub fn figure3(dir: &Path, e5: &RobotResult) -> R<Figure> {
    let title = format!(
        "Figure 3 — Experiment 5, perception → control seam (ours, {} preset)",
        e5.preset
    );
    robot_bars(
        dir,
        e5,
        ("figure3", &title),
        ("Exp 5", "noise at the seam and its σ (m)"),
    )
}

/// Figure 7: Experiment 5 through a depth camera, verified grasps per error source and level.
pub fn camera_figure(dir: &Path, r: &RobotResult) -> R<Figure> {
    let title = format!(
        "Figure 7 — Experiment 5 through a depth camera (beyond the paper; ours, {} preset)",
        r.preset
    );
    robot_bars(
        dir,
        r,
        ("figure7", &title),
        (
            "Exp 5 through a camera",
            "the camera's error source and its level (docs/protocol.md gives the units)",
        ),
    )
}

/// The clean error (mm) a colour's end stands for in the coverage figure: the bound the camera is
/// held to over the region (`docs/protocol.md`).
const COVERAGE_LIMIT_MM: f64 = 2.0;

/// A workspace camera's coverage map, one panel per yaw: the clean error over the region, in mm,
/// the scale's last colour at the 2 mm bound; none where the result keeps no map.
pub fn coverage_figure(dir: &Path, r: &RobotResult) -> R<Option<Figure>> {
    let Some(map) = r.workspace.as_ref().and_then(|w| w.coverage.as_ref()) else {
        return Ok(None);
    };
    // A grid's positions are rounded to the micrometre, so one position is one bit pattern.
    let (xs, ys) = (
        distinct_sorted(map.looks.iter().map(|l| l.at[0])),
        distinct_sorted(map.looks.iter().map(|l| l.at[1])),
    );
    let index = |v: &[f64], x: f64| v.iter().position(|a| *a == x);
    let panels = map
        .yaws()
        .into_iter()
        .map(|yaw| {
            let mut values = vec![vec![None; xs.len()]; ys.len()];
            for l in map.looks.iter().filter(|l| l.yaw_deg == yaw) {
                if let (Some(i), Some(j)) = (index(&xs, l.at[0]), index(&ys, l.at[1])) {
                    values[j][i] = l.error.map(|e| e * 1e3);
                }
            }
            Panel::Map(MapPanel {
                title: format!("cube yaw {yaw:+.0}°: clean error (mm)"),
                x_label: "cube x (m)".into(),
                y_label: "cube y (m)".into(),
                xs: xs.clone(),
                ys: ys.clone(),
                values,
                limit: COVERAGE_LIMIT_MM,
            })
        })
        .collect::<Vec<_>>();
    let (worst, blind) = map.worst();
    let title = format!(
        "The camera's coverage of the region ({}, {} preset): worst {:.2} mm, {blind} blind; yellow at {COVERAGE_LIMIT_MM} mm",
        r.experiment,
        r.preset,
        worst * 1e3
    );
    Ok(Some(write_figure(
        dir,
        "coverage",
        &title,
        panels.len().min(3),
        &panels,
    )?))
}

/// Off vs conservation success rates per cell of a robot result, with their Wilson intervals, as
/// the figure `file` titled `title`, its panel named after `experiment`.
fn robot_bars(
    dir: &Path,
    r: &RobotResult,
    (file, title): (&str, &str),
    (experiment, x_label): (&str, &str),
) -> R<Figure> {
    let groups = distinct_values(
        r.cells
            .iter()
            .map(|c| (c.noise.clone(), sigma_key(c.sigma))),
    );
    let rate = |noise: &str, sigma: &str, seam: &str| {
        r.cells
            .iter()
            .find(|c| c.noise == noise && sigma_key(c.sigma) == sigma && c.seam == seam)
            .map(|c| {
                let rate = 100.0 * c.successes as f64 / c.trials.max(1) as f64;
                (rate, 100.0 * c.wilson_lo, 100.0 * c.wilson_hi)
            })
    };
    let paper_rate = |noise: &str, sigma: &str, seam: &str| {
        r.paper
            .iter()
            .find(|p| p.noise == noise && sigma_key(p.sigma) == sigma && p.seam == seam)
            .map(|p| 100.0 * p.successes as f64 / p.trials.max(1) as f64)
    };
    let panel = BarPanel {
        title: format!(
            "{experiment}: verified grasps (n = {} per cell, Wilson 95%)",
            r.trials_per_run * r.seeds.len() as u64
        ),
        x_label: x_label.into(),
        y_label: "success rate (%)".into(),
        groups: groups
            .iter()
            .map(|(n, s)| format!("{} {s}", short(n)))
            .collect(),
        series: vec![
            ("off".into(), condition_colour("off")),
            ("conservation".into(), condition_colour("conservation")),
        ],
        values: groups
            .iter()
            .map(|(n, s)| {
                ["off", "conservation"]
                    .iter()
                    .filter_map(|seam| rate(n, s, seam))
                    .collect()
            })
            .collect(),
        paper: groups
            .iter()
            .map(|(n, s)| {
                ["off", "conservation"]
                    .iter()
                    .map(|seam| paper_rate(n, s, seam))
                    .collect()
            })
            .collect(),
    };
    write_figure_sized(dir, file, title, 1, 1300, &[Panel::Bars(panel)])
}

/// Which preset each experiment of a figure comes from, for its title: "ours, paper preset" when
/// they share one, else each preset's experiments ("ours; Exp 1: paper preset; Exp 2, 3: quick
/// preset"). A page built from several run folders shows each experiment at the most faithful
/// preset measured, so one figure can mix presets, and its panels must not pass for one protocol.
fn presets_note(experiments: &[(u8, Option<&ExperimentResult>)]) -> String {
    let mut by_preset: Vec<(&str, Vec<String>)> = vec![];
    for (n, r) in experiments {
        let Some(r) = r else { continue };
        match by_preset.iter_mut().find(|(p, _)| *p == r.preset) {
            Some((_, ns)) => ns.push(n.to_string()),
            None => by_preset.push((&r.preset, vec![n.to_string()])),
        }
    }
    match by_preset.as_slice() {
        [(p, _)] => format!("ours, {p} preset"),
        groups => {
            let parts: Vec<String> = groups
                .iter()
                .map(|(p, ns)| format!("Exp {}: {p} preset", ns.join(", ")))
                .collect();
            format!("ours; {}", parts.join("; "))
        }
    }
}

/// "1 seed" or "n = 5 seeds, 95% CI": what the bars' error bars are, if any.
fn seeds_note(r: &ExperimentResult) -> String {
    match r.seeds.len() {
        1 => "1 seed".into(),
        n => format!("n = {n} seeds, 95% CI"),
    }
}

fn short(noise: &str) -> &str {
    match noise {
        "gaussian" => "gauss",
        "systematic_bias" => "bias",
        "depth_drift" => "depth",
        "none" => "clean",
        "depth_noise" => "noise",
        "quantisation" => "quant",
        "dropout" => "drop",
        "extrinsic_rotation" => "rot",
        "extrinsic_translation" => "trans",
        "occlusion" => "occl",
        "viewpoint" => "view",
        other => other,
    }
}

/// A figure for the controls or the E0 sweep: retained vs σ per condition, raw and SNR-matched σ.
pub fn condition_figure(dir: &Path, name: &str, title: &str, r: &ExperimentResult) -> R<Figure> {
    let mut panels = vec![];
    for snr in distinct_values(r.rows.iter().map(|x| x.snr_matched)) {
        panels.push(Panel::Lines(LinePanel {
            title: if snr {
                "SNR-matched σ".into()
            } else {
                "raw σ".into()
            },
            x_label: "Gaussian σ at the first boundary".into(),
            y_label: "accuracy retained (%)".into(),
            y_range: (0.0, 105.0),
            integer_x: false,
            lines: condition_lines(r, move |x| x.snr_matched == snr),
        }));
    }
    write_figure(
        dir,
        name,
        &format!("{title} ({} preset)", r.preset),
        panels.len().max(1),
        &panels,
    )
}

/// Experiment 8's figure: retained vs σ per condition (means with 95% intervals over seeds), a
/// panel per normalisation of the transformer (pre-LN, none) and σ mode (raw, SNR-matched).
pub fn transformer_figure(dir: &Path, r: &ExperimentResult) -> R<Figure> {
    let mut panels = vec![];
    for norm in distinct_values(r.rows.iter().filter_map(|x| x.norm)) {
        for snr in distinct_values(r.rows.iter().map(|x| x.snr_matched)) {
            let with = match norm {
                ecnp_core::arch::Norm::PreLn => "pre-LN",
                _ => "no LayerNorm",
            };
            let mode = if snr { "SNR-matched σ" } else { "raw σ" };
            panels.push(Panel::Lines(LinePanel {
                title: format!("{with}, {mode}"),
                x_label: "Gaussian σ at every block boundary".into(),
                y_label: "accuracy retained (%)".into(),
                y_range: (0.0, 105.0),
                integer_x: false,
                lines: condition_lines(r, move |x| x.snr_matched == snr && x.norm == Some(norm)),
            }));
        }
    }
    write_figure(
        dir,
        "exp8",
        &format!(
            "Experiment 8: a small transformer, noise at every block boundary ({} preset)",
            r.preset
        ),
        2,
        &panels,
    )
}

/// Experiment 6's figure: retained after each change to U, per seam condition (bars: the gains,
/// the fine-tuned U and the shifts at their worst severity; lines: retained vs raw and SNR-matched
/// σ of noise on U's output), means with 95% intervals over seeds.
pub fn seam_figure(dir: &Path, r: &ExperimentResult) -> R<Figure> {
    use ecnp_core::SeamChange;
    let seams = distinct_values(r.rows.iter().map(|x| x.condition));
    let change = |c: SeamChange| RowNoise::Change(c);
    let worst = r
        .rows
        .iter()
        .filter(|x| x.noise == change(SeamChange::Contrast))
        .map(|x| x.level)
        .fold(f64::NAN, f64::max);
    let bars: Vec<(SeamChange, String)> = distinct_values(r.rows.iter().filter_map(|x| {
        let c = x.noise.change()?;
        let shift = [
            SeamChange::Brightness,
            SeamChange::Contrast,
            SeamChange::GaussianBlur,
        ]
        .contains(&c);
        let drawn = matches!(c, SeamChange::Gain | SeamChange::Finetune)
            || (shift && sigma_key(x.level) == sigma_key(worst));
        drawn.then(|| (c, sigma_key(x.level)))
    }));
    let groups = bars
        .iter()
        .map(|(c, l)| c.column(l.parse().unwrap_or(f64::NAN)))
        .collect();
    let values = bars
        .iter()
        .map(|(n, l)| {
            seams
                .iter()
                .map(|c| {
                    let v: Vec<f64> = r
                        .rows
                        .iter()
                        .filter(|x| {
                            x.condition == *c && x.noise == change(*n) && &sigma_key(x.level) == l
                        })
                        .map(|x| x.retained)
                        .collect();
                    summary(&v).unwrap_or((f64::NAN, f64::NAN, f64::NAN))
                })
                .collect()
        })
        .collect();
    let series = seams
        .iter()
        .map(|c| {
            (
                crate::tables::seam::seam_label(c),
                condition_colour(c.name()),
            )
        })
        .collect();
    let mut panels = vec![Panel::Bars(BarPanel {
        title: "after U changes (shifts at their worst severity)".into(),
        x_label: String::new(),
        y_label: "accuracy retained (%)".into(),
        groups,
        series,
        values,
        // Beyond the paper: it has no values to draw.
        paper: vec![],
    })];
    for snr in [false, true] {
        let noisy: Vec<ResultRow> = r
            .rows
            .iter()
            .filter(|x| x.noise == change(SeamChange::Gaussian) && x.snr_matched == snr)
            .cloned()
            .collect();
        if noisy.is_empty() {
            continue;
        }
        let part = ExperimentResult {
            rows: noisy,
            ..r.clone()
        };
        let variants: Vec<Variant> = seams
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let c2 = *c;
                let pred: Box<dyn Fn(&ResultRow) -> bool> = Box::new(move |x| x.condition == c2);
                (String::new(), condition_colour(c.name()), i == 0, pred)
            })
            .collect();
        panels.push(Panel::Lines(LinePanel {
            title: if snr {
                "noise on U's output, SNR-matched σ".into()
            } else {
                "noise on U's output, raw σ".into()
            },
            x_label: "Gaussian σ at the seam".into(),
            y_label: "accuracy retained (%)".into(),
            y_range: (0.0, 105.0),
            integer_x: false,
            lines: sigma_lines(&part, variants),
        }));
    }
    write_figure_sized(
        dir,
        "exp6",
        &format!("{} ({} preset)", r.title, r.preset),
        panels.len(),
        640,
        &panels,
    )
}

/// `exp7`'s rows and those of the conditions `controls` adds (its baseline and conservation are
/// exp7's own models at one seed: drawn once, from exp7).
fn with_controls(exp7: &ExperimentResult, controls: Option<&ExperimentResult>) -> ExperimentResult {
    let mine: std::collections::BTreeSet<RowCondition> =
        exp7.rows.iter().map(|x| x.condition).collect();
    let extra = controls.into_iter().flat_map(|c| {
        c.rows
            .iter()
            .filter(|x| !mine.contains(&x.condition))
            .cloned()
    });
    ExperimentResult {
        rows: exp7.rows.iter().cloned().chain(extra).collect(),
        ..exp7.clone()
    }
}

/// Experiment 7's figure: retained vs the budget σ (‖ε‖ ≤ σ‖x‖) per condition, one panel per
/// attack and one for random noise of the same energy, from `exp7` (five seeds, 95% bands) and,
/// where given, the controls' conditions of `controls` (one seed: no band). The attacks' panels
/// stop at σ = 0.1, past which every model of ours is at 0 %; the random panel spans the grid.
pub fn attack_figure(
    dir: &Path,
    exp7: &ExperimentResult,
    controls: Option<&ExperimentResult>,
) -> R<Figure> {
    use ecnp_core::NoiseKind;
    let all = with_controls(exp7, controls);
    let kinds = [
        NoiseKind::GaussianEnergy,
        NoiseKind::Pgd,
        NoiseKind::PgdMargin,
        NoiseKind::PgdDirection,
        NoiseKind::PgdTransfer,
    ];
    let panels: Vec<Panel> = kinds
        .iter()
        .filter(|k| all.rows.iter().any(|x| x.noise == RowNoise::Noise(**k)))
        .map(|k| {
            let (noise, attack) = (RowNoise::Noise(*k), k.is_attack());
            Panel::Lines(LinePanel {
                title: if attack {
                    format!("{} (σ ≤ 0.1)", k.label())
                } else {
                    k.label().into()
                },
                x_label: "budget σ: ‖ε‖ ≤ σ‖x‖ at boundary 0".into(),
                y_label: "accuracy retained (%)".into(),
                y_range: (0.0, 105.0),
                integer_x: false,
                lines: condition_lines(&all, move |x| {
                    x.noise == noise && (!attack || x.level <= 0.1 + 1e-9)
                }),
            })
        })
        .collect();
    let note = if controls.is_some() {
        "; the controls at seed 42, no band"
    } else {
        ""
    };
    write_figure(
        dir,
        "exp7",
        &format!(
            "Experiment 7 ({} preset): accuracy retained by budget, {}{note}",
            exp7.preset,
            seeds_note(exp7)
        ),
        3,
        &panels,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::result;

    fn row(condition: &str, e0: Option<f64>, seed: u64, sigma: f64, retained: f64) -> ResultRow {
        ResultRow {
            e0,
            ..crate::fixtures::row(condition, seed, sigma, retained)
        }
    }

    #[test]
    fn budgets_get_ordered_colours_and_the_baseline_its_own() {
        let mut rows = vec![];
        for seed in [1, 2] {
            for (c, e, r) in [
                ("baseline", None, 50.0),
                ("conservation", Some(512.0), 90.0),
                ("conservation", Some(1.0), 40.0),
            ] {
                rows.extend([
                    row(c, e, seed, 0.0, 100.0),
                    row(c, e, seed, 0.2, r + seed as f64),
                ]);
            }
        }
        let lines = condition_lines(&result(rows), |_| true);
        let by = |l: &str| lines.iter().find(|x| x.label == l).unwrap().clone();
        assert_eq!(by("baseline").colour, condition_colour("baseline"));
        assert!(by("baseline").dashed);
        // E0 = 1 ranks first whatever the row order.
        assert_eq!(by("conservation E0=1").colour, ordered(0, 2));
        assert_eq!(by("conservation E0=512").colour, ordered(1, 2));
        // Mean over the two seeds at σ = 0.2, with a 95% band around it.
        let p = by("conservation E0=512").points[1];
        assert_eq!((p.0, p.1), (0.2, 91.5));
        assert!(p.2 < 91.5 && p.3 > 91.5);
    }

    #[test]
    fn a_figure_title_names_the_preset_of_each_experiment_it_draws() {
        let at = |preset: &str| ExperimentResult {
            preset: preset.into(),
            ..result(vec![])
        };
        let (paper, quick) = (at("paper"), at("quick"));
        assert_eq!(
            presets_note(&[(1, Some(&paper)), (2, Some(&paper)), (3, Some(&paper))]),
            "ours, paper preset"
        );
        // The report's usual mix: Exp 1 measured at the paper preset, the rest only at quick.
        assert_eq!(
            presets_note(&[(1, Some(&paper)), (2, Some(&quick)), (3, Some(&quick))]),
            "ours; Exp 1: paper preset; Exp 2, 3: quick preset"
        );
        assert_eq!(
            presets_note(&[(1, Some(&quick)), (2, None), (3, Some(&paper))]),
            "ours; Exp 1: quick preset; Exp 3: paper preset"
        );
        assert_eq!(
            presets_note(&[(1, None), (2, Some(&quick)), (3, None)]),
            "ours, quick preset"
        );
    }

    #[test]
    fn the_transformer_figure_draws_a_panel_per_norm_and_sigma_mode() {
        use ecnp_core::arch::{ArchKind, Norm};
        let mut rows = vec![];
        for norm in [Norm::PreLn, Norm::None] {
            for snr in [false, true] {
                for c in ["baseline", "conservation", "conservation_token"] {
                    for (sigma, v) in [(0.0, 100.0), (0.2, 70.0)] {
                        rows.push(ResultRow {
                            arch: Some(ArchKind::Vit),
                            norm: Some(norm),
                            snr_matched: snr,
                            ..row(c, None, 1, sigma, v)
                        });
                    }
                }
            }
        }
        let dir = tempfile::tempdir().unwrap();
        let fig = transformer_figure(dir.path(), &result(rows)).unwrap();
        let svg = std::fs::read_to_string(&fig.svg).unwrap();
        assert!(fig.png.is_file());
        for title in [
            "pre-LN, raw σ",
            "pre-LN, SNR-matched σ",
            "no LayerNorm, raw σ",
            "no LayerNorm, SNR-matched σ",
        ] {
            assert!(svg.contains(title), "{title}");
        }
        assert!(svg.contains("conservation_token"));
    }

    #[test]
    fn the_attack_figure_draws_a_panel_per_kind_stops_the_attacks_at_0_1_and_adds_the_controls() {
        let noisy =
            |condition: &str, seed: u64, noise: &str, sigma: f64, retained: f64| ResultRow {
                noise: crate::fixtures::noise(noise),
                ..row(condition, None, seed, sigma, retained)
            };
        let mut rows = vec![];
        for seed in [1, 2] {
            for c in ["baseline", "conservation"] {
                for (noise, sigma, v) in [
                    ("pgd", 0.0, 100.0),
                    ("pgd", 0.05, 10.0),
                    ("pgd", 0.2, 0.0),
                    ("gaussian_energy", 0.0, 100.0),
                    ("gaussian_energy", 0.2, 76.0),
                ] {
                    rows.push(noisy(c, seed, noise, sigma, v));
                }
            }
        }
        let exp7 = result(rows);
        let controls = result(vec![
            noisy("layernorm", 42, "pgd", 0.0, 100.0),
            noisy("layernorm", 42, "pgd", 0.05, 12.0),
            noisy("baseline", 42, "pgd", 0.05, 99.0),
        ]);
        let dir = tempfile::tempdir().unwrap();
        let fig = attack_figure(dir.path(), &exp7, Some(&controls)).unwrap();
        let svg = std::fs::read_to_string(&fig.svg).unwrap();
        assert!(
            fig.png.is_file()
                && svg.contains("n = 2 seeds, 95% CI; the controls at seed 42, no band")
        );
        assert!(
            svg.contains("PGD (cross-entropy) (σ ≤ 0.1)") && svg.contains("Gaussian, the attacks"),
            "{}",
            &svg[..svg.len().min(3000)]
        );
        // The controls' baseline is exp7's own model at one seed: drawn once, from exp7; the
        // control exp7 lacks is added. The attack's lines stop at 0.1.
        let all = with_controls(&exp7, Some(&controls));
        assert_eq!(all.rows.len(), exp7.rows.len() + 2);
        let lines = condition_lines(&all, |x| x.noise.name() == "pgd" && x.level <= 0.1 + 1e-9);
        assert_eq!(
            lines.iter().map(|l| l.label.as_str()).collect::<Vec<_>>(),
            ["baseline", "conservation", "layernorm"]
        );
        assert!(lines.iter().all(|l| l.points.iter().all(|p| p.0 <= 0.1)));
        assert_eq!(
            lines[2].points[1],
            (0.05, 12.0, 12.0, 12.0),
            "one seed: no band"
        );
    }

    #[test]
    fn advantage_pairs_by_seed() {
        let mut rows = vec![];
        for (seed, b, c) in [(1, 40.0, 90.0), (2, 50.0, 96.0)] {
            rows.extend([
                row("baseline", None, seed, 0.2, b),
                row("conservation", Some(64.0), seed, 0.2, c),
            ]);
        }
        let (m, lo, hi) = advantage(&result(rows), 0.2, &|_| true).unwrap();
        // Per-seed gaps 50 and 46: mean 48; t(0.975, 1) · sd/√2 = 12.706 · 2.828/1.414 = 25.4.
        assert_eq!(m, 48.0);
        assert!(
            (hi - m - 25.41).abs() < 0.01 && (m - lo - 25.41).abs() < 0.01,
            "{lo} {hi}"
        );
    }

    #[test]
    fn the_papers_values_stand_beside_ours_only_for_its_own_cells() {
        use ecnp_core::results::PaperPoint;
        let mut rows = vec![];
        for (c, e0, r) in [
            ("baseline", None, 40.0),
            ("conservation", Some(64.0), 90.0),
            ("conservation", Some(512.0), 95.0),
        ] {
            rows.extend([
                row(c, e0, 1, 0.0, 100.0),
                row(c, e0, 1, 0.2, r),
                row(c, e0, 1, 0.5, r / 2.0),
            ]);
        }
        let point = |condition: &str, sigma: f64, retained: f64| PaperPoint {
            condition: condition.into(),
            depth: Some(2),
            norm: None,
            noise: "gaussian".into(),
            sigma,
            retained,
            std: None,
        };
        // The paper has σ = 0.2 for both conditions and σ = 0.5 for the baseline only.
        let r = ExperimentResult {
            paper: vec![
                point("baseline", 0.2, 34.2),
                point("conservation", 0.2, 77.4),
                point("baseline", 0.5, 20.0),
            ],
            ..result(rows)
        };
        let lines = condition_lines(&r, |_| true);
        let paper = |l: &str| lines.iter().find(|x| x.label == l).unwrap().paper.clone();
        assert_eq!(paper("baseline"), [(0.2, 34.2), (0.5, 20.0)]);
        assert_eq!(paper("conservation E0=64"), [(0.2, 77.4)]);
        // Another budget than the paper's is a cell the paper does not have.
        assert!(paper("conservation E0=512").is_empty());
        // An advantage's paper value is its conservation − baseline; none where a side is missing.
        let at64 = |x: &ResultRow| x.e0.is_none() || x.e0 == Some(64.0);
        assert!((paper_advantage(&r, 0.2, &at64).unwrap() - 43.2).abs() < 1e-9);
        assert_eq!(paper_advantage(&r, 0.5, &at64), None);
    }
}
