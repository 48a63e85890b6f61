//! `ecnp robot …`: hands over to the `ecnp-robot` binary beside this one ([`ecnp_harness::robot`]).

use anyhow::Result;

/// Run `ecnp-robot` with `args`.
pub fn delegate(args: &[String]) -> Result<()> {
    Ok(ecnp_harness::robot::delegate(args)?)
}
