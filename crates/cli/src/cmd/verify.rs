//! `ecnp verify`: the kept evidence re-scored on this machine.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use super::common::{Console, RunArgs};

/// Flags of `ecnp verify`.
#[derive(Args, Debug)]
pub struct VerifyArgs {
    /// Run folders whose kept models are re-scored (default: measured/paper and measured/quick).
    #[arg(long = "results", value_name = "DIR")]
    pub runs: Vec<PathBuf>,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Re-score every kept model; a non-zero exit names the first number or file that does not check out.
pub fn run(a: VerifyArgs) -> Result<()> {
    let runs = if a.runs.is_empty() {
        vec![
            PathBuf::from("measured/paper"),
            PathBuf::from("measured/quick"),
        ]
    } else {
        a.runs
    };
    ecnp_harness::verify::verify(
        &runs,
        a.run.data_dir.as_deref(),
        &a.run.compute(),
        &mut Console::new(),
    )?;
    Ok(())
}
