//! The camera's coverage of the table: the clean perception error at each cube position of a
//! grid over a region, with the arm waiting at home as it does when the sequencer looks. The
//! first measurement towards Exp 5 in a world that moves (the cube anywhere on the table): a
//! camera that calibrates E0 at one position says nothing of the others, and a seam is only as
//! good as the perception behind it where the cube actually lies.

use std::path::Path;

use crate::camera::Camera;
use crate::control::Sim;
use crate::depth_perception::NotSeen;
use crate::error::RobotError;
use crate::experiment::CameraSpec;
use crate::robot::Robot;
use crate::scene::SceneConfig;

/// A rectangle of cube positions on the table, sampled on a square grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Region {
    /// x from, to (m).
    pub x: [f64; 2],
    /// y from, to (m).
    pub y: [f64; 2],
    /// Grid step (m).
    pub step: f64,
}

impl Region {
    /// The region a user's cube may lie in by default: x 0.35–0.65 m, y ±0.20 m in steps of
    /// 5 cm (the arm reaches all of it from home with the grasp pose the sequencer plans; the
    /// table runs x 0.30–0.80, y ±0.35).
    pub const WORKSPACE: Region = Region { x: [0.35, 0.65], y: [-0.20, 0.20], step: 0.05 };

    /// The grid's positions, x fastest; an error naming the bound that is not a finite,
    /// ordered range on the table or a step that is not positive.
    pub fn points(&self, scene: &SceneConfig) -> Result<Vec<[f64; 2]>, String> {
        if !(self.step.is_finite() && self.step > 0.0) {
            return Err(format!("the grid step must be finite and > 0, got {}", self.step));
        }
        let mut axes = vec![];
        for (axis, r, c, h) in [("x", self.x, scene.table_center[0], scene.table_half[0]), ("y", self.y, scene.table_center[1], scene.table_half[1])] {
            let on_table = |v: f64| v.is_finite() && (v - c).abs() <= h;
            if !(on_table(r[0]) && on_table(r[1]) && r[0] <= r[1]) {
                return Err(format!("{axis} range {:?} is not an ordered range on the table ({:.2} to {:.2} m)", r, c - h, c + h));
            }
            // Steps counted, not accumulated, so the far bound is hit to the last bit.
            let n = ((r[1] - r[0]) / self.step + 1e-9).floor() as usize;
            axes.push((0..=n).map(|i| r[0] + i as f64 * self.step).collect::<Vec<f64>>());
        }
        Ok(axes[1].iter().flat_map(|&y| axes[0].iter().map(move |&x| [x, y])).collect())
    }
}

/// What the clean camera found with the cube at one position.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CoveragePoint {
    /// The cube's position on the table (x, y), m.
    pub at: [f64; 2],
    /// The distance from the located centre to the cube's true centre at rest (m) and the top-face
    /// points seen, or why no cube was found.
    pub seen: Result<(f64, usize), NotSeen>,
}

/// The clean perception error of `spec`'s camera (no error source on, `spec.base`'s occlusion
/// setting) with the cube resting at every position of `region`, in `scene` otherwise, the arm at
/// home or, with `look_from`, its hand moved there first as the sequencer moves it before a look.
pub fn coverage(
    model_dir: &Path,
    scene: &SceneConfig,
    spec: &CameraSpec,
    region: &Region,
    look_from: Option<[f64; 3]>,
) -> Result<Vec<CoveragePoint>, RobotError> {
    let points = region.points(scene).map_err(|why| RobotError::Spec { origin: "coverage region".into(), why })?;
    let camera = Camera::new(spec.camera);
    let mut out = Vec::with_capacity(points.len());
    for at in points {
        let robot = Robot::load(model_dir, SceneConfig { cube_pos: [at[0], at[1], scene.cube_pos[2]], ..scene.clone() })?;
        let mut sim = Sim::new(&robot, Default::default(), false);
        sim.hold(0.5);
        if let Some(at) = look_from {
            crate::sequencer::move_to_look(&mut sim, &robot, at, "--look-from")?;
        }
        let truth = sim.cube();
        let seen =
            spec.clean_look(&camera, &mut sim, &robot).map(|l| (l.centre.iter().zip(truth).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt(), l.top_points));
        out.push(CoveragePoint { at, seen });
    }
    Ok(out)
}

/// The worst clean error over `points` (m), and how many positions found no cube.
pub fn worst(points: &[CoveragePoint]) -> (f64, usize) {
    let error = points.iter().filter_map(|p| p.seen.ok()).map(|(e, _)| e).fold(0.0, f64::max);
    (error, points.iter().filter(|p| p.seen.is_err()).count())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_covers_the_region_and_refuses_what_is_off_the_table() {
        let scene = SceneConfig::default();
        let p = Region::WORKSPACE.points(&scene).unwrap();
        assert_eq!(p.len(), 7 * 9);
        assert_eq!((p[0], p[6], p[62]), ([0.35, -0.2], [0.65, -0.2], [0.65, 0.2]));
        let off = Region { x: [0.2, 0.5], ..Region::WORKSPACE }.points(&scene).unwrap_err();
        assert!(off.starts_with("x range [0.2, 0.5] is not an ordered range on the table (0.30 to 0.80 m)"), "{off}");
        assert!(Region { y: [0.1, -0.1], ..Region::WORKSPACE }.points(&scene).is_err());
        assert!(Region { step: 0.0, ..Region::WORKSPACE }.points(&scene).unwrap_err().contains("step"));
    }
}
