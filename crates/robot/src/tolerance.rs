//! Measuring the controller's tolerance map: fixed-offset trials on the simulated Panda
//! (`ecnp robot tolerance`). The data, the separable model and the predictions are
//! `ecnp_core::tolerance`'s (re-exported here); this module runs the trials.

use ecnp_core::position::{Seam, SeamMode};
pub use ecnp_core::tolerance::*;

use crate::robot::Robot;
use crate::sequencer::{self, SequencerConfig};

/// One fixed-offset trial: the controller receives `seam(truth + offset)` at every perception.
pub fn trial(
    robot: &Robot,
    cfg: &SequencerConfig,
    seam: Seam,
    p_clean: [f64; 3],
    axis: Axis,
    offset: f64,
) -> MapPoint {
    let u = axis.unit(p_clean);
    let d = [offset * u[0], offset * u[1], offset * u[2]];
    let mut upstream =
        |truth: [f64; 3]| seam.pass([truth[0] + d[0], truth[1] + d[1], truth[2] + d[2]]);
    let (outcome, _) = sequencer::run(robot, cfg, &mut upstream, false);
    let first = outcome.targets.first().copied().unwrap_or(p_clean);
    MapPoint {
        axis,
        offset,
        seam: if seam == Seam::Off {
            SeamMode::Off
        } else {
            SeamMode::Conservation
        },
        max_attempts: cfg.max_attempts,
        success: outcome.success,
        attempts: outcome.attempts,
        target_offset: [
            first[0] - p_clean[0],
            first[1] - p_clean[1],
            first[2] - p_clean[2],
        ],
    }
}

/// The map: every axis × offset × seam × attempt setting, on `workers` threads (the order of the
/// points is the jobs' order, whatever the threads).
pub fn measure(
    robot: &Robot,
    base: &SequencerConfig,
    p_clean: [f64; 3],
    conservation: Seam,
    offsets: &[f64],
    attempts: &[usize],
    workers: usize,
) -> Vec<MapPoint> {
    let mut jobs = vec![];
    for &a in attempts {
        for seam in SeamMode::ALL {
            for axis in Axis::ALL {
                for &o in offsets {
                    jobs.push((a, seam, axis, o));
                }
            }
        }
    }
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(vec![None; jobs.len()]);
    std::thread::scope(|s| {
        for _ in 0..workers.max(1) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(&(a, mode, axis, o)) = jobs.get(i) else {
                        break;
                    };
                    let cfg = SequencerConfig {
                        max_attempts: a,
                        ..*base
                    };
                    let seam = if mode == SeamMode::Conservation {
                        conservation
                    } else {
                        Seam::Off
                    };
                    let p = trial(robot, &cfg, seam, p_clean, axis, o);
                    results.lock().expect("no worker panicked")[i] = Some(p);
                }
            });
        }
    });
    results
        .into_inner()
        .expect("no worker panicked")
        .into_iter()
        .map(|p| p.expect("every job ran"))
        .collect()
}

/// Measure the map for `spec`'s controller (offsets up to `range.0` in steps of `range.1`, m; one
/// attempt and the spec's attempts), predict every cell of its grid, and set `measured`'s counts
/// (and its trial log's first attempts) and the paper's beside them. `preset` names the run
/// folder's preset in the result.
pub fn run(
    robot: &Robot,
    (spec, preset): (&crate::experiment::Exp5Spec, ecnp_core::Preset),
    range: (f64, f64),
    draws: usize,
    workers: usize,
    measured: (
        Option<&ecnp_core::results::RobotResult>,
        &[crate::experiment::TrialRecord],
    ),
) -> Result<ToleranceResult, crate::RobotError> {
    let (measured, trials) = measured;
    let (p_clean, conservation) = crate::experiment::calibrate(robot)?;
    let attempts = spec.sequencer.max_attempts;
    let mut settings = vec![1];
    if attempts > 1 {
        settings.push(attempts);
    }
    let points = measure(
        robot,
        &spec.sequencer,
        p_clean,
        conservation,
        &offsets(range.0, range.1),
        &settings,
        workers,
    );
    let model = |a: usize| {
        Tolerance::from_map(&points, a).ok_or(crate::RobotError::NoToleranceModel { attempts: a })
    };
    let (one, all) = (model(1)?, model(attempts)?);
    let mut predictions = vec![];
    for &kind in &spec.noise {
        for &sigma in &spec.sigmas {
            for &mode in &spec.seams {
                let seam = if mode == SeamMode::Conservation {
                    conservation
                } else {
                    Seam::Off
                };
                let cell = NoiseCell {
                    kind,
                    sigma,
                    seam,
                    max_attempts: attempts,
                };
                let of_cell: Vec<&crate::experiment::TrialRecord> = trials
                    .iter()
                    .filter(|t| {
                        t.job.noise == Some(kind) && t.job.sigma == sigma && t.job.seam == mode
                    })
                    .collect();
                let first = of_cell
                    .iter()
                    .filter(|t| t.success && t.attempts == 1)
                    .count() as u64;
                let seed = ecnp_core::rng::derive_seed(
                    0,
                    &format!("tolerance/{}/{sigma}/{}", kind.name(), mode.name()),
                );
                let count = |mut cells: std::slice::Iter<'_, (&str, f64, &str, u64, u64)>| {
                    cells
                        .find(|c| c.0 == kind.name() && c.1 == sigma && c.2 == mode.name())
                        .map(|c| (c.3, c.4))
                };
                let ours: Vec<(&str, f64, &str, u64, u64)> = measured.map_or(vec![], |m| {
                    m.cells
                        .iter()
                        .map(|c| {
                            (
                                c.noise.as_str(),
                                c.sigma,
                                c.seam.as_str(),
                                c.successes,
                                c.trials,
                            )
                        })
                        .collect()
                });
                let paper: Vec<(&str, f64, &str, u64, u64)> = spec
                    .paper
                    .iter()
                    .map(|c| {
                        (
                            c.noise.as_str(),
                            c.sigma,
                            c.seam.as_str(),
                            c.successes,
                            c.trials,
                        )
                    })
                    .collect();
                predictions.push(Prediction {
                    noise: kind,
                    sigma,
                    seam: mode,
                    predicted: predict((&one, &all), p_clean, cell, draws, seed),
                    predicted_first: predict(
                        (&one, &one),
                        p_clean,
                        NoiseCell {
                            max_attempts: 1,
                            ..cell
                        },
                        draws,
                        seed,
                    ),
                    measured_first: (!of_cell.is_empty()).then_some((first, of_cell.len() as u64)),
                    measured: count(ours.iter()),
                    paper: count(paper.iter()),
                });
            }
        }
    }
    let e0 = match conservation {
        Seam::Conservation { e0 } => e0,
        Seam::Off => 0.0,
    };
    Ok(ToleranceResult {
        points,
        draws,
        predictions,
        ..ToleranceResult::new(preset.name(), p_clean, e0, attempts)
    })
}

/// Exp 5's result in run folder `out` (`results/exp5.json`) and its trials (`robot/exp5-trials.jsonl`),
/// where there are readable ones.
pub fn measured_exp5(
    out: &std::path::Path,
) -> (
    Option<ecnp_core::results::RobotResult>,
    Vec<crate::experiment::TrialRecord>,
) {
    let run = ecnp_core::RunDir::new(out);
    let result = std::fs::read(run.result_json("exp5"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok());
    let trials = crate::experiment::read_log(&run.robot().join("exp5-trials.jsonl"))
        .map(|(m, _)| m.into_values().collect())
        .unwrap_or_default();
    (result, trials)
}

/// Write `r` as `results/exp5_tolerance.json` under `out`; returns the path.
pub fn write_result(
    out: &std::path::Path,
    r: &ToleranceResult,
) -> Result<std::path::PathBuf, crate::RobotError> {
    let path = ecnp_core::RunDir::new(out).result_json("exp5_tolerance");
    let json = serde_json::to_vec_pretty(r).expect("the result serialises");
    ecnp_core::io::write_atomic(&path, &json).map_err(|source| crate::RobotError::Io {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_result_round_trips_through_its_file() {
        let dir = tempfile::tempdir().unwrap();
        let r = ToleranceResult::new("quick", [0.5, 0.0, 0.42], 0.4264, 2);
        let path = write_result(dir.path(), &r).unwrap();
        assert!(path.ends_with("results/exp5_tolerance.json"));
        let back: ToleranceResult = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        assert_eq!(back, r);
        assert!(
            measured_exp5(dir.path()).1.is_empty(),
            "no trial log: no trials"
        );
    }
}
