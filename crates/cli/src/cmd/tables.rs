//! `ecnp tables`: print (or write as Markdown) the tables of finished results, or write every
//! result document of a preset (`--documents`, what `make tables` runs).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use ecnp_core::Preset;
use ecnp_report::documents::{Documents, markdown, selected};

/// Flags of `tables`.
#[derive(Args)]
pub struct TablesArgs {
    /// The run folder (its results/ is read); repeat it for several (each experiment's tables at
    /// the most faithful preset among them; the claims side by side, one column pair per preset).
    #[arg(long, required_unless_present = "documents")]
    pub results: Vec<PathBuf>,
    /// Also write all tables as Markdown to this file.
    #[arg(long)]
    pub markdown: Option<PathBuf>,
    /// A heading line for the Markdown file.
    #[arg(long, default_value = "Results")]
    pub heading: String,
    /// Only these experiments (comma-separated ids, e.g. `exp1,exp2,exp3`); `comparisons` adds the
    /// tables built across results (Table 1, the fidelity comparisons), from every result.
    #[arg(long, value_delimiter = ',')]
    pub only: Option<Vec<String>>,
    /// Write every result document of this preset (their list: crates/report/src/documents.toml),
    /// each from `--measured`'s run folders.
    #[arg(long, value_parser = ecnp_core::closed_set::parser::<Preset>(), conflicts_with_all = ["results", "markdown", "only"])]
    pub documents: Option<Preset>,
    /// With --documents: the folder holding one run folder per preset.
    #[arg(long, default_value = "measured")]
    pub measured: PathBuf,
    /// With --documents: read the preset's own results from this run folder instead.
    #[arg(long)]
    pub from: Option<PathBuf>,
}

/// Run `tables`.
pub fn run(a: TablesArgs) -> Result<()> {
    if let Some(preset) = a.documents {
        let docs = Documents::builtin();
        anyhow::ensure!(
            docs.of(preset).next().is_some(),
            "--documents {preset}: no document is written at that preset (crates/report/src/documents.toml)"
        );
        for d in docs.of(preset) {
            let folders = d.folders(&a.measured, a.from.as_deref());
            let runs = ecnp_report::Runs::read(&folders)?;
            let tables = selected(&runs, Some(&d.only))?;
            let text = markdown(&tables, &folders, Some(&d.only), &d.heading);
            ecnp_vision::checkpoint::write_atomic(&d.file, text.as_bytes())?;
            println!("wrote {}", d.file.display());
        }
        return Ok(());
    }
    let runs = ecnp_report::Runs::read(&a.results)?;
    let tables = selected(&runs, a.only.as_deref())?;
    for t in &tables {
        println!("{}", t.to_text());
    }
    if let Some(md) = a.markdown {
        let text = markdown(&tables, &a.results, a.only.as_deref(), &a.heading);
        ecnp_vision::checkpoint::write_atomic(&md, text.as_bytes())?;
        println!("wrote {}", md.display());
    }
    Ok(())
}
