//! Experiment 5 in a world that moves (beyond the paper, `exp5_workspace`): the cube placed per
//! trial at a random pose over a region of the table, and the ways a conservation seam's E0 can be
//! calibrated when the answer's norm is no longer one number.
//!
//! The paper calibrates `E0 = ‖p_clean‖²` at its one cube position (§4.5) and names per-object
//! calibration as open (§5). With the cube anywhere, each strategy here says what it knows:
//! * `scene`: E0 once, at the scene's default resting cube (the paper's rule, applied unchanged to
//!   a cube that is now elsewhere);
//! * `oracle`: E0 = ‖true centre‖² of each trial's cube: told the answer's norm, which only a
//!   simulator knows (the upper bound, the paper's setting at every pose);
//! * `workspace`: one E0 for the region, the mean of ‖p‖² over clean perceptions of the cube at
//!   random poses (drawn apart from the trials'), as a user could calibrate once;
//! * `table_plane`: per perception, `E0 = p̃x² + p̃y² + h²`, with `h` the height of a resting
//!   cube's centre (the table plane's height, which the robot measures and the planner already
//!   uses, plus half the cube's known edge): what the robot can measure about an object on a table.

use rand::Rng;
use serde::{Deserialize, Serialize};

use ecnp_core::position::Seam;
use ecnp_core::rng::{derive_seed, seeded};

ecnp_core::closed_set! {
    /// How a conservation seam's E0 is calibrated.
    #[derive(Default)]
    pub enum Calibration: "calibration" {
        /// Once, at the scene's default resting cube (the paper's).
        #[default]
        Scene => "scene",
        /// Per trial, the true centre's squared norm (an oracle: only the simulator knows it).
        Oracle => "oracle",
        /// Once for the region: the mean squared norm of clean perceptions at random poses.
        Workspace => "workspace",
        /// Per perception, from the perceived x, y and the measured height of a resting cube.
        TablePlane => "table_plane",
    }
}

impl Calibration {
    /// What the strategy uses, in words (for tables and the protocol).
    pub fn uses(self) -> &'static str {
        match self {
            Calibration::Scene => {
                "the clean perception of the cube at the scene's default position, once"
            }
            Calibration::Oracle => {
                "the simulator's true position of each trial's cube (not available to a robot)"
            }
            Calibration::Workspace => {
                "clean perceptions of the cube at random poses over the region, once"
            }
            Calibration::TablePlane => {
                "the perceived x, y and the table plane's measured height plus half the cube's edge"
            }
        }
    }

    /// The name of the conservation cell calibrated so: `conservation` (the scene's, the paper's)
    /// or `conservation_<strategy>`.
    pub fn cell_name(self) -> String {
        match self {
            Calibration::Scene => "conservation".into(),
            c => format!("conservation_{}", c.name()),
        }
    }

    /// Whether it is the default (left out of a trial's record, so that the keys of every run kept
    /// before strategies existed stay).
    pub fn is_scene(&self) -> bool {
        *self == Calibration::Scene
    }
}

/// The cube's pose on the table: its centre's x, y (m) and its yaw about the vertical (degrees).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CubePose {
    /// Centre x, m.
    pub x: f64,
    /// Centre y, m.
    pub y: f64,
    /// Yaw, degrees.
    pub yaw_deg: f64,
}

/// The region of the table a trial's cube is placed in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkspaceSpec {
    /// x range of the cube's centre, m (low, high).
    pub x: [f64; 2],
    /// y range, m.
    pub y: [f64; 2],
    /// Yaw drawn uniformly in ± this many degrees.
    pub yaw_deg: f64,
    /// Clean perceptions the `workspace` strategy calibrates its E0 on.
    pub calibration_poses: usize,
}

impl WorkspaceSpec {
    /// Check the region against the table (`table_center`, `table_half`: a cube in it lies on the
    /// table with its whole footprint and its place target, `place_offset` away, too).
    pub fn check(
        &self,
        table_center: [f64; 2],
        table_half: [f64; 2],
        cube_size: f64,
        place_offset: [f64; 2],
    ) -> Result<(), String> {
        for (axis, r) in [("x", self.x), ("y", self.y)] {
            if !r.iter().all(|v| v.is_finite()) {
                return Err(format!("{axis} = [{}, {}]: must be finite", r[0], r[1]));
            }
            if r[0] > r[1] {
                return Err(format!(
                    "{axis} = [{}, {}]: the low end must not exceed the high end",
                    r[0], r[1]
                ));
            }
        }
        if !(0.0..=45.0).contains(&self.yaw_deg) {
            return Err(format!(
                "yaw_deg = {}: in [0, 45] (a cube's yaw repeats every 90°)",
                self.yaw_deg
            ));
        }
        if self.calibration_poses == 0 {
            return Err("calibration_poses must be at least 1".into());
        }
        // The footprint's reach from its centre at the largest yaw.
        let reach = cube_size / 2.0 * std::f64::consts::SQRT_2;
        for (i, axis) in ["x", "y"].into_iter().enumerate() {
            let (lo, hi) = (
                table_center[i] - table_half[i] + reach,
                table_center[i] + table_half[i] - reach,
            );
            let r = if i == 0 { self.x } else { self.y };
            let placed = [r[0] + place_offset[i], r[1] + place_offset[i]];
            if r[0] < lo || r[1] > hi || placed[0] < lo || placed[1] > hi {
                return Err(format!(
                    "{axis} = [{}, {}] (placed at [{}, {}]) leaves the table's [{lo:.3}, {hi:.3}]",
                    r[0], r[1], placed[0], placed[1]
                ));
            }
        }
        Ok(())
    }

    fn draw(&self, seed: u64) -> CubePose {
        let mut rng = seeded(seed);
        let mut u = |r: [f64; 2]| {
            if r[0] == r[1] {
                r[0]
            } else {
                rng.random_range(r[0]..r[1])
            }
        };
        let (x, y) = (u(self.x), u(self.y));
        let yaw_deg = u([-self.yaw_deg, self.yaw_deg]);
        CubePose { x, y, yaw_deg }
    }

    /// The pose of trial `trial` of the run seeded `seed`: the same for every noise cell, seam and
    /// strategy (the trials pair across all of them).
    pub fn pose(&self, seed: u64, trial: u64) -> CubePose {
        self.draw(derive_seed(seed, &format!("exp5/pose/{trial}")))
    }

    /// The poses the `workspace` strategy calibrates on: drawn from their own stream, none of them
    /// a trial's.
    pub fn calibration(&self) -> Vec<CubePose> {
        (0..self.calibration_poses)
            .map(|k| self.draw(derive_seed(0, &format!("exp5/calibration-pose/{k}"))))
            .collect()
    }
}

/// What a grid's conservation seams were calibrated on, for each strategy that calibrates once.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Calibrated {
    /// E0 at the scene's default resting cube.
    pub scene: f64,
    /// The region's E0 (where the grid has the `workspace` strategy).
    pub workspace: Option<f64>,
    /// Height of a resting cube's centre (table plane + half the edge), m.
    pub rest_height: f64,
}

impl Calibrated {
    /// The calibrations of a grid on `robot`'s scene: E0 at its default cube (`scene`), the
    /// region's (`workspace`, where the grid has that strategy).
    pub fn new(robot: &crate::robot::Robot, scene: f64, workspace: Option<f64>) -> Calibrated {
        Calibrated {
            scene,
            workspace,
            rest_height: robot.scene.rest_height(),
        }
    }

    /// The seam under `calibration` for a perception `perceived` of a cube whose true centre is
    /// `truth`. E0 is checked finite and positive by [`Seam::calibrate`]'s rule.
    pub fn seam(&self, calibration: Calibration, truth: [f64; 3], perceived: [f64; 3]) -> Seam {
        let e0 = match calibration {
            Calibration::Scene => self.scene,
            Calibration::Oracle => truth.iter().map(|v| v * v).sum(),
            Calibration::Workspace => self
                .workspace
                .expect("a grid with the workspace strategy calibrates it first"),
            Calibration::TablePlane => {
                perceived[0] * perceived[0]
                    + perceived[1] * perceived[1]
                    + self.rest_height * self.rest_height
            }
        };
        Seam::Conservation { e0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn region() -> WorkspaceSpec {
        WorkspaceSpec {
            x: [0.40, 0.60],
            y: [-0.15, 0.15],
            yaw_deg: 15.0,
            calibration_poses: 40,
        }
    }

    #[test]
    fn poses_lie_in_the_region_pair_across_cells_and_calibrate_apart() {
        let w = region();
        let poses: Vec<CubePose> = (0..200).map(|t| w.pose(1, t)).collect();
        assert!(poses.iter().all(|p| (0.40..0.60).contains(&p.x)
            && (-0.15..0.15).contains(&p.y)
            && p.yaw_deg.abs() <= 15.0));
        // Drawn from the trial alone: the same pose again, another for another run.
        assert_eq!(w.pose(1, 7), poses[7]);
        assert_ne!(w.pose(2, 7), poses[7]);
        // Spread over the region (200 uniform draws cover both halves of each axis).
        assert!(
            poses.iter().any(|p| p.x < 0.45)
                && poses.iter().any(|p| p.x > 0.55)
                && poses.iter().any(|p| p.y < -0.1)
                && poses.iter().any(|p| p.y > 0.1)
        );
        let cal = w.calibration();
        assert_eq!(cal.len(), 40);
        assert!(cal.iter().all(|c| !poses.contains(c)));
        // A region of one point is that point.
        let point = WorkspaceSpec {
            x: [0.5, 0.5],
            y: [0.0, 0.0],
            yaw_deg: 0.0,
            calibration_poses: 1,
        };
        assert_eq!(
            point.pose(3, 4),
            CubePose {
                x: 0.5,
                y: 0.0,
                yaw_deg: 0.0
            }
        );
    }

    #[test]
    fn each_strategy_uses_what_it_says() {
        let cal = Calibrated {
            scene: 0.4264,
            workspace: Some(0.45),
            rest_height: 0.42,
        };
        let truth = [0.55, 0.1, 0.42];
        let seen = [0.56, 0.11, 0.47];
        let e0 = |c| match cal.seam(c, truth, seen) {
            Seam::Conservation { e0 } => e0,
            Seam::Off => panic!(),
        };
        assert_eq!(e0(Calibration::Scene), 0.4264);
        assert!((e0(Calibration::Oracle) - (0.3025 + 0.01 + 0.1764)).abs() < 1e-15);
        assert_eq!(e0(Calibration::Workspace), 0.45);
        // The plane's strategy takes x, y as seen and the height as measured: a depth error alone
        // (x, y exact) gives the oracle's E0.
        assert!((e0(Calibration::TablePlane) - (0.3136 + 0.0121 + 0.1764)).abs() < 1e-15);
        let depth_only = cal.seam(Calibration::TablePlane, truth, [0.55, 0.1, 0.47]);
        assert_eq!(depth_only, cal.seam(Calibration::Oracle, truth, [0.0; 3]));
        assert_eq!(
            "table_plane".parse::<Calibration>(),
            Ok(Calibration::TablePlane)
        );
        assert!(
            "magic"
                .parse::<Calibration>()
                .unwrap_err()
                .to_string()
                .contains("expected one of: scene, oracle, workspace, table_plane")
        );
    }

    #[test]
    fn a_region_off_the_table_is_refused() {
        let ok = region();
        assert_eq!(
            ok.check([0.55, 0.0], [0.25, 0.35], 0.02, [0.0, 0.15]),
            Ok(())
        );
        let wide = WorkspaceSpec {
            y: [-0.15, 0.25],
            ..region()
        };
        let err = wide
            .check([0.55, 0.0], [0.25, 0.35], 0.02, [0.0, 0.15])
            .unwrap_err();
        assert!(
            err.starts_with("y = [-0.15, 0.25] (placed at [0, 0.4]) leaves the table"),
            "{err}"
        );
        assert!(
            WorkspaceSpec {
                x: [0.6, 0.4],
                ..region()
            }
            .check([0.55, 0.0], [0.25, 0.35], 0.02, [0.0, 0.15])
            .unwrap_err()
            .contains("low end")
        );
        assert!(
            WorkspaceSpec {
                yaw_deg: 60.0,
                ..region()
            }
            .check([0.55, 0.0], [0.25, 0.35], 0.02, [0.0, 0.15])
            .unwrap_err()
            .contains("[0, 45]")
        );
        assert!(
            WorkspaceSpec {
                calibration_poses: 0,
                ..region()
            }
            .check([0.55, 0.0], [0.25, 0.35], 0.02, [0.0, 0.15])
            .unwrap_err()
            .contains("at least 1")
        );
    }
}
