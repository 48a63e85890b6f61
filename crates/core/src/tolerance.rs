//! The controller's tolerance to perception error (Experiment 5), as plain data and arithmetic:
//! the map of fixed perception offsets that `ecnp robot tolerance` measures (`ecnp_robot::tolerance`
//! runs its trials), the separable success model read off it, and what that model predicts for an
//! Exp 5 cell.
//!
//! A trial is deterministic given what perception reports: the physics is, and a fixed offset
//! (as a systematic bias or a depth drift is within a trial) is reported again at every
//! re-perception. So the success of an offset δ is a function, measured once per point: the
//! controller receives `seam(p + δ)` where `p` is the cube's true centre, for δ along x, y, z and
//! the radial direction of the clean position (the direction conservation moves a point along),
//! under both seams.
//!
//! **Prediction.** From the off seam's three axis maps the success of a target offset `d` (what
//! the controller finally receives, minus the clean position) is modelled as separable:
//! `S(d) = S_x(d_x)·S_y(d_y)·S_z(d_z)`, each read at the nearest measured offset (beyond the
//! measured range, the edge's value: a grasp-height clamp that makes −6 cm succeed makes −8 cm
//! succeed too). Conservation changes only which `d` the controller receives, so its
//! measured maps test that model. An Exp 5 cell's success rate is then `E[S]` over the noise
//! model's draws, by Monte Carlo: a systematic bias or depth drift is one draw per trial, so a
//! retry sees the same target (the map, measured with the trial's grasp attempts, holds the
//! retry); Gaussian noise is drawn afresh at every perception, so each attempt has its own target
//! (`1 − Π(1 − S₁(dᵢ))`, with `S₁` the one-attempt map).

use serde::{Deserialize, Serialize};

use crate::position::{PositionNoiseKind, Seam, SeamMode};
use crate::rng::seeded;

crate::closed_set! {
    /// A direction a perception offset is applied along.
    pub enum Axis {
        /// World x (forward from the robot's base).
        X => "x",
        /// World y (sideways).
        Y => "y",
        /// World z (up).
        Z => "z",
        /// Along the clean position `p/‖p‖`: the direction conservation rescales a point along.
        Radial => "radial",
    }
}

impl Axis {
    /// Its unit vector, given the clean position.
    pub fn unit(self, p_clean: [f64; 3]) -> [f64; 3] {
        match self {
            Axis::X => [1.0, 0.0, 0.0],
            Axis::Y => [0.0, 1.0, 0.0],
            Axis::Z => [0.0, 0.0, 1.0],
            Axis::Radial => {
                let n = (p_clean.iter().map(|v| v * v).sum::<f64>()).sqrt();
                [p_clean[0] / n, p_clean[1] / n, p_clean[2] / n]
            }
        }
    }
}

/// One measured point of the map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapPoint {
    /// The direction.
    pub axis: Axis,
    /// The offset along it, m.
    pub offset: f64,
    /// The seam between perception and the controller.
    pub seam: SeamMode,
    /// Grasp attempts the sequencer was allowed.
    pub max_attempts: usize,
    /// The verified grasp.
    pub success: bool,
    /// Attempts made.
    pub attempts: usize,
    /// The first target the controller received, minus the clean position, m.
    pub target_offset: [f64; 3],
}

/// The offsets measured: `−max … +max` in steps of `step` (m), zero included.
pub fn offsets(max: f64, step: f64) -> Vec<f64> {
    let n = (max / step).round() as i64;
    (-n..=n).map(|i| i as f64 * step).collect()
}

/// The separable success model read off the off seam's x, y and z maps at one attempt setting.
#[derive(Clone, Debug, PartialEq)]
pub struct Tolerance {
    /// The measured offsets, m, ascending.
    pub offsets: Vec<f64>,
    /// Success at each offset along x, y and z.
    pub axes: [Vec<bool>; 3],
}

impl Tolerance {
    /// The model from `map`'s off-seam points with `max_attempts` attempts. None when an axis is
    /// missing.
    pub fn from_map(map: &[MapPoint], max_attempts: usize) -> Option<Tolerance> {
        let pick = |axis: Axis| -> Vec<(f64, bool)> {
            let mut v: Vec<(f64, bool)> = map
                .iter()
                .filter(|p| {
                    p.axis == axis && p.seam == SeamMode::Off && p.max_attempts == max_attempts
                })
                .map(|p| (p.offset, p.success))
                .collect();
            v.sort_by(|a, b| a.0.total_cmp(&b.0));
            v
        };
        let (x, y, z) = (pick(Axis::X), pick(Axis::Y), pick(Axis::Z));
        if x.is_empty() || x.len() != y.len() || x.len() != z.len() {
            return None;
        }
        let offsets = x.iter().map(|p| p.0).collect();
        let f = |v: Vec<(f64, bool)>| v.into_iter().map(|p| p.1).collect();
        Some(Tolerance {
            offsets,
            axes: [f(x), f(y), f(z)],
        })
    }

    /// Success along one axis at offset `d`, m: the nearest measured offset, the edge's beyond
    /// the measured range.
    fn along(&self, axis: usize, d: f64) -> bool {
        let step = if self.offsets.len() > 1 {
            self.offsets[1] - self.offsets[0]
        } else {
            1.0
        };
        let i = ((d - self.offsets[0]) / step)
            .round()
            .clamp(0.0, (self.offsets.len() - 1) as f64) as usize;
        self.axes[axis][i]
    }

    /// The modelled success of a target offset `d` (m).
    pub fn success(&self, d: [f64; 3]) -> bool {
        (0..3).all(|k| self.along(k, d[k]))
    }
}

/// An Exp 5 cell to predict: a noise model through a seam, the controller allowed some attempts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseCell {
    /// The noise kind.
    pub kind: PositionNoiseKind,
    /// Its σ, m.
    pub sigma: f64,
    /// The seam.
    pub seam: Seam,
    /// Grasp attempts per trial.
    pub max_attempts: usize,
}

/// The predicted success rate of `cell` over `draws` Monte Carlo draws seeded by `seed`.
/// `models.0` is the model at one attempt (for Gaussian noise's per-attempt draws), `models.1` at
/// the trial's attempts (for the systematic kinds, whose retry sees the same target).
pub fn predict(
    models: (&Tolerance, &Tolerance),
    p_clean: [f64; 3],
    cell: NoiseCell,
    draws: usize,
    seed: u64,
) -> f64 {
    let (one_attempt, with_retries) = models;
    let NoiseCell {
        kind,
        sigma,
        seam,
        max_attempts,
    } = cell;
    let mut rng = seeded(seed);
    let target = |e: [f64; 3]| {
        let t = seam.pass([p_clean[0] + e[0], p_clean[1] + e[1], p_clean[2] + e[2]]);
        [t[0] - p_clean[0], t[1] - p_clean[1], t[2] - p_clean[2]]
    };
    let mut hits = 0usize;
    for _ in 0..draws {
        let ok = match kind {
            PositionNoiseKind::Gaussian => (0..max_attempts.max(1))
                .any(|_| one_attempt.success(target(kind.draw(sigma, &mut rng)))),
            PositionNoiseKind::SystematicBias | PositionNoiseKind::DepthDrift => {
                with_retries.success(target(kind.draw(sigma, &mut rng)))
            }
        };
        hits += ok as usize;
    }
    hits as f64 / draws.max(1) as f64
}

/// One Exp 5 cell predicted from the map, beside what was measured and what the paper reports.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Prediction {
    /// Noise kind.
    pub noise: PositionNoiseKind,
    /// σ, m.
    pub sigma: f64,
    /// Seam.
    pub seam: SeamMode,
    /// Predicted success rate.
    pub predicted: f64,
    /// Predicted success rate of the first attempt alone.
    pub predicted_first: f64,
    /// Measured first-attempt successes and trials (Exp 5's trial log), where given.
    pub measured_first: Option<(u64, u64)>,
    /// Measured successes and trials (Exp 5's result), where given.
    pub measured: Option<(u64, u64)>,
    /// The paper's successes and trials.
    pub paper: Option<(u64, u64)>,
}

/// The result's experiment id (`results/exp5_tolerance.json`).
pub const EXPERIMENT: &str = "exp5_tolerance";

/// What `ecnp robot tolerance` writes (`results/exp5_tolerance.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ToleranceResult {
    /// The layout version ([`crate::schema::SCHEMA`]).
    pub schema: u32,
    /// [`EXPERIMENT`].
    pub experiment: String,
    /// The preset of the run folder it sits in (the map itself has no reduced form: every point
    /// is one deterministic trial).
    pub preset: String,
    /// The clean position the offsets are measured from, m.
    pub p_clean: [f64; 3],
    /// The conservation seam's calibrated budget.
    pub e0: f64,
    /// Exp 5's grasp attempts per trial.
    pub max_attempts: usize,
    /// Every measured point.
    pub points: Vec<MapPoint>,
    /// Monte Carlo draws per predicted cell.
    pub draws: usize,
    /// Exp 5's cells as the map predicts them.
    pub predictions: Vec<Prediction>,
}

impl ToleranceResult {
    /// A result with no points and no predictions yet, for the clean position `p_clean`, the
    /// seam's budget `e0` and Exp 5's `max_attempts`, in a run folder of `preset`.
    pub fn new(preset: &str, p_clean: [f64; 3], e0: f64, max_attempts: usize) -> ToleranceResult {
        ToleranceResult {
            schema: crate::schema::SCHEMA,
            experiment: EXPERIMENT.into(),
            preset: preset.into(),
            p_clean,
            e0,
            max_attempts,
            points: vec![],
            draws: 0,
            predictions: vec![],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(tolerant: f64) -> Tolerance {
        let offsets = offsets(0.06, 0.005);
        let ok: Vec<bool> = offsets
            .iter()
            .map(|o| o.abs() <= tolerant + 1e-12)
            .collect();
        Tolerance {
            axes: [ok.clone(), ok.clone(), ok],
            offsets,
        }
    }

    #[test]
    fn offsets_are_symmetric_and_hold_zero() {
        let o = offsets(0.06, 0.005);
        assert_eq!(o.len(), 25);
        assert_eq!((o[0], o[12], o[24]), (-0.06, 0.0, 0.06));
        let r = Axis::Radial.unit([0.5, 0.0, 0.42]);
        assert!(((r[0] * r[0] + r[2] * r[2]).sqrt() - 1.0).abs() < 1e-12 && r[1] == 0.0);
    }

    #[test]
    fn the_model_reads_the_nearest_offset_and_fails_outside() {
        let t = model(0.02);
        assert!(t.success([0.0, 0.0, 0.0]) && t.success([0.021, -0.019, 0.0]));
        assert!(!t.success([0.0, 0.0, 0.03]) && !t.success([0.2, 0.0, 0.0]));
        // Beyond the range, the edge's value: a map that succeeds at −6 cm succeeds below it.
        let mut low = model(0.02);
        low.axes[2][0] = true;
        assert!(low.success([0.0, 0.0, -0.09]) && !low.success([0.0, 0.0, 0.09]));
    }

    #[test]
    fn predictions_follow_the_noise_model() {
        // A controller tolerant to ±2 cm on every axis, the clean point of Exp 5.
        let (t, p) = (model(0.02), [0.5, 0.0, 0.42]);
        let off = |kind, sigma, max_attempts| {
            predict(
                (&t, &t),
                p,
                NoiseCell {
                    kind,
                    sigma,
                    seam: Seam::Off,
                    max_attempts,
                },
                20_000,
                1,
            )
        };
        // Depth drift of σ = 2 cm: P(|z| ≤ 2.25 cm) for N(0, 0.02²) ≈ 0.74 (nearest-offset reading).
        let dd = off(PositionNoiseKind::DepthDrift, 0.02, 2);
        assert!((dd - 0.739).abs() < 0.02, "{dd}");
        // Gaussian on three axes is harder than on one; a retry with a fresh draw helps it.
        let (g1, g2) = (
            off(PositionNoiseKind::Gaussian, 0.02, 1),
            off(PositionNoiseKind::Gaussian, 0.02, 2),
        );
        assert!(
            (g1 - 0.739f64.powi(3)).abs() < 0.02 && g2 > g1 + 0.1,
            "{g1} {g2}"
        );
        // Conservation puts a depth error back on the clean sphere, splitting it between x and z:
        // at +4 cm, (0.5, 0, 0.46) becomes ≈ (0.481, 0, 0.442), within ±2.25 cm on each axis.
        let seam = Seam::calibrate(p).unwrap();
        let cell = NoiseCell {
            kind: PositionNoiseKind::DepthDrift,
            sigma: 0.02,
            seam,
            max_attempts: 2,
        };
        let cons = predict((&t, &t), p, cell, 20_000, 1);
        assert!(cons > dd, "{cons} vs {dd}");
    }
}
