//! The subcommands, one module each.

pub mod bench;
pub mod common;
pub mod data;
pub mod eval;
pub mod report;
pub mod reproduce;
pub mod robot;
pub mod seam;
pub mod slurm;
pub mod tables;
pub mod train;
pub mod verify;
