//! Executing plans on the simulation: the arm's position servos follow joint waypoints over a set
//! duration (then settle), and the gripper actuator opens or closes. The simulation runs at the
//! model's timestep (500 Hz); everything here advances it.

use mujoco_rs::prelude::*;
use serde::{Deserialize, Serialize};

use crate::robot::{ARM, Robot};

/// Execution settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    /// TCP speed along Cartesian segments, m/s.
    pub speed: f64,
    /// Shortest duration of any segment, s.
    pub min_duration: f64,
    /// Settling time allowed after a segment, s.
    pub settle: f64,
    /// Joint error regarded as settled, rad.
    pub settle_tol: f64,
    /// Time for the gripper to open or close, s.
    pub grip_time: f64,
}

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            speed: 0.15,
            min_duration: 0.3,
            settle: 0.6,
            settle_tol: 2e-3,
            grip_time: 0.6,
        }
    }
}

/// A sample of the trajectories (for `--record`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Simulation time, s.
    pub t: f64,
    /// TCP position.
    pub tcp: [f64; 3],
    /// Cube position.
    pub cube: [f64; 3],
    /// Finger positions.
    pub fingers: [f64; 2],
}

/// The simulation with the robot's controls.
pub struct Sim<'r> {
    /// The robot.
    pub robot: &'r Robot,
    /// The simulation state.
    pub data: MjData<&'r MjModel>,
    /// Settings.
    pub cfg: ControlConfig,
    /// Recorded samples (every 10th step) when recording.
    pub record: Option<Vec<Sample>>,
    grip_ctrl: f64,
}

impl<'r> Sim<'r> {
    /// A simulation at the home keyframe with the gripper open.
    pub fn new(robot: &'r Robot, cfg: ControlConfig, record: bool) -> Sim<'r> {
        let mut data = robot.model.make_data();
        data.reset_keyframe(0)
            .expect("the scene has the home keyframe");
        data.forward();
        let grip_ctrl = robot.grip_range[1];
        Sim {
            robot,
            data,
            cfg,
            record: record.then(Vec::new),
            grip_ctrl,
        }
    }

    /// A simulation at the home keyframe with the cube resting at `pose` instead of the scene's
    /// position (the table top carries it; the arm has not moved).
    pub fn new_at(
        robot: &'r Robot,
        cfg: ControlConfig,
        record: bool,
        pose: &crate::workspace::CubePose,
    ) -> Sim<'r> {
        let mut sim = Sim::new(robot, cfg, record);
        let a = robot.cube_qpos;
        let z = robot.scene.rest_height();
        let half = pose.yaw_deg.to_radians() / 2.0;
        sim.data.qpos_mut()[a..a + 7].copy_from_slice(&[
            pose.x,
            pose.y,
            z,
            half.cos(),
            0.0,
            0.0,
            half.sin(),
        ]);
        sim.data.forward();
        sim
    }

    /// Simulation time, s.
    pub fn time(&self) -> f64 {
        self.data.time()
    }

    /// Current arm joints.
    pub fn arm_q(&self) -> [f64; ARM] {
        self.robot.arm_q(self.data.qpos())
    }

    /// TCP position.
    pub fn tcp(&self) -> [f64; 3] {
        self.data.site_xpos()[self.robot.tcp]
    }

    /// Cube centre (the simulator's truth).
    pub fn cube(&self) -> [f64; 3] {
        let a = self.robot.cube_qpos;
        let q = self.data.qpos();
        [q[a], q[a + 1], q[a + 2]]
    }

    /// Finger joint positions.
    pub fn fingers(&self) -> [f64; 2] {
        let q = self.data.qpos();
        [q[self.robot.finger_qpos[0]], q[self.robot.finger_qpos[1]]]
    }

    fn step(&mut self) {
        self.data.step();
        if self.record.is_some() {
            let n = (self.data.time() / self.robot.model.opt().timestep).round() as u64;
            if n.is_multiple_of(10) {
                let s = Sample {
                    t: self.data.time(),
                    tcp: self.tcp(),
                    cube: self.cube(),
                    fingers: self.fingers(),
                };
                // The sample reads `self` first; only then borrow the record mutably.
                if let Some(record) = self.record.as_mut() {
                    record.push(s);
                }
            }
        }
    }

    fn set_arm_ctrl(&mut self, q: &[f64; ARM]) {
        let ctrl = self.data.ctrl_mut();
        ctrl[..ARM].copy_from_slice(q);
        ctrl[ARM] = self.grip_ctrl;
    }

    /// Advance `seconds` holding the current controls.
    pub fn hold(&mut self, seconds: f64) {
        let steps = (seconds / self.robot.model.opt().timestep).round() as usize;
        for _ in 0..steps {
            self.step();
        }
    }

    /// Follow `path` (joint waypoints, the current pose implied as the start) over `duration`
    /// seconds, then settle. Returns the final joint error (rad, max over joints).
    pub fn follow(&mut self, path: &[[f64; ARM]], duration: f64) -> f64 {
        let Some(goal) = path.last().copied() else {
            return 0.0;
        };
        let dt = self.robot.model.opt().timestep;
        let start = self.arm_q();
        let steps = ((duration / dt).round() as usize).max(1);
        for s in 1..=steps {
            // Piecewise-linear interpolation over the waypoints, in time.
            let x = s as f64 / steps as f64 * path.len() as f64;
            let i = (x.ceil() as usize).clamp(1, path.len());
            let f = x - (i - 1) as f64;
            let a = if i == 1 { start } else { path[i - 2] };
            let b = path[i - 1];
            let q: [f64; ARM] = std::array::from_fn(|j| a[j] + f * (b[j] - a[j]));
            self.set_arm_ctrl(&q);
            self.step();
        }
        self.set_arm_ctrl(&goal);
        let settle_steps = (self.cfg.settle / dt).round() as usize;
        let err = |sim: &Sim| {
            sim.arm_q()
                .iter()
                .zip(&goal)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        };
        for _ in 0..settle_steps {
            if err(self) < self.cfg.settle_tol {
                break;
            }
            self.step();
        }
        err(self)
    }

    /// Duration for a Cartesian segment of length `d` metres.
    pub fn duration_for(&self, d: f64) -> f64 {
        (d / self.cfg.speed).max(self.cfg.min_duration)
    }

    /// Open (`true`) or close the gripper and wait for it.
    pub fn grip(&mut self, open: bool) {
        self.grip_ctrl = if open {
            self.robot.grip_range[1]
        } else {
            self.robot.grip_range[0]
        };
        let q = self.data.ctrl()[..ARM].to_vec();
        let q: [f64; ARM] = std::array::from_fn(|i| q[i]);
        self.set_arm_ctrl(&q);
        self.hold(self.cfg.grip_time);
    }

    /// Whether both fingers touch the cube now.
    pub fn fingers_touch_cube(&self) -> bool {
        let (mut left, mut right) = (false, false);
        let left_body = self
            .robot
            .model
            .name_to_id(MjtObjBase::mjOBJ_BODY, "left_finger");
        for c in self.data.contact() {
            let (g1, g2) = (c.geom[0] as usize, c.geom[1] as usize);
            let other = if g1 == self.robot.cube_geom {
                g2
            } else if g2 == self.robot.cube_geom {
                g1
            } else {
                continue;
            };
            if self.robot.finger_geom[other] {
                if Some(self.robot.model.geom_bodyid()[other] as usize) == left_body {
                    left = true;
                } else {
                    right = true;
                }
            }
        }
        left && right
    }
}
