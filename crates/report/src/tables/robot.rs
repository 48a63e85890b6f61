//! Experiment 5's tables: successes per cell with the paper's counts, per run, per attempt budget.

use super::cells::{distinct_values, sigma_key};
use crate::table::Table;

/// The heading of a cell's level: the oracle's σ in metres, or a camera error source's level in
/// the source's own unit (said in the experiment's file).
fn level_heading(r: &ecnp_core::results::RobotResult) -> String {
    let oracle = r.cells.iter().all(|c| {
        c.noise == "none" || ecnp_core::position::PositionNoiseKind::from_name(&c.noise).is_some()
    });
    if oracle { "σ (m)" } else { "level" }.to_string()
}

/// Table 7's layout: successes per noise kind and σ, off vs conservation, the gap, Wilson 95%
/// intervals, the paper's counts beside ours.
pub fn robot_table(r: &ecnp_core::results::RobotResult) -> Table {
    let level = level_heading(r);
    let header = [
        "noise",
        level.as_str(),
        "off (ours)",
        "conservation (ours)",
        "gap pp (ours)",
        "off (paper)",
        "conservation (paper)",
        "gap pp (paper)",
    ]
    .map(String::from)
    .to_vec();
    let find = |noise: &str, sigma: f64, seam: &str| {
        r.cells
            .iter()
            .find(|c| c.noise == noise && sigma_key(c.sigma) == sigma_key(sigma) && c.seam == seam)
    };
    let pfind = |noise: &str, sigma: f64, seam: &str| {
        r.paper
            .iter()
            .find(|c| c.noise == noise && sigma_key(c.sigma) == sigma_key(sigma) && c.seam == seam)
    };
    let rate = |s: u64, n: u64| {
        if n == 0 {
            0.0
        } else {
            100.0 * s as f64 / n as f64
        }
    };
    let mut rows = vec![];
    let groups = {
        let mut g: Vec<(String, f64)> = vec![];
        for c in &r.cells {
            if !g
                .iter()
                .any(|(n, s)| *n == c.noise && sigma_key(*s) == sigma_key(c.sigma))
            {
                g.push((c.noise.clone(), c.sigma));
            }
        }
        g
    };
    for (noise, sigma) in groups {
        let (off, con) = (
            find(&noise, sigma, "off"),
            find(&noise, sigma, "conservation"),
        );
        let ours = |c: Option<&ecnp_core::results::RobotCell>| match c {
            Some(c) => format!(
                "{}/{} [{:.0}–{:.0}%]",
                c.successes,
                c.trials,
                100.0 * c.wilson_lo,
                100.0 * c.wilson_hi
            ),
            None => "–".into(),
        };
        let gap = match (off, con) {
            (Some(a), Some(b)) => format!(
                "{:+.1}",
                rate(b.successes, b.trials) - rate(a.successes, a.trials)
            ),
            _ => "–".into(),
        };
        let (po, pc) = (
            pfind(&noise, sigma, "off"),
            pfind(&noise, sigma, "conservation"),
        );
        let paper = |c: Option<&ecnp_core::results::RobotPaperPoint>| {
            c.map(|c| format!("{}/{}", c.successes, c.trials))
                .unwrap_or("–".into())
        };
        let pgap = match (po, pc) {
            (Some(a), Some(b)) => format!(
                "{:+.1}",
                rate(b.successes, b.trials) - rate(a.successes, a.trials)
            ),
            _ => "–".into(),
        };
        rows.push(vec![
            noise.clone(),
            sigma_key(sigma),
            ours(off),
            ours(con),
            gap,
            paper(po),
            paper(pc),
            pgap,
        ]);
    }
    let notes = vec![
        format!(
            "preset: {} · n = {} runs (seeds {}) × {} trials per cell · E0 = {:.4} m² from p_clean = ({:.3}, {:.3}, {:.3}) · up to {} grasp attempts per trial",
            r.preset,
            r.seeds.len(),
            r.seeds.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", "),
            r.trials_per_run,
            r.e0,
            r.p_clean[0],
            r.p_clean[1],
            r.p_clean[2],
            r.max_attempts
        ),
        if r.preset_changes.is_empty() {
            "the paper's protocol, unchanged".into()
        } else {
            format!("preset changes vs the paper: {}", r.preset_changes.join("; "))
        },
        "success = the sequencer's verified grasp (test-lift and post-lift checks); [..] = Wilson 95% interval".into(),
    ];
    Table {
        title: r.title.clone(),
        notes,
        header,
        rows,
    }
}

/// Experiment 5 run by run: for each noise and σ, the gap (conservation − off, pp) in every run
/// (seed) and how many runs are positive, the evidence behind the paper's "all three cells
/// positive in all three runs" for depth drift.
pub fn robot_runs_table(r: &ecnp_core::results::RobotResult) -> Table {
    let mut header = vec!["noise".to_string(), level_heading(r)];
    for s in &r.seeds {
        header.push(format!("run {s}: off / cons (gap pp)"));
    }
    header.push("runs with gap > 0".into());
    let mut rows = vec![];
    for off in r.cells.iter().filter(|c| c.seam == "off") {
        let Some(con) = r.cells.iter().find(|c| {
            c.seam == "conservation"
                && c.noise == off.noise
                && sigma_key(c.sigma) == sigma_key(off.sigma)
        }) else {
            continue;
        };
        let mut line = vec![off.noise.clone(), sigma_key(off.sigma)];
        let mut positive = 0;
        for (a, b) in off.per_run.iter().zip(&con.per_run) {
            let gap = 100.0 * (*b as f64 - *a as f64) / r.trials_per_run as f64;
            positive += usize::from(gap > 0.0);
            line.push(format!("{a} / {b} ({gap:+.1})"));
        }
        line.push(format!(
            "{positive}/{}",
            off.per_run.len().min(con.per_run.len())
        ));
        rows.push(line);
    }
    let notes = vec![format!(
        "preset: {} · {} trials per cell per run · successes per run, off / conservation",
        r.preset, r.trials_per_run
    )];
    Table {
        title: "Experiment 5 per run: the conservation gap in each run".into(),
        notes,
        header,
        rows,
    }
}

/// A workspace grid's table: per noise kind and σ, seam off's verified grasps and each
/// calibration strategy's beside it with its gap (pp), the cube anywhere in the region; the notes
/// say what each strategy uses.
pub fn robot_workspace_table(r: &ecnp_core::results::RobotResult) -> Table {
    let strategies: Vec<(String, String)> = r
        .workspace
        .as_ref()
        .map(|w| w.strategies.clone())
        .unwrap_or_default();
    let mut header = vec!["noise".to_string(), level_heading(r), "off".into()];
    header.extend(strategies.iter().map(|(s, _)| format!("{s} (gap pp)")));
    let rate =
        |c: &ecnp_core::results::RobotCell| 100.0 * c.successes as f64 / c.trials.max(1) as f64;
    let groups = distinct_values(r.cells.iter().map(|c| (c.noise.clone(), c.sigma.to_bits())));
    let rows = groups
        .iter()
        .map(|(noise, bits)| {
            let sigma = f64::from_bits(*bits);
            let f = |seam: &str| {
                r.cells.iter().find(|c| {
                    c.noise == *noise && sigma_key(c.sigma) == sigma_key(sigma) && c.seam == seam
                })
            };
            let off = f("off");
            let mut line = vec![
                noise.clone(),
                sigma_key(sigma),
                off.map(|c| format!("{}/{}", c.successes, c.trials))
                    .unwrap_or("–".into()),
            ];
            line.extend(strategies.iter().map(|(s, _)| match (off, f(s)) {
                (Some(a), Some(b)) => {
                    format!("{}/{} ({:+.1})", b.successes, b.trials, rate(b) - rate(a))
                }
                (None, Some(b)) => format!("{}/{}", b.successes, b.trials),
                _ => "–".into(),
            }));
            line
        })
        .collect();
    let mut notes = vec![];
    if let Some(w) = &r.workspace {
        let e0 =
            w.e0.map(|e| {
                format!(
                    " · the workspace strategy's E0 = {e:.4} m² over {} clean perceptions",
                    w.calibration_poses
                )
            })
            .unwrap_or_default();
        notes.push(format!(
            "preset: {} · n = {} runs × {} trials per cell, each trial's cube at its own pose in {} (the same poses for every cell and seam: paired) · E0 at the scene's cube {:.4} m²{e0}",
            r.preset,
            r.seeds.len(),
            r.trials_per_run,
            w.region,
            r.e0
        ));
    }
    notes.extend(strategies.iter().map(|(s, uses)| format!("{s}: {uses}")));
    notes.extend(workspace_reading(r, &strategies));
    Table {
        title: r.title.clone(),
        notes,
        header,
        rows,
    }
}

/// What a user reads off a workspace grid, computed from its cells: per strategy, the clean grasps
/// kept and the depth-drift gap over off pooled over σ (the paper's headline robot claim).
fn workspace_reading(
    r: &ecnp_core::results::RobotResult,
    strategies: &[(String, String)],
) -> Option<String> {
    let pooled = |noise: &str, seam: &str| {
        let cells = r
            .cells
            .iter()
            .filter(|c| c.noise == noise && c.seam == seam);
        cells.fold((0, 0), |(s, n), c| (s + c.successes, n + c.trials))
    };
    let rate = |(s, n): (u64, u64)| 100.0 * s as f64 / n.max(1) as f64;
    let (clean_off, drift_off) = (pooled("none", "off"), pooled("depth_drift", "off"));
    if clean_off.1 == 0 || drift_off.1 == 0 {
        return None;
    }
    let each: Vec<String> = strategies
        .iter()
        .map(|(s, _)| {
            let (clean, drift) = (pooled("none", s), pooled("depth_drift", s));
            format!(
                "{s} {}/{} clean, {:+.1} pp on depth drift",
                clean.0,
                clean.1,
                rate(drift) - rate(drift_off)
            )
        })
        .collect();
    Some(format!(
        "reading: off grasps {}/{} clean cubes; a strategy that calibrates once puts a clean target on one sphere for every pose, one per object keeps it where it is: {}",
        clean_off.0,
        clean_off.1,
        each.join("; ")
    ))
}

/// What a user should do at a 3-D seam, read off a workspace grid: per conservation strategy,
/// what its calibration uses, the clean grasps it keeps against off's, and its paired gap over
/// off (pooled over σ, paired Newcombe 95 %) on depth drift and on Gaussian noise; then which
/// strategies keep every clean grasp off keeps and help on depth drift (the interval above
/// zero), and which lose clean grasps (their clean interval below zero). None for a result with no
/// workspace or no pairs.
pub fn workspace_advice(r: &ecnp_core::results::RobotResult) -> Option<String> {
    use ecnp_core::stats::{PairCounts, newcombe_paired_ci};
    let w = r.workspace.as_ref()?;
    let pooled = |noise: &str, seam: &str| {
        let cells = r
            .pairs
            .iter()
            .filter(|p| p.noise == noise && p.second == seam);
        cells.fold(None, |a: Option<PairCounts>, p| {
            Some(a.map_or(p.counts, |a| a.plus(p.counts)))
        })
    };
    let gap = |p: PairCounts| {
        let n = p.n().max(1) as f64;
        let theta = 100.0 * (p.second_only as f64 - p.first_only as f64) / n;
        newcombe_paired_ci(p, 0.95)
            .ok()
            .map(|(lo, hi)| (theta, 100.0 * lo, 100.0 * hi))
    };
    let words = |g: Option<(f64, f64, f64)>| {
        g.map_or("–".into(), |(t, lo, hi)| {
            format!("{t:+.1} pp [{lo:+.1}, {hi:+.1}]")
        })
    };
    let (mut each, mut helps, mut loses) = (vec![], vec![], vec![]);
    for (seam, uses) in &w.strategies {
        let (clean, drift, gauss) = (
            pooled("none", seam),
            pooled("depth_drift", seam),
            pooled("gaussian", seam).and_then(gap),
        );
        let Some(clean) = clean else { continue };
        let kept = |p: PairCounts| {
            format!(
                "{}/{} clean grasps (off {})",
                p.both + p.second_only,
                p.n(),
                p.both + p.first_only
            )
        };
        let (clean_gap, drift_gap) = (gap(clean), drift.and_then(gap));
        each.push(format!(
            "{seam} ({uses}): {}, depth drift {}, Gaussian {}",
            kept(clean),
            words(drift_gap),
            words(gauss)
        ));
        if clean_gap.is_some_and(|g| g.2 < 0.0) {
            loses.push(seam.as_str());
        } else if clean.first_only == 0 && drift_gap.is_some_and(|g| g.1 > 0.0) {
            helps.push(seam.as_str());
        }
    }
    if each.is_empty() {
        return None;
    }
    let list = |v: &[&str]| {
        if v.is_empty() {
            "none".to_string()
        } else {
            v.join(", ")
        }
    };
    Some(format!(
        "At a 3-D seam, read off {} (each strategy paired with off, pooled over σ, 95 %): {}. Keep every clean grasp and help on depth drift: {}. Lose clean grasps, so do not use: {}.",
        r.experiment,
        each.join("; "),
        list(&helps),
        list(&loses)
    ))
}

/// A camera's perception errors per error source and level, beside the success rates: how often
/// the first look saw no cube, the bias and RMS of where it put the cube, and how much of the error
/// was radial (which conservation removes) rather than tangential (which it keeps).
pub fn perception_table(r: &ecnp_core::results::RobotResult) -> Table {
    let header = [
        "source",
        "level",
        "first looks blind",
        "bias x, y, z (mm)",
        "RMS error (mm)",
        "radial share",
        "off",
        "conservation",
        "gap pp",
    ]
    .map(String::from)
    .to_vec();
    let rate =
        |c: &ecnp_core::results::RobotCell| 100.0 * c.successes as f64 / c.trials.max(1) as f64;
    let seen = |p: &ecnp_core::results::PerceptionErrors, text: String| {
        if p.looks == 0 {
            "–".to_string()
        } else {
            text
        }
    };
    let rows = r
        .perception
        .iter()
        .map(|p| {
            let f = |seam: &str| {
                r.cells.iter().find(|c| {
                    c.noise == p.noise && sigma_key(c.sigma) == sigma_key(p.sigma) && c.seam == seam
                })
            };
            let (off, con) = (f("off"), f("conservation"));
            let share = |c: Option<&ecnp_core::results::RobotCell>| {
                c.map(|c| format!("{}/{}", c.successes, c.trials))
                    .unwrap_or("–".into())
            };
            let gap = match (off, con) {
                (Some(a), Some(b)) => format!("{:+.1}", rate(b) - rate(a)),
                _ => "–".into(),
            };
            vec![
                p.noise.clone(),
                sigma_key(p.sigma),
                format!("{}/{}", p.blind, p.blind + p.looks),
                // A cell whose every first look was blind has no error to show.
                seen(
                    p,
                    format!(
                        "{:+.1}, {:+.1}, {:+.1}",
                        1e3 * p.bias[0],
                        1e3 * p.bias[1],
                        1e3 * p.bias[2]
                    ),
                ),
                seen(p, format!("{:.1}", 1e3 * p.rms)),
                seen(p, format!("{:.2}", p.radial_share)),
                share(off),
                share(con),
                gap,
            ]
        })
        .collect();
    let notes = vec![
        format!("preset: {} · the first look of every seam-off trial ({} runs × {} per cell), the cube at rest, against the simulator's resting centre", r.preset, r.seeds.len(), r.trials_per_run),
        "radial share: the part of the mean squared error along the cube's direction from the robot's base frame origin, which conservation's rescaling to ‖p‖ = √E0 removes to first order".into(),
    ];
    Table {
        title: format!("{}: where perception put the cube", r.experiment),
        notes,
        header,
        rows,
    }
}

/// A camera's coverage map: a row per yaw and y, a column per x, the clean error in mm with the
/// top-face points seen ("–": no cube found, why in the notes).
pub fn coverage_table(map: &ecnp_core::results::CoverageMap) -> Table {
    // Positions to the centimetre: a grid's steps are added, not read from a list.
    let m = |v: f64| format!("{v:.2}");
    let xs = distinct_values(map.looks.iter().map(|l| m(l.at[0])));
    let mut header = vec!["yaw (°)".to_string(), "y \\ x (m)".into()];
    header.extend(xs.iter().cloned());
    let mut rows: Vec<Vec<String>> = vec![];
    for l in &map.looks {
        let (yaw, y) = (format!("{:+.0}", l.yaw_deg), m(l.at[1]));
        if rows.last().is_none_or(|r| r[0] != yaw || r[1] != y) {
            rows.push([vec![yaw, y], vec!["?".to_string(); xs.len()]].concat());
        }
        let column = 2 + xs
            .iter()
            .position(|x| *x == m(l.at[0]))
            .expect("every x is a column");
        rows.last_mut().expect("a row was pushed")[column] = match l.error {
            Some(e) => format!("{:.2} ({})", e * 1e3, l.top_points),
            None => "–".into(),
        };
    }
    let (worst, blind) = map.worst();
    let mut notes = vec![
        format!(
            "{} · a {:.0} cm grid, {} looks, the cube resting clean at each pose",
            map.camera,
            map.step * 100.0,
            map.looks.len()
        ),
        format!(
            "worst clean error {:.2} mm where a cube was found; {blind} look(s) found none",
            worst * 1e3
        ),
    ];
    notes.extend(map.looks.iter().filter_map(|l| {
        l.not_seen.as_ref().map(|why| {
            format!(
                "({}, {}) at {:+.0}°: {why}",
                m(l.at[0]),
                m(l.at[1]),
                l.yaw_deg
            )
        })
    }));
    Table {
        title:
            "The camera's coverage of the region: clean perception error, mm (top-face points seen)"
                .into(),
        notes,
        header,
        rows,
    }
}

/// Experiment 5's sensitivity to the grasp attempts allowed per trial: for each noise and σ,
/// off / conservation successes and the gap under every `max_attempts` among `runs` (the main run
/// and its `exp5_attempts<n>` runs), in attempt order.
pub fn robot_attempts_table(runs: &[&ecnp_core::results::RobotResult]) -> Table {
    let mut runs: Vec<_> = runs.to_vec();
    runs.sort_by_key(|r| r.max_attempts);
    let mut header = vec!["noise".to_string(), "σ (m)".into()];
    for r in &runs {
        header.push(format!(
            "max_attempts {}: off / cons (gap pp)",
            r.max_attempts
        ));
    }
    let cells = |r: &ecnp_core::results::RobotResult, noise: &str, sigma: f64| {
        let f = |seam: &str| {
            r.cells.iter().find(|c| {
                c.noise == noise && sigma_key(c.sigma) == sigma_key(sigma) && c.seam == seam
            })
        };
        match (f("off"), f("conservation")) {
            (Some(a), Some(b)) => {
                let rate = |c: &ecnp_core::results::RobotCell| {
                    100.0 * c.successes as f64 / c.trials.max(1) as f64
                };
                format!(
                    "{}/{} / {}/{} ({:+.1})",
                    a.successes,
                    a.trials,
                    b.successes,
                    b.trials,
                    rate(b) - rate(a)
                )
            }
            _ => "–".into(),
        }
    };
    let groups = runs
        .first()
        .map(|r| distinct_values(r.cells.iter().map(|c| (c.noise.clone(), c.sigma.to_bits()))))
        .unwrap_or_default();
    let rows = groups
        .iter()
        .map(|(n, s)| {
            let mut line = vec![n.clone(), sigma_key(f64::from_bits(*s))];
            line.extend(runs.iter().map(|r| cells(r, n, f64::from_bits(*s))));
            line
        })
        .collect();
    let notes = vec![format!(
        "preset: {} · the same trials (seeds, noise draws) under each max_attempts; the protocol's value is exp5.toml's, the others are a sensitivity table, not a tuning",
        runs.first().map(|r| r.preset.as_str()).unwrap_or("")
    )];
    Table {
        title: "Experiment 5: success vs grasp attempts allowed per trial".into(),
        notes,
        header,
        rows,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tables::comparison_tables;
    use ecnp_core::results::AnyResult;

    #[test]
    fn a_camera_result_shows_its_levels_and_where_perception_put_the_cube() {
        use ecnp_core::results::{PerceptionErrors, RobotCell};
        let cell = |noise: &str, seam: &str, successes: u64| RobotCell {
            noise: noise.into(),
            sigma: 10.0,
            seam: seam.into(),
            successes,
            trials: 90,
            per_run: vec![successes],
            placed: 0,
            mean_attempts: 1.0,
            wilson_lo: 0.0,
            wilson_hi: 1.0,
        };
        let cells = vec![
            cell("extrinsic_translation", "off", 64),
            cell("extrinsic_translation", "conservation", 73),
            cell("quantisation", "off", 0),
            cell("quantisation", "conservation", 0),
        ];
        let mut r = crate::fixtures::robot_result("quick", 30, cells, vec![]);
        let errors = |noise: &str, looks: u64| PerceptionErrors {
            noise: noise.into(),
            sigma: 10.0,
            looks,
            blind: 90 - looks,
            bias: [0.0019, -0.0026, 0.0017],
            rms: 0.0189,
            radial_share: 0.32,
        };
        r.perception = vec![
            errors("extrinsic_translation", 90),
            errors("quantisation", 0),
        ];
        assert_eq!(
            robot_table(&r).header[1],
            "level",
            "a source's level is not a σ in metres"
        );
        let t = perception_table(&r);
        assert_eq!(
            t.rows[0],
            [
                "extrinsic_translation",
                "10",
                "0/90",
                "+1.9, -2.6, +1.7",
                "18.9",
                "0.32",
                "64/90",
                "73/90",
                "+10.0"
            ]
        );
        // Every first look blind: no error to show.
        assert_eq!(t.rows[1][2..6], ["90/90", "–", "–", "–"]);
        // The oracle's cells keep their σ in metres.
        r.cells.iter_mut().for_each(|c| c.noise = "gaussian".into());
        assert_eq!(robot_table(&r).header[1], "σ (m)");
    }

    #[test]
    fn robot_runs_table_counts_positive_runs() {
        use ecnp_core::results::{RobotCell, RobotResult};
        let cell = |seam: &str, per_run: Vec<u64>| RobotCell {
            noise: "depth_drift".into(),
            sigma: 0.04,
            seam: seam.into(),
            successes: per_run.iter().sum(),
            trials: 30,
            per_run,
            placed: 0,
            mean_attempts: 1.0,
            wilson_lo: 0.0,
            wilson_hi: 1.0,
        };
        let r = crate::fixtures::robot_result(
            "quick",
            10,
            vec![
                cell("off", vec![5, 6, 7]),
                cell("conservation", vec![7, 6, 9]),
            ],
            vec![],
        );
        let t = robot_runs_table(&r);
        assert_eq!(
            t.rows,
            vec![vec![
                "depth_drift",
                "0.04",
                "5 / 7 (+20.0)",
                "6 / 6 (+0.0)",
                "7 / 9 (+20.0)",
                "2/3"
            ]]
        );
        let mut one = r.clone();
        one.max_attempts = 1;
        one.cells[1].successes = 15;
        let t = robot_attempts_table(&[&r, &one]);
        assert_eq!(t.header[2], "max_attempts 1: off / cons (gap pp)");
        assert_eq!(
            t.rows,
            vec![vec![
                "depth_drift",
                "0.04",
                "18/30 / 15/30 (-10.0)",
                "18/30 / 22/30 (+13.3)"
            ]]
        );
        // Among the comparisons: with the main run, and with the sensitivity runs alone (what
        // `reproduce exp5_attempts` holds); one run alone has nothing to compare.
        let runs = |v: Vec<RobotResult>| {
            crate::runs::Runs::from_results(
                std::path::Path::new("r"),
                v.into_iter().map(AnyResult::Robot).collect(),
            )
        };
        let attempts = |t: &[Table]| {
            t.iter()
                .filter(|t| t.title.contains("grasp attempts allowed"))
                .count()
        };
        let (mut a1, mut a3) = (one.clone(), r.clone());
        (a1.experiment, a3.experiment, a3.max_attempts) =
            ("exp5_attempts1".into(), "exp5_attempts3".into(), 3);
        assert_eq!(
            attempts(&comparison_tables(&runs(vec![r.clone(), one.clone()]))),
            1
        );
        assert_eq!(attempts(&comparison_tables(&runs(vec![a1, a3]))), 1);
        assert_eq!(attempts(&comparison_tables(&runs(vec![r.clone()]))), 0);
    }

    #[test]
    fn a_workspace_result_shows_every_strategy_beside_off_and_says_what_each_uses() {
        use ecnp_core::results::RobotWorkspace;
        let cell = |seam: &str, successes: u64| {
            crate::fixtures::robot_cell("depth_drift", 0.04, seam, successes)
        };
        let mut r = crate::fixtures::robot_result(
            "quick",
            30,
            vec![
                cell("off", 45),
                cell("conservation_oracle", 63),
                cell("conservation_workspace", 9),
            ],
            vec![],
        );
        r.workspace = Some(RobotWorkspace {
            region: "x 0.4 to 0.6 m, y -0.15 to 0.15 m, yaw ±15°".into(),
            e0: Some(0.4452),
            calibration_poses: 40,
            strategies: vec![
                ("conservation_oracle".into(), "the truth".into()),
                ("conservation_workspace".into(), "clean looks".into()),
            ],
            coverage: None,
        });
        let t = crate::catalogue::tables_of(&ecnp_core::results::AnyResult::Robot(r));
        assert_eq!(t.len(), 1);
        assert_eq!(
            t[0].header,
            [
                "noise",
                "σ (m)",
                "off",
                "conservation_oracle (gap pp)",
                "conservation_workspace (gap pp)"
            ]
        );
        assert_eq!(
            t[0].rows,
            [[
                "depth_drift",
                "0.04",
                "45/90",
                "63/90 (+20.0)",
                "9/90 (-40.0)"
            ]]
        );
        assert!(
            t[0].notes[0]
                .contains("the workspace strategy's E0 = 0.4452 m² over 40 clean perceptions"),
            "{}",
            t[0].notes[0]
        );
        assert_eq!(
            t[0].notes[1..3],
            [
                "conservation_oracle: the truth",
                "conservation_workspace: clean looks"
            ]
        );
        // No clean cell in this fixture: nothing to read off.
        assert_eq!(t[0].notes.len(), 3);
    }

    #[test]
    fn a_workspace_table_reads_off_what_each_strategy_keeps() {
        use crate::fixtures::robot_cell as cell;
        use ecnp_core::results::RobotWorkspace;
        let cells = vec![
            cell("none", 0.0, "off", 90),
            cell("none", 0.0, "conservation_workspace", 42),
            cell("depth_drift", 0.02, "off", 70),
            cell("depth_drift", 0.02, "conservation_workspace", 40),
            cell("depth_drift", 0.04, "off", 50),
            cell("depth_drift", 0.04, "conservation_workspace", 35),
        ];
        let mut r = crate::fixtures::robot_result("quick", 30, cells, vec![]);
        r.workspace = Some(RobotWorkspace {
            region: "r".into(),
            e0: None,
            calibration_poses: 40,
            strategies: vec![("conservation_workspace".into(), "u".into())],
            coverage: None,
        });
        let t = robot_workspace_table(&r);
        // Pooled over the two σ: 75 of 180 against 120 of 180, −25.0 pp.
        assert!(t.notes.last().unwrap().ends_with("off grasps 90/90 clean cubes; a strategy that calibrates once puts a clean target on one sphere for every pose, one per object keeps it where it is: conservation_workspace 42/90 clean, -25.0 pp on depth drift"), "{:?}", t.notes);
    }

    #[test]
    fn a_coverage_map_is_a_row_per_yaw_and_y_and_names_where_no_cube_was_found() {
        use ecnp_core::results::{CoverageLook, CoverageMap};
        let look = |x: f64, y: f64, yaw_deg: f64, error: Option<f64>| CoverageLook {
            at: [x, y],
            yaw_deg,
            error,
            top_points: if error.is_some() { 40 } else { 0 },
            not_seen: error.is_none().then(|| "no cube in view".into()),
        };
        let map = CoverageMap {
            camera: "camera at (0.5, 0.4, 1.3) m".into(),
            step: 0.05,
            looks: vec![
                look(0.4, -0.05, -15.0, Some(1.234e-3)),
                look(0.45, -0.05, -15.0, None),
                look(0.4, 0.0, -15.0, Some(0.5e-3)),
                look(0.45, 0.0, -15.0, Some(0.6e-3)),
                look(0.4, -0.05, 15.0, Some(1.9e-3)),
                look(0.45, -0.05, 15.0, Some(1.0e-3)),
            ],
        };
        let t = coverage_table(&map);
        assert_eq!(t.header, ["yaw (°)", "y \\ x (m)", "0.40", "0.45"]);
        assert_eq!(
            t.rows,
            [
                ["-15", "-0.05", "1.23 (40)", "–"],
                ["-15", "0.00", "0.50 (40)", "0.60 (40)"],
                ["+15", "-0.05", "1.90 (40)", "1.00 (40)"]
            ]
        );
        assert_eq!(
            t.notes[1],
            "worst clean error 1.90 mm where a cube was found; 1 look(s) found none"
        );
        assert_eq!(
            t.notes[0],
            "camera at (0.5, 0.4, 1.3) m · a 5 cm grid, 6 looks, the cube resting clean at each pose"
        );
        assert_eq!(t.notes[2], "(0.45, -0.05) at -15°: no cube in view");
    }

    #[test]
    fn the_advice_names_the_strategies_that_help_and_those_that_lose_clean_grasps() {
        use ecnp_core::results::{RobotPairs, RobotWorkspace};
        use ecnp_core::stats::PairCounts;
        let pair = |noise: &str, second: &str, both, first_only, second_only, neither| RobotPairs {
            noise: noise.into(),
            sigma: 0.02,
            first: "off".into(),
            second: second.into(),
            counts: PairCounts {
                both,
                first_only,
                second_only,
                neither,
            },
        };
        let mut r = crate::fixtures::robot_result("quick", 30, vec![], vec![]);
        r.workspace = Some(RobotWorkspace {
            region: "r".into(),
            e0: Some(0.44),
            calibration_poses: 40,
            strategies: vec![
                ("conservation_plane".into(), "the plane".into()),
                ("conservation_once".into(), "one E0".into()),
            ],
            coverage: None,
        });
        r.pairs = vec![
            pair("none", "conservation_plane", 90, 0, 0, 0),
            pair("depth_drift", "conservation_plane", 60, 2, 14, 14),
            pair("gaussian", "conservation_plane", 40, 5, 5, 40),
            pair("none", "conservation_once", 42, 48, 0, 0),
            pair("depth_drift", "conservation_once", 30, 30, 5, 25),
        ];
        let a = workspace_advice(&r).unwrap();
        // +12 pairs of 90 on depth drift: +13.3 pp, its interval above zero; half the clean grasps lost.
        assert!(a.contains("conservation_plane (the plane): 90/90 clean grasps (off 90), depth drift +13.3 pp ["), "{a}");
        assert!(
            a.contains(
                "conservation_once (one E0): 42/90 clean grasps (off 90), depth drift -27.8 pp ["
            ),
            "{a}"
        );
        assert!(a.contains(", Gaussian +0.0 pp ["), "{a}");
        assert!(a.ends_with("Keep every clean grasp and help on depth drift: conservation_plane. Lose clean grasps, so do not use: conservation_once."), "{a}");
        // A strategy that helps nowhere and loses nothing is named in neither list.
        r.pairs
            .retain(|p| p.second == "conservation_plane" && p.noise != "depth_drift");
        assert!(
            workspace_advice(&r)
                .unwrap()
                .ends_with("help on depth drift: none. Lose clean grasps, so do not use: none.")
        );
        r.workspace = None;
        assert_eq!(workspace_advice(&r), None);
    }
}
