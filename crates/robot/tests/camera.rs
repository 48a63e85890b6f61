//! The depth camera and the perception module that sees through it, on the real Menagerie Panda
//! scene: the clean estimate's accuracy, the failures it reports instead of guessing, the arm's
//! occlusion, a miscalibrated camera's systematic error and determinism.

use std::path::PathBuf;

use ecnp_core::rng::seeded;
use ecnp_robot::camera::{Camera, CameraConfig, Pose};
use ecnp_robot::control::Sim;
use ecnp_robot::depth_errors::DepthErrors;
use ecnp_robot::depth_perception::{CameraPerception, LocateConfig, NotSeen, locate};
use ecnp_robot::robot::Robot;
use ecnp_robot::scene;
use ecnp_robot::sequencer::{self, Phase, SequencerConfig};

fn model_dir() -> Option<PathBuf> {
    ecnp_testkit::env_dir(
        scene::MODEL_DIR_ENV,
        "the Menagerie franka_emika_panda folder",
    )
}

/// The scene on the Menagerie Panda (None, and the test skipped by name, where the folder is not set).
fn robot() -> Option<Robot> {
    Some(Robot::load(&model_dir()?, Default::default()).expect("the scene builds"))
}

/// The simulation at home with the cube settled on the table, and the default camera.
fn at_rest(r: &Robot) -> (Sim<'_>, Camera) {
    let mut sim = Sim::new(r, Default::default(), false);
    sim.hold(0.5);
    (sim, Camera::new(CameraConfig::default()))
}

fn error_mm(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt() * 1000.0
}

#[test]
fn the_clean_camera_finds_the_cube_within_two_millimetres() {
    let Some(r) = robot() else { return };
    let (mut sim, cam) = at_rest(&r);
    let image = cam.capture(&mut sim.data, &cam.pose, true);
    let found = locate(
        &image,
        &cam,
        &r.robot_geom,
        &r.scene,
        &LocateConfig::default(),
    )
    .expect("the cube is in view");
    // Measured 0.46 mm (a top face of ~30 pixels, their centroid off by a fraction of a pixel);
    // the bound is 2 mm.
    let e = error_mm(found.centre, sim.cube());
    assert!(e < 2.0, "clean error {e:.2} mm, {found:?}");
    assert!(
        found.cube_points >= 20 && found.top_points >= 10,
        "{found:?}"
    );
    // The table's plane is found to a fraction of a millimetre.
    assert!(found.plane_rms < 1e-3, "{found:?}");
}

#[test]
fn a_camera_that_sees_no_cube_or_no_table_says_so() {
    let Some(r) = robot() else { return };
    let mut sim = Sim::new(&r, Default::default(), false);
    // Looking at an empty stretch of the table with a narrow field: a table, no cube.
    let away = Camera::new(CameraConfig {
        look_at: [0.6, 0.25, 0.41],
        fov_y_deg: 10.0,
        ..Default::default()
    });
    let image = away.capture(&mut sim.data, &away.pose, true);
    assert!(matches!(
        locate(
            &image,
            &away,
            &r.robot_geom,
            &r.scene,
            &LocateConfig::default()
        ),
        Err(NotSeen::NoCube { needed: 4, .. })
    ));
    // Looking up: nothing at all.
    let sky = Camera::new(CameraConfig {
        look_at: [0.5, -0.35, 2.0],
        ..Default::default()
    });
    let image = sky.capture(&mut sim.data, &sky.pose, true);
    assert_eq!(image.returns(), 0);
    assert_eq!(
        locate(
            &image,
            &sky,
            &r.robot_geom,
            &r.scene,
            &LocateConfig::default()
        ),
        Err(NotSeen::NoTable { points: 0 })
    );
}

#[test]
fn the_arm_is_seen_unless_the_camera_looks_through_it() {
    let Some(r) = robot() else { return };
    let mut sim = Sim::new(&r, Default::default(), false);
    let cam = Camera::new(CameraConfig::default());
    let count = |im: &ecnp_robot::camera::DepthImage, robot: bool| {
        im.geom
            .iter()
            .flatten()
            .filter(|&&g| r.robot_geom[g] == robot)
            .count()
    };
    let seen = cam.capture(&mut sim.data, &cam.pose, true);
    let through = cam.capture(&mut sim.data, &cam.pose, false);
    assert!(
        count(&seen, true) > 100,
        "the hand over the cube is in view"
    );
    assert_eq!(count(&through, true), 0);
    // What the arm hid is seen through it: more scene pixels, never fewer.
    assert!(count(&through, false) > count(&seen, false));
}

#[test]
fn a_mount_turned_behind_the_hand_sees_less_of_the_cube_and_then_none() {
    let Some(r) = robot() else { return };
    let (mut sim, _) = at_rest(&r);
    let truth = sim.cube();
    let look = |turn: f64, arm: bool, sim: &mut Sim| {
        let errors = DepthErrors {
            turn_deg: turn,
            arm_occludes: arm,
            ..Default::default()
        };
        CameraPerception::new(
            &Camera::new(CameraConfig::default()),
            errors,
            LocateConfig::default(),
            seeded(0),
        )
        .perceive(&mut sim.data, &r.robot_geom, &r.scene)
    };
    // Measured: 34, 22 and 4 of the cube's 44 pixels seen at 78°, 80° and 82° (examples/
    // camera_mounts.rs), the partial top face pulling the estimate 3.0 and 5.9 mm off; seen
    // through the arm the same mounts stay near a millimetre.
    let hidden = look(80.0, true, &mut sim).expect("part of the cube in view");
    let through = look(80.0, false, &mut sim).expect("the whole cube in view");
    assert!(
        hidden.cube_points < through.cube_points,
        "{hidden:?} {through:?}"
    );
    assert!(
        error_mm(hidden.centre, truth) > 3.0 && error_mm(through.centre, truth) < 2.0,
        "{hidden:?} {through:?}"
    );
    assert!(matches!(
        look(82.0, true, &mut sim),
        Err(NotSeen::NoCube { .. })
    ));
    assert!(look(82.0, false, &mut sim).is_ok());
}

#[test]
fn a_rotated_camera_errs_by_its_range_times_the_angle() {
    let Some(r) = robot() else { return };
    let (mut sim, cam) = at_rest(&r);
    // The camera really tilted 1° about its own x axis (its image rows), believed where it was.
    let a = 1f64.to_radians();
    let tilt = Pose {
        rot: [
            [1.0, 0.0, 0.0],
            [0.0, a.cos(), -a.sin()],
            [0.0, a.sin(), a.cos()],
        ],
        origin: [0.0; 3],
    };
    let image = cam.capture(&mut sim.data, &cam.pose.perturbed(&tilt), true);
    let found = locate(
        &image,
        &cam,
        &r.robot_geom,
        &r.scene,
        &LocateConfig::default(),
    )
    .expect("the cube stays in view");
    // The cube is ~0.59 m away: a 1° error moves what the camera sees by ~10.3 mm. The estimate
    // lands on the table plane the same tilt displaces, so the error is of that size, not equal.
    let range = error_mm(cam.pose.origin, sim.cube()) / 1000.0;
    let expected = range * a * 1000.0;
    let e = error_mm(found.centre, sim.cube());
    assert!(
        e > 0.5 * expected && e < 1.5 * expected,
        "error {e:.2} mm, range × angle {expected:.2} mm"
    );
}

#[test]
fn a_trial_perceives_the_same_on_every_run() {
    let Some(r) = robot() else { return };
    let (mut sim, cam) = at_rest(&r);
    let errors = DepthErrors {
        noise_a: 0.001,
        noise_b: 0.0025,
        quantum: 0.001,
        dropout: 0.1,
        rotation_deg: 0.5,
        translation: 0.002,
        arm_occludes: true,
        turn_deg: 0.0,
    };
    let look = |seed: u64, sim: &mut Sim| {
        let mut p = CameraPerception::new(&cam, errors, LocateConfig::default(), seeded(seed));
        let first = p
            .perceive(&mut sim.data, &r.robot_geom, &r.scene)
            .expect("in view");
        let second = p
            .perceive(&mut sim.data, &r.robot_geom, &r.scene)
            .expect("in view");
        (first, second)
    };
    let (a1, a2) = look(5, &mut sim);
    let (b1, b2) = look(5, &mut sim);
    assert_eq!((a1, a2), (b1, b2));
    // Frame errors are drawn afresh at each look; the extrinsic error stays for the trial.
    assert_ne!(a1.centre, a2.centre);
    assert_ne!(look(6, &mut sim).0.centre, a1.centre);
}

#[test]
fn the_sequencer_picks_the_cube_it_sees_and_counts_a_blind_attempt_as_failed() {
    let Some(r) = robot() else { return };
    let cam = Camera::new(CameraConfig::default());
    let mut eyes = CameraPerception::new(
        &cam,
        DepthErrors::default(),
        LocateConfig::default(),
        seeded(1),
    );
    let cfg = SequencerConfig::default();
    let (o, _) = sequencer::run_seeing(
        &r,
        &cfg,
        &mut |sim| {
            eyes.perceive(&mut sim.data, &r.robot_geom, &r.scene)
                .map(|l| l.centre)
        },
        false,
    );
    assert!(
        o.success && o.placed && o.attempts == 1,
        "{:?}",
        o.log.last()
    );
    assert!(
        error_mm(o.targets[0], r.scene.cube_pos) < 2.5,
        "{:?}",
        o.targets
    );
    // Blind: every attempt fails at perception, none moves the arm, and nothing panics.
    let (o, sim) = sequencer::run_seeing(
        &r,
        &cfg,
        &mut |_| {
            Err(NotSeen::NoCube {
                points: 0,
                needed: 4,
            })
        },
        false,
    );
    assert!(!o.success && o.attempts == cfg.max_attempts && o.targets.is_empty());
    let failed: Vec<_> = o
        .log
        .iter()
        .filter(|p| p.phase == Phase::Home && !p.ok)
        .collect();
    assert_eq!(failed.len(), cfg.max_attempts);
    assert!(
        failed[0]
            .note
            .starts_with("perception failed: no cube in view"),
        "{}",
        failed[0].note
    );
    assert!(
        error_mm(sim.cube(), r.scene.cube_pos) < 1.0,
        "the cube was not touched"
    );
}

#[test]
fn the_coverage_map_finds_the_cube_where_the_experiment_calibrates() {
    let Some(dir) = model_dir() else { return };
    let spec = ecnp_robot::experiment::Exp5Spec::load("exp5_camera", None).unwrap();
    let robot = Robot::load(&dir, spec.scene.clone()).unwrap();
    // The default rest position and its neighbour 5 cm towards the base, one row.
    let region = ecnp_robot::coverage::Region {
        x: [0.45, 0.5],
        y: [0.0, 0.0],
        step: 0.05,
    };
    let map = ecnp_robot::coverage::coverage(
        &robot,
        spec.camera.as_ref().unwrap(),
        &region,
        &[0.0],
        None,
    )
    .unwrap();
    assert_eq!(
        map.looks
            .iter()
            .map(|l| (l.at, l.yaw_deg))
            .collect::<Vec<_>>(),
        [([0.45, 0.0], 0.0), ([0.5, 0.0], 0.0)]
    );
    // At the calibration position the map agrees with the camera's own test (under 2 mm).
    let l = &map.looks[1];
    assert!(
        l.error.expect("the cube is seen where Exp 5 calibrates") < 2e-3 && l.top_points >= 10,
        "{l:?}"
    );
}

#[test]
fn the_workspace_camera_sees_the_cube_within_2_mm_over_the_whole_region_at_every_yaw() {
    let Some(dir) = model_dir() else { return };
    let spec = ecnp_robot::experiment::Exp5Spec::load("exp5_workspace_camera", None).unwrap();
    let (camera, w, c) = (
        spec.camera.as_ref().unwrap(),
        spec.workspace.as_ref().unwrap(),
        spec.coverage.as_ref().unwrap(),
    );
    let robot = Robot::load(&dir, spec.scene.clone()).unwrap();
    // The experiment's own map: the region's 5 cm grid (35 positions) at the yaws its trials
    // draw from (the ends and the middle of ±15°), the hand moved to the experiment's look_from
    // first as the sequencer moves it: every cube found, the worst clean error under 2 mm.
    assert_eq!(
        (c.step, c.yaw_deg.as_slice()),
        (0.05, [-w.yaw_deg, 0.0, w.yaw_deg].as_slice())
    );
    let region = ecnp_robot::coverage::Region {
        x: w.x,
        y: w.y,
        step: c.step,
    };
    let map = ecnp_robot::coverage::coverage(
        &robot,
        camera,
        &region,
        &c.yaw_deg,
        spec.sequencer.look_from,
    )
    .unwrap();
    assert_eq!(map.looks.len(), 3 * 35);
    let (worst, blind) = map.worst();
    assert_eq!(blind, 0, "{map:?}");
    assert!(worst < 2e-3, "worst clean error {worst} m");
    // With the arm waiting at home, as exp5_camera looks, the same mount loses the cube behind
    // the hand: the look position is what makes the region visible.
    let home = ecnp_robot::coverage::coverage(&robot, camera, &region, &[0.0], None).unwrap();
    assert!(home.worst().1 > 0);
}
