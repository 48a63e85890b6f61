//! The theory measured on trained models (`results/theory.json`): Theorem 2.1's attenuation on the
//! conservation pipelines and Eq. 1's compounding bound on the baselines, as tables and a figure.

use ecnp_core::condition::names::CONSERVATION;
use std::path::Path;

use ecnp_core::results::{AttenuationRow, CompoundingRow, TheoryResult};
use ecnp_core::stats::mean;

use crate::plot::{Figure, Line, LinePanel, Panel, condition_colour, ordered, write_figure};
use crate::table::Table;
use crate::tables::{distinct_sorted, distinct_values, sigma_key};

use crate::error::Result as R;

fn m(v: impl IntoIterator<Item = f64>) -> f64 {
    mean(&v.into_iter().collect::<Vec<_>>()).unwrap_or(f64::NAN)
}

fn notes(t: &TheoryResult) -> Vec<String> {
    let mut n = vec![format!(
        "preset: {} · init: {} · {} test images per measurement",
        t.preset, t.init, t.test_images
    )];
    if !t.preset_changes.is_empty() {
        n.push(format!(
            "preset changes vs the paper: {}",
            t.preset_changes.join("; ")
        ));
    }
    n
}

/// The budgets E0 measured, smallest first (results list them in the order their experiments ran,
/// Exp 1's E0 = 64 before the sweep's).
fn budgets(t: &TheoryResult) -> Vec<f64> {
    distinct_sorted(t.attenuation.iter().map(|r| r.e0))
}

/// Theorem 2.1: per budget and σ, the noise energy before and after the budget beside the theorem's
/// value, means over seeds.
pub fn attenuation_table(t: &TheoryResult) -> Table {
    let header = [
        "E0",
        "σ",
        "models",
        "E(ε)",
        "E(s·ε) measured",
        "theorem E0·E(ε)/(E0+E(ε))",
        "measured / theorem",
        "share ≤ theorem",
        "share attenuated",
        "E(B(x+ε) − x)",
    ]
    .map(String::from)
    .to_vec();
    let groups: Vec<(String, String)> = budgets(t)
        .into_iter()
        .flat_map(|e0| {
            let sigmas = distinct_values(
                t.attenuation
                    .iter()
                    .filter(|r| r.e0 == e0)
                    .map(|r| sigma_key(r.sigma)),
            );
            sigmas.into_iter().map(move |s| (sigma_key(e0), s))
        })
        .collect();
    let rows = groups
        .iter()
        .map(|(e0, s)| {
            let g: Vec<&AttenuationRow> = t
                .attenuation
                .iter()
                .filter(|r| sigma_key(r.e0) == *e0 && sigma_key(r.sigma) == *s)
                .collect();
            let f = |x: fn(&AttenuationRow) -> f64| m(g.iter().map(|r| x(r)));
            vec![
                e0.clone(),
                s.clone(),
                g.len().to_string(),
                format!("{:.3}", f(|r| r.noise_energy)),
                format!("{:.3}", f(|r| r.conserved_energy)),
                format!("{:.3}", f(|r| r.theorem_energy)),
                format!("{:.3}", f(|r| r.mean_ratio)),
                format!("{:.1}%", 100.0 * f(|r| r.share_within)),
                format!("{:.1}%", 100.0 * f(|r| r.share_attenuated)),
                format!("{:.3}", f(|r| r.error_energy)),
            ]
        })
        .collect();
    let mut n = notes(t);
    n.push("Gaussian noise at boundary 0 of each trained conservation model; s² = E0/E(x+ε) is the budget's own factor. The theorem assumes ⟨x, ε⟩ = 0: a sample is at or below its value when the noise happens to align with x, above when against; 'attenuated' is the theorem's strict inequality E(s·ε) < E(ε). Means over test images, then over seeds.".into());
    Table {
        title: "Theorem 2.1 on trained models: the noise energy the budget leaves".into(),
        notes: n,
        header,
        rows,
    }
}

/// Eq. 1: per depth and boundary, the measured noise-energy gain at each σ beside the product of
/// the blocks' squared spectral norms.
pub fn compounding_table(t: &TheoryResult) -> Table {
    let sigmas = distinct_values(t.compounding.iter().map(|r| sigma_key(r.sigma)));
    let mut header = vec![
        "depth".to_string(),
        "boundary".into(),
        "models".into(),
        "Eq. 1 bound Π σ_max²".into(),
    ];
    header.extend(sigmas.iter().map(|s| format!("measured gain σ={s}")));
    header.push("share within bound".into());
    let groups = distinct_values(t.compounding.iter().map(|r| (r.depth, r.boundary)));
    let rows = groups
        .iter()
        .map(|(d, k)| {
            let g: Vec<&CompoundingRow> = t
                .compounding
                .iter()
                .filter(|r| r.depth == *d && r.boundary == *k)
                .collect();
            let models = distinct_values(g.iter().map(|r| r.model_key.clone())).len();
            let mut line = vec![
                d.to_string(),
                k.to_string(),
                models.to_string(),
                format!("{:.3e}", m(g.iter().map(|r| r.bound_gain))),
            ];
            for s in &sigmas {
                line.push(format!(
                    "{:.3e}",
                    m(g.iter()
                        .filter(|r| sigma_key(r.sigma) == *s)
                        .map(|r| r.measured_gain))
                ));
            }
            let worst = g
                .iter()
                .map(|r| r.share_within)
                .fold(f64::INFINITY, f64::min);
            line.push(format!("{:.1}%", 100.0 * worst));
            line
        })
        .collect();
    let mut n = notes(t);
    n.push("Gaussian noise at boundary 0 of each trained baseline; gain = mean E(x̃_k − x_k) / mean E(ε_0) after k blocks; bound = Π_{j≤k} σ_max(diag(γ/√(var+eps))·W_j)² with BatchNorm folded (evaluation mode). 'share within' is the lowest over σ of the share of samples within the bound.".into());
    Table {
        title:
            "Eq. 1 on trained baselines: noise-energy growth across blocks vs the spectral bound"
                .into(),
        notes: n,
        header,
        rows,
    }
}

/// The tables of a theory result.
pub fn tables(t: &TheoryResult) -> Vec<Table> {
    let mut v = vec![];
    if !t.attenuation.is_empty() {
        v.push(attenuation_table(t));
    }
    if !t.compounding.is_empty() {
        v.push(compounding_table(t));
    }
    v
}

/// The figure: attenuation factor E(s·ε)/E(ε) vs σ per E0 (measured solid, theorem dashed), and
/// log10 of the noise-energy gain by boundary per depth (measured solid, Eq. 1 dashed) at σ = 0.2.
pub fn figure(dir: &Path, t: &TheoryResult) -> R<Figure> {
    let mut lines = vec![];
    let e0s: Vec<String> = budgets(t).into_iter().map(sigma_key).collect();
    for (i, e0) in e0s.iter().enumerate() {
        let rows: Vec<&AttenuationRow> = t
            .attenuation
            .iter()
            .filter(|r| sigma_key(r.e0) == *e0)
            .collect();
        let sigmas = distinct_values(rows.iter().map(|r| r.sigma.to_bits()));
        let point = |f: &dyn Fn(&AttenuationRow) -> f64| -> Vec<(f64, f64, f64, f64)> {
            sigmas
                .iter()
                .map(|b| {
                    let v = m(rows
                        .iter()
                        .filter(|r| r.sigma.to_bits() == *b)
                        .map(|r| f(r)));
                    (f64::from_bits(*b), v, v, v)
                })
                .collect()
        };
        let c = if e0s.len() > 1 {
            ordered(i, e0s.len())
        } else {
            condition_colour(CONSERVATION)
        };
        lines.push(Line {
            label: format!("E0={e0} measured"),
            colour: c,
            dashed: false,
            points: point(&|r| r.conserved_energy / r.noise_energy),
            paper: vec![],
        });
        lines.push(Line {
            label: String::new(),
            colour: c,
            dashed: true,
            points: point(&|r| r.theorem_energy / r.noise_energy),
            paper: vec![],
        });
    }
    let a = Panel::Lines(LinePanel {
        title: "Theorem 2.1: E(s·ε)/E(ε) (dashed: theorem)".into(),
        x_label: "Gaussian σ at boundary 0".into(),
        y_label: "noise energy kept by the budget".into(),
        y_range: (0.0, 1.05),
        integer_x: false,
        lines,
    });
    let mut lines = vec![];
    let depths = distinct_values(t.compounding.iter().map(|r| r.depth));
    let at = distinct_values(t.compounding.iter().map(|r| sigma_key(r.sigma)));
    let focus = if at.iter().any(|s| s == "0.2") {
        "0.2".to_string()
    } else {
        at.first().cloned().unwrap_or_default()
    };
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for (i, d) in depths.iter().enumerate() {
        let rows: Vec<&CompoundingRow> = t
            .compounding
            .iter()
            .filter(|r| r.depth == *d && sigma_key(r.sigma) == focus)
            .collect();
        let ks = distinct_values(rows.iter().map(|r| r.boundary));
        let point = |f: &dyn Fn(&CompoundingRow) -> f64| -> Vec<(f64, f64, f64, f64)> {
            ks.iter()
                .map(|k| {
                    let v = m(rows
                        .iter()
                        .filter(|r| r.boundary == *k)
                        .map(|r| f(r).max(1e-12).log10()));
                    (*k as f64, v, v, v)
                })
                .collect()
        };
        let (meas, bound) = (point(&|r| r.measured_gain), point(&|r| r.bound_gain));
        for p in meas.iter().chain(&bound) {
            lo = lo.min(p.1);
            hi = hi.max(p.1);
        }
        let c = ordered(i, depths.len());
        lines.push(Line {
            label: format!("depth {d} measured"),
            colour: c,
            dashed: false,
            points: meas,
            paper: vec![],
        });
        lines.push(Line {
            label: String::new(),
            colour: c,
            dashed: true,
            points: bound,
            paper: vec![],
        });
    }
    let b = Panel::Lines(LinePanel {
        title: format!("Eq. 1: noise-energy gain, σ = {focus} (dashed: Π σ_max²)"),
        x_label: "boundary (blocks passed)".into(),
        y_label: "log10 gain".into(),
        y_range: (lo.floor() - 0.2, hi.ceil() + 0.2),
        integer_x: true,
        lines,
    });
    write_figure(
        dir,
        "figure_theory",
        &format!(
            "The theory on trained models: Theorem 2.1 and Eq. 1 ({} preset)",
            t.preset
        ),
        2,
        &[a, b],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn sample() -> TheoryResult {
        let a = |e0: f64, seed: u64, sigma: f64, kept: f64| AttenuationRow {
            model_key: format!("c{e0}{seed}"),
            condition: "conservation".into(),
            e0,
            seed,
            sigma,
            noise_energy: 10.0,
            conserved_energy: kept,
            theorem_energy: 8.0,
            mean_ratio: kept / 8.0,
            share_within: 0.5,
            share_attenuated: 1.0,
            error_energy: 3.0,
            samples: 100,
        };
        let c = |depth: usize, boundary: usize, sigma: f64, gain: f64| CompoundingRow {
            model_key: format!("b{depth}"),
            condition: "baseline".into(),
            depth,
            seed: 42,
            sigma,
            boundary,
            noise_energy: gain,
            measured_gain: gain,
            bound_gain: 10f64.powi(boundary as i32 * 2),
            share_within: 1.0,
        };
        TheoryResult {
            experiment: "theory".into(),
            schema: ecnp_core::results::SCHEMA,
            preset: "smoke".into(),
            init: "pytorch".into(),
            preset_changes: vec![],
            test_images: 100,
            attenuation: vec![a(64.0, 1, 0.2, 7.0), a(64.0, 2, 0.2, 9.0)],
            compounding: vec![c(3, 0, 0.2, 1.0), c(3, 1, 0.2, 2.0), c(3, 2, 0.2, 3.0)],
        }
    }

    #[test]
    fn attenuation_table_averages_over_seeds() {
        let t = attenuation_table(&sample());
        assert_eq!(
            t.rows,
            vec![vec![
                "64", "0.2", "2", "10.000", "8.000", "8.000", "1.000", "50.0%", "100.0%", "3.000"
            ]]
        );
    }

    #[test]
    fn budgets_are_tabled_smallest_first() {
        let mut t = sample();
        let a = t.attenuation[0].clone();
        t.attenuation.push(AttenuationRow {
            e0: 8.0,
            sigma: 0.5,
            ..a.clone()
        });
        t.attenuation.push(AttenuationRow {
            e0: 8.0,
            sigma: 0.1,
            ..a.clone()
        });
        t.attenuation.push(AttenuationRow { e0: 512.0, ..a });
        let cells: Vec<(String, String)> = attenuation_table(&t)
            .rows
            .iter()
            .map(|r| (r[0].clone(), r[1].clone()))
            .collect();
        let want = [("8", "0.5"), ("8", "0.1"), ("64", "0.2"), ("512", "0.2")]
            .map(|(a, b)| (a.to_string(), b.to_string()));
        assert_eq!(cells, want);
    }

    #[test]
    fn compounding_table_puts_the_bound_beside_the_gain() {
        let t = compounding_table(&sample());
        assert_eq!(t.header[4], "measured gain σ=0.2");
        assert_eq!(
            t.rows[2],
            vec!["3", "2", "1", "1.000e4", "3.000e0", "100.0%"]
        );
    }

    #[test]
    fn the_figure_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let f = figure(dir.path(), &sample()).unwrap();
        assert!(std::fs::metadata(&f.png).unwrap().len() > 1000);
    }
}
