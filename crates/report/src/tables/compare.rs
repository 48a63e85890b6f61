//! Tables across results: two settings side by side (the fidelity studies), parameter counts
//! beside the paper's, and the comparisons a report's run folders allow.

use std::collections::BTreeMap;

use ecnp_core::arch::{ArchKind, Norm};
use ecnp_core::results::{ExperimentResult, ResultRow, RowCondition};
use ecnp_core::stats::{mean, sample_std};

use super::cells::*;
use super::robot::robot_attempts_table;
use crate::table::Table;

/// Two results of the same grid measured under different settings (the fidelity studies), side by
/// side: for each condition and σ, R(σ) under `before` and `after` (mean ± std over the seeds both
/// have), their difference, and the clean accuracy and boundary-0 RMS of the models. Only raw-σ rows
/// at the paper's own budget are compared; `seeds` restricts both sides (e.g. to seed 42).
pub fn compare_table(
    title: &str,
    before: (&str, &ExperimentResult),
    after: (&str, &ExperimentResult),
    sigmas: &[f64],
    seeds: Option<&[u64]>,
) -> Table {
    let (bl, b) = before;
    let (al, a) = after;
    let keep = |r: &&ResultRow| {
        !r.snr_matched
            && r.e0.is_none_or(|e| e == 64.0 || e == 1.0)
            && seeds.is_none_or(|s| s.contains(&r.seed))
    };
    let rows_of =
        |x: &ExperimentResult| -> Vec<ResultRow> { x.rows.iter().filter(keep).cloned().collect() };
    let (rb, ra) = (rows_of(b), rows_of(a));
    let rms0 =
        |x: &ExperimentResult, rows: &[ResultRow], c: RowCondition, n: Option<Norm>| -> Vec<f64> {
            let keys = distinct_values(
                rows.iter()
                    .filter(|r| r.condition == c && r.norm == n)
                    .map(|r| r.model_key.clone()),
            );
            keys.iter()
                .filter_map(|k| x.boundary_rms.get(k).and_then(|v| v.first().copied()))
                .collect()
        };
    let clean = |rows: &[ResultRow], c: RowCondition, n: Option<Norm>| -> Vec<f64> {
        rows.iter()
            .filter(|r| r.condition == c && r.norm == n && r.level == 0.0)
            .map(|r| r.clean_accuracy)
            .collect()
    };
    let at = |rows: &[ResultRow], c: RowCondition, n: Option<Norm>, sigma: f64| -> Vec<f64> {
        rows.iter()
            .filter(|r| r.condition == c && r.norm == n && r.level == sigma)
            .map(|r| r.retained)
            .collect()
    };
    let text = |v: &[f64], digits: usize| -> String {
        match (mean(v), v.len()) {
            (Ok(m), 1) => format!("{m:.digits$}"),
            (Ok(m), _) => format!(
                "{m:.digits$} ± {:.digits$}",
                sample_std(v).unwrap_or(f64::NAN)
            ),
            _ => "—".into(),
        }
    };
    let mut header = vec!["condition".to_string()];
    if rb.iter().chain(&ra).any(|r| r.norm.is_some()) {
        header.push("norm".into());
    }
    let with_norm = header.len() == 2;
    for s in sigmas {
        header.extend([
            format!("R({s}) {bl}"),
            format!("R({s}) {al}"),
            "Δ pp".into(),
        ]);
    }
    header.extend([
        format!("clean % {bl}"),
        format!("clean % {al}"),
        format!("boundary RMS {bl}"),
        format!("boundary RMS {al}"),
    ]);
    let mut rows = vec![];
    for (c, n) in distinct_values(rb.iter().chain(&ra).map(|r| (r.condition, r.norm))) {
        let mut line = vec![c.name().to_string()];
        if with_norm {
            line.push(n.map_or("", Norm::name).into());
        }
        for &s in sigmas {
            let (vb, va) = (at(&rb, c, n, s), at(&ra, c, n, s));
            line.push(text(&vb, 1));
            line.push(text(&va, 1));
            line.push(match (mean(&vb), mean(&va)) {
                (Ok(x), Ok(y)) => format!("{:+.1}", y - x),
                _ => "—".into(),
            });
        }
        line.push(text(&clean(&rb, c, n), 1));
        line.push(text(&clean(&ra, c, n), 1));
        line.push(text(&rms0(b, &rb, c, n), 4));
        line.push(text(&rms0(a, &ra, c, n), 4));
        rows.push(line);
    }
    let seeds_used = distinct_values(rb.iter().chain(&ra).map(|r| r.seed));
    let mut notes = vec![format!(
        "{bl}: {} (init {}) · {al}: {} (init {}) · seeds {:?} · retained % mean ± std over seeds; Δ = {al} − {bl}",
        b.experiment, b.init, a.experiment, a.init, seeds_used
    )];
    notes.extend(crate::tables::notes(a).into_iter().skip(1));
    notes.push("boundary RMS: the clean per-dimension RMS at the first boundary (the scale a fixed σ meets), mean over test images, then over seeds".into());
    Table {
        title: title.into(),
        notes,
        header,
        rows,
    }
}

/// The paper's Table 1 from our models: trainable parameters by condition and pipeline depth over
/// every pipeline result among `results`, the paper's counts beside (its `parameters` points).
pub fn parameters_table(results: &[&ExperimentResult]) -> Option<Table> {
    let mut ours: BTreeMap<(String, usize), Vec<i64>> = BTreeMap::new();
    let mut paper: BTreeMap<(String, usize), f64> = BTreeMap::new();
    let mut order: Vec<String> = vec![];
    for r in results {
        for row in r.rows.iter().filter(|x| x.arch == Some(ArchKind::Pipeline)) {
            let (Some(d), Some(n)) = (row.depth, r.parameters.get(&row.model_key)) else {
                continue;
            };
            let v = ours
                .entry((row.condition.name().to_string(), d))
                .or_default();
            if !v.contains(n) {
                v.push(*n);
            }
            if !order.iter().any(|c| c == row.condition.name()) {
                order.push(row.condition.name().into());
            }
        }
        for p in r.paper.iter().filter(|p| p.noise == "parameters") {
            if let Some(d) = p.depth {
                paper.insert((p.condition.clone(), d), p.retained);
                if !order.contains(&p.condition) {
                    order.push(p.condition.clone());
                }
            }
        }
    }
    if ours.is_empty() {
        return None;
    }
    let mut depths: Vec<usize> = ours.keys().chain(paper.keys()).map(|(_, d)| *d).collect();
    depths.sort();
    depths.dedup();
    let mut header = vec!["condition".to_string()];
    for d in &depths {
        header.push(format!("depth {d} (ours)"));
        header.push(format!("depth {d} (paper)"));
    }
    let count = |n: i64| {
        let s = n.to_string();
        let mut out = String::new();
        for (i, ch) in s.chars().enumerate() {
            if i > 0 && (s.len() - i).is_multiple_of(3) {
                out.push(',');
            }
            out.push(ch);
        }
        out
    };
    let rows = order
        .iter()
        .map(|c| {
            let mut line = vec![c.clone()];
            for d in &depths {
                line.push(match ours.get(&(c.clone(), *d)).map(Vec::as_slice) {
                    Some([n]) => count(*n),
                    Some(v) if !v.is_empty() => format!(
                        "varies: {}",
                        v.iter().map(|n| count(*n)).collect::<Vec<_>>().join(", ")
                    ),
                    _ => "–".into(),
                });
                line.push(
                    paper
                        .get(&(c.clone(), *d))
                        .map(|p| count(*p as i64))
                        .unwrap_or("–".into()),
                );
            }
            line
        })
        .collect();
    let notes = vec![
        "trainable parameters of the models trained here (BatchNorm's weight and bias counted, running statistics not); – : not trained / not reported".into(),
    ];
    Some(Table {
        title: "Table 1: parameters by condition and depth".into(),
        notes,
        header,
        rows,
    })
}

/// One side of a [`Comparison`].
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Side {
    /// The experiment whose result it is.
    pub experiment: String,
    /// Its name in the table's columns.
    pub label: String,
}

/// Two results of the same grid under different settings, side by side (`comparisons.toml`).
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Comparison {
    /// The table's title.
    pub title: String,
    /// The setting compared from.
    pub before: Side,
    /// The setting compared to.
    pub after: Side,
    /// The σ columns.
    pub sigmas: Vec<f64>,
    /// The seeds both sides are restricted to (all they share when absent).
    pub seeds: Option<Vec<u64>>,
}

/// The shipped comparisons, in order (a test checks they parse and name registry experiments).
pub fn comparisons() -> Vec<Comparison> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct File {
        comparison: Vec<Comparison>,
    }
    let file: File = toml::from_str(include_str!("comparisons.toml"))
        .expect("comparisons.toml parses (a test checks it)");
    file.comparison
}

/// The tables built from several results: the paper's Table 1, Experiment 5 under each attempt
/// bound, then each of [`comparisons`] whose two results are among `runs` at one preset. Each
/// comparison uses the most faithful preset that has both sides; two presets are never mixed in
/// one table.
pub fn comparison_tables(runs: &crate::runs::Runs) -> Vec<Table> {
    let best = runs.best();
    let vision: Vec<&ExperimentResult> = best.values().filter_map(|r| r.as_vision()).collect();
    let mut v: Vec<Table> = parameters_table(&vision).into_iter().collect();
    let presets = runs.presets();
    // Experiment 5's runs under each max_attempts (the main run among them or not: the sensitivity
    // runs alone are several), at the most faithful preset that has more than one.
    let is_robot = |x: &ecnp_core::results::RobotResult| {
        x.experiment == "exp5" || x.experiment.starts_with("exp5_attempts")
    };
    let robots_at = |p: &String| -> Vec<&ecnp_core::results::RobotResult> {
        runs.all
            .iter()
            .filter_map(|r| r.as_robot())
            .filter(|x| is_robot(x) && &x.preset == p)
            .collect()
    };
    if let Some(robots) = presets.iter().map(robots_at).find(|r| r.len() > 1) {
        v.push(robot_attempts_table(&robots));
    }
    let pair = |a: &str, b: &str| {
        presets.iter().find_map(|p| {
            let find = |id: &str| {
                runs.all
                    .iter()
                    .filter_map(|r| r.as_vision())
                    .find(|v| v.experiment == id && &v.preset == p)
            };
            Some((find(a)?, find(b)?))
        })
    };
    for c in comparisons() {
        if let Some((before, after)) = pair(&c.before.experiment, &c.after.experiment) {
            let (b, a) = (
                (c.before.label.as_str(), before),
                (c.after.label.as_str(), after),
            );
            v.push(compare_table(&c.title, b, a, &c.sigmas, c.seeds.as_deref()));
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{result, row};
    use ecnp_core::results::PaperPoint;

    #[test]
    fn parameters_table_puts_our_counts_beside_the_papers() {
        let mut r = result(vec![
            row("baseline", 1, 0.0, 100.0),
            row("baseline", 2, 0.0, 100.0),
            row("conservation", 1, 0.0, 100.0),
        ]);
        r.parameters.insert("baseline1".into(), 61_578);
        r.parameters.insert("baseline2".into(), 61_578);
        r.parameters.insert("conservation1".into(), 61_000);
        r.paper.push(PaperPoint {
            condition: "baseline".into(),
            depth: Some(2),
            norm: None,
            noise: "parameters".into(),
            sigma: 0.0,
            retained: 61_578.0,
            std: None,
        });
        let t = parameters_table(&[&r]).unwrap();
        assert_eq!(t.header, ["condition", "depth 2 (ours)", "depth 2 (paper)"]);
        assert_eq!(
            t.rows,
            vec![
                vec!["baseline", "61,578", "61,578"],
                vec!["conservation", "61,000", "–"]
            ]
        );
        assert!(parameters_table(&[&result(vec![])]).is_none());
    }

    #[test]
    fn the_comparisons_name_experiments_of_the_registry() {
        let c = comparisons();
        assert_eq!(c.len(), 2);
        for x in &c {
            for side in [&x.before, &x.after] {
                assert!(
                    ecnp_core::registry::find(&side.experiment).is_ok(),
                    "{}",
                    side.experiment
                );
            }
        }
        assert_eq!(
            (c[1].after.experiment.as_str(), c[1].seeds.as_deref()),
            ("schedule", Some(&[42][..]))
        );
    }

    #[test]
    fn compare_table_puts_two_settings_side_by_side() {
        let before = result(vec![
            row("baseline", 1, 0.0, 100.0),
            row("baseline", 1, 0.2, 40.0),
            row("baseline", 2, 0.2, 50.0),
        ]);
        let mut after = result(vec![
            row("baseline", 1, 0.0, 100.0),
            row("baseline", 1, 0.2, 60.0),
            row("baseline", 2, 0.2, 70.0),
        ]);
        after
            .boundary_rms
            .insert("baseline1".into(), vec![0.5, 0.25]);
        after.init = "pytorch".into();
        let t = compare_table("cmp", ("tch", &before), ("pytorch", &after), &[0.2], None);
        assert_eq!(
            t.header[1..4],
            [
                "R(0.2) tch".to_string(),
                "R(0.2) pytorch".into(),
                "Δ pp".into()
            ]
        );
        assert_eq!(
            t.rows,
            vec![vec![
                "baseline",
                "45.0 ± 7.1",
                "65.0 ± 7.1",
                "+20.0",
                "80.0",
                "80.0",
                "—",
                "0.5000"
            ]]
        );
        let one = compare_table("cmp", ("a", &before), ("b", &after), &[0.2], Some(&[2]));
        assert_eq!(
            one.rows[0][1..4],
            ["50.0".to_string(), "70.0".into(), "+20.0".into()]
        );
    }
}
