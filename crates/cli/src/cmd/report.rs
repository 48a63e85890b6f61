//! `ecnp report`: figures, tables, claims and one HTML page from a run folder's result files.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

/// Flags of `report`.
#[derive(Args)]
pub struct ReportArgs {
    /// The run folder (its results/ is read).
    #[arg(long)]
    pub results: PathBuf,
    /// Where the page and figures go (default: <results>/report).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Run `report`.
pub fn run(a: ReportArgs) -> Result<()> {
    let out = a.out.unwrap_or_else(|| a.results.join("report"));
    let page = ecnp_report::html::build(&a.results, &out)?;
    println!("report written to {}", page.display());
    Ok(())
}
