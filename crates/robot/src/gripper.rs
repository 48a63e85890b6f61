//! The parallel-jaw gripper's geometry, measured from the compiled model rather than hard-coded:
//! finger travel (the finger joint's range), the pad (the largest collision box on a finger), the TCP
//! offset along the hand's z axis (the pad centre), and how far the fingertips reach below the TCP.

use mujoco_rs::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::RobotError;

/// Measured gripper geometry (hand frame; the fingers slide along the hand's y axis).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Gripper {
    /// Travel of each finger, m (0 = closed).
    pub travel: f64,
    /// Pad half extents (x: across the jaw, y: along the closing direction, z: along the hand axis).
    pub pad_half: [f64; 3],
    /// TCP offset along the hand's z axis: the pad centre, m.
    pub tcp_offset: f64,
    /// How far the lowest finger geom reaches below the TCP, m.
    pub tip_below_tcp: f64,
    /// Distance from the hand axis to a pad's inner face when the finger is closed, m.
    pub pad_inner_at_closed: f64,
}

impl Gripper {
    /// The jaw opening (between the pads' inner faces) with each finger at `q`.
    pub fn opening(&self, q: f64) -> f64 {
        2.0 * (q + self.pad_inner_at_closed)
    }

    /// The widest opening.
    pub fn max_opening(&self) -> f64 {
        self.opening(self.travel)
    }

    /// Measure the geometry of Menagerie's Panda hand in `model`.
    pub fn measure(model: &MjModel) -> Result<Gripper, RobotError> {
        let id = |kind, obj, name: &str| {
            model
                .name_to_id(obj, name)
                .ok_or(RobotError::MissingElement {
                    kind,
                    name: name.into(),
                })
        };
        let joint = id("joint", MjtObjBase::mjOBJ_JOINT, "finger_joint1")?;
        let finger = id("body", MjtObjBase::mjOBJ_BODY, "left_finger")?;
        let travel = model.jnt_range()[joint][1];
        let finger_z = model.body_pos()[finger][2];
        let mut pad: Option<([f64; 3], [f64; 3])> = None;
        let mut reach = 0.0f64;
        for g in 0..model.ffi().ngeom as usize {
            if model.geom_bodyid()[g] as usize != finger
                || (model.geom_contype()[g] == 0 && model.geom_conaffinity()[g] == 0)
            {
                continue;
            }
            let (size, pos) = (model.geom_size()[g], model.geom_pos()[g]);
            if model.geom_type()[g] == MjtGeomBase::mjGEOM_BOX {
                reach = reach.max(pos[2] + size[2]);
                let vol = size[0] * size[1] * size[2];
                if pad.is_none_or(|(s, _)| s[0] * s[1] * s[2] < vol) {
                    pad = Some((size, pos));
                }
            }
        }
        let (pad_half, pad_pos) = pad.ok_or(RobotError::MissingElement {
            kind: "finger pad (box geom)",
            name: "left_finger".into(),
        })?;
        let tcp_offset = finger_z + pad_pos[2];
        Ok(Gripper {
            travel,
            pad_half,
            tcp_offset,
            tip_below_tcp: finger_z + reach - tcp_offset,
            pad_inner_at_closed: pad_pos[1] - pad_half[1],
        })
    }
}
