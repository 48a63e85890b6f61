//! The controller on the real Menagerie Panda: IK, the phase order, grasp verification, the retry
//! bound, the seam at the boundary and the errors for a missing or broken model. The model folder
//! comes from ECNP_MENAGERIE_DIR (the Makefile and CI point it at the shared copy).

use std::path::PathBuf;

use ecnp_core::energy::energy;
use ecnp_core::position::{PositionNoiseKind, Seam, SeamMode};
use ecnp_robot::RobotError;
use ecnp_robot::experiment::{self, TrialJob};
use ecnp_robot::planner::Planner;
use ecnp_robot::robot::Robot;
use ecnp_robot::scene;
use ecnp_robot::sequencer::{self, Phase, SequencerConfig};

/// The Menagerie Panda folder; under CI its absence fails the test, elsewhere the test is skipped
/// by name (`ecnp_testkit`).
fn model_dir() -> Option<PathBuf> {
    ecnp_testkit::env_dir(
        scene::MODEL_DIR_ENV,
        "the Menagerie franka_emika_panda folder",
    )
}

fn robot() -> Option<Robot> {
    Some(Robot::load(&model_dir()?, Default::default()).expect("the scene builds"))
}

#[test]
fn gripper_geometry_is_measured_from_the_model() {
    let Some(r) = robot() else { return };
    // Menagerie's hand: 4 cm travel per finger, pad box of half extents 8.5 × 4 × 8.5 mm centred
    // 0.0584 + 0.0445 m along the hand axis.
    assert_eq!(r.gripper.travel, 0.04);
    assert_eq!(r.gripper.pad_half, [0.0085, 0.004, 0.0085]);
    assert!((r.gripper.tcp_offset - 0.1029).abs() < 1e-9);
    assert!(r.gripper.max_opening() > 2.0 * r.scene.cube_size);
    assert_eq!(r.model.opt().timestep, 0.002);
}

#[test]
fn ik_converges_on_reachable_targets_and_fails_clearly_on_unreachable_ones() {
    let Some(r) = robot() else { return };
    let mut p = Planner::new(&r, Default::default());
    let home: [f64; 7] = std::array::from_fn(|i| r.home.qpos[i]);
    for target in [
        [0.5, 0.0, 0.45],
        [0.4, 0.2, 0.55],
        [0.6, -0.15, 0.5],
        [0.35, 0.0, 0.7],
    ] {
        let q = p.ik(&home, target).expect("reachable");
        let pose = p.fk(&q);
        let err = ((0..3)
            .map(|i| (pose.pos[i] - target[i]).powi(2))
            .sum::<f64>())
        .sqrt();
        assert!(err < 1e-3, "{target:?}: {err}");
        for (i, qi) in q.iter().enumerate() {
            assert!(
                *qi >= r.arm_range[i][0] && *qi <= r.arm_range[i][1],
                "joint {i} out of range"
            );
        }
    }
    let err = p.ik(&home, [1.5, 0.0, 0.5]).unwrap_err();
    assert!(matches!(err, RobotError::Unreachable { .. }));
    assert!(
        err.to_string()
            .starts_with("target [1.5, 0.0, 0.5] is unreachable: IK stopped"),
        "{err}"
    );
}

#[test]
fn clean_trial_runs_the_nine_phases_in_order_and_succeeds() {
    let Some(r) = robot() else { return };
    let (o, _) = sequencer::run(&r, &SequencerConfig::default(), &mut |p| p, false);
    let phases: Vec<Phase> = o.log.iter().map(|x| x.phase).collect();
    assert_eq!(phases, Phase::ORDER.to_vec());
    assert!(o.log.iter().all(|x| x.ok));
    assert!(o.success && o.placed);
    assert_eq!(o.attempts, 1);
    // Phases follow each other in simulated time.
    for w in o.log.windows(2) {
        assert!(w[1].t_start >= w[0].t_end - 1e-9);
    }
}

#[test]
fn verification_fails_when_the_cube_is_not_held_and_retries_are_bounded() {
    let Some(r) = robot() else { return };
    // 4 cm beside the cube across the jaw: the fingers close on air.
    for attempts in [1usize, 3] {
        let cfg = SequencerConfig::with_attempts(attempts);
        let (o, sim) = sequencer::run(&r, &cfg, &mut |p| [p[0], p[1] + 0.04, p[2]], false);
        assert!(!o.success);
        assert_eq!(o.attempts, attempts);
        assert_eq!(o.targets.len(), attempts);
        let tests: Vec<bool> = o
            .log
            .iter()
            .filter(|x| x.phase == Phase::TestLift)
            .map(|x| x.ok)
            .collect();
        assert_eq!(
            tests,
            vec![false; attempts],
            "every test lift must fail: {:?}",
            o.log
        );
        assert!(!o.log.iter().any(|x| x.phase == Phase::Lift));
        // The cube stayed on the table.
        assert!((sim.cube()[2] - 0.42).abs() < 0.005);
    }
}

#[test]
fn the_clamp_raises_a_grasp_perceived_below_the_table_and_without_it_the_plan_collides() {
    use ecnp_robot::planner::{PlannerConfig, grasp_for};
    use ecnp_robot::sequencer::RetryTarget;
    let Some(r) = robot() else { return };
    let lowest =
        r.scene.table_top() + r.gripper.tip_below_tcp + PlannerConfig::default().table_clearance;
    let below = |p: [f64; 3]| [p[0], p[1], p[2] - 0.04];
    let p = below(r.scene.cube_pos);
    assert!(
        p[2] < lowest,
        "4 cm below the cube's centre is below the lowest grasp"
    );
    let clamped = PlannerConfig::default();
    let literal = PlannerConfig {
        clamp_grasp_height: false,
        ..clamped
    };
    assert_eq!(grasp_for(&r, &clamped, p).tcp[2], lowest);
    assert_eq!(grasp_for(&r, &literal, p).tcp[2], p[2]);
    // With the clamp the same error is a grasp at the lowest height, which holds the cube; without
    // it the descent is a plan into the table, refused every attempt.
    let (o, _) = sequencer::run(&r, &SequencerConfig::default(), &mut |x| below(x), false);
    assert!(o.success, "{:?}", o.log);
    let cfg = SequencerConfig {
        planner: literal,
        ..SequencerConfig::with_attempts(2)
    };
    let (o, _) = sequencer::run(&r, &cfg, &mut |x| below(x), false);
    assert!(!o.success && o.attempts == 2);
    let descents: Vec<&sequencer::PhaseRecord> =
        o.log.iter().filter(|x| x.phase == Phase::Descend).collect();
    assert_eq!(descents.len(), 2);
    assert!(
        descents.iter().all(|d| !d.ok && d.note.contains("collid")),
        "{descents:?}"
    );
    // A retry that does not re-perceive acts on the first target again: upstream is asked once.
    let mut asked = 0;
    let cfg = SequencerConfig {
        retry: RetryTarget::First,
        ..SequencerConfig::with_attempts(3)
    };
    let (o, _) = sequencer::run(
        &r,
        &cfg,
        &mut |p| {
            asked += 1;
            [p[0], p[1] + 0.04, p[2]]
        },
        false,
    );
    assert_eq!((asked, o.attempts, o.targets.len()), (1, 3, 3));
    assert!(o.targets.windows(2).all(|w| w[0] == w[1]));
}

#[test]
fn the_settings_key_of_the_kept_exp5_run_is_unchanged() {
    // measured/quick/robot/exp5-trials.jsonl: all 1800 records carry this key. A new setting at
    // its default must not change it, or every kept trial would be run again.
    let Some(dir) = model_dir() else { return };
    let r = Robot::load(&dir, Default::default()).unwrap();
    let spec = experiment::Exp5Spec::load("exp5", None).unwrap();
    let (_, seam) = experiment::calibrate(&r).unwrap();
    let Seam::Conservation { e0 } = seam else {
        panic!("{seam:?}")
    };
    let digest = ecnp_robot::model_files::digest(&dir).unwrap();
    assert_eq!(
        experiment::settings_key(&spec, e0, &digest),
        "d231db1eee7ba371"
    );
}

#[test]
fn the_seam_rescales_what_the_controller_receives() {
    let Some(r) = robot() else { return };
    let (p_clean, seam) = experiment::calibrate(&r).unwrap();
    let Seam::Conservation { e0 } = seam else {
        panic!()
    };
    assert!((e0 - energy(&p_clean)).abs() < 1e-15);
    assert!((e0 - 0.4264).abs() < 0.002, "E0 = {e0}");
    let job = |seam: SeamMode| TrialJob {
        noise: Some(PositionNoiseKind::DepthDrift),
        sigma: 0.04,
        source: None,
        seam,
        calibration: Default::default(),
        seed: 7,
        trial: 3,
    };
    let cal = experiment::Calibrated::new(&r, e0, None);
    let (off, _) = experiment::run_trial(
        &r,
        &SequencerConfig::with_attempts(1),
        &job(SeamMode::Off),
        &cal,
        None,
        false,
    );
    let (con, _) = experiment::run_trial(
        &r,
        &SequencerConfig::with_attempts(1),
        &job(SeamMode::Conservation),
        &cal,
        None,
        false,
    );
    // Same perception draw for both seams; only conservation puts it on the calibrated sphere.
    let (a, b) = (off.targets[0], con.targets[0]);
    // Depth drift moves z only (the cube rests where calibration saw it, to a micrometre).
    assert!(
        (a[0] - p_clean[0]).abs() < 1e-6 && (a[1] - p_clean[1]).abs() < 1e-6,
        "{a:?} vs {p_clean:?}"
    );
    assert_ne!(a[2], p_clean[2]);
    assert!((energy(&b) - e0).abs() < 1e-12);
    let k = (e0 / energy(&a)).sqrt();
    for i in 0..3 {
        assert!((b[i] - a[i] * k).abs() < 1e-12);
    }
}

#[test]
fn missing_and_broken_models_are_named() {
    let err = scene::resolve_model_dir(Some(std::path::Path::new("/no/panda")))
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("no Franka Panda model at /no/panda (--model-dir)"),
        "{err}"
    );
    assert!(err.contains("ECNP_MENAGERIE_DIR"));
    let tmp = tempfile::tempdir().unwrap();
    std::fs::create_dir(tmp.path().join("assets")).unwrap();
    std::fs::write(
        tmp.path().join("panda.xml"),
        "<mujoco><worldbody><body name='x'></worldbody></mujoco>",
    )
    .unwrap();
    let dir = scene::resolve_model_dir(Some(tmp.path())).unwrap();
    let err = Robot::load(&dir, Default::default())
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.starts_with(&format!(
            "{}: MuJoCo could not load the model",
            tmp.path().join("panda.xml").display()
        )),
        "{err}"
    );
}

#[test]
fn shipped_model_checksums_match_the_shared_copy() {
    let Some(d) = model_dir() else { return };
    assert_eq!(ecnp_robot::model_files::verify(&d).unwrap(), 73);
}

#[test]
fn a_fixed_offset_is_deterministic_and_the_tolerance_has_its_measured_shape() {
    use ecnp_robot::tolerance::{Axis, trial};
    let Some(r) = robot() else { return };
    let (p_clean, cons) = experiment::calibrate(&r).unwrap();
    let cfg = SequencerConfig::default();
    let run = |seam, axis, offset| trial(&r, &cfg, seam, p_clean, axis, offset);
    // The map (ecnp robot tolerance, 2026-12-18): too low is safe (the grasp height is clamped to
    // the table), 2 cm too high is not; sideways (y) it tolerates ±1.5 cm only.
    assert!(run(Seam::Off, Axis::Z, -0.03).success);
    assert!(!run(Seam::Off, Axis::Z, 0.02).success);
    assert!(run(Seam::Off, Axis::Y, 0.01).success && !run(Seam::Off, Axis::Y, 0.03).success);
    // Conservation puts a radial error back on the clean sphere: +3 cm fails without it, not with it.
    assert!(!run(Seam::Off, Axis::Radial, 0.03).success && run(cons, Axis::Radial, 0.03).success);
    // One trial per point suffices: the same offset twice gives the same trial, target included.
    assert_eq!(
        run(Seam::Off, Axis::X, 0.045),
        run(Seam::Off, Axis::X, 0.045)
    );
}

#[test]
fn a_kept_run_replays_bit_for_bit_and_an_edited_record_is_named() {
    let Some(dir) = model_dir() else { return };
    let out = tempfile::tempdir().unwrap();
    let spec = experiment::Exp5Spec::load("exp5", None).unwrap();
    let preset = ecnp_core::Preset::Smoke;
    experiment::run(&spec, preset, &dir, out.path(), 2, &mut |_| {}).unwrap();
    let replay = experiment::replay(&spec, preset, &dir, out.path(), 1).unwrap();
    // Smoke: one trial per cell and run; the first run's is run again in each of the 20 cells.
    assert_eq!(
        replay,
        experiment::Replay {
            compared: 20,
            mismatches: vec![]
        }
    );
    // One record edited (a failed grasp written as a success, or the reverse): that trial is named.
    let log = out.path().join("robot/exp5-trials.jsonl");
    let text = std::fs::read_to_string(&log).unwrap();
    let first = text
        .lines()
        .find(|l| l.contains("\"seed\":1,\"trial\":0"))
        .unwrap()
        .to_string();
    let edited = if first.contains("\"success\":true") {
        first.replace("\"success\":true", "\"success\":false")
    } else {
        first.replace("\"success\":false", "\"success\":true")
    };
    std::fs::write(&log, text.replace(&first, &edited)).unwrap();
    let replay = experiment::replay(&spec, preset, &dir, out.path(), 1).unwrap();
    assert_eq!(
        (replay.compared, replay.mismatches.len()),
        (20, 1),
        "{:?}",
        replay.mismatches
    );
    assert!(
        replay.mismatches[0].contains("exp5-trials.jsonl: trial ")
            && replay.mismatches[0].contains("kept success"),
        "{}",
        replay.mismatches[0]
    );
}

#[test]
fn a_clean_grasp_succeeds_over_the_whole_workspace_and_each_calibration_uses_what_it_says() {
    let Some(r) = robot() else { return };
    let spec = experiment::Exp5Spec::load("exp5_workspace", None).unwrap();
    let w = spec.workspace.clone().expect("a workspace grid");
    // The region's four corners and its centre, at both ends of the yaw range: the clean oracle
    // with the seam off picks the cube up at first try at each (the region is where the
    // controller works; a failure there would be the controller's, not the seam's).
    let mut poses = vec![];
    for x in w.x {
        for y in w.y {
            for yaw_deg in [-w.yaw_deg, w.yaw_deg] {
                poses.push(ecnp_robot::workspace::CubePose { x, y, yaw_deg });
            }
        }
    }
    poses.push(ecnp_robot::workspace::CubePose {
        x: 0.5,
        y: 0.0,
        yaw_deg: w.yaw_deg,
    });
    let cfg = SequencerConfig::with_attempts(1);
    for pose in &poses {
        let (o, sim) =
            sequencer::run_seeing_at(&r, &cfg, Some(pose), &mut |sim| Ok(sim.cube()), false);
        assert!(
            o.success && o.placed,
            "clean grasp at {pose:?}: {:?}",
            o.log.last()
        );
        // The target was the cube where it rested: the pose's x, y on the table.
        let t = o.targets[0];
        assert!(
            (t[0] - pose.x).abs() < 1e-3
                && (t[1] - pose.y).abs() < 1e-3
                && (t[2] - 0.42).abs() < 1e-3,
            "{t:?} vs {pose:?}"
        );
        drop(sim);
    }
    // The region's E0 is the mean over its clean perceptions, between the region's extremes
    // (‖p‖² over x 0.40–0.60, y ±0.15 at z 0.42: 0.3364 to 0.5589).
    let (e0, used) = experiment::calibrate_workspace(&spec, &r, &w).unwrap();
    assert_eq!(used, w.calibration_poses);
    assert!((0.3364..0.5589).contains(&e0), "{e0}");
    // At a pose off the default, the scene's E0 moves a clean target (the paper's rule told the
    // wrong norm); the oracle's and the plane's leave a clean one where it is.
    let (_, seam) = experiment::calibrate(&r).unwrap();
    let Seam::Conservation { e0: scene_e0 } = seam else {
        panic!()
    };
    let cal = experiment::Calibrated::new(&r, scene_e0, Some(e0));
    let pose = ecnp_robot::workspace::CubePose {
        x: 0.6,
        y: 0.15,
        yaw_deg: 0.0,
    };
    let job = |calibration| TrialJob {
        noise: None,
        sigma: 0.0,
        source: None,
        seam: SeamMode::Conservation,
        calibration,
        seed: 1,
        trial: 0,
    };
    let target = |c| {
        experiment::run_trial(&r, &cfg, &job(c), &cal, Some(&pose), false)
            .0
            .targets[0]
    };
    let moved =
        |t: [f64; 3]| ((t[0] - 0.6).powi(2) + (t[1] - 0.15).powi(2) + (t[2] - 0.42).powi(2)).sqrt();
    use ecnp_robot::workspace::Calibration;
    assert!(
        moved(target(Calibration::Scene)) > 0.05,
        "{:?}",
        target(Calibration::Scene)
    );
    let (oracle, plane) = (target(Calibration::Oracle), target(Calibration::TablePlane));
    // Within a millimetre: the cube settles 0.34 mm into its contact with the table by the time
    // the gripper has opened, which the plane's nominal height (table + half the edge) does not
    // know.
    assert!(
        moved(oracle) < 1e-3 && moved(plane) < 1e-3,
        "{oracle:?} {plane:?}"
    );
}
