//! # ecnp-vision
//!
//! The vision side of *Energy-Conserved Neural Pipelines* on libtorch (tch): the energy operators on
//! batched tensors ([`ops`]), boundary noise on tensors ([`noise`]) and CIFAR-10 ([`data`]).

#![warn(missing_docs)]

pub mod checkpoint;
pub mod compute;
pub mod data;
pub mod error;
pub mod eval;
pub mod experiment;
pub mod noise;
pub mod ops;
pub mod optim;
pub mod reproduce;
pub mod seam;
pub mod theory;
pub mod train;

pub use error::VisionError;

pub mod model;
