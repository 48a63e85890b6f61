//! The compiled scene with the indices the controller needs, looked up once by name.

use std::path::Path;

use mujoco_rs::prelude::*;

use crate::error::RobotError;
use crate::gripper::Gripper;
use crate::scene::{
    self, CUBE_BODY, CUBE_GEOM, FLOOR_GEOM, Home, ROBOT_BODIES, SceneConfig, TABLE_GEOM, TCP_SITE,
};

/// Number of arm joints.
pub const ARM: usize = 7;

/// The model and everything looked up in it.
pub struct Robot {
    /// The compiled scene.
    pub model: MjModel,
    /// Scene settings it was built from.
    pub scene: SceneConfig,
    /// The vendor's home pose.
    pub home: Home,
    /// Measured gripper geometry.
    pub gripper: Gripper,
    /// TCP site id.
    pub tcp: usize,
    /// Cube body id.
    pub cube_body: usize,
    /// Cube geom id.
    pub cube_geom: usize,
    /// qpos address of the cube's free joint.
    pub cube_qpos: usize,
    /// qpos addresses of the arm joints.
    pub arm_qpos: [usize; ARM],
    /// dof addresses of the arm joints.
    pub arm_dof: [usize; ARM],
    /// qpos addresses of the two finger joints.
    pub finger_qpos: [usize; 2],
    /// Joint ranges of the arm.
    pub arm_range: [[f64; 2]; ARM],
    /// Control range of the gripper actuator (closed, open).
    pub grip_range: [f64; 2],
    /// Whether each geom belongs to the robot.
    pub robot_geom: Vec<bool>,
    /// Whether each geom belongs to a finger.
    pub finger_geom: Vec<bool>,
    /// The static scene geoms a plan must not touch (table, floor).
    pub obstacle_geom: Vec<bool>,
}

fn id(
    model: &MjModel,
    kind: &'static str,
    obj: MjtObjBase,
    name: &str,
) -> Result<usize, RobotError> {
    model
        .name_to_id(obj, name)
        .ok_or(RobotError::MissingElement {
            kind,
            name: name.into(),
        })
}

impl Robot {
    /// Build the scene from the Menagerie folder and look everything up.
    pub fn load(model_dir: &Path, scene: SceneConfig) -> Result<Robot, RobotError> {
        let (model, home, gripper) = scene::build(model_dir, &scene)?;
        let tcp = id(&model, "site", MjtObjBase::mjOBJ_SITE, TCP_SITE)?;
        let cube_body = id(&model, "body", MjtObjBase::mjOBJ_BODY, CUBE_BODY)?;
        let cube_geom = id(&model, "geom", MjtObjBase::mjOBJ_GEOM, CUBE_GEOM)?;
        let cube_joint = model.body_jntadr()[cube_body] as usize;
        let cube_qpos = model.jnt_qposadr()[cube_joint] as usize;
        let mut arm_qpos = [0; ARM];
        let mut arm_dof = [0; ARM];
        let mut arm_range = [[0.0; 2]; ARM];
        for i in 0..ARM {
            let j = id(
                &model,
                "joint",
                MjtObjBase::mjOBJ_JOINT,
                &format!("joint{}", i + 1),
            )?;
            arm_qpos[i] = model.jnt_qposadr()[j] as usize;
            arm_dof[i] = model.jnt_dofadr()[j] as usize;
            arm_range[i] = model.jnt_range()[j];
        }
        let mut finger_qpos = [0; 2];
        for (i, n) in ["finger_joint1", "finger_joint2"].iter().enumerate() {
            let j = id(&model, "joint", MjtObjBase::mjOBJ_JOINT, n)?;
            finger_qpos[i] = model.jnt_qposadr()[j] as usize;
        }
        let grip = id(&model, "actuator", MjtObjBase::mjOBJ_ACTUATOR, "actuator8")?;
        let grip_range = model.actuator_ctrlrange()[grip];
        let robot_bodies: Vec<usize> = ROBOT_BODIES
            .iter()
            .map(|n| id(&model, "body", MjtObjBase::mjOBJ_BODY, n))
            .collect::<Result<_, _>>()?;
        let fingers = [robot_bodies[9], robot_bodies[10]];
        let ngeom = model.ffi().ngeom as usize;
        let body_of = |g: usize| model.geom_bodyid()[g] as usize;
        let robot_geom = (0..ngeom)
            .map(|g| robot_bodies.contains(&body_of(g)))
            .collect();
        let finger_geom = (0..ngeom).map(|g| fingers.contains(&body_of(g))).collect();
        let table = id(&model, "geom", MjtObjBase::mjOBJ_GEOM, TABLE_GEOM)?;
        let floor = id(&model, "geom", MjtObjBase::mjOBJ_GEOM, FLOOR_GEOM)?;
        let obstacle_geom = (0..ngeom).map(|g| g == table || g == floor).collect();
        Ok(Robot {
            model,
            scene,
            home,
            gripper,
            tcp,
            cube_body,
            cube_geom,
            cube_qpos,
            arm_qpos,
            arm_dof,
            finger_qpos,
            arm_range,
            grip_range,
            robot_geom,
            finger_geom,
            obstacle_geom,
        })
    }

    /// Arm joint positions from a qpos vector.
    pub fn arm_q(&self, qpos: &[f64]) -> [f64; ARM] {
        std::array::from_fn(|i| qpos[self.arm_qpos[i]])
    }

    /// Geom name for messages (or its index).
    pub fn geom_name(&self, g: usize) -> String {
        self.model
            .id_to_name(MjtObjBase::mjOBJ_GEOM, g)
            .map(str::to_string)
            .unwrap_or_else(|| {
                let b = self.model.geom_bodyid()[g] as usize;
                format!(
                    "geom {g} of {}",
                    self.model
                        .id_to_name(MjtObjBase::mjOBJ_BODY, b)
                        .unwrap_or("?")
                )
            })
    }
}
