//! # ecnp-vision
//!
//! The vision side of *Energy-Conserved Neural Pipelines* on libtorch (tch): the energy operators on
//! batched tensors ([`ops`]), boundary noise on tensors ([`noise`]) and CIFAR-10 ([`data`]); the
//! experiments' grids ([`experiment`]) and their engine ([`grid`]), Experiment 6's modules
//! composed at a seam ([`modular`], [`seam`]), both behind one shape ([`engine`]) over what a run
//! shares ([`run`]); and the seam
//! between anyone's two TorchScript modules ([`seam_eval`]).

#![warn(missing_docs)]

pub mod attack;
pub mod bench;
pub mod checkpoint;
pub mod compute;
pub mod data;
pub mod engine;
pub mod error;
pub mod eval;
pub mod experiment;
pub mod grid;
pub mod levers;
pub mod modular;
pub mod noise;
pub mod ops;
pub mod optim;
pub mod run;
pub mod seam;
pub mod seam_eval;
pub mod theory;
pub mod train;
pub mod verify;

pub use error::VisionError;

pub mod model;
