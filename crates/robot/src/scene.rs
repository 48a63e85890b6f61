//! The scene, built by the program on top of the unmodified Menagerie Panda: a table, a 2 cm cube
//! resting on it at ≈ (0.500, 0.000, 0.420) m, a TCP site between the fingertips, gravity
//! compensation on every robot body and a 2 ms timestep (500 Hz).
//!
//! `panda.xml` is parsed into an `MjSpec` (so its mesh paths resolve against its own folder), the
//! additions are made through the spec API, and the spec is compiled. The vendor files are never
//! written.

use std::path::{Path, PathBuf};

use mujoco_rs::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::RobotError;
use crate::gripper::Gripper;

/// The environment variable naming the Menagerie `franka_emika_panda` folder.
pub const MODEL_DIR_ENV: &str = "ECNP_MENAGERIE_DIR";

/// Scene settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    /// The cube's clean (true) centre, m.
    pub cube_pos: [f64; 3],
    /// The cube's edge length, m.
    pub cube_size: f64,
    /// The cube's mass, kg.
    pub cube_mass: f64,
    /// Sliding friction of the cube and the finger pads.
    pub friction: f64,
    /// Centre of the table top in x, y (m); its top is at `cube_pos.z − cube_size/2`.
    pub table_center: [f64; 2],
    /// Half extents of the table top in x, y (m).
    pub table_half: [f64; 2],
    /// Simulation timestep, s.
    pub timestep: f64,
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig {
            cube_pos: [0.5, 0.0, 0.42],
            cube_size: 0.02,
            cube_mass: 0.01,
            friction: 1.5,
            table_center: [0.55, 0.0],
            table_half: [0.25, 0.35],
            timestep: 0.002,
        }
    }
}

impl SceneConfig {
    /// Height of the table top, m.
    pub fn table_top(&self) -> f64 {
        self.cube_pos[2] - self.cube_size / 2.0
    }

    /// Height of a cube's centre resting on the table, m (before its contact settles).
    pub fn rest_height(&self) -> f64 {
        self.table_top() + self.cube_size / 2.0
    }
}

/// Bodies of the Menagerie Panda (all get gravity compensation).
pub const ROBOT_BODIES: [&str; 11] = [
    "link0",
    "link1",
    "link2",
    "link3",
    "link4",
    "link5",
    "link6",
    "link7",
    "hand",
    "left_finger",
    "right_finger",
];

/// Name of the TCP site the program adds to `hand`.
pub const TCP_SITE: &str = "tcp";
/// Name of the cube body.
pub const CUBE_BODY: &str = "cube";
/// Name of the cube's geom.
pub const CUBE_GEOM: &str = "cube_geom";
/// Name of the table's geom.
pub const TABLE_GEOM: &str = "table";
/// Name of the floor's geom.
pub const FLOOR_GEOM: &str = "floor";

/// Resolve the model folder: `--model-dir`, then `ECNP_MENAGERIE_DIR`; checked for `panda.xml`.
pub fn resolve_model_dir(flag: Option<&Path>) -> Result<PathBuf, RobotError> {
    let (path, origin) = match flag {
        Some(p) => (p.to_path_buf(), "--model-dir"),
        None => match std::env::var_os(MODEL_DIR_ENV).filter(|v| !v.is_empty()) {
            Some(v) => (PathBuf::from(v), MODEL_DIR_ENV),
            None => (
                PathBuf::from("franka_emika_panda"),
                "default: ./franka_emika_panda",
            ),
        },
    };
    if !path.join("panda.xml").is_file() || !path.join("assets").is_dir() {
        return Err(RobotError::ModelNotFound {
            path,
            origin: origin.into(),
        });
    }
    Ok(path)
}

/// The home pose read from the vendor model's `home` keyframe (arm and finger joints, controls).
#[derive(Clone, Debug, PartialEq)]
pub struct Home {
    /// Joint positions of the robot (first entries of qpos).
    pub qpos: Vec<f64>,
    /// Actuator controls.
    pub ctrl: Vec<f64>,
}

fn bad(path: &Path, e: impl std::fmt::Display) -> RobotError {
    RobotError::BadModel {
        path: path.to_path_buf(),
        why: e.to_string(),
    }
}

/// Build and compile the scene; returns the model, the home pose and the gripper geometry.
pub fn build(model_dir: &Path, cfg: &SceneConfig) -> Result<(MjModel, Home, Gripper), RobotError> {
    let xml = model_dir.join("panda.xml");
    let mut spec = MjSpec::from_xml(&xml).map_err(|e| bad(&xml, e))?;
    // The gripper's geometry is measured on the vendor model as it is.
    let gripper = Gripper::measure(&spec.compile().map_err(|e| bad(&xml, e))?)?;
    let home = {
        let key = spec.key("home").ok_or(RobotError::MissingElement {
            kind: "keyframe",
            name: "home".into(),
        })?;
        Home {
            qpos: key.qpos().to_vec(),
            ctrl: key.ctrl().to_vec(),
        }
    };
    spec.option_mut().timestep = cfg.timestep;
    for name in ROBOT_BODIES {
        spec.body_mut(name)
            .ok_or(RobotError::MissingElement {
                kind: "body",
                name: name.into(),
            })?
            .set_gravcomp(1.0);
    }
    spec.body_mut("hand")
        .ok_or(RobotError::MissingElement {
            kind: "body",
            name: "hand".into(),
        })?
        .add_site()
        .with_name(TCP_SITE)
        .with_pos([0.0, 0.0, gripper.tcp_offset]);
    for name in ["left_finger", "right_finger"] {
        let body = spec.body_mut(name).ok_or(RobotError::MissingElement {
            kind: "body",
            name: name.into(),
        })?;
        // The pads grip the cube: give their boxes the scene's friction.
        for g in body.geom_iter_mut(false) {
            if g.type_() == MjtGeomBase::mjGEOM_BOX {
                *g.friction_mut() = [cfg.friction, 0.005, 0.0001];
            }
        }
    }
    let top = cfg.table_top();
    let world = spec.world_body_mut();
    world
        .add_geom()
        .with_name(FLOOR_GEOM)
        .with_type(MjtGeomBase::mjGEOM_PLANE)
        .with_size([2.0, 2.0, 0.05]);
    world
        .add_geom()
        .with_name(TABLE_GEOM)
        .with_type(MjtGeomBase::mjGEOM_BOX)
        .with_pos([cfg.table_center[0], cfg.table_center[1], top / 2.0])
        .with_size([cfg.table_half[0], cfg.table_half[1], top / 2.0])
        .with_rgba([0.6, 0.45, 0.3, 1.0]);
    let cube = world.add_body().with_name(CUBE_BODY).with_pos(cfg.cube_pos);
    cube.add_free_joint();
    let h = cfg.cube_size / 2.0;
    cube.add_geom()
        .with_name(CUBE_GEOM)
        .with_type(MjtGeomBase::mjGEOM_BOX)
        .with_size([h, h, h])
        .with_mass(cfg.cube_mass)
        .with_friction([cfg.friction, 0.005, 0.0001])
        .with_rgba([0.85, 0.15, 0.15, 1.0]);
    // The vendor's home keyframe covers the robot only: extend it with the cube at rest.
    let mut qpos = home.qpos.clone();
    qpos.extend_from_slice(&cfg.cube_pos);
    qpos.extend_from_slice(&[1.0, 0.0, 0.0, 0.0]);
    spec.key_mut("home").expect("checked above").set_qpos(&qpos);
    let model = spec.compile().map_err(|e| bad(&xml, e))?;
    Ok((model, home, gripper))
}
