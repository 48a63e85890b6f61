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
