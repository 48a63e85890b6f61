//! # ecnp-core
//!
//! The pure-Rust heart of *Energy-Conserved Neural Pipelines*: the energy operators of the paper's §2
//! on plain slices, the noise models of §3.3 (and the robot's position noise of §4.5), seeded random
//! number helpers, and the statistics the experiments report.
//!
//! Nothing here touches libtorch or MuJoCo; the vision and robot crates build on these definitions so
//! that every number in the project comes from one implementation of each operator.

#![warn(missing_docs)]

pub mod arch;
pub mod closed_set;
pub mod condition;
pub mod energy;
pub mod error;
pub mod guard;
pub mod io;
pub mod machine;
pub mod noise;
pub mod pipe;
pub mod position;
pub mod preset;
pub mod progress;
pub mod registry;
pub mod results;
pub mod rng;
pub mod run_dir;
pub mod schema;
pub mod seam;
pub mod stats;
pub mod tolerance;

pub use condition::ConditionKind;
pub use energy::{ENERGY_FLOOR, Scalar};
pub use error::CoreError;
pub use noise::{Noise, NoiseKind};
pub use preset::Preset;
pub use progress::Progress;
pub use run_dir::RunDir;
pub use seam::{SeamChange, SeamCondition};
