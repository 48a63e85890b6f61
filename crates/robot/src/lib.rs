//! # ecnp-robot
//!
//! Experiment 5 of *Energy-Conserved Neural Pipelines*: a modular perception → control pipeline on a
//! MuJoCo Franka Panda. An oracle perception module reports the cube's position with noise; the seam
//! (off, or conservation with a calibrated E0) passes it on; a controller that knows nothing of
//! either picks the cube up and places it. Beyond the paper, a ray-cast depth camera with its error
//! sources and a perception module that finds the cube in its image can take the oracle's place, and the cube can lie anywhere in a region of the table.

#![warn(missing_docs)]

pub mod camera;
pub mod control;
pub mod coverage;
pub mod depth_errors;
pub mod depth_perception;
pub mod error;
pub mod experiment;
pub mod gripper;
pub mod ik;
pub mod model_files;
pub mod perception;
pub mod planner;
pub mod robot;
pub mod scene;
pub mod sequencer;
pub mod tolerance;
pub mod workspace;

pub use error::RobotError;
