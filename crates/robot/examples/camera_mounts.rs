//! How much of the cube the arm hides as the camera's mount turns about the vertical through the
//! cube (the `occlusion` source's pilot): at home, for each azimuth, the cube pixels seen with the
//! arm in the way and through it, and the clean estimate's error both ways.
//! `cargo run --release -p ecnp-robot --example camera_mounts` (with ECNP_MENAGERIE_DIR set).

use ecnp_robot::camera::{Camera, CameraConfig};
use ecnp_robot::control::Sim;
use ecnp_robot::depth_perception::{LocateConfig, locate};
use ecnp_robot::robot::Robot;
use ecnp_robot::scene;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let robot = Robot::load(&scene::resolve_model_dir(None)?, Default::default())?;
    let mut sim = Sim::new(&robot, Default::default(), false);
    sim.hold(0.5);
    let truth = sim.cube();
    println!(
        "{:>8} {:>14} {:>14} {:>12} {:>12}",
        "azimuth", "cube px (arm)", "cube px (thru)", "err arm mm", "err thru mm"
    );
    for az in
        std::env::args()
            .nth(1)
            .map_or(Ok((0..360).step_by(15).collect::<Vec<i32>>()), |a| {
                a.split(',')
                    .map(str::parse)
                    .collect::<Result<Vec<i32>, _>>()
            })?
    {
        let cfg = CameraConfig::default().turned(az as f64);
        let cam = Camera::new(cfg);
        let mut row = vec![];
        for arm in [true, false] {
            let im = cam.capture(&mut sim.data, &cam.pose, arm);
            let cube_px = im
                .geom
                .iter()
                .flatten()
                .filter(|&&g| g == robot.cube_geom)
                .count();
            let err = match locate(
                &im,
                &cam,
                &robot.robot_geom,
                &robot.scene,
                &LocateConfig::default(),
            ) {
                Ok(l) => format!(
                    "{:.2}",
                    (0..3)
                        .map(|k| (l.centre[k] - truth[k]).powi(2))
                        .sum::<f64>()
                        .sqrt()
                        * 1e3
                ),
                Err(e) => format!("blind ({e})"),
            };
            row.push((cube_px, err));
        }
        println!(
            "{az:>8} {:>14} {:>14} {:>12} {:>12}",
            row[0].0, row[1].0, row[0].1, row[1].1
        );
    }
    Ok(())
}
