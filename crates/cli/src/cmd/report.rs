//! `ecnp report`: figures, tables, claims and one HTML page from a run folder's result files.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

/// Flags of `report`.
#[derive(Args)]
pub struct ReportArgs {
    /// The run folder (its results/ is read); repeat it to build one page from several, e.g. the
    /// paper preset's run and the quick one's: each experiment is shown at the most faithful
    /// preset among them, and the claims are judged at each preset, side by side.
    #[arg(long, required = true)]
    pub results: Vec<PathBuf>,
    /// Where the page and figures go (default: <first results folder>/report).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write the README's figures (Figure 1, from the same results) into this folder
    /// (`make report` writes docs/figures/).
    #[arg(long, value_name = "DIR")]
    pub front_figures: Option<PathBuf>,
}

/// Run `report`.
pub fn run(a: ReportArgs) -> Result<()> {
    let out = a
        .out
        .unwrap_or_else(|| ecnp_core::RunDir::new(&a.results[0]).report());
    let runs = ecnp_report::Runs::read(&a.results)?;
    let page = ecnp_report::html::build(&runs, &out)?;
    println!("report written to {}", page.display());
    if let Some(dir) = &a.front_figures {
        for f in ecnp_report::front::write_front_figures(&runs, dir)? {
            println!("README figure written to {}", f.display());
        }
    }
    Ok(())
}
