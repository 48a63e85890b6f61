//! # ecnp-harness
//!
//! The one home of a reproduction run. A [`Request`] names experiments from the registry
//! ([`ecnp_core::registry`]), a preset and an output folder; [`reproduce`] checks every file and
//! preset first (so a bad one fails before hours of training), runs the vision experiments on
//! libtorch in this process, the robot experiments through the `ecnp-robot` binary ([`robot`]), the
//! theory on the trained models, and finally prints the tables and, for `all`, builds the report.
//!
//! This crate never links MuJoCo: the robot engine is a separate binary, started as a child process,
//! so everything else runs where MuJoCo is not installed.

#![warn(missing_docs)]

pub mod bench;
pub mod error;
pub mod menagerie;
pub mod request;
pub mod robot;
pub mod run;
pub(crate) mod setup;
pub mod slurm;
pub mod verify;
pub mod workers;

pub use error::{HarnessError, RobotLaunchError, SlurmError, WorkerFailed};
pub use request::Request;
pub use run::{Outcome, reproduce};
