//! Scene-aware planning: where to grasp (from the perceived cube position and the measured gripper),
//! and Cartesian straight-line segments turned into joint waypoints by IK, every waypoint checked for
//! collisions between the robot and the static scene (table, floor).
//!
//! The planner knows the scene the robot works in (the table's height) but not where the cube truly
//! is: it plans on the position the seam passes it.

use mujoco_rs::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::RobotError;
use crate::ik::{self, IkConfig, Pose};
use crate::robot::{ARM, Robot};

/// Planning settings. Each one sets part of the controller's tolerance of a perception error
/// (`docs/protocol.md`, "Experiment 5: the controller's settings", says which the paper fixes).
/// A file may set any of them; the others keep these defaults.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Height of the pre-grasp pose above the grasp, m.
    pub approach: f64,
    /// Raise a grasp perceived below the table to the lowest one the fingertips allow (true, the
    /// default), or grasp at the perceived height, so that a grasp below the table top is a plan
    /// that collides with it (false: the paper's "geometry-based grasp" read literally).
    /// Left out of the settings' serialisation at its default, so that the settings key of every
    /// run made before it was a setting stays.
    #[serde(skip_serializing_if = "is_true")]
    pub clamp_grasp_height: bool,
    /// Smallest gap kept between the fingertips and the table top, m.
    pub table_clearance: f64,
    /// Spacing of waypoints along a Cartesian segment, m.
    pub waypoint_spacing: f64,
    /// Test-lift height, m.
    pub test_lift: f64,
    /// Lift height above the grasp, m.
    pub lift: f64,
    /// Where the cube is put down: offset from the grasp in x, y, m.
    pub place_offset: [f64; 2],
    /// Retreat height after placing, m.
    pub retreat: f64,
    /// IK settings.
    pub ik: IkConfig,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            approach: 0.10,
            clamp_grasp_height: true,
            table_clearance: 0.002,
            waypoint_spacing: 0.005,
            test_lift: 0.02,
            lift: 0.12,
            place_offset: [0.0, 0.15],
            retreat: 0.10,
            ik: IkConfig::default(),
        }
    }
}

/// The grasp the planner derives from a perceived cube centre.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Grasp {
    /// TCP position at the grasp, m.
    pub tcp: [f64; 3],
    /// TCP position above it (pre-grasp), m.
    pub pre: [f64; 3],
    /// Finger opening before closing, m per finger (the full travel).
    pub open_q: f64,
}

fn is_true(b: &bool) -> bool {
    *b
}

/// Grasp for a perceived cube centre `p`: the TCP (pad centre) at the cube's centre, but (with
/// `clamp_grasp_height`) never so low that the fingertips come closer than the clearance to the
/// table top.
pub fn grasp_for(robot: &Robot, cfg: &PlannerConfig, p: [f64; 3]) -> Grasp {
    let lowest = robot.scene.table_top() + robot.gripper.tip_below_tcp + cfg.table_clearance;
    let z = if cfg.clamp_grasp_height {
        p[2].max(lowest)
    } else {
        p[2]
    };
    let tcp = [p[0], p[1], z];
    Grasp {
        tcp,
        pre: [tcp[0], tcp[1], tcp[2] + cfg.approach],
        open_q: robot.gripper.travel,
    }
}

/// The kinematic model the planner works on (its own `MjData`).
pub struct Planner<'r> {
    /// The robot.
    pub robot: &'r Robot,
    /// Settings.
    pub cfg: PlannerConfig,
    kin: MjData<&'r MjModel>,
    /// The TCP orientation every plan keeps (the hand pointing down, yaw as at home).
    pub down: [f64; 9],
}

impl<'r> Planner<'r> {
    /// A planner; the grasp orientation is the TCP's at the home pose.
    pub fn new(robot: &'r Robot, cfg: PlannerConfig) -> Planner<'r> {
        let mut kin = robot.model.make_data();
        kin.reset_keyframe(0)
            .expect("the scene has the home keyframe");
        let q = robot.arm_q(kin.qpos());
        let down = ik::tcp_pose(robot, &mut kin, &q).rot;
        Planner {
            robot,
            cfg,
            kin,
            down,
        }
    }

    /// TCP pose for arm joints `q`.
    pub fn fk(&mut self, q: &[f64; ARM]) -> Pose {
        ik::tcp_pose(self.robot, &mut self.kin, q)
    }

    /// IK for a TCP position with the grasp orientation.
    pub fn ik(&mut self, q0: &[f64; ARM], pos: [f64; 3]) -> Result<[f64; ARM], RobotError> {
        ik::solve(
            self.robot,
            &mut self.kin,
            q0,
            &Pose {
                pos,
                rot: self.down,
            },
            &self.cfg.ik,
        )
    }

    /// Check arm joints `q` (fingers at `finger_q`) against the static scene.
    pub fn check(
        &mut self,
        q: &[f64; ARM],
        finger_q: f64,
        segment: &str,
    ) -> Result<(), RobotError> {
        for (&adr, &qi) in self.robot.arm_qpos.iter().zip(q) {
            self.kin.qpos_mut()[adr] = qi;
        }
        for a in self.robot.finger_qpos {
            self.kin.qpos_mut()[a] = finger_q;
        }
        self.kin.kinematics();
        self.kin.collision();
        for c in self.kin.contact() {
            let (g1, g2) = (c.geom[0] as usize, c.geom[1] as usize);
            let hit = (self.robot.robot_geom[g1] && self.robot.obstacle_geom[g2])
                || (self.robot.robot_geom[g2] && self.robot.obstacle_geom[g1]);
            if hit && c.dist < 0.0 {
                let at = self.kin.site_xpos()[self.robot.tcp];
                return Err(RobotError::Collision {
                    segment: segment.into(),
                    at,
                    a: self.robot.geom_name(g1),
                    b: self.robot.geom_name(g2),
                });
            }
        }
        Ok(())
    }

    /// Joint waypoints along the straight TCP line from `q0`'s pose to `to`, each solved by IK from
    /// the previous one and checked for collisions with the fingers at `finger_q`.
    pub fn line(
        &mut self,
        q0: &[f64; ARM],
        to: [f64; 3],
        finger_q: f64,
        segment: &str,
    ) -> Result<Vec<[f64; ARM]>, RobotError> {
        let from = self.fk(q0).pos;
        let d = ((to[0] - from[0]).powi(2) + (to[1] - from[1]).powi(2) + (to[2] - from[2]).powi(2))
            .sqrt();
        let n = ((d / self.cfg.waypoint_spacing).ceil() as usize).max(1);
        let mut q = *q0;
        let mut path = Vec::with_capacity(n);
        for k in 1..=n {
            let t = k as f64 / n as f64;
            let p = [
                from[0] + t * (to[0] - from[0]),
                from[1] + t * (to[1] - from[1]),
                from[2] + t * (to[2] - from[2]),
            ];
            q = self.ik(&q, p)?;
            self.check(&q, finger_q, segment)?;
            path.push(q);
        }
        Ok(path)
    }
}
