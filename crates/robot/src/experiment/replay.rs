//! Kept trials run again (`ecnp verify`): Experiment 5 is deterministic (its results and every
//! trial record bit-identical on every machine compared), so a kept record is evidence only if
//! this machine gives it back exactly: the same verified grasp, placement, attempts, the targets
//! the controller received to the last bit, and the looks that found no cube.

use std::path::Path;

use ecnp_core::{Preset, RunDir};

use super::{Exp5Spec, TrialRecord, calibrations_for, jobs, read_log, run_job, settings_key};
use crate::camera::Camera;
use crate::error::RobotError;
use crate::robot::Robot;
use crate::sequencer::Outcome;

/// What a replay compared.
#[derive(Debug, Default, PartialEq)]
pub struct Replay {
    /// Trials run again and compared with their records.
    pub compared: usize,
    /// One line per trial that did not come back as kept, or has no record under this machine's
    /// settings: the log, the trial and what differs.
    pub mismatches: Vec<String>,
}

/// Run again the first `per_cell` trials of the first run of every cell of `spec` at `preset`,
/// whose records the trial log under `out` keeps, and compare each with its record.
pub fn replay(
    spec: &Exp5Spec,
    preset: Preset,
    model_dir: &Path,
    out: &Path,
    per_cell: u64,
) -> Result<Replay, RobotError> {
    let (trials, _) = spec.resolve(preset)?;
    let robot = Robot::load(model_dir, spec.scene.clone())?;
    let (_, e0, cal) = calibrations_for(spec, &robot)?;
    let settings = settings_key(spec, e0, &crate::model_files::digest(model_dir)?);
    let log = RunDir::new(out)
        .robot()
        .join(format!("{}-trials.jsonl", spec.name));
    let (kept, _) = read_log(&log)?;
    let camera = spec.camera.as_ref().map(|c| Camera::new(c.camera));
    let mut replay = Replay::default();
    for job in jobs(spec, trials)
        .iter()
        .filter(|j| j.seed == spec.seeds[0] && j.trial < per_cell)
    {
        let Some(record) = kept.get(&format!("{settings}/{}", job.key())) else {
            replay.mismatches.push(format!(
                "{}: trial {} has no record under this machine's settings {settings} (E0 {e0}): kept under other settings, or never run",
                log.display(),
                job.key()
            ));
            continue;
        };
        let (here, _) = run_job(&robot, spec, camera.as_ref(), job, &cal);
        replay.compared += 1;
        if let Some(why) = differs(record, &here) {
            replay
                .mismatches
                .push(format!("{}: trial {}: {why}", log.display(), job.key()));
        }
    }
    Ok(replay)
}

/// What differs between a kept record and the outcome of the same trial here, if anything.
fn differs(kept: &TrialRecord, here: &Outcome) -> Option<String> {
    let mut d = vec![];
    if (kept.success, kept.placed, kept.attempts) != (here.success, here.placed, here.attempts) {
        d.push(format!(
            "kept success {} placed {} after {} attempt(s), here {} {} after {}",
            kept.success, kept.placed, kept.attempts, here.success, here.placed, here.attempts
        ));
    }
    if kept.targets != here.targets {
        d.push(format!(
            "the controller's targets differ (kept {:?}, here {:?})",
            kept.targets, here.targets
        ));
    }
    if kept.blind != here.blind {
        d.push(format!(
            "the blind looks differ (kept {:?}, here {:?})",
            kept.blind, here.blind
        ));
    }
    (!d.is_empty()).then(|| d.join("; "))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::TrialJob;
    use ecnp_core::position::SeamMode;

    fn record(success: bool, targets: Vec<[f64; 3]>) -> TrialRecord {
        let job = TrialJob {
            noise: None,
            sigma: 0.0,
            source: None,
            seam: SeamMode::Off,
            calibration: Default::default(),
            seed: 1,
            trial: 0,
        };
        TrialRecord {
            key: "k".into(),
            job,
            success,
            placed: success,
            attempts: 1,
            targets,
            blind: vec![],
            pose: None,
            seconds: 0.1,
        }
    }

    fn outcome(success: bool, targets: Vec<[f64; 3]>) -> Outcome {
        Outcome {
            success,
            placed: success,
            attempts: 1,
            targets,
            blind: vec![],
            log: vec![],
        }
    }

    #[test]
    fn a_trial_differs_by_its_outcome_or_one_bit_of_a_target() {
        let t = [0.5, 0.0, 0.42];
        assert_eq!(
            differs(&record(true, vec![t]), &outcome(true, vec![t])),
            None
        );
        let flipped = differs(&record(true, vec![t]), &outcome(false, vec![t])).unwrap();
        assert!(
            flipped.starts_with(
                "kept success true placed true after 1 attempt(s), here false false after 1"
            ),
            "{flipped}"
        );
        let moved = [f64::from_bits(t[0].to_bits() + 1), t[1], t[2]];
        assert!(
            differs(&record(true, vec![t]), &outcome(true, vec![moved]))
                .unwrap()
                .starts_with("the controller's targets differ")
        );
    }
}
