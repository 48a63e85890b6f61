//! Errors of the robot crate: each names what is missing or wrong and how to get it right.

use std::path::PathBuf;

use thiserror::Error;

/// What can go wrong building the scene or running a trial.
#[derive(Debug, Error)]
pub enum RobotError {
    /// The Menagerie model folder is missing or incomplete.
    #[error(
        "no Franka Panda model at {path} ({origin}): expected panda.xml and assets/ from MuJoCo \
         Menagerie's franka_emika_panda folder; pass --model-dir or set ECNP_MENAGERIE_DIR \
         (see docs/guide.md, 'Robot model')"
    )]
    ModelNotFound {
        /// Where it was looked for.
        path: PathBuf,
        /// Where that location came from.
        origin: String,
    },
    /// MuJoCo rejected the XML or the scene built on it.
    #[error("{path}: MuJoCo could not load the model: {why}")]
    BadModel {
        /// The file.
        path: PathBuf,
        /// MuJoCo's message.
        why: String,
    },
    /// A name the controller needs is not in the model.
    #[error("the model has no {kind} named '{name}'; is this Menagerie's franka_emika_panda?")]
    MissingElement {
        /// Body, site, joint, actuator…
        kind: &'static str,
        /// The name looked for.
        name: String,
    },
    /// A model file whose checksum does not match the list shipped with ecnp.
    #[error("{file}: SHA-256 {found} does not match the expected {expected}; re-fetch the model")]
    Checksum {
        /// The file.
        file: PathBuf,
        /// Expected digest.
        expected: String,
        /// Digest found.
        found: String,
    },
    /// Inverse kinematics found no solution within tolerance.
    #[error(
        "target {target:?} is unreachable: IK stopped {residual:.4} m / {angle:.3} rad from it after {iterations} iterations"
    )]
    Unreachable {
        /// The TCP target.
        target: [f64; 3],
        /// Remaining position error (m).
        residual: f64,
        /// Remaining orientation error (rad).
        angle: f64,
        /// Iterations used.
        iterations: usize,
    },
    /// A planned segment would collide with the scene.
    #[error("segment '{segment}' collides with the scene at {at:?} ({a} ↔ {b})")]
    Collision {
        /// The segment's name.
        segment: String,
        /// The TCP waypoint where it happens.
        at: [f64; 3],
        /// First geom.
        a: String,
        /// Second geom.
        b: String,
    },
    /// An experiment file that does not parse or breaks a rule.
    #[error("{origin}: {why}")]
    Spec {
        /// The file (a path, or `built-in <file>`).
        origin: String,
        /// What is wrong and what to set.
        why: String,
    },
    /// `--max-attempts 0`.
    #[error("--max-attempts must be at least 1, got {given}")]
    MaxAttempts {
        /// The value given.
        given: usize,
    },
    /// The tolerance map has no model for one of the attempt counts it was asked to predict.
    #[error(
        "the tolerance map has no model for {attempts} grasp attempt(s): measure it at that setting"
    )]
    NoToleranceModel {
        /// The attempt count.
        attempts: usize,
    },
    /// The clean camera could not see the resting cube, so the conservation seam has no E0.
    #[error(
        "the camera cannot calibrate E0: at rest, with no error on, {why}; move the camera (camera.camera.position, look_at) so it sees the cube"
    )]
    CameraBlind {
        /// What the perception reported.
        why: NotSeen,
    },
    /// The clean camera found the cube at none of the workspace's calibration poses.
    #[error(
        "the camera cannot calibrate the workspace's E0: with no error on, it finds the cube at none of the {poses} calibration poses; move the camera (camera.camera.position, look_at) so it sees the region, or narrow [workspace]"
    )]
    WorkspaceBlind {
        /// The calibration poses tried.
        poses: usize,
    },
    /// A core rule refused an input (an unknown preset or experiment, a bad budget).
    #[error(transparent)]
    Core(#[from] ecnp_core::CoreError),
    /// I/O on a named path.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
    },
}

/// Why no cube was found: a failed perception, which the sequencer counts as a failed attempt.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum NotSeen {
    /// Too few table points to fit the plane the cube rests on.
    #[error("the table is not in view ({points} points near its height)")]
    NoTable {
        /// Points found near the table's height.
        points: usize,
    },
    /// No region of cube points large enough.
    #[error(
        "no cube in view (largest region above the table: {points} points, at least {needed} needed)"
    )]
    NoCube {
        /// Points in the largest region found.
        points: usize,
        /// The least a cube must show.
        needed: usize,
    },
}
