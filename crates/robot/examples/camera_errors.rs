//! How far each depth-camera error source moves the perceived cube at rest: 40 trials per level,
//! the mean and RMS error per axis and the RMS of its length, and how many frames saw no cube.
//! `cargo run --release -p ecnp-robot --example camera_errors` (with ECNP_MENAGERIE_DIR set).

use ecnp_core::rng::seeded;
use ecnp_robot::camera::{Camera, CameraConfig};
use ecnp_robot::control::Sim;
use ecnp_robot::depth_errors::DepthErrors;
use ecnp_robot::depth_perception::{CameraPerception, LocateConfig};
use ecnp_robot::robot::Robot;
use ecnp_robot::scene;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let robot = Robot::load(&scene::resolve_model_dir(None)?, Default::default())?;
    let mut sim = Sim::new(&robot, Default::default(), false);
    sim.hold(0.5);
    let truth = sim.cube();
    let cam = Camera::new(CameraConfig::default());
    let e = DepthErrors::default;
    let levels = [
        ("clean", e()),
        (
            "noise a 1 mm, b 2.5e-3/m",
            DepthErrors {
                noise_a: 0.001,
                noise_b: 0.0025,
                ..e()
            },
        ),
        (
            "noise a 2 mm, b 5e-3/m",
            DepthErrors {
                noise_a: 0.002,
                noise_b: 0.005,
                ..e()
            },
        ),
        (
            "noise a 4 mm, b 1e-2/m",
            DepthErrors {
                noise_a: 0.004,
                noise_b: 0.01,
                ..e()
            },
        ),
        (
            "quantum 2 mm",
            DepthErrors {
                quantum: 0.002,
                ..e()
            },
        ),
        (
            "quantum 5 mm",
            DepthErrors {
                quantum: 0.005,
                ..e()
            },
        ),
        (
            "quantum 10 mm",
            DepthErrors {
                quantum: 0.01,
                ..e()
            },
        ),
        (
            "dropout 30 %",
            DepthErrors {
                dropout: 0.3,
                ..e()
            },
        ),
        (
            "dropout 60 %",
            DepthErrors {
                dropout: 0.6,
                ..e()
            },
        ),
        (
            "dropout 85 %",
            DepthErrors {
                dropout: 0.85,
                ..e()
            },
        ),
        (
            "rotation 1°",
            DepthErrors {
                rotation_deg: 1.0,
                ..e()
            },
        ),
        (
            "rotation 2°",
            DepthErrors {
                rotation_deg: 2.0,
                ..e()
            },
        ),
        (
            "rotation 4°",
            DepthErrors {
                rotation_deg: 4.0,
                ..e()
            },
        ),
        (
            "translation 1 cm",
            DepthErrors {
                translation: 0.01,
                ..e()
            },
        ),
    ];
    println!(
        "{:<26} {:>6} {:>24} {:>24} {:>9}",
        "source", "blind", "mean x, y, z (mm)", "RMS x, y, z (mm)", "RMS |e|"
    );
    for (name, errors) in levels {
        let (mut errs, mut blind) = (vec![], 0);
        for trial in 0..40 {
            let mut eyes =
                CameraPerception::new(&cam, errors, LocateConfig::default(), seeded(trial));
            match eyes.perceive(&mut sim.data, &robot.robot_geom, &robot.scene) {
                Ok(l) => errs.push(std::array::from_fn::<f64, 3, _>(|k| {
                    (l.centre[k] - truth[k]) * 1e3
                })),
                Err(_) => blind += 1,
            }
        }
        let n = errs.len() as f64;
        let mean: [f64; 3] = std::array::from_fn(|k| errs.iter().map(|e| e[k]).sum::<f64>() / n);
        let rms: [f64; 3] =
            std::array::from_fn(|k| (errs.iter().map(|e| e[k] * e[k]).sum::<f64>() / n).sqrt());
        let len = (rms.iter().map(|r| r * r).sum::<f64>()).sqrt();
        let f = |v: [f64; 3]| format!("{:.2}, {:.2}, {:.2}", v[0], v[1], v[2]);
        println!(
            "{name:<26} {blind:>6} {:>24} {:>24} {len:>9.2}",
            f(mean),
            f(rms)
        );
    }
    Ok(())
}
