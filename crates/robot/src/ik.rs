//! Damped least-squares inverse kinematics on the TCP site's Jacobian, position and orientation,
//! with the arm's joint limits respected.
//!
//! Each iteration solves `Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e` for the 6-D error `e` (position; orientation as
//! a rotation vector), takes the step (capped), and clamps q into the joint ranges. The solver runs
//! on its own `MjData` (kinematics only), never on the simulation's.

use mujoco_rs::prelude::*;
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

use crate::error::RobotError;
use crate::robot::{ARM, Robot};

/// Solver settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct IkConfig {
    /// Damping λ.
    pub damping: f64,
    /// Largest joint step per iteration, rad.
    pub max_step: f64,
    /// Iteration limit.
    pub max_iterations: usize,
    /// Position tolerance, m.
    pub pos_tol: f64,
    /// Orientation tolerance, rad.
    pub rot_tol: f64,
    /// Margin kept from the joint limits, rad.
    pub limit_margin: f64,
}

impl Default for IkConfig {
    fn default() -> Self {
        IkConfig {
            damping: 0.05,
            max_step: 0.2,
            max_iterations: 300,
            pos_tol: 5e-4,
            rot_tol: 5e-3,
            limit_margin: 0.01,
        }
    }
}

/// A TCP pose target: position and rotation matrix (row-major, like MuJoCo's `xmat`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Position, m.
    pub pos: [f64; 3],
    /// Rotation, row-major 3×3.
    pub rot: [f64; 9],
}

/// Rotation vector of `target · currentᵀ` (both row-major).
pub fn rotation_error(target: &[f64; 9], current: &[f64; 9]) -> [f64; 3] {
    let t = SMatrix::<f64, 3, 3>::from_row_slice(target);
    let c = SMatrix::<f64, 3, 3>::from_row_slice(current);
    let r = t * c.transpose();
    let w = [
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ];
    let s = 0.5 * (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    let cos = ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    let angle = s.atan2(cos);
    let k = if s > 1e-9 { angle / (2.0 * s) } else { 0.5 };
    [w[0] * k, w[1] * k, w[2] * k]
}

/// Forward kinematics: set the arm to `q` in `kin` and return the TCP pose.
pub fn tcp_pose(robot: &Robot, kin: &mut MjData<&MjModel>, q: &[f64; ARM]) -> Pose {
    for (&adr, &qi) in robot.arm_qpos.iter().zip(q) {
        kin.qpos_mut()[adr] = qi;
    }
    kin.kinematics();
    kin.com_pos();
    Pose {
        pos: kin.site_xpos()[robot.tcp],
        rot: kin.site_xmat()[robot.tcp],
    }
}

/// Solve for arm joints that put the TCP at `target`, starting from `q0`.
pub fn solve(
    robot: &Robot,
    kin: &mut MjData<&MjModel>,
    q0: &[f64; ARM],
    target: &Pose,
    cfg: &IkConfig,
) -> Result<[f64; ARM], RobotError> {
    let mut q = *q0;
    let nv = robot.model.ffi().nv as usize;
    let (mut ep, mut er) = (f64::INFINITY, f64::INFINITY);
    for it in 0..cfg.max_iterations {
        let pose = tcp_pose(robot, kin, &q);
        let dp = [
            target.pos[0] - pose.pos[0],
            target.pos[1] - pose.pos[1],
            target.pos[2] - pose.pos[2],
        ];
        let dr = rotation_error(&target.rot, &pose.rot);
        ep = (dp[0] * dp[0] + dp[1] * dp[1] + dp[2] * dp[2]).sqrt();
        er = (dr[0] * dr[0] + dr[1] * dr[1] + dr[2] * dr[2]).sqrt();
        if ep < cfg.pos_tol && er < cfg.rot_tol {
            return Ok(q);
        }
        let (jp, jr) = kin.jac_site(true, true, robot.tcp);
        let mut j = SMatrix::<f64, 6, ARM>::zeros();
        for c in 0..ARM {
            let dof = robot.arm_dof[c];
            for r in 0..3 {
                j[(r, c)] = jp[r * nv + dof];
                j[(r + 3, c)] = jr[r * nv + dof];
            }
        }
        let e = SVector::<f64, 6>::from_row_slice(&[dp[0], dp[1], dp[2], dr[0], dr[1], dr[2]]);
        let a = j * j.transpose() + SMatrix::<f64, 6, 6>::identity() * (cfg.damping * cfg.damping);
        let Some(y) = a.lu().solve(&e) else { break };
        let mut dq = j.transpose() * y;
        let big = dq.amax();
        if big > cfg.max_step {
            dq *= cfg.max_step / big;
        }
        for i in 0..ARM {
            let [lo, hi] = robot.arm_range[i];
            q[i] = (q[i] + dq[i]).clamp(lo + cfg.limit_margin, hi - cfg.limit_margin);
        }
        if it + 1 == cfg.max_iterations {
            break;
        }
    }
    Err(RobotError::Unreachable {
        target: target.pos,
        residual: ep,
        angle: er,
        iterations: cfg.max_iterations,
    })
}
