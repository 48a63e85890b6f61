//! Experiment 5's result: success counts per robot cell, the paper's counts beside them.

use serde::{Deserialize, Serialize};

use super::legacy_schema;

/// One robot cell (noise kind, σ, seam): successes pooled over runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotCell {
    /// Noise kind name (`none` for the clean control).
    pub noise: String,
    /// σ, m.
    pub sigma: f64,
    /// `off` or `conservation`.
    pub seam: String,
    /// Verified grasps.
    pub successes: u64,
    /// Trials.
    pub trials: u64,
    /// Successes per run (seed), in run order.
    pub per_run: Vec<u64>,
    /// Cubes placed (reported, not the success criterion).
    pub placed: u64,
    /// Mean grasp attempts per trial.
    pub mean_attempts: f64,
    /// Wilson 95% interval of the success rate, lower end.
    pub wilson_lo: f64,
    /// Upper end.
    pub wilson_hi: f64,
}

/// A paper value for a robot cell: successes out of trials.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotPaperPoint {
    /// Noise kind name.
    pub noise: String,
    /// σ, m.
    pub sigma: f64,
    /// Seam.
    pub seam: String,
    /// Successes.
    pub successes: u64,
    /// Trials.
    pub trials: u64,
}

/// Where a camera's perception put the cube, per cell: the first look of every seam-off trial (the
/// cube at rest, the arm at home), against the simulator's resting position.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PerceptionErrors {
    /// The cell's error source (`none` for the clean camera).
    pub noise: String,
    /// Its level.
    pub sigma: f64,
    /// First looks that found the cube.
    pub looks: u64,
    /// First looks that found none.
    pub blind: u64,
    /// Mean error, m (x, y, z).
    pub bias: [f64; 3],
    /// RMS length of the error, m.
    pub rms: f64,
    /// Share of the mean squared error along the cube's direction from the origin (the radial
    /// part, which conservation's rescaling to ‖p‖ = √E0 removes to first order); the rest is
    /// tangential, which it keeps.
    pub radial_share: f64,
}

/// Everything Experiment 5 measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotResult {
    /// The layout version ([`SCHEMA`]; 1 when absent).
    #[serde(default = "legacy_schema")]
    pub schema: u32,
    /// `exp5`.
    pub experiment: String,
    /// Title.
    pub title: String,
    /// Preset.
    pub preset: String,
    /// What the preset changed.
    pub preset_changes: Vec<String>,
    /// Run seeds.
    pub seeds: Vec<u64>,
    /// Trials per cell per run.
    pub trials_per_run: u64,
    /// The calibrated E0 (m²).
    pub e0: f64,
    /// The clean cube position the calibration used.
    pub p_clean: [f64; 3],
    /// Grasp attempts allowed per trial.
    pub max_attempts: usize,
    /// Cells.
    pub cells: Vec<RobotCell>,
    /// The paper's Table 7.
    pub paper: Vec<RobotPaperPoint>,
    /// A camera's perception errors per cell (none for the oracle, whose results leave it out).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub perception: Vec<PerceptionErrors>,
    /// The two seams' trials paired per cell: a trial of `first` and one of `second` at the same
    /// noise, level, run seed and trial index meet the same perturbed point. Absent in results
    /// written before pairs were kept (their claims are judged unpaired).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub pairs: Vec<RobotPairs>,
    /// Where a workspace grid's cube was placed and what its one-off calibration found (absent
    /// for the paper's one position).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub workspace: Option<RobotWorkspace>,
}

/// A workspace grid's region and its `workspace` strategy's E0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotWorkspace {
    /// The region, in words (x, y ranges and the yaw).
    pub region: String,
    /// The `workspace` strategy's E0 (m²), where the grid has it.
    pub e0: Option<f64>,
    /// The clean perceptions it was calibrated on.
    pub calibration_poses: usize,
    /// Each conservation cell's seam name (`conservation`, `conservation_<strategy>`) and what its
    /// calibration uses, in words.
    pub strategies: Vec<(String, String)>,
    /// A camera grid's coverage of the region: the clean camera's error at every position and yaw
    /// of a grid over it (absent for the oracle, and in results written before it was kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coverage: Option<CoverageMap>,
}

/// The clean camera's coverage of a region: the cube resting at each position of a square grid
/// at each of a few yaws, no error source on, the hand where the sequencer puts it before a look.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CoverageMap {
    /// The camera and the look, in words.
    pub camera: String,
    /// The grid step, m.
    pub step: f64,
    /// The looks, x fastest, then y, then yaw.
    pub looks: Vec<CoverageLook>,
}

/// What the clean camera found with the cube resting at one pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CoverageLook {
    /// The cube's centre on the table, x and y (m).
    pub at: [f64; 2],
    /// Its yaw, degrees.
    pub yaw_deg: f64,
    /// The distance from the located centre to the resting cube's true centre (m); none where no
    /// cube was found.
    pub error: Option<f64>,
    /// Top-face points seen (0 where none was found).
    pub top_points: usize,
    /// Why no cube was found, in words.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub not_seen: Option<String>,
}

impl CoverageMap {
    /// The worst clean error where a cube was found (m; 0 for none found), and how many looks
    /// found none.
    pub fn worst(&self) -> (f64, usize) {
        let error = self
            .looks
            .iter()
            .filter_map(|l| l.error)
            .fold(0.0, f64::max);
        (
            error,
            self.looks.iter().filter(|l| l.error.is_none()).count(),
        )
    }

    /// The yaws mapped, in the order first met.
    pub fn yaws(&self) -> Vec<f64> {
        self.looks
            .iter()
            .map(|l| l.yaw_deg)
            .fold(vec![], |mut v, y| {
                if !v.contains(&y) {
                    v.push(y);
                }
                v
            })
    }
}

/// One cell's paired trials of two seams.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotPairs {
    /// Noise kind (or camera source) name.
    pub noise: String,
    /// Its level.
    pub sigma: f64,
    /// The first seam (`off`).
    pub first: String,
    /// The second seam (`conservation`).
    pub second: String,
    /// Pairs by outcome (both verified, first only, second only, neither).
    pub counts: crate::stats::PairCounts,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn look(at: [f64; 2], yaw_deg: f64, error: Option<f64>) -> CoverageLook {
        CoverageLook {
            at,
            yaw_deg,
            error,
            top_points: if error.is_some() { 40 } else { 0 },
            not_seen: error.is_none().then(|| "no cube in view".into()),
        }
    }

    #[test]
    fn a_coverage_map_gives_its_worst_error_its_blind_looks_and_its_yaws() {
        let map = CoverageMap {
            camera: "c".into(),
            step: 0.05,
            looks: vec![
                look([0.4, 0.0], -15.0, Some(1.2e-3)),
                look([0.45, 0.0], -15.0, None),
                look([0.4, 0.0], 0.0, Some(0.7e-3)),
                look([0.45, 0.0], 15.0, Some(1.9e-3)),
            ],
        };
        assert_eq!(map.worst(), (1.9e-3, 1));
        assert_eq!(map.yaws(), [-15.0, 0.0, 15.0]);
        let none_seen = CoverageMap {
            looks: vec![look([0.4, 0.0], 0.0, None)],
            ..map.clone()
        };
        assert_eq!(none_seen.worst(), (0.0, 1));
    }

    #[test]
    fn a_workspace_written_before_the_coverage_map_was_kept_reads_without_one() {
        let old = r#"{"region": "x 0.4 to 0.6 m", "e0": 0.44, "calibration_poses": 40, "strategies": [["conservation_workspace", "clean perceptions"]]}"#;
        let w: RobotWorkspace = serde_json::from_str(old).unwrap();
        assert_eq!((w.e0, &w.coverage), (Some(0.44), &None));
        let back = serde_json::to_string(&w).unwrap();
        assert!(!back.contains("coverage"), "{back}");
    }
}
