//! Experiment 5 as data (`experiments/exp5.toml`) and its runner.
//!
//! The grid: noise kinds × σ × seams (`off`, `conservation`) × trials × runs (seeds), plus a clean
//! σ = 0 control cell per seam. With a `[camera]` section (`exp5_camera`) the oracle gives way to
//! the depth camera, and the cells are its error sources × their levels. A trial's noise stream is
//! seeded by (run seed, noise, σ, trial) and is the same for both seams, so every conservation
//! trial has a baseline twin that saw the same perception error (a paired design).
//!
//! Trials run in parallel, one simulation per core. Each finished trial is appended as one JSON line
//! to `robot/<name>-trials.jsonl` (`exp5-trials.jsonl`) under the output folder. The log is
//! append-only: a run started again skips every trial already there *under the same settings*
//! (every record carries [`settings_key`]: the scene, the sequencer and controller settings with
//! the attempts, the calibrated E0, the model files' digest and the crate version), never deletes
//! another grid's or another setting's records, and skips (counts, reports and redoes) any line it
//! cannot read, a half-written last line from a kill included.

mod perceived;
mod replay;
mod spec;
mod trials;

pub use replay::{Replay, replay};
pub use spec::{CameraSpec, Exp5Preset, Exp5Spec, SourceLevels};
use trials::open_log;
pub use trials::{TrialJob, TrialRecord, jobs, read_log, settings_key};

use crate::camera::Camera;
use crate::control::Sim;
use crate::depth_errors::DepthErrors;
use crate::depth_perception::CameraPerception;
use crate::error::RobotError;
use crate::perception::{Perception, PerceptionNoise};
use crate::robot::Robot;
use crate::sequencer::{self, Outcome, SequencerConfig};
pub use crate::workspace::Calibrated;
use crate::workspace::{Calibration, CubePose, WorkspaceSpec};
use ecnp_core::io::csv_text;
use ecnp_core::position::{Seam, SeamMode};
use ecnp_core::results::{RobotCell, RobotResult};
use ecnp_core::rng::seeded;
use ecnp_core::stats::wilson_ci95;
use ecnp_core::{Preset, RunDir};
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::Instant;

/// Calibrate the conservation seam once: let the clean scene settle and read the cube's resting
/// position through the noise-free oracle; `E0 = ‖p_clean‖²`.
pub fn calibrate(robot: &Robot) -> Result<([f64; 3], Seam), RobotError> {
    let mut sim = crate::control::Sim::new(robot, Default::default(), false);
    sim.hold(0.5);
    let p = Perception::new(
        PerceptionNoise {
            kind: None,
            sigma: 0.0,
        },
        seeded(0),
    )
    .perceive(sim.cube());
    let seam = Seam::calibrate(p)?;
    Ok((p, seam))
}

/// The clean scene with the cube placed at `pose` and settled (0.5 s), the hand then moved to
/// `look_from` where there is one (`origin` names that setting in the error): what a
/// calibration's or a coverage map's look sees, as a trial's first look does.
pub fn rest_at<'r>(
    robot: &'r Robot,
    pose: &CubePose,
    look_from: Option<[f64; 3]>,
    origin: &str,
) -> Result<Sim<'r>, RobotError> {
    settled(
        Sim::new_at(robot, Default::default(), false, pose),
        robot,
        look_from,
        origin,
    )
}

/// `sim` after 0.5 s of settling, the hand then moved to `look_from` where there is one.
fn settled<'r>(
    mut sim: Sim<'r>,
    robot: &'r Robot,
    look_from: Option<[f64; 3]>,
    origin: &str,
) -> Result<Sim<'r>, RobotError> {
    sim.hold(0.5);
    if let Some(at) = look_from {
        sequencer::move_to_look(&mut sim, robot, at, origin)?;
    }
    Ok(sim)
}

impl CameraSpec {
    /// The clean camera's look at the scene as `sim` holds it: no error source on, only `base`'s
    /// occlusion setting (what every calibration and the coverage map see).
    pub fn clean_look(
        &self,
        camera: &Camera,
        sim: &mut Sim<'_>,
        robot: &Robot,
    ) -> Result<crate::depth_perception::Located, crate::depth_perception::NotSeen> {
        let clean = DepthErrors {
            arm_occludes: self.base.arm_occludes,
            ..Default::default()
        };
        CameraPerception::new(camera, clean, self.locate, seeded(0)).perceive(
            &mut sim.data,
            &robot.robot_geom,
            &robot.scene,
        )
    }
}

/// Calibrate the conservation seam through the camera: the clean scene settles, the hand moves to
/// `look_from` where there is one, and the camera, with only `spec.base`'s occlusion setting and
/// no error, perceives the resting cube; `E0 = ‖p_clean‖²`.
pub fn calibrate_camera(
    robot: &Robot,
    spec: &CameraSpec,
    look_from: Option<[f64; 3]>,
) -> Result<([f64; 3], Seam), RobotError> {
    let mut sim = settled(
        Sim::new(robot, Default::default(), false),
        robot,
        look_from,
        "sequencer.look_from",
    )?;
    let p = spec
        .clean_look(&Camera::new(spec.camera), &mut sim, robot)
        .map_err(|why| RobotError::CameraBlind { why })?
        .centre;
    Ok((p, Seam::calibrate(p)?))
}

/// Calibrate `spec`'s seam as its trials see the cube: through its camera where it has one, else
/// through the oracle. Returns `p_clean` and E0.
fn calibrate_for(spec: &Exp5Spec, robot: &Robot) -> Result<([f64; 3], f64), RobotError> {
    let (p_clean, seam) = match &spec.camera {
        Some(c) => calibrate_camera(robot, c, spec.sequencer.look_from)?,
        None => calibrate(robot)?,
    };
    let Seam::Conservation { e0 } = seam else {
        unreachable!("calibrate returns a conservation seam")
    };
    Ok((p_clean, e0))
}

/// The `workspace` strategy's E0: the mean of ‖p‖² over clean perceptions (the spec's camera, or
/// the oracle) of the cube resting at each of the region's calibration poses; a pose where the
/// camera finds no cube is left out, and if every one is, the error names the region. Returns E0
/// and the poses used.
pub fn calibrate_workspace(
    spec: &Exp5Spec,
    robot: &Robot,
    w: &WorkspaceSpec,
) -> Result<(f64, usize), RobotError> {
    let camera = spec.camera.as_ref().map(|c| (Camera::new(c.camera), c));
    let mut energies = vec![];
    for pose in w.calibration() {
        let mut sim = rest_at(
            robot,
            &pose,
            spec.sequencer.look_from,
            "sequencer.look_from",
        )?;
        let seen = match &camera {
            Some((cam, c)) => c.clean_look(cam, &mut sim, robot).ok().map(|l| l.centre),
            None => Some(sim.cube()),
        };
        energies.extend(seen.map(|p| ecnp_core::energy::energy(&p)));
    }
    if energies.is_empty() {
        return Err(RobotError::WorkspaceBlind {
            poses: w.calibration_poses,
        });
    }
    Ok((
        energies.iter().sum::<f64>() / energies.len() as f64,
        energies.len(),
    ))
}

/// Every strategy's calibration for `spec`: the scene's E0 (and its `p_clean`), the region's where
/// the grid has the `workspace` strategy, and a resting cube's height.
fn calibrations_for(
    spec: &Exp5Spec,
    robot: &Robot,
) -> Result<([f64; 3], f64, Calibrated), RobotError> {
    let (p_clean, e0) = calibrate_for(spec, robot)?;
    let workspace = match (
        &spec.workspace,
        spec.calibrations.contains(&Calibration::Workspace),
    ) {
        (Some(w), true) => Some(calibrate_workspace(spec, robot, w)?.0),
        _ => None,
    };
    Ok((p_clean, e0, Calibrated::new(robot, e0, workspace)))
}

/// Run one job of `spec`'s grid: through the camera (built once per worker, `camera`) where the
/// spec has one, else through the oracle; the cube at the trial's pose where the spec has a
/// workspace.
fn run_job(
    robot: &Robot,
    spec: &Exp5Spec,
    camera: Option<&Camera>,
    job: &TrialJob,
    cal: &Calibrated,
) -> (Outcome, Option<CubePose>) {
    let pose = spec.workspace.as_ref().map(|w| w.pose(job.seed, job.trial));
    let outcome = match (camera, &spec.camera) {
        (Some(cam), Some(c)) => {
            run_camera_trial(robot, &spec.sequencer, job, cal, pose.as_ref(), cam, c).0
        }
        _ => run_trial(robot, &spec.sequencer, job, cal, pose.as_ref(), false).0,
    };
    (outcome, pose)
}

/// The seam a job's perception `perceived` of a cube truly at `truth` crosses.
fn seam_of(job: &TrialJob, cal: &Calibrated, truth: [f64; 3], perceived: [f64; 3]) -> Seam {
    match job.seam {
        SeamMode::Conservation => cal.seam(job.calibration, truth, perceived),
        SeamMode::Off => Seam::Off,
    }
}

/// Run one trial through the camera: look (with the job's error source at its level on top of
/// `spec.base`) → find the cube → seam → sequencer; a look that finds no cube fails its attempt.
/// The cube starts at `pose` (None: the scene's position).
pub fn run_camera_trial<'r>(
    robot: &'r Robot,
    cfg: &SequencerConfig,
    job: &TrialJob,
    cal: &Calibrated,
    pose: Option<&CubePose>,
    camera: &Camera,
    spec: &CameraSpec,
) -> (Outcome, Sim<'r>) {
    let errors = job.source.map_or(spec.base, |s| s.at(job.sigma, spec.base));
    let mut eyes = CameraPerception::new(camera, errors, spec.locate, seeded(job.noise_seed()));
    // A workspace grid's oracle kinds, added to what the camera sees (a stream of their own).
    let position = PerceptionNoise {
        kind: job.noise,
        sigma: if job.noise.is_some() { job.sigma } else { 0.0 },
    };
    let mut added = Perception::new(
        position,
        seeded(ecnp_core::rng::derive_seed(
            job.noise_seed(),
            "camera/position",
        )),
    );
    let mut upstream = |sim: &mut Sim<'r>| {
        let truth = sim.cube();
        eyes.perceive(&mut sim.data, &robot.robot_geom, &robot.scene)
            .map(|l| {
                let seen = added.perceive(l.centre);
                seam_of(job, cal, truth, seen).pass(seen)
            })
    };
    sequencer::run_seeing_at(robot, cfg, pose, &mut upstream, false)
}

/// Run one trial: perception (with the job's noise) → seam → sequencer, the cube starting at
/// `pose` (None: the scene's position).
pub fn run_trial<'r>(
    robot: &'r Robot,
    cfg: &SequencerConfig,
    job: &TrialJob,
    cal: &Calibrated,
    pose: Option<&CubePose>,
    record: bool,
) -> (Outcome, Sim<'r>) {
    let mut perception = Perception::new(
        PerceptionNoise {
            kind: job.noise,
            sigma: job.sigma,
        },
        seeded(job.noise_seed()),
    );
    let mut upstream = |sim: &mut Sim<'r>| {
        let truth = sim.cube();
        let seen = perception.perceive(truth);
        Ok(seam_of(job, cal, truth, seen).pass(seen))
    };
    sequencer::run_seeing_at(robot, cfg, pose, &mut upstream, record)
}

// One function on purpose: the trial log's lock, its reading, the threads that run what is missing
// and the one writer that appends their records share one scope; split, the lock and the log would
// have to travel between the parts.
/// Run (or finish) Experiment 5 under `out`, on `threads` threads, printing progress to `log`.
pub fn run(
    spec: &Exp5Spec,
    preset: Preset,
    model_dir: &Path,
    out: &Path,
    threads: usize,
    log: &mut dyn FnMut(&str),
) -> Result<RobotResult, RobotError> {
    let (trials, changes) = spec.resolve(preset)?;
    let robot = Robot::load(model_dir, spec.scene.clone())?;
    let (p_clean, e0, cal) = calibrations_for(spec, &robot)?;
    let name = &spec.name;
    log(&format!(
        "{name}: calibrated E0 = ‖p_clean‖² = {e0:.4} m² from p_clean = ({:.4}, {:.4}, {:.4})",
        p_clean[0], p_clean[1], p_clean[2]
    ));
    if let Some(w) = cal.workspace {
        log(&format!(
            "{name}: the workspace strategy's E0 = {w:.4} m², over its region's calibration poses"
        ));
    }
    let all = jobs(spec, trials);
    let settings = settings_key(spec, e0, &crate::model_files::digest(model_dir)?);
    let key = |j: &TrialJob| format!("{settings}/{}", j.key());
    let dir = RunDir::new(out).robot();
    std::fs::create_dir_all(&dir).map_err(|source| RobotError::Io {
        path: dir.clone(),
        source,
    })?;
    let trials_path: PathBuf = dir.join(format!("{}-trials.jsonl", spec.name));
    // One writer per log: a second run on this folder waits, then finds the trials done.
    let _lock = ecnp_core::io::WorkLock::acquire(&dir, &spec.name, &mut || {
        log(&format!(
            "{name}: waiting for another run on {} to finish it",
            out.display()
        ))
    })
    .map_err(|source| RobotError::Io {
        path: dir.clone(),
        source,
    })?;
    let (logged, bad) = read_log(&trials_path)?;
    if bad > 0 {
        log(&format!(
            "{name}: {bad} unreadable line(s) in {} skipped; their trials are run again",
            trials_path.display()
        ));
    }
    // Only this grid's records under these settings count; the others stay in the log untouched.
    let mut done: HashMap<String, TrialRecord> = all
        .iter()
        .filter_map(|j| logged.get(&key(j)).map(|r| (j.key(), r.clone())))
        .collect();
    let kept = logged.len() - done.len();
    let todo: Vec<TrialJob> = all
        .iter()
        .filter(|j| !done.contains_key(&j.key()))
        .cloned()
        .collect();
    log(&format!(
        "{name}: {} trials in the grid, {} already done, {} to run on {threads} threads (settings {settings}; {kept} record(s) of other grids or settings kept)",
        all.len(),
        all.len() - todo.len(),
        todo.len()
    ));
    if !todo.is_empty() {
        let mut file = open_log(&trials_path)?;
        let next = AtomicUsize::new(0);
        let (tx, rx) = mpsc::channel::<Result<TrialRecord, RobotError>>();
        let t0 = Instant::now();
        std::thread::scope(|scope| -> Result<(), RobotError> {
            for _ in 0..threads.max(1) {
                let (tx, next, todo) = (tx.clone(), &next, &todo);
                scope.spawn(move || {
                    let robot = match Robot::load(model_dir, spec.scene.clone()) {
                        Ok(r) => r,
                        Err(e) => {
                            let _ = tx.send(Err(e));
                            return;
                        }
                    };
                    let camera = spec.camera.as_ref().map(|c| Camera::new(c.camera));
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(job) = todo.get(i) else { break };
                        let w = Instant::now();
                        let (o, pose) = run_job(&robot, spec, camera.as_ref(), job, &cal);
                        let rec = TrialRecord {
                            key: key(job),
                            job: job.clone(),
                            success: o.success,
                            placed: o.placed,
                            attempts: o.attempts,
                            targets: o.targets,
                            blind: o.blind,
                            pose,
                            seconds: w.elapsed().as_secs_f64(),
                        };
                        if tx.send(Ok(rec)).is_err() {
                            break;
                        }
                    }
                });
            }
            drop(tx);
            let mut n = 0;
            for r in rx {
                let r = r?;
                let line = serde_json::to_string(&r).expect("record serialises") + "\n";
                file.write_all(line.as_bytes())
                    .map_err(|source| RobotError::Io {
                        path: trials_path.clone(),
                        source,
                    })?;
                done.insert(r.job.key(), r);
                n += 1;
                if n % 100 == 0 || n == todo.len() {
                    log(&format!(
                        "{name}: {n}/{} trials, {:.0} s",
                        todo.len(),
                        t0.elapsed().as_secs_f64()
                    ));
                }
            }
            Ok(())
        })?;
    }
    let mut result = summarise(
        spec,
        (preset, changes, trials),
        (p_clean, e0, cal.workspace),
        &all,
        &done,
    );
    if spec.camera.is_some() {
        // The truth the camera's looks are measured against: the oracle's view of the same rest.
        result.perception = perceived::perception_errors(&all, &done, calibrate(&robot)?.0);
    }
    // The camera's clean error over the region the trials' cubes lie in (deterministic: made
    // again with every result, never reused).
    if let (Some(camera), Some(w), Some(c)) =
        (&spec.camera, &spec.workspace, spec.coverage_at(preset)?)
    {
        let t0 = Instant::now();
        let region = crate::coverage::Region {
            x: w.x,
            y: w.y,
            step: c.step,
        };
        let map = crate::coverage::coverage(
            &robot,
            camera,
            &region,
            &c.yaw_deg,
            spec.sequencer.look_from,
        )?;
        let (worst, blind) = map.worst();
        log(&format!(
            "{name}: coverage map, {} looks in {:.0} s: worst clean error {:.2} mm, {blind} with no cube found",
            map.looks.len(),
            t0.elapsed().as_secs_f64(),
            worst * 1e3
        ));
        if let Some(kept) = result.workspace.as_mut() {
            kept.coverage = Some(map);
        }
    }
    Ok(result)
}

/// The result of `spec` at `preset` (its changes, its trials per run) with the calibration
/// (`p_clean`, E0, the workspace strategy's E0), from the records `done` of the trials `all`.
fn summarise(
    spec: &Exp5Spec,
    (preset, changes, trials): (Preset, Vec<String>, u64),
    (p_clean, e0, workspace_e0): ([f64; 3], f64, Option<f64>),
    all: &[TrialJob],
    done: &HashMap<String, TrialRecord>,
) -> RobotResult {
    let mut cells: Vec<RobotCell> = vec![];
    for j in all
        .iter()
        .filter(|j| j.seed == spec.seeds[0] && j.trial == 0)
    {
        let members: Vec<&TrialRecord> = all
            .iter()
            .filter(|k| {
                k.noise == j.noise
                    && k.source == j.source
                    && k.sigma == j.sigma
                    && k.seam == j.seam
                    && k.calibration == j.calibration
            })
            .filter_map(|k| done.get(&k.key()))
            .collect();
        let successes = members.iter().filter(|r| r.success).count() as u64;
        let n = members.len() as u64;
        let per_run = spec
            .seeds
            .iter()
            .map(|s| {
                members
                    .iter()
                    .filter(|r| r.job.seed == *s && r.success)
                    .count() as u64
            })
            .collect();
        let (lo, hi) = wilson_ci95(successes, n.max(1)).unwrap_or((0.0, 1.0));
        cells.push(RobotCell {
            noise: j.noise_name().to_string(),
            sigma: j.sigma,
            seam: j.seam_name(),
            successes,
            trials: n,
            per_run,
            placed: members.iter().filter(|r| r.placed).count() as u64,
            mean_attempts: members.iter().map(|r| r.attempts as f64).sum::<f64>() / n.max(1) as f64,
            wilson_lo: lo,
            wilson_hi: hi,
        });
    }
    RobotResult {
        pairs: pairs(all, done),
        experiment: spec.name.clone(),
        schema: ecnp_core::results::SCHEMA,
        title: spec.title.clone(),
        preset: preset.name().into(),
        preset_changes: changes,
        seeds: spec.seeds.clone(),
        trials_per_run: trials,
        e0,
        p_clean,
        max_attempts: spec.sequencer.max_attempts,
        cells,
        paper: spec.paper.clone(),
        perception: vec![],
        workspace: spec
            .workspace
            .as_ref()
            .map(|w| ecnp_core::results::RobotWorkspace {
                region: format!(
                    "x {} to {} m, y {} to {} m, yaw ±{}°",
                    w.x[0], w.x[1], w.y[0], w.y[1], w.yaw_deg
                ),
                e0: workspace_e0,
                calibration_poses: w.calibration_poses,
                strategies: spec
                    .calibrations
                    .iter()
                    .map(|&c| (c.cell_name(), c.uses().to_string()))
                    .collect(),
                coverage: None,
            }),
    }
}

/// The off and conservation trials of every cell paired, once per calibration strategy: same noise
/// (or source), level, run seed and trial index (and pose), so the same perturbed point (the
/// camera: the same frames' errors).
fn pairs(
    all: &[TrialJob],
    done: &HashMap<String, TrialRecord>,
) -> Vec<ecnp_core::results::RobotPairs> {
    let mut out: Vec<ecnp_core::results::RobotPairs> = vec![];
    for twin in all.iter().filter(|j| j.seam == SeamMode::Conservation) {
        let j = TrialJob {
            seam: SeamMode::Off,
            calibration: Calibration::Scene,
            ..twin.clone()
        };
        let (Some(a), Some(b)) = (done.get(&j.key()), done.get(&twin.key())) else {
            continue;
        };
        let second = twin.seam_name();
        let at = match out
            .iter()
            .position(|p| p.noise == j.noise_name() && p.sigma == j.sigma && p.second == second)
        {
            Some(i) => i,
            None => {
                out.push(ecnp_core::results::RobotPairs {
                    noise: j.noise_name().to_string(),
                    sigma: j.sigma,
                    first: j.seam_name(),
                    second,
                    counts: Default::default(),
                });
                out.len() - 1
            }
        };
        let c = &mut out[at].counts;
        match (a.success, b.success) {
            (true, true) => c.both += 1,
            (true, false) => c.first_only += 1,
            (false, true) => c.second_only += 1,
            (false, false) => c.neither += 1,
        }
    }
    out
}

/// Write `results/<experiment>.json` and `.csv` atomically (`exp5`, or a sensitivity run's name).
pub fn write_result(out: &Path, r: &RobotResult) -> Result<(), RobotError> {
    let json = serde_json::to_vec_pretty(r).expect("result serialises");
    let mut csv = String::from(
        "experiment,preset,noise,sigma,seam,successes,trials,per_run,placed,mean_attempts,wilson_lo,wilson_hi\n",
    );
    for c in &r.cells {
        let runs: Vec<String> = c.per_run.iter().map(|x| x.to_string()).collect();
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{:.3},{:.4},{:.4}\n",
            csv_text(&r.experiment),
            csv_text(&r.preset),
            csv_text(&c.noise),
            c.sigma,
            csv_text(&c.seam),
            c.successes,
            c.trials,
            runs.join("|"),
            c.placed,
            c.mean_attempts,
            c.wilson_lo,
            c.wilson_hi
        ));
    }
    RunDir::new(out)
        .write_result(&r.experiment, &json, csv.as_bytes())
        .map_err(|(path, source)| RobotError::Io { path, source })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ecnp_core::position::PositionNoiseKind;

    fn builtin() -> &'static str {
        ecnp_core::registry::find("exp5").unwrap().builtin.unwrap()
    }

    #[test]
    fn the_shipped_file_resolves_under_every_preset() {
        let spec = Exp5Spec::from_toml(builtin(), "exp5").unwrap();
        assert_eq!(spec.seams, [SeamMode::Off, SeamMode::Conservation]);
        let (paper, none) = spec.resolve(Preset::Paper).unwrap();
        assert_eq!((paper, none.len()), (spec.trials, 0));
        // Quick is the protocol (the file says so with an empty section); smoke runs one trial.
        assert_eq!(spec.resolve(Preset::Quick).unwrap(), (paper, vec![]));
        let (t, changes) = spec.resolve(Preset::Smoke).unwrap();
        assert_eq!(t, 1);
        assert_eq!(
            changes,
            ["trials per cell per run 30 → 1 (90 → 3 per cell)"]
        );
        // A preset the file lacks is the same clear error as in every engine.
        let mut s = spec.clone();
        s.presets.remove(&Preset::Smoke);
        assert!(
            s.resolve(Preset::Smoke)
                .unwrap_err()
                .to_string()
                .contains("defines no 'smoke' preset")
        );
        // The grid: (clean + kinds × σ) × seams × trials × seeds, each seam twice per noise draw.
        let jobs = jobs(&spec, 2);
        let cells = 1 + spec.noise.len() * spec.sigmas.len();
        assert_eq!(jobs.len(), cells * 2 * 2 * spec.seeds.len());
        assert_eq!(jobs[0].noise_seed(), jobs[2].noise_seed());
        assert_ne!(jobs[0].key(), jobs[2].key());
    }

    #[test]
    fn the_literal_variant_differs_in_the_clamp_alone_and_exp5s_settings_key_stays() {
        let exp5 = Exp5Spec::load("exp5", Some(Path::new("/nonexistent"))).unwrap();
        let literal = Exp5Spec::load("exp5_noclamp", Some(Path::new("/nonexistent"))).unwrap();
        assert!(
            exp5.sequencer.planner.clamp_grasp_height
                && !literal.sequencer.planner.clamp_grasp_height
        );
        let mut same = literal.clone();
        same.sequencer.planner.clamp_grasp_height = true;
        (same.name, same.title) = (exp5.name.clone(), exp5.title.clone());
        // It cites exp5's paper points (the same 18 once loaded) rather than copying them.
        assert_eq!(
            (same.paper_from.take(), &same.paper),
            (Some("exp5".into()), &exp5.paper)
        );
        assert_eq!(
            serde_json::to_value(&same).unwrap(),
            serde_json::to_value(&exp5).unwrap(),
            "one setting apart"
        );
        // The new settings are left out at their defaults, so every key made before them stays
        // (the golden key of the kept run is checked on the real model in tests/robot.rs).
        let text = serde_json::to_string(&exp5.sequencer).unwrap();
        assert!(
            !text.contains("clamp_grasp_height") && !text.contains("retry"),
            "{text}"
        );
        assert!(
            serde_json::to_string(&literal.sequencer)
                .unwrap()
                .contains("\"clamp_grasp_height\":false")
        );
        let err = Exp5Spec::load("exp1", None).unwrap_err().to_string();
        assert!(
            err.contains("experiment exp1 is not a robot experiment"),
            "{err}"
        );
    }

    fn record(spec_key: &str, trial: u64) -> TrialRecord {
        let job = TrialJob {
            noise: Some(PositionNoiseKind::DepthDrift),
            sigma: 0.04,
            source: None,
            seam: SeamMode::Off,
            calibration: Default::default(),
            seed: 1,
            trial,
        };
        TrialRecord {
            key: format!("{spec_key}/{}", job.key()),
            job,
            success: true,
            placed: true,
            attempts: 1,
            targets: vec![],
            blind: vec![],
            pose: None,
            seconds: 0.1,
        }
    }

    #[test]
    fn the_log_keeps_every_record_and_skips_only_bad_lines() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("exp5-trials.jsonl");
        // Ten records of one settings key and two of another (a different grid or setting).
        let mut bytes = vec![];
        for t in 0..10 {
            bytes.extend(serde_json::to_vec(&record("aaaa", t)).unwrap());
            bytes.push(b'\n');
        }
        for t in 0..2 {
            bytes.extend(serde_json::to_vec(&record("bbbb", t)).unwrap());
            bytes.push(b'\n');
        }
        // One non-UTF-8 byte in the 10th line, and a half-written last line.
        let tenth = bytes
            .iter()
            .enumerate()
            .filter(|(_, b)| **b == b'\n')
            .nth(8)
            .unwrap()
            .0
            + 5;
        bytes[tenth] = 0xFF;
        bytes.extend_from_slice(b"{\"key\":\"aaaa/half");
        std::fs::write(&path, &bytes).unwrap();
        let (done, bad) = read_log(&path).unwrap();
        assert_eq!(
            (done.len(), bad),
            (11, 2),
            "only the broken line and the half line are lost"
        );
        assert!(
            !done.contains_key(&record("aaaa", 9).key) && done.contains_key(&record("bbbb", 1).key)
        );
        // Appending ends the half line first: the new record reads back, nothing else changes.
        let mut f = open_log(&path).unwrap();
        f.write_all(format!("{}\n", serde_json::to_string(&record("aaaa", 9)).unwrap()).as_bytes())
            .unwrap();
        drop(f);
        let (done, bad) = read_log(&path).unwrap();
        assert_eq!((done.len(), bad), (12, 2));
        assert!(
            std::fs::read(&path).unwrap().starts_with(&bytes),
            "the log is append-only"
        );
        assert_eq!(read_log(&tmp.path().join("none.jsonl")).unwrap().1, 0);
    }

    #[test]
    fn every_setting_that_shapes_a_trial_is_in_its_key() {
        let spec = Exp5Spec::from_toml(builtin(), "exp5").unwrap();
        let base = settings_key(&spec, 0.4264, "model");
        assert_eq!(base, settings_key(&spec.clone(), 0.4264, "model"));
        let mut moved = spec.clone();
        moved.scene.cube_pos[0] += 0.01;
        let variants = [
            settings_key(&spec.with_max_attempts(3).unwrap(), 0.4264, "model"),
            settings_key(&moved, 0.4264, "model"),
            settings_key(&spec, 0.4265, "model"),
            settings_key(&spec, 0.4264, "other model files"),
        ];
        for v in &variants {
            assert_ne!(v, &base);
        }
    }

    #[test]
    fn the_camera_file_sweeps_each_source_alone_and_keys_its_camera() {
        let cam = Exp5Spec::load("exp5_camera", Some(Path::new("/nonexistent"))).unwrap();
        let c = cam.camera.as_ref().expect("a camera experiment");
        assert!(cam.noise.is_empty() && cam.sigmas.is_empty() && c.base.arm_occludes);
        assert_eq!(
            c.sources.iter().map(|s| s.levels.len()).collect::<Vec<_>>(),
            [3; 7]
        );
        // (clean + 7 sources × 3 levels) × 2 seams × 30 trials × 3 runs; each cell's two seams share
        // a draw, and no two cells share a key.
        let all = jobs(&cam, cam.trials);
        assert_eq!(all.len(), 22 * 2 * 30 * 3);
        let keys: std::collections::HashSet<String> = all.iter().map(TrialJob::key).collect();
        assert_eq!(keys.len(), all.len());
        assert_eq!(all[30].source, None);
        assert_eq!(
            all[60].source,
            Some(crate::depth_errors::ErrorSource::DepthNoise)
        );
        assert_eq!(all[60].key(), "depth_noise/8/off/1/0");
        assert_eq!(all[60].noise_seed(), all[90].noise_seed());
        // The camera is in the settings key; the oracle's key has no trace of it.
        let oracle = Exp5Spec::load("exp5", Some(Path::new("/nonexistent"))).unwrap();
        let mut same = cam.clone();
        same.camera = None;
        assert_eq!(
            settings_key(&same, 0.4264, "m"),
            settings_key(
                &Exp5Spec {
                    name: cam.name.clone(),
                    ..oracle
                },
                0.4264,
                "m"
            )
        );
        let mut moved = cam.clone();
        moved.camera.as_mut().unwrap().camera.position[2] += 0.01;
        assert_ne!(
            settings_key(&cam, 0.4264, "m"),
            settings_key(&same, 0.4264, "m")
        );
        assert_ne!(
            settings_key(&cam, 0.4264, "m"),
            settings_key(&moved, 0.4264, "m")
        );
        // The default mount's turn is left out of the key, so the runs kept before the occlusion
        // source existed keep theirs.
        assert!(!serde_json::to_string(&c.base).unwrap().contains("turn_deg"));
    }

    #[test]
    fn a_coverage_map_changes_no_trial_key_and_needs_a_camera_over_a_workspace() {
        let cam = Exp5Spec::load("exp5_workspace_camera", Some(Path::new("/nonexistent"))).unwrap();
        let c = cam.coverage.clone().expect("the camera's grid keeps a map");
        assert_eq!(cam.coverage_at(Preset::Quick).unwrap(), Some(c.clone()));
        assert_eq!(
            cam.coverage_at(Preset::Smoke).unwrap().unwrap().yaw_deg,
            [15.0]
        );
        // Not part of the trials' settings: the kept trials stay theirs.
        let other = Exp5Spec {
            coverage: Some(crate::coverage::CoverageSpec {
                step: 0.1,
                yaw_deg: vec![0.0],
            }),
            ..cam.clone()
        };
        assert_eq!(
            settings_key(&cam, 0.4264, "m"),
            settings_key(&other, 0.4264, "m")
        );
        let text = ecnp_core::registry::find("exp5_workspace_camera")
            .unwrap()
            .builtin
            .unwrap();
        let bad = |from: &str, to: &str| {
            Exp5Spec::from_toml(&text.replace(from, to), "f")
                .unwrap_err()
                .to_string()
        };
        assert!(
            bad("yaw_deg = [-15.0, 0.0, 15.0]", "yaw_deg = [90.0]")
                .contains("coverage: yaw_deg 90")
        );
        assert!(
            bad("{ step = 0.2,", "{ step = -0.2,").contains("presets.smoke.coverage: step = -0.2")
        );
        let oracle = ecnp_core::registry::find("exp5_workspace")
            .unwrap()
            .builtin
            .unwrap();
        let e = Exp5Spec::from_toml(
            &format!("{oracle}\n[coverage]\nstep = 0.05\nyaw_deg = [0.0]\n"),
            "f",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("a coverage map is a camera's over a [workspace] region"),
            "{e}"
        );
    }

    #[test]
    fn the_workspace_file_runs_every_strategy_on_the_same_trials_and_keys_its_region() {
        let ws = Exp5Spec::load("exp5_workspace", Some(Path::new("/nonexistent"))).unwrap();
        let w = ws.workspace.as_ref().expect("a region");
        assert_eq!(ws.calibrations, Calibration::ALL);
        // (clean + 3 kinds × 3 σ) × (off + 4 strategies) × 30 trials × 3 runs, every key its own.
        let all = jobs(&ws, ws.trials);
        assert_eq!(all.len(), 10 * 5 * 30 * 3);
        let keys: std::collections::HashSet<String> = all.iter().map(TrialJob::key).collect();
        assert_eq!(keys.len(), all.len());
        // A trial's off and strategies share its noise draw and its pose.
        let same: Vec<&TrialJob> = all
            .iter()
            .filter(|j| {
                j.noise == Some(PositionNoiseKind::DepthDrift)
                    && j.sigma == 0.04
                    && j.seed == 2
                    && j.trial == 7
            })
            .collect();
        assert_eq!(
            same.iter().map(|j| j.seam_name()).collect::<Vec<_>>(),
            [
                "off",
                "conservation",
                "conservation_oracle",
                "conservation_workspace",
                "conservation_table_plane"
            ]
        );
        assert!(same.iter().all(|j| j.noise_seed() == same[0].noise_seed()));
        assert_eq!(
            same[4].key(),
            "depth_drift/0.04/conservation_table_plane/2/7"
        );
        assert_eq!(w.pose(2, 7), w.pose(same[4].seed, same[4].trial));
        // The paper's grids keep their keys: the scene strategy is left out of a record.
        assert!(
            !serde_json::to_string(&all[0])
                .unwrap()
                .contains("calibration")
        );
        assert!(
            serde_json::to_string(same[2])
                .unwrap()
                .contains("\"calibration\":\"oracle\"")
        );
        // The region is in the settings key; exp5's key has no trace of it.
        let exp5 = Exp5Spec::load("exp5", Some(Path::new("/nonexistent"))).unwrap();
        let mut moved = ws.clone();
        moved.workspace.as_mut().unwrap().y[1] = 0.1;
        assert_ne!(
            settings_key(&ws, 0.4264, "m"),
            settings_key(&moved, 0.4264, "m")
        );
        let mut plain = ws.clone();
        (plain.workspace, plain.calibrations) = (None, vec![Calibration::Scene]);
        assert_eq!(
            settings_key(&plain, 0.4264, "m"),
            settings_key(
                &Exp5Spec {
                    name: ws.name.clone(),
                    ..exp5
                },
                0.4264,
                "m"
            )
        );
        // Bad files: a strategy twice, the workspace's strategy with no region, a region off the
        // table, a yaw past the cube's symmetry.
        let text = ecnp_core::registry::find("exp5_workspace")
            .unwrap()
            .builtin
            .unwrap();
        for (from, to, why) in [
            (
                "calibrations = [\"scene\", \"oracle\"",
                "calibrations = [\"oracle\", \"oracle\"",
                "calibrations must list at least one strategy, each once",
            ),
            (
                "[workspace]\nx = [0.40, 0.60]\ny = [-0.15, 0.15]\nyaw_deg = 15.0\ncalibration_poses = 40\n",
                "",
                "the workspace calibration needs a [workspace] region",
            ),
            (
                "y = [-0.15, 0.15]",
                "y = [-0.15, 0.25]",
                "workspace: y = [-0.15, 0.25] (placed at [0, 0.4]) leaves the table's",
            ),
            (
                "yaw_deg = 15.0",
                "yaw_deg = 50.0",
                "workspace: yaw_deg = 50: in [0, 45]",
            ),
            (
                "calibrations = [",
                "calibrations = [\"nearest\", ",
                "unknown variant `nearest`",
            ),
        ] {
            let bad = text.replace(from, to);
            assert_ne!(bad, text, "the test must change the file: {from}");
            let err = Exp5Spec::from_toml(&bad, "w.toml").unwrap_err().to_string();
            assert!(err.starts_with("w.toml: ") && err.contains(why), "{err}");
        }
    }

    #[test]
    fn bad_files_are_named_errors() {
        let bad_seam = builtin().replace(
            "seams = [\"off\", \"conservation\"]",
            "seams = [\"off\", \"magic\"]",
        );
        assert_ne!(bad_seam, builtin(), "the test must change the file");
        let err = Exp5Spec::from_toml(&bad_seam, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("x.toml: ") && err.contains("unknown variant `magic`"),
            "{err}"
        );
        let camera = ecnp_core::registry::find("exp5_camera")
            .unwrap()
            .builtin
            .unwrap();
        let both = camera.replace("seams = ", "sigmas = [0.02]\nseams = ");
        let err = Exp5Spec::from_toml(&both, "c.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("noise and sigmas are the oracle's"), "{err}");
        let certain = camera.replace("levels = [0.85, 0.9, 0.95]", "levels = [0.85, 1.0]");
        assert_ne!(certain, camera, "the test must change the file");
        let err = Exp5Spec::from_toml(&certain, "d.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("dropout cannot take level 1"), "{err}");
        // The base errors every cell has, and the mount, are checked where they enter: once a
        // dropout of 1.5 ran a whole experiment (the clean control 0 of 3) and a negative noise was
        // dropped without a word; a mount looking straight down was "the table is not in view".
        for (base, why) in [
            (
                "dropout = 1.5",
                "camera.base: dropout = 1.5: a probability in [0, 1) (at 1 no pixel returns)",
            ),
            (
                "noise_a = -0.001",
                "camera.base: noise_a = -0.001: must be finite and ≥ 0 (0 is off)",
            ),
            (
                "translation = nan",
                "camera.base.translation = NaN: every number of an experiment file must be finite",
            ),
        ] {
            let text = camera.replace(
                "[camera]\n",
                &format!("[camera.base]\n{base}\n\n[camera]\n"),
            );
            assert_ne!(text, camera, "the test must change the file");
            let err = Exp5Spec::from_toml(&text, "b.toml")
                .unwrap_err()
                .to_string();
            assert!(err.ends_with(why), "{err}");
        }
        for (mount, why) in [
            (
                "position = [0.5, 0.0, 0.9]\nlook_at = [0.5, 0.0, 0.42]",
                "the camera looks straight down",
            ),
            (
                "position = [0.5, 0.0, 0.42]\nlook_at = [0.5, 0.0, 0.42]",
                "is the camera's own position",
            ),
            (
                "position = [0.5, nan, 0.9]\nlook_at = [0.5, 0.0, 0.42]",
                "camera.camera.position[1] = NaN: every number of an experiment file must be finite",
            ),
        ] {
            let text =
                camera.replace("[camera]\n", &format!("[camera.camera]\n{mount}\nwidth = 96\nheight = 72\nfov_y_deg = 25.0\nmax_range = 2.0\n\n[camera]\n"));
            let err = Exp5Spec::from_toml(&text, "m.toml")
                .unwrap_err()
                .to_string();
            assert!(
                err.starts_with("m.toml: camera.camera") && err.contains(why),
                "{err}"
            );
        }
        // Every number of every nested section is finite, the physical ones in range.
        for (edit, why) in [
            (
                "[sequencer]\nmax_attempts = 2\n",
                "[sequencer]\nmax_attempts = 2\n\n[sequencer.control]\nspeed = nan\nmin_duration = 0.3\nsettle = 0.6\nsettle_tol = 2e-3\ngrip_time = 0.6\n",
            ),
            (
                "[sequencer]\nmax_attempts = 2\n",
                "[sequencer]\nmax_attempts = 2\n\n[sequencer.control]\nspeed = -0.1\nmin_duration = 0.3\nsettle = 0.6\nsettle_tol = 2e-3\ngrip_time = 0.6\n",
            ),
            (
                "[camera]\n",
                "[camera.locate]\nmin_points = 0\n\n[camera]\n",
            ),
        ] {
            let text = camera.replace(edit, why);
            assert_ne!(text, camera, "the test must change the file");
            let err = Exp5Spec::from_toml(&text, "n.toml")
                .unwrap_err()
                .to_string();
            let expected = [
                "sequencer.control.speed = NaN: every number of an experiment file must be finite",
                "sequencer.control: speed must be > 0",
                "camera.locate: min_points and reach must be at least 1",
            ];
            assert!(expected.iter().any(|e| err.contains(e)), "{err}");
        }
        let scene = "[scene]\ncube_pos = [0.5, 0.0, 0.42]\ncube_size = 0.02\ncube_mass = 0.0\nfriction = 1.5\ntable_center = [0.55, 0.0]\ntable_half = [0.25, 0.35]\ntimestep = 0.002\n\n";
        let massless = builtin().replacen("[sequencer]", &format!("{scene}[sequencer]"), 1);
        let err = Exp5Spec::from_toml(&massless, "s.toml")
            .unwrap_err()
            .to_string();
        assert!(err.ends_with("scene.cube_mass = 0: must be > 0"), "{err}");
        // Every shipped robot file converts for the finiteness check (a type it cannot walk would
        // pass unchecked).
        for id in ["exp5", "exp5_noclamp", "exp5_camera", "exp5_workspace"] {
            let s = Exp5Spec::load(id, Some(Path::new("/nonexistent"))).unwrap();
            assert!(toml::Value::try_from(&s).is_ok(), "{id}");
        }
        let paper = format!("{}\n[presets.paper]\ntrials = 1\n", builtin());
        let err = Exp5Spec::from_toml(&paper, "y.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("paper is the protocol itself"), "{err}");
    }
}
