//! The camera's coverage of the table: the clean perception error at each cube pose of a grid
//! over a region (positions × yaws), the hand where the sequencer puts it before a look. Exp 5 in
//! a world that moves (the cube anywhere on the table) needs it: a camera that calibrates E0 at
//! one position says nothing of the others, and a seam is only as good as the perception behind
//! it where the cube actually lies. `ecnp robot coverage` maps any mount; a workspace grid
//! through a camera keeps its own map in its result.

use ecnp_core::results::{CoverageLook, CoverageMap};
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::error::RobotError;
use crate::experiment::CameraSpec;
use crate::robot::Robot;
use crate::scene::SceneConfig;
use crate::workspace::CubePose;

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
    pub const WORKSPACE: Region = Region {
        x: [0.35, 0.65],
        y: [-0.20, 0.20],
        step: 0.05,
    };

    /// The grid's positions, x fastest; an error naming the bound that is not a finite,
    /// ordered range on the table or a step that is not positive.
    pub fn points(&self, scene: &SceneConfig) -> Result<Vec<[f64; 2]>, String> {
        if !(self.step.is_finite() && self.step > 0.0) {
            return Err(format!(
                "the grid step must be finite and > 0, got {}",
                self.step
            ));
        }
        let mut axes = vec![];
        for (axis, r, c, h) in [
            ("x", self.x, scene.table_center[0], scene.table_half[0]),
            ("y", self.y, scene.table_center[1], scene.table_half[1]),
        ] {
            let on_table = |v: f64| v.is_finite() && (v - c).abs() <= h;
            if !(on_table(r[0]) && on_table(r[1]) && r[0] <= r[1]) {
                return Err(format!(
                    "{axis} range {:?} is not an ordered range on the table ({:.2} to {:.2} m)",
                    r,
                    c - h,
                    c + h
                ));
            }
            // Steps counted, not accumulated, and each point rounded to the micrometre, so that a
            // grid point is the decimal it names (0.4 + 0.2 is 0.6, not 0.6000000000000001).
            let n = ((r[1] - r[0]) / self.step + 1e-9).floor() as usize;
            axes.push(
                (0..=n)
                    .map(|i| ((r[0] + i as f64 * self.step) * 1e6).round() / 1e6)
                    .collect::<Vec<f64>>(),
            );
        }
        Ok(axes[1]
            .iter()
            .flat_map(|&y| axes[0].iter().map(move |&x| [x, y]))
            .collect())
    }
}

/// What a coverage map covers beside its region: the grid step and the cube's yaws. An
/// experiment's `[coverage]` section (its region is the workspace's); a preset may set its own.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CoverageSpec {
    /// Grid step, m.
    pub step: f64,
    /// The cube's yaws, degrees (each position is looked at once per yaw).
    pub yaw_deg: Vec<f64>,
}

impl CoverageSpec {
    /// An error naming the step or yaw that is not usable: the step finite and > 0, at least one
    /// yaw, each finite and within ±45° (a square cube repeats every 90°).
    pub fn check(&self) -> Result<(), String> {
        if !(self.step.is_finite() && self.step > 0.0) {
            return Err(format!("step = {}: must be finite and > 0", self.step));
        }
        match self
            .yaw_deg
            .iter()
            .find(|y| !(y.is_finite() && y.abs() <= 45.0))
        {
            _ if self.yaw_deg.is_empty() => Err(
                "yaw_deg lists no yaw: give at least one (0 for the cube square to the table)"
                    .into(),
            ),
            Some(y) => Err(format!(
                "yaw_deg {y}: each yaw must be finite and within ±45° (a cube repeats every 90°)"
            )),
            None => Ok(()),
        }
    }
}

/// The clean perception error of `spec`'s camera (no error source on, `spec.base`'s occlusion
/// setting) with the cube resting at every position of `region` at every yaw of `yaws` (yaw
/// slowest), `robot`'s scene otherwise, the arm at home or, with `look_from`, its hand moved there
/// first as the sequencer moves it before a look.
pub fn coverage(
    robot: &Robot,
    spec: &CameraSpec,
    region: &Region,
    yaws: &[f64],
    look_from: Option<[f64; 3]>,
) -> Result<CoverageMap, RobotError> {
    let points = region
        .points(&robot.scene)
        .map_err(|why| RobotError::Spec {
            origin: "coverage region".into(),
            why,
        })?;
    let camera = Camera::new(spec.camera);
    let mut looks = Vec::with_capacity(points.len() * yaws.len());
    for &yaw_deg in yaws {
        for &at in &points {
            let pose = CubePose {
                x: at[0],
                y: at[1],
                yaw_deg,
            };
            let mut sim = crate::experiment::rest_at(robot, &pose, look_from, "--look-from")?;
            let truth = sim.cube();
            let look = match spec.clean_look(&camera, &mut sim, robot) {
                Ok(l) => CoverageLook {
                    at,
                    yaw_deg,
                    error: Some(distance(l.centre, truth)),
                    top_points: l.top_points,
                    not_seen: None,
                },
                Err(why) => CoverageLook {
                    at,
                    yaw_deg,
                    error: None,
                    top_points: 0,
                    not_seen: Some(why.to_string()),
                },
            };
            looks.push(look);
        }
    }
    let c = &spec.camera;
    let hand = match look_from {
        Some(p) => format!("the hand moved to ({}, {}, {}) m first", p[0], p[1], p[2]),
        None => "the arm waiting at home".into(),
    };
    let camera = format!(
        "camera at ({}, {}, {}) m looking at ({}, {}, {}), {}° vertical field, {} × {} pixels, {hand}{}",
        c.position[0],
        c.position[1],
        c.position[2],
        c.look_at[0],
        c.look_at[1],
        c.look_at[2],
        c.fov_y_deg,
        c.width,
        c.height,
        if spec.base.arm_occludes {
            ""
        } else {
            ", the arm left out of the image"
        }
    );
    Ok(CoverageMap {
        camera,
        step: region.step,
        looks,
    })
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_covers_the_region_and_refuses_what_is_off_the_table() {
        let scene = SceneConfig::default();
        let p = Region::WORKSPACE.points(&scene).unwrap();
        assert_eq!(p.len(), 7 * 9);
        assert_eq!(
            (p[0], p[6], p[62]),
            ([0.35, -0.2], [0.65, -0.2], [0.65, 0.2])
        );
        assert_eq!(p[8], [0.4, -0.15]);
        let off = Region {
            x: [0.2, 0.5],
            ..Region::WORKSPACE
        }
        .points(&scene)
        .unwrap_err();
        assert!(
            off.starts_with(
                "x range [0.2, 0.5] is not an ordered range on the table (0.30 to 0.80 m)"
            ),
            "{off}"
        );
        assert!(
            Region {
                y: [0.1, -0.1],
                ..Region::WORKSPACE
            }
            .points(&scene)
            .is_err()
        );
        assert!(
            Region {
                step: 0.0,
                ..Region::WORKSPACE
            }
            .points(&scene)
            .unwrap_err()
            .contains("step")
        );
    }

    #[test]
    fn a_coverage_spec_refuses_no_yaw_a_yaw_beyond_45_degrees_and_a_bad_step() {
        let ok = CoverageSpec {
            step: 0.05,
            yaw_deg: vec![-15.0, 0.0, 15.0],
        };
        assert_eq!(ok.check(), Ok(()));
        assert!(
            CoverageSpec {
                yaw_deg: vec![],
                ..ok.clone()
            }
            .check()
            .unwrap_err()
            .contains("no yaw")
        );
        assert!(
            CoverageSpec {
                yaw_deg: vec![0.0, 60.0],
                ..ok.clone()
            }
            .check()
            .unwrap_err()
            .starts_with("yaw_deg 60")
        );
        assert!(
            CoverageSpec {
                step: f64::NAN,
                ..ok
            }
            .check()
            .unwrap_err()
            .starts_with("step = NaN")
        );
    }
}
